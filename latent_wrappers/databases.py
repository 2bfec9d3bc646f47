"""The paper's four throw databases (section 3.3), their storage and how they are built.

- ``D_AE``: 800 simulated throws of four demonstrated swing styles
  (:mod:`latent_wrappers.generator`) on the nominal env with their landing points (eq. 8);
- ``D_s`` ("simulated"): the GPR trained on ``D_AE`` (one GP per style, the style picked by
  the target) evaluated at a 25 x 25 grid over the target area (eq. 9-10);
- ``D_r`` ("real"): 25 throws spread over the area, executed on the reality-gap env that
  stands in for the real robot, with their measured landing points (eq. 11);
- ``D_g`` ("generalised"): the GPR trained on ``D_r`` evaluated at the same 625 targets
  (eq. 12-13).

Each physics version has its own set (:data:`VERSIONS`): the package ships the newest
(:data:`LATEST`, built on ``throwing/TalosThrow-v3`` and its reality gap) in ``data/`` and
keeps the ``-v2`` ids' set in ``data/v2/`` (:func:`data_dir`).

Each is a :class:`ThrowDatabase` of ``(theta, q)`` pairs (and each throw's style label)
stored in the format of :mod:`latent_wrappers.storage`. Executed builds checkpoint after
every batch of throws and resume from the checkpoint, redoing no finished throw.
"""

from __future__ import annotations

import contextlib
import dataclasses
import importlib.resources
import os
import warnings
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from latent_wrappers import storage
from latent_wrappers.generator import STYLES, ThrowStyles
from latent_wrappers.gpr import ThrowGPR
from throwing_env.env import TARGET_AREA
from throwing_env.physics import NOMINAL, NOMINAL_V3, REALITY_GAP, REALITY_GAP_V3, PhysicsParams

DATABASES = ("D_AE", "D_s", "D_r", "D_g")
GPRS = {"D_s": "gpr_ae", "D_g": "gpr_real"}  # database made by a GPR -> that GPR's file name
#: The three targets the paper's real-robot RL runs start from (section 4.2, Figure 4).
RL_QUERIES = np.array([[1.2, 0.4], [1.45, 0.75], [1.75, 0.5]])


@dataclass(frozen=True)
class DataVersion:
    """The envs a version's databases are executed on."""

    nominal_id: str
    """The nominal env's id (D_AE, and the codecs' decoded throws)."""
    nominal: PhysicsParams
    """Its physics."""
    gap_id: str
    """The reality-gap env's id (D_r)."""
    gap: PhysicsParams
    """Its physics."""


#: Physics version -> the envs its databases, GPRs and codecs were built on.
VERSIONS = {
    "v2": DataVersion("throwing/TalosThrow-v2", NOMINAL, "throwing/TalosThrowRealityGap-v2", REALITY_GAP),
    "v3": DataVersion(
        "throwing/TalosThrow-v3", NOMINAL_V3, "throwing/TalosThrowRealityGap-v3", REALITY_GAP_V3
    ),
}
#: The version whose files are the default everywhere.
LATEST = "v3"
#: Env id -> the version whose files were built on it (each version's nominal and gap env).
ENV_VERSIONS = {i: v for v, envs in VERSIONS.items() for i in (envs.nominal_id, envs.gap_id)}


def check_version(version: str) -> DataVersion:
    """The envs of a physics version; an unknown version is a ``ValueError`` naming the known ones."""
    if version not in VERSIONS:
        raise ValueError(f"unknown data version {version!r}; choose one of {sorted(VERSIONS)}")
    return VERSIONS[version]


def version_of(env_id: str | None) -> str:
    """The data version of the env ``env_id``: the version whose nominal or reality-gap env it
    is (``throwing/TalosThrow-v2`` -> ``"v2"``), :data:`LATEST` for any other id or None (an env
    of one's own, a wrapper without a spec)."""
    return ENV_VERSIONS.get(env_id or "", LATEST)


def data_dir(version: str = LATEST) -> Path:
    """Folder of the databases, GPRs and codecs shipped for a physics version: the newest in
    ``data/``, older ones in ``data/<version>/``."""
    check_version(version)
    root = Path(str(importlib.resources.files("latent_wrappers") / "data"))
    return root if version == LATEST else root / version


