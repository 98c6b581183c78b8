"""The control period of the closed loop fused into compiled calls (thesis Fig. 3.1), for one UVMS or many.

A period, from the pilot's twist already validated, in the tool frame and clipped
(``uvms.control.command.tool_twist``; a batch resolves its pilots' twists with its compiled twin,
:func:`resolve_twist`), is
1. J_e0 at the reference xi_d (eqs. 2.48-2.50) and the kinematic control
   (``uvms.control.period.kinematic_control``: the arm's dexterity factor, governor, CLIK,
   Algorithms 1-2, eqs. 3.36-3.50), one compiled call;
2. :func:`plant`: the sliding-mode controller at the measured state (eq. 3.28, ``uvms.control.smc``,
   its terms ``uvms.dynamics.bodies.products``: no pinocchio call), its estimates at v_c at the
   vehicle (the water at the period's start), the plant over dt (``uvms.integrator.rk4``) with
   tau held, the ideal actuator clipped to tau_limit, and the arm's hard stops (the impulse
   they pass on is the caller's, ``uvms.simulation.hard_stop_impulse``), the end effector's
   poses at the new xi and xi_d, and the watchdog's checks (``uvms.control.watchdog``).
Each of those stays the one definition of its step. ``mode`` picks the plant: :data:`DYNAMIC`
(as above) or :data:`KINEMATIC` (thesis 4.1: the plant follows the reference exactly). A
vehicle with thrusters (their allocation and lag) takes ``Simulation``'s own path.

:func:`advance` is the whole period fused, and :func:`advance_many` N independent UVMS of one
model and one setting (state and outputs with a leading axis of N): ``uvms.SimulationBatch``.
``uvms.Simulation.step`` makes the kinematic control's call and then 2 through its Python entries
(``Simulation._control_and_plant``: the same kernels in the same order, so a batch gives the
same bits as N ``Simulation`` s): numba generates a function's machine code again with all its
callees, and fusing the plant's half into the server's loop cost each first start of
``uvms serve`` 6-15 s (73-81 s against 62-71 s, alternating cold starts), the whole period
fused 9-20 s (72-84 s against 57-63 s). A batch pays that compilation at its first use.

Sizes: n joints, nv = 6 + n, nq = 7 + n.
"""

from __future__ import annotations

import numpy as np
from numba import prange

from uvms import linalg
from uvms._numba_cache import njit
from uvms.control import period, reference, smc, watchdog
from uvms.dynamics import current as water
from uvms.geometry.quaternion import rotation
from uvms.integrator import rk4
from uvms.kinematics import dh

DYNAMIC, KINEMATIC = 0, 1  # the plant of a period (``mode``)
TOOL, VEHICLE, WORLD = range(3)  # the pilot's frames, as ``command.FRAMES`` orders them
# SMC settings packed for the period: entries of ``smc_scalars`` and rows of ``smc_vectors`` (nv,)
LAM, ATTITUDE, EPSILON, TAU_LIMIT, SCALE = 0, 1, 2, 3, slice(4, 9)
KI, KD, KS, INTEGRAL_LIMIT = range(4)
N_CHECKS = 5  # the watchdog's values (``watchdog.CHECKS``)


# a function of its own: inlined (inline="always"), it made the batch's first step compile 1.5-2 s longer
# (46.6, 47.0 s against 45.0, 45.3 s after a Simulation's first step, on an empty cache), to save a call
@njit(cache=True)
def resolve_twist(twist, frame, Q_0b_d, g_be_d, max_speed, max_rate, R_0b, V):
    """``uvms.control.command.tool_twist``'s resolution of a finite pilot twist (6,), compiled: into V (6,).

    Operation for operation the same arithmetic (the same bits): the twist's parts in F_e, from
    F_b with R_be (the top-left 3 x 3 of g_be_d) for ``frame`` VEHICLE, from F_0 with R_0b (of the
    quaternion Q_0b_d (4,), into the scratch R_0b (3, 3)) and then R_be for WORLD; each part clipped
    to its norm limit [m/s, rad/s] (the norms of the twist as given). ``frame``: the index of its
    name in ``command.FRAMES``. A batch resolves its rows in its one call with it.
    """
    vx, vy, vz, wx, wy, wz = twist[0], twist[1], twist[2], twist[3], twist[4], twist[5]
    n_v = np.sqrt(vx * vx + vy * vy + vz * vz)
    n_w = np.sqrt(wx * wx + wy * wy + wz * wz)
    if frame == WORLD:
        rotation(Q_0b_d, R_0b)
        vx, vy, vz = _transposed_times(R_0b, vx, vy, vz)
        wx, wy, wz = _transposed_times(R_0b, wx, wy, wz)
    if frame != TOOL:
        vx, vy, vz = _transposed_times(g_be_d, vx, vy, vz)
        wx, wy, wz = _transposed_times(g_be_d, wx, wy, wz)
    # tool_twist's factor, 1.0 below the limit: x * 1.0 is x, so an unclipped tool twist is itself
    k_v = max_speed / n_v if n_v > max_speed else 1.0
    k_w = max_rate / n_w if n_w > max_rate else 1.0
    V[0], V[1], V[2] = vx * k_v, vy * k_v, vz * k_v
    V[3], V[4], V[5] = wx * k_w, wy * k_w, wz * k_w


