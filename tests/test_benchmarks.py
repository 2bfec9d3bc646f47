"""Sweeps (cache, resume, backends) and every experiment's quick mode."""

import json
import os
import shutil
import subprocess

import pytest

from benchmarks.experiments import EXPERIMENTS
from benchmarks.sweep import run_sweep


def square(cell):
    return {"value": cell["x"] ** 2, "pid": os.getpid()}


def test_sweep_caches_and_resumes(tmp_path):
    cells = [{"x": i} for i in range(5)]
    first = run_sweep("toy", cells, square, tmp_path, workers=1)
    assert [r["value"] for r in first] == [0, 1, 4, 9, 16]
    files = sorted((tmp_path / "cells").glob("toy-*.json"))
    assert len(files) == 5
    # A rerun reads every cell back instead of computing it.
    calls = []
    again = run_sweep("toy", cells, lambda c: calls.append(c) or square(c), tmp_path, workers=1)
    assert again == first and calls == []
    # A damaged cell file and a new cell are computed; the rest are kept.
    files[0].write_text("{ not json")
    more = run_sweep("toy", cells + [{"x": 7}], lambda c: calls.append(c) or square(c), tmp_path, workers=1)
    assert [r["value"] for r in more] == [0, 1, 4, 9, 16, 49]
    assert len(calls) == 2


def test_sweep_local_backend_in_parallel(tmp_path):
    results = run_sweep("par", [{"x": i} for i in range(6)], square, tmp_path, workers=2)
    assert [r["value"] for r in results] == [i * i for i in range(6)]
    with pytest.raises(ValueError, match="backend"):
        run_sweep("par", [], square, tmp_path, backend="slurm")


KEYS = {
    "latent-vs-cdmp": {"iterations_latent", "iterations_cdmp", "anova_p"},
    "sim-vs-generalised": {"iterations_ae_s", "iterations_ae_g", "anova_p"},
    "agents-x-spaces": {"table"},
    "ae-grid": {"MSE_pos_m", "MSE_phi_rad", "MSE_theta", "plateau"},
    "throughput": {"env", "database_build_s", "codec_training_s_per_network"},
}


@pytest.mark.parametrize("name", sorted(EXPERIMENTS))
def test_quick_experiments_write_results(name, tmp_path):
    from benchmarks.cli import main

    assert main(["bench", name, "--quick", "--out", str(tmp_path), "--workers", "2"]) == 0
    stem = name if name != "throughput" else "throughput"
    summary = json.loads((tmp_path / f"{stem}.json").read_text())
    assert KEYS[name] <= set(summary)
    if name != "throughput":
        assert (tmp_path / f"{name}.csv").exists()
    if name in ("latent-vs-cdmp", "sim-vs-generalised", "ae-grid"):
        assert (tmp_path / f"{name}.png").stat().st_size > 1000
    if name == "agents-x-spaces":  # the step-based joint column, for the SB3 agents only
        assert "joint" in summary["table"]["ppo"] and "joint" not in summary["table"]["power"]
    if name == "latent-vs-cdmp":
        assert len(summary["iterations_latent"]) == len(summary["iterations_cdmp"]) == 4


@pytest.mark.slow
def test_ray_backend_against_a_local_head(tmp_path, monkeypatch):
    # A throwaway head on loopback only: no token authentication (recent Ray asks for one);
    # set before Ray is imported, which reads it then.
    monkeypatch.setenv("RAY_AUTH_MODE", "disabled")
    pytest.importorskip("ray")
    ray_cli = shutil.which("ray")
    if ray_cli is None:
        pytest.skip("ray command not found")
    port = "6391"
    env = dict(os.environ)
    subprocess.run(
        [
            ray_cli,
            "start",
            "--head",
            "--node-ip-address=127.0.0.1",
            f"--port={port}",
            "--include-dashboard=false",
            "--num-cpus=2",
            "--disable-usage-stats",
        ],
        check=True,
        capture_output=True,
        env=env,
    )
    try:
        monkeypatch.setenv("RAY_ADDRESS", f"127.0.0.1:{port}")
        from benchmarks.experiments import latent_vs_cdmp as exp

        cells = [dict(c, budget=3) for c in exp.cells(exp.Config.quick())[::3]]  # real cells, short runs
        remote = run_sweep(exp.NAME, cells, exp.run_cell, tmp_path / "ray", backend="ray")
        local = run_sweep(exp.NAME, cells, exp.run_cell, tmp_path / "local", workers=1)
        assert remote == local and len(remote) == len(cells)  # the same sweep, the same results
    finally:
        import ray

        ray.shutdown()
        subprocess.run([ray_cli, "stop", "--force"], capture_output=True, env=env)
