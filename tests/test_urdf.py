"""URDF out and in: the exported files read by pinocchio and yourdfpy, the round trip, any serial URDF.

The exported URDF is checked against readers that are not ours (pinocchio's URDF parser, yourdfpy);
the loader against the DH model it came from (same dynamics to 1e-9) and, for a URDF our exporter
did not write (tilted axes, rpy origins, masses on fixed links), against pinocchio's own model of
that file.
"""

from __future__ import annotations

import copy
import tomllib
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from conftest import random_state

import uvms
from server.cli import main
from uvms.dynamics import bodies, total
from uvms.errors import ModelError
from uvms.geometry.quaternion import xi_to_pin
from uvms.integrator import integrate, state_derivative
from uvms.kinematics import body_poses
from uvms.kinematics import dh as chain
from uvms.model import Model, load_model
from uvms.urdf import toml_text


@pytest.fixture(scope="module")
def exported(tmp_path_factory, model) -> Path:
    """The reference model exported: the path of its TOML (the URDF beside it)."""
    return model.export(tmp_path_factory.mktemp("export"))


@pytest.fixture(scope="module")
def loaded(exported) -> Model:
    return load_model(exported)


def _states(model: Model, n: int, seed: int):
    rng = np.random.default_rng(seed)
    return [random_state(model, rng, speed=1.0) for _ in range(n)]


def _pin_urdf(path: Path) -> pin.Model:
    m = pin.buildModelFromUrdf(str(path), pin.JointModelFreeFlyer())
    m.gravity = pin.Motion.Zero()
    return m


def test_export_writes_the_urdf_and_the_toml(exported, model):
    assert exported.name == "reference.toml"
    raw = tomllib.loads(exported.read_text())
    assert raw["robot"] == {"urdf": "reference.urdf"}
    assert set(raw["link"]) == {b.name for b in model.bodies}
    assert raw["link"]["link2"]["added_mass"] == pytest.approx(np.diag(model.bodies[2].added_mass_cg))
    assert raw["control"] == model.params.control
    robot = ET.parse(exported.with_suffix(".urdf")).getroot()
    revolute = [j for j in robot.iter("joint") if j.get("type") == "revolute"]
    assert [j.get("name") for j in revolute] == [f"joint{i}" for i in range(1, 7)]
    limit = revolute[4].find("limit")
    assert (float(limit.get("lower")), float(limit.get("upper"))) == (model.q_min[4], model.q_max[4])
    hull = robot.find("link[@name='vehicle']/collision/geometry/box")
    assert np.array_equal([float(v) for v in hull.get("size").split()], model.params.vehicle_box)
    cylinder = robot.find("link[@name='link2']/visual/geometry/cylinder")
    assert (float(cylinder.get("length")), float(cylinder.get("radius"))) == (1.0, 0.1)


def test_pinocchio_reads_the_urdf_with_the_same_mass_matrix(exported, model, data):
    """pinocchio's URDF parser on the export: the same joints, limits and M_RB(q) as our pinocchio model."""
    theirs = _pin_urdf(exported.with_suffix(".urdf"))
    assert (theirs.nq, theirs.nv) == (13, 12)
    assert [theirs.names[i] for i in range(2, 8)] == list(model.joint_names)
    assert np.array_equal(theirs.lowerPositionLimit[7:], model.q_min)
    their_data = theirs.createData()
    for xi, *_ in _states(model, 8, seed=1):
        q = xi_to_pin(xi, np.empty(13))
        ours = pin.crba(model.pin_model, data.pin_data, q).copy()
        np.testing.assert_allclose(pin.crba(theirs, their_data, q), ours, rtol=0.0, atol=1e-9 * np.abs(ours).max())


