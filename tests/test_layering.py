"""The layers of docs/architecture.md: the library never pulls the applications or the web stack."""

from __future__ import annotations

import subprocess
import sys

WEB = ("fastapi", "starlette", "uvicorn", "viser", "server", "websockets", "pydantic_settings")


def test_import_uvms_loads_no_web_stack():
    code = (
        "import sys, uvms, uvms.simulation, uvms.scenario, uvms.workspace.generation, uvms.bench\n"
        f"bad = sorted(m for m in sys.modules if m.split('.')[0] in {WEB!r})\n"
        "print(','.join(bad))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, check=True)
    assert out.stdout.strip() == "", out.stdout


def test_the_loop_never_loads_pinocchio():
    """A Simulation flown, e-stopped, reconfigured and through a joint's hard stop never imports pinocchio.

    Pinocchio is the reference the tests hold the compiled kernels to, not a part of the loop:
    it costs a process that only runs the loop (the server's loop process) about 45 MB.
    """
    code = (
        "import sys, numpy as np, uvms\n"
        "sim = uvms.Simulation()\n"
        "for _ in range(30): sim.step([0.3, 0, 0.1, 0, 0, 0.4])\n"
        "sim.estop = True\n"
        "for _ in range(5): sim.step()\n"
        "sim.estop = False\n"
        "sim.reconfigure(sim.config)\n"
        "st = sim.state()\n"
        "stopped = st.zeta.copy(); stopped[7] = 0.0; free = st.zeta.copy(); free[7] = 0.5\n"
        "after = sim._stopped(st.xi, free, stopped)\n"
        "assert after[7] == 0.0 and np.isfinite(after).all(), after\n"
        "print('pinocchio' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600, check=True)
    assert out.stdout.strip() == "False", out.stdout + out.stderr