@njit(cache=True, forceinline=True)
def _transposed_times(R, x, y, z):
    """R^T [x, y, z] for the rotation in the top-left 3 x 3 of ``R``, each sum in ``tool_twist``'s order."""
    return (
        R[0, 0] * x + R[1, 0] * y + R[2, 0] * z,
        R[0, 1] * x + R[1, 1] * y + R[2, 1] * z,
        R[0, 2] * x + R[1, 2] * y + R[2, 2] * z,
    )


@njit(cache=True)
def plant(
    mode, xi, zeta, xi_d, zeta_d, zeta_d_dot, xi_d_next, pq_next, z, uniform,
    profile, chain, body, MA, env, MRB, stiffness, q_min, q_max, dt, smc_scalars, Kq, smc_vectors, watchdog_limits,
    tau, saturated, xi_next, zeta_next, zeta_free, stop, z_next, poses_next, checks,
):  # fmt: skip
    """The SMC and the plant of one period after the kinematic control; writes the outputs, returns (status, check).

    Args:
        mode: :data:`DYNAMIC` or :data:`KINEMATIC`.
        xi: the measured configuration at the period's start (nq,).
        zeta: the measured velocity at the period's start (nv,).
        xi_d: the reference configuration at the period's start (nq,).
        zeta_d: the period's reference velocity (nv,) (``period.kinematic_control``).
        zeta_d_dot: its rate (nv,).
        xi_d_next: the reference at the period's end (nq,).
        pq_next: the commanded end-effector pose at the period's end (7,) (the watchdog's).
        z: the SMC's integral of the error (nv,).
        uniform: the current's uniform part during the period (2, 3) [m/s, m/s^2], F_0
            (``Water.advance``); the SMC's estimate is v_c at the vehicle at the period's start
            (``Water.velocity``).
        profile: the current's depth profile (k, 4).
        chain: the model's chain rows (``Model.chain``).
        body: its packed bodies (``Model.body_array``).
        MA: its added mass at the body origins (``Model.added_mass_origin``).
        env: [g, rho] (``Model.env``).
        MRB: its rigid-body inertias at the body origins (``Model.rigid_inertia_origin``).
        stiffness: (lambda_lin, lambda_quad) of ``Model.stiffness`` (2,).
        q_min: the lower joint limits (n,) [rad]: the hard stops.
        q_max: the upper joint limits (n,) [rad].
        dt: the period [s].
        smc_scalars: [lambda, c, epsilon, tau_limit (inf = none), the estimate scales of M, C, D, N,
            Xi] (9,), indexed by this module's constants.
        Kq: the SMC's joint gains (n,).
        smc_vectors: rows K_i, K_d, K_s and the integral limit (4, nv).
        watchdog_limits: ``watchdog.bounds`` (5,).
        tau: output, the generalised forces held over the period (nv,) (zero without the SMC).
        saturated: output, which of them are at their limit (nv,) bool.
        xi_next: output, the plant at the period's end (the reference's in :data:`KINEMATIC`), the
            joints clamped to their limits.
        zeta_next: output, its velocity; on a hard stop without the impulse it passes on.
        zeta_free: output, zeta at the period's end before the stops (:data:`DYNAMIC`).
        stop: output, the joints on a hard stop (n,) bool: the caller applies
            ``uvms.simulation.hard_stop_impulse`` and checks the watchdog again (numpy's solver:
            compiled, it would cost 11 s of every first start, for a rare event).
        z_next: output, the SMC's integral after the period.
        poses_next: output, the poses (4, 4, 4) at xi_next and xi_d_next (``uvms.simulation.EEPoses``).
        checks: output, the watchdog's values (5,).

    Returns:
        (the plant's RK4 substeps or -1 / -2 as ``rk4`` (0 without a plant), the first watchdog
        check violated or -1).
    """
    nv = zeta.shape[0]
    status = 0
    if mode == KINEMATIC:
        linalg.put(xi_next, 0, xi_d_next)
        linalg.put(zeta_next, 0, zeta_d)
        tau[:] = 0.0
        saturated[:] = False
        stop[:] = False
        linalg.put(z_next, 0, z)
    else:
        # the controller's estimate: v_c at the vehicle now (Water.velocity's arithmetic)
        field = np.zeros((2, 3))
        field[0] = uniform[0]
        est = np.empty((3, 3))
        water.flow(field, profile, 0.0, xi[2], 0.0, est)
        est[1:] = 0.0
        out = np.empty((smc.OUT_ROWS, nv))
        smc._control(
            smc_scalars[LAM], smc_scalars[ATTITUDE], Kq, smc_vectors[KI], z, xi, zeta, xi_d, zeta_d, zeta_d_dot,
            chain, body, MA, env, est, MRB, smc_scalars[SCALE], smc_vectors[KD], smc_vectors[KS], smc_scalars[EPSILON],
            smc_scalars[TAU_LIMIT], smc_vectors[INTEGRAL_LIMIT], dt, out, saturated,
        )  # fmt: skip
        linalg.put(tau, 0, out[smc.OUT_TAU])
        linalg.put(z_next, 0, out[smc.OUT_Z_NEXT])
        status = rk4(chain, body, MA, env, MRB, xi, zeta, tau, uniform, profile, dt, stiffness[0], stiffness[1],
                     xi_next, zeta_next)  # fmt: skip
        if status < 0:
            return status, -1
        linalg.put(zeta_free, 0, zeta_next)
        linalg.put(stop, 0, reference.clamp_joints(xi_next, zeta_next, q_min, q_max))
    dh.ee_poses(chain, xi_next, poses_next[0], poses_next[1])
    dh.ee_poses(chain, xi_d_next, poses_next[2], poses_next[3])
    check = watchdog._first_violation(watchdog_limits, pq_next[0:3], poses_next[1], xi_next, xi_d_next, zeta_next,
                                      checks)  # fmt: skip
    return status, check


