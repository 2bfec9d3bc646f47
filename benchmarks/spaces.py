"""The registry of action spaces: the glue between the env, the codecs and GPRs
(``latent_wrappers``) and the agents, which know none of them.

Each space is one :class:`ActionSpace` object under its name in :data:`REGISTRY`. It builds its
env (single or batched), maps CDMP throws into its action coordinates and back, gives the
point where a search starts for a first throw (:class:`FirstThrow`) and the exploration scale
in data units. ``talos-throw learn``, every experiment and the tests find spaces here only, so
adding a space is one :func:`register_space` call (docs/tutorials.md shows one).

This module is imported by the command line to list the spaces in its help: the codecs and GPRs
(scikit-learn, PyTorch; seconds to import) are imported when a space first builds its env.
"""

from __future__ import annotations

import functools
import warnings
from dataclasses import dataclass, replace
from types import ModuleType
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np

from throwing_env.layout import DEFAULT_LAYOUT

#: The newest version's envs: what every benchmark and command runs on unless told otherwise.
DEFAULT_ENV = "throwing/TalosThrow-v3"
GAP_ENV = "throwing/TalosThrowRealityGap-v3"
#: The step-based twin of each one-step env id.
JOINT_IDS = {
    DEFAULT_ENV: "throwing/TalosThrowJoint-v3",
    GAP_ENV: "throwing/TalosThrowJointRealityGap-v3",
    "throwing/TalosThrow-v2": "throwing/TalosThrowJoint-v2",
    "throwing/TalosThrowRealityGap-v2": "throwing/TalosThrowJointRealityGap-v2",
}
#: The residual step-based twin (corrections to the default throw's joint references).
JOINT_RESIDUAL_IDS = {
    DEFAULT_ENV: "throwing/TalosThrowJointResidual-v3",
    GAP_ENV: "throwing/TalosThrowJointResidualRealityGap-v3",
    "throwing/TalosThrow-v2": "throwing/TalosThrowJointResidual-v2",
    "throwing/TalosThrowRealityGap-v2": "throwing/TalosThrowJointResidualRealityGap-v2",
}
SCALE_FLOOR = 1e-6
"""A dimension without spread in the data gets this fraction of its box width (never zero)."""

Env = gym.Env | gym.vector.VectorEnv


def _box(env: Env) -> gym.spaces.Box:
    space = env.single_action_space if isinstance(env, gym.vector.VectorEnv) else env.action_space
    assert isinstance(space, gym.spaces.Box)
    return space


def _rows(theta: Any) -> np.ndarray:
    return np.atleast_2d(np.asarray(theta, dtype=float))


def envs() -> ModuleType:
    """``latent_wrappers.envs`` (imported on first use: see the module docstring)."""
    import latent_wrappers.envs

    return latent_wrappers.envs


def wrappers() -> ModuleType:
    """``latent_wrappers.wrappers`` (imported on first use: see the module docstring)."""
    import latent_wrappers.wrappers

    return latent_wrappers.wrappers


@functools.cache
def _database(name: str, version: str) -> tuple[np.ndarray, np.ndarray]:
    from latent_wrappers.databases import data_dir, load_database

    db = load_database(name, data_dir(version))
    return db.theta, db.q


def _data_version(env_id: str | None) -> str:
    from latent_wrappers.databases import version_of  # imported on first use: the docstring

    return version_of(env_id)


def _env_version(env: Env) -> str:
    """The data version of the base env under a built env (of its spec id)."""
    spec = getattr(env.unwrapped, "spec", None)
    return _data_version(spec.id if spec is not None else None)


def default_theta() -> np.ndarray:
    """The env's default throw (``throwing_env.env.default_throw``) as float64."""
    from throwing_env.env import default_throw

    return np.array(default_throw(), dtype=float)


def own_gpr(env_id: str) -> str:
    """The GPR of an env's own throws: of the "real" throws on a reality-gap id (of any
    version), else of D_AE."""
    from latent_wrappers.databases import VERSIONS

    return "gpr_real" if env_id in {v.gap_id for v in VERSIONS.values()} else "gpr_ae"


