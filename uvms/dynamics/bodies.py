"""The per-body sums of eqs. 2.87-2.122 in one compiled pass.

For every body i = b, 1..n this projects onto the generalised forces, with J = J_i0:
- optionally the rigid body (eqs. 2.84-2.88): M_RB = sum J^T M_RB,i J and the bias
  J^T (M_RB,i J_dot zeta + V_i x* M_RB,i V_i); the public dynamics take these from pinocchio,
  the integrator from here so that a whole step stays in compiled code (the tests hold the two
  equal);
- added mass (eqs. 2.100-2.101): M_A = sum J^T M_A,i J and the bias
  J^T (M_A,i (J a_c + J_dot zeta_r) + C_A,i(V_r,i) V_r,i), where a_c = zeta_r_dot - zeta_dot is the
  current's contribution (eq. 2.55', see ``uvms.dynamics.current``);
- damping (eq. 2.122): J^T Ad^-T D_i(V_ci,r) V_ci,r at CG;
- restoring forces (eq. 2.114, sign and g corrected, see ``uvms.dynamics.restoring``);
- in water that accelerates, the Froude-Krylov force rho nabla_i a_f at CB (``uvms.dynamics.current``).

The current enters as a *flow* (3, 3) [v_c, c_dot, a_f] in F_0 (``uvms.dynamics.current.flow``);
with c_dot = a_f = 0 (a constant current) those terms are skipped, not added as zeros.

Array layout shared with ``uvms.model.Model``, n the arm's joints: ``dh`` the chain rows (n, 31)
of ``uvms.kinematics.dh`` (``Model.chain``); ``body`` (n + 1, 20) rows [mass, volume, r_cg (3),
r_cb (3), d_lin (6), d_quad (6)], whose column ranges are named below (``MASS`` ...
``DAMPING_QUADRATIC``); ``MA`` (n + 1, 6, 6) added mass and ``MRB`` (n + 1, 6, 6) rigid-body
inertia at each body frame origin; ``env`` [g, rho]. The kernels read n from ``dh``: one
compilation serves every arm.
"""

from __future__ import annotations

import numpy as np

from uvms import linalg
from uvms._numba_cache import njit
from uvms.dynamics import added_mass, damping, restoring
from uvms.geometry.quaternion import rotation
from uvms.geometry.se3 import motion_cross
from uvms.kinematics import dh as dh_chain

# Columns of a row of the packed ``body`` array (one row per body, vehicle first), SI units.
MASS = 0  # m_i [kg]
VOLUME = 1  # nabla_i [m^3]
R_CG = slice(2, 5)  # r_cg in F_i [m]
R_CB = slice(5, 8)  # r_cb in F_i [m]
DAMPING_LINEAR = slice(8, 14)  # -[X_u, ..., N_r] (eq. 2.117)
DAMPING_QUADRATIC = slice(14, 20)  # -[X_u|u|, ..., N_r|r|] (eq. 2.118)
DAMPING_QUADRATIC_ANGULAR = slice(17, 20)  # its moments K, M, N
BODY_COLUMNS = 20
VCB = 11  # the row of the 6-vectors of :func:`buffers` that :func:`_prepare` leaves R_0b^T v_c in


@njit(cache=True, no_cpython_wrapper=True, forceinline=True)
def _add_JtX(J: np.ndarray, x: np.ndarray, ncol: int, out: np.ndarray) -> None:
    """out[:ncol] += J[:, :ncol]^T x for one body's Jacobian J (6, 6 + n)."""
    for c in range(ncol):
        s = 0.0
        for r in range(6):
            s += J[r, c] * x[r]
        out[c] += s


@njit(cache=True, no_cpython_wrapper=True)
def _add_JtAB(J: np.ndarray, A: np.ndarray, B: np.ndarray, ncol: int, AB: np.ndarray, out: np.ndarray) -> None:
    """out[:ncol, :ncol] += J^T A B for a body Jacobian J (6, 6 + n), A (6, 6), B (6, 6 + n); AB is scratch."""
    for r in range(6):
        for c in range(ncol):
            s = 0.0
            for k in range(6):
                s += A[r, k] * B[k, c]
            AB[r, c] = s
    for a in range(ncol):
        for c in range(ncol):
            s = 0.0
            for k in range(6):
                s += J[k, a] * AB[k, c]
            out[a, c] += s


