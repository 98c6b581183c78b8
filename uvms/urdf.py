"""URDF in and out: a model as ``<name>.urdf`` (the robot) plus ``<name>.toml`` (the water and the rest).

The URDF holds what ROS tools read (metres, kilograms, radians; RViz, Foxglove, pinocchio, viser):
a root link ``vehicle`` (F_b, the free-flyer's frame), one revolute joint per arm joint with its
limits, and per body its inertial (mass, CoM and inertia tensor in the link frame), a visual and
a collision (the vehicle's box, the links' cylinders). The TOML holds everything a URDF has no
element for and points at it::

    name = "reference"
    [robot]
    urdf = "reference.urdf"          # relative to the TOML
    [link.link2]                     # one hydrodynamics block per moving body, named by its link
    volume = 0.1                     # displaced volume nabla [m^3]
    r_cb = [-0.5, 0.0, 0.0]          # centre of buoyancy in the link frame [m]
    added_mass = [29.85, ...]        # at the CoM, link axes: the 6 diagonal entries or a 6x6 matrix
    damping_linear = [140.0, ...]    # -[X_u, Y_v, Z_w, K_p, M_q, N_r] at the CoM (eq. 2.117)
    damping_quadratic = [50.0, ...]  # -[X_u|u|, ...] at the CoM (eq. 2.118)

plus the tables of a DH parameter file other than ``[arm]`` and ``[[body]]``: ``[simulation]``,
``[initial_state]``, ``[current]``, ``[[thruster]]`` (in F_b = the root link's frame) and
``[control]`` (``uvms.params``).

Reading (:func:`parse_urdf_model`) turns the URDF's serial chain into the chain rows the kernels
walk (``uvms.kinematics.dh``: T_pre, axis, T_post per joint): a moving body is every link that a
revolute joint moves, up to the next revolute joint (links hung on fixed joints ride along, their
inertials merged into the body's, as pinocchio merges them); its frame is the link that carries
its hydrodynamics block. The kernels were generalised from DH rows to these rows rather than the
URDF converted to DH because a DH chain fixes where each body frame lies: a URDF's link frames
would have to move to the DH frames and their parameters with them, and a diagonal damping in
one set of axes is not diagonal in another (the quadratic one is not even linear), so only rows
that keep the file's own frames keep its hydrodynamics as given. A DH table is one such chain
(T_pre = I, axis z, T_post the fixed part of A_i), and the exported URDF writes each DH frame as
a fixed joint after its revolute joint, so a DH model survives the round trip exactly.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from uvms.errors import ModelError
from uvms.geometry import so3
from uvms.geometry.quaternion import from_rpy, rotation_matrix, to_rpy
from uvms.kinematics.dh import chain_row, row_parts
from uvms.params import BodyParams, Fields, ModelParams, common_tables

if TYPE_CHECKING:
    import pinocchio as pin

    from uvms.model import Model

TOP_KEYS = {"name", "robot", "simulation", "initial_state", "current", "link", "thruster", "control"}
HYDRO_KEYS = {"volume", "r_cb", "added_mass", "damping_linear", "damping_quadratic"}
CONTINUOUS_LIMIT = 2.0 * math.pi  # rad: the range given to a continuous joint (the limits' weights need one)
DEFAULT_HULL = (2.3, 2.0, 1.0)  # m, the hull box of a model that gives none (the thesis', as the scene draws it)
INERTIA_KEYS = {"ixx": (0, 0), "ixy": (0, 1), "ixz": (0, 2), "iyy": (1, 1), "iyz": (1, 2), "izz": (2, 2)}
HULL_COLOR = "0.9 0.78 0.16 0.55"  # see-through: the pilot's camera looks past the hull at the arm
LINK_COLOR = "0.78 0.78 0.82 1.0"


# -- out ---------------------------------------------------------------------------------------


def _numbers(values: Any) -> str:
    """Space-separated shortest round-trip reprs: the file gives back the same doubles (-0.0 as 0.0)."""
    return " ".join(repr(float(v) + 0.0) for v in np.ravel(values))


def _origin(parent: ET.Element, g: np.ndarray) -> None:
    """``<origin xyz rpy>`` of a 4x4 transform (URDF's rpy: R = Rz(yaw) Ry(pitch) Rx(roll))."""
    ET.SubElement(parent, "origin", xyz=_numbers(g[0:3, 3]), rpy=_numbers(to_rpy(np.ascontiguousarray(g[0:3, 0:3]))))


def _shape(link: ET.Element, body: BodyParams, hull: np.ndarray | None) -> None:
    """Visual and collision of a body: its box (the vehicle) or its cylinder, centred on its CG."""
    g = np.eye(4)
    g[0:3, 3] = body.r_cg
    if hull is not None:
        geometry, attrs, color = "box", {"size": _numbers(hull)}, HULL_COLOR
    elif body.cylinder is not None and body.cylinder[0] > 0.0:
        length, radius, axis = body.cylinder
        # URDF cylinders lie along z: turn z onto the body's axis (x: pitch +90 deg, y: roll -90 deg)
        g[0:3, 0:3] = rotation_matrix(from_rpy(*((0.0, math.pi / 2, 0.0), (-math.pi / 2, 0.0, 0.0), (0, 0, 0))[axis]))
        geometry, attrs, color = "cylinder", {"radius": repr(radius), "length": repr(length)}, LINK_COLOR
    else:
        return
    for kind in ("visual", "collision"):
        element = ET.SubElement(link, kind)
        _origin(element, g)
        ET.SubElement(ET.SubElement(element, "geometry"), geometry, attrs)
        if kind == "visual":
            ET.SubElement(ET.SubElement(element, "material", name=f"{body.name}_color"), "color", rgba=color)


def _link(robot: ET.Element, body: BodyParams, hull: np.ndarray | None = None) -> None:
    link = ET.SubElement(robot, "link", name=body.name)
    inertial = ET.SubElement(link, "inertial")
    ET.SubElement(inertial, "origin", xyz=_numbers(body.r_cg), rpy="0.0 0.0 0.0")
    ET.SubElement(inertial, "mass", value=repr(body.mass))
    inertia = body.inertia_cg
    ET.SubElement(inertial, "inertia", {k: repr(float(inertia[r, c])) for k, (r, c) in INERTIA_KEYS.items()})
    _shape(link, body, hull)


def _joint(robot: ET.Element, name: str, kind: str, parent: str, child: str, origin: np.ndarray, **extra: Any) -> None:
    joint = ET.SubElement(robot, "joint", name=name, type=kind)
    ET.SubElement(joint, "parent", link=parent)
    ET.SubElement(joint, "child", link=child)
    _origin(joint, origin)
    for tag, attrs in extra.items():
        ET.SubElement(joint, tag, attrs)


@dataclass(frozen=True)
class UrdfJoint:
    """One joint of a model's URDF, as the frames of a log need it (``uvms.scenario.mcap``).

    Attributes:
        name, parent, child: the joint's and its links' names.
        origin: the joint's ``<origin>`` (4, 4): the child link in the parent's frame at q = 0.
        axis: its unit axis in the joint frame (3,), None for a fixed joint.
        index: which of the model's joints (q[index]) turns it; -1 for a fixed joint.
    """

    name: str
    parent: str
    child: str
    origin: np.ndarray
    axis: np.ndarray | None
    index: int


def urdf_joints(model: Model) -> tuple[UrdfJoint, ...]:
    """The joints of :func:`urdf_text`: those of the model's own URDF file, or the ones it writes.

    Written for a DH model: per joint i the revolute ``joint<i>`` from the previous body into
    ``<body>_base`` (origin T_pre), then the fixed ``<body>_frame`` into ``<body>`` (origin T_post:
    the DH frame F_i); a joint whose T_post is the identity goes straight into ``<body>``.
    """
    if model.params.urdf is not None:
        joints = []
        for joint in read_urdf(Path(model.params.urdf)).findall("joint"):
            name = joint.get("name", "?")
            moves = joint.get("type") != "fixed"
            axis = _floats(joint.find("axis"), "xyz", 3, (1.0, 0.0, 0.0), ("joint", name, "axis")) if moves else None
            joints.append(
                UrdfJoint(
                    name=name,
                    parent=_link_of(joint, "parent"),
                    child=_link_of(joint, "child"),
                    origin=_transform(joint.find("origin"), ("joint", name)),
                    axis=None if axis is None else axis / np.linalg.norm(axis),
                    index=model.joint_names.index(name) if moves else -1,
                )
            )
        return tuple(joints)
    joints = []
    parent = model.bodies[0].name
    for i, row in enumerate(model.chain):
        pre, axis, post = row_parts(row)
        body = model.bodies[i + 1].name
        direct = np.array_equal(post, np.eye(4))
        child = body if direct else f"{body}_base"
        joints.append(UrdfJoint(model.joint_names[i], parent, child, pre, axis, i))
        if not direct:
            joints.append(UrdfJoint(f"{body}_frame", child, body, post, None, -1))
        parent = body
    return tuple(joints)


def _link_of(joint: ET.Element, end: str) -> str:
    element = joint.find(end)
    return "" if element is None else element.get("link", "")


def urdf_text(model: Model) -> str:
    """The model's URDF: the file it was read from, or one written from its chain and bodies.

    Written: link ``vehicle`` (F_b) with the vehicle's inertial and its hull box (the scene's
    default box when the model gives none); the joints of :func:`urdf_joints`, the revolute ones
    with limits [q_min, q_max] (effort and velocity are the controller's tau_limit and the
    watchdog's joint-rate bound, for the tools that need them); the links between a revolute and
    a fixed joint empty, every body's link with its inertial and cylinder.
    """
    if model.params.urdf is not None:
        return Path(model.params.urdf).read_text()
    from uvms.control.config import ControlConfig  # the limits' effort and velocity attributes only

    cfg = ControlConfig.of_model(model)
    robot = ET.Element("robot", name=model.name)
    hull = model.params.vehicle_box
    _link(robot, model.bodies[0], np.array(DEFAULT_HULL) if hull is None else hull)
    bodies = {b.name: b for b in model.bodies}
    for j in urdf_joints(model):
        if j.axis is None:
            _joint(robot, j.name, "fixed", j.parent, j.child, j.origin)
        else:
            limit = {
                "lower": repr(float(model.q_min[j.index])), "upper": repr(float(model.q_max[j.index])),
                # URDF wants both; 0 where the controller sets no bound
                "effort": repr(float(cfg.smc.tau_limit or 0.0)), "velocity": repr(float(cfg.watchdog.max_joint_rate)),
            }  # fmt: skip
            _joint(robot, j.name, "revolute", j.parent, j.child, j.origin, axis={"xyz": _numbers(j.axis)}, limit=limit)
        if j.child in bodies:
            _link(robot, bodies[j.child])
        else:
            ET.SubElement(robot, "link", name=j.child)
    ET.indent(robot)
    return '<?xml version="1.0"?>\n' + ET.tostring(robot, encoding="unicode") + "\n"


def joint_transforms(joints: Sequence[UrdfJoint], q: np.ndarray) -> np.ndarray:
    """Each joint's child link in its parent's frame, origin Rot(axis, q_index), for N joint vectors.

    Args:
        joints: from :func:`urdf_joints`.
        q: joint angles (N, n) [rad].

    Returns:
        (N, len(joints), 4, 4).
    """
    q = np.asarray(q, dtype=float)
    out = np.broadcast_to(np.stack([j.origin for j in joints]), (len(q), len(joints), 4, 4)).copy()
    for k, j in enumerate(joints):
        if j.axis is None:
            continue
        for s in range(len(q)):
            out[s, k, 0:3, 0:3] = j.origin[0:3, 0:3] @ so3.exp(j.axis * q[s, j.index])
    return out


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float | np.floating | np.integer):
        x = float(value)
        if not math.isfinite(x):
            return "inf" if x > 0 else ("-inf" if x < 0 else "nan")
        return repr(int(value)) if isinstance(value, int | np.integer) else repr(x)
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise TypeError(f"cannot write {type(value).__name__} to TOML")


