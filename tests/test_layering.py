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
