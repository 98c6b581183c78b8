"""Unit quaternions, scalar first: Q = [eta, eps1, eps2, eps3] (thesis section 2.1.2, eqs. 2.2-2.12).

Q_0b turns vectors of F_b into F_0: v^0 = R(Q_0b) v^b. The compiled functions (``mul``,
``exp``, ``log``, ``rotation``, ``quaternion_of``) are the ones the kernels call; they write
into ``out`` arrays (LLVM inlines the small ones into their callers). The numpy-level helpers
return new arrays. This module is also the one place where the thesis' scalar-first order meets
pinocchio's (x, y, z, w) order: :func:`xi_to_pin` and :func:`pin_to_xi` are the only conversions.
"""

from __future__ import annotations

import math

import numpy as np

from uvms._numba_cache import njit


@njit(cache=True, no_cpython_wrapper=True)
def _product(a0: float, a1: float, a2: float, a3: float, b: np.ndarray, out: np.ndarray) -> None:
    """[a0, a1, a2, a3] * b into ``out``; b is read before anything is written."""
    b0, b1, b2, b3 = b[0], b[1], b[2], b[3]
    out[0] = a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3
    out[1] = a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2
    out[2] = a0 * b2 - a1 * b3 + a2 * b0 + a3 * b1
    out[3] = a0 * b3 + a1 * b2 - a2 * b1 + a3 * b0


@njit(cache=True)
def mul(a: np.ndarray, b: np.ndarray, out: np.ndarray) -> None:
    """Hamilton product a * b (eq. 2.4) into ``out`` (4,), so that R(a * b) = R(a) R(b).

    ``out`` may be ``a`` or ``b``: both are read before anything is written.
    """
    _product(a[0], a[1], a[2], a[3], b, out)


@njit(cache=True, no_cpython_wrapper=True)
def conjugate_mul(a: np.ndarray, b: np.ndarray, out: np.ndarray) -> None:
    """Q_bar_a * b into ``out`` (4,): the rotation from frame a to frame b, seen from a (eqs. 2.5-2.6).

    With a = Q_d, b = Q this is the error quaternion Q~ = Q_bar_d * Q of eq. 2.6. Eq. 2.7 expands
    the product as [eta eta_d + eps^T eps_d, eta eps_d - eta_d eps + eps_d^ eps], which is the
    vector part of Q_bar * Q_d, the conjugate of Q_bar_d * Q: with a = Q, b = Q_d this function
    gives the printed expression (the sliding-mode controller's eps~).
    """
    _product(a[0], -a[1], -a[2], -a[3], b, out)


@njit(cache=True)
def exp(w: np.ndarray, out: np.ndarray) -> None:
    """Unit quaternion of the rotation vector w (3,) [rad] into ``out`` (4,): [cos(th/2), sin(th/2) w / th].

    th = |w|; sin(th/2) / th is taken from its series below 1e-6 rad, where it is exact to
    rounding, so w = 0 gives the identity.
    """
    th = math.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
    s = 0.5 - th * th / 48.0 if th < 1e-6 else math.sin(0.5 * th) / th
    out[0] = math.cos(0.5 * th)
    out[1] = s * w[0]
    out[2] = s * w[1]
    out[3] = s * w[2]


@njit(cache=True)
def log(Q: np.ndarray, out: np.ndarray) -> None:
    """Rotation vector (3,) [rad] of the quaternion Q (4,) into ``out``: the shorter rotation, |out| <= pi.

    th = 2 atan2(|eps|, |eta|) and out = th eps / |eps|: accurate to rounding at every angle,
    where 2 arccos(eta) or the arccos of the rotation matrix's trace lose half the digits near 0
    and near pi. Q and -Q are the same rotation; the sign of eta picks the shorter one. Q need
    not be normalised (the ratio is scale-free).
    """
    w, x, y, z = Q[0], Q[1], Q[2], Q[3]
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    n = math.sqrt(x * x + y * y + z * z)
    # 2 atan2(n, w) / n -> 2 / w as n -> 0 (relative error n^2 / 3 w^2 below 1e-12)
    scale = 2.0 / w if n < 1e-12 * w else 2.0 * math.atan2(n, w) / n
    out[0] = scale * x
    out[1] = scale * y
    out[2] = scale * z


@njit(cache=True)
def angle_between(Q_a: np.ndarray, Q_b: np.ndarray) -> float:
    """Angle [rad] of the rotation between two attitudes, |log(Q_bar_a * Q_b)| in [0, pi]."""
    d = np.empty(4)
    conjugate_mul(Q_a, Q_b, d)
    return 2.0 * math.atan2(math.sqrt(d[1] * d[1] + d[2] * d[2] + d[3] * d[3]), abs(d[0]))


