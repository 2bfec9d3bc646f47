"""The ablation ladder's parts: target-level statistics, tuning ranges that widen at an edge, the
tuned defaults that ``learn`` uses, and SB3 acting in the data units of the episodic agents."""

import json

import numpy as np
import pytest

import agents
from agents.sb3.actions import ActionMap
from benchmarks.stats import paired_by_target, probability_of_improvement, target_means, two_level_bootstrap
from tests.toy import QuadraticThrowEnv


def test_paired_by_target_counts_targets_not_runs():
    # 4 seeds x 5 targets: "after" is faster on targets 0-2, tied on 3, slower on 4.
    before = np.tile([[20.0, 30.0, 40.0, 10.0, 5.0]], (4, 1))
    after = np.tile([[10.0, 12.0, 15.0, 10.0, 9.0]], (4, 1))
    after[0, 0] = 14.0  # one seed differs: the target mean moves, the count does not
    r = paired_by_target(before, after)
    assert (r["targets_better"], r["targets_tied"], r["targets_worse"]) == (3, 1, 1)
    np.testing.assert_allclose(target_means(after), [11.0, 12.0, 15.0, 10.0, 9.0])
    assert 0 < r["wilcoxon_p"] <= 1
    # No difference at all: no test, all tied.
    same = paired_by_target(before, before)
    assert same["wilcoxon_p"] is None and same["targets_tied"] == 5
    with pytest.raises(ValueError, match="same targets"):
        paired_by_target(before, after[:, :3])


def test_two_level_bootstrap_resamples_targets_then_seeds():
    rng = np.random.default_rng(0)
    # Seeds identical within each target: all spread comes from the targets.
    per_target = rng.uniform(5, 50, 30)
    a = np.tile(per_target, (4, 1))
    b = 2 * a  # b needs twice the throws on every target
    r = two_level_bootstrap({"a": a, "b": b}, [("b", "a")], reps=500)
    lo, hi = r["iqm"]["a"]["ci95"]
    assert lo < r["iqm"]["a"]["value"] < hi and hi - lo > 1  # target resampling spreads the IQM
    # Paired by target: the same targets are drawn for both, so the ratio is exactly 2 throughout.
    np.testing.assert_allclose(r["iqm_ratio"]["b_vs_a"]["ci95"], [2.0, 2.0])
    # One target only: the spread now comes from the seeds within it.
    one = rng.uniform(5, 50, (8, 1))
    lo, hi = two_level_bootstrap({"x": one}, [], reps=500)["iqm"]["x"]["ci95"]
    assert hi - lo > 1
    with pytest.raises(ValueError, match="one shape"):
        two_level_bootstrap({"a": a, "c": a[:, :3]}, [])


def test_tuning_with_per_target_scores_gives_intervals_and_flat_ranges(tmp_path):
    """Per-target scores: every trial gets a bootstrap interval over the targets; a plateau is
    declared flat with the range of values indistinguishable from the best, a sharp optimum not."""
    pytest.importorskip("optuna")
    from benchmarks.tuning import FLAT_FACTOR, tune

    spread = np.arange(12) % 4  # the same per-target spread at every value
    plateau = tune("plateau", "sigma", 0.05, 10.0, lambda v: 10 + spread + 30 * (v < 0.2), tmp_path, 12)
    assert plateau["flat"] is True
    lo, hi = plateau["flat_range"]
    assert 0.2 <= lo <= plateau["value"] <= hi and hi / lo > FLAT_FACTOR
    assert plateau["score_ci95"][0] < plateau["score"] < plateau["score_ci95"][1]
    assert len(plateau["sensitivity"]["ci95"]) == plateau["n_trials"] == 12
    assert plateau["targets_per_trial"] == 12
    sharp = tune("sharp", "sigma", 0.05, 10.0, lambda v: 5 + 20 * abs(np.log(v / 0.7)) + spread, tmp_path, 12)
    assert sharp["flat"] is False and sharp["flat_range"] is None
    # A plain number per trial (SB3's score): no intervals, flatness not assessed.
    plain = tune("plain", "sigma", 0.05, 10.0, lambda v: abs(np.log(v / 0.7)), tmp_path, 6)
    assert plain["flat"] is None and "ci95" not in plain["sensitivity"]


