"""The pilot-grade closed loop (issue 10): flown as a pilot would, across the whole command envelope.

Default settings (those of the server and the console), the thesis' wrong estimates (0.9 M,
1.2 C, 1.3 D, 0.75 N, Xi^ = 0) in the 0.4/0.1 m/s current, |tau_i| <= 4000.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import uvms
import uvms.geometry.quaternion
from uvms import kinematics
from uvms.control import governor, reference, smc, vehicle, watchdog
from uvms.control.command import FRAMES
from uvms.control.config import THESIS, ControlConfig
from uvms.dynamics import total
from uvms.simulation import hard_stop_impulse

MAX_ERROR = 0.10  # m, commanded vs measured, at every instant
BACK_IN = 20.0  # s after the release


@pytest.fixture(scope="module")
def model():
    return uvms.load_model()


@pytest.fixture(scope="module")
def pilot(model) -> ControlConfig:
    cfg = ControlConfig.of_model(model)
    assert cfg.smc.tau_limit == 4000.0 and cfg.smc.estimate_scale.model_dump() == {
        "M": 0.9,
        "C": 1.2,
        "D": 1.3,
        "N": 0.75,
        "Xi": 0.0,
    }
    return cfg


@pytest.fixture(scope="module")
def thesis(model) -> ControlConfig:
    return ControlConfig.from_table({"control": {"preset": "thesis"}}, ControlConfig.of_model(model))


def error(tel) -> float:
    return float(np.linalg.norm(tel.ee_pose_desired[0:3, 3] - tel.ee_pose[0:3, 3]))


def measured_inside_ws(sim, tel) -> bool:
    g_0b = np.eye(4)
    g_0b[0:3, 0:3] = uvms.geometry.quaternion.rotation_matrix(tel.xi[3:7])
    g_0b[0:3, 3] = tel.xi[0:3]
    p_be = np.linalg.solve(g_0b, tel.ee_pose[:, 3])[0:3]
    return sim.workspace.contains(p_be)


def fly(sim, segments, release=BACK_IN):
    """Fly (twist, frame, seconds) segments then release; check the envelope's bounds at every period."""
    dt = sim.config.dt
    m = sim.model
    worst = 0.0
    for twist, frame, seconds in segments:
        for _ in range(round(seconds / dt)):
            tel = sim.step(twist, frame)
            worst = max(worst, error(tel))
            assert np.all(np.isfinite(tel.xi)) and np.all(np.isfinite(tel.zeta))
            assert np.all(tel.xi[7:13] >= m.q_min - 1e-9) and np.all(tel.xi[7:13] <= m.q_max + 1e-9)
            assert tel.hold_reason == "", tel.hold_reason
            assert worst <= MAX_ERROR, f"t = {tel.t:.2f} s: {worst:.3f} m"
    back = None
    for k in range(round(release / dt)):
        tel = sim.step()
        worst = max(worst, error(tel))
        assert worst <= MAX_ERROR, f"t = {tel.t:.2f} s after release: {worst:.3f} m"
        inside = measured_inside_ws(sim, tel)
        if back is None and inside:
            back = (k + 1) * dt
        elif not inside:
            back = None
    return worst, back, tel


twists = st.tuples(
    st.lists(st.floats(-1.0, 1.0, allow_nan=False), min_size=3, max_size=3),
    st.lists(st.floats(-1.0, 1.0, allow_nan=False), min_size=3, max_size=3),
    st.floats(0.0, 1.3),  # stick deflection, past 100 %: the loop clips
    st.floats(0.0, 1.3),
    st.sampled_from(FRAMES),
    st.floats(0.3, 5.0),
)


def as_segment(cfg, v, w, gain_v, gain_w, frame, seconds):
    kc = cfg.kinematic
    v, w = np.array(v), np.array(w)
    v = v / max(np.linalg.norm(v), 1e-9) * gain_v * kc.max_ee_speed
    w = w / max(np.linalg.norm(w), 1e-9) * gain_w * kc.max_ee_rate
    return np.concatenate([v, w]).tolist(), frame, seconds


