"""The pilot's command: an end-effector twist in one of three frames, validated and clipped.

Pure numpy, without the compiled loop around it: the web server's process clips each pilot
message with it before the loop sees it (and imports no numba for that). ``uvms.SimulationBatch``
resolves its pilots' twists inside its compiled period with ``uvms.closed_loop.resolve_twist``, the
same arithmetic (``tests/control/test_command.py`` holds the two to the same bits).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from uvms.errors import CommandError

FRAMES = ("tool", "vehicle", "world")


def tool_twist(
    twist: Any, frame: str, R_0b: np.ndarray | None, R_be: np.ndarray, limits: tuple[float, float]
) -> tuple[np.ndarray, bool]:
    """Validate a pilot twist and express it as the end effector's body twist V_0e (tool frame).

    ``frame`` says which axes the twist's linear and angular parts are written in: "tool" (F_e,
    the thesis' body twist), "vehicle" (F_b) or "world" (F_0). In every frame the linear part is
    the velocity of the end-effector origin. Each part is then clipped to its norm limit.
    R_0b (3, 3) is read for "world" only (None will do for the others); R_be (3, 3) for "vehicle"
    and "world".

    Returns:
        (V_0e (6,), whether it was clipped).

    Raises:
        CommandError: not six finite numbers, or an unknown frame.
    """
    frame_index(frame)
    try:
        V = np.array(twist, dtype=float)
    except (TypeError, ValueError):
        raise CommandError(f"expected 6 numbers [vx, vy, vz, wx, wy, wz], got {twist!r}", loc=("twist",)) from None
    if V.shape != (6,):
        raise CommandError(f"expected 6 numbers [vx, vy, vz, wx, wy, wz], got shape {V.shape}", loc=("twist",))
    vx, vy, vz, wx, wy, wz = V.tolist()
    n_v = math.sqrt(vx * vx + vy * vy + vz * vz)
    n_w = math.sqrt(wx * wx + wy * wy + wz * wz)
    if not (math.isfinite(n_v) and math.isfinite(n_w)):
        raise CommandError(f"expected finite numbers, got {V.tolist()}", loc=("twist",))
    clipped = n_v > limits[0] or n_w > limits[1]
    if frame == "tool" and not clipped:
        return V, False
    if frame != "tool":
        # the parts in F_e: R^T v with R = R_be ("vehicle") or R_0b R_be ("world"), so R_be^T (R_0b^T v);
        # in floats, as the norms: numpy's matmul costs a microsecond per 3-vector here
        for R in (R_0b, R_be) if frame == "world" else (R_be,):
            (a, b, c), (d, e, f), (g, h, i) = np.asarray(R).tolist()
            vx, vy, vz = a * vx + d * vy + g * vz, b * vx + e * vy + h * vz, c * vx + f * vy + i * vz
            wx, wy, wz = a * wx + d * wy + g * wz, b * wx + e * wy + h * wz, c * wx + f * wy + i * wz
    k_v = limits[0] / n_v if n_v > limits[0] else 1.0
    k_w = limits[1] / n_w if n_w > limits[1] else 1.0
    return np.array([vx * k_v, vy * k_v, vz * k_v, wx * k_w, wy * k_w, wz * k_w]), clipped


def frame_index(frame: str) -> int:
    """The index of a pilot's frame in :data:`FRAMES`.

    Raises:
        CommandError: an unknown frame.
    """
    if frame not in FRAMES:
        raise CommandError(f"expected one of {', '.join(FRAMES)}, got {frame!r}", loc=("frame",))
    return FRAMES.index(frame)
