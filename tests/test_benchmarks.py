"""Sweeps (cache, resume, backends) and every experiment's quick mode."""

import importlib
import json
import os
import shutil
import subprocess
from dataclasses import replace

import numpy as np
import pytest
from marks import GP_AT_BOUNDS

import agents
from benchmarks.experiments import EXPERIMENTS
from benchmarks.spaces import GAP_ENV
from benchmarks.sweep import run_sweep
from tests.golden import make_golden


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


def test_sweep_groups_come_back_by_group_from_one_sweep(tmp_path):
    """``SweepRunner.run_groups``: the groups' cells in one parallel sweep, each group's results
    in its own order (an empty group included)."""
    from benchmarks.sweep import SweepRunner

    counted = []
    runner = SweepRunner(tmp_path, "local", 2, counted.append)
    groups = {"b": [{"x": 3}, {"x": 1}], "a": [], "c": [{"x": 2}]}
    results = runner.run_groups("grp", groups, square, counted=True)
    assert list(results) == ["b", "a", "c"]
    assert {k: [r["value"] for r in rs] for k, rs in results.items()} == {"b": [9, 1], "a": [], "c": [4]}
    assert len(counted) == 3


PROTOCOL = (
    "anova_p",
    "mannwhitney_p",
    "iqm",
    "valid_fraction",
    "first_throw_error",
    "exploration_scale",
    "tuned",
)
KEYS = {
    "latent-vs-cdmp": {f"iterations_{s}" for s in ("cdmp", "cdmp_cov", "pca", "latent", "tau_fixed")}
    | {"ladder", "budget_curve", "paired", "wilcoxon_p", "flat_range", "heldout"}
    | set(PROTOCOL),
    "sim-vs-generalised": {"iterations_ae_s", "iterations_ae_g"} | set(PROTOCOL),
    "agents-x-spaces": {"table"},
    "step-vs-episodic": {"table", "throws_to_match_latent", "tuning_all_landed"},
    "ae-grid": {
        "MSE_pos_m",
        "MSE_phi_rad",
        "MSE_theta",
        "plateau",
        "tau_error_s",
        "landing_shift_median_m",
        "landing_shift_p90_m",
        "decoded_valid_fraction",
    },
    "throughput": {"env", "database_build_s", "codec_training_s_per_network"},
    "robustness": {"models", "table", "verdicts"},
}


def EXPERIMENTS_CONFIG(name):
    return importlib.import_module(EXPERIMENTS[name]).Config.quick()