@settings(max_examples=8, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(twists, min_size=1, max_size=4))
def test_any_pilot_sequence_stays_within_10_cm_and_is_brought_back(model, pilot, segments):
    sim = uvms.Simulation(model, pilot)
    _, back, tel = fly(sim, [as_segment(pilot, *s) for s in segments])
    assert back is not None, "the end effector is not back inside W_s 20 s after the release"
    assert measured_inside_ws(sim, tel)


@pytest.mark.parametrize(
    "segments",
    [
        [([0, 0, 0, 0, 0, 0.3], "world", 6.0)],
        [([0, 0, 0, 0, 0, -0.5], "vehicle", 6.0)],  # the yaw stick at 100 %
        [([0.5, 0, 0, 0, 0, 0], "vehicle", 8.0), ([0] * 6, "world", 3.0), ([0, 0, 0, 0, 0, 0.5], "vehicle", 6.0)],
        [([s * 0.5 if i == k else 0.0 for i in range(6)], "world", 4.0) for k in range(3) for s in (1, -1)],
        [([-0.5, 0, 0, 0, 0, 0], "vehicle", 15.0)],  # backing into the vehicle, the arm folds
        [([0, 0, 0.5, 0, 0, 0], "tool", 6.0), ([0, 0, -0.5, 0, 0, 0], "world", 4.0)],  # past the arm's reach
    ],
    ids=["yaw-0.3", "yaw-0.5", "forward-release-yaw", "box", "back-15s", "reach"],
)
def test_the_issues_manoeuvres(model, pilot, segments):
    sim = uvms.Simulation(model, pilot)
    _, back, _ = fly(sim, segments)
    assert back is not None


def test_standing_error_settles_below_1_cm_within_10_s(model, pilot, thesis):
    sim = uvms.Simulation(model, pilot)
    errors = [error(sim.step()) for _ in range(round(12.0 / pilot.dt))]
    assert max(errors[round(10.0 / pilot.dt) :]) < 0.01
    # the thesis' law, kept as the preset, leaves the current's offset (5.5 cm in section 4.2)
    sim = uvms.Simulation(model, thesis)
    errors = [error(sim.step()) for _ in range(round(12.0 / pilot.dt))]
    assert min(errors[round(10.0 / pilot.dt) :]) > 0.04


def test_algorithm_1_returns_an_idle_end_effector_outside_ws(model, pilot):
    ws = uvms.workspace.shipped_workspace()
    cfg = pilot.vehicle
    g_be = np.eye(4)
    g_be[0:3, 3] = ws.center + np.array([0.9, 0.0, 0.0])  # well outside W_s
    assert not ws.contains(g_be[0:3, 3])
    idle = np.zeros(6)
    fix = vehicle.command(vehicle.EventState(), cfg, ws, g_be, idle, np.zeros(3), 0.008)
    as_printed = cfg.replace(return_when_idle=False)
    printed = vehicle.command(vehicle.EventState(), as_printed, ws, g_be, idle, np.zeros(3), 0.008)
    assert (fix.linear_mode, printed.linear_mode) == ("returning", "following")
    away = np.array([0.0, 0.0, 0.3, 0.0, 0.0, 0.0])  # tool z points forward at rest: away from O_s
    R_be = kinematics.ee_pose_in_vehicle(model, model.xi0)[0:3, 0:3]
    g_be[0:3, 0:3] = R_be
    moving = vehicle.command(vehicle.EventState(), cfg, ws, g_be, away, np.zeros(3), 0.008)
    assert moving.linear_mode == "following"