@njit(cache=True)
def advance(
    mode, V_in, xi, zeta, xi_d, zeta_d_prev, pq_cmd_prev, poses, nu_prev, event_flags, grad_prev, w_joint_prev, z,
    uniform, chain, sigma_arm, ws_V, ws_F, ws_cells, ws_col_start, ws_col_tris, ws_lo, ws_inv_h, ws_boxes, ws_nodes,
    ws_order, p_bs, wi_radius, q_min, q_max, q_lo, q_hi, M_v, w_vehicle, governor_limits, event_scalars,
    event_vectors, shaping, limits, profile, chain_, body, MA, env, MRB, stiffness, q_min_, q_max_, dt, smc_scalars,
    Kq, smc_vectors, watchdog_limits, V, pq_cmd, nu_d, cases, grad, w_joint, w, zeta_d, zeta_d_dot, xi_d_next,
    pq_next, tau, saturated, xi_next, zeta_next, zeta_free, stop, z_next, poses_next, checks,
):  # fmt: skip
    """One whole period: ``period.kinematic_control``, then :func:`plant`.

    The arguments are theirs in their order: the kinematic control's (its state and z, the
    current's ``uniform``, its constants from ``chain`` to ``limits``), the plant's constants
    (``profile`` to ``watchdog_limits``; ``chain_``, ``q_min_`` and ``q_max_`` are the same arrays
    again), then their outputs. Returns (task scale, plant status, watchdog check).
    """
    task_scale = period.kinematic_control(
        V_in, chain, sigma_arm, xi, zeta, xi_d, zeta_d_prev, pq_cmd_prev, poses[2], poses[3], poses[1], nu_prev,
        event_flags, grad_prev, w_joint_prev, ws_V, ws_F, ws_cells, ws_col_start, ws_col_tris, ws_lo, ws_inv_h,
        ws_boxes, ws_nodes, ws_order, p_bs, wi_radius, q_min, q_max, q_lo, q_hi, M_v, w_vehicle, governor_limits,
        event_scalars, event_vectors, shaping, limits, V, pq_cmd, nu_d, cases, grad, w_joint, w, zeta_d, zeta_d_dot,
        xi_d_next, pq_next,
    )  # fmt: skip
    status, check = plant(
        mode, xi, zeta, xi_d, zeta_d, zeta_d_dot, xi_d_next, pq_next, z, uniform, profile, chain_, body, MA, env, MRB,
        stiffness, q_min_, q_max_, dt, smc_scalars, Kq, smc_vectors, watchdog_limits, tau, saturated, xi_next,
        zeta_next, zeta_free, stop, z_next, poses_next, checks,
    )  # fmt: skip
    return task_scale, status, check