@dataclass(frozen=True)
class FirstThrow:
    """Where a search starts, as a CDMP throw ``theta_0``."""

    kind: str = "default"
    """``"default"``: the default throw; ``"roundtrip"``: decode(clip(encode(default throw)))
    through ``codec``, the code clipped to the codec's latent box (a throw that latent space
    represents exactly, at a point inside its box); ``"gpr"``: ``gpr``'s throw for the
    target."""
    codec: str | None = None
    """``roundtrip``: the codec (None: ``AE_s``)."""
    gpr: str = "gpr_ae"
    """``gpr``: the GPR (``gpr_ae``: the simulation's, of D_AE; ``gpr_real``: of the "real" throws)."""
    version: str | None = None
    """The data version whose shipped codec and GPR it uses (None: the newest); :meth:`on`
    sets the one of an env."""

    def __post_init__(self) -> None:
        if self.kind not in ("default", "roundtrip", "gpr"):
            raise ValueError(f"first throw must be 'roundtrip', 'default' or 'gpr', got {self.kind!r}")

    def on(self, env_id: str) -> FirstThrow:
        """This first throw with the codec and GPR files of env ``env_id``'s version
        (:func:`latent_wrappers.databases.version_of`: a ``-v2`` id gets v2's files)."""
        return replace(self, version=_data_version(env_id))

    def theta(self, target: Any = None) -> np.ndarray:
        """``theta_0`` (76,) for ``target`` (only ``"gpr"`` depends on it)."""
        if self.kind == "default":
            return default_theta()
        from latent_wrappers.databases import LATEST

        version = self.version or LATEST
        if self.kind == "roundtrip":
            from latent_wrappers.envs import resolve_codec

            c = resolve_codec(self.codec or "AE_s", version=version)
            # Clipped to the latent box, so that the latent space's search starts exactly here
            # even where the default throw encodes outside its box (the v3 AE_s: z[0] -1.89
            # against a low bound of -1.38). The bounds as the env's float32 box holds them, so
            # that the env's own clip gives this very point.
            low, high = (b.astype(np.float32).astype(float) for b in (c.latent_low, c.latent_high))
            z = np.clip(c.encode(default_theta()), low, high)
            return c.decode(z)
        from latent_wrappers.databases import data_dir, load_gpr

        if target is None:
            raise ValueError("the GPR first throw depends on the target: give one")
        gpr = load_gpr(self.gpr, data_dir(version))
        return gpr.predict(np.asarray(target, dtype=float))


