"""Exact geometric predicates for the W_s kernels: orientation in the yz plane and in 3D.

Shewchuk's adaptive scheme: a floating-point filter with his static error bounds, then an exact
expansion sum of the monomials when the filter cannot decide. Ties are broken by simulation of
simplicity (a ray's origin moved by (0, eps, eps^2)), so a ray through an edge or a vertex meets
exactly one of the triangles around it. Vertices ``V`` (nv, 3) float64, metres.
"""

from __future__ import annotations

import numpy as np

from uvms._numba_cache import njit

_EPS = 2.0**-53
# Shewchuk's static error bounds (Adaptive Precision Floating-Point Arithmetic, 1997).
_CCW_ERRBOUND = (3.0 + 16.0 * _EPS) * _EPS
_O3D_ERRBOUND = (7.0 + 56.0 * _EPS) * _EPS
_SPLITTER = 134217729.0  # 2^27 + 1, Dekker's split of a double into two 26-bit halves

# The 24 terms of det[[a, 1], [b, 1], [c, 1], [p, 1]]: (row of the 1, coordinate of each other
# row, sign), used by the exact orient3d fallback.
_PERMS = np.array([[0, 1, 2, 1], [0, 2, 1, -1], [1, 0, 2, -1], [1, 2, 0, 1], [2, 0, 1, 1], [2, 1, 0, -1]])


@njit(cache=True, no_cpython_wrapper=True)
def _two_sum(a: float, b: float) -> tuple[float, float]:
    x = a + b
    bv = x - a
    av = x - bv
    return x, (a - av) + (b - bv)


@njit(cache=True, no_cpython_wrapper=True)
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


@njit(cache=True, no_cpython_wrapper=True)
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


@njit(cache=True, no_cpython_wrapper=True)
def _orient2d_exact(ay: float, az: float, by: float, bz: float, py: float, pz: float) -> int:
    # (a - p) x (b - p) = ay bz - ay pz - py bz - az by + az py + pz by: six exact products.
    t = np.empty(12)
    t[0], t[1] = _two_prod(ay, bz)
    t[2], t[3] = _two_prod(-ay, pz)
    t[4], t[5] = _two_prod(-py, bz)
    t[6], t[7] = _two_prod(-az, by)
    t[8], t[9] = _two_prod(az, py)
    t[10], t[11] = _two_prod(pz, by)
    return _expansion_sign(t, t.shape[0])  # all 12 (a literal would compile _expansion_sign for it)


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


@njit(cache=True, no_cpython_wrapper=True)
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
    # all 96 terms (n itself: numba types its first value, a literal 0, and compiled a call for that too)
    return _expansion_sign(t, t.shape[0])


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