def test_algorithm_1_anticipates_a_fast_exit_from_ws(model, pilot):
    """Inside W_s, an end effector moving away from O_s is followed once it is closer to the boundary
    than the gap v^2 / (2 a) a vehicle starting now at ``anticipation`` = a would let it open."""
    ws = uvms.workspace.shipped_workspace()
    R_be = kinematics.ee_pose_in_vehicle(model, model.xi0)[0:3, 0:3]
    g_be = np.eye(4)
    g_be[0:3, 0:3] = R_be
    u = np.array([1.0, 0.0, 0.0])  # forward in F_b, away from O_s from a point ahead of it
    g_be[0:3, 3] = ws.center + 0.3 * u  # outside W_i, inside W_s
    assert ws.contains(g_be[0:3, 3]) and ws.wi_radius < 0.3
    d = ws.distance_to_boundary(g_be[0:3, 3])
    a = 0.2
    cfg = pilot.vehicle.replace(anticipation=a)

    def mode(speed, c=cfg, direction=u):
        V = np.concatenate([R_be.T @ (speed * direction), np.zeros(3)])  # the tool frame
        return vehicle.command(vehicle.EventState(), c, ws, g_be, V, np.zeros(3), 0.008).linear_mode

    v_edge = np.sqrt(2.0 * a * d)
    assert mode(1.1 * v_edge) == "following"
    assert mode(0.9 * v_edge) == "still"
    assert mode(1.1 * v_edge, direction=-u) == "still"  # towards O_s: nothing to anticipate
    assert mode(1.1 * v_edge, c=pilot.vehicle.replace(anticipation=0.0)) == "still"  # the thesis


def test_infeasible_commands_are_scaled_down_said_and_integrated_honestly(model, pilot):
    sim = uvms.Simulation(model, pilot)
    limited = False
    for _ in range(round(6.0 / pilot.dt)):
        before = sim.telemetry.ee_pose_desired
        tel = sim.step([0, 0, 0, 0, 0, 0.5], "vehicle")
        # the commanded pose moves with the twist that was resolved, not with the one asked for
        pq = np.concatenate([before[0:3, 3], uvms.geometry.quaternion.from_rotation(before[0:3, 0:3])])
        out = np.empty(7)
        reference.se3_step(pq, tel.command, pilot.dt, out)
        assert np.allclose(out[0:3], tel.ee_pose_desired[0:3, 3], atol=1e-9)
        limited |= bool(tel.command_limit)
    assert limited and "psi" in governor.reasons(governor.PSI)


def test_estop_stops_a_thrashing_uvms_within_5_s(model, pilot):
    rng = np.random.default_rng(7)
    for _ in range(3):
        sim = uvms.Simulation(model, pilot)
        for _ in range(round(3.0 / pilot.dt)):
            sim.step([0.5, 0.0, 0.0, 0.0, 0.0, 0.5], "vehicle")
        state = sim.state()
        state.zeta = np.concatenate([rng.uniform(-1.5, 1.5, 3), rng.uniform(-0.3, 0.3, 3), rng.uniform(-8, 8, 6)])
        sim.restore(state)
        sim.estop = True
        for _ in range(round(5.0 / pilot.dt)):
            tel = sim.step([0.5, 0.0, 0.0, 0.0, 0.0, 0.5], "world")  # ignored
        assert np.abs(tel.zeta[6:12]).max() < 0.05
        assert np.linalg.norm(tel.zeta[0:3]) < 0.05
        assert tel.hold_reason == "e-stop" and error(tel) < 1e-9
        sim.estop = False
        tel = sim.step()
        assert tel.hold_reason == ""


def test_watchdog_holds_on_non_physical_rates_and_a_new_command_resumes(model, pilot):
    sim = uvms.Simulation(model, pilot)
    sim.step()
    state = sim.state()
    state.zeta[0] = 5.0  # surge: finite, and no pilot command can produce it
    sim.restore(state)
    tel = sim.step([0.1, 0, 0, 0, 0, 0], "world")
    assert tel.hold_reason.startswith("watchdog: vehicle speed")
    for _ in range(round(20.0 / pilot.dt)):  # 5 m/s of a 10 t vehicle on 4000 N takes a while
        tel = sim.step()
    assert tel.hold_reason.startswith("watchdog")  # held, and it says why
    assert np.linalg.norm(tel.zeta[0:3]) < 0.02
    tel = sim.step([0.05, 0, 0, 0, 0, 0], "world")
    assert tel.hold_reason == ""
    # a current no thruster can hold against: the tracking error trips it, reset clears it
    sim = uvms.Simulation(model, pilot)
    sim.current = [3.0, 0.0, 0.0]
    reasons = {sim.step().hold_reason for _ in range(round(20.0 / pilot.dt))}
    assert any(r.startswith("watchdog: end-effector tracking error") for r in reasons)
    assert sim.reset().hold_reason == ""


