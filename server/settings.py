"""The server's settings: one typed, validated object built from defaults, environment and CLI.

Precedence: a command-line flag beats the environment variable, which beats the default. Every
setting ``name`` is read from the environment variable ``UVMS_<NAME>`` (``UVMS_PORT``,
``UVMS_API_KEY``, ``UVMS_VISER=0`` turns the 3D scene off, ``UVMS_ALLOWED_HOSTS`` is
comma-separated, ...); those in :data:`FLAGS` are also ``uvms serve`` flags, whose help and
defaults :func:`add_arguments` reads from here.
"""

from __future__ import annotations

import argparse
import ipaddress
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Annotated, Any

from pydantic import Field, ValidationError, field_validator, model_validator
from pydantic.fields import FieldInfo
from pydantic_settings import BaseSettings, EnvSettingsSource, NoDecode, SettingsConfigDict
from pydantic_settings.sources.utils import parse_env_vars

from server.priority import Priority
from uvms.errors import ConfigError

ENV_PREFIX = "UVMS_"
LOOPBACK_NAMES = ("127.0.0.1", "localhost", "::1")
MIN_API_KEY_LENGTH = 16


def is_loopback(host: str) -> bool:
    """``host`` names this machine only (127.0.0.0/8, ::1, localhost)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


class Settings(BaseSettings):
    """Everything the server is configured with (immutable once the app is built)."""

    model_config = SettingsConfigDict(frozen=True, extra="forbid", env_prefix=ENV_PREFIX, env_ignore_empty=True)

    host: str = Field(default="127.0.0.1", description="interface both servers bind to")
    port: int = Field(default=8000, ge=0, le=65535, description="HTTP port of the API, 0 = any free")
    viser_port: int = Field(default=8080, ge=0, le=65535, description="port of the viser 3D scene, 0 = any free")
    viser: bool = Field(default=True, description="start the viser scene at all (tests of the API alone turn it off)")
    model: str | None = Field(
        default=None,
        description="a shipped model's name (uvms.list_models(): reference, bluerov2-alpha5) or the parameter TOML "
        "of the UVMS (none: the reference one)",
    )
    control_period: float = Field(
        default=0.008, ge=0.001, le=0.05, description="dt of the real-time loop [s] (the reference 8 ms)"
    )
    deadman: float = Field(
        default=0.3,
        gt=0.0,
        le=60.0,
        description="the pilot's twist goes to zero when nothing arrived for this long [s]",
    )
    runs_dir: Path = Field(
        default=Path("runs/server"), description="folder of the run store (runs.sqlite) and of each run's files"
    )
    max_queued_runs: int = Field(
        default=4,
        ge=1,
        le=1000,
        description="scenario runs waiting or running at once; beyond it POST /api/runs is 429",
    )
    run_workers: int = Field(default=1, ge=1, le=16, description="worker processes executing scenario runs")
    state_ws_max_rate: float = Field(
        default=60.0, gt=0.0, le=1000.0, description="highest rate a state subscriber gets [Hz] (the API accepts 60)"
    )
    api_key: str | None = Field(
        default=None, min_length=MIN_API_KEY_LENGTH, max_length=128,
        description="key for scripted clients (Authorization: Bearer KEY), at least 16 characters; required off "
        "loopback (the environment variable keeps it out of the process list)",
    )  # fmt: skip
    allowed_hosts: Annotated[tuple[str, ...], NoDecode] = Field(
        default=(), description="Host header values served besides the loopback names and the bound address "
        "(DNS rebinding guard), comma-separated",
    )  # fmt: skip
    lease_idle: float = Field(
        default=30.0, ge=0.5, le=86400.0,
        description="an idle lease (no command and no teleop WebSocket for this long) expires [s]",
    )  # fmt: skip
    compile_helper: bool = Field(
        default=True, description="on a first start, compile the plant's kernels in a helper process alongside"
    )
    priority: Priority = Field(
        default="realtime",
        description="scheduling priority of the loop process (once built) and of uvms serve's own (once the loop "
        "runs): realtime (SCHED_FIFO), high (nice -10) or normal; a level the OS refuses falls to the next "
        "(server.priority)",
    )
    foxglove_port: int | None = Field(
        default=None, ge=0, le=65535,
        description="serve the live state on Foxglove's WebSocket protocol on this port, 0 = any free "
        "(none: not at all; server.foxglove_bridge)",
    )  # fmt: skip

    @field_validator("allowed_hosts", mode="before")
    @classmethod
    def _split_hosts(cls, value: Any) -> Any:
        if isinstance(value, str):
            return tuple(h.strip() for h in value.split(",") if h.strip())
        return value

    @model_validator(mode="after")
    def _key_off_loopback(self) -> Settings:
        if self.api_key is None and not is_loopback(self.host):
            raise ValueError(
                f"binding to {self.host} (not loopback) needs an API key: pass --api-key or set UVMS_API_KEY"
            )
        return self

    def trusted_hosts(self) -> frozenset[str]:
        """Host names (without port) a request may name in its ``Host`` header."""
        hosts = {*LOOPBACK_NAMES, *self.allowed_hosts}
        if self.host not in ("0.0.0.0", "::", ""):
            hosts.add(self.host)
        return frozenset(h.lower() for h in hosts)

    @classmethod
    def from_sources(
        cls, args: argparse.Namespace | None = None, environ: Mapping[str, str] | None = None, **overrides: Any
    ) -> Settings:
        """Defaults, overlaid by ``environ`` (default: os.environ), by CLI flags (those not None), then ``overrides``.

        Raises:
            ConfigError: a value is malformed or out of range; the message names the setting and
                where it came from.
        """
        environ = os.environ if environ is None else environ
        values: dict[str, Any] = _Environment(cls, environ)()
        origin = {name: f"environment variable {env_name(name)}" for name in values}
        for name in cls.model_fields:
            value = getattr(args, name, None) if args is not None else None
            if value is not None:
                values[name] = value
                origin[name] = f"--{name.replace('_', '-')}"
        values.update(overrides)
        origin.update({name: name for name in overrides})
        try:
            # validated as given: the sources were read above, in their order of precedence
            return cls.model_validate(values)
        except ValidationError as exc:
            err = exc.errors()[0]
            name = str(err["loc"][0]) if err["loc"] else "settings"
            msg = str(err["msg"]).removeprefix("Value error, ")
            if name == "api_key":  # never echo the key
                msg = f"expected {MIN_API_KEY_LENGTH} to 128 characters"
            raise ConfigError(f"{origin.get(name, name)}: {msg}") from None


class _Environment(EnvSettingsSource):
    """The ``UVMS_*`` variables of a given mapping (``os.environ`` or a test's), parsed as pydantic-settings does."""

    def __init__(self, settings_cls: type[BaseSettings], environ: Mapping[str, str]) -> None:
        self._environ = environ
        super().__init__(settings_cls)

    def _load_env_vars(self) -> Mapping[str, str | None]:
        return parse_env_vars(self._environ, self.case_sensitive, self.env_ignore_empty, self.env_parse_none_str)


def env_name(name: str) -> str:
    """The environment variable of a setting."""
    return ENV_PREFIX + name.upper()


# the settings ``uvms serve`` takes as flags (the others: environment only)
FLAGS = (
    "host", "port", "viser_port", "control_period", "runs_dir", "deadman", "max_queued_runs", "model", "api_key",
    "allowed_hosts", "lease_idle",
)  # fmt: skip


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the ``uvms serve`` flags, with help and defaults read from :class:`Settings`.

    Every flag defaults to None (= not given), so that the environment can win over the default.
    """
    for name in FLAGS:
        field: FieldInfo = Settings.model_fields[name]
        kind: type = int if field.annotation is int else float if field.annotation is float else str
        shown = "none" if field.default in (None, ()) else field.default
        parser.add_argument(
            f"--{name.replace('_', '-')}", type=kind, default=None,
            help=f"{field.description} (default {shown}, env {env_name(name)})",
        )  # fmt: skip
