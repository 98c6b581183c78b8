"""Every refusal is a 422 naming the field and the limit, and every payload model round-trips."""

from __future__ import annotations

import dataclasses
import inspect
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient
from pydantic import BaseModel
from test_server_helpers import claim, make_client

from server import models
from uvms.control.config import EstimateScale, KinematicConfig, SMCConfig, VehicleEventsConfig, WatchdogConfig


@pytest.fixture(scope="module")
def client(tmp_path_factory: pytest.TempPathFactory) -> Iterator[TestClient]:
    with make_client(tmp_path_factory.mktemp("runs")) as c:
        yield c


TOKEN = "<token>"
# (method, path, JSON body or raw text, the field the error must name, a word of its message)
CASES: list[tuple[str, str, Any, str, str]] = [
    ("post", "/api/teleop/command", '{"token": "<token>", "twist": [NaN, 0, 0, 0, 0, 0]}', "twist", "finite"),
    ("post", "/api/teleop/command", '{"token": "<token>", "twist": [0, Infinity, 0, 0, 0, 0]}', "twist", "finite"),
    ("post", "/api/teleop/command", {"token": TOKEN, "twist": [0, 0, 0, 0, 0]}, "twist", "6"),
    ("post", "/api/teleop/command", {"token": TOKEN, "twist": [0] * 7}, "twist", "6"),
    ("post", "/api/teleop/command", {"token": TOKEN, "twist": ["a", 0, 0, 0, 0, 0]}, "twist", "number"),
    ("post", "/api/teleop/command", {"token": TOKEN, "twist": [1e9, 0, 0, 0, 0, 0]}, "twist", "100"),
    ("post", "/api/teleop/command", {"token": TOKEN, "twist": [0] * 6, "frame": "moon"}, "frame", "tool"),
    ("post", "/api/teleop/command", {"token": TOKEN, "twist": [0] * 6, "seq": -1}, "seq", "0"),
    ("post", "/api/teleop/command", {"token": TOKEN, "twist": [0] * 6, "extra": 1}, "extra", "not permitted"),
    ("post", "/api/teleop/command", "{not json", "body", "JSON"),
    ("post", "/api/teleop/claim", {"pilot": "x" * 65}, "pilot", "64"),
    ("post", "/api/teleop/estop", {"engaged": "maybe"}, "engaged", "boolean"),
    ("put", "/api/environment/current", {"velocity": [4.0, 4.0, 0.0]}, "velocity", "5"),
    ("put", "/api/environment/current", {"velocity": [0.0, 0.0]}, "velocity", "3"),
    ("put", "/api/environment/current", '{"velocity": [NaN, 0, 0]}', "velocity", "finite"),
    ("put", "/api/environment/current", {"velocity": [6.0, 0.0, 0.0]}, "velocity", "5"),
    ("post", "/api/sim/step", {"count": 0}, "count", "1"),
    ("post", "/api/sim/step", {"count": 1001}, "count", "1000"),
    ("put", "/api/sim/speed", {"factor": 0.01}, "factor", "0.1"),
    ("put", "/api/sim/speed", {"factor": 1000}, "factor", "100"),
    ("put", "/api/sim/speed", {"factor": "fast"}, "factor", "max"),
    ("patch", "/api/control/settings", {"smc": {"lamda": 1.0}}, "lamda", "not permitted"),
    ("patch", "/api/control/settings", {"smc": {"lambda": -1.0}}, "lambda", "0.1"),
    ("patch", "/api/control/settings", {"smc": {"Kd": [1.0] * 11}}, "Kd", "12"),
    ("patch", "/api/control/settings", {"kinematic": {"max_ee_speed": 0.0}}, "max_ee_speed", "0.001"),
    ("patch", "/api/control/settings", {"kinematic": {"joint_weight_decay": 1.5}}, "joint_weight_decay", "0.999"),
    ("patch", "/api/control/settings", {"vehicle_events": {"psi_i_deg": 60.0}}, "psi_s_deg", "psi_i_deg <"),
    ("patch", "/api/control/settings", {"vehicle_events": {"wi_radius": 0.9}}, "wi_radius", "inside W_s"),
    ("patch", "/api/control/settings", {"vehicle_events": {"wi_radius": 3.0}}, "wi_radius", "1"),
    # issue 11, item 5: values of the right sign but no physical meaning, and loose types
    ("patch", "/api/control/settings", {"smc": {"lambda": 1e308}}, "lambda", "50"),
    ("patch", "/api/control/settings", {"smc": {"c": 1e300}}, "c", "100"),
    ("patch", "/api/control/settings", {"smc": {"Kq": [1e300] * 6}}, "Kq", "100"),
    ("patch", "/api/control/settings", {"smc": {"Kd": [0.0] * 12}}, "Kd", "0.1"),
    ("patch", "/api/control/settings", {"smc": {"Ks": [0.0] * 12}}, "Ks", "0.1"),
    ("patch", "/api/control/settings", {"smc": {"tau_limit": 1e-9}}, "tau_limit", "10"),
    ("patch", "/api/control/settings", {"smc": {"tau_limit": False}}, "tau_limit", "number"),
    ("patch", "/api/control/settings", {"kinematic": {"joint_margin": 10.0}}, "joint_margin", "0.3"),
    ("patch", "/api/control/settings", {"kinematic": {"max_ee_speed": 1e6}}, "max_ee_speed", "1"),
    ("patch", "/api/control/settings", {"kinematic": {"filter_zeta_d": "yes"}}, "filter_zeta_d", "boolean"),
    ("patch", "/api/control/settings", {"kinematic": {"clik_gain": "2"}}, "clik_gain", "number"),
    ("post", "/api/teleop/command", {"token": TOKEN, "twist": [True, 0, 0, 0, 0, 0]}, "twist", "number"),
    ("post", "/api/teleop/estop", {"engaged": 1}, "engaged", "boolean"),
    ("post", "/api/sim/step", {"count": 2.0}, "count", "integer"),
    ("post", "/api/teleop/claim", r'{"pilot": "\ud800"}', "pilot", "unicode"),
    ("post", "/api/runs", r'{"scenario": "x", "overrides": {"description": "\ud800"}}', "overrides", "unicode"),
    (
        "post",
        "/api/runs",
        {"scenario": "thesis-4.2-smc", "overrides": {"current": {"velocity_inertial": [50.0, 0, 0]}}},
        "velocity_inertial",
        "5",
    ),
    (
        "post",
        "/api/runs",
        {"scenario": "thesis-4.2-smc", "overrides": {"control": {"smc": {"lambda": 1e308}}}},
        "lambda",
        "50",
    ),
    (
        "post",
        "/api/runs",
        {"scenario": "thesis-4.2-smc", "overrides": {"control": {"kinematic": {"filter_zeta_d": 1}}}},
        "filter_zeta_d",
        "boolean",
    ),
    ("patch", "/api/control/settings", '{"smc": {"c": Infinity}}', "c", "finite"),
    ("post", "/api/runs", {"scenario": "../../etc/passwd"}, "scenario", "pattern"),
    ("post", "/api/runs", {"scenario": "no-such-scenario"}, "scenario", "unknown scenario"),
    ("post", "/api/runs", {"scenario": "thesis-4.2-smc", "overrides": {"duration": -1}}, "overrides", "duration"),
    ("post", "/api/runs", {"scenario": "thesis-4.2-smc", "overrides": {"model": "/etc/x.toml"}}, "model", "path"),
    ("post", "/api/runs", {"scenario": "thesis-4.2-smc", "overrides": {"nonsense": 1}}, "overrides", "nonsense"),
]


