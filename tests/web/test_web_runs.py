"""The runs page in a real browser: plots inline, metrics with units and bounds, runs side by side, a sweep."""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
from test_server_helpers import STARTUP, WAIT, bearer, served, wait_for
from test_web_console import ARTIFACTS, CHROME_ARGS, CHROMIUM

from server.runs import ACTIVE
from server.sweeps import sweeps_dir
from uvms.scenario.sweep import execute, load_sweep

sync_api = pytest.importorskip("playwright.sync_api", reason="playwright is a test dependency")
ROOT = Path(__file__).resolve().parents[2]
STILL_WATER = {"current": {"velocity_inertial": [0.0, 0.0, 0.0]}}
RUNS = [("thesis-4.3-total", {"duration": 0.5}), ("thesis-4.3-total", {"duration": 0.5, **STILL_WATER})]


def _made_up(sweep, todo, jobs):
    for k in todo:
        error = 0.05 + 0.1 * (1.0 - sweep.runs[k]["control.smc.estimate_scale.M"])
        yield k, {"ee_position_error_max_m": error, "diverged": False}


@pytest.fixture(scope="module")
def base(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    runs_dir = tmp_path_factory.mktemp("runs")
    # a sweep written where the page looks for them, as `uvms sweep --out <runs_dir>/sweeps/smoke` does
    # (its metrics made up: the page is under test here, the runs have tests/scenario/test_sweep.py)
    execute(load_sweep(ROOT / "sweeps" / "smoke.toml"), sweeps_dir(runs_dir) / "smoke", _made_up, show=False)
    with (
        served(runs_dir, env={"UVMS_VISER": "0", "UVMS_RUN_WORKERS": str(len(RUNS))}, ready=False) as run,
        httpx.Client(base_url=run.base, timeout=WAIT) as http,
    ):
        wait_for(lambda: http.get("/api/health").json()["status"] == "ok", "the loop", 180.0)
        pilot = bearer(http.post("/api/teleop/claim").json()["token"])
        started = [http.post("/api/runs", json={"scenario": s, "overrides": o}, headers=pilot) for s, o in RUNS]
        ids = [r.json()["id"] for r in started]
        http.post("/api/teleop/release", headers=pilot)
        # the runs' workers yield the CPU to every other process (niceness 10): on a machine busy
        # with the rest of the suite they take minutes
        finished = wait_for(lambda: _finished(http, ids), "the runs", STARTUP)
        assert all(info["status"] == "done" for info in finished), finished
        yield run.base


def _finished(http: httpx.Client, ids: list[str]) -> list[dict[str, Any]] | None:
    """The records of runs ``ids`` once none is queued or running any more."""
    infos = [http.get(f"/api/runs/{i}").json() for i in ids]
    return None if any(info["status"] in ACTIVE for info in infos) else infos


def test_the_runs_page_shows_plots_metrics_comparison_and_the_sweep(base: str) -> None:
    with sync_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=str(CHROMIUM), headless=True, args=CHROME_ARGS)
        page = browser.new_page(viewport={"width": 1280, "height": 900})
        errors: list[str] = []
        page.on("console", lambda m: m.type == "error" and errors.append(m.text))
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.goto(base + "/runs")
        page.wait_for_selector(".card.run img.thumb", timeout=WAIT * 1000)
        page.wait_for_selector(".card.sweep img.thumb", timeout=WAIT * 1000)
        _all_images_loaded(page)
        cards = page.locator(".card.run")
        assert cards.count() == 2
        first = cards.first
        assert first.locator("img.thumb").count() >= 9  # every plot of the run, inline
        # the metrics as a table: value with its unit, the thesis' 10 cm bound beside the position error
        row = first.locator("table.metrics tr", has_text="ee_position_error_max_m")
        assert row.locator("td.num").inner_text().endswith(" cm")
        assert "≤ 10.0 cm" in row.inner_text() and "thesis 4.3" in row.locator("td").nth(1).get_attribute("title")
        assert (
            first.locator("table.metrics tr", has_text="tau_abs_max")
            .locator("td.num")
            .inner_text()
            .endswith("N or N m")
        )
        assert first.locator(".files a", has_text="run.mcap").count() == 1
        # two runs side by side
        for pick in page.locator("input.pick").all():
            pick.check()
        page.wait_for_selector("#compare:not(.hidden) table.compare", timeout=WAIT * 1000)
        assert page.locator("table.compare thead th").count() == 3  # metric + the two runs
        assert page.locator("table.plots tr").first.locator("img.thumb").count() == 2
        # the sweep: one entry, its table (a row per run) and its summary plot
        sweep = page.locator(".card.sweep")
        assert sweep.count() == 1 and "4 / 4 runs" in sweep.inner_text()
        assert sweep.locator("table.rows tbody tr").count() == 4
        _all_images_loaded(page)
        ARTIFACTS.mkdir(exist_ok=True)
        page.screenshot(path=str(ARTIFACTS / "runs-page.png"), full_page=True)
        # a thumbnail opens full size
        first.locator("img.thumb").first.click()
        page.wait_for_selector("dialog#full[open]", timeout=WAIT * 1000)
        page.wait_for_function("document.getElementById('full-img').naturalWidth > 500", timeout=WAIT * 1000)
        page.keyboard.press("Escape")
        assert errors == []
        browser.close()


def _all_images_loaded(page: Any) -> None:
    end = time.monotonic() + WAIT
    while time.monotonic() < end:
        if page.evaluate("[...document.images].filter(i => i.src && i.loading === 'lazy').every(i => i.complete)"):
            return
        time.sleep(0.1)
    pytest.fail("the plots did not load")
