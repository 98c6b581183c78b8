"""Fixed-step integration of the UVMS plant: classical RK4 with stiffness-aware substeps.

State y = (xi, zeta) with xi_dot = J_a,s(xi) zeta (eq. 2.31) and zeta_dot from eq. 2.125. The
light, heavily damped wrist links make the plant stiff: for the reference model the largest
|eigenvalue| of M^-1 D is ~280 1/s at rest and grows with speed through the quadratic damping
(~700 1/s at 1 rad/s wrist rates). One RK4 step of 8 ms (|lambda h| > 2.2, up to ~6) sits at or
beyond RK4's stability limit of 2.8, so ``integrate`` splits each step into RK4 substeps of
h <= STIFFNESS_MARGIN / lambda_est, with

    lambda_est = lambda_lin + 2 lambda_quad w_max

where lambda_lin bounds |eig(M^-1 D_lin)| and lambda_quad |eig(M^-1 D_quad,ang)| over the joint
space (``Model.stiffness``; D_quad,ang holds the angular quadratic coefficients only, because the
linear ones act on masses large enough to never be stiff), and w_max is the largest angular rate
component of any body relative to the water at the start of the substep (the derivative of
d |w| w is 2 d |w|). The substep count depends on
the state only, so runs are reproducible bit for bit. The quaternion is renormalised after every
substep; the whole step runs in compiled code (``uvms.dynamics.bodies`` with the rigid body).
The current is a field over the step (``uvms.dynamics.current``): each stage evaluates it at its
time and the vehicle's height, so a current that changes in time or with depth enters with its
rate (eq. 2.55' and the Froude-Krylov term).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from uvms import linalg
from uvms._numba_cache import njit
from uvms.dynamics import bodies
from uvms.dynamics import current as water
from uvms.dynamics.total import solve_spd_into
from uvms.errors import SimulationDiverged

if TYPE_CHECKING:
    from uvms.model import Model

STIFFNESS_MARGIN = 2.0  # |lambda h|, RK4 is stable up to 2.78 on the negative real axis
MAX_SUBSTEPS = 10_000


@njit(cache=True)
def _derivative(dh, body, MA, env, MRB, xi, zeta, tau, uniform, profile, s, flow, M, b, buf, L, y, xi_dot, zeta_dot):
    _xi_dot(xi, zeta, xi_dot)
    water.flow(uniform, profile, s, xi[2], xi_dot[2], flow)
    # np.bool_: a run-time flag (a literal True would make numba compile bias_into once per value)
    w_max = bodies.bias_into(dh, body, MA, env, xi, zeta, flow, MRB, np.bool_(True), M, b, buf)
    for r in range(zeta.shape[0]):
        b[r] = tau[r] - b[r]
    solve_spd_into(M, b, zeta_dot, L, y)
    return w_max


@njit(cache=True, inline="always")
def _xi_dot(xi, zeta, xi_dot):
    """xi_dot = J_a,s zeta (eq. 2.31): [R_0b v; T_Q(Q) omega; q_dot]."""
    w, x, y, z = xi[3], xi[4], xi[5], xi[6]
    n = np.sqrt(w * w + x * x + y * y + z * z)
    w /= n
    x /= n
    y /= n
    z /= n
    v0, v1, v2 = zeta[0], zeta[1], zeta[2]
    xi_dot[0] = (1 - 2 * (y * y + z * z)) * v0 + 2 * (x * y - w * z) * v1 + 2 * (x * z + w * y) * v2
    xi_dot[1] = 2 * (x * y + w * z) * v0 + (1 - 2 * (x * x + z * z)) * v1 + 2 * (y * z - w * x) * v2
    xi_dot[2] = 2 * (x * z - w * y) * v0 + 2 * (y * z + w * x) * v1 + (1 - 2 * (x * x + y * y)) * v2
    p, q, r_ = zeta[3], zeta[4], zeta[5]
    xi_dot[3] = 0.5 * (-x * p - y * q - z * r_)
    xi_dot[4] = 0.5 * (w * p - z * q + y * r_)
    xi_dot[5] = 0.5 * (z * p + w * q - x * r_)
    xi_dot[6] = 0.5 * (-y * p + x * q + w * r_)
    for k in range(zeta.shape[0] - 6):
        xi_dot[7 + k] = zeta[6 + k]


@njit(cache=True)
def rk4(dh, body, MA, env, MRB, xi, zeta, tau, uniform, profile, dt, lam_lin, lam_quad, xi_out, zeta_out):
    """Advance (xi, zeta) by dt into (xi_out, zeta_out) with stiffness-aware RK4 substeps.

    The current is the field (``uniform`` (2, 3), ``profile`` (n, 4)) of ``uvms.dynamics.current``.

    Returns the number of substeps taken, or -1 if the state became non-finite, or -2 if more
    than MAX_SUBSTEPS were needed (a blow-up in velocity).
    """
    nq = xi.shape[0]
    nv = zeta.shape[0]
    M = np.empty((nv, nv))
    b = np.empty(nv)
    kx = np.empty((4, nq))
    kz = np.empty((4, nv))
    xs = np.empty(nq)
    zs = np.empty(nv)
    fl = np.empty((3, 3))
    # every stage's scratch, allocated once per step
    buf = bodies.buffers(dh.shape[0] + 1, nv)
    L = np.empty((nv, nv))
    y = np.empty(nv)
    linalg.put(xi_out, 0, xi)
    linalg.put(zeta_out, 0, zeta)
    t = 0.0
    n = 0
    while dt - t > 1e-12 * dt:
        w_max = _derivative(
            dh, body, MA, env, MRB, xi_out, zeta_out, tau, uniform, profile, t, fl, M, b, buf, L, y, kx[0], kz[0]
        )
        h_max = STIFFNESS_MARGIN / max(lam_lin + 2.0 * lam_quad * w_max, 1e-9)
        h = (dt - t) / max(1.0, np.ceil((dt - t) / h_max - 1e-9))
        for s in range(1, 4):
            c = 0.5 if s < 3 else 1.0
            for k in range(nq):
                xs[k] = xi_out[k] + c * h * kx[s - 1, k]
            for k in range(nv):
                zs[k] = zeta_out[k] + c * h * kz[s - 1, k]
            ts = t + c * h
            _derivative(dh, body, MA, env, MRB, xs, zs, tau, uniform, profile, ts, fl, M, b, buf, L, y, kx[s], kz[s])
        for k in range(nq):
            xi_out[k] += h / 6.0 * (kx[0, k] + 2.0 * kx[1, k] + 2.0 * kx[2, k] + kx[3, k])
        for k in range(nv):
            zeta_out[k] += h / 6.0 * (kz[0, k] + 2.0 * kz[1, k] + 2.0 * kz[2, k] + kz[3, k])
        norm = np.sqrt(xi_out[3] ** 2 + xi_out[4] ** 2 + xi_out[5] ** 2 + xi_out[6] ** 2)
        for k in range(3, 7):
            xi_out[k] /= norm
        for k in range(nq):
            if not np.isfinite(xi_out[k]):
                return -1
        for k in range(nv):
            if not np.isfinite(zeta_out[k]):
                return -1
        t += h
        n += 1
        if n > MAX_SUBSTEPS:
            return -2
    return n


def state_derivative(
    model: Model, xi: np.ndarray, zeta: np.ndarray, tau: np.ndarray, current: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(xi_dot (7 + n,), zeta_dot (6 + n,)) as an RK4 stage evaluates them, in a constant current v_c (3,) [m/s].

    The rigid body comes from the compiled per-body pass (``uvms.dynamics.bodies``), not
    pinocchio: the tests hold it to ``uvms.dynamics.total.forward_dynamics``.
    """
    xi_dot, zeta_dot = np.empty(model.nq), np.empty(model.nv)
    _stages(model, model.body_array, xi, np.array(zeta, dtype=float, ndmin=2), tau, current, xi_dot, zeta_dot)
    return xi_dot, zeta_dot