def test_yourdfpy_reads_the_urdf_with_the_link_frames_of_the_model(exported, model, data):
    """yourdfpy's forward kinematics puts every body's link where ``body_poses`` puts F_b, F_1..F_6."""
    import yourdfpy

    robot = yourdfpy.URDF.load(str(exported.with_suffix(".urdf")))
    assert robot.actuated_joint_names == list(model.joint_names)
    for xi, *_ in _states(model, 4, seed=2):
        robot.update_cfg(xi[7:13])
        poses = body_poses(model, data, xi)
        g_0b = poses[0]
        for body, g in zip(model.bodies, poses, strict=True):
            np.testing.assert_allclose(robot.get_transform(body.name, "vehicle"), np.linalg.inv(g_0b) @ g, atol=1e-12)


def test_round_trip_gives_the_same_dynamics(model, loaded):
    """load_model(export) of the reference: M, zeta_dot and the plant's state derivative equal to 1e-9."""
    # the same joints; the DH model's rows also carry their DH parameters (its closed-form path)
    assert np.abs(loaded.chain[:, : chain.DH_ROW] - model.chain[:, : chain.DH_ROW]).max() < 1e-15
    d0, d1 = model.create_data(), loaded.create_data()
    for xi, zeta, tau, vc in _states(model, 10, seed=3):
        a0 = total.forward_dynamics(model, d0, xi, zeta, tau, vc)
        a1 = total.forward_dynamics(loaded, d1, xi, zeta, tau, vc)
        assert np.abs(a1 - a0).max() <= 1e-9 * max(1.0, np.abs(a0).max())
        M = total.mass_matrix(model, d0, xi)
        assert np.abs(total.mass_matrix(loaded, d1, xi) - M).max() <= 1e-9 * np.abs(M).max()
        # the integrator's compiled right-hand side (rigid body from the kernels, not pinocchio)
        xd0, zd0 = state_derivative(model, xi, zeta, tau, vc)
        xd1, zd1 = state_derivative(loaded, xi, zeta, tau, vc)
        assert np.abs(xd1 - xd0).max() <= 1e-9 * max(1.0, np.abs(xd0).max())
        assert np.abs(zd1 - zd0).max() <= 1e-9 * max(1.0, np.abs(zd0).max())
    xi, zeta, tau, vc = _states(model, 1, seed=4)[0]
    s0 = integrate(model, xi, zeta, tau, vc, model.dt)
    s1 = integrate(loaded, xi, zeta, tau, vc, loaded.dt)
    for u, v in zip(s0, s1, strict=True):
        np.testing.assert_allclose(v, u, rtol=0.0, atol=1e-9 * max(1.0, np.abs(u).max()))
    for name in ("dt", "duration", "gravity", "water_density"):
        assert getattr(loaded, name) == getattr(model, name)
    assert np.array_equal(loaded.xi0, model.xi0) and np.array_equal(loaded.current0, model.current0)
    assert loaded.params.control == model.params.control
    assert np.array_equal(loaded.params.vehicle_box, model.params.vehicle_box)


def test_round_trip_keeps_the_thrusters(tmp_path, reference_raw):
    raw = copy.deepcopy(reference_raw)
    raw["name"] = "with-thrusters"
    raw["thruster"] = [
        {"name": "port", "position": [0.1, 0.5, 0.0], "direction": [1.0, 0.0, 0.0], "force_range": [-40.0, 50.0]},
        {"position": [0.1, -0.5, 0.2], "direction": [0.0, 0.0, 2.0], "force_range": [-10.0, 20.0],
         "time_constant": 0.05},
    ]  # fmt: skip
    model = Model.from_table(raw, "with-thrusters")
    back = load_model(model.export(tmp_path)).thrusters
    assert back is not None and model.thrusters is not None
    assert back.names == model.thrusters.names == ("port", "thruster1")
    for name in ("positions", "directions", "u_min", "u_max", "time_constants"):
        assert np.array_equal(getattr(back, name), getattr(model.thrusters, name)), name
    assert load_model(load_model(tmp_path / "with-thrusters.toml").export(tmp_path / "again")).name == "with-thrusters"


