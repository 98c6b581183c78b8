"""Closed loop (thesis chapter 3): SMC tracking, kinematic control, vehicle events, guarantees."""

from __future__ import annotations

import numpy as np
import pytest

import uvms
from uvms.control import redundancy
from uvms.control.config import ControlConfig
from uvms.control.redundancy import joint_limit_gradient
from uvms.control.reference import integrate_reference
from uvms.errors import CommandError, ConfigError
from uvms.geometry.quaternion import rotation_matrix, to_rpy
from uvms.trajectory import ORIENTATION_COLUMNS, POSITION_COLUMNS, WaypointTrajectory, read_waypoints

DATA = uvms.model.reference_params_path().parent


@pytest.fixture(scope="module")
def base() -> ControlConfig:
    """The thesis' loop (preset "thesis"): these tests check the printed scheme; tests/test_pilot.py the pilot's."""
    return ControlConfig.from_table({"control": {"preset": "thesis"}}, ControlConfig.reference())


def config(base, **changes):
    """The reference settings with nested changes: smc={...}, kinematic={...}, vehicle={...}, or top level."""
    out = base
    for key, value in changes.items():
        if key in ("smc", "kinematic", "vehicle"):
            out = out.replace(**{key: getattr(out, key).replace(**value)})
        else:
            out = out.replace(**{key: value})
    return out


def angle_between(R1, R2) -> float:
    return float(np.degrees(np.arccos(np.clip((np.trace(R1.T @ R2) - 1) / 2, -1, 1))))


def angle_rad(R1, R2) -> float:
    return float(np.radians(angle_between(R1, R2)))


# -- sliding mode control alone (thesis 4.2) ----------------------------------------------------


def smc_reference(xi0: np.ndarray, t: float):
    """A smooth 4.2-style reference: surge along body x while yawing, joints 1 and 2 moving.

    Returns zeta_d(t) and zeta_d_dot(t); xi_d is integrated from them.
    """
    ramp = 0.5 * (1 - np.cos(np.pi * min(t, 10.0) / 10.0))  # 0 -> 1 over 10 s
    ramp_dot = 0.5 * np.pi / 10.0 * np.sin(np.pi * t / 10.0) if t < 10.0 else 0.0
    zeta = np.zeros(12)
    zeta_dot = np.zeros(12)
    zeta[0], zeta_dot[0] = 0.3 * ramp, 0.3 * ramp_dot
    zeta[5], zeta_dot[5] = 0.05 * ramp, 0.05 * ramp_dot
    zeta[6], zeta_dot[6] = 0.15 * np.cos(0.5 * t), -0.075 * np.sin(0.5 * t)
    zeta[7], zeta_dot[7] = 0.08 * np.sin(0.4 * t), 0.032 * np.cos(0.4 * t)
    return zeta, zeta_dot


def offset_reference(xi0: np.ndarray) -> np.ndarray:
    """The reference starts away from the plant: 0.2 m, 6 deg of yaw, 0.1 rad on two joints."""
    xi_d = xi0.copy()
    xi_d[0:3] += [0.12, -0.1, 0.12]
    xi_d[3:7] = [np.cos(np.radians(3)), 0.0, 0.0, np.sin(np.radians(3))]
    xi_d[8] += 0.1
    xi_d[11] -= 0.1
    return xi_d


def run_smc(model, cfg, duration):
    sim = uvms.Simulation(model, cfg)
    xi_d = offset_reference(model.xi0)
    dt = cfg.dt
    errors = []
    for k in range(round(duration / dt)):
        t = k * dt
        zeta_d, zeta_d_dot = smc_reference(model.xi0, t)
        tel = sim.track(xi_d, zeta_d, zeta_d_dot)
        # the reference moves on exactly (fine substeps of its own kinematics)
        for j in range(10):
            z, _ = smc_reference(model.xi0, t + (j + 0.5) * dt / 10)
            xi_d = integrate_reference(xi_d, z, dt / 10)
        R, R_d = rotation_matrix(tel.xi[3:7]), rotation_matrix(xi_d[3:7])
        errors.append(
            (
                t + dt,
                np.linalg.norm(tel.xi[0:3] - xi_d[0:3]),
                angle_between(R, R_d),
                np.abs(tel.xi[7:] - xi_d[7:]).max(),
                np.abs(tel.tau).max(),
            )
        )
    return np.array(errors), sim


