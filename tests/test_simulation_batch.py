"""uvms.SimulationBatch flies each of its UVMS as a Simulation would, to the bit (issue 16).

The batch and N separate Simulations get the same twists, e-stops and frames; every array of
every loop state must be equal, not close. A batch that took a different path (another
arithmetic, a row of another UVMS, a hold that did not happen) shows as a differing bit.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import uvms
from uvms.control.config import ControlConfig
from uvms.errors import CommandError, ConfigError
from uvms.simulation import LoopState, Simulation
from uvms.simulation_batch import SimulationBatch

N = 4


def _same(a: LoopState, b: LoopState, where: str) -> None:
    for name, value in a.__dict__.items():
        other = b.__dict__[name]
        if name == "poses":
            value, other = value.all, other.all
        if name in ("weights", "events", "current"):
            for f, x in value.__dict__.items() if hasattr(value, "__dict__") else value._asdict().items():
                y = getattr(other, f)
                assert np.array_equal(x, y), f"{where}: {name}.{f}"
            continue
        assert np.array_equal(value, other), f"{where}: {name}: {value} != {other}"


def _fly(batch: SimulationBatch, sims: list[Simulation], twists: np.ndarray, frame: str, estop=None) -> None:
    rng = np.random.default_rng(3)
    for i, tw in enumerate(twists):
        if estop is not None:
            for k, (on, off) in estop.items():
                if i in (on, off):
                    batch.estop[k] = sims[k].estop = i == on
        batch.step(tw, frame)
        for k, sim in enumerate(sims):
            sim.step(tw[k], frame)
        if i % 50 == 49 or i == len(twists) - 1:
            for k in rng.permutation(N):
                _same(batch.state(int(k)), sims[k].state(), f"period {i}, UVMS {k}")


def _twists(periods: int, seed: int, scale: float = 0.7) -> np.ndarray:
    """Random stick sequences past the limits, each UVMS its own, with releases (zero rows)."""
    rng = np.random.default_rng(seed)
    held = rng.uniform(-scale, scale, (periods // 25 + 1, N, 6)).repeat(25, axis=0)[:periods]
    released = rng.random((periods // 25 + 1, N, 1)).repeat(25, axis=0)[:periods] < 0.3
    return np.where(released, 0.0, held)


def test_a_batch_flies_each_uvms_as_its_own_simulation_to_the_bit():
    batch = SimulationBatch(N)
    sims = [Simulation() for _ in range(N)]
    # UVMS 1 is e-stopped in the middle of a manoeuvre and released; the others fly on
    _fly(batch, sims, _twists(300, 0), "tool", estop={1: (120, 200)})
    assert batch.xi.shape == (N, batch.model.nq) and np.array_equal(batch.t, [s.t for s in sims])
    assert not any(batch.diverged)
    spread = np.ptp(batch.ee_pose[:, 0:3, 3], axis=0).max()
    assert spread > 0.05, spread  # they flew apart: each row is its own UVMS


@pytest.mark.parametrize("frame", ["vehicle", "world"])
def test_a_batch_takes_the_pilots_frames_as_a_simulation(frame):
    batch = SimulationBatch(N)
    sims = [Simulation() for _ in range(N)]
    _fly(batch, sims, _twists(100, 1), frame)


def test_a_batch_of_the_kinematic_loop_and_of_a_vehicle_with_thrusters():
    cfg = ControlConfig.of_model(uvms.load_model()).replace(kinematic_only=True)
    batch = SimulationBatch(N, config=cfg)
    sims = [Simulation(config=cfg) for _ in range(N)]
    _fly(batch, sims, _twists(100, 2), "tool")
    rov = uvms.load_model("bluerov2-alpha5")
    batch = SimulationBatch(N, model=rov)
    sims = [Simulation(rov) for _ in range(N)]
    _fly(batch, sims, _twists(60, 3, 0.3), "tool")


def test_a_batch_refuses_what_a_simulation_refuses_and_steps_nothing():
    batch = SimulationBatch(2)
    before = batch.xi.copy()
    for twist, loc in (([[0.1] * 6] * 3, ("twist",)), ([[0.1] * 6, [0, 0, np.nan, 0, 0, 0]], ("twist", 1))):
        with pytest.raises(CommandError) as err:
            batch.step(twist)
        assert err.value.loc == loc
    with pytest.raises(CommandError) as err:
        batch.step(None, "body")
    assert err.value.loc == ("frame",)
    with pytest.raises(CommandError):
        SimulationBatch(0)
    assert np.array_equal(batch.xi, before) and np.array_equal(batch.t, [0.0, 0.0])
    with pytest.raises(ValueError):
        batch.xi[0, 0] = 1.0  # the state is read only


def test_a_reset_brings_one_uvms_back_and_leaves_the_others():
    batch = SimulationBatch(3)
    for _ in range(50):
        batch.step([0.2, 0, 0, 0, 0, 0.2])
    moved = batch.xi.copy()
    batch.reset(1)
    assert np.array_equal(batch.xi[1], uvms.load_model().xi0) and batch.t[1] == 0.0
    assert np.array_equal(batch.xi[[0, 2]], moved[[0, 2]])
    sim = batch.simulation(0)
    assert np.array_equal(sim.state().xi, moved[0]) and sim.telemetry.t == batch.t[0]


def test_a_batch_gives_the_same_bits_on_one_thread_or_all():
    import numba

    batches = [SimulationBatch(N, threads=1), SimulationBatch(N, threads=numba.config.NUMBA_NUM_THREADS)]
    for tw in _twists(60, 4):
        for b in batches:
            b.step(tw)
    for k in range(N):
        _same(batches[0].state(k), batches[1].state(k), f"UVMS {k}")
    with pytest.raises(CommandError) as err:
        SimulationBatch(2, threads=0)
    assert err.value.loc == ("threads",)


def test_a_uvms_whose_plant_blows_up_waits_at_its_last_state_with_the_reason():
    # gains that make the sampled loop unstable, no tau limit and no watchdog to hold it first
    base = ControlConfig.of_model(uvms.load_model())
    off = dict.fromkeys(
        ("max_ee_error", "max_joint_error", "max_vehicle_speed", "max_vehicle_rate", "max_joint_rate"), 0.0
    )
    watchdog = base.watchdog.replace(**off)
    cfg = base.replace(watchdog=watchdog, smc=base.smc.replace(Kd=base.smc.Kd * 1e4, tau_limit=None))
    twist = [0.1, 0.0, 0.0, 0.0, 0.0, 0.1]
    sim = Simulation(config=cfg)
    sim.step(twist)
    with pytest.raises(uvms.SimulationDiverged) as err:
        sim.step(twist)
    batch = SimulationBatch(2, config=cfg)
    batch.step(twist)
    before = batch.state(0)
    batch.step(twist)
    assert batch.diverged == [str(err.value)] * 2  # Simulation's own words
    _same(batch.state(0), before, "left at its last state")
    batch.step(twist)  # not stepped again
    _same(batch.state(0), before, "not stepped again")
    batch.reset(0)
    assert batch.diverged == ["", str(err.value)] and batch.t[0] == 0.0


def test_each_uvms_flies_its_own_current_as_a_simulation_set_to_it():
    rng = np.random.default_rng(5)
    currents = rng.uniform(-0.6, 0.6, (N, 3))
    currents[2] = 0.0
    # from the Gauss-Markov water too: a set current replaces the setting's, as on a Simulation
    cfg = ControlConfig.of_model(uvms.load_model())
    cfg = cfg.replace(current=cfg.current.replace(kind="gauss_markov"))
    for config in (None, cfg):
        batch = SimulationBatch(N, config=config)
        sims = [Simulation(config=config) for _ in range(N)]
        _fly(batch, sims, _twists(30, 8), "tool")
        batch.current = currents
        for sim, c in zip(sims, currents, strict=True):
            sim.current = c
        assert np.array_equal(batch.current, [s.current for s in sims])
        # UVMS 3 is e-stopped on its own current (Simulation's path for that row)
        _fly(batch, sims, _twists(150, 6), "tool", estop={3: (40, 100)})
    # one UVMS's current changes: its water starts afresh, the others keep theirs
    currents[1] = [0.0, -0.3, 0.1]
    batch.current = currents
    sims[1].current = currents[1]
    _fly(batch, sims, _twists(60, 7), "world")
    assert np.array_equal(batch.current, [s.current for s in sims])
    assert np.array_equal(batch.simulation(1).current, currents[1]) and batch.simulation(1).t == batch.t[1]
    # a vehicle with thrusters: every row takes Simulation's path, each with its own current
    rov = uvms.load_model("bluerov2-alpha5")
    batch = SimulationBatch(N, model=rov)
    sims = [Simulation(rov) for _ in range(N)]
    batch.current = currents
    for sim, c in zip(sims, currents, strict=True):
        sim.current = c
    _fly(batch, sims, _twists(40, 9, 0.3), "tool")


def test_a_batch_refuses_a_bad_current_and_changes_nothing():
    batch = SimulationBatch(3)
    before = batch.current
    bad = (
        ([0.1, 0.2], CommandError, ("current",)),
        ([[0.0, 0.0, 0.0], [0.0, np.inf, 0.0], [0.0, 0.0, 0.0]], CommandError, ("current", 1)),
        ([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [6.0, 0.0, 0.0]], ConfigError, ("current", 2)),
    )
    for value, error, loc in bad:
        with pytest.raises(error) as err:
            batch.current = value
        assert err.value.loc == loc
    assert "5.0 m/s" in str(err.value)
    assert np.array_equal(batch.current, before)
    batch.current = [0.2, 0.0, 0.0]  # (3,): the same for all
    assert np.array_equal(batch.current, [[0.2, 0.0, 0.0]] * 3)


def test_what_a_read_hands_out_stays_what_it_was_and_cannot_be_written():
    """A step writes new arrays for what reads hand out (it reuses the others' arrays every other step)."""
    batch = SimulationBatch(N)
    twists = _twists(4, 8)
    batch.step(twists[0])
    names = ("t", "xi", "zeta", "xi_d", "zeta_d", "tau", "ee_pose", "ee_pose_desired")
    reads = {name: getattr(batch, name) for name in names}
    kept = {name: value.copy() for name, value in reads.items()}
    for tw in twists[1:]:
        batch.step(tw)
    for name in names:
        assert np.array_equal(reads[name], kept[name]), name
        assert not np.array_equal(getattr(batch, name), kept[name]), name  # the state moved on
        assert not reads[name].flags.writeable, name


def test_a_tripped_watchdog_holds_its_uvms_and_a_twist_at_rest_lets_go_as_in_a_simulation():
    """A current no thruster holds against trips UVMS 1's watchdog; the others fly on, it is held, then let go."""
    model = uvms.load_model()
    cfg = ControlConfig.of_model(model)
    batch = SimulationBatch(N, model, cfg)
    sims = [Simulation(model, cfg) for _ in range(N)]
    currents = np.zeros((N, 3))
    currents[1, 0] = 3.0
    batch.current = currents
    for sim, c in zip(sims, currents, strict=True):
        sim.current = c
    rng = np.random.default_rng(5)
    twists = np.zeros((2500, N, 6))
    twists[:, [0, 2, 3]] = rng.uniform(-0.05, 0.05, (3, 6))
    _fly(batch, sims, twists, "vehicle")
    assert batch.trip[1].startswith("watchdog: end-effector tracking error") and batch.trip[0] == ""
    batch.current = np.zeros(3)
    for sim in sims:
        sim.current = np.zeros(3)
    twists = np.zeros((1500, N, 6))
    twists[1000:, 1] = [0.05, 0.0, 0.0, 0.0, 0.0, 0.02]  # once at rest: the twist lets go
    _fly(batch, sims, twists[:1000], "world")
    assert batch.trip[1].startswith("watchdog")
    _fly(batch, sims, twists[1000:], "world")
    assert batch.trip == [""] * N == [sim.state().trip for sim in sims]


@settings(max_examples=8, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    frame=st.sampled_from(["tool", "vehicle", "world"]),
    scale=st.sampled_from([0.2, 1.0, 3.0]),  # within the limits, at them, far past them
    own_currents=st.booleans(),
)
def test_any_sticks_e_stops_and_currents_fly_as_simulations(seed, frame, scale, own_currents):
    """A pilot's whole envelope, random: sticks held and released, e-stops on and off, each UVMS's current."""
    rng = np.random.default_rng(seed)
    kc = ControlConfig.of_model(uvms.load_model()).kinematic
    limits = np.array([kc.max_ee_speed] * 3 + [kc.max_ee_rate] * 3)
    held = rng.uniform(-scale, scale, (4, N, 6)).repeat(15, axis=0) * limits
    twists = np.where(rng.random((60, N, 1)) < 0.2, 0.0, held)
    batch = SimulationBatch(N)
    sims = [Simulation() for _ in range(N)]
    if own_currents:
        currents = rng.uniform(-0.5, 0.5, (N, 3))
        batch.current = currents
        for sim, c in zip(sims, currents, strict=True):
            sim.current = c
    on = rng.integers(0, 50, N)
    estop = {k: (int(on[k]), int(on[k] + rng.integers(1, 20))) for k in range(N) if rng.random() < 0.5}
    _fly(batch, sims, twists, frame, estop=estop)
