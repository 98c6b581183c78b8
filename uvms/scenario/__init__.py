"""Scenarios: the thesis' chapter-4 runs and our own, headless, with metrics, plots and a results table."""

from typing import TYPE_CHECKING

from uvms._lazy import exports

if TYPE_CHECKING:
    from uvms.scenario.runner import RunResult, run_scenario
    from uvms.scenario.spec import Scenario, load_scenario, scenarios_dir, shipped_scenarios

__all__ = ["RunResult", "Scenario", "load_scenario", "run_scenario", "scenarios_dir", "shipped_scenarios"]

# the runner needs scipy's splines and rotations (about a second to import): a server that
# only lists and validates scenarios starts without them, its run workers import them
__getattr__ = exports(
    __name__,
    {**dict.fromkeys(("RunResult", "run_scenario"), "uvms.scenario.runner"),
     **dict.fromkeys(("Scenario", "load_scenario", "scenarios_dir", "shipped_scenarios"), "uvms.scenario.spec")},
)  # fmt: skip
