"""The ocean current (thesis section 2.3, eqs. 2.51-2.59) and water that changes (beyond the thesis).

**Kinematics (thesis).** The current is irrotational with velocity v_c in F_0 (z up). Seen from
the vehicle it is V_c^b = [R_0b^T v_c; 0] (eq. 2.53), so zeta_r = zeta - H_m v_c with
H_m = [R_0b^T; 0] (eqs. 2.56-2.57). For a constant v_c its body-frame rate is
d/dt (R_0b^T v_c) = -omega_0b x (R_0b^T v_c): eq. 2.55 prints -R_0b^T omega^ v_c, which applies the
body-frame omega to an inertial-frame vector (a frame mix-up), and eq. 2.59 inherits it. We use
H_n v_c = [-omega x (R_0b^T v_c); 0], hence zeta_r_dot = zeta_dot + [omega x (R_0b^T v_c); 0].

**A current that changes (extension).** Eqs. 2.51-2.59 assume v_c constant in F_0; then the
rigid body may be written in absolute and the added mass in relative velocities (Fossen 2011,
Property 8.1) and eq. 2.125 follows. When v_c changes along the vehicle's path, two things change:

1. eq. 2.55 gains the current's own rate. With v_c(p, t) and c_dot = dv_c/dt along the vehicle's
   motion (the partial time derivative plus dv_c/dz times the vehicle's vertical speed z_0b_dot),

       zeta_r_dot = zeta_dot + [omega x (R_0b^T v_c) - R_0b^T c_dot; 0]                (2.55')

   so the added-mass term M_A,i J_i zeta_r_dot of eq. 2.100 sees the water accelerating, i.e.
   Xi of eq. 2.129 gains -M_A [R_0b^T c_dot; 0];
2. the pressure field that accelerates the water pushes on every body as it pushes on the water
   it displaces: the Froude-Krylov force rho nabla_i a_f (a_f the water's own acceleration
   Dv_c/Dt = dv_c/dt + (v_c . grad) v_c, in F_0), at the centre of buoyancy r_cb,i like the
   buoyancy it extends (eq. 2.113 with -g e_z replaced by a_f - g e_z). On the left of eq. 2.125
   it enters as N_FK = -sum_i J_i^T [rho nabla_i R_0i^T a_f; r_cb,i x (rho nabla_i R_0i^T a_f)].

A neutrally buoyant body with r_cb = r_cg and no damping in a uniformly accelerating current is
then carried along: M_RB zeta_dot = rho nabla a_f + M_A (c_dot - zeta_dot) gives zeta_dot = c_dot
whatever M_A (the tests hold the whole UVMS to it). With a constant current both terms vanish and
the dynamics are eq. 2.125 bit for bit.

**The models** (``uvms.control.config.CurrentConfig``), all evaluated at the vehicle's origin
p_0b and applied to every body (the arm spans ~2 m; a profile's shear over it is neglected):

- constant: v_c = velocity_inertial (the thesis);
- Gauss-Markov (UUV Simulator, DAVE): speed, horizontal and vertical angle x each follow
  x_dot = -mu (x - mean) + w, w white noise of intensity sigma^2, clamped to [min, max];
  v_c = speed [cos(v) cos(h), cos(v) sin(h), sin(v)]. Each period advances the exact
  discretisation x' = mean + e^(-mu dt) (x - mean) + sigma sqrt((1 - e^(-2 mu dt)) / (2 mu)) n,
  n ~ N(0, 1) drawn from the seed and the period's index (:meth:`Water.draws`), so the water is the same for the same
  seed and dt, and its statistics do not depend on dt (stationary variance sigma^2 / (2 mu),
  correlation e^(-mu tau)). UUV Simulator's process returns to 0 rather than to its mean and
  scales its noise per update; ours is theirs with mean 0 and a dt-free noise. Within a period
  v_c goes linearly from one value to the next (the rate c_dot = a_f is their difference / dt),
  so the relative velocity has no jumps;
- depth profile: v_c(z) interpolated linearly between the listed depths (-z_0b), held beyond
  them; c_dot = dv_c/dz z_0b_dot, a_f = dv_c/dz v_c,z (steady, horizontally uniform water).

In the compiled kernels the current during one period is a *field*: ``uniform`` (2, 3) [v_c at
the period's start [m/s], its rate [m/s^2]] plus ``profile`` (n, 4) rows [z [m], v_c (3) [m/s]]
with z increasing (empty: none), and at a state the *flow* (3, 3) rows [v_c, c_dot, a_f] in F_0.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from uvms._numba_cache import njit
from uvms.geometry.quaternion import rotation_matrix
from uvms.geometry.so3 import hat

if TYPE_CHECKING:
    from uvms.control.config import CurrentConfig


def H_m(xi: np.ndarray) -> np.ndarray:
    """The matrix H_m(xi) of eq. 2.57, shape (6 + n, 3) for xi (7 + n,): zeta_r = zeta - H_m v_c."""
    H = np.zeros((xi.size - 1, 3))
    H[0:3] = rotation_matrix(xi[3:7]).T
    return H


def H_n(xi: np.ndarray, zeta: np.ndarray) -> np.ndarray:
    """The matrix H_n(xi, zeta) of eq. 2.59 with the frame of eq. 2.55 corrected, shape (6 + n, 3).

    H_n v_c = [-omega^ R_0b^T v_c; 0], so zeta_r_dot = zeta_dot - H_n v_c for a constant v_c.
    """
    H = np.zeros((zeta.size, 3))
    H[0:3] = -hat(np.ascontiguousarray(zeta[3:6], dtype=float)) @ rotation_matrix(xi[3:7]).T
    return H


def relative_velocity(xi: np.ndarray, zeta: np.ndarray, current: np.ndarray) -> np.ndarray:
    """zeta_r = zeta - H_m(xi) v_c (eq. 2.56), shape (6 + n,)."""
    return zeta - H_m(xi) @ current


def flow_of(current: np.ndarray) -> np.ndarray:
    """The flow (3, 3) [v_c, c_dot, a_f] of a current given as v_c (3,) (constant) or as a flow."""
    c = current if type(current) is np.ndarray and current.dtype == np.float64 else np.asarray(current, dtype=float)
    if c.shape == (3, 3):
        return np.ascontiguousarray(c)
    if c.shape != (3,):
        raise ValueError(f"expected v_c (3,) or a flow (3, 3), got shape {c.shape}")
    out = np.zeros((3, 3))
    out[0] = c
    return out


DRAW_BLOCK = 1024  # periods of Gauss-Markov noise drawn at once (Water.draws)
NO_PROFILE = np.zeros((0, 4))
NO_PROFILE.flags.writeable = False


@njit(cache=True)
def flow(uniform: np.ndarray, profile: np.ndarray, s: float, z: float, z_dot: float, out: np.ndarray) -> None:
    """The flow (3, 3) [v_c, c_dot, a_f] in F_0 at time s [s] into the period, vehicle at height z, rate z_dot.

    ``uniform`` (2, 3) and ``profile`` (n, 4) as the module docstring says. With no rate and no
    profile the flow is [uniform[0], 0, 0] exactly (the thesis' constant current).
    """
    for r in range(3):
        out[0, r] = uniform[0, r] + s * uniform[1, r]
        out[1, r] = uniform[1, r]
        out[2, r] = uniform[1, r]
    n = profile.shape[0]
    if n == 0:
        return
    # the segment holding z; beyond the ends the profile is held (zero slope)
    if z <= profile[0, 0] or n == 1:
        k, w, slope = 0, 0.0, False
    elif z >= profile[n - 1, 0]:
        k, w, slope = n - 2, 1.0, False
    else:
        k = 0
        while profile[k + 1, 0] < z:
            k += 1
        w, slope = (z - profile[k, 0]) / (profile[k + 1, 0] - profile[k, 0]), True
    for r in range(3):
        lo = profile[k, 1 + r]
        hi = profile[min(k + 1, n - 1), 1 + r]
        out[0, r] += lo + w * (hi - lo)
    if slope:
        dz = profile[k + 1, 0] - profile[k, 0]
        vz = out[0, 2]
        for r in range(3):
            g = (profile[k + 1, 1 + r] - profile[k, 1 + r]) / dz
            out[1, r] += g * z_dot
            out[2, r] += g * vz


class WaterState(NamedTuple):
    """The state of the water between periods (part of the loop's state; immutable).

    Attributes:
        period: periods since the start (the index of the next Gauss-Markov draw).
        values: the Gauss-Markov processes [speed [m/s], horizontal, vertical angle [deg]], (3,);
            for the other kinds the constant or nothing.
    """

    period: int
    values: np.ndarray


class Water:
    """The current of a :class:`~uvms.control.config.CurrentConfig` at a control period dt [s] (immutable).

    :meth:`initial` is the water at t = 0, :meth:`advance` one period of it (the field the plant
    is integrated in and the state after it), :meth:`velocity` v_c at a vehicle position.
    """

    def __init__(self, config: CurrentConfig, dt: float) -> None:
        self.config = config
        self.dt = dt
        self.kind = config.kind
        gm = config.gauss_markov
        processes = (gm.speed, gm.horizontal_angle, gm.vertical_angle)
        self._mean = np.array([p.mean for p in processes])
        self._lo = np.array([p.min for p in processes])
        self._hi = np.array([p.max for p in processes])
        mu = np.array([p.mu for p in processes])
        sigma = np.array([p.sigma for p in processes])
        self._decay = np.exp(-mu * dt)
        # the exact discretisation's noise: sigma^2 (1 - e^(-2 mu dt)) / (2 mu) -> sigma^2 dt as mu -> 0
        var = np.where(mu > 0.0, -np.expm1(-2.0 * mu * dt) / np.where(mu > 0.0, 2.0 * mu, 1.0), dt)
        self._noise = sigma * np.sqrt(var)
        self._seed = gm.seed
        self._block_index, self._block = -1, np.zeros((0, 3))
        if self.kind == "depth_profile":
            dp = config.depth_profile
            rows = [[-d, *v] for d, v in zip(dp.depth, dp.velocity, strict=True)]
            self.profile = np.ascontiguousarray(np.array(rows[::-1], dtype=float).reshape(-1, 4))
            self.profile.flags.writeable = False  # as NO_PROFILE: one compiled signature of the integrator
        else:
            self.profile = NO_PROFILE

    def initial(self) -> WaterState:
        """The water at t = 0: every Gauss-Markov process at its mean."""
        values = self._mean.copy() if self.kind == "gauss_markov" else np.zeros(0)
        return WaterState(0, values)

    def _uniform_velocity(self, state: WaterState) -> np.ndarray:
        if self.kind == "constant":
            return np.array(self.config.velocity_inertial, dtype=float)
        if self.kind == "gauss_markov":
            speed, h, v = state.values[0], math.radians(state.values[1]), math.radians(state.values[2])
            return speed * np.array([math.cos(v) * math.cos(h), math.cos(v) * math.sin(h), math.sin(v)])
        return np.zeros(3)

    def draws(self, period: int) -> np.ndarray:
        """The three standard normal draws of a period, (3,): from the seed and the index alone.

        They come in blocks of ``DRAW_BLOCK`` periods, each from its own generator seeded with
        [seed, block]: a replay from any period draws the same numbers, at a fraction of a
        generator's set-up per period (the last block is kept, a memo, not state).
        """
        block, k = divmod(period, DRAW_BLOCK)
        if block != self._block_index:
            self._block = np.random.default_rng([self._seed, block]).standard_normal((DRAW_BLOCK, 3))
            self._block_index = block
        return self._block[k]

    def advance(self, state: WaterState) -> tuple[WaterState, np.ndarray]:
        """One period: (the state after it, the uniform part (2, 3) of the field during it)."""
        uniform = np.zeros((2, 3))
        uniform[0] = self._uniform_velocity(state)
        if self.kind != "gauss_markov":
            return WaterState(state.period + 1, state.values), uniform
        x = self._mean + self._decay * (state.values - self._mean) + self._noise * self.draws(state.period)
        after = WaterState(state.period + 1, np.clip(x, self._lo, self._hi))
        uniform[1] = (self._uniform_velocity(after) - uniform[0]) / self.dt
        return after, uniform

    def velocity(self, state: WaterState, z: float) -> np.ndarray:
        """v_c in F_0 [m/s] at a vehicle at height z [m] (F_0, z up), (3,)."""
        if self.profile.shape[0] == 0:  # flow's arithmetic without a profile: u + 0 * 0 (a -0.0 becomes 0.0)
            return self._uniform_velocity(state) + 0.0
        out = np.empty((3, 3))
        uniform = np.zeros((2, 3))
        uniform[0] = self._uniform_velocity(state)
        flow(uniform, self.profile, 0.0, z, 0.0, out)
        return out[0].copy()
