"""Gaussian-process regression from throw targets to throw parameters, ``G(D): q -> theta``.

Built on scikit-learn's ``GaussianProcessRegressor`` (paper, Appendix B): targets are
standardised on the way in, all 76 outputs are standardised (``normalize_y``) and share one
kernel whose hyperparameters maximise the marginal likelihood.

Kernels: ``"rbf"`` (default) is ``C * RBF(l_d, l_h) + White``, an anisotropic squared
exponential plus white noise; ``"paper"`` is eq. A12, ``sigma_f^2 sum_i exp(-(q_i -
q_i')^2 / (2 l_i^2))`` (a sum of one-dimensional squared exponentials) plus white noise.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import RBF, ConstantKernel, Hyperparameter, Kernel, WhiteKernel

from latent_wrappers import storage

KERNELS = ("rbf", "paper")


class AdditiveRBF(Kernel):
    """``sum_i exp(-(x_i - x_i')^2 / (2 l_i^2))`` over the input dimensions (paper, eq. A12)."""

    def __init__(self, length_scale=(1.0, 1.0), length_scale_bounds=(1e-2, 1e2)):
        self.length_scale = length_scale
        self.length_scale_bounds = length_scale_bounds

    @property
    def hyperparameter_length_scale(self):
        return Hyperparameter("length_scale", "numeric", self.length_scale_bounds, len(self.length_scale))

    def __call__(self, X, Y=None, eval_gradient=False):
        X = np.atleast_2d(X)
        ell = np.asarray(self.length_scale, dtype=float)
        Y = X if Y is None else np.atleast_2d(Y)
        diff = (X[:, None, :] - Y[None, :, :]) / ell  # (n, m, d)
        terms = np.exp(-0.5 * diff**2)
        K = terms.sum(axis=-1)
        if not eval_gradient:
            return K
        if Y is not X and Y is not None and not np.shares_memory(X, Y):
            raise ValueError("gradient only available when Y is None")
        # d/d log(l_i) of exp(-0.5 d_i^2 / l_i^2) = terms_i * d_i^2 / l_i^2
        return K, terms * diff**2

    def diag(self, X):
        return np.full(np.atleast_2d(X).shape[0], float(len(self.length_scale)))

    def is_stationary(self):
        return True


def make_kernel(name: str) -> Kernel:
    if name == "rbf":
        return ConstantKernel(1.0, (1e-3, 1e5)) * RBF([1.0, 1.0], (1e-2, 1e3)) + WhiteKernel(
            1e-2, (1e-10, 1.0)
        )
    if name == "paper":
        return ConstantKernel(1.0, (1e-3, 1e5)) * AdditiveRBF([1.0, 1.0], (1e-2, 1e3)) + WhiteKernel(
            1e-2, (1e-10, 1.0)
        )
    raise ValueError(f"unknown kernel {name!r}; choose one of {KERNELS}")


class ThrowGPR:
    """``G(D)``: predicts the 76 throw parameters for a target ``(distance, height)``."""

    def __init__(
        self, kernel: str = "rbf", n_restarts: int = 1, seed: int = 0, max_fit_points: int = 250
    ) -> None:
        make_kernel(kernel)  # validates the name
        self.kernel_name, self.n_restarts, self.seed = kernel, n_restarts, seed
        self.max_fit_points = max_fit_points
        self._gp: GaussianProcessRegressor | None = None
        self.source = ""

    def fit(self, q: np.ndarray, theta: np.ndarray, source: str = "") -> ThrowGPR:
        """Fit to targets ``q`` ``(n, 2)`` and parameters ``theta`` ``(n, d)``.

        Hyperparameters maximise the marginal likelihood of at most ``max_fit_points`` of the
        throws (a seeded random subset: the likelihood's gradient costs ``n^2 d`` memory and
        time); the GP is then conditioned on all of them with those hyperparameters.
        """
        q, theta = _check_xy(q, theta)
        self._q_mean, self._q_std = q.mean(axis=0), q.std(axis=0) + 1e-12
        x = (q - self._q_mean) / self._q_std
        subset = np.arange(len(x))
        if len(x) > self.max_fit_points:
            subset = np.sort(
                np.random.default_rng(self.seed).choice(len(x), self.max_fit_points, replace=False)
            )
        tuned = GaussianProcessRegressor(
            make_kernel(self.kernel_name),
            normalize_y=True,
            n_restarts_optimizer=self.n_restarts,
            random_state=self.seed,
        ).fit(x[subset], theta[subset])
        self._gp = GaussianProcessRegressor(tuned.kernel_, normalize_y=True, optimizer=None).fit(x, theta)
        self.source = source
        return self

    @property
    def fitted(self) -> bool:
        return self._gp is not None

    def _require(self) -> GaussianProcessRegressor:
        if self._gp is None:
            raise ValueError("this ThrowGPR is not fitted: call fit() or ThrowGPR.load()")
        return self._gp

    def predict(self, q: np.ndarray, return_std: bool = False):
        """Mean parameters ``(B, 76)`` (or ``(76,)`` for one target); with ``return_std`` also
        the predictive standard deviation of each parameter, same shape."""
        gp = self._require()
        q = np.asarray(q, dtype=float)
        single = q.ndim == 1
        q2 = np.atleast_2d(q)
        if q2.shape[1] != 2 or not np.all(np.isfinite(q2)):
            raise ValueError(f"targets must be finite (distance, height) pairs, got shape {q.shape}")
        x = (q2 - self._q_mean) / self._q_std
        if return_std:
            mean, std = gp.predict(x, return_std=True)
            return (mean[0], std[0]) if single else (mean, std)
        mean = gp.predict(x)
        return mean[0] if single else mean

    @property
    def kernel(self) -> Kernel:
        return self._require().kernel_

    # --------------------------------------------------------------- storage
    def save(self, path: str | os.PathLike) -> Path:
        gp = self._require()
        arrays = {
            "q_train": gp.X_train_ * self._q_std + self._q_mean,
            "theta_train": gp.y_train_ * gp._y_train_std + gp._y_train_mean,
            "kernel_theta": gp.kernel_.theta,
        }
        meta = {"kernel": self.kernel_name, "source": self.source, "kernel_repr": repr(gp.kernel_)}
        return storage.save(path, "gpr", arrays, meta)

    @classmethod
    def load(cls, path: str | os.PathLike) -> ThrowGPR:
        arrays, meta = storage.load(path, "gpr")
        model = cls(kernel=meta["kernel"])
        kernel = make_kernel(meta["kernel"]).clone_with_theta(arrays["kernel_theta"])
        q, theta = arrays["q_train"], arrays["theta_train"]
        model._q_mean, model._q_std = q.mean(axis=0), q.std(axis=0) + 1e-12
        model._gp = GaussianProcessRegressor(kernel, normalize_y=True, optimizer=None).fit(
            (q - model._q_mean) / model._q_std, theta
        )
        model.source = meta.get("source", "")
        return model


def _check_xy(q: np.ndarray, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    q, theta = np.asarray(q, dtype=float), np.asarray(theta, dtype=float)
    if q.ndim != 2 or q.shape[1] != 2:
        raise ValueError(f"q must have shape (n, 2), got {q.shape}")
    if theta.ndim != 2 or theta.shape[0] != q.shape[0]:
        raise ValueError(f"theta must have shape ({q.shape[0]}, d), got {theta.shape}")
    if len(q) < 3:
        raise ValueError(f"need at least 3 training throws, got {len(q)}")
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(theta))):
        raise ValueError("training data contains NaN or inf values")
    return q, theta