@pytest.mark.parametrize(
    "name",
    # throughput times a tiny database build, whose GPs end at their bounds (tests/marks.py)
    [pytest.param(n, marks=GP_AT_BOUNDS) if n == "throughput" else n for n in sorted(EXPERIMENTS)],
)
def test_quick_experiments_write_results(name, tmp_path):
    from benchmarks.cli import main

    assert main(["bench", name, "--quick", "--out", str(tmp_path), "--workers", "2"]) == 0
    stem = name if name != "throughput" else "throughput"
    summary = json.loads((tmp_path / f"{stem}.json").read_text())
    assert KEYS[name] <= set(summary)
    # The golden summary (tests/golden), written with one worker: bit for bit with two.
    golden = json.loads(make_golden.EXPERIMENTS_FILE.read_text())[name]
    actual = sorted(summary) if name == "throughput" else make_golden.exact(make_golden.drop_timing(summary))
    d = make_golden.first_difference(golden, json.loads(json.dumps(actual)))
    assert d is None, f"differs from golden at {d}"
    module = importlib.import_module(EXPERIMENTS[name])
    if hasattr(module, "cells"):  # the CLI's progress total: every cell the run counts, once
        counted: list[int] = []  # rerun from the cells just written: cached cells count too
        module.run(module.Config.quick(), tmp_path, workers=1, progress=counted.append)
        assert len(counted) == len(module.cells(module.Config.quick())), "the progress bar's total is wrong"
    if name != "throughput":
        assert (tmp_path / f"{name}.csv").exists()
    else:  # both floors and the batch rounds, each measured in this one run
        env = summary["env"]
        keys = ("throughput_ratio", "throughput_ratio_replay", "planning_fraction", "batch_speedup")
        for key in (*keys, "physics_batch_speedup"):
            assert 0 < env[key] < 10, key
        assert env["replay_floor_throws_per_s"] > 0 and env["physics_floor_throws_per_s"] > 0
        lo, hi = env["batch_speedup_quartiles"]
        assert lo <= env["batch_speedup"] <= hi and env["batch_rounds"] >= 1
    if name in ("latent-vs-cdmp", "sim-vs-generalised", "ae-grid"):
        assert (tmp_path / f"{name}.png").stat().st_size > 1000
    if name == "latent-vs-cdmp":  # the ladder at a glance: ratios with CIs beside the budget curve
        assert (tmp_path / f"{name}-steps.png").stat().st_size > 1000
    if name in ("latent-vs-cdmp", "sim-vs-generalised"):  # rliable's views of every compared pair
        assert (tmp_path / f"{name}-profiles.png").stat().st_size > 1000
        for p in summary["paired"].values():
            poi = p["probability_of_improvement"]
            assert 0 <= poi["ci95"][0] <= poi["value"] <= poi["ci95"][1] <= 1
        spaces = (
            ("cdmp", "cdmp_cov", "pca", "latent", "tau_fixed")
            if name == "latent-vs-cdmp"
            else ("ae_s", "ae_g")
        )
        quick = EXPERIMENTS_CONFIG(name)
        for s in spaces:
            assert len(summary[f"iterations_{s}"]) == quick.n_targets * quick.n_seeds
            lo, hi = summary["iqm"][s]["ci95"]
            assert lo <= summary["iqm"][s]["value"] <= hi
            assert 0 <= summary["valid_fraction"][s] <= 1
            assert summary["tuned"][s]["n_trials"] == quick.tune_trials
            assert len(summary["tuned"][s]["sensitivity"]["value"]) == quick.tune_trials
        # the same first throw in every space: equal first-throw errors, run by run
        firsts = [summary["first_throw_errors"][s] for s in spaces]
        assert all(f == firsts[0] for f in firsts)
        assert (tmp_path / f"{name}-tuning.png").stat().st_size > 1000
        assert (tmp_path / "tuning.db").exists()
        for s in spaces:  # per-target means over seeds: the unit of the paired tests
            assert len(summary["target_means"][s]) == quick.n_targets
    if name == "latent-vs-cdmp":  # the ladder: adjacent rungs, each with its paired statistics
        quick = EXPERIMENTS_CONFIG(name)
        rungs = [(r["rung"], r["against"]) for r in summary["ladder"]]
        assert rungs == [("cdmp_cov", "cdmp"), ("pca", "cdmp_cov"), ("latent", "pca"), ("tau_fixed", "cdmp")]
        for r in summary["ladder"]:
            assert r["targets_better"] + r["targets_tied"] + r["targets_worse"] == quick.n_targets
            lo, hi = r["iqm_ratio_ci"]
            assert lo <= r["iqm_ratio"] <= hi
            assert r["wilcoxon_p"] is None or 0 < r["wilcoxon_p"] <= 1
        curve = summary["budget_curve"]
        assert curve["budgets"] == list(quick.curve_budgets)
        for s in spaces:  # more budget never hits less often
            assert np.all(np.diff(curve[s]["hit_fraction"]) >= 0)
        assert (tmp_path / f"{name}-budget.png").stat().st_size > 1000
        tuned = json.loads((tmp_path / "tuned-defaults.json").read_text())["entries"]
        assert {e["space"] for e in tuned} == {"cdmp", "cdmp_cov", "pca", "latent"}
        assert all(e["source"] == "bench latent-vs-cdmp" and e["flat"] in (True, False) for e in tuned)
        # Per rung: the flat range (or null) agreeing with its tuning, and where a step's rung is
        # flat, its verdict at both ends of the range and whether it holds across it.
        for s in spaces:
            t = summary["tuned"][s]
            assert summary["flat_range"][s] == t["flat_range"] and (t["flat"] is True) == bool(
                t["flat_range"]
            )
            assert len(t["sensitivity"]["ci95"]) == quick.tune_trials
        for r in summary["ladder"]:
            flat = bool(summary["flat_range"][r["rung"]] or summary["flat_range"][r["against"]])
            assert (r["at_flat_ends"] is not None) == flat == (r["holds_across_flat_range"] is not None)
            if flat:
                assert set(r["at_flat_ends"]) == {"low", "high"}
                verdicts = {e["verdict"] for e in r["at_flat_ends"].values()} | {r["verdict"]}
                assert r["holds_across_flat_range"] == (len(verdicts) == 1)
        # The held-out run: fresh targets, the shipped defaults, each step paired by target.
        held = summary["heldout"]
        assert held["n_targets"] == quick.heldout_targets and "stream 27" in held["targets"]
        assert [(r["rung"], r["against"]) for r in held["steps"]] == [
            ("cdmp_cov", "cdmp"),
            ("pca", "cdmp_cov"),
            ("latent", "pca"),
            ("latent", "cdmp"),
        ]
        for r in held["steps"]:
            lo, hi = r["iqm_ratio_ci"]
            assert lo <= r["iqm_ratio"] <= hi and r["verdict"] in ("faster", "slower", "undecided")
            assert r["targets_better"] + r["targets_tied"] + r["targets_worse"] == quick.heldout_targets
        # The ladder at both ends of a flat range (one given here: the quick tuning's two trials
        # are too few to find one), on the cached evaluation runs of the other rungs.
        from benchmarks.experiments import latent_vs_cdmp as exp
        from benchmarks.experiments.common import episodic_protocol
        from benchmarks.sweep import SweepRunner

        runner = SweepRunner(tmp_path, "local", 1)
        runs = episodic_protocol(exp.protocol(quick), runner)
        flat = {"ladder": [dict(r) for r in summary["ladder"]], "flat_range": dict(summary["flat_range"])}
        flat["flat_range"]["latent"] = [0.3, 3.0]
        exp._flat_ends(quick, runs, runner, flat)
        by_step = {(r["rung"], r["against"]): r for r in flat["ladder"]}
        assert by_step[("cdmp_cov", "cdmp")]["holds_across_flat_range"] is None  # no flat rung in it
        step = by_step[("latent", "pca")]
        assert set(step["at_flat_ends"]) == {"low", "high"}
        verdicts = {e["verdict"] for e in step["at_flat_ends"].values()} | {step["verdict"]}
        assert step["holds_across_flat_range"] == (len(verdicts) == 1)
        for end in step["at_flat_ends"].values():
            assert end["iqm_ratio_ci"][0] <= end["iqm_ratio"] <= end["iqm_ratio_ci"][1]
        from benchmarks.tuned_defaults import lookup

        shipped = lookup("power", "latent", quick.env).get("sigma")
        if shipped is not None:
            assert held["settings"]["latent"]["value"] == shipped["value"]
    if name == "robustness":  # per model and ladder step: the IQM ratio, its CI and a verdict
        from benchmarks.experiments.latent_vs_cdmp import LADDER
        from benchmarks.experiments.robustness import models

        steps = [f"{a}_vs_{b}" for a, b, _ in LADDER]
        assert list(summary["models"]) == list(models())
        assert [(r["model"], r["step"]) for r in summary["table"]] == [
            (m, s) for m in models() for s in steps
        ]
        for r in summary["table"]:
            lo, hi = r["iqm_ratio_ci"]
            assert lo <= r["iqm_ratio"] <= hi
            allowed = (
                {"nominal"}
                if r["model"] == "nominal"
                else {"holds", "flips", "not significant", "newly significant"}
            )
            assert r["verdict"] in allowed
        assert summary["models"]["friction_x2"]["physics"] == {"joint_frictionloss": 2.0}
        # The perturbed robot is another robot: the same first throw lands elsewhere.
        firsts = {m: summary["models"][m]["first_throw_error"]["cdmp"] for m in models()}
        assert len(set(firsts.values())) > 1
    if name == "agents-x-spaces":  # the step-based joint column, for the SB3 agents only
        assert "joint" in summary["table"]["ppo"] and "joint" not in summary["table"]["power"]
        quick = EXPERIMENTS_CONFIG(name)
        for agent in ("power", "cmaes"):  # each space against CDMP, targets as the unit
            paired = summary["table"][agent]["paired"]
            assert set(paired) == {f"{s}_vs_cdmp" for s in quick.spaces[1:]}
            for p in paired.values():
                assert p["targets_better"] + p["targets_tied"] + p["targets_worse"] == quick.n_targets
        views = ("paired", "performance_profile")  # rliable's, over the spaces of an agent
        ppo = {s: e for s, e in summary["table"]["ppo"].items() if s not in views}
        for entry in ppo.values():  # whether any tuning trial landed, stated
            assert entry["tuned"]["tuning_landed"] == (entry["tuned"]["score"] < 1e3)
            assert entry["tuned"]["n_trials"] == quick.sb3_tune_trials  # the same in every cell
        # SB3's initial noise is tuned with its learning rate on the one-step spaces only.
        for s, entry in ppo.items():
            if s in quick.sb3_spaces:
                assert entry["tuned"]["setting"] == "learning_rate" and "values" not in entry["tuned"]
            else:
                assert entry["tuned"]["settings"] == ["learning_rate", "exploration"]
        for figure in ("tuning", "sb3-tuning"):  # the episodic agents', and those across targets
            assert (tmp_path / f"{name}-{figure}.png").stat().st_size > 1000
        from benchmarks.experiments.common import sb3_settings

        tuned_file = json.loads((tmp_path / "tuned-defaults.json").read_text())["entries"]
        written = {(e["space"], e["setting"]) for e in tuned_file if e["agent"] == "ppo"}
        landed = [s for s, e in ppo.items() if e["tuned"]["tuning_landed"]]  # one entry per setting
        assert written == {
            (s, k)
            for s in landed
            for k in ("learning_rate", "exploration")
            if k in sb3_settings(ppo[s]["tuned"])
        }
        # The contextual trust-region agent: across targets in every one-step space, SB3's trials.
        trpl = {s: e for s, e in summary["table"]["trpl"].items() if s not in views}
        assert set(trpl) == set(quick.spaces) and "joint" in quick.sb3_spaces
        for entry in trpl.values():
            assert entry["tuned"]["settings"] == [agents.spec("trpl").tune[0], "exploration"]
            assert entry["tuned"]["n_trials"] == quick.sb3_tune_trials
            assert entry["ci95"][0] <= entry["hit_rate"] <= entry["ci95"][1]
        # Performance profiles and the probability of improvement of every column, CIs included.
        for agent in ("power", "cmaes", "ppo", "trpl"):
            table = summary["table"][agent]
            profile = table["performance_profile"]
            columns = [s for s in table if s not in (*views, "tests")]
            assert set(profile) == {"throws" if agents.is_episodic(agent) else "radius_m", *columns}
            for s in columns:
                assert np.all(np.diff(profile[s]["fraction"]) >= 0)  # more throws or radius: never fewer
            assert set(table["paired"]) == {f"{s}_vs_{columns[0]}" for s in columns[1:]}
            for p in table["paired"].values():
                poi = p["probability_of_improvement"]
                assert 0 <= poi["ci95"][0] <= poi["value"] <= poi["ci95"][1] <= 1
        assert (tmp_path / f"{name}-profiles.png").stat().st_size > 1000
        # The reality-gap scenario: every run starts from the simulation GPR's throw, in every space.
        gap = summary["gap_scenario"]
        assert gap["env"] == GAP_ENV
        for agent in ("power", "cmaes"):
            firsts = {s: gap[agent][s]["first_throw_error"] for s in EXPERIMENTS_CONFIG(name).gap_spaces}
            assert len(set(firsts.values())) == 1 and all(0 < f < 1 for f in firsts.values())


