"""The W_s inside test (thesis 3.2.2.2): a classification grid in front of an exact ray-parity count.

The ray runs along +x. Which triangles it meets is decided in the yz projection with the exact
orientation predicate (:mod:`._predicates`); whether the crossing lies ahead of the point is the
sign of an exact orient3d. The grid stores, per cell, whether it is proven entirely outside (0),
entirely inside (1) or touched by the surface (2); only points in touched cells run the exact
ray test, restricted to the triangles of their cell's column (those whose yz bounding box
overlaps it). Mesh: vertices ``V`` (nv, 3) float64, faces ``F`` (nf, 3) int64, metres.
"""

from __future__ import annotations

import numpy as np

from uvms import linalg
from uvms._numba_cache import njit
from uvms.workspace._bvh import triangle_bounds
from uvms.workspace._predicates import edge_side, orient3d

OUTSIDE = 0
INSIDE = 1
BOUNDARY = 2


@njit(cache=True, no_cpython_wrapper=True)
def ray_crossing(V: np.ndarray, F: np.ndarray, t: int, p: np.ndarray) -> int:
    """How the ray from p along +x meets triangle t: 0 not at all, 1 ahead, 2 p lies on t."""
    i0, i1, i2 = F[t, 0], F[t, 1], F[t, 2]
    py, pz = p[1], p[2]
    s0 = edge_side(V[i0, 1], V[i0, 2], V[i1, 1], V[i1, 2], py, pz)
    if s0 == 0:
        return 0
    s1 = edge_side(V[i1, 1], V[i1, 2], V[i2, 1], V[i2, 2], py, pz)
    if s1 != s0:
        return 0
    s2 = edge_side(V[i2, 1], V[i2, 2], V[i0, 1], V[i0, 2], py, pz)
    if s2 != s0:
        return 0
    # s0 is the sign of the projected normal n_x; the crossing p + s e_x has s = o / n_x with
    # o = det[a - p; b - p; c - p], so it lies ahead when o and n_x have the same sign.
    o = orient3d(V, i0, i1, i2, p)
    if o == 0:
        return 2
    return 1 if o == s0 else 0


@njit(cache=True, no_cpython_wrapper=True)
def column_contains(
    V: np.ndarray, F: np.ndarray, col_start: np.ndarray, col_tris: np.ndarray, col: int, p: np.ndarray
) -> bool:
    """Exact parity test of p against the triangles of its grid column (sorted by max x, descending)."""
    inside = False
    for e in range(col_start[col], col_start[col + 1]):
        t = col_tris[e]
        if max(V[F[t, 0], 0], V[F[t, 1], 0], V[F[t, 2], 0]) < p[0]:
            break
        c = ray_crossing(V, F, t, p)
        if c == 2:
            # On the surface: W_s is a closed set (thesis 3.2.2.1).
            return True
        if c == 1:
            inside = not inside
    return inside


@njit(cache=True)
def contains_one(
    V: np.ndarray,
    F: np.ndarray,
    col_start: np.ndarray,
    col_tris: np.ndarray,
    col: int,
    x: float,
    y: float,
    z: float,
) -> bool:
    """Entry point of the single-point query once Python has found a boundary cell."""
    p = np.empty(3)
    p[0] = x
    p[1] = y
    p[2] = z
    return column_contains(V, F, col_start, col_tris, col, p)


@njit(cache=True)
def contains_many(
    P: np.ndarray,
    V: np.ndarray,
    F: np.ndarray,
    cells: np.ndarray,
    col_start: np.ndarray,
    col_tris: np.ndarray,
    lo: np.ndarray,
    inv_h: float,
) -> np.ndarray:
    """Inside test of every row of P (N, 3); non-finite rows must be rejected by the caller."""
    nx, ny, nz = cells.shape
    out = np.zeros(P.shape[0], dtype=np.bool_)
    p = np.empty(3)
    for n in range(P.shape[0]):
        fx = (P[n, 0] - lo[0]) * inv_h
        fy = (P[n, 1] - lo[1]) * inv_h
        fz = (P[n, 2] - lo[2]) * inv_h
        if not (0.0 <= fx < nx and 0.0 <= fy < ny and 0.0 <= fz < nz):
            continue
        i, j, k = int(fx), int(fy), int(fz)
        s = cells[i, j, k]
        if s == BOUNDARY:
            p[0] = P[n, 0]
            p[1] = P[n, 1]
            p[2] = P[n, 2]
            out[n] = column_contains(V, F, col_start, col_tris, j * nz + k, p)
        else:
            out[n] = s == INSIDE
    return out


