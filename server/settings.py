"""The server's settings: one typed, validated object built from defaults, environment and CLI.

Precedence: a command-line flag beats the environment variable, which beats the default.
Environment variables: ``UVMS_HOST``, ``UVMS_PORT``, ``UVMS_VISER_PORT``, ``UVMS_RUNS_DIR``,
``UVMS_CONTROL_PERIOD``, ``UVMS_DEADMAN``, ``UVMS_MAX_QUEUED_RUNS``, ``UVMS_VISER`` (0 turns
the 3D scene off), ``UVMS_MODEL``, ``UVMS_API_KEY``, ``UVMS_ALLOWED_HOSTS`` (comma-separated),
``UVMS_LEASE_IDLE``.
"""

from __future__ import annotations

import argparse
import ipaddress
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from uvms.errors import ConfigError

# setting name -> environment variable
ENVIRONMENT = {
    "host": "UVMS_HOST",
    "port": "UVMS_PORT",
    "viser_port": "UVMS_VISER_PORT",
    "runs_dir": "UVMS_RUNS_DIR",
    "control_period": "UVMS_CONTROL_PERIOD",
    "deadman": "UVMS_DEADMAN",
    "max_queued_runs": "UVMS_MAX_QUEUED_RUNS",
    "viser": "UVMS_VISER",
    "model": "UVMS_MODEL",
    "api_key": "UVMS_API_KEY",
    "allowed_hosts": "UVMS_ALLOWED_HOSTS",
    "lease_idle": "UVMS_LEASE_IDLE",
}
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


class Settings(BaseModel):
    """Everything the server is configured with (immutable once the app is built).

    Attributes:
        host: interface both servers bind to.
        port: HTTP port of the API (0: any free port).
        viser_port: port of the viser 3D scene (0: any free port).
        viser: start the viser scene at all (tests of the API alone turn it off).
        model: parameter TOML of the UVMS, or None for the reference one.
        control_period: dt of the real-time loop [s], 1 ms to 50 ms (default: the reference 8 ms).
        deadman: the pilot's twist goes to zero when nothing arrived for this long [s].
        runs_dir: folder of the run store (``runs.sqlite``) and of each run's files.
        max_queued_runs: scenario runs waiting or running at once; beyond it POST /api/runs is 429.
        run_workers: worker processes executing scenario runs.
        state_ws_max_rate: highest rate a state subscriber gets [Hz] (the API accepts up to 60).
        api_key: the key scripted clients send as ``Authorization: Bearer <key>`` (at least 16
            characters); required when ``host`` is not a loopback address.
        allowed_hosts: the ``Host`` header values served (DNS rebinding guard), besides the
            loopback names and ``host`` itself when it is a specific address.
        lease_idle: an idle lease (no command and no teleop WebSocket for this long [s]) expires.
        compile_helper: on a first start, compile the plant's kernels in a helper process
            alongside (``server.startup``).
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    host: str = "127.0.0.1"
    port: int = Field(default=8000, ge=0, le=65535)
    viser_port: int = Field(default=8080, ge=0, le=65535)
    viser: bool = True
    model: str | None = None
    control_period: float = Field(default=0.008, ge=0.001, le=0.05)
    deadman: float = Field(default=0.3, gt=0.0, le=60.0)
    runs_dir: Path = Path("runs/server")
    max_queued_runs: int = Field(default=4, ge=1, le=1000)
    run_workers: int = Field(default=1, ge=1, le=16)
    state_ws_max_rate: float = Field(default=60.0, gt=0.0, le=1000.0)
    api_key: str | None = Field(default=None, min_length=MIN_API_KEY_LENGTH, max_length=128)
    allowed_hosts: tuple[str, ...] = ()
    lease_idle: float = Field(default=30.0, ge=0.5, le=86400.0)
    compile_helper: bool = True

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
        """Defaults, overlaid by the environment, by CLI flags (those not None), then by ``overrides``.

        Raises:
            ConfigError: a value is malformed or out of range; the message names the setting and
                where it came from.
        """
        environ = os.environ if environ is None else environ
        values: dict[str, Any] = {}
        origin: dict[str, str] = {}
        for name, var in ENVIRONMENT.items():
            if var in environ and environ[var] != "":
                values[name] = environ[var]
                origin[name] = f"environment variable {var}"
        for name in cls.model_fields:
            value = getattr(args, name, None) if args is not None else None
            if value is not None:
                values[name] = value
                origin[name] = f"--{name.replace('_', '-')}"
        for name, value in overrides.items():
            values[name] = value
            origin[name] = name
        try:
            return cls.model_validate(values)
        except ValidationError as exc:
            err = exc.errors()[0]
            name = str(err["loc"][0]) if err["loc"] else "settings"
            msg = str(err["msg"]).removeprefix("Value error, ")
            if name == "api_key":  # never echo the key
                msg = f"expected {MIN_API_KEY_LENGTH} to 128 characters"
            raise ConfigError(f"{origin.get(name, name)}: {msg}") from None
