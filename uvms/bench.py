"""``uvms bench``: speed figures with ratios against baselines, printed in one run.

Speed goals live here, never in unit tests. Each section prints lines of the form
``name: value unit  (ratio vs baseline, goal)``.
"""

from __future__ import annotations

import importlib.util
import sys
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path
from types import ModuleType
from typing import TYPE_CHECKING

import numpy as np

from uvms.dynamics import total
from uvms.integrator import integrate
from uvms.model import Model, load_model

if TYPE_CHECKING:
    from uvms.simulation import Simulation
from uvms.workspace import bench as workspace_bench


def per_call_us(fn: Callable[[], object], min_time: float = 0.3, repeat: int = 5) -> float:
    """Best-of-``repeat`` mean time of one call in microseconds (each repeat runs >= min_time/repeat)."""
    fn()
    n = 1
    while True:
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        if time.perf_counter() - t0 > min_time / repeat:
            break
        n *= 2
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        best = min(best, (time.perf_counter() - t0) / n)
    return best * 1e6


def _thesis_sums() -> ModuleType | None:
    """The naive transcription of the thesis' sums that the tests hold (repository checkouts only)."""
    path = Path(__file__).resolve().parent.parent / "tests" / "thesis_sums.py"
    if not path.exists():
        return None
    spec = importlib.util.spec_from_file_location("thesis_sums", path)
    if spec is None or spec.loader is None:
        return None
    module = importlib.util.module_from_spec(spec)
    sys.modules["thesis_sums"] = module
    spec.loader.exec_module(module)
    return module


def _state(model: Model) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(0)
    xi = model.xi0.copy()
    xi[7:] = rng.uniform(model.q_min, model.q_max)
    return xi, rng.normal(scale=0.3, size=12), rng.normal(scale=100.0, size=12), np.array([0.4, 0.1, 0.0])


def dynamics_lines(model: Model) -> list[str]:
    """forward_dynamics (ours vs the naive transcription) and one integration step."""
    xi, zeta, tau, vc = _state(model)
    data = model.create_data()
    ours = per_call_us(lambda: total.forward_dynamics(model, data, xi, zeta, tau, vc))
    lines = [f"forward_dynamics (pinocchio + compiled hydrodynamics): {ours:8.1f} us/call  (goal <= 60 us)"]
    naive = _thesis_sums()
    if naive is None:
        lines.append("naive transcription: tests/thesis_sums.py not found (run from a repository checkout)")
    else:
        t_naive = per_call_us(lambda: naive.forward_dynamics(model, xi, zeta, tau, vc), min_time=1.0, repeat=3)
        lines.append(
            f"forward_dynamics, naive thesis sums (12x12 numpy):  {t_naive:8.1f} us/call  "
            f"(ours is {t_naive / ours:.0f}x faster, goal >= 50x)"
        )
    terms = per_call_us(lambda: total.dynamics_terms(model, data, xi, zeta, vc))
    lines.append(f"dynamics_terms (M, C, D, N, Xi for the controller):  {terms:8.1f} us/call")
    out = (np.empty(13), np.empty(12))
    for dt in (0.008, 0.002, 0.001):
        t = per_call_us(partial(integrate, model, xi, zeta, tau, vc, dt, out))
        lines.append(
            f"integrate one plant step dt = {dt * 1e3:.0f} ms (RK4 substeps):   {t:8.1f} us/step  "
            f"({dt / (t * 1e-6):.0f}x real time, plant alone)"
        )
    return lines


def main(sections: list[str] | None = None, extra: dict[str, Callable[[], list[str]]] | None = None) -> int:
    """Print every benchmark section (or the named ones) and return 0.

    Args:
        sections: section names to run; default all of the library's.
        extra: further sections by name, run only when named (``server`` comes from the CLI).
    """
    model = load_model()
    available: dict[str, Callable[[], list[str]]] = {
        "dynamics": lambda: dynamics_lines(model),
        "workspace": workspace_bench.bench_lines,
        "closed_loop": lambda: closed_loop_lines(model),
        "batch": lambda: batch_lines(model),
        "gym": gym_lines,
        "actuation": actuation_lines,
        "scenario": scenario_lines,
        "mujoco": lambda: mujoco_lines(model),
    }
    default = list(available)
    available.update(extra or {})
    for name in sections or default:
        print(f"== {name} ==", flush=True)
        for line in available[name]():
            print(line, flush=True)
    return 0


