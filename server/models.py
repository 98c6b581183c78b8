"""Every JSON payload that crosses the wire: the single source of truth for REST, WebSocket and tests.

Numbers are finite everywhere (``allow_inf_nan=False``), vectors have fixed lengths, and units
and frames are in the field descriptions, so the OpenAPI schema at /docs is the reference.
What a client sends is parsed strictly (:class:`Request`): no ``"yes"`` for a bool, no ``true``
for a number, no text that is not valid Unicode. Every control setting has one physical range,
declared once in :data:`SETTING_RANGES`; the settings patch and the run overrides derive from it.
Frames: F_0 inertial with z up, F_b the vehicle frame at the manipulator base, F_e the tool.
Quaternions are scalar-first [w, x, y, z].
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

import annotated_types
from pydantic import AfterValidator, BaseModel, ConfigDict, Field, StringConstraints

Frame = Literal["tool", "vehicle", "world"]
RunStatus = Literal["queued", "running", "done", "failed", "interrupted", "cancelled"]

# A pilot's twist component: finite and bounded so that its norm cannot overflow; anything above
# the configured maxima (well below this bound) is clipped, not refused.
TWIST_COMPONENT_BOUND = 100.0
# Ocean current: the reference vehicle cannot hold station beyond ~2 m/s; 5 m/s leaves room to
# experiment while keeping the plant inside the range its damping model was fitted for.
MAX_CURRENT_SPEED = 5.0
MAX_STEPS_PER_REQUEST = 1000
MIN_SPEED_FACTOR, MAX_SPEED_FACTOR = 0.1, 100.0

# Names a client may send for scenarios and run files: no separators, no leading dot, so they
# can never leave the folder they are looked up in.
SafeName = Annotated[str, StringConstraints(pattern=r"^[A-Za-z0-9][A-Za-z0-9._-]{0,127}$")]


def unicode_text(value: Any) -> Any:
    """``value`` unchanged if every string in it (keys too) is valid Unicode; raises ValueError otherwise.

    JSON may carry lone surrogates (an escaped U+D800 alone) that no UTF-8 answer can hold: refused on the way
    in, so nothing that cannot be sent back out is ever stored.
    """
    if isinstance(value, str):
        try:
            value.encode("utf-8")
        except UnicodeEncodeError:
            raise ValueError("text must be valid Unicode (a lone surrogate such as \\ud800 is not)") from None
    elif isinstance(value, dict):
        for key, item in value.items():
            unicode_text(key)
            unicode_text(item)
    elif isinstance(value, list):
        for item in value:
            unicode_text(item)
    return value


Token = Annotated[str, StringConstraints(min_length=1, max_length=128), AfterValidator(unicode_text)]


Twist = Annotated[
    list[Annotated[float, Field(ge=-TWIST_COMPONENT_BOUND, le=TWIST_COMPONENT_BOUND)]],
    Field(
        min_length=6,
        max_length=6,
        description="[vx, vy, vz, wx, wy, wz] in `frame`: linear [m/s] of the tool origin, angular [rad/s]",
    ),
]
Vector2 = Annotated[list[float], Field(min_length=2, max_length=2)]
Vector3 = Annotated[list[float], Field(min_length=3, max_length=3)]
Vector6 = Annotated[list[float], Field(min_length=6, max_length=6)]
Vector12 = Annotated[list[float], Field(min_length=12, max_length=12)]
Vector13 = Annotated[list[float], Field(min_length=13, max_length=13)]
Quaternion = Annotated[list[float], Field(min_length=4, max_length=4, description="scalar-first [w, x, y, z]")]
Flags12 = Annotated[list[bool], Field(min_length=12, max_length=12)]
Flags6 = Annotated[list[bool], Field(min_length=6, max_length=6)]


class Payload(BaseModel):
    """Base of every payload: unknown keys and non-finite numbers are refused."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


class Request(Payload):
    """Base of what clients send: parsed strictly (no ``"1"`` or ``true`` for a number, no ``"yes"`` for a bool)."""

    model_config = ConfigDict(strict=True)


# -- errors ---------------------------------------------------------------------------------------
class ErrorItem(Payload):
    """One problem with a request: where it is and what was expected."""

    loc: list[str | int] = Field(description='path to the field, e.g. ["body", "twist", 2]')
    msg: str = Field(description="what is wrong, naming the limit")
    type: str = Field(description="machine-readable kind, e.g. 'less_than_equal' or 'value_error'")


