"""The pilot's web console in a real browser (Debian's chromium via Playwright) against `uvms serve`."""

from __future__ import annotations

import shutil
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
from test_server_helpers import WAIT, privileged, served

CHROMIUM = Path("/usr/bin/chromium")
if not CHROMIUM.exists():
    pytest.skip("the browser tests need Debian's chromium at /usr/bin/chromium", allow_module_level=True)
sync_api = pytest.importorskip("playwright.sync_api", reason="playwright is a test dependency")

ROOT = Path(__file__).resolve().parents[2]
ARTIFACTS = ROOT / "test-artifacts"  # git-ignored; CI keeps it
LEASE_IDLE = 6.0  # s: short, so a closed console's lease frees itself within the test (3 lease polls)
CHROME_ARGS = [
    "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
]  # fmt: skip


@pytest.fixture(scope="module")
def base(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    # loopback without an API key: the console claims a free lease as a new user would
    with served(tmp_path_factory.mktemp("runs"), env={"UVMS_LEASE_IDLE": str(LEASE_IDLE)}) as run:
        yield run.base


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=str(CHROMIUM), headless=True, args=CHROME_ARGS)
        yield b
        b.close()


@pytest.fixture
def http(base: str) -> Iterator[httpx.Client]:
    with httpx.Client(base_url=base, timeout=WAIT) as client:
        # a free lease (a closed page's lease expires by itself) lets this script release the
        # e-stop and reset; then it gives the lease back for the page under test
        r = _wait_for("a free lease", lambda: (r := client.post("/api/teleop/claim")).status_code == 200 and r)
        pilot = {"Authorization": "Bearer " + r.json()["token"]}
        client.post("/api/teleop/estop", json={"engaged": False}, headers=pilot)
        client.post("/api/sim/reset", headers=pilot)
        client.post("/api/teleop/release", headers=pilot)
        yield client


def _open_console(browser: Any, base: str, scene: bool) -> Iterator[tuple[Any, list[str]]]:
    """The console at 1280x720 and the console errors of the page itself (not of the viser frame)."""
    page = browser.new_page(viewport={"width": 1280, "height": 720})
    errors: list[str] = []
    page.on("console", lambda m: m.type == "error" and _ours(m, base) and errors.append(m.text))
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.goto(base + ("/" if scene else "/?scene=0"))
    page.wait_for_selector("#link.ok", timeout=WAIT * 1000)  # the state stream is live
    yield page, errors
    if page.is_enabled("#release"):
        page.click("#release")
        page.wait_for_selector("#claim:enabled", timeout=WAIT * 1000)
    page.close()


@pytest.fixture
def console_with_scene(browser: Any, base: str, http: httpx.Client) -> Iterator[tuple[Any, list[str]]]:
    yield from _open_console(browser, base, scene=True)


@pytest.fixture
def console(browser: Any, base: str, http: httpx.Client) -> Iterator[tuple[Any, list[str]]]:
    """Without the 3D scene: its software WebGL would take both cores of a small CI machine away
    from the simulation under test."""
    yield from _open_console(browser, base, scene=False)


def _ours(msg: Any, base: str) -> bool:
    url = (msg.location or {}).get("url", "")
    return not url or url.startswith(base)


def _claim(page: Any) -> None:
    page.click("#claim")
    page.wait_for_selector("#teleop-link.ok", timeout=WAIT * 1000)


def _ee(http: httpx.Client) -> list[float]:
    return http.get("/api/state").json()["ee_position"]


def _wait_for(what: str, ok: Callable[[], Any]) -> Any:
    end = time.monotonic() + WAIT
    while time.monotonic() < end:
        if value := ok():
            return value
        time.sleep(0.05)
    pytest.fail(f"timed out waiting for {what}")


def _moved(http: httpx.Client, start: list[float], axis: int, sign: float, by: float = 2e-3) -> Callable[[], bool]:
    return lambda: sign * (_ee(http)[axis] - start[axis]) > by


def _stopped_by_page(page: Any, http: httpx.Client) -> None:
    """The command is zero, and it was the page's own zero message (not the server's deadman) that zeroed it."""
    last = page.evaluate("window.uvmsConsole.ui.seq")

    def zeroed() -> bool:
        s = http.get("/api/state").json()
        return s["command_seq"] is not None and s["command_seq"] >= last and not any(s["command"])

    _wait_for("the page's zero command", zeroed)