def test_cli_exports_a_model(tmp_path, capsys):
    assert main(["model", "export", "--out", str(tmp_path / "a")]) == 0
    assert "reference.urdf" in capsys.readouterr().out
    assert main(["model", "export", str(tmp_path / "a" / "reference.toml"), "--out", str(tmp_path / "b")]) == 0
    assert (tmp_path / "a" / "reference.urdf").read_text() == (tmp_path / "b" / "reference.urdf").read_text()
    assert main(["model", "export", str(tmp_path / "missing.toml"), "--out", str(tmp_path / "c")]) == 2
    assert "file not found" in capsys.readouterr().err


# -- a URDF of its own ---------------------------------------------------------------------------


def _text(values) -> str:
    return " ".join(repr(float(v)) for v in values)


def _origin(rng: np.random.Generator) -> dict[str, str]:
    return {"xyz": _text(rng.uniform(-0.3, 0.3, 3)), "rpy": _text(rng.uniform(-2, 2, 3))}


def _inertial(link: ET.Element, rng: np.random.Generator, mass: float) -> None:
    inertial = ET.SubElement(link, "inertial")
    ET.SubElement(inertial, "origin", _origin(rng))
    ET.SubElement(inertial, "mass", value=repr(mass))
    d = (mass * rng.uniform(0.01, 0.05, 3)).tolist()
    ET.SubElement(inertial, "inertia", ixx=repr(d[0] + d[1]), iyy=repr(d[1] + d[2]), izz=repr(d[0] + d[2]),
                  ixy=repr(0.1 * d[0]), ixz=repr(-0.05 * d[1]), iyz=repr(0.02 * d[2]))  # fmt: skip


def _joint(robot, name, kind, parent, child, rng, axis=None):
    joint = ET.SubElement(robot, "joint", name=name, type=kind)
    ET.SubElement(joint, "parent", link=parent)
    ET.SubElement(joint, "child", link=child)
    ET.SubElement(joint, "origin", _origin(rng))
    if axis is not None:
        ET.SubElement(joint, "axis", xyz=_text(axis))
        ET.SubElement(joint, "limit", lower="-2.0", upper="2.5", effort="10", velocity="1")


def _hydro(rng: np.random.Generator, volume: float) -> dict:
    return {
        "volume": volume, "r_cb": rng.uniform(-0.1, 0.1, 3).tolist(), "added_mass": rng.uniform(0.5, 3.0, 6).tolist(),
        "damping_linear": rng.uniform(1, 20, 6).tolist(), "damping_quadratic": rng.uniform(1, 20, 6).tolist(),
    }  # fmt: skip


def own_urdf(directory: Path, seed: int = 0) -> Path:
    """A serial UVMS URDF unlike the export's: tilted axes, rpy origins everywhere, and per body a
    second link on a fixed joint (its mass merged), the hydrodynamics on that second link (a body
    frame that is not the joint's child) for the odd joints. Returns the model TOML."""
    rng = np.random.default_rng(seed)
    robot = ET.Element("robot", name="own")
    base = ET.SubElement(robot, "link", name="base")
    _inertial(base, rng, 50.0)
    ET.SubElement(ET.SubElement(ET.SubElement(base, "collision"), "geometry"), "box", size="0.6 0.5 0.3")
    camera = ET.SubElement(robot, "link", name="camera")  # massless, off the chain
    _joint(robot, "camera_mount", "fixed", "base", "camera", rng)
    del camera
    blocks = {"base": _hydro(rng, 0.05)}
    parent = "base"
    for i in range(1, 7):
        for name in (f"l{i}", f"l{i}_shell"):
            _inertial(ET.SubElement(robot, "link", name=name), rng, float(rng.uniform(0.5, 3.0)))
        axis = rng.normal(size=3) if i != 3 else np.array([0.0, 0.0, -1.0])
        axis /= np.linalg.norm(axis)  # URDF axes are unit vectors (pinocchio's parser does not normalise them)
        _joint(robot, f"j{i}", "continuous" if i == 6 else "revolute", parent, f"l{i}", rng, axis)
        _joint(robot, f"l{i}_shell_mount", "fixed", f"l{i}", f"l{i}_shell", rng)
        frame = f"l{i}_shell" if i % 2 else f"l{i}"
        blocks[frame] = _hydro(rng, float(rng.uniform(0.0, 0.003)))
        parent = frame if i % 2 else f"l{i}_shell"  # the next joint hangs off either link of the body
    ET.indent(robot)
    (directory / "own.urdf").write_text(ET.tostring(robot, encoding="unicode"))
    toml = directory / "own.toml"
    toml.write_text(toml_text({"robot": {"urdf": "own.urdf"}, "simulation": {"dt": 0.01}, "link": blocks}))
    return toml