class ErrorResponse(Payload):
    """Body of every 4xx/5xx answer."""

    detail: list[ErrorItem] | str


# -- teleop ---------------------------------------------------------------------------------------
class ClaimRequest(Request):
    """Ask for the pilot's lease (an empty body takes the defaults)."""

    pilot: Annotated[str, StringConstraints(min_length=1, max_length=64), AfterValidator(unicode_text)] = Field(
        default="pilot", description="a label shown to the others"
    )
    force: bool = Field(
        default=False,
        description="take the lease over from the current holder (who is notified); needs the API key",
    )


class ClaimResponse(Payload):
    """The lease granted: send ``token`` as ``Authorization: Bearer <token>`` with every request."""

    token: str
    pilot: str
    took_over_from: str | None = Field(default=None, description="the pilot displaced by a forced claim")
    idle_expiry: float = Field(description="the lease expires after this long without a command or teleop socket [s]")


class ReleaseRequest(Request):
    """Give the lease back (the commanded twist goes to zero); the token may be the bearer token instead."""

    token: Token | None = None


class LeaseStatus(Payload):
    """Who holds the lease (``yours`` and ``revoked`` answer the caller's bearer token, if any)."""

    held: bool
    pilot: str | None = None
    held_for: float | None = Field(default=None, description="seconds since the lease was granted")
    idle_for: float | None = Field(default=None, description="seconds since the holder's last command [s]")
    expires_in: float | None = Field(
        default=None, description="seconds before an idle lease expires; null while a teleop socket is open"
    )
    yours: bool | None = Field(default=None, description="the bearer token holds the lease (null: no token sent)")
    revoked: str = Field(default="", description="why the bearer token no longer holds the lease ('' otherwise)")


class TwistMessage(Request):
    """A pilot command: one end-effector twist, also the message of the teleop WebSocket."""

    twist: Twist
    frame: Frame = Field(default="tool", description="axes the twist is written in: tool F_e, vehicle F_b or world F_0")
    seq: int | None = Field(
        None, ge=0, description="client sequence number, echoed as `command_seq` by the first state that used it"
    )


class TeleopCommand(TwistMessage):
    """``POST /api/teleop/command``: a twist, with the lease token here or as the bearer token."""

    token: Token | None = None


class CommandAck(Payload):
    """What happened to a command: the twist the loop will use, clipped to the configured maxima."""

    type: Literal["ack"] = "ack"
    seq: int | None = None
    twist: Vector6
    frame: Frame
    clipped: bool = Field(description="the linear or angular norm exceeded max_ee_speed / max_ee_rate")
    max_ee_speed: float = Field(description="[m/s]")
    max_ee_rate: float = Field(description="[rad/s]")
    estop: bool = Field(description="the e-stop is engaged: the command is ignored until it is released")
    stale: bool = Field(
        default=False, description="it waited longer than the deadman before it was handled: dropped, not applied"
    )
    coalesced: int = Field(
        default=0, ge=0, description="earlier messages that arrived meanwhile, replaced by this one unanswered"
    )
    received: float = Field(
        default=0.0, description="when the server received it, on the clock of the states' `wall` [s]"
    )
    answered: float = Field(default=0.0, description="when this answer was made, on the same clock [s]")


class LeaseRevoked(Payload):
    """Sent on the teleop WebSocket before it is closed because another pilot took the lease over."""

    type: Literal["revoked"] = "revoked"
    reason: str


class WsError(Payload):
    """Sent on a WebSocket when a message was refused (the connection stays open)."""

    type: Literal["error"] = "error"
    status: int = Field(description="the HTTP status the same request would get over REST")
    detail: list[ErrorItem]


class EstopRequest(Request):
    """Engage (default; anyone may) or release (the pilot only) the emergency stop."""

    engaged: bool = True


class EstopStatus(Payload):
    """While engaged, pilot twists are ignored and the vehicle holds its position."""

    engaged: bool
    tick: int = Field(description="the loop tick of the state this answer reflects")
    t: float = Field(description="its simulation time [s]")


