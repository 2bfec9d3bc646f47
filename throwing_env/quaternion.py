"""Unit-quaternion helpers, vectorised over leading axes.

Quaternions are stored scalar-first, ``[w, x, y, z]``, as in MuJoCo and in the paper's
reference [42] (Ude et al., 2014). Every function broadcasts over leading axes.
"""

from __future__ import annotations

import numpy as np

_EPS = 1e-12


def multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a * b``."""
    aw, ax, ay, az = np.moveaxis(np.asarray(a, dtype=float), -1, 0)
    bw, bx, by, bz = np.moveaxis(np.asarray(b, dtype=float), -1, 0)
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


def conjugate(q: np.ndarray) -> np.ndarray:
    """Conjugate ``[w, -v]`` (the inverse of a unit quaternion)."""
    q = np.asarray(q, dtype=float)
    return np.concatenate([q[..., :1], -q[..., 1:]], axis=-1)


def log(q: np.ndarray) -> np.ndarray:
    """Quaternion logarithm of a unit quaternion, a 3-vector (half the rotation vector).

    No shortest-path sign flip is applied (Ude et al.'s definition): ``log(-q) != log(q)``,
    so a trajectory integrated through it stays continuous on the double cover.
    """
    q = np.asarray(q, dtype=float)
    w = np.clip(q[..., 0], -1.0, 1.0)
    v = q[..., 1:]
    norm_v = np.linalg.norm(v, axis=-1)
    scale = np.where(norm_v > _EPS, np.arccos(w) / np.maximum(norm_v, _EPS), 1.0)
    return v * scale[..., None]


def exp(r: np.ndarray) -> np.ndarray:
    """Quaternion exponential of a 3-vector ``r`` (``exp(r) = [cos|r|, sin|r| r/|r|]``)."""
    r = np.asarray(r, dtype=float)
    angle = np.linalg.norm(r, axis=-1)
    # sin(a)/a -> 1 for small a; np.sinc(x) = sin(pi x)/(pi x).
    sinc = np.sinc(angle / np.pi)
    return np.concatenate([np.cos(angle)[..., None], r * sinc[..., None]], axis=-1)


def about_axis(angle: np.ndarray | float, axis: np.ndarray) -> np.ndarray:
    """Quaternion of a rotation by ``angle`` (rad) about the unit vector ``axis``."""
    angle = np.asarray(angle, dtype=float)
    return exp(0.5 * angle[..., None] * np.asarray(axis, dtype=float))


def rotation_vector(q_to: np.ndarray, q_from: np.ndarray) -> np.ndarray:
    """``2 log(q_to * conj(q_from))``: the rotation vector taking ``q_from`` to ``q_to``."""
    return 2.0 * log(multiply(q_to, conjugate(q_from)))


def make_continuous(q: np.ndarray) -> np.ndarray:
    """Flip signs along axis -2 so that consecutive quaternions have a positive dot product."""
    q = np.array(q, dtype=float, copy=True)
    dots = np.sum(q[..., 1:, :] * q[..., :-1, :], axis=-1)
    flips = np.cumprod(np.where(dots < 0.0, -1.0, 1.0), axis=-1)
    q[..., 1:, :] *= flips[..., None]
    return q
