"""Sweeps: a list of cell configs, one pure function per cell, results cached per cell.

Every cell is a JSON-able dict or a frozen dataclass with ``as_dict()`` (``benchmarks.protocol.Run``),
handed to the cell function as it is; its result is written atomically to
``out/cells/<experiment>-<hash>.json``, so a rerun skips finished cells and an interrupted
sweep resumes. ``backend="local"`` runs the remaining cells on the local cores with joblib;
``backend="ray"`` runs the same cells as Ray tasks on whatever cluster ``ray.init`` connects
to (``RAY_ADDRESS``, or a local one), without any change to the experiment. Agents and action
spaces registered in the calling process (:func:`agents.register`,
:func:`benchmarks.spaces.register_space`) travel with every cell to the workers.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Callable, Hashable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

from joblib import Parallel, delayed

import agents
from benchmarks import spaces
from throwing_env.io import hold_folder, write_json_atomic

K = TypeVar("K", bound=Hashable)

BACKENDS = ("local", "ray")
Cell = Any
"""A dict, or an object whose ``as_dict()`` is its JSON form."""
Progress = Callable[[int], None]


def as_json(cell: Cell) -> dict[str, Any]:
    """The cell's JSON form (what its key hashes and its file stores)."""
    return cell.as_dict() if hasattr(cell, "as_dict") else cell


def cell_key(experiment: str, cell: Cell) -> str:
    """The cell's cache key: ``"<experiment>-"`` and 16 hex digits of the SHA-256 of its sorted JSON.

    Equal cells get equal keys in every process, so a resumed sweep finds its finished cells."""
    text = json.dumps(as_json(cell), sort_keys=True, default=str)
    return f"{experiment}-{hashlib.sha256(text.encode()).hexdigest()[:16]}"


class _WithRegistered:
    """``fn`` that first installs the agents and action spaces registered in the calling
    process: a worker process (joblib's loky, Ray) only knows the built-in and installed ones.
    Pickled with each task (by cloudpickle, so classes defined in ``__main__`` travel by value)."""

    def __init__(self, fn: Callable[[Cell], dict[str, Any]]) -> None:
        self.fn, self.agents, self.spaces = fn, agents.registered(), spaces.registered()

    def __call__(self, cell: Cell) -> dict[str, Any]:
        if self.agents:
            agents.install(self.agents)
        if self.spaces:
            spaces.install(self.spaces)
        return self.fn(cell)


def _call(task: Callable[[Cell], dict[str, Any]], cell: Cell) -> dict[str, Any]:
    return task(cell)


def run_sweep(
    experiment: str,
    cells: Sequence[Cell],
    fn: Callable[[Cell], dict[str, Any]],
    out: str | os.PathLike,
    backend: str = "local",
    workers: int | None = None,
    progress: Progress | None = None,
) -> list[dict[str, Any]]:
    """Results of ``fn(cell)`` for every cell, in order; finished cells are read back from ``out``.
    The sweep holds ``out`` (:func:`throwing_env.io.hold_folder`): a second process sweeping into
    it meanwhile gets :class:`~throwing_env.io.FolderInUse`."""
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    with hold_folder(out):
        return _sweep(experiment, cells, fn, out, backend, workers, progress)


def _sweep(experiment, cells, fn, out, backend, workers, progress) -> list[dict[str, Any]]:
    folder = Path(out) / "cells"
    folder.mkdir(parents=True, exist_ok=True)
    paths = [folder / f"{cell_key(experiment, cell)}.json" for cell in cells]
    results: list[dict[str, Any] | None] = [None] * len(cells)
    todo = []
    for i, path in enumerate(paths):
        if path.exists():
            try:
                stored = json.loads(path.read_text())
                if stored.get("cell") == json.loads(json.dumps(as_json(cells[i]), default=str)):
                    results[i] = stored["result"]
                    if progress:
                        progress(1)
                    continue
            except (json.JSONDecodeError, KeyError):
                pass  # a damaged cell file is simply recomputed
        todo.append(i)

    def finish(i: int, result: dict[str, Any]) -> None:
        write_json_atomic(paths[i], {"cell": as_json(cells[i]), "result": result})
        results[i] = result
        if progress:
            progress(1)

    task: Callable[[Cell], dict[str, Any]] = _WithRegistered(fn)
    if backend == "ray":
        import ray  # an optional extra (``.[ray]``)

        if not ray.is_initialized():
            ray.init(address=os.environ.get("RAY_ADDRESS"), ignore_reinit_error=True, log_to_driver=False)
        remote, shared = ray.remote(_call), ray.put(task)  # one copy of the task for every cell
        pending = {remote.remote(shared, cells[i]): i for i in todo}
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            i = pending.pop(done[0])
            finish(i, ray.get(done[0]))
    elif workers is None or workers > 1:
        parallel = Parallel(n_jobs=workers or -1, return_as="generator")
        for i, result in zip(todo, parallel(delayed(task)(cells[i]) for i in todo), strict=True):
            finish(i, result)
    else:
        for i in todo:
            finish(i, fn(cells[i]))
    computed = [r for r in results if r is not None]
    assert len(computed) == len(cells)  # every cell was loaded or computed
    return computed


@dataclass(frozen=True)
class SweepRunner:
    """Where and how an experiment's sweeps run: every :func:`run_sweep` of one experiment run
    shares its output folder, backend, workers and progress bar."""

    out: Path
    """The results folder (cells are cached in ``out/cells``)."""
    backend: str = "local"
    """``local`` (joblib) or ``ray``."""
    workers: int | None = None
    """Parallel cells on the local backend (None: every core; 1: in this process)."""
    progress: Progress | None = None
    """Called with 1 per finished evaluation cell (those the experiment's ``cells`` lists)."""

    def run(
        self,
        experiment: str,
        cells: Sequence[Cell],
        fn: Callable[[Cell], dict[str, Any]],
        counted: bool = False,
    ) -> list[dict[str, Any]]:
        """:func:`run_sweep` of ``cells``; ``counted``: its cells advance the progress bar."""
        progress = self.progress if counted else None
        return run_sweep(experiment, cells, fn, self.out, self.backend, self.workers, progress)

    def run_groups(
        self,
        experiment: str,
        groups: Mapping[K, Sequence[Cell]],
        fn: Callable[[Cell], dict[str, Any]],
        counted: bool = False,
    ) -> dict[K, list[dict[str, Any]]]:
        """:meth:`run` of every group's cells in one sweep (so they run in parallel), the results
        given back by group, in each group's order."""
        results = iter(self.run(experiment, [c for cells in groups.values() for c in cells], fn, counted))
        return {key: [next(results) for _ in cells] for key, cells in groups.items()}
