"""The kinematic reference xi_d and the pilot's commanded pose (thesis 3.2.1, eq. 3.49).

    xi_d(t + dt) = xi_d(t) (+) zeta_d dt                                        (3.49)

The reference is integrated exactly on SE(3) for the vehicle and by Euler for the joints; the
commanded end-effector pose is held to it by closed-loop inverse kinematics (:func:`clik`), and
the reference is shaped so that the plant can follow it: a rate bound per period (:func:`slew`),
hard joint stops (:func:`clamp_joints`) and the vehicle's leash (:func:`leash`).
"""

from __future__ import annotations

import numpy as np

from uvms import linalg
from uvms._numba_cache import njit
from uvms.geometry import quaternion, so3


@njit(cache=True)
def slew(target: np.ndarray, prev: np.ndarray, step: np.ndarray) -> np.ndarray:
    """``target`` clipped to [prev - step, prev + step] element by element: a rate bound per period."""
    out = np.empty_like(target)
    for k in range(target.size):
        out[k] = min(max(target[k], prev[k] - step[k]), prev[k] + step[k])
    return out


@njit(cache=True)
def se3_step(pq: np.ndarray, V: np.ndarray, dt: float, out: np.ndarray) -> None:
    """Move a pose pq = [p (3), Q (4)] with constant body twist V = [v; w] for dt, exactly, into ``out``.

    Q <- Q * exp(w dt) (``quaternion.exp``: [cos(th/2), sin(th/2) w/|w|]) and
    p <- p + R(Q) (I dt + (1 - cos th)/|w|^2 w^ + (th - sin th)/|w|^3 w^2) v, th = |w| dt
    (the SE(3) exponential).
    """
    v, w = V[0:3], V[3:6]
    nw = np.sqrt(w[0] ** 2 + w[1] ** 2 + w[2] ** 2)
    th = nw * dt
    W = so3.hat(w)
    if th > 1e-8:
        S = dt * np.eye(3) + (1.0 - np.cos(th)) / nw**2 * W + (th - np.sin(th)) / nw**3 * linalg.mm(W, W)
    else:
        S = dt * np.eye(3) + 0.5 * dt**2 * W
    R = np.empty((3, 3))
    quaternion.rotation(pq[3:7], R)
    linalg.put(out, 0, pq[0:3] + linalg.mv(R, linalg.mv(S, v)))
    step = np.empty(4)
    quaternion.exp(w * dt, step)
    quaternion.mul(pq[3:7], step, out[3:7])
    n = np.sqrt(out[3] ** 2 + out[4] ** 2 + out[5] ** 2 + out[6] ** 2)
    for k in range(3, 7):
        out[k] /= n


@njit(cache=True)
def integrate_reference(xi_d: np.ndarray, zeta_d: np.ndarray, dt: float) -> np.ndarray:
    """Eq. 3.49 over one period with zeta_d held: exact SE(3) motion for the vehicle, Euler for q."""
    out = xi_d.copy()
    se3_step(xi_d[0:7], zeta_d[0:6], dt, out[0:7])
    for k in range(zeta_d.shape[0] - 6):
        out[7 + k] = xi_d[7 + k] + dt * zeta_d[6 + k]
    return out


@njit(cache=True)
def pose_error(pq_cmd: np.ndarray, g_ref: np.ndarray) -> np.ndarray:
    """[R_ref^T (p_cmd - p_ref); log(R_ref^T R_cmd)], the commanded pose seen from the reference, (6,)."""
    R_ref = g_ref[0:3, 0:3].copy()
    e = np.empty(6)
    linalg.put(e, 0, linalg.mv(R_ref.T, pq_cmd[0:3] - g_ref[0:3, 3]))
    R_cmd = np.empty((3, 3))
    quaternion.rotation(pq_cmd[3:7], R_cmd)
    so3.log(linalg.mm(R_ref.T, R_cmd), e[3:6])
    return e