def toml_text(table: Mapping[str, Any], header: str = "") -> str:
    """A TOML document of nested tables, arrays of tables and plain values (the standard library reads only)."""
    lines = [f"# {line}" if line else "#" for line in header.splitlines()]

    def emit(t: Mapping[str, Any], path: tuple[str, ...]) -> None:
        plain = {k: v for k, v in t.items() if not isinstance(v, Mapping) and not _is_tables(v)}
        if path and (plain or not any(isinstance(v, Mapping) for v in t.values())):
            lines.extend(["", f"[{'.'.join(path)}]"])
        lines.extend(f"{k} = {_toml_value(v)}" for k, v in plain.items())
        for k, v in t.items():
            if isinstance(v, Mapping):
                emit(v, (*path, k))
            elif _is_tables(v):
                for item in v:
                    lines.extend(["", f"[[{'.'.join((*path, k))}]]"])
                    lines.extend(f"{kk} = {_toml_value(vv)}" for kk, vv in item.items())

    emit(table, ())
    return "\n".join(lines).lstrip("\n") + "\n"


def _is_tables(value: Any) -> bool:
    return isinstance(value, list) and bool(value) and all(isinstance(v, Mapping) for v in value)


def _hydro(body: BodyParams) -> dict[str, Any]:
    M = body.added_mass_cg
    diagonal = np.array_equal(M, np.diag(np.diag(M)))
    return {
        "volume": body.volume,
        "r_cb": body.r_cb,
        "added_mass": np.diag(M) if diagonal else M,
        "damping_linear": body.damping_linear,
        "damping_quadratic": body.damping_quadratic,
    }


