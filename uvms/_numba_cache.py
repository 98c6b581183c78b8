"""Point numba's on-disk cache at a folder keyed by the hash of this package's sources; set LLVM's level.

numba's ``cache=True`` checks only the file that defines a function, not the files of the
functions it calls: after an edit or an upgrade of ``uvms/dynamics/bodies.py`` the integrator
in ``uvms/integrator.py`` would keep running its stale compiled copy. Keying the whole cache on
all kernel modules makes any change to compiled code start from a fresh cache. Must run before
any kernel is defined.

numba optimises each kernel's LLVM module at ``NUMBA_OPT`` (default 3), and again with every
callee linked in at each caller: a period's kernels nest several calls deep, so the same small
loops are optimised at every level of the nesting. They are explicit loops that leave LLVM little
to find beyond level 1 (no fastmath, so no level reorders a sum: the same bits at every level),
and level 1 compiles them in ~20 % less time with no slower code (the figures beside
``OPT_LEVEL``). A ``NUMBA_OPT`` the user sets is kept.

For the same reason a kernel that the server's loop calls from one compiled place only (the
kinematic control's parts, the SMC's, the plant's body pass) is declared ``inline="always"``:
numba types it once, inside its caller, instead of compiling it as a function of its own whose
machine code is generated again at every level above it. One process compiling the server's
kernels cold (``build_simulation``, runs alternating with the code before): 54.3 and 55.7 s
against 59.9 and 63.0 s, the same bits. A kernel with several compiled callers stays a function
of its own: inlined, every caller would type it again (``uvms.geometry.so3``).

The small helpers of the dynamics' per-body loops (``uvms.dynamics.bodies``' products and sums,
``restoring.wrench``, the body Jacobian, the Cholesky factor and solve) are declared
``forceinline=True``: numba types them once, as above, and LLVM inlines their machine code into
each caller (the ``alwaysinline`` attribute), which level 1's inliner would not do for functions
of their size. Called as functions, each of their ~60 calls per dynamics evaluation passed some
twenty array fields on the stack. No arithmetic moves (LLVM reorders no floating-point operation
without fastmath): the same bits. ``uv run uvms bench closed_loop batch``, two runs each,
alternating: the plant step in the 8 ms period 50.7 and 52.3 us before, 44.8 and 48.9 us after;
``SimulationBatch(64)`` at 8 ms 69.0 and 67.3 us per UVMS-period on one thread before, 59.9 and
61.7 us after; ``uvms serve``'s cold start 31.0 s against 30.3 s on average over eight pairs of
cold starts run one after the other (27.3-36.4 s against 25.8-35.5 s: the host's speed drifted by
a fifth within the hour; ``server.bench.time_start``). Inlining more than these (the damping and
added-mass helpers, the quaternion and chain kernels) made the batch no faster and the cold start
29.0-30.3 s against 27.5 and 27.7 s that hour.

Every kernel is declared with this module's :func:`njit`, numba's with the package's options: it
generates no C-callable wrapper, which numba builds for each compiled function so that it can be
passed around as a first-class function value (no kernel here is). A kernel that only kernels
call also sets ``no_cpython_wrapper=True``: numba then builds no entry from Python for it either
(called from Python it would crash the process, so ``tests/test_numba_settings.py`` holds every
reference to such a kernel inside kernels). A kernel compiles once per distinct argument type, a
constant integer argument being a type of its own (numba compiles a kernel for each literal it is
called with from a kernel): the kernels pass run-time integers and arrays of one layout and
writability where they can.
"""

from __future__ import annotations

import hashlib
import os
import sys
import tempfile
from pathlib import Path
from typing import Any


def _sources_hash() -> str:
    """Hash of the modules that define compiled kernels and of this one (the options they compile with).

    The other modules cannot make a cache stale.
    """
    here = Path(__file__).resolve()
    root = here.parent
    digest = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        text = path.read_bytes()
        if b"@njit" in text or path == here:
            digest.update(str(path.relative_to(root)).encode())
            digest.update(text)
    return digest.hexdigest()[:16]


