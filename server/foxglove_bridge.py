"""``uvms serve --foxglove``: the live state on Foxglove's WebSocket protocol, beside the viser scene.

A thread reads the loop's latest snapshot at ``RATE`` and logs it on the topics of
``uvms.scenario.mcap`` (the same ones a run's ``run.mcap`` holds), so a Foxglove layout made for a
recorded run shows the live UVMS too. It never touches the simulation: like the viser scene, it
only reads the published snapshot.
"""

from __future__ import annotations

import logging

import foxglove

from server.loop_process import LoopProcess
from server.reader import SnapshotReader
from uvms.model import Model
from uvms.scenario.mcap import FoxgloveLog, log_telemetry

log = logging.getLogger(__name__)

RATE = 30.0  # Hz: what a 3D panel and a plot need; the loop runs at 125 Hz
DESCRIPTION_EVERY = 1.0  # s: the URDF again, for clients that subscribe later


class FoxgloveBridge(SnapshotReader):
    """A Foxglove WebSocket server fed from the loop's snapshots.

    Args:
        loop: where the snapshots come from.
        model: the UVMS (its URDF and frames).
        host, port: where the Foxglove server listens (port 0: any free port).
    """

    def __init__(self, loop: LoopProcess, model: Model, host: str, port: int) -> None:
        self.loop = loop
        self._context = foxglove.Context()
        self._log = FoxgloveLog(model, self._context)
        self.server = foxglove.start_server(name="uvms", host=host, port=port, context=self._context)
        self.port = self.server.port
        super().__init__("uvms-foxglove")

    def _run(self) -> None:
        last_tick, described_at = -1, -DESCRIPTION_EVERY
        while not self._stop.wait(1.0 / RATE):
            snapshot = self.loop.snapshot
            if snapshot.tick == last_tick:
                continue
            last_tick = snapshot.tick
            tel = snapshot.telemetry
            try:
                if abs(tel.t - described_at) >= DESCRIPTION_EVERY:
                    self._log.log_robot_description(tel.t)
                    described_at = tel.t
                log_telemetry(self._log, tel)
            except Exception:  # a bad record must not end the stream
                log.exception("foxglove bridge")
