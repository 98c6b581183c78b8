"""Numba kernels behind :mod:`uvms.workspace`: exact predicates, the classification grid, a BVH.

Everything here works on a triangle mesh given as vertices ``V`` (nv, 3) float64 and faces
``F`` (nf, 3) int64, in the mesh's own frame (F_b for a workspace) and metres.

The inside test is the thesis' ray parity count (section 3.2.2.2) with the ray along +x, made
exact and watertight:

* which triangles the ray meets is decided in the yz projection with an orientation predicate
  that is exact (floating-point filter, then an exact expansion sum of the monomials) and ties
  are broken by simulation of simplicity (the ray's origin is moved by (0, eps, eps^2)), so a ray
  through an edge or a vertex meets exactly one of the triangles around it, and the answer is the
  parity of a ray in general position;
* whether the crossing lies ahead of the point is the sign of an exact orient3d predicate.

The grid stores, per cell, whether it is proven entirely outside (0), entirely inside (1) or
touched by the surface (2); only points in touched cells run the exact ray test, restricted to
the triangles of their cell's column (those whose yz bounding box overlaps it).
"""

from __future__ import annotations

import numpy as np
from numba import njit

OUTSIDE = 0
INSIDE = 1
BOUNDARY = 2

_EPS = 2.0**-53
# Shewchuk's static error bounds (Adaptive Precision Floating-Point Arithmetic, 1997).
_CCW_ERRBOUND = (3.0 + 16.0 * _EPS) * _EPS
_O3D_ERRBOUND = (7.0 + 56.0 * _EPS) * _EPS
_SPLITTER = 134217729.0  # 2^27 + 1, Dekker's split of a double into two 26-bit halves

# The 24 terms of det[[a, 1], [b, 1], [c, 1], [p, 1]]: (row of the 1, coordinate of each other
# row, sign), used by the exact orient3d fallback.
_PERMS = np.array([[0, 1, 2, 1], [0, 2, 1, -1], [1, 0, 2, -1], [1, 2, 0, 1], [2, 0, 1, 1], [2, 1, 0, -1]])


@njit(cache=True, inline="always")
def _two_sum(a: float, b: float) -> tuple[float, float]:
    x = a + b
    bv = x - a
    av = x - bv
    return x, (a - av) + (b - bv)


@njit(cache=True, inline="always")
def _two_prod(a: float, b: float) -> tuple[float, float]:
    x = a * b
    c = _SPLITTER * a
    ahi = c - (c - a)
    alo = a - ahi
    c = _SPLITTER * b
    bhi = c - (c - b)
    blo = b - bhi
    err = x - ahi * bhi - alo * bhi - ahi * blo
    return x, alo * blo - err


@njit(cache=True)
def _expansion_sign(terms: np.ndarray, n: int) -> int:
    """Exact sign of sum(terms[:n]) by Shewchuk's Grow-Expansion (terms are overwritten)."""
    m = 0
    for i in range(n):
        q = terms[i]
        for j in range(m):
            q, h = _two_sum(q, terms[j])
            terms[j] = h
        terms[m] = q
        m += 1
    for j in range(m - 1, -1, -1):
        if terms[j] > 0.0:
            return 1
        if terms[j] < 0.0:
            return -1
    return 0


@njit(cache=True)
def _orient2d_exact(ay: float, az: float, by: float, bz: float, py: float, pz: float) -> int:
    # (a - p) x (b - p) = ay bz - ay pz - py bz - az by + az py + pz by: six exact products.
    t = np.empty(12)
    t[0], t[1] = _two_prod(ay, bz)
    t[2], t[3] = _two_prod(-ay, pz)
    t[4], t[5] = _two_prod(-py, bz)
    t[6], t[7] = _two_prod(-az, by)
    t[8], t[9] = _two_prod(az, py)
    t[10], t[11] = _two_prod(pz, by)
    return _expansion_sign(t, 12)


