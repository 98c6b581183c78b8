"""Rotations and rigid motions (uvms.geometry): products, conversions, exp and log.

exp and log are checked against pinocchio's (an independent implementation), against finite
differences of the rotation, and at known angles, near 0 and near pi included, where the
arccos of the trace loses half the digits.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
import thesis_sums as ts
from conftest import random_state

from uvms.geometry import quaternion, se3, so3

H = 1e-6


@pytest.fixture(scope="module")
def states(model):
    rng = np.random.default_rng(7)
    return [random_state(model, rng) for _ in range(25)]


def unit(rng, n=3):
    v = rng.normal(size=n)
    return v / np.linalg.norm(v)


def test_quaternion_order_conversion_round_trips(model, states):
    for xi, *_ in states:
        q = quaternion.xi_to_pin(xi, np.empty(13))
        assert np.array_equal(quaternion.pin_to_xi(q), xi)
        # pinocchio reads the same rotation from its xyzw slot as R(Q) from the scalar-first one
        R_pin = pin.Quaternion(q[6], q[3], q[4], q[5]).toRotationMatrix()
        assert np.abs(R_pin - quaternion.rotation_matrix(xi[3:7])).max() < 1e-14


def test_quaternion_helpers(model):
    rng = np.random.default_rng(3)
    for _ in range(20):
        a, b = rng.normal(size=4), rng.normal(size=4)
        a, b = a / np.linalg.norm(a), b / np.linalg.norm(b)
        R = quaternion.rotation_matrix
        assert np.abs(R(quaternion.product(a, b)) - R(a) @ R(b)).max() < 1e-14
        assert np.abs(R(quaternion.from_rotation(R(a))) - R(a)).max() < 1e-14
        rpy = rng.uniform([-3, -1.5, -3], [3, 1.5, 3])
        assert np.abs(quaternion.to_rpy(R(quaternion.from_rpy(*rpy))) - rpy).max() < 1e-12
        # eq. 2.8: Q_dot = T_Q(Q) omega for a body angular velocity omega
        w = rng.normal(size=3)
        Rp = R(a) @ pin.exp3(H * w)
        Rm = R(a) @ pin.exp3(-H * w)
        Qp, Qm = quaternion.from_rotation(Rp), quaternion.from_rotation(Rm)
        Qp *= np.sign(Qp @ a)
        Qm *= np.sign(Qm @ a)
        assert np.abs(quaternion.T_Q(a) @ w - (Qp - Qm) / (2 * H)).max() < 1e-8


def test_hat_cross_and_adjoints_match_the_thesis_sums():
    rng = np.random.default_rng(4)
    for _ in range(20):
        w, x = rng.normal(size=3), rng.normal(size=3)
        assert np.array_equal(so3.hat(w), ts.hat(w))
        assert np.allclose(so3.hat(w) @ x, np.cross(w, x), rtol=0, atol=1e-14)
        assert np.allclose(so3.cross(w, x), np.cross(w, x), rtol=0, atol=1e-14)
        g = np.eye(4)
        g[0:3, 0:3], g[0:3, 3] = pin.exp3(w), x
        assert np.allclose(se3.adjoint(g), pin.SE3(g).action, rtol=0, atol=1e-14)
        assert np.allclose(se3.adjoint_inverse(g) @ se3.adjoint(g), np.eye(6), rtol=0, atol=1e-13)
        a, b, out = rng.normal(size=6), rng.normal(size=6), np.empty(6)
        se3.motion_cross(a, b, out)
        assert np.allclose(out, (pin.Motion(a).cross(pin.Motion(b))).vector, rtol=0, atol=1e-14)


def test_homogeneous_is_pinocchios_placement_of_a_pose():
    """se3.homogeneous([p, Q]) against pinocchio's SE3 from its (xyzw) quaternion, unit or not."""
    rng = np.random.default_rng(6)
    for scale in (1.0, 2.5):
        Q = rng.normal(size=4)
        Q *= scale / np.linalg.norm(Q)
        p = rng.normal(size=3)
        g = se3.homogeneous(np.concatenate([p, Q]))
        ref = pin.XYZQUATToSE3(np.concatenate([p, Q[1:4], Q[0:1]]) / np.r_[1, 1, 1, [scale] * 4]).homogeneous
        assert np.allclose(g, ref, rtol=0, atol=1e-14)