# -- simulation control and state -----------------------------------------------------------------
class LoopStats(Payload):
    """Real-time loop statistics over the recent window (about the last second or 1024 ticks)."""

    target_rate: float | None = Field(description="ticks per wall second asked for [Hz]; null: as fast as possible")
    rate: float = Field(description="ticks per wall second achieved [Hz] (0 while paused)")
    tick_p50_ms: float = Field(description="median compute time of one tick [ms]")
    tick_p99_ms: float
    tick_max_ms: float
    overruns: int = Field(description="ticks that started more than max(period, 5 ms) late: the clock re-synced")
    late: int = Field(description="ticks that started more than a period late but were caught up")
    ticks: int = Field(description="ticks since start")
    speed: float | None = Field(description="sim seconds per wall second asked for; null: as fast as possible")


class SimStatus(Payload):
    """The loop's run state, returned by every /api/sim action."""

    t: float = Field(description="simulation time [s]")
    paused: bool = Field(description="not advancing (asked to, or because it diverged)")
    diverged: bool
    reason: str = Field(description="why it diverged ('' otherwise)")
    speed: float | None


class StepRequest(Request):
    """Advance a paused simulation by ``count`` control periods with the pilot's current command."""

    count: int = Field(default=1, ge=1, le=MAX_STEPS_PER_REQUEST)


class SpeedRequest(Request):
    """Simulation seconds per wall second, or "max" for as fast as the machine allows."""

    factor: Annotated[float, Field(ge=MIN_SPEED_FACTOR, le=MAX_SPEED_FACTOR)] | Literal["max"]


def _bounded_current(v: list[float]) -> list[float]:
    speed = sum(x * x for x in v) ** 0.5
    if speed > MAX_CURRENT_SPEED:
        raise ValueError(f"the current's speed must be <= {MAX_CURRENT_SPEED} m/s, got {speed:.4g}")
    return v


CurrentVelocity = Annotated[
    list[Annotated[float, Field(ge=-MAX_CURRENT_SPEED, le=MAX_CURRENT_SPEED)]],
    Field(min_length=3, max_length=3, description=f"v_c in F_0 [m/s], norm at most {MAX_CURRENT_SPEED} m/s"),
    AfterValidator(_bounded_current),
]


class CurrentRequest(Request):
    """The ocean current v_c in F_0 [m/s], norm at most 5 m/s."""

    velocity: CurrentVelocity


class CurrentState(Payload):
    """The ocean current the plant sees."""

    velocity: Vector3


class StateSnapshot(Payload):
    """One published state of the loop (``GET /api/state`` and each ``/api/state/ws`` message).

    Every field of :class:`uvms.Telemetry` that is not a pose appears here under its own name
    (``server.state`` copies them; a test checks none is left out); the poses are given as
    positions and quaternions.
    """

    tick: int = Field(description="loop ticks since start: a new value means a new state")
    t: float = Field(description="simulation time [s]")
    wall: float = Field(description="wall-clock time since the loop started, when this state was published [s]")
    xi: Vector13 = Field(description="[p_0b (3) m, Q_0b (4), q (6) rad]")
    zeta: Vector12 = Field(description="[body twist of F_b (6), q_dot (6)]")
    xi_d: Vector13 = Field(description="reference configuration")
    zeta_d: Vector12 = Field(description="reference velocity")
    ee_position: Vector3 = Field(description="measured end-effector position in F_0 [m]")
    ee_quaternion: Quaternion = Field(description="measured end-effector attitude in F_0")
    ee_position_desired: Vector3 = Field(description="commanded end-effector position in F_0 [m]")
    ee_quaternion_desired: Quaternion
    ee_position_vehicle: Vector3 = Field(description="reference end-effector position in F_b [m]")
    inside_ws: bool = Field(description="the reference end effector is inside W_s")
    in_wi: bool = Field(description="... and inside the preferred sphere W_i")
    ws_signed_distance: float = Field(
        description="distance of the reference end effector to the W_s boundary, > 0 inside [m]"
    )
    linear_mode: str = Field(description="Algorithm 1 mode: still, following or returning")
    angular_mode: str = Field(description="Algorithm 2 mode")
    linear_reason: str
    angular_reason: str
    psi_be: float = Field(description="[rad]")
    W_diag: Vector12 = Field(description="diagonal of the weighting matrix W of the kinematic control")
    tau: Vector12 = Field(description="generalised forces [N, N m]")
    tau_saturated: Flags12
    joint_limit_margin: Vector6 = Field(description="distance of each joint to its nearest limit [rad]")
    joint_stop: Flags6 = Field(description="joints resting on a hard stop")
    command: Vector6 = Field(description="the twist resolved this period, tool frame")
    command_clipped: bool
    task_scale: float = Field(
        description="factor the task was scaled by to respect the velocity and joint braking bounds (1 = none)"
    )
    command_limit: str = Field(
        description="what the command governor took off the pilot's twist, in words ('' = nothing)"
    )
    hold_reason: str = Field(
        description="why the loop holds ('' = flying): 'e-stop', or the watchdog's finding (a non-zero "
        "twist once at rest resumes)"
    )
    command_seq: int | None = Field(description="`seq` of the pilot command this state was computed with")
    command_wall: float | None = Field(
        description="when the server received that command, on the `wall` clock [s] (null: none)"
    )
    current: Vector3 = Field(description="ocean current v_c in F_0 [m/s]")
    estop: bool
    paused: bool
    diverged: bool
    reason: str
    loop: LoopStats


