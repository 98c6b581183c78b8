"""The watchdog: when the closed loop stops trusting itself and holds (beyond the thesis).

After every period the loop checks five figures against the bounds of
:class:`~uvms.control.config.WatchdogConfig`: the end effector's tracking error (commanded vs
measured position), the joints' distance to their reference, and the measured vehicle speed,
vehicle rate and joint rates. Rates that no pilot command can produce are finite but
non-physical: the plant or the controller has left the model's range of validity, and the
loop must not carry on as if it had not (a joint at 10^5 rad/s in a 5 m/s current is not
a simulation anyone should keep flying). A trip makes the loop hold as the e-stop does, and
says why.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from uvms._numba_cache import njit

if TYPE_CHECKING:
    from uvms.control.config import WatchdogConfig

CHECKS = (
    "end-effector tracking error {:.3f} m > {:.3f} m",
    "joint tracking error {:.3f} rad > {:.3f} rad",
    "vehicle speed {:.2f} m/s > {:.2f} m/s",
    "vehicle rate {:.2f} rad/s > {:.2f} rad/s",
    "joint rate {:.2f} rad/s > {:.2f} rad/s",
)


def bounds(cfg: WatchdogConfig) -> np.ndarray:
    """The five bounds in the order of ``CHECKS``, infinite where a bound is 0 (not checked)."""
    b = np.array(
        [cfg.max_ee_error, cfg.max_joint_error, cfg.max_vehicle_speed, cfg.max_vehicle_rate, cfg.max_joint_rate]
    )
    return np.where(b > 0.0, b, np.inf)


def check(limits: np.ndarray, p_cmd: np.ndarray, g_0e: np.ndarray, xi: np.ndarray, xi_d: np.ndarray,
          zeta: np.ndarray) -> str:  # fmt: skip
    """What makes the loop hold after this period, in words ('' = nothing).

    Args:
        limits: from :func:`bounds`.
        p_cmd: commanded end-effector position in F_0 [m], (3,).
        g_0e: measured end-effector pose, (4, 4).
        xi: measured configuration, (7 + n,).
        xi_d: reference configuration, (7 + n,).
        zeta: measured velocity, (6 + n,).
    """
    values = np.empty(5)
    return describe(_first_violation(limits, p_cmd, g_0e, xi, xi_d, zeta, values), values, limits)


def describe(k: int, values: np.ndarray, limits: np.ndarray) -> str:
    """The words of check k (-1 = none: '') for the five checked values (5,) and their bounds."""
    return "" if k < 0 else "watchdog: " + CHECKS[k].format(values[k], limits[k])


@njit(cache=True)
def _first_violation(limits, p_cmd, g_0e, xi, xi_d, zeta, values):
    e = 0.0
    for r in range(3):
        e += (p_cmd[r] - g_0e[r, 3]) ** 2
    values[0] = np.sqrt(e)
    values[1] = np.max(np.abs(xi_d[7:] - xi[7:]))
    values[2] = np.sqrt(zeta[0] ** 2 + zeta[1] ** 2 + zeta[2] ** 2)
    values[3] = np.sqrt(zeta[3] ** 2 + zeta[4] ** 2 + zeta[5] ** 2)
    values[4] = np.max(np.abs(zeta[6:]))
    for k in range(5):
        if not values[k] <= limits[k]:  # NaN trips too
            return k
    return -1


@njit(cache=True)
def runaway(limits: np.ndarray, zeta: np.ndarray, factor: float) -> bool:
    """Whether the measured rates zeta (6 + n,) are past ``factor`` times the rate bounds of ``limits``.

    The vehicle speed, the vehicle rate and the joint rates: what no command produces.
    """
    v = np.sqrt(zeta[0] ** 2 + zeta[1] ** 2 + zeta[2] ** 2)
    w = np.sqrt(zeta[3] ** 2 + zeta[4] ** 2 + zeta[5] ** 2)
    return not (v <= factor * limits[2] and w <= factor * limits[3] and np.max(np.abs(zeta[6:])) <= factor * limits[4])