def test_probability_of_improvement_is_rliables_with_a_two_level_ci():
    from rliable import metrics

    rng = np.random.default_rng(0)
    a = rng.integers(1, 30, (4, 25)).astype(float)
    b = rng.integers(1, 40, (3, 25)).astype(float)
    r = probability_of_improvement(a, b, reps=500)
    # rliable's (higher-is-better scores: negated throws), ties counting half.
    assert r["value"] == pytest.approx(metrics.probability_of_improvement(-a, -b), abs=1e-12)
    lo, hi = r["ci95"]
    assert lo < r["value"] < hi
    # Fewer throws on every run of every target: certain improvement; the same runs: a coin.
    certain = probability_of_improvement(a, a + 100, reps=200)
    assert certain["value"] == 1.0 and certain["ci95"] == [1.0, 1.0]
    assert probability_of_improvement(a, a, reps=200)["value"] == 0.5
    # One seed each: the spread comes from resampling the targets.
    lo, hi = probability_of_improvement(a[:1], b[:1], reps=500)["ci95"]
    assert hi - lo > 0.1
    with pytest.raises(ValueError, match="seeds, targets"):
        probability_of_improvement(a, b[:, :3])


def test_tuning_widens_a_range_whose_best_value_sits_at_its_edge(tmp_path):
    pytest.importorskip("optuna")
    from benchmarks.tuning import tune

    def score(value):  # best at 0.004, below the range given
        return abs(np.log(value / 0.004))

    r = tune("edge", "sigma", 0.05, 10.0, score, tmp_path, n_trials=8, seed=0)
    assert len(r["ranges_tried"]) >= 2 and r["ranges_tried"][0] == [0.05, 10.0]
    assert r["range"][0] < 0.004 and not r["at_range_edge"]
    assert r["n_trials"] == 8  # each range gets the same trials
    inside = tune("inside", "sigma", 0.05, 10.0, lambda v: abs(np.log(v / 0.7)), tmp_path, 8, seed=0)
    assert inside["ranges_tried"] == [[0.05, 10.0]] and not inside["at_range_edge"]


def test_joint_tuning_widens_only_the_setting_whose_best_sits_at_an_edge(tmp_path):
    """Two settings in one study: ``a``'s best (0.004) lies below its range, ``b``'s (0.7)
    inside; only ``a``'s range is widened (on its low side), each study has the same trials,
    and the record carries both values, ranges, edges and every trial's settings and score."""
    pytest.importorskip("optuna")
    from benchmarks.tuning import chosen, describe, tune_joint

    def score(v):
        return abs(np.log(v["a"] / 0.004)) + abs(np.log(v["b"] / 0.7))

    ranges = {"a": (0.05, 10.0), "b": (0.05, 10.0)}
    r = tune_joint("joint-edge", ranges, score, tmp_path, n_trials=12, seed=0)
    assert r["settings"] == ["a", "b"] and set(r["values"]) == {"a", "b"}
    assert r["ranges_tried"][0] == {"a": [0.05, 10.0], "b": [0.05, 10.0]}
    assert len(r["ranges_tried"]) >= 2
    assert all(t["b"] == [0.05, 10.0] for t in r["ranges_tried"])  # b is never widened
    assert all(t["a"][1] == 10.0 for t in r["ranges_tried"])  # a only on its low side
    assert r["ranges"]["a"][0] < 0.004 and r["ranges"] == r["ranges_tried"][-1]
    assert r["at_range_edge"] == {"a": False, "b": False}
    assert r["n_trials"] == 12
    sens = r["sensitivity"]
    assert len(sens["values"]["a"]) == len(sens["values"]["b"]) == len(sens["mean_throws_to_hit"]) == 12
    best = int(np.argmin(sens["mean_throws_to_hit"]))
    assert {k: sens["values"][k][best] for k in "ab"} == r["values"] == chosen(r)
    assert sens["mean_throws_to_hit"][best] == r["score"] == pytest.approx(score(r["values"]))
    assert r["flat"] == {"a": None, "b": None} and r["flat_range"] == {"a": None, "b": None}
    assert describe(r) == f"a={r['values']['a']:.3g}, b={r['values']['b']:.3g}"
    # Per-target scores: each setting gets its own flatness from the trials' intervals.
    spread = np.arange(8) % 4
    flat = tune_joint(
        "joint-flat", ranges, lambda v: 10 + spread + 30 * (v["a"] < 0.2), tmp_path, 10, max_widen=0
    )
    assert set(flat["flat"]) == {"a", "b"} and len(flat["sensitivity"]["ci95"]) == 10
    assert flat["flat"]["b"] is True  # b does not matter at all: its whole range is as good
    with pytest.raises(ValueError, match="at least one setting"):
        tune_joint("none", {}, score, tmp_path, 4)


