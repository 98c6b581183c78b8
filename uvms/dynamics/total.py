"""Total dynamics of the UVMS in ocean current (thesis section 2.4.3.5, eqs. 2.125-2.129).

    M(xi) zeta_dot + C(xi, zeta, zeta_r) zeta + D(xi, zeta_r) zeta + N(xi) + Xi(xi, zeta, zeta_r) = tau

with M = M_RB + M_A, C = C_RB(zeta) + C_A(zeta_r). The rigid-body part comes from pinocchio
(CRBA, RNEA, Coriolis matrix; imported on first use), except in :func:`mass_matrix`; added mass,
damping, restoring forces and the current come from the compiled per-body pass of
``uvms.dynamics.bodies``. Shapes, n = ``model.n_joints``: xi
(7 + n,), zeta (6 + n,), tau (6 + n,), current v_c (3,) in F_0 [m/s] (constant, as eqs. 2.51-2.59
assume), or a flow (3, 3) [v_c, c_dot, a_f] in F_0 [m/s, m/s^2] for water that changes (eq. 2.55'
and the Froude-Krylov term, ``uvms.dynamics.current``); tau is [force (N), moment (N m) on F_b in
F_b; joint torques].
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from uvms import linalg
from uvms._numba_cache import njit
from uvms.dynamics import bodies
from uvms.dynamics.current import flow_of
from uvms.geometry.quaternion import xi_to_pin

if TYPE_CHECKING:
    from uvms.model import Data, Model


@dataclass(frozen=True)
class DynamicsTerms:
    """The terms of eq. 2.126 at one state; tau = M zeta_dot + C zeta + D zeta + N + Xi.

    Attributes:
        M: inertia M_RB + M_A, (6 + n, 6 + n), symmetric positive definite.
        C: Coriolis and centripetal C_RB(zeta) + C_A(zeta_r), (6 + n, 6 + n); M_dot - 2 C is skew.
        D: hydrodynamic damping D(xi, zeta_r), (6 + n, 6 + n).
        N: restoring forces (gravity and buoyancy), (6 + n,).
        Xi: current term of eq. 2.129, (6 + n,); zero without current.
    """

    M: np.ndarray
    C: np.ndarray
    D: np.ndarray
    N: np.ndarray
    Xi: np.ndarray


@njit(cache=True, no_cpython_wrapper=True)
def _solve_spd(A: np.ndarray, b: np.ndarray, out: np.ndarray) -> None:
    """Solve A x = b for a symmetric positive definite A (Cholesky, in place on a copy)."""
    n = A.shape[0]
    solve_spd_into(A, b, out, np.empty((n, n)), np.empty(n))


@njit(cache=True, no_cpython_wrapper=True, forceinline=True)
def solve_spd_into(A: np.ndarray, b: np.ndarray, out: np.ndarray, L: np.ndarray, y: np.ndarray) -> None:
    """:func:`_solve_spd` with its scratch L (n, n) and y (n,) (overwritten; only L's lower triangle is used)."""
    if not linalg.cholesky(A, 0.0, L):
        out[:] = np.nan
        return
    linalg.cholesky_solve(L, b, y, out)


@njit(cache=True)
def _forward(dh, body, MA, env, MRB, xi, zeta, vc, M_RB, b_RB, tau, M_A, b, out):
    bodies.bias(dh, body, MA, env, xi, zeta, vc, MRB, np.bool_(False), M_A, b)  # np.bool_: as the integrator
    nv = b.shape[0]
    for r in range(nv):
        b[r] = tau[r] - b_RB[r] - b[r]
        for c in range(nv):
            M_A[r, c] += M_RB[r, c]
    _solve_spd(M_A, b, out)


def forward_dynamics(
    model: Model, data: Data, xi: np.ndarray, zeta: np.ndarray, tau: np.ndarray, current: np.ndarray
) -> np.ndarray:
    """zeta_dot = M^-1 (tau - C zeta - D zeta - N - Xi), shape (6 + n,); NaN if M is not positive definite."""
    from uvms.dynamics import rigid

    q = xi_to_pin(xi, data.q_pin)
    M_RB = rigid.mass_matrix(model, data, q)
    b_RB = rigid.coriolis_force(model, data, q, zeta)
    out = np.empty(model.nv)
    _forward(
        model.chain, model.body_array, model.added_mass_origin, model.env, model.rigid_inertia_origin,
        xi, zeta, flow_of(current), M_RB, b_RB, tau, data.M_A, data.b, out,
    )  # fmt: skip
    return out


def inverse_dynamics(
    model: Model, data: Data, xi: np.ndarray, zeta: np.ndarray, zeta_dot: np.ndarray, current: np.ndarray
) -> np.ndarray:
    """Tau of eq. 2.125 that produces ``zeta_dot`` at (xi, zeta) in current v_c, shape (6 + n,)."""
    from uvms.dynamics import rigid

    q = xi_to_pin(xi, data.q_pin)
    tau_RB = rigid.inverse_dynamics(model, data, q, zeta, zeta_dot)
    bodies.bias(
        model.chain, model.body_array, model.added_mass_origin, model.env,
        xi, zeta, flow_of(current), model.rigid_inertia_origin, False, data.M_A, data.b,
    )  # fmt: skip
    return tau_RB + data.M_A @ zeta_dot + data.b


def mass_matrix(model: Model, data: Data, xi: np.ndarray) -> np.ndarray:
    """M(xi) = M_RB + M_A (eq. 2.127), shape (6 + n, 6 + n), a new array.

    The plant's own (``uvms.integrator.mass_and_bias``: the compiled per-body pass with composite
    inertias, ``bodies.bias_into``), without pinocchio, so the loop's hard stops load neither it
    nor another kernel. ``data`` is not used (the signature of the module's algorithms). The
    tests hold it to the thesis' sums and to pinocchio's CRBA.
    """
    from uvms.integrator import mass_and_bias  # the integrator imports this module

    return mass_and_bias(model, xi, np.zeros(model.nv))[0]


def restoring_forces(model: Model, data: Data, xi: np.ndarray) -> np.ndarray:
    """N(xi) of eq. 2.114 on the left-hand side of eq. 2.125, shape (6 + n,)."""
    return dynamics_terms(model, data, xi, data.zeros, np.zeros(3)).N


def term_parts(
    model: Model, data: Data, xi: np.ndarray, zeta: np.ndarray, current: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(M_RB, C_RB, M_A, C_A, D, N, Xi) at (xi, zeta) in current v_c.

    The arrays are ``data``'s buffers, overwritten by the next call.
    """
    from uvms.dynamics import rigid

    q = xi_to_pin(xi, data.q_pin)
    M_RB = rigid.mass_matrix(model, data, q)
    C_RB = rigid.coriolis_matrix(model, data, q, zeta)
    M_A, C_A, D, N, Xi = data.terms
    bodies.terms(
        model.chain, model.body_array, model.added_mass_origin, model.env,
        xi, zeta, flow_of(current), M_A, C_A, D, N, Xi,
    )  # fmt: skip
    return M_RB, C_RB, M_A, C_A, D, N, Xi


def dynamics_terms(model: Model, data: Data, xi: np.ndarray, zeta: np.ndarray, current: np.ndarray) -> DynamicsTerms:
    """All terms of eq. 2.126 at (xi, zeta) in current v_c, as new arrays."""
    M_RB, C_RB, M_A, C_A, D, N, Xi = term_parts(model, data, xi, zeta, current)
    return DynamicsTerms(M=M_RB + M_A, C=C_RB + C_A, D=D.copy(), N=N.copy(), Xi=Xi.copy())
