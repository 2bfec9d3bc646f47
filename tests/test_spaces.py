"""The action-space registry: the tutorial's toy space, registered in this process, runs through
``talos-throw learn`` and a ``--quick`` experiment (with parallel workers, which get it with every
cell), on the real env."""

import ast
import json
import re
from pathlib import Path

import numpy as np
import pytest

from benchmarks import spaces
from benchmarks.cli import main


def _blocks() -> list[str]:
    text = (Path(__file__).parents[1] / "docs" / "tutorials.md").read_text()
    return re.findall(r"```python\n(.*?)```", text[text.index("## Add an action space") :], re.S)


def _args(command: str) -> list[str]:
    """The arguments of the tutorial's ``main([...])`` call for ``command``, as written."""
    calls = [n for n in ast.walk(ast.parse(_blocks()[1])) if isinstance(n, ast.Call)]
    (args,) = [a for a in (ast.literal_eval(c.args[0]) for c in calls) if a[0] == command]
    return args


@pytest.fixture
def unit_box():
    namespace: dict = {}
    exec(compile(_blocks()[0], "tutorials.md", "exec"), namespace)
    try:
        yield spaces.get_space("cdmp_unit")
    finally:
        spaces.unregister_space("cdmp_unit")
    assert spaces.registered() == {}


def test_a_registered_space_maps_throws_both_ways(unit_box):
    env = unit_box.make()
    theta = np.array(spaces.default_theta())
    x = unit_box.to_space(env, theta)
    assert x.shape == (1, 76) and np.all(np.abs(x) <= 1)
    np.testing.assert_allclose(unit_box.to_cdmp(env, x)[0], theta, rtol=1e-9, atol=1e-6)
    cdmp = spaces.get_space("cdmp")
    cdmp_env = cdmp.make()
    width = cdmp_env.action_space.high - cdmp_env.action_space.low
    np.testing.assert_allclose(unit_box.exploration_scale(env), 2 * cdmp.exploration_scale(cdmp_env) / width)
    with pytest.raises(ValueError, match="already registered"):
        spaces.register_space(type(unit_box)())
    with pytest.raises(ValueError, match="no batched vector env"):
        unit_box.make(num_envs=2)


