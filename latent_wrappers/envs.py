"""Factories behind the registered ids ``throwing/TalosThrowLatent-v3``,
``throwing/TalosThrowWhitened-v3`` and ``throwing/TalosThrowResidual-v3`` and their ``-v2``
versions (registered by ``import latent_wrappers``).

Each factory takes its ``base`` env id; the shipped codecs, GPRs and databases it uses are
those of the base's physics version (:data:`BASE_ENVS`, :func:`~latent_wrappers.databases.data_dir`),
so a ``-v2`` base gets the files built on v2 and a ``-v3`` base those built on v3.

Version history (of all three ids):

- v2: on ``throwing/TalosThrow-v2`` (or its reality gap) with the codecs, GPRs and databases
  built on v2 (``latent_wrappers/data/v2``).
- v3: on ``throwing/TalosThrow-v3`` (or its reality gap) with the codecs, GPRs and databases
  rebuilt on physics v3 (``latent_wrappers/data``).
"""

from __future__ import annotations

import functools
import os
from pathlib import Path

import gymnasium as gym

from latent_wrappers.codecs import AECodec, Codec, PCACodec, WhitenedCodec
from latent_wrappers.databases import ENV_VERSIONS, GPRS, LATEST, data_dir, load_database, load_gpr
from latent_wrappers.gpr import ThrowGPR
from latent_wrappers.wrappers import (
    LatentActionWrapper,
    LatentVectorWrapper,
    ResidualActionWrapper,
    ResidualVectorWrapper,
)

#: Shipped codecs: name -> (file, training database, kind).
SHIPPED_CODECS = {
    "AE_s": ("AE_s.npz", "D_s", "ae"),
    "AE_g": ("AE_g.npz", "D_g", "ae"),
    "PCA_s": ("PCA_s.npz", "D_s", "pca"),
}
#: Base env id -> the physics version of the shipped files used on it.
BASE_ENVS = ENV_VERSIONS
#: The default base: the newest nominal env.
DEFAULT_BASE = "throwing/TalosThrow-v3"


@functools.cache
def _trained(database: str, latent: int, kind: str, version: str) -> Codec:
    theta = load_database(database, data_dir(version)).theta
    return (
        AECodec.fit(theta, latent, source=database)
        if kind == "ae"
        else PCACodec.fit(theta, latent, source=database)
    )


def resolve_codec(
    codec: str | os.PathLike | Codec, latent: int | None = None, version: str = LATEST
) -> Codec:
    """A codec object from a shipped name (``AE_s``, ``AE_g``, ``PCA_s``, the file of the
    physics ``version``), a file or an object.

    A shipped name with another ``latent`` dimension than the shipped 4 is trained on its
    database on first use (seconds on a CPU; deterministic) and kept for the process."""
    if isinstance(codec, Codec):
        if latent is not None and latent != codec.latent_dim:
            raise ValueError(f"codec has L = {codec.latent_dim}, latent={latent} was asked for")
        return codec
    if str(codec) in SHIPPED_CODECS:
        file, database, kind = SHIPPED_CODECS[str(codec)]
        shipped = Codec.load(data_dir(version) / file)
        if latent is None or latent == shipped.latent_dim:
            return shipped
        return _trained(database, int(latent), kind, version)
    path = Path(codec)
    if path.is_dir():
        raise ValueError(
            f"codec {codec!r} is a directory; give a codec file or a shipped name {sorted(SHIPPED_CODECS)}"
        )
    if not path.is_file():
        raise ValueError(f"codec {codec!r} is neither a shipped codec {sorted(SHIPPED_CODECS)} nor a file")
    loaded = Codec.load(path)
    if latent is not None and latent != loaded.latent_dim:
        raise ValueError(f"codec file {path} has L = {loaded.latent_dim}, latent={latent} was asked for")
    return loaded


def resolve_gpr(gpr: str | os.PathLike | ThrowGPR, version: str = LATEST) -> ThrowGPR:
    """The GPR of an env's ``gpr=`` argument: a :class:`~latent_wrappers.gpr.ThrowGPR` as it is,
    a shipped GPR by name (``"gpr_ae"``, ``"gpr_real"``: the file of the physics ``version``),
    or the path of a saved GPR file.

    Raises ``ValueError`` if ``gpr`` is neither a shipped name nor an existing file."""
    if isinstance(gpr, ThrowGPR):
        return gpr
    if str(gpr) in GPRS.values():
        return load_gpr(str(gpr), data_dir(version))
    if not Path(gpr).is_file():
        raise ValueError(f"gpr {gpr!r} is neither a shipped GPR {sorted(GPRS.values())} nor a file")
    return ThrowGPR.load(gpr)


