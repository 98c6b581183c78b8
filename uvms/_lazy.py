"""Names a package exports, imported from their modules on first use (PEP 562).

Why: importing a package would otherwise import everything it exports. The web server's
process parses its settings and answers ``/api/health`` before it needs numba, pinocchio or
scipy (over a second each without bytecode), and the command line's first import is
``uvms.errors``.
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable
from typing import Any


def exports(package: str, where: dict[str, str]) -> Callable[[str], Any]:
    """The ``__getattr__`` of ``package`` for the names in ``where`` (name -> the module defining it)."""

    def getattr_(name: str) -> Any:
        if name not in where:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(where[name]), name)
        setattr(sys.modules[package], name, value)  # once: later reads are plain attribute reads
        return value

    return getattr_
