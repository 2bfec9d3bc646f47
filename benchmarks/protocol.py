"""The comparison protocol shared by every experiment and ``talos-throw learn``.

- **Exploration in data units**: :func:`exploration_scale` is the per-dimension spread (std)
  of a database's throws in a space's own coordinates (CDMP: theta; latent/PCA: their
  encodings; residual: the throws minus the GPR throw for their landing point, in the
  residual's action units; tau-fixed: the weights). An agent's one scalar (PoWER's sigma,
  CMA-ES's sigma0) multiplies it; the box only clips.
- **The same first throw**: :class:`SameFirstThrow` executes one throw ``theta_0`` on the
  base env as throw 1 in every space; the agent starts from the space's representation of it
  (:func:`initial_in_space`), which is ``theta_0`` itself where the space represents it exactly.
- :func:`run_cell`: one per-target search under these rules, with the per-run numbers the
  experiments aggregate (throws to hit, valid fraction, variance clip fraction, first error).
"""

from __future__ import annotations

import functools
import inspect
from typing import Any

import gymnasium as gym
import numpy as np

SCALE_FLOOR = 1e-6
"""A dimension without spread in the data gets this fraction of its box width (never zero)."""


class FixedTauWrapper(gym.ActionWrapper):
    """The CDMP space without tau: actions are the 75 weights, tau is held at ``tau``."""

    def __init__(self, env: gym.Env, tau: float) -> None:
        super().__init__(env)
        from throwing_env.layout import DEFAULT_LAYOUT

        self.tau_index, self.tau = DEFAULT_LAYOUT.tau, float(tau)
        keep = np.arange(env.action_space.shape[0]) != self.tau_index
        self.keep = keep
        low, high = env.action_space.low, env.action_space.high
        if not low[self.tau_index] <= self.tau <= high[self.tau_index]:
            raise ValueError(
                f"tau {tau} is outside the env's bounds [{low[self.tau_index]}, {high[self.tau_index]}]"
            )
        self.action_space = gym.spaces.Box(low[keep], high[keep], dtype=env.action_space.dtype)

    def action(self, action):
        a = np.asarray(action, dtype=float)
        if a.shape != self.action_space.shape:
            raise ValueError(f"tau-fixed action must have shape {self.action_space.shape}, got {a.shape}")
        theta = np.empty(len(self.keep))
        theta[self.keep], theta[self.tau_index] = a, self.tau
        return theta.astype(self.env.action_space.dtype)


class SameFirstThrow(gym.Wrapper):
    """Executes ``theta_0`` on the base (CDMP) env as the first throw, whatever the agent asks;
    later throws go through the space as usual. The agent is told the reward of ``theta_0`` for
    its first action (its representation of ``theta_0``)."""

    def __init__(self, env: gym.Env, base: gym.Env, theta0: np.ndarray) -> None:
        super().__init__(env)
        self.base, self.theta0, self.done_first = base, np.asarray(theta0, dtype=np.float32), False

    def step(self, action):
        if self.done_first:
            return self.env.step(action)
        self.done_first = True
        obs, reward, terminated, truncated, info = self.base.step(self.theta0)
        info["theta"] = self.theta0.astype(float)
        return obs, reward, terminated, truncated, info


def _action_wrapper(env: gym.Env):
    from latent_wrappers.wrappers import LatentActionWrapper, ResidualActionWrapper

    w = env
    while isinstance(w, gym.Wrapper):
        if isinstance(w, LatentActionWrapper | ResidualActionWrapper | FixedTauWrapper):
            return w
        w = w.env
    return None


@functools.cache
def _database(name: str) -> tuple[np.ndarray, np.ndarray]:
    from latent_wrappers.databases import load_database

    db = load_database(name)
    return db.theta, db.q


