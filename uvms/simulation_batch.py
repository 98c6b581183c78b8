"""N independent closed loops of one model and one setting, stepped by one compiled call a period.

For sweeps, Monte-Carlo runs and learning: ``SimulationBatch(64).step(twists)`` flies 64 UVMS
one control period each, as 64 :class:`~uvms.simulation.Simulation` s would fly them, to the bit:
every UVMS that flies runs ``uvms.closed_loop.advance``, the period ``Simulation.step`` runs, in
one ``advance_many`` call. What a batch does not make faster takes ``Simulation``'s own path for
that UVMS alone, on one shared ``Simulation``: a hold (the e-stop, a tripped watchdog) and a
vehicle with thrusters (their allocation and lag).

The state is arrays with a leading axis N (``xi`` (N, 7 + n), ``zeta``, ``ee_pose`` (N, 4, 4),
...: read-only, a new array every step). A UVMS whose plant blows up is left at its last state
and not stepped again until :meth:`SimulationBatch.reset`; ``diverged`` says why. Telemetry
records are not built per step (that is most of a ``Simulation.step``'s Python); take one UVMS's
with :meth:`SimulationBatch.telemetry`, or its ``Simulation`` with :meth:`SimulationBatch.simulation`.
The setting is every UVMS's but for the current: :attr:`SimulationBatch.current` gives each a
constant current of its own (a sweep over currents, the Gymnasium vector environment's episodes).
"""

from __future__ import annotations

from typing import Any

import numba
import numpy as np

from uvms import closed_loop
from uvms.control import redundancy, vehicle, watchdog
from uvms.control.command import frame_index, tool_twist
from uvms.control.config import ControlConfig
from uvms.dynamics.current import Water, WaterState
from uvms.errors import CommandError, ConfigError, SimulationDiverged
from uvms.geometry.quaternion import rotation_matrix
from uvms.integrator import diverged
from uvms.model import Model
from uvms.simulation import EEPoses, LoopState, Simulation, _at_rest
from uvms.telemetry import Telemetry