@njit(cache=True, no_cpython_wrapper=True)
def _add_JtAJ(J: np.ndarray, A: np.ndarray, ncol: int, AJ: np.ndarray, out: np.ndarray) -> None:
    """out[:ncol, :ncol] += J^T A J for a symmetric A (6, 6); AJ (6, 6 + n) is scratch."""
    for r in range(6):
        for c in range(ncol):
            s = 0.0
            for k in range(6):
                s += A[r, k] * J[k, c]
            AJ[r, c] = s
    for a in range(ncol):
        for c in range(a, ncol):
            s = 0.0
            for k in range(6):
                s += J[k, a] * AJ[k, c]
            out[a, c] += s
            if c != a:
                out[c, a] += s


@njit(cache=True, no_cpython_wrapper=True, forceinline=True)
def _matvec6(A: np.ndarray, x: np.ndarray, out: np.ndarray) -> None:
    for r in range(6):
        s = 0.0
        for k in range(6):
            s += A[r, k] * x[k]
        out[r] = s


@njit(cache=True, forceinline=True)
def _matvec_J(J: np.ndarray, x: np.ndarray, ncol: int, out: np.ndarray) -> None:
    for r in range(6):
        s = 0.0
        for c in range(ncol):
            s += J[r, c] * x[c]
        out[r] = s


@njit(cache=True)
def buffers(n_bodies: int, nv: int):
    """Scratch arrays for :func:`bias` and :func:`terms` with n_bodies = n + 1 bodies and nv = 6 + n.

    A caller that evaluates the dynamics many times per step (the integrator's stages) allocates
    them once and passes them to :func:`bias_into`: per-stage code then allocates nothing.
    Rows: R_0b (3, 3), R_b (n + 1, 3, 3), p_b (n + 1, 3), J and J_dot (n + 1, 6, nv), zeta_r (nv),
    a_c (nv), the joint axes (n, 6), thirteen 6-vectors (row VCB: R_0b^T v_c), AJ (6, nv), a 6x6 scratch, the composite
    inertia (6, 6) and the joints' twists X_k and C_k X_k (2, n, 6) of :func:`bias_into`.
    """
    return (
        np.empty((3, 3)), np.empty((n_bodies, 3, 3)), np.empty((n_bodies, 3)), np.empty((n_bodies, 6, nv)),
        np.empty((n_bodies, 6, nv)), np.empty(nv), np.empty(nv), np.empty((n_bodies - 1, 6)), np.empty((13, 6)),
        np.empty((6, nv)), np.empty((6, 6)), np.empty((6, 6)), np.empty((2, n_bodies - 1, 6)),
    )  # fmt: skip


@njit(cache=True, inline="always")
def _kinematics(dh, xi, zeta, flow, R_0b, R_b, p_b, J, zeta_r, a_c, axes, vcb):
    """Shared first half: vehicle rotation, chain, Jacobians, zeta_r, the current term a_c (eq. 2.55'), v_c in F_b."""
    rotation(xi[3:7], R_0b)
    dh_chain.poses(dh, xi[7:], R_b, p_b, axes)
    dh_chain.body_jacobians(R_b, p_b, axes, J)
    for k in range(zeta.shape[0]):
        zeta_r[k] = zeta[k]
        a_c[k] = 0.0
    _body_current(R_0b, flow[0], vcb)
    for r in range(3):
        zeta_r[r] -= vcb[r]
    w = zeta[3:6]
    a_c[0] = w[1] * vcb[2] - w[2] * vcb[1]
    a_c[1] = w[2] * vcb[0] - w[0] * vcb[2]
    a_c[2] = w[0] * vcb[1] - w[1] * vcb[0]
    if _changing(flow):
        cd = flow[1]
        for r in range(3):
            a_c[r] -= R_0b[0, r] * cd[0] + R_0b[1, r] * cd[1] + R_0b[2, r] * cd[2]


@njit(cache=True, no_cpython_wrapper=True, forceinline=True)
def _changing(flow: np.ndarray) -> bool:
    """Whether the water accelerates along the vehicle's path or by itself (rows c_dot, a_f of a flow)."""
    for r in range(1, 3):
        for c in range(3):
            if flow[r, c] != 0.0:
                return True
    return False