def to_space(env: gym.Env, theta: np.ndarray, q: np.ndarray | None = None) -> np.ndarray:
    """Throws ``theta`` (n, 76) in ``env``'s action coordinates (unclipped); ``q`` (n, 2) are
    their targets, used by the residual space (the GPR throw it is relative to)."""
    from latent_wrappers.wrappers import LatentActionWrapper, ResidualActionWrapper

    theta = np.atleast_2d(np.asarray(theta, dtype=float))
    w = _action_wrapper(env)
    if w is None:
        return theta
    if isinstance(w, LatentActionWrapper):
        return np.atleast_2d(w.codec.encode(theta))
    if isinstance(w, FixedTauWrapper):
        return theta[:, w.keep]
    assert isinstance(w, ResidualActionWrapper)
    if q is None:
        raise ValueError("the residual space needs the targets q of the throws")
    base = w.gpr.predict(np.atleast_2d(q))
    base = np.atleast_2d(base)
    if w.codec is None:
        return (theta - base) / w.scale
    return (np.atleast_2d(w.codec.encode(theta)) - np.atleast_2d(w.codec.encode(base))) / w.scale


def exploration_scale(env: gym.Env, data: str = "D_AE") -> np.ndarray:
    """Per-dimension std of database ``data``'s throws in ``env``'s action coordinates."""
    theta, q = _database(data)
    spread = to_space(env, theta, q).std(axis=0)
    width = (env.action_space.high - env.action_space.low).astype(float)
    return np.maximum(spread, SCALE_FLOOR * width)


def first_throw(kind: str, target, codec: str | None = None) -> np.ndarray:
    """``theta_0``: ``"roundtrip"``: decode(encode(default throw)) through ``codec`` (a throw
    the latent space represents exactly); ``"default"``: the default throw; ``"gpr"``: the
    simulation GPR's throw for ``target`` (GPR of D_AE)."""
    from throwing_env.env import default_throw

    if kind == "default":
        return np.array(default_throw(), dtype=float)
    if kind == "roundtrip":
        from latent_wrappers.envs import resolve_codec

        c = resolve_codec(codec or "AE_s")
        return c.decode(c.encode(np.array(default_throw(), dtype=float)))
    if kind == "gpr":
        from latent_wrappers.databases import load_gpr

        return load_gpr("gpr_ae").predict(np.asarray(target, dtype=float))
    raise ValueError(f"first throw must be 'roundtrip', 'default' or 'gpr', got {kind!r}")


def initial_in_space(
    env: gym.Env, theta0: np.ndarray, target, preimage: np.ndarray | None = None
) -> np.ndarray:
    """The space's point for ``theta_0`` (clipped to its box), where the agent's search starts.
    ``preimage``: the throw theta_0 was round-tripped from, whose encoding decodes to theta_0
    exactly (an AE is not idempotent: encode(theta_0) decodes to a slightly different throw)."""
    x = to_space(
        env, theta0 if preimage is None else preimage, np.atleast_2d(np.asarray(target, dtype=float))
    )[0]
    return np.clip(x, env.action_space.low, env.action_space.high)


def build_space(
    space: str, env_id: str, codec: str | None, theta0: np.ndarray, gpr: str | None = None
) -> gym.Env:
    """The env in ``space``; ``"tau-fixed"`` is the CDMP space with tau held at theta_0's.
    ``gpr``: the residual space's base GPR instead of the env's own (e.g. the simulation's
    ``gpr_ae`` on the reality gap: corrections to what the simulation predicts)."""
    from benchmarks.spaces import make_space
    from throwing_env.layout import DEFAULT_LAYOUT

    if space == "tau-fixed":
        return FixedTauWrapper(make_space("cdmp", env_id), float(theta0[DEFAULT_LAYOUT.tau]))
    if gpr is not None:
        if space != "residual":
            raise ValueError(f"only the residual space takes a gpr, not {space!r}")
        from latent_wrappers.envs import make_residual_env

        return make_residual_env(gpr, codec=codec, base=env_id)
    return make_space(space, env_id, codec=codec)


