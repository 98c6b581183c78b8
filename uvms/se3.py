"""SE(3) helpers of thesis section 2.1.3: the hat operator (2.16) and adjoint matrices (2.14-2.15)."""

from __future__ import annotations

import numpy as np


def hat(w: np.ndarray) -> np.ndarray:
    """The skew-symmetric matrix of eq. 2.16, so that hat(w) @ x = w x x; shape (3, 3)."""
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def adjoint(g: np.ndarray) -> np.ndarray:
    """Ad_g of eq. 2.14 for a homogeneous transform g (4, 4): maps body twists to spatial ones; (6, 6)."""
    R = g[0:3, 0:3]
    Ad = np.zeros((6, 6))
    Ad[0:3, 0:3] = R
    Ad[0:3, 3:6] = hat(g[0:3, 3]) @ R
    Ad[3:6, 3:6] = R
    return Ad


def adjoint_inverse(g: np.ndarray) -> np.ndarray:
    """Ad_g^{-1} of eq. 2.15, shape (6, 6)."""
    R = g[0:3, 0:3]
    Ad = np.zeros((6, 6))
    Ad[0:3, 0:3] = R.T
    Ad[0:3, 3:6] = -R.T @ hat(g[0:3, 3])
    Ad[3:6, 3:6] = R.T
    return Ad


def translation_adjoint_inverse(r: np.ndarray) -> np.ndarray:
    """Ad_{g_ici}^{-1} of eqs. 2.75-2.76 for a pure offset r (same axes): [[I, -r^], [0, I]]."""
    Ad = np.eye(6)
    Ad[0:3, 3:6] = -hat(r)
    return Ad