@pytest.mark.parametrize(("method", "path", "body", "field", "word"), CASES)
def test_bad_input_is_a_422_naming_the_field(
    client: TestClient, method: str, path: str, body: Any, field: str, word: str
) -> None:
    token = claim(client)
    if isinstance(body, str):
        kwargs: dict[str, Any] = {
            "content": body.replace(TOKEN, token),
            "headers": {"content-type": "application/json"},
        }
    else:
        kwargs = {"json": {k: token if v == TOKEN else v for k, v in body.items()}}
    r = client.request(method.upper(), path, **kwargs)
    assert r.status_code == 422, r.text
    detail = r.json()["detail"]
    assert any(field in map(str, d["loc"]) and word.lower() in d["msg"].lower() for d in detail), detail
    assert client.get("/api/health").json()["loop_alive"] is True


SECTIONS = {"smc": SMCConfig, "kinematic": KinematicConfig, "vehicle_events": VehicleEventsConfig,
            "watchdog": WatchdogConfig}  # fmt: skip


def test_settings_models_cover_every_library_setting() -> None:
    # the payload is the library's schema itself, and the patch is derived from it
    assert set(models.ControlSettings.model_fields) == {"control_period", *SECTIONS}
    ranges = models.setting_ranges()
    for section, config in SECTIONS.items():
        assert models.ControlSettings.model_fields[section].annotation is config
        library = {f.alias or n for n, f in config.model_fields.items()} - {"workspace_mesh"}
        names = set(config().model_dump())  # what GET sends
        # every library setting is an API setting, under its file name (one added to the library is exposed)
        assert names == library, (config.__name__, names ^ library)
        patch = getattr(models, config.__name__.replace("Config", "Patch"))
        assert {f.alias or n for n, f in patch.model_fields.items()} == library
        # ... and has a tuning range the reference value lies in
        for key, value in config().model_dump().items():
            for number in np.ravel(value if isinstance(value, list | float) else []):
                r = ranges[f"{section}.{key}"]
                assert r.min <= number <= r.max, (section, key, number, r)


