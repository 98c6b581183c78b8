"""The live-tunable controller settings: read them all, change any subset, restore the defaults.

A patch is checked twice: each key against its tuning range (the patch model derived from the
library's schema, strict types), then the whole as a parameter file's [control] section (e.g.
psi_i_deg < psi_s_deg, W_i inside W_s). Changing takes the lease holder's token or the API key.
"""

from __future__ import annotations

from typing import Annotated, Any, get_args

from fastapi import APIRouter, Depends
from pydantic import BaseModel

from server.auth import REFUSALS, Control
from server.models import ControlSettings, ControlSettingsPatch, ErrorResponse, SettingRanges, setting_ranges
from server.services import Services, await_action, error, services, uvms_error_loc
from uvms import ConfigError, ControlConfig
from uvms.control.config import Schema

router = APIRouter(prefix="/api/control", tags=["control"])

Svc = Annotated[Services, Depends(services)]


def settings_payload(config: ControlConfig) -> ControlSettings:
    """The API's view of a :class:`ControlConfig`: its live sections, under the TOML's names."""
    return ControlSettings(
        control_period=config.dt, smc=config.smc, kinematic=config.kinematic, vehicle_events=config.vehicle,
        watchdog=config.watchdog,
    )  # fmt: skip


def patch_table(body: BaseModel) -> dict[str, Any]:
    """The TOML-shaped table ``ControlConfig.from_table`` checks: only the keys the client sent."""
    return {"control": _without_nulls(body.model_dump(exclude_unset=True, by_alias=True), ControlConfig)}


def _without_nulls(table: dict[str, Any], schema: type[Schema]) -> dict[str, Any]:
    """An explicit null means "leave it", like an absent key, except for a setting that may be null (no limit)."""
    fields = {field.alias or name: field for name, field in schema.model_fields.items()}
    out: dict[str, Any] = {}
    for key, value in table.items():
        kind = fields[key].annotation if key in fields else None
        if isinstance(value, dict) and isinstance(kind, type) and issubclass(kind, Schema):
            out[key] = _without_nulls(value, kind)
        elif value is not None or type(None) in get_args(kind):
            out[key] = value
    return out


@router.get("/settings")
def get_settings(svc: Svc) -> ControlSettings:
    """Every live-tunable gain and limit, with the TOML's key names."""
    return settings_payload(svc.loop.config)


@router.patch("/settings", dependencies=[Control], responses={**REFUSALS, 422: {"model": ErrorResponse}})
async def patch_settings(body: ControlSettingsPatch, svc: Svc) -> ControlSettings:
    """Change any subset of the settings, from the next control period on.

    The keys are checked as in a parameter file (e.g. ``smc.lambda > 0``, ``psi_i_deg <
    psi_s_deg``, W_i inside W_s); a refusal is a 422 naming the key and changes nothing.
    """
    async with svc.settings_lock:  # two patches at once would each overwrite the other's keys
        base = svc.loop.config
        try:
            config = ControlConfig.from_table(patch_table(body), base)
        except ConfigError as exc:
            loc, msg = uvms_error_loc(exc, ["body"])
            raise error(422, loc, msg) from None
        # W_i inside W_s is checked by the loop (Simulation.reconfigure, a 422 at wi_radius): a W_s
        # query here ran on the event loop that also reads the pilot's WebSocket and the e-stop
        await await_action(svc.loop.reconfigure(config))
        return settings_payload(svc.loop.config)


@router.get("/settings/ranges")
def get_ranges(svc: Svc) -> SettingRanges:
    """What a patch may set each number to (of each entry, for a vector, as many as the model has), with its unit."""
    return SettingRanges(ranges=setting_ranges(n_joints=svc.model.n_joints))


@router.post("/settings/defaults", dependencies=[Control], responses=REFUSALS)
async def restore_defaults(svc: Svc) -> ControlSettings:
    """Put every setting back to the values the server started with (the model's parameter file)."""
    async with svc.settings_lock:
        await await_action(svc.loop.reconfigure(svc.default_config))
        return settings_payload(svc.loop.config)