def test_smc_tracks_configuration_trajectory_in_current_with_wrong_estimates(model, base):
    cfg = config(base, current=np.array([0.4, 0.1, 0.0]), smc={"tau_limit": None})
    assert cfg.smc.estimate_scale.model_dump() == {"M": 0.9, "C": 1.2, "D": 1.3, "N": 0.75, "Xi": 0.0}
    err, sim = run_smc(model, cfg, 30.0)
    t, pos, ang, joint = err[:, 0], err[:, 1], err[:, 2], err[:, 3]
    # shrinking from the initial offset, then bounded: a small stationary offset against the
    # current remains, as in the thesis' Fig. 4.13 (Xi^ = 0 leaves the current's drag to feedback)
    late, middle = t > 25.0, (t > 15.0) & (t < 20.0)
    assert pos[late].max() < 0.5 * pos[0] and ang[late].max() < 0.5 * ang[0] and joint[late].max() < 0.5 * joint[0]
    assert pos[late].max() < 0.1 and ang[late].max() < 1.0 and joint[late].max() < 0.02
    assert pos[late].max() <= pos[middle].max() and ang[late].max() <= ang[middle].max()
    # the vehicle travelled along the reference (several metres), so tracking is not trivial
    assert np.linalg.norm(sim.telemetry.xi[0:3] - model.xi0[0:3]) > 2.0


def test_smc_stays_in_the_boundary_layer_without_chattering(model, base):
    cfg = config(base, current=np.array([0.4, 0.1, 0.0]), smc={"tau_limit": None})
    sim = uvms.Simulation(model, cfg)
    from uvms.control import smc

    xi_d = model.xi0.copy()
    worst = 0.0
    for k in range(round(12.0 / cfg.dt)):
        t = k * cfg.dt
        zeta_d, zeta_d_dot = smc_reference(model.xi0, t)
        st = sim.state()
        out = smc.control(model, model.create_data(), cfg.smc, st.xi, st.zeta, xi_d, zeta_d, zeta_d_dot, sim.current)
        sim.track(xi_d, zeta_d, zeta_d_dot)
        xi_d = integrate_reference(xi_d, zeta_d, cfg.dt)
        if t > 3.0:
            worst = max(worst, float(np.abs(out.s / cfg.smc.boundary_layer).max()))
    assert worst < 1.0  # sat(s / epsilon) never switches: no chattering


def test_smc_with_exact_model_and_no_current_converges_to_zero_error(model, base):
    exact = {"M": 1.0, "C": 1.0, "D": 1.0, "N": 1.0, "Xi": 1.0}
    cfg = config(base, current=np.zeros(3), smc={"tau_limit": None, "estimate_scale": exact})
    err, _ = run_smc(model, cfg, 50.0)
    late = err[:, 0] > 48.0
    assert err[late, 1].max() < 1e-3  # m, from 0.2 m
    assert err[late, 2].max() < 0.05  # deg, from 6 deg
    assert err[late, 3].max() < 1e-3  # rad, from 0.1 rad


# -- kinematic control ----------------------------------------------------------------------------


def kinematic_sim(model, base, **kin):
    return uvms.Simulation(
        model, config(base, kinematic_only=True, kinematic=kin) if kin else config(base, kinematic_only=True)
    )


def test_end_effector_follows_the_commanded_twist(model, base):
    sim = kinematic_sim(model, base)
    twist = np.array([0.03, -0.02, 0.015, 0.0, 0.0, 0.05])
    prev = sim.telemetry.ee_pose
    worst = 0.0
    for _ in range(250):
        tel = sim.step(twist, "world")
        v = (tel.ee_pose[0:3, 3] - prev[0:3, 3]) / sim.config.dt
        worst = max(worst, float(np.linalg.norm(v - twist[0:3])))
        prev = tel.ee_pose
    assert worst < 1e-3  # m/s
    assert tel.linear_mode == "still"
    # the weighted inverse leaves the vehicle a ~1/k_i share of the motion only
    assert np.linalg.norm(tel.xi[0:3] - model.xi0[0:3]) < 1e-3