# the closed loop's goals per period: real-time factor (issue 10) and cost [us] (issue 16)
PERIOD_GOALS = {0.008: (50, 40.0), 0.002: (10, 30.0)}
FLYING_TWIST = (0.05, 0.02, 0.0, 0.0, 0.0, 0.05)  # tool frame: forward, sideways and yawing, inside the limits


def _flying(model: Model, dt: float) -> tuple[Simulation, np.ndarray]:
    """A simulation with the default settings at period dt that has flown FLYING_TWIST for 1 s."""
    from uvms.control.config import ControlConfig
    from uvms.simulation import Simulation

    sim = Simulation(model, ControlConfig.of_model(model).replace(dt=dt))
    twist = np.array(FLYING_TWIST)
    for _ in range(round(1.0 / dt)):
        sim.step(twist)
    return sim, twist


def _plant_us(sim: Simulation) -> float:
    """One plant step (RK4 substeps) at the simulation's state, with its last tau and current."""
    st, out = sim.state(), (np.empty(sim.model.nq), np.empty(sim.model.nv))
    return per_call_us(partial(integrate, sim.model, st.xi, st.zeta, st.tau, sim.current, sim.config.dt, out))


def closed_loop_lines(model: Model) -> list[str]:
    """One full control period (kinematic control + events + SMC + plant + record) at 8 ms and 2 ms.

    Beside it, the plant step alone at the same state: what the controllers around it cost.
    """
    lines = []
    for dt, (factor, cost) in PERIOD_GOALS.items():
        sim, twist = _flying(model, dt)
        t = per_call_us(partial(sim.step, twist), min_time=1.0)
        plant = _plant_us(sim)
        lines.append(
            f"closed loop, one control period dt = {dt * 1e3:.0f} ms:          {t:8.1f} us/period  "
            f"({dt / (t * 1e-6):.0f}x real time, goals >= {factor}x and <= {cost:.0f} us; the plant step in it "
            f"{plant:.1f} us, the rest {t - plant:.1f} us)"
        )
    return lines


BATCH_SIZE = 64  # issue 16: the batch's throughput against as many separate Simulation.step calls
BATCH_GOAL = 5.0


def batch_lines(model: Model) -> list[str]:
    """SimulationBatch(64).step against 64 Simulation.step calls, flying the same twists at 8 ms and 2 ms."""
    import numba

    from uvms.control.config import ControlConfig
    from uvms.simulation_batch import SimulationBatch

    lines = []
    for dt in PERIOD_GOALS:
        sim, twist = _flying(model, dt)
        single = per_call_us(partial(sim.step, twist), min_time=1.0)
        twists = np.tile(twist, (BATCH_SIZE, 1))
        for threads in sorted({1, numba.get_num_threads()}):
            cfg = ControlConfig.of_model(model).replace(dt=dt)
            batch = SimulationBatch(BATCH_SIZE, model, cfg, threads=threads)
            for _ in range(round(1.0 / dt)):
                batch.step(twists)
            per_uvms = per_call_us(partial(batch.step, twists), min_time=1.0) / BATCH_SIZE
            lines.append(
                f"SimulationBatch({BATCH_SIZE}, threads={threads}).step, dt = {dt * 1e3:.0f} ms: {per_uvms:8.1f} us "
                f"per UVMS-period  (Simulation.step {single:.1f} us: {single / per_uvms:.1f}x the throughput, "
                f"goal >= {BATCH_GOAL:.0f}x)"
            )
    return lines


