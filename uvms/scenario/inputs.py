"""The input section of a scenario: what drives the closed loop at every control period.

Three kinds:

``kind = "waypoints"`` (thesis section 4.1): ``position_csv`` (columns x_m,y_m,z_m) and optionally
``orientation_csv`` (roll_deg,pitch_deg,yaw_deg; without it the orientation is held), paths
relative to the scenario file; ``max_speed`` [m/s] and ``max_rate_deg`` [deg/s] cap the rates.
The pilot's twist is V_e,d = J_a,e^-1 P_d_dot (eq. 4.1), sampled mid-period, plus ``pose_gain``
[1/s] times the commanded pose's error against the trajectory (0, the thesis: none).

``kind = "twist_segments"``: ``segments = [{duration = 5.0, twist = [vx, vy, vz, wx, wy, wz],
frame = "vehicle"}, ...]`` held one after the other (then zero), as a pilot would fly.

``kind = "random_twists"``: a seeded pilot: ``seed`` (int), ``duration`` [s] of flying (then zero),
``segment_seconds = [min, max]``; each segment holds a twist in a random frame whose linear and
angular parts (each on or off at random) point anywhere with up to ``overdrive`` (1.3) times
the pilot's limits (``max_ee_speed``, ``max_ee_rate``: a stick at 100 % and past it). The same seed
gives the same flight.

``kind = "configuration"`` (thesis section 4.2, the SMC alone): knots ``times`` [s] with
``vehicle_position`` [m, F_0], ``vehicle_rpy_deg`` and ``joints`` [rad], joined by cubic splines with
zero end slopes into a smooth xi_d(t) with its velocity zeta_d and acceleration zeta_d_dot.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.spatial.transform import Rotation

from uvms import kinematics
from uvms.control.command import FRAMES
from uvms.errors import ConfigError
from uvms.params import Fields
from uvms.trajectory import (
    ORIENTATION_COLUMNS,
    POSITION_COLUMNS,
    WaypointTrajectory,
    body_rates,
    read_waypoints,
    rpy_matrices,
)

if TYPE_CHECKING:
    from uvms.scenario.spec import Scenario

MAX_SEGMENTS = 1000


@dataclass(frozen=True)
class WaypointsInput:
    """Pilot twists from waypoints; ``trajectory`` also gives the desired pose for the metrics.

    ``pose_gain`` [1/s]: the autopilot adds ``pose_gain`` times the pose error of the commanded
    pose against the trajectory (``uvms.control.reference.pose_error``) to the feed-forward twist,
    so a command the governor slowed catches up; 0 (the thesis) flies the feed-forward alone.
    """

    trajectory: WaypointTrajectory
    pose_gain: float = 0.0

    def twists(self, t: np.ndarray) -> tuple[np.ndarray, list[str]]:
        """Tool-frame twists (N, 6) for periods starting at t (N,), and their frames."""
        return self.trajectory.twists(t), ["tool"] * len(t)


@dataclass(frozen=True)
class TwistSegmentsInput:
    """Piecewise-constant pilot twists: segments of (duration [s], twist (6,), frame)."""

    segments: tuple[tuple[float, np.ndarray, str], ...]

    def twists(self, t: np.ndarray) -> tuple[np.ndarray, list[str]]:
        """Twists (N, 6) and frames for periods starting at t (N,); zero after the last segment."""
        out = np.zeros((len(t), 6))
        frames = ["tool"] * len(t)
        start = 0.0
        for duration, twist, frame in self.segments:
            idx = np.flatnonzero((t >= start - 1e-12) & (t < start + duration - 1e-12))
            out[idx] = twist
            for i in idx:
                frames[i] = frame
            start += duration
        return out, frames


@dataclass(frozen=True)
class ConfigurationInput:
    """A smooth configuration reference for the SMC alone: splines of position, rpy and joints."""

    position: CubicSpline
    rpy: CubicSpline
    joints: CubicSpline
    t_end: float

    def reference(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """xi_d (N, 7 + n), zeta_d (N, 6 + n) and zeta_d_dot (N, 6 + n) at times t (N,), n joints.

        zeta_d holds the body twist of the desired frame, v_d = R_d^T p_dot and
        w_d = T_Theta^-1 Theta_dot; their rates are analytic for v_d (-w_d x v_d + R_d^T p_ddot) and
        a central difference of the analytic w_d for w_d (the spline is smooth, nothing measured).
        """
        tc = np.clip(t, 0.0, self.t_end)
        moving = ((t >= 0.0) & (t <= self.t_end))[:, None]
        p, pd, pdd = self.position(tc), self.position(tc, 1) * moving, self.position(tc, 2) * moving
        q, qd, qdd = self.joints(tc), self.joints(tc, 1) * moving, self.joints(tc, 2) * moving
        R = rpy_matrices(self.rpy(tc))
        w = self._omega(tc) * moving
        h = 1e-4
        w_dot = (self._omega(np.minimum(tc + h, self.t_end)) - self._omega(np.maximum(tc - h, 0.0))) / (2 * h)
        v = np.einsum("nji,nj->ni", R, pd)
        xi = np.concatenate([p, Rotation.from_matrix(R).as_quat(scalar_first=True), q], axis=1)
        zeta = np.concatenate([v, w, qd], axis=1)
        zeta_dot = np.concatenate([-np.cross(w, v) + np.einsum("nji,nj->ni", R, pdd), w_dot * moving, qdd], axis=1)
        return xi, zeta, zeta_dot

    def _omega(self, t: np.ndarray) -> np.ndarray:
        return body_rates(self.rpy(t), self.rpy(t, 1))


def parse(f: Fields, base_dir: Path, scenario: Scenario) -> Any:
    """Validate the [input] table of a scenario and build its input object."""
    kind = f.string("kind", choices=("waypoints", "twist_segments", "random_twists", "configuration"))
    if kind == "random_twists":
        f.reject_unknown({"kind", "seed", "duration", "segment_seconds", "overdrive"})
        seed = f.table.get("seed")
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise f.fail("seed", f"expected an integer >= 0, got {seed!r}")
        kc = scenario.config.kinematic
        lo, hi = f.vector("segment_seconds", 2, [0.5, 6.0], minimum=0.05)
        overdrive = f.number("overdrive", 1.3, minimum=0.0)
        duration = f.number("duration", minimum=0.0, strict_min=True)
        return random_twists(seed, duration, (lo, hi), kc.max_ee_speed * overdrive, kc.max_ee_rate * overdrive)
    if kind == "waypoints":
        f.reject_unknown({"kind", "position_csv", "orientation_csv", "max_speed", "max_rate_deg", "pose_gain"})
        P = read_waypoints(_path(f, "position_csv", base_dir), POSITION_COLUMNS)
        if f.has("orientation_csv"):
            Theta = read_waypoints(_path(f, "orientation_csv", base_dir), ORIENTATION_COLUMNS)
        else:
            Theta = np.zeros((2, 3))
        trajectory = WaypointTrajectory.from_waypoints(
            P,
            Theta,
            scenario.duration,
            kinematics.ee_pose(scenario.model, scenario.model.create_data(), scenario.xi0),
            max_speed=f.number("max_speed", 3.0, minimum=0.0, strict_min=True),
            max_rate_deg=f.number("max_rate_deg", 10.0, minimum=0.0, strict_min=True),
        )
        return WaypointsInput(trajectory, f.number("pose_gain", 0.0, minimum=0.0))
    if kind == "twist_segments":
        f.reject_unknown({"kind", "segments"})
        raw = f.table.get("segments")
        if not isinstance(raw, list) or not raw:
            raise f.fail("segments", "expected a non-empty list of {duration, twist, frame} tables")
        if len(raw) > MAX_SEGMENTS:
            raise f.fail("segments", f"expected at most {MAX_SEGMENTS} segments, got {len(raw)}")
        segments = []
        for i, seg in enumerate(raw):
            s = Fields(seg, f"{f.path}.segments[{i}]", ConfigError)
            s.reject_unknown({"duration", "twist", "frame"})
            segments.append(
                (
                    s.number("duration", minimum=0.0, strict_min=True),
                    s.vector("twist", 6),
                    s.string("frame", "tool", choices=FRAMES),
                )
            )
        return TwistSegmentsInput(tuple(segments))
    f.reject_unknown({"kind", "times", "vehicle_position", "vehicle_rpy_deg", "joints"})
    raw_t = f.table.get("times")
    if not isinstance(raw_t, list) or len(raw_t) < 2:
        raise f.fail("times", "expected a list of at least 2 knot times [s]")
    times = f.vector("times", len(raw_t))
    if np.any(np.diff(times) <= 0.0) or times[0] < 0.0:
        raise f.fail("times", f"expected increasing times starting at >= 0, got {times.tolist()}")
    knots = {}
    model = scenario.model
    for key, width in (("vehicle_position", 3), ("vehicle_rpy_deg", 3), ("joints", model.n_joints)):
        rows = f.table.get(key)
        if not isinstance(rows, list) or len(rows) != len(times):
            raise f.fail(key, f"expected {len(times)} rows (one per knot time) of {width} numbers")
        table = Fields({f"row{i}": r for i, r in enumerate(rows)}, f"{f.path}.{key}", ConfigError)
        knots[key] = np.array([table.vector(f"row{i}", width) for i in range(len(rows))])
    bad = np.argwhere((knots["joints"] < model.q_min) | (knots["joints"] > model.q_max))
    if bad.size:
        i, j = (int(x) for x in bad[0])
        raise f.fail("joints", f"knot {i}: joint {j + 1} = {knots['joints'][i, j]} outside its limits")
    return ConfigurationInput(
        CubicSpline(times, knots["vehicle_position"], bc_type="clamped"),
        CubicSpline(times, np.radians(knots["vehicle_rpy_deg"]), bc_type="clamped"),
        CubicSpline(times, knots["joints"], bc_type="clamped"),
        float(times[-1]),
    )


def random_twists(
    seed: int, duration: float, segment_seconds: tuple[float, float], speed: float, rate: float
) -> TwistSegmentsInput:
    """The segments of a seeded random pilot (see the module docstring)."""
    rng = np.random.default_rng(seed)
    lo, hi = sorted(segment_seconds)
    segments: list[tuple[float, np.ndarray, str]] = []
    t = 0.0
    while t < duration and len(segments) < MAX_SEGMENTS:
        d = min(float(rng.uniform(lo, hi)), duration - t)
        twist = np.zeros(6)
        for part, limit in ((slice(0, 3), speed), (slice(3, 6), rate)):
            u = rng.normal(size=3)
            if rng.random() < 0.7:
                twist[part] = u / np.linalg.norm(u) * limit * rng.random()
        segments.append((d, twist, str(rng.choice(FRAMES))))
        t += d
    return TwistSegmentsInput(tuple(segments))


def _path(f: Fields, key: str, base_dir: Path) -> Path:
    p = Path(f.string(key))
    full = p if p.is_absolute() else base_dir / p
    if not full.is_file():
        raise f.fail(key, f"file not found: {full}")
    return full