class ActionSpace:
    """One action space: how to build its env and how its actions relate to CDMP throws.

    The methods take an env that this space built (:meth:`make`). Subclasses set ``name`` and
    ``summary`` and override :meth:`build` (and :meth:`build_vector` for a batched env),
    :meth:`to_space`, :meth:`to_cdmp` and, for a wrapper around the CDMP env, :meth:`cdmp_env`."""

    name: ClassVar[str] = ""
    summary: ClassVar[str] = ""
    """One line for the command line's help."""
    step_based: ClassVar[bool] = False
    """One throw is an episode of many control steps (SB3 agents only; no first throw)."""
    takes_codec: ClassVar[bool] = False
    """Whether ``codec`` means something here (else giving one is an error)."""
    takes_gpr: ClassVar[bool] = False
    """Whether a base GPR (``gpr``) means something here."""
    starts_at_zero: ClassVar[bool] = False
    """The space is defined around a throw for each target, its zero (the residual space: the
    GPR's throw for the target), and every search and policy starts there (:meth:`start`)."""

    def make(
        self,
        env_id: str = DEFAULT_ENV,
        codec: str | None = None,
        num_envs: int | None = None,
        *,
        gpr: str | None = None,
        first: np.ndarray | None = None,
        **env_kwargs: Any,
    ) -> Env:
        """The env in this space on base env ``env_id``; with ``num_envs`` the batched vector
        env. ``gpr``: the residual space's base GPR instead of the env's own; ``first``: the
        first throw, for spaces defined around it (tau-fixed holds its tau)."""
        if codec is not None and not self.takes_codec:
            raise ValueError(f"the {self.name} space takes no codec")
        if gpr is not None:
            if not self.takes_gpr:
                raise ValueError(f"only the residual space takes a gpr, not {self.name!r}")
            env_kwargs["gpr"] = gpr
        if num_envs is None:
            return self.build(env_id, codec, first, **env_kwargs)
        return self.build_vector(env_id, codec, first, num_envs, **env_kwargs)

    def build(self, env_id: str, codec: str | None, first: np.ndarray | None, **env_kwargs: Any) -> gym.Env:
        """The env on base env ``env_id`` (``codec`` and ``first`` as :meth:`make` takes them)."""
        raise NotImplementedError

    def build_vector(
        self, env_id: str, codec: str | None, first: np.ndarray | None, num_envs: int, **env_kwargs: Any
    ) -> gym.vector.VectorEnv:
        """The batched env of ``num_envs`` throws per step."""
        raise ValueError(f"the {self.name} space has no batched vector env")

    def to_space(self, env: Env, theta: Any, q: Any = None) -> np.ndarray:
        """CDMP throws ``theta`` (n, 76) in this space's action coordinates (n, dim), unclipped;
        ``q`` (n, 2) are their targets (the residual space is relative to the GPR throw there)."""
        raise NotImplementedError

    def to_cdmp(self, env: Env, actions: Any, q: Any = None) -> np.ndarray:
        """Actions (n, dim) as the CDMP throws (n, 76) they execute, at targets ``q`` (n, 2)."""
        raise NotImplementedError

    def cdmp_env(self, env: gym.Env) -> gym.Env:
        """The CDMP env under ``env``, which executes its throws (a first throw is thrown there)."""
        return env

    def start(self, first: FirstThrow, env_id: str = DEFAULT_ENV, gpr: str | None = None) -> FirstThrow:
        """The first throw of every search and policy in this space on base env ``env_id``:
        the protocol's ``first`` (the same in every space), except in a space that
        :attr:`starts_at_zero` (``gpr``: the residual space's base GPR, as :meth:`make` takes it).
        Its codec and GPR are the files of ``env_id``'s version (:meth:`FirstThrow.on`)."""
        return first.on(env_id)

    def initial(
        self, env: Env, first: FirstThrow, target: Any, preimage: np.ndarray | None = None
    ) -> np.ndarray:
        """The point of ``first``'s throw in this space, clipped to its box: where a search
        starts. ``preimage``: a throw whose point decodes to theta_0 exactly (an AE is not
        idempotent: encode(theta_0) decodes to a slightly different throw)."""
        theta = first.theta(target) if preimage is None else preimage
        x = self.to_space(env, theta, _rows(target))[0]
        box = _box(env)
        return np.clip(x, box.low, box.high)

    def exploration_scale(self, env: Env, data: str = "D_AE") -> np.ndarray:
        """Per-dimension std of database ``data``'s throws (the file of ``env``'s version) in this
        space's coordinates (never below ``SCALE_FLOOR`` of the box width)."""
        theta, q = _database(data, _env_version(env))
        spread = self.to_space(env, theta, q).std(axis=0)
        box = _box(env)
        width = (box.high - box.low).astype(float)
        return np.maximum(spread, SCALE_FLOOR * width)


class CDMPSpace(ActionSpace):
    """The throwing env's own action space: every CDMP space coordinate is its own."""

    name = "cdmp"
    summary = "the 76 CDMP parameters"

    def build(self, env_id, codec, first, **env_kwargs):
        """``gym.make(env_id)``: the CDMP env itself (``codec`` and ``first`` are not used)."""
        return gym.make(env_id, **env_kwargs)

    def build_vector(self, env_id, codec, first, num_envs, **env_kwargs):
        """The CDMP env's batched vector env (``vector_entry_point``) of ``num_envs`` throws per step."""
        return gym.make_vec(env_id, num_envs=num_envs, vectorization_mode="vector_entry_point", **env_kwargs)

    def to_space(self, env, theta, q=None):
        """``theta`` as rows (n, 76): the actions are the CDMP parameters."""
        return _rows(theta)

    def to_cdmp(self, env, actions, q=None):
        """``actions`` as rows (n, 76): the actions are the CDMP parameters."""
        return _rows(actions)


class _WrapperSpace(ActionSpace):
    """A space made by one action wrapper around the CDMP env."""

    def cdmp_env(self, env: gym.Env) -> gym.Env:
        assert isinstance(env, gym.Wrapper)
        return env.env


class _CodecSpace(_WrapperSpace):
    """A space whose actions a codec decodes into throws (``env.codec``)."""

    def to_space(self, env, theta, q=None):
        return np.atleast_2d(env.codec.encode(_rows(theta)))

    def to_cdmp(self, env, actions, q=None):
        return np.atleast_2d(env.codec.decode(_rows(actions)))


class WhitenedSpace(_CodecSpace):
    """The full CDMP space in D_AE's whitened coordinates, ``theta = mean + std * (A u)`` (``cdmp_cov``)."""

    name = "cdmp_cov"
    summary = "the CDMP space in the whitened coordinates of D_AE (theta = m + A u)"

    def build(self, env_id, codec, first, **env_kwargs):
        """The whitened env (``make_whitened_env``) on base env ``env_id``."""
        return envs().make_whitened_env(base=env_id, **env_kwargs)

    def build_vector(self, env_id, codec, first, num_envs, **env_kwargs):
        """The whitened env's batched vector env of ``num_envs`` throws per step."""
        return envs().make_whitened_vector_env(num_envs, base=env_id, **env_kwargs)