@njit(cache=True, inline="always")
def clik(
    pq_cmd: np.ndarray, g_ref: np.ndarray, V: np.ndarray, gain: float, e_max: np.ndarray, out_V: np.ndarray
) -> bool:
    """Closed-loop inverse kinematics: V + gain * e, with e the pose error bounded by e_max = [m, rad].

    The open-loop integral of eq. 3.49 drifts from the commanded pose where the inverse is damped,
    the task is scaled or a joint is held at its margin; feeding back the error removes the drift.
    When the error exceeds e_max the command slips (``pq_cmd`` is pulled back in place to e_max
    from the reference), so a command pushed against a limit never winds up.

    Returns:
        Whether the command slipped.
    """
    e = pose_error(pq_cmd, g_ref)
    slipped = False
    for part in range(2):
        n = np.sqrt(e[3 * part] ** 2 + e[3 * part + 1] ** 2 + e[3 * part + 2] ** 2)
        if n > e_max[part]:
            for k in range(3):
                e[3 * part + k] *= e_max[part] / n
            slipped = True
    if slipped:
        # pq_cmd <- g_ref exp(e) with the decoupled error: p = p_ref + R_ref e_p, R = R_ref exp(e_r)
        R_ref = g_ref[0:3, 0:3].copy()
        linalg.put(pq_cmd, 0, g_ref[0:3, 3] + linalg.mv(R_ref, e[0:3]))
        Q_ref, Q_e = np.empty(4), np.empty(4)
        quaternion.quaternion_of(R_ref, Q_ref)
        quaternion.exp(e[3:6], Q_e)
        quaternion.mul(Q_ref, Q_e, pq_cmd[3:7])
    for k in range(6):
        out_V[k] = V[k] + gain * e[k]
    return slipped


@njit(cache=True)
def clamp_joints(xi: np.ndarray, zeta: np.ndarray, q_lo: np.ndarray, q_hi: np.ndarray) -> np.ndarray:
    """Hard joint stops, in place: a joint past [q_lo, q_hi] is put back and loses its outward rate.

    Used on the reference (with a margin inside the limits) and on the plant (an inelastic
    mechanical stop at the limits), so that the joints never leave [q_min, q_max].

    Returns:
        Which joints were stopped, (n,) bool.
    """
    n = q_lo.shape[0]
    stop = np.zeros(n, dtype=np.bool_)
    for k in range(n):
        if xi[7 + k] < q_lo[k]:
            xi[7 + k] = q_lo[k]
            zeta[6 + k] = max(zeta[6 + k], 0.0)
            stop[k] = True
        elif xi[7 + k] > q_hi[k]:
            xi[7 + k] = q_hi[k]
            zeta[6 + k] = min(zeta[6 + k], 0.0)
            stop[k] = True
    return stop


@njit(cache=True)
def leash(xi_d: np.ndarray, xi: np.ndarray, r_pos: float, r_ang: float) -> bool:
    """Keep the vehicle reference within r_pos [m] and r_ang [rad] of the measured vehicle, in place.

    Reference anti-windup: when the thrusters saturate, the integral of eq. 3.49 runs away from
    a vehicle that cannot follow, and the SMC then asks for ever more force on every axis. The
    reference position is pulled back onto the sphere of radius r_pos about the measured one and
    the attitude onto the cone of angle r_ang (along the shortest rotation), so the error the SMC
    sees stays bounded.

    Returns:
        Whether the reference was pulled back.
    """
    pulled = False
    d = xi_d[0:3] - xi[0:3]
    n = np.sqrt(d[0] ** 2 + d[1] ** 2 + d[2] ** 2)
    if n > r_pos:
        for k in range(3):
            xi_d[k] = xi[k] + d[k] * (r_pos / n)
        pulled = True
    # the relative rotation Q_bar * Q_d as a rotation vector r (the shorter one): |r| is its angle
    Q_rel, r = np.empty(4), np.empty(3)
    quaternion.conjugate_mul(xi[3:7], xi_d[3:7], Q_rel)
    quaternion.log(Q_rel, r)
    th = np.sqrt(r[0] ** 2 + r[1] ** 2 + r[2] ** 2)
    if th > r_ang:
        # Q_d <- Q * exp(r_ang r / |r|)
        Q_step = np.empty(4)
        quaternion.exp(r * (r_ang / th), Q_step)
        quaternion.mul(xi[3:7], Q_step, xi_d[3:7])
        pulled = True
    return pulled
