"""The viser 3D scene: the UVMS drawn from the loop's snapshots at 30 Hz, plus a GUI panel.

viser runs its own web server on its own port (it has no ASGI mount), so it lives beside the
FastAPI app and is started and stopped by the app's lifespan. A thread of this module reads the
latest :class:`~server.loop.Snapshot` and redraws inside ``server.atomic()``, so a browser never
sees half an update. It never touches the simulation: the GUI's buttons and the current
setting go through the loop's actions like any REST call.

Drawn: seabed grid and water fog; the robot as its URDF's own visuals (viser's ``ViserUrdf`` on
yourdfpy: the file of a URDF model with its meshes, or the URDF ``uvms.urdf`` writes for a DH
model, the hull box and link cylinders), under the vehicle frame and turned to the snapshot's
joint angles; the end-effector frame and the commanded one; W_s translucent in the vehicle frame
(orange when the end effector is outside it); the W_i sphere; the end effector's trail; an arrow
for the current.

The panel's buttons obey the API's rules (``server.auth``): each browser gets its own "Steer"
folder whose actions need the lease token or the API key typed into its credential field (per
browser, never shared with the others). viser's port checks no ``Origin``, so nothing else a
connection sends may change the simulation.
"""

from __future__ import annotations

import collections
import logging
import time
from collections.abc import Callable
from functools import partial
from io import StringIO
from pathlib import Path
from typing import Any

import numpy as np
import trimesh
import viser
import viser.uplot
import yourdfpy
from scipy.spatial.transform import Rotation
from viser.extras import ViserUrdf

from server.auth import AccessError
from server.loop import Snapshot
from server.loop_process import LoopProcess
from server.models import MAX_CURRENT_SPEED
from server.reader import SnapshotReader
from server.views import ModelView

log = logging.getLogger(__name__)

FRAME_RATE = 30.0  # Hz, scene redraws
PLOT_EVERY = 3  # frames between plot refreshes (10 Hz is plenty for a human and cheaper)
PLOT_SECONDS = 10.0  # history shown in the plots
TRAIL_POINTS = 300  # 10 s of trail at 30 Hz
SEABED_DEPTH = 8.0  # m below the start of the vehicle
CURRENT_ARROW_SCALE = 2.0  # m of arrow per m/s of current

# uPlot reads x as Unix time by default (axes of calendar dates): ours is simulation seconds
SIM_TIME_AXIS: dict[str, Any] = {"x": {"time": False}}
# the pilot's first view: from behind and above the vehicle, looking along its +x (forward), so
# that W (forward in the vehicle frame, the console's default) moves the end effector away
CAMERA_BEHIND = (-5.0, -1.5, 2.5)

VEHICLE_BOX = (2.3, 2.0, 1.0)  # m, the hull the view is sized to when the model gives none (the thesis')
REFERENCE_REACH = 2.5  # m, the thesis' arm's sum of joint offsets |p_pre| + |p_post|: the size its frames are drawn at
WATER = (12, 44, 72)
WS_INSIDE = (80, 170, 255)
WS_OUTSIDE = (255, 140, 40)


def _behind(p_b: np.ndarray, k: float) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """(camera position, look-at point) of the pilot's first view, for the vehicle at p_b in F_0 [m], k its size."""
    x, y, z = (p_b + k * np.array(CAMERA_BEHIND)).tolist()
    u, v, w = (p_b + k * np.array([1.5, 0.0, 0.0])).tolist()
    return (x, y, z), (u, v, w)


def robot_urdf(model: ModelView) -> yourdfpy.URDF:
    """The model's URDF with its visuals: the file it was read from (meshes found beside it), or ``uvms.urdf``'s.

    A colour the URDF gives with alpha < 1 (the exported hull: the pilot looks at the arm through
    it) becomes a blended material: yourdfpy gives face colours, which viser's GLB draws opaque.
    """
    if model.urdf_file is not None:
        path = Path(model.urdf_file)
        urdf = yourdfpy.URDF.load(str(path), filename_handler=partial(yourdfpy.filename_handler_magic, dir=path.parent))
    else:
        urdf = yourdfpy.URDF.load(StringIO(model.urdf))
    for mesh in urdf.scene.geometry.values():
        visual = getattr(mesh, "visual", None)
        if isinstance(visual, trimesh.visual.ColorVisuals) and visual.kind == "face":
            rgba = visual.face_colors[0]
            if rgba[3] < 255 and (visual.face_colors == rgba).all():
                material = trimesh.visual.material.PBRMaterial(baseColorFactor=rgba, alphaMode="BLEND")
                mesh.visual = trimesh.visual.TextureVisuals(material=material)
    return urdf