# LLVM's optimisation level for the kernels (NUMBA_OPT). One process compiling the server's kernels
# cold (build_simulation, 2 cores, runs one after the other): 84.1 and 84.8 s at levels 1 and 0
# against 103.7 s at 2 and 108.6 s at 3 (numba's default). One plant step (``uvms bench dynamics``,
# alternating): 85.5, 80.2 us at 8 ms and 34.9, 32.3 us at 2 ms at level 1 against 95.6, 85.4 and
# 37.8, 34.7 us at 3.
OPT_LEVEL = "1"


def configure() -> str:
    """Set NUMBA_OPT and NUMBA_CACHE_DIR (unless the user did) and return the cache folder in use."""
    os.environ.setdefault("NUMBA_OPT", OPT_LEVEL)
    numba = sys.modules.get("numba")
    if numba is not None and str(numba.config.OPT) != os.environ["NUMBA_OPT"]:
        # an earlier import read the variable; numba's code generator reads this at its first compilation
        numba.config.OPT = type(numba.config.OPT)(os.environ["NUMBA_OPT"])
    if "NUMBA_CACHE_DIR" in os.environ:
        return os.environ["NUMBA_CACHE_DIR"]
    base = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "uvms"
    # numba's index does not tell the levels apart: code from another level would load unnoticed
    folder = base / f"numba-{_sources_hash()}-o{os.environ['NUMBA_OPT']}"
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:
        folder = Path(tempfile.gettempdir()) / "uvms" / folder.name
        folder.mkdir(parents=True, exist_ok=True)
    os.environ["NUMBA_CACHE_DIR"] = str(folder)
    # numba reads the variable when it is imported; only an earlier import needs telling
    # (importing numba here would cost every ``import uvms`` half a second)
    if numba is not None:
        numba.config.CACHE_DIR = str(folder)
    return str(folder)


# numba's options for every kernel, beside those a kernel sets itself (cache, inline, parallel).
# no_cfunc_wrapper: the C-ABI entry that numba also generates for each compiled function serves only
# first-class function values (none here); 30 small kernels compiled cold in one process, as callees of
# one, took 2.92 and 2.89 s without it against 3.12 and 3.19 s with it (~8 ms each)
KERNEL_OPTIONS: dict[str, Any] = {"no_cfunc_wrapper": True}


def njit(*args: Any, **options: Any) -> Any:
    """``numba.njit`` with :data:`KERNEL_OPTIONS`, for ``@njit(cache=True)`` in the modules that define kernels."""
    import numba

    return numba.njit(*args, **{**KERNEL_OPTIONS, **options})


def cached(*kernels: object) -> bool:
    """Whether this cache folder holds compiled code of each of ``kernels`` (numba dispatchers with ``cache=True``).

    Checks each one's index file where numba looks for it (the folder is keyed on the sources, so
    an index found is not stale); a kernel compiled from another copy of the sources does not count.
    """
    for kernel in kernels:
        index = getattr(getattr(getattr(kernel, "_cache", None), "_cache_file", None), "_index_path", None)
        if index is None or not os.path.exists(index):
            return False
    return True


