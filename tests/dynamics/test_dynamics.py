"""Dynamics of eq. 2.125/2.126 against the naive transcription, pinocchio, and their structure."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
import thesis_sums as ts
from conftest import random_state

import uvms.model as um
from uvms import kinematics
from uvms.dynamics import bodies, rigid, total
from uvms.geometry.quaternion import xi_to_pin
from uvms.integrator import state_derivative

N_STATES = 60


def rel(a, b):
    return np.abs(a - b).max() / max(np.abs(b).max(), 1e-300)


@pytest.fixture(scope="module", params=um.list_models())
def model(request: pytest.FixtureRequest) -> um.Model:
    """Each shipped model: the kernels take every size from the model (6 and 4 joints)."""
    return um.load_model(request.param)


@pytest.fixture(scope="module")
def states(model):
    rng = np.random.default_rng(20141)
    return [random_state(model, rng) for _ in range(N_STATES)]


def test_forward_dynamics_matches_thesis_sums(model, states, data):
    for xi, zeta, tau, vc in states:
        assert (
            rel(total.forward_dynamics(model, data, xi, zeta, tau, vc), ts.forward_dynamics(model, xi, zeta, tau, vc))
            < 1e-8
        )


def test_mass_matrix_and_restoring_forces_match_thesis_sums(model, states, data):
    for xi, zeta, _, vc in states:
        naive = ts.terms(model, xi, zeta, vc)
        assert rel(total.mass_matrix(model, data, xi), naive["M"]) < 1e-8
        assert rel(total.restoring_forces(model, data, xi), naive["N"]) < 1e-8


def test_dynamics_terms_match_thesis_sums(model, states, data):
    for xi, zeta, _, vc in states:
        naive = ts.terms(model, xi, zeta, vc)
        T = total.dynamics_terms(model, data, xi, zeta, vc)
        assert rel(T.D, naive["D"]) < 1e-8
        assert rel(T.Xi, naive["Xi"]) < 1e-8 if np.any(vc) else np.abs(T.Xi).max() < 1e-9
        # C is not unique: compare what it does to zeta
        assert rel(T.C @ zeta, naive["C"] @ zeta) < 1e-8


def test_terms_reproduce_forward_dynamics(model, states, data):
    for xi, zeta, tau, vc in states:
        T = total.dynamics_terms(model, data, xi, zeta, vc)
        zd = total.forward_dynamics(model, data, xi, zeta, tau, vc)
        assert rel(T.M @ zd + T.C @ zeta + T.D @ zeta + T.N + T.Xi, tau) < 1e-9


def test_inverse_dynamics_inverts_forward_dynamics(model, states, data):
    for xi, zeta, tau, vc in states:
        zd = total.forward_dynamics(model, data, xi, zeta, tau, vc)
        assert rel(total.inverse_dynamics(model, data, xi, zeta, zd, vc), tau) < 1e-9


def test_rigid_body_part_is_pinocchio_on_a_separate_data(model, states):
    data = model.pin_model.createData()
    for xi, zeta, _, _ in states[:10]:
        q = xi_to_pin(xi, np.empty(model.nq))
        naive = ts.terms(model, xi, zeta, np.zeros(3))
        assert rel(pin.crba(model.pin_model, data, q), naive["M_RB"]) < 1e-10
        # aba on its own Data agrees with inv(crba) (pinocchio cross-checking itself)
        tau = np.arange(float(model.nv))
        a = pin.aba(model.pin_model, data, q, zeta, tau)
        M = pin.crba(model.pin_model, data, q)
        assert rel(a, np.linalg.solve(M, tau - pin.rnea(model.pin_model, data, q, zeta, np.zeros(model.nv)))) < 1e-9


def test_compiled_rigid_body_equals_pinocchio(model, states, data):
    """The integrator's compiled rigid-body terms (no pinocchio) match CRBA and RNEA."""
    M = np.empty((model.nv, model.nv))
    b = np.empty(model.nv)
    for xi, zeta, _, _ in states[:20]:
        bodies.bias(
            model.chain, model.body_array, model.added_mass_origin, model.env,
            xi, zeta, np.zeros((3, 3)), model.rigid_inertia_origin, True, M, b,
        )  # fmt: skip
        M_pin, b_pin = np.empty_like(M), np.empty_like(b)
        bodies.bias(
            model.chain, model.body_array, model.added_mass_origin, model.env,
            xi, zeta, np.zeros((3, 3)), model.rigid_inertia_origin, False, M_pin, b_pin,
        )  # fmt: skip
        q = xi_to_pin(xi, np.empty(model.nq))
        M_pin += rigid.mass_matrix(model, data, q)
        b_pin += rigid.coriolis_force(model, data, q, zeta)
        assert rel(M, M_pin) < 1e-12
        assert rel(b, b_pin) < 1e-11
        # total.mass_matrix, the loop's M without pinocchio (the hard stops), on its own path
        assert rel(total.mass_matrix(model, model.create_data(), xi), M_pin) < 1e-12