@pytest.mark.parametrize("frame", ["tool", "vehicle", "world"])
def test_twist_frames(model, base, frame):
    sim = kinematic_sim(model, base)
    cmd = np.array([0.02, 0.01, -0.01, 0.02, -0.03, 0.01])
    g0 = sim.telemetry.ee_pose
    tel = sim.step(cmd, frame)
    R_0e, R_0b = g0[0:3, 0:3], rotation_matrix(model.xi0[3:7])
    R = {"tool": R_0e, "vehicle": R_0b, "world": np.eye(3)}[frame]
    v_world = (tel.ee_pose[0:3, 3] - g0[0:3, 3]) / sim.config.dt
    assert np.abs(v_world - R @ cmd[0:3]).max() < 2e-4
    assert np.abs(tel.command - np.concatenate([R_0e.T @ R @ cmd[0:3], R_0e.T @ R @ cmd[3:6]])).max() < 1e-12


def test_vehicle_holds_still_while_the_end_effector_works_inside_ws(model, base):
    """Full loop in the 0.4/0.1 current: settle, then a 20 s manoeuvre inside W_s."""
    sim = uvms.Simulation(model, config(base, current=np.array([0.4, 0.1, 0.0])))
    for _ in range(round(10.0 / sim.config.dt)):
        tel = sim.step(np.zeros(6))
    settled = tel.xi[0:3].copy()
    travel = 0.0
    for k in range(round(20.0 / sim.config.dt)):
        t = k * sim.config.dt
        w = 2 * np.pi / 10.0
        twist = np.array([0.0, 0.06 * np.cos(w * t), 0.04 * np.sin(w * t), 0.0, 0.0, 0.0])
        tel = sim.step(twist, "vehicle")
        assert tel.inside_ws
        travel = max(travel, float(np.linalg.norm(tel.xi[0:3] - settled)))
    assert travel < 0.01
    assert np.linalg.norm(tel.zeta[0:3]) < 1e-2


def test_leaving_ws_makes_the_vehicle_follow_then_return_to_wi(model, base):
    sim = kinematic_sim(model, base)
    modes = []
    for _ in range(round(5.0 / sim.config.dt)):
        tel = sim.step([0.2, 0.0, 0.0, 0.0, 0.0, 0.0], "vehicle")
        modes.append(tel.linear_mode)
    assert ("following" in modes and not tel.inside_ws) or tel.linear_mode == "following"
    x_follow = tel.xi[0]
    assert x_follow > 0.3  # the vehicle moved with the end effector
    for _ in range(round(30.0 / sim.config.dt)):
        tel = sim.step(np.zeros(6))
        modes.append(tel.linear_mode)
    assert "returning" in modes
    assert tel.in_wi and tel.linear_mode == "still"
    assert np.linalg.norm(tel.zeta_d[0:3]) < 1e-3


def test_psi_beyond_psi_s_yaws_the_vehicle_about_the_end_effector(model, base):
    sim = kinematic_sim(model, base)
    psi_s = np.radians(sim.config.vehicle.psi_s_deg)
    psi_i = np.radians(sim.config.vehicle.psi_i_deg)
    seen_returning = False
    for _ in range(round(6.0 / sim.config.dt)):
        tel = sim.step([0.0, 0.0, 0.0, 0.0, 0.0, 0.2], "vehicle")  # yaw the tool about z_b
        seen_returning |= tel.angular_mode == "returning"
        # the vehicle keeps psi_be near Psi_s, overshooting by the lag of its reference model
        assert abs(tel.psi_be) < psi_s + 0.2 * sim.config.vehicle.reference_filter_time_constants[5] + 0.05
    assert seen_returning
    p_ee = tel.ee_pose[0:3, 3].copy()
    yaw0 = to_rpy(rotation_matrix(tel.xi[3:7]))[2]
    for _ in range(round(60.0 / sim.config.dt)):
        tel = sim.step(np.zeros(6))
    assert abs(tel.psi_be) < psi_i
    assert abs(to_rpy(rotation_matrix(tel.xi[3:7]))[2] - yaw0) > np.radians(20)  # the vehicle yawed
    assert np.linalg.norm(tel.ee_pose[0:3, 3] - p_ee) < 1e-3  # ... about the end effector


