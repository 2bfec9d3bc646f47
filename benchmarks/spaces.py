"""Action spaces by name, and the initial throw for a target in each: the glue between the
env, the codecs and GPRs (``latent_wrappers``) and the agents, which know none of them."""

from __future__ import annotations

import gymnasium as gym
import numpy as np

SPACES = ("cdmp", "latent", "pca", "residual")
GAP_ENV = "throwing/TalosThrowRealityGap-v0"


def make_space(
    space: str, env_id: str = "throwing/TalosThrow-v0", codec: str | None = None, **env_kwargs
) -> gym.Env:
    """The env in an action space: ``cdmp`` (76 parameters), ``latent`` (AE, L = 4), ``pca``
    (PCA, L = 4) or ``residual`` (on the GPR throw, CDMP coordinates). On the reality-gap env
    the latent space is ``AE_g`` and the residual uses the GPR of the "real" throws."""
    import latent_wrappers  # noqa: F401  (registers the ids)
    from latent_wrappers.envs import make_latent_env, make_residual_env

    gap = env_id == GAP_ENV
    if space == "cdmp":
        return gym.make(env_id, **env_kwargs)
    if space == "latent":
        return make_latent_env(codec or ("AE_g" if gap else "AE_s"), base=env_id, **env_kwargs)
    if space == "pca":
        return make_latent_env(codec or "PCA_s", base=env_id, **env_kwargs)
    if space == "residual":
        return make_residual_env("gpr_real" if gap else "gpr_ae", codec=codec, base=env_id, **env_kwargs)
    raise ValueError(f"unknown action space {space!r}; choose one of {SPACES}")


def initial_action(
    env: gym.Env, target, init: str = "gpr", env_id: str = "throwing/TalosThrow-v0"
) -> np.ndarray:
    """The starting point of an episodic search in ``env``'s action coordinates: the GPR throw
    for ``target`` (``init="gpr"``) or the fixed default throw (``init="default"``), encoded
    for latent spaces; zero for the residual space (which is the GPR throw)."""
    from latent_wrappers.databases import load_gpr
    from latent_wrappers.wrappers import LatentActionWrapper, ResidualActionWrapper
    from throwing_env.env import default_throw

    if init not in ("gpr", "default"):
        raise ValueError(f"init must be 'gpr' or 'default', got {init!r}")
    wrapper = env
    while isinstance(wrapper, gym.Wrapper) and not isinstance(
        wrapper, LatentActionWrapper | ResidualActionWrapper
    ):
        wrapper = wrapper.env
    if isinstance(wrapper, ResidualActionWrapper):
        return np.zeros(env.action_space.shape)
    if init == "gpr":
        theta = load_gpr("gpr_real" if env_id == GAP_ENV else "gpr_ae").predict(
            np.asarray(target, dtype=float)
        )
    else:
        theta = np.array(default_throw(), dtype=float)
    if isinstance(wrapper, LatentActionWrapper):
        return wrapper.codec.encode(theta)
    return theta