@dataclass
class ThrowDatabase:
    """``(theta, q)`` pairs: throw parameters ``(n, 76)`` and targets or landing points ``(n, 2)``."""

    name: str
    theta: np.ndarray
    q: np.ndarray
    metadata: dict[str, Any] = field(default_factory=dict)
    style: np.ndarray | None = None
    """Swing style of each throw (index into :data:`~latent_wrappers.generator.STYLES`), or None."""

    def __post_init__(self) -> None:
        self.theta, self.q = np.asarray(self.theta, dtype=float), np.asarray(self.q, dtype=float)
        if self.theta.ndim != 2 or self.q.shape != (len(self.theta), 2):
            raise ValueError(
                f"database {self.name}: theta {self.theta.shape} and q {self.q.shape} do not pair up"
            )
        if self.style is not None:
            self.style = np.asarray(self.style, dtype=int)
            if self.style.shape != (len(self.theta),):
                raise ValueError(f"database {self.name}: style {self.style.shape} does not pair up")

    def __len__(self) -> int:
        return len(self.theta)

    def save(self, path: str | os.PathLike) -> Path:
        """Write the database to ``path`` (an ``.npz`` file, replaced atomically); returns the path.

        ``theta``, ``q`` and ``style`` (if set) are the arrays, ``name`` and ``metadata`` the
        metadata, with the layout (:mod:`latent_wrappers.storage`). Read it back with :meth:`load`."""
        arrays = {"theta": self.theta, "q": self.q}
        if self.style is not None:
            arrays["style"] = self.style.astype(float)
        return storage.save(path, "throw_database", arrays, {"name": self.name, **self.metadata})

    @classmethod
    def load(cls, path: str | os.PathLike) -> ThrowDatabase:
        """Read a database written by :meth:`save`.

        Raises ``FileNotFoundError`` if ``path`` does not exist, and ``ValueError`` if it is not a
        throw database, is damaged or of another format version, was made for another layout, or
        its ``theta`` does not have the layout's number of values per throw."""
        arrays, meta = storage.load(path, "throw_database")
        if not {"theta", "q"} <= set(arrays) <= {"theta", "q", "style"}:
            raise ValueError(f"{path} lacks theta or q arrays")
        size = meta["layout"]["size"]
        if arrays["theta"].ndim != 2 or arrays["theta"].shape[1] != size:
            raise ValueError(
                f"{path}: theta has shape {arrays['theta'].shape}, but its layout has {size} values per throw"
            )
        style = arrays.get("style")
        return cls(
            meta["name"], arrays["theta"], arrays["q"], meta, None if style is None else style.astype(int)
        )


def load_database(name: str, directory: str | os.PathLike | None = None) -> ThrowDatabase:
    """One of the paper's databases by name: ``"D_AE"``, ``"D_s"``, ``"D_r"`` or ``"D_g"``.

    Read from ``directory`` (default: the files shipped with the package, :func:`data_dir`)
    as ``<name>.npz``. Raises ``ValueError`` for another name, and as :meth:`ThrowDatabase.load`
    for a missing or damaged file."""
    if name not in DATABASES:
        raise ValueError(f"unknown database {name!r}; choose one of {DATABASES}")
    return ThrowDatabase.load(Path(directory or data_dir()) / f"{name}.npz")


def database_version(db: ThrowDatabase) -> str:
    """The physics version an executed database (D_AE, D_r) was built on, from its metadata
    (files that predate ``data_version`` name their env id)."""
    if "data_version" in db.metadata:
        return db.metadata["data_version"]
    env_id = db.metadata.get("env_id", "")
    if env_id in ENV_VERSIONS:
        return ENV_VERSIONS[env_id]
    raise ValueError(f"database {db.name} records no physics version (env id {env_id!r})")


def load_gpr(name: str, directory: str | os.PathLike | None = None) -> ThrowGPR:
    """``"gpr_ae"`` (trained on ``D_AE``) or ``"gpr_real"`` (trained on ``D_r``)."""
    if name not in GPRS.values():
        raise ValueError(f"unknown GPR {name!r}; choose one of {sorted(GPRS.values())}")
    return ThrowGPR.load(Path(directory or data_dir()) / f"{name}.npz")


