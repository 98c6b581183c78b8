"""Thrust allocation: the thruster forces u that give a vehicle wrench tau_v, within their limits.

Least squares first: the minimum-norm forces that produce tau_v, or come closest to it,

    u = T^+ tau_v                                   (T^+ the pseudo-inverse of T, 6 x N)

are exact whenever tau_v lies in the range of T (every wrench, for a rank-6 T) and the forces fit
the limits u_min <= u <= u_max. When some do not, the allocation redistributes (a redistributed
pseudo-inverse, Bodson 2002, "Evaluation of optimization methods for control allocation", JGCD
25(4)): the thruster that overshoots its limit furthest, relative to its range u_max - u_min,
is clamped to that limit and the others are solved again for what remains,

    u_F = T_F^+ (tau_v - T_S u_S)                   (F: free thrusters, S: saturated ones)

until every free force fits (at most N rounds; thrusters that overshoot equally, as the pairs of
a symmetric layout do, are clamped in the same round). The free thrusters thus take
over the saturated ones' share exactly wherever they can: a wrench the set can produce usually
still is produced exactly, and beyond capacity the error stays on the axes that ran out (a heave
beyond the vertical thrusters' force leaves surge, sway and yaw exact). Clamping one thruster a
round, the furthest first, rather than all overshooting ones at once, keeps thrusters free that
only overshot because of the first. It is not the bounded least-squares optimum in every case
(``scipy.optimize.lsq_linear`` finds that, about a hundred times slower); the wrench it gives,
``T u``, is reported either way.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from uvms import linalg
from uvms._numba_cache import njit
from uvms.actuation.thrusters import ThrusterSet

RCOND = 1e-10  # relative cut-off of the singular values in T_F^+ (T_F loses rank as thrusters saturate)
LIMIT_TOL = 1e-9  # [N] a force this close to its limit counts as within it
TIE = 1e-6  # relative: overshoots this close to the furthest one are clamped in the same round


class Allocation(NamedTuple):
    """One allocation.

    Attributes:
        u: thruster forces along d_i, shape (N,) [N], within the limits.
        saturated: which thrusters were clamped to a limit, shape (N,) bool.
        wrench: the wrench they produce, T u, shape (6,) [N, N m] on F_b in F_b.
    """

    u: np.ndarray
    saturated: np.ndarray
    wrench: np.ndarray


def allocate(thrusters: ThrusterSet, tau_v: np.ndarray) -> Allocation:
    """Allocate the vehicle wrench tau_v (6,) [N, N m] on F_b to the thrusters (module docstring)."""
    u = np.empty(thrusters.n)
    saturated = np.empty(thrusters.n, dtype=np.bool_)
    wrench = np.empty(6)
    _allocate(
        thrusters.T, thrusters.T_pinv, thrusters.u_min, thrusters.u_max, np.ascontiguousarray(tau_v, dtype=float),
        u, saturated, wrench,
    )  # fmt: skip
    return Allocation(u, saturated, wrench)


@njit(cache=True)
def _allocate(T, T_pinv, u_min, u_max, tau, u, saturated, wrench):
    n = T.shape[1]
    linalg.put(u, 0, T_pinv @ tau)
    saturated[:] = False
    ratio = np.empty(n)
    for _ in range(n):
        worst = 0.0
        for i in range(n):
            over = max(u[i] - u_max[i], u_min[i] - u[i])
            ratio[i] = over / (u_max[i] - u_min[i]) if over > LIMIT_TOL and not saturated[i] else 0.0
            worst = max(worst, ratio[i])
        if worst == 0.0:
            break
        for i in range(n):  # the furthest, and those that tie with it (a symmetric layout's pairs)
            if ratio[i] >= worst * (1.0 - TIE):
                u[i] = u_max[i] if u[i] > u_max[i] else u_min[i]
                saturated[i] = True
        # the free thrusters solve for what the saturated ones leave
        free = np.flatnonzero(~saturated)
        rest = tau.copy()
        for i in range(n):
            if saturated[i]:
                rest -= T[:, i] * u[i]
        if free.size == 0:
            break
        u[free] = np.linalg.pinv(T[:, free].copy(), RCOND) @ rest
    for i in range(n):  # what LIMIT_TOL let through
        u[i] = min(max(u[i], u_min[i]), u_max[i])
    linalg.put(wrench, 0, T @ u)