def test_ray_backend_against_a_local_head(tmp_path, monkeypatch):
    """The distributed path for real: a local Ray head (``ray`` is in the ``dev`` extra)."""
    # A throwaway head on loopback only: no token authentication (recent Ray asks for one);
    # set before Ray is imported, which reads it then.
    monkeypatch.setenv("RAY_AUTH_MODE", "disabled")
    import ray  # noqa: F401  (the dev extra installs it: this test must not skip in CI)

    ray_cli = shutil.which("ray")
    assert ray_cli is not None, "the ray command is missing: install the dev extra"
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

        cells = [replace(c, budget=3) for c in exp.cells(exp.Config.quick())[::3]]  # real cells, short runs
        remote = run_sweep(exp.NAME, cells, exp.run_cell, tmp_path / "ray", backend="ray")
        local = run_sweep(exp.NAME, cells, exp.run_cell, tmp_path / "local", workers=1)
        assert remote == local and len(remote) == len(cells)  # the same sweep, the same results

        # A worker killed in the middle of a cell: Ray reruns the task, the sweep completes.
        marker, calls = tmp_path / "killed-once", tmp_path / "calls"
        calls.mkdir()

        def dies_once(cell):
            (calls / str(cell["x"])).touch()
            if cell["x"] == 2 and not marker.exists():
                marker.touch()
                os._exit(1)  # the worker process dies with its task
            return {"value": cell["x"] ** 2}

        toy = [{"x": i} for i in range(4)]
        values = [r["value"] for r in run_sweep("kill", toy, dies_once, tmp_path / "k", backend="ray")]
        assert values == [0, 1, 4, 9]
        assert marker.exists()
        # Resume after an interruption: the cells without a file are recomputed, no others.
        from benchmarks.sweep import cell_key

        (tmp_path / "k" / "cells" / f"{cell_key('kill', toy[1])}.json").unlink()
        for f in calls.iterdir():
            f.unlink()
        again = run_sweep("kill", toy, dies_once, tmp_path / "k", backend="ray")
        assert [r["value"] for r in again] == [0, 1, 4, 9]
        assert sorted(f.name for f in calls.iterdir()) == ["1"]
    finally:
        import ray

        ray.shutdown()
        subprocess.run([ray_cli, "stop", "--force"], capture_output=True, env=env)


