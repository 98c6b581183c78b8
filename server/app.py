"""The FastAPI application: its lifespan owns the loop thread, the viser scene and the run store."""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import AsyncIterator, Callable
from contextlib import asynccontextmanager

from fastapi import FastAPI

from server import errors
from server.auth import check_control
from server.channel import CommandChannel
from server.guard import Guard
from server.lease import Lease
from server.loop import RealTimeLoop
from server.routes import control, pages, runs, sim, state, teleop
from server.runs import RunManager
from server.services import Services
from server.settings import Settings
from server.state import SnapshotHub, StateCache
from uvms import ControlConfig, Simulation, load_model

log = logging.getLogger(__name__)


def build_services(settings: Settings) -> Services:
    """The simulation and its loop, the run store and the scene (if enabled), all started."""
    model = load_model(settings.model)
    config = dataclasses.replace(ControlConfig.from_table(model.raw), dt=settings.control_period)
    simulation = Simulation(model, config)
    # the first step loads compiled kernels (~0.1 s): pay for it before the clock starts
    simulation.step()
    simulation.reset()
    channel = CommandChannel(settings.deadman)
    loop = RealTimeLoop(simulation, channel)
    svc = Services(
        settings=settings, loop=loop, channel=channel, lease=Lease(settings.lease_idle), cache=StateCache(loop),
        hub=SnapshotHub(loop), default_config=simulation.config,
    )  # fmt: skip
    svc.cache.get()  # compiles the W_s distance kernel now, not under the first client (GIL held)
    loop.start()
    svc.runs = RunManager(settings.runs_dir, settings.max_queued_runs, settings.run_workers)
    svc.runs.start()
    if settings.viser:
        from server.scene import Scene  # viser is heavy: tests of the API alone never import it

        def authorize(value: str | None) -> None:
            check_control(svc, value, "the 3D scene's buttons change the simulation")

        svc.scene = Scene(loop, model, settings.host, settings.viser_port, authorize)
        svc.scene.start()
    return svc


def stop_services(svc: Services) -> None:
    """Stop in the reverse order of starting."""
    if svc.scene is not None:
        svc.scene.stop()
    if svc.runs is not None:
        svc.runs.stop()
    svc.loop.stop()


def create_app(settings: Settings | None = None, on_ready: Callable[[Services], None] | None = None) -> FastAPI:
    """The app; its services start when the lifespan is entered (``with TestClient(app)``, uvicorn).

    Args:
        settings: default: from the environment.
        on_ready: called once the services are up (``uvms serve`` prints its URLs there).
    """
    settings = settings or Settings.from_sources()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        svc = build_services(settings)
        app.state.services = svc
        svc.hub.start()
        if on_ready is not None:
            on_ready(svc)
        try:
            yield
        finally:
            await svc.hub.stop()
            stop_services(svc)

    app = FastAPI(
        title="uvms simulator",
        summary="Real-time teleoperation simulator of an underwater vehicle-manipulator system (Andresen 2014)",
        version="0.1.0",
        lifespan=lifespan,
        responses=errors.COMMON_RESPONSES,
    )
    errors.install(app)
    app.add_middleware(Guard, trusted_hosts=settings.trusted_hosts())
    for router in (pages.router, state.router, teleop.router, sim.router, control.router, runs.router):
        app.include_router(router)
    return app