def test_joint_limits_are_never_crossed_and_motion_shifts_elsewhere(model, base):
    sim = kinematic_sim(model, base)
    roll = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.5])  # roll the tool until joint 6 (+-2 pi) runs out
    stopped = 0
    R_first = None
    for _ in range(round(16.0 / sim.config.dt)):
        tel = sim.step(roll, "tool")
        for xi in (tel.xi, tel.xi_d):
            assert np.all(xi[7:] >= model.q_min) and np.all(xi[7:] <= model.q_max)
        if tel.xi_d[12] >= model.q_max[5] - sim.config.kinematic.joint_margin - 1e-9:
            stopped += 1
            # joint 6 is held at its margin while the vehicle and the other joints keep the tool rolling
            assert tel.W_diag[11] > 1000.0 and tel.zeta_d[11] <= 1e-9
            assert np.linalg.norm(tel.zeta_d[0:6]) > 0.1
            if R_first is None:
                R_first, t_first = tel.ee_pose_reference[0:3, 0:3], tel.t
    assert stopped > 100
    turned = angle_rad(R_first, tel.ee_pose_reference[0:3, 0:3])
    assert turned / (tel.t - t_first) > 0.25  # rad/s of the commanded 0.5 continue without joint 6


def test_joint_limit_gradient_matches_chan_dubey_cost():
    q_min, q_max = np.full(6, -1.0), np.full(6, 2.0)
    q = np.array([-0.9, -0.2, 0.5, 1.1, 1.9, 0.0])
    H = lambda x: np.sum((q_max - q_min) ** 2 / (4 * (q_max - x) * (x - q_min)))  # noqa: E731
    fd = np.array([(H(q + h) - H(q - h)) / 2e-7 for h in np.eye(6) * 1e-7])
    assert np.allclose(joint_limit_gradient(q, q_min, q_max), fd, rtol=1e-5)
    assert joint_limit_gradient(np.full(6, 0.5), q_min, q_max) == pytest.approx(np.zeros(6))


# -- guarantees and errors ------------------------------------------------------------------------


def test_bad_commands_raise_and_leave_the_state_untouched(model, base):
    sim = kinematic_sim(model, base)
    sim.step([0.01, 0, 0, 0, 0, 0])
    before = sim.state()
    for bad, frame, match in [
        ([np.nan, 0, 0, 0, 0, 0], "tool", "finite"),
        ([0, 0, np.inf, 0, 0, 0], "tool", "finite"),
        ([0, 0, 0], "tool", "shape"),
        ("fast", "tool", "6 numbers"),
        ([0] * 6, "base", "frame"),
    ]:
        with pytest.raises(CommandError, match=match):
            sim.step(bad, frame)
    after = sim.state()
    assert after.t == before.t and np.array_equal(after.xi_d, before.xi_d)


def test_fast_commands_are_clipped_and_flagged(model, base):
    sim = kinematic_sim(model, base)
    tel = sim.step([10.0, 0, 0, 0, 0, 5.0], "tool")
    assert tel.command_clipped
    assert np.linalg.norm(tel.command[0:3]) == pytest.approx(sim.config.kinematic.max_ee_speed)
    assert np.linalg.norm(tel.command[3:6]) == pytest.approx(sim.config.kinematic.max_ee_rate)


def test_vehicle_reference_stays_inside_its_limits(model, base):
    sim = kinematic_sim(model, base)
    limit = sim.config.vehicle.velocity_limit
    rng = np.random.default_rng(3)
    for _ in range(1500):
        tel = sim.step(rng.uniform(-1, 1, 6), "world")
        assert np.all(np.abs(tel.zeta_d[0:6]) <= limit + 1e-9)


def test_runs_are_deterministic(model, base):
    cmds = np.random.default_rng(8).uniform(-0.1, 0.1, (300, 6))
    finals = []
    for _ in range(2):
        sim = uvms.Simulation(model, base)
        for c in cmds:
            tel = sim.step(c, "vehicle")
        finals.append(np.concatenate([tel.xi, tel.zeta, tel.tau]))
    assert np.array_equal(finals[0], finals[1])


