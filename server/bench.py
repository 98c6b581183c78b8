"""``uvms bench server``: the real-time server under a pilot and its state subscribers.

For each case (control period 8 ms or 2 ms; 10 or 50 state subscribers at 60 Hz) it starts
``uvms serve`` as a separate process on free loopback ports, connects one pilot streaming twists
over the teleop WebSocket at 60 Hz and the subscribers of the state WebSocket for ``duration``
seconds, and prints one line per case with the goal beside each figure:

* command-to-state latency p50/p99/max: from the moment the pilot sends a command (carrying a
  sequence number) to the first state message, on each subscriber, computed with it
  (``command_seq``); split into its legs as the console's HUD does: pilot -> server (until the
  server received it), server -> state (until a published state used it, on the server's own
  clock: ``wall - command_wall``), state -> client (until the subscriber had it). The first and
  last leg need the two clocks related: estimated from the acks' ``received``/``answered`` (the
  round trip with the least delay, NTP-style); their sum is exact, as is the middle leg. Beside
  the last leg, how late the clients' own event loop woke for a timer (``LAG_PROBE``): a state
  already in the client's socket waits that long, a share of the leg that is the clients' and
  the machine's, not the server's;
* the loop rate achieved over the whole run against its target, and the overruns;
* the tick compute time (the loop's own statistics, last 1024 ticks) and the server's memory: the
  RSS of all its processes (the server, its loop process and the fork server it was forked from,
  multiprocessing's resource tracker) added up, which counts the libraries and the copy-on-write
  pages they share once per process, and their PSS, which counts a shared page once in all;
* the start: from launching ``uvms serve`` to the first answer of ``/api/health`` and to the loop
  running ("ready, the loop runs"), cold (``NUMBA_CACHE_DIR`` an empty folder and no bytecode
  yet, as a new user's first start) and warm (the start after it), with the CPU time of the
  server's processes until ready (the kernel-compiling helper process not included), which the
  load of other processes changes less than the wall time; and the warm start once more without
  bytecode (PYTHONDONTWRITEBYTECODE, as this sandbox sets it), to show that cost.

One case more is flown as a pilot flies, with the 3D scene open in a browser (headless
chromium, its WebGL drawn in software on a machine without a GPU: a load a pilot's GPU would
take): the server then draws the scene 30 times a second, in the process that serves the
WebSockets.

The clients run in this process, the server in its own, both on this machine: on a small machine
they compete for the same cores, which is the honest setting for a pilot's laptop. The
subscribers decode only the fields they need (msgspec), as a lean client would.
"""

from __future__ import annotations

import asyncio
import contextlib
import importlib.util
import json
import math
import os
import re
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import msgspec
import numpy as np

# (control period [s], state subscribers, goal of the command-to-state p99 [ms])
CASES = ((0.008, 10, 30.0), (0.008, 50, 50.0), (0.002, 10, 30.0), (0.002, 50, 50.0))
# and as a pilot flies: the 3D scene open in a browser (the server then draws it, 30 frames a second)
VIEWED = ((0.008, 10, 30.0), (0.002, 10, 30.0))
CHROMIUM = Path("/usr/bin/chromium")  # Debian's, as the browser tests use
PILOT_RATE = 60.0  # Hz
STATE_RATE = 60.0  # Hz
STARTUP = 180.0  # s: the first start may compile kernels
GOAL_RATE_ERROR = 0.01
GOAL_RSS_MB = 400.0
GOAL_HEALTH_S = 5.0  # first answer of /api/health, warm or cold
GOAL_LIVE_S = {"warm": 3.0, "cold": 30.0}  # the loop runs
# The clients' event loop checks how late it wakes for a timer this often [s]: a state that
# reached the client's socket waits as long for it, so this is the client's (and the machine's)
# share of the state -> client leg, not the server's.
LAG_PROBE = 0.005


class _Seen(msgspec.Struct):
    """The fields of a state message a subscriber needs (the rest is skipped undecoded)."""

    command_seq: int | None = None
    command_wall: float | None = None
    wall: float = 0.0