@njit(cache=True, no_cpython_wrapper=True, forceinline=True)
def _froude_krylov(R_0b, R_bi, row, env, a_f, F, out):
    """Froude-Krylov wrench rho nabla_i R_i0 a_f at CB on one body, at its origin, in F_i (see ``current``)."""
    lift = env[1] * row[VOLUME]
    out[:] = 0.0
    F[:] = 0.0
    for k in range(3):
        s = 0.0
        for c in range(3):
            s += R_0b[c, 0] * R_bi[0, k] * a_f[c] + R_0b[c, 1] * R_bi[1, k] * a_f[c] + R_0b[c, 2] * R_bi[2, k] * a_f[c]
        F[k] = lift * s
    damping.wrench_at_origin(F, row[R_CB], out)


@njit(cache=True, no_cpython_wrapper=True)
def _prepare(dh, xi, zeta, flow, buf):
    """The shared first half (:func:`_kinematics`) of :func:`bias` and :func:`terms` into ``buf`` (:func:`buffers`).

    J_i0_dot is not among it: the per-step kernels need it only times a vector (:func:`_jdot_times`).
    """
    R_0b, R_b, p_b, J, zeta_r, a_c, axes = buf[0], buf[1], buf[2], buf[3], buf[5], buf[6], buf[7]
    _kinematics(dh, xi, zeta, flow, R_0b, R_b, p_b, J, zeta_r, a_c, axes, buf[8][VCB, 0:3])
    return R_0b, R_b, J, zeta_r, a_c


@njit(cache=True, no_cpython_wrapper=True, forceinline=True)
def _restoring(R_0b, R_bi, row, env, up, scratch, W):
    """Gravity plus buoyancy wrench W on one body (eq. 2.113), from its parameter row."""
    _body_up(R_0b, R_bi, up)
    restoring.wrench(up, row[MASS], row[VOLUME], row[R_CG], row[R_CB], env, scratch, W)


@njit(cache=True, no_cpython_wrapper=True, forceinline=True)
def _body_up(R_0b: np.ndarray, R_bi: np.ndarray, out: np.ndarray) -> None:
    """R_i0 e_z = R_bi^T R_0b^T e_z: the inertial up direction in F_i."""
    for r in range(3):
        out[r] = R_bi[0, r] * R_0b[2, 0] + R_bi[1, r] * R_0b[2, 1] + R_bi[2, r] * R_0b[2, 2]


@njit(cache=True)
def bias(
    dh: np.ndarray,
    body: np.ndarray,
    MA: np.ndarray,
    env: np.ndarray,
    xi: np.ndarray,
    zeta: np.ndarray,
    flow: np.ndarray,
    MRB: np.ndarray,
    rigid: bool | np.bool_,
    M_out: np.ndarray,
    b_out: np.ndarray,
) -> float:
    """Inertia matrix and bias forces at (xi, zeta) in a flow, without or with the rigid body.

    Writes M_A (eq. 2.100) into ``M_out`` (6 + n, 6 + n) and
    b = C_A(zeta_r) zeta_r + M_A a_c + D(zeta_r) zeta_r + N(xi) + N_FK into ``b_out`` (6 + n,), a_c
    of eq. 2.55' (-H_n v_c for a constant current) and N_FK the Froude-Krylov term, so that
    eq. 2.125 reads (M_RB + M_A) zeta_dot + C_RB(zeta) zeta + b = tau. With ``rigid`` true, M_RB is
    added to ``M_out`` and C_RB(zeta) zeta to ``b_out``: then M_out zeta_dot + b_out = tau.

    Args:
        dh: chain rows (n, 31) (``Model.chain``).
        body: per-body parameters (n + 1, 20), see the module docstring.
        MA: added mass at each body origin (n + 1, 6, 6).
        env: [g, rho].
        xi: configuration [p_0b, Q_0b (scalar first), q], shape (7 + n,).
        zeta: system velocity [nu; q_dot], shape (6 + n,).
        flow: the current at this state, [v_c, c_dot, a_f] in F_0 [m/s, m/s^2], shape (3, 3).
        MRB: rigid-body inertia at each body origin (n + 1, 6, 6).
        rigid: include the rigid-body terms.
        M_out: output, shape (6 + n, 6 + n).
        b_out: output, shape (6 + n,).

    Returns:
        The largest angular-velocity component of any body relative to the water [rad/s], which
        sets how stiff the quadratic damping is (``uvms.integrator``).
    """
    buf = buffers(dh.shape[0] + 1, zeta.shape[0])
    return bias_into(dh, body, MA, env, xi, zeta, flow, MRB, rigid, M_out, b_out, buf)