def gym_lines() -> list[str]:
    """uvms/ReachAndHold-v0 as 64 environments: its vector form (one SimulationBatch) against Gymnasium's SyncVectorEnv.

    Both fly the same episodes (tests/gym); each step is ``frame_skip`` control periods of every
    environment, a constant random action, autoresets included.
    """
    try:
        import gymnasium as gym

        import uvms.gym
    except ImportError:
        return ["gym: gymnasium is not installed (pip install 'uvms[gym]')"]
    actions = np.random.default_rng(0).uniform(-1.0, 1.0, (BATCH_SIZE, 6)).astype(np.float32)
    per_env_step = {}
    for mode in ("vector_entry_point", "sync"):
        envs = gym.make_vec(uvms.gym.ENV_ID, num_envs=BATCH_SIZE, vectorization_mode=mode)
        envs.reset(seed=0)
        per_env_step[mode] = per_call_us(partial(envs.step, actions), min_time=2.0) / BATCH_SIZE
        envs.close()
    ours, sync = per_env_step["vector_entry_point"], per_env_step["sync"]
    return [
        f"uvms/ReachAndHold-v0 x {BATCH_SIZE}, one env-step (5 periods of 8 ms): ReachAndHoldVectorEnv {ours:.0f} us, "
        f"SyncVectorEnv {sync:.0f} us ({sync / ours:.1f}x the throughput; {1e6 / ours:.0f} env-steps/s)"
    ]


def actuation_lines() -> list[str]:
    """Thrust allocation for the BlueROV2 Heavy's eight thrusters, against scipy's bounded least squares."""
    from scipy.optimize import lsq_linear

    from uvms.actuation import allocate
    from uvms.params import parse_thrusters, read_toml

    ts = parse_thrusters(read_toml(Path(__file__).parent / "data" / "bluerov2_alpha5.toml")["thruster"])
    assert ts is not None
    inside = np.array([20.0, 10.0, 40.0, 1.0, 1.0, 2.0])
    beyond = np.array([300.0, 0.0, 20.0, 0.0, 0.0, 5.0])
    t_in = per_call_us(partial(allocate, ts, inside))
    t_out = per_call_us(partial(allocate, ts, beyond))
    t_lsq = per_call_us(partial(lsq_linear, ts.T, beyond, bounds=(ts.u_min, ts.u_max)), min_time=1.0, repeat=3)
    return [
        f"thrust allocation, 8 thrusters, inside capacity:    {t_in:8.1f} us/call",
        f"thrust allocation, 8 thrusters, saturating:         {t_out:8.1f} us/call  "
        f"(scipy lsq_linear: {t_lsq:.0f} us, {t_lsq / t_out:.0f}x slower; goal <= 100 us, 1.25 % of 8 ms)",
    ]


def scenario_lines() -> list[str]:
    """The full 40 s thesis-4.3 run at 8 ms: wall time of the closed loop as the runner prints it."""
    from uvms.scenario import load_scenario, run_scenario

    sc = load_scenario("thesis-4.3-total")
    run_scenario(load_scenario("thesis-4.3-total", {"duration": 0.5}), plots=False)
    best = min((run_scenario(sc, plots=False).metrics for _ in range(2)), key=lambda m: m["wall_time_s"])
    return [
        f"scenario thesis-4.3-total, {best['sim_time_s']:.0f} s at 8 ms:        {best['wall_time_s']:8.2f} s wall  "
        f"({best['realtime_factor']:.0f}x real time, goal <= 1 s / >= 40x)"
    ]