def test_a_registered_space_runs_learn_and_a_quick_experiment(unit_box, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    learn = _args("learn")
    assert learn[-2:] == ["--budget", "30"]
    assert main(learn[:-1] + ["4", "--json", "l.json"]) == 0  # a shorter run
    learned = json.loads((tmp_path / "l.json").read_text())
    assert learned["space"] == "cdmp_unit" and 1 <= learned["throws"] <= 4
    assert len(learned["exploration_scale"]) == 76 and max(learned["exploration_scale"]) < 1
    assert main(_args("bench") + ["--workers", "2"]) == 0  # parallel: the space travels with the cells
    summary = json.loads((tmp_path / "results" / "unit" / "agents-x-spaces.json").read_text())
    table = summary["table"]["power"]
    assert set(summary["table"]) == {"power"} and summary["gap_scenario"] == {}
    assert len(table["cdmp_unit"]["per_run"]) == summary["config"]["n_targets"] * summary["config"]["n_seeds"]
    # Every space throws the same first throw at the same targets first.
    assert table["cdmp_unit"]["first_throw_error"] == table["cdmp"]["first_throw_error"]
    assert "cdmp_unit_vs_cdmp" in table["paired"]


def test_tau_fixed_vector_env_throws_as_the_single_one():
    tau = spaces.get_space("tau-fixed")
    first = spaces.default_theta()
    single, vector = tau.make(first=first), tau.make(num_envs=2, first=first)
    weights = tau.to_space(single, np.stack([first, first * 0.98]))
    targets = np.array([[1.3, 0.5], [1.6, 0.4]])
    vector.reset(seed=0, options={"targets": targets})
    final = vector.step(weights.astype(np.float32))[4]["final_info"]
    for i in range(2):
        single.reset(seed=0, options={"target": tuple(targets[i])})
        info = single.step(weights[i].astype(np.float32))[4]
        assert info["valid"] == final["valid"][i] and info["error"] == final["error"][i]
    with pytest.raises(ValueError, match="shape"):
        vector.step(np.zeros((2, 76), dtype=np.float32))


def test_the_residual_space_starts_at_its_zero_for_every_agent():
    """The residual space's first throw is its GPR's throw for the target (zero residual), for
    searches and policies alike; every other space keeps the protocol's same first throw."""
    import dataclasses

    import gymnasium as gym

    from benchmarks.experiments.common import SpaceChoice, space_run
    from benchmarks.protocol import SB3Run, data_units, run_search
    from latent_wrappers.databases import LATEST as newest
    from latent_wrappers.databases import load_gpr

    first = spaces.FirstThrow("roundtrip", "AE_s")  # the default envs use the newest files
    residual = spaces.get_space("residual")
    assert residual.start(first) == spaces.FirstThrow("gpr", gpr="gpr_ae", version=newest)
    assert residual.start(first, spaces.GAP_ENV) == spaces.FirstThrow("gpr", gpr="gpr_real", version=newest)
    assert residual.start(first, spaces.GAP_ENV, gpr="gpr_ae").gpr == "gpr_ae"
    assert spaces.get_space("latent").start(first) == spaces.FirstThrow("roundtrip", "AE_s", version=newest)
    # A policy across targets: the zero residual, the GPR's throw at every target.
    initial, _ = data_units("residual", spaces.DEFAULT_ENV, first, "D_AE")
    assert initial.shape == (76,) and np.all(initial == 0)
    cell = SB3Run.of("ppo", "residual", spaces.DEFAULT_ENV, 0, 10, {}, first, "D_AE")
    assert (cell.first, cell.first_codec) == ("gpr", None)
    with pytest.raises(ValueError, match="does not depend on the target"):
        data_units("latent", spaces.DEFAULT_ENV, spaces.FirstThrow("gpr"), "D_AE")
    # A per-target search on the reality gap: the "real" GPR's throw for its target, at zero.
    target = (1.4, 0.5)
    base = space_run("power", SpaceChoice("residual", spaces.GAP_ENV), first, 2, "D_s", target)
    assert base.first_throw == spaces.FirstThrow("gpr", gpr="gpr_real", version=newest)
    assert base.first_gpr == "gpr_real"
    env = residual.make(spaces.GAP_ENV)
    assert np.all(residual.initial(env, base.first_throw, target) == 0)
    run = dataclasses.replace(base, target=list(target), seed=3, settings={"sigma": 0.5})
    result = run_search(run)
    real = gym.make(spaces.GAP_ENV)
    real.reset(seed=run.seed, options={"target": target})
    info = real.step(load_gpr("gpr_real").predict(np.array(target)).astype(np.float32))[4]
    assert np.isfinite(info["error"])
    assert result["first_throw_error"] == pytest.approx(info["error"], abs=1e-9)


@pytest.mark.parametrize("version", ["v2", "v3"])
def test_first_throws_and_scales_use_the_files_of_the_envs_version(version):
    """On a ``-v2`` id the first throw's codec and GPR and the exploration scale's database are
    v2's files, as the ``-v2`` latent ids' own; on ``-v3`` the newest."""
    from latent_wrappers.databases import data_dir, load_database, load_gpr
    from latent_wrappers.envs import resolve_codec

    nominal, gap = f"throwing/TalosThrow-{version}", f"throwing/TalosThrowRealityGap-{version}"
    assert spaces.own_gpr(gap) == "gpr_real" and spaces.own_gpr(nominal) == "gpr_ae"
    codec = resolve_codec("AE_s", version=version)
    roundtrip = spaces.get_space("latent").start(spaces.FirstThrow("roundtrip", "AE_s"), nominal)
    low, high = (b.astype(np.float32).astype(float) for b in (codec.latent_low, codec.latent_high))
    expected = codec.decode(np.clip(codec.encode(spaces.default_theta()), low, high))
    np.testing.assert_array_equal(roundtrip.theta(), expected)
    target = np.array([1.2, 0.4])
    gpr = spaces.get_space("residual").start(spaces.FirstThrow(), gap)
    np.testing.assert_array_equal(gpr.theta(target), load_gpr("gpr_real", data_dir(version)).predict(target))
    cdmp = spaces.get_space("cdmp")
    env = cdmp.make(nominal)
    width = (env.action_space.high - env.action_space.low).astype(float)
    spread = load_database("D_AE", data_dir(version)).theta.std(axis=0)
    np.testing.assert_array_equal(cdmp.exploration_scale(env), np.maximum(spread, spaces.SCALE_FLOOR * width))
    other = load_database("D_AE", data_dir("v3" if version == "v2" else "v2")).theta.std(axis=0)
    assert not np.allclose(spread, other)  # the two versions' files differ: the check can fail
