"""The FastAPI application: its lifespan owns the loop process, the viser scene and the run store."""

from __future__ import annotations

import asyncio
import logging
from collections.abc import AsyncIterator, Callable
from contextlib import asynccontextmanager

from fastapi import FastAPI

from server import errors
from server.auth import check_control
from server.guard import Guard
from server.lease import Lease
from server.loop_process import LoopProcess
from server.routes import control, pages, results, runs, sim, state, teleop
from server.runs import RunManager
from server.services import Services
from server.settings import Settings
from server.startup import KernelWatch, Startup
from server.state import SnapshotHub, StateCache

log = logging.getLogger(__name__)


def build_services(
    settings: Settings, phase: Callable[[str], None] = lambda _: None, watch: KernelWatch | None = None,
    loop: LoopProcess | None = None,
) -> Services:  # fmt: skip
    """The loop process, the run store and the scene (if enabled), all started.

    Args:
        settings: the server's settings.
        phase: told what is being done now, in words (the start's progress).
        watch: told of each kernel the loop process compiles.
        loop: the loop process of these settings, started already (``uvms serve`` starts it
            first thing); default: started here.
    """
    if loop is None:
        phase("starting the simulation loop process")
        loop = LoopProcess(
            settings.model, settings.control_period, settings.deadman, compile_helper=settings.compile_helper,
            priority=settings.priority,
        )  # fmt: skip
        loop.start()
    loop.report_to(phase, watch)
    try:
        return _services_around(settings, loop, phase)
    except BaseException:
        loop.stop()  # a start that failed half-way leaves no loop process behind
        raise


def _services_around(settings: Settings, loop: LoopProcess, phase: Callable[[str], None]) -> Services:
    """The rest of the services around a started loop process."""
    if settings.viser:
        # viser is heavy (with trimesh: 1.7 s of CPU, 5 s where its bytecode is yet to be written):
        # imported while the loop process builds, but not while a compile helper takes the other core
        loop.wait_compiler()
        import server.scene  # noqa: F401
    loop.wait_ready()
    # the loop process's view of its model (server.views): this process builds no model of its own
    model = loop.model
    assert model is not None  # ready
    svc = Services(
        settings=settings, model=model, loop=loop, channel=loop.channel, lease=Lease(settings.lease_idle),
        cache=StateCache(loop), hub=SnapshotHub(loop), default_config=loop.config,
    )  # fmt: skip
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

        svc.foxglove = FoxgloveBridge(loop, model.model(), settings.host, settings.foxglove_port)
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
    loop: LoopProcess | None = None,
) -> FastAPI:
    """The app; its services start in the background when the lifespan is entered (``with TestClient(app)``, uvicorn).

    The HTTP side answers at once: ``/api/health`` tells how far the start is, the pages load,
    every other route but ``/api/state/fields`` is a 503 until the loop runs (``server.startup``).
    The loop runs in a process started by multiprocessing's fork server (``spawn`` on Windows),
    which imports the main module again: a script that creates the app keeps its top level under
    ``if __name__ == "__main__":``.

    Args:
        settings: default: from the environment.
        on_ready: called once the services are up (``uvms serve`` prints its URLs there).
        say: prints the start's progress (``uvms serve``: the terminal).
        loop: the loop process, started already (default: the lifespan starts one).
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

        startup = Startup(lambda phase, watch: build_services(settings, phase, watch, loop), ready, say)
        app.state.startup = startup
        startup.start()
        try:
            yield
        finally:
            if loop is not None and not startup.done.is_set():
                # stopped while starting (Ctrl-C during a first start's compiling): the loop process
                # goes first, which ends the start's wait for it (it waited a minute for the compile)
                startup.cancel()
                await asyncio.to_thread(loop.stop)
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