def _start_server(period: float, runs_dir: str, root: str | None = None) -> tuple[subprocess.Popen[str], str, str]:
    """``uvms serve`` on free ports; returns (process, base URL, the 3D scene's URL) once the loop runs.

    ``root``: run the server of another source tree (a before/after comparison), else this one.
    """
    env = {**os.environ, "UVMS_CONTROL_PERIOD": str(period), "UVMS_RUNS_DIR": runs_dir, "PYTHONUNBUFFERED": "1"}
    if root is not None:
        env["PYTHONPATH"] = root
    cmd = [sys.executable, "-m", "server.cli", "serve", "--host", "127.0.0.1", "--port", "0", "--viser-port", "0"]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=root)
    assert proc.stdout is not None
    end = time.monotonic() + STARTUP
    seen: list[str] = []
    base = scene = ""
    while time.monotonic() < end:
        line = proc.stdout.readline()
        if not line and proc.poll() is not None:
            break
        seen.append(line)
        if m := re.search(r"simulator at (http://127\.0\.0\.1:\d+)/", line):
            base = m.group(1)
        if m := re.search(r"3D scene at (http://127\.0\.0\.1:\d+/)", line):
            scene = m.group(1)
        # the loop runs: "ready" (a server from before the background start: its scene's line)
        old_style = "3D scene at" in line and not any("starting (" in x for x in seen)
        if base and ("ready, the loop runs" in line or old_style):
            # keep reading its output, or a full pipe would block the server on its next log line
            threading.Thread(target=proc.stdout.read, daemon=True).start()
            return proc, base, scene
    proc.kill()
    raise RuntimeError("uvms serve did not start:\n" + "".join(seen[-20:]))


def _cpu_s(pid: int) -> float:
    """User + system CPU time a process used so far [s] (Linux /proc)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _server_tree(pid: int) -> dict[int, str]:
    """The server's processes, pid -> role: itself, its loop process (and the fork server it came from), the tracker.

    The kernel-compiling helper of a first start (``uvms._numba_cache``) is left out: it is not the
    server's own work and ends once it compiled.
    """
    parents: dict[int, int] = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            parents[int(stat.parent.name)] = int(stat.read_text().rsplit(")", 1)[1].split()[1])
        except (OSError, ValueError):
            continue  # it ended meanwhile
    tree, todo = {pid: "server"}, [pid]
    while todo:
        parent = todo.pop()
        for child, ppid in parents.items():
            if ppid != parent or child in tree:
                continue
            try:
                cmdline = Path(f"/proc/{child}/cmdline").read_bytes().decode(errors="replace")
            except OSError:
                continue
            if "uvms._numba_cache" in cmdline:
                continue
            if "forkserver" in cmdline:  # the fork server, and the loop process forked from it
                tree[child] = "loop process" if tree[parent] == "fork server" else "fork server"
            elif "spawn_main" in cmdline:
                tree[child] = "loop process"
            else:
                tree[child] = "tracker" if "resource_tracker" in cmdline else "other"
            todo.append(child)
    return tree


def _tree_cpu_s(pid: int) -> float:
    """CPU time of the server's processes so far [s]."""
    total = 0.0
    for p in _server_tree(pid):
        try:
            total += _cpu_s(p)
        except OSError:
            continue
    return total