def test_state_restore_replays_bit_for_bit(model, base):
    sim = uvms.Simulation(model, base)
    for _ in range(50):
        sim.step([0.05, 0, 0, 0, 0, 0.02])
    snap = sim.state()
    a = [sim.step([0.0, 0.05, 0, 0, 0, 0]).xi for _ in range(50)]
    sim.restore(snap)
    b = [sim.step([0.0, 0.05, 0, 0, 0, 0]).xi for _ in range(50)]
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))


def test_current_setter_validates(model, base):
    sim = uvms.Simulation(model, base)
    sim.current = [0.1, 0.2, 0.0]
    assert np.array_equal(sim.current, [0.1, 0.2, 0.0])
    with pytest.raises(CommandError, match="current"):
        sim.current = [0.1, np.nan, 0.0]


def test_config_from_toml_and_errors(tmp_path):
    good = tmp_path / "c.toml"
    good.write_text("[control.smc]\nlambda = 3.0\ntau_limit = 0\n[control.kinematic]\nfilter_zeta_d = true\n")
    cfg = ControlConfig.load(good)
    assert cfg.smc.lam == 3.0 and cfg.smc.tau_limit is None and cfg.kinematic.filter_zeta_d
    for text, fragment in [
        ("[control.smc]\nlamda = 3.0\n", "unknown key(s) lamda"),
        (
            "[control.smc]\nKd = [1, 2]\n",
            "control.smc.Kd: expected 12 numbers (6 for the vehicle and one for each of the model's 6 joints), got 2",
        ),
        ("[control.vehicle_events]\npsi_i_deg = 60.0\n", "expected psi_i_deg < psi_s_deg"),
        ("[control.kinematic]\nfilter_zeta_d = 1\n", "control.kinematic.filter_zeta_d: expected true or false"),
        ("[control.smc.estimate_scale]\nM = -1\n", "control.smc.estimate_scale.M: expected a number >= 0.0"),
    ]:
        bad = tmp_path / "bad.toml"
        bad.write_text(text)
        with pytest.raises(ConfigError) as err:
            ControlConfig.load(bad)
        assert fragment in str(err.value)


def test_defaults_are_the_reference_file_and_stay_validated():
    assert ControlConfig() == ControlConfig.reference()
    cfg = ControlConfig()
    assert isinstance(cfg.smc.Kd, np.ndarray) and cfg.smc.Kd.dtype == float  # numpy once, at validation
    assert np.all(
        np.isinf(cfg.replace(vehicle=cfg.vehicle.replace(acceleration_limit=[0.0] * 6)).vehicle.acceleration_limit)
    )
    with pytest.raises(ConfigError, match=r"max_ee_speed: expected a number > 0\.0"):
        cfg.kinematic.replace(max_ee_speed=0.0)
    with pytest.raises(ValueError, match="frozen"):
        cfg.smc.lam = 1.0  # type: ignore[misc]


# -- the total system (thesis 4.3) ----------------------------------------------------------------


@pytest.mark.slow
def test_total_system_tracks_the_thesis_waypoints_within_its_bounds(model, base):
    cfg = config(base, smc={"tau_limit": None}, kinematic={"max_ee_speed": 3.0, "max_ee_rate": 1.0})
    sim = uvms.Simulation(model, cfg)
    P = read_waypoints(DATA / "ee_waypoints_position.csv", POSITION_COLUMNS)
    Theta = read_waypoints(DATA / "ee_waypoints_orientation.csv", ORIENTATION_COLUMNS)
    traj = WaypointTrajectory.from_waypoints(P, Theta, 40.0, sim.telemetry.ee_pose)
    pos, ang, moved = [], [], []
    for k in range(round(40.0 / cfg.dt)):
        tel = sim.step(traj.twist((k + 0.5) * cfg.dt), "tool")
        g = traj.pose(tel.t)
        pos.append(np.linalg.norm(tel.ee_pose[0:3, 3] - g[0:3, 3]))
        ang.append(angle_between(tel.ee_pose[0:3, 0:3], g[0:3, 0:3]))
        moved.append(tel.linear_mode != "still")
    print(f"thesis 4.3 waypoints: position error max {max(pos):.4f} m, orientation error max {max(ang):.3f} deg")
    assert max(pos) < 0.10
    assert max(ang) < 2.0
    assert any(moved) and not all(moved)  # the vehicle moved only part of the time


