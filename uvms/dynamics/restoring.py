"""Gravity at CG and buoyancy at CB of every body (eqs. 2.111-2.114).

Two corrections to the printed equations, both physics rather than choice:
- eq. 2.112 writes the buoyancy force as rho nabla R_i0 e_z; a force needs the factor g, so we
  use rho nabla g R_i0 e_z;
- eqs. 2.111-2.113 give the wrenches that gravity and buoyancy exert on the body, but N(xi)
  stands on the left-hand side of eq. 2.125 (M zeta_dot + ... + N = tau), so N is their
  negative projection: N = -sum_i J_i0^T (Ad_{g_ici}^{-T} F_g,i + Ad_{g_ibi}^{-T} F_b,i). With z up
  in F_0 this makes a buoyant body rise, as it must.
Buoyancy acts at CB (r_cb), not at CG: the original simulator's use of r_cg removed the
roll/pitch restoring moment (known_deviations 1 of the reference parameter file).
"""

from __future__ import annotations

import numpy as np

from uvms._numba_cache import njit
from uvms.dynamics.damping import wrench_at_origin


@njit(cache=True, forceinline=True)
def wrench(
    up: np.ndarray,
    mass: float,
    volume: float,
    r_cg: np.ndarray,
    r_cb: np.ndarray,
    env: np.ndarray,
    F: np.ndarray,
    out: np.ndarray,
) -> None:
    """Gravity plus buoyancy wrench acting on one body, at its frame origin, in its frame.

    Args:
        up: R_i0 e_z, the inertial up direction in the body frame, shape (3,).
        mass: m_i [kg].
        volume: nabla_i [m^3].
        r_cg: CG in F_i [m], shape (3,).
        r_cb: CB in F_i [m], shape (3,).
        env: [g (m/s^2), rho (kg/m^3)].
        F: scratch, shape (6,).
        out: destination wrench [f; n] (overwritten), shape (6,).
    """
    g = env[0]
    weight = -mass * g
    lift = env[1] * volume * g
    out[:] = 0.0
    F[:] = 0.0
    for k in range(3):
        F[k] = weight * up[k]
    wrench_at_origin(F, r_cg, out)
    for k in range(3):
        F[k] = lift * up[k]
    wrench_at_origin(F, r_cb, out)