class StartupStatus(Payload):
    """How far the server's start has come (the first start compiles the numba kernels)."""

    phase: str = Field(description="what it is doing, in words; 'ready' once the loop runs")
    kernels_compiled: int = Field(description="kernels compiled so far in this start (0 when all came from the cache)")
    kernel: str = Field(description="the kernel being compiled now ('' = none)")
    elapsed: float = Field(description="seconds since the start began [s]")
    error: str = Field(default="", description="why the start failed ('' = it did not)")


class Health(Payload):
    """Liveness of the services; answered from the first second on, while the kernels compile."""

    status: Literal["starting", "ok", "degraded", "failed"] = Field(
        description="starting: the loop is not up yet (see `startup`); failed: it never will be"
    )
    loop_alive: bool
    scene: bool = Field(description="the viser scene is up")
    viser_port: int | None
    t: float
    startup: StartupStatus


# -- control settings -----------------------------------------------------------------------------
class EstimateScale(Payload):
    """Factors of the controller's model estimates (thesis 4.2 robustness test)."""

    M: float
    C: float
    D: float
    N: float
    Xi: float


class SMCSettings(Payload):
    """Sliding-mode controller (thesis 3.1), keys as in the [control.smc] TOML section."""

    model_config = ConfigDict(populate_by_name=True)

    lam: float = Field(alias="lambda", description="lambda of K_p = lambda R^T (eq. 3.18) [1/s]")
    c: float = Field(description="attitude gain (eq. 3.22) [1/s]")
    Kq: Vector6
    Kd: Vector12
    Ks: Vector12
    boundary_layer: float = Field(description="epsilon of sat(s / epsilon)")
    estimate_scale: EstimateScale
    tau_limit: float | None = Field(description="|tau_i| limit [N, N m]; null: none")


class KinematicSettings(Payload):
    """Kinematic control (thesis 3.2.1), keys as in [control.kinematic]."""

    vehicle_weight: float
    joint_weight_decay: float
    filter_zeta_d: bool
    zeta_filter_time_constants: Vector12
    damping_threshold: float
    damping_max: float
    max_ee_speed: float = Field(description="pilot's linear speed limit [m/s]")
    max_ee_rate: float = Field(description="pilot's angular rate limit [rad/s]")
    joint_margin: float
    clik_gain: float
    clik_max_error: Vector2
    singularity_threshold: float


class VehicleEventsSettings(Payload):
    """Event-based vehicle motion (thesis 3.2.2), keys as in [control.vehicle_events]."""

    ws_center: Vector3 = Field(description="O_s in F_b [m]")
    wi_radius: float
    psi_i_deg: float
    psi_s_deg: float
    k_lin: float
    k_ang: float
    k_roll_pitch: Vector2
    reference_filter_time_constants: Vector6
    velocity_limit: Vector6
    acceleration_limit: Vector6 = Field(description="bound on the rate of nu_d [m/s^2, rad/s^2]; 0: none")


class ControlSettings(Payload):
    """The live-tunable controller settings (``GET /api/control/settings``)."""

    control_period: float = Field(description="dt of the loop [s] (read-only: a server setting)")
    smc: SMCSettings
    kinematic: KinematicSettings
    vehicle_events: VehicleEventsSettings


