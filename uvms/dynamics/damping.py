"""Linear and quadratic hydrodynamic damping evaluated at each body's CG (eqs. 2.115-2.122).

D_i(V) = diag(D_lin) + diag(D_quad) |V| (elementwise, eqs. 2.117-2.118), applied to the twist of
the CG relative to the water V_ci,r = Ad_{g_ici}^{-1} J_i0 zeta_r (eq. 2.120); the resulting
wrench at CG is moved to the body frame origin with Ad_{g_ici}^{-T} (eq. 2.121).
"""

from __future__ import annotations

import numpy as np

from uvms._numba_cache import njit


@njit(cache=True, no_cpython_wrapper=True)
def cg_twist(V: np.ndarray, r: np.ndarray, out: np.ndarray) -> None:
    """Twist at the point r of the body, Ad_{g_ici}^{-1} V = [v + w x r; w] (eqs. 2.75, 2.77)."""
    out[0] = V[0] + V[4] * r[2] - V[5] * r[1]
    out[1] = V[1] + V[5] * r[0] - V[3] * r[2]
    out[2] = V[2] + V[3] * r[1] - V[4] * r[0]
    out[3] = V[3]
    out[4] = V[4]
    out[5] = V[5]


@njit(cache=True)
def diagonal(d_lin: np.ndarray, d_quad: np.ndarray, Vc: np.ndarray, out: np.ndarray) -> None:
    """Diagonal of D_i(V_ci,r) = D_lin + D_quad |V_ci,r| (eqs. 2.117-2.118), shape (6,)."""
    for k in range(6):
        out[k] = d_lin[k] + d_quad[k] * abs(Vc[k])


@njit(cache=True, no_cpython_wrapper=True)
def wrench_at_origin(f: np.ndarray, r: np.ndarray, out: np.ndarray) -> None:
    """Add Ad_{g_ici}^{-T} F_c = [f; n + r x f] (eq. 2.78) of a wrench F_c = [f; n] at point r to ``out``."""
    out[0] += f[0]
    out[1] += f[1]
    out[2] += f[2]
    out[3] += f[3] + r[1] * f[2] - r[2] * f[1]
    out[4] += f[4] + r[2] * f[0] - r[0] * f[2]
    out[5] += f[5] + r[0] * f[1] - r[1] * f[0]