def test_exp_and_log_agree_with_pinocchio_at_random_rotations():
    rng = np.random.default_rng(5)
    out, Q = np.empty(3), np.empty(4)
    for _ in range(200):
        w = unit(rng) * rng.uniform(0.0, np.pi - 1e-3)
        R = so3.exp(w)
        assert np.abs(R - pin.exp3(w)).max() < 1e-14
        so3.log(R, out)
        assert np.abs(out - w).max() < 1e-13
        quaternion.exp(w, Q)
        assert np.isclose(np.linalg.norm(Q), 1.0, rtol=0, atol=1e-15)
        quaternion.log(-Q, out)  # -Q is the same rotation
        assert np.abs(out - w).max() < 1e-14


@pytest.mark.parametrize("angle", [0.0, 1e-300, 1e-12, 1e-8, 1e-4, 0.5, np.pi / 2, np.pi - 1e-4, np.pi - 1e-8, np.pi])
def test_log_is_exact_at_known_angles(angle):
    rng = np.random.default_rng(6)
    out = np.empty(3)
    for _ in range(10):
        axis = unit(rng)
        w = angle * axis
        # R built by hand (Rodrigues with the exact sine and cosine of the angle), not by so3.exp
        K = so3.hat(axis)
        R = np.eye(3) + np.sin(angle) * K + (1.0 - np.cos(angle)) * K @ K
        so3.log(R, out)
        if angle < np.pi - 1e-6:
            assert np.abs(out - w).max() <= 4e-16 * max(angle, 1.0) + 1e-16 * angle, (angle, out, w)
        else:  # near pi the rotation by +-pi about the axis is the same: the angle is determined, the sign not
            assert abs(np.linalg.norm(out) - angle) < 1e-12
            assert min(np.abs(out - w).max(), np.abs(out + w).max()) < 1e-7
        Q = np.array([np.cos(angle / 2), *(np.sin(angle / 2) * axis)])
        quaternion.log(Q, out)
        assert np.abs(out - w).max() <= 4e-16 * max(angle, 1.0) + 1e-16 * angle
        assert abs(quaternion.angle_between(np.array([1.0, 0, 0, 0]), Q) - angle) <= 4e-16 * max(angle, 1.0)


def test_the_trace_formula_it_replaces_loses_half_the_digits_near_zero():
    angle = 1e-7
    R = so3.exp(np.array([angle, 0.0, 0.0]))
    by_trace = np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0))
    out = np.empty(3)
    so3.log(R, out)
    assert abs(by_trace - angle) > 1e-10  # what pose_error computed before
    assert abs(out[0] - angle) < 1e-22


def test_exp_derivative_is_the_body_angular_velocity():
    # d/dt exp((w + t dw)^) at t = 0, seen from the body: the right Jacobian of SO(3) times dw,
    # J_r(w) = I - (1 - cos th)/th^2 w^ + (th - sin th)/th^3 w^2
    rng = np.random.default_rng(9)
    out = np.empty(3)
    for angle in (1e-5, 0.3, 2.0, 3.1):
        w, dw = unit(rng) * angle, rng.normal(size=3)
        W, th = so3.hat(w), angle
        J_r = np.eye(3) - (1 - np.cos(th)) / th**2 * W + (th - np.sin(th)) / th**3 * W @ W
        R0 = so3.exp(w)
        so3.log(R0.T @ so3.exp(w + H * dw), out)
        plus = out.copy()
        so3.log(R0.T @ so3.exp(w - H * dw), out)
        assert np.abs((plus - out) / (2 * H) - J_r @ dw).max() < 1e-8
        # and log inverts exp to first order along dw: d log(exp(w + t dw)) / dt = dw
        so3.log(so3.exp(w + H * dw), plus)
        so3.log(so3.exp(w - H * dw), out)
        assert np.abs((plus - out) / (2 * H) - dw).max() < 1e-7
