"""Command governor: the pilot's twist limited to what the UVMS can follow (beyond the thesis).

The thesis' runs move slowly; a pilot holding a stick at 100 % asks the end effector to move
faster than a 10-tonne vehicle can accelerate or turn to follow it. The arm then reaches the
edge of its workspace (an elbow straightens, a joint hits its limit), the weighted inverse hands
the lost direction to a vehicle that cannot deliver it, and the plant leaves the reference for
good. The governor removes from the pilot's twist, before it is integrated into the commanded
pose, the parts the UVMS cannot follow, and says which:

- **reach**: outside W_s, the end effector's velocity *relative to the measured vehicle* away
  from O_s is limited to ``max_ee_speed (1 - depth / reach_margin)``, with depth the distance
  outside W_s: the arm never outruns the vehicle that follows it (Algorithm 1);
- **psi**: beyond Psi_s, the rate at which the pilot's rotation relative to the measured vehicle
  drives |psi_be| further out is limited to ``max_ee_rate (1 - excess / psi_margin)``: the wrist
  never outruns the vehicle that yaws after it (Algorithm 2);
- **singularity**: the pilot's twist relative to the vehicle along the direction the arm can
  produce least of (the smallest singular vector of its Jacobian, e.g. along a stretched elbow)
  is scaled by (sigma_min - sigma_0) / (sigma_1 - sigma_0) in [0, 1], ``singularity_band``: the
  vehicle, following, takes the end effector out instead of the arm flipping through;
- **tracking**: when the measured end effector lags the commanded pose by more than
  ``tracking_band[0]``, the commanded velocity (but the part that closes the gap) is scaled
  down, to zero at ``tracking_band[1]`` (position [m]; the angle [rad] likewise with
  ``tracking_band_angle``): the command waits for the plant.

What is removed is removed from the command itself, so the commanded pose ``ee_pose_desired``
integrates what was actually resolved: the reported error stays the honest one.
"""

from __future__ import annotations

import math

import numpy as np

from uvms import linalg
from uvms._numba_cache import njit
from uvms.control.redundancy import arm_sigma_at_least, arm_sigma_min, arm_singular
from uvms.control.reference import pose_error

REASONS = (
    "",
    "reach: the end effector waits for the vehicle to follow",
    "psi: the end effector waits for the vehicle to turn",
    "singularity: the arm is stretched, the vehicle carries the end effector",
    "tracking: the command waits for the UVMS to catch up",
)
REACH, PSI, SINGULARITY, TRACKING = 1, 2, 4, 8


def _words(flags: int) -> str:
    return "; ".join(REASONS[k + 1] for k in range(4) if flags & (1 << k))


_TEXT = tuple(_words(flags) for flags in range(16))  # built once: the loop asks every period


def reasons(flags: int) -> str:
    """The governor's flags in words, '; '-joined ('' when nothing was limited)."""
    return _TEXT[flags]


