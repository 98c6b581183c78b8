"""The scene's robot view turns its joint frames as viser's own URDF view does (``ViserUrdf.update_cfg``).

``server.scene.RobotView.turn`` sets only the actuated joints' attitudes; the oracle is viser's
own update of every frame, on a real viser server, for a DH model's URDF and a URDF model's.
"""

from __future__ import annotations

from collections.abc import Iterator
from io import StringIO

import numpy as np
import pytest
import viser
import yourdfpy
from viser.extras import ViserUrdf

import uvms
from server.scene import RobotView, robot_urdf
from server.views import ModelView
from uvms.geometry.quaternion import rotation_matrix


@pytest.fixture(scope="module")
def server() -> Iterator[viser.ViserServer]:
    s = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    yield s
    s.stop()


def _poses(view: ViserUrdf) -> list[tuple[np.ndarray, np.ndarray]]:
    # every joint frame's pose relative to its parent, as the browser gets it
    return [(np.asarray(f.position), rotation_matrix(np.asarray(f.wxyz))) for f in view._joint_frames]


# joints whose origins turn about other axes than theirs (the shipped models' mostly do not)
SKEWED = """<robot name="skewed">
  <link name="base"/><link name="a"/><link name="b"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="a"/>
    <origin xyz="0.1 -0.2 0.3" rpy="0.3 -0.5 0.7"/><axis xyz="0.2 0.5 0.8"/>
    <limit lower="-2" upper="2" effort="1" velocity="1"/></joint>
  <joint name="j2" type="continuous"><parent link="a"/><child link="b"/>
    <origin xyz="0.4 0 0" rpy="-1.1 0.2 2.0"/><axis xyz="1 0 0"/></joint>
</robot>"""


def _urdf(name: str) -> tuple[yourdfpy.URDF, np.ndarray, np.ndarray]:
    """The URDF of a shipped model (and its joint limits), or the skewed one."""
    if name == "skewed":
        return yourdfpy.URDF.load(StringIO(SKEWED)), np.full(2, -2.0), np.full(2, 2.0)
    model = uvms.load_model(name)
    return robot_urdf(ModelView.of(model)), model.q_min, model.q_max


@pytest.mark.parametrize("name", ["reference", "bluerov2-alpha5", "skewed"])
def test_turning_the_joints_poses_every_frame_as_viser_does(server: viser.ViserServer, name: str) -> None:
    urdf, q_min, q_max = _urdf(name)
    ours = RobotView(server, urdf, root_node_name=f"/ours-{name}")
    theirs = ViserUrdf(server, _urdf(name)[0], root_node_name=f"/theirs-{name}")
    assert ours._turned is not None  # revolute joints only: the fast path is the one tested
    rng = np.random.default_rng(3)
    start = rng.uniform(q_min, q_max)
    ours.update_cfg(start)  # as the scene starts: every frame placed once
    for _ in range(20):
        q = rng.uniform(q_min, q_max)
        ours.turn(q)
        theirs.update_cfg(q)
        for (p_o, R_o), (p_t, R_t) in zip(_poses(ours), _poses(theirs), strict=True):
            np.testing.assert_allclose(p_o, p_t, atol=1e-12)
            np.testing.assert_allclose(R_o, R_t, atol=1e-12)
