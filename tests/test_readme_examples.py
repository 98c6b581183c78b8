"""Every shell and Python example of the README runs, so none can rot when the API changes.

Each fenced block carries a marker comment above it: ``server`` (shell, against a running
``uvms serve`` without a key), ``server-with-key`` (the same server's API key in
``UVMS_API_KEY``), ``python`` (run as a script), or ``skip (reason)``.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
from test_server_helpers import API_KEY, Served, served

ROOT = Path(__file__).resolve().parent.parent
BLOCK = re.compile(r"(?:<!-- example: (?P<kind>[^>]*?) -->\n)?```(?P<lang>sh|python)\n(?P<code>.*?)```", re.S)
TIMEOUT = 300.0


def examples() -> list[tuple[str, str, str]]:
    """(kind, language, code) of every sh/python block of the README, in order."""
    text = (ROOT / "README.md").read_text()
    return [(m["kind"] or "", m["lang"], m["code"]) for m in BLOCK.finditer(text)]


def test_every_example_is_marked() -> None:
    found = examples()
    assert len(found) >= 5
    for kind, lang, code in found:
        assert kind in ("server", "server-with-key", "python") or kind.startswith("skip ("), (kind, code[:80])
        assert kind != "python" or lang == "python"


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Served]:
    with served(tmp_path_factory.mktemp("runs"), env={"UVMS_API_KEY": API_KEY}) as run:
        yield run


@pytest.fixture(scope="module")
def keyless(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Served]:
    with served(tmp_path_factory.mktemp("runs")) as run:
        yield run


def _shell(code: str, base: str, env: dict[str, str]) -> str:
    script = "set -euo pipefail\n" + code.replace("localhost:8000", base.removeprefix("http://"))
    bin_dir = str(Path(sys.executable).parent)  # python3 and curl as a user's shell has them
    environ = {**os.environ, **env, "PATH": bin_dir + os.pathsep + os.environ.get("PATH", "")}
    done = subprocess.run(["bash", "-c", script], capture_output=True, text=True, timeout=TIMEOUT, env=environ)
    assert done.returncode == 0, (done.stdout, done.stderr)
    return done.stdout


@pytest.mark.parametrize("index", [i for i, (k, _, _) in enumerate(examples()) if k == "server"])
def test_shell_example_against_a_server(keyless: Served, index: int) -> None:
    out = _shell(examples()[index][2], keyless.base, {})
    # each curl answered JSON, none a refusal
    assert '"detail"' not in out, out
    assert '"type":"ack"' in out and '"paused":true' in out and '"tick"' in out, out


@pytest.mark.parametrize("index", [i for i, (k, _, _) in enumerate(examples()) if k == "server-with-key"])
def test_shell_example_with_the_key(server: Served, index: int) -> None:
    out = _shell(examples()[index][2], server.base, {"UVMS_API_KEY": API_KEY})
    assert '"detail"' not in out, out
    first = out.split("}")[0] + "}"
    assert json.loads(first)["paused"] is True


@pytest.mark.parametrize("index", [i for i, (k, _, _) in enumerate(examples()) if k == "python"])
def test_python_example(index: int, tmp_path: Path) -> None:
    script = tmp_path / "example.py"
    script.write_text(examples()[index][2])
    done = subprocess.run(
        [sys.executable, str(script)], capture_output=True, text=True, timeout=TIMEOUT, cwd=ROOT
    )  # fmt: skip
    assert done.returncode == 0, (done.stdout, done.stderr)
