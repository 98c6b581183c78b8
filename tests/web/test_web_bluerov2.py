"""The pilot's console serving the BlueROV2 + Alpha 5 (4 joints, 8 thrusters) in a real browser."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from test_server_helpers import WAIT, served

CHROMIUM = Path("/usr/bin/chromium")
if not CHROMIUM.exists():
    pytest.skip("the browser tests need Debian's chromium at /usr/bin/chromium", allow_module_level=True)
sync_api = pytest.importorskip("playwright.sync_api", reason="playwright is a test dependency")

CHROME_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking"]


@pytest.fixture(scope="module")
def base(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    # no viser scene: the HUD is under test, and its software WebGL would take the cores away
    with served(tmp_path_factory.mktemp("runs"), args=("--model", "bluerov2-alpha5")) as run:
        yield run.base


@pytest.fixture
def page(base: str) -> Iterator[Any]:
    with sync_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=str(CHROMIUM), headless=True, args=CHROME_ARGS)
        page = browser.new_page(viewport={"width": 1280, "height": 720})
        errors: list[str] = []
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.goto(base + "/?scene=0")
        page.wait_for_selector("#link.ok", timeout=WAIT * 1000)  # the state stream is live
        yield page
        assert errors == []
        browser.close()


def test_the_hud_shows_4_joints_10_tau_components_and_8_thrusters(page: Any) -> None:
    page.wait_for_function("document.querySelectorAll('#h-joints .bar').length > 0", timeout=WAIT * 1000)
    assert page.locator("#h-joints .bar").count() == 4
    assert page.inner_text("#h-joints").split()[0:1] == ["q1"] and "q4" in page.inner_text("#h-joints")
    assert "q5" not in page.inner_text("#h-joints")
    assert page.locator("#h-tau > span").count() == 10
    page.wait_for_function("document.querySelectorAll('#h-thrust > span').length === 8", timeout=WAIT * 1000)
    # each joint bar shows its margin in degrees, from the model's own limits
    page.wait_for_function("document.getElementById('h-jt3').textContent.endsWith('°')", timeout=WAIT * 1000)