class LatentSpace(_CodecSpace):
    """A codec's latent space (the AE by default)."""

    name = "latent"
    summary = "the AE latent space (L = 4; AE_g on the reality-gap env)"
    takes_codec = True

    def codec(self, env_id: str, codec: str | None) -> str:
        """The codec's name: ``codec`` if given, else ``AE_g`` on the reality-gap env, ``AE_s`` otherwise."""
        return codec or ("AE_g" if env_id == GAP_ENV else "AE_s")

    def build(self, env_id, codec, first, **env_kwargs):
        """The latent env of :meth:`codec`'s codec (``make_latent_env``) on base env ``env_id``."""
        return envs().make_latent_env(self.codec(env_id, codec), base=env_id, **env_kwargs)

    def build_vector(self, env_id, codec, first, num_envs, **env_kwargs):
        """The latent env's batched vector env of ``num_envs`` throws per step."""
        return envs().make_latent_vector_env(num_envs, self.codec(env_id, codec), base=env_id, **env_kwargs)


class PCASpace(LatentSpace):
    """The latent space of the PCA codec (``PCA_s`` by default): the linear baseline of ``latent``."""

    name = "pca"
    summary = "the PCA latent space (L = 4)"

    def codec(self, env_id: str, codec: str | None) -> str:
        """The codec's name: ``codec`` if given, else ``PCA_s``."""
        return codec or "PCA_s"


class ResidualSpace(_WrapperSpace):
    """Corrections to the GPR throw for the observed target (in CDMP or a codec's coordinates)."""

    name = "residual"
    summary = "a residual on the GPR throw for the target"
    takes_codec = True
    takes_gpr = True
    starts_at_zero = True

    def start(self, first: FirstThrow, env_id: str = DEFAULT_ENV, gpr: str | None = None) -> FirstThrow:
        """The zero residual: the base GPR's throw for the target, whatever ``first`` is (the
        space is defined around it; its zero is the same point at every target)."""
        return FirstThrow("gpr", gpr=gpr or own_gpr(env_id)).on(env_id)

    def build(self, env_id, codec, first, gpr=None, **env_kwargs):
        """The residual env on ``env_id``: ``gpr`` (default: the env's own GPR), ``codec`` optional."""
        return envs().make_residual_env(gpr or own_gpr(env_id), codec=codec, base=env_id, **env_kwargs)

    def build_vector(self, env_id, codec, first, num_envs, gpr=None, **env_kwargs):
        """The residual env's batched vector env of ``num_envs`` throws per step."""
        gpr = gpr or own_gpr(env_id)
        return envs().make_residual_vector_env(num_envs, gpr, codec=codec, base=env_id, **env_kwargs)

    def _base(self, env: Any, q: Any) -> np.ndarray:
        if q is None:
            raise ValueError("the residual space needs the targets q of the throws")
        return np.atleast_2d(env.gpr.predict(np.atleast_2d(q)))

    def to_space(self, env, theta, q=None):
        """Residuals (n, dim) of throws ``theta`` on the GPR throws at targets ``q``, over the env's scale.

        In a codec's coordinates when the env has a codec. Raises ``ValueError`` without ``q``."""
        theta, base = _rows(theta), self._base(env, q)
        if env.codec is None:
            return (theta - base) / env.scale
        return (np.atleast_2d(env.codec.encode(theta)) - np.atleast_2d(env.codec.encode(base))) / env.scale

    def to_cdmp(self, env, actions, q=None):
        """The throws (n, 76) of residuals ``actions`` on the GPR throws at targets ``q``.

        Raises ``ValueError`` without ``q``."""
        a, base = _rows(actions), self._base(env, q)
        if env.codec is None:
            return base + env.scale * a
        z0 = np.atleast_2d(env.codec.encode(base))
        return base + (
            np.atleast_2d(env.codec.decode(z0 + env.scale * a)) - np.atleast_2d(env.codec.decode(z0))
        )


