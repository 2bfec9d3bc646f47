"""A family of diverse, valid throws that covers the target area.

Candidate ``i`` of seed ``s`` is a pure function of ``(s, i)``. It is the default throw (a
minimum-jerk swing) changed along two smooth directions and perturbed a little:

- the duration ``tau`` sets the speed and so most of the distance;
- a *shape* ``s`` in [-1, 1] bends the late part of the swing: positive ``s`` lifts the hand
  and rotates the spoon less at the end (a steeper, higher release). The target height at
  which the landing is measured goes with ``s`` (high targets get steep throws, as a thrower
  would choose), so that the throw is close to a function of its target: that is what the
  GPR ``G(D): q -> theta`` needs;
- small smooth random perturbations (correlated over neighbouring basis functions, so they
  never make the jagged weight vectors that break the wrist's velocity limit) keep the
  database diverse.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from throwing_env.env import TARGET_AREA, action_bounds, default_throw
from throwing_env.layout import DEFAULT_LAYOUT


@dataclass(frozen=True)
class ThrowFamily:
    """How candidate throws are drawn."""

    shape_z: float = 25.0
    """Peak change of the late w_z weights at shape s = +-1."""
    shape_rot: float = 18.0
    """Peak change of the late w_rot_y weights at shape s = +-1 (opposite sign to w_z)."""
    shape_jitter: float = 0.15
    """Standard deviation of the shape around the value the target height asks for."""
    noise_xz: float = 5.0
    """Standard deviation of the smooth x and z weight perturbations."""
    noise_rot: float = 4.0
    """Standard deviation of the smooth rot_y weight perturbations."""
    correlation: float = 4.0
    """Correlation length of the perturbations, in basis functions."""
    tau: tuple[float, float] = (0.6, 1.2)
    """Range of the uniformly drawn duration (s)."""

    def candidates(self, seed: int, start: int, stop: int) -> tuple[np.ndarray, np.ndarray]:
        """Candidates ``start..stop-1``: parameters ``(n, 76)`` and targets ``(n, 2)`` whose
        height is where the landing is measured (their distance is not used)."""
        layout, n = DEFAULT_LAYOUT, DEFAULT_LAYOUT.n_basis
        low, high = (b.astype(float) for b in action_bounds())
        idx = np.arange(n)
        kernel = np.exp(-0.5 * (idx[:, None] - idx) ** 2 / self.correlation**2)
        chol = np.linalg.cholesky(kernel + 1e-9 * np.eye(n))
        late = np.exp(-0.5 * ((idx - 0.75 * (n - 1)) / (0.15 * n)) ** 2)  # bump over the late basis
        base = np.array(default_throw(), dtype=float)
        thetas, targets = [], []
        for i in range(start, stop):
            rng = np.random.default_rng([seed, i])
            u = rng.uniform()
            shape = np.clip(2.0 * u - 1.0 + self.shape_jitter * rng.standard_normal(), -1.0, 1.0)
            theta = base.copy()
            theta[layout.w_x] += self.noise_xz * chol @ rng.standard_normal(n)
            theta[layout.w_z] += shape * self.shape_z * late + self.noise_xz * chol @ rng.standard_normal(n)
            theta[layout.w_rot_y] += (
                -shape * self.shape_rot * late + self.noise_rot * chol @ rng.standard_normal(n)
            )
            theta[layout.tau] = rng.uniform(*self.tau)
            thetas.append(np.clip(theta, low, high))
            h0, h1 = TARGET_AREA.height
            targets.append([TARGET_AREA.distance[0], h0 + u * (h1 - h0)])
        return np.array(thetas).reshape(-1, layout.size), np.array(targets).reshape(-1, 2)
