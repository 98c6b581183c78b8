"""``uvms bench --server``: the real-time server under a pilot and ten state subscribers.

For each control period (8 ms, the reference, and 2 ms) it starts ``uvms serve`` as a separate
process on free loopback ports, connects one pilot streaming twists over the teleop WebSocket at
60 Hz and ten subscribers of the state WebSocket at 60 Hz for ``duration`` seconds, and prints:

* the loop rate achieved over the whole run against its target, and the overruns;
* the tick compute time p99 (the loop's own statistics, last 1024 ticks);
* command-to-state latency p50/p99: from the moment the pilot sends a command (carrying a
  sequence number) to the first state message, on each subscriber, computed with it
  (``command_seq``);
* the server's resident memory at the end.

Goals: rate within 1 % of target at 8 ms and 2 ms, latency p99 < 30 ms, RSS < 400 MB. The
clients run in this process, the server in its own, both on this machine: on a small machine
they compete for the same cores, which is the honest setting for a pilot's laptop.
"""

from __future__ import annotations

import asyncio
import json
import math
import os
import re
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

PERIODS = (0.008, 0.002)
SUBSCRIBERS = 10
PILOT_RATE = 60.0  # Hz
STATE_RATE = 60.0  # Hz
STARTUP = 180.0  # s: the first start may compile kernels
GOAL_RATE_ERROR = 0.01
GOAL_LATENCY_P99_MS = 30.0
GOAL_RSS_MB = 400.0


def _start_server(period: float, runs_dir: str) -> tuple[subprocess.Popen[str], str]:
    """``uvms serve`` on free ports; returns (process, base URL) once it printed its address."""
    env = {**os.environ, "UVMS_CONTROL_PERIOD": str(period), "UVMS_RUNS_DIR": runs_dir, "PYTHONUNBUFFERED": "1"}
    cmd = [sys.executable, "-m", "uvms.cli", "serve", "--host", "127.0.0.1", "--port", "0", "--viser-port", "0"]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    assert proc.stdout is not None
    end = time.monotonic() + STARTUP
    seen = []
    while time.monotonic() < end:
        line = proc.stdout.readline()
        if not line and proc.poll() is not None:
            break
        seen.append(line)
        if m := re.search(r"simulator at (http://127\.0\.0\.1:\d+)/", line):
            # keep reading its output, or a full pipe would block the server on its next log line
            threading.Thread(target=proc.stdout.read, daemon=True).start()
            return proc, m.group(1)
    proc.kill()
    raise RuntimeError("uvms serve did not start:\n" + "".join(seen[-20:]))


