"""Redundancy resolution: weighted least-norm inverse kinematics with joint-limit avoidance (thesis 3.2.1).

    J^+ = W^-1 J^T (J W^-1 J^T + mu^2 I)^-1                                     (3.36, damped)
    zeta_d' = J^+ V_e,d + (I - J^+ J) J_v^T nu_d                               (3.48)

W = diag(k_1..k_6, w_7..w_(6+n)) follows eq. 3.42 (n joints): vehicle entries constant, joint entries from the
Chan-Dubey gradient of eq. 3.40, returning gradually to 1 (eq. 3.41) when a joint moves away from
its limit. Eq. 3.40 prints the denominator 4 (q_min - q)^2 (q - q_min)^2; the gradient of
Chan and Dubey's H(q) = sum (q_max - q_min)^2 / (4 (q_max - q)(q - q_min)) has
4 (q_max - q)^2 (q - q_min)^2, which we use (the printed one vanishes nowhere near q_max).

Near-singular J W^-1 J^T: damped least squares with the variable damping of Maciejewski and
Klein: mu^2 = (1 - (sigma_min / sigma_0)^2) mu_max^2 when the smallest singular value
sigma_min of J W^-1/2 drops below sigma_0 (``damping_threshold``), else 0. The solution then
trades a small end-effector error for bounded velocities. With the vehicle columns in J the
weighted Jacobian rarely loses rank (the vehicle can always move the end effector), so this
mainly guards configurations where heavy joint weights and a stretched arm meet.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from uvms import linalg
from uvms._numba_cache import njit

REFERENCE_PERIOD = 0.008  # s, the period at which the thesis' alpha_h was tuned


@njit(cache=True)
def joint_limit_gradient(q: np.ndarray, q_min: np.ndarray, q_max: np.ndarray) -> np.ndarray:
    """dH/dq_i of eq. 3.40 (denominator corrected, see module docstring), shape (n,).

    Zero at mid-range, growing to infinity at either limit; positive towards q_max.
    """
    span = q_max - q_min
    return span**2 * (2.0 * q - q_max - q_min) / (4.0 * (q_max - q) ** 2 * (q - q_min) ** 2)


@dataclass(frozen=True)
class WeightState:
    """Memory of the weighting law: |dH/dq| and the joint weights of the previous period, (n,) each."""

    grad_prev: np.ndarray
    w_joint: np.ndarray

    @classmethod
    def initial(cls, q: np.ndarray, q_min: np.ndarray, q_max: np.ndarray) -> WeightState:
        """State as if the joints had been still at q: weights 1 + |dH/dq|."""
        g = np.abs(joint_limit_gradient(q, q_min, q_max))
        return cls(grad_prev=g, w_joint=1.0 + g)


def update_weights(
    state: WeightState, q: np.ndarray, q_min: np.ndarray, q_max: np.ndarray, decay: float
) -> WeightState:
    """Joint entries of W for this period (eq. 3.42) as a new state.

    Moving towards a limit (|dH/dq| not decreasing): w = 1 + |dH/dq|, never below the decaying
    previous weight so W does not drop at the switch. Moving away: w - 1 shrinks by ``decay``
    each period (eq. 3.41), so w returns to 1 without the jump Chan and Dubey's rule would make.
    """
    g = np.empty(q.size)
    w = np.empty(q.size)
    _weights(q, q_min, q_max, state.grad_prev, state.w_joint, decay, g, w)
    return WeightState(g, w)


@njit(cache=True)
def _weights(q, q_min, q_max, g_prev, w_prev, decay, g, w):
    linalg.put(g, 0, np.abs(joint_limit_gradient(q, q_min, q_max)))
    for i in range(q.shape[0]):
        decayed = decay * (w_prev[i] - 1.0)
        w[i] = 1.0 + (max(g[i], decayed) if g[i] >= g_prev[i] else decayed)


@njit(cache=True, inline="always")
def arm_singular(J: np.ndarray) -> tuple[float, np.ndarray]:
    """The smallest singular value of the arm's Jacobian J[:, 6:] and its task direction.

    An arm of n < 6 joints never produces 6 - n directions of the twist (the vehicle alone does,
    through the weighted inverse); its own weakest direction is then that of its n-th singular
    value, the smallest non-zero one, the singular value its stretched or folded poses lose.

    Returns:
        (sigma_min, u_min (6,)): the end-effector body twist (tool frame) the arm can produce
        least of; u_min is a unit vector in the twist coordinates [v, w].
    """
    Ja = J[:, 6:].copy()
    if Ja.shape[1] >= 6:
        lam, U = np.linalg.eigh(linalg.mm(Ja, Ja.T))
        return np.sqrt(max(lam[0], 0.0)), U[:, 0].copy()
    lam, V = np.linalg.eigh(linalg.mm(Ja.T, Ja))
    u = linalg.mv(Ja, V[:, 0])
    n_u = np.sqrt(linalg.dot(u, u))
    return np.sqrt(max(lam[0], 0.0)), u / n_u if n_u > 0.0 else u


@njit(cache=True)
def arm_sigma_min(J: np.ndarray) -> float:
    """The arm's smallest singular value of :func:`arm_singular` alone (cheaper)."""
    Ja = J[:, 6:].copy()
    if Ja.shape[1] >= 6:
        return np.sqrt(max(np.linalg.eigvalsh(linalg.mm(Ja, Ja.T))[0], 0.0))
    return np.sqrt(max(np.linalg.eigvalsh(linalg.mm(Ja.T, Ja))[0], 0.0))