def test_console_loads_without_errors_and_fits_720p(console_with_scene: tuple[Any, list[str]], tmp_path: Path) -> None:
    page, errors = console_with_scene
    assert page.title() == "uvms pilot console"
    page.wait_for_function("document.getElementById('scene').src.includes(':')", timeout=WAIT * 1000)
    # Playwright follows the iframe through its navigation (its Frame object may come late)
    page.frame_locator("#scene").locator("canvas").first.wait_for(timeout=WAIT * 1000)  # the screenshot shows it
    page.wait_for_function("document.getElementById('h-depth').textContent.endsWith(' m')", timeout=WAIT * 1000)
    size = page.evaluate("[document.documentElement.scrollWidth, document.documentElement.scrollHeight]")
    assert size[0] <= 1280 and size[1] <= 720, "the console scrolls at 1280x720"
    for panel in ("#controls", "#hud"):
        box = page.locator(panel).bounding_box()
        assert box is not None and box["y"] + box["height"] <= 720
    assert "W / S" in page.inner_text("#controls")  # the key map is on screen
    ARTIFACTS.mkdir(exist_ok=True)
    png = page.screenshot()
    (tmp_path / "web-screenshot.png").write_bytes(png)
    (ARTIFACTS / "web-screenshot.png").write_bytes(png)
    assert errors == []


def test_keyboard_drives_and_release_stops(console: tuple[Any, list[str]], http: httpx.Client) -> None:
    page, errors = console
    page.select_option("#frame", "world")
    _claim(page)
    start = _ee(http)
    page.keyboard.down("w")
    _wait_for("the end effector to move +x", _moved(http, start, 0, 1.0))
    page.keyboard.up("w")
    _stopped_by_page(page, http)
    assert errors == []


def test_command_without_control_is_explained(console: tuple[Any, list[str]]) -> None:
    page, _ = console
    page.keyboard.down("w")
    page.wait_for_function("document.getElementById('message').textContent.includes('Not holding control')")
    page.keyboard.up("w")


def test_joystick_drag_in_vehicle_frame(console: tuple[Any, list[str]], http: httpx.Client) -> None:
    page, errors = console
    xi = http.get("/api/state").json()["xi"]
    assert abs(xi[3]) > 0.999, "the vehicle starts level at yaw 0"  # Q_0b = [1, 0, 0, 0]
    assert page.evaluate("document.getElementById('scene').src") == "about:blank"  # ?scene=0
    page.select_option("#frame", "vehicle")
    _claim(page)
    box = page.locator("#stick-lin").bounding_box()
    assert box is not None
    cx, cy = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
    start = _ee(http)
    page.mouse.move(cx, cy)
    page.mouse.down()
    page.mouse.move(cx, cy - box["height"] / 2, steps=5)  # stick up: +x of F_b
    _wait_for("the end effector to move +x", _moved(http, start, 0, 1.0, by=5e-3))
    now = _ee(http)
    assert now[0] - start[0] > abs(now[1] - start[1]), "moved along x, not y"
    page.mouse.up()  # springs back to centre and sends zero
    page.wait_for_function("window.uvmsConsole.ui.sticks.lin[0] === 0 && window.uvmsConsole.ui.sticks.lin[1] === 0")
    _stopped_by_page(page, http)
    assert errors == []


def test_estop_zeroes_the_command(console: tuple[Any, list[str]], http: httpx.Client) -> None:
    page, errors = console
    page.select_option("#frame", "world")
    _claim(page)
    page.keyboard.down("r")
    _wait_for("a command", lambda: any(http.get("/api/state").json()["command"]))
    page.keyboard.press("Space")
    page.keyboard.up("r")
    _wait_for("the e-stop", lambda: (s := http.get("/api/state").json())["estop"] and not any(s["command"]))
    page.wait_for_selector("#estop.engaged", timeout=WAIT * 1000)
    page.keyboard.down("w")  # refused by the page, which says why
    page.wait_for_function("document.getElementById('message').textContent.includes('E-stop engaged')")
    page.keyboard.up("w")
    assert not any(http.get("/api/state").json()["command"])
    page.click("#estop")  # releases it
    _wait_for("the e-stop released", lambda: not http.get("/api/teleop/estop").json()["engaged"])
    page.wait_for_selector("#estop:not(.engaged)", timeout=WAIT * 1000)
    assert errors == []


