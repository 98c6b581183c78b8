"""The real-time loop in a process of its own, and the server's handle on it.

Why a process: the loop thread, the viser scene and the event loop serving the WebSockets used to
share one GIL. Every time the event loop's thread made a system call (a send to one of 50
subscribers) it gave the GIL away and had to win it back from a thread that was computing, up to
a switch interval later; the loop thread, waking for its tick, waited the same way behind the
scene's drawing. Here the loop process owns the :class:`uvms.Simulation` and its
:class:`~server.loop.RealTimeLoop` (unchanged: pacing, the command channel, the e-stop lane), and
the server process only moves messages.

The two pipes (``multiprocessing``; one each way, so neither side ever reads and
writes the same one from two threads):

* server -> loop: the pilot's twist (latest wins on the loop side, as before), zeroing it, the
  e-stop (handed to the loop's e-stop lane the moment it arrives, ahead of any queued action), the
  control actions (pause, step, settings, ...) by name with an id, and ``quit``;
* loop -> server: the start's progress (phases, each kernel numba compiles), then every published
  snapshot with its state JSON already encoded (the loop process builds the wire payload once,
  so the server only forwards bytes), and the result of each action (its snapshot and the
  settings now in force, or the exception, re-raised in the server). A routine snapshot (nothing
  in :func:`server.state.news` changed) goes out at most every :data:`ROUTINE_EVERY`; one with
  news at once. The W_s (megabytes) goes only when the loop starts using another.

Safety: the e-stop needs no round trip to engage (the loop zeroes the command and holds at its
next tick); if the loop process ends, its pipe closes, the server marks the loop dead
(``/api/health`` "degraded", the last state shown as diverged with the reason), every pending
and later action fails with :class:`LoopProcessGone` (a 503); if the server ends, the loop
process reads the end of its pipe and stops.

Clocks: ``time.perf_counter`` is the system-wide monotonic clock on Linux, macOS and Windows, so
the arrival stamps the server puts on commands (the deadman) and the loop's publication stamps
compare across the two processes.
"""

from __future__ import annotations

import contextlib
import itertools
import json
import logging
import multiprocessing
import queue
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future
from dataclasses import replace
from multiprocessing.connection import Connection
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from server.priority import LoopPriority, Priority
from server.views import ModelView, WorkspaceView

if TYPE_CHECKING:
    from server.loop import LoopStatistics, Snapshot

log = logging.getLogger(__name__)

# A routine state (no news) reaches the server at most this often [s]: subscribers take at most
# 60 a second, the scene 30, and each forwarded state costs the server's GIL an unpickling.
ROUTINE_EVERY = 0.004
LOAD_EVERY = 1.0  # s between the loop process's looks at its ticks' share of the period (server.priority)
STOP_TIMEOUT = 10.0  # s the loop process may take to end after `quit` before it is terminated

# the fields of a Snapshot that cross the pipe as they are (the telemetry and the W_s go apart)
_FIELDS = (
    "tick", "paused", "diverged", "reason", "current", "estop", "command_seq", "command_arrival", "speed",
    "published",
)  # fmt: skip


class LoopProcessGone(RuntimeError):
    """The loop process ended (crashed or was killed): no action can run any more."""


# the progress messages a start reports (kept until someone listens: the loop process may start
# before the server's start-up reporting exists)
_PROGRESS = ("phase", "compile", "compiled", "helper_compiled")


def _pack(snap: Snapshot, wire: str) -> tuple[Any, ...]:
    return (tuple(getattr(snap, name) for name in _FIELDS), snap.telemetry, wire)


# -- the loop process -----------------------------------------------------------------------------
class _Outbox:
    """The loop process's end of the pipe to the server: one sender at a time, the W_s sent when it changes."""

    def __init__(self, conn: Connection) -> None:
        self.conn = conn
        self._lock = threading.Lock()
        self._workspace: Any = None

    def send(self, message: tuple[Any, ...], workspace: Any = None) -> None:
        with self._lock:
            if workspace is not None and workspace is not self._workspace:
                # its mesh, not its query structures: the server's process only draws it
                self.conn.send(("workspace", WorkspaceView.of(workspace)))
                self._workspace = workspace
            self.conn.send(message)


