"""The server's start: the HTTP side answers at once, the simulation comes up behind it and says how far it is.

The first start after an install or an edit compiles the numba kernels (one to two minutes on
two cores; later starts load them from the cache in ``~/.cache/uvms``). Meanwhile the page and
``/api/health`` answer (``status: "starting"`` with the phase, the kernels compiled so far and the
one being compiled), every other route is a 503, and the terminal prints the progress.

Compiling is spread over the cores: while the loop process builds the model and the closed loop
and steps it, which compiles the kernels in the order a step calls them, a helper process it
starts compiles what it needs after the model's kernels (W_s, the poses, the weighted inverse,
the plant, the SMC) into the same cache (:func:`helper_command`, running
``uvms._numba_cache.warm_plant``), where the loop process then finds them. It is only started
when the cache does not hold them yet. Both report each kernel to this process (a
:class:`KernelWatch`), which itself never imports numba.
"""

from __future__ import annotations

import logging
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from server.models import StartupStatus

log = logging.getLogger(__name__)

PRINT_EVERY = 2.0  # s between progress lines on the terminal


@dataclass
class _Progress:
    phase: str = "starting"
    compiled: int = 0
    kernel: str = ""
    error: str = ""


class KernelWatch:
    """Counts the numba compilations the loop process and its helper report, naming the current one."""

    def __init__(self, on_change: Callable[[], None]) -> None:
        self.compiled = 0
        self.current = ""
        self._depth = 0
        self._on_change = on_change
        self._lock = threading.Lock()

    def started(self, name: str) -> None:
        """A kernel's compilation began."""
        with self._lock:
            self._depth += 1
            if name.startswith("uvms"):
                self.current = name
        self._on_change()

    def ended(self) -> None:
        """A compilation ended (the outermost one counts as one kernel)."""
        with self._lock:
            self._depth = max(0, self._depth - 1)
            self.compiled += 1
            if self._depth == 0:
                self.current = ""
        self._on_change()

    def helper_compiled(self, name: str) -> None:
        """A kernel the helper process compiled."""
        with self._lock:
            self.compiled += 1
            if not self.current:
                self.current = name
        self._on_change()


def compiled_name(ev: Any) -> str:
    """The qualified name of the function a numba compile event is about."""
    func = getattr(ev.data.get("dispatcher"), "py_func", None)
    return f"{func.__module__}.{func.__qualname__}" if func is not None else "?"


class Startup:
    """Builds the services in a thread and reports how far it is.

    Args:
        build: builds and starts the services; called with ``phase(text)`` to report a new phase
            and the :class:`KernelWatch` (told of compilations in other processes).
        ready: called with the services once they are up (in the build thread).
        say: prints a progress line (the terminal; None: quiet).
    """

    def __init__(
        self,
        build: Callable[[Callable[[str], None], KernelWatch], Any],
        ready: Callable[[Any], None],
        say: Callable[[str], None] | None = None,
    ) -> None:
        self._build = build
        self._ready = ready
        self._say = say
        self._progress = _Progress()
        self._began = time.perf_counter()
        self._printed = 0.0
        self.watch = KernelWatch(self._changed)
        self._thread = threading.Thread(target=self._run, name="uvms-startup", daemon=True)
        self.done = threading.Event()
        self.services: Any = None
        self._cancelled = False

    # -- what the routes read ---------------------------------------------------------------------
    def status(self) -> StartupStatus:
        """The start's progress now."""
        p = self._progress
        return StartupStatus(
            phase=p.phase, kernels_compiled=self.watch.compiled, kernel=self.watch.current,
            elapsed=time.perf_counter() - self._began, error=p.error,
        )  # fmt: skip

    # -- lifecycle --------------------------------------------------------------------------------
    def start(self) -> None:
        """Begin in the background (at once: the HTTP side answers while the thread imports numba)."""
        self._began = time.perf_counter()
        self._thread.start()

    def cancel(self) -> None:
        """The server stops before the start ended: if the start now fails, that is no news."""
        self._cancelled = True

    def stop(self, timeout: float = 60.0) -> Any:
        """Wait for the build to end (it cannot be interrupted half-way); the services, if any were built."""
        if self._thread.is_alive():
            self._thread.join(timeout)
        return self.services

    # -- the build thread -------------------------------------------------------------------------
    def _phase(self, text: str) -> None:
        self._progress.phase = text
        self._print(force=True)

    def _run(self) -> None:
        try:
            svc = self._build(self._phase, self.watch)
        except Exception as exc:  # shown on /api/health and the terminal; the HTTP side stays up
            if self._cancelled:  # the server stops: the start's end is no failure to report
                self._progress.phase = "stopped"
                self.done.set()
                return
            log.exception("the simulator failed to start")
            self._progress.error = f"{type(exc).__name__}: {exc}"
            self._progress.phase = "failed"
            self._print(force=True)
            self.done.set()
            return
        self.services = svc
        self._progress.phase = "ready"
        self.watch.current = ""
        self._ready(svc)
        self.done.set()

    # -- the terminal -----------------------------------------------------------------------------
    def _changed(self) -> None:
        self._print()

    def _print(self, force: bool = False) -> None:
        if self._say is None:
            return
        now = time.perf_counter()
        if not force and now - self._printed < PRINT_EVERY:
            return
        self._printed = now
        s = self.status()
        kernels = f"; {s.kernels_compiled} kernels compiled" if s.kernels_compiled else ""
        current = f" (now {s.kernel})" if s.kernel else ""
        self._say(f"uvms serve: {s.phase}{kernels}{current}, {s.elapsed:.0f} s")


