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
    _check_frame(frame)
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


def tool_twists(
    twists: np.ndarray, frame: str, R_0b: np.ndarray | None, R_be: np.ndarray, limits: tuple[float, float]
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`tool_twist` of N twists at once, row k with R_0b[k] and R_be[k] (N, 3, 3): the same bits.

    The same arithmetic in the same order, on arrays of all N twists (numpy rounds each elementwise
    product, sum, quotient and root as Python's floats do): ``uvms.SimulationBatch`` resolves its pilots'
    twists with it in one pass instead of N calls. ``twists`` (N, 6) must be finite (the caller's
    check, which names the row); R_0b is read for "world" only.

    Returns:
        (V_0e (N, 6), which rows were clipped (N,) bool).

    Raises:
        CommandError: an unknown frame.
    """
    _check_frame(frame)
    # rows [v; w] (N, 2, 3): each elementwise operation below is one of tool_twist's on all 2N 3-vectors
    T = np.asarray(twists, dtype=float).reshape(-1, 2, 3)
    sq = T * T
    norms = np.sqrt(sq[..., 0] + sq[..., 1] + sq[..., 2])  # (N, 2): |v|, |w| of the twist as given
    if frame != "tool":
        # R^T x as tool_twist sums it: element j is R[0, j] x_0 + R[1, j] x_1 + R[2, j] x_2
        for R in (R_0b, R_be) if frame == "world" else (R_be,):
            R = np.asarray(R)[:, None]
            T = R[..., 0, :] * T[..., 0:1] + R[..., 1, :] * T[..., 1:2] + R[..., 2, :] * T[..., 2:3]
    bound = np.array(limits, dtype=float)
    # tool_twist's factor: limit / norm over the limit, else limit / limit, which is 1.0 exactly (limits > 0)
    k = bound / np.maximum(norms, bound)
    over = norms > bound
    return (T * k[..., None]).reshape(-1, 6), over[:, 0] | over[:, 1]


def _check_frame(frame: str) -> None:
    if frame not in FRAMES:
        raise CommandError(f"expected one of {', '.join(FRAMES)}, got {frame!r}", loc=("frame",))