@njit(cache=True, inline="always")
def bias_into(dh, body, MA, env, xi, zeta, flow, MRB, rigid, M_out, b_out, buf):
    """:func:`bias` with its scratch arrays ``buf`` from :func:`buffers` (overwritten).

    Each body's wrench F_i and inertia I_i = M_A,i (+ M_RB,i) are taken in F_i, then moved to F_b's
    coordinates, w_i = Ad^T F_i and I^b_i = Ad^T I_i Ad with Ad = Ad_{g_bi}^-1 (the vehicle columns
    of J_i0, eq. 2.48). Joint k moves bodies i >= k and its column of J_i0 is Ad X_k, X_k = [o x z; z]
    its unit twist in F_b (axis z through o), so with the suffix sums over the chain
    (the composite-rigid-body recursion), C_k = sum_{i >= k} I^b_i and f_k = sum_{i >= k} w_i:
        M = [[C_0, C_k X_k], [., X_j^T C_k X_k (j <= k)]],   b = [f_0; X_k^T f_k].
    That is sum_i J_i0^T I_i J_i0 and sum_i J_i0^T F_i (eqs. 2.87, 2.100) in about half the
    multiplications of forming each J^T I J.
    """
    R_0b, R_b, J, _, a_c = _prepare(dh, xi, zeta, flow, buf)
    qd = zeta[6:]
    changing = _changing(flow)
    vec, AJ, Mt, Csum, joint = buf[8], buf[9], buf[10], buf[11], buf[12]
    X, CX = joint[0], joint[1]
    axes = buf[7]
    Vr, acc, a_rb, F, Vc, Fc, dd, W = vec[0], vec[1], vec[2], vec[3], vec[4], vec[5], vec[6], vec[7]
    V, fsum, delta = vec[9], vec[10], vec[12]
    up = vec[8, 0:3]
    vcb = vec[VCB, 0:3]  # R_0b^T v_c, from _prepare
    n = J.shape[0] - 1
    for k in range(n):
        o, z = axes[k, 0:3], axes[k, 3:6]
        X[k, 0] = o[1] * z[2] - o[2] * z[1]
        X[k, 1] = o[2] * z[0] - o[0] * z[2]
        X[k, 2] = o[0] * z[1] - o[1] * z[0]
        for r in range(3):  # not linalg.put at offset 3 (its docstring)
            X[k, 3 + r] = z[r]
    Csum[:, :] = 0.0
    fsum[:] = 0.0
    w_max = 0.0
    for i in range(n, -1, -1):
        ncol = 6 + i
        Ji = J[i]
        Mi = MA[i]
        row = body[i]
        r_cg = row[R_CG]
        # V = J zeta; relative to the water V_r = J zeta_r = V - [R_bi^T v_c; 0] (zeta - zeta_r is v_c in
        # the vehicle's linear rows); the relative-acceleration bias J a_c + J_dot zeta_r, a_c linear too
        # (J_dot zeta_r = J_dot zeta - Delta x W_0, Delta = J (zeta - zeta_r); _jdot_times leaves J zeta in V)
        _jdot_times(Ji, qd, zeta, ncol, V, W, a_rb)
        for r in range(6):
            s = 0.0
            for k in range(3):
                s += Ji[r, k] * vcb[k]
            delta[r] = s
            Vr[r] = V[r] - s
        motion_cross(delta, W, acc)
        for r in range(6):
            a = a_rb[r] - acc[r]
            for k in range(3):
                a += Ji[r, k] * a_c[k]
            acc[r] = a
        _matvec6(Mi, acc, F)
        _matvec6(Mi, Vr, acc)
        added_mass.coriolis_force(acc, Vr, Fc)
        for r in range(6):
            F[r] += Fc[r]
        # damping at CG
        damping.cg_twist(Vr, r_cg, Vc)
        damping.diagonal(row[DAMPING_LINEAR], row[DAMPING_QUADRATIC], Vc, dd)
        for r in range(6):
            Fc[r] = dd[r] * Vc[r]
        for r in range(3, 6):
            w_max = max(w_max, abs(Vc[r]))
        damping.wrench_at_origin(Fc, r_cg, F)
        # restoring forces enter with a minus sign (they stand on the left of eq. 2.125)
        _restoring(R_0b, R_b[i], row, env, up, Fc, W)
        for r in range(6):
            F[r] -= W[r]
        if changing:
            _froude_krylov(R_0b, R_b[i], row, env, flow[2], Fc, W)
            for r in range(6):
                F[r] -= W[r]
        if rigid:
            # M_RB,i J_dot zeta + V x* (M_RB,i V) (eq. 2.80 without the zeta_dot part)
            _matvec6(MRB[i], a_rb, acc)
            for r in range(6):
                F[r] += acc[r]
            _matvec6(MRB[i], V, acc)
            added_mass.coriolis_force(acc, V, Fc)
            for r in range(6):
                F[r] += Fc[r]
            for r in range(6):
                for c in range(6):
                    Mt[r, c] = Mi[r, c] + MRB[i, r, c]
        else:
            linalg.put_block(Mt, Mi)
        if i == 0:
            # J_b0 = [I, 0]: the same sums as below (their products with 1 and 0 are exact)
            for r in range(6):
                fsum[r] += F[r]
                for c in range(6):
                    Csum[r, c] += Mt[r, c]
            continue
        _add_JtX(Ji, F, F.shape[0], fsum)  # the six vehicle columns (a literal 6 would compile _add_JtX again)
        _add_congruence(Ji, Mt, AJ, Csum)
        _matvec6(Csum, X[i - 1], CX[i - 1])
        s = 0.0
        for r in range(6):
            s += X[i - 1, r] * fsum[r]
        b_out[5 + i] = s
    for r in range(6):
        b_out[r] = fsum[r]
        for c in range(6):
            M_out[r, c] = Csum[r, c]
    for k in range(n):
        for r in range(6):
            M_out[r, 6 + k] = CX[k, r]
            M_out[6 + k, r] = CX[k, r]
        for j in range(k + 1):
            s = 0.0
            for r in range(6):
                s += X[j, r] * CX[k, r]
            M_out[6 + j, 6 + k] = s
            M_out[6 + k, 6 + j] = s
    return w_max