@njit(cache=True, parallel=True)
def advance_many(
    mode, active, twist, frame, max_speed, max_rate, V_in, xi, zeta, xi_d, zeta_d_prev, pq_cmd_prev, poses, nu_prev,
    event_flags, grad_prev, w_joint_prev, z, uniform, chain, sigma_arm, ws_V, ws_F, ws_cells, ws_col_start,
    ws_col_tris, ws_lo, ws_inv_h, ws_boxes, ws_nodes, ws_order, p_bs, wi_radius, q_min, q_max, q_lo, q_hi, M_v,
    w_vehicle, governor_limits, event_scalars, event_vectors, shaping, limits, profile, chain_, body, MA, env, MRB,
    stiffness, q_min_, q_max_, dt, smc_scalars, Kq, smc_vectors, watchdog_limits, V, pq_cmd, nu_d, grad, w_joint, w,
    zeta_d, zeta_d_dot, xi_d_next, pq_next, tau, saturated, xi_next, zeta_next, zeta_free, stop, z_next, poses_next,
    checks, task_scale, status, check, t, t_next, limit_flags, event_cases, event_flags_next, holding, actuators_off,
):  # fmt: skip
    """:func:`advance` for every UVMS k with ``active[k]``: the arguments per UVMS with a leading axis N.

    Each pilot's twist (N, 6), finite, in ``frame`` (:data:`TOOL`, ...) goes to V_in (N, 6) by
    :func:`resolve_twist` with the speed limits [m/s, rad/s]. ``uniform`` is (N, 2, 3): each UVMS's
    water. The model, W_s and settings are shared. Writes row k of every output, and
    task_scale[k], status[k], check[k] (N,) for what :func:`advance` returns; rows of inactive
    UVMS are left as they are. The kinematic control's cases
    (``period.kinematic_control``) go to the loop state's rows as ``Simulation.step`` keeps them:
    limit_flags (N,), event_cases (N, 2), event_flags_next (N, 2) bool; t_next = t + dt, and
    holding and actuators_off cleared. The UVMS are independent, so they run on numba's threads
    (``numba.set_num_threads`` in the calling thread chooses how many); each writes only its rows,
    and its arithmetic is the same whichever thread runs it.
    """
    for k in prange(active.shape[0]):
        if not active[k]:
            continue
        cases = np.empty(5, dtype=np.int64)
        R_0b = np.empty((3, 3))
        resolve_twist(twist[k], frame, xi_d[k][3:7], poses[k, 2], max_speed, max_rate, R_0b, V_in[k])
        task_scale[k], status[k], check[k] = advance(
            mode, V_in[k], xi[k], zeta[k], xi_d[k], zeta_d_prev[k], pq_cmd_prev[k], poses[k], nu_prev[k],
            event_flags[k], grad_prev[k], w_joint_prev[k], z[k], uniform[k], chain, sigma_arm, ws_V, ws_F, ws_cells,
            ws_col_start, ws_col_tris, ws_lo, ws_inv_h, ws_boxes, ws_nodes, ws_order, p_bs, wi_radius, q_min, q_max,
            q_lo, q_hi, M_v, w_vehicle, governor_limits, event_scalars, event_vectors, shaping, limits, profile, chain_,
            body, MA, env, MRB, stiffness, q_min_, q_max_, dt, smc_scalars, Kq, smc_vectors, watchdog_limits,
            V[k], pq_cmd[k], nu_d[k], cases, grad[k], w_joint[k], w[k], zeta_d[k], zeta_d_dot[k], xi_d_next[k],
            pq_next[k], tau[k], saturated[k], xi_next[k], zeta_next[k], zeta_free[k], stop[k], z_next[k],
            poses_next[k], checks[k],
        )  # fmt: skip
        t_next[k] = t[k] + dt
        limit_flags[k] = cases[0]
        event_cases[k, 0], event_cases[k, 1] = cases[1], cases[2]
        event_flags_next[k, 0], event_flags_next[k, 1] = cases[3] != 0, cases[4] != 0
        holding[k] = False
        actuators_off[k] = False