@njit(cache=True)
def rotation(Q: np.ndarray, out: np.ndarray) -> None:
    """Rotation matrix R(Q) of a (not necessarily normalised) quaternion, written into ``out``.

    R = I + 2 eta eps^ + 2 eps^ eps^ for the normalised Q (Fossen 2011, eq. 2.72), so that
    v^0 = R_0b v^b when Q = Q_0b.

    Args:
        Q: quaternion [eta, eps1, eps2, eps3], shape (4,).
        out: destination, shape (3, 3).
    """
    n = np.sqrt(Q[0] * Q[0] + Q[1] * Q[1] + Q[2] * Q[2] + Q[3] * Q[3])
    w = Q[0] / n
    x = Q[1] / n
    y = Q[2] / n
    z = Q[3] / n
    out[0, 0] = 1.0 - 2.0 * (y * y + z * z)
    out[0, 1] = 2.0 * (x * y - w * z)
    out[0, 2] = 2.0 * (x * z + w * y)
    out[1, 0] = 2.0 * (x * y + w * z)
    out[1, 1] = 1.0 - 2.0 * (x * x + z * z)
    out[1, 2] = 2.0 * (y * z - w * x)
    out[2, 0] = 2.0 * (x * z - w * y)
    out[2, 1] = 2.0 * (y * z + w * x)
    out[2, 2] = 1.0 - 2.0 * (x * x + y * y)


def rotation_matrix(Q: np.ndarray) -> np.ndarray:
    """R(Q) as a new (3, 3) array; see :func:`rotation`."""
    out = np.empty((3, 3))
    rotation(np.asarray(Q, dtype=float), out)
    return out


def T_Q(Q: np.ndarray) -> np.ndarray:
    """T_Q(Q) of eq. 2.11, shape (4, 3): Q_dot = T_Q(Q) omega with omega the body angular velocity."""
    eta, e1, e2, e3 = Q
    return 0.5 * np.array(
        [
            [-e1, -e2, -e3],
            [eta, -e3, e2],
            [e3, eta, -e1],
            [-e2, e1, eta],
        ]
    )


def product(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a * b of two scalar-first quaternions as a new (4,) array (see :func:`mul`)."""
    out = np.empty(4)
    mul(np.asarray(a, dtype=float), np.asarray(b, dtype=float), out)
    return out


@njit(cache=True)
def quaternion_of(R: np.ndarray, Q: np.ndarray) -> None:
    """Unit quaternion of a rotation matrix into ``Q`` (Shepperd's method, numerically robust; either sign)."""
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    if tr > max(R[0, 0], R[1, 1], R[2, 2]):
        s = 2.0 * np.sqrt(1.0 + tr)
        Q[0], Q[1], Q[2], Q[3] = 0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s
    elif R[0, 0] >= R[1, 1] and R[0, 0] >= R[2, 2]:
        s = 2.0 * np.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        Q[0], Q[1], Q[2], Q[3] = (R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s
    elif R[1, 1] >= R[2, 2]:
        s = 2.0 * np.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        Q[0], Q[1], Q[2], Q[3] = (R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s
    else:
        s = 2.0 * np.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        Q[0], Q[1], Q[2], Q[3] = (R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s
    n = np.sqrt(Q[0] ** 2 + Q[1] ** 2 + Q[2] ** 2 + Q[3] ** 2)
    for k in range(4):
        Q[k] /= n


def from_rotation(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (eta >= 0) of a rotation matrix, scalar first."""
    Q = np.empty(4)
    quaternion_of(np.ascontiguousarray(R, dtype=float), Q)
    return Q if Q[0] >= 0.0 else -Q


def from_rpy(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """Quaternion of the roll-pitch-yaw angles Theta (z-y-x convention, R = Rz(yaw) Ry(pitch) Rx(roll))."""
    cr, sr = np.cos(roll / 2), np.sin(roll / 2)
    cp, sp = np.cos(pitch / 2), np.sin(pitch / 2)
    cy, sy = np.cos(yaw / 2), np.sin(yaw / 2)
    return np.array(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ]
    )


@njit(cache=True)
def to_rpy(R: np.ndarray) -> np.ndarray:
    """Roll-pitch-yaw angles [phi, theta, psi] of a rotation matrix (3, 3) (inverse of :func:`from_rpy`)."""
    r21, r22, r20, r10, r00 = R[2, 1], R[2, 2], R[2, 0], R[1, 0], R[0, 0]
    return np.array([math.atan2(r21, r22), -math.asin(min(1.0, max(-1.0, r20))), math.atan2(r10, r00)])


def xi_to_pin(xi: np.ndarray, out: np.ndarray) -> np.ndarray:
    """Write the thesis configuration xi into pinocchio's free-flyer order (quaternion xyzw).

    Args:
        xi: [p_0b (3), eta, eps1, eps2, eps3, q (n)], shape (7 + n,).
        out: destination, same shape; returned for convenience.
    """
    out[0:3] = xi[0:3]
    out[3:6] = xi[4:7]
    out[6] = xi[3]
    out[7:] = xi[7:]
    return out


def pin_to_xi(q_pin: np.ndarray) -> np.ndarray:
    """Inverse of :func:`xi_to_pin`: pinocchio configuration to the thesis' xi (new array)."""
    xi = np.empty_like(q_pin)
    xi[0:3] = q_pin[0:3]
    xi[3] = q_pin[6]
    xi[4:7] = q_pin[3:6]
    xi[7:] = q_pin[7:]
    return xi