def test_bench_gap_writes_one_entry_per_part_and_the_noise(tmp_path):
    """``bench gap`` (default: the v3 ids) on a 3 x 3 grid with the shipped GPRs: one entry per
    part of the gap (``arm_model``, ``latency``, ``stance`` among them), the combined gap, the
    noise and the ratio of the two."""
    from benchmarks.gap import PARTS_V3, components
    from throwing_env.physics import NOMINAL_V3, REALITY_GAP_V3

    out = tmp_path / "gap.json"
    subprocess.run(
        ["talos-throw", "bench", "gap", "--grid", "3", "--repeats", "3", "--json", str(out)],
        check=True,
        capture_output=True,
    )
    results = json.loads(out.read_text())
    parts = results["components"]
    assert set(parts) == set(components(NOMINAL_V3, REALITY_GAP_V3, PARTS_V3))
    assert {"arm_model", "latency", "stance"} <= set(parts)
    for name, entry in [*parts.items(), ("combined", results["combined"])]:
        assert {"landing_shift_median_m", "landing_shift_p90_m", "hit_rate"} <= set(entry), name
        assert entry["landing_shift_median_m"] > 0.0, name
        assert 0.0 <= entry["hit_rate"] <= 1.0
    assert 0.0 <= results["combined"]["gpr_real_hit_rate"] <= 1.0
    assert results["noise_std_m"] > 0
    assert results["systematic_to_noise"] == pytest.approx(
        results["combined"]["landing_shift_median_m"] / results["noise_std_m"]
    )