def time_start(cold: bool, pycache: str, bytecode: bool = True, root: str | None = None) -> tuple[float, float, float]:
    """Start ``uvms serve`` once: (first /api/health answer, loop running, server CPU until then) [s].

    Args:
        cold: with an empty kernel cache (``NUMBA_CACHE_DIR`` a fresh folder).
        pycache: the folder of Python's bytecode for this start (``PYTHONPYCACHEPREFIX``): the
            bytecode of the files in the tree and the environment is neither read from nor written
            beside them, so a start sees exactly what the earlier starts with the same folder wrote.
        bytecode: Python writes bytecode (a user's machine); without, as in a sandbox that sets
            PYTHONDONTWRITEBYTECODE, every start compiles every module it imports again.
        root: the source tree of the server (default: this one).
    """
    import httpx

    with tempfile.TemporaryDirectory(prefix="uvms-bench-") as folder:
        env = {
            **os.environ, "UVMS_RUNS_DIR": str(Path(folder) / "runs"), "PYTHONUNBUFFERED": "1",
            "PYTHONPYCACHEPREFIX": pycache,
        }  # fmt: skip
        env.pop("PYTHONDONTWRITEBYTECODE", None)
        if not bytecode:
            env["PYTHONDONTWRITEBYTECODE"] = "1"
        if cold:
            env["NUMBA_CACHE_DIR"] = str(Path(folder) / "numba")
            Path(env["NUMBA_CACHE_DIR"]).mkdir()
        if root is not None:
            env["PYTHONPATH"] = root
        cmd = [sys.executable, "-m", "server.cli", "serve", "--host", "127.0.0.1", "--port", "0", "--viser-port", "0"]
        began = time.perf_counter()
        proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=root)
        assert proc.stdout is not None
        health: list[float] = []

        def poll(base: str) -> None:
            while proc.poll() is None:
                try:
                    httpx.get(f"{base}/api/health", timeout=5.0)
                except httpx.HTTPError:
                    time.sleep(0.02)
                    continue
                health.append(time.perf_counter() - began)
                return

        try:
            for line in proc.stdout:
                if m := re.search(r"simulator at (http://127\.0\.0\.1:\d+)/", line):
                    threading.Thread(target=poll, args=(m.group(1),), daemon=True).start()
                if "ready, the loop runs" in line:
                    live, cpu = time.perf_counter() - began, _tree_cpu_s(proc.pid)
                    break
            else:
                raise RuntimeError("uvms serve ended before its loop ran")
            while not health and time.perf_counter() - began < live + 5.0:
                time.sleep(0.01)
        finally:
            proc.terminate()
            proc.wait(30)
    return (health[0] if health else math.nan), live, cpu


def startup_lines(root: str | None = None) -> list[str]:
    """One line per start with the goals beside the figures.

    Cold is a new user's first start (no kernel cache, no bytecode yet; it writes both), warm the
    start after it. A third start shows what the same warm start costs where Python writes no
    bytecode (this sandbox sets PYTHONDONTWRITEBYTECODE): not a user's case, but a real cost to see.
    """
    lines = []
    with tempfile.TemporaryDirectory(prefix="uvms-bench-pyc-") as pycache:
        time_start(False, pycache, True, root)  # fills this tree's kernel cache if it is not yet
        with tempfile.TemporaryDirectory(prefix="uvms-bench-pyc-") as fresh, tempfile.TemporaryDirectory() as empty:
            starts = [
                ("cold", True, fresh, True), ("warm", False, fresh, True), ("warm, no bytecode", False, empty, False),
            ]  # fmt: skip
            for kind, cold, folder, bytecode in starts:
                health, live, cpu = time_start(cold, folder, bytecode, root)
                goal = GOAL_LIVE_S["cold" if cold else "warm"]
                ok_h = "ok" if health <= GOAL_HEALTH_S else "MISSED"
                ok_l = "ok" if live <= goal else "MISSED"
                lines.append(
                    f"server start, {kind}: /api/health answers at {health:.1f} s (goal <= {GOAL_HEALTH_S:.0f} s: "
                    f"{ok_h}), the loop runs at {live:.1f} s (goal <= {goal:.0f} s: {ok_l}); server CPU until "
                    f"then {cpu:.1f} s"
                )
    return lines


def _memory_mb(pid: int) -> tuple[float, float]:
    """(resident set size, proportional set size) of a process [MB] (Linux /proc).

    The PSS shares each page among the processes that map it (the libraries two Python processes
    both load count half in each), so the PSS of a group of processes adds up to their memory.
    """
    values = {}
    for line in Path(f"/proc/{pid}/smaps_rollup").read_text().splitlines():
        key, _, rest = line.partition(":")
        if key in ("Rss", "Pss"):
            values[key] = int(rest.split()[0]) / 1024.0
    return values.get("Rss", math.nan), values.get("Pss", math.nan)


