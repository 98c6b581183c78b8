"""What an event-based vehicle command is doing (the modes of Algorithms 1 and 2, thesis 3.2.2).

A module of its own, without the compiled vehicle control around it: the telemetry names and
codes the modes, and a process that only shows telemetry (the web server's) imports no numba.
"""

from enum import StrEnum


class Mode(StrEnum):
    """What an event-based command is doing."""

    STILL = "still"
    FOLLOWING = "following"
    RETURNING = "returning"