def test_any_serial_urdf_gives_pinocchios_kinematics_and_rigid_body(tmp_path):
    """Chain rows and merged bodies from a URDF we did not write: the compiled kernels' poses, M_RB
    and C_RB zeta against pinocchio's own model of the same file."""
    toml = own_urdf(tmp_path)
    model = load_model(toml)
    assert [b.name for b in model.bodies] == ["base", "l1_shell", "l2", "l3_shell", "l4", "l5_shell", "l6"]
    assert model.joint_names == tuple(f"j{i}" for i in range(1, 7))
    assert np.array_equal(model.params.vehicle_box, [0.6, 0.5, 0.3])
    assert (model.q_min[5], model.q_max[5]) == (-2 * np.pi, 2 * np.pi)  # the continuous joint
    theirs = _pin_urdf(tmp_path / "own.urdf")
    their_data = theirs.createData()
    frames = [theirs.getFrameId(b.name) for b in model.bodies]
    data = model.create_data()
    R_b, p_b, axes = np.empty((7, 3, 3)), np.empty((7, 3)), np.empty((6, 6))
    M_rigid, M_added, b_rigid, b_added = np.empty((12, 12)), np.empty((12, 12)), np.empty(12), np.empty(12)
    assert (theirs.nq, theirs.nv) == (14, 12)  # pinocchio writes the continuous j6 as (cos, sin)
    for xi, zeta, _, vc in _states(model, 6, seed=5):
        q_ours = xi_to_pin(xi, np.empty(13))
        q = np.r_[q_ours[:12], np.cos(xi[12]), np.sin(xi[12])]
        pin.framesForwardKinematics(theirs, their_data, q)
        g_0b = their_data.oMf[frames[0]].homogeneous
        chain.poses(model.chain, xi[7:13].copy(), R_b, p_b, axes)
        for i, f in enumerate(frames):
            g = np.linalg.inv(g_0b) @ their_data.oMf[f].homogeneous
            np.testing.assert_allclose(R_b[i], g[0:3, 0:3], atol=1e-12)
            np.testing.assert_allclose(p_b[i], g[0:3, 3], atol=1e-12)
        M_pin = pin.crba(theirs, their_data, q).copy()
        np.testing.assert_allclose(pin.crba(model.pin_model, data.pin_data, q_ours), M_pin, atol=1e-12)
        args = (model.chain, model.body_array, model.added_mass_origin, model.env, xi, zeta, total.flow_of(vc),
                model.rigid_inertia_origin)  # fmt: skip
        bodies.bias(*args, True, M_rigid, b_rigid)
        bodies.bias(*args, False, M_added, b_added)
        np.testing.assert_allclose(M_rigid - M_added, M_pin, atol=1e-12)
        np.testing.assert_allclose(b_rigid - b_added, pin.rnea(theirs, their_data, q, zeta, np.zeros(12)), atol=1e-11)
        # and the whole right-hand side against the pinocchio path of uvms.dynamics.total
        _, zd = state_derivative(model, xi, zeta, np.zeros(12), vc)
        np.testing.assert_allclose(zd, total.forward_dynamics(model, data, xi, zeta, np.zeros(12), vc), atol=1e-9)