def test_tunings_side_by_side_get_the_records_they_get_alone(tmp_path):
    """``tune_concurrently`` scores the next trial of every unfinished study in one call, and
    each study (one widened, one not) ends with exactly the record ``tune_joint`` gives it
    alone; an interruption marks the open trials failed and leaves the finished ones stored."""
    pytest.importorskip("optuna")
    import optuna

    from benchmarks.tuning import tune_concurrently, tune_joint, tune_joint_steps

    scores = {
        "edge": lambda v: abs(np.log(v["a"] / 0.004)) + abs(np.log(v["b"] / 0.7)),
        "inside": lambda v: (np.log(v["s"]) - 1.0) ** 2,
    }
    ranges = {"edge": {"a": (0.05, 10.0), "b": (0.05, 10.0)}, "inside": {"s": (0.1, 10.0)}}
    alone = {k: tune_joint(k, ranges[k], scores[k], tmp_path / "alone", 8) for k in scores}
    assert len(alone["edge"]["ranges_tried"]) >= 2 and alone["inside"]["ranges_tried"] == [[0.1, 10.0]]
    batches = []

    def evaluate(trials):
        batches.append([key for key, _ in trials])
        return [scores[key](values) for key, values in trials]

    steps = {k: tune_joint_steps(k, ranges[k], tmp_path / "together", 8) for k in scores}
    together = tune_concurrently(steps, evaluate)
    assert json.dumps(together, sort_keys=True) == json.dumps(alone, sort_keys=True)
    assert batches[0] == ["edge", "inside"] and len(batches) == 8 * len(alone["edge"]["ranges_tried"])

    def interrupted(trials):
        if len(batches) == 3:
            raise KeyboardInterrupt
        return evaluate(trials)

    batches.clear()
    with pytest.raises(KeyboardInterrupt):
        tune_concurrently(
            {k: tune_joint_steps(k, ranges[k], tmp_path / "cut", 8) for k in scores}, interrupted
        )
    storage = f"sqlite:///{(tmp_path / 'cut' / 'tuning.db').resolve()}"
    names = [summary.study_name for summary in optuna.get_all_study_summaries(storage)]
    states = [[t.state for t in optuna.load_study(study_name=n, storage=storage).trials] for n in names]
    complete, fail = optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.FAIL
    assert sorted(states) == [[complete, complete, complete, fail]] * 2


@pytest.mark.parametrize("cut", [3, 6])  # in the random first half, in the TPE half
def test_a_tuning_resumed_after_an_interruption_equals_an_uninterrupted_one(tmp_path, cut):
    """The same seed gives the same tuning however often it was interrupted: each trial's
    sampler is seeded by its place in the study, so the resumed study draws what the
    uninterrupted one drew (the interrupted trial is recorded as failed and run again)."""
    pytest.importorskip("optuna")
    from benchmarks.tuning import tune_joint

    def score(v):
        return (np.log(v["s"]) - 1.0) ** 2

    ranges = {"s": (0.1, 10.0)}
    whole = tune_joint("resume", ranges, score, tmp_path / "whole", 8)
    assert whole["ranges_tried"] == [[0.1, 10.0]]  # one study: its every trial is in the record
    calls = []

    def interrupted(v):
        calls.append(v)
        if len(calls) == cut:
            raise KeyboardInterrupt
        return score(v)

    with pytest.raises(KeyboardInterrupt):
        tune_joint("resume", ranges, interrupted, tmp_path / "cut", 8)
    assert json.dumps(tune_joint("resume", ranges, score, tmp_path / "cut", 8)) == json.dumps(whole)


