"""Measurements, the steady-state Kalman filter and the EKF (pvtol_design.controllers.estimators).

Every random draw comes from a numpy Generator with a fixed seed, so each test is
deterministic; the statistical tolerances are nevertheless derived from the sampling
distributions (comments at each test), not tuned to the seeds.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg
from scipy.integrate import solve_ivp

from pvtol_design.controllers import estimators as est
from pvtol_design.controllers.algorithms import make_controller
from pvtol_design.controllers.estimators import (
    HAT_STATES,
    ExtendedKalmanFilter,
    KalmanFilter,
    Measurements,
    estimator_block_state,
    make_estimator_block,
    make_flight_computer,
    van_loan,
)
from pvtol_design.model import numeric
from pvtol_design.model.params import PVTOLParams

PARAMS = PVTOLParams()
DRAG = 0.1
TS = 0.02
SIGMAS = (0.01, 0.01, 0.005)  # x [m], y [m], theta [rad]
PSD = (0.01, 0.01, 0.01)  # W of d_x, d_y, d_tau [N^2 s, N^2 s, (N m)^2 s]
#: Standard errors allowed for one Gaussian statistic: a two-sided 5-sigma event has
#: probability 5.7e-7, so even over the 21 entries of a covariance the chance that a
#: correct filter fails is < 1.2e-5 (the seeds are fixed, so the run is reproducible).
K_SIGMA = 5.0


def _measurements(scale: float = 1.0, names=("x", "y", "theta")) -> Measurements:
    sigmas = [scale * s for s in SIGMAS][: len(names)]
    return Measurements.from_sigmas(sigmas, names=names, sample_time=TS)


def _rk4_truth(x0, inputs, steps_per_sample=50):
    """The nonlinear open-air plant over the samples, (f, tau) held: fine RK4 (own code).

    h = Ts / 50 = 4e-4 s; RK4's global error is O(h^4 |d^5 s|) ~ 1e-13 for these O(1)
    motions, far below every tolerance (`test_truth_integrator` checks it against
    solve_ivp at rtol 1e-10).
    """
    rhs, p = numeric.open_air_rhs(), numeric.open_air_param_vector(PARAMS, DRAG)
    h = TS / steps_per_sample
    x, out = np.array(x0, dtype=float), [np.array(x0, dtype=float)]
    for u in inputs:
        d = np.concatenate([u, np.zeros((3, u.shape[1]))])
        for _ in range(steps_per_sample):
            k1 = rhs(x, d, p)
            k2 = rhs(x + h / 2 * k1, d, p)
            k3 = rhs(x + h / 2 * k2, d, p)
            k4 = rhs(x + h * k3, d, p)
            x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        out.append(x)
    return np.array(out)


def _run(filters, measurements, truth, inputs, xhat0, seed):
    """Filtered estimates of each filter on the same measurements, (steps, 6, N) each."""
    rng = np.random.default_rng(seed)
    states = [f.start(xhat0) for f in filters]
    out = [[] for _ in filters]
    for k, u in enumerate(inputs):
        z = measurements.sample(truth[k], rng)
        for f, s, o in zip(filters, states, out, strict=False):
            o.append(f.correct(s, z))
            f.predict(s, u)
    return [np.array(o) for o in out]


# --------------------------------------------------------------------------------------
# Measurements
# --------------------------------------------------------------------------------------


def test_measurements_matrices_and_labels():
    m = Measurements.from_sigmas((0.1, 0.2), names=("theta", "x"), sample_time=0.05)
    assert m.labels == ("theta_m", "x_m")
    np.testing.assert_array_equal(m.C @ np.arange(6.0), [4.0, 0.0])
    np.testing.assert_allclose(m.covariance, np.diag([0.01, 0.04]))
    assert m == Measurements(("theta", "x"), np.diag([0.1**2, 0.2**2]), 0.05)
    assert hash(m) == hash(Measurements(("theta", "x"), np.diag([0.1**2, 0.2**2]), 0.05))
    assert m != Measurements(("theta", "x"), np.diag([0.01, 0.05]), 0.05)
    assert Measurements().names == ("x", "y", "theta")


def test_measurement_noise_statistics():
    """z - C s has covariance R, also for a correlated, singular R.

    R = a a^T (rank 1) has two zero eigenvalues. The sample covariance S of N independent
    zero-mean Gaussian vectors has var(S_ij) = (R_ii R_jj + R_ij^2) / N (K_SIGMA of them
    allowed). Along a null vector of R there must be no noise but rounding: of the
    eigenvectors and of z - C s, ~ eps (|a| + |s|) |n| ~ 1e-14 for |s|, |n| <= 6 (the
    eigenvalues within rounding of 0 are set to 0; clipping them only at 0 would leave
    sqrt(1e-17) ~ 3e-9).
    """
    a = np.array([0.3, -0.1, 0.2])
    r = np.outer(a, a)
    m = Measurements(("x", "y", "theta"), r, TS)
    n = 20000
    state = np.random.default_rng(3).normal(size=(6, n))
    noise = m.sample(state, np.random.default_rng(4)) - m.C @ state
    s = noise @ noise.T / n
    se = np.sqrt((np.outer(np.diag(r), np.diag(r)) + r**2) / n)
    assert np.all(np.abs(s - r) <= K_SIGMA * se)
    null = np.cross(a, [1.0, 0.0, 0.0])
    assert np.max(np.abs(null @ noise)) < 1e-12
    one = m.sample(np.zeros(6), np.random.default_rng(5))
    assert one.shape == (3,)


# --------------------------------------------------------------------------------------
# Discretization and the steady-state filter
# --------------------------------------------------------------------------------------


def test_expm_against_scipy():
    """The numpy-only batched expm == scipy.linalg.expm on stacks of norms 0 .. 3.

    Both are backward stable (backward error ~ u); exp of these random matrices is well
    conditioned (relative condition number ~ ||A|| <= 3), so after the <= 2 squarings
    the forward difference is ~ 10 u: the bound is 1e3 u for the solvers' constants.
    """
    rng = np.random.default_rng(7)
    stack = rng.normal(size=(40, 12, 12)) / 12 * np.linspace(0.0, 3.0, 40)[:, None, None]
    mine, ref = est.expm(stack), scipy.linalg.expm(stack)
    rel = np.linalg.norm(mine - ref, axis=(1, 2)) / np.linalg.norm(ref, axis=(1, 2))
    assert np.max(rel) < 1e3 * np.finfo(float).eps, np.max(rel)
    np.testing.assert_array_equal(est.expm(np.zeros((6, 6))), np.eye(6))


def test_van_loan_against_quadrature():
    """Qd = int_0^Ts e^{As} Qc e^{A^T s} ds by Van Loan vs a composite Simpson rule.

    Simpson with 200 panels of the smooth integrand has error ~ Ts^5 / 200^4 |f''''| ~ 1e-17
    here; the comparison is limited by rounding (rtol 1e-10).
    """
    kf = KalmanFilter.design(PARAMS, DRAG, _measurements(), PSD)
    s = np.linspace(0.0, TS, 401)
    vals = np.array([scipy.linalg.expm(kf.A * t) @ kf.Qc @ scipy.linalg.expm(kf.A * t).T for t in s])
    weights = np.ones(401)
    weights[1:-1:2], weights[2:-1:2] = 4.0, 2.0
    quad = np.tensordot(weights, vals, axes=1) * (s[1] - s[0]) / 3
    np.testing.assert_allclose(kf.Qd, quad, rtol=1e-10, atol=1e-10 * np.abs(quad).max())
    phi, qd = van_loan(np.stack([kf.A, kf.A]), kf.Qc, TS)
    np.testing.assert_allclose(phi[1], kf.Ad, rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(qd[0], kf.Qd, rtol=1e-13, atol=1e-20)


def test_dlqe_convention_against_dare():
    """dlqe's P is the prior covariance and its L the predictor gain Ad K.

    scipy's solve_discrete_are(Ad^T, C^T, Qd, R) solves the filter DARE
    P = Ad P Ad^T - Ad P C^T (C P C^T + R)^{-1} C P Ad^T + Qd. Tolerance: both are computed
    by backward-stable solvers, so their relative difference is <= kappa u with kappa the
    condition number of the DARE, estimated below by a relative perturbation 1e-6 of Qd;
    the bound used is 1e3 kappa u (the 1e3 covers the constants of the solvers).
    """
    kf = KalmanFilter.design(PARAMS, DRAG, _measurements(), PSD)
    ad, c, qd, r = kf.Ad, kf.C, kf.Qd, kf.R
    p = scipy.linalg.solve_discrete_are(ad.T, c.T, qd, r)
    kappa = np.linalg.norm(scipy.linalg.solve_discrete_are(ad.T, c.T, qd * (1 + 1e-6), r) - p) / (
        1e-6 * np.linalg.norm(p)
    )
    rtol = 1e3 * max(kappa, 1.0) * np.finfo(float).eps
    assert rtol < 1e-9  # a well-conditioned design: the check below is meaningful
    s = c @ p @ c.T + r
    k_filter = p @ c.T @ np.linalg.inv(s)
    np.testing.assert_allclose(kf.P_pred, p, rtol=0, atol=rtol * np.abs(p).max())
    np.testing.assert_allclose(kf.K, k_filter, rtol=0, atol=rtol * np.abs(k_filter).max())
    np.testing.assert_allclose(kf.L, ad @ k_filter, rtol=0, atol=rtol * np.abs(k_filter).max())
    np.testing.assert_allclose(kf.P_filt, p - k_filter @ s @ k_filter.T, rtol=0, atol=rtol * np.abs(p).max())
    residual = ad @ kf.P_filt @ ad.T + qd - kf.P_pred  # P_pred = Ad P_filt Ad^T + Qd
    assert np.abs(residual).max() <= rtol * np.abs(p).max()
    np.testing.assert_allclose(np.sort_complex(kf.poles), np.sort_complex(np.linalg.eigvals(ad - kf.L @ c)), atol=1e-9)


def test_kalman_filter_error_covariance_monte_carlo():
    """The KF's a-posteriori (and prior) error covariance over N independent runs is P_filt.

    Truth: the exact discretized linear model x+ = Ad x + Bd (u - u_hover) + w, w ~ N(0, Qd),
    z = C x + v, v ~ N(0, R), with a known input sequence; the estimate starts with an error
    of covariance 25 P_pred, a transient that decays like |eig(Ad - L C)|^k (0.89^k: below
    1e-10 after 200 steps; the exact covariance recursion in the EstimatorState, checked to
    agree with P_filt, confirms it). At the last step the N errors are independent draws,
    so the sample covariance S = (1/N) sum e e^T has sd(S_ij) = sqrt((P_ii P_jj + P_ij^2) / N);
    every entry must be within K_SIGMA of them.
    """
    m = _measurements()
    kf = KalmanFilter.design(PARAMS, DRAG, m, PSD)
    n, steps = 20000, 200
    rng = np.random.default_rng(11)
    q_sqrt = est._psd_sqrt(kf.Qd)
    x = np.zeros((6, n))
    state = kf.start(x + est._psd_sqrt(25 * kf.P_pred) @ rng.normal(size=(6, n)), P0=25 * kf.P_pred)
    inputs = PARAMS.weight + 0.1 * np.sin(0.05 * np.arange(steps))[:, None] * np.array([1.0, 0.3])
    inputs[:, 1] -= PARAMS.weight
    for k in range(steps):
        z = m.sample(x, rng)
        xhat = kf.correct(state, z)
        if k == steps - 1:
            break
        u = np.broadcast_to(inputs[k][:, None], (2, n))
        kf.predict(state, u)
        x = kf.Ad @ x + kf.Bd @ (u - kf.u_hover[:, None]) + q_sqrt @ rng.normal(size=(6, n))
    np.testing.assert_allclose(state.covariance, kf.P_filt, rtol=1e-8, atol=1e-8 * np.abs(kf.P_filt).max())
    for err, cov in ((xhat - x, kf.P_filt), (kf.Ad @ (xhat - x) - q_sqrt @ rng.normal(size=(6, n)), kf.P_pred)):
        s = err @ err.T / n
        se = np.sqrt((np.outer(np.diag(cov), np.diag(cov)) + cov**2) / n)
        assert np.all(np.abs(s - cov) <= K_SIGMA * se), np.max(np.abs(s - cov) / se)


def test_single_run_shapes_and_default_p0():
    m = _measurements()
    for filt in (KalmanFilter.design(PARAMS, DRAG, m, PSD), ExtendedKalmanFilter(PARAMS, DRAG, m, PSD)):
        state = filt.start(np.zeros(6))
        assert state.single and state.n_runs == 1
        np.testing.assert_array_equal(np.squeeze(state.covariance), KalmanFilter.design(PARAMS, DRAG, m, PSD).P_pred)
        xhat = filt.correct(state, np.array([0.1, 1.0, 0.0]))
        assert xhat.shape == (6,)
        filt.predict(state, np.array([PARAMS.weight, 0.0]))
        assert state.estimate.shape == (6,) and not state.corrected
        filt.correct(state, np.zeros(3))
        with pytest.raises(RuntimeError, match="call predict"):
            filt.correct(state, np.zeros(3))
        assert filt.sample_time == TS and filt.measurements is m


@pytest.mark.parametrize("kind", ["kf", "ekf"])
def test_diverged_run_spoils_only_its_column(kind):
    """A run with non-finite measurements and inputs (diverged) leaves the others exact."""
    m = _measurements()
    filt = (KalmanFilter.design if kind == "kf" else ExtendedKalmanFilter)(PARAMS, DRAG, m, PSD)
    rng = np.random.default_rng(61)
    xhat0, zs = 0.1 * rng.normal(size=(6, 3)), 0.1 * rng.normal(size=(5, 3, 3))
    us = np.array([PARAMS.weight, 0.0])[:, None] + 0.1 * rng.normal(size=(5, 2, 3))
    zs[2:, :, 1], us[2:, :, 1] = np.nan, np.inf
    both, alone = filt.start(xhat0), filt.start(xhat0[:, [0, 2]])
    with np.errstate(all="ignore"):
        for z, u in zip(zs, us, strict=False):
            out, ref = filt.correct(both, z), filt.correct(alone, z[:, [0, 2]])
            filt.predict(both, u)
            filt.predict(alone, u[:, [0, 2]])
            np.testing.assert_allclose(out[:, [0, 2]], ref, rtol=1e-14, atol=1e-15)
    assert not np.any(np.isfinite(out[:, 1]))


# --------------------------------------------------------------------------------------
# EKF vs KF on the nonlinear plant
# --------------------------------------------------------------------------------------


def test_truth_integrator():
    """The fine RK4 truth agrees with solve_ivp (rtol 1e-10) over 10 samples to 1e-9."""
    rng = np.random.default_rng(2)
    x0 = np.array([0.0, 0.5, 1.0, -0.2, 0.8, 1.0])[:, None]
    inputs = np.stack([1.0 + 0.3 * rng.normal(size=10), 0.5 * rng.normal(size=10)], axis=1)[:, :, None]
    fine = _rk4_truth(x0, inputs)
    rhs, p = numeric.open_air_rhs(), numeric.open_air_param_vector(PARAMS, DRAG)
    x = x0[:, 0]
    for k, u in enumerate(inputs):
        d = np.concatenate([u[:, 0], np.zeros(3)])
        x = solve_ivp(lambda t, s, d=d: rhs(s, d, p), (0, TS), x, rtol=1e-10, atol=1e-12, method="DOP853").y[:, -1]
        np.testing.assert_allclose(fine[k + 1, :, 0], x, atol=1e-9)


def _near_hover_ratio(scale: float) -> float:
    """RMS(EKF - KF) / RMS(KF - truth) on a scenario whose every deviation is `scale` times a fixed one.

    Initial deviations from hover, input deviations (f - m g, tau), the initial estimation
    error and the noise standard deviations (R, and W through the filters' design) all
    scale with `scale`; the noise draws are the same standard normals. The KF gain is
    invariant (R, Qd scale alike) and the KF is linear, so its error scales exactly with
    `scale`; the EKF differs from it only through the model's nonlinearity (terms of
    second order in the deviations, e.g. f cos(theta) - m g - (f - m g)) and through its
    gain's dependence on the Jacobian at the estimate (first order) times the innovations
    (first order). So the ratio is proportional to `scale` as scale -> 0.
    """
    m = _measurements(scale)
    w = [scale**2 * q for q in PSD]
    kf, ekf = KalmanFilter.design(PARAMS, DRAG, m, w), ExtendedKalmanFilter(PARAMS, DRAG, m, w)
    n, steps = 4, 150
    rng = np.random.default_rng(21)
    t = np.arange(steps) * TS
    phase = rng.uniform(0, 2 * np.pi, n)
    inputs = np.stack(
        [PARAMS.weight + scale * 0.2 * np.sin(1.3 * t[:, None] + phase), scale * 0.1 * np.cos(0.9 * t[:, None] + phase)],
        axis=1,
    )
    spread = np.array([1.0, 0.2, 1.0, 0.2, 0.1, 0.1])[:, None]
    x0 = scale * spread * rng.normal(size=(6, n)) + np.array([0, 0, 1.0, 0, 0, 0])[:, None]
    truth = _rk4_truth(x0, inputs)
    xhat0 = x0 + scale * spread * rng.normal(size=(6, n))
    k_est, e_est = _run([kf, ekf], m, truth, inputs, xhat0, seed=22)
    return float(np.sqrt(np.mean((k_est - e_est) ** 2)) / np.sqrt(np.mean((k_est - truth[:-1]) ** 2)))


def test_ekf_agrees_with_kf_near_hover():
    """Near hover the EKF and the KF agree, and their difference is second order.

    With the deviations at scale 1 (theta ~ 0.1 rad, 1 cm noise) the difference is a
    small fraction of the KF's own error; halving every deviation must halve that
    fraction (`_near_hover_ratio`: ratio ~ scale). The window [1.6, 2.4] around 2 allows
    the third-order remainder, relatively O(scale) ~ 20 % at scale 1.
    """
    full, half = _near_hover_ratio(1.0), _near_hover_ratio(0.5)
    assert full < 0.1
    assert 1.6 < full / half < 2.4


def test_ekf_beats_kf_far_from_hover():
    """Far from hover (theta swinging +-1 rad, the altitude falling by metres) the EKF wins.

    Open loop with f = m g and tau = -I w^2 sin(w t + phase): theta = sin(w t + phase)
    swings by 1 rad, so the hover model's x'' = g theta and y'' = (f - m g) / m are off by
    g (theta - sin theta) and g (1 - cos theta) ~ 0.46 g. The translational RMS errors (x,
    xdot, y, ydot) after the first second are compared run by run over 4 runs. theta is not
    compared: its model theta'' = tau / I is linear, the same in both filters.
    """
    m = _measurements()
    kf, ekf = KalmanFilter.design(PARAMS, DRAG, m, PSD), ExtendedKalmanFilter(PARAMS, DRAG, m, PSD)
    n, steps, w = 4, 250, 1.5
    rng = np.random.default_rng(31)
    t = np.arange(steps) * TS
    phase = rng.uniform(0, 2 * np.pi, n)
    tau = -PARAMS.inertia * w**2 * np.sin(w * t[:, None] + phase)
    inputs = np.stack([np.full_like(tau, PARAMS.weight), tau], axis=1)
    x0 = np.stack([np.full(n, 2.0), np.zeros(n), np.full(n, 3.0), np.zeros(n), np.sin(phase), w * np.cos(phase)])
    truth = _rk4_truth(x0, inputs)
    assert np.max(np.abs(truth[:, 4])) > 0.95 and np.min(truth[:, 2]) < -5.0
    xhat0 = x0 + np.array([0.5, 0.2, -0.5, 0.2, 0.05, 0.05])[:, None]
    k_est, e_est = _run([kf, ekf], m, truth, inputs, xhat0, seed=32)
    late = slice(50, None)
    k_rms = np.sqrt(np.mean((k_est[late] - truth[:-1][late]) ** 2, axis=0))[:4]
    e_rms = np.sqrt(np.mean((e_est[late] - truth[:-1][late]) ** 2, axis=0))[:4]
    assert np.all(np.sqrt(np.sum(e_rms**2, axis=0)) < np.sqrt(np.sum(k_rms**2, axis=0)))
    assert np.all(e_rms.mean(axis=1) < k_rms.mean(axis=1))


# --------------------------------------------------------------------------------------
# Blocks
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("kind", ["kf", "ekf"])
def test_block_matches_batched_api(kind):
    """The estimator block simulated by python-control == the batched interface (run 1 of 3).

    The same operations in the same order; only the batched matrix products may group the
    sums differently, so the agreement is to rounding: 1e-12 of the signals' scale.
    """
    import control as ct

    m = _measurements()
    filt = (KalmanFilter.design if kind == "kf" else ExtendedKalmanFilter)(PARAMS, DRAG, m, PSD)
    block = make_estimator_block(filt)
    assert block.isdtime() and block.dt == TS and block.output_labels == list(HAT_STATES)
    n, steps = 3, 40
    rng = np.random.default_rng(41)
    xhat0 = rng.normal(size=(6, n)) * 0.3
    p0 = np.diag([0.1, 0.2, 0.1, 0.2, 0.05, 0.1])
    zs = rng.normal(size=(steps, 3, n)) * 0.5
    us = np.stack([1.0 + 0.2 * rng.normal(size=(steps, n)), 0.3 * rng.normal(size=(steps, n))], axis=1)
    state = filt.start(xhat0, p0)
    batched = []
    for k in range(steps):
        batched.append(filt.correct(state, zs[k]))
        filt.predict(state, us[k])
    batched = np.array(batched)
    x0 = estimator_block_state(filt, xhat0[:, 1], p0)
    resp = ct.input_output_response(block, np.arange(steps) * TS, np.concatenate([zs[:, :, 1], us[:, :, 1]], axis=1).T, x0)
    np.testing.assert_allclose(resp.outputs.T, batched[:, :, 1], rtol=0, atol=1e-12 * np.abs(batched).max())
    # the block's functions take the N runs at once too, column by column the same
    packed, u0 = estimator_block_state(filt, xhat0, p0), np.concatenate([zs[0], us[0]])
    both = block.updfcn(0.0, packed, u0, {})
    for j in range(n):
        np.testing.assert_allclose(
            both[:, j], block.updfcn(0.0, packed[:, j], u0[:, j], {}), rtol=0, atol=1e-12 * np.abs(both).max()
        )


def _trajectory_controller():
    from pvtol_design.controllers.tracking import make_tracking_controller
    from pvtol_design.model.flat import plan_point_to_point

    return make_tracking_controller(plan_point_to_point((0, 1), (1, 1.5), 5.0), integral=True)


@pytest.mark.parametrize("which", [1, 2, 3, "lqr", "tracking"])
@pytest.mark.parametrize("kind", ["kf", "ekf"])
def test_flight_computer_is_controller_on_corrected_estimate(which, kind):
    """Flight computer output == controller(estimator's corrected estimate); its update ==
    predict(correct) for the estimator and forward Euler at Ts for the controller's states.

    Both sides evaluate the same functions on the same numbers: agreement to rounding.
    """
    m = _measurements()
    filt = (KalmanFilter.design if kind == "kf" else ExtendedKalmanFilter)(PARAMS, DRAG, m, PSD)
    controller = _trajectory_controller() if which == "tracking" else make_controller(which)
    fc = make_flight_computer(controller, make_estimator_block(filt))
    assert fc.isdtime() and fc.dt == TS
    assert fc.input_labels == ["x_m", "y_m", "theta_m", "y_d"] and fc.output_labels == ["f", "tau"]
    rng = np.random.default_rng(51)
    xhat = np.array([0.1, -0.05, 1.1, 0.02, 0.05, -0.1]) + 0.01 * rng.normal(size=6)
    p0 = np.diag([0.1, 0.2, 0.1, 0.2, 0.05, 0.1])
    x_est = estimator_block_state(filt, xhat, p0)
    x_ctrl = 0.1 * rng.normal(size=controller.nstates)
    z, y_d, t = np.array([0.12, 1.08, 0.04]), 1.3, 1.4
    x_fc, u_fc = np.concatenate([x_est, x_ctrl]), np.concatenate([z, [y_d]])
    state = filt.start(xhat, p0)
    corrected = filt.correct(state, z)
    expected = controller.output(t, x_ctrl, np.concatenate([corrected, [y_d]]))
    out = fc.output(t, x_fc, u_fc)
    np.testing.assert_allclose(out, expected, rtol=1e-13, atol=1e-13)
    filt.predict(state, expected)
    next_est = est._pack(filt, state)
    next_ctrl = x_ctrl + TS * controller.dynamics(t, x_ctrl, np.concatenate([corrected, [y_d]])) if controller.nstates else x_ctrl
    np.testing.assert_allclose(fc.dynamics(t, x_fc, u_fc), np.concatenate([next_est, next_ctrl]), rtol=1e-12, atol=1e-14)


# --------------------------------------------------------------------------------------
# Bad input
# --------------------------------------------------------------------------------------


def _kf():
    return KalmanFilter.design(PARAMS, DRAG, _measurements(), PSD)


BAD = [
    (lambda: Measurements(("x", "z")), ValueError, "measurements: unknown state 'z'"),
    (lambda: Measurements(()), ValueError, "an estimator needs at least one measurement"),
    (lambda: Measurements(("x", "x")), ValueError, "state 'x' listed twice"),
    (lambda: Measurements("x"), TypeError, "names must be a sequence"),
    (
        lambda: Measurements(("x",), [[-0.5]]),
        ValueError,
        r"measurement covariance is not positive semidefinite \(eigenvalue -0.5\)",
    ),
    (lambda: Measurements(("x", "y"), [[1, 0.5], [0, 1]]), ValueError, "measurement covariance is not symmetric"),
    (lambda: Measurements(("x", "y"), np.eye(3)), ValueError, r"measurement covariance must be 2x2, got shape \(3, 3\)"),
    (lambda: Measurements(("x",), [[np.nan]]), ValueError, "measurement covariance must be finite"),
    (lambda: Measurements(("x",), "big"), TypeError, "measurement covariance must be a 1x1 matrix"),
    (lambda: Measurements(("x",), sample_time=0.0), ValueError, "sample_time must be positive"),
    (lambda: Measurements(("x",), sample_time=np.inf), ValueError, "sample_time must be finite"),
    (lambda: Measurements.from_sigmas((0.1, -0.1), ("x", "y")), ValueError, "measurement sigmas must be >= 0"),
    (lambda: Measurements.from_sigmas((0.1,), ("x", "y")), ValueError, "1 sigmas for 2 measured states"),
    (lambda: _measurements().sample(np.zeros(6), 42), TypeError, "rng must be a numpy.random.Generator"),
    (lambda: _measurements().sample(np.zeros(5), np.random.default_rng(0)), ValueError, "state must have shape"),
    (
        lambda: KalmanFilter.design(PARAMS, DRAG, _measurements(), [1, -1, 1]),
        ValueError,
        r"process noise PSD W is not positive semidefinite \(eigenvalue -1\)",
    ),
    (lambda: KalmanFilter.design(PARAMS, DRAG, _measurements(), np.eye(2)), ValueError, "process noise PSD W must be 3x3"),
    (lambda: KalmanFilter.design(PARAMS, -1.0, _measurements(), PSD), ValueError, "drag must be nonnegative"),
    (lambda: KalmanFilter.design(PARAMS, DRAG, ("x",), PSD), TypeError, "measurements must be a Measurements"),
    (lambda: KalmanFilter.design({}, DRAG, _measurements(), PSD), TypeError, "params must be a PVTOLParams"),
    (
        lambda: KalmanFilter.design(PARAMS, DRAG, _measurements(names=("theta",)), PSD),
        ValueError,
        "no steady-state Kalman filter with measurements theta",
    ),
    (
        lambda: ExtendedKalmanFilter(PARAMS, DRAG, _measurements(), PSD, substeps=0),
        ValueError,
        "substeps must be a positive integer",
    ),
    (lambda: _kf().start(np.zeros((5, 2))), ValueError, r"xhat0 must have shape \(6,\) or \(6, N\)"),
    (lambda: _kf().start(np.zeros(6), P0=-np.eye(6)), ValueError, "P0 is not positive semidefinite"),
    (lambda: _kf().start(np.zeros((6, 2)), P0=np.zeros((3, 6, 6))), ValueError, r"P0 must have shape \(6, 6\) or \(2, 6, 6\)"),
    (lambda: _kf().correct(_kf().start(np.zeros((6, 2))), np.zeros((3, 3))), ValueError, r"z must have shape \(3,\) or \(3, 2\)"),
    (lambda: _kf().predict(_kf().start(np.zeros((6, 2))), np.zeros((2, 1))), ValueError, r"u must have shape \(2,\) or \(2, 2\)"),
    (lambda: make_estimator_block("kf"), TypeError, "expected a KalmanFilter or an ExtendedKalmanFilter"),
    (
        lambda: make_flight_computer(make_controller(1), make_controller(2)),
        TypeError,
        "estimator_block must come from make_estimator_block",
    ),
]


@pytest.mark.parametrize("call, error, message", BAD, ids=[m for _, _, m in BAD])
def test_bad_input_raises_with_message(call, error, message):
    with pytest.raises(error, match=message) as info:
        call()
    assert "\n" not in str(info.value)
