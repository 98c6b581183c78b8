"""The real-time loop: one thread that steps the simulation at its control period, paced on wall time.

It runs in the loop process (``server.loop_process``), which owns the simulation; the server's
process reaches it only through that module's pipes.

Pacing (as in MuJoCo's viewer and loop-rate-limiters): tick k is due at an absolute deadline
``start + k * period`` on ``time.perf_counter``, with ``period = dt / speed``, so small wake-up
jitter never accumulates and sim time follows wall time. A tick that starts a whole period late
is an *overrun*: the schedule re-syncs to now instead of firing a burst of catch-up ticks (sim
time then lags wall time by the lost ticks, which is the honest answer for a pilot). At speed
"max" the loop does not sleep at all.

Each tick takes the pilot's latest twist from the :class:`~server.channel.CommandChannel`
(zero once the deadman expired), steps :class:`uvms.Simulation` and publishes an immutable
:class:`Snapshot`. Control actions queued on the channel run between ticks, in this thread,
so the simulation is only ever touched here. An e-stop request jumps that queue: it is
serviced before every tick (also inside a multi-tick step) and between actions. A divergence
pauses the loop with its reason; nothing a client sends can end the thread.
"""

from __future__ import annotations

import logging
import sys
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from server.channel import CommandChannel
from uvms.control.config import CurrentConfig
from uvms.errors import SimulationDiverged

if TYPE_CHECKING:
    # the server's process reads snapshots and builds no simulation: no numba, no pinocchio
    from uvms import ControlConfig, Simulation, Telemetry
    from uvms.workspace import Workspace

log = logging.getLogger(__name__)

WINDOW = 1024  # ticks kept for the statistics
# Sim time may trail wall time by this much before the clock re-syncs: a scheduler hiccup of a
# few milliseconds is made up by running the late ticks back to back (a pilot cannot see 5 ms),
# a longer stall is written off instead of replayed as a burst.
MAX_LAG = 0.005
# Python hands the GIL over every 5 ms by default: the loop thread waking from its sleep could
# wait that long behind a handler serialising JSON. A shorter interval bounds that wait.
SWITCH_INTERVAL = 0.0005
# The tick-time percentiles are recomputed after this many new ticks, not for every state sent:
# a percentile over the window costs ~40 us, and a state goes out up to 60 times a second to
# each of 50 subscribers (a state's other figures, the rate and the counts, stay current).
STATS_EVERY = 64


class LoopStateError(RuntimeError):
    """An action that the loop's current state does not allow (e.g. stepping while running)."""


@dataclass(frozen=True, slots=True)
class Snapshot:
    """What the loop published after its latest tick or action: immutable, safe to share.

    Attributes:
        tick: ticks since start; a new value means a new snapshot.
        telemetry: the simulation's record of its last step.
        paused: not advancing (asked to, or diverged).
        diverged: the last step blew up; ``reason`` says how. Reset recovers.
        current: the model of the ocean current in use (the telemetry has v_c at the vehicle).
        estop: the e-stop is engaged.
        command_seq: ``seq`` of the pilot command the last step used.
        command_arrival: ``time.perf_counter()`` when that command was received (None: no command).
        speed: sim seconds per wall second (None: as fast as possible).
        workspace: the W_s in use (for signed distances; read-only).
        published: ``time.perf_counter()`` when it was published.
        wire: its state JSON as the loop process encoded it (``server.loop_process``; empty: not
            encoded yet, ``server.state.StateCache`` builds it).
    """

    tick: int
    telemetry: Telemetry
    paused: bool
    diverged: bool
    reason: str
    current: CurrentConfig
    estop: bool
    command_seq: int | None
    command_arrival: float | None
    speed: float | None
    workspace: Workspace
    published: float
    wire: str = ""


class LoopStatistics(NamedTuple):
    """Rate and tick-time statistics over the recent window (the wire's ``server.models.LoopStats``).

    Attributes:
        target_rate: ticks per wall second asked for [Hz] (None: as fast as possible).
        rate: ticks per wall second achieved [Hz] (0 while paused).
        tick_p50_ms, tick_p99_ms, tick_max_ms: compute time of one tick [ms].
        overruns: ticks that started more than max(period, MAX_LAG) late (the clock re-synced).
        late: ticks that started more than a period late but were caught up.
        ticks: ticks since start.
        speed: sim seconds per wall second asked for (None: as fast as possible).
    """

    target_rate: float | None
    rate: float
    tick_p50_ms: float
    tick_p99_ms: float
    tick_max_ms: float
    overruns: int
    late: int
    ticks: int
    speed: float | None