def _memory(pid: int) -> str:
    """The server's memory, all its processes together and each ("RSS 420 MB, PSS 380 MB (server ...)")."""
    parts: dict[str, tuple[float, float]] = {}
    for p, role in _server_tree(pid).items():
        try:
            rss, pss = _memory_mb(p)
        except OSError:
            continue
        old = parts.get(role, (0.0, 0.0))
        parts[role] = (old[0] + rss, old[1] + pss)
    rss = sum(r for r, _ in parts.values())
    pss = sum(p for _, p in parts.values())
    ok = "ok" if rss < GOAL_RSS_MB else "MISSED"
    each = " + ".join(f"{role} {r:.0f}/{p:.0f}" for role, (r, p) in parts.items())
    return f"RSS {rss:.0f} MB (goal < {GOAL_RSS_MB:.0f} MB: {ok}), PSS {pss:.0f} MB; RSS/PSS {each}"


async def _load(base: str, duration: float, subscribers: int) -> dict[str, Any]:
    """Drive the server: returns the latencies and their legs [ms] and the loop figures."""
    import httpx
    from websockets.asyncio.client import connect

    ws_base = base.replace("http://", "ws://")
    decode = msgspec.json.Decoder(_Seen).decode
    async with httpx.AsyncClient(base_url=base, timeout=30.0) as http:
        token = (await http.post("/api/teleop/claim", json={"pilot": "bench"})).json()["token"]  # a fresh server: free
        sent: dict[int, float] = {}
        acks: list[tuple[float, float, float, float]] = []  # (sent, acked, received, answered)
        received: dict[int, float] = {}  # seq -> when the server received it [server s]
        used: dict[int, float] = {}  # seq -> server time of the first state that used it [server s]
        samples: list[tuple[int, float]] = []  # (seq, when a subscriber had the first state with it)
        stop = asyncio.Event()
        lags: list[float] = []  # how late the clients' own event loop woke for a timer [s]

        async def probe() -> None:
            while not stop.is_set():
                due = time.perf_counter() + LAG_PROBE
                await asyncio.sleep(LAG_PROBE)
                lags.append(time.perf_counter() - due)

        async def pilot() -> None:
            async with connect(f"{ws_base}/api/teleop/ws?token={token}") as ws:

                async def drain() -> None:
                    async for text in ws:  # the acks: they relate the two clocks
                        now = time.perf_counter()
                        ack = json.loads(text)
                        if ack.get("type") == "ack" and ack.get("seq") in sent and "received" in ack:
                            acks.append((sent[ack["seq"]], now, ack["received"], ack["answered"]))
                            received[ack["seq"]] = ack["received"]

                drainer = asyncio.create_task(drain())
                seq, t0 = 0, time.perf_counter()
                while not stop.is_set():
                    seq += 1
                    t = time.perf_counter() - t0
                    twist = [0.05 * math.sin(t), 0.05 * math.cos(t), 0.0, 0.0, 0.0, 0.1 * math.sin(0.5 * t)]
                    sent[seq] = time.perf_counter()
                    await ws.send(json.dumps({"twist": twist, "frame": "vehicle", "seq": seq, "sent": sent[seq]}))
                    await asyncio.sleep(max(0.0, t0 + seq / PILOT_RATE - time.perf_counter()))
                drainer.cancel()

        async def subscriber() -> None:
            async with connect(f"{ws_base}/api/state/ws?rate={STATE_RATE}", max_size=2**22) as ws:
                last: int | None = None
                while not stop.is_set():
                    message = await ws.recv()
                    now = time.perf_counter()
                    seen = decode(message)
                    seq = seen.command_seq or 0
                    if last is None:  # commands sent before this subscriber was listening do not count
                        last = seq
                        continue
                    if seq > last and seq not in used:
                        used[seq] = seen.wall
                    # every command between the last one seen and this one is reflected for the first time
                    for s in range(last + 1, seq + 1):
                        if s in sent:
                            samples.append((s, now))
                    last = max(last, seq)

        before = (await http.get("/api/state")).json()
        wall0 = time.perf_counter()
        tasks = [asyncio.create_task(pilot()), asyncio.create_task(probe())]
        tasks += [asyncio.create_task(subscriber()) for _ in range(subscribers)]
        await asyncio.sleep(duration)
        after = (await http.get("/api/state")).json()
        wall = time.perf_counter() - wall0
        stop.set()
        await asyncio.wait(tasks, timeout=5.0)
        for task in tasks:
            task.cancel()
    return {
        "before": before, "after": after, "wall": wall, "commands": len(sent), "sent": sent, "acks": acks,
        "received": received, "used": used, "samples": samples, "lags": np.array(lags) * 1e3,
    }  # fmt: skip


