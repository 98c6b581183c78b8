"""Whether a triangle mesh intersects itself (a W_s surface must not), with the exact predicates.

Candidate pairs come from the BVH (:mod:`._bvh`); two triangles intersect when an edge of one
crosses the other, decided by exact orient3d signs.
"""

from __future__ import annotations

import numpy as np

from uvms._numba_cache import njit
from uvms.workspace._predicates import orient3d


@njit(cache=True, no_cpython_wrapper=True)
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


@njit(cache=True, no_cpython_wrapper=True)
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