def test_one_setting_tuning_keeps_its_format_and_study_key(tmp_path):
    """``tune`` is the one-setting case of ``tune_joint``: the same record, key for key, and its
    study named by the hash of ``{"setting", "low", "high", **identity}`` (so the one-setting
    studies, caches and golden summaries stay as they were)."""
    pytest.importorskip("optuna")
    import hashlib

    from benchmarks.tuning import chosen, tune, tune_joint

    def score(v):
        return abs(np.log(v / 0.7))

    one = tune("one", "sigma", 0.05, 10.0, score, tmp_path / "a", 6, identity={"cell": 1})
    same = tune_joint(
        "one", {"sigma": (0.05, 10.0)}, lambda v: score(v["sigma"]), tmp_path / "b", 6, 0, {"cell": 1}
    )
    assert json.dumps(one) == json.dumps(same)
    assert list(one) == [
        "setting", "value", "score", "n_trials", "range", "sensitivity", "study", "at_range_edge",
        "flat", "flat_range", "ranges_tried",
    ]  # fmt: skip
    key = json.dumps({"setting": "sigma", "low": 0.05, "high": 10.0, "cell": 1}, sort_keys=True)
    assert one["study"] == f"one-{hashlib.sha256(key.encode()).hexdigest()[:12]}"
    assert list(one["sensitivity"]) == ["value", "mean_throws_to_hit"]
    assert one["sensitivity"]["value"] == sorted(one["sensitivity"]["value"])
    assert one["ranges_tried"] == [[0.05, 10.0]] and chosen(one) == {"sigma": one["value"]}


def _toy_training(cell) -> dict:
    """A stand-in for an SB3 training's grid error: best at learning rate 3e-3 and, where the
    cell sets one, exploration 0.5 (so a tuning that fixes the noise cannot reach 0)."""
    s = cell.settings
    error = abs(np.log(s["learning_rate"] / 3e-3)) + abs(np.log(s.get("exploration", 2.0) / 0.5))
    return {"grid_median_error_m": 0.01 + error}


def test_tune_sb3_tunes_the_noise_with_the_learning_rate_on_one_step_spaces_only(tmp_path):
    """One-step space: learning rate and exploration in one study (the exploration over
    ``EXPLORATION``); step-based space: the learning rate only; ``exploration`` given (the
    ``sb3_exploration`` override): fixed in every trial, the learning rate only, and stated."""
    pytest.importorskip("optuna")
    from benchmarks.experiments.common import EXPLORATION, sb3_settings, tune_sb3
    from benchmarks.protocol import SB3Run
    from benchmarks.spaces import FirstThrow
    from benchmarks.sweep import SweepRunner

    runner = SweepRunner(tmp_path, "local", 1)
    first, env = FirstThrow("roundtrip", "AE_s"), "throwing/TalosThrow-v2"
    seen: dict[str, list[dict]] = {}

    def tuned(space: str, exploration: float | None = None) -> dict:
        def trial(settings: dict) -> SB3Run:
            seen.setdefault(f"{space}-{exploration}", []).append(settings)
            return SB3Run.of("ppo", space, env, 500, 8, settings, first, "D_AE")

        return tune_sb3(runner, "toy", "ppo", space, trial, _toy_training, 6, 0, 1, exploration)

    latent = tuned("latent")
    assert latent["settings"] == ["learning_rate", "exploration"]
    assert latent["ranges_tried"][0] == {"learning_rate": [1e-4, 1e-2], "exploration": list(EXPLORATION)}
    assert set(sb3_settings(latent)) == {"learning_rate", "exploration"} and "given" not in latent
    assert len(set(latent["sensitivity"]["values"]["exploration"])) == latent["n_trials"] == 6
    step = tuned("joint_residual")
    assert step["setting"] == "learning_rate" and "values" not in step
    assert all("exploration" not in s for s in seen["joint_residual-None"])
    fixed = tuned("latent", 0.47)
    assert fixed["setting"] == "learning_rate" and fixed["given"] == {"exploration": 0.47}
    assert sb3_settings(fixed) == {"exploration": 0.47, "learning_rate": fixed["value"]}
    assert all(s["exploration"] == 0.47 for s in seen["latent-0.47"])
    assert fixed["study"] != latent["study"] != step["study"]


def test_sb3_cells_tuned_side_by_side_equal_their_tunings_alone(tmp_path):
    """``tune_sb3_cells`` (agents-x-spaces: every SB3 and contextual cell at once) gives each
    cell the record ``tune_sb3`` gives it alone, and trains the cells' trials together."""
    pytest.importorskip("optuna")
    from benchmarks.experiments.common import tune_sb3, tune_sb3_cells
    from benchmarks.protocol import SB3Run
    from benchmarks.spaces import FirstThrow
    from benchmarks.sweep import SweepRunner

    first, env = FirstThrow("roundtrip", "AE_s"), "throwing/TalosThrow-v2"

    def trial_of(space: str):
        return lambda settings: SB3Run.of("ppo", space, env, 500, 8, settings, first, "D_AE")

    spaces = ("latent", "joint_residual")
    alone = {
        s: tune_sb3(
            SweepRunner(tmp_path / s, "local", 1), "toy", "ppo", s, trial_of(s), _toy_training, 6, 0, 1
        )
        for s in spaces
    }
    calls = []

    def training(cell) -> dict:
        calls.append(cell.space)
        return _toy_training(cell)

    runner = SweepRunner(tmp_path / "together", "local", 1)
    together = tune_sb3_cells(runner, "toy", {s: ("ppo", s, trial_of(s)) for s in spaces}, training, 6, 0, 1)
    assert json.dumps(together, sort_keys=True) == json.dumps(alone, sort_keys=True)
    assert calls[:2] == list(spaces)  # the first round trains one trial of each cell


