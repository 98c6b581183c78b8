"""Controller settings: the [control.*] sections of a parameter file, validated, as dataclasses.

The defaults are the reference values of ``uvms/data/uvms_reference_params.toml`` (thesis
sections 4.1-4.3). A config file may hold only the keys it changes; every key is checked (type,
length, sign) and an unknown key is an error, so a typo never silently keeps a default.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from uvms.errors import ConfigError
from uvms.params import Fields, read_toml


@dataclass(frozen=True)
class SMCConfig:
    """Sliding-mode controller gains (thesis 3.1, values of section 4.2).

    Attributes:
        lam: lambda of K_p = lambda R(Q_d)^T (eq. 3.18) [1/s].
        c: attitude gain of eq. 3.22 [1/s].
        Kq: joint error gains K_q, (6,) [1/s].
        Kd: linear gains on s, (12,) (eq. 3.28).
        Ks: switching gains on sat(s / epsilon), (12,) (eq. 3.28); the thesis lists 11 of the 12
            entries, the twelfth (joint 6) repeats the joint value 10.
        boundary_layer: epsilon of the boundary layer sat(s / epsilon).
        estimate_scale: factors of the estimates M^, C^, D^, N^, Xi^ (section 4.2 robustness test).
        tau_limit: per-axis saturation |tau_i| <= tau_limit [N, N m]; None for none (section 4.3.1).
        Ki: integral gains of the error in zeta_s, (12,) [1/s] (beyond the thesis; 0 = the thesis'
            law, which leaves a standing offset in a current). ``uvms.control.smc.control``.
        integral_limit: bound on K_i z per component, (12,) [m/s, rad/s] (anti-windup).
    """

    lam: float = 6.0
    c: float = 16.0
    Kq: np.ndarray = field(default_factory=lambda: np.full(6, 10.0))
    Kd: np.ndarray = field(default_factory=lambda: np.array([10, 10, 10, 15, 20, 15, 10, 10, 10, 10, 10, 10.0]))
    Ks: np.ndarray = field(default_factory=lambda: np.array([50, 50, 50, 60, 80, 60, 10, 10, 10, 10, 10, 10.0]))
    boundary_layer: float = 0.9
    estimate_scale: dict[str, float] = field(
        default_factory=lambda: {"M": 0.9, "C": 1.2, "D": 1.3, "N": 0.75, "Xi": 0.0}
    )
    tau_limit: float | None = None
    Ki: np.ndarray = field(default_factory=lambda: np.array([1.5, 1.5, 1.5, 2, 2, 2, 5, 5, 5, 5, 5, 5.0]))
    integral_limit: np.ndarray = field(default_factory=lambda: np.array([0.3] * 3 + [0.1] * 3 + [0.5] * 6))


@dataclass(frozen=True)
class KinematicConfig:
    """Kinematic control (thesis 3.2.1).

    Attributes:
        vehicle_weight: k_i of eq. 3.42 for the six vehicle entries of W.
        joint_weight_decay: alpha_h of eq. 3.41 per reference step of 8 ms; other periods use
            alpha_h ** (dt / 8 ms), so the return of w_i to 1 takes the same time.
        filter_zeta_d: apply the first-order filter of eq. 3.50 to zeta_d.
        zeta_filter_time_constants: its time constants, (12,) [s] (eq. 4.6).
        damping_threshold: smallest singular value of J W^-1/2 below which damped least squares
            starts (see ``uvms.control.kinematic``).
        damping_max: the damping factor mu reached at a singular value of zero.
        max_ee_speed: pilot's linear speed limit [m/s]; max_ee_rate: angular rate limit [rad/s].
        joint_margin: distance kept between the reference joints and their limits [rad].
        clik_gain: gain of the pose feedback that keeps the reference on the commanded pose
            [1/s]; 0 gives the thesis' open-loop integration of eq. 3.49.
        clik_max_error: [m, rad] bound of that feedback; beyond it the command slips.
        singularity_threshold: smallest singular value of the arm's Jacobian below which the
            vehicle weights shrink so the vehicle takes over (``kinematic.arm_dexterity``); 0 keeps
            the thesis' constant vehicle weights.
        joint_rate_limit: [rad/s] bound on the reference joint rates; the task is scaled down to
            respect it (``kinematic.resolve``); 0 = none (the thesis).
        joint_accel_limit: [rad/s^2] bound on the reference joint accelerations: the rate of
            zeta_d is clipped, and a joint slows down before its margin
            (``kinematic.rate_bounds``); 0 = none (the thesis).
        reach_margin: [m] outside W_s, the end effector's speed away from O_s relative to the
            vehicle falls to zero at this depth (``uvms.control.governor``); 0 = off (the thesis).
        psi_margin_deg: [deg] beyond Psi_s, the rate that drives |psi_be| further falls to zero
            this far out; 0 = off (the thesis).
        singularity_band: [sigma_0, sigma_1] of the arm's smallest singular value over which the
            pilot's twist along the arm's weakest direction is scaled from 1 down to 0; [0, 0] = off.
        tracking_band: [m, m] the measured end effector lagging the commanded pose by more than
            the first number scales the command's lagging part down, to zero at the second;
            tracking_band_angle: the same for the attitude [rad]. [0, 0] = off (the thesis).
        vehicle_leash: [m, rad] how far the vehicle reference may lead the measured vehicle
            (``kinematic.leash``; reference anti-windup: the end effector's error then stays
            bounded by the tracking governor); 0 = unbounded (the thesis).
    """

    vehicle_weight: float = 4000.0
    joint_weight_decay: float = 0.97
    filter_zeta_d: bool = False
    zeta_filter_time_constants: np.ndarray = field(
        default_factory=lambda: np.array([0.1] * 6 + [0.01] * 6, dtype=float)
    )
    damping_threshold: float = 0.02
    damping_max: float = 0.05
    max_ee_speed: float = 0.5
    max_ee_rate: float = 0.5
    joint_margin: float = 0.02
    clik_gain: float = 2.0
    clik_max_error: np.ndarray = field(default_factory=lambda: np.array([0.02, 0.035]))
    singularity_threshold: float = 0.0
    joint_rate_limit: float = 1.5
    joint_accel_limit: float = 4.0
    reach_margin: float = 0.3
    psi_margin_deg: float = 30.0
    singularity_band: np.ndarray = field(default_factory=lambda: np.array([0.03, 0.08]))
    tracking_band: np.ndarray = field(default_factory=lambda: np.array([0.04, 0.08]))
    tracking_band_angle: np.ndarray = field(default_factory=lambda: np.array([0.06, 0.12]))
    vehicle_leash: np.ndarray = field(default_factory=lambda: np.array([0.1, 0.05]))


@dataclass(frozen=True)
class VehicleEventsConfig:
    """Event-based vehicle velocity (thesis 3.2.2).

    Attributes:
        ws_center: O_s in F_b [m], (3,).
        wi_radius: radius of W_i [m].
        workspace_mesh: path of a W_s mesh, or None for the package's default.
        psi_i_deg, psi_s_deg: half-widths of Psi_i and Psi_s [deg] (eqs. 3.55-3.57).
        k_lin: return gain of eq. 3.53 [1/s]; k_ang: of eq. 3.64 [1/s].
        k_roll_pitch: [k_phi, k_theta] of eq. 3.65 [1/s].
        reference_filter_time_constants: diagonal of A_nu in eq. 3.67 [s], (6,).
        velocity_limit: saturation of nu_s (eq. 3.66), (6,) [m/s, rad/s].
        acceleration_limit: bound on the rate of nu_d, the event-based vehicle velocity reference
            (6,) [m/s^2, rad/s^2]; 0 = none (the thesis). The default leaves the thrusters room:
            4000 N on 7960 kg + 30 % added mass gives 0.39 m/s^2, 4000 N m about F_b (CG 1 m
            behind it) about 0.22 rad/s^2, and the drag and the arm take their share.
        thrust_share: the share of ``tau_limit`` the vehicle reference may ask for to accelerate,
            through the vehicle's inertia (``vehicle.limit_thrust``); the rest is left for drag,
            the arm's reaction and feedback. 0 = no limit (the thesis).
        return_when_idle: Algorithm 1 as the text of 3.2.2 reads it: outside W_s, an end effector
            that is not moving away from O_s (still, or moving towards it) starts the return to
            W_i. Line 9 of the printed algorithm (alpha_v >= 0) keeps a released end effector
            outside W_s in "following" with zero velocity for ever; False reproduces it.
        idle_speed: [m/s] the speed away from O_s below which an end effector counts as idle.
    """

    ws_center: np.ndarray = field(default_factory=lambda: np.array([1.35, 0.0, -0.2]))
    wi_radius: float = 0.13
    workspace_mesh: str | None = None
    psi_i_deg: float = 10.0
    psi_s_deg: float = 50.0
    k_lin: float = 0.4
    k_ang: float = 0.05
    k_roll_pitch: np.ndarray = field(default_factory=lambda: np.array([1.0, 1.0]))
    reference_filter_time_constants: np.ndarray = field(default_factory=lambda: np.array([1, 1, 1, 0.9, 0.9, 0.9]))
    velocity_limit: np.ndarray = field(default_factory=lambda: np.array([2, 2, 2, 0.349, 0.349, 0.349]))
    acceleration_limit: np.ndarray = field(default_factory=lambda: np.array([0.15, 0.15, 0.15, 0.08, 0.08, 0.08]))
    thrust_share: float = 0.4
    return_when_idle: bool = True
    idle_speed: float = 0.01


@dataclass(frozen=True)
class WatchdogConfig:
    """Bounds past which the loop holds as the e-stop does, and says why (beyond the thesis).

    Attributes:
        max_ee_error: commanded vs measured end-effector position [m].
        max_joint_error: reference vs measured joint angle [rad].
        max_vehicle_speed, max_vehicle_rate: [m/s], [rad/s] of the measured vehicle.
        max_joint_rate: [rad/s] of any measured joint.
    Each 0 = not checked (the thesis' runs).
    """

    max_ee_error: float = 0.25
    max_joint_error: float = 0.5
    max_vehicle_speed: float = 3.0
    max_vehicle_rate: float = 1.0
    max_joint_rate: float = 4.0


PRESETS = ("pilot", "thesis")

# ``[control] preset = "thesis"``: every pilot-grade addition off, the loop of the thesis (with the
# corrections of the README kept, as they fix the physics). The chapter-4 scenarios use it.
THESIS: dict[str, Any] = {
    "smc": {"Ki": [0.0] * 12},
    "kinematic": {
        "joint_rate_limit": 0.0, "joint_accel_limit": 0.0, "reach_margin": 0.0, "psi_margin_deg": 0.0,
        "singularity_band": [0.0, 0.0], "tracking_band": [0.0, 0.0], "tracking_band_angle": [0.0, 0.0],
        "vehicle_leash": [0.0, 0.0], "singularity_threshold": 0.3,
    },
    "vehicle_events": {"acceleration_limit": [0.0] * 6, "thrust_share": 0.0, "return_when_idle": False},
    "watchdog": {
        "max_ee_error": 0.0, "max_joint_error": 0.0, "max_vehicle_speed": 0.0, "max_vehicle_rate": 0.0,
        "max_joint_rate": 0.0,
    },
}  # fmt: skip


@dataclass(frozen=True)
class ControlConfig:
    """Everything the closed loop needs besides the model.

    Attributes:
        dt: control period [s] (the plant is integrated over it with substeps).
        current: default ocean current v_c in F_0 [m/s], (3,).
        kinematic_only: the plant follows xi_d exactly (thesis section 4.1).
        The defaults are the pilot-grade loop; ``[control] preset = "thesis"`` in a file switches
        every addition beyond the thesis off (:data:`THESIS`).
        smc, kinematic, vehicle: the three controllers' settings.
        watchdog: when the loop holds by itself.
    """

    dt: float = 0.008
    current: np.ndarray = field(default_factory=lambda: np.array([0.4, 0.1, 0.0]))
    kinematic_only: bool = False
    smc: SMCConfig = field(default_factory=SMCConfig)
    kinematic: KinematicConfig = field(default_factory=KinematicConfig)
    vehicle: VehicleEventsConfig = field(default_factory=VehicleEventsConfig)
    watchdog: WatchdogConfig = field(default_factory=WatchdogConfig)

    @classmethod
    def from_table(cls, table: dict[str, Any], base: ControlConfig | None = None, where: str = "") -> ControlConfig:
        """Overlay a parsed TOML table (the file's top level) on ``base`` (default: reference values)."""
        base = base or cls()
        top = Fields(table, where, ConfigError)
        known = {"simulation", "current", "control", "initial_state", "arm", "body", "known_deviations", "name"}
        top.reject_unknown(known)
        sim = top.sub("simulation", required=False)
        dt = sim.number("dt", base.dt, minimum=0.0, strict_min=True) if sim.has("dt") else base.dt
        current = top.sub("current", required=False).vector("velocity_inertial", 3, base.current)
        control = top.sub("control", required=False)
        control.reject_unknown({"smc", "kinematic", "vehicle_events", "kinematic_only", "watchdog", "preset"})
        if control.has("preset") and control.string("preset", choices=PRESETS) == "thesis":
            base = cls.from_table({"control": THESIS}, base)
        return replace(
            base,
            dt=dt,
            current=current,
            kinematic_only=control.boolean("kinematic_only", base.kinematic_only),
            smc=_smc(control.sub("smc", required=False), base.smc),
            kinematic=_kinematic(control.sub("kinematic", required=False), base.kinematic),
            vehicle=_vehicle(control.sub("vehicle_events", required=False), base.vehicle),
            watchdog=_watchdog(control.sub("watchdog", required=False), base.watchdog),
        )

    @classmethod
    def load(cls, path: str | Path, base: ControlConfig | None = None) -> ControlConfig:
        """Read a TOML file with [simulation], [current] and [control.*] sections (any subset)."""
        return cls.from_table(read_toml(path, ConfigError), base, where="")

    @classmethod
    def reference(cls) -> ControlConfig:
        """The reference settings, read from the package's parameter file."""
        from uvms.model import reference_params_path

        return cls.load(reference_params_path())

    def as_dict(self) -> dict[str, Any]:
        """Plain-JSON view (lists instead of arrays), e.g. for the server's settings endpoint."""
        return _plain(self)


def _plain(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if hasattr(obj, "__dataclass_fields__"):
        return {f.name: _plain(getattr(obj, f.name)) for f in fields(obj)}
    if isinstance(obj, dict):
        return {k: _plain(v) for k, v in obj.items()}
    return obj


def _smc(f: Fields, base: SMCConfig) -> SMCConfig:
    f.reject_unknown(
        {"lambda", "c", "Kq", "Kd", "Ks", "boundary_layer", "estimate_scale", "tau_limit", "Ki", "integral_limit"}
    )
    scale = dict(base.estimate_scale)
    if f.has("estimate_scale"):
        s = f.sub("estimate_scale")
        s.reject_unknown({"M", "C", "D", "N", "Xi"})
        for key in scale:
            scale[key] = s.number(key, scale[key], minimum=0.0)
    tau_limit = base.tau_limit
    if f.has("tau_limit"):
        value = f.number("tau_limit", minimum=0.0)
        tau_limit = None if value == 0.0 or math.isinf(value) else value
    return SMCConfig(
        lam=f.number("lambda", base.lam, minimum=0.0, strict_min=True),
        c=f.number("c", base.c, minimum=0.0, strict_min=True),
        Kq=f.vector("Kq", 6, base.Kq, minimum=0.0),
        Kd=f.vector("Kd", 12, base.Kd, minimum=0.0),
        Ks=f.vector("Ks", 12, base.Ks, minimum=0.0),
        boundary_layer=f.number("boundary_layer", base.boundary_layer, minimum=0.0, strict_min=True),
        estimate_scale=scale,
        tau_limit=tau_limit,
        Ki=f.vector("Ki", 12, base.Ki, minimum=0.0),
        integral_limit=f.vector("integral_limit", 12, base.integral_limit, minimum=0.0),
    )


def _kinematic(f: Fields, base: KinematicConfig) -> KinematicConfig:
    f.reject_unknown({fl.name for fl in fields(KinematicConfig)})
    decay = f.number("joint_weight_decay", base.joint_weight_decay, minimum=0.0, strict_min=True)
    if decay >= 1.0:
        raise f.fail("joint_weight_decay", f"expected a number in (0, 1), got {decay}")
    return KinematicConfig(
        vehicle_weight=f.number("vehicle_weight", base.vehicle_weight, minimum=1.0),
        joint_weight_decay=decay,
        filter_zeta_d=f.boolean("filter_zeta_d", base.filter_zeta_d),
        zeta_filter_time_constants=f.vector(
            "zeta_filter_time_constants", 12, base.zeta_filter_time_constants, minimum=1e-6
        ),
        damping_threshold=f.number("damping_threshold", base.damping_threshold, minimum=0.0),
        damping_max=f.number("damping_max", base.damping_max, minimum=0.0),
        max_ee_speed=f.number("max_ee_speed", base.max_ee_speed, minimum=0.0, strict_min=True),
        max_ee_rate=f.number("max_ee_rate", base.max_ee_rate, minimum=0.0, strict_min=True),
        joint_margin=f.number("joint_margin", base.joint_margin, minimum=0.0),
        clik_gain=f.number("clik_gain", base.clik_gain, minimum=0.0),
        clik_max_error=f.vector("clik_max_error", 2, base.clik_max_error, minimum=0.0),
        singularity_threshold=f.number("singularity_threshold", base.singularity_threshold, minimum=0.0),
        joint_rate_limit=f.number("joint_rate_limit", base.joint_rate_limit, minimum=0.0),
        joint_accel_limit=f.number("joint_accel_limit", base.joint_accel_limit, minimum=0.0),
        reach_margin=f.number("reach_margin", base.reach_margin, minimum=0.0),
        psi_margin_deg=f.number("psi_margin_deg", base.psi_margin_deg, minimum=0.0, maximum=180.0),
        singularity_band=f.vector("singularity_band", 2, base.singularity_band, minimum=0.0),
        tracking_band=f.vector("tracking_band", 2, base.tracking_band, minimum=0.0),
        tracking_band_angle=f.vector("tracking_band_angle", 2, base.tracking_band_angle, minimum=0.0),
        vehicle_leash=_or_inf(f.vector("vehicle_leash", 2, base.vehicle_leash, minimum=0.0)),
    )


def _vehicle(f: Fields, base: VehicleEventsConfig) -> VehicleEventsConfig:
    f.reject_unknown({fl.name for fl in fields(VehicleEventsConfig)})
    psi_i = f.number("psi_i_deg", base.psi_i_deg, minimum=0.0, strict_min=True)
    psi_s = f.number("psi_s_deg", base.psi_s_deg, maximum=180.0)
    if not psi_i < psi_s:
        raise f.fail("psi_s_deg", f"expected psi_i_deg < psi_s_deg (eq. 3.57), got {psi_i} and {psi_s}")
    mesh = f.string("workspace_mesh", "") if f.has("workspace_mesh") else base.workspace_mesh
    return VehicleEventsConfig(
        ws_center=f.vector("ws_center", 3, base.ws_center),
        wi_radius=f.number("wi_radius", base.wi_radius, minimum=0.0, strict_min=True),
        workspace_mesh=mesh or None,
        psi_i_deg=psi_i,
        psi_s_deg=psi_s,
        k_lin=f.number("k_lin", base.k_lin, minimum=0.0),
        k_ang=f.number("k_ang", base.k_ang, minimum=0.0),
        k_roll_pitch=f.vector("k_roll_pitch", 2, base.k_roll_pitch, minimum=0.0),
        reference_filter_time_constants=f.vector(
            "reference_filter_time_constants", 6, base.reference_filter_time_constants, minimum=1e-6
        ),
        velocity_limit=f.vector("velocity_limit", 6, base.velocity_limit, minimum=0.0),
        acceleration_limit=_or_inf(f.vector("acceleration_limit", 6, base.acceleration_limit, minimum=0.0)),
        thrust_share=f.number("thrust_share", base.thrust_share, minimum=0.0, maximum=1.0),
        return_when_idle=f.boolean("return_when_idle", base.return_when_idle),
        idle_speed=f.number("idle_speed", base.idle_speed, minimum=0.0),
    )


def _watchdog(f: Fields, base: WatchdogConfig) -> WatchdogConfig:
    names = [fl.name for fl in fields(WatchdogConfig)]
    f.reject_unknown(set(names))
    return WatchdogConfig(**{n: f.number(n, getattr(base, n), minimum=0.0) for n in names})


def _or_inf(a: np.ndarray) -> np.ndarray:
    """A vector of bounds with 0 for "none" (TOML has no infinity literal in lists)."""
    return np.where(a == 0.0, np.inf, a)
