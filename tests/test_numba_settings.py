"""``import uvms`` sets numba's optimisation level and cache folder, keeping what the user set (_numba_cache)."""

from __future__ import annotations

import ast
import os
import subprocess
import sys
from pathlib import Path

import pytest

import uvms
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


def _slice_assignments(tree: ast.AST) -> list[ast.stmt]:
    """Assignments (plain or augmented) into a slice of an array whose value is not a constant."""
    found = []
    for node in ast.walk(tree):
        targets = (
            node.targets if isinstance(node, ast.Assign) else [node.target] if isinstance(node, ast.AugAssign) else []
        )
        for target in targets:
            if not (
                isinstance(target, ast.Subscript) and any(isinstance(n, ast.Slice) for n in ast.walk(target.slice))
            ):
                continue
            value = node.value.operand if isinstance(node.value, ast.UnaryOp) else node.value
            constant = isinstance(value, ast.Constant) or (
                isinstance(value, ast.Attribute) and value.attr in ("nan", "inf")
            )
            if not constant:
                found.append(node)
    return found


def test_no_kernel_assigns_an_array_into_a_slice():
    """``out[a:b] = x`` in a kernel makes numba compile its shape-error message's string machinery (seconds of
    every process' first compile, ``uvms.linalg``); the kernels copy with ``linalg.put`` and ``put_block``."""
    root = Path(uvms.__file__).parent
    found = []
    for path in sorted(root.rglob("*.py")):
        for fn in ast.walk(ast.parse(path.read_text())):
            if _is_kernel(fn):
                found += [f"{path.relative_to(root)}:{s.lineno}: {ast.unparse(s)}" for s in _slice_assignments(fn)]
    assert not found, "\n".join(found)
    # and the check sees one
    assert _slice_assignments(ast.parse("out[0:3] = x\nout[:] = 0.0\nout[:] = np.nan\nout[3:] += y"))[1].lineno == 4


def test_every_kernel_is_compiled_with_the_package_options():
    """The modules take ``njit`` from ``uvms._numba_cache``: no kernel compiles a C-callable wrapper it never uses."""
    from uvms import linalg
    from uvms._numba_cache import KERNEL_OPTIONS

    root = Path(uvms.__file__).parent
    direct = []
    for path in sorted(root.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            names = [a.name for a in node.names] if isinstance(node, ast.ImportFrom) and node.module == "numba" else []
            if "njit" in names or "jit" in names or (isinstance(node, ast.Attribute) and node.attr in ("njit", "jit")):
                direct.append(f"{path.relative_to(root)}:{node.lineno}")
    assert [d for d in direct if not d.startswith("_numba_cache.py:")] == []
    assert any(d.startswith("_numba_cache.py:") for d in direct)  # and the scan sees its one use of numba's
    assert all(linalg.mv.targetoptions[k] == v for k, v in KERNEL_OPTIONS.items())


def _is_kernel(fn: ast.AST) -> bool:
    return isinstance(fn, ast.FunctionDef) and any("njit" in ast.unparse(d) for d in fn.decorator_list)


def _python_references(tree: ast.AST, names: set[str]) -> list[int]:
    """Lines that name one of ``names`` outside a kernel's body (imports excepted)."""
    found: list[int] = []

    def visit(node: ast.AST, in_kernel: bool) -> None:
        if isinstance(node, ast.Import | ast.ImportFrom):
            return
        inside = in_kernel or _is_kernel(node)
        name = node.id if isinstance(node, ast.Name) else node.attr if isinstance(node, ast.Attribute) else None
        if name in names and not inside:
            found.append(node.lineno)  # type: ignore[attr-defined]
        for child in ast.iter_child_nodes(node):
            visit(child, inside)

    visit(tree, False)
    return found


def test_a_kernel_without_a_python_entry_is_named_only_inside_kernels():
    """``no_cpython_wrapper=True`` spares a kernel that only kernels call the entry from Python (~20 ms of each
    first compile); called from Python it would crash the process, so no Python code may name it."""
    root = Path(uvms.__file__).parent
    internal = set()
    for path in root.rglob("*.py"):
        for fn in ast.walk(ast.parse(path.read_text())):
            if _is_kernel(fn) and any("no_cpython_wrapper=True" in ast.unparse(d) for d in fn.decorator_list):
                internal.add(fn.name)  # type: ignore[attr-defined]
    assert len(internal) > 30
    found = []
    for folder in ("uvms", "server", "tests", "scenarios"):
        for path in sorted((root.parent / folder).rglob("*.py")):
            lines = _python_references(ast.parse(path.read_text()), internal)
            found += [f"{path.relative_to(root.parent)}:{line}" for line in lines]
    assert not found, "\n".join(found)
    # and the scan sees one
    assert _python_references(ast.parse("from m import k\n@njit\ndef a(x):\n    return k(x)\nb = m.k(1)\n"), {"k"}) == [
        5
    ]


def test_no_kernel_copies_with_ascontiguousarray():
    """numba compiles ``np.ascontiguousarray`` anew for each array type in each process (~0.45 s of a first start
    against ~0.2 s for ``.copy()``, which gives the same C-contiguous copy of a slice)."""
    root = Path(uvms.__file__).parent
    found = []
    for path in sorted(root.rglob("*.py")):
        for fn in ast.walk(ast.parse(path.read_text())):
            if _is_kernel(fn):
                found += [
                    f"{path.relative_to(root)}:{node.lineno}"
                    for node in ast.walk(fn)
                    if isinstance(node, ast.Attribute) and node.attr == "ascontiguousarray"
                ]
    assert not found, "\n".join(found)
