"""Every JSON payload that crosses the wire: the single source of truth for REST, WebSocket and tests.

Numbers are finite everywhere (``allow_inf_nan=False``), vectors have fixed lengths, and units
and frames are in the field descriptions, so the OpenAPI schema at /docs is the reference.
What a client sends is parsed strictly (:class:`Request`): no ``"yes"`` for a bool, no ``true``
for a number, no text that is not valid Unicode. The control settings are the library's schema
(``uvms.control.config``: one declaration per setting, with its unit and tuning range); the
settings patch, the run overrides and the reported ranges are derived from it.
Frames: F_0 inertial with z up, F_b the vehicle frame at the manipulator base, F_e the tool.
Quaternions are scalar-first [w, x, y, z].
"""

from __future__ import annotations

import functools
from collections.abc import Iterable
from typing import Annotated, Any, Literal, Self

import annotated_types
from pydantic import AfterValidator, BaseModel, ConfigDict, Field, StringConstraints, create_model, model_validator
from pydantic.fields import FieldInfo

from uvms.control.config import (
    MAX_CURRENT_SPEED,
    REFERENCE_JOINTS,
    ControlConfig,
    CurrentConfig,
    EstimateScale,
    KinematicConfig,
    Preset,
    Schema,
    SMCConfig,
    Vector,
    VehicleEventsConfig,
    WatchdogConfig,
    tunable,
    tuning_range,
    unit,
)
from uvms.telemetry import MODEL_SIZES, WIRE, Column

Frame = Literal["tool", "vehicle", "world"]
RunStatus = Literal["queued", "running", "done", "failed", "interrupted", "cancelled"]

# A pilot's twist component: finite and bounded so that its norm cannot overflow; anything above
# the configured maxima (well below this bound) is clipped, not refused.
TWIST_COMPONENT_BOUND = 100.0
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
Vector3 = Annotated[list[float], Field(min_length=3, max_length=3)]
Vector6 = Annotated[list[float], Field(min_length=6, max_length=6)]
Quaternion = Annotated[list[float], Field(min_length=4, max_length=4, description="scalar-first [w, x, y, z]")]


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