@njit(cache=True, no_cpython_wrapper=True, forceinline=True)
def _body_current(R_0b: np.ndarray, vc: np.ndarray, out: np.ndarray) -> None:
    """R_0b^T v_c: the current's velocity in F_b's axes."""
    for r in range(3):
        out[r] = R_0b[0, r] * vc[0] + R_0b[1, r] * vc[1] + R_0b[2, r] * vc[2]


@njit(cache=True, no_cpython_wrapper=True, forceinline=True)
def _add_congruence(J: np.ndarray, A: np.ndarray, AJ: np.ndarray, out: np.ndarray) -> None:
    """Add Ad^T A Ad to out (6, 6) for a symmetric A (6, 6), Ad = J[:, :6] = Ad_{g_bi}^-1 (lower left block 0)."""
    for r in range(6):
        for c in range(6):
            s = 0.0
            for k in range(3 if c < 3 else 6):
                s += A[r, k] * J[k, c]
            AJ[r, c] = s
    for a in range(6):
        for c in range(a, 6):
            s = 0.0
            for k in range(3 if a < 3 else 6):
                s += J[k, a] * AJ[k, c]
            out[a, c] += s
            if c != a:
                out[c, a] += s


@njit(cache=True, forceinline=True)
def _jdot_times(
    J: np.ndarray, qd: np.ndarray, x: np.ndarray, ncol: int, P: np.ndarray, W: np.ndarray, out: np.ndarray
) -> None:
    """J_i0_dot x into out (6,) for one body's Jacobian J (6, 6 + n) along the joint rates q_dot, and J x into P (6,).

    Column c of J_i0_dot is col_c x W_c, W_c = sum_{j > c} q_dot_j col_j over the joint columns
    (``dh.jacobian_derivatives``), so J_i0_dot x = sum_j q_dot_j (P_j x col_j) with the partial
    product P_j = sum_{c < j} x_c col_c: one pass over the columns, without forming J_i0_dot, which
    leaves P = J x (summed in :func:`_matvec_J`'s order). Also writes W (6,) = W_0 =
    sum_j q_dot_j col_j, the joints' share of the body's twist: the six vehicle columns of
    J_i0_dot are col_c x W_0.
    """
    # the sums run in locals, not in P, W and out: numba cannot tell the arrays apart, so an
    # element summed in place is stored and loaded again at every column (the same arithmetic)
    p0 = p1 = p2 = p3 = p4 = p5 = 0.0
    w0 = w1 = w2 = w3 = w4 = w5 = 0.0
    o0 = o1 = o2 = o3 = o4 = o5 = 0.0
    for c in range(ncol):
        j0, j1, j2, j3, j4, j5 = J[0, c], J[1, c], J[2, c], J[3, c], J[4, c], J[5, c]
        if c >= 6:
            w = qd[c - 6]
            w0, w1, w2, w3, w4, w5 = w0 + w * j0, w1 + w * j1, w2 + w * j2, w3 + w * j3, w4 + w * j4, w5 + w * j5
            o0 += w * (p4 * j2 - p5 * j1 + p1 * j5 - p2 * j4)
            o1 += w * (p5 * j0 - p3 * j2 + p2 * j3 - p0 * j5)
            o2 += w * (p3 * j1 - p4 * j0 + p0 * j4 - p1 * j3)
            o3 += w * (p4 * j5 - p5 * j4)
            o4 += w * (p5 * j3 - p3 * j5)
            o5 += w * (p3 * j4 - p4 * j3)
        xc = x[c]
        p0, p1, p2, p3, p4, p5 = p0 + xc * j0, p1 + xc * j1, p2 + xc * j2, p3 + xc * j3, p4 + xc * j4, p5 + xc * j5
    P[0], P[1], P[2], P[3], P[4], P[5] = p0, p1, p2, p3, p4, p5
    W[0], W[1], W[2], W[3], W[4], W[5] = w0, w1, w2, w3, w4, w5
    out[0], out[1], out[2], out[3], out[4], out[5] = o0, o1, o2, o3, o4, o5