STATE = {
    "tick": 3, "t": 0.024, "wall": 0.03, "xi": [0.0] * 3 + [1.0] + [0.0] * 9, "zeta": [0.0] * 12, "xi_d": [0.0] * 13,
    "ee_position": [1.4, 0.0, 0.07], "ee_quaternion": [1.0, 0.0, 0.0, 0.0], "ee_position_desired": [1.4, 0.0, 0.07],
    "ee_quaternion_desired": [1.0, 0.0, 0.0, 0.0], "ee_position_vehicle": [1.4, 0.0, 0.07], "inside_ws": True,
    "in_wi": False, "ws_signed_distance": 0.1, "linear_mode": "still", "angular_mode": "following",
    "linear_reason": "inside W_i", "angular_reason": "", "psi_be": 0.1, "tau": [1.0] * 12,
    "tau_saturated": [False] * 12, "joint_limit_margin": [0.5] * 6, "command": [0.0] * 6, "command_clipped": False,
    "zeta_d": [0.0] * 12, "W_diag": [1.0] * 12, "joint_stop": [False] * 6, "task_scale": 0.8,
    "command_limit": "reach: the end effector waits for the vehicle to follow", "hold_reason": "",
    "thrust": [12.5, -3.0], "thrust_saturated": [False, True],
    "command_seq": 7, "command_wall": 0.021, "current": [0.4, 0.1, 0.0], "estop": False, "paused": False,
    "diverged": False,
    "reason": "", "loop": {
        "target_rate": 125.0, "rate": 124.9, "tick_p50_ms": 0.2, "tick_p99_ms": 0.5, "tick_max_ms": 1.0,
        "overruns": 0, "late": 0, "ticks": 3, "speed": 1.0,
    },
}  # fmt: skip
FIELD = {"name": "psi_be", "type": "number", "shape": [], "unit": "rad", "doc": "the angle psi_be", "hud": "psi_be"}
STARTUP = {"phase": "compiling", "kernels_compiled": 12, "kernel": "uvms.dynamics.bodies.terms", "elapsed": 4.0}
SMC = {
    "lambda": 6.0, "c": 16.0, "Kq": [10.0] * 6, "Kd": [10.0] * 12, "Ks": [50.0] * 12, "boundary_layer": 0.9,
    "estimate_scale": {"M": 0.9, "C": 1.2, "D": 1.3, "N": 0.75, "Xi": 0.0}, "tau_limit": None,
}  # fmt: skip
KINEMATIC = {
    "vehicle_weight": 4000.0, "joint_weight_decay": 0.97, "filter_zeta_d": False,
    "zeta_filter_time_constants": [0.1] * 12, "damping_threshold": 0.02, "damping_max": 0.05,
    "max_ee_speed": 0.5, "max_ee_rate": 0.5, "joint_margin": 0.02, "clik_gain": 2.0,
    "clik_max_error": [0.02, 0.035], "singularity_threshold": 0.3,
}  # fmt: skip
VEHICLE = {
    "ws_center": [1.35, 0.0, -0.2], "wi_radius": 0.13, "psi_i_deg": 10.0, "psi_s_deg": 50.0, "k_lin": 0.4,
    "k_ang": 0.05, "k_roll_pitch": [1.0, 1.0], "reference_filter_time_constants": [1.0] * 6,
    "velocity_limit": [2.0] * 6, "acceleration_limit": [0.0] * 6,
}  # fmt: skip
WATCHDOG = {"max_ee_error": 0.25, "max_joint_error": 0.0, "max_vehicle_speed": 3.0, "max_vehicle_rate": 1.0,
            "max_joint_rate": 4.0}  # fmt: skip