def test_bench_sensitivity_writes_every_variant(tmp_path):
    from benchmarks.sensitivity import VARIANTS

    out = tmp_path / "sensitivity.json"
    subprocess.run(
        ["talos-throw", "bench", "sensitivity", "--n", "12", "--json", str(out)],
        check=True,
        capture_output=True,
    )
    results = json.loads(out.read_text())
    assert results["n_throws"] == 12 and results["nominal"]["valid_fraction"] > 0.5
    assert set(results["variants"]) == set(VARIANTS)
    for entry in results["variants"].values():
        assert 0.0 <= entry["valid_fraction"] <= 1.0
        assert entry["landing_shift_median_m"] is None or entry["landing_shift_median_m"] >= 0.0
    # doubling the armature moves throws: the uncertain numbers matter
    assert results["variants"]["armature_x2"]["landing_shift_median_m"] > 1e-3


def _tutorial_blocks() -> list[str]:
    import re
    from pathlib import Path

    text = (Path(__file__).parents[1] / "docs" / "tutorials.md").read_text()
    section = text[text.index("## Bring your own agent") :]
    return re.findall(r"```python\n(.*?)```", section, re.S)


def _tutorial_agent_code() -> str:
    return _tutorial_blocks()[0]


def _tutorial_call(command: str) -> str:
    """The tutorial's ``main([...])`` line for ``command`` (``learn``, ``bench``), as written."""
    (line,) = [ln for ln in _tutorial_blocks()[1].splitlines() if ln.startswith(f'main(["{command}"')]
    return line