def data_units(
    space: str, env_id: str, first: str, first_codec: str | None, scale_data: str
) -> tuple[np.ndarray, np.ndarray]:
    """A policy's data units on a one-step space (SB3 across targets): the space's point for
    the first throw and ``scale_data``'s spread there. The first throw must not depend on the
    target (``"roundtrip"`` or ``"default"``): one policy serves every target (the residual
    space measures it against the GPR throw for the target (1.0, 0.3))."""
    if first == "gpr":
        raise ValueError("a policy across targets needs a first throw that does not depend on the target")
    theta0 = first_throw(first, None, first_codec)
    env = build_space(space, env_id, None, theta0)
    return initial_in_space(env, theta0, (1.0, 0.3)), exploration_scale(env, scale_data)


def train_sb3(cell: dict[str, Any]):
    """One SB3 training run of a cell (``agent``, ``space``, ``env``, ``seed``, ``budget``,
    ``settings``; on one-step spaces also ``first``, ``first_codec``, ``scale_data``): in data
    units (:func:`data_units`) on a one-step space, on the step-based twin otherwise. Returns
    the agent's history (its ``extra["evaluation"]`` holds the grid evaluation)."""
    import torch

    import agents
    from benchmarks.spaces import STEP_SPACES, make_space

    # One thread: the networks are tiny, so more threads only spin (badly so on a busy machine).
    torch.set_num_threads(1)
    env = make_space(cell["space"], cell["env"])
    step_based = cell["space"] in STEP_SPACES
    settings = dict(cell.get("settings", {}), **({"step_based": True} if step_based else {}))
    initial = scale = None
    if not step_based:
        initial, scale = data_units(
            cell["space"], cell["env"], cell["first"], cell["first_codec"], cell["scale_data"]
        )
    return agents.make(cell["agent"], **settings).run(
        env, cell["budget"], seed=cell["seed"], initial=initial, scale=scale
    )


def run_agent(agent, env: gym.Env, budget: int, seed: int, target, initial, scale, progress=None):
    """``agent.run`` with ``scale`` where the agent takes it (agents written before it may not)."""
    kwargs: dict[str, Any] = {"seed": seed, "target": target, "initial": initial, "progress": progress}
    params = inspect.signature(agent.run).parameters
    if "scale" in params or any(p.kind is p.VAR_KEYWORD for p in params.values()):
        kwargs["scale"] = scale
    return agent.run(env, budget, **kwargs)


def run_cell(cell: dict[str, Any]) -> dict[str, Any]:
    """One per-target search. Cell keys: ``agent``, ``space``, ``env``, ``codec``, ``target``,
    ``seed``, ``budget``, ``first`` (theta_0 kind), ``first_codec``, ``scale`` (list, from
    :func:`exploration_scale`) and agent ``settings``."""
    import agents

    target = tuple(cell["target"])
    theta0 = first_throw(cell["first"], target, cell.get("first_codec"))
    space_env = build_space(cell["space"], cell["env"], cell.get("codec"), theta0, cell.get("gpr"))
    w = _action_wrapper(space_env)
    base = space_env if w is None else w.env
    env = SameFirstThrow(space_env, base, theta0)
    same_codec = (
        cell["first"] == "roundtrip"
        and cell["space"] == "latent"
        and cell.get("codec") == cell.get("first_codec")
    )
    preimage = first_throw("default", target) if same_codec else None
    initial = initial_in_space(space_env, theta0, target, preimage)
    history = run_agent(
        agents.make(cell["agent"], **cell.get("settings", {})),
        env,
        cell["budget"],
        cell["seed"],
        target,
        initial,
        np.asarray(cell["scale"], dtype=float),
    )
    errors = [e if np.isfinite(e) else None for e in history.errors]
    explored = errors[1:]
    return {
        "throws_to_hit": history.throws_to_hit,
        "errors": errors,
        "throws": len(history),
        "first_throw_error": errors[0],
        "valid_throws": sum(e is not None for e in explored),
        "exploration_throws": len(explored),
        "variance_clip_fraction": history.extra.get("variance_clip_fraction"),
    }
