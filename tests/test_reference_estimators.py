"""The estimators against independent references (issue 17 item 1, estimators).

The model is written out in `test_reference_flights` (eqs 1-3 with drag and disturbances,
its hover linearization, Jacobian and noise input matrix G); nothing here is computed by
the package's own discretization, Van Loan or Riccati code except the values under test.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.integrate
import scipy.linalg
from reference_model import hover_model, jacobian, noise_input, rhs

from pvtol_design.controllers.estimators import (
    NOISE_COLUMNS,
    ExtendedKalmanFilter,
    KalmanFilter,
    Measurements,
    expm,
    van_loan,
)
from pvtol_design.model.params import PVTOLParams

PARAMS = PVTOLParams(mass=1.3, gravity=1.1, inertia=0.8, arm_length=0.9)
DRAG = 0.25
TS = 0.02
# A non-diagonal W, so that a G with swapped or missing columns shows.
W = np.array([[0.02, 0.004, 0.001], [0.004, 0.03, -0.002], [0.001, -0.002, 0.01]])
R = np.diag([1e-4, 1e-4, 2.5e-5])
U = np.finfo(float).eps


def _meas():
    return Measurements(("x", "y", "theta"), R, TS)


def test_the_noise_enters_through_the_disturbance_inputs():
    """G written out from the model: d_x and d_y are forces on the centre of mass (xdot' and
    ydot' gain d / m), d_tau a torque (thetadot' gains d_tau / I); no noise on the positions or
    the angle. Qc = G W G^T for both filters, also for a non-unit vehicle."""
    g = noise_input(PARAMS)
    assert g[1, 0] == 1 / 1.3 and g[3, 1] == 1 / 1.3 and g[5, 2] == 1 / 0.8
    assert np.count_nonzero(g) == 3
    qc = g @ W @ g.T
    for filt in (KalmanFilter(PARAMS, DRAG, _meas(), W), ExtendedKalmanFilter(PARAMS, DRAG, _meas(), W)):
        np.testing.assert_allclose(filt.Qc, qc, rtol=1e-15, atol=0)
        np.testing.assert_allclose(filt.B[:, NOISE_COLUMNS], g, rtol=1e-15, atol=0)
    # the rows of the positions and the angle carry no noise
    assert np.all(qc[[0, 2, 4]] == 0) and np.all(qc[:, [0, 2, 4]] == 0)


def test_the_hover_model_is_the_written_out_one():
    """A, B (f, tau) of the filters == the hover linearization with drag written out."""
    a, b = hover_model(DRAG, PARAMS)
    kf = KalmanFilter(PARAMS, DRAG, _meas(), W)
    np.testing.assert_allclose(kf.A, a, rtol=1e-15, atol=0)
    np.testing.assert_allclose(kf.B[:, :2], b, rtol=1e-15, atol=0)


@pytest.mark.parametrize("theta", [0.0, 0.7])
def test_van_loan_against_a_quadrature_of_the_integral(theta):
    """Qd = int_0^Ts e^{A s} Qc e^{A^T s} ds: `van_loan` against scipy's adaptive quad_vec
    (epsrel 1e-13) of the integrand built with scipy.linalg.expm, for the hover A and for the
    Jacobian at theta = 0.7 rad. The integral is well conditioned (a sum of positive
    semidefinite terms): both sides are accurate to ~1e3 u relative of ||Qd||, so rtol 1e-11."""
    a = jacobian(np.array([0, 0.3, 0, -0.2, theta, 0.1]), 1.6, 0.2, DRAG, PARAMS)
    g = noise_input(PARAMS)
    qc = g @ W @ g.T
    quad, _ = scipy.integrate.quad_vec(lambda s: scipy.linalg.expm(a * s) @ qc @ scipy.linalg.expm(a * s).T,
                                       0.0, TS, epsabs=0, epsrel=1e-13)
    phi, qd = van_loan(a, qc, TS)
    np.testing.assert_allclose(qd, quad, rtol=0, atol=1e-11 * np.abs(quad).max())
    np.testing.assert_allclose(phi, scipy.linalg.expm(a * TS), rtol=0, atol=1e-14)


def test_kf_gain_against_the_discrete_riccati_equation():
    """K, P_pred, Ad, Bd, Qd of the KF against scipy's solve_discrete_are on the model
    assembled here: A, B written out, discretized with scipy.linalg.expm (ZOH), Qd by
    quad_vec. Tolerance: the DARE's relative condition number kappa (estimated by a relative
    perturbation 1e-6 of Qd) times u, times 1e3 for the solvers' constants."""
    a, b = hover_model(DRAG, PARAMS)
    big = np.zeros((8, 8))
    big[:6, :6], big[:6, 6:] = a, b
    ex = scipy.linalg.expm(big * TS)
    ad, bd = ex[:6, :6], ex[:6, 6:]
    g = noise_input(PARAMS)
    qc = g @ W @ g.T
    qd, _ = scipy.integrate.quad_vec(lambda s: scipy.linalg.expm(a * s) @ qc @ scipy.linalg.expm(a * s).T,
                                     0.0, TS, epsabs=0, epsrel=1e-13)
    c = np.eye(6)[[0, 2, 4]]
    p = scipy.linalg.solve_discrete_are(ad.T, c.T, qd, R)
    p2 = scipy.linalg.solve_discrete_are(ad.T, c.T, qd * (1 + 1e-6), R)
    kappa = np.linalg.norm(p2 - p) / (1e-6 * np.linalg.norm(p))
    rtol = 1e3 * max(kappa, 1.0) * U
    assert rtol < 1e-9
    k = p @ c.T @ np.linalg.inv(c @ p @ c.T + R)
    kf = KalmanFilter.design(PARAMS, DRAG, _meas(), W)
    np.testing.assert_allclose(kf.Ad, ad, rtol=0, atol=1e-14)
    np.testing.assert_allclose(kf.Bd, bd, rtol=0, atol=1e-14 * np.abs(bd).max())
    np.testing.assert_allclose(kf.Qd, qd, rtol=0, atol=1e-11 * np.abs(qd).max())
    np.testing.assert_allclose(kf.P_pred, p, rtol=0, atol=rtol * np.abs(p).max())
    np.testing.assert_allclose(kf.K, k, rtol=0, atol=rtol * np.abs(k).max())
    # the KF's prediction: Ad x + Bd (u - u_hover), with u_hover = (m g, 0)
    state = kf.start(np.array([0.1, 0.2, 1.0, -0.1, 0.05, 0.02]))
    kf.correct(state, np.array([0.12, 1.01, 0.04]))
    filtered = state.mean[:, 0].copy()
    u = np.array([1.5, 0.1])
    kf.predict(state, u)
    np.testing.assert_allclose(state.mean[:, 0], ad @ filtered + bd @ (u - [1.3 * 1.1, 0.0]), rtol=0, atol=1e-15)


