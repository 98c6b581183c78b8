"""Compiled chain kinematics: g_bi, J_i0 and J_i0_dot (eqs. 2.33-2.50), and batched g_be for W_s.

Pinocchio gives these too (``uvms.kinematics.pinocchio``), but reading its ``Data`` from Python
costs ~3 us per element, and the hydrodynamic sums need all n + 1 bodies every call. These numba
functions compute the same quantities in one pass without leaving compiled code; the per-step
kernels (``uvms.dynamics.bodies``, the loop's end-effector poses) and the workspace generation
(:func:`forward_kinematics` over N joint samples) use them, and the pinocchio model is built from
the same chain rows. The tests compare them with pinocchio's on a separate ``Data``, with the
thesis' sums and with finite differences.

The chain is a table of rows "fixed transform, joint axis, fixed transform" (``CHAIN_COLUMNS``),
which holds both a DH table (:func:`chain_from_dh`, the thesis' A_i) and a URDF serial chain
(``uvms.urdf``). Conventions: body index 0 is the vehicle (frame F_b), bodies 1..n the links
(frames F_1..F_n; for a DH table those of A_i = Rot_z(q_i) Trans_z(d_i) Trans_x(a_i) Rot_x(alpha_i));
n = chain.shape[0]. A twist is [v; omega] (linear first), a body twist is expressed in the moving
frame. ``J[i]`` is J_i0 of eq. 2.48, shape (6, 6 + n), mapping zeta = [nu; q_dot] to the body twist
V_0i of F_i. Every size is read from the arrays passed in, so one compiled kernel serves any n.
"""

from __future__ import annotations

import numpy as np

from uvms import linalg
from uvms._numba_cache import njit
from uvms.geometry.quaternion import rotation
from uvms.geometry.se3 import motion_cross


@njit(cache=True)
def link(a: float, d: float, alpha: float, q: float, A: np.ndarray, t: np.ndarray) -> None:
    """The DH transform A_i = Rot_z(q) Trans_z(d) Trans_x(a) Rot_x(alpha) as (R, p) into A (3, 3), t (3,).

    A = Rot_z(q) Rot_x(alpha) and t = Rot_z(q) [a, 0, d] (2.2, Appendix B.1) [m, rad].
    """
    c = np.cos(q)
    s = np.sin(q)
    ca = np.cos(alpha)
    sa = np.sin(alpha)
    A[0, 0] = c
    A[0, 1] = -s * ca
    A[0, 2] = s * sa
    A[1, 0] = s
    A[1, 1] = c * ca
    A[1, 2] = -c * sa
    A[2, 0] = 0.0
    A[2, 1] = sa
    A[2, 2] = ca
    t[0] = a * c
    t[1] = a * s
    t[2] = d


def dh_transform(a: float, d: float, alpha: float, q: float) -> np.ndarray:
    """A_i = Rot_z(q) Trans_z(d) Trans_x(a) Rot_x(alpha) as a 4x4 homogeneous matrix (see :func:`link`)."""
    g = np.eye(4)
    A, t = np.empty((3, 3)), np.empty(3)
    link(float(a), float(d), float(alpha), float(q), A, t)
    g[0:3, 0:3] = A
    g[0:3, 3] = t
    return g


# The chain the per-step kernels walk: one row per joint i (1..n),
#     g_{i-1,i}(q_i) = T_pre,i Rot(a_i, q_i) T_post,i,
# T_pre and T_post fixed (R row-major, then p), a_i the unit joint axis in the joint frame. A DH row is
# T_pre = I, a = e_z, T_post = Trans_z(d) Trans_x(a) Rot_x(alpha) (:func:`chain_from_dh`); a URDF joint is
# T_pre = its <origin> seen from the previous body's frame, a = its <axis>, T_post the fixed joints from
# its child link to the link that carries the body's parameters (``uvms.urdf``). Both keep the body
# frames where their files put them, so no body parameter is re-expressed.
# A row made from a DH table also keeps [1, a, d, alpha] in its last four columns (0 otherwise):
# :func:`poses` then computes A_i in closed form by :func:`link`, as before the chain was general,
# so a DH model's runs stay the same to the last bit.
PRE_R, PRE_P, AXIS, POST_R, POST_P, DH_ROW = 0, 9, 12, 15, 24, 27  # first column of each part of a row
CHAIN_COLUMNS = 31