class Sticky:
    """An agent class in an importable module (pickled by reference), registered only here."""

    def __init__(self, sigma: float = 0.5) -> None:
        self.sigma = sigma


def make_registered(cell):
    import agents

    return {"type": type(agents.make(cell["agent"], sigma=cell["sigma"])).__name__, "pid": os.getpid()}


def test_registered_agents_reach_the_sweep_workers(tmp_path):
    """An agent registered in this process only exists in a worker because the sweep sends it:
    a class from an importable module, and one defined in exec'd code (pickled by value)."""
    import agents

    namespace: dict = {}
    exec(compile(_tutorial_agent_code(), "tutorials.md", "exec"), namespace)
    try:
        agents.register("sticky", Sticky)
        assert set(agents.registered()) == {"hill", "sticky"}  # not the built-ins
        cells = [{"agent": a, "sigma": 0.1 * k} for k in range(1, 4) for a in ("hill", "sticky", "power")]
        results = run_sweep("registered", cells, make_registered, tmp_path, workers=2)
        assert [r["type"] for r in results] == ["HillClimber", "Sticky", "PoWER"] * 3
        assert os.getpid() not in {r["pid"] for r in results}  # built in the worker processes
    finally:
        agents._REGISTRY.pop("hill", None)
        agents._REGISTRY.pop("sticky", None)
    assert agents.registered() == {}


def test_tutorial_agent_registers_and_runs_through_the_protocol(tmp_path, monkeypatch):
    """Both tutorial lines as written (the bench line with the default, parallel workers), run
    from a temporary folder so that ``--out results/hill`` lands there."""
    import joblib

    import agents
    from benchmarks.cli import main

    monkeypatch.chdir(tmp_path)
    namespace: dict = {"main": main}
    try:
        exec(compile(_tutorial_agent_code(), "tutorials.md", "exec"), namespace)
        assert "hill" in agents.names() and agents.is_episodic("hill")
        learn = _tutorial_call("learn").replace('"30"]', '"5", "--json", "l.json"]')  # a shorter run
        assert eval(learn, namespace) == 0
        learned = json.loads((tmp_path / "l.json").read_text())
        assert len(learned["exploration_scale"]) == 4 and learned["throws"] <= 5
        bench = _tutorial_call("bench")
        if joblib.cpu_count() < 2:  # the default is one worker per core: make it parallel here too
            bench = bench.replace("])", ', "--workers", "2"])')
        assert eval(bench, namespace) == 0
        table = json.loads((tmp_path / "results" / "hill" / "agents-x-spaces.json").read_text())["table"]
        assert set(table) == {"hill", "power"}
        cell = table["hill"]["latent"]
        assert cell["tuned"]["setting"] == "sigma" and cell["tuned"]["n_trials"] == 2
        quick = EXPERIMENTS_CONFIG("agents-x-spaces")
        assert len(cell["per_run"]) == quick.n_targets * quick.n_seeds
        assert table["hill"]["cdmp"]["first_throw_error"] == cell["first_throw_error"]
        assert table["power"]["cdmp"]["first_throw_error"] == cell["first_throw_error"]
        with pytest.raises(ValueError, match="already registered"):
            agents.register("hill", namespace["HillClimber"])
    finally:
        agents._REGISTRY.pop("hill", None)


