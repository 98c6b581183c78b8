"""The server's scheduling priority (server.priority), each case in a fresh interpreter: never this test process's."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest
from test_server_helpers import privileged

# In the child: a thread started before the change and one after, then what each thread runs at.
_PROBE = """
import json, os, threading
from server import priority
if UNPRIVILEGED and os.geteuid() == 0:
    os.setuid(65534)  # nobody: the capabilities go with root
threads = lambda: sorted(int(t) for t in os.listdir("/proc/self/task"))
seen = lambda: {str(t): [os.sched_getscheduler(t), os.getpriority(os.PRIO_PROCESS, t)] for t in threads()}
stop = threading.Event()
threading.Thread(target=stop.wait, daemon=True).start()
out = {"start": seen()}
for level in LEVELS:
    out[level] = [priority.set_priority(level), priority.current]
    threading.Thread(target=stop.wait, daemon=True).start()
    out[level].append(seen())
print(json.dumps(out))
"""


def _child(code: str) -> str:
    """What ``code`` prints, run in a fresh interpreter (it must succeed)."""
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=60,
        env={**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)},
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    return done.stdout


def _run(levels: tuple[str, ...], unprivileged: bool = False) -> dict:
    return json.loads(_child(f"LEVELS, UNPRIVILEGED = {levels!r}, {unprivileged!r}\n" + _PROBE).splitlines()[0])


needs_linux = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="SCHED_FIFO and /proc are Linux's")
needs_rt = pytest.mark.skipif(not privileged(), reason="this machine grants no real-time priority")


@needs_linux
@needs_rt
def test_each_level_moves_every_thread_and_normal_goes_back() -> None:
    out = _run(("realtime", "high", "normal"))
    start = set(out["start"])
    said, current, threads = out["realtime"]
    assert said == current == "realtime (SCHED_FIFO 10)"
    assert {p for p, _ in threads.values()} == {os.SCHED_FIFO} and start < set(threads)  # the later thread too
    said, _, threads = out["high"]
    assert said == "high (nice -10)" and {tuple(v) for v in threads.values()} == {(os.SCHED_OTHER, -10)}
    said, _, threads = out["normal"]
    assert said == "normal" and {tuple(v) for v in threads.values()} == {(os.SCHED_OTHER, 0)}


@needs_linux
def test_a_refused_level_falls_to_the_next_and_says_why() -> None:
    if os.geteuid() != 0 and privileged():
        pytest.skip("this user may take a real-time priority: nothing is refused")
    out = _run(("realtime",), unprivileged=True)  # as root (the CI's container), the child becomes nobody
    said, current, threads = out["realtime"]
    assert said == current
    assert said.startswith("normal; realtime refused: ") and "high refused: " in said, said
    assert {p for p, _ in threads.values()} == {os.SCHED_OTHER}


@needs_linux
@needs_rt
def test_a_child_process_drops_the_inherited_priority() -> None:
    child = (
        "import os, subprocess, sys\n"
        "code = 'import os; from server.priority import drop; a = os.sched_getscheduler(0); drop(); "
        "print(a, os.sched_getscheduler(0), os.getpriority(os.PRIO_PROCESS, 0))'\n"
        "print(subprocess.run([sys.executable, '-c', code], capture_output=True, text=True).stdout)\n"
    )
    # the parent ends at SCHED_FIFO with a niceness of -10, as a server that fell back once and rose again
    parent = (
        "from server import priority\n"
        "for level in ('realtime', 'high', 'realtime'):\n"
        "    priority.set_priority(level)\n"
    )
    inherited, after, niceness = (int(x) for x in _child(parent + child).split())
    assert inherited == os.SCHED_FIFO  # what a run's worker gets from the server
    assert (after, niceness) == (os.SCHED_OTHER, 0)


@needs_linux
@needs_rt
def test_a_loop_that_cannot_sleep_runs_at_normal_until_it_can() -> None:
    code = (
        "import json, os\n"
        "from server.priority import LoopPriority\n"
        "p = LoopPriority('realtime')\n"
        "out = [[p.said, os.sched_getscheduler(0)]]\n"
        "for share in (0.7, 0.85, 0.6, 0.4):\n"  # the ticks' share of their period: drop at 0.8, back below 0.5
        "    out.append([p.load(share), os.sched_getscheduler(0)])\n"
        "for speed in (2.0, None, 1.0, 0.5):\n"
        "    out.append([p.pace(speed), os.sched_getscheduler(0)])\n"
        "print(json.dumps(out))\n"
    )
    out = json.loads(_child(code))
    rt, fifo, other = "realtime (SCHED_FIFO 10)", os.SCHED_FIFO, os.SCHED_OTHER
    suspended = "normal; realtime suspended: the ticks take 80% of their period or more"
    assert out == [
        [rt, fifo], [None, fifo], [suspended, other], [None, other], [rt, fifo],
        ["normal", other], ["normal", other], [rt, fifo], [rt, fifo],
    ]  # fmt: skip