@njit(cache=True, inline="always")
def govern(
    V: np.ndarray,
    R_0b: np.ndarray,
    g_be: np.ndarray,
    center: np.ndarray,
    depth: float,
    nu: np.ndarray,
    pq_cmd: np.ndarray,
    g_0e: np.ndarray,
    J: np.ndarray,
    limits: np.ndarray,
    out: np.ndarray,
) -> int:
    """Limit the pilot's end-effector body twist V (6,) into ``out``; returns the flags.

    Args:
        V: the pilot's twist, end-effector body frame (tool), (6,) [m/s, rad/s].
        R_0b: vehicle attitude (the reference's, at which the arm is resolved), (3, 3).
        g_be: end-effector pose in F_b (the reference arm), (4, 4).
        center: O_s in F_b [m], (3,).
        depth: distance of the end effector outside W_s [m] (0 inside).
        nu: measured vehicle body twist, (6,).
        pq_cmd: the commanded pose [p, Q] in F_0 before this period, (7,).
        g_0e: the measured end-effector pose, (4, 4).
        J: J_e0 at the reference (eq. 2.49), (6, 12).
        limits: [max_ee_speed, max_ee_rate, reach_margin, psi_s, psi_margin, band_lo, band_hi,
            band_angle_lo, band_angle_hi, sigma_0, sigma_1].
        out: the limited twist (6,).
    """
    R_be = g_be[0:3, 0:3].copy()
    p_be = g_be[0:3, 3].copy()
    psi = np.arctan2(R_be[1, 2], R_be[0, 2])  # eq. 3.60
    # the lag: commanded minus measured pose, in F_0
    e = pose_error(pq_cmd, g_0e)
    R_0e_meas = g_0e[0:3, 0:3].copy()
    e_pos = linalg.mv(R_0e_meas, e[0:3])
    e_rot = linalg.mv(R_0e_meas, e[3:6])
    V_vehicle = linalg.mv(J[:, 0:6], nu)
    v_max, w_max, reach_margin, psi_s, psi_margin = limits[0], limits[1], limits[2], limits[3], limits[4]
    flags = 0
    Vs = V.copy()
    s0, s1 = limits[9], limits[10]
    if s1 > s0 and not arm_sigma_at_least(J, s1) and arm_sigma_min(J) < s1:
        sigma, u_min = arm_singular(J)
        c = linalg.dot(u_min, V - V_vehicle)
        k = max(0.0, min(1.0, (sigma - s0) / (s1 - s0)))
        if c != 0.0:
            Vs -= (1.0 - k) * c * u_min
            flags |= 4
    v_b = linalg.mv(R_be, Vs[0:3])
    w_b = linalg.mv(R_be, Vs[3:6])
    v_veh, w_veh = nu[0:3], nu[3:6]
    # reach: velocity relative to the vehicle point under the end effector (v + w x p_be), away from O_s
    p_se = p_be - center
    n_se = math.sqrt(p_se[0] ** 2 + p_se[1] ** 2 + p_se[2] ** 2)
    if depth > 0.0 and n_se > 0.0 and reach_margin > 0.0:
        u = p_se / n_se
        v_pt = v_veh + np.array(
            [w_veh[1] * p_be[2] - w_veh[2] * p_be[1], w_veh[2] * p_be[0] - w_veh[0] * p_be[2],
             w_veh[0] * p_be[1] - w_veh[1] * p_be[0]]
        )  # fmt: skip
        out_speed = linalg.dot(v_b - v_pt, u)
        allowed = v_max * max(0.0, 1.0 - depth / reach_margin)
        if out_speed > allowed:
            v_b -= (out_speed - allowed) * u
            flags |= 1
    # psi: d psi / dt = g . (w_e - w_b) with the tool axis z = R_be[:, 2] (derivative of eq. 3.60)
    excess = abs(psi) - psi_s
    zx, zy, zz = R_be[0, 2], R_be[1, 2], R_be[2, 2]
    n2 = zx * zx + zy * zy
    if excess > 0.0 and n2 > 1e-6 and psi_margin > 0.0:
        g = np.array([-zz * zx / n2, -zz * zy / n2, 1.0])
        sgn = 1.0 if psi > 0.0 else -1.0
        rate = sgn * linalg.dot(g, w_b - w_veh)
        allowed = w_max * max(0.0, 1.0 - excess / psi_margin)
        if rate > allowed:
            w_b -= sgn * (rate - allowed) / linalg.dot(g, g) * g
            flags |= 2
    # tracking: the commanded world velocity waits for the lag to close
    R_0e = linalg.mm(R_0b, R_be)
    v_0, lag_v = _wait(linalg.mv(R_0b, v_b), e_pos, limits[5], limits[6])
    w_0, lag_w = _wait(linalg.mv(R_0b, w_b), e_rot, limits[7], limits[8])
    if lag_v or lag_w:
        flags |= 8
    linalg.put(out, 0, linalg.mv(R_0e.T, v_0))
    w_e = linalg.mv(R_0e.T, w_0)
    for r in range(3):  # not linalg.put at offset 3 (its docstring)
        out[3 + r] = w_e[r]
    return flags


@njit(cache=True, no_cpython_wrapper=True)
def _wait(x: np.ndarray, e: np.ndarray, lo: float, hi: float) -> tuple[np.ndarray, bool]:
    """The velocity x (3,) with all but its part that closes the gap e (3,) scaled from 1 at |e| = lo to 0 at hi."""
    n = math.sqrt(e[0] ** 2 + e[1] ** 2 + e[2] ** 2)
    if not (n > lo and hi > lo):
        return x, False
    u = e / n
    k = max(0.0, min(1.0, (hi - n) / (hi - lo)))
    along = x[0] * u[0] + x[1] * u[1] + x[2] * u[2]
    closing = min(along, 0.0) * u
    return closing + k * (x - closing), True
