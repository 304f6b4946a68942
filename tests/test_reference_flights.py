"""`fly` against a plain reference flight written from the equations (issue 17 item 1, flights).

The reference below shares no code with `pvtol_design.simulation.open_air` or with the
estimators: the plant's right-hand side, its hover linearization and its Jacobian are
written out from the paper's eqs 1-3 with the viscous drag -c (xdot, ydot) and the
disturbances (d_x, d_y on the centre of mass, d_tau on the body); the Kalman gain comes
from scipy's DARE solver on that model discretized with scipy.linalg.expm; the EKF's
process covariance is a Gauss-Legendre quadrature (no Van Loan); the noise root is
scipy.linalg.sqrtm; the gust is the Ornstein-Uhlenbeck recursion written out; the
controller is called through python-control's ``block.output``. Only the controller block
itself and the random draws are shared.

How the draws are matched: `fly`'s docstring says run i of seed s draws from the children
``SeedSequence(s).spawn(n)[i]``, each split in two (gust, sensor noise). The reference
builds them exactly so (``SeedSequence(seed).spawn(first + n)[i].spawn(2)``, not through
`run_generators`), and consumes them in the documented order: the gust generator gives the
stationary start d(0) = sigma xi_0 (a (3, 1) draw, none for a start at rest) and then one
(n_steps, 3, 1) block of xi_k for d_{k+1} = a d_k + sigma sqrt(1 - a^2) xi_k on the grid of
plant steps h; the noise generator gives one (T, k) block of standard normals, row k the
sample at t_k, scaled by the symmetric square root of R.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg
from reference_model import discrete_covariance, hover_model, jacobian, noise_input, rk4

from pvtol_design.controllers.algorithms import make_controller
from pvtol_design.controllers.estimators import Measurements
from pvtol_design.model.blocks import HAVE_NUMBA
from pvtol_design.model.environment import Gust, Wind
from pvtol_design.model.params import STATES, PVTOLParams
from pvtol_design.simulation.open_air import Conditions, fly

# Not the unit vehicle, so that every factor m, g, I, l shows.
PARAMS = PVTOLParams(mass=1.3, gravity=1.1, inertia=0.8, arm_length=0.9)
X0 = np.array([0.1, 0.2, 0.1, 0.2, 0.1, 0.12])
Y_D = 1.0
T_FINAL = 2.0
TS = 0.02
SUBSTEPS = 2
GUST = Gust((0.05, 0.04, 0.01), 0.5)
WIND = Wind(constant=(0.01, -0.02, 0.0), amplitude=(0.03, 0.02, 0.005), frequency=0.7, phase=0.3)
PLANT_DRAG, MODEL_DRAG = 0.3, 0.1
# Correlated sensor noise, so that the square root's convention (symmetric) matters.
R3 = np.array([[1.0e-4, 3.0e-5, 0.0], [3.0e-5, 1.0e-4, 1.0e-5], [0.0, 1.0e-5, 2.5e-5]])
R6 = np.diag([1e-4, 4e-4, 1e-4, 4e-4, 2.5e-5, 1e-4]) + 2e-5 * (np.eye(6, k=1) + np.eye(6, k=-1))
#: States are O(1) and the loop is stable. Every difference between the two flights is
#: rounding: expm (Taylor vs Pade, ~1e-15 relative), the symmetric square root (eigh vs
#: Schur, ~1e-15), the Kalman gain (python-control's dlqe vs scipy's DARE, relative
#: difference <= 1e3 kappa u < 1e-9 with kappa the DARE's condition number; see
#: `test_kf_gain_against_the_discrete_riccati_equation` in test_reference_estimators)
#: and the order of sums. A relative perturbation 1e-12 per step of the gain times an
#: innovation of O(1e-2), amplified at most by the number of steps (100, no contraction
#: assumed), is < 1e-11; the bound 1e-10 leaves room above that (measured: 1e-14). A wrong
#: gust sample (one step h late) changes the force by ~sigma sqrt(2 h / T) = 1e-2 N and the
#: states by ~1e-5.
ATOL = 1e-10
#: `fly`'s two loops: the numpy one and the compiled one (`flight_kernel`), each against the
#: reference (compiling takes 20-80 s on a cold cache: slow).
ACCELERATORS = ["numpy", pytest.param("numba", marks=[
    pytest.mark.slow, pytest.mark.skipif(not HAVE_NUMBA, reason="numba is not installed")])]


def wind_at(t):
    return np.array(WIND.constant) + np.array(WIND.amplitude) * math.sin(2 * math.pi * WIND.frequency * t + WIND.phase)


class ReferenceKF:
    """Steady-state KF of the hover model with drag c, written from the textbook equations."""

    def __init__(self, c, names, r, w):
        a, b = hover_model(c, PARAMS)
        big = np.zeros((8, 8))
        big[:6, :6], big[:6, 6:] = a, b
        ex = scipy.linalg.expm(big * TS)
        self.ad, self.bd = ex[:6, :6], ex[:6, 6:]
        g = noise_input(PARAMS)
        self.qd = discrete_covariance(a, g @ w @ g.T, TS)
        self.c = np.eye(6)[[STATES.index(n) for n in names]]
        self.r = r
        self.p_pred = scipy.linalg.solve_discrete_are(self.ad.T, self.c.T, self.qd, r)
        self.k = self.p_pred @ self.c.T @ np.linalg.inv(self.c @ self.p_pred @ self.c.T + r)

    def start(self, x0):
        self.x = x0.copy()

    def correct(self, z):
        self.x = self.x + self.k @ (z - self.c @ self.x)
        return self.x

    def predict(self, u):
        self.x = self.ad @ self.x + self.bd @ (u - np.array([PARAMS.mass * PARAMS.gravity, 0.0]))


class ReferenceEKF(ReferenceKF):
    """Continuous-discrete EKF: mean by RK4 (2 steps per period, d = 0), covariance by the
    Jacobian at the filtered estimate, Joseph-form update; P0 = the hover KF's P_pred."""

    def __init__(self, c, names, r, w):
        super().__init__(c, names, r, w)
        g = noise_input(PARAMS)
        self.qc, self.drag = g @ w @ g.T, c

    def start(self, x0):
        self.x, self.p = x0.copy(), self.p_pred.copy()

    def correct(self, z):
        s = self.c @ self.p @ self.c.T + self.r
        k = self.p @ self.c.T @ np.linalg.inv(s)
        self.x = self.x + k @ (z - self.c @ self.x)
        i_kc = np.eye(6) - k @ self.c
        self.p = i_kc @ self.p @ i_kc.T + k @ self.r @ k.T
        return self.x

    def predict(self, u):
        jac = jacobian(self.x, u[0], u[1], self.drag, PARAMS)
        phi = scipy.linalg.expm(jac * TS)
        self.p = phi @ self.p @ phi.T + discrete_covariance(jac, self.qc, TS)
        h, zero = TS / 2, np.zeros((3, 3))
        for _ in range(2):
            self.x = rk4(self.x, u[0], u[1], zero, self.drag, h, PARAMS)