def test_watchdog_check_names_the_first_bound_past():
    limits = watchdog.bounds(ControlConfig().watchdog)
    g = np.eye(4)
    xi = np.zeros(13)
    zeta = np.zeros(12)
    assert watchdog.check(limits, np.zeros(3), g, xi, xi, zeta) == ""
    assert watchdog.check(limits, np.array([0.3, 0, 0]), g, xi, xi, zeta).startswith("watchdog: end-effector")
    zeta[0] = np.nan
    assert "vehicle speed nan" in watchdog.check(limits, np.zeros(3), g, xi, xi, zeta)
    assert np.all(np.isinf(watchdog.bounds(ControlConfig().watchdog.replace(max_ee_error=0.0))[0:1]))


def test_hard_stop_keeps_the_momentum_of_everything_else(model):
    rng = np.random.default_rng(3)
    xi = model.xi0.copy()
    M = total.mass_matrix(model, model.create_data(), xi)
    zeta = rng.normal(size=12)
    stopped = zeta.copy()
    stopped[[8, 11]] = 0.0  # joints 3 and 6 hit their stops
    after = hard_stop_impulse(M, zeta, stopped)
    assert np.allclose(after[[8, 11]], 0.0)
    p_before, p_after = M @ zeta, M @ after
    others = [i for i in range(12) if i not in (8, 11)]
    assert np.allclose(p_after[others], p_before[others], atol=1e-9)  # the impulse acts on the stopped joints only
    assert after @ M @ after < zeta @ M @ zeta  # inelastic: energy is lost, never gained


def test_integral_action_does_not_wind_up_into_saturation():
    z = np.zeros(12)
    Ki = np.full(12, 2.0)
    bound = np.full(12, 0.3)
    tau_raw = np.zeros(12)
    tau_raw[0], tau_raw[1] = 5000.0, -5000.0
    z_dot = np.ones(12)
    for _ in range(1000):
        smc._integrate_error(z, z_dot, tau_raw, 4000.0, Ki, bound, 0.008)
    assert z[0] == 0.0  # saturated upwards: no further integration upwards
    assert np.allclose(Ki[2:] * z[2:], 0.3)  # clamped
    assert z[1] > 0.0  # saturated downwards, integrating upwards is allowed


def test_leash_bounds_the_vehicle_reference(model):
    xi = model.xi0.copy()
    xi_d = xi.copy()
    xi_d[0:3] += [0.5, 0.0, 0.0]
    yaw = 0.3
    xi_d[3:7] = [np.cos(yaw / 2), 0, 0, np.sin(yaw / 2)]
    assert reference.leash(xi_d, xi, 0.1, 0.05)
    assert np.isclose(np.linalg.norm(xi_d[0:3] - xi[0:3]), 0.1)
    assert np.isclose(2 * np.arccos(abs(xi_d[3])), 0.05)
    assert not reference.leash(xi_d, xi, 0.1 + 1e-9, 0.05 + 1e-9)


def test_vehicle_reference_asks_for_no_more_thrust_than_its_share(model, pilot):
    sim = uvms.Simulation(model, pilot)
    M_v = total.mass_matrix(model, model.create_data(), model.xi0)[0:6, 0:6]
    nu_prev = np.zeros(6)
    nu_d = np.array([0.5, 0.3, 0.0, 0.0, 0.0, 0.3])
    assert vehicle.limit_thrust(nu_prev, nu_d, np.ascontiguousarray(M_v), 1600.0, 0.008)
    assert np.abs(M_v @ nu_d / 0.008).max() <= 1600.0 * (1 + 1e-9)
    assert sim._F_accel == pytest.approx(pilot.vehicle.thrust_share * 4000.0)


