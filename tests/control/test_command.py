"""The pilot's twist resolved in Python (``tool_twist``) and in a batch's compiled period: the same bits."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from uvms.closed_loop import resolve_twist
from uvms.control.command import FRAMES, frame_index, tool_twist
from uvms.errors import CommandError
from uvms.geometry.quaternion import rotation_matrix

LIMITS = (0.2, 0.5)  # m/s, rad/s
# components around the limits and far past them, exact zeros (a zero norm), and signed zeros
component = st.one_of(st.floats(-2.0, 2.0), st.sampled_from([0.0, -0.0, 0.2, -0.5]), st.floats(-1e6, 1e6))


quaternions = arrays(float, (4,), elements=st.floats(-1.0, 1.0)).filter(lambda Q: np.linalg.norm(Q) > 0.1)


def _compiled(twist: np.ndarray, frame: str, Q_0b: np.ndarray, R_be: np.ndarray) -> np.ndarray:
    g_be = np.eye(4)
    g_be[0:3, 0:3] = R_be
    V = np.empty(6)
    resolve_twist(np.array(twist, dtype=float), frame_index(frame), Q_0b, g_be, *LIMITS, np.empty((3, 3)), V)
    return V


@settings(max_examples=60, deadline=None)
@given(
    twists=st.lists(arrays(float, (6,), elements=component), min_size=1, max_size=8),
    frame=st.sampled_from(FRAMES),
    data=st.data(),
)
def test_the_compiled_twist_is_the_python_twist_to_the_bit(twists, frame, data):
    for twist in twists:
        Q_0b = data.draw(quaternions)
        Q_0b = Q_0b / np.linalg.norm(Q_0b)  # as the reference's quaternion, unit (R(Q) normalises it again)
        R_be = rotation_matrix(data.draw(quaternions))
        one, _ = tool_twist(twist, frame, rotation_matrix(Q_0b), R_be, LIMITS)
        assert _compiled(twist, frame, Q_0b, R_be).tobytes() == one.tobytes()  # signed zeros too


def test_the_clip_keeps_the_direction_and_an_unknown_frame_is_refused():
    V, clipped = tool_twist([3.0, 4.0, 0.0, 0.0, 0.0, 0.1], "tool", None, np.zeros((3, 3)), LIMITS)
    np.testing.assert_allclose(V, [0.12, 0.16, 0.0, 0.0, 0.0, 0.1])
    assert clipped
    np.testing.assert_array_equal(_compiled(np.array([3.0, 4.0, 0.0, 0.0, 0.0, 0.1]), "tool", np.array([1.0, 0, 0, 0]),
                                            np.eye(3)), V)  # fmt: skip
    V, clipped = tool_twist([0.0] * 6, "tool", None, np.zeros((3, 3)), LIMITS)
    assert not clipped and not V.any()
    with pytest.raises(CommandError) as err:
        tool_twist(np.zeros(6), "body", None, np.zeros((3, 3)), LIMITS)
    assert err.value.loc == ("frame",)
