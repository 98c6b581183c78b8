"""Small dense linear algebra for the compiled kernels: products and the Cholesky factor, as loops.

numba compiles ``A @ x`` into a call to BLAS: about 120 ns for a 3x3 matrix times a vector and
170 ns for two 3x3 matrices, against about 20 ns for the loop (measured from numba on this 2-core
machine), and ``np.linalg.solve`` into LAPACK's LU with copies in and out (1.25 us for a 6x6
system of 12 right-hand sides). The loop's matrices are 3x3 to 6x12, so the kernels use these
instead, which also leaves numba's BLAS and LAPACK wrappers out of a first start's compilation.
Sums run over the inner index in order (no fused multiply-add).

The kernels copy an array into a slice of another with :func:`put` and :func:`put_block`, not
``out[a:b] = x``: numba checks a slice assignment's shapes and formats them into its error
message, and the string machinery that pulls in cost every process' first compile ~5 s (one such
assignment in a kernel: 6.3 s to compile it cold, 0.5 s as a loop; measured on this 2-core machine).

Shapes: A (m, k), x (k,), B (k, p); the products return a new array (:func:`mv_into`
writes into one it is given, for kernels that keep their scratch), the factor and the solves
write into the arrays they are given. Transposes are views (``A.T``): the same loops read them.
"""

from __future__ import annotations

import numpy as np

from uvms._numba_cache import njit


@njit(cache=True)
def put(out: np.ndarray, start: int, x: np.ndarray) -> None:
    """out[start:start + k] = x for a vector x (k,) and a vector out, in place.

    Kernels call it at offset 0 or a run-time offset, into C-contiguous vectors: numba compiles a
    kernel once more for each constant integer a kernel passes it and for each array layout (a
    few elements at another constant offset, or into a column, are written in a loop instead).
    """
    for i in range(x.shape[0]):
        out[start + i] = x[i]


@njit(cache=True, no_cpython_wrapper=True)
def put_block(out: np.ndarray, A: np.ndarray) -> None:
    """out[:m, :k] = A for a matrix A (m, k) and a matrix out, in place."""
    for i in range(A.shape[0]):
        for j in range(A.shape[1]):
            out[i, j] = A[i, j]


@njit(cache=True)
def mv(A: np.ndarray, x: np.ndarray) -> np.ndarray:
    """A x: (m, k) times (k,), (m,).

    :func:`mv_into`'s loop, not a call of it: through such a call, each argument type it is
    compiled for would compile mv_into once more (mv and mm calling their ``_into``
    forms, 7 argument types cold: 2.7-3.0 s, against 1.5-2.3 s as their own loops).
    """
    m, k = A.shape
    out = np.empty(m)
    for i in range(m):
        s = 0.0
        for j in range(k):
            s += A[i, j] * x[j]
        out[i] = s
    return out


@njit(cache=True, no_cpython_wrapper=True)
def mv_into(A: np.ndarray, x: np.ndarray, out: np.ndarray) -> None:
    """A x into ``out`` (m,) for A (m, k) and x (k,); out is not x."""
    m, k = A.shape
    for i in range(m):
        s = 0.0
        for j in range(k):
            s += A[i, j] * x[j]
        out[i] = s


@njit(cache=True)
def mm(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """A B: (m, k) times (k, p), (m, p)."""
    m, k = A.shape
    p = B.shape[1]
    out = np.empty((m, p))
    for i in range(m):
        for c in range(p):
            s = 0.0
            for j in range(k):
                s += A[i, j] * B[j, c]
            out[i, c] = s
    return out


@njit(cache=True)
def dot(a: np.ndarray, b: np.ndarray) -> float:
    """The dot product a . b of two vectors of one length."""
    s = 0.0
    for i in range(a.shape[0]):
        s += a[i] * b[i]
    return s


@njit(cache=True, forceinline=True)
def cholesky(A: np.ndarray, shift: float, L: np.ndarray) -> bool:
    """The lower Cholesky factor of A - shift I (A (n, n) symmetric, its lower triangle read) into L.

    Returns whether it exists (every pivot > 0): A - shift I is positive definite. L's strict
    upper triangle is not written; on False, L is partly written.
    """
    n = A.shape[0]
    for j in range(n):
        d = A[j, j] - shift
        for c in range(j):
            d -= L[j, c] * L[j, c]
        if not d > 0.0:
            return False
        d = np.sqrt(d)
        L[j, j] = d
        for i in range(j + 1, n):
            x = A[i, j]
            for c in range(j):
                x -= L[i, c] * L[j, c]
            L[i, j] = x / d
    return True


@njit(cache=True, forceinline=True)
def cholesky_solve(L: np.ndarray, b: np.ndarray, y: np.ndarray, out: np.ndarray) -> None:
    """Solve L L^T x = b into ``out`` (n,), L from :func:`cholesky`; y (n,) is scratch."""
    n = L.shape[0]
    for i in range(n):
        t = b[i]
        for k in range(i):
            t -= L[i, k] * y[k]
        y[i] = t / L[i, i]
    for i in range(n - 1, -1, -1):
        t = y[i]
        for k in range(i + 1, n):
            t -= L[k, i] * out[k]
        out[i] = t / L[i, i]


@njit(cache=True)
def cholesky_solve_many(L: np.ndarray, B: np.ndarray, out: np.ndarray) -> None:
    """Solve L L^T X = B into ``out`` (n, p) for every column of B (n, p), L from :func:`cholesky`.

    Each column's arithmetic is :func:`cholesky_solve`'s; the loops run along the rows, over all
    columns at once.
    """
    n, p = B.shape
    for i in range(n):
        for c in range(p):
            out[i, c] = B[i, c]
        for k in range(i):
            for c in range(p):
                out[i, c] -= L[i, k] * out[k, c]
        for c in range(p):
            out[i, c] /= L[i, i]
    for i in range(n - 1, -1, -1):
        for k in range(i + 1, n):
            for c in range(p):
                out[i, c] -= L[k, i] * out[k, c]
        for c in range(p):
            out[i, c] /= L[i, i]
