"""The kernels' small dense linear algebra (``uvms.linalg``) against numpy's BLAS and LAPACK."""

from __future__ import annotations

import numpy as np
import pytest

from uvms import linalg


@pytest.mark.parametrize("shape", [(3, 3, 3), (6, 12, 6), (12, 6, 1), (2, 5, 4)])
def test_the_products_are_numpys(shape):
    m, k, p = shape
    rng = np.random.default_rng(m * k * p)
    A, B, C = rng.normal(size=(m, k)), rng.normal(size=(k, p)), rng.normal(size=(m, p))
    x, y = rng.normal(size=k), rng.normal(size=m)
    tol = dict(rtol=0, atol=1e-14 * k)
    np.testing.assert_allclose(linalg.mm(A, B), A @ B, **tol)
    np.testing.assert_allclose(linalg.mm(A.T, C), A.T @ C, **tol)
    np.testing.assert_allclose(linalg.mm(A, np.ascontiguousarray(B.T).T), A @ B, **tol)
    np.testing.assert_allclose(linalg.mv(A, x), A @ x, **tol)
    np.testing.assert_allclose(linalg.mv(A.T, y), A.T @ y, **tol)
    assert linalg.dot(x, x) == pytest.approx(x @ x, rel=1e-14)
    # transposes and strided views (the kernels pass blocks of larger arrays)
    G, v = rng.normal(size=(8, 8)), rng.normal(size=8)
    np.testing.assert_allclose(linalg.mv(G[1:4, 2:5], v[0:3]), G[1:4, 2:5] @ v[0:3], **tol)
    np.testing.assert_allclose(linalg.mm(G[0:3, 0:3].T, G[4:7, 1:4]), G[0:3, 0:3].T @ G[4:7, 1:4], **tol)


def test_the_cholesky_factor_and_solves_are_lapacks():
    rng = np.random.default_rng(3)
    for n in (1, 6, 12):
        for _ in range(50):
            C = rng.normal(size=(n, n + 2))
            A = C @ C.T + 1e-3 * np.eye(n)
            L = np.full((n, n), 7.0)
            assert linalg.cholesky(A, 0.0, L)
            np.testing.assert_allclose(np.tril(L), np.linalg.cholesky(A), rtol=0, atol=1e-12 * np.abs(A).max())
            B = rng.normal(size=(n, 9))
            X = np.empty_like(B)
            linalg.cholesky_solve_many(L, B, X)
            np.testing.assert_allclose(A @ X, B, rtol=0, atol=1e-9 * np.abs(B).max() * np.linalg.cond(A))
            # one column at a time: the same arithmetic, so the same bits
            for c in range(B.shape[1]):
                x = np.empty(n)
                linalg.cholesky_solve(L, np.ascontiguousarray(B[:, c]), np.empty(n), x)
                assert np.array_equal(x, X[:, c])
            lam = np.linalg.eigvalsh(A)[0]
            assert not linalg.cholesky(A, lam * (1 + 1e-9), np.empty((n, n)))
    indefinite = np.diag([1.0, -1.0, 2.0])
    assert not linalg.cholesky(indefinite, 0.0, np.empty((3, 3)))
    assert not linalg.cholesky(np.full((2, 2), np.nan), 0.0, np.empty((2, 2)))