def test_tuned_defaults_round_trip_and_the_shipped_file(tmp_path):
    from benchmarks.spaces import SPACES
    from benchmarks.tuned_defaults import SHIPPED, lookup, write_tuned

    record = {"setting": "sigma", "value": 0.07}
    path = write_tuned(
        tmp_path / "t.json",
        {
            "power": {"cdmp": record, "tau_fixed": record},
            "ppo": {"latent": dict(record, setting="lr"), "pca": dict(record, tuning_landed=False)},
        },
        "throwing/TalosThrow-v2",
        "bench latent-vs-cdmp",
    )
    assert lookup("power", "cdmp", "throwing/TalosThrow-v2", path)["sigma"]["value"] == 0.07
    assert lookup("power", "tau_fixed", "throwing/TalosThrow-v2", path) == {}  # not a learn space
    assert lookup("power", "cdmp", "throwing/TalosThrowRealityGap-v2", path) == {}
    assert lookup("ppo", "latent", "throwing/TalosThrow-v2", path)["lr"]["value"] == 0.07
    assert lookup("ppo", "pca", "throwing/TalosThrow-v2", path) == {}  # no trial landed: no choice
    # The shipped file: one entry per (agent, space, env, setting), every value positive.
    entries = json.loads(SHIPPED.read_text())["entries"]
    assert entries and all(e["value"] > 0 and e["space"] in SPACES for e in entries)
    assert len({(e["agent"], e["space"], e["env"], e["setting"]) for e in entries}) == len(entries)


def test_one_tuning_per_cell_each_naming_its_experiment_and_flatness(tmp_path):
    """The shipped file holds one entry per (agent, space, env, setting), each naming a real
    experiment and whether its curve is flat (with its flat range); writing a flat tuning keeps
    it, a second tuning of a cell replaces the first, and a broken file is refused by name."""
    from benchmarks.experiments import EXPERIMENTS
    from benchmarks.tuned_defaults import KEYS, SHIPPED, _write, check_entries, lookup, write_tuned

    entries = json.loads(SHIPPED.read_text())["entries"]
    cells = [(e["agent"], e["space"], e["env"], e["setting"]) for e in entries]
    assert len(set(cells)) == len(cells)
    for e in entries:
        assert set(e) == set(KEYS)
        assert e["source"].removeprefix("bench ") in EXPERIMENTS
        assert (e["flat"] is True) == (e["flat_range"] is not None)
        if e["flat"]:
            assert e["flat_range"][0] <= e["value"] <= e["flat_range"][1]
    check_entries(entries)
    env = "throwing/TalosThrow-v2"
    flat = {"setting": "sigma", "value": 0.5, "flat": True, "flat_range": [0.2, 3.0]}
    path = write_tuned(tmp_path / "t.json", {"power": {"latent": flat}}, env, "bench latent-vs-cdmp")
    first = lookup("power", "latent", env, path)["sigma"]
    assert first["flat_range"] == [0.2, 3.0]
    again = dict(first, value=0.7, flat=False, flat_range=None)
    _write(path, [first, again])  # a re-tuning replaces the cell
    assert json.loads(path.read_text())["entries"] == [again]
    base = entries[0]
    for broken, match in (
        ([base, base], "two entries"),
        ([dict(base, source="bench nowhere")], "source"),
        ([dict(base, flat=True)], "disagrees"),
        ([dict(base, flat=False, flat_range=[0.1, 1.0])], "disagrees"),
        ([{k: v for k, v in base.items() if k != "flat"}], "lacks flat"),
    ):
        with pytest.raises(ValueError, match=match):
            check_entries(broken)