class Pacer:
    """Absolute deadlines on ``time.perf_counter``, re-synced (never burst) after an overrun.

    A tick that starts late but within ``max_lag`` of its deadline keeps the schedule (the next
    one is then due at once, so sim time catches up within a few milliseconds); later than that,
    the schedule restarts from now and the tick counts as an overrun.

    Args:
        period: wall seconds per tick, or None for no pacing.
        max_lag: the most sim time may trail wall time before a re-sync [s] (at least one period).
    """

    def __init__(self, period: float | None, max_lag: float = 0.0) -> None:
        self.period = period
        self.max_lag = max_lag
        self.overruns = 0
        self.late = 0
        self._deadline = time.perf_counter()

    def restart(self, period: float | None) -> None:
        """New period; the next tick is due now (after a pause, a speed change, a reset)."""
        self.period = period
        self._deadline = time.perf_counter()

    def remaining(self) -> float:
        """Seconds until the next tick is due (<= 0: due now)."""
        if self.period is None:
            return 0.0
        return self._deadline - time.perf_counter()

    def start_tick(self) -> None:
        """Book the tick that starts now and set the next deadline."""
        if self.period is None:
            return
        lag = time.perf_counter() - self._deadline
        if lag > max(self.period, self.max_lag):
            self.overruns += 1
            self._deadline += lag
        elif lag > self.period:
            self.late += 1
        self._deadline += self.period


class TickStats:
    """Ring buffers of tick start times and compute times, read by other threads.

    A reader may see a buffer half-way through one update; percentiles over 1024 ticks do not
    care, and no lock sits in the loop's path.
    """

    def __init__(self) -> None:
        self.starts = np.zeros(WINDOW)
        self.durations = np.zeros(WINDOW)
        self.ticks = 0
        self._in_window = 0
        self._percentiles: tuple[int, tuple[float, float, float] | None] = (0, None)

    def restart_window(self) -> None:
        """Forget the window (the rate of a paused or re-paced loop starts afresh)."""
        self._in_window = 0

    def record(self, start: float, duration: float) -> None:
        """Book one tick."""
        i = self.ticks % WINDOW
        self.starts[i] = start
        self.durations[i] = duration
        self.ticks += 1
        self._in_window += 1

    def rate(self) -> float:
        """Ticks per wall second over the window (0 with fewer than two ticks in it)."""
        n = min(self._in_window, WINDOW)
        if n < 2:
            return 0.0
        last = (self.ticks - 1) % WINDOW
        first = (self.ticks - n) % WINDOW
        span = float(self.starts[last] - self.starts[first])
        return (n - 1) / span if span > 0 else 0.0

    def durations_ms(self) -> np.ndarray:
        """Compute times of the ticks in the window [ms] (a copy)."""
        n = min(self.ticks, WINDOW)
        return self.durations[:n] * 1e3 if self.ticks < WINDOW else self.durations * 1e3

    def percentiles_ms(self) -> tuple[float, float, float]:
        """(p50, p99, max) of the window's compute times [ms], recomputed every STATS_EVERY ticks."""
        ticks, cached = self._percentiles
        if cached is None or self.ticks - ticks >= STATS_EVERY or self.ticks < ticks:
            d = self.durations_ms()
            p50, p99 = np.percentile(d, [50, 99]).tolist() if d.size else (0.0, 0.0)
            cached = (p50, p99, float(d.max()) if d.size else 0.0)
            self._percentiles = (self.ticks, cached)
        return cached


