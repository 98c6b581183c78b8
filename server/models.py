"""Every JSON payload that crosses the wire: the single source of truth for REST, WebSocket and tests.

Numbers are finite everywhere (``allow_inf_nan=False``), vectors have fixed lengths, and units
and frames are in the field descriptions, so the OpenAPI schema at /docs is the reference.
Frames: F_0 inertial with z up, F_b the vehicle frame at the manipulator base, F_e the tool.
Quaternions are scalar-first [w, x, y, z].
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, StringConstraints, field_validator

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
Token = Annotated[str, StringConstraints(min_length=1, max_length=128)]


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


class Payload(BaseModel):
    """Base of every payload: unknown keys and non-finite numbers are refused."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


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
class ClaimRequest(Payload):
    """Ask for the pilot's lease."""

    pilot: Annotated[str, StringConstraints(min_length=1, max_length=64)] = Field(
        default="pilot", description="a label shown to the others"
    )
    force: bool = Field(default=False, description="take the lease over from the current holder (who is notified)")


class ClaimResponse(Payload):
    """The lease granted: send ``token`` with every command."""

    token: str
    pilot: str
    took_over_from: str | None = Field(default=None, description="the pilot displaced by a forced claim")


class ReleaseRequest(Payload):
    """Give the lease back (the commanded twist goes to zero)."""

    token: Token


class LeaseStatus(Payload):
    """Who holds the lease."""

    held: bool
    pilot: str | None = None
    held_for: float | None = Field(default=None, description="seconds since the lease was granted")


class TwistMessage(Payload):
    """A pilot command: one end-effector twist, also the message of the teleop WebSocket."""

    twist: Twist
    frame: Frame = Field(default="tool", description="axes the twist is written in: tool F_e, vehicle F_b or world F_0")
    seq: int | None = Field(
        None, ge=0, description="client sequence number, echoed as `command_seq` by the first state that used it"
    )


class TeleopCommand(TwistMessage):
    """``POST /api/teleop/command``: a twist with the lease token."""

    token: Token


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


class LeaseRevoked(Payload):
    """Sent on the teleop WebSocket before it is closed because another pilot took the lease over."""

    type: Literal["revoked"] = "revoked"
    reason: str


class WsError(Payload):
    """Sent on a WebSocket when a message was refused (the connection stays open)."""

    type: Literal["error"] = "error"
    status: int = Field(description="the HTTP status the same request would get over REST")
    detail: list[ErrorItem]


class EstopRequest(Payload):
    """Engage (default) or release the emergency stop."""

    engaged: bool = True


class EstopStatus(Payload):
    """While engaged, pilot twists are ignored and the vehicle holds its position."""

    engaged: bool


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


class StepRequest(Payload):
    """Advance a paused simulation by ``count`` control periods with the pilot's current command."""

    count: int = Field(default=1, ge=1, le=MAX_STEPS_PER_REQUEST)


class SpeedRequest(Payload):
    """Simulation seconds per wall second, or "max" for as fast as the machine allows."""

    factor: Annotated[float, Field(ge=MIN_SPEED_FACTOR, le=MAX_SPEED_FACTOR)] | Literal["max"]


class CurrentRequest(Payload):
    """The ocean current v_c in F_0 [m/s], norm at most 5 m/s."""

    velocity: Vector3

    @field_validator("velocity")
    @classmethod
    def _bounded_speed(cls, v: list[float]) -> list[float]:
        speed = sum(x * x for x in v) ** 0.5
        if speed > MAX_CURRENT_SPEED:
            raise ValueError(f"the current's speed must be <= {MAX_CURRENT_SPEED} m/s, got {speed:.4g}")
        return v


class CurrentState(Payload):
    """The ocean current the plant sees."""

    velocity: Vector3