class FixedTauSpace(_WrapperSpace):
    """The CDMP weights with tau held at the first throw's (the default throw's without one)."""

    name = "tau-fixed"
    summary = "the 75 CDMP weights, tau held at the first throw's"

    def _tau(self, first: np.ndarray | None) -> float:
        return float((default_theta() if first is None else first)[DEFAULT_LAYOUT.tau])

    def build(self, env_id, codec, first, **env_kwargs):
        """The CDMP env with tau held at ``first``'s (the default throw's without one)."""
        return wrappers().FixedTauWrapper(gym.make(env_id, **env_kwargs), self._tau(first))

    def build_vector(self, env_id, codec, first, num_envs, **env_kwargs):
        """The tau-fixed batched vector env of ``num_envs`` throws per step."""
        base = REGISTRY["cdmp"].build_vector(env_id, codec, first, num_envs, **env_kwargs)
        return wrappers().FixedTauVectorWrapper(base, self._tau(first))

    def to_space(self, env, theta, q=None):
        """The 75 weights of throws ``theta`` (n, 75): tau dropped."""
        return _rows(theta)[:, env.keep]

    def to_cdmp(self, env, actions, q=None):
        """The throws (n, 76) of weights ``actions``, with the env's held tau."""
        a = _rows(actions)
        theta = np.empty((len(a), len(env.keep)))
        theta[:, env.keep], theta[:, env.tau_index] = a, env.tau
        return theta


class StepSpace(ActionSpace):
    """A step-based twin: 7 joint-reference changes per 20 ms step (SB3 agents only)."""

    name = "joint"
    summary = "step-based joint control (SB3 agents only)"
    step_based = True
    twins: ClassVar[dict[str, str]] = JOINT_IDS

    def _twin(self, env_id: str) -> str:
        if env_id not in self.twins:
            raise ValueError(f"the {self.name} space has twins of {sorted(self.twins)} only, not {env_id!r}")
        return self.twins[env_id]

    def build(self, env_id, codec, first, **env_kwargs):
        """The step-based twin of ``env_id``; ``ValueError`` for an env without one."""
        return gym.make(self._twin(env_id), **env_kwargs)

    def build_vector(self, env_id, codec, first, num_envs, **env_kwargs):
        """The step-based twin's batched vector env of ``num_envs`` episodes at once."""
        twin = self._twin(env_id)
        return gym.make_vec(twin, num_envs=num_envs, vectorization_mode="vector_entry_point", **env_kwargs)

    def to_space(self, env, theta, q=None):
        """Raises ``ValueError``: a step-based space has no point per CDMP throw (``to_cdmp`` too)."""
        raise ValueError(
            f"the {self.name} space is step-based: episodic agents have no throw to start from there"
        )

    to_cdmp = to_space


class JointResidualSpace(StepSpace):
    """A step-based twin that corrects the default throw's joint references per step (SB3 agents only)."""

    name = "joint_residual"
    summary = "step-based corrections to the default throw's joint references (SB3 agents only)"
    twins = JOINT_RESIDUAL_IDS


REGISTRY: dict[str, ActionSpace] = {}
"""Every action space by name, in the order of the help."""


def register_space(space: ActionSpace, replace: bool = False) -> ActionSpace:
    """Make ``space`` available under ``space.name`` to :func:`get_space`, ``talos-throw learn
    --space`` and the experiments' ``spaces``."""
    if not isinstance(space, ActionSpace):
        raise ValueError(f"a space must be an ActionSpace, got {space!r}")
    if not space.name or any(c in space.name for c in ", "):
        raise ValueError(
            f"space name must be a non-empty string without commas or spaces, got {space.name!r}"
        )
    if space.name in REGISTRY and not replace:
        raise ValueError(f"space {space.name!r} is already registered (pass replace=True to override)")
    REGISTRY[space.name] = space
    return space


def unregister_space(name: str) -> None:
    """Remove a registered space (tests register toy spaces)."""
    REGISTRY.pop(name, None)


def registered() -> dict[str, ActionSpace]:
    """The spaces registered in this process, which a worker process does not know: the sweeps
    send them with every cell and :func:`install` them there (as ``agents.registered``)."""
    return {n: s for n, s in REGISTRY.items() if _BUILTIN.get(n) is not s}


def install(spaces: dict[str, ActionSpace]) -> None:
    """Register ``spaces`` (from :func:`registered` in another process), replacing any same name."""
    REGISTRY.update(spaces)


for _space in (
    CDMPSpace(),
    WhitenedSpace(),
    LatentSpace(),
    PCASpace(),
    ResidualSpace(),
    FixedTauSpace(),
    StepSpace(),
    JointResidualSpace(),
):
    register_space(_space)