@pytest.mark.parametrize("changing", [False, True])
def test_the_smcs_products_are_pinocchios_matrices_and_the_terms(model, states, changing):
    """``bodies.products`` (the loop's SMC) against pinocchio on a separate Data and ``bodies.terms``.

    C_RB is not unique (any C with C zeta = the bias); the SMC multiplies it by zeta_s, not
    zeta, so it must be pinocchio's ``computeCoriolisMatrix`` (M_RB_dot - 2 C_RB skew, eq. 2.93)
    times any vector, not only times zeta; with water that accelerates, Xi has its rate terms.
    """
    data = model.pin_model.createData()
    rng = np.random.default_rng(7)
    nv = model.nv
    out = np.empty((5, nv))
    M_A, C_A, D, N, Xi = np.empty((nv, nv)), np.empty((nv, nv)), np.empty((nv, nv)), np.empty(nv), np.empty(nv)
    for xi, zeta, _, vc in states[:20]:
        flow = np.zeros((3, 3))
        flow[0] = vc
        if changing:
            flow[1:] = rng.normal(size=(2, 3))
        u, a = rng.normal(size=nv), rng.normal(size=nv)
        arrays = (model.chain, model.body_array, model.added_mass_origin, model.env)
        bodies.products(*arrays, model.rigid_inertia_origin, xi, zeta, flow, u, a, out)
        bodies.terms(*arrays, xi, zeta, flow, M_A, C_A, D, N, Xi)
        q = xi_to_pin(xi, np.empty(model.nq))
        M_RB = pin.crba(model.pin_model, data, q)
        C_RB = pin.computeCoriolisMatrix(model.pin_model, data, q, zeta)
        for row, expected in enumerate([(M_RB + M_A) @ a, (C_RB + C_A) @ u, D @ u, N, Xi]):
            assert rel(out[row], expected) < 1e-11, row
        assert rel(out[1], (C_RB + C_A) @ zeta) > 1e-3  # u is not zeta: the C of the product is checked


def test_integrator_derivative_equals_forward_dynamics(model, states, data):
    for xi, zeta, tau, vc in states:
        xd, zd = state_derivative(model, xi, zeta, tau, vc)
        assert rel(zd, total.forward_dynamics(model, data, xi, zeta, tau, vc)) < 1e-10
        assert rel(xd, kinematics.analytic_jacobian(xi) @ zeta) < 1e-12


def test_mass_matrix_symmetric_positive_definite(model, states, data):
    for xi, *_ in states:
        M = total.mass_matrix(model, data, xi)
        assert np.array_equal(M, M.T) or rel(M, M.T) < 1e-14
        assert np.linalg.eigvalsh(M)[0] > 0.0


def test_mass_matrix_depends_on_joints_only(model, states, data):
    xi, *_ = states[0]
    moved = xi.copy()
    moved[0:7] = [10.0, -3.0, 2.0, *(np.array([0.3, -0.5, 0.2, 0.8]) / np.linalg.norm([0.3, -0.5, 0.2, 0.8]))]
    assert rel(total.mass_matrix(model, data, moved), total.mass_matrix(model, data, xi)) < 1e-13


