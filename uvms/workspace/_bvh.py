"""A bounding-volume hierarchy over a triangle mesh and the unsigned distance of points to it.

Mesh: vertices ``V`` (nv, 3) float64, faces ``F`` (nf, 3) int64, metres.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from uvms import linalg


@njit(cache=True)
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


@njit(cache=True)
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
        linalg.put(p, 0, P[n])
        out[n] = np.sqrt(_nearest_dist2(V, F, boxes, nodes, order, p))
    return out
