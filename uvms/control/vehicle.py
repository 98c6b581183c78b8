"""Event-based vehicle velocity (thesis section 3.2.2, Algorithms 1 and 2, eqs. 3.51-3.68).

Three decoupled commands make nu_s = nu_lin,c + nu_ang,c + nu_stab,c:
- Algorithm 1 keeps the end effector inside W_s with the linear velocity, returning it to the
  ball W_i once it has left W_s (hysteresis flag ``return_to_wi``);
- Algorithm 2 keeps psi_be, the yaw of the tool axis seen from the vehicle (eqs. 3.58-3.60),
  inside Psi_s by yawing the vehicle about the end effector (eq. 3.64), returning it to Psi_i
  (flag ``return_to_psi_i``);
- eq. 3.65 levels roll and pitch.
nu_s is saturated (3.66) and smoothed by the reference model nu_d_dot = A^-1 (nu_s' - nu_d):
eq. 3.67 prints nu_d_dot = A nu_d + nu_s', which with the positive time constants of A is
unstable; eq. 3.68 has the right form up to its sign, which we fix. Held over a period, the
model is integrated exactly.

Eq. 3.53 (and line 10 of Algorithm 1) writes the vehicle velocity that makes O_s move with the
end effector as R_be v_0e - p_bs^ w_0b, from the text's v_0s = v_0b + p_bs^ w_0b. The velocity of
the vehicle point p_bs is v_0b + w_0b x p_bs = v_0b - p_bs^ w_0b, so the follow velocity is
R_be v_0e + p_bs^ w_0b, which we use.

The end-effector velocity in Algorithms 1 and 2 is the commanded one (the pilot's twist); the
vehicle's angular velocity is that of the reference nu_d.

Line 9 of Algorithm 1 prints "outside W_s AND alpha_v >= 0" for following; the text of 3.2.2 says
that an end-effector velocity that is zero or points towards O_s starts the return to W_i. As
printed, a released end effector outside W_s stays in "following" with zero velocity for ever
(alpha_v = 0). With ``return_when_idle`` (the default) we follow the text: following needs a
velocity away from O_s faster than ``idle_speed``; anything else outside W_s returns.

Beyond the thesis, ``anticipation`` = a > 0 lets Algorithm 1 follow before the exit: inside W_s,
an end effector moving away from O_s at v_out (its velocity along p_se) is followed once its
distance to the boundary is below v_out^2 / (2 a), the gap it would open past the boundary while
a vehicle starting now at acceleration a comes up to its speed. Off (0) in both presets: it lets
a fast scripted path be carried from the start (``scenarios/ours-4.3.1-shaped.toml``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from uvms import linalg
from uvms._numba_cache import njit
from uvms.control.modes import Mode

if TYPE_CHECKING:
    from uvms.control.config import VehicleEventsConfig
    from uvms.workspace import Workspace


LINEAR = (
    (Mode.STILL, "end effector inside W_i"),
    (Mode.STILL, "end effector inside W_s"),
    (Mode.FOLLOWING, "end effector outside W_s and moving away from O_s: the vehicle follows it"),
    (Mode.RETURNING, "bringing the end effector back to W_i"),
    (Mode.STILL, "e-stop: vehicle held"),
    (Mode.FOLLOWING, "end effector about to leave W_s, moving away from O_s: the vehicle follows it early"),
)
ANGULAR = (
    (Mode.STILL, "psi_be inside Psi_i"),
    (Mode.STILL, "psi_be inside Psi_s"),
    (Mode.RETURNING, "yawing about the end effector to bring psi_be back to Psi_i"),
    (Mode.STILL, "e-stop: vehicle held"),
)
HOLD, HOLD_ANGULAR = 4, 3


@dataclass(frozen=True)
class EventState:
    """The inspectable state of Algorithms 1 and 2 and of the reference model (3.67).

    Attributes:
        return_to_wi: Algorithm 1's flag returnToW_i.
        return_to_psi_i: Algorithm 2's flag returnToPsi_i.
        linear_case, angular_case: which branch each algorithm took (index into LINEAR/ANGULAR).
        nu_d: the smoothed vehicle velocity reference, (6,).
    """

    return_to_wi: bool = False
    return_to_psi_i: bool = False
    linear_case: int = 1
    angular_case: int = 1
    nu_d: np.ndarray = field(default_factory=lambda: np.zeros(6))

    @classmethod
    def held(cls) -> EventState:
        """The algorithms suspended by an e-stop or a watchdog hold (the vehicle's stop is the loop's)."""
        return cls(linear_case=HOLD, angular_case=HOLD_ANGULAR)

    @property
    def linear_mode(self) -> Mode:
        """Algorithm 1's mode: still, following or returning."""
        return LINEAR[self.linear_case][0]

    @property
    def angular_mode(self) -> Mode:
        """Algorithm 2's mode: still or returning."""
        return ANGULAR[self.angular_case][0]

    @property
    def linear_reason(self) -> str:
        """Why Algorithm 1 is in its mode."""
        return LINEAR[self.linear_case][1]

    @property
    def angular_reason(self) -> str:
        """Why Algorithm 2 is in its mode."""
        return ANGULAR[self.angular_case][1]