def test_estop_zeroes_the_command_and_holds_the_vehicle(model, base):
    sim = kinematic_sim(model, base)
    for _ in range(round(4.0 / sim.config.dt)):
        tel = sim.step([0.2, 0.0, 0.0, 0.0, 0.0, 0.0], "vehicle")
    assert tel.linear_mode == "following"
    sim.estop = True
    for _ in range(round(8.0 / sim.config.dt)):
        tel = sim.step([0.2, 0.0, 0.0, 0.0, 0.0, 0.0], "vehicle")
        assert np.array_equal(tel.command, np.zeros(6))
    assert tel.linear_reason.startswith("e-stop")
    assert np.abs(tel.zeta_d).max() < 1e-3  # everything comes to rest
    sim.estop = False
    assert sim.step([0.0, 0.01, 0, 0, 0, 0], "vehicle").command[1] != 0.0


def test_reconfigure_takes_effect_on_the_next_step(model, base):
    sim = kinematic_sim(model, base)
    sim.reconfigure(config(base, kinematic_only=True, kinematic={"max_ee_speed": 0.01}))
    tel = sim.step([0.1, 0, 0, 0, 0, 0])
    assert tel.command_clipped and np.linalg.norm(tel.command[0:3]) == pytest.approx(0.01)
    sim.reconfigure(config(base, kinematic_only=True, vehicle={"wi_radius": 0.2}))
    assert sim.workspace.wi_radius == 0.2


def test_the_cholesky_threshold_is_the_smallest_eigenvalues():
    """``redundancy.spd_at_least`` (the loop's fast test before any eigenvalue) says what eigvalsh says."""
    rng = np.random.default_rng(11)
    for k in (2, 6):
        for _ in range(300):
            A = rng.normal(size=(k, k + 3))
            A = A @ A.T * rng.uniform(1e-4, 10.0)
            lam = np.linalg.eigvalsh(A)[0]
            for t in (lam * (1 - 1e-9), lam * (1 + 1e-9), 0.5 * lam, 2.0 * lam, -1.0):
                assert redundancy.spd_at_least(A, t) == (lam > t), (k, lam, t)


def test_the_weighted_inverse_is_the_damped_formula():
    """``redundancy.weighted_pinv`` (Cholesky, compiled) against eq. 3.36 with numpy's solver, damped or not.

    J^+ = W^-1 J^T (J W^-1 J^T + mu^2 I)^-1, mu^2 = (1 - sigma_min^2 / sigma_0^2) mu_max^2 below
    sigma_0 (sigma_min^2 the smallest eigenvalue of J W^-1 J^T), 0 above it.
    """
    rng = np.random.default_rng(5)
    sigma_0, mu_max = 0.3, 0.05
    for case in range(200):
        J = rng.normal(size=(6, 12))
        if case % 2:  # near a singularity of the whole J: the damped branch
            U, s, Vt = np.linalg.svd(J, full_matrices=False)
            s[-1] = rng.uniform(0.0, 0.2)
            J = U @ np.diag(s) @ Vt
        w = rng.uniform(0.05, 20.0, size=12)
        A = J @ np.diag(1.0 / w) @ J.T
        lam = np.linalg.eigvalsh(A)[0]
        mu2 = (1.0 - max(lam, 0.0) / sigma_0**2) * mu_max**2 if lam < sigma_0**2 else 0.0
        expected = np.diag(1.0 / w) @ J.T @ np.linalg.inv(A + mu2 * np.eye(6))
        J_pinv, mu2_got = redundancy.weighted_pinv(J, w, sigma_0, mu_max)
        assert mu2_got == pytest.approx(mu2, rel=1e-9, abs=1e-15)
        np.testing.assert_allclose(J_pinv, expected, rtol=0, atol=1e-9 * np.abs(expected).max())
