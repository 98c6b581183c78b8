"""The FastAPI application: its lifespan owns the loop thread, the viser scene and the run store."""

from __future__ import annotations

import asyncio
import logging
from collections.abc import AsyncIterator, Callable
from contextlib import asynccontextmanager

import numpy as np
from fastapi import FastAPI

from server import errors
from server.auth import check_control
from server.channel import CommandChannel
from server.guard import Guard
from server.lease import Lease
from server.loop import RealTimeLoop
from server.routes import control, pages, results, runs, sim, state, teleop
from server.runs import RunManager
from server.services import Services
from server.settings import Settings
from server.startup import Startup
from server.state import SnapshotHub, StateCache
from uvms import ControlConfig, Simulation, load_model

log = logging.getLogger(__name__)


def build_services(settings: Settings, phase: Callable[[str], None] = lambda _: None) -> Services:
    """The simulation and its loop, the run store and the scene (if enabled), all started.

    Args:
        settings: the server's settings.
        phase: told what is being done now, in words (the start's progress).
    """
    phase("loading the model")
    model = load_model(settings.model)
    config = ControlConfig.of_model(model).replace(dt=settings.control_period)
    phase("building the workspace W_s and the closed loop (the first start compiles their kernels)")
    simulation = Simulation(model, config)
    phase("compiling the closed loop's step (first start only)")
    # the first step loads or compiles its kernels: pay for it before the clock starts
    simulation.step()
    simulation.step(np.full(6, 1e-3), "vehicle")  # a moving command reaches the governor's kernel
    simulation.reset()
    channel = CommandChannel(settings.deadman)
    loop = RealTimeLoop(simulation, channel)
    svc = Services(
        settings=settings, loop=loop, channel=channel, lease=Lease(settings.lease_idle), cache=StateCache(loop),
        hub=SnapshotHub(loop), default_config=simulation.config,
    )  # fmt: skip
    svc.cache.get()  # compiles the W_s distance kernel now, not under the first client (GIL held)
    phase("starting the loop")
    loop.start()
    svc.runs = RunManager(settings.runs_dir, settings.max_queued_runs, settings.run_workers)
    svc.runs.start()
    if settings.viser:
        phase("starting the 3D scene")
        from server.scene import Scene  # viser is heavy: tests of the API alone never import it

        def authorize(value: str | None) -> None:
            check_control(svc, value, "the 3D scene's buttons change the simulation")

        svc.scene = Scene(loop, model, settings.host, settings.viser_port, authorize)
        svc.scene.start()
    if settings.foxglove_port is not None:
        phase("starting the Foxglove server")
        from server.foxglove_bridge import FoxgloveBridge

        svc.foxglove = FoxgloveBridge(loop, model, settings.host, settings.foxglove_port)
        svc.foxglove.start()
    return svc


def stop_services(svc: Services) -> None:
    """Stop in the reverse order of starting."""
    if svc.foxglove is not None:
        svc.foxglove.stop()
    if svc.scene is not None:
        svc.scene.stop()
    if svc.runs is not None:
        svc.runs.stop()
    svc.loop.stop()


def create_app(
    settings: Settings | None = None,
    on_ready: Callable[[Services], None] | None = None,
    say: Callable[[str], None] | None = None,
) -> FastAPI:
    """The app; its services start in the background when the lifespan is entered (``with TestClient(app)``, uvicorn).

    The HTTP side answers at once: ``/api/health`` tells how far the start is, the pages load,
    every other route but ``/api/state/fields`` is a 503 until the loop runs (``server.startup``).

    Args:
        settings: default: from the environment.
        on_ready: called once the services are up (``uvms serve`` prints its URLs there).
        say: prints the start's progress (``uvms serve``: the terminal).
    """
    settings = settings or Settings.from_sources()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        aio = asyncio.get_running_loop()

        def ready(svc: Services) -> None:
            def publish() -> None:
                svc.hub.start()
                app.state.services = svc  # from here on the routes see the services
                if on_ready is not None:
                    on_ready(svc)

            aio.call_soon_threadsafe(publish)

        startup = Startup(
            lambda phase: build_services(settings, phase), ready, say, helper=settings.compile_helper,
            model=None if settings.model is None else str(settings.model),
        )  # fmt: skip
        app.state.startup = startup
        startup.start()
        try:
            yield
        finally:
            svc = await asyncio.to_thread(startup.stop)
            if svc is not None:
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
    for router in (pages.router, state.router, teleop.router, sim.router, control.router, runs.router, results.router):
        app.include_router(router)
    return app