def test_injected_gamepad_drives(console: tuple[Any, list[str]], http: httpx.Client) -> None:
    page, errors = console
    page.select_option("#frame", "world")
    _claim(page)
    start = _ee(http)
    # standard mapping: left stick pushed fully forward (axis 1 is +down), nothing else
    page.evaluate(
        """() => window.uvmsGamepad.inject({id: 'fake pad', connected: true, axes: [0, -1, 0, 0],
             buttons: Array.from({length: 17}, () => ({pressed: false, value: 0}))})"""
    )
    page.wait_for_selector("#pad.ok", timeout=WAIT * 1000)
    _wait_for("the end effector to move +x", _moved(http, start, 0, 1.0))
    gain = page.evaluate("document.getElementById('gain').selectedIndex")
    page.evaluate(  # D-pad up: one gain step, on the press only
        """() => window.uvmsGamepad.inject({id: 'fake pad', connected: true, axes: [0, 0, 0, 0],
             buttons: Array.from({length: 17}, (_, i) => ({pressed: i === 12, value: i === 12 ? 1 : 0}))})"""
    )
    page.wait_for_function(f"document.getElementById('gain').selectedIndex === {gain + 1}")
    page.evaluate("() => window.uvmsGamepad.inject(null)")
    page.wait_for_selector("#pad:not(.ok)", timeout=WAIT * 1000)
    _stopped_by_page(page, http)
    assert errors == []


def test_runs_page_lists_scenarios(browser: Any, base: str) -> None:
    page = browser.new_page(viewport={"width": 1280, "height": 720})
    errors: list[str] = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.goto(base + "/runs")
    page.wait_for_function("document.querySelectorAll('#scenario option').length > 0", timeout=WAIT * 1000)
    page.wait_for_selector("#runs > *", timeout=WAIT * 1000)  # the runs, or "no runs yet"
    assert httpx.get(base + "/web/console.js").status_code == 200
    assert httpx.get(base + "/web/../server/app.py").status_code == 404
    page.close()
    assert errors == []


def test_latched_joystick_keeps_driving_until_zeroed(console: tuple[Any, list[str]], http: httpx.Client) -> None:
    page, errors = console
    page.select_option("#frame", "world")
    page.select_option("#mode", "latched")
    _claim(page)
    box = page.locator("#stick-lin").bounding_box()
    assert box is not None
    cx, cy = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
    page.mouse.move(cx, cy)
    page.mouse.down()
    page.mouse.move(cx, cy - box["height"] / 2, steps=5)
    page.mouse.up()  # latched: the knob stays, the command keeps being streamed past the deadman
    start = _ee(http)
    _wait_for("the end effector to keep moving +x", _moved(http, start, 0, 1.0))
    assert page.evaluate("window.uvmsConsole.ui.sticks.lin[1]") > 0.5
    page.click("#stop")
    _stopped_by_page(page, http)
    assert errors == []


def _message(page: Any, words: str) -> None:
    page.wait_for_function(f"document.getElementById('message').textContent.includes({words!r})", timeout=WAIT * 1000)


def _shot(page: Any, name: str) -> None:
    ARTIFACTS.mkdir(exist_ok=True)
    (ARTIFACTS / name).write_bytes(page.screenshot())


def test_a_closed_consoles_lease_expires_and_a_reload_keeps_its_own(
    browser: Any, base: str, http: httpx.Client
) -> None:
    first = browser.new_page(viewport={"width": 1280, "height": 720})
    first.goto(base + "/?scene=0")
    first.wait_for_selector("#link.ok", timeout=WAIT * 1000)
    _claim(first)
    first.reload()  # a reload gets its own lease back (sessionStorage), no force needed
    first.wait_for_selector("#teleop-link.ok", timeout=WAIT * 1000)
    _message(first, "resumed")
    assert first.inner_text("#lease") == "control: you" and first.is_enabled("#release")
    # the second console is up before the first goes: it sees the idle countdown however slowly a
    # busy machine loads a page (it was missed when the page took longer than the idle time)
    second = browser.new_page(viewport={"width": 1280, "height": 720})
    errors: list[str] = []
    second.on("pageerror", lambda e: errors.append(str(e)))
    second.goto(base + "/?scene=0")
    second.wait_for_function("document.getElementById('lease').textContent.includes('(other)')", timeout=WAIT * 1000)
    first.close()  # the tab dies without releasing
    second.wait_for_function("document.getElementById('lease').textContent.includes('free in')", timeout=WAIT * 1000)
    _shot(second, "web-lease-held-by-other.png")
    # the other console's lease expires after LEASE_IDLE without its socket: shown, then claimable
    second.wait_for_function("document.getElementById('lease').textContent === 'control: free'", timeout=WAIT * 1000)
    _claim(second)
    assert second.inner_text("#lease") == "control: you"
    second.click("#release")
    second.wait_for_selector("#claim:enabled", timeout=WAIT * 1000)
    second.close()
    assert errors == []