@pytest.mark.parametrize("with_current", [False, True])
def test_mdot_minus_2c_is_skew_symmetric(model, states, with_current, data):
    h = 1e-6
    for xi, zeta, _, vc in states[:20]:
        vc = vc if with_current else np.zeros(3)
        xp, xm = xi.copy(), xi.copy()
        xp[7:] += h * zeta[6:]
        xm[7:] -= h * zeta[6:]
        M_dot = (total.mass_matrix(model, data, xp) - total.mass_matrix(model, data, xm)) / (2 * h)
        S = M_dot - 2 * total.dynamics_terms(model, data, xi, zeta, vc).C
        assert np.abs(S + S.T).max() < 1e-6 * max(np.abs(S).max(), 1.0)
        assert np.abs(S).max() > 1e-3  # the property is not met trivially


def test_damping_positive_definite_and_dissipative(model, states, data):
    for xi, zeta, _, vc in states[:20]:
        D = total.dynamics_terms(model, data, xi, zeta, vc).D
        assert np.linalg.eigvalsh(0.5 * (D + D.T))[0] > 0.0


def test_no_current_means_no_xi_term(model, states, data):
    for xi, zeta, *_ in states[:10]:
        assert np.abs(total.dynamics_terms(model, data, xi, zeta, np.zeros(3)).Xi).max() == 0.0


def test_added_mass_matrix_matches_thesis_sum(model, states, data):
    """M_A (eq. 2.100) separately: M - M_RB of the library against the naive sum."""
    for xi, zeta, _, vc in states[:10]:
        naive = ts.terms(model, xi, zeta, vc)
        T = total.dynamics_terms(model, data, xi, zeta, vc)
        assert rel(T.M - naive["M_RB"], naive["M_A"]) < 1e-10


def test_the_jacobian_rate_pass_is_the_formed_jacobian_rate(model, states):
    """``bodies._jdot_times``: J_i0_dot x without forming J_i0_dot, and J x, against ``dh.jacobian_derivatives``.

    J x must be :func:`bodies._matvec_J`'s to the bit (the plant takes it from this pass), J_dot x
    and W_0 (the joints' share of the body twist) the formed derivative's to rounding.
    """
    n, nv = model.n_joints, model.nv
    J, Jd = np.empty((n + 1, 6, nv)), np.empty((n + 1, 6, nv))
    P, W, out, Jx = np.empty(6), np.empty(6), np.empty(6), np.empty(6)
    rng = np.random.default_rng(5)
    for xi, zeta, _, _ in states[:20]:
        kinematics.dh.jacobians(model.chain, xi[7:], J)
        kinematics.dh.jacobian_derivatives(J, zeta[6:], Jd)
        x = rng.normal(size=nv)
        for i in range(n + 1):
            ncol = 6 + i
            bodies._jdot_times(J[i], zeta[6:], x, ncol, P, W, out)
            bodies._matvec_J(J[i], x, ncol, Jx)
            assert np.array_equal(P, Jx)
            assert np.abs(out - Jd[i] @ x).max() <= 1e-12 * max(1.0, np.abs(Jd[i]).max() * np.abs(x).max())
            assert np.allclose(W, J[i][:, 6:] @ zeta[6:], rtol=0, atol=1e-13)


@pytest.mark.parametrize("column", [bodies.DAMPING_LINEAR, bodies.DAMPING_QUADRATIC_ANGULAR])
def test_the_stiffness_bounds_mass_and_damping_are_the_body_terms(model, states, column):
    """The substep bound's M and unit D (``Model.stiffness``: the plant's stage, D its odd part) against the terms."""
    nv = model.nv
    only = model.body_array.copy()
    only[:, bodies.DAMPING_LINEAR] = 0.0
    only[:, bodies.DAMPING_QUADRATIC] = 0.0
    only[:, column] = model.body_array[:, column]
    unit = only.copy()  # |V| = 1: the quadratic coefficients act as linear ones
    unit[:, bodies.DAMPING_LINEAR] += unit[:, bodies.DAMPING_QUADRATIC]
    unit[:, bodies.DAMPING_QUADRATIC] = 0.0
    for xi, *_ in states[:10]:
        M, D = um._mass_and_unit_damping(model, only, xi)
        out = [np.empty((nv, nv)), np.empty((nv, nv)), np.empty((nv, nv)), np.empty(nv), np.empty(nv)]
        bodies.terms(model.chain, unit, model.inertia_origin, model.env, xi, np.zeros(nv), np.zeros((3, 3)), *out)
        assert rel(M, out[0]) < 1e-12
        assert rel(D, out[2]) < 1e-12
