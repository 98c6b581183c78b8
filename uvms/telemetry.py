"""The telemetry record and its field registry: what the loop knows after a step, declared once.

:class:`Telemetry` is the immutable record :meth:`uvms.Simulation.step` returns. Each of its
fields carries a :class:`Field` (shape, unit, one-line meaning, and how it leaves the loop) in
its annotation; :data:`FIELDS` reads them back, and :data:`DERIVED` adds the quantities computed
from a record on demand (too costly for every period). Everything that shows telemetry is
generated from these two tuples:

- the wire: :func:`wire_columns` (the state payload's telemetry keys, their types and meanings,
  from which ``server.models.StateSnapshot`` is built) and :func:`wire_values` (their values);
- the recorder: :func:`series` (the scenario runner's series and CSV columns, in order);
- the pilot's HUD: the wire columns with a ``hud`` label (served at ``/api/state/fields``).

How a field goes out depends on its kind: a number or flag (scalar or array) as it is; a pose
g (4, 4) as its position ``*_position*`` (3) [m] and its attitude ``*_quaternion*`` (4,
scalar-first), both in F_0; a mode as its name on the wire and as its code (:data:`MODE_CODES`)
in the recorder; a text on the wire only, recorded at most as the flag "not empty".
Frames: F_0 inertial with z up, F_b the vehicle frame at the manipulator base, F_e the tool.
"""

from __future__ import annotations

import typing
from collections.abc import Callable, Iterable
from dataclasses import dataclass, replace
from typing import Annotated, Any, Literal, NamedTuple

import numpy as np

from uvms.control.modes import Mode

Kind = Literal["number", "flag", "pose", "mode", "text"]
MODE_CODES = {m.value: i for i, m in enumerate(Mode)}  # the recorder's code of each Algorithm 1/2 mode


@dataclass(frozen=True, slots=True)
class Field:
    """One telemetry quantity: what it is and where it goes.

    Attributes:
        unit: its unit ('' for a flag, a word or a ratio; several for a vector of mixed parts).
        doc: what it means, in one line (frames included).
        shape: () for a scalar, (n,) for a vector, (4, 4) for a pose; a negative entry is a size
            of the model (:data:`MODEL_SIZES`): (-1,) one entry per thruster (none without
            thrusters), (-2,) one per joint, (-3,) as xi (7 + joints), (-4,) as zeta (6 + joints).
        kind: "number", "flag" (bool), "pose" (homogeneous transform in F_0), "mode" (an
            Algorithm 1/2 mode's name) or "text" (words, '' = nothing to say).
        wire: sent in the state payload.
        series: recorded by the scenario runner (under its own name); for a text, the name of
            the flag recorded in its place (1 when the text is not empty), or False.
        hud: its label on the pilot's HUD ('' = not shown there).
        derive: for a derived quantity, how it is computed from a record and the workspace W_s.
        name: filled in from the record (or the :data:`DERIVED` entry).
    """

    unit: str
    doc: str
    shape: tuple[int, ...] = ()
    kind: Kind = "number"
    wire: bool = True
    series: bool | str = True
    hud: str = ""
    derive: Callable[[Telemetry, Any], Any] | None = None
    name: str = ""


Array = np.ndarray

# The entries of a Field's shape that are sizes of the model, not numbers (:func:`resolve_shape`)
PER_THRUSTER = -1  # one entry per thruster
PER_JOINT = -2  # n, one per joint of the arm
CONFIGURATION = -3  # 7 + n, as xi = [p_0b, Q_0b, q]
VELOCITY = -4  # 6 + n, as zeta = [nu; q_dot] and tau
MODEL_SIZES = {
    PER_THRUSTER: "one per thruster", PER_JOINT: "one per joint", CONFIGURATION: "7 + one per joint (xi)",
    VELOCITY: "6 + one per joint (zeta, tau)",
}  # fmt: skip


def resolve_shape(shape: tuple[int, ...], n_joints: int, n_thrusters: int = 0) -> tuple[int, ...]:
    """A Field's shape for a model of ``n_joints`` joints and ``n_thrusters`` thrusters: plain numbers."""
    sizes = {PER_THRUSTER: n_thrusters, PER_JOINT: n_joints, CONFIGURATION: 7 + n_joints, VELOCITY: 6 + n_joints}
    return tuple(sizes.get(k, k) for k in shape)


