"""Sliding-mode controller in the configuration space of xi (thesis section 3.1, eqs. 3.1-3.34).

    s = zeta - zeta_s                                                          (3.1)
    zeta_s = [v_d^b + lambda R(Q_d)^T x~; w_d^b + 2c sign(eta~) eps~; q_dot_d + K_q q~]   (3.22)
    tau_c = M^ zeta_s_dot + C^ zeta_s + D^ zeta_s + N^ + Xi^ - K_d s - K_s sat(s / epsilon)  (3.28)

Two details differ from the printed text, both for consistency with how xi_d is produced:
- the references v_d, w_d of zeta_d are body velocities of the *desired* frame (xi_d integrates
  x_d_dot = R(Q_d) v_d, eq. 3.49), while zeta_s is expressed in the *actual* body frame. Eq. 3.16
  glosses over this by defining x_d_dot := R(Q) v_d; we rotate the feed-forward with
  R~^T = R(Q)^T R(Q_d), which is the identity when Q = Q_d and keeps eq. 3.19 exact otherwise;
- zeta_s_dot is computed analytically from the reference accelerations zeta_d_dot and the error
  rates (the quaternion error kinematics of eq. 2.12 and the measured velocities), never by
  differencing a measured signal.
The attitude error is the one printed in eq. 2.7, eps~ = eta eps_d - eta_d eps + eps_d^ eps,
i.e. the vector part of Q_bar * Q_d (the rotation from the actual to the desired attitude, seen
from the actual body frame), with eta~ = eta eta_d + eps^T eps_d; sign(eta~) picks the shorter
of the two rotations (eq. 3.15), with sign(0) taken as +1 so the gain never vanishes.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from uvms import linalg
from uvms._numba_cache import njit
from uvms.dynamics import bodies
from uvms.dynamics.current import flow_of
from uvms.geometry import quaternion, so3

if TYPE_CHECKING:
    from uvms.control.config import SMCConfig
    from uvms.model import Data, Model


class SMCOutput(NamedTuple):
    """One evaluation of the controller.

    Attributes:
        tau: commanded generalised forces after saturation, (6 + n,) [N, N m].
        tau_raw: before saturation, (6 + n,).
        saturated: which entries hit the limit, (6 + n,) bool.
        s: sliding variable zeta - zeta_s, (6 + n,).
        zeta_s: virtual reference, (6 + n,); zeta_s_dot its rate, (6 + n,).
        error: [x~ in F_0 (3), eps~ (3), q~ (n)], the e of eq. 3.4.
        eta_err: eta~, the scalar part of the attitude error.
        z: the error integral for the next period, (6 + n,) (zero while ``Ki`` is zero).
    """

    tau: np.ndarray
    tau_raw: np.ndarray
    saturated: np.ndarray
    s: np.ndarray
    zeta_s: np.ndarray
    zeta_s_dot: np.ndarray
    error: np.ndarray
    eta_err: float
    z: np.ndarray


def virtual_reference(
    gains: SMCConfig,
    xi: np.ndarray,
    zeta: np.ndarray,
    xi_d: np.ndarray,
    zeta_d: np.ndarray,
    zeta_d_dot: np.ndarray,
    z: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float]:
    """zeta_s of eq. 3.22 (plus the integral term K_i z), its time derivative, the error e and eta~.

    Args:
        gains: lambda, c, K_q, K_i.
        xi: measured configuration (7 + n,).
        zeta: measured velocity (6 + n,).
        xi_d: reference configuration (7 + n,).
        zeta_d: reference velocity (6 + n,); its vehicle part is the body twist of the desired frame.
        zeta_d_dot: reference acceleration (6 + n,).
        z: the integral of the error (6 + n,), see :data:`integral_rate`; None for zero.

    Returns:
        (zeta_s, zeta_s_dot, e, z_dot, eta~).
    """
    nv = zeta.size
    zeta_s, zeta_s_dot, e, z_dot = np.empty(nv), np.empty(nv), np.empty(nv), np.empty(nv)
    eta_err = _virtual_reference(
        gains.lam, gains.c, gains.Kq, gains.Ki, np.zeros(nv) if z is None else z,
        xi, zeta, xi_d, zeta_d, zeta_d_dot, zeta_s, zeta_s_dot, e, z_dot,
    )  # fmt: skip
    return zeta_s, zeta_s_dot, e, z_dot, eta_err


@njit(cache=True, inline="always")
def _virtual_reference(lam, c, Kq, Ki, z, xi, zeta, xi_d, zeta_d, zeta_d_dot, zeta_s, zeta_s_dot, e, z_dot):
    # The 3-vectors, the two rotations and the skew matrix in two scratch arrays, written in place
    # (the three 3x3 products come from linalg.mm): as expressions of arrays each product and sum
    # made an array of its own (~40 per call, 3-4 us of the SMC's 11-14 us in a compiled loop).
    # Every element is the same sum of the same products in the same order as the vector form of
    # the equations (the comments), so the bits are the same.
    mats = np.empty((3, 3, 3))
    R, R_d, H = mats[0], mats[1], mats[2]
    vecs = np.empty((10, 3))
    x_err, x_err_dot, eps_err, eps_err_dot, w_rel = vecs[0], vecs[1], vecs[2], vecs[3], vecs[4]
    x_err_d, a, b, u, y = vecs[5], vecs[6], vecs[7], vecs[8], vecs[9]
    nj = zeta.shape[0] - 6
    quaternion.rotation(xi[3:7], R)
    quaternion.rotation(xi_d[3:7], R_d)
    R_err = linalg.mm(R.T, R_d)  # desired frame seen from the actual one
    for r in range(3):
        x_err[r] = xi_d[r] - xi[r]
    # Q_err = Q_bar * Q_d, its vector part is eps~ of eq. 2.7; divided by |Q| |Q_d| as if both were unit
    Q_err = np.empty(4)
    quaternion.conjugate_mul(xi[3:7], xi_d[3:7], Q_err)
    n = np.sqrt(linalg.dot(xi[3:7], xi[3:7]) * linalg.dot(xi_d[3:7], xi_d[3:7]))
    eta_err = Q_err[0] / n
    for r in range(3):
        eps_err[r] = Q_err[1 + r] / n
    sgn = 1.0 if eta_err >= 0.0 else -1.0
    k_att = 2.0 * c * sgn

    # zeta_s = [R_err v_d + lam R_d^T x_err; R_err w_d + 2 c sgn eps~; q_dot_d + K_q q~]
    linalg.mv_into(R_d.T, x_err, x_err_d)  # the position error in the desired frame
    linalg.mv_into(R_err, zeta_d[0:3], a)
    linalg.mv_into(R_err, zeta_d[3:6], b)
    for r in range(3):
        zeta_s[r] = a[r] + lam * x_err_d[r]
        zeta_s[3 + r] = b[r] + k_att * eps_err[r]
    for j in range(nj):
        zeta_s[6 + j] = zeta_d[6 + j] + Kq[j] * (xi_d[7 + j] - xi[7 + j])

    # rates: R_dot = R w^, R_d_dot = R_d w_d^, so d/dt R_err = -w^ R_err + R_err w_d^
    for r in range(3):
        for k in range(3):
            H[r, k] = 0.0
    so3.hat_block(H, 0, 0, zeta[3], zeta[4], zeta[5])
    R_err_dot = linalg.mm(H, R_err)
    so3.hat_block(H, 0, 0, zeta_d[3], zeta_d[4], zeta_d[5])  # H = w_d^ from here on
    P = linalg.mm(R_err, H)
    for r in range(3):
        for k in range(3):
            R_err_dot[r, k] = -R_err_dot[r, k] + P[r, k]
    # x_err_dot = R_d v_d - R v
    linalg.mv_into(R_d, zeta_d[0:3], a)
    linalg.mv_into(R, zeta[0:3], b)
    for r in range(3):
        x_err_dot[r] = a[r] - b[r]
    # eq. 2.12 for Q_err = Q_bar * Q_d: its body rate (in the desired frame) is w_rel = w_d - R_err^T w,
    # and eps_err_dot = (eta~ w_rel + eps~ x w_rel) / 2
    linalg.mv_into(R_err.T, zeta[3:6], a)
    for r in range(3):
        w_rel[r] = zeta_d[3 + r] - a[r]
    e0, e1, e2 = eps_err[0], eps_err[1], eps_err[2]
    r0, r1, r2 = w_rel[0], w_rel[1], w_rel[2]
    eps_err_dot[0] = 0.5 * (eta_err * r0 + (e1 * r2 - e2 * r1))
    eps_err_dot[1] = 0.5 * (eta_err * r1 + (e2 * r0 - e0 * r2))
    eps_err_dot[2] = 0.5 * (eta_err * r2 + (e0 * r1 - e1 * r0))
    # zeta_s_dot = [R_err_dot v_d + R_err v_d_dot + lam (-w_d^ R_d^T x_err + R_d^T x_err_dot);
    #               R_err_dot w_d + R_err w_d_dot + 2 c sgn eps_err_dot; q_ddot_d + K_q q~_dot]
    linalg.mv_into(R_err_dot, zeta_d[0:3], a)
    linalg.mv_into(R_err, zeta_d_dot[0:3], b)
    linalg.mv_into(H, x_err_d, u)
    linalg.mv_into(R_d.T, x_err_dot, y)
    for r in range(3):
        zeta_s_dot[r] = a[r] + b[r] + lam * (-u[r] + y[r])
    linalg.mv_into(R_err_dot, zeta_d[3:6], a)
    linalg.mv_into(R_err, zeta_d_dot[3:6], b)
    for r in range(3):
        zeta_s_dot[3 + r] = a[r] + b[r] + k_att * eps_err_dot[r]
    for j in range(nj):
        zeta_s_dot[6 + j] = zeta_d_dot[6 + j] + Kq[j] * (zeta_d[6 + j] - zeta[6 + j])
    # e = [x_err; eps~; q~]; integral action: z_dot is the error in the units of the proportional
    # terms of eq. 3.22 (position error in the desired frame, 2 sign(eta~) eps~, q~), and its rate is exact
    for r in range(3):
        e[r] = x_err[r]
        e[3 + r] = eps_err[r]
        z_dot[r] = x_err_d[r]
        z_dot[3 + r] = 2.0 * sgn * eps_err[r]
    for j in range(nj):
        e[6 + j] = xi_d[7 + j] - xi[7 + j]
        z_dot[6 + j] = e[6 + j]
    for r in range(zeta.shape[0]):
        zeta_s[r] += Ki[r] * z[r]
        zeta_s_dot[r] += Ki[r] * z_dot[r]
    return eta_err


@njit(cache=True, inline="always")
def _law(terms, zeta, zeta_s, scale, Kd, Ks, epsilon, tau_limit, tau, tau_raw, saturated, s):
    """Eq. 3.28 with sat(s / epsilon) and the per-axis limit; scale = factors of M, C, D, N, Xi.

    ``terms``: M zeta_s_dot, C zeta_s, D zeta_s, N, Xi (``bodies.products``), (5, nv).
    """
    nv = zeta.shape[0]
    for r in range(nv):
        s[r] = zeta[r] - zeta_s[r]
    for r in range(nv):
        acc = scale[3] * terms[3, r] + scale[4] * terms[4, r]
        acc += scale[0] * terms[0, r] + scale[1] * terms[1, r] + scale[2] * terms[2, r]
        x = s[r] / epsilon
        x = 1.0 if x > 1.0 else (-1.0 if x < -1.0 else x)
        acc -= Kd[r] * s[r] + Ks[r] * x
        tau_raw[r] = acc
        saturated[r] = abs(acc) >= tau_limit
        tau[r] = min(max(acc, -tau_limit), tau_limit)


def control(
    model: Model,
    data: Data,
    gains: SMCConfig,
    xi: np.ndarray,
    zeta: np.ndarray,
    xi_d: np.ndarray,
    zeta_d: np.ndarray,
    zeta_d_dot: np.ndarray,
    current_estimate: np.ndarray,
    z: np.ndarray | None = None,
    dt: float = 0.0,
) -> SMCOutput:
    """Control law 3.28 with the model's terms scaled by ``gains.estimate_scale`` as the estimates.

    The estimates are evaluated at the measured state with the controller's current estimate;
    sat(s / epsilon) replaces sign(s) (boundary layer), and tau is clipped to +-tau_limit.

    Integral action (beyond the thesis, ``gains.Ki``): zeta_s gains K_i z with z the integral of
    the error over the periods of length ``dt``. With Xi^ = 0 and the wrong M^, C^, D^ the thesis'
    law leaves a standing offset in a current (5.5 cm at the end effector, section 4.2); the
    integral removes it. Anti-windup: a component whose tau is saturated does not integrate
    further into the saturation, and K_i z is clamped to +-``integral_limit`` [m/s, rad/s].
    """
    nv = zeta.size
    z = np.zeros(nv) if z is None else z
    # every term in one compiled call (``data`` is not needed: the library's (model, data) signature)
    lam, c, epsilon, limit, *scale = law_scalars(gains)
    out = np.empty((OUT_ROWS, nv))
    saturated = np.empty(nv, dtype=np.bool_)
    eta_err = _control(
        lam, c, gains.Kq, gains.Ki, z, xi, zeta, xi_d, zeta_d, zeta_d_dot,
        model.chain, model.body_array, model.added_mass_origin, model.env, flow_of(current_estimate),
        model.rigid_inertia_origin, np.array(scale), gains.Kd, gains.Ks, epsilon, limit,
        gains.integral_limit, dt, out, saturated,
    )  # fmt: skip
    zeta_s, zeta_s_dot, e, _, tau, tau_raw, s, z_next = out
    return SMCOutput(tau, tau_raw, saturated, s, zeta_s, zeta_s_dot, e, eta_err, z_next)


def law_scalars(gains: SMCConfig) -> list[float]:
    """The law's scalar settings: [lambda, c, epsilon, tau_limit (inf = none), the estimate scales of M, C, D, N, Xi].

    In the order of ``uvms.closed_loop``'s ``smc_scalars`` (its constants LAM to SCALE).
    """
    k = gains.estimate_scale
    limit = np.inf if gains.tau_limit is None else gains.tau_limit
    return [gains.lam, gains.c, gains.boundary_layer, limit, k.M, k.C, k.D, k.N, k.Xi]


# :func:`_control`'s output rows: zeta_s, zeta_s_dot, e, z_dot, tau, tau_raw, s, z_next (its first two lines)
OUT_ROWS, OUT_TAU, OUT_Z_NEXT = 8, 4, 7


@njit(cache=True)
def _control(
    lam, c, Kq, Ki, z, xi, zeta, xi_d, zeta_d, zeta_d_dot, dh, body, MA, env, flow, MRB, scale, Kd, Ks, epsilon,
    limit, bound, dt, out, saturated,
):  # fmt: skip
    """:func:`control`: eq. 3.22, the terms' products of ``bodies.products``, eq. 3.28, the integral."""
    zeta_s, zeta_s_dot, e, z_dot = out[0], out[1], out[2], out[3]
    tau, tau_raw, s, z_next = out[4], out[5], out[6], out[7]
    eta_err = _virtual_reference(lam, c, Kq, Ki, z, xi, zeta, xi_d, zeta_d, zeta_d_dot, zeta_s, zeta_s_dot, e, z_dot)
    terms = np.empty((5, zeta.shape[0]))
    bodies.products(dh, body, MA, env, MRB, xi, zeta, flow, zeta_s, zeta_s_dot, terms)
    _law(terms, zeta, zeta_s, scale, Kd, Ks, epsilon, limit, tau, tau_raw, saturated, s)
    linalg.put(z_next, 0, z)
    _integrate_error(z_next, z_dot, tau_raw, limit, Ki, bound, dt)
    return eta_err


@njit(cache=True, inline="always")
def _integrate_error(z, z_dot, tau_raw, limit, Ki, bound, dt):
    """Integrate z += z_dot dt with conditional integration and clamping (anti-windup), in place.

    Growing z_r raises zeta_s,r and so tau_r (through -K_d s and M^ zeta_s_dot); where tau_r is
    already past the limit in that direction, z_r is frozen.
    """
    for r in range(z.shape[0]):
        if Ki[r] == 0.0:
            z[r] = 0.0
            continue
        dz = z_dot[r] * dt
        if (tau_raw[r] >= limit and dz > 0.0) or (tau_raw[r] <= -limit and dz < 0.0):
            continue
        zmax = bound[r] / Ki[r]
        z[r] = min(max(z[r] + dz, -zmax), zmax)