def test_only_the_pilot_releases_the_estop_and_a_lost_lease_is_shown(
    console: tuple[Any, list[str]], http: httpx.Client
) -> None:
    page, errors = console
    page.click("#estop")  # anyone may engage it
    _wait_for("the e-stop", lambda: http.get("/api/teleop/estop").json()["engaged"])
    page.wait_for_selector("#estop.engaged", timeout=WAIT * 1000)
    page.click("#estop")  # but not release it without holding control
    _message(page, "Only the pilot may release the e-stop")
    _shot(page, "web-estop-release-refused.png")
    assert http.get("/api/teleop/estop").json()["engaged"] is True
    _claim(page)
    page.click("#estop")
    _wait_for("the e-stop released", lambda: not http.get("/api/teleop/estop").json()["engaged"])
    # the lease ends behind the console's back (here: released with its own token by a script)
    token = page.evaluate("window.uvmsConsole.ui.token")
    assert http.post("/api/teleop/release", headers={"Authorization": "Bearer " + token}).status_code == 200
    _message(page, "Control lost")
    _shot(page, "web-control-lost.png")
    page.wait_for_selector("#claim:enabled", timeout=WAIT * 1000)
    # the refused release is logged by the browser as a failed resource load, nothing else
    assert [e for e in errors if "status of 401" not in e and "status of 403" not in e] == []


def test_default_frame_w_moves_forward_and_the_hud_shows_the_latency_legs(
    console: tuple[Any, list[str]], http: httpx.Client
) -> None:
    page, errors = console
    # the default frame is the vehicle's: W is forward as the pilot sees the vehicle (it starts at yaw 0)
    assert page.input_value("#frame") == "vehicle"
    assert abs(http.get("/api/state").json()["xi"][3]) > 0.999
    _claim(page)
    start = _ee(http)
    page.keyboard.down("w")
    _wait_for("the end effector to move forward (+x)", _moved(http, start, 0, 1.0))
    now = _ee(http)
    assert now[0] - start[0] > abs(now[1] - start[1]), "forward, not sideways"
    # a few key presses, each one input event -> first frame showing it, split into its legs
    page.keyboard.up("w")
    for key in "wawd" * 3:
        page.keyboard.down(key)
        time.sleep(0.15)
        page.keyboard.up(key)
    lat = _wait_for("latency samples", lambda: (L := page.evaluate("window.uvmsConsole.latency()"))["n"] >= 3 and L)
    for leg in ("p50", "p95", "up", "loop", "down"):
        assert isinstance(lat[leg], (int, float)), (leg, lat)
    assert lat["p95"] >= lat["p50"] > 0 and lat["loop"] >= 0
    page.keyboard.down("w")  # the HUD shows the figures while driving
    page.wait_for_function("document.getElementById('h-lat').textContent.includes(' ms')", timeout=WAIT * 1000)
    legs = page.inner_text("#h-legs")
    assert "up" in legs and "sim" in legs and "down" in legs, legs
    _shot(page, "web-latency-legs.png")
    page.keyboard.up("w")
    _stopped_by_page(page, http)
    assert errors == []


@pytest.mark.parametrize(
    ("width", "height", "touch"), [(1280, 600, False), (1024, 768, True), (768, 1024, True)], ids=str
)
def test_console_is_usable_on_small_screens(
    browser: Any, base: str, http: httpx.Client, width: int, height: int, touch: bool
) -> None:
    page = browser.new_page(viewport={"width": width, "height": height}, has_touch=touch)
    errors: list[str] = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.goto(base + "/?scene=0")
    page.wait_for_selector("#link.ok", timeout=WAIT * 1000)
    page.wait_for_function("document.getElementById('h-depth').textContent.endsWith(' m')", timeout=WAIT * 1000)
    size = page.evaluate("[document.documentElement.scrollWidth, document.documentElement.scrollHeight]")
    assert size[0] <= width and size[1] <= height, "the page scrolls"
    # what a pilot needs without scrolling: claim, both sticks, the e-stop, and the HUD
    for el in ("#claim", "#stick-lin", "#stick-ang", "#estop", "#hud"):
        box = page.locator(el).bounding_box()
        assert box is not None and box["y"] >= 0 and box["y"] + box["height"] <= height + 0.5, (el, box)
        assert box["x"] >= 0 and box["x"] + box["width"] <= width + 0.5, (el, box)
    _shot(page, f"web-{width}x{height}.png")
    page.close()
    assert errors == []