class TeleopFrame(TwistMessage):
    """A message of the teleop WebSocket: a twist, stamped with when the client sent it."""

    sent: float | None = Field(
        None,
        ge=0.0,
        le=1e9,
        allow_inf_nan=False,
        description=(
            "when the client sent it [s], on its own monotonic clock (any origin, e.g. the browser's "
            "performance.now() / 1000): the deadman then counts from the sending, so a message that sat "
            "queued (a stalled network or server) longer than the deadman is dropped, not applied"
        ),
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
        default=False,
        description=(
            "it waited longer than the deadman before it was handled, counted from its `sent` where the "
            "client stamps it, else from its receipt: dropped, not applied"
        ),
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


class CurrentRequest(CurrentConfig):
    """``PUT /api/environment/current``: the model of the current, as a file's [current] table.

    ``kind`` = "constant" (``velocity_inertial``), "gauss_markov" (``gauss_markov``: seed and the
    speed, horizontal and vertical angle processes) or "depth_profile" (``depth_profile``: depths
    and v_c at each); keys left out take their defaults. ``velocity`` alone is short for a
    constant current. Every speed at most 5 m/s.
    """

    velocity: CurrentVelocity | None = Field(
        default=None, description="shorthand for kind constant with this velocity_inertial (no other key then)"
    )

    def setting(self) -> CurrentConfig:
        """The model of the current this request asks for."""
        if self.velocity is None:
            return CurrentConfig.model_validate(self.model_dump(exclude={"velocity"}))
        return CurrentConfig(kind="constant", velocity_inertial=self.velocity)  # type: ignore[arg-type]

    @model_validator(mode="after")
    def _velocity_alone(self) -> Self:
        if self.velocity is not None and self.model_fields_set - {"velocity"}:
            raise ValueError("give either velocity or the keys of the [current] table, not both")
        return self


class CurrentState(Payload):
    """The ocean current the plant sees, and its model."""

    velocity: Vector3 = Field(description="v_c at the vehicle now, in F_0 [m/s]")
    setting: CurrentConfig = Field(description="the model of the current (as PUT takes it)")


class PublishedState(Payload):
    """The loop's part of a published state (:class:`StateSnapshot` adds the telemetry's)."""

    tick: int = Field(description="loop ticks since start: a new value means a new state")
    wall: float = Field(description="wall-clock time since the loop started, when this state was published [s]")
    command_seq: int | None = Field(description="`seq` of the pilot command this state was computed with")
    command_wall: float | None = Field(
        description="when the server received that command, on the `wall` clock [s] (null: none)"
    )
    estop: bool
    paused: bool
    diverged: bool
    reason: str
    loop: LoopStats


def _telemetry_field(c: Column) -> tuple[Any, Any]:
    """The pydantic type and field of one telemetry key (``uvms.telemetry.Column``)."""
    description = f"{c.doc} [{c.unit}]" if c.unit else c.doc
    if not c.shape:
        return c.type, Field(description=description)
    (n,) = c.shape
    if n < 0:  # a size of the model served (one per thruster, per joint, ...: uvms.telemetry.MODEL_SIZES)
        return list[c.type], Field(description=f"{description}; {MODEL_SIZES[n]}")  # type: ignore[name-defined]
    return list[c.type], Field(min_length=n, max_length=n, description=description)  # type: ignore[name-defined]


def state_snapshot_model(columns: Iterable[Column] = WIRE) -> type[PublishedState]:
    """The state payload: :class:`PublishedState` and a key for each telemetry column (``uvms.telemetry``)."""
    fields: dict[str, Any] = {c.name: _telemetry_field(c) for c in columns}
    return create_model("StateSnapshot", __base__=PublishedState, __doc__=STATE_DOC, **fields)


STATE_DOC = """One published state of the loop (``GET /api/state`` and each ``/api/state/ws`` message).

Its telemetry keys are generated from the registry in ``uvms.telemetry`` (a pose goes out as a
position and a quaternion); their shapes, units and meanings are there, and at /api/state/fields.
"""
StateSnapshot = state_snapshot_model()


JsonType = Literal["number", "flag", "text"]
_JSON_TYPES: dict[type, JsonType] = {float: "number", bool: "flag", str: "text"}


class TelemetryField(Payload):
    """One telemetry key of the state payload, as declared in ``uvms.telemetry``."""

    name: str
    type: JsonType = Field(description="JSON type of the value or of each of its items")
    shape: list[int] = Field(
        description="[] for a scalar, [n] for a list of n; a negative n is a size of the model served: "
        + ", ".join(f"[{k}] {v}" for k, v in MODEL_SIZES.items())
    )
    unit: str = Field(description="'' for a flag, a word or a ratio")
    doc: str = Field(description="what it means")
    hud: str = Field(description="its label on the pilot's HUD ('' = not shown there)")


class TelemetryFields(Payload):
    """The telemetry keys of the state payload (``GET /api/state/fields``): what the HUD shows and how."""

    fields: list[TelemetryField]

    @classmethod
    def of(cls, columns: Iterable[Column]) -> TelemetryFields:
        """The list for these telemetry columns (``uvms.telemetry.wire_columns``)."""
        return cls(
            fields=[
                TelemetryField(
                    name=c.name, type=_JSON_TYPES[c.type], shape=list(c.shape), unit=c.unit, doc=c.doc, hud=c.hud
                )
                for c in columns
            ]
        )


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
    priority: str = Field(
        default="",
        description="the scheduling priority of the loop process and of the server's, and why a higher one was "
        "refused (setting `priority`)",
    )
    startup: StartupStatus


# -- control settings -----------------------------------------------------------------------------
# The settings are declared once, in ``uvms.control.config`` (defaults, units, bounds, tuning
# ranges, file names): the payloads below are those models or are derived from them.


class ControlSettings(Payload):
    """The live-tunable controller settings (``GET /api/control/settings``), keys as in the TOML's [control.*]."""

    control_period: float = Field(description="dt of the loop [s] (read-only: a server setting)")
    smc: SMCConfig
    kinematic: KinematicConfig
    vehicle_events: VehicleEventsConfig
    watchdog: WatchdogConfig


def _tuning_interval(name: str, field: FieldInfo) -> annotated_types.Interval:
    lo_hi = tuning_range(field)
    if lo_hi is None:
        raise TypeError(f"setting {name} has no tuning range")  # a schema bug: every number needs one
    return annotated_types.Interval(ge=lo_hi[0], le=lo_hi[1])


def _patch_type(name: str, field: FieldInfo) -> Any:
    """What a patch may send for one setting: its type, within its tuning range, or null (= leave it)."""
    kind = field.annotation
    vector = next((m for m in field.metadata if isinstance(m, Vector)), None)
    if isinstance(kind, type) and issubclass(kind, Schema):
        return patch_model(kind) | None
    if vector is not None:
        element = Annotated[float, _tuning_interval(name, field)]
        if vector.per_joint:  # its length is the served model's: checked against it (ControlConfig.from_table)
            return list[element] | None
        return Annotated[list[element], annotated_types.Len(vector.n, vector.n)] | None
    if kind is bool:
        return bool | None
    return Annotated[float, _tuning_interval(name, field)] | None


@functools.cache
def patch_model(schema: type[Schema], include: frozenset[str] | None = None) -> type[Request]:
    """The partial-update model of a settings model: every (tunable) setting optional, within its tuning range.

    The name is the schema's with ``Patch`` for ``Config`` (``SMCConfig`` -> ``SMCPatch``). A key
    left out or sent as null keeps its value, except for a setting that may itself be null
    (``tau_limit: null``: no limit), which null sets.
    """
    fields: dict[str, Any] = {
        name: (_patch_type(name, field), Field(default=None, alias=field.alias, description=field.description))
        for name, field in schema.model_fields.items()
        if tunable(field) and (include is None or name in include)
    }
    name = schema.__name__.removesuffix("Config") + "Patch"
    doc = f"Any subset of :class:`{schema.__name__}`, each setting within its tuning range."
    return create_model(name, __base__=Request, __doc__=doc, **fields)


# the sections of ``ControlConfig`` a client may change live (the period is a server setting, the
# current has its own endpoint)
LIVE_SECTIONS = frozenset({"smc", "kinematic", "vehicle", "watchdog"})
EstimateScalePatch = patch_model(EstimateScale)
SMCPatch = patch_model(SMCConfig)
KinematicPatch = patch_model(KinematicConfig)
VehicleEventsPatch = patch_model(VehicleEventsConfig)
WatchdogPatch = patch_model(WatchdogConfig)


class ControlSettingsPatch(patch_model(ControlConfig, LIVE_SECTIONS)):  # type: ignore[misc]
    """``PATCH /api/control/settings``: the keys to change, each within its tuning range.

    ``preset: "thesis"`` first switches every addition beyond the thesis off, as in a file.
    """

    preset: Preset | None = Field(default=None, description="lay this preset under the other keys, as a file does")


class ScenarioControlOverrides(ControlSettingsPatch):
    """The ``control`` table of a run's overrides: the same keys and ranges as the settings patch."""

    kinematic_only: bool | None = None


class SettingRange(Payload):
    """What a live change may set a setting to."""

    min: float = Field(description="smallest value (of each entry, for a vector)")
    max: float = Field(description="largest value")
    unit: str = Field(description="e.g. 1/s ('' = none)")
    length: int | None = Field(description="entries of a vector (null: a number)")


class SettingRanges(Payload):
    """``GET /api/control/settings/ranges``: every live-tunable number, keyed by its dotted name."""

    ranges: dict[str, SettingRange] = Field(description='e.g. "smc.lambda", "smc.estimate_scale.M"')


def setting_ranges(
    schema: type[Schema] = ControlConfig, prefix: str = "", n_joints: int = REFERENCE_JOINTS
) -> dict[str, SettingRange]:
    """The tuning range of every live-tunable number of ``schema`` (default: the live sections), for n joints."""
    out: dict[str, SettingRange] = {}
    for name, field in schema.model_fields.items():
        if not tunable(field) or (schema is ControlConfig and name not in LIVE_SECTIONS):
            continue
        key = prefix + (field.alias or name)
        kind = field.annotation
        if isinstance(kind, type) and issubclass(kind, Schema):
            out.update(setting_ranges(kind, key + ".", n_joints))
        elif kind is not bool:
            interval = _tuning_interval(name, field)
            vector = next((m.length(n_joints) for m in field.metadata if isinstance(m, Vector)), None)
            out[key] = SettingRange(min=interval.ge, max=interval.le, unit=unit(field), length=vector)  # type: ignore[arg-type]
    return out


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


class MetricBound(Payload):
    """An upper bound on a metric, and where it comes from."""

    limit: float = Field(description="the largest value that meets it, in the metric's unit")
    source: str = Field(description="the thesis' section and figures, or our pilot's course")


class MetricsInfo(Payload):
    """``GET /api/metrics``: what the runs' metrics mean."""

    units: dict[str, str] = Field(description="metric -> unit ('' for a pure number)")
    bounds: dict[str, dict[str, MetricBound]] = Field(description="shipped scenario -> metric -> bound")


class SweepInfo(Payload):
    """A sweep found in the run store's ``sweeps/`` folder (``uvms sweep ... --out <runs_dir>/sweeps/NAME``)."""

    name: str = Field(description="its folder, for GET /api/sweeps/{name}")
    title: str = Field(description="the sweep file's name")
    description: str
    scenario: str
    fields: list[str] = Field(description="the swept scenario fields, dotted")
    metric: str = Field(description="the metric of the summary plot")
    bound: float | None = Field(description="the bound drawn on it, in the metric's unit")
    planned: int = Field(ge=0, description="runs in the plan")
    done: int = Field(ge=0, description="runs finished")
    files: list[str] = Field(description="names for GET /api/sweeps/{name}/files/{file}")


class SweepList(Payload):
    """``GET /api/sweeps``."""

    sweeps: list[SweepInfo]


class SweepDetail(Payload):
    """``GET /api/sweeps/{name}``: the sweep and its table, one row per finished run."""

    sweep: SweepInfo
    rows: list[dict[str, Any]] = Field(description="run, the swept fields, the metrics (at most 2000 rows)")
    truncated: bool = Field(description="more rows than sent: results.csv has them all")