def nothing_cached() -> bool:
    """Whether the kernel cache of these sources is empty: a first start, which compiles every kernel.

    Read from the folder alone, so the server's process can ask it without importing numba.
    """
    from pathlib import Path

    from uvms._numba_cache import configure

    folder = Path(configure())
    return not folder.is_dir() or not any(folder.iterdir())


def plant_cached() -> bool:
    """Whether the numba cache holds the plant's kernels already (then no helper is needed)."""
    from uvms import integrator
    from uvms._numba_cache import cached

    return cached(integrator._derivative, integrator.rk4)


def loop_cached() -> bool:
    """Whether the numba cache holds the whole closed loop's kernels (a start then compiles nothing of it)."""
    from uvms._numba_cache import cached
    from uvms.control import period, smc

    return plant_cached() and cached(period.kinematic_control, smc._control)


def helper_command(model: str | None) -> list[str]:
    """The helper process's command line: it compiles the plant's half of the kernels (``model`` None: reference).

    Start it with its stdin a pipe from the starting process: it ends when that pipe closes,
    so that a starter that is terminated (a server stopped during a first start) does not leave
    it compiling on its own.
    """
    # -c, not -m: ``import uvms`` has imported uvms._numba_cache already (runpy would warn)
    code = (
        "import os, sys, threading; "
        "threading.Thread(target=lambda: (sys.stdin.read(), os._exit(0)), daemon=True).start(); "
        "from uvms._numba_cache import warm_plant; warm_plant(*sys.argv[1:])"
    )
    return [sys.executable, "-c", code, *([model] if model else [])]


def warm_loop(helper: bool = False) -> Any:
    """Load, or compile, the closed loop's kernels in this process, for the default model and period.

    The kernels' signatures depend on neither, so any model's simulation then finds them. With
    ``helper``, the helper process (:func:`helper_command`) compiles the plant's half meanwhile, on
    the second core, as a first ``uvms serve`` does. Returns the simulation (reset).
    """
    from server.loop_process import build_simulation
    from server.settings import Settings

    proc = subprocess.Popen(helper_command(None), stdin=subprocess.PIPE, stdout=subprocess.DEVNULL) if helper else None
    try:
        return build_simulation(None, Settings.model_fields["control_period"].default, lambda _: None)
    finally:
        if proc is not None:
            proc.wait()  # its stdin open until it is done: closed, the helper would end at once
            assert proc.stdin is not None
            proc.stdin.close()