def _rss_mb(pid: int) -> float:
    """Resident set size of a process [MB] (Linux /proc)."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return math.nan


async def _load(base: str, duration: float) -> dict[str, Any]:
    """Drive the server: returns the latencies [ms] and the loop figures."""
    import httpx
    from websockets.asyncio.client import connect

    ws_base = base.replace("http://", "ws://")
    async with httpx.AsyncClient(base_url=base, timeout=30.0) as http:
        token = (await http.post("/api/teleop/claim", json={"pilot": "bench"})).json()["token"]  # a fresh server: free
        sent: dict[int, float] = {}
        latencies: list[float] = []
        stop = asyncio.Event()

        async def pilot() -> None:
            async with connect(f"{ws_base}/api/teleop/ws?token={token}") as ws:

                async def drain() -> None:
                    async for _ in ws:  # the acks
                        pass

                drainer = asyncio.create_task(drain())
                seq, t0 = 0, time.perf_counter()
                while not stop.is_set():
                    seq += 1
                    t = time.perf_counter() - t0
                    twist = [0.05 * math.sin(t), 0.05 * math.cos(t), 0.0, 0.0, 0.0, 0.1 * math.sin(0.5 * t)]
                    sent[seq] = time.perf_counter()
                    await ws.send(json.dumps({"twist": twist, "frame": "vehicle", "seq": seq}))
                    await asyncio.sleep(max(0.0, t0 + seq / PILOT_RATE - time.perf_counter()))
                drainer.cancel()

        async def subscriber() -> None:
            async with connect(f"{ws_base}/api/state/ws?rate={STATE_RATE}", max_size=2**22) as ws:
                last: int | None = None
                while not stop.is_set():
                    message = await ws.recv()
                    now = time.perf_counter()
                    seq = json.loads(message)["command_seq"] or 0
                    if last is None:  # commands sent before this subscriber was listening do not count
                        last = seq
                        continue
                    # every command between the last one seen and this one is reflected for the first time
                    for s in range(last + 1, seq + 1):
                        if s in sent:
                            latencies.append((now - sent[s]) * 1e3)
                    last = max(last, seq)

        before = (await http.get("/api/state")).json()
        wall0 = time.perf_counter()
        tasks = [asyncio.create_task(pilot())] + [asyncio.create_task(subscriber()) for _ in range(SUBSCRIBERS)]
        await asyncio.sleep(duration)
        after = (await http.get("/api/state")).json()
        wall = time.perf_counter() - wall0
        stop.set()
        await asyncio.wait(tasks, timeout=5.0)
        for task in tasks:
            task.cancel()
    return {"before": before, "after": after, "wall": wall, "latencies": np.array(latencies), "commands": len(sent)}


def _one(period: float, duration: float) -> list[str]:
    with tempfile.TemporaryDirectory(prefix="uvms-bench-") as runs_dir:
        proc, base = _start_server(period, runs_dir)
        try:
            time.sleep(2.0)  # let the loop settle after start-up
            r = asyncio.run(_load(base, duration))
            rss = _rss_mb(proc.pid)
        finally:
            proc.terminate()
            proc.wait(30)
    before, after = r["before"], r["after"]
    target = 1.0 / period
    # both ends stamped by the server's own clock when it published those states
    wall = after["wall"] - before["wall"]
    rate = (after["tick"] - before["tick"]) / wall
    overruns = after["loop"]["overruns"] - before["loop"]["overruns"]
    late = after["loop"]["late"] - before["loop"]["late"]
    lat = r["latencies"]
    p50, p99 = np.percentile(lat, [50, 99]) if lat.size else (math.nan, math.nan)
    error = abs(rate - target) / target
    ms = period * 1e3
    return [
        f"server loop at {ms:g} ms: {rate:8.2f} Hz achieved vs {target:.0f} Hz target "
        f"({100 * error:.2f} % off, goal <= {100 * GOAL_RATE_ERROR:.0f} %); {overruns} overruns, "
        f"{late} late ticks caught up in {wall:.0f} s",
        f"server tick time at {ms:g} ms: p50 {after['loop']['tick_p50_ms']:.3f} ms, "
        f"p99 {after['loop']['tick_p99_ms']:.3f} ms, max {after['loop']['tick_max_ms']:.3f} ms (last 1024 ticks)",
        f"command-to-state latency at {ms:g} ms: p50 {p50:.1f} ms, p99 {p99:.1f} ms "
        f"(goal p99 < {GOAL_LATENCY_P99_MS:.0f} ms; {lat.size} samples, {r['commands']} commands, "
        f"{SUBSCRIBERS} subscribers at {STATE_RATE:.0f} Hz)",
        f"server RSS at {ms:g} ms: {rss:.0f} MB (goal < {GOAL_RSS_MB:.0f} MB)",
    ]


def bench_lines(duration: float = 30.0) -> list[str]:
    """Run the server benchmark at each control period for ``duration`` seconds; the report lines."""
    lines = []
    for period in PERIODS:
        lines.extend(_one(period, duration))
    return lines


if __name__ == "__main__":
    print("\n".join(bench_lines(float(sys.argv[1]) if len(sys.argv) > 1 else 30.0)))
