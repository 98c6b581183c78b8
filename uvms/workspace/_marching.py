"""Marching tetrahedra: the triangulated level set of a sampled scalar field (W_s generation)."""

from __future__ import annotations

import numpy as np

from uvms._numba_cache import njit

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