class RealTimeLoop:
    """The simulation thread.

    Args:
        sim: the simulation it owns from :meth:`start` on (nobody else may touch it).
        channel: where commands and actions come from.
        speed: sim seconds per wall second, None for as fast as possible.
        paused: start paused.
    """

    def __init__(
        self, sim: Simulation, channel: CommandChannel, speed: float | None = 1.0, paused: bool = False
    ) -> None:
        self.sim = sim
        self.channel = channel
        self._speed = speed
        self._paused = paused
        self._diverged = False
        self._reason = ""
        self._seq: int | None = None
        self._arrival: float | None = None
        self._listeners: list[Callable[[], None]] = []
        self._stats = TickStats()
        self._pacer = Pacer(self._period(), MAX_LAG)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="uvms-realtime-loop", daemon=True)
        self._switch_interval = sys.getswitchinterval()
        self.started = time.perf_counter()  # wall-clock origin of the published states
        self._snapshot = self._make_snapshot(sim.telemetry)

    # -- lifecycle --------------------------------------------------------------------------------
    def start(self) -> None:
        """Start the thread."""
        sys.setswitchinterval(SWITCH_INTERVAL)
        self.started = time.perf_counter()
        self._pacer.restart(self._period())
        self._thread.start()

    def stop(self, timeout: float = 5.0) -> None:
        """Stop the thread and cancel the actions it will not run."""
        self._stop.set()
        self.channel.wake.set()
        if self._thread.is_alive():
            self._thread.join(timeout)
        self.channel.cancel_pending()
        sys.setswitchinterval(self._switch_interval)

    @property
    def alive(self) -> bool:
        """The thread is running."""
        return self._thread.is_alive()

    def on_publish(self, callback: Callable[[], None]) -> None:
        """Call ``callback()`` (in the loop thread, so it must be quick) after every new snapshot."""
        self._listeners.append(callback)

    # -- what others read -------------------------------------------------------------------------
    @property
    def config(self) -> ControlConfig:
        """The settings in force (frozen: safe to read from any thread)."""
        return self.sim.config

    @property
    def snapshot(self) -> Snapshot:
        """The latest published snapshot (a plain attribute read: atomic)."""
        return self._snapshot

    def stats(self) -> LoopStatistics:
        """Rate and tick-time statistics over the recent window."""
        p50, p99, worst = self._stats.percentiles_ms()
        running = not (self._paused or self._diverged)
        dt = self.sim.config.dt
        return LoopStatistics(
            target_rate=None if self._speed is None else self._speed / dt,
            rate=self._stats.rate() if running else 0.0,
            tick_p50_ms=p50,
            tick_p99_ms=p99,
            tick_max_ms=worst,
            overruns=self._pacer.overruns,
            late=self._pacer.late,
            ticks=self._stats.ticks,
            speed=self._speed,
        )

    # -- actions (thread-safe: each returns a future resolved by the loop thread) ----------------
    def pause(self) -> Future[Snapshot]:
        """Stop advancing."""
        return self.channel.submit(lambda: self._set_paused(True))

    def resume(self) -> Future[Snapshot]:
        """Advance again (a diverged loop stays paused until reset)."""
        return self.channel.submit(lambda: self._set_paused(False))

    def step(self, count: int = 1) -> Future[Snapshot]:
        """Advance a paused loop by ``count`` ticks at once, with the pilot's current command.

        The future raises :class:`LoopStateError` if the loop is running or diverged.
        """
        return self.channel.submit(lambda: self._step(count))

    def reset(self) -> Future[Snapshot]:
        """Back to the initial state, clearing a divergence; the current setting is kept."""
        return self.channel.submit(self._reset)

    def set_current(self, current: CurrentConfig | Any) -> Future[Snapshot]:
        """A new model of the ocean current, or a constant v_c in F_0 [m/s] (validated by the simulation)."""
        return self.channel.submit(lambda: self._set_current(current))

    def set_speed(self, speed: float | None) -> Future[Snapshot]:
        """Sim seconds per wall second (None: as fast as possible)."""
        return self.channel.submit(lambda: self._set_speed(speed))

    def set_estop(self, engaged: bool) -> Future[Snapshot]:
        """Engage (at the next tick, ahead of every queued action) or release (queued) the e-stop."""
        if engaged:
            return self.channel.request_estop()
        return self.channel.submit(lambda: self._set_estop(False))

    def reconfigure(self, config: ControlConfig) -> Future[Snapshot]:
        """New controller settings from the next tick on."""
        return self.channel.submit(lambda: self._reconfigure(config))

    # -- the thread -------------------------------------------------------------------------------
    def _run(self) -> None:
        wake = self.channel.wake
        while not self._stop.is_set():
            wake.clear()
            self.channel.run_actions(between=self._service_estop)
            if self._paused or self._diverged:
                wake.wait(0.5)
                continue
            remaining = self._pacer.remaining()
            if remaining > 0:
                # wakes early for an action, runs it, then waits out the rest of the period
                wake.wait(remaining)
                continue
            self._pacer.start_tick()
            self._tick()
            if self._speed is None:
                time.sleep(0)  # unpaced: still let the web threads have the GIL between ticks

    def _service_estop(self) -> None:
        """Engage the e-stop if someone asked for it since the last look (loop thread only)."""
        requests = self.channel.take_estops()
        if not requests:
            return
        snap = self._set_estop(True)
        for future in requests:
            if future.set_running_or_notify_cancel():
                future.set_result(snap)

    def _tick(self) -> None:
        self._service_estop()
        start = time.perf_counter()
        twist, frame, seq = self.channel.take(start, self.sim.t)
        arrival = self.channel.taken_arrival
        try:
            telemetry = self.sim.step(twist, frame)
        except SimulationDiverged as exc:
            self._diverge(str(exc))
            return
        except Exception as exc:
            # a bug, not a client's doing: keep the thread and the last good state, say what broke
            log.exception("simulation step failed")
            self._diverge(f"internal error in the simulation step: {type(exc).__name__}: {exc}")
            return
        self._seq, self._arrival = seq, arrival
        self._snapshot = self._make_snapshot(telemetry)
        self._stats.record(start, time.perf_counter() - start)
        self._notify()

    def _notify(self) -> None:
        for callback in self._listeners:
            try:
                callback()
            except Exception:  # a listener's bug must not stop the loop
                log.exception("snapshot listener failed")

    def _diverge(self, reason: str) -> None:
        log.warning("simulation diverged: %s", reason)
        self._diverged = True
        self._reason = reason
        self.channel.stop()
        self._publish()

    def _make_snapshot(self, telemetry: Telemetry) -> Snapshot:
        return Snapshot(
            tick=self._stats.ticks,
            telemetry=telemetry,
            paused=self._paused or self._diverged,
            diverged=self._diverged,
            reason=self._reason,
            current=self.sim.current_model,
            estop=self.sim.estop,
            command_seq=self._seq,
            command_arrival=self._arrival,
            speed=self._speed,
            workspace=self.sim.workspace,
            published=time.perf_counter(),
        )

    def _publish(self) -> Snapshot:
        self._snapshot = self._make_snapshot(self.sim.telemetry)
        self._notify()
        return self._snapshot

    def _period(self) -> float | None:
        return None if self._speed is None else self.sim.config.dt / self._speed

    def _restart_clock(self) -> None:
        self._pacer.restart(self._period())
        self._stats.restart_window()

    # -- action bodies (loop thread only) ---------------------------------------------------------
    def _set_paused(self, paused: bool) -> Snapshot:
        if self._paused and not paused:
            self._restart_clock()
        self._paused = paused
        return self._publish()

    def _step(self, count: int) -> Snapshot:
        if self._diverged:
            raise LoopStateError(f"the simulation diverged ({self._reason}); reset it first")
        if not self._paused:
            raise LoopStateError("the simulation is running; pause it before stepping")
        for _ in range(count):
            self._tick()
            if self._diverged:
                break
        return self._snapshot

    def _reset(self) -> Snapshot:
        self.channel.stop()
        self.sim.reset()  # the current is part of the simulation's settings: it is kept
        self._diverged = False
        self._reason = ""
        self._seq = self._arrival = None
        self._restart_clock()
        return self._publish()

    def _set_current(self, current: CurrentConfig | Any) -> Snapshot:
        if isinstance(current, CurrentConfig):
            self.sim.current_model = current
        else:
            self.sim.current = current
        return self._publish()

    def _set_speed(self, speed: float | None) -> Snapshot:
        self._speed = speed
        self._restart_clock()
        return self._publish()

    def _set_estop(self, engaged: bool) -> Snapshot:
        if engaged:
            self.channel.stop()
        self.sim.estop = engaged
        return self._publish()

    def _reconfigure(self, config: ControlConfig) -> Snapshot:
        # the period is a server setting: a patch of the gains never changes the clock
        # and the current has its own endpoint: a settings change (or their reset) keeps it
        self.sim.reconfigure(config.replace(dt=self.sim.config.dt, current=self.sim.config.current))
        return self._publish()
