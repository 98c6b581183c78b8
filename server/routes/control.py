"""The live-tunable controller settings: read them all, change any subset, restore the defaults.

A patch is checked twice: each key against its range (``models.SETTING_RANGES``, strict types),
then the whole as a parameter file's [control] section (e.g. psi_i_deg < psi_s_deg, W_i inside
W_s). Changing takes the lease holder's token or the API key.
"""

from __future__ import annotations

import math
from typing import Annotated, Any

import numpy as np
from fastapi import APIRouter, Depends
from pydantic import BaseModel

from server.auth import REFUSALS, Control
from server.models import (
    ControlSettings,
    ControlSettingsPatch,
    ErrorResponse,
    KinematicSettings,
    SMCSettings,
    VehicleEventsSettings,
)
from server.services import Services, await_action, error, services, uvms_error_loc
from uvms import ConfigError, ControlConfig, WorkspaceError

router = APIRouter(prefix="/api/control", tags=["control"])

Svc = Annotated[Services, Depends(services)]


def settings_payload(config: ControlConfig) -> ControlSettings:
    """The API's view of a :class:`ControlConfig`: the TOML section and key names."""
    plain = config.as_dict()
    smc = dict(plain["smc"])
    smc["lambda"] = smc.pop("lam")
    vehicle = dict(plain["vehicle"])
    # as in the TOML: 0 stands for "no limit" (JSON has no infinity)
    vehicle["acceleration_limit"] = [0.0 if math.isinf(a) else a for a in vehicle["acceleration_limit"]]
    # only the settings the API has a range for (a library setting added later is not exposed yet)
    sections: dict[str, tuple[dict[str, Any], type[BaseModel]]] = {
        "smc": (smc, SMCSettings), "kinematic": (plain["kinematic"], KinematicSettings),
        "vehicle_events": (vehicle, VehicleEventsSettings),
    }  # fmt: skip
    payload: dict[str, Any] = {"control_period": config.dt}
    for name, (values, model) in sections.items():
        known = {f.alias or k for k, f in model.model_fields.items()}
        payload[name] = {k: v for k, v in values.items() if k in known}
    return ControlSettings.model_validate(payload)


def patch_table(body: ControlSettingsPatch) -> dict[str, Any]:
    """The TOML-shaped table ``ControlConfig.from_table`` checks: only the keys the client sent."""
    table = body.model_dump(exclude_unset=True, by_alias=True)
    smc = table.get("smc")
    if smc is not None and "tau_limit" in smc and smc["tau_limit"] is None:
        smc["tau_limit"] = 0.0  # the file format's way of saying "no limit"
    # an explicit null anywhere else means "leave it", like an absent key
    return {"control": _without_nulls(table)}


def _without_nulls(table: dict[str, Any]) -> dict[str, Any]:
    return {k: _without_nulls(v) if isinstance(v, dict) else v for k, v in table.items() if v is not None}


@router.get("/settings")
def get_settings(svc: Svc) -> ControlSettings:
    """Every live-tunable gain and limit, with the TOML's key names."""
    return settings_payload(svc.loop.sim.config)


@router.patch("/settings", dependencies=[Control], responses={**REFUSALS, 422: {"model": ErrorResponse}})
async def patch_settings(body: ControlSettingsPatch, svc: Svc) -> ControlSettings:
    """Change any subset of the settings, from the next control period on.

    The keys are checked as in a parameter file (e.g. ``smc.lambda > 0``, ``psi_i_deg <
    psi_s_deg``, W_i inside W_s); a refusal is a 422 naming the key and changes nothing.
    """
    async with svc.settings_lock:  # two patches at once would each overwrite the other's keys
        base = svc.loop.sim.config
        try:
            config = ControlConfig.from_table(patch_table(body), base)
        except ConfigError as exc:
            loc, msg = uvms_error_loc(exc, ["body"])
            raise error(422, loc, msg) from None
        vc = config.vehicle
        if not np.array_equal(vc.ws_center, base.vehicle.ws_center) or vc.wi_radius != base.vehicle.wi_radius:
            try:
                svc.loop.snapshot.workspace.with_center(vc.ws_center, vc.wi_radius)
            except WorkspaceError as exc:
                raise error(422, ["body", "vehicle_events", "wi_radius"], str(exc)) from None
        await await_action(svc.loop.reconfigure(config))
        return settings_payload(svc.loop.sim.config)


@router.post("/settings/defaults", dependencies=[Control], responses=REFUSALS)
async def restore_defaults(svc: Svc) -> ControlSettings:
    """Put every setting back to the values the server started with (the model's parameter file)."""
    async with svc.settings_lock:
        await await_action(svc.loop.reconfigure(svc.default_config))
        return settings_payload(svc.loop.sim.config)
