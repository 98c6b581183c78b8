"""Added mass of each body and its Coriolis term (thesis section 2.4.3.2, eqs. 2.96-2.101).

Each body carries a constant added-mass matrix M_A,i (symmetric, 6x6) which the parameter file
gives at its CG; we move it to the body frame origin CO once, M_A,i^CO = Ad^-T M_A,i^CG Ad^-1
with Ad = Ad_{g_ici} of eq. 2.75, because the Kirchhoff equations keep their form under a
constant change of body-fixed frame. The force on the body is
F_i = M_A,i dV_r,i/dt + C_A,i(V_r,i) V_r,i, with V_r,i the body twist relative to the water.
"""

from __future__ import annotations

import numpy as np

from uvms._numba_cache import njit
from uvms.geometry.se3 import translation_adjoint_inverse
from uvms.geometry.so3 import hat_block


def at_origin(M_cg: np.ndarray, r_cg: np.ndarray) -> np.ndarray:
    """Move a 6x6 spatial matrix from CG to the body frame origin: Ad^-T M Ad^-1 (eqs. 2.75-2.78).

    Args:
        M_cg: matrix acting on twists at CG with F_i's axes, shape (6, 6).
        r_cg: vector from the origin of F_i to CG, in F_i [m], shape (3,).
    """
    Ad_inv = translation_adjoint_inverse(r_cg)
    return Ad_inv.T @ M_cg @ Ad_inv


@njit(cache=True)
def coriolis_matrix(p: np.ndarray, out: np.ndarray) -> None:
    """Kirchhoff Coriolis matrix C_A(V) of a body, from its fluid momentum p = M_A V.

    C_A(V) = [[0, -p_l^], [-p_l^, -p_a^]] with [p_l; p_a] = M_A V. For diagonal M_A this is
    exactly eq. 2.99; it is skew-symmetric for any symmetric M_A.

    Args:
        p: momentum M_A V, shape (6,), with V the body twist relative to the water.
        out: destination, shape (6, 6).
    """
    out[:, :] = 0.0
    hat_block(out, 0, 3, -p[0], -p[1], -p[2])
    hat_block(out, 3, 0, -p[0], -p[1], -p[2])
    hat_block(out, 3, 3, -p[3], -p[4], -p[5])


@njit(cache=True)
def coriolis_force(p: np.ndarray, V: np.ndarray, out: np.ndarray) -> None:
    """C_A(V) V = [w x p_l; w x p_a + v x p_l], the same product as :func:`coriolis_matrix` times V."""
    v0, v1, v2, w0, w1, w2 = V[0], V[1], V[2], V[3], V[4], V[5]
    out[0] = w1 * p[2] - w2 * p[1]
    out[1] = w2 * p[0] - w0 * p[2]
    out[2] = w0 * p[1] - w1 * p[0]
    out[3] = w1 * p[5] - w2 * p[4] + v1 * p[2] - v2 * p[1]
    out[4] = w2 * p[3] - w0 * p[5] + v2 * p[0] - v0 * p[2]
    out[5] = w0 * p[4] - w1 * p[3] + v0 * p[1] - v1 * p[0]
