"""Kinematic control: weighted least-norm inverse kinematics with joint-limit avoidance (thesis 3.2.1).

    J^+ = W^-1 J^T (J W^-1 J^T + mu^2 I)^-1                                     (3.36, damped)
    zeta_d' = J^+ V_e,d + (I - J^+ J) J_v^T nu_d                               (3.48)
    zeta_d_dot = A^-1 (zeta_d' - zeta_d)                                        (3.50, optional)
    xi_d(t + dt) = xi_d(t) (+) zeta_d dt                                        (3.49)

W = diag(k_1..k_6, w_7..w_12) follows eq. 3.42: vehicle entries constant, joint entries from the
Chan-Dubey gradient of eq. 3.40, returning gradually to 1 (eq. 3.41) when a joint moves away from
its limit. Eq. 3.40 prints the denominator 4 (q_min - q)^2 (q - q_min)^2; the gradient of
Chan and Dubey's H(q) = sum (q_max - q_min)^2 / (4 (q_max - q)(q - q_min)) has
4 (q_max - q)^2 (q - q_min)^2, which we use (the printed one vanishes nowhere near q_max).

Near-singular J W^-1 J^T: damped least squares with the variable damping of Maciejewski and
Klein: mu^2 = (1 - (sigma_min / sigma_0)^2) mu_max^2 when the smallest singular value
sigma_min of J W^-1/2 drops below sigma_0 (``damping_threshold``), else 0. The solution then
trades a small end-effector error for bounded velocities. With the vehicle columns in J the
weighted Jacobian rarely loses rank (the vehicle can always move the end effector), so this
mainly guards configurations where heavy joint weights and a stretched arm meet.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from uvms.quaternion import quaternion_of, rotation

REFERENCE_PERIOD = 0.008  # s, the period at which the thesis' alpha_h was tuned


@njit(cache=True)
def joint_limit_gradient(q: np.ndarray, q_min: np.ndarray, q_max: np.ndarray) -> np.ndarray:
    """dH/dq_i of eq. 3.40 (denominator corrected, see module docstring), shape (6,).

    Zero at mid-range, growing to infinity at either limit; positive towards q_max.
    """
    span = q_max - q_min
    return span**2 * (2.0 * q - q_max - q_min) / (4.0 * (q_max - q) ** 2 * (q - q_min) ** 2)


@dataclass(frozen=True)
class WeightState:
    """Memory of the weighting law: |dH/dq| and the joint weights of the previous period, (6,) each."""

    grad_prev: np.ndarray
    w_joint: np.ndarray

    @classmethod
    def initial(cls, q: np.ndarray, q_min: np.ndarray, q_max: np.ndarray) -> WeightState:
        """State as if the joints had been still at q: weights 1 + |dH/dq|."""
        g = np.abs(joint_limit_gradient(q, q_min, q_max))
        return cls(grad_prev=g, w_joint=1.0 + g)


def update_weights(
    state: WeightState, q: np.ndarray, q_min: np.ndarray, q_max: np.ndarray, decay: float
) -> WeightState:
    """Joint entries of W for this period (eq. 3.42) as a new state.

    Moving towards a limit (|dH/dq| not decreasing): w = 1 + |dH/dq|, never below the decaying
    previous weight so W does not drop at the switch. Moving away: w - 1 shrinks by ``decay``
    each period (eq. 3.41), so w returns to 1 without the jump Chan and Dubey's rule would make.
    """
    g = np.empty(6)
    w = np.empty(6)
    _weights(q, q_min, q_max, state.grad_prev, state.w_joint, decay, g, w)
    return WeightState(g, w)


@njit(cache=True)
def _weights(q, q_min, q_max, g_prev, w_prev, decay, g, w):
    g[:] = np.abs(joint_limit_gradient(q, q_min, q_max))
    for i in range(6):
        decayed = decay * (w_prev[i] - 1.0)
        w[i] = 1.0 + (max(g[i], decayed) if g[i] >= g_prev[i] else decayed)


@njit(cache=True)
def arm_singular(J: np.ndarray) -> tuple[float, np.ndarray]:
    """The smallest singular value of the arm's Jacobian J[:, 6:12] and its task direction.

    Returns:
        (sigma_min, u_min (6,)): the end-effector body twist (tool frame) the arm can produce
        least of; u_min is a unit vector in the twist coordinates [v, w].
    """
    Ja = np.ascontiguousarray(J[:, 6:12])
    lam, U = np.linalg.eigh(Ja @ Ja.T)
    return np.sqrt(max(lam[0], 0.0)), U[:, 0].copy()


@njit(cache=True)
def arm_sigma_min(J: np.ndarray) -> float:
    """The smallest singular value of the arm's Jacobian J[:, 6:12] alone (cheaper than :func:`arm_singular`)."""
    Ja = np.ascontiguousarray(J[:, 6:12])
    return np.sqrt(max(np.linalg.eigvalsh(Ja @ Ja.T)[0], 0.0))