SECTION_EXAMPLES = {"smc": SMC, "kinematic": KINEMATIC, "vehicle_events": VEHICLE, "watchdog": WATCHDOG}
RUN = {
    "id": "0" * 32, "scenario": "thesis-4.2-smc", "overrides": {"duration": 1.0}, "status": "done", "progress": 1.0,
    "created": 1.0, "started": 2.0, "finished": 3.0, "metrics": {"diverged": False}, "error": None,
    "files": ["metrics.json"],
}  # fmt: skip
BOUND = {"limit": 0.1, "source": "thesis 4.3"}
SWEEP = {
    "name": "smoke", "title": "smoke", "description": "2x2", "scenario": "thesis-4.3-total",
    "fields": ["control.smc.estimate_scale.M"], "metric": "ee_position_error_max_m", "bound": 0.1, "planned": 4,
    "done": 4, "files": ["summary.png", "results.csv"],
}  # fmt: skip
EXAMPLES: dict[type[BaseModel], dict[str, Any]] = {
    models.ErrorItem: {"loc": ["body", "twist", 0], "msg": "Input should be a finite number", "type": "finite_number"},
    models.ErrorResponse: {"detail": [{"loc": ["body"], "msg": "m", "type": "t"}]},
    models.ClaimRequest: {"pilot": "alice", "force": True},
    models.ClaimResponse: {"token": "abc", "pilot": "alice", "took_over_from": "bob", "idle_expiry": 30.0},
    models.ReleaseRequest: {"token": "abc"},
    models.LeaseStatus: {
        "held": True,
        "pilot": "alice",
        "held_for": 2.5,
        "idle_for": 1.0,
        "expires_in": 29.0,
        "yours": False,
        "revoked": "",
    },
    models.TwistMessage: {"twist": [0.1, 0, 0, 0, 0, -0.2], "frame": "vehicle", "seq": 4},
    models.TeleopFrame: {"twist": [0.1, 0, 0, 0, 0, -0.2], "frame": "vehicle", "seq": 4, "sent": 12.5},
    models.TeleopCommand: {"twist": [0.1, 0, 0, 0, 0, 0], "frame": "world", "seq": None, "token": "abc"},
    models.CommandAck: {
        "seq": 1,
        "twist": [0.5, 0, 0, 0, 0, 0],
        "frame": "tool",
        "clipped": True,
        "max_ee_speed": 0.5,
        "max_ee_rate": 0.5,
        "estop": False,
    },
    models.LeaseRevoked: {"reason": "taken over by 'bob'"},
    models.WsError: {"status": 422, "detail": [{"loc": ["body", "twist"], "msg": "m", "type": "too_short"}]},
    models.EstopRequest: {"engaged": False},
    models.EstopStatus: {"engaged": True, "tick": 10, "t": 0.08},
    models.LoopStats: STATE["loop"],
    models.SimStatus: {"t": 1.0, "paused": True, "diverged": True, "reason": "blew up", "speed": None},
    models.StepRequest: {"count": 10},
    models.SpeedRequest: {"factor": "max"},
    models.CurrentRequest: {"kind": "gauss_markov", "gauss_markov": {"seed": 3, "speed": {"sigma": 0.1}}},
    models.CurrentState: {"velocity": [0.4, 0.1, 0.0], "setting": {"kind": "depth_profile"}},
    models.StateSnapshot: STATE,
    models.PublishedState: {k: v for k, v in STATE.items() if k in models.PublishedState.model_fields},
    models.TelemetryField: FIELD,
    models.TelemetryFields: {"fields": [FIELD]},
    models.StartupStatus: STARTUP,
    models.Health: {
        "status": "ok",
        "loop_alive": True,
        "scene": True,
        "viser_port": 8080,
        "t": 1.0,
        "startup": STARTUP,
    },
    EstimateScale: SMC["estimate_scale"],
    SMCConfig: SMC,
    KinematicConfig: KINEMATIC,
    VehicleEventsConfig: VEHICLE,
    WatchdogConfig: WATCHDOG,
    models.ControlSettings: {
        "control_period": 0.008,
        "smc": SMC,
        "kinematic": KINEMATIC,
        "vehicle_events": VEHICLE,
        "watchdog": WATCHDOG,
    },
    models.EstimateScalePatch: {"M": 1.0},
    models.SMCPatch: {"lambda": 3.0, "tau_limit": None},
    models.KinematicPatch: {"max_ee_speed": 0.3},
    models.VehicleEventsPatch: {"ws_center": [1.3, 0.0, -0.2]},
    models.WatchdogPatch: {"max_ee_error": 0.5},
    models.ControlSettingsPatch: {"smc": {"c": 10.0}, "vehicle_events": {"k_lin": 0.5}, "preset": "thesis"},
    models.SettingRange: {"min": 0.1, "max": 50.0, "unit": "1/s", "length": None},
    models.SettingRanges: {"ranges": {"smc.Kd": {"min": 0.1, "max": 200.0, "unit": "1/s", "length": 12}}},
    models.ScenarioControlOverrides: {"kinematic_only": True, "smc": {"tau_limit": 4000.0}},
    models.ScenarioInfo: {"name": "thesis-4.2-smc", "file": "thesis-4.2-smc.toml"},
    models.ScenarioList: {"scenarios": [{"name": "a", "file": "a.toml"}]},
    models.RunRequest: {"scenario": "thesis-4.2-smc", "overrides": {"control": {"smc": {"lambda": 5.0}}}},
    models.RunInfo: RUN,
    models.RunList: {"runs": [RUN]},
    models.MetricBound: BOUND,
    models.MetricsInfo: {"units": {"ee_position_error_max_m": "m"}, "bounds": {"thesis-4.3-total": {"x": BOUND}}},
    models.SweepInfo: SWEEP,
    models.SweepList: {"sweeps": [SWEEP]},
    models.SweepDetail: {"sweep": SWEEP, "rows": [{"run": 0, "control.smc.estimate_scale.M": 0.9}], "truncated": False},
}