def warm_plant(model_path: str | None = None, wait: float = 120.0) -> None:
    """Compile (or load) the kernels of the server's simulation that it needs later, naming each on stdout.

    ``uvms serve`` runs this in a helper process on a first start while it builds the simulation and
    steps it once, which compiles every kernel in the order a step calls them: the model and the
    plant's stage (``integrator._derivative``, for the plant's substep bound), W_s and the poses,
    the kinematic control, then the SMC and the plant. This process leaves the stage to the server
    and takes the rest of that order: W_s's distance and the poses (the server's next phase), the
    arm's dexterity, W_s's inside test and closer-than query, the weighted inverse, the reference's
    kernels and the watchdog's checks (inside the kinematic control and after it) while the server
    compiles the stage; then, once that is in the cache (it waits up to ``wait`` seconds for it), the
    plant and the SMC, while the server compiles the kinematic control. Measured on two cores (the server's
    ``build_simulation`` beside this helper, cold, runs alternating): built in 25.8, 26.3 and 30.7
    s, against 27.8, 29.1 and 39.5 s when the substep bound took a kernel of the body terms of its
    own and the server compiled the arm's dexterity and W_s's inside test itself. Both write into
    the same cache, and whichever process comes second to a kernel loads it from there (at worst
    both compiled it: never a wrong kernel, only a slower start).
    """
    import sys
    import time

    from numba.core import event

    class _Say(event.Listener):
        def on_start(self, ev: object) -> None:
            pass

        def on_end(self, ev: object) -> None:
            func = getattr(getattr(ev, "data", {}).get("dispatcher"), "py_func", None)
            if func is not None:
                print(f"compiled {func.__module__}.{func.__qualname__}", flush=True)

    event.register("numba:compile", _Say())
    import numpy as np

    from uvms import integrator, kinematics
    from uvms.control import redundancy, reference, watchdog
    from uvms.control.config import ControlConfig
    from uvms.model import load_model
    from uvms.simulation import BLOW_UP, BRAKE_LEASH, EEPoses, Simulation, _workspace
    from uvms.workspace._bvh import closer_than_many

    # as the server's Simulation calls them (the same argument types: one compiled signature),
    # without what needs the plant's stage (the stiffness, the vehicle's mass matrix)
    model = load_model(model_path)
    data = model.create_data()
    config = ControlConfig.of_model(model)
    ws = _workspace(config)  # W_s with its distance
    EEPoses.at(model, model.xi0.copy(), model.xi0.copy())
    J = np.ascontiguousarray(kinematics.ee_jacobian(model, data, model.xi0.copy()))
    kc = config.kinematic
    # the kinematic control's first callees of its own: the arm's dexterity and W_s's inside test
    redundancy.arm_sigma_at_least(J, 0.1)
    redundancy.arm_sigma_min(J)
    ws.contains_many(np.zeros((1, 3)))
    closer_than_many(np.zeros((1, 3)), 0.1, ws.vertices, ws.faces, *ws._bvh)  # Algorithm 1's anticipation
    redundancy.weighted_pinv(J, np.ones(J.shape[1]), kc.damping_threshold, kc.damping_max)
    # the reference's kernels and the watchdog's checks as a step and a hold call them from Python:
    # the kinematic control calls the reference's with the same types, so the server loads them
    # while it compiles that, and it comes to the watchdog last (build_simulation beside this
    # helper, cold, two cores, runs alternating: 27.8 and 27.1 s against 31.2 and 28.6 s without
    # them; 31.4 and 31.8 s before the watchdog's)
    xi, still = model.xi0.copy(), np.zeros(model.nv)
    xi_d = reference.integrate_reference(xi, still, config.dt)
    reference.clamp_joints(xi_d, still.copy(), model.q_min, model.q_max)  # read-only limits, as the loop's
    reference.leash(xi_d, xi, *BRAKE_LEASH)
    limits = watchdog.bounds(config.watchdog)
    watchdog.check(limits, xi[0:3], EEPoses.at(model, xi, xi_d).g_0e, xi, xi_d, still)
    watchdog.runaway(limits, still, BLOW_UP)
    end = time.monotonic() + wait
    while not cached(integrator._derivative) and time.monotonic() < end:
        time.sleep(0.2)
    sim = Simulation(model, config)  # and the vehicle's mass matrix
    st = sim.state()
    # the SMC and the plant as the server's step calls them
    sim._control_and_plant(st, np.zeros(model.nv), np.zeros(model.nv))
    sys.stdout.flush()