@pytest.mark.slow
def test_tutorial_agent_reaches_ray_workers(tmp_path, monkeypatch):
    """The tutorial's agent, registered here, in Ray tasks: the same results as in this process."""
    monkeypatch.setenv("RAY_AUTH_MODE", "disabled")  # a throwaway local cluster (see the head test)
    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    import ray

    import agents
    from benchmarks.experiments import latent_vs_cdmp as exp

    namespace: dict = {}
    exec(compile(_tutorial_agent_code(), "tutorials.md", "exec"), namespace)
    try:
        cells = [replace(c, agent="hill", budget=3) for c in exp.cells(exp.Config.quick())[::5]]
        ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False)
        remote = run_sweep(exp.NAME, cells, exp.run_cell, tmp_path / "ray", backend="ray")
        local = run_sweep(exp.NAME, cells, exp.run_cell, tmp_path / "local", workers=1)
        assert remote == local and len(remote) == len(cells)
    finally:
        ray.shutdown()
        agents._REGISTRY.pop("hill", None)


def test_agents_from_entry_points(monkeypatch):
    import importlib.metadata

    import agents

    ep = importlib.metadata.EntryPoint("toy-hill", "tests.toy:QuadraticThrowEnv", agents.ENTRY_POINT_GROUP)
    monkeypatch.setattr(
        importlib.metadata, "entry_points", lambda group=None: [ep] if group == ep.group else []
    )
    monkeypatch.setattr(agents, "_entry_points_loaded", False)
    try:
        assert "toy-hill" in agents.names()  # loaded lazily from the group
        assert agents.spec("toy-hill").factory is importlib.import_module("tests.toy").QuadraticThrowEnv
    finally:
        agents._REGISTRY.pop("toy-hill", None)
    with pytest.raises(ValueError, match="unknown agent"):
        agents.make("no-such-agent")


def test_protocol_scales_and_first_throw():
    from benchmarks.spaces import FirstThrow, default_theta, get_space
    from latent_wrappers.databases import load_database
    from latent_wrappers.wrappers import FixedTauWrapper

    d = load_database("D_AE")
    cdmp, latent = get_space("cdmp"), get_space("latent")
    cdmp_env, latent_env = cdmp.make(), latent.make()
    np.testing.assert_allclose(cdmp.exploration_scale(cdmp_env), d.theta.std(axis=0))
    codec = latent_env.codec
    np.testing.assert_allclose(latent.exploration_scale(latent_env), codec.encode(d.theta).std(axis=0))
    roundtrip = FirstThrow("roundtrip", "AE_s")
    theta0 = roundtrip.theta((1.25, 0.375))
    z0 = latent.initial(latent_env, roundtrip, (1.25, 0.375), preimage=default_theta())
    np.testing.assert_allclose(codec.decode(z0), theta0, atol=1e-9)  # the latent space represents it
    # (1.25, 0.375) is exact in float32: the residual env's zero is the GPR throw at the target
    # as observed (float32), the space's at the target as given.
    residual = get_space("residual")
    residual_env = residual.make()
    residual_env.reset(options={"target": (1.25, 0.375)})
    a0 = residual.initial(residual_env, roundtrip, (1.25, 0.375))
    inside = np.all(np.abs(a0) < 1)
    if inside:  # within its box the residual reproduces theta_0 exactly
        np.testing.assert_allclose(residual_env.action(a0), theta0, atol=1e-9)
        np.testing.assert_allclose(residual.to_cdmp(residual_env, a0, [(1.25, 0.375)])[0], theta0, atol=1e-9)
    tau = get_space("tau-fixed")
    tau_env = tau.make(first=theta0)
    assert tau_env.action_space.shape == (75,) and tau.exploration_scale(tau_env).shape == (75,)
    w0, box = tau.initial(tau_env, roundtrip, (1.25, 0.375)), cdmp_env.action_space
    np.testing.assert_allclose(tau.to_cdmp(tau_env, w0)[0], np.clip(theta0, box.low, box.high))
    with pytest.raises(ValueError, match="outside"):
        FixedTauWrapper(cdmp.make(), 5.0)


