"""The closed loop: pilot twist -> kinematic control + vehicle events -> SMC -> plant (thesis Fig. 3.1).

Each :meth:`Simulation.step` advances one control period dt:
1. the pilot's end-effector twist is checked, converted to the tool frame and clipped; the
   command governor (``uvms.control.governor``) takes off what the UVMS cannot follow;
2. the kinematic controller resolves it at the reference configuration xi_d (it is the
   integrator of eq. 3.49, so the reference stays smooth whatever the plant does): vehicle events
   give nu_d (its acceleration within what the thrusters can give), the weights W follow the
   reference joints, eq. 3.48 gives zeta_d' within the velocity and joint braking bounds
   (a joint that holds the task back is locked), its rate bounded or filtered (3.50);
3. the SMC turns (xi_d, zeta_d, zeta_d_dot) and the measured (xi, zeta) into tau (3.28, with
   integral action), held over the period;
4. the plant is integrated over dt (true parameters, the current of ``config.current`` over the
   period: constant, Gauss-Markov or by depth, ``uvms.dynamics.current``); on a vehicle with thrusters the
   vehicle part of tau is allocated to them and the plant sees the wrench they give
   (:meth:`Simulation._actuate`), otherwise tau itself (the thesis' ideal actuator, clipped to
   tau_limit); the arm has hard joint stops, inelastic and momentum-conserving
   (:func:`hard_stop_impulse`);
5. xi_d advances with zeta_d (3.49), kept within a leash of the measured vehicle;
6. the watchdog checks the result; a trip, or the e-stop, makes the next periods a controlled
   stop and hold (:meth:`Simulation._hold`).
In kinematic-only mode (thesis 4.1) the plant is skipped and follows xi_d exactly. The defaults
are the pilot-grade loop; ``ControlConfig`` with ``preset = "thesis"`` is the thesis' own.

The loop owns state only: the model, the configuration and the workspace are immutable, and
:meth:`Simulation.state` / :meth:`Simulation.restore` copy everything needed to replay a run
bit for bit.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

from uvms import closed_loop
from uvms.actuation import ThrusterSet, allocate
from uvms.control import governor, period, redundancy, reference, smc, vehicle, watchdog
from uvms.control.command import tool_twist
from uvms.control.config import ControlConfig, CurrentConfig
from uvms.dynamics import total
from uvms.dynamics.current import Water, WaterState, flow_of
from uvms.errors import CommandError, ConfigError, WorkspaceError
from uvms.geometry.quaternion import from_rotation, rotation_matrix
from uvms.geometry.se3 import homogeneous
from uvms.integrator import integrate
from uvms.kinematics import dh
from uvms.model import Model, load_model
from uvms.telemetry import Telemetry


class EEPoses(NamedTuple):
    """The end effector's forward kinematics of a loop state: ``all`` = [g_be (not kept), g_0e, g_be_d, g_0e_d].

    g_0e is measured, at xi; g_be_d and g_0e_d are the reference's, at xi_d. One array, the
    layout ``uvms.closed_loop.advance`` writes: a period allocates it once.
    """

    all: np.ndarray

    @property
    def g_0e(self) -> np.ndarray:
        """Measured, at xi (4, 4)."""
        return self.all[1]

    @property
    def g_be_d(self) -> np.ndarray:
        """The reference's in F_b, at xi_d (4, 4)."""
        return self.all[2]

    @property
    def g_0e_d(self) -> np.ndarray:
        """The reference's in F_0, at xi_d (4, 4)."""
        return self.all[3]

    @classmethod
    def at(cls, m: Model, xi: np.ndarray, xi_d: np.ndarray) -> EEPoses:
        """The poses at the measured configuration xi and the reference xi_d."""
        g = np.empty((4, 4, 4))
        dh.ee_poses(m.chain, xi, g[0], g[1])
        dh.ee_poses(m.chain, xi_d, g[2], g[3])
        return cls(g)


class PlantStep(NamedTuple):
    """What one period of control and plant gives the loop (``Simulation._control_and_plant``)."""

    tau: np.ndarray
    saturated: np.ndarray
    xi: np.ndarray
    zeta: np.ndarray
    stop: np.ndarray
    z: np.ndarray
    thrust: np.ndarray
    thrust_saturated: np.ndarray
    current: WaterState


