"""The kinematic control of one period after the vehicle events, in one compiled call (eqs. 3.36-3.50).

:func:`resolve_reference` takes the end-effector twist V_ref (the pilot's after the governor and
the closed-loop inverse kinematics) and the vehicle reference nu_d of Algorithms 1-2, and gives
the reference of the period: the joint weights (eqs. 3.40-3.42), the weighted inverse (3.36) and
zeta_d' (3.48) within the velocity and joint braking bounds, a joint that holds the task back
locked (saturation in the null space), the rate bound or the filter of eq. 3.50, and xi_d
integrated over the period (3.49) within the joint margins and the vehicle's leash. It is the
sequence of ``uvms.control.redundancy`` and ``uvms.control.reference`` that
``uvms.Simulation.step`` runs, compiled as one: each of those stays the one definition of its
step, and the arithmetic is theirs operation for operation (a replay gives the same bits).

Sizes: n joints, nv = 6 + n, nq = 7 + n.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from uvms.control import redundancy, reference

JOINT_LOCKS = 2  # joints that may be locked in one period
LOCKED_WEIGHT = 1e9  # the W entry of a locked joint

# Entries of the ``limits`` array of resolve_reference (the settings a period reads)
DT, DAMPING_THRESHOLD, DAMPING_MAX, JOINT_RATE, JOINT_ACCEL, DECAY, LEASH_POS, LEASH_ANG, FILTER, LEASH = range(10)


@njit(cache=True)
def resolve_reference(
    J: np.ndarray,
    V: np.ndarray,
    V_ref: np.ndarray,
    nu_d: np.ndarray,
    k_v: float,
    xi: np.ndarray,
    xi_d: np.ndarray,
    zeta_d_prev: np.ndarray,
    pq_cmd: np.ndarray,
    grad_prev: np.ndarray,
    w_joint_prev: np.ndarray,
    q_min: np.ndarray,
    q_max: np.ndarray,
    q_lo: np.ndarray,
    q_hi: np.ndarray,
    w_vehicle: np.ndarray,
    vehicle_limit: np.ndarray,
    shaping: np.ndarray,
    limits: np.ndarray,
    grad: np.ndarray,
    w_joint: np.ndarray,
    w: np.ndarray,
    zeta_d: np.ndarray,
    zeta_d_dot: np.ndarray,
    xi_d_next: np.ndarray,
    pq_next: np.ndarray,
) -> float:
    """The period's reference from the resolved twist; writes the outputs, returns the task's scale.

    Args:
        J: J_e0 at the reference xi_d (eq. 2.49), (6, nv).
        V: the twist the commanded pose moves with, tool frame (6,) [m/s, rad/s].
        V_ref: the twist to resolve (V plus the CLIK correction), (6,).
        nu_d: the vehicle reference of Algorithms 1-2, (6,).
        k_v: the factor of the vehicle weights (``redundancy.arm_dexterity``; 1 = the thesis').
        xi: measured configuration (nq,) (the leash's anchor).
        xi_d: reference configuration at the period's start (nq,).
        zeta_d_prev: the previous period's zeta_d (nv,).
        pq_cmd: the commanded pose [p, Q] after the CLIK, (7,).
        grad_prev: the weighting law's |dH/dq| of the previous period (``redundancy.WeightState``), (n,).
        w_joint_prev: its joint weights of the previous period, (n,).
        q_min: lower joint limits (n,) [rad].
        q_max: upper joint limits (n,) [rad].
        q_lo: the reference's lower margins within them (n,) [rad].
        q_hi: the reference's upper margins (n,) [rad].
        w_vehicle: the vehicle weights k_i of eq. 3.42, (6,).
        vehicle_limit: the vehicle's velocity limit (6,).
        shaping: (3, nv): the reference's rate bound per period (``reference.slew``), the time
            constants T of the filter of eq. 3.50 [s] and its decay exp(-dt / T) over a period.
        limits: [dt, damping threshold sigma_0, damping mu_max, joint rate limit, joint
            acceleration limit (inf = none), weight decay per period, leash radius [m], leash
            angle [rad], filter (1/0), leash (1/0)], indexed by the constants of this module.
        grad: output, the weighting law's new |dH/dq| (n,).
        w_joint: output, the new joint weights (n,).
        w: output, the diagonal of W used (nv,) (with a locked joint's ``LOCKED_WEIGHT``).
        zeta_d: output, the reference velocity (nv,).
        zeta_d_dot: output, its rate (nv,).
        xi_d_next: output, xi_d at the period's end (nq,).
        pq_next: output, the commanded pose at the period's end (7,).
    """
    dt = limits[DT]
    nv = w.shape[0]
    redundancy._weights(xi_d[7:], q_min, q_max, grad_prev, w_joint_prev, limits[DECAY], grad, w_joint)
    for k in range(6):
        w[k] = w_vehicle[k] * k_v
    for k in range(nv - 6):
        w[6 + k] = w_joint[k]
    J_pinv, _ = redundancy.weighted_pinv(J, w, limits[DAMPING_THRESHOLD], limits[DAMPING_MAX])
    lo, hi = np.empty(nv), np.empty(nv)
    redundancy.rate_bounds(xi_d[7:], q_lo, q_hi, vehicle_limit, limits[JOINT_RATE], limits[JOINT_ACCEL], lo, hi)
    zeta_cmd, task_scale, k = redundancy.resolve(J, J_pinv, V_ref, nu_d, lo, hi)
    for _ in range(JOINT_LOCKS):
        # a joint that holds the whole task back is locked and the task re-solved without it
        # (saturation in the null space): the others, and the vehicle, take over its share;
        # what is left of the locked joint's motion (~1/LOCKED_WEIGHT) is the reference clamp's
        if task_scale >= 1.0 or k < 6:
            break
        w_locked = w.copy()
        w_locked[k] = LOCKED_WEIGHT
        lo_l, hi_l = lo.copy(), hi.copy()
        lo_l[k], hi_l[k] = -np.inf, np.inf
        J_pinv_l, _ = redundancy.weighted_pinv(J, w_locked, limits[DAMPING_THRESHOLD], limits[DAMPING_MAX])
        zeta_l, scale_l, k_l = redundancy.resolve(J, J_pinv_l, V_ref, nu_d, lo_l, hi_l)
        if scale_l <= task_scale:
            break
        zeta_cmd, task_scale, k, lo, hi = zeta_l, scale_l, k_l, lo_l, hi_l
        w[:] = w_locked
    if limits[FILTER] != 0.0:
        # eq. 3.50 over the period, exact for a zeta_cmd held over it
        for r in range(nv):
            zeta_d_dot[r] = (zeta_cmd[r] - zeta_d_prev[r]) / shaping[1, r]
            zeta_d[r] = zeta_cmd[r] + shaping[2, r] * (zeta_d_prev[r] - zeta_cmd[r])
    else:
        # the reference's own rate over the period: a deterministic signal, not a measurement
        zeta_d[:] = reference.slew(zeta_cmd, zeta_d_prev, shaping[0])
        for r in range(nv):
            zeta_d_dot[r] = (zeta_d[r] - zeta_d_prev[r]) / dt
    xi_d_next[:] = reference.integrate_reference(xi_d, zeta_d, dt)
    reference.clamp_joints(xi_d_next, zeta_d, q_lo, q_hi)
    if limits[LEASH] != 0.0:
        reference.leash(xi_d_next, xi, limits[LEASH_POS], limits[LEASH_ANG])
    reference.se3_step(pq_cmd, V, dt, pq_next)
    return task_scale