def model_table(model: Model, urdf_name: str) -> dict[str, Any]:
    """The TOML of a URDF model as a table: ``[robot]``, the hydrodynamics per link and the other tables."""
    p = model.params
    table: dict[str, Any] = {
        "name": model.name,
        "robot": {"urdf": urdf_name},
        "simulation": {
            "dt": p.dt, "duration": p.duration, "gravity": p.gravity, "water_density": p.water_density,
        },
        "initial_state": {"vehicle_position": p.xi0[0:3], "vehicle_quaternion": p.xi0[3:7], "joints": p.xi0[7:]},
        "current": {"velocity_inertial": p.current0},
        "link": {b.name: _hydro(b) for b in model.bodies},
    }  # fmt: skip
    if model.thrusters is not None:
        t = model.thrusters
        table["thruster"] = [
            {
                "name": t.names[i], "position": t.positions[i], "direction": t.directions[i],
                "force_range": [t.u_min[i], t.u_max[i]], "time_constant": t.time_constants[i],
            }
            for i in range(len(t.names))
        ]  # fmt: skip
    if p.control:
        table["control"] = p.control
    return table


def export_model(model: Model, out: str | Path) -> Path:
    """Write ``out/<name>.urdf`` and ``out/<name>.toml`` (:func:`urdf_text`, :func:`model_table`).

    ``uvms.load_model(out / "<name>.toml")`` gives the model back with the same dynamics.

    Returns:
        The path of the TOML.
    """
    d = Path(out)
    d.mkdir(parents=True, exist_ok=True)
    urdf = d / f"{model.name}.urdf"
    urdf.write_text(model.urdf)
    toml = d / f"{model.name}.toml"
    header = (
        f"UVMS model {model.name!r}, exported from {model.source} by `uvms model export`.\n"
        f"The robot (links, inertials, joints, limits, geometry) is {urdf.name}; this file adds the water.\n"
        "[link.<name>]: the hydrodynamics of the body whose frame is that URDF link: volume [m^3], r_cb\n"
        "[m, link frame], added_mass (6 diagonal entries or 6x6) and damping_linear / damping_quadratic\n"
        "(-[X_u, Y_v, Z_w, K_p, M_q, N_r], -[X_u|u|, ...]) at the body's CoM in the link's axes.\n"
        "Units SI; F_0 z up; thrusters in F_b (the URDF's root link)."
    )
    toml.write_text(toml_text(model_table(model, urdf.name), header))
    return toml