@njit(cache=True)
def spd_at_least(A: np.ndarray, t: float) -> bool:
    """Whether the symmetric A (k, k) has all eigenvalues above t: A - t I has a Cholesky factor.

    About 50 ns for 6x6, against 2.6 us for LAPACK's ``eigvalsh`` from numba (measured): the
    loop's thresholds on the smallest singular values ask this first and take the eigenvalue only
    when it fails, which away from singularities is never.
    """
    k = A.shape[0]
    return linalg.cholesky(A, t, np.empty((k, k)))


@njit(cache=True)
def arm_sigma_at_least(J: np.ndarray, sigma: float) -> bool:
    """Whether the arm's smallest singular value (:func:`arm_sigma_min`) is above sigma, by :func:`spd_at_least`."""
    Ja = J[:, 6:].copy()
    if Ja.shape[1] >= 6:
        return spd_at_least(linalg.mm(Ja, Ja.T), sigma * sigma)
    return spd_at_least(linalg.mm(Ja.T, Ja), sigma * sigma)


@njit(cache=True, no_cpython_wrapper=True)
def arm_dexterity(sigma_min: float, sigma_arm: float) -> float:
    """Factor in (0, 1] for the vehicle weights: (sigma_min(J_arm) / sigma_arm)^2, capped at 1.

    Eq. 3.42 keeps the vehicle weights k_i constant, so when the arm nears a singularity (an
    elbow stretched out, wrist axes aligned) the weighted inverse drives the joints ever faster
    along the lost direction before any damping acts, and tau explodes. Lowering the vehicle
    weights with the arm's smallest singular value hands that direction to the vehicle smoothly.
    ``sigma_arm`` = 0 keeps the thesis' constant weights.
    """
    if sigma_arm <= 0.0:
        return 1.0
    return max(min(1.0, (sigma_min / sigma_arm) ** 2), 1e-4)