def test_a_urdf_model_runs_the_closed_loop(tmp_path):
    sim = uvms.Simulation(load_model(own_urdf(tmp_path, seed=1)))
    for _ in range(20):
        tel = sim.step(np.zeros(6), "vehicle")
    assert np.isfinite(tel.xi).all()


# -- errors ------------------------------------------------------------------------------------


def _edit_urdf(path: Path, edit) -> None:
    tree = ET.parse(path)
    edit(tree.getroot())
    tree.write(path)


def _joint_named(robot: ET.Element, name: str) -> ET.Element:
    return next(j for j in robot.iter("joint") if j.get("name") == name)


def _second_arm(robot: ET.Element) -> None:
    ET.SubElement(robot, "link", name="spare")
    joint = ET.SubElement(robot, "joint", name="spare_joint", type="revolute")
    ET.SubElement(joint, "parent", link="vehicle")
    ET.SubElement(joint, "child", link="spare")
    ET.SubElement(joint, "limit", lower="-1", upper="1", effort="1", velocity="1")


def _drop_joint6(robot: ET.Element) -> None:
    for j in list(robot):
        if j.tag == "joint" and j.get("name") in ("joint6", "link6_frame"):
            robot.remove(j)
        if j.tag == "link" and j.get("name") in ("link6_base", "link6"):
            robot.remove(j)


TOML_ERRORS = [
    (lambda r: r["link"].pop("link3"), ("link", "link3"), "missing hydrodynamics block [link.link3]"),
    (lambda r: r["link"]["link2"].update(added_mass=[1.0] * 5), ("link", "link2", "added_mass"), "expected 6 numbers"),
    (lambda r: r["link"]["link2"].update(added_mass=[[1.0] * 6] * 5), ("link", "link2", "added_mass"), "6 rows"),
    (
        lambda r: r["link"]["link2"].update(
            added_mass=[[float(i == 0 and j == 1) for j in range(6)] for i in range(6)]
        ),
        ("link", "link2", "added_mass"),
        "symmetric",
    ),
    (lambda r: r["link"]["link4"].pop("volume"), ("link", "link4", "volume"), "missing"),
    (lambda r: r["link"]["link4"].update(damping_linear=[-1.0] * 6), ("link", "link4", "damping_linear"), ">= 0"),
    (lambda r: r["link"]["link4"].update(dampnig=1.0), ("link", "link4"), "unknown key(s) dampnig"),
    (lambda r: r["link"].update(fin=r["link"]["link1"]), ("link", "fin"), "no link 'fin'"),
    (lambda r: r["link"].update(link1_base=r["link"]["link1"]), ("link", "link1"), "move together"),
    (lambda r: r["robot"].update(urdf="nowhere.urdf"), ("robot", "urdf"), "URDF file not found"),
    (lambda r: r.pop("robot"), ("robot",), "missing table"),
]


@pytest.mark.parametrize(("edit", "loc", "message"), TOML_ERRORS)
def test_toml_errors_name_the_link_and_field(exported, tmp_path, edit, loc, message):
    raw = tomllib.loads(exported.read_text())
    edit(raw)
    (tmp_path / "reference.urdf").write_text(exported.with_suffix(".urdf").read_text())
    (tmp_path / "m.toml").write_text(toml_text(raw))
    with pytest.raises(ModelError) as err:
        load_model(tmp_path / "m.toml")
    assert err.value.loc == loc and message in err.value.msg, str(err.value)