def chain_row(pre: np.ndarray, axis: np.ndarray, post: np.ndarray) -> np.ndarray:
    """One chain row from T_pre (4, 4), the joint axis (3,) (normalised here) and T_post (4, 4)."""
    a = np.asarray(axis, dtype=float)
    return np.concatenate(
        [pre[0:3, 0:3].ravel(), pre[0:3, 3], a / np.linalg.norm(a), post[0:3, 0:3].ravel(), post[0:3, 3], np.zeros(4)]
    )


def row_parts(row: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Inverse of :func:`chain_row`: (T_pre (4, 4), axis (3,), T_post (4, 4))."""
    pre, post = np.eye(4), np.eye(4)
    pre[0:3, 0:3] = row[PRE_R:PRE_P].reshape(3, 3)
    pre[0:3, 3] = row[PRE_P:AXIS]
    post[0:3, 0:3] = row[POST_R:POST_P].reshape(3, 3)
    post[0:3, 3] = row[POST_P:DH_ROW]
    return pre, row[AXIS:POST_R].copy(), post


def chain_from_dh(dh: np.ndarray) -> np.ndarray:
    """The chain rows (n, 31) of a DH table (n, 3), rows [a_i, d_i, alpha_i] [m, m, rad]."""
    dh = np.asarray(dh, dtype=float)
    z = np.array([0.0, 0.0, 1.0])
    rows = np.array([chain_row(np.eye(4), z, dh_transform(a, d, alpha, 0.0)) for a, d, alpha in dh])
    rows = rows.reshape(len(dh), CHAIN_COLUMNS)
    rows[:, DH_ROW] = 1.0
    rows[:, DH_ROW + 1 :] = dh
    return rows


@njit(cache=True, no_cpython_wrapper=True)
def _axis_rotation(row: np.ndarray, q: float, out: np.ndarray) -> None:
    """Rot(a, q) = cos q I + sin q a^ + (1 - cos q) a a^T (Rodrigues) for the unit axis a of ``row``."""
    c = np.cos(q)
    s = np.sin(q)
    v = 1.0 - c
    x = row[AXIS]
    y = row[AXIS + 1]
    z = row[AXIS + 2]
    out[0, 0] = c + v * x * x
    out[0, 1] = v * x * y - s * z
    out[0, 2] = v * x * z + s * y
    out[1, 0] = v * x * y + s * z
    out[1, 1] = c + v * y * y
    out[1, 2] = v * y * z - s * x
    out[2, 0] = v * x * z - s * y
    out[2, 1] = v * y * z + s * x
    out[2, 2] = c + v * z * z


@njit(cache=True)
def poses(chain: np.ndarray, q: np.ndarray, R_b: np.ndarray, p_b: np.ndarray, axes: np.ndarray) -> None:
    """Poses g_bi = (R_b[i], p_b[i]) of every body frame F_i in F_b, and the joint axes in F_b.

    Args:
        chain: chain rows (n, 31), see ``CHAIN_COLUMNS``.
        q: joint angles, shape (n,) [rad].
        R_b: output rotations R_bi, shape (n + 1, 3, 3); R_b[0] = I.
        p_b: output positions p_bi in F_b [m], shape (n + 1, 3); p_b[0] = 0.
        axes: output, shape (n, 6): joint i's axis as [a point on it (3) [m], its unit direction (3)] in F_b.
    """
    R_b[0, :, :] = 0.0
    R_b[0, 0, 0] = 1.0
    R_b[0, 1, 1] = 1.0
    R_b[0, 2, 2] = 1.0
    p_b[0, :] = 0.0
    G = np.empty((3, 3))
    Rq = np.empty((3, 3))
    J = np.empty((3, 3))
    t = np.empty(3)
    for i in range(chain.shape[0]):
        row = chain[i]
        if row[DH_ROW] == 1.0:
            # A_i in closed form: joint i turns F_{i-1} about its z axis through its origin
            link(row[DH_ROW + 1], row[DH_ROW + 2], row[DH_ROW + 3], q[i], J, t)
            for r in range(3):
                axes[i, r] = p_b[i, r]
                axes[i, 3 + r] = R_b[i, r, 2]
                p_b[i + 1, r] = p_b[i, r] + R_b[i, r, 0] * t[0] + R_b[i, r, 1] * t[1] + R_b[i, r, 2] * t[2]
                for k in range(3):
                    R_b[i + 1, r, k] = R_b[i, r, 0] * J[0, k] + R_b[i, r, 1] * J[1, k] + R_b[i, r, 2] * J[2, k]
            continue
        # the joint frame G = g_b,i-1 T_pre: its origin lies on the axis, which it turns about a
        for r in range(3):
            axes[i, r] = p_b[i, r]
            for k in range(3):
                axes[i, r] += R_b[i, r, k] * row[PRE_P + k]
                G[r, k] = (
                    R_b[i, r, 0] * row[PRE_R + k]
                    + R_b[i, r, 1] * row[PRE_R + 3 + k]
                    + R_b[i, r, 2] * row[PRE_R + 6 + k]
                )
        for r in range(3):
            axes[i, 3 + r] = G[r, 0] * row[AXIS] + G[r, 1] * row[AXIS + 1] + G[r, 2] * row[AXIS + 2]
        # g_b,i = G Rot(a, q_i) T_post
        _axis_rotation(row, q[i], Rq)
        for r in range(3):
            for k in range(3):
                J[r, k] = G[r, 0] * Rq[0, k] + G[r, 1] * Rq[1, k] + G[r, 2] * Rq[2, k]
        for r in range(3):
            p_b[i + 1, r] = axes[i, r]
            for k in range(3):
                p_b[i + 1, r] += J[r, k] * row[POST_P + k]
                R_b[i + 1, r, k] = (
                    J[r, 0] * row[POST_R + k] + J[r, 1] * row[POST_R + 3 + k] + J[r, 2] * row[POST_R + 6 + k]
                )


@njit(cache=True)
def _poses_many(chain: np.ndarray, Q: np.ndarray, R: np.ndarray, p: np.ndarray) -> None:
    """:func:`poses` for each row of Q (N, n) into R (N, n + 1, 3, 3) and p (N, n + 1, 3)."""
    axes = np.empty((chain.shape[0], 6))
    for k in range(Q.shape[0]):
        poses(chain, Q[k], R[k], p[k], axes)


def forward_kinematics(chain: np.ndarray, q: np.ndarray, all_frames: bool = False) -> np.ndarray:
    """Batched forward kinematics g_be = g_01(q_1) ... g_n-1,n(q_n) for N joint vectors (the W_s samples).

    Args:
        chain: chain rows (n, 31) (a DH table through :func:`chain_from_dh`).
        q: joint angles (N, n) [rad].
        all_frames: also return F_b and the intermediate frames.

    Returns:
        (N, 4, 4) poses of F_e in F_b, or with ``all_frames`` (N, n + 1, 4, 4): F_b (identity),
        F_1, ..., F_n in F_b.
    """
    chain = np.ascontiguousarray(chain, dtype=np.float64)
    q = np.ascontiguousarray(q, dtype=np.float64)
    N, n = q.shape
    R, p = np.empty((N, n + 1, 3, 3)), np.empty((N, n + 1, 3))
    _poses_many(chain, q, R, p)
    chosen = slice(None) if all_frames else slice(n, n + 1)
    frames = np.zeros((N, n + 1 if all_frames else 1, 4, 4))
    frames[:, :, :3, :3] = R[:, chosen]
    frames[:, :, :3, 3] = p[:, chosen]
    frames[:, :, 3, 3] = 1.0
    return frames if all_frames else frames[:, 0]


@njit(cache=True)
def body_jacobians(R_b: np.ndarray, p_b: np.ndarray, axes: np.ndarray, J: np.ndarray) -> None:
    """Body Jacobians J_i0 of eq. 2.48 for all n + 1 bodies, shape (n + 1, 6, 6 + n) (:func:`body_jacobian`)."""
    for i in range(J.shape[0]):
        body_jacobian(R_b, p_b, axes, i, J[i])


@njit(cache=True, no_cpython_wrapper=True, forceinline=True)
def body_jacobian(R_b: np.ndarray, p_b: np.ndarray, axes: np.ndarray, i: int, J: np.ndarray) -> None:
    """The body Jacobian J_i0 of eq. 2.48 of body i (0 = the vehicle, n = the end effector) into J (6, 6 + n).

    Columns 0..5 are Ad_{g_bi}^{-1} (eq. 2.15); column 6 + k - 1 (joint k <= i) is the unit
    twist of a rotation about joint k's axis expressed in F_i, which equals the column
    Ad_{g_bi}^{-1} X_k of eq. 2.45 with X_k from eq. 2.37: [R_bi^T (z x (p_bi - o)); R_bi^T z]
    with z, o the axis' direction and a point on it in F_b (``axes`` of :func:`poses`; for a DH
    chain z_{k-1} and the origin of F_{k-1}); the columns of joints k > i are zero.
    """
    J[:, :] = 0.0
    # Ad_{g_bi}^{-1} = [[R^T, -R^T p^], [0, R^T]]
    for r in range(3):
        for k in range(3):
            J[r, k] = R_b[i, k, r]
            J[3 + r, 3 + k] = R_b[i, k, r]
    px = p_b[i, 0]
    py = p_b[i, 1]
    pz = p_b[i, 2]
    for r in range(3):
        # row r of -R^T p^ : -(R^T)[r, :] @ p^
        c0 = R_b[i, 0, r]
        c1 = R_b[i, 1, r]
        c2 = R_b[i, 2, r]
        J[r, 3] = -(c1 * pz - c2 * py)
        J[r, 4] = -(-c0 * pz + c2 * px)
        J[r, 5] = -(c0 * py - c1 * px)
    for k in range(1, i + 1):
        zx = axes[k - 1, 3]
        zy = axes[k - 1, 4]
        zz = axes[k - 1, 5]
        dx = px - axes[k - 1, 0]
        dy = py - axes[k - 1, 1]
        dz = pz - axes[k - 1, 2]
        vx = zy * dz - zz * dy
        vy = zz * dx - zx * dz
        vz = zx * dy - zy * dx
        col = 5 + k
        for r in range(3):
            J[r, col] = R_b[i, 0, r] * vx + R_b[i, 1, r] * vy + R_b[i, 2, r] * vz
            J[3 + r, col] = R_b[i, 0, r] * zx + R_b[i, 1, r] * zy + R_b[i, 2, r] * zz


@njit(cache=True)
def jacobians(chain: np.ndarray, q: np.ndarray, J: np.ndarray) -> None:
    """The body Jacobians J_i0 of all bodies at the joints q (n,) into J (n + 1, 6, 6 + n) (:func:`body_jacobians`)."""
    n = chain.shape[0]
    R_b = np.empty((n + 1, 3, 3))
    p_b = np.empty((n + 1, 3))
    axes = np.empty((n, 6))
    poses(chain, q, R_b, p_b, axes)
    body_jacobians(R_b, p_b, axes, J)


@njit(cache=True)
def jacobian_derivatives(J: np.ndarray, qd: np.ndarray, Jd: np.ndarray) -> None:
    """Time derivatives d/dt J_i0 for all bodies along the joint rates q_dot, shape (n + 1, 6, 6 + n).

    J_i0 depends on q only. Differentiating Ad_{g_ki}^{-1} gives -ad(V_ki) Ad_{g_ki}^{-1}, so
    column k of J_i0_dot is col_k x W_k with W_k = sum_{j > k, j <= i} q_dot_j col_j (the
    velocity of F_i relative to the frame that carries joint k's axis); the six vehicle columns
    use W = sum_{j <= i} q_dot_j col_j. This is the J^B_gi of eqs. 2.83 and 2.101.
    """
    Jd[:, :, :] = 0.0
    W = np.empty(6)
    col = np.empty(6)
    out = np.empty(6)
    for i in range(1, J.shape[0]):
        W[:] = 0.0
        # walk the columns from the last joint of this body backwards, accumulating W_k
        for c in range(5 + i, -1, -1):
            for r in range(6):
                col[r] = J[i, r, c]
            motion_cross(col, W, out)
            for r in range(6):
                Jd[i, r, c] = out[r]
            if c >= 6:
                for r in range(6):
                    W[r] += qd[c - 6] * col[r]


@njit(cache=True)
def ee_poses(chain: np.ndarray, xi: np.ndarray, g_be: np.ndarray, g_0e: np.ndarray) -> None:
    """The end effector pose in F_b (g_be) and in F_0 (g_0e = g_0b g_be) at xi (7 + n,), both (4, 4).

    ``chain``: the chain rows (n, 31).
    """
    n = chain.shape[0]
    R_b = np.empty((n + 1, 3, 3))
    p_b = np.empty((n + 1, 3))
    axes = np.empty((n, 6))
    poses(chain, xi[7:], R_b, p_b, axes)
    R_0b = np.empty((3, 3))
    rotation(xi[3:7], R_0b)
    g_be[:, :] = 0.0
    g_0e[:, :] = 0.0
    g_be[3, 3] = 1.0
    g_0e[3, 3] = 1.0
    linalg.put_block(g_be, R_b[n])
    linalg.put_block(g_0e, linalg.mm(R_0b, R_b[n]))
    p_0e = linalg.mv(R_0b, p_b[n])
    for r in range(3):  # not linalg.put into a column (its docstring)
        g_be[r, 3] = p_b[n, r]
        g_0e[r, 3] = xi[r] + p_0e[r]