def test_the_hud_shows_the_registry_fields(browser: Any, base: str, http: httpx.Client) -> None:
    """The HUD draws the list at /api/state/fields: a field it has no view of gets a row of its own."""
    served = http.get("/api/state/fields").json()["fields"]
    extra = next(f for f in served if f["name"] == "ee_position")
    assert extra["hud"] == ""  # not on the HUD: the page below is told it is
    page = browser.new_page(viewport={"width": 1280, "height": 720})
    errors: list[str] = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    listed = [*served[:-1], {**extra, "hud": "ee position"}, served[-1]]
    page.route("**/api/state/fields", lambda route: route.fulfill(json={"fields": listed}))
    page.goto(base + "/?scene=0")
    row = "document.getElementById('h-f-ee_position')"  # added once the page has the list
    page.wait_for_function(f"{row} !== null && {row}.textContent.endsWith(' m')", timeout=WAIT * 1000)
    shown = [f["name"] for f in page.evaluate("window.uvmsConsole.ui.hud")]
    assert shown == [f["name"] for f in listed if f["hud"]]
    assert page.inner_text("#hud").count("ee position") == 1
    assert page.evaluate("document.getElementById('h-depth').textContent").endswith(" m")  # the views still draw
    page.close()
    assert errors == []


def test_water_panel_sets_the_current_and_names_a_bad_field(console: tuple[Any, list[str]], http: httpx.Client) -> None:
    page, errors = console
    _claim(page)
    page.click("#water summary")
    page.wait_for_function("document.getElementById('w-vx').value !== ''", timeout=WAIT * 1000)  # the server's
    page.select_option("#w-kind", "gauss_markov")
    page.fill("#w-seed", "9")
    page.fill("#w-speed-sigma", "0.2")
    page.fill("#w-speed-mu", "0.5")
    page.click("#w-apply")
    _message(page, "Current set: Gauss-Markov")
    _shot(page, "console-water.png")
    gm = http.get("/api/environment/current").json()["setting"]["gauss_markov"]
    assert gm["seed"] == 9 and gm["speed"]["sigma"] == 0.2 and gm["speed"]["mu"] == 0.5
    shown = {page.text_content("#h-current") for _ in range(3) if not page.wait_for_timeout(400)}
    assert len(shown) > 1, shown  # the HUD shows the water changing
    page.fill("#w-speed-mu", "-1")
    page.click("#w-apply")
    _message(page, "gauss_markov.speed.mu: Input should be greater than or equal to 0")
    page.select_option("#w-kind", "constant")
    for axis, value in zip("xyz", ("0.4", "0.1", "0"), strict=True):
        page.fill(f"#w-v{axis}", value)
    page.click("#w-apply")
    _message(page, "Current set: constant")
    assert http.get("/api/environment/current").json()["velocity"] == [0.4, 0.1, 0.0]
    # the one error the browser logs is the refusal asked for
    assert [e for e in errors if "422" not in e] == [] and len(errors) == 1


def test_a_refused_priority_is_shown_to_the_pilot(browser: Any, tmp_path: Path) -> None:
    # as most users run it: without the right to a real-time priority (here: CAP_SYS_NICE dropped)
    unprivileged = ("setpriv", "--bounding-set", "-sys_nice", "--inh-caps", "-sys_nice") if privileged() else ()
    if unprivileged and shutil.which("setpriv") is None:
        pytest.skip("needs setpriv to run the server without the right to a real-time priority")
    with served(tmp_path, prefix=unprivileged) as run:
        said = httpx.get(f"{run.base}/api/health", timeout=WAIT).json()["priority"]
        assert said.startswith("loop process normal; realtime refused: "), said
        assert "; server normal; realtime refused: " in said, said
        page = browser.new_page(viewport={"width": 1280, "height": 720})
        page.goto(run.base + "/?scene=0")
        page.wait_for_selector("#link.ok", timeout=WAIT * 1000)
        _wait_for("the priority warning", lambda: "realtime refused" in page.inner_text("#message"))
        assert f"Scheduling: {said}." in page.inner_text("#message")
        page.close()
