"""Foxglove's formats: a run as ``run.mcap``, and the messages a live stream sends, with the same topics.

Topics (timestamps are simulation time, from 0 s):

- ``/robot_description`` (``std_msgs/String``, JSON ``{"data": <URDF>}``, once): the model's URDF
  (``uvms.urdf.urdf_text``), where Foxglove's 3D panel looks for one: it draws the robot's own
  visuals on the frames of ``/tf``.
- ``/tf`` (``foxglove.FrameTransforms``): ``world`` (F_0, z up) -> the URDF's root link (F_b,
  measured), ``world`` -> ``vehicle_reference`` (F_b at xi_d), and for every joint of the URDF its
  parent link -> its child link (``uvms.urdf.urdf_joints``: for an exported DH model
  ``vehicle`` -> ``link1_base`` -> ``link1`` ..., ``link6`` being F_e), so the frames carry the
  URDF's link names.
- ``/ee/measured``, ``/ee/desired``, ``/ee/reference`` (``foxglove.PoseInFrame`` in ``world``): the
  measured end effector; the pose the run's error is measured against (a waypoint run's
  trajectory, otherwise the commanded pose, the integral of the pilot's twists); g_0e at xi_d.
- ``/state`` (JSON): t [s], xi (7 + n,) [m, quaternion scalar-first, rad], zeta (6 + n,) [m/s, rad/s],
  xi_d, zeta_d, the end-effector position error [m] and the current v_c at the vehicle (3,) [m/s, F_0].
- ``/tau`` (JSON): the commanded generalised forces (6 + n,) [N, N m], which axes are saturated.
- ``/modes`` (JSON): Algorithms 1 and 2 (name and code, ``uvms.telemetry.MODE_CODES``), W_s / W_i
  membership, psi_be [deg], whether the loop holds.

Beside ``run.mcap`` a run writes ``foxglove-layout.json`` (:data:`LAYOUT`, Foxglove's "Import
layout" format): a 3D panel following the vehicle, and plots of the end-effector error, the
current and tau, so that a run opens with the vehicle, the arm and the plots without hand work.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

import foxglove
import msgspec
import numpy as np
from foxglove.channels import FrameTransformsChannel, PoseInFrameChannel
from foxglove.messages import (
    FrameTransform,
    FrameTransforms,
    Pose,
    PoseInFrame,
    Quaternion,
    Timestamp,
    Vector3,
)
from scipy.spatial.transform import Rotation

from uvms.kinematics import dh
from uvms.model import Model
from uvms.telemetry import MODE_CODES
from uvms.urdf import joint_transforms, urdf_joints

if TYPE_CHECKING:
    from uvms.scenario.runner import RunResult
    from uvms.scenario.spec import Scenario
    from uvms.simulation import Telemetry

EE_TOPICS = ("measured", "desired", "reference")
ROBOT_DESCRIPTION_SCHEMA = {
    # the schema name Foxglove's 3D panel takes a URDF topic by (with a topic named .../robot_description)
    "type": "object",
    "title": "std_msgs/String",
    "properties": {"data": {"type": "string", "description": "the robot's URDF (XML)"}},
}


def _vector_schema(description: str) -> dict[str, Any]:
    return {"type": "array", "items": {"type": "number"}, "description": description}


STATE_SCHEMA = {
    "type": "object",
    "title": "uvms.State",
    "properties": {
        "t": {"type": "number", "description": "simulation time [s]"},
        "xi": _vector_schema("measured [p_0b (m), Q_0b scalar-first, q (rad)]"),
        "zeta": _vector_schema("measured [nu (m/s, rad/s) in F_b, q_dot (rad/s)]"),
        "xi_d": _vector_schema("reference configuration"),
        "zeta_d": _vector_schema("reference velocity"),
        "ee_position_error": {"type": "number", "description": "|p_e - p_desired| [m]"},
        "current": _vector_schema("ocean current v_c at the vehicle in F_0 [m/s]"),
    },
}
TAU_SCHEMA = {
    "type": "object",
    "title": "uvms.Tau",
    "properties": {
        "tau": _vector_schema("commanded [force (N), moment (N m) on F_b in F_b, joint torques (N m)]"),
        "saturated": _vector_schema("1 where the axis is at tau_limit"),
    },
}
MODES_SCHEMA = {
    "type": "object",
    "title": "uvms.Modes",
    "properties": {
        "linear_mode": {"type": "string", "description": "Algorithm 1: still, following, returning"},
        "angular_mode": {"type": "string", "description": "Algorithm 2"},
        "linear_code": {"type": "integer", "description": "0 still, 1 following, 2 returning"},
        "angular_code": {"type": "integer"},
        "inside_ws": {"type": "boolean"},
        "in_wi": {"type": "boolean"},
        "psi_be_deg": {"type": "number", "description": "angle between end effector and vehicle [deg]"},
        "holding": {"type": "boolean", "description": "the loop holds (e-stop or watchdog)"},
    },
}


def _stamp(t: float) -> Timestamp:
    sec = int(t)
    return Timestamp(sec, round((t - sec) * 1e9))


def _vector(p: np.ndarray) -> Vector3:
    return Vector3(x=float(p[0]), y=float(p[1]), z=float(p[2]))


def _quaternion(q_xyzw: np.ndarray) -> Quaternion:
    return Quaternion(x=float(q_xyzw[0]), y=float(q_xyzw[1]), z=float(q_xyzw[2]), w=float(q_xyzw[3]))


def _pose(p: np.ndarray, q_xyzw: np.ndarray) -> Pose:
    return Pose(position=_vector(p), orientation=_quaternion(q_xyzw))


def _transform(stamp: Timestamp, parent: str, child: str, p: np.ndarray, q_xyzw: np.ndarray) -> FrameTransform:
    return FrameTransform(
        timestamp=stamp, parent_frame_id=parent, child_frame_id=child, translation=_vector(p),
        rotation=_quaternion(q_xyzw),
    )  # fmt: skip


def _xyzw(Q: np.ndarray) -> np.ndarray:
    """A scalar-first quaternion [eta, eps] (..., 4) as Foxglove's [x, y, z, w]."""
    return np.concatenate([Q[..., 1:4], Q[..., 0:1]], axis=-1)


