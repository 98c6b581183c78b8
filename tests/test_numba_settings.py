"""``import uvms`` sets numba's optimisation level and cache folder, keeping what the user set (_numba_cache)."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from uvms._numba_cache import OPT_LEVEL

PROBE = "import uvms, numba, os; print(int(numba.config.OPT), os.environ['NUMBA_CACHE_DIR'])"


def _probe(env: dict[str, str], code: str = PROBE) -> list[str]:
    done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    return done.stdout.split()


def _env(**changes: str | None) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_OPT", "NUMBA_CACHE_DIR")}
    env.update({k: v for k, v in changes.items() if v is not None})
    return env


def test_the_kernels_compile_at_our_level_into_a_folder_named_for_it(tmp_path):
    opt, folder = _probe(_env(XDG_CACHE_HOME=str(tmp_path)))
    assert opt == OPT_LEVEL == "1"
    assert folder.startswith(str(tmp_path / "uvms")) and folder.endswith(f"-o{OPT_LEVEL}")


@pytest.mark.parametrize("level", ["0", "3"])
def test_a_level_the_user_set_is_kept_and_names_the_folder(tmp_path, level):
    opt, folder = _probe(_env(XDG_CACHE_HOME=str(tmp_path), NUMBA_OPT=level))
    assert opt == level and folder.endswith(f"-o{level}")


def test_numba_imported_before_uvms_is_told_the_level(tmp_path):
    code = "import numba; " + PROBE
    opt, _ = _probe(_env(XDG_CACHE_HOME=str(tmp_path)), code)
    assert opt == OPT_LEVEL