def test_tuned_defaults_hold_every_setting_of_a_joint_tuning(tmp_path):
    """A joint tuning writes one entry per setting, each with its own flatness; ``lookup``
    returns all of the cell's settings; a tuning at a given setting is not written."""
    from benchmarks.tuned_defaults import lookup, write_tuned

    env = "throwing/TalosThrow-v2"
    joint = {
        "settings": ["learning_rate", "exploration"],
        "values": {"learning_rate": 3e-3, "exploration": 0.5},
        "flat": {"learning_rate": None, "exploration": None},
        "flat_range": {"learning_rate": None, "exploration": None},
    }
    given = {"setting": "learning_rate", "value": 1e-3, "given": {"exploration": 0.47}}
    path = write_tuned(
        tmp_path / "t.json", {"ppo": {"latent": joint, "pca": given}}, env, "bench agents-x-spaces"
    )
    cell = lookup("ppo", "latent", env, path)
    assert {k: e["value"] for k, e in cell.items()} == {"learning_rate": 3e-3, "exploration": 0.5}
    assert all(e["flat"] is None and e["source"] == "bench agents-x-spaces" for e in cell.values())
    assert lookup("ppo", "pca", env, path) == {}
    assert len(json.loads(path.read_text())["entries"]) == 2


def test_learn_uses_every_tuned_setting_of_the_cell(tmp_path, monkeypatch):
    """SB3 on a one-step space: ``learn`` builds the agent with the cell's tuned learning rate
    and initial noise, says where each came from, and ``--tuned`` replaces the learning rate
    only; without a tuned noise it says the agent's default noise is used."""
    import functools

    from benchmarks import protocol
    from benchmarks.tuned_defaults import lookup, write_tuned

    env = "throwing/TalosThrow-v2"
    joint = {"values": {"learning_rate": 3e-3, "exploration": 0.5}}
    path = write_tuned(tmp_path / "t.json", {"ppo": {"latent": joint}}, env, "bench agents-x-spaces")
    monkeypatch.setattr(protocol, "lookup", functools.partial(lookup, path=path))
    plan = protocol.plan_learning(protocol.Learning(agent="ppo", space="latent", env=env))
    assert plan.settings == {"learning_rate": 3e-3, "exploration": 0.5}
    assert (plan.agent.config.learning_rate, plan.agent.config.exploration) == (3e-3, 0.5)
    assert "learning_rate = 0.003 (tuned by bench agents-x-spaces" in plan.origin
    assert "exploration = 0.5 (tuned by bench agents-x-spaces" in plan.origin
    plan = protocol.plan_learning(protocol.Learning(agent="ppo", space="latent", env=env, tuned=1e-3))
    assert plan.settings == {"learning_rate": 1e-3, "exploration": 0.5}
    assert "learning_rate = 0.001 (--tuned)" in plan.origin
    plan = protocol.plan_learning(protocol.Learning(agent="ppo", space="pca", env=env))
    assert plan.settings == {} and "exploration: the agent's default initial noise" in plan.origin


def test_learn_says_which_tuned_value_it_used(tmp_path, capsys):
    from benchmarks.cli import main
    from benchmarks.tuned_defaults import lookup

    shipped = lookup("power", "latent", "throwing/TalosThrow-v2")["sigma"]
    out = tmp_path / "r.json"
    v2 = ["--env", "throwing/TalosThrow-v2"]
    assert main(["learn", "--space", "latent", "--budget", "2", *v2, "--json", str(out)]) == 0
    assert f"sigma = {shipped['value']:.3g} (tuned by" in capsys.readouterr().out
    assert json.loads(out.read_text())["settings"] == {"sigma": shipped["value"]}
    assert main(["learn", "--space", "latent", "--budget", "2", "--tuned", "0.3"]) == 0
    assert "sigma = 0.3 (--tuned)" in capsys.readouterr().out
    # The newest env's shipped value, which comes from a flat tuning curve: it says so.
    v3 = lookup("power", "latent", "throwing/TalosThrow-v3")["sigma"]
    assert v3["flat"] is True
    assert main(["learn", "--space", "latent", "--budget", "2", "--json", str(out)]) == 0
    lo, hi = v3["flat_range"]
    assert f"its tuning curve is flat over {lo:.3g}-{hi:.3g}" in capsys.readouterr().out
    assert json.loads(out.read_text())["settings"] == {"sigma": v3["value"]}
    # An env no benchmark has tuned: the agent's default, and it says so.
    gap = "throwing/TalosThrowRealityGap-v3"
    assert lookup("power", "latent", gap) == {}
    assert main(["learn", "--space", "latent", "--budget", "2", "--env", gap, "--json", str(out)]) == 0
    printed = capsys.readouterr().out
    assert f"sigma: the agent's default (no tuning exists for power / latent / {gap} yet" in printed
    assert "tuned on throwing/TalosThrow-v2, throwing/TalosThrow-v3 only, not used here" in printed
    assert json.loads(out.read_text())["settings"] == {}


