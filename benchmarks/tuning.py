"""Equal-budget tuning of each (agent, space)'s settings with Optuna (optional extra ``tune``).

Every (agent, space) gets the same number of trials per range (a range whose best value sits at
its edge is widened and tuned again, with as many trials); a trial runs the agent with one value of
its scalar on the tuning targets (disjoint from the evaluation targets) and scores the mean
throws to the first hit (a miss counts as budget + 1). The trials' runs are sweep cells
(cached per cell), the study lives in ``out/tuning.db`` (SQLite): a rerun resumes both. The
sensitivity curve (score against the scalar, every trial) is returned for the report.
Several settings can be tuned together in one study (:func:`tune_joint`: SB3's learning rate
and initial noise), the edge rule applied to each; :func:`tune` is its one-setting case. A study's
trials run one after another; several studies run side by side (:func:`tune_joint_steps`,
:func:`tune_concurrently`), each getting the record it gets alone. Each trial's sampler is
seeded by the study's seed and the trial's place in it, so a resumed study equals an
uninterrupted one.

A trial that keeps its per-target scores (the episodic agents' tunings) gets a 95 % interval of
its score, bootstrapped over the targets. The best value's interval either excludes every other
value tried far from it, or the curve is *flat*: the values whose intervals overlap the best's
(its indistinguishable values) span more than a factor :data:`FLAT_FACTOR`, and ``flat_range``
holds the lowest and the highest of them. Any value in a flat range is as good a choice as the
best on the tuning targets, so a verdict that rests on the choice is checked at both ends
(``bench latent-vs-cdmp``). Tunings without per-target scores (SB3's grid error) have
``flat`` None: not assessed.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable, Generator, Hashable, Mapping
from pathlib import Path
from typing import Any, TypeVar

import numpy as np


def _optuna():
    try:
        import optuna
    except ImportError as error:
        raise ImportError("tuning needs optuna: pip install 'talos-throwing[tune]'") from error
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    return optuna


EDGE = 0.1
"""A tuned value within this fraction of the (log) range of one of its ends is at the edge."""
WIDEN = 10.0
"""Factor by which a range is widened on the side where the tuned value sat."""
FLAT_FACTOR = 2.0
"""A curve is flat when the values indistinguishable from the best span more than this factor
(neighbours of the best within it are the best's own neighbourhood, not rivals)."""
BOOTSTRAP_REPS = 2000
"""Bootstrap resamples of the targets for a trial's score interval."""


def score_interval(scores: Any, reps: int = BOOTSTRAP_REPS, seed: int = 0) -> list[float]:
    """95 % percentile interval of the mean of per-target ``scores``, resampling the targets."""
    x = np.asarray(scores, dtype=float)
    rng = np.random.default_rng(seed)
    means = x[rng.integers(0, len(x), (reps, len(x)))].mean(axis=1)
    return [float(q) for q in np.quantile(means, [0.025, 0.975])]


def flatness(values: list[float], intervals: list[list[float]], best: int) -> dict[str, Any]:
    """Whether a curve is flat around trial ``best``: the values whose ``intervals`` overlap the
    best's, and ``flat_range`` = [lowest, highest] of them when they span more than
    :data:`FLAT_FACTOR` (else None: the best value is distinguishable from the rest)."""
    lo, hi = intervals[best]
    same = [v for v, (a, b) in zip(values, intervals, strict=True) if a <= hi and b >= lo]
    flat = max(same) / min(same) > FLAT_FACTOR
    return {"flat": flat, "flat_range": [min(same), max(same)] if flat else None}


def tune(
    study_name: str,
    setting: str,
    low: float,
    high: float,
    score: Callable[[float], Any],
    out: Path,
    n_trials: int,
    seed: int = 0,
    identity: dict[str, Any] | None = None,
    max_widen: int = 3,
) -> dict[str, Any]:
    """Minimise ``score(value)`` over ``value`` log-uniform in ``[low, high]``: the one-setting
    case of :func:`tune_joint` (its result format: ``setting``, ``value``, ``range``,
    ``at_range_edge`` a bool, ``sensitivity`` with ``value`` per trial; ``ranges_tried`` lists
    ``[low, high]`` per study)."""
    return tune_joint(
        study_name,
        {setting: (low, high)},
        lambda values: score(values[setting]),
        out,
        n_trials,
        seed,
        identity,
        max_widen,
    )


def tune_joint(
    study_name: str,
    ranges: dict[str, tuple[float, float]],
    score: Callable[[dict[str, float]], Any],
    out: Path,
    n_trials: int,
    seed: int = 0,
    identity: dict[str, Any] | None = None,
    max_widen: int = 3,
) -> dict[str, Any]:
    """Minimise ``score({name: value})`` over the settings of ``ranges``, each log-uniform in its
    own ``(low, high)``, in one Optuna study of ``n_trials`` trials (TPE after a random first
    half). ``score`` returns a number or per-target scores (their mean is minimised; each trial
    then gets an interval and the curve a flatness, see the module docstring).

    The edge rule, per setting: a setting whose best value sits at one of its range's ends chose
    that value, not the data, so its range is widened by :data:`WIDEN` on that side (every such
    setting at once) and a new study of ``n_trials`` trials runs on the new ranges, up to
    ``max_widen`` times. Studies resume from ``out/tuning.db`` by ``study_name`` + a hash of
    the ranges and ``identity`` (the same cells).

    One setting gives :func:`tune`'s result. Several give ``settings`` (their names, in order),
    ``values`` {name: best value}, ``ranges`` {name: [low, high]} of the last study,
    ``at_range_edge`` {name: bool} (still true where the last range ends at an edge),
    ``ranges_tried`` (one {name: [low, high]} per study), ``flat`` and ``flat_range`` per name
    (None: not assessed), and ``sensitivity``: every trial's ``values`` {name: [...]} and score
    (``mean_throws_to_hit``, the minimised mean), with ``ci95`` where the trials kept per-target
    scores; besides ``score``, ``n_trials``, ``study`` and, with intervals, ``score_ci95`` and
    ``targets_per_trial``."""
    return _drive(tune_joint_steps(study_name, ranges, out, n_trials, seed, identity, max_widen), score)


K = TypeVar("K", bound=Hashable)
Steps = Generator[dict[str, float], Any, dict[str, Any]]
"""A tuning run step by step (:func:`tune_joint_steps`): it yields each trial's settings, is
sent that trial's score, and returns the tuning's record."""


def tune_joint_steps(
    study_name: str,
    ranges: dict[str, tuple[float, float]],
    out: Path,
    n_trials: int,
    seed: int = 0,
    identity: dict[str, Any] | None = None,
    max_widen: int = 3,
) -> Steps:
    """:func:`tune_joint` one trial at a time: a generator that yields each trial's settings
    ``{name: value}``, takes its score by ``send`` and returns the record. Each study is
    sequential, so driving several of them side by side (:func:`tune_concurrently`) gives
    every one the record it gets alone."""
    bounds = {name: [lo, hi] for name, (lo, hi) in ranges.items()}
    if not bounds:
        raise ValueError("tune_joint needs at least one setting to tune")
    tried = []
    while True:
        result = yield from _study(study_name, bounds, out, n_trials, seed, identity)
        tried.append({name: list(b) for name, b in bounds.items()})
        if not any(result["edges"].values()) or len(tried) > max_widen:
            break
        for name, at_edge in result["edges"].items():
            if not at_edge:
                continue
            low, high = bounds[name]
            value = result["values"][name]
            if np.log(value / low) < np.log(high / value):
                bounds[name][0] = low / WIDEN
            else:
                bounds[name][1] = high * WIDEN
    return _result(result, tried)


def _drive(steps: Steps, score: Callable[[dict[str, float]], Any]) -> dict[str, Any]:
    """Run one tuning's steps, scoring each trial with ``score`` as it comes."""
    return tune_concurrently({0: steps}, lambda trials: [score(values) for _, values in trials])[0]


def tune_concurrently(
    steps: Mapping[K, Steps],
    evaluate: Callable[[list[tuple[K, dict[str, float]]]], list[Any]],
) -> dict[K, dict[str, Any]]:
    """Drive several tunings (:func:`tune_joint_steps`, by key) side by side: each round takes
    the next trial of every unfinished one and scores them together, ``evaluate([(key,
    settings), ...])`` returning the scores in order (one sweep call for all, so their trainings
    run in parallel). Each study stays sequential, so every record equals the one it gets
    alone. Returns the records by key, in the order of ``steps``."""
    results: dict[K, dict[str, Any]] = {}
    pending: dict[K, dict[str, float]] = {}
    try:
        for key, run in steps.items():
            try:
                pending[key] = next(run)
            except StopIteration as stop:
                results[key] = stop.value
        while pending:
            trials = list(pending.items())
            scores = evaluate(trials)
            if len(scores) != len(trials):
                raise ValueError(f"evaluate returned {len(scores)} scores for {len(trials)} trials")
            for (key, _), score in zip(trials, scores, strict=True):
                try:
                    pending[key] = steps[key].send(score)
                except StopIteration as stop:
                    results[key] = stop.value
                    del pending[key]
    finally:  # an interrupted trial is recorded as failed (as study.optimize does)
        for run in steps.values():
            run.close()
    return {key: results[key] for key in steps}


def _result(study: dict[str, Any], tried: list[dict[str, list[float]]]) -> dict[str, Any]:
    """The tuning's record from its last study and every range tried (see :func:`tune_joint`)."""
    names = list(study["values"])
    tail: dict[str, Any] = {k: study[k] for k in ("score_ci95", "targets_per_trial") if k in study}
    if len(names) == 1:  # tune()'s format, key for key
        (name,) = names
        sensitivity = {"value": study["trial_values"][name], "mean_throws_to_hit": study["scores"]}
        if "ci95" in study:
            sensitivity["ci95"] = study["ci95"]
        return {
            "setting": name,
            "value": study["values"][name],
            "score": study["score"],
            "n_trials": study["n_trials"],
            "range": study["ranges"][name],
            "sensitivity": sensitivity,
            "study": study["study"],
            "at_range_edge": study["edges"][name],
            **tail,
            "flat": study["flat"][name],
            "flat_range": study["flat_range"][name],
            "ranges_tried": [t[name] for t in tried],
        }
    sensitivity = {"values": study["trial_values"], "mean_throws_to_hit": study["scores"]}
    if "ci95" in study:
        sensitivity["ci95"] = study["ci95"]
    return {
        "settings": names,
        "values": study["values"],
        "score": study["score"],
        "n_trials": study["n_trials"],
        "ranges": study["ranges"],
        "sensitivity": sensitivity,
        "study": study["study"],
        "at_range_edge": study["edges"],
        **tail,
        "flat": study["flat"],
        "flat_range": study["flat_range"],
        "ranges_tried": tried,
    }


def chosen(tuned: dict[str, Any]) -> dict[str, float]:
    """The settings a tuning chose, ``{name: value}``, for one setting or several."""
    if "values" in tuned:
        return dict(tuned["values"])
    return {tuned["setting"]: tuned["value"]}


def describe(tuned: dict[str, Any]) -> str:
    """The chosen settings as ``name=value, ...`` (3 significant digits), for tables."""
    return ", ".join(f"{name}={value:.3g}" for name, value in chosen(tuned).items())


def _study_name(study_name: str, bounds: dict[str, list[float]], identity: dict[str, Any] | None) -> str:
    """The study's name: ``study_name`` + a hash of its ranges and ``identity``. One setting keeps
    its key ``{"setting", "low", "high", **identity}``, so its studies (and caches) stay those
    of the one-setting tunings before joint tuning existed."""
    if len(bounds) == 1:
        ((setting, (low, high)),) = bounds.items()
        fields: dict[str, Any] = {"setting": setting, "low": low, "high": high}
    else:
        fields = {"settings": bounds}
    key = json.dumps({**fields, **(identity or {})}, sort_keys=True)
    return f"{study_name}-{hashlib.sha256(key.encode()).hexdigest()[:12]}"


def _study(
    study_name: str,
    bounds: dict[str, list[float]],
    out: Path,
    n_trials: int,
    seed: int,
    identity: dict[str, Any] | None,
) -> Steps:
    optuna = _optuna()
    name = _study_name(study_name, bounds, identity)
    out.mkdir(parents=True, exist_ok=True)

    def sampler(k: int):
        # The sampler of the study's k-th completed trial, seeded by (seed, k): a study resumed
        # after an interruption draws what an uninterrupted one draws (one sampler's own random
        # stream would start again at the resume). TPE after a random first half.
        trial_seed = int(np.random.SeedSequence([seed, k]).generate_state(1)[0])
        return optuna.samplers.TPESampler(seed=trial_seed, n_startup_trials=max(1, n_trials // 2))

    study = optuna.create_study(
        study_name=name,
        storage=f"sqlite:///{(out / 'tuning.db').resolve()}",
        sampler=sampler(0),
        direction="minimize",
        load_if_exists=True,
    )
    done = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    for k in range(len(done), n_trials):  # ask / tell, one trial at a time
        study.sampler = sampler(k)
        trial = study.ask()
        values = {s: trial.suggest_float(s, lo, hi, log=True) for s, (lo, hi) in bounds.items()}
        try:
            scored = yield values
        except BaseException:  # closed or interrupted before its score came back
            study.tell(trial, state=optuna.trial.TrialState.FAIL)
            raise
        if np.ndim(scored) != 0:
            trial.set_user_attr("scores", [float(x) for x in np.ravel(scored)])
        study.tell(trial, float(np.mean(scored)))
    done = sorted(
        (t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE), key=lambda t: t.number
    )[:n_trials]
    best = min(done, key=lambda t: (t.value, t.number))
    trials = sorted(done, key=lambda t: (*(float(t.params[s]) for s in bounds), t.number))
    trial_values = {s: [float(t.params[s]) for t in trials] for s in bounds}
    values = {s: float(best.params[s]) for s in bounds}
    edges = {}
    for s, (low, high) in bounds.items():
        edge = np.log(high / low) * EDGE
        edges[s] = bool(np.log(values[s] / low) < edge or np.log(high / values[s]) < edge)
    result: dict[str, Any] = {
        "values": values,
        "score": float(best.value),
        "n_trials": len(done),
        "ranges": {s: list(b) for s, b in bounds.items()},
        "trial_values": trial_values,
        "scores": [float(t.value) for t in trials],
        "study": name,
        "edges": edges,
    }
    if all("scores" in t.user_attrs for t in trials):
        intervals = [score_interval(t.user_attrs["scores"], seed=seed) for t in trials]
        b = trials.index(best)
        result.update(ci95=intervals, score_ci95=intervals[b])
        result["targets_per_trial"] = len(best.user_attrs["scores"])
        flat = {s: flatness(trial_values[s], intervals, b) for s in bounds}
        result.update(flat={s: f["flat"] for s, f in flat.items()})
        result.update(flat_range={s: f["flat_range"] for s, f in flat.items()})
    else:
        result.update(flat=dict.fromkeys(bounds), flat_range=dict.fromkeys(bounds))
    return result


def _curves(t: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """A tuning's curve per setting: every trial's value of it (``x``), its score (``y``), the
    chosen value, the flat range, the (last) range, the intervals and whether other settings
    moved with it."""
    sens = t["sensitivity"]
    joint = "values" in t
    xs = sens["values"] if joint else {t["setting"]: sens["value"]}
    return {
        name: {
            "x": np.array(x),
            "y": np.array(sens["mean_throws_to_hit"]),
            "ci95": np.array(sens["ci95"]) if "ci95" in sens else None,
            "value": chosen(t)[name],
            "flat_range": t["flat_range"][name] if joint else t.get("flat_range"),
            "range": t["ranges"][name] if joint else t["range"],
            "joint": joint,
        }
        for name, x in xs.items()
    }


def plot_sensitivity(path: Path, tuned: dict[str, dict[str, Any]], budget: int, title: str = "") -> Path:
    """Score against each tuned setting, the chosen values marked (stars): one panel per agent
    (labels ``"agent/space"``; plain space labels make one panel), one curve per space, and an
    agent that tuned several settings together (SB3: learning rate and initial noise) gets one
    panel per setting, each trial a point at its value of that setting (the other settings
    varied with it, so its points are not joined); the x axis spans the ranges searched."""
    from benchmarks.plots import pyplot, save_figure

    by_agent: dict[str, dict[str, dict[str, Any]]] = {}
    for label, t in tuned.items():
        agent, _, space = label.rpartition("/")
        by_agent.setdefault(agent, {})[space] = t
    panels: dict[tuple[str, str], dict[str, dict[str, Any]]] = {}
    joint_agents = set()
    for agent, tunings in by_agent.items():
        for space, t in tunings.items():
            if not t["sensitivity"].get("values", t["sensitivity"].get("value")):  # untuned: nothing to draw
                panels.setdefault((agent, t["setting"]), {})
                continue
            for name, curve in _curves(t).items():
                panels.setdefault((agent, name), {})[space] = dict(curve, tuning=t)
                if curve["joint"]:
                    joint_agents.add(agent)
    plt = pyplot()
    cols = min(3, len(panels))
    rows = -(-len(panels) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.8 * cols, 3.8 * rows), squeeze=False)
    for ax in axes.flat[len(panels) :]:
        ax.set_visible(False)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for ax, ((agent, setting), curves) in zip(axes.flat, panels.items(), strict=False):  # spare axes hidden
        score_name = "mean throws to the first hit, tuning targets"
        tunings = by_agent[agent]
        for space, c in curves.items():
            t = c["tuning"]
            colour = colours[list(tunings).index(space) % len(colours)]  # one colour per space
            order = np.argsort(c["x"], kind="stable")
            x, y = c["x"][order], c["y"][order]
            flat = f", flat {c['flat_range'][0]:.3g}-{c['flat_range'][1]:.3g}" if c["flat_range"] else ""
            style = "o" if c["joint"] else "o-"
            ax.plot(x, y, style, ms=3, color=colour, label=f"{space} ({c['value']:.3g}{flat})")
            if c["ci95"] is not None:  # 95 % intervals over the tuning targets
                ci = c["ci95"][order]
                yerr = np.clip([y - ci[:, 0], ci[:, 1] - y], 0, None)
                ax.errorbar(x, y, yerr=yerr, fmt="none", capsize=2, color=colour)
            if c["flat_range"]:
                ax.axvspan(*c["flat_range"], color=colour, alpha=0.08)
            ax.plot([c["value"]], [t["score"]], "*", ms=13, color=colour)
            score_name = t.get("score_name", score_name)
        if any("score_name" in t for t in tunings.values()):  # SB3: an error in m, 1000 = no landing
            ax.set_yscale("log")
        else:
            ax.axhline(budget + 1, color="r", ls=":", label="no hit (budget + 1)")
        ax.set_xscale("log")
        if curves:  # the whole range searched: where the chosen values sit in it (the edge rule)
            ax.set_xlim(
                min(c["range"][0] for c in curves.values()), max(c["range"][1] for c in curves.values())
            )
        ax.set_xlabel(f"tuned {setting}")
        ax.set_ylabel(score_name)
        name = f"{agent}: {setting}" if agent in joint_agents else agent
        ax.set_title(name or title or "sensitivity of the tuning")
        ax.legend(fontsize=7)
    if len(panels) > 1:
        fig.suptitle(title)
    fig.tight_layout()
    save_figure(fig, path)
    return path
