"""Shared pytest marks."""

import pytest

# Noise-free synthetic data and tiny builds (4 throws in D_r): the GP's noise level or a
# length scale ends at its bound, where L-BFGS-B stops with ABNORMAL line search. Expected
# here; the shipped fits end well inside the bounds (see docs/databases.md).
GP_AT_BOUNDS = [
    pytest.mark.filterwarnings("ignore:lbfgs failed to converge:sklearn.exceptions.ConvergenceWarning"),
    pytest.mark.filterwarnings("ignore:The optimal value found for:sklearn.exceptions.ConvergenceWarning"),
]


def gp_at_bounds(test):
    for mark in GP_AT_BOUNDS:
        test = mark(test)
    return test