def arm_dexterity(sigma_min: float, sigma_arm: float) -> float:
    """Factor in (0, 1] for the vehicle weights: (sigma_min(J_arm) / sigma_arm)^2, capped at 1.

    Eq. 3.42 keeps the vehicle weights k_i constant, so when the arm nears a singularity (an
    elbow stretched out, wrist axes aligned) the weighted inverse drives the joints ever faster
    along the lost direction before any damping acts, and tau explodes. Lowering the vehicle
    weights with the arm's smallest singular value hands that direction to the vehicle smoothly.
    ``sigma_arm`` = 0 keeps the thesis' constant weights.
    """
    if sigma_arm <= 0.0:
        return 1.0
    return max(min(1.0, (sigma_min / sigma_arm) ** 2), 1e-4)


@njit(cache=True)
def weighted_pinv(J: np.ndarray, w: np.ndarray, sigma_0: float, mu_max: float) -> tuple[np.ndarray, float]:
    """Damped weighted least-norm pseudo-inverse of J (6, 12) with weights w (12,) (eq. 3.36).

    Returns:
        (J^+ of shape (12, 6), the damping mu^2 used; 0 away from singularities).
    """
    Winv_Jt = np.empty((12, 6))
    for i in range(12):
        for r in range(6):
            Winv_Jt[i, r] = J[r, i] / w[i]
    A = J @ Winv_Jt
    sigma_min2 = np.linalg.eigvalsh(A)[0]
    mu2 = 0.0
    if sigma_min2 < sigma_0**2:
        mu2 = (1.0 - max(sigma_min2, 0.0) / sigma_0**2) * mu_max**2
        for r in range(6):
            A[r, r] += mu2
    return np.linalg.solve(A, Winv_Jt.T).T.copy(), mu2


@njit(cache=True)
def rate_bounds(
    q: np.ndarray, q_lo: np.ndarray, q_hi: np.ndarray, vehicle_limit: np.ndarray, rate: float, accel: float,
    lo: np.ndarray, hi: np.ndarray,
) -> None:  # fmt: skip
    """Velocity bounds lo, hi (12,) for :func:`resolve`: the vehicle's limit and the joints' braking bound.

    A joint at distance d from its margin may move towards it no faster than sqrt(2 a d) (it can
    still stop with deceleration a = ``accel``), and never faster than ``rate``: the reference
    joints glide to their margins instead of hitting them at speed, which would ask the SMC for
    an unbounded deceleration. ``rate`` or ``accel`` infinite: the thesis (no bound).
    """
    for k in range(6):
        lo[k] = -vehicle_limit[k]
        hi[k] = vehicle_limit[k]
    for k in range(6):
        up = rate
        down = rate
        if accel < np.inf:
            up = min(up, np.sqrt(2.0 * accel * max(q_hi[k] - q[k], 0.0)))
            down = min(down, np.sqrt(2.0 * accel * max(q[k] - q_lo[k], 0.0)))
        lo[6 + k] = -down
        hi[6 + k] = up