class Telemetry(NamedTuple):
    """Everything the loop knows after a step: an immutable record, cheap to publish.

    Its arrays belong to the record (the loop never writes into them again). Each field's
    shape, unit and meaning are in its annotation (:data:`FIELDS`).
    """

    t: Annotated[float, Field("s", "simulation time", hud="t")]
    xi: Annotated[
        Array,
        Field(
            "m, -, rad", "measured configuration [p_0b (3), Q_0b (4), q (n)]", (CONFIGURATION,), hud="depth, attitude"
        ),
    ]
    zeta: Annotated[
        Array, Field("m/s, rad/s", "measured velocity [body twist of F_b (6), q_dot (n)]", (VELOCITY,), hud="speed")
    ]
    xi_d: Annotated[Array, Field("m, -, rad", "reference configuration", (CONFIGURATION,))]
    zeta_d: Annotated[Array, Field("m/s, rad/s", "reference velocity", (VELOCITY,))]
    tau: Annotated[
        Array,
        Field(
            "N, N m",
            "generalised forces the plant was given: the controller's within tau_limit, on a vehicle with "
            "thrusters tau[0:6] the wrench they gave (their mean over the period)",
            (VELOCITY,),
        ),
    ]
    tau_saturated: Annotated[
        Array,
        Field(
            "",
            "which components of tau fell short of the controller's (tau_limit, or a vehicle axis the thrusters "
            "could not give)",
            (VELOCITY,),
            "flag",
            hud="tau saturated",
        ),
    ]
    ee_pose: Annotated[Array, Field("m", "measured end-effector pose g_0e", (4, 4), "pose")]
    ee_pose_desired: Annotated[
        Array, Field("m", "commanded end-effector pose (the integral of the pilot's twists)", (4, 4), "pose")
    ]
    ee_pose_reference: Annotated[
        Array, Field("m", "g_0e at the reference configuration xi_d", (4, 4), "pose", wire=False, series=False)
    ]
    ee_position_vehicle: Annotated[
        Array, Field("m", "reference end-effector position p_be in F_b (W_s is decided on it)", (3,), series=False)
    ]
    inside_ws: Annotated[bool, Field("", "the reference end effector is inside W_s", kind="flag", hud="W_s")]
    in_wi: Annotated[bool, Field("", "... and inside the preferred sphere W_i", kind="flag")]
    linear_mode: Annotated[str, Field("", "Algorithm 1 mode: still, following or returning", kind="mode", hud="Alg. 1")]
    angular_mode: Annotated[
        str, Field("", "Algorithm 2 mode: still, following or returning", kind="mode", hud="Alg. 2")
    ]
    linear_reason: Annotated[str, Field("", "why Algorithm 1 is in its mode, in words", kind="text", series=False)]
    angular_reason: Annotated[str, Field("", "why Algorithm 2 is in its mode, in words", kind="text", series=False)]
    psi_be: Annotated[
        float,
        Field("rad", "angle of the tool axis z_e in the x-y plane of F_b, reference (eqs. 3.58-3.60)", hud="psi_be"),
    ]
    W_diag: Annotated[Array, Field("", "diagonal of the weighting matrix W of the kinematic control", (VELOCITY,))]
    joint_limit_margin: Annotated[
        Array,
        Field("rad", "distance of each measured joint to its nearest limit", (PER_JOINT,), hud="joint-limit margin"),
    ]
    command: Annotated[Array, Field("m/s, rad/s", "the twist resolved this period, tool frame", (6,), hud="command")]
    command_clipped: Annotated[bool, Field("", "the pilot's twist was clipped to its speed limits", kind="flag")]
    task_scale: Annotated[
        float,
        Field(
            "",
            "factor the task was scaled by to respect the velocity and joint braking bounds (1 = none)",
            hud="cmd scale",
        ),
    ]
    joint_stop: Annotated[Array, Field("", "joints resting on a hard stop", (PER_JOINT,), "flag")]
    command_limit: Annotated[
        str,
        Field(
            "",
            "what the command governor took off the pilot's twist, in words ('' = nothing)",
            kind="text",
            series="command_limited",
            hud="limited",
        ),
    ]
    hold_reason: Annotated[
        str,
        Field(
            "",
            "why the loop holds ('' = flying): 'e-stop', or the watchdog's finding (a twist at rest resumes)",
            kind="text",
            series="holding",
        ),
    ]
    thrust: Annotated[
        Array,
        Field(
            "N",
            "each thruster's force along its direction at t, in the model's [[thruster]] order (uvms.actuation)",
            (PER_THRUSTER,),
            series=False,
            hud="thrusters",
        ),
    ]
    thrust_saturated: Annotated[
        Array,
        Field("", "which thrusters the allocation clamped to a force limit", (PER_THRUSTER,), "flag", series=False),
    ]
    current: Annotated[
        Array,
        Field("m/s", "ocean current v_c at the vehicle in F_0 (uvms.dynamics.current)", (3,), hud="current"),
    ]


def _registry(record: type[Telemetry]) -> tuple[Field, ...]:
    """The :class:`Field` of each of a record's fields, in the record's order."""
    hints = typing.get_type_hints(record, include_extras=True)
    out = []
    for name in record._fields:
        meta = [m for m in getattr(hints[name], "__metadata__", ()) if isinstance(m, Field)]
        if len(meta) != 1:
            raise TypeError(f"{record.__name__}.{name}: expected one Field in its annotation")
        out.append(replace(meta[0], name=name))
    return tuple(out)


