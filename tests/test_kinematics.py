"""Kinematics (eqs. 2.29-2.50) against finite differences on SE(3), DH products and pinocchio."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
import thesis_sums as ts
from conftest import random_state

from uvms import quaternion
from uvms.dynamics import chain

H = 1e-6


@pytest.fixture(scope="module")
def states(model):
    rng = np.random.default_rng(7)
    return [random_state(model, rng) for _ in range(25)]


def moved(xi, zeta, t):
    """Xi after moving for time t at constant body twist nu and joint rates: g_0b exp(t nu^), q + t q_dot."""
    g = pin.SE3(quaternion.rotation_matrix(xi[3:7]), xi[0:3]) * pin.exp6(pin.Motion(t * zeta[0:6]))
    out = np.empty(13)
    out[0:3] = g.translation
    out[3:7] = quaternion.from_rotation(g.rotation)
    if out[3:7] @ xi[3:7] < 0:
        out[3:7] *= -1
    out[7:] = xi[7:] + t * zeta[6:]
    return out


def body_twist_fd(g_of_xi, xi, zeta):
    """Central difference of log(g(0)^-1 g(+-h)) / h on SE(3)."""
    g0 = pin.SE3(g_of_xi(xi))
    gp = pin.SE3(g_of_xi(moved(xi, zeta, H)))
    gm = pin.SE3(g_of_xi(moved(xi, zeta, -H)))
    return (pin.log6(g0.inverse() * gp).vector - pin.log6(g0.inverse() * gm).vector) / (2 * H)


def test_ee_jacobian_matches_finite_differences_on_se3(model, states):
    for xi, zeta, *_ in states:
        fd = body_twist_fd(model.ee_pose, xi, zeta)
        assert np.abs(model.ee_jacobian(xi) @ zeta - fd).max() < 1e-6 * max(1.0, np.abs(fd).max())


def test_every_body_jacobian_matches_finite_differences(model, states):
    for xi, zeta, *_ in states[:10]:
        J = model.body_jacobians(xi)
        for i in range(7):
            fd = body_twist_fd(lambda x, i=i: model.body_poses(x)[i], xi, zeta)
            assert np.abs(J[i] @ zeta - fd).max() < 1e-6 * max(1.0, np.abs(fd).max()), f"body {i}"


def test_ee_jacobian_is_the_last_body_jacobian(model, states):
    for xi, *_ in states:
        assert np.allclose(model.ee_jacobian(xi), model.body_jacobians(xi)[6], atol=1e-14)


def test_jacobians_match_thesis_construction(model, states):
    for xi, *_ in states:
        Js, _ = ts.jacobians(model, xi[7:])
        J = model.body_jacobians(xi)
        for i in range(7):
            assert np.abs(J[i] - Js[i]).max() < 1e-12


def test_ee_pose_is_the_product_of_dh_transforms(model, states):
    for xi, *_ in states:
        g = np.eye(4)
        g[:3, :3] = ts.quat_R(xi[3:7])
        g[:3, 3] = xi[:3]
        g_be = np.eye(4)
        for i in range(6):
            g_be = g_be @ ts.dh(model.dh_a[i], model.dh_d[i], model.dh_alpha[i], xi[7 + i])
        assert np.abs(model.ee_pose_in_vehicle(xi) - g_be).max() < 1e-12
        assert np.abs(model.ee_pose(xi) - g @ g_be).max() < 1e-12


def test_compiled_chain_matches_pinocchio(model, states):
    R_b, p_b = np.empty((7, 3, 3)), np.empty((7, 3))
    J, Jd = np.empty((7, 6, 12)), np.empty((7, 6, 12))
    for xi, zeta, *_ in states:
        poses = model.body_poses(xi)
        chain.poses(model.dh, xi[7:].copy(), R_b, p_b)
        g_0b = poses[0]
        for i in range(7):
            g_bi = np.linalg.inv(g_0b) @ poses[i]
            assert np.abs(R_b[i] - g_bi[:3, :3]).max() < 1e-12
            assert np.abs(p_b[i] - g_bi[:3, 3]).max() < 1e-12
        chain.body_jacobians(R_b, p_b, J)
        assert np.abs(J - model.body_jacobians(xi)).max() < 1e-12
        # J_dot against a central difference of J along q_dot
        chain.jacobian_derivatives(J, zeta[6:].copy(), Jd)
        Jp, Jm = np.empty_like(J), np.empty_like(J)
        for sign, out in ((1, Jp), (-1, Jm)):
            chain.poses(model.dh, xi[7:] + sign * H * zeta[6:], R_b, p_b)
            chain.body_jacobians(R_b, p_b, out)
        assert np.abs(Jd - (Jp - Jm) / (2 * H)).max() < 1e-6


def test_analytic_jacobian_maps_zeta_to_xi_dot(model, states):
    for xi, zeta, *_ in states:
        fd = (moved(xi, zeta, H) - moved(xi, zeta, -H)) / (2 * H)
        assert np.abs(model.analytic_jacobian(xi) @ zeta - fd).max() < 1e-6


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