@njit(cache=True)
def resolve(
    J: np.ndarray, J_pinv: np.ndarray, V: np.ndarray, nu_d: np.ndarray, lo: np.ndarray, hi: np.ndarray
) -> tuple[np.ndarray, float, int]:
    """zeta_d' of eq. 3.48, with the task scaled down if it would leave the velocity bounds [lo, hi].

    The weighted inverse hands the vehicle large velocities when a joint nears its limit (the
    spike of the thesis' section 4.3.2) or the arm nears a singularity; rather than exceed the
    vehicle's limit the commanded end-effector twist V is scaled by the largest s in [0, 1] that
    keeps every entry inside its bounds (the thesis' own suggestion: reject high end-effector
    velocities there). The joint bounds (:func:`rate_bounds`) keep the reference from flipping an
    elbow through a singularity, where the joint rates grow without bound, and from reaching a
    joint margin at speed. Where the null-space part alone is already past a bound, the task may
    only not make it worse.

    Returns:
        (zeta_d' (12,), the scale s applied to V (1 when nothing was limited), the index of the
        entry that set s, or -1).
    """
    task = J_pinv @ V
    # (I - J^+ J) J_v^T nu_d, with J J_v^T = J[:, :6]
    null = -(J_pinv @ (np.ascontiguousarray(J[:, 0:6]) @ nu_d))
    null[0:6] += nu_d
    s = 1.0
    binding = -1
    for k in range(12):
        tv, nv = task[k], null[k]
        if tv == 0.0:
            continue
        top = max(hi[k], nv)
        bottom = min(lo[k], nv)
        x = nv + tv
        sk = 1.0
        if x > top:
            sk = (top - nv) / tv
        elif x < bottom:
            sk = (bottom - nv) / tv
        if sk < s:
            s, binding = sk, k
    return s * task + null, s, binding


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

    Q <- Q * exp(w dt / 2) and p <- p + R(Q) (I dt + (1 - cos th)/|w|^2 w^ + (th - sin th)/|w|^3 w^2) v,
    th = |w| dt (the SE(3) exponential).
    """
    v, w = V[0:3], V[3:6]
    nw = np.sqrt(w[0] ** 2 + w[1] ** 2 + w[2] ** 2)
    th = nw * dt
    W = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
    if th > 1e-8:
        S = dt * np.eye(3) + (1.0 - np.cos(th)) / nw**2 * W + (th - np.sin(th)) / nw**3 * (W @ W)
        c, s = np.cos(th / 2), np.sin(th / 2) / nw
    else:
        S = dt * np.eye(3) + 0.5 * dt**2 * W
        c, s = 1.0, 0.5 * dt
    R = np.empty((3, 3))
    rotation(pq[3:7], R)
    out[0:3] = pq[0:3] + R @ (S @ v)
    a0, a1, a2, a3 = pq[3], pq[4], pq[5], pq[6]
    b1, b2, b3 = s * w[0], s * w[1], s * w[2]
    q0 = a0 * c - a1 * b1 - a2 * b2 - a3 * b3
    q1 = a0 * b1 + a1 * c + a2 * b3 - a3 * b2
    q2 = a0 * b2 - a1 * b3 + a2 * c + a3 * b1
    q3 = a0 * b3 + a1 * b2 - a2 * b1 + a3 * c
    n = np.sqrt(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3)
    out[3] = q0 / n
    out[4] = q1 / n
    out[5] = q2 / n
    out[6] = q3 / n


@njit(cache=True)
def integrate_reference(xi_d: np.ndarray, zeta_d: np.ndarray, dt: float) -> np.ndarray:
    """Eq. 3.49 over one period with zeta_d held: exact SE(3) motion for the vehicle, Euler for q."""
    out = xi_d.copy()
    se3_step(xi_d[0:7], zeta_d[0:6], dt, out[0:7])
    for k in range(6):
        out[7 + k] = xi_d[7 + k] + dt * zeta_d[6 + k]
    return out


@njit(cache=True)
def pose_error(pq_cmd: np.ndarray, g_ref: np.ndarray) -> np.ndarray:
    """[R_ref^T (p_cmd - p_ref); log(R_ref^T R_cmd)], the commanded pose seen from the reference, (6,)."""
    R_ref = np.ascontiguousarray(g_ref[0:3, 0:3])
    e = np.empty(6)
    e[0:3] = R_ref.T @ (pq_cmd[0:3] - g_ref[0:3, 3])
    R_cmd = np.empty((3, 3))
    rotation(pq_cmd[3:7], R_cmd)
    Re = R_ref.T @ R_cmd
    # rotation vector of Re from its axis-angle form
    cos_th = min(max(0.5 * (Re[0, 0] + Re[1, 1] + Re[2, 2] - 1.0), -1.0), 1.0)
    th = np.arccos(cos_th)
    axis = np.array([Re[2, 1] - Re[1, 2], Re[0, 2] - Re[2, 0], Re[1, 0] - Re[0, 1]])
    sin_th = np.sin(th)
    scale = 0.5 if th < 1e-6 else 0.5 * th / sin_th
    e[3:6] = scale * axis
    return e


@njit(cache=True)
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
        R_ref = np.ascontiguousarray(g_ref[0:3, 0:3])
        pq_cmd[0:3] = g_ref[0:3, 3] + R_ref @ e[0:3]
        th = np.sqrt(e[3] ** 2 + e[4] ** 2 + e[5] ** 2)
        Q_ref = np.empty(4)
        quaternion_of(R_ref, Q_ref)
        c = np.cos(th / 2)
        s = 0.5 if th < 1e-12 else np.sin(th / 2) / th
        b = np.array([c, s * e[3], s * e[4], s * e[5]])
        a0, a1, a2, a3 = Q_ref[0], Q_ref[1], Q_ref[2], Q_ref[3]
        pq_cmd[3] = a0 * b[0] - a1 * b[1] - a2 * b[2] - a3 * b[3]
        pq_cmd[4] = a0 * b[1] + a1 * b[0] + a2 * b[3] - a3 * b[2]
        pq_cmd[5] = a0 * b[2] - a1 * b[3] + a2 * b[0] + a3 * b[1]
        pq_cmd[6] = a0 * b[3] + a1 * b[2] - a2 * b[1] + a3 * b[0]
    for k in range(6):
        out_V[k] = V[k] + gain * e[k]
    return slipped


@njit(cache=True)
def clamp_joints(xi: np.ndarray, zeta: np.ndarray, q_lo: np.ndarray, q_hi: np.ndarray) -> np.ndarray:
    """Hard joint stops, in place: a joint past [q_lo, q_hi] is put back and loses its outward rate.

    Used on the reference (with a margin inside the limits) and on the plant (an inelastic
    mechanical stop at the limits), so that the joints never leave [q_min, q_max].

    Returns:
        Which joints were stopped, (6,) bool.
    """
    stop = np.zeros(6, dtype=np.bool_)
    for k in range(6):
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
    # relative rotation Q_bar * Q_d = [c, v]; its angle is 2 atan2(|v|, |c|)
    a0, a1, a2, a3 = xi[3], -xi[4], -xi[5], -xi[6]
    b0, b1, b2, b3 = xi_d[3], xi_d[4], xi_d[5], xi_d[6]
    c = a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3
    v1 = a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2
    v2 = a0 * b2 - a1 * b3 + a2 * b0 + a3 * b1
    v3 = a0 * b3 + a1 * b2 - a2 * b1 + a3 * b0
    nv = np.sqrt(v1 * v1 + v2 * v2 + v3 * v3)
    if c < 0.0:
        c, v1, v2, v3 = -c, -v1, -v2, -v3
    th = 2.0 * np.arctan2(nv, c)
    if th > r_ang and nv > 0.0:
        # Q_d <- Q * exp(r_ang * axis / 2)
        h = 0.5 * r_ang
        s = np.sin(h) / nv
        e0, e1, e2, e3 = np.cos(h), s * v1, s * v2, s * v3
        q0, q1, q2, q3 = xi[3], xi[4], xi[5], xi[6]
        xi_d[3] = q0 * e0 - q1 * e1 - q2 * e2 - q3 * e3
        xi_d[4] = q0 * e1 + q1 * e0 + q2 * e3 - q3 * e2
        xi_d[5] = q0 * e2 - q1 * e3 + q2 * e0 + q3 * e1
        xi_d[6] = q0 * e3 + q1 * e2 - q2 * e1 + q3 * e0
        pulled = True
    return pulled