def test_ekf_one_period_against_an_accurate_ode_solution():
    """The EKF's prediction over one period: the mean against solve_ivp (DOP853, rtol 1e-12)
    of the written-out model with (f, tau) held and no disturbance, from a filtered estimate
    far from hover (theta = 0.6 rad, speeds ~1). Its own RK4 (4 steps of h = 5 ms) has local
    error ~ h^5 |x^(5)| / 120 ~ 3e-14 per step for derivatives of O(1): bound 1e-11.
    Its covariance: Phi P Phi^T + Qd with Phi = expm(J Ts) of the written-out Jacobian at the
    filtered estimate, Qd by quad_vec (rtol 1e-11 of ||P||, as for van_loan above)."""
    ekf = ExtendedKalmanFilter(PARAMS, DRAG, _meas(), W)
    prior = np.array([0.4, 0.9, 2.0, -0.7, 0.6, -0.8])
    p0 = np.diag([0.01, 0.02, 0.01, 0.02, 0.005, 0.01]) + 0.001
    state = ekf.start(prior, p0)
    ekf.correct(state, np.array([0.45, 1.97, 0.62]))
    xf, pf = state.mean[:, 0].copy(), state.covariance[0].copy()
    u = np.array([1.8, -0.3])
    ekf.predict(state, u)
    sol = scipy.integrate.solve_ivp(lambda t, x: rhs(x, u[0], u[1], np.zeros(3), DRAG, PARAMS), (0, TS), xf,
                                    method="DOP853", rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(state.mean[:, 0], sol.y[:, -1], rtol=0, atol=1e-11)
    jac = jacobian(xf, u[0], u[1], DRAG, PARAMS)
    phi = scipy.linalg.expm(jac * TS)
    g = noise_input(PARAMS)
    qd, _ = scipy.integrate.quad_vec(lambda s: scipy.linalg.expm(jac * s) @ g @ W @ g.T @ scipy.linalg.expm(jac * s).T,
                                     0.0, TS, epsabs=0, epsrel=1e-13)
    expected = phi @ pf @ phi.T + qd
    np.testing.assert_allclose(state.covariance[0], expected, rtol=0, atol=1e-11 * np.abs(expected).max())
    # the correction: Joseph form with K = P C^T (C P C^T + R)^-1 from the prior p0
    c = np.eye(6)[[0, 2, 4]]
    k = p0 @ c.T @ np.linalg.inv(c @ p0 @ c.T + R)
    np.testing.assert_allclose(xf, prior + k @ (np.array([0.45, 1.97, 0.62]) - c @ prior), rtol=0, atol=1e-14)
    np.testing.assert_allclose(pf, (np.eye(6) - k @ c) @ p0 @ (np.eye(6) - k @ c).T + k @ R @ k.T,
                               rtol=0, atol=1e-13 * np.abs(p0).max())


def test_ekf_default_prior_is_the_hover_kfs_steady_state():
    """Without P0 the EKF starts with the hover KF's P_pred (the DARE solution above)."""
    ekf = ExtendedKalmanFilter(PARAMS, DRAG, _meas(), W)
    kf = KalmanFilter(PARAMS, DRAG, _meas(), W)
    np.testing.assert_array_equal(ekf.start(np.zeros(6)).covariance[0], kf.P_pred)


@pytest.mark.parametrize("norm", [0.5, 1.99, 3.98, 7.96, 15.9])
def test_expm_against_the_closed_form_of_a_damped_rotation(norm):
    """exp of [[-a, w], [-w, -a]] is e^{-a} [[cos w, sin w], [-sin w, cos w]]. One-norms a + w
    just below powers of 2 are where a scaling one squaring short leaves ||X|| ~ 2 and a
    Taylor remainder ~ 1.8^19 / 19! ~ 6e-13 (amplified by the squarings). exp of a normal
    matrix has relative condition number ~ ||A||, and each squaring doubles a relative
    rounding error: bound 100 u max(1, ||A||_1)."""
    a, w = 0.1 * norm, 0.9 * norm
    exact = np.exp(-a) * np.array([[np.cos(w), np.sin(w)], [-np.sin(w), np.cos(w)]])
    mine = expm(np.array([[-a, w], [-w, -a]]))
    assert np.abs(mine - exact).max() <= 100 * U * max(1.0, norm) * np.abs(exact).max()