class StateSnapshot(Payload):
    """One published state of the loop (``GET /api/state`` and each ``/api/state/ws`` message)."""

    tick: int = Field(description="loop ticks since start: a new value means a new state")
    t: float = Field(description="simulation time [s]")
    wall: float = Field(description="wall-clock time since the loop started, when this state was published [s]")
    xi: Vector13 = Field(description="[p_0b (3) m, Q_0b (4), q (6) rad]")
    zeta: Vector12 = Field(description="[body twist of F_b (6), q_dot (6)]")
    xi_d: Vector13 = Field(description="reference configuration")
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
    tau: Vector12 = Field(description="generalised forces [N, N m]")
    tau_saturated: Flags12
    joint_limit_margin: Vector6 = Field(description="distance of each joint to its nearest limit [rad]")
    command: Vector6 = Field(description="the twist resolved this period, tool frame")
    command_clipped: bool
    command_seq: int | None = Field(description="`seq` of the pilot command this state was computed with")
    current: Vector3 = Field(description="ocean current v_c in F_0 [m/s]")
    estop: bool
    paused: bool
    diverged: bool
    reason: str
    loop: LoopStats


class Health(Payload):
    """Liveness of the services."""

    status: Literal["ok", "degraded"]
    loop_alive: bool
    scene: bool = Field(description="the viser scene is up")
    viser_port: int | None
    t: float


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


class EstimateScalePatch(Payload):
    """Any subset of :class:`EstimateScale`."""

    M: float | None = None
    C: float | None = None
    D: float | None = None
    N: float | None = None
    Xi: float | None = None


class SMCPatch(Payload):
    """Any subset of :class:`SMCSettings`; ``tau_limit: null`` removes the limit."""

    model_config = ConfigDict(populate_by_name=True)

    lam: float | None = Field(default=None, alias="lambda")
    c: float | None = None
    Kq: Vector6 | None = None
    Kd: Vector12 | None = None
    Ks: Vector12 | None = None
    boundary_layer: float | None = None
    estimate_scale: EstimateScalePatch | None = None
    tau_limit: float | None = None


class KinematicPatch(Payload):
    """Any subset of :class:`KinematicSettings`."""

    vehicle_weight: float | None = None
    joint_weight_decay: float | None = None
    filter_zeta_d: bool | None = None
    zeta_filter_time_constants: Vector12 | None = None
    damping_threshold: float | None = None
    damping_max: float | None = None
    max_ee_speed: float | None = None
    max_ee_rate: float | None = None
    joint_margin: float | None = None
    clik_gain: float | None = None
    clik_max_error: Vector2 | None = None
    singularity_threshold: float | None = None


class VehicleEventsPatch(Payload):
    """Any subset of :class:`VehicleEventsSettings`."""

    ws_center: Vector3 | None = None
    wi_radius: float | None = None
    psi_i_deg: float | None = None
    psi_s_deg: float | None = None
    k_lin: float | None = None
    k_ang: float | None = None
    k_roll_pitch: Vector2 | None = None
    reference_filter_time_constants: Vector6 | None = None
    velocity_limit: Vector6 | None = None
    acceleration_limit: Vector6 | None = None


class ControlSettingsPatch(Payload):
    """``PATCH /api/control/settings``: the keys to change, checked like a parameter file's."""

    smc: SMCPatch | None = None
    kinematic: KinematicPatch | None = None
    vehicle_events: VehicleEventsPatch | None = None


# -- scenarios and runs ---------------------------------------------------------------------------
class ScenarioInfo(Payload):
    """A shipped scenario file."""

    name: str
    file: str = Field(description="file name of its TOML")


class ScenarioList(Payload):
    """``GET /api/scenarios``."""

    scenarios: list[ScenarioInfo]


class RunRequest(Payload):
    """``POST /api/runs``: run a shipped scenario headless, with TOML-shaped overrides."""

    scenario: SafeName = Field(description="a name from GET /api/scenarios")
    overrides: dict[str, Any] = Field(
        default_factory=dict, description='merged over the scenario file, e.g. {"control": {"smc": {"lambda": 5}}}'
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