# -- in ----------------------------------------------------------------------------------------


class _Table(Fields):
    """:class:`uvms.params.Fields` whose errors carry a structured ``loc`` (``("link", "link2", "volume")``)."""

    def __init__(self, table: Any, loc: tuple[str | int, ...]) -> None:
        if not isinstance(table, Mapping):
            raise ModelError(f"expected a table, got {type(table).__name__}", loc=loc)
        super().__init__(table, ".".join(map(str, loc)))
        self.loc = loc

    def fail(self, key: str, message: str) -> Exception:
        return ModelError(message, loc=(*self.loc, key))

    def sub(self, key: str, required: bool = True) -> _Table:
        if key not in self.table:
            if required:
                raise self.fail(key, "missing table")
            return _Table({}, (*self.loc, key))
        return _Table(self.table[key], (*self.loc, key))

    def reject_unknown(self, allowed: set[str]) -> None:
        unknown = sorted(set(self.table) - allowed)
        if unknown:
            raise ModelError(
                f"unknown key(s) {', '.join(unknown)}; allowed: {', '.join(sorted(allowed))}", loc=self.loc
            )

    def matrix6(self, key: str) -> np.ndarray:
        """6 numbers (a diagonal) or a 6x6 list of lists, as a (6, 6) array."""
        value = self.table.get(key)
        if isinstance(value, list) and value and all(isinstance(r, list) for r in value):
            if len(value) != 6:
                raise self.fail(key, f"expected 6 rows of 6 numbers, got {len(value)} rows")
            rows = _Table({f"row{k}": r for k, r in enumerate(value)}, (*self.loc, key))
            return np.array([rows.vector(f"row{k}", 6) for k in range(6)])
        return np.diag(self.vector(key, 6, minimum=0.0))


