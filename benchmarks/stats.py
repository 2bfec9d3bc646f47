"""Statistics of throws-to-hit between action spaces: one-way ANOVA (the paper's test) and
Mann-Whitney U (``scipy``), the interquartile mean with stratified bootstrap confidence
intervals and performance profiles (``rliable``, optional extra ``bench``). Scores are
throws to the first hit; a miss counts as ``budget + 1``. Runs are arranged ``(seeds,
targets)``: the bootstrap resamples seeds within each target (rliable's stratification)."""

from __future__ import annotations

import warnings

import numpy as np


def _rliable():
    try:
        from rliable import library as rly
        from rliable import metrics
    except Exception as error:  # ImportError, or arch < 8 failing against pandas 3 at import
        raise ImportError(
            "the benchmark statistics need rliable: pip install 'talos-throwing[bench]' "
            "(rliable 1.2 needs arch < 8, and arch 7 needs pandas < 3)"
            f" ({type(error).__name__}: {error})"
        ) from error
    return rly, metrics


def require_rliable() -> None:
    """Fail before a long run, not after it, when the statistics cannot be computed."""
    _rliable()


def tests(a: np.ndarray, b: np.ndarray) -> dict[str, float | None]:
    """ANOVA and two-sided Mann-Whitney U p-values between two samples (None when undefined)."""
    from scipy.stats import f_oneway, mannwhitneyu

    a, b = np.ravel(a).astype(float), np.ravel(b).astype(float)
    if len(a) < 2 or len(b) < 2 or (a.std() + b.std()) == 0:
        return {"anova_p": None, "mannwhitney_p": None}
    anova = f_oneway(a, b).pvalue
    mwu = mannwhitneyu(a, b, alternative="two-sided").pvalue
    return {
        "anova_p": float(anova) if np.isfinite(anova) else None,
        "mannwhitney_p": float(mwu) if np.isfinite(mwu) else None,
    }


def iqm_and_profiles(scores: dict[str, np.ndarray], budget: int, reps: int = 2000, seed: int = 0) -> dict:
    """IQM of throws-to-hit with 95 % stratified bootstrap CIs per space, and performance
    profiles: the fraction of runs that hit within t throws, t = 1 .. budget, with CIs."""
    rly, metrics = _rliable()
    # rliable scores are higher-is-better: negate throws, and t + 0.5 puts "hit at t" inside.
    neg = {k: -np.asarray(v, dtype=float) for k, v in scores.items()}
    np.random.seed(seed)  # noqa: NPY002  (rliable's profile bootstrap draws from the global one)
    taus = np.arange(1, budget + 1)
    with warnings.catch_warnings():  # arch 7 deprecates the random_state rliable 1.2 passes
        warnings.simplefilter("ignore", FutureWarning)
        point, interval = rly.get_interval_estimates(
            neg,
            lambda x: np.array([metrics.aggregate_iqm(x)]),
            reps=reps,
            random_state=np.random.RandomState(seed),
        )
        profiles, profile_cis = rly.create_performance_profile(neg, -(taus + 0.5), reps=min(reps, 200))
    iqm = {
        k: {"value": float(-point[k][0]), "ci95": [float(-interval[k][1][0]), float(-interval[k][0][0])]}
        for k in scores
    }
    profile = {
        "throws": taus.tolist(),
        **{
            k: {
                "fraction": profiles[k].tolist(),
                "ci95": [profile_cis[k][0].tolist(), profile_cis[k][1].tolist()],
            }
            for k in scores
        },
    }
    return {"iqm": iqm, "performance_profile": profile}