def pose_keys(name: str) -> tuple[str, str]:
    """The names under which a pose field goes out: its position's and its quaternion's."""
    return name.replace("pose", "position"), name.replace("pose", "quaternion")


def _ws_signed_distance(tel: Telemetry, ws: Any) -> float:
    # the reference end effector's, as inside_ws: its sign always agrees with inside_ws (Algorithm 1)
    return float(ws.signed_distance(tel.ee_position_vehicle))


FIELDS = _registry(Telemetry)
# derived from a record when it is shown (a mesh distance costs more than a whole control period)
DERIVED = (
    Field("m", "distance of the reference end effector to the W_s boundary, > 0 inside", series=False, hud="to edge",
          derive=_ws_signed_distance, name="ws_signed_distance"),
)  # fmt: skip
REGISTRY = FIELDS + DERIVED


# -- the wire ------------------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class Column:
    """One telemetry key of the state payload.

    Attributes:
        name: the key.
        type: the JSON type of its value or of each of its items: float, bool or str.
        shape: () for a scalar, (n,) for a list of n.
        unit, doc, hud: as the :class:`Field` it comes from.
        value: the key's plain JSON value, from a record and the workspace.
    """

    name: str
    type: type
    shape: tuple[int, ...]
    unit: str
    doc: str
    hud: str
    value: Callable[[Telemetry, Any], Any]


_TYPES: dict[Kind, type] = {"number": float, "flag": bool, "pose": float, "mode": str, "text": str}


def _plain(name: str, kind: Kind, shape: tuple[int, ...]) -> Callable[[Telemetry, Any], Any]:
    """The reader of one field as a plain JSON value (numpy's scalars and arrays become Python's)."""
    if shape:
        return lambda tel, ws: getattr(tel, name).tolist()
    convert = _TYPES[kind]
    return lambda tel, ws: convert(getattr(tel, name))


def _pose_columns(f: Field) -> tuple[Column, Column]:
    name = f.name
    p_key, q_key = pose_keys(name)

    def position(tel: Telemetry, ws: Any) -> Any:
        return getattr(tel, name)[0:3, 3].tolist()

    def quaternion(tel: Telemetry, ws: Any) -> Any:
        # the compiled rotation helper (numba) only once a state is shown, not at import
        from uvms.geometry.quaternion import from_rotation

        return from_rotation(getattr(tel, name)[0:3, 0:3]).tolist()

    attitude = f"{f.doc}: attitude in F_0, scalar-first [w, x, y, z]"
    return (
        Column(p_key, float, (3,), f.unit, f"{f.doc}: position in F_0", "", position),
        Column(q_key, float, (4,), "", attitude, "", quaternion),
    )


def wire_columns(registry: Iterable[Field] = REGISTRY) -> tuple[Column, ...]:
    """The state payload's telemetry keys, in the registry's order (a pose gives two)."""
    out: list[Column] = []
    for f in registry:
        if not f.wire:
            continue
        if f.kind == "pose":
            out += _pose_columns(f)
            continue
        derive = f.derive
        value = derive if derive is not None else _plain(f.name, f.kind, f.shape)
        out.append(Column(f.name, _TYPES[f.kind], f.shape, f.unit, f.doc, f.hud, value))
    return tuple(out)


WIRE = wire_columns()


def wire_values(tel: Telemetry, ws: Any, columns: Iterable[Column] = WIRE) -> dict[str, Any]:
    """The state payload's telemetry part: key -> plain JSON value (``ws``: the W_s in use)."""
    return {c.name: c.value(tel, ws) for c in columns}


# -- the recorder --------------------------------------------------------------------------------
def series(registry: Iterable[Field] = REGISTRY, n_joints: int = 6) -> dict[str, int]:
    """The recorder's series for a model of ``n_joints`` joints, name -> width (1 = scalar), in the registry's order.

    A pose gives its position (3) and quaternion (4), a text its flag, a mode its code.
    """
    out: dict[str, int] = {}
    for f in registry:
        if f.series is False:
            continue
        if f.derive is not None:
            raise TypeError(f"{f.name}: a derived quantity is shown, not recorded (series=False)")
        if PER_THRUSTER in f.shape:
            raise TypeError(f"{f.name}: one entry per thruster has no fixed width to record (series=False)")
        if f.kind == "pose":
            p_key, q_key = pose_keys(f.name)
            out[p_key], out[q_key] = 3, 4
        elif f.kind == "text":
            if not isinstance(f.series, str):
                raise TypeError(f"{f.name}: a text is recorded as a flag, whose name `series` gives")
            out[f.series] = 1
        else:
            out[f.name] = int(np.prod(resolve_shape(f.shape, n_joints), dtype=int))
    return out