URDF_ERRORS = [
    (_second_arm, ("joint", "spare_joint"), "not a serial chain"),
    (lambda r: _joint_named(r, "joint3").set("type", "prismatic"), ("joint", "joint3", "type"), "prismatic"),
    (
        lambda r: _joint_named(r, "joint2").remove(_joint_named(r, "joint2").find("limit")),
        ("joint", "joint2", "limit"),
        "needs <limit",
    ),
    (lambda r: _joint_named(r, "joint2").find("axis").set("xyz", "0 0 0"), ("joint", "joint2", "axis"), "non-zero"),
    (lambda r: _joint_named(r, "joint2").find("axis").set("xyz", "0 1"), ("joint", "joint2", "axis"), "3 finite"),
    (lambda r: _joint_named(r, "joint2").find("parent").set("link", "linkX"), ("joint", "joint2", "parent"), "no link"),
    (lambda r: r.find("link[@name='link2']/inertial/mass").set("value", "-1"), ("link", "link2", "inertial"), "mass"),
]


@pytest.mark.parametrize(("edit", "loc", "message"), URDF_ERRORS)
def test_urdf_errors_name_the_joint_or_link(exported, tmp_path, edit, loc, message):
    urdf = tmp_path / "reference.urdf"
    urdf.write_text(exported.with_suffix(".urdf").read_text())
    _edit_urdf(urdf, edit)
    raw = tomllib.loads(exported.read_text())
    (tmp_path / "m.toml").write_text(toml_text(raw))
    with pytest.raises(ModelError) as err:
        load_model(tmp_path / "m.toml")
    assert err.value.loc == loc and message in err.value.msg, str(err.value)


def test_a_urdf_with_fewer_joints_loads_with_them(exported, tmp_path):
    urdf = tmp_path / "reference.urdf"
    urdf.write_text(exported.with_suffix(".urdf").read_text())
    _edit_urdf(urdf, _drop_joint6)
    raw = tomllib.loads(exported.read_text())
    raw["link"].pop("link6")
    raw["initial_state"]["joints"] = raw["initial_state"]["joints"][:5]
    raw.pop("control")  # its per-joint gains are the 6-joint arm's
    (tmp_path / "m.toml").write_text(toml_text(raw))
    model = load_model(tmp_path / "m.toml")
    assert (model.n_joints, model.nq, model.nv) == (5, 12, 11) and model.bodies[-1].name == "link5"
    with pytest.raises(ModelError) as err:  # and without revolute joints it says so
        _edit_urdf(urdf, lambda r: [j.set("type", "fixed") for j in r.iter("joint")])
        load_model(tmp_path / "m.toml")
    assert err.value.loc == ("robot", "urdf") and "revolute" in err.value.msg


def test_malformed_urdf_is_named(exported, tmp_path):
    (tmp_path / "reference.urdf").write_text("<robot><link name='a'></robot>")
    (tmp_path / "m.toml").write_text(exported.read_text())
    with pytest.raises(ModelError, match="malformed XML") as err:
        load_model(tmp_path / "m.toml")
    assert err.value.loc == ("robot", "urdf")


def test_workspace_generation_refuses_a_urdf_model_by_name(loaded):
    from uvms.errors import WorkspaceError
    from uvms.workspace.generation import DHArm

    with pytest.raises(WorkspaceError, match="no DH table"):
        DHArm.from_model(loaded)


@pytest.mark.parametrize("name", ["reference", "bluerov2-alpha5"])
def test_a_model_pickled_after_its_first_use_carries_its_urdf(name) -> None:
    """The server's copy of the model comes from its loop process with the URDF written (``Model.urdf``)."""
    import pickle

    from uvms.urdf import urdf_text

    model = load_model(None if name == "reference" else name)
    assert "urdf" not in pickle.loads(pickle.dumps(model)).__dict__  # written at first use only
    text = model.urdf
    copy_ = pickle.loads(pickle.dumps(model))
    assert copy_.__dict__["urdf"] == text == urdf_text(model)
    ET.fromstring(text.split("\n", 1)[1])  # well-formed