@njit(cache=True)
def edge_side(ay: float, az: float, by: float, bz: float, py: float, pz: float) -> int:
    """Exact sign of the yz orientation (a - p) x (b - p), ties broken by simulation of simplicity.

    The value is antisymmetric in (a, b) bit for bit, so the two triangles sharing an edge always
    put the ray on opposite sides of it: the parity count is watertight. The perturbation moves
    p to p + (0, eps, eps^2); 0 is returned only when a and b coincide in projection, which
    makes the triangle's projection degenerate (it can then never contain the perturbed ray).
    """
    left = (ay - py) * (bz - pz)
    right = (az - pz) * (by - py)
    det = left - right
    bound = _CCW_ERRBOUND * (abs(left) + abs(right))
    if det > bound:
        return 1
    if -det > bound:
        return -1
    s = _orient2d_exact(ay, az, by, bz, py, pz)
    if s != 0:
        return s
    # d/dpy of the determinant is az - bz, d/dpz is by - ay.
    if az != bz:
        return 1 if az > bz else -1
    if by != ay:
        return 1 if by > ay else -1
    return 0


@njit(cache=True)
def _orient3d_exact(V: np.ndarray, ia: int, ib: int, ic: int, p: np.ndarray) -> int:
    """Exact sign of det[a - p; b - p; c - p] = det[[a, 1], [b, 1], [c, 1], [p, 1]]."""
    t = np.empty(96)
    n = 0
    rows = (ia, ib, ic, -1)
    for one in range(4):
        # The other three rows, in order, take the coordinates of a permutation of (0, 1, 2).
        others = [r for r in range(4) if r != one]
        cof = 1.0 if (one + 3) % 2 == 0 else -1.0
        for k in range(6):
            vals = np.empty(3)
            for m in range(3):
                r = rows[others[m]]
                vals[m] = p[_PERMS[k, m]] if r < 0 else V[r, _PERMS[k, m]]
            h, lo = _two_prod(cof * _PERMS[k, 3] * vals[0], vals[1])
            t[n], t[n + 1] = _two_prod(h, vals[2])
            t[n + 2], t[n + 3] = _two_prod(lo, vals[2])
            n += 4
    return _expansion_sign(t, n)


@njit(cache=True)
def orient3d(V: np.ndarray, ia: int, ib: int, ic: int, p: np.ndarray) -> int:
    """Exact sign of det[a - p; b - p; c - p] (positive when p is below the CCW plane a, b, c)."""
    adx = V[ia, 0] - p[0]
    ady = V[ia, 1] - p[1]
    adz = V[ia, 2] - p[2]
    bdx = V[ib, 0] - p[0]
    bdy = V[ib, 1] - p[1]
    bdz = V[ib, 2] - p[2]
    cdx = V[ic, 0] - p[0]
    cdy = V[ic, 1] - p[1]
    cdz = V[ic, 2] - p[2]
    bdxcdy = bdx * cdy
    cdxbdy = cdx * bdy
    cdxady = cdx * ady
    adxcdy = adx * cdy
    adxbdy = adx * bdy
    bdxady = bdx * ady
    det = adz * (bdxcdy - cdxbdy) + bdz * (cdxady - adxcdy) + cdz * (adxbdy - bdxady)
    permanent = (
        (abs(bdxcdy) + abs(cdxbdy)) * abs(adz)
        + (abs(cdxady) + abs(adxcdy)) * abs(bdz)
        + (abs(adxbdy) + abs(bdxady)) * abs(cdz)
    )
    bound = _O3D_ERRBOUND * permanent
    if det > bound:
        return 1
    if -det > bound:
        return -1
    return _orient3d_exact(V, ia, ib, ic, p)


@njit(cache=True)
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


@njit(cache=True)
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
    tlo = np.empty((nf, 3))
    thi = np.empty((nf, 3))
    for t in range(nf):
        for a in range(3):
            v0, v1, v2 = V[F[t, 0], a], V[F[t, 1], a], V[F[t, 2], a]
            tlo[t, a] = min(v0, v1, v2)
            thi[t, a] = max(v0, v1, v2)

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
        col_tris[col_start[col] : col_start[col + 1]] = seg[order]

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