@dataclass(frozen=True)
class BuildConfig:
    """Sizes and seeds of a database build (defaults: the paper's sizes)."""

    n_ae: int = 800
    """Throws in D_AE."""
    grid: int = 25
    """D_s and D_g hold the GPRs' throws for a grid x grid of targets."""
    real_grid: int = 5
    """D_r holds real_grid x real_grid throws."""
    seed: int = 0
    """Seeds the swing-style candidates and the reality gap's execution noise."""
    batch: int = 64
    """Throws executed between two checkpoints."""
    kernel: str = "rbf"
    """GPR kernel ("rbf" or "paper")."""
    styles: ThrowStyles = ThrowStyles()
    """How D_AE's candidate throws are drawn from the swing styles."""
    version: str = LATEST
    """Physics version (a key of :data:`VERSIONS`) whose envs execute the throws."""

    def __post_init__(self) -> None:
        check_version(self.version)


def _physics_meta(env_id: str, physics: PhysicsParams, version: str) -> dict[str, Any]:
    return {"env_id": env_id, "physics": physics.as_dict(), "data_version": version}


def execute_resumable(
    path: Path,
    candidates: Callable[[int, int], tuple[np.ndarray, np.ndarray, np.ndarray]],
    accept: Callable[[dict], bool],
    n_wanted: int,
    physics: PhysicsParams,
    config: BuildConfig,
    workers: int | None = None,
    progress: Callable[[int], None] | None = None,
    max_candidates: int | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
    """Execute candidates in batches until ``n_wanted`` are accepted, checkpointing to
    ``path`` (atomically) after each batch; an existing checkpoint of the same job resumes.

    ``candidates(start, stop)`` returns parameters, targets and style labels. Returns the
    accepted parameters, their landing points, their styles and ``{"tried", "valid"}`` counts.
    """
    from throwing_env.batch import throw_batch

    job = {"config": repr(config), "physics": physics.as_dict(), "n_wanted": n_wanted}
    theta, q, style, tried, valid = np.empty((0, 76)), np.empty((0, 2)), np.empty(0), 0, 0
    if path.exists():
        arrays, meta = storage.load(path, "checkpoint")
        if meta.get("job") != job or "style" not in arrays:
            raise ValueError(f"checkpoint {path} belongs to another build; delete it to start over")
        theta, q, style, tried, valid = (
            arrays["theta"],
            arrays["q"],
            arrays["style"],
            meta["tried"],
            meta["valid"],
        )
        if progress is not None:
            progress(len(theta))
    limit = max_candidates or 20 * n_wanted
    while len(theta) < n_wanted:
        if tried >= limit:
            raise RuntimeError(f"only {len(theta)} of {n_wanted} throws accepted after {tried} candidates")
        stop = tried + config.batch
        cand_theta, cand_target, cand_style = candidates(tried, stop)
        infos = throw_batch(
            cand_theta, cand_target, physics=physics, workers=workers, seed=config.seed, first_index=tried
        )
        ok = [i for i, info in enumerate(infos) if info["valid"] and accept(info)]
        valid += sum(info["valid"] for info in infos)
        ok = ok[: n_wanted - len(theta)]
        theta = np.vstack([theta, cand_theta[ok]])
        q = np.vstack([q, np.array([infos[i]["landing"] for i in ok]).reshape(-1, 2)])
        style = np.concatenate([style, np.asarray(cand_style, dtype=float)[ok]])
        tried = stop
        storage.save(
            path,
            "checkpoint",
            {"theta": theta, "q": q, "style": style},
            {"job": job, "tried": tried, "valid": valid},
        )
        if progress is not None:
            progress(len(ok))
    return theta, q, style.astype(int), {"tried": tried, "valid": valid}


def grid_targets(n: int) -> np.ndarray:
    """An n x n grid of targets strictly inside the area (cell centres), so the grid lies
    in between the edges and between D_AE's random targets."""
    d0, d1 = TARGET_AREA.distance
    h0, h1 = TARGET_AREA.height
    d = d0 + (np.arange(n) + 0.5) * (d1 - d0) / n
    h = h0 + (np.arange(n) + 0.5) * (h1 - h0) / n
    dd, hh = np.meshgrid(d, h, indexing="ij")
    return np.stack([dd.ravel(), hh.ravel()], axis=-1)


def build_ae(out: Path, config: BuildConfig, workers: int | None = None, progress=None) -> ThrowDatabase:
    """Build ``D_AE``: ``config.n_ae`` valid throws of the swing styles landing in the area's distance range.

    Candidates from :meth:`~latent_wrappers.generator.ThrowStyles.candidates` are thrown on the
    nominal ``TalosThrow-v2`` physics (``workers`` processes, ``progress`` called with the
    progress), checkpointing to ``out/D_AE.partial.npz`` so an interrupted build resumes. ``q``
    is each throw's landing point ``(distance, height)`` in m; the metadata records the seed,
    the styles and the yield. The database is returned, not written."""
    styles = config.styles

    def in_area(info: dict) -> bool:
        return TARGET_AREA.distance[0] <= info["landing"][0] <= TARGET_AREA.distance[1]

    theta, q, style, counts = execute_resumable(
        out / "D_AE.partial.npz",
        lambda a, b: styles.candidates(config.seed, a, b),
        in_area,
        config.n_ae,
        VERSIONS[config.version].nominal,
        config,
        workers,
        progress,
    )
    meta = {
        **_physics_meta(
            VERSIONS[config.version].nominal_id, VERSIONS[config.version].nominal, config.version
        ),
        "seed": config.seed,
        "styles": dataclasses.asdict(styles),
        "style_names": [s.name for s in STYLES],
        "style_counts": np.bincount(style, minlength=len(STYLES)).tolist(),
        "candidates_tried": counts["tried"],
        "candidates_valid": counts["valid"],
        "yield_in_area": config.n_ae / counts["tried"],
        "q_is": "landing point (distance, height) in m",
    }
    return ThrowDatabase("D_AE", theta, q, meta, style)


def generalise(source: ThrowDatabase, name: str, config: BuildConfig) -> tuple[ThrowGPR, ThrowDatabase]:
    """Train the GPR on ``source`` and evaluate it at the grid targets (D_s, D_g)."""
    gpr = ThrowGPR(kernel=config.kernel, seed=config.seed).fit(
        source.q, source.theta, source=source.name, style=source.style
    )
    targets = grid_targets(config.grid)
    meta = {
        "generalised_from": source.name,
        "data_version": config.version,
        "kernel": repr(gpr.kernel),
        "grid": config.grid,
        "q_is": "target (distance, height) in m; throws are GPR predictions, not executed",
    }
    style = gpr.predict_style(targets) if source.style is not None else None
    return gpr, ThrowDatabase(name, gpr.predict(targets), targets, meta, style)


def build_real(
    gpr_ae: ThrowGPR, out: Path, config: BuildConfig, workers: int | None = None, progress=None
) -> ThrowDatabase:
    """25 throws "programmed" in simulation (the D_AE GPR's throws for a jittered 5 x 5 grid)
    and executed on the reality-gap env; q is where they really landed."""
    base = grid_targets(config.real_grid)
    cell = (
        np.diff(TARGET_AREA.distance)[0] / config.real_grid,
        np.diff(TARGET_AREA.height)[0] / config.real_grid,
    )

    def candidates(start: int, stop: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        aims = []
        for i in range(start, stop):  # candidate i aims at grid cell i % 25, jittered inside it
            rng = np.random.default_rng([config.seed, 7, i])
            aims.append(base[i % len(base)] + rng.uniform(-0.3, 0.3, 2) * cell)
        targets = np.array(aims)
        return gpr_ae.predict(targets), targets, gpr_ae.predict_style(targets)

    theta, q, style, counts = execute_resumable(
        out / "D_r.partial.npz",
        candidates,
        lambda info: True,
        config.real_grid**2,
        VERSIONS[config.version].gap,
        dataclasses.replace(config, batch=config.real_grid**2),
        workers,
        progress,
    )
    meta = {
        **_physics_meta(VERSIONS[config.version].gap_id, VERSIONS[config.version].gap, config.version),
        "seed": config.seed,
        "candidates_tried": counts["tried"],
        "candidates_valid": counts["valid"],
        "q_is": "measured landing point (distance, height) in m",
    }
    return ThrowDatabase("D_r", theta, q, meta, style)


def build_all(
    out: str | os.PathLike,
    config: BuildConfig = BuildConfig(),
    only: str | None = None,
    workers: int | None = None,
    progress_factory=None,
) -> dict[str, ThrowDatabase]:
    """Build the four databases (and the two GPRs) into ``out``; ``only`` rebuilds one, using
    the others already in ``out`` (and warns about files made from the old one).

    Finished files of the same build (same ``config`` and physics, recorded in their metadata
    as ``build``) whose inputs were not rebuilt in this run are kept; partial builds resume."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if only is not None and only not in DATABASES:
        raise ValueError(f"unknown database {only!r}; choose one of {DATABASES}")
    wanted = DATABASES if only is None else (only,)
    built: dict[str, ThrowDatabase] = {}
    rebuilt: set[str] = set()

    @contextlib.contextmanager
    def bar(name: str, total: int) -> Iterator[Callable[[int], Any] | None]:
        """The ``update`` of ``name``'s progress bar (None without one), closed afterwards."""
        made = progress_factory(name, total) if progress_factory else None
        try:
            yield None if made is None else made.update
        finally:
            if made is not None:
                made.close()

    def finished(name: str) -> ThrowDatabase | None:
        """The file in ``out`` if this very build made it from inputs that are still current."""
        path = out / f"{name}.npz"
        if any(dep in rebuilt for dep in _DEPENDS[name]) or not path.exists():
            return None
        if name in GPRS and not (out / f"{GPRS[name]}.npz").exists():
            return None
        db = ThrowDatabase.load(path)
        return db if db.metadata.get("build") == _build_id(name, config) else None

    def get(name: str) -> ThrowDatabase:
        if name in built:
            return built[name]
        path = out / f"{name}.npz"
        reuse = finished(name) if only is None else None
        if reuse is None and name not in wanted and path.exists():
            reuse = ThrowDatabase.load(path)  # --only: the user's other files, as they are
        if reuse is not None:
            built[name] = reuse
            return reuse
        if name == "D_AE":
            with bar("D_AE", config.n_ae) as progress:
                db = build_ae(out, config, workers, progress)
        elif name == "D_s":
            gpr, db = generalise(get("D_AE"), "D_s", config)
            gpr.save(out / "gpr_ae.npz")
        elif name == "D_r":
            with bar("D_r", config.real_grid**2) as progress:
                db = build_real(
                    ThrowGPR.load(out / "gpr_ae.npz")
                    if (out / "gpr_ae.npz").exists()
                    else generalise(get("D_AE"), "D_s", config)[0],
                    out,
                    config,
                    workers,
                    progress,
                )
        else:
            gpr, db = generalise(get("D_r"), "D_g", config)
            gpr.save(out / "gpr_real.npz")
        db.metadata["build"] = _build_id(name, config)
        db.save(path)
        (out / f"{name}.partial.npz").unlink(missing_ok=True)
        built[name] = db
        rebuilt.add(name)
        return db

    for name in DATABASES:
        if name in wanted:
            get(name)
    if only is not None:
        changed = {only}
        for n in DATABASES:  # in build order, so this follows chains (D_AE -> D_r -> D_g)
            if changed & set(_DEPENDS[n]):
                changed.add(n)
        stale = [n for n in DATABASES if n in changed - {only} and (out / f"{n}.npz").exists()]
        if stale:
            warnings.warn(
                f"{only} was rebuilt; {', '.join(stale)} in {out} were made from the old {only} and are now "
                f"stale: rebuild them (--only {stale[0]}) or run the whole build",
                UserWarning,
                stacklevel=2,
            )
    return built


#: Which databases each one is made from (D_r's throws come from the GPR trained on D_AE).
_DEPENDS = {"D_AE": (), "D_s": ("D_AE",), "D_r": ("D_AE",), "D_g": ("D_r",)}


def _build_id(name: str, config: BuildConfig) -> dict[str, Any]:
    """What a finished file must have been built with to be reused."""
    version = VERSIONS[config.version]
    physics = version.gap if name == "D_r" else version.nominal
    return {"config": repr(config), "physics": physics.as_dict()}