_BUILTIN = dict(REGISTRY)

SPACES = ("cdmp", "cdmp_cov", "latent", "pca", "residual")
"""The one-step spaces the agents are compared in by default (``bench agents-x-spaces``)."""
STEP_SPACES = ("joint", "joint_residual")
"""The built-in step-based spaces."""


def get_space(name: str) -> ActionSpace:
    """The registered :class:`ActionSpace` called ``name``; ``ValueError`` naming the known ones otherwise."""
    if name not in REGISTRY:
        raise ValueError(f"unknown action space {name!r}; choose one of {tuple(REGISTRY)}")
    return REGISTRY[name]


def is_step_based(name: str) -> bool:
    """Whether space ``name`` is step-based (one throw is many steps: SB3 agents only)."""
    return get_space(name).step_based


def make_space(
    space: str,
    env_id: str = DEFAULT_ENV,
    codec: str | None = None,
    num_envs: int | None = None,
    **env_kwargs: Any,
) -> Env:
    """The env in action space ``space`` (``get_space(space).make``; see :data:`REGISTRY`):
    ``cdmp`` (76 parameters), ``cdmp_cov`` (the same 76-D space in the whitened coordinates of
    D_AE: ``theta = m + A u``, ``A`` the Cholesky factor of its regularised covariance),
    ``latent`` (AE, L = 4), ``pca`` (PCA, L = 4), ``residual`` (on the GPR throw, CDMP
    coordinates), ``tau-fixed`` (the weights, tau held), ``joint`` (the step-based twin: 7
    joint-reference changes per 20 ms step) or ``joint_residual`` (the step-based twin
    correcting the default throw's joint references). On the reality-gap env the latent space
    is ``AE_g`` and the residual uses the GPR of the "real" throws. With ``num_envs``: the
    batched vector env of that space (``vector_entry_point``)."""
    return get_space(space).make(env_id, codec, num_envs, **env_kwargs)


def _legacy_space(env: Env) -> tuple[ActionSpace, Any]:
    """For the deprecated env-only helpers: the space of the action wrapper inside ``env`` and
    that wrapper (``env`` itself for the CDMP space)."""
    from throwing_env.joint_env import TalosThrowJointEnv

    w = wrappers()
    if isinstance(env.unwrapped, TalosThrowJointEnv):
        return REGISTRY["joint"], env
    kinds = {
        "latent": (w.LatentActionWrapper, w.LatentVectorWrapper),
        "residual": (w.ResidualActionWrapper, w.ResidualVectorWrapper),
        "tau-fixed": (w.FixedTauWrapper, w.FixedTauVectorWrapper),
    }
    inner: Any = env
    while isinstance(inner, gym.Wrapper | gym.vector.VectorWrapper):
        for name, classes in kinds.items():
            if isinstance(inner, classes):
                return REGISTRY[name], inner
        inner = inner.env
    return REGISTRY["cdmp"], env


def initial_action(env: Env, target: Any, init: str = "gpr", env_id: str = DEFAULT_ENV) -> np.ndarray:
    """Deprecated: use ``get_space(name).initial(env, FirstThrow(...), target)`` (clipped to the
    box) or ``get_space(name).to_space(env, theta_0, [target])[0]``. The GPR throw for
    ``target`` (``init="gpr"``) or the default throw, in ``env``'s action coordinates; zero for
    the residual space (which is the GPR throw)."""
    warnings.warn(
        "initial_action is deprecated: use get_space(name).initial(env, FirstThrow(...), target)",
        DeprecationWarning,
        stacklevel=2,
    )
    if init not in ("gpr", "default"):
        raise ValueError(f"init must be 'gpr' or 'default', got {init!r}")
    space, inner = _legacy_space(env)
    if space.name == "residual":
        return np.zeros(_box(env).shape)
    gpr = FirstThrow("gpr", gpr=own_gpr(env_id)).on(env_id)
    theta = gpr.theta(target) if init == "gpr" else default_theta()
    return space.to_space(inner, theta, [target])[0]


def exploration_scale(env: Env, data: str = "D_AE") -> np.ndarray:
    """Deprecated: use ``get_space(name).exploration_scale(env, data)``."""
    warnings.warn(
        "exploration_scale(env) is deprecated: use get_space(name).exploration_scale(env, data)",
        DeprecationWarning,
        stacklevel=2,
    )
    space, inner = _legacy_space(env)
    return space.exploration_scale(inner, data)
