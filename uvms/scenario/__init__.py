"""Scenarios: the thesis' chapter-4 runs and our own, headless, with metrics, plots and a results table."""

from uvms.scenario.runner import RunResult, run_scenario
from uvms.scenario.spec import Scenario, load_scenario, scenarios_dir, shipped_scenarios

__all__ = ["RunResult", "Scenario", "load_scenario", "run_scenario", "scenarios_dir", "shipped_scenarios"]
