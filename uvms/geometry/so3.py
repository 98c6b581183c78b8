"""Rotations SO(3): the hat operator (eq. 2.16), the cross product, exp and log of rotation matrices.

The compiled functions are the ones the kernels call (LLVM inlines the small ones where it pays;
numba-level ``inline="always"`` made every caller retype them and cost a fifth of the first
start's compile time); they are callable from Python as well. exp and log go through the unit
quaternion (``uvms.geometry.quaternion``), whose log is accurate at every angle, near 0 and near pi
included.
"""

from __future__ import annotations

import numpy as np

from uvms._numba_cache import njit
from uvms.geometry import quaternion


@njit(cache=True, no_cpython_wrapper=True)
def hat_block(out: np.ndarray, r0: int, c0: int, x: float, y: float, z: float) -> None:
    """Write [x, y, z]^ into the 3x3 block of ``out`` at (r0, c0); the block's diagonal is left as it is."""
    out[r0 + 0, c0 + 1] = -z
    out[r0 + 0, c0 + 2] = y
    out[r0 + 1, c0 + 0] = z
    out[r0 + 1, c0 + 2] = -x
    out[r0 + 2, c0 + 0] = -y
    out[r0 + 2, c0 + 1] = x


@njit(cache=True)
def hat(w: np.ndarray) -> np.ndarray:
    """The skew-symmetric matrix of eq. 2.16, so that hat(w) @ x = w x x; w (3,), returns (3, 3)."""
    out = np.zeros((3, 3))
    hat_block(out, 0, 0, w[0], w[1], w[2])
    return out


@njit(cache=True)
def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """A x b of two (3,) vectors as a new (3,) array."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


@njit(cache=True)
def exp(w: np.ndarray) -> np.ndarray:
    """R = exp(w^) of a rotation vector w (3,) [rad], shape (3, 3) (Rodrigues' formula)."""
    Q = np.empty(4)
    quaternion.exp(w, Q)
    R = np.empty((3, 3))
    quaternion.rotation(Q, R)
    return R


@njit(cache=True)
def log(R: np.ndarray, out: np.ndarray) -> None:
    """Rotation vector w (3,) [rad] with exp(w^) = R, |w| <= pi, into ``out``.

    Through the quaternion of R (Shepperd's method picks the best-conditioned entry, so the
    axis stays exact near pi) and its log (exact near 0); the trace formula
    arccos((tr R - 1) / 2) loses half the digits at both ends.
    """
    Q = np.empty(4)
    quaternion.quaternion_of(R, Q)
    quaternion.log(Q, out)