class SimulationBatch:
    """N closed-loop UVMS sharing a model, its settings and W_s, with their own states (and currents, if set).

    Args:
        n: how many.
        model: as :class:`~uvms.simulation.Simulation` (one for all).
        config: as ``Simulation``.
        workspace: as ``Simulation``.
        xi0: as ``Simulation``.
        threads: how many of numba's threads a step may use (None: all, ``numba.get_num_threads``;
            1: the calling thread alone). Any number gives the same bits.
    """

    def __init__(
        self,
        n: int,
        model: Model | None = None,
        config: ControlConfig | str | None = None,
        workspace: Any = None,
        xi0: np.ndarray | None = None,
        threads: int | None = None,
    ) -> None:
        if not isinstance(n, int | np.integer) or n < 1:
            raise CommandError(f"expected a positive number of simulations, got {n!r}", loc=("n",))
        # numba's thread count, set at its import from the CPUs (a dynamic attribute of its config)
        available = numba.config.NUMBA_NUM_THREADS  # type: ignore[attr-defined]
        if threads is not None and not (isinstance(threads, int | np.integer) and 1 <= threads <= available):
            raise CommandError(f"expected 1 to {available} threads (numba's), got {threads!r}", loc=("threads",))
        self.threads = threads
        self._sim = Simulation(model, config, workspace, xi0)
        self.model, self.config = self._sim.model, self._sim.config
        self.n = int(n)
        self.estop = np.zeros(self.n, dtype=bool)
        st = self._sim.state()
        self._a: dict[str, np.ndarray] = {}
        self._allocate(st)
        # why each holds, and why each blew up ("" = not): object arrays, so a step tests them at once
        self._trip = np.full(self.n, "", dtype=object)
        self._diverged = np.full(self.n, "", dtype=object)
        # each UVMS's own constant current (:attr:`current`) and its v_c (N, 3), or None: the setting's for all
        self._waters: list[Water] | None = None
        self._currents = np.zeros((0, 3))
        self.reset()

    # -- state ---------------------------------------------------------------------------------
    def _allocate(self, st: LoopState) -> None:
        """Fresh (N, ...) arrays shaped as the loop state st (the next step's outputs go there); a step's scratch."""
        N, m = self.n, self.model
        rows = self._rows(st)
        self._a = {k: np.empty((N, *np.shape(v)), dtype=np.asarray(v).dtype) for k, v in rows.items()}
        # the last step's state arrays that no read hands out: the next step writes its state there
        self._spare: dict[str, np.ndarray] = {}
        # the period's outputs that are not loop state, read within a step only
        nv, n = m.nv, m.n_joints
        self._scratch = {
            "V_in": np.empty((N, 6)), "uniform": np.empty((N, 2, 3)), "checks": np.empty((N, closed_loop.N_CHECKS)),
            "task_scale": np.empty(N), "status": np.zeros(N, dtype=np.int64), "check": np.full(N, -1, dtype=np.int64),
            "V": np.empty((N, 6)), "pq_cmd": np.empty((N, 7)), "w": np.empty((N, nv)), "zeta_free": np.empty((N, nv)),
            "saturated": np.empty((N, nv), dtype=bool), "stop": np.empty((N, n), dtype=bool),
        }  # fmt: skip
        # active when every UVMS flies (writable, as a step's own mask: one compiled signature; never written)
        self._everyone = np.ones(N, dtype=bool)

    @staticmethod
    def _rows(st: LoopState) -> dict[str, Any]:
        """One UVMS's entries of the batch arrays, from its loop state."""
        ev = st.events
        return {
            "t": st.t, "xi": st.xi, "zeta": st.zeta, "xi_d": st.xi_d, "zeta_d": st.zeta_d,
            "zeta_d_dot": st.zeta_d_dot, "grad": st.weights.grad_prev, "w_joint": st.weights.w_joint,
            "event_flags": np.array([ev.return_to_wi, ev.return_to_psi_i]),
            "event_cases": np.array([ev.linear_case, ev.angular_case]), "nu_d": ev.nu_d,
            "water_period": st.current.period, "water_values": st.current.values, "pq_cmd": st.pq_cmd,
            "poses": st.poses.all, "tau": st.tau, "z": st.z, "thrust": st.thrust, "limit_flags": st.limit_flags,
            "holding": st.holding, "actuators_off": st.actuators_off,
        }  # fmt: skip

    def state(self, k: int) -> LoopState:
        """UVMS k's loop state (copies; ``Simulation.restore`` takes it)."""
        a = self._a
        return LoopState(
            t=float(a["t"][k]), xi=a["xi"][k].copy(), zeta=a["zeta"][k].copy(), xi_d=a["xi_d"][k].copy(),
            zeta_d=a["zeta_d"][k].copy(), zeta_d_dot=a["zeta_d_dot"][k].copy(),
            weights=redundancy.WeightState(a["grad"][k].copy(), a["w_joint"][k].copy()),
            events=vehicle.EventState(
                bool(a["event_flags"][k, 0]), bool(a["event_flags"][k, 1]), int(a["event_cases"][k, 0]),
                int(a["event_cases"][k, 1]), a["nu_d"][k].copy(),
            ),
            current=WaterState(int(a["water_period"][k]), a["water_values"][k].copy()),
            pq_cmd=a["pq_cmd"][k].copy(), poses=EEPoses(a["poses"][k].copy()), tau=a["tau"][k].copy(),
            z=a["z"][k].copy(), thrust=a["thrust"][k].copy(), trip=self._trip[k],
            limit_flags=int(a["limit_flags"][k]), holding=bool(a["holding"][k]),
            actuators_off=bool(a["actuators_off"][k]),
        )  # fmt: skip

    def _store(self, k: int, st: LoopState) -> None:
        for key, value in self._rows(st).items():
            self._a[key][k] = value
        self._trip[k] = st.trip

    def reset(self, k: int | None = None, xi0: np.ndarray | None = None) -> None:
        """UVMS k (None: all) back to rest at xi0 (default: the initial configuration); clears its blow-up."""
        self._sim.reset(xi0)
        st = self._sim.state()
        for i in range(self.n) if k is None else (k,):
            self._store(i, st)
            self._diverged[i] = ""

    def simulation(self, k: int) -> Simulation:
        """A :class:`Simulation` at UVMS k's state (the batch's shared one: the next step moves it)."""
        if self._waters is not None:
            self._sim.current_model = self._waters[k].config  # its setting says so too
        return self._load(k)

    def telemetry(self, k: int) -> Telemetry:
        """UVMS k's record of its state, as ``Simulation.telemetry`` after a ``restore``.

        Every field a loop state defines (poses, W_s membership, modes, margins, the governor's
        and the hold's reasons, v_c, ...) is the one its own ``Simulation`` would publish after the
        same periods; the period's own outputs (the command and its clip, the task scale, tau's
        saturation, the hard stops, W) are at rest.
        """
        return self._load(k).telemetry

    def _load(self, k: int) -> Simulation:
        """The shared Simulation at UVMS k's state, e-stop and water (the rest of its setting is every UVMS's)."""
        sim = self._sim
        if self._waters is not None:
            sim._water = self._waters[k]  # the only part of the setting a step reads that is UVMS k's own
        sim.estop = bool(self.estop[k])
        sim.restore(self.state(k), copy_state=False)  # state(k) is a copy of its own
        return sim

    def _water(self, k: int) -> Water:
        return self._sim._water if self._waters is None else self._waters[k]

    @property
    def current(self) -> np.ndarray:
        """Each UVMS's ocean current v_c in F_0 [m/s] at its vehicle now, (N, 3) (a new array).

        Setting (3,) or (N, 3) numbers makes every UVMS's current constant, the same for all or
        its own, as setting ``Simulation.current`` does (``config.current`` kind "constant"): a
        UVMS whose current changes starts its water afresh, its loop state is kept.

        Raises:
            CommandError: not (3,) or (N, 3) finite numbers, located at ("current", k) for row k
                (nothing is changed).
            ConfigError: a current faster than ``MAX_CURRENT_SPEED``, located at ("current", k).
        """
        a = self._a
        return np.array([
            self._water(k).velocity(WaterState(int(a["water_period"][k]), a["water_values"][k]), float(a["xi"][k, 2]))
            for k in range(self.n)
        ])  # fmt: skip

    @current.setter
    def current(self, value: Any) -> None:
        N = self.n
        try:
            v = np.broadcast_to(np.asarray(value, dtype=float), (N, 3))
        except (TypeError, ValueError):
            msg = f"expected (N = {N}, 3) or (3,) numbers [m/s] in F_0, got {value!r}"
            raise CommandError(msg, loc=("current",)) from None
        base = self._sim.config.current
        waters: list[Water] = []
        changed = np.zeros(N, dtype=bool)
        for k, row in enumerate(v):
            if not np.isfinite(row).all():
                raise CommandError(f"expected finite numbers, got {row.tolist()}", loc=("current", k))
            if self._waters is not None and np.array_equal(self._waters[k].config.velocity_inertial, row):
                waters.append(self._waters[k])
                continue
            try:
                cfg = base.replace(kind="constant", velocity_inertial=row)
            except ConfigError as exc:
                raise ConfigError(exc.msg, loc=("current", k)) from None
            waters.append(Water(cfg, self.config.dt))
            changed[k] = True
        if self._waters is None:
            # the shared Simulation's water becomes constant too (no depth profile in the plant's constants);
            # the rows take their own from here on, the Simulation's is each rare row's in turn
            self._sim.current_model = waters[0].config
            self.config = self._sim.config
        self._waters = waters
        self._currents = np.array([w.config.velocity_inertial for w in waters])
        # a changed current starts that UVMS's water afresh, as Simulation.reconfigure does
        period = self._a["water_period"].copy()
        period[changed] = 0
        self._a["water_period"] = period
        self._a["water_values"] = np.empty((N, 0))  # a constant current has no process values
        self._spare = {}

    # -- the loop ------------------------------------------------------------------------------
    def step(self, ee_twist: Any = None, frame: str = "tool") -> None:
        """Advance every UVMS one control period with its pilot twist: (N, 6), or (6,) for all, in ``frame``.

        As ``Simulation.step`` for each UVMS (its e-stop is ``estop[k]``).

        Raises:
            CommandError: not (N, 6) or (6,) finite numbers, or an unknown frame (nothing is stepped).
        """
        N, m, sim = self.n, self.model, self._sim
        frame_code = frame_index(frame)
        try:
            # a writable C array of floats (the period's one compiled signature), the caller's left as it is
            raw = np.array(np.zeros(6) if ee_twist is None else ee_twist, dtype=float)
            if raw.shape != (N, 6):
                raw = np.broadcast_to(raw, (N, 6)).copy()
        except (TypeError, ValueError):
            raise CommandError(f"expected (N = {N}, 6) or (6,) numbers, got {ee_twist!r}", loc=("twist",)) from None
        if not np.isfinite(raw).all():
            first = int(np.flatnonzero(~np.isfinite(raw).all(axis=1))[0])
            raise CommandError(f"expected finite numbers, got {raw[first].tolist()}", loc=("twist", first))
        old = self._a
        kc = self.config.kinematic
        # who flies: in the common case every UVMS (none held, none blown up, no thrusters), found by one test each
        everyone = m.thrusters is None and not (self.estop.any() or any(self._trip) or any(self._diverged))
        sel: slice | np.ndarray = slice(None)  # the rows that fly
        if everyone:
            active, rare = self._everyone, None
        else:
            blown = self._diverged != ""
            rare = self.estop | blown
            if m.thrusters is not None:
                rare[:] = True
            # a tripped watchdog lets go at a twist once the plant is at rest (Simulation.step's test)
            limits = (kc.max_ee_speed, kc.max_ee_rate)
            for k in _where((self._trip != "") & ~rare):
                R_0b = rotation_matrix(old["xi_d"][k, 3:7]) if frame == "world" else None
                V_k = tool_twist(raw[k], frame, R_0b, old["poses"][k, 2, 0:3, 0:3], limits)[0]
                rare[k] = not (V_k.any() and _at_rest(old["zeta"][k]))
            active = ~rare
            sel = np.flatnonzero(active)
        # the state arrays a read hands out are new every step; the others take the last step's arrays
        new = {**self._spare}
        for key in _HANDED_OUT if len(new) else old:
            new[key] = np.empty_like(old[key])
        new["thrust"] = old["thrust"]  # the thrusters' state: only Simulation's path (a rare row) changes it
        sc = self._scratch
        uniform = sc["uniform"]
        if self._waters is not None:
            # each UVMS's own constant current: Water.advance's field, v_c and no rate
            uniform[sel] = 0.0
            uniform[sel, 0] = self._currents[sel]
            new["water_period"][sel] = old["water_period"][sel] + 1
            new["water_values"][sel] = old["water_values"][sel]
        else:
            # the water of each UVMS: a function of its period index alone (one setting, one seed)
            water = sim._water
            periods = old["water_period"][sel]
            # one period in the common case (no UVMS reset on its own), found without sorting
            if len(periods) and (periods == periods[0]).all():
                groups = [(int(periods[0]), sel)]
            else:
                flying = np.arange(N)[sel]
                groups = [(p, flying[periods == p]) for p in np.unique(periods).tolist()]
            for p, rows in groups:
                first = 0 if isinstance(rows, slice) else rows[0]
                after, uniform[rows] = water.advance(WaterState(p, old["water_values"][first]))
                new["water_period"][rows] = after.period
                new["water_values"][rows] = after.values
        mode = closed_loop.KINEMATIC if self.config.kinematic_only else closed_loop.DYNAMIC
        status, check, checks, stop, zeta_free = sc["status"], sc["check"], sc["checks"], sc["stop"], sc["zeta_free"]
        args = (
            mode, active, raw, frame_code, kc.max_ee_speed, kc.max_ee_rate, sc["V_in"], old["xi"], old["zeta"],
            old["xi_d"], old["zeta_d"], old["pq_cmd"], old["poses"], old["nu_d"], old["event_flags"], old["grad"],
            old["w_joint"], old["z"], uniform, m.chain,
            kc.singularity_threshold, *sim._kinematic_constants, *sim._plant_constants,
            sc["V"], sc["pq_cmd"], new["nu_d"], new["grad"], new["w_joint"], sc["w"], new["zeta_d"], new["zeta_d_dot"],
            new["xi_d"], new["pq_cmd"], new["tau"], sc["saturated"], new["xi"], new["zeta"], zeta_free, stop, new["z"],
            new["poses"], checks, sc["task_scale"], status, check, old["t"], new["t"], new["limit_flags"],
            new["event_cases"], new["event_flags"], new["holding"], new["actuators_off"],
        )  # fmt: skip
        if self.threads is not None:
            numba.set_num_threads(self.threads)  # for this thread's parallel calls only
        closed_loop.advance_many(*args)
        blew_up = _where(active & (status < 0))
        if blew_up:
            active = active.copy()
        for k in blew_up:
            self._diverged[k] = str(diverged(int(status[k]), self.config.dt, old["zeta"][k], new["tau"][k]))
            active[k] = False
        if mode == closed_loop.DYNAMIC:
            # a joint on its stop: Simulation.step's impulse, and the watchdog after it
            for k in _where(active & stop.any(axis=1)):
                new["zeta"][k] = sim._stopped(new["xi"][k], zeta_free[k], new["zeta"][k])
                check[k] = watchdog._first_violation(
                    sim._watchdog_limits, new["pq_cmd"][k, 0:3], new["poses"][k, 1], new["xi"][k], new["xi_d"][k],
                    new["zeta"][k], checks[k],
                )  # fmt: skip
        if not everyone:
            self._trip[active] = ""  # (when every UVMS flew, none had a trip to clear)
        for k in _where(active & (check >= 0)):
            self._trip[k] = watchdog.describe(int(check[k]), checks[k], sim._watchdog_limits)
        # the others keep their state, or take Simulation's path one by one
        if not everyone or blew_up:
            for key, v in new.items():
                v[~active] = old[key][~active]
        self._a, self._spare = new, {key: v for key, v in old.items() if key not in _HANDED_OUT}
        if rare is not None:
            for k in _where(rare & ~blown):
                try:
                    self._load(k).step(raw[k], frame)
                except SimulationDiverged as exc:
                    self._diverged[k] = str(exc)
                    continue
                self._store(k, sim.state())

    # -- reads ---------------------------------------------------------------------------------
    def _read(self, key: str) -> np.ndarray:
        """A read-only view of a state array that a step writes anew (one of ``_HANDED_OUT``: the others are reused)."""
        assert key in _HANDED_OUT, key
        view = self._a[key].view()
        view.flags.writeable = False
        return view

    @property
    def t(self) -> np.ndarray:
        """Each UVMS's simulation time (N,) [s]."""
        return self._read("t")

    @property
    def xi(self) -> np.ndarray:
        """Configurations (N, 7 + n): [x, y, z, Q_0b (scalar first), q]."""
        return self._read("xi")

    @property
    def zeta(self) -> np.ndarray:
        """Velocities (N, 6 + n): [v, w] of F_b in F_b, q_dot."""
        return self._read("zeta")

    @property
    def xi_d(self) -> np.ndarray:
        """Reference configurations (N, 7 + n)."""
        return self._read("xi_d")

    @property
    def zeta_d(self) -> np.ndarray:
        """Reference velocities (N, 6 + n)."""
        return self._read("zeta_d")

    @property
    def tau(self) -> np.ndarray:
        """Generalised forces of the last period (N, 6 + n) [N, N m]."""
        return self._read("tau")

    @property
    def ee_pose(self) -> np.ndarray:
        """Measured end-effector poses g_0e (N, 4, 4)."""
        return self._read("poses")[:, 1]

    @property
    def ee_pose_desired(self) -> np.ndarray:
        """The pilot's commanded poses [p, Q] in F_0 (N, 7)."""
        return self._read("pq_cmd")

    @property
    def trip(self) -> list[str]:
        """What holds each UVMS ('' = nothing; as ``LoopState.trip``)."""
        return self._trip.tolist()

    @property
    def diverged(self) -> list[str]:
        """Why a UVMS's plant blew up ('' = it did not); such a UVMS waits for :meth:`reset`."""
        return self._diverged.tolist()


# the loop state's arrays that reads hand out (new every step, so a read stays what it was)
_HANDED_OUT = ("t", "xi", "zeta", "xi_d", "zeta_d", "tau", "poses", "pq_cmd")


def _where(mask: np.ndarray) -> list[int]:
    """The indices where ``mask`` is set; in the common case, none, at the cost of one test."""
    return np.flatnonzero(mask).tolist() if mask.any() else []