def test_the_thesis_preset_switches_every_addition_off(thesis):
    assert not thesis.smc.Ki.any() and not thesis.vehicle.return_when_idle and thesis.vehicle.anticipation == 0
    kc = thesis.kinematic
    assert kc.reach_margin == 0 and kc.psi_margin_deg == 0 and not kc.tracking_band.any()
    assert np.isinf(kc.vehicle_leash).all() and np.isinf(thesis.vehicle.acceleration_limit).all()
    assert set(THESIS) == {"smc", "kinematic", "vehicle_events", "watchdog"}
    assert np.isinf(watchdog.bounds(thesis.watchdog)).all()


def test_governor_takes_off_what_cannot_be_followed_and_says_which(model, pilot, data):
    sim = uvms.Simulation(model, pilot)
    g_be = kinematics.ee_pose_in_vehicle(model, model.xi0)
    J = kinematics.ee_jacobian(model, data, model.xi0)
    lim = sim._governor_limits.copy()
    pq = np.concatenate([np.zeros(3), uvms.geometry.quaternion.from_rotation(g_be[0:3, 0:3])])
    g_0e = np.eye(4)
    g_0e[0:3, 0:3] = g_be[0:3, 0:3]  # the measured pose: at the command
    center = sim.workspace.center
    u = (g_be[0:3, 3] - center) / np.linalg.norm(g_be[0:3, 3] - center)
    V = np.concatenate([g_be[0:3, 0:3].T @ (0.5 * u), np.zeros(3)])  # straight away from O_s
    out = np.empty(6)

    def govern(V, depth=0.0, nu=None, pq=pq, g_0e=g_0e):
        nu = np.zeros(6) if nu is None else nu
        flags = governor.govern(V, np.eye(3), g_be, center, depth, nu, pq, g_0e, J, lim, out)
        return out.copy(), flags

    free, flags = govern(V)
    assert flags == 0 and np.allclose(free, V)
    # reach: past reach_margin outside W_s nothing may move away from O_s faster than the vehicle
    held, flags = govern(V, depth=pilot.kinematic.reach_margin)
    assert flags == governor.REACH and (g_be[0:3, 0:3] @ held[0:3]) @ u <= 1e-12
    nu = np.concatenate([0.2 * u, np.zeros(3)])  # the vehicle following at 0.2 m/s
    moving, _ = govern(V, depth=pilot.kinematic.reach_margin, nu=nu)
    assert (g_be[0:3, 0:3] @ moving[0:3]) @ u == pytest.approx(0.2)
    # tracking: a lag past the band's top stops everything but what closes it
    lagging = np.eye(4)
    lagging[0:3, 0:3] = g_be[0:3, 0:3]
    lagging[0:3, 3] = [0.0, 0.0, 0.1]  # measured 10 cm above the command
    stopped, flags = govern(np.array([0.3, 0.0, 0.0, 0.0, 0.0, 0.3]), g_0e=lagging)
    assert flags == governor.TRACKING and np.allclose(stopped[0:3], 0.0)
    assert np.allclose(stopped[3:6], [0.0, 0.0, 0.3])  # no lag in attitude: the rotation goes on
    closing = g_be[0:3, 0:3].T @ np.array([0.0, 0.0, 0.2])  # upwards, towards the measured pose
    kept, _ = govern(np.concatenate([closing, np.zeros(3)]), g_0e=lagging)
    assert np.allclose(kept[0:3], closing)
    assert governor.reasons(governor.REACH | governor.TRACKING).count(";") == 1


def test_engaging_the_estop_shows_in_the_last_record_at_once(model, pilot):
    """A state published between the e-stop and the next step shows the hold, not a blank reason."""
    sim = uvms.Simulation(model, pilot)
    sim.step([0.2, 0, 0, 0, 0, 0])
    assert sim.telemetry.hold_reason == ""
    sim.estop = True
    assert sim.telemetry.hold_reason == "e-stop"
    sim.estop = False
    assert sim.telemetry.hold_reason == ""