def mass_and_bias(
    model: Model, xi: np.ndarray, zeta: np.ndarray, body: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """The plant's M(xi) = M_RB + M_A (eq. 2.127), (6 + n, 6 + n), and its bias at each zeta, in still water.

    The bias is C(zeta) zeta + D(zeta) zeta + N(xi), the left-hand side of eq. 2.125 without
    M zeta_dot: (6 + n,) for a zeta (6 + n,), (k, 6 + n) for k of them (k, 6 + n). Both are an RK4
    stage's own (``uvms.dynamics.bodies.bias_into``, through the stage's compiled call: a first
    start compiles nothing more for them). ``body``: the model's packed bodies with other
    coefficients (read-only, as ``Model.body_array``; None: the model's). New arrays.
    """
    zetas = np.array(zeta, dtype=float, ndmin=2)
    nv = model.nv
    M, bias = _stages(model, model.body_array if body is None else body, xi, zetas, np.zeros(nv), np.zeros(3),
                      np.empty(model.nq), np.empty(nv))  # fmt: skip
    return M, -bias.reshape(np.shape(zeta))  # the stages leave tau - bias with tau = 0


def _stages(
    model: Model, body: np.ndarray, xi: np.ndarray, zetas: np.ndarray, tau: np.ndarray, current: np.ndarray,
    xi_dot: np.ndarray, zeta_dot: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """:func:`_derivative` from Python at xi and each row of zetas, with rk4's argument types: (M, tau - bias per row).

    xi_dot and zeta_dot are the last row's.
    """
    nv = model.nv
    M, b, out = np.empty((nv, nv)), np.empty(nv), np.empty((len(zetas), nv))
    x, t = np.array(xi, dtype=float), np.array(tau, dtype=float)
    uniform = np.zeros((2, 3))
    uniform[0] = current
    scratch = (np.empty((3, 3)), M, b, bodies.buffers(model.n_joints + 1, nv), np.empty((nv, nv)), np.empty(nv))
    for row, z in zip(out, zetas, strict=True):
        _derivative(
            model.chain, body, model.added_mass_origin, model.env, model.rigid_inertia_origin, x, z.copy(), t,
            uniform, water.NO_PROFILE, 0.0, *scratch, xi_dot, zeta_dot,
        )  # fmt: skip
        row[:] = b
    return M, out


def integrate(
    model: Model,
    xi: np.ndarray,
    zeta: np.ndarray,
    tau: np.ndarray,
    current: np.ndarray,
    dt: float,
    out: tuple[np.ndarray, np.ndarray] | None = None,
    profile: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Advance the plant by one fixed step ``dt`` [s] with tau (6 + n,) held constant.

    Args:
        model: the UVMS model (n = ``model.n_joints``).
        xi: configuration (7 + n,), unit quaternion Q_0b scalar first.
        zeta: system velocity (6 + n,).
        tau: generalised forces (6 + n,) [N, N m].
        current: v_c in F_0 (3,) [m/s], constant over the step; or (2, 3) [v_c at the step's start
            [m/s], its rate [m/s^2]], the uniform part of the field (``uvms.dynamics.current``).
        dt: step [s].
        out: optional preallocated (xi_next, zeta_next) to write into.
        profile: the depth profile of the field, (n, 4) rows [z, v_c] (None: none).

    Returns:
        (xi_next, zeta_next), the quaternion renormalised.

    Raises:
        SimulationDiverged: the state became non-finite during the step.
    """
    xi_next, zeta_next = (np.empty(model.nq), np.empty(model.nv)) if out is None else out
    lam_lin, lam_quad = model.stiffness
    uniform = np.asarray(current, dtype=float)
    if uniform.shape == (3,):
        uniform = np.stack([uniform, np.zeros(3)])
    n = rk4(
        model.chain, model.body_array, model.added_mass_origin, model.env, model.rigid_inertia_origin,
        xi, zeta, tau, uniform, water.NO_PROFILE if profile is None else profile, dt, lam_lin, lam_quad,
        xi_next, zeta_next,
    )  # fmt: skip
    if n < 0:
        raise diverged(n, dt, zeta, tau)
    return xi_next, zeta_next


def diverged(status: int, dt: float, zeta: np.ndarray, tau: np.ndarray) -> SimulationDiverged:
    """The error of an :func:`rk4` step that returned ``status`` < 0 from velocity zeta under tau."""
    what = "a non-finite state" if status == -1 else f"more than {MAX_SUBSTEPS} substeps (runaway velocity)"
    return SimulationDiverged(
        f"integration produced {what} within a step of {dt} s "
        f"(max |zeta_i| = {np.abs(zeta).max():.3g}, max |tau_i| = {np.abs(tau).max():.3g})"
    )
