"""Rigid motions SE(3) of thesis section 2.1.3: adjoint matrices (eqs. 2.14-2.15) and the motion cross product.

Twists are [v; omega], linear first; a homogeneous transform g_ab (4, 4) maps coordinates in
F_b to F_a.
"""

from __future__ import annotations

import numpy as np

from uvms._numba_cache import njit
from uvms.geometry.quaternion import rotation
from uvms.geometry.so3 import hat


def adjoint(g: np.ndarray) -> np.ndarray:
    """Ad_g of eq. 2.14 for a homogeneous transform g (4, 4): maps body twists to spatial ones; (6, 6)."""
    R = g[0:3, 0:3]
    Ad = np.zeros((6, 6))
    Ad[0:3, 0:3] = R
    Ad[0:3, 3:6] = hat(np.ascontiguousarray(g[0:3, 3])) @ R
    Ad[3:6, 3:6] = R
    return Ad


def adjoint_inverse(g: np.ndarray) -> np.ndarray:
    """Ad_g^{-1} of eq. 2.15, shape (6, 6)."""
    R = g[0:3, 0:3]
    Ad = np.zeros((6, 6))
    Ad[0:3, 0:3] = R.T
    Ad[0:3, 3:6] = -R.T @ hat(np.ascontiguousarray(g[0:3, 3]))
    Ad[3:6, 3:6] = R.T
    return Ad


def translation_adjoint_inverse(r: np.ndarray) -> np.ndarray:
    """Ad_{g_ici}^{-1} of eqs. 2.75-2.76 for a pure offset r (same axes): [[I, -r^], [0, I]]."""
    Ad = np.eye(6)
    Ad[0:3, 3:6] = -hat(np.array(r, dtype=float))  # writeable, as the kernels' calls: one compiled signature
    return Ad


@njit(cache=True)
def homogeneous(pq: np.ndarray) -> np.ndarray:
    """The transform g (4, 4) of a pose pq = [p (3), Q (4)] (Q scalar first, normalised by ``rotation``)."""
    g = np.zeros((4, 4))
    R = np.empty((3, 3))  # C-contiguous, as the other calls of rotation: one compiled signature
    rotation(pq[3:7], R)
    for r in range(3):
        for c in range(3):
            g[r, c] = R[r, c]
        g[r, 3] = pq[r]
    g[3, 3] = 1.0
    return g


@njit(cache=True)
def motion_cross(a: np.ndarray, b: np.ndarray, out: np.ndarray) -> None:
    """Motion cross product ad_a b = [w_a x v_b + v_a x w_b; w_a x w_b] of twists a, b = [v; w], into ``out`` (6,)."""
    out[0] = a[4] * b[2] - a[5] * b[1] + a[1] * b[5] - a[2] * b[4]
    out[1] = a[5] * b[0] - a[3] * b[2] + a[2] * b[3] - a[0] * b[5]
    out[2] = a[3] * b[1] - a[4] * b[0] + a[0] * b[4] - a[1] * b[3]
    out[3] = a[4] * b[5] - a[5] * b[4]
    out[4] = a[5] * b[3] - a[3] * b[5]
    out[5] = a[3] * b[4] - a[4] * b[3]
