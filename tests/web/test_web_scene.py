"""The 3D scene draws the model's URDF: `uvms serve --model` of an exported URDF model, seen in chromium."""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest
from test_server_helpers import API_KEY, WAIT, bearer, served

import uvms

CHROMIUM = Path("/usr/bin/chromium")
if not CHROMIUM.exists():
    pytest.skip("the browser tests need Debian's chromium at /usr/bin/chromium", allow_module_level=True)
sync_api = pytest.importorskip("playwright.sync_api", reason="playwright is a test dependency")
Image = pytest.importorskip("PIL.Image", reason="Pillow comes with matplotlib")

ARTIFACTS = Path(__file__).resolve().parents[2] / "test-artifacts"  # git-ignored; CI keeps it
SCENE_WIDTH = 940  # px of a 1280 px page left of viser's panel


@pytest.fixture(scope="module")
def scene_page(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Any]:
    toml = uvms.load_model().export(tmp_path_factory.mktemp("model"))
    runs, env = tmp_path_factory.mktemp("runs"), {"UVMS_API_KEY": API_KEY}
    with served(runs, env=env, args=("--model", str(toml))) as run, sync_api.sync_playwright() as p:
        # paused at its start pose: the current would carry the vehicle off the view while a slow
        # machine loads the page, and what is tested is the drawing, not the station keeping
        r = httpx.post(f"{run.base}/api/sim/pause", headers=bearer(API_KEY), timeout=60.0)
        assert r.status_code == 200, r.text
        browser = p.chromium.launch(
            executable_path=str(CHROMIUM), headless=True, args=["--no-sandbox", "--disable-gpu"]
        )
        page = browser.new_page(viewport={"width": 1280, "height": 720})
        page.goto(f"http://127.0.0.1:{run.viser_port}/")
        page.locator("canvas").first.wait_for(timeout=WAIT * 1000)
        yield page
        browser.close()


def test_scene_shows_the_urdf_hull_from_behind(scene_page: Any, tmp_path: Path) -> None:
    """The exported URDF's hull (its yellow box, see-through) fills part of the view behind the vehicle.

    No hand-placed shape is yellow any more, so the colour is the URDF's visual; the pilot's first
    view (behind and above the vehicle) puts the hull in the lower middle of the picture.
    """
    png = tmp_path / "scene.png"
    end = time.monotonic() + WAIT
    while True:  # the scene fades in: look until the hull shows (or give up after WAIT)
        # a software-rendered frame on a shared CI machine may take longer than playwright's 30 s
        scene_page.screenshot(path=str(png), timeout=WAIT * 1000)
        rgb = np.asarray(Image.open(png).convert("RGB")).astype(int)[150:, :SCENE_WIDTH]
        r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
        yellow = (r - b > 50) & (g - b > 40) & (r > 120)
        if yellow.mean() > 0.005 or time.monotonic() > end:
            break
        time.sleep(0.5)
    ARTIFACTS.mkdir(exist_ok=True)
    (ARTIFACTS / "scene-urdf.png").write_bytes(png.read_bytes())
    # the scene draws only while a browser looks: this one joined a paused simulation, and got its
    # frame at once (the status panel's text is drawn with it)
    scene_page.get_by_text("paused").first.wait_for(timeout=WAIT * 1000)
    assert yellow.mean() > 0.005, f"hull pixels: {yellow.mean():.4f} of the scene"
    rows, cols = np.nonzero(yellow)
    # behind the vehicle: the hull is centred left-right and in the lower half of the view
    assert 0.3 * SCENE_WIDTH < cols.mean() < 0.8 * SCENE_WIDTH and rows.mean() > 0.3 * rgb.shape[0]