class _Publisher:
    """Sends the loop's snapshots and the actions' results to the server, from a thread of its own.

    The loop thread only wakes it (publishing, or resolving an action's future), so the loop never
    blocks on the pipe. Latest only: it sends the newest snapshot, routine ones at most every
    ROUTINE_EVERY, those with news at once; every result, in order.
    """

    def __init__(self, loop: Any, cache: Any, outbox: _Outbox) -> None:
        self.loop, self.cache, self.outbox = loop, cache, outbox
        self.wake = threading.Event()
        self.stopped = False
        self._answers: queue.SimpleQueue[tuple[int, Future[Snapshot]]] = queue.SimpleQueue()
        self._thread = threading.Thread(target=self._run, name="uvms-loop-publisher", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self.stopped = True
        self.wake.set()
        self._thread.join(2.0)

    def answer_to(self, ident: int) -> Callable[[Future[Snapshot]], None]:
        """The done-callback of action ``ident``'s future: its result is sent to the server."""

        def done(future: Future[Snapshot]) -> None:
            self._answers.put((ident, future))
            self.wake.set()

        return done

    def _answer(self, ident: int, future: Future[Snapshot]) -> None:
        config = self.loop.config
        try:
            snap = future.result()
        except BaseException as exc:  # LoopStateError, UVMSError, a cancellation: re-raised in the server
            self.outbox.send(("done", ident, exc, None, config))
            return
        self.outbox.send(("done", ident, None, _pack(snap, self.cache.get(snap)[1]), config), snap.workspace)

    def _run(self) -> None:
        from server.state import news

        last: Snapshot | None = None
        last_news: tuple[Any, ...] | None = None
        last_sent = -np.inf
        pending = False  # a routine snapshot was held back: look again without waiting
        while not self.stopped:
            if not pending:
                self.wake.wait()
            self.wake.clear()
            pending = False
            try:
                while not self._answers.empty():
                    self._answer(*self._answers.get_nowait())
                snap = self.loop.snapshot
                if snap is last:
                    continue
                snap_news = news(snap)
                hold = last_sent + ROUTINE_EVERY - time.perf_counter()
                if snap_news == last_news and hold > 0:
                    self.wake.wait(hold)  # a newer snapshot (perhaps with news) ends the wait early
                    pending = True
                    continue
                _, text = self.cache.get(snap)
                self.outbox.send(("state", *_pack(snap, text), self.loop.stats()), snap.workspace)
            except OSError:  # the server is gone: the command reader sees it too and ends the process
                return
            last, last_news, last_sent = snap, snap_news, time.perf_counter()


def _watch_compiles(outbox: _Outbox) -> None:
    """Tell the server of each numba compilation in this process (the start's progress)."""
    from numba.core import event

    from server.startup import compiled_name

    class _Listener(event.Listener):
        def on_start(self, ev: Any) -> None:
            outbox.send(("compile", compiled_name(ev)))

        def on_end(self, ev: Any) -> None:
            outbox.send(("compiled",))

    event.register("numba:compile", _Listener())


def _start_helper(model_file: str | Path | None, outbox: _Outbox) -> subprocess.Popen[str] | None:
    """On a first start, the helper process that compiles the plant's kernels on the other core.

    It runs ``server.startup.helper_command``; each kernel it compiles is told to the server (the
    start's progress). None when the cache holds the plant's kernels already, or it cannot start.
    """
    from server.startup import helper_command, plant_cached

    if plant_cached():
        return None
    try:
        helper = subprocess.Popen(
            helper_command(None if model_file is None else str(model_file)),
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
        )  # fmt: skip
    except OSError:
        log.warning("could not start the kernel compiler helper; compiling in this process only")
        return None
    stdout = helper.stdout
    assert stdout is not None

    def read() -> None:
        for line in stdout:
            if line.startswith("compiled "):
                outbox.send(("helper_compiled", line.split(" ", 1)[1].strip()))
        outbox.send(("helper_done",))

    threading.Thread(target=read, name="uvms-compile-helper", daemon=True).start()
    return helper


def build_simulation(model_file: str | Path | None, dt: float, phase: Callable[[str], None]) -> Any:
    """The server's :class:`uvms.Simulation` of ``model_file`` (None: the reference model) at period ``dt``, warmed up.

    The first steps load or compile the kernels: they are paid for here, before the clock starts.
    """
    from uvms import ControlConfig, Simulation, load_model
    from uvms.telemetry import wire_values

    phase("loading the model")
    model = load_model(model_file)
    # the plant's substep bound now, which compiles the plant's stage on a first start: the helper
    # process meanwhile compiles what comes next here (uvms._numba_cache.warm_plant)
    model.stiffness  # noqa: B018
    model.urdf  # noqa: B018  (written once here: the server's view of the model carries it, server.views)
    config = ControlConfig.of_model(model).replace(dt=dt)
    phase("building the workspace W_s and the closed loop (the first start compiles their kernels)")
    simulation = Simulation(model, config)
    phase("compiling the closed loop's step (first start only)")
    simulation.step()
    simulation.step(np.full(6, 1e-3), "vehicle")  # a moving command reaches the governor's kernel
    # and the hold's kernels: else the first e-stop loads them in the loop's thread, 47 ms (6 periods)
    # with a warm cache, 1.9 s on a first start (it compiled watchdog.runaway)
    simulation.estop = True
    simulation.step()
    simulation.estop = False
    simulation.reset()
    # and the state's wire values (the W_s distance kernel): the fork server's warm-up then leaves
    # its loop processes nothing to load (it took each of them 0.5 s)
    wire_values(simulation.telemetry, simulation.workspace)
    return simulation


def _prebuilt(model_file: str | Path | None, dt: float) -> Any:
    """The fork server's warmed-up simulation (``server.loop_preload``) if it is the one asked for, else None.

    This process is a fork of that server, so the simulation is its own copy, in the state the
    warm-up left it (reset): building another took a warm start 0.2 s more.
    """
    simulation = getattr(sys.modules.get("server.loop_preload"), "simulation", None)
    if simulation is None or model_file is not None or simulation.config.dt != dt:
        return None
    return simulation


def serve_loop(
    commands: Connection, states: Connection, model_file: str | Path | None, dt: float, deadman: float,
    compile_helper: bool = True, priority: Priority = "normal",
) -> None:  # fmt: skip
    """The loop process's body: build the simulation, run the loop, obey the server until ``quit`` or its end.

    With ``compile_helper``, a first start compiles the plant's kernels in a helper process
    meanwhile (:func:`_start_helper`): this process has numba loaded, the server's has not. The
    process takes its scheduling ``priority`` (``server.priority``) once built: compiling at a
    real-time priority would starve the server's own start.
    """
    from server.channel import CommandChannel
    from server.loop import RealTimeLoop
    from server.state import StateCache

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C reaches the server, which ends this process in order
    outbox = _Outbox(states)
    helper: subprocess.Popen[str] | None = None
    try:
        _watch_compiles(outbox)
        simulation = _prebuilt(model_file, dt)
        if simulation is None and compile_helper:
            helper = _start_helper(model_file, outbox)
        if helper is None:
            outbox.send(("helper_done",))  # no core is busy compiling beside this process
        if simulation is None:
            simulation = build_simulation(model_file, dt, lambda text: outbox.send(("phase", text)))
        channel = CommandChannel(deadman)
        loop = RealTimeLoop(simulation, channel)
        cache = StateCache(loop)
        cache.get()  # the first state's JSON (kept for the first send): a failure is the start's, reported
    except Exception as exc:
        log.exception("the simulation failed to start")
        outbox.send(("failed", f"{type(exc).__name__}: {exc}"))
        return
    finally:
        if helper is not None and helper.poll() is None:  # what it has not compiled yet, this process has
            helper.terminate()
    scheduling = LoopPriority(priority)  # before the loop's threads start: they inherit it
    publisher = _Publisher(loop, cache, outbox)
    loop.on_publish(publisher.wake.set)
    publisher.start()
    # the first state goes before the loop publishes any: the server's latest only ever moves forward
    snap = loop.snapshot
    outbox.send(("state", *_pack(snap, cache.get(snap)[1]), loop.stats()), snap.workspace)
    loop.start()
    # the model goes once, as a view (server.views): the server's process draws it and sizes the
    # settings with it, and neither builds nor unpickles a model (its pinocchio model, its kernels)
    outbox.send(("ready", loop.started, simulation.config, ModelView.of(simulation.model), scheduling.said))

    try:
        look = time.monotonic() + LOAD_EVERY
        while True:
            if time.monotonic() >= look:  # can the loop still sleep between ticks (server.priority)?
                look = time.monotonic() + LOAD_EVERY
                stats = loop.stats()
                if stats.target_rate is not None and stats.rate > 0.0:
                    said = scheduling.load(stats.tick_p50_ms * 1e-3 * stats.target_rate)
                    if said is not None:
                        outbox.send(("priority", said))
            try:
                if not commands.poll(LOAD_EVERY):
                    continue
                message = commands.recv()
            except (EOFError, OSError):  # the server ended without a word: stop too
                break
            kind = message[0]
            if kind == "put":
                channel.put(*message[1:])
            elif kind == "stop":
                channel.stop()
            elif kind == "estop":
                loop.set_estop(True).add_done_callback(publisher.answer_to(message[1]))
            elif kind == "do":
                _, ident, name, args = message
                if name == "set_speed":  # faster than real time, the loop may never sleep: see server.priority
                    outbox.send(("priority", scheduling.pace(args[0])))
                getattr(loop, name)(*args).add_done_callback(publisher.answer_to(ident))
            elif kind == "quit":
                break
    finally:
        loop.stop()
        publisher.stop()


# -- the server's side ----------------------------------------------------------------------------
class CommandLink:
    """The server's end of the command channel: the pilot's twist and its zeroing, sent to the loop process.

    Args:
        send: sends one message to the loop process.
        deadman: a command older than this [s] reads as zero (applied by the loop's channel).
    """

    def __init__(self, send: Callable[[tuple[Any, ...]], None], deadman: float) -> None:
        self._send = send
        self.deadman = deadman

    def put(
        self,
        twist: np.ndarray,
        frame: str,
        seq: int | None = None,
        sim_time: float = 0.0,
        arrival: float | None = None,
        sent: float | None = None,
    ) -> None:
        """Replace the pilot's command (see :meth:`server.channel.CommandChannel.put`)."""
        self._send(("put", twist, frame, seq, sim_time, time.perf_counter() if arrival is None else arrival, sent))

    def stop(self) -> None:
        """Zero the command now (release, WebSocket close, a new pilot)."""
        self._send(("stop",))


def _context(spawn: bool) -> Any:
    """Where a loop process comes from: forked from a clean server process that imported the library once.

    ``forkserver``: its server is started (like ``spawn``, a fresh interpreter: no threads, no
    state of this process) the first time and imports the loop's modules; each loop process is
    then a fork of it, with nothing to import. A process that starts several servers (the tests)
    pays for the imports once. ``spawn`` where there is no fork (Windows), or where a process
    starts one loop only (``spawn``): a fork server would then be a third process, idle, holding
    a copy of everything the loop process has.
    """
    if spawn or "forkserver" not in multiprocessing.get_all_start_methods():
        return multiprocessing.get_context("spawn")
    ctx = multiprocessing.get_context("forkserver")
    preload = ["server.loop_process", "server.loop", "server.channel", "server.state", "uvms", "server.loop_preload"]
    ctx.set_forkserver_preload(preload)
    return ctx


class LoopProcess:
    """The real-time loop in its own process, as the server uses it (the API of :class:`~server.loop.RealTimeLoop`).

    Args:
        model_file: the parameter file of the model to simulate, None for the reference model.
        dt: the control period [s].
        deadman: the command channel's deadman [s].
        phase: told each phase of the start, in words (None: later, see :meth:`report_to`).
        compiling: told of each kernel the loop process compiles (``started(name)``, ``ended()``,
            and ``helper_compiled(name)`` for its helper's: a :class:`server.startup.KernelWatch`).
        compile_helper: a first start compiles the plant's kernels in a helper process meanwhile.
        priority: the scheduling priority the loop process asks for once built (``server.priority``).
        spawn: the loop process is a fresh interpreter of its own, not a fork of the fork server
            (:func:`_context`): for a process that starts one loop only, as ``uvms serve``.
    """

    def __init__(
        self, model_file: str | Path | None, dt: float, deadman: float, phase: Callable[[str], None] | None = None,
        compiling: Any = None, compile_helper: bool = True, priority: Priority = "normal", spawn: bool = False,
    ) -> None:  # fmt: skip
        ctx = _context(spawn)
        self._commands_in, self._commands = ctx.Pipe(duplex=False)
        self._states, self._states_out = ctx.Pipe(duplex=False)
        self._process = ctx.Process(
            target=serve_loop,
            args=(self._commands_in, self._states_out, model_file, dt, deadman, compile_helper, priority),
            name="uvms-loop", daemon=True,
        )  # fmt: skip
        self._send_lock = threading.Lock()
        self.channel = CommandLink(self._send, deadman)
        self._ids = itertools.count()
        self._pending: dict[int, Future[Snapshot]] = {}
        self._listeners: list[Callable[[], None]] = []
        self._starter = threading.Thread(target=self._start, name="uvms-loop-start", daemon=True)
        self._reader = threading.Thread(target=self._read, name="uvms-loop-reader", daemon=True)
        self._ready = threading.Event()
        self._helper_done = threading.Event()  # the compile helper ended (or none ran, or the start did)
        self._compile_helper = compile_helper
        self._first_start = False  # the kernel cache was empty when the loop process started
        self._failed = ""
        self._gone = ""  # why the loop process ended (empty while it runs)
        # one word on its end: the reader (at the pipe's end) and `alive` (at the process's) both
        # may be first, and no state left in the pipe is shown after the lost one
        self._end_lock = threading.Lock()
        self._stopping = False  # asked to end: its end is no news
        self._workspace: Any = None
        self._stats: LoopStatistics | None = None
        self._snapshot: Snapshot | None = None
        self.config: Any = None  # the settings in force in the loop (a ControlConfig, after start)
        self.model: ModelView | None = None  # the loop's model (after start)
        self.priority = ""  # the scheduling priority the loop process got, in words (after start)
        self.started = 0.0  # the loop's wall-clock origin of the states [perf_counter s]
        self._phase: Callable[[str], None] | None = None
        self._compiling: Any = None
        self._unreported: list[tuple[Any, ...]] = []
        self.report_to(phase, compiling)
        self._switch_interval = sys.getswitchinterval()

    def report_to(self, phase: Callable[[str], None] | None, compiling: Any = None) -> None:
        """Tell ``phase`` and ``compiling`` of the start's progress from now on, and of what was said before."""
        self._phase, self._compiling = phase, compiling
        if phase is None:
            return
        early, self._unreported = self._unreported, []
        for message in early:
            self._progress(message)

    # -- lifecycle --------------------------------------------------------------------------------
    def start(self) -> None:
        """Start the loop process (it builds its simulation meanwhile; :meth:`wait_ready` waits for it)."""
        from server.loop import SWITCH_INTERVAL
        from server.startup import nothing_cached

        # this process's threads (the event loop, this reader, the scene) still share a GIL: the
        # same short switch interval as the loop's bounds the wait of one behind another
        sys.setswitchinterval(SWITCH_INTERVAL)
        # asked before the loop process writes into the cache: on a first start its helper compiles
        self._first_start = self._compile_helper and nothing_cached()
        self._starter.start()

    def _start(self) -> None:
        # in a thread of its own: the fork server answers with the new process only once it has
        # imported the library and loaded the kernels, seconds in which the server imports the
        # web stack and answers HTTP instead of waiting
        try:
            self._process.start()
        except Exception as exc:
            self._failed = f"could not start the simulation loop process: {type(exc).__name__}: {exc}"
            self._ready.set()
            return
        # the child holds its own copies: closing ours lets each side see the other's end as EOF
        self._commands_in.close()
        self._states_out.close()
        self._reader.start()

    def wait_compiler(self) -> None:
        """On a first start, wait until the loop process's compile helper has ended (or the start is over).

        On any other start at once: a helper that runs then has little to compile, and the loop
        process would tell of its end only after importing numba.
        """
        if self._first_start:
            self._helper_done.wait()

    def wait_ready(self) -> None:
        """Wait until the loop runs.

        Raises:
            RuntimeError: the simulation failed to start (the loop process's error), or the process ended.
        """
        self._ready.wait()
        if self._failed or self._gone:
            if self._process.pid is not None:
                self._process.join(STOP_TIMEOUT)
            raise RuntimeError(self._failed or self._gone)

    def stop(self, timeout: float = STOP_TIMEOUT) -> None:
        """Stop the loop and its process (terminated if it does not end in ``timeout`` seconds).

        A loop process that is still building its simulation (a first start compiles for a minute)
        reads no command: it is terminated at once, and its compiler helper with it.
        """
        self._stopping = True
        with contextlib.suppress(LoopProcessGone):
            self._send(("quit",))
        if self._starter.ident is not None:
            self._starter.join(timeout)
        if self._process.pid is not None:
            self._process.join(timeout if self._ready.is_set() else 0.0)
            if self._process.is_alive():
                self._process.terminate()
                self._process.join(timeout)
        if self._reader.ident is not None:
            self._reader.join(timeout)
        self._commands.close()
        sys.setswitchinterval(self._switch_interval)

    @property
    def alive(self) -> bool:
        """The loop process runs (and so does its loop).

        A process found ended is reported here and then (:meth:`_lost`), before the answer, so that
        whoever reads "not alive" reads the last state marked as lost too, whether or not the
        reader thread has come to the pipe's end yet.
        """
        if not self._ready.is_set() or self._gone:
            return False
        if self._process.is_alive():
            return True
        if not self._stopping:
            self._lost(f"the simulation loop process ended (exit code {self._process.exitcode})")
        return False

    @property
    def pid(self) -> int | None:
        """The loop process's id."""
        return self._process.pid

    def on_publish(self, callback: Callable[[], None]) -> None:
        """Call ``callback()`` (in the reader thread: it must be quick) after every new snapshot."""
        self._listeners.append(callback)

    # -- what others read -------------------------------------------------------------------------
    @property
    def snapshot(self) -> Snapshot:
        """The latest snapshot the loop published (a plain attribute read: atomic)."""
        assert self._snapshot is not None, "the loop process has not started"
        return self._snapshot

    def stats(self) -> LoopStatistics:
        """The loop's statistics as of its latest snapshot."""
        assert self._stats is not None, "the loop process has not started"
        return self._stats

    # -- actions ----------------------------------------------------------------------------------
    def pause(self) -> Future[Snapshot]:
        """Stop advancing."""
        return self._do("pause")

    def resume(self) -> Future[Snapshot]:
        """Advance again (a diverged loop stays paused until reset)."""
        return self._do("resume")

    def step(self, count: int = 1) -> Future[Snapshot]:
        """Advance a paused loop by ``count`` ticks (the future raises LoopStateError if it runs or diverged)."""
        return self._do("step", count)

    def reset(self) -> Future[Snapshot]:
        """Back to the initial state, clearing a divergence; the current setting is kept."""
        return self._do("reset")

    def set_current(self, current: Any) -> Future[Snapshot]:
        """A new model of the ocean current, or a constant v_c in F_0 [m/s]."""
        return self._do("set_current", current)

    def set_speed(self, speed: float | None) -> Future[Snapshot]:
        """Sim seconds per wall second (None: as fast as possible)."""
        return self._do("set_speed", speed)

    def set_estop(self, engaged: bool) -> Future[Snapshot]:
        """Engage the e-stop (the loop process hands it to its e-stop lane on arrival) or release it (queued)."""
        if not engaged:
            return self._do("set_estop", False)
        future, ident = self._future()
        self._send_or_fail(("estop", ident), future)
        return future

    def reconfigure(self, config: Any) -> Future[Snapshot]:
        """New controller settings from the next tick on."""
        return self._do("reconfigure", config)

    def _future(self) -> tuple[Future[Snapshot], int]:
        future: Future[Snapshot] = Future()
        ident = next(self._ids)
        self._pending[ident] = future
        return future, ident

    def _do(self, name: str, *args: Any) -> Future[Snapshot]:
        future, ident = self._future()
        self._send_or_fail(("do", ident, name, args), future)
        return future

    def _send_or_fail(self, message: tuple[Any, ...], future: Future[Snapshot]) -> None:
        try:
            self._send(message)
        except LoopProcessGone as exc:
            self._pending.pop(message[1], None)
            future.set_exception(exc)

    def _send(self, message: tuple[Any, ...]) -> None:
        if self._gone:
            raise LoopProcessGone(self._gone)
        try:
            with self._send_lock:
                self._commands.send(message)
        except OSError:  # a broken pipe: the reader is about to say why
            raise LoopProcessGone("the simulation loop process ended") from None

    # -- the reader thread ------------------------------------------------------------------------
    def _read(self) -> None:
        while True:
            try:
                message = self._states.recv()
            except (EOFError, OSError):
                break
            try:
                self._handle(message)
            except Exception:  # a listener's bug must not stop the reader
                log.exception("loop process message %r", message[0])
        self._process.join(STOP_TIMEOUT)
        self._helper_done.set()
        if self._stopping:
            self._gone = "the simulation loop process was stopped"
            self._ready.set()  # a start still waiting for it ends (wait_ready raises)
        else:
            self._lost(f"the simulation loop process ended (exit code {self._process.exitcode})")

    def _handle(self, message: tuple[Any, ...]) -> None:
        kind = message[0]
        if kind == "state":
            _, fields, telemetry, wire, stats = message
            self._stats = stats
            self._publish(self._unpack(fields, telemetry, wire))
        elif kind == "done":
            _, ident, exc, packed, config = message
            self.config = config
            future = self._pending.pop(ident, None)
            snap = None if packed is None else self._unpack(*packed)
            if snap is not None and self._snapshot is not None and snap.published > self._snapshot.published:
                self._publish(snap)  # read your writes: /api/state right after an action shows it
            if future is not None and future.set_running_or_notify_cancel():
                if exc is not None:
                    future.set_exception(exc)
                else:
                    future.set_result(snap)  # type: ignore[arg-type]
        elif kind == "workspace":
            self._workspace = message[1]
        elif kind == "priority":
            self.priority = message[1]
        elif kind in _PROGRESS:
            if self._phase is None:
                self._unreported.append(message)
            else:
                self._progress(message)
        elif kind == "helper_done":
            self._helper_done.set()
        elif kind == "ready":
            _, self.started, self.config, self.model, self.priority = message
            self._ready.set()
            self._helper_done.set()
        elif kind == "failed":
            self._failed = message[1]
            self._ready.set()
            self._helper_done.set()

    def _progress(self, message: tuple[Any, ...]) -> None:
        kind = message[0]
        if kind == "phase" and self._phase is not None:
            self._phase(message[1])
        elif kind == "compile" and self._compiling is not None:
            self._compiling.started(message[1])
        elif kind == "compiled" and self._compiling is not None:
            self._compiling.ended()
        elif kind == "helper_compiled" and self._compiling is not None:
            self._compiling.helper_compiled(message[1])

    def _unpack(self, fields: tuple[Any, ...], telemetry: Any, wire: str) -> Snapshot:
        from server.loop import Snapshot

        values = dict(zip(_FIELDS, fields, strict=True))
        return Snapshot(telemetry=telemetry, workspace=self._workspace, wire=wire, **values)

    def _publish(self, snap: Snapshot) -> None:
        with self._end_lock:
            if self._gone:  # a state still in the pipe after the process was found ended
                return
            self._snapshot = snap
        for callback in self._listeners:
            callback()

    def _lost(self, reason: str) -> None:
        """The loop process ended: show the reason in the last state, fail what waits."""
        with self._end_lock:
            if self._gone:
                return
            if self._ready.is_set() and self._snapshot is not None:
                lost = replace(self._snapshot, paused=True, diverged=True, reason=reason)
                # its state text says so too (this process cannot encode a state anew: it has the
                # W_s's mesh, not its distance queries)
                if lost.wire:
                    shown = {"paused": True, "diverged": True, "reason": reason}
                    lost = replace(lost, wire=json.dumps({**json.loads(lost.wire), **shown}))
                self._snapshot = lost
            self._gone = reason  # from here every send fails at once, so no future is left waiting
        if not self._ready.is_set():
            self._ready.set()
            return
        log.error("%s", reason)
        for future in list(self._pending.values()):
            if future.set_running_or_notify_cancel():
                future.set_exception(LoopProcessGone(reason))
        self._pending.clear()
        for callback in self._listeners:
            callback()