@dataclass
class LoopState:
    """The copyable state of the closed loop (plant, reference, controller memories).

    ``pq_cmd`` = [p (3), Q (4)] is the commanded end-effector pose in F_0: the integral of the
    pilot's twists, which the reference is held to (``uvms.control.reference.clik``).
    ``poses`` are the end effector's poses at xi and xi_d (:class:`EEPoses`), computed once by the
    period that set them: the next period's controller and the telemetry read them. ``thrust``
    holds the thrusters' forces (N,) [N], the state of their lag; ``current`` the water's
    (``uvms.dynamics.current.WaterState``: its Gauss-Markov processes).
    """

    t: float
    xi: np.ndarray
    zeta: np.ndarray
    xi_d: np.ndarray
    zeta_d: np.ndarray
    zeta_d_dot: np.ndarray
    weights: redundancy.WeightState
    events: vehicle.EventState
    current: WaterState
    pq_cmd: np.ndarray
    poses: EEPoses
    tau: np.ndarray
    z: np.ndarray
    thrust: np.ndarray = field(default_factory=lambda: np.zeros(0))
    trip: str = ""
    limit_flags: int = 0
    holding: bool = False
    actuators_off: bool = False


class Simulation:
    """Closed-loop UVMS: plant with true parameters and current, kinematic control, events, SMC.

    Args:
        model: the plant and controller model (default: the reference UVMS).
        config: a :class:`ControlConfig`, a path to a TOML with [control.*] sections, or None for
            the reference settings of the model's parameter file.
        workspace: W_s (default: the mesh named by the config, else the package's thesis mesh
            with the config's centre and W_i radius).
        xi0: initial configuration (default: the model's).
    """

    _state: LoopState
    _telemetry: Telemetry

    def __init__(
        self,
        model: Model | None = None,
        config: ControlConfig | str | None = None,
        workspace: Any = None,
        xi0: np.ndarray | None = None,
    ) -> None:
        self.model = model or load_model()
        if config is None:
            config = ControlConfig.of_model(self.model)
        elif not isinstance(config, ControlConfig):
            config = ControlConfig.load(config, ControlConfig.of_model(self.model))
        self.workspace = workspace if workspace is not None else _workspace(config)
        self._data = self.model.create_data()
        self._xi0 = np.array(self.model.xi0 if xi0 is None else xi0, dtype=float)
        self._estop = False
        self.reconfigure(config)
        nv = self.model.nv
        self._zeros_nv = np.zeros(nv)
        self._no_saturation = np.zeros(nv, dtype=bool)
        self._no_stop = np.zeros(self.model.n_joints, dtype=bool)
        n = 0 if self.model.thrusters is None else self.model.thrusters.n
        self._no_thrust_saturation = np.zeros(n, dtype=bool)
        for arr in (self._zeros_nv, self._no_saturation, self._no_stop, self._no_thrust_saturation):
            arr.flags.writeable = False
        self.reset()

    def reconfigure(self, config: ControlConfig) -> None:
        """Use new controller settings from the next step on (the loop state is kept).

        The workspace mesh stays; a changed O_s or W_i radius takes effect on the same mesh.

        Raises:
            ConfigError: the settings are for another number of joints than the model's.
            WorkspaceError: the new W_i is not inside W_s (nothing is changed), located at
                ``control.vehicle_events.wi_radius``.
        """
        n = self.model.n_joints
        if config.n_joints != n:
            raise ConfigError(
                f"settings for an arm of {config.n_joints} joints, the model {self.model.name!r} has {n} "
                "(use ControlConfig.of_model(model), or per-joint vectors of its length)",
                loc=("control",),
            )
        ws = self.workspace
        vc = config.vehicle
        if not np.array_equal(ws.center, vc.ws_center) or ws.wi_radius != vc.wi_radius:
            try:
                ws = ws.with_center(vc.ws_center, vc.wi_radius)  # raises before anything changes
            except WorkspaceError as exc:  # located at the setting, as the parameter file names it
                raise WorkspaceError(exc.msg, loc=("control", "vehicle_events", "wi_radius")) from None
        self.workspace = ws
        old: ControlConfig | None = getattr(self, "config", None)
        self.config = config
        self._water = Water(config.current, config.dt)
        if old is not None and (old.current != config.current or old.dt != config.dt):
            # other water: it starts afresh (the same seed gives the same water again)
            self._state = LoopState(**{**self._state.__dict__, "current": self._water.initial()})
            self._telemetry = self._telemetry._replace(current=self.current)
        kc = config.kinematic
        self._decay = kc.joint_weight_decay ** (config.dt / redundancy.REFERENCE_PERIOD)
        self._w_vehicle = np.full(6, kc.vehicle_weight)
        self._q_lo = self.model.q_min + kc.joint_margin
        self._q_hi = self.model.q_max - kc.joint_margin
        for limit in (self._q_lo, self._q_hi):  # read-only as the model's limits: one compiled clamp_joints
            limit.flags.writeable = False
        # the vehicle's inertia at F_b (it hardly changes with the arm) and the thrust its reference may use
        self._M_v = np.ascontiguousarray(total.mass_matrix(self.model, self._data, self._xi0)[0:6, 0:6])
        tl = config.smc.tau_limit
        self._F_accel = vc.thrust_share * tl if tl is not None and vc.thrust_share > 0.0 else np.inf
        self._q_rate = kc.joint_rate_limit if kc.joint_rate_limit > 0.0 else np.inf
        self._q_accel = kc.joint_accel_limit if kc.joint_accel_limit > 0.0 else np.inf
        # the reference's acceleration bound: the vehicle's (nu_d already obeys it), the joints'
        self._zeta_step = config.dt * np.concatenate(
            [2.0 * vc.acceleration_limit, np.full(self.model.n_joints, self._q_accel)]
        )
        T = kc.zeta_filter_time_constants
        self._shaping = np.stack([self._zeta_step, T, np.exp(-config.dt / T)])
        leash_on = not config.kinematic_only
        self._period_limits = np.array(
            [
                config.dt,
                kc.damping_threshold,
                kc.damping_max,
                self._q_rate,
                self._q_accel,
                self._decay,
                kc.vehicle_leash[0],
                kc.vehicle_leash[1],
                kc.filter_zeta_d,
                leash_on,
                kc.clik_gain,
                kc.clik_max_error[0],
                kc.clik_max_error[1],
                kc.reach_margin,
                self._F_accel,
                vc.anticipation,
            ],
            dtype=float,
        )  # fmt: skip (the order of uvms.control.period's constants)
        self._event_parameters = vehicle.parameters(vc)
        self._ws_arrays = (*ws.query_arrays, ws.center, ws.wi_radius)
        self._watchdog_limits = watchdog.bounds(config.watchdog)
        m, sc = self.model, config.smc
        stiffness = np.array(m.stiffness, dtype=float)
        self._model_arrays = (m.chain, m.body_array, m.added_mass_origin, m.env, m.rigid_inertia_origin, stiffness)
        # in the order of uvms.closed_loop's constants
        self._smc_arrays = (np.array(smc.law_scalars(sc)), sc.Kq, np.stack([sc.Ki, sc.Kd, sc.Ks, sc.integral_limit]))
        # and smc._control's settings as closed_loop.plant hands them on (before the state, after the model):
        # smc.control would pack them again every period
        scalars, Kq, vectors = self._smc_arrays
        cl = closed_loop
        self._smc_gains = (scalars[cl.LAM], scalars[cl.ATTITUDE], Kq, vectors[cl.KI])
        self._smc_settings = (
            scalars[cl.SCALE], vectors[cl.KD], vectors[cl.KS], scalars[cl.EPSILON], scalars[cl.TAU_LIMIT],
            vectors[cl.INTEGRAL_LIMIT], config.dt,
        )  # fmt: skip
        self._governor_limits = np.array([
            kc.max_ee_speed, kc.max_ee_rate, kc.reach_margin, math.radians(vc.psi_s_deg),
            math.radians(kc.psi_margin_deg), *kc.tracking_band, *kc.tracking_band_angle, *kc.singularity_band,
        ])  # fmt: skip
        # what the period's compiled kernels read of the model, W_s and the settings, in their argument
        # order: period.kinematic_control's after its state (chain and sigma_arm come first), and
        # closed_loop.plant's (the batch's fused period)
        self._kinematic_constants: tuple[Any, ...] = (
            *self._ws_arrays, m.q_min, m.q_max, self._q_lo, self._q_hi, self._M_v, self._w_vehicle,
            self._governor_limits, *self._event_parameters, self._shaping, self._period_limits,
        )  # fmt: skip
        self._plant_constants: tuple[Any, ...] = (
            self._water.profile, *self._model_arrays, m.q_min, m.q_max, config.dt, *self._smc_arrays,
            self._watchdog_limits,
        )  # fmt: skip

    # -- state ---------------------------------------------------------------------------------
    def reset(self, xi0: np.ndarray | None = None) -> Telemetry:
        """Back to rest at ``xi0`` (default: the initial configuration), reference = plant."""
        if xi0 is not None:
            self._xi0 = np.array(xi0, dtype=float)
        xi = self._xi0.copy()
        m = self.model
        poses = EEPoses.at(m, xi, xi)
        self._state = LoopState(
            t=0.0,
            xi=xi,
            zeta=np.zeros(m.nv),
            xi_d=xi.copy(),
            zeta_d=np.zeros(m.nv),
            zeta_d_dot=np.zeros(m.nv),
            weights=redundancy.WeightState.initial(xi[7:], m.q_min, m.q_max),
            events=vehicle.EventState(),
            current=self._water.initial(),
            pq_cmd=_pq(poses.g_0e),
            poses=poses,
            tau=np.zeros(m.nv),
            z=np.zeros(m.nv),
            thrust=np.zeros(self._no_thrust_saturation.size),
        )
        self._telemetry = self._at_rest_telemetry()
        return self._telemetry

    def state(self) -> LoopState:
        """A deep copy of the loop state (restore it with :meth:`restore` to replay from here)."""
        return copy.deepcopy(self._state)

    def restore(self, state: LoopState, copy_state: bool = True) -> None:
        """Continue from a state taken with :meth:`state` (``copy_state`` False: taken over, not copied)."""
        self._state = copy.deepcopy(state) if copy_state else state
        self._telemetry = self._at_rest_telemetry()

    @property
    def t(self) -> float:
        """Simulation time [s]."""
        return self._state.t

    @property
    def current(self) -> np.ndarray:
        """Ocean current v_c in F_0 [m/s] at the vehicle now (a new array).

        Setting a 3-vector makes the current constant (``config.current`` kind "constant").

        Raises:
            CommandError: not 3 finite numbers.
            ConfigError: faster than ``MAX_CURRENT_SPEED``.
        """
        return self._water.velocity(self._state.current, float(self._state.xi[2]))

    @current.setter
    def current(self, value: Any) -> None:
        v = np.asarray(value, dtype=float)
        if v.shape != (3,) or not np.all(np.isfinite(v)):
            raise CommandError(f"expected 3 finite numbers [m/s] in F_0, got {value!r}", loc=("current",))
        self.current_model = self.config.current.replace(kind="constant", velocity_inertial=v)

    @property
    def current_model(self) -> CurrentConfig:
        """The model of the current (``config.current``); another one starts the water afresh.

        Accepts a :class:`CurrentConfig` or a [current] table (dict) laid over the one in use. The
        same Gauss-Markov seed and dt give the same water again.

        Raises:
            ConfigError: naming the key (``current.gauss_markov.speed.mu``) and its limit.
        """
        return self.config.current

    @current_model.setter
    def current_model(self, value: CurrentConfig | dict[str, Any]) -> None:
        if not isinstance(value, CurrentConfig):
            value = ControlConfig.from_table({"current": value}, self.config).current
        self.reconfigure(self.config.replace(current=value))

    @property
    def telemetry(self) -> Telemetry:
        """The record of the last step."""
        return self._telemetry

    @property
    def estop(self) -> bool:
        """The e-stop: while set, every step is a controlled stop and then a hold (:meth:`step`)."""
        return self._estop

    @estop.setter
    def estop(self, engaged: bool) -> None:
        self._estop = bool(engaged)
        # the last record says so at once: a state published between engaging and the next step
        # must not show an engaged e-stop with no hold
        reason = "e-stop" if self._estop else self._state.trip
        self._telemetry = self._telemetry._replace(hold_reason=reason)

    # -- the loop ------------------------------------------------------------------------------
    def step(self, ee_twist: Any = None, frame: str = "tool") -> Telemetry:
        """Advance one control period with the pilot's end-effector twist (6,) in ``frame``.

        While ``estop`` is set, or the watchdog has tripped, the loop holds (:meth:`_hold`): the
        twist is ignored, the reference brakes the plant to rest and then holds it there. A
        tripped watchdog lets go at the first non-zero twist once the plant is at rest, or at
        :meth:`reset`; the e-stop when it is cleared.

        Raises:
            CommandError: the twist is not six finite numbers or the frame is unknown (the state
                is left untouched).
            SimulationDiverged: the plant blew up (the state is left at the start of the step).
        """
        st, m, cfg = self._state, self.model, self.config
        kc = cfg.kinematic
        dt = cfg.dt
        g_be_d = st.poses.g_be_d
        R_0b_d = rotation_matrix(st.xi_d[3:7]) if frame == "world" else None
        V_in, clipped = tool_twist(
            np.zeros(6) if ee_twist is None else ee_twist, frame, R_0b_d, g_be_d[0:3, 0:3],
            (kc.max_ee_speed, kc.max_ee_rate),
        )  # fmt: skip
        if self._estop or (st.trip and not (V_in.any() and _at_rest(st.zeta))):
            return self._hold()
        if st.holding:
            st = self._state = LoopState(**{**st.__dict__, "holding": False, "trip": "", "actuators_off": False})
        # the kinematic control in one compiled call (J_e0 at xi_d to xi_d_next), then the SMC and the plant
        nv, nq, n, ev = m.nv, m.nq, m.n_joints, st.events
        V, pq_cmd, nu_d, grad, w_joint = np.empty(6), np.empty(7), np.empty(6), np.empty(n), np.empty(n)
        w, zeta_d, zeta_d_dot, xi_d_next, pq_next = np.empty(nv), np.empty(nv), np.empty(nv), np.empty(nq), np.empty(7)
        cases = np.empty(5, dtype=np.int64)
        kc_args = (
            V_in, m.chain, kc.singularity_threshold, st.xi, st.zeta, st.xi_d, st.zeta_d, st.pq_cmd, st.poses.g_be_d,
            st.poses.g_0e_d, st.poses.g_0e, ev.nu_d, np.array([ev.return_to_wi, ev.return_to_psi_i]),
            st.weights.grad_prev, st.weights.w_joint, *self._kinematic_constants,
            V, pq_cmd, nu_d, cases, grad, w_joint, w, zeta_d, zeta_d_dot, xi_d_next, pq_next,
        )  # fmt: skip
        task_scale = period.kinematic_control(*kc_args)
        limited, lin, ang, to_wi, to_psi_i = cases.tolist()
        events = vehicle.EventState(bool(to_wi), bool(to_psi_i), lin, ang, nu_d)
        weights = redundancy.WeightState(grad, w_joint)

        # sliding-mode control and plant (3.1), or the kinematic-only plant (4.1): the compiled kernels
        # of closed_loop.plant, which a batch runs fused (here as separate calls: a fused one cost
        # every first start 6-15 s more, measured on uvms serve)
        if cfg.kinematic_only:
            ps = self._kinematic_plant(st, xi_d_next, zeta_d)
        else:
            ps = self._control_and_plant(st, zeta_d, zeta_d_dot)
        poses = EEPoses.at(m, ps.xi, xi_d_next)
        trip = watchdog.check(self._watchdog_limits, pq_next[0:3], poses.g_0e, ps.xi, xi_d_next, ps.zeta)
        self._state = LoopState(
            t=st.t + dt, xi=ps.xi, zeta=ps.zeta, xi_d=xi_d_next, zeta_d=zeta_d, zeta_d_dot=zeta_d_dot,
            weights=weights, events=events, current=ps.current, pq_cmd=pq_next, poses=poses, tau=ps.tau, z=ps.z,
            thrust=ps.thrust, trip=trip, limit_flags=limited,
        )  # fmt: skip
        self._telemetry = self._make_telemetry(V, clipped, task_scale, ps.saturated, ps.stop, w, ps.thrust_saturated)
        return self._telemetry

    def _hold(self) -> Telemetry:
        """One period of the e-stop / watchdog hold: brake the plant to rest, then hold it there.

        At the first period of a hold the reference is set to the measured state (xi_d = xi,
        the vehicle's zeta_d = its measured twist, the joints' zero), whatever it was: a controlled
        stop starts from what the plant does, not from a reference it may have left. zeta_d then
        decays to zero with the time constant ``BRAKE_TIME``, no faster than the reference's
        acceleration bounds, and the SMC tracks that stop; the vehicle reference is kept within
        ``BRAKE_LEASH`` of the vehicle, so a stop the thrusters cannot follow leaves no gap to come
        back over. xi_d comes to rest and is held against the current. The commanded pose follows
        the measured end effector, so the pilot takes over from where it stands; the event-based
        vehicle motion is suspended.
        """
        st, m, cfg = self._state, self.model, self.config
        dt = cfg.dt
        if not st.holding:
            # the stop starts from what the plant does now, whatever the reference was
            # (the light joints are asked to stop at once, the heavy vehicle along a stop it can make)
            zeta_d0 = np.concatenate([st.zeta[0:6], np.zeros(m.n_joints)])
            st = LoopState(**{**st.__dict__, "xi_d": st.xi.copy(), "zeta_d": zeta_d0, "holding": True})
        # exponential decay, no faster than the reference's acceleration bound (what the plant can do)
        zeta_d = reference.slew(st.zeta_d * math.exp(-dt / BRAKE_TIME), st.zeta_d, self._zeta_step)
        zeta_d_dot = (zeta_d - st.zeta_d) / dt
        held = LoopState(**{**st.__dict__, "zeta_d": zeta_d, "zeta_d_dot": zeta_d_dot})
        if cfg.kinematic_only:
            ps = self._kinematic_plant(st, st.xi_d, np.zeros(m.nv))
        else:
            # rates far past what any command produces, during the stop itself: the controller
            # cannot stop the plant (e.g. gains that make the sampled loop unstable), so it is cut
            # off for the rest of the hold and the water's damping brings the UVMS down
            off = held.actuators_off or watchdog.runaway(self._watchdog_limits, st.zeta, BLOW_UP)
            held = LoopState(**{**held.__dict__, "actuators_off": off})
            ps = self._control_and_plant(held, zeta_d, zeta_d_dot, cut=off)
        xi_next = ps.xi
        xi_d = reference.integrate_reference(st.xi_d, zeta_d, dt)
        reference.clamp_joints(xi_d, zeta_d, self._q_lo, self._q_hi)
        # a stop that the plant cannot follow at once must not leave a gap to come back over
        reference.leash(xi_d, xi_next, *BRAKE_LEASH)
        poses = EEPoses.at(m, xi_next, xi_d)
        weights = redundancy.update_weights(st.weights, xi_d[7:], m.q_min, m.q_max, self._decay)
        events = vehicle.EventState.held()
        self._state = LoopState(
            **{**held.__dict__, "t": st.t + dt, "xi": xi_next, "zeta": ps.zeta, "xi_d": xi_d, "tau": ps.tau,
               "z": ps.z, "thrust": ps.thrust, "weights": weights, "events": events, "pq_cmd": _pq(poses.g_0e),
               "poses": poses, "limit_flags": 0, "current": ps.current}
        )  # fmt: skip
        w = np.concatenate([self._w_vehicle, weights.w_joint])
        self._telemetry = self._make_telemetry(np.zeros(6), False, 1.0, ps.saturated, ps.stop, w, ps.thrust_saturated)
        return self._telemetry

    def track(self, xi_d: Any, zeta_d: Any, zeta_d_dot: Any) -> Telemetry:
        """One period of the sliding-mode controller alone, tracking a given reference (thesis 4.2).

        Args:
            xi_d: reference configuration at the start of the period (7 + n,), unit quaternion.
            zeta_d: reference velocity (6 + n,), vehicle part in the desired body frame.
            zeta_d_dot: its time derivative (6 + n,).
        """
        st, m = self._state, self.model
        arrays = []
        for name, value, n in (("xi_d", xi_d, m.nq), ("zeta_d", zeta_d, m.nv), ("zeta_d_dot", zeta_d_dot, m.nv)):
            a = np.array(value, dtype=float)
            if a.shape != (n,) or not np.all(np.isfinite(a)):
                raise CommandError(f"expected {n} finite numbers, got {value!r}", loc=(name,))
            arrays.append(a)
        xi_d, zeta_d, zeta_d_dot = arrays
        st = LoopState(**{**st.__dict__, "xi_d": xi_d, "zeta_d": zeta_d, "zeta_d_dot": zeta_d_dot})
        ps = self._control_and_plant(st, zeta_d, zeta_d_dot)
        self._state = LoopState(
            **{**st.__dict__, "t": st.t + self.config.dt, "xi": ps.xi, "zeta": ps.zeta, "tau": ps.tau, "z": ps.z,
               "thrust": ps.thrust, "poses": EEPoses.at(self.model, ps.xi, xi_d), "current": ps.current}
        )  # fmt: skip
        w = np.concatenate([self._w_vehicle, st.weights.w_joint])
        self._telemetry = self._make_telemetry(np.zeros(6), False, 1.0, ps.saturated, ps.stop, w, ps.thrust_saturated)
        return self._telemetry

    def _control_and_plant(
        self, st: LoopState, zeta_d: np.ndarray, zeta_d_dot: np.ndarray, cut: bool = False
    ) -> PlantStep:
        """SMC at the measured state against (st.xi_d, zeta_d, zeta_d_dot), actuators, then the plant over dt.

        ``cut``: the actuators are off (tau = 0, the SMC's memory kept).
        """
        m, cfg = self.model, self.config
        # the estimates are the model's terms at the true current at the vehicle, scaled (thesis 4.2); the
        # controller knows v_c, not how it changes
        vc = self._telemetry.current  # the record of this state holds v_c at the vehicle (Simulation.current)
        # smc.control's kernel (eq. 3.28), called as closed_loop.plant calls it
        out, saturated = np.empty((smc.OUT_ROWS, m.nv)), np.empty(m.nv, dtype=np.bool_)
        chain, body, MA, env, MRB, _ = self._model_arrays
        args = (
            *self._smc_gains, st.z, st.xi, st.zeta, st.xi_d, zeta_d, zeta_d_dot, chain, body, MA, env, flow_of(vc), MRB,
            *self._smc_settings, out, saturated,
        )  # fmt: skip
        smc._control(*args)
        tau, z = out[smc.OUT_TAU], out[smc.OUT_Z_NEXT]
        if cut:
            tau, saturated, z = np.zeros_like(tau), np.zeros_like(saturated), st.z
        if m.thrusters is None:
            thrust, thrust_saturated = st.thrust, self._no_thrust_saturation
        else:
            tau, saturated, thrust, thrust_saturated = self._actuate(m.thrusters, tau, saturated, st.thrust)
        water, uniform = self._water.advance(st.current)
        xi_next, zeta_next = integrate(m, st.xi, st.zeta, tau, uniform, cfg.dt, profile=self._water.profile)
        zeta_free = zeta_next.copy()
        stop = reference.clamp_joints(xi_next, zeta_next, m.q_min, m.q_max)
        if np.count_nonzero(stop):
            zeta_next = self._stopped(xi_next, zeta_free, zeta_next)
        return PlantStep(tau, saturated, xi_next, zeta_next, stop, z, thrust, thrust_saturated, water)

    def _stopped(self, xi: np.ndarray, zeta_free: np.ndarray, zeta_clamped: np.ndarray) -> np.ndarray:
        """The velocity after the joints' hard stop: ``zeta_clamped`` and the impulse (:func:`hard_stop_impulse`)."""
        return hard_stop_impulse(total.mass_matrix(self.model, self._data, xi), zeta_free, zeta_clamped)

    def _actuate(
        self, thrusters: ThrusterSet, tau_c: np.ndarray, saturated: np.ndarray, u: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The controller's tau through the thrusters: allocation (``uvms.actuation``), then their lag.

        The vehicle wrench tau_c[0:6] (on F_b in F_b) is allocated to thruster commands u_c within
        the force limits; the forces u follow u_c with their time constants over the period, and
        the plant gets T u_mean, the wrench of their mean (the same impulse as the lagging forces).

        Returns:
            (tau for the plant (6 + n,), its saturation flags (6 + n,): the controller's, or a vehicle
            axis the allocation fell short on, u at the end of the period (N,), which thrusters
            the allocation clamped (N,)).
        """
        alloc = allocate(thrusters, tau_c[0:6])
        u_end, u_mean = thrusters.lag(u, alloc.u, self.config.dt)
        tau = tau_c.copy()
        tau[0:6] = thrusters.T @ u_mean
        flags = saturated.copy()
        flags[0:6] |= np.abs(alloc.wrench - tau_c[0:6]) > WRENCH_TOL * (1.0 + np.abs(tau_c[0:6]))
        return tau, flags, u_end, alloc.saturated

    def _kinematic_plant(self, st: LoopState, xi_d: np.ndarray, zeta_d: np.ndarray) -> PlantStep:
        """The kinematic-only plant (thesis 4.1): it follows the reference exactly, no forces."""
        return PlantStep(
            self._zeros_nv, self._no_saturation, xi_d.copy(), zeta_d.copy(), self._no_stop, st.z, st.thrust,
            self._no_thrust_saturation, self._water.advance(st.current)[0],
        )  # fmt: skip

    def _make_telemetry(
        self,
        V: np.ndarray,
        clipped: bool,
        task_scale: float,
        saturated: np.ndarray,
        stop: np.ndarray,
        w: np.ndarray,
        thrust_saturated: np.ndarray | None = None,
    ) -> Telemetry:
        """The record of the period that left the loop state: a pure read of it and of that period's outputs.

        Args:
            V: the twist resolved, tool frame (6,).
            clipped: the pilot's twist was clipped.
            task_scale: the task's scale (1 = none).
            saturated: tau at its limit (6 + n,).
            stop: joints on a hard stop (n,).
            w: the diagonal of W used (6 + n,).
            thrust_saturated: the thrusters the allocation clamped (N,); None: none.
        """
        st, m, ws = self._state, self.model, self.workspace
        g_0e, g_be_d, g_0e_d = st.poses.g_0e, st.poses.g_be_d, st.poses.g_0e_d
        g_cmd = homogeneous(st.pq_cmd)
        p_be = g_be_d[0:3, 3]
        ev = st.events
        q = st.xi[7:]
        hold_reason = ("e-stop" if self._estop else st.trip) + (CUT_REASON if st.actuators_off else "")
        return Telemetry(
            t=st.t, xi=st.xi, zeta=st.zeta, xi_d=st.xi_d, zeta_d=st.zeta_d, tau=st.tau, tau_saturated=saturated,
            ee_pose=g_0e, ee_pose_desired=g_cmd, ee_pose_reference=g_0e_d, ee_position_vehicle=p_be,
            inside_ws=ws.contains(p_be), in_wi=ws.in_preferred(p_be),
            linear_mode=ev.linear_mode.value, angular_mode=ev.angular_mode.value,
            linear_reason=ev.linear_reason, angular_reason=ev.angular_reason,
            psi_be=vehicle.psi_be(g_be_d[0:3, 0:3]), W_diag=w, joint_limit_margin=np.minimum(q - m.q_min, m.q_max - q),
            command=V, command_clipped=clipped, task_scale=task_scale, joint_stop=stop,
            command_limit=governor.reasons(st.limit_flags), hold_reason=hold_reason,
            thrust=st.thrust,
            thrust_saturated=self._no_thrust_saturation if thrust_saturated is None else thrust_saturated,
            current=self.current,
        )  # fmt: skip

    def _at_rest_telemetry(self) -> Telemetry:
        """The record of a loop state that no period has left yet (a reset, a restore): no command."""
        w = np.concatenate([self._w_vehicle, self._state.weights.w_joint])
        return self._make_telemetry(np.zeros(6), False, 1.0, self._no_saturation, self._no_stop, w)


def hard_stop_impulse(M: np.ndarray, zeta: np.ndarray, zeta_stopped: np.ndarray) -> np.ndarray:
    """The velocity after an inelastic joint stop that conserves the system's momentum, (6 + n,).

    ``zeta_stopped`` is ``zeta`` with the outward rates of the stopped joints zeroed. Zeroing a
    rate alone would delete the momentum of the arm that hit the stop, and with it the reaction
    that a real stop passes to the vehicle and the other links; at every period in which the SMC
    pushes a joint into its stop that would pump momentum into the system (a vehicle driven to
    metres per second by its own arm). The impulse that enforces the same joint rates is
    Delta zeta = M^-1 S^T (S M^-1 S^T)^-1 S (zeta_stopped - zeta), S selecting the stopped
    joints, with M = M_RB + M_A (eq. 2.127): the least-kinetic-energy change (Gauss' principle).
    """
    idx = 6 + np.flatnonzero(zeta_stopped[6:] != zeta[6:])
    if idx.size == 0:
        return zeta_stopped
    Minv_St = np.linalg.solve(M, np.eye(zeta.size)[:, idx])
    jump = np.linalg.solve(Minv_St[idx], zeta_stopped[idx] - zeta[idx])
    return zeta + Minv_St @ jump


WRENCH_TOL = 1e-9  # relative: a vehicle axis the thrusters give to within this is not flagged
BRAKE_TIME = 0.4  # s, time constant of the controlled stop of an e-stop or a watchdog hold
CUT_REASON = "; actuators cut: the stop cannot hold the rates"
BLOW_UP = 10.0  # times the watchdog's rate bounds: rates that say the controller itself blows the plant up
BRAKE_LEASH = (0.02, 0.01)  # m, rad: how far the vehicle's stopping reference may lead the vehicle
REST_SPEED = (0.02, 0.01, 0.02)  # [m/s, rad/s, rad/s]: vehicle linear, angular, joints


def _at_rest(zeta: np.ndarray) -> bool:
    """Whether the vehicle and the joints are still (below ``REST_SPEED``)."""
    v, w, qd = REST_SPEED
    return bool(zeta[0:3] @ zeta[0:3] < v * v and zeta[3:6] @ zeta[3:6] < w * w and np.max(np.abs(zeta[6:])) < qd)


def _pq(g: np.ndarray) -> np.ndarray:
    """[p, Q] of a homogeneous transform."""
    return np.concatenate([g[0:3, 3], from_rotation(g[0:3, 0:3])])


def _workspace(config: ControlConfig) -> Any:
    from uvms.workspace import SHIPPED, Workspace, shipped_mesh_path

    vc = config.vehicle
    mesh = vc.workspace_mesh or "thesis"
    path = shipped_mesh_path(mesh) if mesh in SHIPPED else mesh
    return Workspace.load(path, center=vc.ws_center, wi_radius=vc.wi_radius)
