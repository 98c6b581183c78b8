"""The pilot's twist resolved one at a time (``tool_twist``) and N at once (``tool_twists``): the same bits."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from uvms.control.command import FRAMES, tool_twist, tool_twists
from uvms.errors import CommandError
from uvms.geometry.quaternion import rotation_matrix

LIMITS = (0.2, 0.5)  # m/s, rad/s
# components around the limits and far past them, exact zeros (a zero norm), and signed zeros
component = st.one_of(st.floats(-2.0, 2.0), st.sampled_from([0.0, -0.0, 0.2, -0.5]), st.floats(-1e6, 1e6))


def _rotations(q: np.ndarray) -> np.ndarray:
    return np.array([rotation_matrix(Q / np.linalg.norm(Q)) for Q in q])


quaternions = arrays(float, (4,), elements=st.floats(-1.0, 1.0)).filter(lambda Q: np.linalg.norm(Q) > 0.1)


@settings(max_examples=60, deadline=None)
@given(
    twists=st.lists(arrays(float, (6,), elements=component), min_size=1, max_size=8),
    frame=st.sampled_from(FRAMES),
    data=st.data(),
)
def test_n_twists_at_once_are_each_twist_alone_to_the_bit(twists, frame, data):
    n = len(twists)
    q_0b = np.array([data.draw(quaternions) for _ in range(n)])
    q_be = np.array([data.draw(quaternions) for _ in range(n)])
    R_0b, R_be = _rotations(q_0b), _rotations(q_be)
    V, clipped = tool_twists(np.array(twists), frame, R_0b, R_be, LIMITS)
    assert V.shape == (n, 6) and clipped.shape == (n,)
    for k in range(n):
        one, was_clipped = tool_twist(twists[k], frame, R_0b[k], R_be[k], LIMITS)
        assert V[k].tobytes() == one.tobytes()  # signed zeros too
        assert bool(clipped[k]) == was_clipped


def test_the_clip_keeps_the_direction_and_an_unknown_frame_is_refused():
    V, clipped = tool_twists(np.array([[3.0, 4.0, 0.0, 0.0, 0.0, 0.1], [0.0] * 6]), "tool", None, np.zeros((2, 3, 3)),
                             LIMITS)  # fmt: skip
    np.testing.assert_allclose(V[0], [0.12, 0.16, 0.0, 0.0, 0.0, 0.1])
    assert clipped.tolist() == [True, False] and not V[1].any()
    with pytest.raises(CommandError) as err:
        tool_twists(np.zeros((1, 6)), "body", None, np.zeros((1, 3, 3)), LIMITS)
    assert err.value.loc == ("frame",)
