"""Action spaces by name, and the initial throw for a target in each: the glue between the
env, the codecs and GPRs (``latent_wrappers``) and the agents, which know none of them."""

from __future__ import annotations

import gymnasium as gym
import numpy as np

SPACES = ("cdmp", "latent", "pca", "residual")
#: Step-based spaces: one throw is an episode of many control steps (SB3 agents only).
STEP_SPACES = ("joint",)
GAP_ENV = "throwing/TalosThrowRealityGap-v0"
#: The step-based twin of each one-step env id.
JOINT_IDS = {
    "throwing/TalosThrow-v0": "throwing/TalosThrowJoint-v1",
    GAP_ENV: "throwing/TalosThrowJointRealityGap-v1",
}


def make_space(
    space: str, env_id: str = "throwing/TalosThrow-v0", codec: str | None = None, **env_kwargs
) -> gym.Env:
    """The env in an action space: ``cdmp`` (76 parameters), ``latent`` (AE, L = 4), ``pca``
    (PCA, L = 4), ``residual`` (on the GPR throw, CDMP coordinates) or ``joint`` (the
    step-based twin: 7 joint-reference changes per 20 ms step). On the reality-gap env
    the latent space is ``AE_g`` and the residual uses the GPR of the "real" throws."""
    if space == "joint":
        import throwing_env  # noqa: F401  (registers the ids)

        if env_id not in JOINT_IDS:
            raise ValueError(f"the joint space has twins of {sorted(JOINT_IDS)} only, not {env_id!r}")
        if codec is not None:
            raise ValueError("the joint space takes no codec")
        return gym.make(JOINT_IDS[env_id], **env_kwargs)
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
    raise ValueError(f"unknown action space {space!r}; choose one of {SPACES + STEP_SPACES}")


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
    from throwing_env.joint_env import TalosThrowJointEnv

    if isinstance(env.unwrapped, TalosThrowJointEnv):
        raise ValueError("the joint space is step-based: episodic agents have no throw to start from there")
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
