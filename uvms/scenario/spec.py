"""Scenario files: what to simulate, validated with errors that name the file, the key and the problem.

A scenario is a TOML file (``scenarios/*.toml``)::

    name = "thesis-4.3-total"
    description = "..."
    model = "reference"            # a shipped model (uvms.list_models()), or a parameter TOML relative to this file
    duration = 40.0                # s
    dt = 0.008                     # s, control period
    [initial_state]                # optional: vehicle_position, vehicle_quaternion, joints
    [current]                      # velocity_inertial = [0.4, 0.1, 0.0]
    [control]                      # overrides of the controller settings, as in the parameter file:
    kinematic_only = false         #   [control.smc], [control.kinematic], [control.vehicle_events]
    [input]
    kind = "waypoints"             # or "twist_segments", "configuration" (see uvms.scenario.inputs)
    [report]                       # optional: how ``uvms results`` reports the run
    thesis = "..."                 #   what the thesis reports for it (quoted from chapter 4)
    differs = "..."                #   where and why we differ
    observe = ["events"]           #   measured figures beside it (uvms.scenario.results.OBSERVE)

Overrides given as a dict with the same shape (e.g. from the REST API) are merged over the file
and validated the same way.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from uvms.control.config import ControlConfig
from uvms.errors import ConfigError, UVMSError
from uvms.params import Fields, read_toml

if TYPE_CHECKING:
    from uvms.model import Model

TOP_KEYS = {
    "name", "description", "model", "duration", "dt", "initial_state", "current", "control", "input", "report"
}  # fmt: skip
OBSERVE = ("events", "psi", "offset", "pilot", "lost_track", "spike")  # see uvms.scenario.results.observations
MAX_DURATION = 3600.0  # s
MIN_DT, MAX_DT = 1e-4, 0.1  # s


def scenarios_dir() -> Path:
    """The folder of the shipped scenarios (``scenarios/`` at the top of the repository)."""
    here = Path(__file__).resolve().parent
    for candidate in (here.parent.parent / "scenarios", here / "shipped"):
        if candidate.is_dir():
            return candidate
    raise ConfigError(f"no scenarios folder next to {here.parent} (expected ../scenarios)")


def shipped_scenarios() -> dict[str, Path]:
    """Name -> path of every shipped scenario file, sorted by name."""
    return {p.stem: p for p in sorted(scenarios_dir().glob("*.toml"))}


def merge(base: dict[str, Any], overrides: dict[str, Any]) -> dict[str, Any]:
    """Recursive merge of TOML-shaped dicts (tables merge, everything else replaces)."""
    out = copy.deepcopy(base)
    for key, value in overrides.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = merge(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


@dataclass(frozen=True)
class Report:
    """The ``[report]`` table: the prose of a run's row in docs/results.md, kept with the scenario.

    Attributes:
        thesis: what the thesis reports for this run; "" for our own scenarios.
        differs: where and why we differ from it (or what the scenario is for).
        observe: which measured figures go beside it, from :data:`OBSERVE`, in order.
    """

    thesis: str = ""
    differs: str = ""
    observe: tuple[str, ...] = ()

    @classmethod
    def parse(cls, f: Fields) -> Report:
        """Validate a ``[report]`` table (absent: an empty report)."""
        f.reject_unknown({"thesis", "differs", "observe"})
        observe = f.table.get("observe", [])
        if not isinstance(observe, list) or any(o not in OBSERVE for o in observe):
            raise f.fail("observe", f"expected a list of {', '.join(OBSERVE)}, got {observe!r}")
        return cls(f.string("thesis", ""), f.string("differs", ""), tuple(observe))


@dataclass(frozen=True)
class Scenario:
    """A validated scenario.

    Attributes:
        name, description: from the file (name defaults to the file's stem).
        path: the file (relative paths in it are resolved against its folder).
        model: the plant and controller model.
        config: the controller settings (dt, current, overrides applied).
        duration: run length [s].
        xi0: initial configuration (7 + n,), n the model's joints.
        input: the parsed input (``uvms.scenario.inputs``).
        table: the merged TOML table it was built from (for the record of a run).
        report: how ``uvms results`` reports the run (its ``[report]`` table).
    """

    name: str
    description: str
    path: Path | None
    model: Model
    config: ControlConfig
    duration: float
    xi0: np.ndarray
    input: Any
    table: dict[str, Any]
    report: Report

    @property
    def steps(self) -> int:
        """Number of control periods: enough to cover the duration."""
        return math.ceil(self.duration / self.config.dt - 1e-9)


def load_scenario(source: str | Path | dict[str, Any], overrides: dict[str, Any] | None = None) -> Scenario:
    """Load and validate a scenario from a file, a shipped scenario name, or a TOML-shaped dict.

    Raises:
        ConfigError: the file is missing or malformed, a key is unknown, a value has the wrong type
            or range, a CSV is missing or bad; the message starts with the file and names the key.
    """
    from uvms.scenario import inputs

    path: Path | None
    if isinstance(source, dict):
        table, path, where = source, None, "scenario"
    else:
        path = _resolve(source)
        table, where = read_toml(path, ConfigError), str(path)
    if overrides:
        if not isinstance(overrides, dict):
            raise ConfigError(f"{where}: overrides: expected a table, got {type(overrides).__name__}")
        table = merge(table, overrides)
    try:
        return _build(table, path, where, inputs)
    except ConfigError as exc:
        message = str(exc)
        raise ConfigError(message if message.startswith(where) else f"{where}: {message}") from None
    except UVMSError as exc:
        raise ConfigError(f"{where}: {exc}") from None


def _resolve(source: str | Path) -> Path:
    p = Path(source)
    if p.suffix == ".toml" or p.exists() or "/" in str(source):
        return p
    shipped = shipped_scenarios()
    if str(source) not in shipped:
        raise ConfigError(f"unknown scenario {str(source)!r}; shipped: {', '.join(shipped)}")
    return shipped[str(source)]


def _build(table: dict[str, Any], path: Path | None, where: str, inputs: Any) -> Scenario:
    top = Fields(table, "", ConfigError)
    top.reject_unknown(TOP_KEYS)
    base_dir = path.parent if path is not None else Path.cwd()
    model_ref = top.string("model", "reference")
    # the model (pinocchio, the kernels) only when a scenario is read: a server lists them first
    from uvms.model import list_models, load_model

    model = load_model(model_ref if model_ref in list_models() else base_dir / model_ref)
    duration = top.number("duration", model.duration, minimum=0.0, strict_min=True, maximum=MAX_DURATION)
    dt = top.number("dt", model.dt, minimum=MIN_DT, maximum=MAX_DT)
    base = ControlConfig.of_model(model)
    control_table: dict[str, Any] = {"simulation": {"dt": dt}}
    for key in ("current", "control"):
        if key in table:
            control_table[key] = table[key]
    config = ControlConfig.from_table(control_table, base)
    xi0 = _initial_state(top.sub("initial_state", required=False), model)
    name = top.string("name", path.stem if path is not None else "scenario")
    scenario = Scenario(
        name=name,
        description=top.string("description", ""),
        path=path,
        model=model,
        config=config,
        duration=duration,
        xi0=xi0,
        input=None,
        table=table,
        report=Report.parse(top.sub("report", required=False)),
    )
    parsed = inputs.parse(top.sub("input"), base_dir, scenario)
    return replace(scenario, input=parsed)


def _initial_state(f: Fields, model: Model) -> np.ndarray:
    f.reject_unknown({"vehicle_position", "vehicle_quaternion", "joints"})
    xi = model.xi0.copy()
    xi[0:3] = f.vector("vehicle_position", 3, xi[0:3])
    Q = f.vector("vehicle_quaternion", 4, xi[3:7])
    if abs(np.linalg.norm(Q) - 1.0) > 1e-6:
        raise f.fail("vehicle_quaternion", f"expected a unit quaternion, norm is {np.linalg.norm(Q):.6g}")
    xi[3:7] = Q
    q = f.vector("joints", model.n_joints, xi[7:])
    bad = np.flatnonzero((q < model.q_min) | (q > model.q_max))
    if bad.size:
        k = int(bad[0])
        raise f.fail("joints", f"joint {k + 1} = {q[k]} outside [{model.q_min[k]}, {model.q_max[k]}]")
    xi[7:] = q
    return xi