# The physical range of every numeric control setting (per element for vectors), [lo, hi] inclusive,
# in the unit of the setting's description. The one place they are declared: the settings patch,
# the run overrides and the docs derive from it (a test checks the reference values lie inside).
SETTING_RANGES: dict[str, dict[str, tuple[float, float]]] = {
    "smc": {
        "lambda": (0.1, 50.0),  # 1/s
        "c": (0.1, 100.0),  # 1/s
        "Kq": (0.1, 100.0),  # 1/s
        "Kd": (0.1, 200.0),  # 1/s
        "Ks": (0.1, 500.0),  # m/s^2, rad/s^2
        "boundary_layer": (0.01, 10.0),
        "estimate_scale": (0.0, 3.0),  # each factor; 0 drops that estimate
        "tau_limit": (10.0, 1e5),  # N, N m; null: no limit
    },
    "kinematic": {
        "vehicle_weight": (1.0, 1e6),
        "joint_weight_decay": (0.5, 0.999),
        "zeta_filter_time_constants": (1e-3, 10.0),  # s
        "damping_threshold": (0.0, 1.0),
        "damping_max": (0.0, 1.0),
        "max_ee_speed": (1e-3, 1.0),  # m/s
        "max_ee_rate": (1e-3, 2.0),  # rad/s
        "joint_margin": (0.0, 0.3),  # rad
        "clik_gain": (0.0, 50.0),  # 1/s
        "clik_max_error": (0.0, 0.5),  # m, rad
        "singularity_threshold": (0.0, 1.0),
    },
    "vehicle_events": {
        "ws_center": (-3.0, 3.0),  # m
        "wi_radius": (0.01, 1.0),  # m
        "psi_i_deg": (0.5, 90.0),  # deg
        "psi_s_deg": (1.0, 180.0),  # deg
        "k_lin": (0.0, 10.0),  # 1/s
        "k_ang": (0.0, 10.0),  # 1/s
        "k_roll_pitch": (0.0, 10.0),  # 1/s
        "reference_filter_time_constants": (0.01, 100.0),  # s
        "velocity_limit": (0.0, 5.0),  # m/s, rad/s
        "acceleration_limit": (0.0, 100.0),  # m/s^2, rad/s^2; 0: none
    },
}


def limits(section: str, key: str) -> annotated_types.Interval:
    """The range of a setting (of each element, for a vector), as annotation metadata."""
    lo, hi = SETTING_RANGES[section][key]
    return annotated_types.Interval(ge=lo, le=hi)


def Len(n: int) -> annotated_types.Len:
    """Exactly ``n`` elements."""
    return annotated_types.Len(n, n)


class EstimateScalePatch(Request):
    """Any subset of :class:`EstimateScale`."""

    M: Annotated[float, limits("smc", "estimate_scale")] | None = None
    C: Annotated[float, limits("smc", "estimate_scale")] | None = None
    D: Annotated[float, limits("smc", "estimate_scale")] | None = None
    N: Annotated[float, limits("smc", "estimate_scale")] | None = None
    Xi: Annotated[float, limits("smc", "estimate_scale")] | None = None


class SMCPatch(Request):
    """Any subset of :class:`SMCSettings`; ``tau_limit: null`` removes the limit."""

    model_config = ConfigDict(populate_by_name=True)

    lam: Annotated[float, limits("smc", "lambda")] | None = Field(default=None, alias="lambda")
    c: Annotated[float, limits("smc", "c")] | None = None
    Kq: Annotated[list[Annotated[float, limits("smc", "Kq")]], Len(6)] | None = None
    Kd: Annotated[list[Annotated[float, limits("smc", "Kd")]], Len(12)] | None = None
    Ks: Annotated[list[Annotated[float, limits("smc", "Ks")]], Len(12)] | None = None
    boundary_layer: Annotated[float, limits("smc", "boundary_layer")] | None = None
    estimate_scale: EstimateScalePatch | None = None
    tau_limit: Annotated[float, limits("smc", "tau_limit")] | None = None