def reference_flight(estimator, names, r, w, seed, first, n_runs, controller=None, gust=GUST):
    """(states, estimates, commands, disturbances), each (N, rows, T), of the plain loop.

    The controller (default Algorithm 1) is evaluated on the estimate at each sample; its own
    states (if any) start at 0 and advance by forward Euler at Ts, as `fly` documents."""
    controller = make_controller(1, params=PARAMS) if controller is None else controller
    n_samples = round(T_FINAL / TS)
    h = TS / SUBSTEPS
    n_steps = n_samples * SUBSTEPS
    a = math.exp(-h / gust.time_constant)
    sigma = np.array(gust.intensity)
    root = scipy.linalg.sqrtm(r).real
    c_mat = np.eye(6)[[STATES.index(n) for n in names]]
    children = np.random.SeedSequence(seed).spawn(first + n_runs)[first:]
    out = []
    for child in children:
        gust_seq, noise_seq = child.spawn(2)
        g_rng = np.random.default_rng(gust_seq)
        d = np.empty((n_steps + 1, 3))
        d[0] = sigma * g_rng.standard_normal((3, 1))[:, 0]
        xi = g_rng.standard_normal((n_steps, 3, 1))[:, :, 0]
        for i in range(n_steps):
            d[i + 1] = a * d[i] + sigma * math.sqrt(1 - a * a) * xi[i]
        noise = np.random.default_rng(noise_seq).standard_normal((n_samples + 1, len(names)))
        filt = None if estimator == "none" else {"kf": ReferenceKF, "ekf": ReferenceEKF}[estimator](
            MODEL_DRAG, names, r, w)
        if filt is not None:
            filt.start(X0)
        x, xc = X0.copy(), np.zeros(controller.nstates)
        rec = {key: [] for key in ("x", "xhat", "u", "d")}
        for k in range(n_samples + 1):
            t = k * TS
            z = c_mat @ x + root @ noise[k]
            xhat = z if filt is None else filt.correct(z)
            signals = np.concatenate([xhat, [Y_D]])
            u = np.asarray(controller.output(t, xc, signals), dtype=float).reshape(-1)
            if controller.nstates:
                xc = xc + TS * np.asarray(controller.dynamics(t, xc, signals), dtype=float).reshape(-1)
            for key, value in (("x", x), ("xhat", xhat), ("u", u), ("d", wind_at(t) + d[k * SUBSTEPS])):
                rec[key].append(np.array(value, dtype=float))
            if k == n_samples:
                break
            if filt is not None:
                filt.predict(u)
            for j in range(SUBSTEPS):
                i = k * SUBSTEPS + j
                ti = i * h
                held = d[i]  # the gust sample at the step's start, held over the whole step
                x = rk4(x, u[0], u[1], [wind_at(ti) + held, wind_at(ti + h / 2) + held, wind_at(ti + h) + held],
                        PLANT_DRAG, h, PARAMS)
        out.append([np.array(rec[key]).T for key in ("x", "xhat", "u", "d")])
    return [np.stack(parts) for parts in zip(*out, strict=False)]