def _origin(joint: yourdfpy.Joint) -> np.ndarray:
    return np.eye(4) if joint.origin is None else np.asarray(joint.origin, dtype=float)


def _unit(v: Any) -> np.ndarray:
    a = np.asarray(v, dtype=float)
    return a / np.linalg.norm(a)


class RobotView(ViserUrdf):
    """viser's URDF view, turned to new joint angles by setting only what a joint angle moves.

    ``ViserUrdf.update_cfg`` runs yourdfpy's forward kinematics and sets the position and the
    attitude of every joint's frame, fixed ones too, each compared with ``np.allclose`` first: 65 %
    of a scene frame's 17 ms, in the server's process (its GIL is the WebSockets'). A revolute
    joint's frame keeps its position and turns about its axis, so :meth:`turn` sets the attitude
    of the actuated joints' frames alone: the joint origin's, then the turn q_i about axis_i (all
    joints in one call of scipy's ``Rotation``: the server's process runs no numba kernel). Other
    joints (prismatic, mimic) fall back to ``update_cfg``. It reads ViserUrdf's list of joint frames
    (``_joint_frames``, ``_joint_map_values``: viser pinned by uv.lock);
    ``tests/server/test_scene_view.py`` holds it to ``update_cfg``.
    """

    def __init__(self, server: viser.ViserServer, urdf: yourdfpy.URDF, root_node_name: str) -> None:
        super().__init__(server, urdf, root_node_name=root_node_name)
        order = {name: i for i, name in enumerate(urdf.actuated_joint_names)}
        actuated = [(f, j) for f, j in zip(self._joint_frames, self._joint_map_values, strict=True) if j.name in order]
        revolute = all(j.type in ("revolute", "continuous") and j.mimic is None for _, j in actuated)
        self._turned: tuple[np.ndarray, list[Any], Rotation, np.ndarray] | None = None
        if revolute and actuated:
            self._turned = (
                np.array([order[j.name] for _, j in actuated]),
                [f for f, _ in actuated],
                Rotation.from_matrix(np.stack([_origin(j)[0:3, 0:3] for _, j in actuated])),
                np.stack([_unit(j.axis) for _, j in actuated]),
            )

    def turn(self, q: np.ndarray) -> None:
        """Set the joint angles q (n,) [rad] (the URDF's actuated joints, in its order)."""
        if self._turned is None:
            self.update_cfg(q)
            return
        index, frames, R_origin, axes = self._turned
        # every joint at once: the origin's attitude, then the turn q_i about axis_i
        wxyz = (R_origin * Rotation.from_rotvec(np.asarray(q)[index, None] * axes)).as_quat(scalar_first=True)
        for frame, Q in zip(frames, wxyz, strict=True):
            frame.wxyz = Q


def _attitudes(*g: np.ndarray) -> Rotation:
    """The attitudes of homogeneous transforms (4, 4), as one ``Rotation`` of len(g)."""
    return Rotation.from_matrix(np.stack([x[0:3, 0:3] for x in g]))


Authorize = Callable[[str | None], None]  # raises server.auth.AccessError when refused


