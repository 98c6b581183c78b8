"""Speed of the W_s inside test (thesis 3.2.2.2: 9 ms per query, C++, 14,239 triangles).

:func:`bench_lines` times, on the shipped thesis mesh and on the 14,240-triangle benchmark mesh,
with uniform random points in a box 10 % larger than the mesh's bounding box:

* the precomputation of :class:`~uvms.workspace.Workspace` (validation, BVH, grid);
* microseconds per single-point :meth:`~uvms.workspace.Workspace.contains` call from Python,
  and points per second of :meth:`~uvms.workspace.Workspace.contains_many`;
* the same for trimesh's ``contains`` (ray tests through its R-tree);
* the same for a brute-force Moller-Trumbore parity count over all triangles (numpy, one ray
  per point along +x, as in the thesis' Matlab code but vectorised over the triangles);
* microseconds per point of the distance to the boundary (the BVH's nearest triangle,
  :meth:`~uvms.workspace.Workspace.distance_to_boundary_many`: the governor's depth outside
  W_s, the console's signed distance), against trimesh's ``proximity.closest_point``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from functools import partial

import numpy as np
import trimesh

from uvms.workspace.query import Workspace, shipped_mesh_path

MESHES = {"thesis": (1.35, 0.0, -0.2, 0.13), "pcl_poisson_14240": (0.0, 0.0, 0.0, 0.5)}


def _brute_force_contains(tri: np.ndarray, p: np.ndarray) -> bool:
    """Moller-Trumbore parity of the ray p + t e_x, t > 0, over all triangles (T, 3, 3)."""
    d = np.array([1.0, 0.0, 0.0])
    e1 = tri[:, 1] - tri[:, 0]
    e2 = tri[:, 2] - tri[:, 0]
    h = np.cross(d, e2)
    a = np.einsum("ij,ij->i", e1, h)
    with np.errstate(divide="ignore", invalid="ignore"):
        f = 1.0 / a
        s = p - tri[:, 0]
        u = f * np.einsum("ij,ij->i", s, h)
        qv = np.cross(s, e1)
        v = f * (qv @ d)
        t = f * np.einsum("ij,ij->i", e2, qv)
        hit = (np.abs(a) > 1e-15) & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0)
    return bool(np.count_nonzero(hit) % 2)


def _trimesh_contains(mesh: trimesh.Trimesh, p: np.ndarray) -> bool:
    return bool(mesh.contains(p[None, :])[0])


def _per_call(fn: Callable[[np.ndarray], object], points: np.ndarray, budget: float) -> float:
    """Mean seconds per call of fn over the points, stopping after ``budget`` seconds."""
    n = 0
    t0 = time.perf_counter()
    for p in points:
        fn(p)
        n += 1
        if n % 16 == 0 and time.perf_counter() - t0 > budget:
            break
    return (time.perf_counter() - t0) / n


def bench_lines(seed: int = 0, budget: float = 0.5) -> list[str]:
    """Printable benchmark lines (figures and ratios); ``budget`` bounds each timed loop [s]."""
    rng = np.random.default_rng(seed)
    # Compile (or load from numba's cache) every kernel first, so that the precompute figure
    # is the work done per mesh.
    box = Workspace(trimesh.creation.box(), (0.0, 0.0, 0.0), 0.1)
    box.contains((0.0, 0.0, 0.0))
    box.signed_distance((0.0, 0.0, 0.0))
    lines = []
    for name, (cx, cy, cz, r) in MESHES.items():
        path = shipped_mesh_path(name)
        t0 = time.perf_counter()
        # the work per mesh, not its structures file: read, check, build the grid and BVH
        ws = Workspace.load(path, center=(cx, cy, cz), wi_radius=r, structures=False)
        precompute = time.perf_counter() - t0
        lo, hi = ws.bounds
        pad = 0.05 * (hi - lo)
        P = rng.uniform(lo - pad, hi + pad, size=(200_000, 3))
        ws.contains(P[0])
        ws.contains_many(P[:10])
        single = _per_call(ws.contains, P, budget)
        t0 = time.perf_counter()
        ws.contains_many(P)
        many = len(P) / (time.perf_counter() - t0)

        mesh = ws.mesh
        mesh.contains(P[:2])
        tm_single = _per_call(partial(_trimesh_contains, mesh), P[:2000], budget)
        t0 = time.perf_counter()
        mesh.contains(P[:1000])
        tm_many = 1000 / (time.perf_counter() - t0)

        tri = ws.vertices[ws.faces]
        bf_single = _per_call(partial(_brute_force_contains, tri), P[:2000], budget)

        D = P[:20_000]
        ws.distance_to_boundary_many(D[:10])
        t0 = time.perf_counter()
        ws.distance_to_boundary_many(D)
        dist = (time.perf_counter() - t0) / len(D)
        t0 = time.perf_counter()
        trimesh.proximity.closest_point(mesh, D[:500])
        tm_dist = (time.perf_counter() - t0) / 500

        lines.append(
            f"workspace {name} ({len(ws.faces)} triangles, grid {'x'.join(map(str, ws.grid_shape))}, "
            f"{100 * ws.boundary_fraction:.1f} % cells on the surface): "
            f"load + validate + precompute {precompute * 1e3:.0f} ms"
        )
        lines.append(
            f"  contains      uvms {single * 1e6:7.2f} us/call | trimesh {tm_single * 1e6:8.1f} us/call "
            f"({tm_single / single:.0f}x) | brute-force MT {bf_single * 1e6:8.1f} us/call "
            f"({bf_single / single:.0f}x) | thesis C++ 9000 us ({9e-3 / single:.0f}x)"
        )
        lines.append(
            f"  contains_many uvms {many:10.3g} points/s | trimesh {tm_many:9.3g} points/s "
            f"({many / tm_many:.0f}x) | brute-force MT {1 / bf_single:9.3g} points/s "
            f"({many * bf_single:.0f}x)"
        )
        lines.append(
            f"  distance      uvms {dist * 1e6:7.2f} us/point | trimesh closest_point {tm_dist * 1e6:8.1f} us/point "
            f"({tm_dist / dist:.0f}x)"
        )
    return lines


if __name__ == "__main__":
    print("\n".join(bench_lines()))