@njit(cache=True)
def weighted_pinv(J: np.ndarray, w: np.ndarray, sigma_0: float, mu_max: float) -> tuple[np.ndarray, float]:
    """Damped weighted least-norm pseudo-inverse of J (6, 6 + n) with weights w (6 + n,) (eq. 3.36).

    Returns:
        (J^+ of shape (6 + n, 6), the damping mu^2 used; 0 away from singularities).
    """
    nv = w.shape[0]
    J_Winv = np.empty((6, nv))  # J W^-1
    for r in range(6):
        for i in range(nv):
            J_Winv[r, i] = J[r, i] / w[i]
    A = linalg.mm(J, J_Winv.T)
    mu2 = 0.0
    sigma_min2 = sigma_0**2 if spd_at_least(A, sigma_0**2) else np.linalg.eigvalsh(A)[0]
    if sigma_min2 < sigma_0**2:
        mu2 = (1.0 - max(sigma_min2, 0.0) / sigma_0**2) * mu_max**2
        for r in range(6):
            A[r, r] += mu2
    # J^+ = W^-1 J^T A^-1 = (A^-1 J W^-1)^T. A = J W^-1 J^T + mu^2 I is positive definite (J's
    # vehicle columns are invertible, w > 0); should its factor fail all the same (numerically
    # singular), J^+ is NaN, which the plant reports as a blow-up
    X = np.empty((6, nv))
    L = np.empty((6, 6))
    if linalg.cholesky(A, 0.0, L):
        linalg.cholesky_solve_many(L, J_Winv, X)
    else:
        X[:, :] = np.nan
    return X.T.copy(), mu2


@njit(cache=True, no_cpython_wrapper=True)
def rate_bounds(
    q: np.ndarray, q_lo: np.ndarray, q_hi: np.ndarray, vehicle_limit: np.ndarray, rate: float, accel: float,
    lo: np.ndarray, hi: np.ndarray,
) -> None:  # fmt: skip
    """Velocity bounds lo, hi (6 + n,) for :func:`resolve`: the vehicle's limit and the joints' braking bound.

    A joint at distance d from its margin may move towards it no faster than sqrt(2 a d) (it can
    still stop with deceleration a = ``accel``), and never faster than ``rate``: the reference
    joints glide to their margins instead of hitting them at speed, which would ask the SMC for
    an unbounded deceleration. ``rate`` or ``accel`` infinite: the thesis (no bound).
    """
    for k in range(6):
        lo[k] = -vehicle_limit[k]
        hi[k] = vehicle_limit[k]
    for k in range(q.shape[0]):
        up = rate
        down = rate
        if accel < np.inf:
            up = min(up, np.sqrt(2.0 * accel * max(q_hi[k] - q[k], 0.0)))
            down = min(down, np.sqrt(2.0 * accel * max(q[k] - q_lo[k], 0.0)))
        lo[6 + k] = -down
        hi[6 + k] = up


@njit(cache=True)
def resolve(
    J: np.ndarray, J_pinv: np.ndarray, V: np.ndarray, nu_d: np.ndarray, lo: np.ndarray, hi: np.ndarray
) -> tuple[np.ndarray, float, int]:
    """zeta_d' of eq. 3.48, with the task scaled down if it would leave the velocity bounds [lo, hi].

    The weighted inverse hands the vehicle large velocities when a joint nears its limit (the
    spike of the thesis' section 4.3.2) or the arm nears a singularity; rather than exceed the
    vehicle's limit the commanded end-effector twist V is scaled by the largest s in [0, 1] that
    keeps every entry inside its bounds (the thesis' own suggestion: reject high end-effector
    velocities there). The joint bounds (:func:`rate_bounds`) keep the reference from flipping an
    elbow through a singularity, where the joint rates grow without bound, and from reaching a
    joint margin at speed. Where the null-space part alone is already past a bound, the task may
    only not make it worse.

    Returns:
        (zeta_d' (6 + n,), the scale s applied to V (1 when nothing was limited), the index of the
        entry that set s, or -1).
    """
    task = linalg.mv(J_pinv, V)
    # (I - J^+ J) J_v^T nu_d, with J J_v^T = J[:, :6]
    null = -linalg.mv(J_pinv, linalg.mv(J[:, 0:6], nu_d))
    for r in range(6):
        null[r] += nu_d[r]
    s = 1.0
    binding = -1
    for k in range(task.shape[0]):
        tv, nv = task[k], null[k]
        if tv == 0.0:
            continue
        top = max(hi[k], nv)
        bottom = min(lo[k], nv)
        x = nv + tv
        sk = 1.0
        if x > top:
            sk = (top - nv) / tv
        elif x < bottom:
            sk = (bottom - nv) / tv
        if sk < s:
            s, binding = sk, k
    return s * task + null, s, binding