def test_every_payload_model_round_trips() -> None:
    payloads = {
        obj for _, obj in inspect.getmembers(models, inspect.isclass)
        if issubclass(obj, models.Payload) and obj not in (models.Payload, models.Request)
    }  # fmt: skip
    # every payload model needs an example here, and so do the library's settings models the payloads carry
    # (the current's request is the library's CurrentConfig with the `velocity` shorthand)
    carried = set(SECTIONS.values()) | {EstimateScale, models.CurrentRequest}
    assert payloads | carried == set(EXAMPLES), "every payload model needs an example"
    for model, example in EXAMPLES.items():
        obj = model.model_validate(example)
        text = obj.model_dump_json(by_alias=True)
        assert model.model_validate_json(text) == obj, model.__name__
        assert model.model_validate(obj.model_dump(by_alias=True)) == obj, model.__name__


def test_the_state_carries_every_telemetry_field_and_matches_its_schema(tmp_path) -> None:
    from test_server_helpers import make_client

    from server.state import state_model
    from uvms import Simulation, Telemetry
    from uvms.telemetry import FIELDS

    # every Telemetry field but the poses goes out under its own name; the poses as position + quaternion
    poses = {f.name for f in FIELDS if f.kind == "pose"}
    assert poses == {"ee_pose", "ee_pose_desired", "ee_pose_reference"}
    assert {f.name for f in FIELDS} == set(Telemetry._fields)
    assert set(Telemetry._fields) - poses <= set(models.StateSnapshot.model_fields)
    for pose in ("ee_pose", "ee_pose_desired"):
        for part in ("position", "quaternion"):
            assert pose.replace("pose", part) in models.StateSnapshot.model_fields
    with make_client(tmp_path) as c:
        svc = c.app.state.services  # type: ignore[attr-defined]
        assert c.get("/api/state").status_code == 200
        snap, text = svc.cache.get()
        sent = models.StateSnapshot.model_validate_json(text)
        # the hot path's msgspec JSON is what the pydantic schema would send (the loop statistics are
        # read later), with the loop's W_s (the server's process holds only its mesh: server.views)
        workspace = Simulation(config=svc.loop.config).workspace
        expected = state_model(dataclasses.replace(snap, workspace=workspace), svc.loop)
        assert sent == expected.model_copy(update={"loop": sent.loop})