@njit(cache=True, no_cpython_wrapper=True, forceinline=True)
def _damp(x: np.ndarray, r_cg: np.ndarray, dd: np.ndarray, scratch: np.ndarray, out: np.ndarray) -> None:
    """One body's damping at CG (eq. 2.122) times a twist x at its origin: Ad^-T diag(dd) Ad^-1 x into out."""
    damping.cg_twist(x, r_cg, scratch)
    for k in range(6):
        scratch[k] *= dd[k]
    out[:] = 0.0
    damping.wrench_at_origin(scratch, r_cg, out)


@njit(cache=True, inline="always")
def products(dh, body, MA, env, MRB, xi, zeta, flow, u, a, out):
    """The terms of eq. 2.126 as the SMC's law 3.28 uses them: products with vectors, never a matrix.

    Writes the rows of ``out`` (5, 6 + n): M a, C(zeta) u, D(zeta) u, N and Xi at (xi, zeta) in
    the flow, with M = M_RB + M_A and C = C_RB + C_A. The added mass, damping, restoring and
    current parts are those of :func:`terms`; the rigid body's are M_RB = sum_i J^T M_RB,i J
    (eq. 2.87) and C_RB = sum_i J^T (M_RB,i J_dot + B_i J) (eq. 2.88), J = J_i0 (eq. 2.48), with
    B_i = (V x* M_RB,i + M_RB,i V x + (M_RB,i V)-bar) / 2, V = J zeta, x* = -(V x)^T and (p)-bar
    the Kirchhoff matrix of a momentum (``added_mass.coriolis_matrix``). C_RB is not unique (any
    C with C zeta = the bias); the law multiplies it by zeta_s, not zeta, and this is the one
    with M_RB_dot - 2 C_RB skew-symmetric (eq. 2.93) that pinocchio's ``computeCoriolisMatrix``
    gives (its composite form, written per body in the body frames). The tests hold every row
    to pinocchio's matrices and :func:`terms` times the vectors.
    Per body i (ncol = 6 + i columns) each product is J^T (A (J x)): about 12 ncol + 36
    multiplications, where forming J^T A J takes 6 ncol (6 + ncol); B_i and C_A,i enter as products
    with vectors too. The SMC's terms cost 7.4 us in a compiled loop (9.1 us with B_i and C_A,i
    formed, 57 us as matrices with pinocchio's M_RB and C_RB; measured on two cores).

    Args:
        dh: the chain rows (module docstring, as every argument here).
        body: the packed bodies.
        MA: added mass at the body origins.
        env: [g, rho].
        MRB: rigid-body inertia at the body origins.
        xi: configuration (nq,).
        zeta: velocity (nv,) at which C, D and Xi are taken.
        flow: the current's flow (3, 3) (``uvms.dynamics.current.flow``).
        u: the vector C and D multiply (nv,) (zeta_s in eq. 3.28).
        a: the vector M multiplies (nv,) (zeta_s_dot).
        out: output (5, nv).
    """
    buf = buffers(dh.shape[0] + 1, zeta.shape[0])
    R_0b, R_b, J, zeta_r, a_c = _prepare(dh, xi, zeta, flow, buf)
    qd = zeta[6:]
    changing = _changing(flow)
    nv = zeta.shape[0]
    out[:, :] = 0.0
    c = np.empty(nv)  # the current's part of zeta: H_m v_c = zeta - zeta_r
    for k in range(nv):
        c[k] = zeta[k] - zeta_r[k]
    vec = np.empty((18, 6))
    V, Vr, p, pr, Ju, Ja, Jc, Jac = vec[0], vec[1], vec[2], vec[3], vec[4], vec[5], vec[6], vec[7]
    Jdu, Jdc, y, Vc, dd, W, tmp, t1 = vec[8], vec[9], vec[10], vec[11], vec[12], vec[13], vec[14], vec[15]
    t2 = vec[16]
    up = vec[17, 0:3]
    for i in range(J.shape[0]):
        ncol = 6 + i
        Ji, Mi, Ri, row = J[i], MA[i], MRB[i], body[i]
        r_cg = row[R_CG]
        _matvec_J(Ji, zeta, ncol, V)
        _matvec_J(Ji, zeta_r, ncol, Vr)
        _matvec_J(Ji, a, ncol, Ja)
        _matvec_J(Ji, a_c, ncol, Jac)
        _jdot_times(Ji, qd, u, ncol, Ju, t1, Jdu)
        _jdot_times(Ji, qd, c, ncol, Jc, t1, Jdc)
        # M a: (M_RB,i + M_A,i) J a (eqs. 2.87, 2.100)
        for r in range(6):
            s = 0.0
            for k in range(6):
                s += (Ri[r, k] + Mi[r, k]) * Ja[k]
            y[r] = s
        _add_JtX(Ji, y, ncol, out[0])
        # C u: M_RB,i J_dot u + B_i(V) J u (eq. 2.88) and M_A,i J_dot u + C_A,i(V_r) J u (``terms``), as
        # vectors: with x* = -(V x)^T, B_i w = ((M_RB,i V)-bar w + M_RB,i (V x w) + V x* (M_RB,i w)) / 2, and
        # (p)-bar w = ``coriolis_force(p, w)`` (the Kirchhoff matrix depends on the momentum only), as is
        # V x* f = ``coriolis_force(f, V)``; forming B_i and C_A,i took 6^3 multiplications each
        _matvec6(Ri, V, p)
        _matvec6(Mi, Vr, pr)
        for r in range(6):
            s = 0.0
            for k in range(6):
                s += (Ri[r, k] + Mi[r, k]) * Jdu[k]
            y[r] = s
        added_mass.coriolis_force(p, Ju, t1)
        for r in range(6):
            y[r] += 0.5 * t1[r]
        motion_cross(V, Ju, tmp)
        _matvec6(Ri, tmp, t1)
        for r in range(6):
            y[r] += 0.5 * t1[r]
        _matvec6(Ri, Ju, tmp)
        added_mass.coriolis_force(tmp, V, t1)
        added_mass.coriolis_force(pr, Ju, t2)
        for r in range(6):
            y[r] += 0.5 * t1[r] + t2[r]
        _add_JtX(Ji, y, ncol, out[1])
        # D u: Ad^-T diag(d(V_c,r)) Ad^-1 J u at CG (eq. 2.122)
        damping.cg_twist(Vr, r_cg, Vc)
        damping.diagonal(row[DAMPING_LINEAR], row[DAMPING_QUADRATIC], Vc, dd)
        _damp(Ju, r_cg, dd, tmp, y)
        _add_JtX(Ji, y, ncol, out[2])
        _damp(Jc, r_cg, dd, tmp, y)  # Xi's -D H_m v_c
        for k in range(6):
            y[k] = -y[k]
        _add_JtX(Ji, y, ncol, out[4])
        # N (eq. 2.114, on the left-hand side)
        _restoring(R_0b, R_b[i], row, env, up, tmp, W)
        for k in range(6):
            W[k] = -W[k]
        _add_JtX(Ji, W, ncol, out[3])
        # Xi = M_A a_c - C_A H_m v_c (- D H_m v_c above) + N_FK (eq. 2.129, ``terms``)
        added_mass.coriolis_force(pr, Jc, t1)
        for r in range(6):
            s = 0.0
            for k in range(6):
                s += Mi[r, k] * (Jac[k] - Jdc[k])
            y[r] = s - t1[r]
        _add_JtX(Ji, y, ncol, out[4])
        if changing:
            _froude_krylov(R_0b, R_b[i], row, env, flow[2], tmp, W)
            for k in range(6):
                W[k] = -W[k]
            _add_JtX(Ji, W, ncol, out[4])