class FoxgloveLog:
    """The channels of one UVMS in a Foxglove context (an MCAP file or a WebSocket server).

    Args:
        model: the UVMS (its URDF and the URDF's joints for the frames).
        context: the Foxglove context the channels log into.
    """

    def __init__(self, model: Model, context: foxglove.Context) -> None:
        self.model = model
        self.urdf = model.urdf
        self.joints = urdf_joints(model)
        self.root = model.bodies[0].name
        self.robot_description = foxglove.Channel(
            "/robot_description", schema=ROBOT_DESCRIPTION_SCHEMA, context=context
        )
        self.tf = FrameTransformsChannel("/tf", context=context)
        self.ee = {name: PoseInFrameChannel(f"/ee/{name}", context=context) for name in EE_TOPICS}
        self.state = foxglove.Channel("/state", schema=STATE_SCHEMA, context=context)
        self.tau = foxglove.Channel("/tau", schema=TAU_SCHEMA, context=context)
        self.modes = foxglove.Channel("/modes", schema=MODES_SCHEMA, context=context)

    def log_robot_description(self, t: float = 0.0) -> None:
        """The model's URDF on ``/robot_description``."""
        self.robot_description.log(_json({"data": self.urdf}), log_time=_ns(t))

    def log(
        self,
        t: float,
        series: dict[str, np.ndarray],
        links: tuple[np.ndarray, np.ndarray],
        ee: dict[str, tuple[np.ndarray, np.ndarray]],
        modes: dict[str, Any],
    ) -> None:
        """One period's messages.

        Args:
            t: simulation time [s].
            series: ``xi``, ``zeta``, ``xi_d``, ``zeta_d`` (7 + n,)/(6 + n,), ``tau``, ``tau_saturated``
                (6 + n,), ``ee_position_error`` (scalar) [m], ``current`` (3,) [m/s].
            links: each URDF joint's child link in its parent's frame: positions (J, 3) [m] and
                quaternions [x, y, z, w] (J, 4) (:func:`link_poses`).
            ee: ``EE_TOPICS`` name -> (position (3,) [m], quaternion [x, y, z, w]).
            modes: the ``/modes`` message (see ``MODES_SCHEMA``).
        """
        now = _ns(t)
        stamp = _stamp(t)
        xi, xi_d = series["xi"], series["xi_d"]
        transforms = [
            _transform(stamp, "world", self.root, xi[0:3], _xyzw(xi[3:7])),
            _transform(stamp, "world", "vehicle_reference", xi_d[0:3], _xyzw(xi_d[3:7])),
        ]
        transforms += [
            _transform(stamp, j.parent, j.child, links[0][i], links[1][i]) for i, j in enumerate(self.joints)
        ]
        self.tf.log(FrameTransforms(transforms=transforms), log_time=now)
        for name, (p, q) in ee.items():
            self.ee[name].log(PoseInFrame(timestamp=stamp, frame_id="world", pose=_pose(p, q)), log_time=now)
        state = {k: series[k].tolist() for k in ("xi", "zeta", "xi_d", "zeta_d", "current")}
        state["t"], state["ee_position_error"] = t, float(series["ee_position_error"])
        self.state.log(_json(state), log_time=now)
        self.tau.log(
            _json({"tau": series["tau"].tolist(), "saturated": series["tau_saturated"].tolist()}), log_time=now
        )
        self.modes.log(_json(modes), log_time=now)