CASES = {
    "none": (STATES, R6),
    "kf": (("x", "y", "theta"), R3),
    "ekf": (("x", "y", "theta"), R3),
}


@pytest.mark.parametrize("accelerator", ACCELERATORS)
@pytest.mark.parametrize("estimator", ["none", "kf", "ekf"])
def test_fly_is_the_reference_flight(estimator, accelerator):
    """Gust (with torque), a sinusoidal wind, correlated sensor noise, runs 1 and 2 of seed 3,
    plant drag 0.3 and model drag 0.1: states, estimates, commands and disturbances at every
    sample agree to rounding (`ATOL`)."""
    names, r = CASES[estimator]
    w = np.diag(2 * np.array(GUST.intensity) ** 2 * GUST.time_constant) + 1e-6 * np.eye(3)  # documented default
    meas = Measurements(names, r, TS)
    conditions = Conditions(drag=PLANT_DRAG, wind=WIND, gust=GUST, measurements=meas, estimator=estimator,
                            model_drag=MODEL_DRAG)
    flight = fly(make_controller(1, params=PARAMS), params=PARAMS, x0=X0, y_d=Y_D, t_final=T_FINAL,
                 conditions=conditions, n_runs=2, seed=3, first_run=1, substeps=SUBSTEPS, accelerator=accelerator)
    ref = reference_flight(estimator, names, r, w, seed=3, first=1, n_runs=2)
    assert np.all(flight.outcome == 0) and flight.t.size == ref[0].shape[2] == 101
    for name, mine, theirs in zip(("states", "estimates", "commands", "disturbances"),
                                  (flight.states, flight.estimates, flight.commands, flight.disturbances), ref, strict=False):
        np.testing.assert_allclose(mine, theirs, rtol=0, atol=ATOL, err_msg=name)
    # the flight is really disturbed and noisy: the comparison is not of two quiet flights
    assert np.abs(flight.disturbances - np.stack([np.stack([wind_at(t) for t in flight.t], axis=1)] * 2)).max() > 0.01
    assert np.abs(flight.estimates - flight.states).max() > 1e-3


def test_the_estimators_model_drag_is_its_own():
    """The same flight with model_drag = the plant's drag differs from the reference with
    model drag 0.1 by far more than `ATOL` (so the test above sees which drag the filter uses)."""
    names, r = CASES["ekf"]
    conditions = Conditions(drag=PLANT_DRAG, wind=WIND, gust=GUST, measurements=Measurements(names, r, TS),
                            estimator="ekf")
    flight = fly(make_controller(1, params=PARAMS), params=PARAMS, x0=X0, y_d=Y_D, t_final=T_FINAL,
                 conditions=conditions, n_runs=1, seed=3, first_run=1, substeps=SUBSTEPS)
    w = np.diag(2 * np.array(GUST.intensity) ** 2 * GUST.time_constant) + 1e-6 * np.eye(3)
    ref = reference_flight("ekf", names, r, w, seed=3, first=1, n_runs=1)
    assert np.abs(flight.estimates - ref[1]).max() > 1e3 * ATOL