@njit(cache=True)
def terms(
    dh: np.ndarray,
    body: np.ndarray,
    MA: np.ndarray,
    env: np.ndarray,
    xi: np.ndarray,
    zeta: np.ndarray,
    flow: np.ndarray,
    M_A_out: np.ndarray,
    C_A_out: np.ndarray,
    D_out: np.ndarray,
    N_out: np.ndarray,
    Xi_out: np.ndarray,
) -> None:
    """The matrices of eq. 2.126 that do not come from pinocchio.

    Writes M_A (2.100), C_A(xi, zeta_r) (2.101, Kirchhoff form with J_dot along q_dot),
    D(xi, zeta_r) (2.122), N(xi) (2.114) and Xi = M_A a_c - (C_A + D) H_m v_c + N_FK (2.129 with
    a_c of eq. 2.55' and the Froude-Krylov term, ``uvms.dynamics.current``; -M_A H_n v_c for a
    constant current).
    With these, C_A zeta + D zeta + Xi equals the added-mass, damping and current part of
    :func:`bias`, whatever the split.
    """
    buf = buffers(dh.shape[0] + 1, zeta.shape[0])
    R_0b, R_b, J, zeta_r, a_c = _prepare(dh, xi, zeta, flow, buf)
    Jd = buf[4]
    dh_chain.jacobian_derivatives(J, zeta[6:], Jd)
    changing = _changing(flow)
    M_A_out[:, :] = 0.0
    C_A_out[:, :] = 0.0
    D_out[:, :] = 0.0
    N_out[:] = 0.0
    Vr = np.empty(6)
    p = np.empty(6)
    Vc = np.empty(6)
    dd = np.empty(6)
    up = np.empty(3)
    W = np.empty(6)
    Ci = np.empty((6, 6))
    Dfull = np.empty((6, 6))
    Ad_inv = np.empty((6, 6))
    nv = zeta.shape[0]
    N_FK = np.zeros(nv)
    AJ = np.empty((6, nv))
    for i in range(J.shape[0]):
        ncol = 6 + i
        Ji = J[i]
        Mi = MA[i]
        row = body[i]
        r_cg = row[R_CG]
        _matvec_J(Ji, zeta_r, ncol, Vr)
        _matvec6(Mi, Vr, p)
        added_mass.coriolis_matrix(p, Ci)
        _add_JtAB(Ji, Mi, Jd[i], ncol, AJ, C_A_out)
        _add_JtAB(Ji, Ci, Ji, ncol, AJ, C_A_out)
        # D_i at CG moved to the origin: Ad^-T diag(dd) Ad^-1
        damping.cg_twist(Vr, r_cg, Vc)
        damping.diagonal(row[DAMPING_LINEAR], row[DAMPING_QUADRATIC], Vc, dd)
        Ad_inv[:, :] = 0.0
        for r in range(6):
            Ad_inv[r, r] = 1.0
        Ad_inv[0, 4] = r_cg[2]
        Ad_inv[0, 5] = -r_cg[1]
        Ad_inv[1, 3] = -r_cg[2]
        Ad_inv[1, 5] = r_cg[0]
        Ad_inv[2, 3] = r_cg[1]
        Ad_inv[2, 4] = -r_cg[0]
        for r in range(6):
            for c in range(6):
                s = 0.0
                for k in range(6):
                    s += Ad_inv[k, r] * dd[k] * Ad_inv[k, c]
                Dfull[r, c] = s
        _add_JtAJ(Ji, Dfull, ncol, AJ, D_out)
        _restoring(R_0b, R_b[i], row, env, up, p, W)
        for r in range(6):
            W[r] = -W[r]
        _add_JtX(Ji, W, ncol, N_out)
        if changing:
            _froude_krylov(R_0b, R_b[i], row, env, flow[2], p, W)
            for r in range(6):
                W[r] = -W[r]
            _add_JtX(Ji, W, ncol, N_FK)
        _add_JtAJ(Ji, Mi, ncol, AJ, M_A_out)
    # Xi = M_A a_c - (C_A + D) H_m v_c + N_FK, with H_m v_c = zeta - zeta_r
    for r in range(nv):
        s = N_FK[r]
        for c in range(nv):
            s += M_A_out[r, c] * a_c[c] - (C_A_out[r, c] + D_out[r, c]) * (zeta[c] - zeta_r[c])
        Xi_out[r] = s