def _floats(
    element: ET.Element | None, attr: str, n: int, default: Sequence[float], loc: tuple[str, ...]
) -> np.ndarray:
    if element is None or element.get(attr) is None:
        return np.array(default, dtype=float)
    try:
        x = np.array([float(v) for v in element.get(attr, "").split()])
    except ValueError:
        x = np.empty(0)
    if x.shape != (n,) or not np.isfinite(x).all():
        raise ModelError(f"expected {n} finite numbers in {attr}, got {element.get(attr)!r}", loc=loc)
    return x


def _transform(origin: ET.Element | None, loc: tuple[str, ...]) -> np.ndarray:
    """The 4x4 transform of a URDF ``<origin xyz rpy>`` (identity when absent)."""
    g = np.eye(4)
    g[0:3, 3] = _floats(origin, "xyz", 3, (0.0, 0.0, 0.0), (*loc, "origin"))
    g[0:3, 0:3] = rotation_matrix(from_rpy(*_floats(origin, "rpy", 3, (0.0, 0.0, 0.0), (*loc, "origin"))))
    return g


def _inertia(link: ET.Element) -> pin.Inertia:
    """The link's ``<inertial>`` as a pinocchio inertia about the link frame's origin (zero when absent)."""
    import pinocchio as pin  # parsing a URDF only: a process that runs the loop does not load it

    loc = ("link", link.get("name", "?"), "inertial")
    inertial = link.find("inertial")
    if inertial is None:
        return pin.Inertia.Zero()
    g = _transform(inertial.find("origin"), loc)
    mass = _floats(inertial.find("mass"), "value", 1, (0.0,), loc)[0]
    element = inertial.find("inertia")
    inertia = np.zeros((3, 3))
    for k, (r, c) in INERTIA_KEYS.items():
        inertia[r, c] = inertia[c, r] = _floats(element, k, 1, (0.0,), loc)[0]
    if mass < 0.0 or np.linalg.eigvalsh(inertia)[0] < -1e-12:
        raise ModelError("expected mass >= 0 and a positive semi-definite inertia", loc=loc)
    R = g[0:3, 0:3]
    return pin.Inertia(mass, g[0:3, 3], R @ inertia @ R.T)


def _hull(link: ET.Element) -> np.ndarray | None:
    """Side lengths of the root link's first collision box: the hull the scene and W_s use."""
    for collision in link.findall("collision"):
        box = collision.find("geometry/box")
        if box is not None:
            return _floats(box, "size", 3, (0.0, 0.0, 0.0), ("link", link.get("name", "?"), "collision"))
    return None


def read_urdf(path: Path) -> ET.Element:
    """The URDF's ``<robot>`` element; ModelError at ``robot.urdf`` when missing or malformed."""
    if not path.is_file():
        raise ModelError(f"URDF file not found: {path}", loc=("robot", "urdf"))
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise ModelError(f"{path}: malformed XML: {exc}", loc=("robot", "urdf")) from None
    if root.tag != "robot":
        raise ModelError(f"{path}: expected a <robot> element, got <{root.tag}>", loc=("robot", "urdf"))
    return root