def test_learn_starts_every_space_from_the_protocols_first_throw(tmp_path, capsys):
    """``learn`` in the cdmp and latent spaces: the same first throw (the protocol's round trip
    through AE_s), hence the same first landing, and the first lines say which throw it was."""
    from benchmarks.cli import main

    runs = {}
    for space in ("cdmp", "latent"):
        out = tmp_path / f"{space}.json"
        assert main(["learn", "--space", space, "--budget", "1", "--json", str(out)]) == 0
        head = capsys.readouterr().out.splitlines()[:3]
        assert any(line.startswith("first throw: roundtrip (decode(clip(encode(default") for line in head)
        runs[space] = json.loads(out.read_text())
    assert runs["cdmp"]["errors"][0] == runs["latent"]["errors"][0]
    # --init default throws the default throw in the latent space too (not its decoded encoding).
    out = tmp_path / "default.json"
    assert main(["learn", "--space", "latent", "--init", "default", "--budget", "1", "--json", str(out)]) == 0
    assert "first throw: default (the default throw)" in capsys.readouterr().out
    default = json.loads(out.read_text())["errors"][0]
    assert default != runs["latent"]["errors"][0]  # the default throw lands elsewhere than theta_0
    assert main(["learn", "--space", "cdmp", "--init", "default", "--budget", "1", "--json", str(out)]) == 0
    assert json.loads(out.read_text())["errors"][0] == default


def test_sb3_action_map_in_data_units():
    space = QuadraticThrowEnv(dim=3).action_space  # box [-2, 2]
    box = ActionMap(space)
    np.testing.assert_allclose(box(np.array([-1.0, 0.0, 1.0])), [-2.0, 0.0, 2.0])
    units = ActionMap(space, centre=[0.5, 0.0, 1.9], step=[0.1, 1.0, 0.3])
    # a = 0 is the first throw; +-1 is +- the step; the env box still clips.
    np.testing.assert_allclose(units(np.zeros(3)), [0.5, 0.0, 1.9])
    np.testing.assert_allclose(units(np.array([1.0, -1.0, 5.0])), [0.6, -1.0, 2.0])
    with pytest.raises(ValueError, match="initial must be finite"):
        ActionMap(space, centre=[np.nan, 0, 0], step=[1, 1, 1])


@pytest.mark.parametrize("name", ["ppo", "sac", "td3"])
def test_sb3_starts_at_the_first_throw_with_the_given_exploration(name):
    """In data units the untrained policy's throws scatter around ``initial`` with the
    ``exploration`` std (in units of ``scale``), as an episodic agent's first samples do: for
    SAC and TD3 too (their warm-up throws come from the policy, not from the whole box)."""
    env = QuadraticThrowEnv(dim=4)
    initial, scale = np.array([0.3, -0.2, 0.1, 0.0]), np.full(4, 0.5)
    # A negligible learning rate: SAC and TD3 update from the first throw, and these throws
    # should show the initial policy, not the toy's pull towards its optimum.
    agent = agents.make(name, exploration=0.2, learning_rate=1e-9)
    h = agent.run(env, 40, seed=0, initial=initial, scale=scale)
    thrown = np.array(h.actions)
    assert np.all(np.abs(thrown - initial) <= 3.0 * 0.5 + 1e-6)  # reach x scale
    # std exploration / reach in [-1, 1]: 0.2 x scale = 0.1 in the env
    spread = np.std(thrown - initial, axis=0)
    assert np.all((spread > 0.05) & (spread < 0.2)), spread
    np.testing.assert_allclose(np.mean(thrown, axis=0), initial, atol=0.06)
    with pytest.raises(ValueError, match="exploration must be > 0"):
        agents.make(name, exploration=0.0)


