"""End-effector trajectories from waypoints (thesis section 4.1, eq. 4.1).

The thesis' scripts spread the waypoints uniformly over the run, interpolate position and
roll-pitch-yaw angles with cubic splines and use the derivative: V_e,d = J_a,e^-1 P_d_dot, with
J_a,e = diag(R_0e, T_Theta(Theta)) mapping the body twist to [p_dot; Theta_dot]. Only the rates
drive the UVMS, so the waypoints are displacements of the end effector's position and of its
roll-pitch-yaw angles in F_0: the desired pose starts at the initial pose g_0e(0) and moves by
    p_d(t) = p_0e(0) + (p(t) - p(0))                               (in F_0)
    Theta_d(t) = Theta_0e(0) + (Theta_s(t) - Theta_s(0)),  R_d = Rz(psi) Ry(theta) Rx(phi)
where p, Theta_s are the splines with their rates limited sample by sample (speed to 3 m/s,
each Euler rate to 10 deg/s by default) and integrated back. A yaw waypoint turns the tool about
the vertical, which is what moves psi_be in the thesis' section 4.1.2.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.integrate import cumulative_trapezoid
from scipy.interpolate import CubicSpline
from scipy.spatial.transform import Rotation

from uvms.errors import ConfigError
from uvms.geometry.quaternion import to_rpy

POSITION_COLUMNS = ("x_m", "y_m", "z_m")
ORIENTATION_COLUMNS = ("roll_deg", "pitch_deg", "yaw_deg")


def read_waypoints(path: str | Path, columns: tuple[str, ...]) -> np.ndarray:
    """A CSV of waypoints with exactly ``columns`` as header, as an (N, 3) array.

    Raises:
        ConfigError: missing file, wrong header, fewer than 2 rows, or a non-finite value (the
            message names the file, the row and the column).
    """
    p = Path(path)
    try:
        lines = p.read_text().strip().splitlines()
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read waypoints ({exc.strerror or exc})") from None
    if not lines:
        raise ConfigError(f"{p}: empty file, expected a header {','.join(columns)}")
    header = tuple(h.strip() for h in lines[0].split(","))
    if header != columns:
        raise ConfigError(f"{p}: expected the columns {','.join(columns)}, got {','.join(header)}")
    rows = []
    for n, line in enumerate(lines[1:], start=2):
        cells = line.split(",")
        if len(cells) != len(columns):
            raise ConfigError(f"{p}:{n}: expected {len(columns)} values, got {len(cells)}")
        row = []
        for name, cell in zip(columns, cells, strict=True):
            try:
                x = float(cell)
            except ValueError:
                raise ConfigError(f"{p}:{n}: {name}: expected a number, got {cell.strip()!r}") from None
            if not np.isfinite(x):
                raise ConfigError(f"{p}:{n}: {name}: expected a finite number, got {cell.strip()}")
            row.append(x)
        rows.append(row)
    if len(rows) < 2:
        raise ConfigError(f"{p}: expected at least 2 waypoints, got {len(rows)}")
    return np.array(rows)


def body_rates(theta: np.ndarray, theta_dot: np.ndarray) -> np.ndarray:
    """Body angular velocity from roll-pitch-yaw angles and rates (z-y-x), rows of (N, 3) -> (N, 3).

    The inverse of Theta_dot = T_Theta(Theta) omega (Fossen 2011, eq. 2.41):
    p = phi_dot - psi_dot sin(theta), q = theta_dot cos(phi) + psi_dot sin(phi) cos(theta),
    r = -theta_dot sin(phi) + psi_dot cos(phi) cos(theta).
    """
    phi, th = theta[:, 0], theta[:, 1]
    d = theta_dot
    return np.column_stack(
        [
            d[:, 0] - d[:, 2] * np.sin(th),
            d[:, 1] * np.cos(phi) + d[:, 2] * np.sin(phi) * np.cos(th),
            -d[:, 1] * np.sin(phi) + d[:, 2] * np.cos(phi) * np.cos(th),
        ]
    )


@dataclass(frozen=True)
class WaypointTrajectory:
    """A smooth end-effector trajectory through waypoints, queried by time.

    Attributes:
        duration: length [s]; waypoints are spread uniformly over [0, duration].
        g_0e0: the end effector's pose at t = 0, (4, 4).
        clipped_fraction: share of the run where a rate limit was active.
    """

    duration: float
    g_0e0: np.ndarray
    position: CubicSpline
    orientation: CubicSpline
    clipped_fraction: float

    @classmethod
    def from_waypoints(
        cls,
        positions: np.ndarray,
        orientations_deg: np.ndarray,
        duration: float,
        g_0e0: np.ndarray,
        max_speed: float = 3.0,
        max_rate_deg: float = 10.0,
    ) -> WaypointTrajectory:
        """Cubic splines with zero end slopes through the waypoints (thesis section 4.1).

        Args:
            positions: (N, 3) waypoint positions [m] (displacements matter, see module docstring).
            orientations_deg: (M, 3) roll, pitch, yaw [deg].
            duration: run length [s].
            g_0e0: initial end-effector pose in F_0.
            max_speed: linear speed limit [m/s].
            max_rate_deg: Euler-rate limit [deg/s].
        """
        if duration <= 0:
            raise ConfigError(f"duration: expected > 0 s, got {duration}")
        tp = np.linspace(0.0, duration, len(positions))
        to = np.linspace(0.0, duration, len(orientations_deg))
        pos = CubicSpline(tp, positions, bc_type="clamped")
        ori = CubicSpline(to, np.radians(orientations_deg), bc_type="clamped")
        # the rates, limited sample by sample, integrated back into displacements
        grid = np.linspace(0.0, duration, max(2, int(duration / 0.005) + 1))
        v = pos(grid, 1)
        speed = np.linalg.norm(v, axis=1)
        fast = speed > max_speed
        v[fast] *= (max_speed / speed[fast])[:, None]
        w_lim = np.radians(max_rate_deg)
        w = ori(grid, 1)
        clipped = fast | np.any(np.abs(w) > w_lim, axis=1)
        w = np.clip(w, -w_lim, w_lim)
        dp = cumulative_trapezoid(v, grid, axis=0, initial=0.0)
        dtheta = cumulative_trapezoid(w, grid, axis=0, initial=0.0)
        return cls(
            duration,
            np.array(g_0e0, dtype=float),
            CubicSpline(grid, dp),
            CubicSpline(grid, dtheta),
            float(np.mean(clipped)),
        )

    def _theta(self, t: np.ndarray) -> np.ndarray:
        """Theta_d at times t, (N, 3) [rad]."""
        return to_rpy(np.ascontiguousarray(self.g_0e0[0:3, 0:3])) + self.orientation(t)

    def pose(self, t: float) -> np.ndarray:
        """The desired end-effector pose g_0e,d(t) in F_0, (4, 4)."""
        return self.poses(np.array([float(t)]))[0]

    def twist(self, t: float) -> np.ndarray:
        """V_e,d(t) = J_a,e^-1 P_d_dot (eq. 4.1): the desired end-effector body twist, (6,); zero outside the run."""
        return self.twists(np.array([float(t)]))[0]

    def poses(self, t: np.ndarray) -> np.ndarray:
        """Desired poses g_0e,d at times t (N,), shape (N, 4, 4) (vectorised :meth:`pose`)."""
        tc = np.clip(t, 0.0, self.duration)
        theta = self._theta(tc)
        g = np.zeros((len(t), 4, 4))
        g[:, 3, 3] = 1.0
        g[:, 0:3, 3] = self.g_0e0[0:3, 3] + self.position(tc)
        g[:, 0:3, 0:3] = rpy_matrices(theta)
        return g

    def twists(self, t: np.ndarray) -> np.ndarray:
        """V_e,d at times t (N,), shape (N, 6) (vectorised :meth:`twist`)."""
        inside = (t >= 0.0) & (t <= self.duration)
        tc = np.clip(t, 0.0, self.duration)
        R_d = self.poses(tc)[:, 0:3, 0:3]
        p_dot = self.position(tc, 1)
        theta = self._theta(tc)
        w = body_rates(theta, self.orientation(tc, 1))
        out = np.concatenate([np.einsum("nji,nj->ni", R_d, p_dot), w], axis=1)
        out[~inside] = 0.0
        return out


def rpy_matrices(theta: np.ndarray) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll) for rows [roll, pitch, yaw] of theta (N, 3), shape (N, 3, 3)."""
    return Rotation.from_euler("ZYX", theta[:, ::-1]).as_matrix()