class _Tree:
    """The URDF's links and joints as a serial chain of moving bodies (groups of rigidly joined links)."""

    def __init__(self, robot: ET.Element, path: Path) -> None:
        self.links: dict[str, ET.Element] = {}
        for link in robot.findall("link"):
            name = link.get("name")
            if not name or name in self.links:
                raise ModelError(f"{path}: a link without a name, or twice named {name!r}", loc=("robot", "urdf"))
            self.links[name] = link
        children: dict[str, list[ET.Element]] = {name: [] for name in self.links}
        parent_of: dict[str, str] = {}
        for joint in robot.findall("joint"):
            jname = joint.get("name", "?")
            kind = joint.get("type")
            if kind not in ("revolute", "continuous", "fixed"):
                raise ModelError(
                    f"{kind} joints are not supported: the chain is revolute and fixed joints",
                    loc=("joint", jname, "type"),
                )
            parent = joint.find("parent")
            child = joint.find("child")
            p = "" if parent is None else parent.get("link", "")
            c = "" if child is None else child.get("link", "")
            for end, link_name in (("parent", p), ("child", c)):
                if link_name not in self.links:
                    raise ModelError(f"no link {link_name!r} in the URDF", loc=("joint", jname, end))
            if c in parent_of:
                raise ModelError(f"link {c!r} is the child of two joints", loc=("joint", jname, "child"))
            parent_of[c] = jname
            children[p].append(joint)
        roots = [name for name in self.links if name not in parent_of]
        if len(roots) != 1:
            raise ModelError(f"{path}: expected one root link (the vehicle), got {roots}", loc=("robot", "urdf"))
        self.root = roots[0]
        # walk from the root: group[k] = the links moved by joint k (group 0: the vehicle), each with
        # its pose in the frame of the group's first link (fixed joints compose)
        self.groups: list[dict[str, np.ndarray]] = [{self.root: np.eye(4)}]
        self.joints: list[ET.Element] = []
        self.joint_parents: list[str] = []
        stack = [(self.root, 0)]
        while stack:
            name, g = stack.pop()
            for joint in children[name]:
                child = joint.find("child")
                c = "" if child is None else child.get("link", "")
                jname = joint.get("name", "?")
                origin = _transform(joint.find("origin"), ("joint", jname))
                if joint.get("type") == "fixed":
                    self.groups[g][c] = self.groups[g][name] @ origin
                    stack.append((c, g))
                    continue
                if len(self.groups) > g + 1:
                    raise ModelError(
                        f"the URDF is not a serial chain: joints {self.joints[g].get('name')!r} and {jname!r} both "
                        f"move on from the body of link {next(iter(self.groups[g]))!r}",
                        loc=("joint", jname),
                    )
                self.joints.append(joint)
                self.joint_parents.append(name)
                self.groups.append({c: np.eye(4)})
                stack.append((c, g + 1))

    def group_of(self, link: str) -> int:
        return next(k for k, group in enumerate(self.groups) if link in group)


def _body_frames(tree: _Tree, blocks: _Table, urdf: Path) -> list[str]:
    """Per group, the link that carries its hydrodynamics block (the body's frame)."""
    for name in blocks.table:
        if name not in tree.links:
            raise ModelError(f"no link {name!r} in {urdf.name}; its links: {', '.join(tree.links)}", loc=("link", name))
    frames = []
    for k, group in enumerate(tree.groups):
        given = [name for name in group if name in blocks.table]
        # name the heaviest link of the body where its block is missing: the one a user would give it to
        first = max(group, key=lambda name: _inertia(tree.links[name]).mass)
        mover = "the vehicle" if k == 0 else f"joint {tree.joints[k - 1].get('name')!r}"
        if not given:
            raise ModelError(
                f"missing hydrodynamics block [link.{first}] ({', '.join(sorted(HYDRO_KEYS))}) for the body that "
                f"{mover} moves (links {', '.join(group)})",
                loc=("link", first),
            )
        if len(given) > 1:
            raise ModelError(
                f"links {', '.join(given)} move together ({mover}): give one hydrodynamics block per moving body",
                loc=("link", given[1]),
            )
        if k == 0 and given[0] != tree.root:
            raise ModelError(
                f"the vehicle's block must be on the URDF's root link {tree.root!r} (F_b is its frame)",
                loc=("link", given[0]),
            )
        frames.append(given[0])
    return frames


