"""Point numba's on-disk cache at a folder keyed by the hash of this package's sources.

numba's ``cache=True`` checks only the file that defines a function, not the files of the
functions it calls: after an edit or an upgrade of ``uvms/dynamics/bodies.py`` the integrator
in ``uvms/integrator.py`` would keep running its stale compiled copy. Keying the whole cache on
all kernel modules makes any change to compiled code start from a fresh cache. Must run before
any kernel is defined.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from pathlib import Path


def _sources_hash() -> str:
    """Hash of the modules that define compiled kernels (the others cannot make a cache stale)."""
    root = Path(__file__).resolve().parent
    digest = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        text = path.read_bytes()
        if b"@njit" in text:
            digest.update(str(path.relative_to(root)).encode())
            digest.update(text)
    return digest.hexdigest()[:16]


def configure() -> str:
    """Set NUMBA_CACHE_DIR (unless the user did) and return the folder in use."""
    if "NUMBA_CACHE_DIR" in os.environ:
        return os.environ["NUMBA_CACHE_DIR"]
    base = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "uvms"
    folder = base / f"numba-{_sources_hash()}"
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:
        folder = Path(tempfile.gettempdir()) / "uvms" / folder.name
        folder.mkdir(parents=True, exist_ok=True)
    os.environ["NUMBA_CACHE_DIR"] = str(folder)
    import numba

    numba.config.CACHE_DIR = str(folder)  # type: ignore[attr-defined]
    return str(folder)