def _legs(r: dict[str, Any]) -> dict[str, np.ndarray]:
    """Total latency and its legs [ms] per sample; the clocks related by the least-delay ack."""
    total = np.array([(now - r["sent"][s]) * 1e3 for s, now in r["samples"]])
    out: dict[str, np.ndarray] = {"total": total}
    if not r["acks"]:
        return out
    # offset = server clock - client clock, from the ack with the shortest round trip (NTP-style)
    best = min(r["acks"], key=lambda a: (a[1] - a[0]) - (a[3] - a[2]))
    t_sent, t_ack, s_recv, s_ans = best
    offset = s_recv - (t_sent + ((t_ack - t_sent) - (s_ans - s_recv)) / 2)
    rows = [
        (s, now) for s, now in r["samples"] if s in r["received"] and s in r["used"]
    ]  # commands a state used as such (a coalesced one never was)
    out["pilot_server"] = np.array([(r["received"][s] - offset - r["sent"][s]) * 1e3 for s, _ in rows])
    out["server_state"] = np.array([(r["used"][s] - r["received"][s]) * 1e3 for s, _ in rows])
    out["state_client"] = np.array([(now - (r["used"][s] - offset)) * 1e3 for s, now in rows])
    return out


def _pct(a: np.ndarray, q: float) -> float:
    return float(np.percentile(a, q)) if a.size else math.nan


@contextlib.contextmanager
def _viewer(url: str) -> Iterator[None]:
    """The 3D scene at ``url`` open in headless chromium (its own thread and process) while inside."""
    from playwright.sync_api import sync_playwright

    opened, done, failed = threading.Event(), threading.Event(), []

    def view() -> None:
        try:
            with sync_playwright() as p:
                browser = p.chromium.launch(executable_path=str(CHROMIUM), args=["--no-sandbox"])
                browser.new_page(viewport={"width": 1280, "height": 720}).goto(url)
                opened.set()
                done.wait()
                browser.close()
        except Exception as exc:  # reported by the case's line, not raised in a thread
            failed.append(exc)
            opened.set()

    thread = threading.Thread(target=view, daemon=True)
    thread.start()
    opened.wait(60.0)
    if failed:
        raise RuntimeError(f"the scene viewer failed: {failed[0]}")
    try:
        time.sleep(3.0)  # the page loads the scene before the clock starts
        yield
    finally:
        done.set()
        thread.join(30.0)


