"""The compiled flight loop (`pvtol_design.simulation.flight_kernel`) against `fly`'s numpy loop.

The numpy loop is the reference here (it is itself held to a plain loop written from the
equations in tests/test_reference_flights.py, which runs on both paths too). The two loops
do the same floating-point operations on the same draws except for the order of the sums
in small matrix products (BLAS against plain loops), numpy's stack-wide expm scaling
(here every run's own) and LAPACK's LU against the loop's: each a few ulps per sample.
The loop is stable (the closed loop and the filter contract), so such differences do not
grow: with states and covariances O(1) the flights agree to ~1e-14 (measured); the issue's
bound 1e-12 (`ATOL`) is what is asserted. A wrong term anywhere (a gust sample one step
late, a model drag that is the plant's, a missing Joseph term) moves them by > 1e-6.

Compiling a flight takes 20-80 s on a cold cache (once per controller kind and machine),
hence the ``slow`` marks on the tests that fly compiled; the fallback tests compile nothing.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg

from pvtol_design.controllers.algorithms import make_controller
from pvtol_design.controllers.estimators import Measurements, van_loan
from pvtol_design.model.blocks import HAVE_NUMBA
from pvtol_design.model.environment import Gust, Wind
from pvtol_design.model.params import STATES, PVTOLParams
from pvtol_design.simulation import flight_kernel
from pvtol_design.simulation.open_air import Conditions, fly

needs_numba = pytest.mark.skipif(not HAVE_NUMBA, reason="numba is not installed")

PARAMS = PVTOLParams(mass=1.3, gravity=1.1, inertia=0.8, arm_length=0.9)  # every factor shows
X0 = (0.1, 0.2, 0.1, 0.2, 0.1, 0.12)
TS = 0.02
GUST = Gust((0.05, 0.04, 0.01), 0.5)
WIND = Wind(constant=(0.01, -0.02, 0.0), amplitude=(0.03, 0.02, 0.005), frequency=0.7, phase=0.3,
            step=(0.02, 0.0, 0.001), step_time=0.5)
R3 = np.array([[1.0e-4, 3.0e-5, 0.0], [3.0e-5, 1.0e-4, 1.0e-5], [0.0, 1.0e-5, 2.5e-5]])
R6 = np.diag([1e-4, 4e-4, 1e-4, 4e-4, 2.5e-5, 1e-4]) + 2e-5 * (np.eye(6, k=1) + np.eye(6, k=-1))
ATOL = 1e-12
FIELDS = ("states", "estimates", "commands", "disturbances")


def conditions(estimator: str, gust: Gust = GUST, sample_time: float = TS) -> Conditions:
    names, r = (STATES, R6) if estimator == "none" else (("x", "y", "theta"), R3)
    return Conditions(drag=0.3, model_drag=0.1, wind=WIND, gust=gust, measurements=Measurements(names, r, sample_time),
                      estimator=estimator)


def both(controller, **kwargs):
    """The same flight on numpy and compiled."""
    return [fly(controller, params=PARAMS, accelerator=acc, **kwargs) for acc in ("numpy", "numba")]


def assert_same_flight(a, b, atol=ATOL):
    np.testing.assert_array_equal(a.outcome, b.outcome)
    np.testing.assert_array_equal(a.t_end, b.t_end)
    for name in FIELDS:
        mine, theirs = getattr(b, name), getattr(a, name)
        np.testing.assert_array_equal(np.isnan(mine), np.isnan(theirs), err_msg=name)
        np.testing.assert_allclose(mine, theirs, rtol=0, atol=atol, equal_nan=True, err_msg=name)


@needs_numba
@pytest.mark.slow
@pytest.mark.parametrize("estimator", ["none", "kf", "ekf"])
def test_the_compiled_flight_is_the_numpy_flight(estimator):
    """Gust with torque, a sinusoidal wind with a step, correlated noise, plant drag 0.3 and
    model drag 0.1, a non-unit vehicle, runs 2..4 of seed 7: every sample agrees to `ATOL`."""
    a, b = both(make_controller(1, params=PARAMS), x0=X0, y_d=1.0, t_final=3.0, conditions=conditions(estimator),
                n_runs=3, seed=7, first_run=2)
    assert np.all(a.outcome == 0)
    assert_same_flight(a, b)
    assert np.abs(a.estimates - a.states).max() > 1e-3  # really noisy: not two quiet flights
    assert np.abs(np.diff(a.disturbances[:, 0], axis=1)).max() > 1e-3  # and gusty


@needs_numba
@pytest.mark.slow
def test_the_ekf_scaling_and_squaring_path():
    """At Ts = 0.25 s the EKF's Van Loan matrix has 1-norm g Ts > 1 (squared once or more):
    the compiled expm's squarings agree with numpy's too (a short flight; it need not be good)."""
    a, b = both(make_controller(1, params=PVTOLParams(gravity=9.81)), x0=X0, y_d=1.0, t_final=2.0,
                conditions=conditions("ekf", sample_time=0.25), n_runs=2, seed=1)
    assert_same_flight(a, b)


@needs_numba
@pytest.mark.slow
def test_stops_and_what_follows_them_are_the_numpy_loops():
    """A strong gust and a state bound of 0.3: runs stop ("diverged") at different samples,
    with the same t_end on both paths; the stopped runs' held states and their estimators and
    commands (which fly on until the batch's last run stops) agree sample by sample, and the
    samples after the batch's end are NaN on both."""
    a, b = both(make_controller(1, params=PARAMS), x0=X0, y_d=1.0, t_final=3.0, n_runs=4, seed=8,
                conditions=conditions("ekf", gust=Gust((0.6, 0.6, 0.1), 0.5)), state_bound=0.3)
    assert np.all(a.outcome_names == "diverged") and np.unique(a.t_end).size > 1
    assert np.isnan(a.states[:, :, -1]).all()  # the batch ended before t_final
    assert_same_flight(a, b)


@needs_numba
@pytest.mark.slow
def test_singular_runs_are_the_numpy_loops():
    """Algorithm 2 divides by cos(theta_hat): from 0.03 rad below the pole with theta measured
    to sd 0.05, some of 8 runs are "singular" at t = 0 and the others later; both paths
    say which, when, and fly the same samples."""
    x0 = list(X0)
    x0[4] = math.pi / 2 - 1e-6 - 0.03
    r = np.diag([1e-4, 1e-4, 1e-4, 1e-4, 0.05**2, 1e-4])
    cond = Conditions(measurements=Measurements(STATES, r, TS))
    a, b = both(make_controller(2, params=PARAMS), x0=x0, y_d=1.0, t_final=0.4, conditions=cond, n_runs=8, seed=2)
    assert np.all(a.outcome_names == "singular") and 0 < np.sum(a.t_end == 0.0) < 8  # some at once, some later
    assert_same_flight(a, b)


@needs_numba
@pytest.mark.slow
def test_a_controller_with_states_flies_the_same():
    """The tracking controller with integral action (forward Euler at Ts) on the EKF."""
    from pvtol_design.controllers.tracking import make_tracking_controller
    from pvtol_design.model.flat import plan_point_to_point

    ctrl = make_tracking_controller(plan_point_to_point((0.1, 0.1), (0.5, 1.0), 3.0, params=PARAMS), integral=True)
    a, b = both(ctrl, x0=X0, y_d=1.0, t_final=3.0, conditions=conditions("ekf"), n_runs=2, seed=3)
    assert np.all(a.outcome == 0)
    assert_same_flight(a, b)


@needs_numba
@pytest.mark.slow
def test_a_run_does_not_depend_on_its_batch():
    """Runs 0..5 of seed 5 in one batch, runs 2..3 as a chunk (first_run=2) and run 4 alone:
    the compiled runs are identical bit for bit (each flies on its own, its draws its own)."""
    kwargs = dict(x0=X0, y_d=1.0, t_final=2.0, conditions=conditions("ekf"), seed=5, accelerator="numba", params=PARAMS)
    ctrl = make_controller(1, params=PARAMS)
    whole = fly(ctrl, n_runs=6, **kwargs)
    chunk = fly(ctrl, n_runs=2, first_run=2, **kwargs)
    alone = fly(ctrl, n_runs=1, first_run=4, **kwargs)
    for name in FIELDS:
        np.testing.assert_array_equal(getattr(chunk, name), getattr(whole, name)[2:4], err_msg=name)
        np.testing.assert_array_equal(getattr(alone, name), getattr(whole, name)[4:5], err_msg=name)
    assert not np.array_equal(whole.states[0], whole.states[1])  # different runs do differ


@needs_numba
@pytest.mark.slow
def test_van_loan_against_scipy_and_numpy():
    """The compiled `van_loan_into` against scipy.linalg.expm of the Van Loan block matrix (an
    independent Pade expm) and against `estimators.van_loan`, for Jacobian-like matrices with
    1-norms from 0.05 to 9 (0 to 4 squarings; a flight's are ~0.1). Relative agreement 1e-12 of
    the largest entry: the Taylor sum's truncation is < 1e-16 and s squarings amplify the
    rounding n u ~ 1e-15 by ~2^s ||A|| (here < 150): < 2e-13 expected; measured against scipy
    4e-13 at norm 9 and < 3e-15 below, against numpy < 6e-16 (the same algorithm); at a norm
    of 40 (6 squarings, entries 4e12) it grows to 2e-12."""
    from numba.typed import List

    from pvtol_design.controllers.estimators import TAYLOR_DEGREE

    module = flight_kernel.compiled(make_controller(1)).module
    rng = np.random.default_rng(4)
    qc = np.diag([0.0, 2e-3, 0.0, 3e-3, 0.0, 1e-3])
    work = List([np.empty((6, 6)) for _ in range(8)])
    squarings = set()
    for scale in (0.05, 0.5, 2.0, 5.0, 9.0):
        a = np.eye(6, k=1) * rng.uniform(0.5, 1.5, 6)[:5].sum() / 5
        a[1, 4], a[3, 4], a[1, 1], a[3, 3] = rng.normal(size=4)
        a = a * scale / max(np.abs(a).sum(axis=0).max(), 1e-12)
        phi, qd = np.empty((6, 6)), np.empty((6, 6))
        module.van_loan_into(a, qc, 1.0, TAYLOR_DEGREE, phi, qd, work, 0)
        big = np.zeros((12, 12))
        big[:6, :6], big[:6, 6:], big[6:, 6:] = -a, qc, a.T
        ex = scipy.linalg.expm(big)
        ref_phi, ref_qd = ex[6:, 6:].T, ex[6:, 6:].T @ ex[:6, 6:]
        np.testing.assert_allclose(phi, ref_phi, rtol=0, atol=1e-12 * np.abs(ref_phi).max())
        np.testing.assert_allclose(qd, (ref_qd + ref_qd.T) / 2, rtol=0, atol=1e-12 * np.abs(ref_qd).max())
        np_phi, np_qd = van_loan(a, qc, 1.0)
        np.testing.assert_allclose(phi, np_phi, rtol=0, atol=1e-13 * np.abs(np_phi).max())
        np.testing.assert_allclose(qd, np_qd, rtol=0, atol=1e-13 * np.abs(np_qd).max())
        squarings.add(max(0, math.ceil(math.log2(np.abs(big).sum(axis=0).max()))))
    assert len(squarings) >= 4  # the cases do take different numbers of squarings


@needs_numba
@pytest.mark.slow
def test_solve_against_numpy():
    """The compiled LU solve against numpy.linalg.solve on random SPD 3x3 and 6x6 systems
    (condition numbers up to ~1e4: relative agreement 1e-11 >= kappa u)."""
    module = flight_kernel.compiled(make_controller(1)).module
    rng = np.random.default_rng(9)
    for n in (3, 6):
        for _ in range(5):
            m = rng.normal(size=(n, n))
            s = m @ m.T + 1e-4 * np.eye(n)
            b = rng.normal(size=(n, 6))
            out = b.copy()
            module.solve_into(s.copy(), out)
            ref = np.linalg.solve(s, b)
            np.testing.assert_allclose(out, ref, rtol=0, atol=1e-11 * np.abs(ref).max())


# --- The choice of loop (no compilation here)


def test_without_numba_auto_flies_numpy_and_numba_is_refused(monkeypatch):
    """numba missing: ``auto`` flies the numpy loop without an error, ``numba`` is a ValueError naming it."""
    monkeypatch.setattr(flight_kernel, "HAVE_NUMBA", False)
    ctrl = make_controller(1)
    assert flight_kernel.resolve("auto", ctrl, estimator="ekf", samples=10**6, runs=10) == "numpy"
    flight = fly(ctrl, t_final=0.1, accelerator="auto")
    reference = fly(ctrl, t_final=0.1, accelerator="numpy")
    np.testing.assert_array_equal(flight.states, reference.states)
    with pytest.raises(ValueError, match="accelerator 'numba' needs numba"):
        fly(ctrl, t_final=0.1, accelerator="numba")


def test_a_controller_without_a_compiled_law_flies_numpy():
    """A python-control block of its own (no native kernel): auto is numpy, numba a ValueError."""
    import control as ct

    base = make_controller(1)
    foreign = ct.nlsys(None, lambda t, x, u, params: base.output(t, x, u), inputs=base.input_labels,
                       outputs=base.output_labels, name="foreign")
    assert not flight_kernel.supports(foreign)
    assert flight_kernel.resolve("auto", foreign, estimator="ekf", samples=10**6) == "numpy"
    with pytest.raises(ValueError, match="no compiled law kernel"):
        fly(foreign, x0=X0, y_d=1.0, t_final=0.1, accelerator="numba")
    a = fly(foreign, x0=X0, y_d=1.0, t_final=0.5)
    b = fly(base, x0=X0, y_d=1.0, t_final=0.5, accelerator="numpy")
    np.testing.assert_allclose(a.states, b.states, rtol=0, atol=1e-15)


def test_auto_flies_short_flights_on_numpy_and_rejects_unknown_accelerators():
    """A flight whose numpy loop costs less than loading compiled code stays on numpy; an
    unknown accelerator is a ValueError naming the choices."""
    ctrl = make_controller(3)
    assert flight_kernel.resolve("auto", ctrl, estimator="none", samples=100) == "numpy"
    with pytest.raises(ValueError, match="accelerator must be one of auto, numba, numpy"):
        fly(ctrl, t_final=0.1, accelerator="cuda")


def test_auto_compiles_a_flight_worth_compiling(monkeypatch):
    """Uncompiled: numba when the numpy loop would take longer than compiling, else numpy."""
    if not HAVE_NUMBA:
        pytest.skip("numba is not installed")

    class Uncompiled:
        class module:
            class flight:
                signatures = ()

            flight_serial = flight

        @staticmethod
        def is_compiled(function):
            return False

    from pvtol_design.simulation.compile_cache import COMPILE_SECONDS

    monkeypatch.setattr(flight_kernel, "compiled", lambda controller: Uncompiled)
    ctrl = make_controller(1)
    long = COMPILE_SECONDS["flight"] / flight_kernel.NUMPY_SECONDS_PER_SAMPLE["ekf"] * 2
    assert flight_kernel.resolve("auto", ctrl, estimator="ekf", samples=int(long)) == "numba"
    assert flight_kernel.resolve("auto", ctrl, estimator="ekf", samples=int(long / 4)) == "numpy"


def test_the_cli_estimate_knows_the_compiled_loop(monkeypatch):
    """A 5000 s EKF flight: ~1300 s on the numpy loop (refused: over 10 minutes), ~2 minutes
    compiled with its compile (accepted) when numba is there and the controller is no MPC."""
    import argparse

    from pvtol_design.cli import app as cli
    from pvtol_design.cli import open_air_options as air

    args = argparse.Namespace(drag=None, wind=None, gust="0.05,1", noise="0.01,0.01,0.005", estimator="ekf",
                              process_psd=None, sample_time=None, algorithm="3")
    monkeypatch.setattr(cli, "have_numba", lambda: True)
    air.check_flight_time(args, 5000.0)
    monkeypatch.setattr(cli, "have_numba", lambda: False)
    with pytest.raises(cli.CLIError, match=r"a flight of 5000 s .*numpy loop"):
        air.check_flight_time(args, 5000.0)
    monkeypatch.setattr(cli, "have_numba", lambda: True)
    args.algorithm = "mpc"
    with pytest.raises(cli.CLIError, match="numpy loop"):
        air.check_flight_time(args, 5000.0)


@pytest.mark.parametrize("n_runs", [1, 40])
def test_the_gust_path_is_the_array_recursion_bit_for_bit(n_runs):
    """`Gust.path` (which steps channel by channel in Python floats for few channels) against
    the recursion d[k+1] = a d[k] + sigma sqrt(1 - a^2) xi_k written out over arrays from the
    same draws: identical bit for bit (the same products and sums), for 1 run and 40."""
    gust = Gust((0.05, 0.04, 0.01), 0.5)
    h, n_steps = 0.005, 500
    path = gust.path(n_steps, h, np.random.default_rng(3), n_runs)
    rng = np.random.default_rng(3)
    a = math.exp(-h / gust.time_constant)
    scale = gust.sigma[:, None] * math.sqrt(-math.expm1(-2.0 * h / gust.time_constant))
    ref = np.empty((n_steps + 1, 3, n_runs))
    ref[0] = gust.sigma[:, None] * rng.standard_normal((3, n_runs))
    xi = rng.standard_normal((n_steps, 3, n_runs))
    for k in range(n_steps):
        ref[k + 1] = a * ref[k] + scale * xi[k]
    np.testing.assert_array_equal(path, ref)


def test_an_mpc_flies_on_numpy():
    """The MPC blocks (a QP solver every sample) have no compiled law: auto keeps numpy even
    for a long flight; the LQR and Algorithms 1-3 do have one."""
    for name in ("mpc", "lqr", 1, 2, 3):
        ctrl = make_controller(name)
        assert flight_kernel.supports(ctrl) == (HAVE_NUMBA and name != "mpc"), name
    assert flight_kernel.resolve("auto", make_controller("mpc"), estimator="ekf", samples=10**6) == "numpy"