@njit(cache=True)
def build_bvh(V: np.ndarray, F: np.ndarray, leaf_size: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Median-split BVH over the triangles.

    Returns:
        boxes (nodes, 2, 3): lower and upper corner of each node;
        nodes (nodes, 3) int64: [first child or -1 for a leaf, start, count] into ``order``;
        order (nf,) int64: triangle indices, grouped by leaf.
    """
    nf = F.shape[0]
    cent = np.empty((nf, 3))
    tlo = np.empty((nf, 3))
    thi = np.empty((nf, 3))
    for t in range(nf):
        for a in range(3):
            v0, v1, v2 = V[F[t, 0], a], V[F[t, 1], a], V[F[t, 2], a]
            tlo[t, a] = min(v0, v1, v2)
            thi[t, a] = max(v0, v1, v2)
            cent[t, a] = (v0 + v1 + v2) / 3.0
    cap = 2 * nf + 1
    boxes = np.empty((cap, 2, 3))
    nodes = np.empty((cap, 3), dtype=np.int64)
    order = np.arange(nf)
    stack = np.empty((cap, 3), dtype=np.int64)
    stack[0] = (0, 0, nf)
    top = 1
    count = 1
    while top > 0:
        top -= 1
        node, start, end = stack[top]
        for a in range(3):
            boxes[node, 0, a] = np.inf
            boxes[node, 1, a] = -np.inf
        clo = np.full(3, np.inf)
        chi = np.full(3, -np.inf)
        for e in range(start, end):
            t = order[e]
            for a in range(3):
                boxes[node, 0, a] = min(boxes[node, 0, a], tlo[t, a])
                boxes[node, 1, a] = max(boxes[node, 1, a], thi[t, a])
                clo[a] = min(clo[a], cent[t, a])
                chi[a] = max(chi[a], cent[t, a])
        if end - start <= leaf_size:
            nodes[node] = (-1, start, end - start)
            continue
        axis = int(np.argmax(chi - clo))
        seg = order[start:end].copy()
        seg = seg[np.argsort(cent[seg, axis])]
        order[start:end] = seg
        mid = (start + end) // 2
        nodes[node] = (count, start, end - start)
        stack[top] = (count, start, mid)
        stack[top + 1] = (count + 1, mid, end)
        top += 2
        count += 2
    return boxes[:count].copy(), nodes[:count].copy(), order


@njit(cache=True)
def _point_triangle_dist2(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> float:
    """Squared distance from p to triangle abc (Ericson, Real-Time Collision Detection, 5.1.5)."""
    ab = b - a
    ac = c - a
    ap = p - a
    d1 = ab @ ap
    d2 = ac @ ap
    if d1 <= 0.0 and d2 <= 0.0:
        q = a
    else:
        bp = p - b
        d3 = ab @ bp
        d4 = ac @ bp
        cp = p - c
        d5 = ab @ cp
        d6 = ac @ cp
        vc = d1 * d4 - d3 * d2
        vb = d5 * d2 - d1 * d6
        va = d3 * d6 - d5 * d4
        if d3 >= 0.0 and d4 <= d3:
            q = b
        elif vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
            q = a + d1 / (d1 - d3) * ab
        elif d6 >= 0.0 and d5 <= d6:
            q = c
        elif vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
            q = a + d2 / (d2 - d6) * ac
        elif va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
            q = b + (d4 - d3) / ((d4 - d3) + (d5 - d6)) * (c - b)
        else:
            denom = 1.0 / (va + vb + vc)
            q = a + ab * (vb * denom) + ac * (vc * denom)
    d = p - q
    return d @ d


@njit(cache=True, inline="always")
def _box_dist2(boxes: np.ndarray, node: int, p: np.ndarray) -> float:
    s = 0.0
    for a in range(3):
        if p[a] < boxes[node, 0, a]:
            s += (boxes[node, 0, a] - p[a]) ** 2
        elif p[a] > boxes[node, 1, a]:
            s += (p[a] - boxes[node, 1, a]) ** 2
    return s


@njit(cache=True)
def _nearest_dist2(
    V: np.ndarray, F: np.ndarray, boxes: np.ndarray, nodes: np.ndarray, order: np.ndarray, p: np.ndarray
) -> float:
    best = np.inf
    stack = np.empty(128, dtype=np.int64)
    stack[0] = 0
    top = 1
    while top > 0:
        top -= 1
        node = stack[top]
        if _box_dist2(boxes, node, p) >= best:
            continue
        child = nodes[node, 0]
        if child < 0:
            for e in range(nodes[node, 1], nodes[node, 1] + nodes[node, 2]):
                t = order[e]
                d2 = _point_triangle_dist2(p, V[F[t, 0]], V[F[t, 1]], V[F[t, 2]])
                best = min(best, d2)
        else:
            # The nearer child is pushed last so it is searched first and tightens `best`.
            if _box_dist2(boxes, child, p) < _box_dist2(boxes, child + 1, p):
                stack[top] = child + 1
                stack[top + 1] = child
            else:
                stack[top] = child
                stack[top + 1] = child + 1
            top += 2
    return best


@njit(cache=True)
def unsigned_distance_many(
    P: np.ndarray, V: np.ndarray, F: np.ndarray, boxes: np.ndarray, nodes: np.ndarray, order: np.ndarray
) -> np.ndarray:
    """Distance from every row of P (N, 3) to the nearest triangle [m]."""
    out = np.empty(P.shape[0])
    p = np.empty(3)
    for n in range(P.shape[0]):
        p[:] = P[n]
        out[n] = np.sqrt(_nearest_dist2(V, F, boxes, nodes, order, p))
    return out


@njit(cache=True)
def _segment_crosses_triangle(V: np.ndarray, s0: int, s1: int, a: int, b: int, c: int) -> bool:
    """Whether segment (s0, s1) properly crosses the interior of triangle (a, b, c)."""
    p0 = V[s0]
    p1 = V[s1]
    o0 = orient3d(V, a, b, c, p0)
    o1 = orient3d(V, a, b, c, p1)
    if o0 == 0 or o1 == 0 or o0 == o1:
        return False
    # p0 lies on one side of abc: p1 sees the three edges of abc, seen from p0, turn the same way.
    e0 = orient3d(V, s0, a, b, p1)
    e1 = orient3d(V, s0, b, c, p1)
    e2 = orient3d(V, s0, c, a, p1)
    return e0 != 0 and e0 == e1 and e1 == e2


@njit(cache=True)
def _triangles_intersect(V: np.ndarray, F: np.ndarray, t: int, u: int) -> bool:
    """Proper intersection of two triangles beyond the vertices they share."""
    shared = 0
    for m in range(3):
        for n in range(3):
            if F[t, m] == F[u, n]:
                shared += 1
    if shared >= 2:
        return False
    if shared == 1:
        # Non-coplanar triangles with a common vertex meet along a segment from it; its other end
        # is on the edge opposite the shared vertex in one of them.
        for first, second in ((t, u), (u, t)):
            opp = [F[first, m] for m in range(3) if F[first, m] not in (F[second, 0], F[second, 1], F[second, 2])]
            if _segment_crosses_triangle(V, opp[0], opp[1], F[second, 0], F[second, 1], F[second, 2]):
                return True
        return False
    for first, second in ((t, u), (u, t)):
        for m in range(3):
            if _segment_crosses_triangle(
                V, F[first, m], F[first, (m + 1) % 3], F[second, 0], F[second, 1], F[second, 2]
            ):
                return True
    return False


@njit(cache=True)
def first_self_intersection(
    V: np.ndarray, F: np.ndarray, boxes: np.ndarray, nodes: np.ndarray, order: np.ndarray
) -> tuple[int, int]:
    """A pair of properly crossing triangles (t, u), or (-1, -1) when there is none."""
    nf = F.shape[0]
    lo = np.empty(3)
    hi = np.empty(3)
    stack = np.empty(128, dtype=np.int64)
    for t in range(nf):
        for a in range(3):
            lo[a] = min(V[F[t, 0], a], V[F[t, 1], a], V[F[t, 2], a])
            hi[a] = max(V[F[t, 0], a], V[F[t, 1], a], V[F[t, 2], a])
        stack[0] = 0
        top = 1
        while top > 0:
            top -= 1
            node = stack[top]
            overlap = True
            for a in range(3):
                if boxes[node, 0, a] > hi[a] or boxes[node, 1, a] < lo[a]:
                    overlap = False
            if not overlap:
                continue
            child = nodes[node, 0]
            if child >= 0:
                stack[top] = child
                stack[top + 1] = child + 1
                top += 2
                continue
            for e in range(nodes[node, 1], nodes[node, 1] + nodes[node, 2]):
                u = order[e]
                if u > t and _triangles_intersect(V, F, t, u):
                    return t, u
    return -1, -1


# ---------------------------------------------------------------------------------------------
# Marching tetrahedra on the Kuhn (Freudenthal) subdivision of a grid, for workspace generation.

# Corner codes (bit 0: +x, bit 1: +y, bit 2: +z) of the six tetrahedra 000 -> e_a -> e_a + e_b -> 111
# that share the cube's main diagonal; every cube is cut the same way, so neighbouring cubes cut
# their common face along the same diagonal and the surface has no cracks.
_KUHN = np.array([[0, 1, 3, 7], [0, 1, 5, 7], [0, 2, 3, 7], [0, 2, 6, 7], [0, 4, 5, 7], [0, 4, 6, 7]])


@njit(cache=True)
def marching_tetrahedra(field: np.ndarray, level: float) -> tuple[np.ndarray, np.ndarray]:
    """Triangles of the level set {field = level} of a grid field, as grid edges.

    ``field`` (nx, ny, nz) must differ from ``level`` at every node and be below it on the
    border, so the surface is a closed 2-manifold separating the nodes above the level
    (inside) from the others.

    Returns:
        edges (T, 3, 2) int64: for each triangle corner, the flat indices (inside node, outside
        node) of the grid edge it lies on; outward (T, 3): for each triangle, a vector from the
        centroid of its tetrahedron's inside nodes to that of its outside nodes, in grid units,
        to orient the triangle outwards.
    """
    nx, ny, nz = field.shape
    cap = 0
    for i in range(nx - 1):
        for j in range(ny - 1):
            for kk in range(nz - 1):
                above = 0
                for b in range(8):
                    if field[i + (b & 1), j + ((b >> 1) & 1), kk + ((b >> 2) & 1)] > level:
                        above += 1
                if 0 < above < 8:
                    cap += 12
    edges = np.empty((cap, 3, 2), dtype=np.int64)
    outward = np.empty((cap, 3))
    ids = np.empty(4, dtype=np.int64)
    pos = np.empty((4, 3))
    inside = np.empty(4, dtype=np.bool_)
    ins = np.empty(4, dtype=np.int64)
    outs = np.empty(4, dtype=np.int64)
    n = 0
    for i in range(nx - 1):
        for j in range(ny - 1):
            for kk in range(nz - 1):
                above = 0
                for b in range(8):
                    if field[i + (b & 1), j + ((b >> 1) & 1), kk + ((b >> 2) & 1)] > level:
                        above += 1
                if above == 0 or above == 8:
                    continue
                for tet in range(6):
                    ni = 0
                    no = 0
                    for m in range(4):
                        b = _KUHN[tet, m]
                        x, y, z = i + (b & 1), j + ((b >> 1) & 1), kk + ((b >> 2) & 1)
                        ids[m] = (x * ny + y) * nz + z
                        pos[m, 0], pos[m, 1], pos[m, 2] = x, y, z
                        inside[m] = field[x, y, z] > level
                        if inside[m]:
                            ins[ni] = m
                            ni += 1
                        else:
                            outs[no] = m
                            no += 1
                    if ni == 0 or no == 0:
                        continue
                    d = np.zeros(3)
                    for m in range(ni):
                        d -= pos[ins[m]] / ni
                    for m in range(no):
                        d += pos[outs[m]] / no
                    if ni == 1 or no == 1:
                        lone = ins[0] if ni == 1 else outs[0]
                        others = outs if ni == 1 else ins
                        for c in range(3):
                            a, b2 = (lone, others[c]) if ni == 1 else (others[c], lone)
                            edges[n, c, 0] = ids[a]
                            edges[n, c, 1] = ids[b2]
                        outward[n] = d
                        n += 1
                    else:
                        i0, i1, o0, o1 = ins[0], ins[1], outs[0], outs[1]
                        quad = ((i0, o0), (i0, o1), (i1, o1), (i1, o0))
                        for tri in ((0, 1, 2), (0, 2, 3)):
                            for c in range(3):
                                edges[n, c, 0] = ids[quad[tri[c]][0]]
                                edges[n, c, 1] = ids[quad[tri[c]][1]]
                            outward[n] = d
                            n += 1
    return edges[:n].copy(), outward[:n].copy()