def link_poses(log: FoxgloveLog, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each URDF joint's child link in its parent's frame for joint angles q (N, n) [rad].

    Returns:
        positions (N, J, 3) [m] and quaternions [x, y, z, w] (N, J, 4), J = ``len(log.joints)``.
    """
    n = len(log.joints)
    if not len(q):
        return np.zeros((0, n, 3)), np.zeros((0, n, 4))
    frames = joint_transforms(log.joints, q)
    quats = Rotation.from_matrix(frames[:, :, 0:3, 0:3].reshape(-1, 3, 3)).as_quat().reshape(len(q), n, 4)
    return frames[:, :, 0:3, 3], quats


_json = msgspec.json.Encoder().encode


def _ns(t: float) -> int:
    return round(t * 1e9)


def write_mcap(sc: Scenario, result: RunResult, path: Path) -> Path:
    """Write a recorded run (``RunResult.arrays``) as an MCAP file with the topics of this module."""
    a = result.arrays
    n = len(a["t"])
    names = {code: name for name, code in MODE_CODES.items()}
    # g_0e at xi_d: the arm's reference pose (the series hold the measured and the desired ones)
    ref = np.empty((n, 4, 4))
    g_be = np.empty((4, 4))
    for k in range(n):
        dh.ee_poses(sc.model.chain, np.ascontiguousarray(a["xi_d"][k]), g_be, ref[k])
    ref_q = Rotation.from_matrix(ref[:, 0:3, 0:3]).as_quat() if n else np.zeros((0, 4))
    ee_q = _xyzw(a["ee_quaternion"])
    des_q = _xyzw(a["ee_quaternion_desired"])
    context = foxglove.Context()
    path.parent.mkdir(parents=True, exist_ok=True)
    with foxglove.open_mcap(path, allow_overwrite=True, context=context) as writer:
        writer.write_metadata(
            "uvms",
            {
                "scenario": sc.name,
                "description": sc.description,
                "model": sc.model.source,
                "metrics": json.dumps(result.metrics, default=str),
            },
        )
        log = FoxgloveLog(sc.model, context)
        links = link_poses(log, a["xi"][:, 7:])
        log.log_robot_description(float(a["t"][0]) if n else 0.0)
        for k in range(n):
            series = {name: a[name][k] for name in ("xi", "zeta", "xi_d", "zeta_d", "tau", "tau_saturated", "current")}
            series["ee_position_error"] = a["ee_position_error"][k]
            lin, ang = int(a["linear_mode"][k]), int(a["angular_mode"][k])
            log.log(
                float(a["t"][k]),
                series,
                (links[0][k], links[1][k]),
                {
                    "measured": (a["ee_position"][k], ee_q[k]),
                    "desired": (a["ee_position_desired"][k], des_q[k]),
                    "reference": (ref[k, 0:3, 3], ref_q[k]),
                },
                {
                    "linear_mode": names[lin], "angular_mode": names[ang], "linear_code": lin, "angular_code": ang,
                    "inside_ws": bool(a["inside_ws"][k]), "in_wi": bool(a["in_wi"][k]),
                    "psi_be_deg": float(np.degrees(a["psi_be"][k])), "holding": bool(a["holding"][k]),
                },
            )  # fmt: skip
    return path


def log_telemetry(log: FoxgloveLog, tel: Telemetry) -> None:
    """One live telemetry record on ``log``'s channels (``/ee/desired`` is the commanded pose)."""
    p, q = link_poses(log, tel.xi[None, 7:])
    g = {"measured": tel.ee_pose, "desired": tel.ee_pose_desired, "reference": tel.ee_pose_reference}
    quats = Rotation.from_matrix(np.array([m[0:3, 0:3] for m in g.values()])).as_quat()
    series = {k: getattr(tel, k) for k in ("xi", "zeta", "xi_d", "zeta_d", "tau", "tau_saturated", "current")}
    series["ee_position_error"] = np.linalg.norm(tel.ee_pose[0:3, 3] - tel.ee_pose_desired[0:3, 3])
    modes = {
        "linear_mode": tel.linear_mode, "angular_mode": tel.angular_mode, "linear_code": MODE_CODES[tel.linear_mode],
        "angular_code": MODE_CODES[tel.angular_mode], "inside_ws": bool(tel.inside_ws), "in_wi": bool(tel.in_wi),
        "psi_be_deg": float(np.degrees(tel.psi_be)), "holding": bool(tel.hold_reason),
    }  # fmt: skip
    ee = {name: (m[0:3, 3], quats[i]) for i, (name, m) in enumerate(g.items())}
    log.log(tel.t, series, (p[0], q[0]), ee, modes)


def _plot(title: str, paths: list[tuple[str, str]]) -> dict[str, Any]:
    """A Plot panel's config: (message path, legend label) per line, against the log time."""
    return {
        "title": title,
        "paths": [{"value": v, "label": label, "enabled": True, "timestampMethod": "logTime"} for v, label in paths],
        "showLegend": True, "legendDisplay": "floating", "isSynced": True, "xAxisVal": "timestamp",
    }  # fmt: skip


LAYOUT: dict[str, Any] = {
    "configById": {
        "3D!uvms": {
            "followTf": "vehicle",
            "followMode": "follow-position",
            "topics": {
                "/robot_description": {"visible": True},
                **{f"/ee/{name}": {"visible": True} for name in EE_TOPICS},
            },
            "transforms": {"showLabel": False},
            "layers": {"grid": {"layerId": "foxglove.Grid", "visible": True, "frameId": "world", "size": 20}},
        },
        "Plot!error": _plot("end-effector error [m]", [("/state.ee_position_error", "|p_e - p_desired|")]),
        "Plot!current": _plot(
            "current at the vehicle, F_0 [m/s]",
            [(f"/state.current[{i}]", f"v_c {axis}") for i, axis in enumerate("xyz")],
        ),
        "Plot!tau": _plot("vehicle force [N]", [(f"/tau.tau[{i}]", f"tau {axis}") for i, axis in enumerate("xyz")]),
        "RawMessages!modes": {"topicPath": "/modes", "expansion": "all"},
    },
    "globalVariables": {},
    "userNodes": {},
    "playbackConfig": {"speed": 1.0},
    "layout": {
        "direction": "row",
        "first": "3D!uvms",
        "second": {
            "direction": "column",
            "first": {"direction": "column", "first": "Plot!error", "second": "Plot!current"},
            "second": {"direction": "column", "first": "Plot!tau", "second": "RawMessages!modes"},
        },
        "splitPercentage": 55,
    },
}


def write_layout(path: Path) -> Path:
    """Write :data:`LAYOUT` as a Foxglove layout file (Layouts > Import in Foxglove)."""
    path.write_text(json.dumps(LAYOUT, indent=2) + "\n")
    return path
