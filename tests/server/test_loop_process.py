"""The loop in its own process: a loop process that dies is reported, never waited for."""

from __future__ import annotations

import os
import signal
import threading
import time

from test_server_helpers import WAIT, make_client, wait_for


def test_a_killed_loop_process_is_reported_and_every_action_fails_at_once(tmp_path) -> None:
    with make_client(tmp_path) as c:
        svc = c.app.state.services  # type: ignore[attr-defined]
        assert svc.loop.pid != os.getpid() and c.get("/api/health").json()["loop_alive"] is True
        # the reader thread held up (as a busy host does): it comes to the pipe's end late, and
        # whoever finds the process ended first must still find the last state marked
        assert c.post("/api/sim/resume").status_code == 200  # states keep coming
        held = threading.Event()

        def hold_up() -> None:
            held.set()
            time.sleep(0.5)

        svc.loop.on_publish(hold_up)
        assert held.wait(WAIT), "no state came"
        os.kill(svc.loop.pid, signal.SIGKILL)
        health = wait_for(lambda: (h := c.get("/api/health").json())["status"] == "degraded" and h, "health to degrade")
        assert health["loop_alive"] is False
        state = c.get("/api/state").json()  # the last state, marked as what it now is
        assert state["diverged"] is True and state["paused"] is True
        assert "loop process ended" in state["reason"] and "-9" in state["reason"], state["reason"]
        # no action waits for a loop that is gone (the action timeout would answer 503 too, after 30 s)
        for path in ("/api/sim/pause", "/api/teleop/estop"):
            r = c.post(path)
            assert r.status_code == 503 and "loop process ended" in r.json()["detail"], (path, r.text)


def test_cached_counts_a_kernel_once_it_is_compiled_into_this_cache(tmp_path, monkeypatch) -> None:
    """What decides whether the fork server loads the loop's kernels (else the loop process compiles them)."""
    import numpy as np

    from server.startup import loop_cached
    from uvms import Simulation, load_model
    from uvms._numba_cache import cached

    # a kernel in a file of its own: its cache entry cannot exist before this test compiles it
    (tmp_path / "fresh_kernel.py").write_text(
        "from numba import njit\n\n\n@njit(cache=True)\ndef twice(x):\n    return 2.0 * x\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    import fresh_kernel  # type: ignore[import-not-found]

    assert not cached(fresh_kernel.twice)
    assert fresh_kernel.twice(1.5) == 3.0
    assert cached(fresh_kernel.twice)
    assert not cached(fresh_kernel.twice, np.sum)  # not a cached kernel: not in the cache
    Simulation(load_model()).step()
    assert loop_cached()


def test_a_loop_process_of_the_default_settings_runs_the_fork_servers_simulation(tmp_path) -> None:
    """The fork server's warm-up simulation serves a loop process of its settings, and no other."""
    from server.loop_process import _prebuilt
    from server.settings import Settings
    from server.startup import warm_loop

    dt = Settings.model_fields["control_period"].default
    warm_loop()  # the kernels in the cache (a first test run compiles them), then the fork server's warm-up
    import server.loop_preload as preload

    if preload.simulation is None:  # imported before the kernels were cached: the warm-up did nothing
        preload._warm()
    sim = preload.simulation
    assert sim is not None and sim.config.dt == dt and sim.telemetry.t == 0.0
    assert _prebuilt(None, dt) is sim
    assert _prebuilt(None, dt / 4) is None  # another period
    assert _prebuilt(str(tmp_path / "other.toml"), dt) is None  # another model
    with make_client(tmp_path) as c:  # and the server's copy of the model is the loop process's
        svc = c.app.state.services  # type: ignore[attr-defined]
        assert svc.model.n_joints == svc.loop.model.n_joints == sim.model.n_joints
        assert c.get("/api/control/settings/ranges").status_code == 200


def test_nothing_cached_tells_a_first_start_from_the_folder_alone(tmp_path, monkeypatch) -> None:
    """What makes the server import viser only after the compile helper (a first start), read without numba."""
    import subprocess
    import sys

    from server.startup import nothing_cached

    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))
    assert nothing_cached()
    (tmp_path / "uvms_0123").mkdir()  # as numba's first cache entry makes
    assert not nothing_cached()
    code = "import sys; from server.startup import nothing_cached; nothing_cached(); print('numba' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code], capture_output=True, text=True).stdout.strip() == "False"
