"""A start with kernels to compile: the page and /api/health answer meanwhile, and then the loop runs.

No timing is asserted (the goals, 5 s to the first answer and 30 s to a live loop, live in
``uvms bench server`` and the README): only that the server answers, says what it is doing,
and then runs. The server gets a copy of this run's kernel cache without the sliding-mode
controller's kernels (``smc``): the start goes through every phase of a first start and compiles
a kernel of the loop, in a tenth of the CPU a whole first start takes (the whole loop's kernels
cost two to three minutes of the suite's budget). With no cache yet (the test run alone on a new
machine) it is a whole first start.
"""

from __future__ import annotations

import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest
from test_server_helpers import served

from uvms._numba_cache import configure

# a kernel of the closed loop, left out of the copied cache so that the start compiles it
LOOP_KERNELS = ("smc.*",)


def _cache_to_compile(tmp_path: Path) -> Path:
    """A kernel cache with the loop's kernels missing: a copy of this run's, or an empty one."""
    cache = tmp_path / "numba-cache"
    warm = Path(configure())
    if warm.is_dir():
        shutil.copytree(warm, cache)
        for pattern in LOOP_KERNELS:
            for f in cache.glob(f"*/{pattern}"):
                f.unlink()
    else:
        cache.mkdir()
    return cache


# a whole first start's compilation: one to two minutes on two idle cores, several on a shared, busy
# machine (a timeout of the test, not a goal: those are in `uvms bench server`)
COLD_STARTUP = 900.0


def test_the_page_and_health_answer_while_the_kernels_compile(tmp_path: Path) -> None:
    cache = _cache_to_compile(tmp_path)
    with served(tmp_path / "runs", env={"NUMBA_CACHE_DIR": str(cache)}, ready=False) as run:
        http = httpx.Client(base_url=run.base, timeout=60.0)
        h = http.get("/api/health").json()
        assert h["status"] == "starting", h  # the loop's kernels to compile first
        assert h["loop_alive"] is False and h["startup"]["phase"]
        page = http.get("/")
        assert page.status_code == 200 and "uvms pilot console" in page.text
        assert http.get("/web/console.js").status_code == 200
        r = http.get("/api/state")
        assert r.status_code == 503 and "starting" in r.json()["detail"]
        assert http.get("/api/state/fields").status_code == 200  # the HUD's list needs no loop
        compiled = 0
        end = time.monotonic() + COLD_STARTUP
        while (h := http.get("/api/health").json())["status"] == "starting" and time.monotonic() < end:
            compiled = max(compiled, h["startup"]["kernels_compiled"])
            time.sleep(0.2)
        assert h["status"] == "ok" and h["loop_alive"] is True, h
        assert compiled > 0  # the progress was shown while it compiled
        assert http.get("/api/state").status_code == 200
        output = "".join(run.output)
        assert "kernels compiled" in output and "ready, the loop runs" in output, output
        assert "Traceback" not in output, output


def test_the_server_answers_before_it_imports_numba_pinocchio_or_scipy() -> None:
    """What ``uvms serve`` imports before it listens: the web stack and settings, not the simulation's.

    A fresh process, as ``uvms serve`` starts: numba, pinocchio and scipy (about two seconds
    without bytecode, as on a first start) come later, in the start's thread and the loop process.
    """
    code = (
        "import sys, server.cli, server.main, uvicorn; from server.app import create_app; create_app(); "
        "print(sorted(m for m in ('numba', 'pinocchio', 'scipy', 'trimesh', 'viser') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120)
    assert out.stdout.strip() == "[]", out.stdout


def _descendants(pid: int) -> list[int]:
    """The processes below ``pid`` (Linux: /proc/<pid>/task/*/children)."""
    out: list[int] = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        for child in (task / "children").read_text().split():
            out += [int(child), *_descendants(int(child))]
    return out


def _running(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().split(") ")[-1][0] not in "ZX"  # a zombie has ended
    except FileNotFoundError:
        return False


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_an_interrupt_during_a_first_start_ends_the_server_and_its_compilers(tmp_path: Path) -> None:
    """A new user who gives up on a first start (Ctrl-C while the kernels compile) gets the prompt
    back at once, with no loop process or compiler helper left running (before the fix, the server
    waited for the loop process's compile, 75 s on this machine, and the helper went on)."""
    cache = tmp_path / "empty-cache"
    cache.mkdir()
    with served(tmp_path / "runs", env={"NUMBA_CACHE_DIR": str(cache)}, ready=False) as run:
        http = httpx.Client(base_url=run.base, timeout=60.0)
        end = time.monotonic() + COLD_STARTUP
        while http.get("/api/health").json()["startup"]["kernels_compiled"] == 0 and time.monotonic() < end:
            time.sleep(0.2)
        below = _descendants(run.proc.pid)
        assert len(below) >= 3, below  # the resource tracker, the loop process and its helper
        run.proc.send_signal(signal.SIGINT)
        assert run.proc.wait(timeout=30) in (0, 130)
        deadline = time.monotonic() + 10.0
        while any(map(_running, below)) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not [pid for pid in below if _running(pid)], below
        assert "Traceback" not in "".join(run.output), "".join(run.output)
