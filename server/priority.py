"""Scheduling priority of the server's processes: ahead of the other programs on the pilot's machine.

On a small machine the server shares its cores with the pilot's browser, whose 3D scene drawn in
software (no GPU) takes a core or more. At the normal priority the loop's thread, waking for its
tick, and the web server's, relaying the pilot's command and the states, waited behind it:
``uvms bench server``'s viewed cases on 2 cores, 2 ms period, 53 overruns in 30 s (the rate
2.7 % off) and a command-to-state p99 of 52 ms. A real-time controller runs above such programs
(ros2_control's node asks for SCHED_FIFO the same way). ``uvms serve`` moves its loop process
(once its kernels are built: compiling at a real-time priority would starve the server's start)
and its own process (once the loop runs) to the ``priority`` setting.

Levels, each tried after the one above is refused:

* ``realtime``: SCHED_FIFO at :data:`RT_PRIORITY`. Linux only; needs root, CAP_SYS_NICE or an
  ``rtprio`` limit (``/etc/security/limits.conf``: ``@audio - rtprio 20``, then log in again).
  The kernel's real-time throttling (``sched_rt_runtime_us``, 95 % by default) keeps a runaway
  from freezing the machine. The paced loop and the web server sleep most of each period, so the
  priority buys promptness, not CPU time;
* ``high``: niceness :data:`HIGH_NICENESS` (Unix; needs root, CAP_SYS_NICE or a ``nice`` limit).
  For the server's process (the loop's at realtime) it did not bring the viewed cases' latency
  down: a p99 of 39 and 53 ms at 8 and 2 ms, against 13 and 7 ms at realtime (one run each);
* ``normal``: the normal policy at the niceness the process started with.

Every thread of the process is moved (Linux schedules threads, not processes), and threads
started later inherit it: the threads of a process take the GIL from one another, and one left at
the normal priority would hold the GIL, preempted by the browser, while the others wait for it.
Child processes inherit it too, so those the server starts for work that is not real-time (a
scenario run's worker) call :func:`drop` first.

A paced loop that sleeps between ticks uses at most their share of a core. One that cannot sleep
would, at a real-time priority, keep a core from everything else: faster than real time
(``PUT /api/sim/speed`` above 1, or "max"), or with ticks that take most of their period (a slow
machine, a heavy model, a short period). The loop process then runs at ``normal``
(:class:`LoopPriority`) and takes the setting's level back once its loop sleeps again.
"""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Callable
from typing import Literal

Priority = Literal["realtime", "high", "normal"]
LEVELS: tuple[Priority, ...] = ("realtime", "high", "normal")
RT_PRIORITY = 10  # SCHED_FIFO 1-99: above every normal process, below the kernel's and audio's threads (50+)
HIGH_NICENESS = -10  # nice -20..19: a CFS weight ~9x a niceness 0 program's

# a loop whose ticks take this share of their period (p50) runs at normal, until they take less than the second
BUSY = (0.8, 0.5)

current = "normal"  # this process's level, in words (set_priority's answer)
_started: list[int] = []  # the niceness before the first change: the "normal" level


def _threads() -> list[int]:
    """This process's thread ids (Linux: /proc/self/task), else its pid alone."""
    try:
        return [int(t) for t in os.listdir("/proc/self/task")]
    except OSError:
        return [os.getpid()]


def _each_thread(move: Callable[[int], None]) -> None:
    """``move`` every thread of this process; one that ended meanwhile (a worker thread's idle exit) is skipped."""
    for tid in _threads():
        with contextlib.suppress(ProcessLookupError):
            move(tid)


def _policy(tid: int, niceness: int | None) -> None:
    """The normal policy for thread ``tid`` (a no-op where there is no SCHED_FIFO), then ``niceness`` if given."""
    if hasattr(os, "sched_setscheduler"):
        os.sched_setscheduler(tid, os.SCHED_OTHER, os.sched_param(0))
    if niceness is not None:
        os.setpriority(os.PRIO_PROCESS, tid, niceness)


def _apply(level: Priority) -> str:
    if level == "realtime":
        if not hasattr(os, "sched_setscheduler"):
            raise OSError(f"no SCHED_FIFO on {sys.platform}")
        _each_thread(lambda tid: os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(RT_PRIORITY)))
        return f"realtime (SCHED_FIFO {RT_PRIORITY})"
    if level == "high":
        if not hasattr(os, "setpriority"):
            raise OSError(f"no niceness on {sys.platform}")
        _each_thread(lambda tid: _policy(tid, HIGH_NICENESS))
        return f"high (nice {HIGH_NICENESS})"
    _each_thread(lambda tid: _policy(tid, _started[0] if _started else None))  # back to the start's niceness
    return "normal"


def set_priority(wanted: Priority) -> str:
    """Move every thread of this process to ``wanted``, or to the highest level below it the OS allows.

    Returns what was achieved, in words, with why a higher level was refused ("high (nice -10);
    realtime refused: Operation not permitted"); also kept in :data:`current`.
    """
    global current
    if not _started and hasattr(os, "getpriority"):
        _started.append(os.getpriority(os.PRIO_PROCESS, 0))
    refused = []
    for level in LEVELS[LEVELS.index(wanted) :]:
        try:
            done = _apply(level)
        except OSError as exc:
            refused.append(f"{level} refused: {exc.strerror or exc}")
            continue
        current = "; ".join([done, *refused])
        return current
    current = "; ".join(["as started", *refused])
    return current


def drop() -> None:
    """The normal policy and a niceness of at least 0, for a child process that inherited a raised priority."""
    niceness = os.getpriority(os.PRIO_PROCESS, 0) if hasattr(os, "getpriority") else 0
    _each_thread(lambda tid: _policy(tid, 0 if niceness < 0 else None))


class LoopPriority:
    """The loop process's level: ``wanted`` while its loop sleeps between ticks, ``normal`` while it cannot.

    Moves the process to ``wanted`` at once (:attr:`said` says what it got); then :meth:`pace` on
    each change of the loop's speed and :meth:`load` every second or so.
    """

    def __init__(self, wanted: Priority) -> None:
        self.wanted = wanted
        self._paced = True
        self._busy = False
        self.said = set_priority(wanted)

    def pace(self, speed: float | None) -> str:
        """The loop's new speed (sim s per wall s; None: unpaced); returns the level now, in words."""
        self._paced = speed is not None and speed <= 1.0
        return self._apply()

    def load(self, share: float) -> str | None:
        """The ticks' compute time over their period (p50); the level in words if it changed, else None."""
        busy = share >= (BUSY[1] if self._busy else BUSY[0])
        if busy == self._busy:
            return None
        self._busy = busy
        return self._apply()

    def _apply(self) -> str:
        said = set_priority(self.wanted if self._paced and not self._busy else "normal")
        if self._busy and self.wanted != "normal":
            said += f"; {self.wanted} suspended: the ticks take {BUSY[0]:.0%} of their period or more"
        self.said = said
        return said