def _one(
    period: float, subscribers: int, goal_ms: float, duration: float, root: str | None = None, viewed: bool = False
) -> list[str]:
    import httpx

    with tempfile.TemporaryDirectory(prefix="uvms-bench-") as runs_dir:
        proc, base, scene = _start_server(period, runs_dir, root)
        try:
            time.sleep(2.0)  # let the loop settle after start-up
            with _viewer(scene) if viewed else contextlib.nullcontext():
                r = asyncio.run(_load(base, duration, subscribers))
            memory = _memory(proc.pid)
            scheduling = httpx.get(f"{base}/api/health", timeout=30.0).json().get("priority") or "not reported"
        finally:
            proc.terminate()
            proc.wait(30)
    before, after = r["before"], r["after"]
    target = 1.0 / period
    # both ends stamped by the server's own clock when it published those states
    wall = after["wall"] - before["wall"]
    rate = (after["tick"] - before["tick"]) / wall
    overruns = after["loop"]["overruns"] - before["loop"]["overruns"]
    error = abs(rate - target) / target
    legs = _legs(r)
    lat = legs["total"]
    ms = period * 1e3
    case = f"{ms:g} ms, {subscribers} subscribers" + (", the 3D scene in a browser" if viewed else "")
    ok = "ok" if _pct(lat, 99) <= goal_ms else "MISSED"
    lines = [
        f"server {case}: command-to-state p50 {_pct(lat, 50):.1f} ms, p99 {_pct(lat, 99):.1f} ms, "
        f"max {float(lat.max()) if lat.size else math.nan:.1f} ms (goal p99 <= {goal_ms:.0f} ms: {ok}; "
        f"{lat.size} samples, {r['commands']} commands at {PILOT_RATE:.0f} Hz, states at {STATE_RATE:.0f} Hz)",
    ]
    if "pilot_server" in legs:
        lines.append(
            f"server {case}: legs p50/p99: pilot -> server {_pct(legs['pilot_server'], 50):.1f}/"
            f"{_pct(legs['pilot_server'], 99):.1f} ms, server -> state {_pct(legs['server_state'], 50):.1f}/"
            f"{_pct(legs['server_state'], 99):.1f} ms, state -> client {_pct(legs['state_client'], 50):.1f}/"
            f"{_pct(legs['state_client'], 99):.1f} ms (of which the clients' own event loop was late to wake "
            f"{_pct(r['lags'], 50):.1f}/{_pct(r['lags'], 99):.1f} ms)"
        )
    ok = "ok" if error <= GOAL_RATE_ERROR else "MISSED"
    lines += [
        f"server {case}: loop {rate:.2f} Hz vs {target:.0f} Hz ({100 * error:.2f} % off, goal <= "
        f"{100 * GOAL_RATE_ERROR:.0f} %: {ok}), {overruns} overruns in {wall:.0f} s; tick p50 "
        f"{after['loop']['tick_p50_ms']:.2f} ms, p99 {after['loop']['tick_p99_ms']:.2f} ms; {memory}",
        f"server {case}: scheduling priority (server.priority): {scheduling}",
    ]
    return lines


def bench_lines(duration: float = 30.0, root: str | None = None) -> list[str]:
    """Run the server benchmark for each case for ``duration`` seconds; the report lines.

    ``root``: the source tree of the server to measure (default: this one).
    """
    lines = []
    for period, subscribers, goal in CASES:
        lines.extend(_one(period, subscribers, goal, duration, root))
    for period, subscribers, goal in VIEWED:
        if not CHROMIUM.exists() or importlib.util.find_spec("playwright") is None:
            lines.append(
                f"server {period * 1e3:g} ms, the 3D scene in a browser: skipped (needs {CHROMIUM} and playwright)"
            )
            continue
        lines.extend(_one(period, subscribers, goal, duration, root, viewed=True))
    lines.extend(startup_lines(root))
    load = os.getloadavg()
    lines.append(
        f"server bench: load average {load[0]:.1f} / {load[1]:.1f} / {load[2]:.1f} (1 / 5 / 15 min), "
        f"{os.cpu_count()} cores"
    )
    return lines


if __name__ == "__main__":
    if sys.argv[1:2] == ["start"]:  # the start figures alone: python -m server.bench start [ROOT]
        print("\n".join(startup_lines(*sys.argv[2:3])))
    else:
        print("\n".join(bench_lines(float(sys.argv[1]) if len(sys.argv) > 1 else 30.0, *sys.argv[2:3])))