def _version(base: str) -> str:
    if base not in BASE_ENVS:
        raise ValueError(f"base env must be one of {sorted(BASE_ENVS)}, got {base!r}")
    return BASE_ENVS[base]


def _base(base: str, **env_kwargs) -> gym.Env:
    _version(base)
    return gym.make(base, **env_kwargs)


def _base_vector(base: str, num_envs: int, **env_kwargs) -> gym.vector.VectorEnv:
    _version(base)
    return gym.make_vec(base, num_envs=num_envs, vectorization_mode="vector_entry_point", **env_kwargs)


def make_latent_env(
    codec: str | os.PathLike | Codec = "AE_s",
    latent: int | None = None,
    base: str = DEFAULT_BASE,
    **env_kwargs,
) -> gym.Env:
    """``TalosThrowLatent-v3`` (``-v2`` on a ``-v2`` base): the throwing env with a codec's
    latent action space."""
    return LatentActionWrapper(_base(base, **env_kwargs), resolve_codec(codec, latent, _version(base)))


@functools.cache
def whitened_codec(database: str = "D_AE", version: str = LATEST) -> WhitenedCodec:
    """The whitening of a shipped database's throws (fitted on first use; deterministic)."""
    return WhitenedCodec.fit(load_database(database, data_dir(version)).theta, source=database)


def make_whitened_env(database: str = "D_AE", base: str = DEFAULT_BASE, **env_kwargs) -> gym.Env:
    """``TalosThrowWhitened-v3`` (``-v2`` on a ``-v2`` base): the full 76-D CDMP space in the
    whitened coordinates of a database's throws (``WhitenedCodec``): ``theta = mean + std *
    (A u)``; ``u = 0`` is the database's mean throw and a unit step is a step of its covariance."""
    return LatentActionWrapper(_base(base, **env_kwargs), whitened_codec(database, _version(base)))


def make_whitened_vector_env(
    num_envs: int, database: str = "D_AE", base: str = DEFAULT_BASE, **env_kwargs
) -> gym.vector.VectorEnv:
    """Batched ``TalosThrowWhitened-v3`` (``-v2`` on a ``-v2`` base)."""
    return LatentVectorWrapper(
        _base_vector(base, num_envs, **env_kwargs), whitened_codec(database, _version(base))
    )


def make_residual_env(
    gpr: str | os.PathLike | ThrowGPR = "gpr_ae",
    codec: str | os.PathLike | Codec | None = None,
    latent: int | None = None,
    scale=None,
    base: str = DEFAULT_BASE,
    **env_kwargs,
) -> gym.Env:
    """``TalosThrowResidual-v3`` (``-v2`` on a ``-v2`` base): a residual on the GPR throw for
    the observed target."""
    version = _version(base)
    resolved = None if codec is None else resolve_codec(codec, latent, version)
    return ResidualActionWrapper(_base(base, **env_kwargs), resolve_gpr(gpr, version), resolved, scale)


def make_latent_vector_env(
    num_envs: int,
    codec: str | os.PathLike | Codec = "AE_s",
    latent: int | None = None,
    base: str = DEFAULT_BASE,
    **env_kwargs,
) -> gym.vector.VectorEnv:
    """Batched ``TalosThrowLatent-v3`` (``-v2`` on a ``-v2`` base;
    ``gym.make_vec(..., vectorization_mode="vector_entry_point")``)."""
    return LatentVectorWrapper(
        _base_vector(base, num_envs, **env_kwargs), resolve_codec(codec, latent, _version(base))
    )


def make_residual_vector_env(
    num_envs: int,
    gpr: str | os.PathLike | ThrowGPR = "gpr_ae",
    codec: str | os.PathLike | Codec | None = None,
    latent: int | None = None,
    scale=None,
    base: str = DEFAULT_BASE,
    **env_kwargs,
) -> gym.vector.VectorEnv:
    """Batched ``TalosThrowResidual-v3`` (``-v2`` on a ``-v2`` base)."""
    version = _version(base)
    resolved = None if codec is None else resolve_codec(codec, latent, version)
    return ResidualVectorWrapper(
        _base_vector(base, num_envs, **env_kwargs), resolve_gpr(gpr, version), resolved, scale
    )
