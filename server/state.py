"""From loop snapshots to the state payload, and the fan-out of new snapshots to WebSocket subscribers.

The JSON of a snapshot is built once however many clients read it (:class:`StateCache`), and
one asyncio task (:class:`SnapshotHub`) watches for new snapshots on behalf of all subscribers,
so the loop thread never calls into asyncio.
"""

from __future__ import annotations

import asyncio
import contextlib
import threading

import numpy as np

from server.loop import RealTimeLoop, Snapshot
from server.models import StateSnapshot
from uvms.quaternion import from_rotation, rotation_matrix

HUB_POLL = 0.002  # s between looks at the loop's snapshot: well under one control period


def state_payload(snap: Snapshot, loop: RealTimeLoop) -> StateSnapshot:
    """The state API's view of a snapshot (the loop statistics are read now)."""
    tel = snap.telemetry
    g, g_d, g_ref = tel.ee_pose, tel.ee_pose_desired, tel.ee_pose_reference
    # W_s membership is decided on the reference end effector (Algorithm 1); the distance is too,
    # so its sign always agrees with inside_ws
    R_0b_d = rotation_matrix(tel.xi_d[3:7])
    p_be = R_0b_d.T @ (g_ref[0:3, 3] - tel.xi_d[0:3])
    return StateSnapshot(
        tick=snap.tick,
        t=tel.t,
        wall=snap.published - loop.started,
        xi=tel.xi.tolist(),
        zeta=tel.zeta.tolist(),
        xi_d=tel.xi_d.tolist(),
        ee_position=g[0:3, 3].tolist(),
        ee_quaternion=from_rotation(g[0:3, 0:3]).tolist(),
        ee_position_desired=g_d[0:3, 3].tolist(),
        ee_quaternion_desired=from_rotation(g_d[0:3, 0:3]).tolist(),
        ee_position_vehicle=p_be.tolist(),
        inside_ws=bool(tel.inside_ws),
        in_wi=bool(tel.in_wi),
        ws_signed_distance=float(snap.workspace.signed_distance(p_be)),
        linear_mode=tel.linear_mode,
        angular_mode=tel.angular_mode,
        linear_reason=tel.linear_reason,
        angular_reason=tel.angular_reason,
        psi_be=float(tel.psi_be),
        tau=tel.tau.tolist(),
        tau_saturated=np.asarray(tel.tau_saturated, dtype=bool).tolist(),
        joint_limit_margin=tel.joint_limit_margin.tolist(),
        command=tel.command.tolist(),
        command_clipped=bool(tel.command_clipped),
        command_seq=snap.command_seq,
        current=snap.current.tolist(),
        estop=snap.estop,
        paused=snap.paused,
        diverged=snap.diverged,
        reason=snap.reason,
        loop=loop.stats(),
    )


class StateCache:
    """The JSON text of the latest snapshot, built at most once per snapshot."""

    def __init__(self, loop: RealTimeLoop) -> None:
        self.loop = loop
        self._lock = threading.Lock()
        self._snap: Snapshot | None = None
        self._text = ""

    def get(self, snap: Snapshot | None = None) -> tuple[Snapshot, str]:
        """(snapshot, its JSON) for ``snap`` (default: the loop's latest)."""
        if snap is None:
            snap = self.loop.snapshot
        with self._lock:
            if snap is not self._snap:
                self._text = state_payload(snap, self.loop).model_dump_json()
                self._snap = snap
            return snap, self._text


class SnapshotHub:
    """Wakes every waiting subscriber when the loop publishes a new snapshot."""

    def __init__(self, loop: RealTimeLoop) -> None:
        self.loop = loop
        self._changed = asyncio.Condition()
        self._task: asyncio.Task[None] | None = None
        self._waiting = 0

    def start(self) -> None:
        """Start watching (call from the event loop)."""
        self._task = asyncio.create_task(self._watch())

    async def stop(self) -> None:
        """Stop watching."""
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task

    async def wait_newer(self, last: Snapshot | None) -> Snapshot:
        """The first snapshot that is not ``last``."""
        snap = self.loop.snapshot
        if snap is not last:
            return snap
        async with self._changed:
            self._waiting += 1
            try:
                await self._changed.wait_for(lambda: self.loop.snapshot is not last)
            finally:
                self._waiting -= 1
        return self.loop.snapshot

    async def _watch(self) -> None:
        seen = self.loop.snapshot
        while True:
            await asyncio.sleep(HUB_POLL)
            snap = self.loop.snapshot
            if snap is not seen and self._waiting:
                async with self._changed:
                    self._changed.notify_all()
            seen = snap
