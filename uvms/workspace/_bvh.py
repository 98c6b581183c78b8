"""A bounding-volume hierarchy over a triangle mesh and the unsigned distance of points to it.

Mesh: vertices ``V`` (nv, 3) float64, faces ``F`` (nf, 3) int64, metres.
"""

from __future__ import annotations

import numpy as np

from uvms import linalg
from uvms._numba_cache import njit


@njit(cache=True, no_cpython_wrapper=True)
def triangle_bounds(V: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Axis-aligned bounding box of every triangle: (lower, upper) corners, (nf, 3) each [m]."""
    nf = F.shape[0]
    tlo = np.empty((nf, 3))
    thi = np.empty((nf, 3))
    for t in range(nf):
        for a in range(3):
            v0, v1, v2 = V[F[t, 0], a], V[F[t, 1], a], V[F[t, 2], a]
            tlo[t, a] = min(v0, v1, v2)
            thi[t, a] = max(v0, v1, v2)
    return tlo, thi


@njit(cache=True)
def build_bvh(V: np.ndarray, F: np.ndarray, leaf_size: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Median-split BVH over the triangles.

    Returns:
        boxes (nodes, 2, 3): lower and upper corner of each node;
        nodes (nodes, 3) int64: [first child or -1 for a leaf, start, count] into ``order``;
        order (nf,) int64: triangle indices, grouped by leaf.
    """
    nf = F.shape[0]
    tlo, thi = triangle_bounds(V, F)
    cent = np.empty((nf, 3))
    for t in range(nf):
        for a in range(3):
            cent[t, a] = (V[F[t, 0], a] + V[F[t, 1], a] + V[F[t, 2], a]) / 3.0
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
        linalg.put(order, start, seg)
        mid = (start + end) // 2
        nodes[node] = (count, start, end - start)
        stack[top] = (count, start, mid)
        stack[top + 1] = (count + 1, mid, end)
        top += 2
        count += 2
    return boxes[:count].copy(), nodes[:count].copy(), order


@njit(cache=True, inline="always")
def _point_triangle_dist2(p0: float, p1: float, p2: float, V: np.ndarray, F: np.ndarray, t: int) -> float:
    """Squared distance from p = (p0, p1, p2) to triangle t of (V, F) (Ericson, Real-Time Collision Detection, 5.1.5).

    In scalars: with 3-vectors, each difference was an array and each dot product a BLAS call,
    about 10 us per distance 0.3 m inside the thesis' W_s (2.7 us now). The arithmetic is the vectors' in the same
    order (a dot product of three sums its products left to right), so the distances are the
    same to the bit (the tests compare them).
    """
    ia, ib, ic = F[t, 0], F[t, 1], F[t, 2]
    a0, a1, a2 = V[ia, 0], V[ia, 1], V[ia, 2]
    b0, b1, b2 = V[ib, 0], V[ib, 1], V[ib, 2]
    c0, c1, c2 = V[ic, 0], V[ic, 1], V[ic, 2]
    ab0, ab1, ab2 = b0 - a0, b1 - a1, b2 - a2
    ac0, ac1, ac2 = c0 - a0, c1 - a1, c2 - a2
    ap0, ap1, ap2 = p0 - a0, p1 - a1, p2 - a2
    d1 = ab0 * ap0 + ab1 * ap1 + ab2 * ap2
    d2 = ac0 * ap0 + ac1 * ap1 + ac2 * ap2
    if d1 <= 0.0 and d2 <= 0.0:
        q0, q1, q2 = a0, a1, a2
    else:
        bp0, bp1, bp2 = p0 - b0, p1 - b1, p2 - b2
        d3 = ab0 * bp0 + ab1 * bp1 + ab2 * bp2
        d4 = ac0 * bp0 + ac1 * bp1 + ac2 * bp2
        cp0, cp1, cp2 = p0 - c0, p1 - c1, p2 - c2
        d5 = ab0 * cp0 + ab1 * cp1 + ab2 * cp2
        d6 = ac0 * cp0 + ac1 * cp1 + ac2 * cp2
        vc = d1 * d4 - d3 * d2
        vb = d5 * d2 - d1 * d6
        va = d3 * d6 - d5 * d4
        if d3 >= 0.0 and d4 <= d3:
            q0, q1, q2 = b0, b1, b2
        elif vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
            s = d1 / (d1 - d3)
            q0, q1, q2 = a0 + s * ab0, a1 + s * ab1, a2 + s * ab2
        elif d6 >= 0.0 and d5 <= d6:
            q0, q1, q2 = c0, c1, c2
        elif vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
            s = d2 / (d2 - d6)
            q0, q1, q2 = a0 + s * ac0, a1 + s * ac1, a2 + s * ac2
        elif va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
            s = (d4 - d3) / ((d4 - d3) + (d5 - d6))
            q0, q1, q2 = b0 + s * (c0 - b0), b1 + s * (c1 - b1), b2 + s * (c2 - b2)
        else:
            denom = 1.0 / (va + vb + vc)
            sb, sc = vb * denom, vc * denom
            q0, q1, q2 = a0 + ab0 * sb + ac0 * sc, a1 + ab1 * sb + ac1 * sc, a2 + ab2 * sb + ac2 * sc
    e0, e1, e2 = p0 - q0, p1 - q1, p2 - q2
    return e0 * e0 + e1 * e1 + e2 * e2


@njit(cache=True, inline="always")
def _box_dist2(boxes: np.ndarray, node: int, p0: float, p1: float, p2: float) -> float:
    """Squared distance from p to the box of a node (0 inside it): a lower bound of its triangles'."""
    s = 0.0
    for a in range(3):
        x = p0 if a == 0 else (p1 if a == 1 else p2)
        if x < boxes[node, 0, a]:
            s += (boxes[node, 0, a] - x) ** 2
        elif x > boxes[node, 1, a]:
            s += (x - boxes[node, 1, a]) ** 2
    return s


@njit(cache=True, no_cpython_wrapper=True)
def _nearest_dist2(
    V: np.ndarray, F: np.ndarray, boxes: np.ndarray, nodes: np.ndarray, order: np.ndarray, p: np.ndarray, r: float
) -> float:
    """The squared distance from p (3,) to the nearest triangle, or, for r < inf, to one closer than r.

    r = inf: the nearest. r < inf: the search leaves out what lies r or farther (a box whose
    distance is) and ends at the first triangle closer than r, returning its d^2; without one it
    returns the least d^2 it met (inf if none), whose root is r or more. So sqrt(d^2) < r exactly
    when the nearest triangle is closer than r (sqrt is monotone): the full search's answer to
    "closer than r?", at a fraction of its cost away from the mesh.
    """
    p0, p1, p2 = p[0], p[1], p[2]
    best = np.inf
    stack = np.empty(128, dtype=np.int64)
    stack[0] = 0
    top = 1
    while top > 0:
        top -= 1
        node = stack[top]
        box = _box_dist2(boxes, node, p0, p1, p2)
        if box >= best or np.sqrt(box) >= r:
            continue
        child = nodes[node, 0]
        if child < 0:
            for e in range(nodes[node, 1], nodes[node, 1] + nodes[node, 2]):
                d2 = _point_triangle_dist2(p0, p1, p2, V, F, order[e])
                if r < np.inf and np.sqrt(d2) < r:
                    return d2
                best = min(best, d2)
        else:
            # The nearer child is pushed last so it is searched first and tightens `best`.
            if _box_dist2(boxes, child, p0, p1, p2) < _box_dist2(boxes, child + 1, p0, p1, p2):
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
        linalg.put(p, 0, P[n])
        out[n] = np.sqrt(_nearest_dist2(V, F, boxes, nodes, order, p, np.inf))
    return out


@njit(cache=True)
def closer_than_many(
    P: np.ndarray, r: float, V: np.ndarray, F: np.ndarray, boxes: np.ndarray, nodes: np.ndarray, order: np.ndarray
) -> np.ndarray:
    """Whether each row of P (N, 3) is closer than r [m] to a triangle: ``unsigned_distance_many(P) < r``, faster."""
    out = np.empty(P.shape[0], dtype=np.bool_)
    p = np.empty(3)
    for n in range(P.shape[0]):
        linalg.put(p, 0, P[n])
        out[n] = np.sqrt(_nearest_dist2(V, F, boxes, nodes, order, p, r)) < r
    return out