class Scene(SnapshotReader):
    """A viser server drawing the loop's state, with its GUI panel.

    Args:
        loop: where the snapshots come from and the GUI's actions go.
        model: the UVMS model (read-only here; its URDF is drawn).
        host, port: where viser listens (port 0: any free port; viser moves on if it is taken).
        authorize: checks a credential typed into the panel (the lease token or the API key).
    """

    def __init__(self, loop: LoopProcess, model: ModelView, host: str, port: int, authorize: Authorize) -> None:
        self.loop = loop
        self.model = model
        self.authorize = authorize
        self.server = viser.ViserServer(host=host, port=port, verbose=False)
        self.port = self.server.get_port()
        super().__init__("uvms-viser-scene")
        self._trail: collections.deque[np.ndarray] = collections.deque(maxlen=TRAIL_POINTS)
        n_plot = int(PLOT_SECONDS * FRAME_RATE / PLOT_EVERY)
        self._history: collections.deque[tuple[float, ...]] = collections.deque(maxlen=n_plot)
        self._last_t = -1.0
        self._followed: np.ndarray | None = None  # vehicle position the cameras were last moved with
        self._placed: set[int] = set()  # clients whose camera was put behind the vehicle
        self._build_scene()
        self._build_gui()

    # -- construction -----------------------------------------------------------------------------
    def _build_scene(self) -> None:
        s = self.server.scene
        s.set_up_direction("+z")
        p0 = self.loop.snapshot.telemetry.xi[0:3]
        box = self.model.vehicle_box
        # the view and frames drawn to the vehicle's and the arm's size (the thesis' UVMS: 1)
        k = (VEHICLE_BOX if box is None else box)[0] / VEHICLE_BOX[0]
        reach = self.model.reach / REFERENCE_REACH
        self._scale = k
        self.server.initial_camera.position, self.server.initial_camera.look_at = _behind(p0, k)
        s.configure_fog(6.0, 40.0, color=WATER)
        s.add_grid(
            "/seabed", width=80.0, height=80.0, cell_size=1.0, section_size=5.0,
            position=(0.0, 0.0, -SEABED_DEPTH), cell_color=(90, 80, 60), section_color=(120, 105, 80),
        )  # fmt: skip
        self._vehicle = s.add_frame("/vehicle", show_axes=True, axes_length=0.4 * k, axes_radius=0.015 * k)
        # the URDF's root link is F_b: its tree hangs under the vehicle frame, moved with it
        self._robot = RobotView(self.server, robot_urdf(self.model), root_node_name="/vehicle/robot")
        self._robot.update_cfg(self.loop.snapshot.telemetry.xi[7:])
        ws = self.loop.snapshot.workspace
        self._ws = s.add_mesh_simple(
            "/vehicle/ws", np.asarray(ws.vertices, dtype=np.float32), np.asarray(ws.faces, dtype=np.uint32),
            color=WS_INSIDE, opacity=0.18, side="double", cast_shadow=False, receive_shadow=False,
        )  # fmt: skip
        self._wi = s.add_icosphere(
            "/vehicle/wi", radius=ws.wi_radius, color=(120, 255, 160), opacity=0.35,
            position=tuple(ws.center.tolist()), cast_shadow=False,
        )  # fmt: skip
        self._ee = s.add_frame("/ee", axes_length=0.25 * reach, axes_radius=0.015 * reach)
        self._ee_desired = s.add_frame(
            "/ee_desired", axes_length=0.3 * reach, axes_radius=0.006 * reach, origin_color=(255, 80, 80)
        )
        self._trail_handle = s.add_line_segments(
            "/trail", np.zeros((1, 2, 3), dtype=np.float32), (255, 255, 255), thickness=0.01
        )
        self._current_arrow = s.add_arrows(
            "/current", np.zeros((1, 2, 3), dtype=np.float32), (90, 200, 255), shaft_radius=0.03, head_radius=0.08
        )

    def _build_gui(self) -> None:
        gui = self.server.gui
        with gui.add_folder("Simulation"):
            self._status = gui.add_markdown("")
            self._follow = gui.add_checkbox("Camera follows the vehicle", True)
        with gui.add_folder("Modes"):
            self._modes = gui.add_markdown("")
        with gui.add_folder("Plots"):
            empty = np.zeros(2)
            self._error_plot = gui.add_uplot(
                (empty, empty, empty),
                (
                    viser.uplot.Series(label="t [s]"),
                    viser.uplot.Series(label="position error [cm]", stroke="#ff7f0e", width=2),
                    viser.uplot.Series(label="attitude error [deg]", stroke="#1f77b4", width=2),
                ),
                title="End-effector error (commanded - measured)",
                aspect=1.6,
                scales=SIM_TIME_AXIS,
            )
            self._tau_plot = gui.add_uplot(
                (empty, empty, empty, empty),
                (
                    viser.uplot.Series(label="t [s]"),
                    viser.uplot.Series(label="|force| [kN]", stroke="#d62728", width=2),
                    viser.uplot.Series(label="|moment| [kN m]", stroke="#9467bd", width=2),
                    viser.uplot.Series(label="|joint tau| [kN m]", stroke="#2ca02c", width=2),
                ),
                title="tau",
                aspect=1.6,
                scales=SIM_TIME_AXIS,
            )

        self.server.on_client_connect(self._steer_panel)

    def _steer_panel(self, client: viser.ClientHandle) -> None:
        """One browser's own buttons, each checked against the credential typed in its own field."""
        gui = client.gui
        with gui.add_folder("Steer", order=0.5):
            credential = gui.add_text("Credential", "", hint="the lease token or the API key")
            pause = gui.add_button("Pause / resume")
            reset = gui.add_button("Reset")
            v_c = tuple(self.loop.snapshot.telemetry.current.tolist())
            current = gui.add_vector3("v_c in F_0 [m/s]", v_c, step=0.05)
            apply = gui.add_button("Apply current")

        def allowed() -> bool:
            try:
                self.authorize(credential.value.strip() or None)
            except AccessError as exc:
                client.add_notification("Refused", str(exc), auto_close_seconds=8.0, color="red")
                return False
            return True

        @pause.on_click
        def _(_: Any) -> None:
            if allowed():
                (self.loop.resume() if self.loop.snapshot.paused else self.loop.pause())

        @reset.on_click
        def _(_: Any) -> None:
            if allowed():
                self._trail.clear()
                self._history.clear()
                self.loop.reset()

        @apply.on_click
        def _(_: Any) -> None:
            if not allowed():
                return
            v = np.array(current.value, dtype=float)
            speed = float(np.linalg.norm(v))
            if not np.all(np.isfinite(v)):
                return
            if speed > MAX_CURRENT_SPEED:  # the same bound as PUT /api/environment/current
                v *= MAX_CURRENT_SPEED / speed
            self.loop.set_current(v)

    # -- redraw -----------------------------------------------------------------------------------
    def _run(self) -> None:
        period = 1.0 / FRAME_RATE
        frame = 0
        last: Snapshot | None = None
        drawn = recorded = False  # the latest snapshot drawn; its frame's a plot sample
        viewers = 0  # browsers connected at the last look
        deadline = time.perf_counter()
        while not self._stop.is_set():
            deadline += period
            snap = self.loop.snapshot
            try:
                if snap is not last:
                    recorded = frame % PLOT_EVERY == 0
                    self._advance(snap.telemetry, record=recorded)
                    last, drawn = snap, False
                    frame += 1
                # Nobody looks: the trail and the plots' history go on and the scene waits (drawing
                # for no one took a third of a core). A browser that connects gets the latest
                # frame at once, plots included, even while the simulation is paused.
                clients = len(self.server.get_clients())
                joined = clients > viewers
                if clients and (joined or not drawn):
                    self._draw(snap, plots=joined or recorded)
                    drawn = True
                viewers = clients
            except Exception:  # a drawing bug must not take the scene down for good
                log.exception("scene update failed")
            self._stop.wait(max(0.0, deadline - time.perf_counter()))
            deadline = max(deadline, time.perf_counter() - period)

    def _advance(self, tel: Any, record: bool) -> None:
        """Extend the trail (and, with ``record``, the plots' history) by a new snapshot's telemetry."""
        if tel.t < self._last_t:  # a reset: the old trail and plots belong to another run
            self._trail.clear()
            self._history.clear()
        self._last_t = tel.t
        self._trail.append(tel.ee_pose[0:3, 3].astype(np.float32))
        if record:
            self._record(tel)

    def _draw(self, snap: Snapshot, plots: bool) -> None:
        tel = snap.telemetry
        p_e = tel.ee_pose[0:3, 3]
        p_b = tel.xi[0:3]
        with self.server.atomic():
            self._vehicle.position = p_b
            self._vehicle.wxyz = tel.xi[3:7]
            self._robot.turn(tel.xi[7:])
            g_d = tel.ee_pose_desired
            Q_e, Q_d = _attitudes(tel.ee_pose, g_d).as_quat(scalar_first=True)
            self._ee.position, self._ee.wxyz = p_e, Q_e
            self._ee_desired.position, self._ee_desired.wxyz = g_d[0:3, 3], Q_d
            self._ws.color = WS_INSIDE if tel.inside_ws else WS_OUTSIDE
            if len(self._trail) >= 2:
                trail = np.asarray(self._trail)
                self._trail_handle.points = np.stack([trail[:-1], trail[1:]], axis=1)
            tail = p_b + self._scale * np.array([0.0, 0.0, 1.5])
            arrow = self._scale * CURRENT_ARROW_SCALE * tel.current
            self._current_arrow.points = np.array([[tail, tail + arrow]], dtype=np.float32)
            self._status.content = (
                f"t = {tel.t:.2f} s  \n"
                + ("**diverged**: " + snap.reason if snap.diverged else ("paused" if snap.paused else "running"))
                + ("  \n**E-STOP**" if snap.estop else "")
            )
            self._modes.content = (
                f"linear: **{tel.linear_mode}** ({tel.linear_reason})  \n"
                f"angular: **{tel.angular_mode}** ({tel.angular_reason})  \n"
                f"inside W_s: {tel.inside_ws}, in W_i: {tel.in_wi}"
            )
            self._place_cameras(p_b)
            if self._follow.value:
                self._follow_vehicle(p_b)
            if plots:
                self._plot()
        self._followed = p_b.copy()

    def _place_cameras(self, p_b: np.ndarray) -> None:
        """Put each browser's camera behind the vehicle once, when it first reports its camera.

        The initial camera alone loses a race: a browser may report its default camera (3, 3, 3)
        before applying the initial one, and is then followed from there (``_follow_vehicle``), a
        view from the front; a scene with meshes to load (the URDF's) made that the usual case.
        A camera set before the browser reports one can be lost the same way, so it waits.
        """
        for client_id, client in self.server.get_clients().items():
            if client_id in self._placed or client.camera.update_timestamp == 0.0:
                continue
            position, look_at = _behind(p_b, self._scale)
            client.camera.position, client.camera.look_at = np.array(position), np.array(look_at)
            self._placed.add(client_id)

    def _follow_vehicle(self, p_b: np.ndarray) -> None:
        """Move every client's camera with the vehicle, keeping the view the pilot chose."""
        if self._followed is None:
            return
        delta = p_b - self._followed
        if not np.any(delta):
            return
        for client in self.server.get_clients().values():
            camera = client.camera
            if camera.update_timestamp == 0.0:  # the browser has not reported its camera yet
                continue
            camera.look_at = np.asarray(camera.look_at) + delta
            camera.position = np.asarray(camera.position) + delta

    def _record(self, tel: Any) -> None:
        """Append the plots' sample of this frame to their history."""
        g, g_d = tel.ee_pose, tel.ee_pose_desired
        e_p = 100.0 * float(np.linalg.norm(g_d[0:3, 3] - g[0:3, 3]))
        R_d, R = _attitudes(g_d, g)
        e_r = float(np.degrees((R_d.inv() * R).magnitude()))
        kilo = np.linalg.norm(tel.tau.reshape(4, 3)[[0, 1]], axis=1) / 1e3  # force, moment
        self._history.append((tel.t, e_p, e_r, kilo[0], kilo[1], float(np.linalg.norm(tel.tau[6:])) / 1e3))

    def _plot(self) -> None:
        if len(self._history) < 2:
            return
        h = np.asarray(self._history).T
        self._error_plot.data = (h[0], h[1], h[2])
        self._tau_plot.data = (h[0], h[3], h[4], h[5])