@pytest.mark.parametrize("accelerator", ACCELERATORS)
def test_a_controller_with_states_flies_as_the_reference(accelerator):
    """The tracking controller with integral action (two states, forward Euler at Ts) on the
    KF's estimates: `fly` against the reference loop, as above."""
    from pvtol_design.controllers.tracking import make_tracking_controller
    from pvtol_design.model.flat import plan_point_to_point

    def controller():
        return make_tracking_controller(plan_point_to_point((0.1, 0.1), (0.5, 1.0), 4.0, params=PARAMS), integral=True)

    names, r = CASES["kf"]
    w = np.diag(2 * np.array(GUST.intensity) ** 2 * GUST.time_constant) + 1e-6 * np.eye(3)
    conditions = Conditions(drag=PLANT_DRAG, wind=WIND, gust=GUST, measurements=Measurements(names, r, TS),
                            estimator="kf", model_drag=MODEL_DRAG)
    flight = fly(controller(), params=PARAMS, x0=X0, y_d=Y_D, t_final=T_FINAL, conditions=conditions, n_runs=1,
                 seed=3, substeps=SUBSTEPS, accelerator=accelerator)
    ref = reference_flight("kf", names, r, w, seed=3, first=0, n_runs=1, controller=controller())
    assert np.all(flight.outcome == 0)
    for name, mine, theirs in zip(("states", "estimates", "commands"), (flight.states, flight.estimates, flight.commands),
                                  ref, strict=False):
        np.testing.assert_allclose(mine, theirs, rtol=0, atol=ATOL, err_msg=name)


@pytest.mark.parametrize("accelerator", ACCELERATORS)
def test_a_run_stops_at_the_first_sample_past_the_bound_and_stays_there(accelerator):
    """A strong gust (sigma 0.6 N, different draws per run) and a state bound of 0.3: each run
    is "diverged" at the first sample where the reference loop has max |state| > 0.3, its
    t_end is that sample's time, and from there on its state is held (the other run flies on,
    still the reference's)."""
    gust = Gust((0.6, 0.6, 0.1), 0.5)
    names, r = CASES["none"]
    conditions = Conditions(drag=PLANT_DRAG, wind=WIND, gust=gust, measurements=Measurements(names, r, TS))
    flight = fly(make_controller(1, params=PARAMS), params=PARAMS, x0=X0, y_d=Y_D, t_final=T_FINAL,
                 conditions=conditions, n_runs=2, seed=8, substeps=SUBSTEPS, state_bound=0.3, accelerator=accelerator)
    states = reference_flight("none", names, r, None, seed=8, first=0, n_runs=2, gust=gust)[0]
    first = [int(np.argmax(np.max(np.abs(run), axis=0) > 0.3)) for run in states]
    assert min(first) > 0 and first[0] != first[1]  # both cross, at different samples
    np.testing.assert_array_equal(flight.outcome_names, ["diverged", "diverged"])
    np.testing.assert_allclose(flight.t_end, np.array(first) * TS, rtol=0, atol=1e-12)
    for run, k in enumerate(first):
        np.testing.assert_allclose(flight.states[run, :, : k + 1], states[run, :, : k + 1], rtol=0, atol=ATOL)
        later = flight.states[run, :, k:max(first) + 1]
        np.testing.assert_array_equal(later, np.repeat(later[:, :1], later.shape[1], axis=1))


@pytest.mark.parametrize("accelerator", ACCELERATORS)
def test_a_run_is_singular_when_its_estimated_tilt_reaches_the_pole(accelerator):
    """Algorithm 2 divides by cos(theta_hat): a run is "singular" at the first sample whose
    *estimate* (here the noisy measurement) has |theta_hat| >= pi/2 - 1e-6, whatever the true
    tilt. Starting 0.03 rad below that with theta measured to sd 0.05, at t = 0 some of 8
    runs read past the pole and others do not; which, the reference's noise draws say."""
    names = STATES
    r = np.diag([1e-4, 1e-4, 1e-4, 1e-4, 0.05**2, 1e-4])
    threshold = math.pi / 2 - 1e-6
    x0 = X0.copy()
    x0[4] = threshold - 0.03
    conditions = Conditions(measurements=Measurements(names, r, TS))
    flight = fly(make_controller(2, params=PARAMS), params=PARAMS, x0=x0, y_d=Y_D, t_final=0.1,
                 conditions=conditions, n_runs=8, seed=2, accelerator=accelerator)
    children = np.random.SeedSequence(2).spawn(8)
    theta_hat = np.array([x0[4] + 0.05 * np.random.default_rng(c.spawn(2)[1]).standard_normal((6, 6))[0, 4]
                          for c in children])
    at_pole = theta_hat >= threshold
    assert 0 < at_pole.sum() < 8  # both kinds of run
    assert np.all(flight.outcome_names[at_pole] == "singular") and np.all(flight.t_end[at_pole] == 0.0)
    assert np.all(flight.t_end[~at_pole] > 0.0)
