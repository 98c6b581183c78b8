"""The pilot's command: an end-effector twist in one of three frames, validated and clipped.

Pure numpy, without the compiled loop around it: the web server's process clips each pilot
message with it before the loop sees it (and imports no numba for that).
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
    if frame not in FRAMES:
        raise CommandError(f"expected one of {', '.join(FRAMES)}, got {frame!r}", loc=("frame",))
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
    if frame != "tool":
        R = R_be if frame == "vehicle" else np.asarray(R_0b) @ R_be
        V = np.concatenate([R.T @ V[0:3], R.T @ V[3:6]])
    clipped = n_v > limits[0] or n_w > limits[1]
    if n_v > limits[0]:
        V[0:3] *= limits[0] / n_v
    if n_w > limits[1]:
        V[3:6] *= limits[1] / n_w
    return V, clipped