@njit(cache=True)
def limit_thrust(nu_prev: np.ndarray, nu_d: np.ndarray, M_v: np.ndarray, F_max: float, dt: float) -> bool:
    """Scale the change of nu_d over the period so that M_v dnu/dt stays within +-F_max, in place.

    The per-axis acceleration limit cannot see the vehicle's inertial coupling: yawing about an
    end effector two metres ahead needs a sway acceleration at the centre of gravity three times
    the yaw acceleration, and the two together ask for more than the thrusters have. M_v is the
    vehicle's block of M = M_RB + M_A at F_b (eq. 2.127): the wrench that accelerates the
    vehicle reference as asked. ``F_max`` = inf: no limit (the thesis).

    Returns:
        Whether the change was scaled.
    """
    if not F_max < np.inf:
        return False
    d = nu_d - nu_prev
    F = linalg.mv(M_v, d)
    worst = 0.0
    for k in range(6):
        worst = max(worst, abs(F[k]) / dt)
    if worst <= F_max:
        return False
    for k in range(6):
        nu_d[k] = nu_prev[k] + d[k] * (F_max / worst)
    return True


def psi_be(R_be: np.ndarray) -> float:
    """The angle psi_be of eqs. 3.58-3.60: the tool axis z_e projected on the x-y plane of F_b [rad]."""
    return math.atan2(R_be[1, 2], R_be[0, 2])


def command(
    state: EventState,
    cfg: VehicleEventsConfig,
    ws: Workspace,
    g_be: np.ndarray,
    V_e: np.ndarray,
    rpy: np.ndarray,
    dt: float,
) -> EventState:
    """Run Algorithms 1 and 2, levelling (3.65), saturation (3.66) and the reference model (3.67).

    Args:
        state: the event state of the previous period (not modified).
        cfg: the event settings.
        ws: W_s (its mesh, O_s and W_i).
        g_be: end effector pose in F_b, (4, 4).
        V_e: commanded end-effector body twist (tool frame), (6,).
        rpy: the vehicle's roll, pitch, yaw [rad], (3,).
        dt: control period [s].

    Returns:
        The new state; its ``nu_d`` (6,) is the vehicle velocity reference for this period.
    """
    p_be = g_be[0:3, 3]
    inside = ws.contains(p_be)
    gap = exit_gap(g_be, V_e, ws.center, cfg.anticipation) if inside else -1.0
    exit_soon = gap >= 0.0 and ws.distance_to_boundary(p_be) < gap
    flags = np.array([state.return_to_wi, state.return_to_psi_i])
    nu_d = np.empty(6)
    scalars, vectors = parameters(cfg)
    lin, ang = _command(
        g_be, V_e, rpy, state.nu_d, ws.center, ws.wi_radius, inside, exit_soon, flags, scalars, vectors, dt, nu_d
    )
    return EventState(bool(flags[0]), bool(flags[1]), lin, ang, nu_d)


def parameters(cfg: VehicleEventsConfig) -> tuple[np.ndarray, np.ndarray]:
    """The settings :func:`_command` reads, packed once per setting as (scalars, vectors).

    scalars: [k_lin, psi_i [rad], psi_s [rad], k_ang, return_when_idle (1/0), idle_speed [m/s]];
    vectors (4, 6): rows k_roll_pitch (2, zero-padded), velocity_limit, acceleration_limit,
    reference_filter_time_constants.
    """
    scalars = np.array([
        cfg.k_lin, math.radians(cfg.psi_i_deg), math.radians(cfg.psi_s_deg), cfg.k_ang, float(cfg.return_when_idle),
        cfg.idle_speed,
    ])  # fmt: skip
    vectors = np.zeros((4, 6))
    vectors[0, 0:2] = cfg.k_roll_pitch
    vectors[1] = cfg.velocity_limit
    vectors[2] = cfg.acceleration_limit
    vectors[3] = cfg.reference_filter_time_constants
    return scalars, vectors