@pytest.mark.parametrize("name", ["sac", "td3"])
def test_sb3_off_policy_untrained_mean_is_the_first_throw(name):
    """SAC's and TD3's actor heads are zeroed in data units: the untrained deterministic
    policy throws exactly ``initial`` at every target (SB3's own initialisation is ~0.25 of the
    data's spread off per coordinate)."""
    import gymnasium as gym
    import stable_baselines3 as sb3

    from agents.sb3.sb3 import _start_at_first_throw

    env = gym.wrappers.RescaleAction(QuadraticThrowEnv(dim=6), -1.0, 1.0)
    model = {"sac": sb3.SAC, "td3": sb3.TD3}[name]("MlpPolicy", env, seed=0, device="cpu")
    obs = np.array([[1.0, 0.3], [1.5, 0.7]], dtype=np.float32)
    assert np.abs(model.predict(obs, deterministic=True)[0]).max() > 0.01  # SB3's default
    _start_at_first_throw(model, 0.05)
    np.testing.assert_array_equal(model.predict(obs, deterministic=True)[0], 0.0)
    if name == "sac":  # its noise: exactly the given std before the squashing
        import torch

        _, log_std, _ = model.actor.get_action_dist_params(torch.as_tensor(obs))
        np.testing.assert_allclose(log_std.exp().detach().numpy(), 0.05, rtol=1e-6)


def test_data_units_are_the_first_throw_and_the_data_spread_in_the_space():
    from benchmarks.protocol import data_units
    from benchmarks.spaces import FirstThrow, get_space

    roundtrip, v2 = FirstThrow("roundtrip", "AE_s"), "throwing/TalosThrow-v2"
    initial, scale = data_units("cdmp", v2, roundtrip, "D_AE")
    # On a -v2 id: the round trip through v2's AE_s and v2's D_AE spread.
    np.testing.assert_allclose(initial, roundtrip.on(v2).theta(), atol=1e-6)
    cdmp = get_space("cdmp")
    np.testing.assert_allclose(scale, cdmp.exploration_scale(cdmp.make(v2), "D_AE"))
    with pytest.raises(ValueError, match="does not depend on the target"):
        data_units("cdmp", "throwing/TalosThrow-v2", FirstThrow("gpr"), "D_AE")


def test_bench_set_parses_an_optional_number_and_refuses_a_bad_one(tmp_path):
    from benchmarks.cli.bench import _override
    from benchmarks.experiments import agents_x_spaces

    config = _override(agents_x_spaces.Config.quick(), ["sb3_exploration=0.47"])
    assert config.sb3_exploration == 0.47
    assert _override(config, ["sb3_exploration=none"]).sb3_exploration is None
    bad = _override(config, ["sb3_exploration=-1"])
    with pytest.raises(ValueError, match="SB3 exploration"):
        agents_x_spaces.run(bad, tmp_path)
    assert not any(tmp_path.iterdir())  # refused before any cell ran
    import dataclasses

    from benchmarks.experiments import step_vs_episodic

    with pytest.raises(ValueError, match="SB3 exploration"):
        step_vs_episodic.run(
            dataclasses.replace(step_vs_episodic.Config.quick(), sb3_exploration=0.0), tmp_path
        )
    assert not any(tmp_path.iterdir())


def test_the_heldout_run_keeps_an_untuned_ladders_default(monkeypatch):
    """An untuned ladder (``tune_trials=0``) is checked on held-out targets at the same agent
    default; a tuned one at the shipped value where one is shipped (CMA-ES on ``-v3``)."""
    import dataclasses

    from benchmarks.experiments import latent_vs_cdmp as exp
    from benchmarks.tuned_defaults import lookup

    seen: dict = {}

    class Stop(Exception):
        pass

    def rerun(config, runs, runner, values, *args):
        seen.update(values)
        raise Stop

    monkeypatch.setattr(exp, "_rerun", rerun)
    config = dataclasses.replace(exp.Config.quick(), agent="cmaes", tune_trials=0)
    untuned = {k: {"tuned": {"setting": "sigma", "value": 0.5, "untuned": True}} for k in exp.LABELS}
    with pytest.raises(Stop):
        exp._heldout(config, untuned, None)
    assert set(seen) == {"cdmp", "cdmp_cov", "pca", "latent"} and set(seen.values()) == {0.5}
    seen.clear()
    tuned = {k: {"tuned": {"setting": "sigma", "value": 0.5}} for k in exp.LABELS}
    with pytest.raises(Stop):
        exp._heldout(dataclasses.replace(config, tune_trials=20), tuned, None)
    shipped = lookup("cmaes", "cdmp", config.env)["sigma"]["value"]
    assert seen["cdmp"] == shipped != 0.5
