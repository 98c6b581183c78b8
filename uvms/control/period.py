"""The kinematic control of one control period, in one compiled call (thesis 3.2, eqs. 3.36-3.68).

:func:`kinematic_control` is what ``uvms.Simulation.step`` runs between the pilot's validated
twist and the sliding-mode controller: J_e0 at the reference and the arm's dexterity factor
(``redundancy.arm_dexterity``), the command governor (``uvms.control.governor``), the
closed-loop inverse kinematics (``reference.clik``), Algorithms 1-2 with the reference model
(``uvms.control.vehicle``) and the thrust bound of the vehicle reference, then
:func:`resolve_reference`. Each of those stays the one definition of its step (the Python entry
points, e.g. ``vehicle.command``, call the same kernels); compiled as one call, the period pays
one dispatch instead of a dozen, and the arithmetic is theirs operation for operation (a replay
gives the same bits).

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

from uvms import linalg
from uvms._numba_cache import njit
from uvms.control import governor, redundancy, reference, vehicle
from uvms.geometry.quaternion import rotation, to_rpy
from uvms.kinematics.dh import body_jacobian, poses
from uvms.workspace._bvh import closer_than_many, unsigned_distance_many
from uvms.workspace._grid import contains_many

JOINT_LOCKS = 2  # joints that may be locked in one period
LOCKED_WEIGHT = 1e9  # the W entry of a locked joint

# Entries of the ``limits`` array of resolve_reference and kinematic_control (the settings a period reads)
DT, DAMPING_THRESHOLD, DAMPING_MAX, JOINT_RATE, JOINT_ACCEL, DECAY, LEASH_POS, LEASH_ANG, FILTER, LEASH = range(10)
CLIK_GAIN, CLIK_POS, CLIK_ANG, REACH_MARGIN, THRUST_FORCE, ANTICIPATION = range(10, 16)
N_LIMITS = 16


@njit(cache=True)
def kinematic_control(
    V_in: np.ndarray,
    chain: np.ndarray,
    sigma_arm: float,
    xi: np.ndarray,
    zeta: np.ndarray,
    xi_d: np.ndarray,
    zeta_d_prev: np.ndarray,
    pq_cmd_prev: np.ndarray,
    g_be_d: np.ndarray,
    g_0e_d: np.ndarray,
    g_0e: np.ndarray,
    nu_prev: np.ndarray,
    event_flags: np.ndarray,
    grad_prev: np.ndarray,
    w_joint_prev: np.ndarray,
    ws_V: np.ndarray,
    ws_F: np.ndarray,
    ws_cells: np.ndarray,
    ws_col_start: np.ndarray,
    ws_col_tris: np.ndarray,
    ws_lo: np.ndarray,
    ws_inv_h: float,
    ws_boxes: np.ndarray,
    ws_nodes: np.ndarray,
    ws_order: np.ndarray,
    p_bs: np.ndarray,
    wi_radius: float,
    q_min: np.ndarray,
    q_max: np.ndarray,
    q_lo: np.ndarray,
    q_hi: np.ndarray,
    M_v: np.ndarray,
    w_vehicle: np.ndarray,
    governor_limits: np.ndarray,
    event_scalars: np.ndarray,
    event_vectors: np.ndarray,
    shaping: np.ndarray,
    limits: np.ndarray,
    V: np.ndarray,
    pq_cmd: np.ndarray,
    nu_d: np.ndarray,
    cases: np.ndarray,
    grad: np.ndarray,
    w_joint: np.ndarray,
    w: np.ndarray,
    zeta_d: np.ndarray,
    zeta_d_dot: np.ndarray,
    xi_d_next: np.ndarray,
    pq_next: np.ndarray,
) -> float:
    """One period's kinematic control from the pilot's twist; writes the outputs, returns the task's scale.

    Args:
        V_in: the pilot's twist, tool frame, clipped to its limits (6,) [m/s, rad/s].
        chain: the model's chain rows (``Model.chain``): J_e0 at the reference xi_d (eq. 2.49).
        sigma_arm: the singularity threshold of ``redundancy.arm_dexterity``, the factor of the
            vehicle weights (0 = the thesis' constant weights).
        xi: measured configuration (nq,).
        zeta: measured velocity (nv,).
        xi_d: reference configuration at the period's start (nq,).
        zeta_d_prev: the last period's zeta_d (nv,).
        pq_cmd_prev: the commanded pose [p, Q] before this period (7,).
        g_be_d: the reference end-effector pose in F_b (4, 4).
        g_0e_d: the reference end-effector pose in F_0 (4, 4).
        g_0e: the measured end-effector pose (4, 4).
        nu_prev: the vehicle reference nu_d of the last period (6,).
        event_flags: [returnToW_i, returnToPsi_i] of the last period (2,) bool (not modified).
        grad_prev: the weighting law's |dH/dq| of the last period (n,).
        w_joint_prev: its joint weights of the last period (n,).
        ws_V: W_s's vertices in F_b (``Workspace.vertices``).
        ws_F: its triangles (``Workspace.faces``).
        ws_cells: its inside/outside grid (``Workspace.query_arrays``).
        ws_col_start: the grid's column starts.
        ws_col_tris: the grid's column triangles.
        ws_lo: the grid's corner [m].
        ws_inv_h: 1 / its cell size [1/m].
        ws_boxes: the boxes of the triangles' bounding-volume hierarchy.
        ws_nodes: its nodes.
        ws_order: its triangle order.
        p_bs: O_s in F_b [m] (3,).
        wi_radius: the radius of W_i [m].
        q_min: lower joint limits (n,) [rad].
        q_max: upper joint limits (n,) [rad].
        q_lo: the reference's lower joint margins (n,) [rad].
        q_hi: its upper joint margins (n,) [rad].
        M_v: the vehicle's block of M at F_b (6, 6) (``vehicle.limit_thrust``).
        w_vehicle: the vehicle weights k_i of eq. 3.42, (6,).
        governor_limits: the governor's settings (``governor.govern``).
        event_scalars: the events' scalar settings (``vehicle.parameters``).
        event_vectors: their vector settings.
        shaping: as :func:`resolve_reference`.
        limits: (N_LIMITS,): those of :func:`resolve_reference`, then the CLIK gain, its error
            bounds [m, rad], the governor's reach margin [m], the thrust the vehicle reference
            may ask for [N] (inf = no bound) and the anticipation of Algorithm 1 [m/s^2].
        V: output, the twist after the governor (6,).
        pq_cmd: output, the commanded pose after the CLIK's slip (7,).
        nu_d: output, the vehicle reference (6,).
        cases: output, [governor flags, Algorithm 1 case, Algorithm 2 case, returnToW_i,
            returnToPsi_i] (5,) int.
        grad: output, as :func:`resolve_reference`.
        w_joint: output, as :func:`resolve_reference`.
        w: output, as :func:`resolve_reference`.
        zeta_d: output, as :func:`resolve_reference`.
        zeta_d_dot: output, as :func:`resolve_reference`.
        xi_d_next: output, as :func:`resolve_reference`.
        pq_next: output, as :func:`resolve_reference`.
    """
    dt = limits[DT]
    # J_e0 at the reference: the body Jacobian of F_e = F_n depends on the joints only
    n = chain.shape[0]
    R_b, p_b, axes = np.empty((n + 1, 3, 3)), np.empty((n + 1, 3)), np.empty((n, 6))
    poses(chain, xi_d[7:], R_b, p_b, axes)
    J = np.empty((6, 6 + n))
    body_jacobian(R_b, p_b, axes, n, J)
    k_v = 1.0
    if sigma_arm != 0.0 and not redundancy.arm_sigma_at_least(J, sigma_arm):
        k_v = redundancy.arm_dexterity(redundancy.arm_sigma_min(J), sigma_arm)
    R_0b_d = np.empty((3, 3))
    rotation(xi_d[3:7], R_0b_d)
    # W_s at the reference end effector (the grid, as Workspace.contains)
    P = np.empty((1, 3))
    for r in range(3):
        P[0, r] = g_be_d[r, 3]
    inside = contains_many(P, ws_V, ws_F, ws_cells, ws_col_start, ws_col_tris, ws_lo, ws_inv_h)[0]
    # the command governor takes off what the UVMS cannot follow
    moving = False
    for k in range(6):
        moving = moving or V_in[k] != 0.0
    flags = 0
    if moving:
        depth = 0.0
        if limits[REACH_MARGIN] > 0.0 and not inside:
            depth = unsigned_distance_many(P, ws_V, ws_F, ws_boxes, ws_nodes, ws_order)[0]
        flags = governor.govern(V_in, R_0b_d, g_be_d, p_bs, depth, zeta[0:6], pq_cmd_prev, g_0e, J, governor_limits, V)
    else:
        linalg.put(V, 0, V_in)
    # the CLIK, held to the commanded pose
    linalg.put(pq_cmd, 0, pq_cmd_prev)
    V_ref = np.empty(6)
    e_max = np.empty(2)
    e_max[0], e_max[1] = limits[CLIK_POS], limits[CLIK_ANG]
    reference.clik(pq_cmd, g_0e_d, V, limits[CLIK_GAIN], e_max, V_ref)
    # Algorithms 1-2 and the reference model (vehicle.command), within the thrust
    gap = vehicle.exit_gap(g_be_d, V_ref, p_bs, limits[ANTICIPATION]) if inside else -1.0
    exit_soon = gap >= 0.0 and closer_than_many(P, gap, ws_V, ws_F, ws_boxes, ws_nodes, ws_order)[0]
    ev = event_flags.copy()
    lin, ang = vehicle._command(
        g_be_d, V_ref, to_rpy(R_0b_d), nu_prev, p_bs, wi_radius, inside, exit_soon, ev, event_scalars,
        event_vectors, dt, nu_d,
    )  # fmt: skip
    vehicle.limit_thrust(nu_prev, nu_d, M_v, limits[THRUST_FORCE], dt)
    cases[0], cases[1], cases[2], cases[3], cases[4] = flags, lin, ang, ev[0], ev[1]
    return resolve_reference(
        J, V, V_ref, nu_d, k_v, xi, xi_d, zeta_d_prev, pq_cmd, grad_prev, w_joint_prev, q_min, q_max, q_lo, q_hi,
        w_vehicle, event_vectors[1], shaping, limits, grad, w_joint, w, zeta_d, zeta_d_dot, xi_d_next, pq_next,
    )  # fmt: skip


@njit(cache=True, inline="always")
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
        linalg.put(w, 0, w_locked)
    if limits[FILTER] != 0.0:
        # eq. 3.50 over the period, exact for a zeta_cmd held over it
        for r in range(nv):
            zeta_d_dot[r] = (zeta_cmd[r] - zeta_d_prev[r]) / shaping[1, r]
            zeta_d[r] = zeta_cmd[r] + shaping[2, r] * (zeta_d_prev[r] - zeta_cmd[r])
    else:
        # the reference's own rate over the period: a deterministic signal, not a measurement
        linalg.put(zeta_d, 0, reference.slew(zeta_cmd, zeta_d_prev, shaping[0]))
        for r in range(nv):
            zeta_d_dot[r] = (zeta_d[r] - zeta_d_prev[r]) / dt
    linalg.put(xi_d_next, 0, reference.integrate_reference(xi_d, zeta_d, dt))
    reference.clamp_joints(xi_d_next, zeta_d, q_lo, q_hi)
    if limits[LEASH] != 0.0:
        reference.leash(xi_d_next, xi, limits[LEASH_POS], limits[LEASH_ANG])
    reference.se3_step(pq_cmd, V, dt, pq_next)
    return task_scale