@njit(cache=True)
def exit_gap(g_be: np.ndarray, V_e: np.ndarray, p_bs: np.ndarray, anticipation: float) -> float:
    """The gap v_out^2 / (2 a) of ``anticipation`` = a [m/s^2], or -1 when it is off or no exit is ahead.

    v_out is the end effector's speed away from O_s along p_se; the vehicle, starting now at its
    acceleration a, would let it open that gap past the boundary: Algorithm 1 follows once the
    end effector inside W_s is closer to the boundary than the gap.
    """
    if not anticipation > 0.0:
        return -1.0
    p_se = g_be[0:3, 3] - p_bs
    n = np.sqrt(linalg.dot(p_se, p_se))
    v_out = linalg.dot(linalg.mv(g_be[0:3, 0:3], V_e[0:3]), p_se) / n if n > 0.0 else 0.0
    return v_out * v_out / (2.0 * anticipation) if v_out > 0.0 else -1.0


@njit(cache=True, inline="always")
def _command(g_be, V_e, rpy, nu_prev, p_bs, wi_radius, inside, exit_soon, flags, scalars, vectors, dt, out):
    """Compiled body of :func:`command`: writes nu_d into ``out``, updates ``flags``, returns the cases.

    ``scalars``, ``vectors``: the settings of :func:`parameters`.
    """
    k_lin, psi_i, psi_s, k_ang, return_when_idle, idle_speed = (
        scalars[0],
        scalars[1],
        scalars[2],
        scalars[3],
        scalars[4] != 0.0,
        scalars[5],
    )
    k_rp, limit, accel, T = vectors[0, 0:2], vectors[1], vectors[2], vectors[3]
    R_be = g_be[0:3, 0:3].copy()
    p_be = g_be[0:3, 3].copy()
    v_e_b = linalg.mv(R_be, V_e[0:3])
    w_e_b = linalg.mv(R_be, V_e[3:6])
    p_se = p_be - p_bs
    w_b = nu_prev[3:6]
    nu_s = np.zeros(6)
    # Algorithm 1
    follow = v_e_b + np.array(
        [p_bs[1] * w_b[2] - p_bs[2] * w_b[1], p_bs[2] * w_b[0] - p_bs[0] * w_b[2], p_bs[0] * w_b[1] - p_bs[1] * w_b[0]]
    )
    alpha_v = linalg.dot(v_e_b, p_se)  # eq. 3.54
    # line 9: the printed alpha_v >= 0, or the text's "moving away" (faster than idle_speed)
    away = alpha_v > idle_speed * np.sqrt(linalg.dot(p_se, p_se)) if return_when_idle else alpha_v >= 0.0
    if linalg.dot(p_se, p_se) < wi_radius * wi_radius:
        flags[0] = False
        lin = 0
    elif (not inside or exit_soon) and away:
        linalg.put(nu_s, 0, follow)
        flags[0] = True
        lin = 5 if inside else 2
    elif not inside and return_when_idle:
        flags[0] = True
        linalg.put(nu_s, 0, follow + k_lin * p_se)
        lin = 3
    elif flags[0]:
        linalg.put(nu_s, 0, follow + k_lin * p_se)
        lin = 3
    else:
        lin = 1
    # Algorithm 2
    psi = np.arctan2(R_be[1, 2], R_be[0, 2])
    if abs(psi) < psi_i:
        flags[1] = False
        ang = 0
    elif abs(psi) >= psi_s or flags[1]:
        flags[1] = True
        r = w_e_b[2] + k_ang * psi
        nu_s[0] += p_be[1] * r
        nu_s[1] -= p_be[0] * r
        nu_s[5] += r
        ang = 2
    else:
        ang = 1
    nu_s[3] -= k_rp[0] * rpy[0]
    nu_s[4] -= k_rp[1] * rpy[1]
    for k in range(6):
        x = min(max(nu_s[k], -limit[k]), limit[k])
        y = x + np.exp(-dt / T[k]) * (nu_prev[k] - x)
        out[k] = min(max(y, nu_prev[k] - accel[k] * dt), nu_prev[k] + accel[k] * dt)
    return lin, ang