class KinematicPatch(Request):
    """Any subset of :class:`KinematicSettings`."""

    vehicle_weight: Annotated[float, limits("kinematic", "vehicle_weight")] | None = None
    joint_weight_decay: Annotated[float, limits("kinematic", "joint_weight_decay")] | None = None
    filter_zeta_d: bool | None = None
    zeta_filter_time_constants: (
        Annotated[list[Annotated[float, limits("kinematic", "zeta_filter_time_constants")]], Len(12)] | None
    ) = None
    damping_threshold: Annotated[float, limits("kinematic", "damping_threshold")] | None = None
    damping_max: Annotated[float, limits("kinematic", "damping_max")] | None = None
    max_ee_speed: Annotated[float, limits("kinematic", "max_ee_speed")] | None = None
    max_ee_rate: Annotated[float, limits("kinematic", "max_ee_rate")] | None = None
    joint_margin: Annotated[float, limits("kinematic", "joint_margin")] | None = None
    clik_gain: Annotated[float, limits("kinematic", "clik_gain")] | None = None
    clik_max_error: Annotated[list[Annotated[float, limits("kinematic", "clik_max_error")]], Len(2)] | None = None
    singularity_threshold: Annotated[float, limits("kinematic", "singularity_threshold")] | None = None


class VehicleEventsPatch(Request):
    """Any subset of :class:`VehicleEventsSettings`."""

    ws_center: Annotated[list[Annotated[float, limits("vehicle_events", "ws_center")]], Len(3)] | None = None
    wi_radius: Annotated[float, limits("vehicle_events", "wi_radius")] | None = None
    psi_i_deg: Annotated[float, limits("vehicle_events", "psi_i_deg")] | None = None
    psi_s_deg: Annotated[float, limits("vehicle_events", "psi_s_deg")] | None = None
    k_lin: Annotated[float, limits("vehicle_events", "k_lin")] | None = None
    k_ang: Annotated[float, limits("vehicle_events", "k_ang")] | None = None
    k_roll_pitch: Annotated[list[Annotated[float, limits("vehicle_events", "k_roll_pitch")]], Len(2)] | None = None
    reference_filter_time_constants: (
        Annotated[list[Annotated[float, limits("vehicle_events", "reference_filter_time_constants")]], Len(6)] | None
    ) = None
    velocity_limit: Annotated[list[Annotated[float, limits("vehicle_events", "velocity_limit")]], Len(6)] | None = None
    acceleration_limit: (
        Annotated[list[Annotated[float, limits("vehicle_events", "acceleration_limit")]], Len(6)] | None
    ) = None


class ControlSettingsPatch(Request):
    """``PATCH /api/control/settings``: the keys to change, each in its range (``SETTING_RANGES``)."""

    smc: SMCPatch | None = None
    kinematic: KinematicPatch | None = None
    vehicle_events: VehicleEventsPatch | None = None


class ScenarioControlOverrides(ControlSettingsPatch):
    """The ``control`` table of a run's overrides: the same keys and ranges as the settings patch."""

    kinematic_only: bool | None = None


class ScenarioCurrentOverrides(Request):
    """The ``current`` table of a run's overrides: the same bound as ``PUT /api/environment/current``."""

    velocity_inertial: CurrentVelocity | None = None


# -- scenarios and runs ---------------------------------------------------------------------------
class ScenarioInfo(Payload):
    """A shipped scenario file."""

    name: str
    file: str = Field(description="file name of its TOML")


class ScenarioList(Payload):
    """``GET /api/scenarios``."""

    scenarios: list[ScenarioInfo]


class RunRequest(Request):
    """``POST /api/runs``: run a shipped scenario headless, with TOML-shaped overrides."""

    scenario: SafeName = Field(description="a name from GET /api/scenarios")
    overrides: Annotated[dict[str, Any], AfterValidator(unicode_text)] = Field(
        default_factory=dict,
        description='merged over the scenario file, e.g. {"control": {"smc": {"lambda": 5}}}; '
        "control settings and the current obey the same ranges as the live settings",
    )


class RunInfo(Payload):
    """A scenario run and where it is."""

    id: str
    scenario: str
    overrides: dict[str, Any]
    status: RunStatus
    progress: float = Field(ge=0.0, le=1.0)
    created: float = Field(description="Unix time [s]")
    started: float | None
    finished: float | None
    metrics: dict[str, Any] | None = Field(description="the scenario's metrics once done")
    error: str | None = Field(description="why it failed or was interrupted")
    files: list[str] = Field(description="names for GET /api/runs/{id}/files/{name}")


class RunList(Payload):
    """``GET /api/runs``, newest first."""

    runs: list[RunInfo]