def test_contextual_agent_runs_across_targets_in_every_one_step_space():
    """trpl, trained across targets as SB3 is, in every one-step space of agents-x-spaces (it
    has no step-based mode), on SB3's budget unless the config gives it its own."""
    from benchmarks.experiments import agents_x_spaces as axs
    from benchmarks.spaces import SPACES

    config = axs.Config(sb3_spaces=("joint",))
    assert "trpl" in config.agents and axs.across_spaces("trpl", config) == SPACES
    assert axs.across_spaces("ppo", config) == (*SPACES, "joint")
    assert {c.space for c in axs.cells(config) if c.agent == "trpl"} == set(SPACES)
    cell = axs.sb3_cell("trpl", "latent", config, 0, {})
    assert cell.budget == axs.sb3_cell("ppo", "latent", config, 0, {}).budget == config.sb3_budget
    assert (cell.first, cell.first_codec) == (axs.FIRST.kind, axs.FIRST.codec)
    quick = axs.Config.quick()
    assert axs.sb3_cell("trpl", "cdmp", quick, 0, {}).budget == quick.contextual_budget < quick.sb3_budget


def test_robustness_verdicts_against_the_nominal_model():
    from benchmarks.experiments.robustness import models, verdict

    assert verdict([1.2, 2.0], [1.1, 3.0]) == "holds"  # faster on both
    assert verdict([0.9, 1.3], [0.8, 1.2]) == "holds"  # not significant on both
    assert verdict([1.2, 2.0], [0.3, 0.8]) == "flips"
    assert verdict([1.2, 2.0], [0.9, 1.5]) == "not significant"
    assert verdict([0.9, 1.3], [1.1, 1.5]) == "newly significant"
    assert verdict([1.2, 2.0], [None, None]) == "not significant"
    m = models()
    assert list(m)[0] == "nominal" and m["nominal"][1] is None
    assert m["armature_x0.5"][1] == {"rotor_armature_scale": 0.5} and "reality_gap" in m


@pytest.mark.parametrize("experiment", ["agents_x_spaces", "step_vs_episodic"])
def test_a_diverged_sb3_training_is_a_cell_that_lands_nowhere(experiment):
    # A tuning trial whose learning rate sends SAC's networks to NaN is scored, not fatal.
    from benchmarks.experiments.common import NO_LANDING, sb3_score
    from benchmarks.protocol import SB3Run

    module = importlib.import_module(f"benchmarks.experiments.{experiment}")
    settings = {"learning_rate": 1e3, "eval_grid": 2}
    if experiment == "step_vs_episodic":
        settings["eval_at"] = (8, 40)
    cell = SB3Run.of("sac", "cdmp", module.DEFAULT_ENV, 0, 40, settings, module.FIRST, "D_AE")
    result = module.run_cell(cell)
    assert 1 <= result["diverged_after"] <= 40
    assert result["grid_hits"] == 0 and result["grid_n"] == 4 and result["grid_hit_rate"] == 0.0
    assert sb3_score(result) == NO_LANDING
    if experiment == "step_vs_episodic":
        assert [e["grid_landed"] for e in result["evaluations"]][-1] == 0