def _body(tree: _Tree, k: int, frame: str, block: _Table, hull: np.ndarray | None) -> BodyParams:
    """Body k: the group's inertials merged in the frame of ``frame``, its hydrodynamics from ``block``."""
    import pinocchio as pin

    group = tree.groups[k]
    to_frame = pin.SE3(np.linalg.inv(group[frame]))
    inertia = pin.Inertia.Zero()
    for name, g in group.items():
        inertia = inertia + _inertia(tree.links[name]).se3Action(to_frame * pin.SE3(g))
    if inertia.mass <= 0.0:
        raise ModelError(
            f"the links {', '.join(group)} have no mass: give one of them an <inertial>", loc=("link", frame, "mass")
        )
    block.reject_unknown(HYDRO_KEYS)
    added = block.matrix6("added_mass")
    if not np.allclose(added, added.T, rtol=0.0, atol=1e-9 * max(1.0, float(np.abs(added).max()))):
        raise block.fail("added_mass", "expected a symmetric 6x6 matrix")
    return BodyParams(
        name=frame,
        mass=float(inertia.mass),
        volume=block.number("volume", minimum=0.0),
        r_cg=np.array(inertia.lever),
        r_cb=block.vector("r_cb", 3),
        inertia_cg=np.array(inertia.inertia),
        added_mass_cg=added,
        damping_linear=block.vector("damping_linear", 6, minimum=0.0),
        damping_quadratic=block.vector("damping_quadratic", 6, minimum=0.0),
        box=hull,
    )


def _limits(joint: ET.Element) -> tuple[float, float]:
    name = joint.get("name", "?")
    if joint.get("type") == "continuous":
        return -CONTINUOUS_LIMIT, CONTINUOUS_LIMIT
    limit = joint.find("limit")
    if limit is None or limit.get("lower") is None or limit.get("upper") is None:
        raise ModelError("a revolute joint needs <limit lower=... upper=...> [rad]", loc=("joint", name, "limit"))
    lo = _floats(limit, "lower", 1, (0.0,), ("joint", name, "limit"))[0]
    hi = _floats(limit, "upper", 1, (0.0,), ("joint", name, "limit"))[0]
    if lo >= hi:
        raise ModelError(f"expected lower < upper, got [{lo}, {hi}]", loc=("joint", name, "limit"))
    return lo, hi


def parse_urdf_model(raw: Mapping[str, Any], source: str) -> ModelParams:
    """Validate a model TOML that points at a URDF (``[robot] urdf = ...``) and build its parameters.

    Raises:
        ModelError: with ``loc`` naming the field: ``("robot", "urdf")`` for a missing or malformed
            file or a tree without revolute joints, ``("link", <link>, <field>)`` for a
            missing or malformed hydrodynamics block, ``("joint", <joint>, <field>)`` for a joint
            the chain cannot take (prismatic, no limits, zero axis).
    """
    top = _Table(raw, ())
    top.reject_unknown(TOP_KEYS)
    robot = top.sub("robot")
    robot.reject_unknown({"urdf"})
    urdf = Path(source).parent / robot.string("urdf")
    tree = _Tree(read_urdf(urdf), urdf)
    if not tree.joints:
        raise ModelError(
            f"{urdf.name}: expected a serial arm of revolute joints on the root link, got none", loc=("robot", "urdf")
        )
    blocks = top.sub("link")
    frames = _body_frames(tree, blocks, urdf)
    bodies = tuple(
        _body(tree, k, frame, blocks.sub(frame), _hull(tree.links[frame]) if k == 0 else None)
        for k, frame in enumerate(frames)
    )
    rows, lo, hi = [], [], []
    for k, joint in enumerate(tree.joints):
        name = joint.get("name", "?")
        before = tree.groups[k]
        # T_pre: from the previous body's frame to this joint's frame (through the group's first link)
        pre = (
            np.linalg.inv(before[frames[k]])
            @ before[tree.joint_parents[k]]
            @ _transform(joint.find("origin"), ("joint", name))
        )
        axis = _floats(joint.find("axis"), "xyz", 3, (1.0, 0.0, 0.0), ("joint", name, "axis"))
        if np.linalg.norm(axis) < 1e-12:
            raise ModelError("expected a non-zero axis", loc=("joint", name, "axis"))
        rows.append(chain_row(pre, axis, tree.groups[k + 1][frames[k + 1]]))
        lo_k, hi_k = _limits(joint)
        lo.append(lo_k)
        hi.append(hi_k)
    q_min, q_max = np.array(lo), np.array(hi)
    return ModelParams(
        **common_tables(raw, source, q_min, q_max, np.clip(np.zeros(len(q_min)), q_min, q_max)),
        dh_a=None,
        dh_d=None,
        dh_alpha=None,
        q_min=q_min,
        q_max=q_max,
        bodies=bodies,
        chain=np.array(rows),
        joint_names=tuple(j.get("name", "?") for j in tree.joints),
        urdf=str(urdf),
    )