def mjcf(model: Model, integrator: str = "RK4", dt: float = 0.008) -> str:
    """An MJCF of the same UVMS, for MuJoCo as a speed yardstick (``uvms bench mujoco``).

    The tree, joint placements and inertias are read from our pinocchio model (a free joint for
    the vehicle, hinges about each DH z axis); every body gets an ellipsoid of the same mass and
    principal inertia, with MuJoCo's ellipsoid fluid model (added mass, viscous and quadratic
    drag) in water of density rho and the 0.4/0.1 m/s current as MuJoCo's ``wind``. Gravity is
    off (our UVMS is near neutral; MuJoCo's buoyancy would act on the ellipsoids' volume, not on
    ours). Same size and structure as ours, not the same coefficients: it times a physics step of
    a comparable system, it is not a second plant.
    """
    import pinocchio as pin

    pm = model.pin_model
    children: dict[int, list[int]] = {}
    for j in range(2, pm.njoints):
        children.setdefault(pm.parents[j], []).append(j)

    def fmt(v: np.ndarray) -> str:
        return " ".join(f"{x:.9g}" for x in np.asarray(v).ravel())

    def body(j: int, indent: str) -> list[str]:
        inertia = pm.inertias[j]
        place = pm.jointPlacements[j]
        quat = pin.Quaternion(place.rotation)
        evals, evecs = np.linalg.eigh(inertia.inertia)
        if np.linalg.det(evecs) < 0:
            evecs[:, 0] *= -1
        principal = pin.Quaternion(evecs)
        m = max(inertia.mass, 1e-3)
        # semi-axes of the solid ellipsoid with these principal moments: I_x = m (b^2 + c^2) / 5, ...
        half = np.sum(evals) / 2.0
        axes = np.sqrt(np.maximum(5.0 / m * (half - evals), 1e-6))
        joint = '<freejoint name="vehicle"/>' if j == 1 else f'<joint name="{pm.names[j]}" type="hinge" axis="0 0 1"/>'
        lines = [
            f'{indent}<body name="{pm.names[j]}" pos="{fmt(place.translation)}" '
            f'quat="{quat.w:.9g} {quat.x:.9g} {quat.y:.9g} {quat.z:.9g}">',
            f"{indent}  {joint}",
            f'{indent}  <inertial pos="{fmt(inertia.lever)}" mass="{m:.9g}" diaginertia="{fmt(evals)}" '
            f'quat="{principal.w:.9g} {principal.x:.9g} {principal.y:.9g} {principal.z:.9g}"/>',
            f'{indent}  <geom type="ellipsoid" size="{fmt(axes)}" pos="{fmt(inertia.lever)}" '
            f'quat="{principal.w:.9g} {principal.x:.9g} {principal.y:.9g} {principal.z:.9g}" '
            'mass="0" contype="0" conaffinity="0" fluidshape="ellipsoid"/>',
        ]
        for c in children.get(j, []):
            lines += body(c, indent + "  ")
        return [*lines, f"{indent}</body>"]

    return "\n".join(
        [
            f'<mujoco model="{model.name}">',
            f'  <option timestep="{dt}" integrator="{integrator}" density="{model.water_density}" '
            'viscosity="0.0009" wind="0.4 0.1 0" gravity="0 0 0"/>',
            '  <compiler angle="radian" inertiafromgeom="false"/>',
            "  <worldbody>",
            *body(1, "    "),
            "  </worldbody>",
            "</mujoco>",
        ]
    )


def mujoco_lines(model: Model) -> list[str]:
    """MuJoCo's ``mj_step`` on the same-size UVMS (:func:`mjcf`) beside our plant and closed loop.

    MuJoCo is a yardstick only (the dev dependency group); without it the section says so.
    """
    try:
        import mujoco
    except ImportError:
        return ["mujoco: not installed (it is in the dev dependency group: uv sync --group dev)"]
    lines = []
    steps = {}
    for integrator in ("RK4", "implicitfast", "Euler"):
        mj_model = mujoco.MjModel.from_xml_string(mjcf(model, integrator))
        mj_data = mujoco.MjData(mj_model)
        mj_data.qvel[:] = 0.1
        t = steps[integrator] = per_call_us(partial(mujoco.mj_step, mj_model, mj_data), min_time=1.0)
        lines.append(
            f"mujoco {mujoco.__version__} mj_step, {integrator:12s} dt = 8 ms:       {t:8.1f} us/step  "
            f"({0.008 / (t * 1e-6):.0f}x real time, physics alone)"
        )
    # ours in the same run, on the same machine: the yardstick is the ratio
    sim, twist = _flying(model, 0.008)
    period = per_call_us(partial(sim.step, twist), min_time=1.0)
    plant = _plant_us(sim)
    rk4 = steps["RK4"]
    lines.append(
        f"ours at dt = 8 ms: closed-loop period {period:.1f} us = {period / rk4:.1f}x mj_step RK4, plant step "
        f"{plant:.1f} us = {plant / rk4:.1f}x (goal: the period <= 1x, issue 16)"
    )
    return lines