@njit(cache=True)
def build_grid(
    V: np.ndarray, F: np.ndarray, lo: np.ndarray, h: float, nx: int, ny: int, nz: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Classification grid of cubic cells of side h from corner lo.

    Returns:
        cells (nx, ny, nz) int8: OUTSIDE / INSIDE / BOUNDARY;
        col_start (ny * nz + 1,) and col_tris: per yz column j * nz + k, the triangles whose yz
        bounding box overlaps it, sorted by decreasing max x (so a ray test can stop early).
    """
    nf = F.shape[0]
    # Cells and columns are grown by tol so that rounding in the point -> cell map, or in the
    # triangle -> cell test, can never hide a triangle from a cell it touches.
    tol = 1e-6 * h
    cells = np.zeros((nx, ny, nz), dtype=np.int8)
    tlo, thi = triangle_bounds(V, F)

    counts = np.zeros(ny * nz + 1, dtype=np.int64)
    for t in range(nf):
        j0 = max(int(np.floor((tlo[t, 1] - tol - lo[1]) / h)), 0)
        j1 = min(int(np.floor((thi[t, 1] + tol - lo[1]) / h)), ny - 1)
        k0 = max(int(np.floor((tlo[t, 2] - tol - lo[2]) / h)), 0)
        k1 = min(int(np.floor((thi[t, 2] + tol - lo[2]) / h)), nz - 1)
        for j in range(j0, j1 + 1):
            for k in range(k0, k1 + 1):
                counts[j * nz + k + 1] += 1
        # Mark touched cells: bounding-box overlap and plane-box overlap, both necessary
        # conditions of a triangle meeting a box, so the marking is conservative.
        i0 = max(int(np.floor((tlo[t, 0] - tol - lo[0]) / h)), 0)
        i1 = min(int(np.floor((thi[t, 0] + tol - lo[0]) / h)), nx - 1)
        a, b, c = F[t, 0], F[t, 1], F[t, 2]
        e1x, e1y, e1z = V[b, 0] - V[a, 0], V[b, 1] - V[a, 1], V[b, 2] - V[a, 2]
        e2x, e2y, e2z = V[c, 0] - V[a, 0], V[c, 1] - V[a, 1], V[c, 2] - V[a, 2]
        nxv = e1y * e2z - e1z * e2y
        nyv = e1z * e2x - e1x * e2z
        nzv = e1x * e2y - e1y * e2x
        radius = (0.5 * h + tol) * (abs(nxv) + abs(nyv) + abs(nzv))
        slack = 1e-9 * (abs(nxv) + abs(nyv) + abs(nzv)) * (1.0 + abs(V[a, 0]) + abs(V[a, 1]) + abs(V[a, 2]))
        for i in range(i0, i1 + 1):
            cx = lo[0] + (i + 0.5) * h
            for j in range(j0, j1 + 1):
                cy = lo[1] + (j + 0.5) * h
                for k in range(k0, k1 + 1):
                    cz = lo[2] + (k + 0.5) * h
                    dist = nxv * (cx - V[a, 0]) + nyv * (cy - V[a, 1]) + nzv * (cz - V[a, 2])
                    if abs(dist) <= radius + slack:
                        cells[i, j, k] = BOUNDARY
    col_start = np.cumsum(counts)
    col_tris = np.empty(col_start[-1], dtype=np.int64)
    fill = col_start[:-1].copy()
    for t in range(nf):
        j0 = max(int(np.floor((tlo[t, 1] - tol - lo[1]) / h)), 0)
        j1 = min(int(np.floor((thi[t, 1] + tol - lo[1]) / h)), ny - 1)
        k0 = max(int(np.floor((tlo[t, 2] - tol - lo[2]) / h)), 0)
        k1 = min(int(np.floor((thi[t, 2] + tol - lo[2]) / h)), nz - 1)
        for j in range(j0, j1 + 1):
            for k in range(k0, k1 + 1):
                col_tris[fill[j * nz + k]] = t
                fill[j * nz + k] += 1
    for col in range(ny * nz):
        seg = col_tris[col_start[col] : col_start[col + 1]]
        order = np.argsort(-thi[seg, 0])
        linalg.put(col_tris, col_start[col], seg[order])

    # Cells the surface does not touch take the parity of their centre, counted along the
    # column's centre line with the same exact crossing test as the queries.
    p = np.empty(3)
    xs = np.empty(col_start[-1] + 1)
    for j in range(ny):
        for k in range(nz):
            col = j * nz + k
            p[0] = lo[0] - h
            p[1] = lo[1] + (j + 0.5) * h
            p[2] = lo[2] + (k + 0.5) * h
            m = 0
            for e in range(col_start[col], col_start[col + 1]):
                t = col_tris[e]
                if ray_crossing(V, F, t, p) != 0:
                    a, b, c = F[t, 0], F[t, 1], F[t, 2]
                    e1x, e1y, e1z = V[b, 0] - V[a, 0], V[b, 1] - V[a, 1], V[b, 2] - V[a, 2]
                    e2x, e2y, e2z = V[c, 0] - V[a, 0], V[c, 1] - V[a, 1], V[c, 2] - V[a, 2]
                    nxv = e1y * e2z - e1z * e2y
                    nyv = e1z * e2x - e1x * e2z
                    nzv = e1x * e2y - e1y * e2x
                    xmin = min(V[a, 0], V[b, 0], V[c, 0])
                    xmax = max(V[a, 0], V[b, 0], V[c, 0])
                    # A triangle nearly parallel to x makes this division ill-conditioned, but
                    # then it touches every cell of the column over its x range, so clamping
                    # the abscissa into that range is enough for the untouched cells.
                    xc = 0.5 * (xmin + xmax)
                    if nxv != 0.0:
                        xc = V[a, 0] - (nyv * (p[1] - V[a, 1]) + nzv * (p[2] - V[a, 2])) / nxv
                    xs[m] = min(max(xc, xmin), xmax)
                    m += 1
            crossings = np.sort(xs[:m])
            behind = 0
            for i in range(nx):
                cx = lo[0] + (i + 0.5) * h
                while behind < m and crossings[behind] <= cx:
                    behind += 1
                if cells[i, j, k] != BOUNDARY:
                    cells[i, j, k] = INSIDE if (m - behind) % 2 == 1 else OUTSIDE
    return cells, col_start, col_tris


# ---------------------------------------------------------------------------------------------
# Bounding-volume hierarchy: nearest-triangle distance and candidate pairs for self-intersection.
