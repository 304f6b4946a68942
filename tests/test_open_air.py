"""Flights in the open air (`pvtol_design.simulation.open_air`, issue 12 items 2-4)."""

import math

import numpy as np
import pytest

from pvtol_design.controllers.estimators import Measurements
from pvtol_design.model.environment import Gust, constant_wind
from pvtol_design.model.params import PVTOLParams
from pvtol_design.model.plant import make_plant
from pvtol_design.simulation.open_air import Conditions, fly
from pvtol_design.simulation.simulate import simulate

SIGMAS = (0.01, 0.01, 0.005)


def test_a_noise_free_flight_is_simulates_sampled_data_run_to_rk4_accuracy():
    """Still air, exact state, drag 0.3: `fly`'s fixed-step RK4 against `simulate`'s adaptive
    RK45 (rtol 1e-11) of the same sampled-data loop. RK4's global error is O(h^4): halving h
    divides it by ~16 (checked between 2 and 4 substeps, allowing 8-32 for rounding), and at
    the default 2 substeps (h = 5 ms) it is below 1e-9 of the unit-size states."""
    reference = simulate(algorithm=1, plant=make_plant(PVTOLParams(), drag=0.3), sample_time=0.01, t_final=10,
                         accelerator="numpy", rtol=1e-11, atol=1e-13)
    errors = []
    for substeps in (2, 4):
        flight = fly(algorithm=1, conditions=Conditions(drag=0.3), t_final=10, substeps=substeps)
        assert flight.t[-1] == reference.t[-1] == 10.0
        errors.append(np.abs(flight.states[0, :, -1] - reference.states[:6, -1]).max())
    assert errors[0] < 1e-9
    assert 8 < errors[0] / errors[1] < 32


def test_each_run_depends_only_on_its_seed_and_index():
    """Run 3 of seed 5 is the same flown alone (first_run=3) or as the 4th of a batch: the same
    draws; the arithmetic agrees to rounding (BLAS sums a batch's products in another order),
    so the tolerance is a few hundred ulps of unit-size states after 200 steps."""
    conditions = Conditions(gust=Gust(0.05, 1.0), measurements=Measurements.from_sigmas(SIGMAS, ("x", "y", "theta"), 0.01),
                            estimator="kf")
    batch = fly(algorithm=1, conditions=conditions, t_final=2, n_runs=5, seed=5)
    alone = fly(algorithm=1, conditions=conditions, t_final=2, n_runs=1, first_run=3, seed=5)
    np.testing.assert_allclose(batch.states[3], alone.states[0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(batch.estimates[3], alone.estimates[0], rtol=0, atol=1e-12)
    other = fly(algorithm=1, conditions=conditions, t_final=2, n_runs=1, first_run=3, seed=6)
    assert np.abs(other.states[0] - alone.states[0]).max() > 1e-6


def test_a_constant_wind_pushes_algorithm_1_to_the_offset_its_law_predicts():
    """Constant d_x: at the equilibrium tan(theta*) = -d_x / (m g) and u1 = k1 theta* + k3 x*
    = -d_x (eqs 16, 23 with the wind force added to m x''), so x* = (-d_x - k1 theta*) / k3.
    With the paper gains k = (8, 8, 1, 4) and d_x = 0.1: theta* = -atan(0.1), x* = -0.1 + 8 atan(0.1).
    The flight is sampled at 100 Hz: the offset of a static law does not depend on the sampling."""
    flight = fly(algorithm=1, conditions=Conditions(wind=constant_wind((0.1, 0.0))), t_final=40)
    theta_star = -math.atan(0.1)
    x_star = -0.1 - 8 * theta_star
    final = flight.states[0, :, -1]
    assert final[4] == pytest.approx(theta_star, abs=1e-6)
    assert final[0] == pytest.approx(x_star, abs=1e-5)


@pytest.mark.parametrize("make, message", [
    (lambda: Conditions(estimator="kf"), "needs measurements"),
    (lambda: Conditions(measurements=Measurements.from_sigmas(SIGMAS, ("x", "y", "theta"), 0.01)), "all six states"),
    (lambda: Conditions(estimator="ukf"), "estimator must be one of"),
    (lambda: Conditions(drag=-0.1), "drag"),
    (lambda: Conditions(gust=0.3), "gust must be a Gust"),
])
def test_bad_conditions_are_refused_in_one_line(make, message):
    with pytest.raises((ValueError, TypeError), match=message) as err:
        make()
    assert "\n" not in str(err.value)


def test_bad_run_counts_are_refused():
    with pytest.raises(ValueError, match="n_runs"):
        fly(algorithm=1, n_runs=0, t_final=1)
    with pytest.raises(ValueError, match="substeps"):
        fly(algorithm=1, substeps=0, t_final=1)


# --- deterministic wind on the continuous loop (simulate) -----------------------------------

from pvtol_design.analysis import open_air as air  # noqa: E402
from pvtol_design.model.environment import Wind  # noqa: E402


def test_still_air_reproduces_todays_runs_bit_for_bit():
    """Issue 12 item 4: drag 0 and no wind (or a zero Wind) build today's loop, so every
    sample is the same bit for bit, on the fast and the python-control back ends."""
    for backend, extra in (("fast", {"accelerator": "numpy"}), ("python-control", {"t_final": 5.0})):
        today = simulate(algorithm=1, backend=backend, **extra)
        still = simulate(algorithm=1, backend=backend, drag=0.0, wind=Wind(), **extra)
        assert np.array_equal(today.states, still.states) and np.array_equal(today.outputs, still.outputs)
        assert today.params == still.params


@pytest.mark.parametrize("backend", ["fast", "python-control"])
def test_algorithm_1_under_a_constant_wind_settles_where_its_law_says(backend):
    """The continuous loop under d_x = 0.1 N: x* = -0.1 + 8 atan(0.1), theta* = -atan(0.1)
    (see the sampled test above); at 40 s the slowest mode (the pole at -1, fourfold, so
    t^3 e^-t) has decayed below 1e-13 of the start."""
    r = simulate(algorithm=1, backend=backend, wind=constant_wind((0.1, 0.0)), t_final=40.0,
                 **({"accelerator": "numpy"} if backend == "fast" else {}))
    final = r.final_state()
    assert final["theta"] == pytest.approx(-math.atan(0.1), abs=1e-8)
    assert final["x"] == pytest.approx(-0.1 + 8 * math.atan(0.1), abs=1e-7)


def test_a_sampled_flight_in_wind_is_simulates_sampled_run():
    """`fly` (RK4, wind evaluated at each stage) against `simulate`'s sampled-data loop with the
    same wind source block (RK45, rtol 1e-11): a sinusoid and a step gust on the RK4 grid
    (1.005 s = 201 steps of 5 ms), agreement to the RK4 error of the noise-free test (1e-9).
    A step between grid points is resolved only to O(h): 1.0063 s gives an error of order
    d h = 1e-4 x the loop's gain, far above 1e-9 (checked, so the documented limit is real)."""
    from pvtol_design.model.environment import sinusoidal_gust, step_gust

    errors = []
    for wind in (sinusoidal_gust((0.05, 0.02, 0.01), 0.3), step_gust((0.1, 0.0), at=1.005),
                 step_gust((0.1, 0.0), at=1.0063)):
        flight = fly(algorithm=1, conditions=Conditions(wind=wind, drag=0.2), t_final=8)
        ref = simulate(algorithm=1, wind=wind, drag=0.2, sample_time=0.01, t_final=8, accelerator="numpy",
                       rtol=1e-11, atol=1e-13)
        errors.append(float(np.abs(flight.states[0, :, -1] - ref.states[:6, -1]).max()))
    assert errors[0] < 1e-9 and errors[1] < 1e-9
    assert errors[2] > 1e-7


def test_who_rejects_a_constant_wind():
    """Issue 12 item 4 (module notes of analysis.open_air): under d_x = 0.02 N every
    controller holds position with the tilt theta* = -atan(d_x / m g); the static laws keep a
    flat-point offset, the tracking controller's integral action removes it (the flat point
    returns to its reference, 1e-9 after 120 s; x keeps the lever -eps sin theta*). Under
    0.1 N Algorithm 3 (its theta command saturates at c = 0.1 rad) cannot tilt enough and
    drifts downwind."""
    rows = {r.controller: r for r in air.wind_offsets((0.02, 0.0), controllers=("1", "3", "lqr", "tracking"),
                                                      accelerator="numpy")}
    for row in rows.values():
        assert row.status == "ok" and not row.drifts
        assert row.theta == pytest.approx(-math.atan(0.02), abs=1e-5)
    for name in ("1", "3", "lqr"):
        assert abs(rows[name].xbar) > 0.1
    # Algorithm 1's offset in closed form (see the sampled test above): x* = -d_x + 8 atan(d_x),
    # and the flat point xbar = x + (I / (m l)) sin(theta) (unit vehicle)
    assert rows["1"].x == pytest.approx(-0.02 + 8 * math.atan(0.02), abs=1e-6)
    assert rows["1"].xbar == pytest.approx(-0.02 + 8 * math.atan(0.02) + math.sin(-math.atan(0.02)), abs=1e-6)
    assert abs(rows["tracking"].xbar) < 1e-6 and abs(rows["tracking"].ybar) < 1e-6
    assert rows["tracking"].x == pytest.approx(-math.sin(-math.atan(0.02)), abs=1e-6)
    strong = air.wind_offsets((0.1, 0.0), controllers=("3",), accelerator="numpy")[0]
    assert strong.drifts and strong.x > 100


# --- noise Monte Carlo ----------------------------------------------------------------------

def test_a_noise_monte_carlo_does_not_depend_on_its_chunks_or_workers():
    """Runs depend only on (seed, index): chunks of 2 and of 3, in this process or on a
    process pool, give the same per-run RMS (to rounding: BLAS sums batches differently)."""
    from pvtol_design.analysis.sweeps import ProcessPool

    meas = Measurements.from_sigmas(SIGMAS, ("x", "y", "theta"), 0.01)
    conditions = Conditions(gust=Gust(0.05, 1.0), measurements=meas, estimator="kf")
    a = air.noise_montecarlo("1", conditions, n=6, t_final=3.0, chunk_size=2)
    b = air.noise_montecarlo("1", conditions, n=6, t_final=3.0, chunk_size=3)
    with ProcessPool(2) as pool:
        c = air.noise_montecarlo("1", conditions, n=6, t_final=3.0, chunk_size=3, executor=pool)
    for other in (b, c):
        for key in ("x", "y", "theta"):
            np.testing.assert_allclose(other.rms[key], a.rms[key], rtol=1e-9, atol=0)
            np.testing.assert_allclose(other.estimation_rms[key], a.estimation_rms[key], rtol=1e-9, atol=0)
    assert np.all(a.outcome == 0) and a.t_final == 3.0
    assert len(set(np.round(a.rms["x"], 12))) == 6  # six different seeds


def test_the_rms_table_has_every_controller_and_case_and_the_ekf_wins_away_from_hover():
    """Every (controller, case) row; the EKF's position estimate beats the 1 cm sensor noise
    everywhere. Algorithms 2 and 3 climb from y ~ 0 to y_d = 20 with f far from m g: the KF's
    hover model is wrong there and the EKF's estimation error is smaller (the same seeds, so
    the same noise, for both)."""
    rows = air.rms_table(n_runs=2, t_final=2.0)
    assert {(r["controller"], r["case"]) for r in rows} == {
        (c, k) for c in air.TABLE_CONTROLLERS for k in air.standard_cases()}
    by = {(r["controller"], r["case"]): r for r in rows}
    for r in rows:
        assert r["runs_ok"] == 2
        assert ("est_rms_x" in r) == (r["case"] != "gust, true state")
    for name in ("2", "3"):
        assert by[(name, "noise, ekf")]["est_rms_x"] < 0.5 * by[(name, "noise, kf")]["est_rms_x"]


def test_a_wind_beyond_double_precision_fails_at_the_start_instead_of_crashing():
    """The solver cannot take a first step when the force overflows (1e308 N): the run is
    "failed" at t = 0 with its one sample, not an exception (found by fuzzing the CLI)."""
    import warnings

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        r = simulate(algorithm=1, wind=constant_wind((1e308, 0.0)), t_final=0.2, accelerator="numpy")
    assert any("overflow" in str(w.message) for w in caught)  # numpy says so, in scipy's step-size code
    assert r.status == "failed" and r.t_end == 0.0 and r.t.size == 1


def test_a_noise_monte_carlo_resumes_from_its_checkpoint_with_the_same_answer(tmp_path, monkeypatch):
    """A checkpoint cut after its first chunk, with a torn last line (a kill mid-write),
    resumes to the uninterrupted answer exactly; other arguments are refused naming the
    difference."""
    meas = Measurements.from_sigmas(SIGMAS, ("x", "y", "theta"), 0.01)
    conditions = Conditions(gust=Gust(0.05, 1.0), measurements=meas, estimator="kf")
    path = tmp_path / "noise.ckpt"
    whole = air.noise_montecarlo("1", conditions, n=6, t_final=2.0, chunk_size=2, checkpoint=path)
    lines = path.read_bytes().split(b"\n")
    assert len(lines) == 5 and lines[-1] == b""  # header, three chunks
    path.write_bytes(b"\n".join(lines[:2]) + b"\n" + lines[2][: len(lines[2]) // 2])
    ran = []
    real_chunk = air._chunk
    monkeypatch.setattr(air, "_chunk", lambda task: ran.append(task[2]) or real_chunk(task))
    resumed = air.noise_montecarlo("1", conditions, n=6, t_final=2.0, chunk_size=2, checkpoint=path)
    assert ran == [2, 4]  # the first chunk was read back, the torn second and the third rerun
    assert len(path.read_bytes().split(b"\n")) == 5
    for key in ("x", "y", "theta"):
        assert np.array_equal(resumed.rms[key], whole.rms[key])
        assert np.array_equal(resumed.estimation_rms[key], whole.estimation_rms[key])
    assert np.array_equal(resumed.outcome, whole.outcome)
    with pytest.raises(ValueError, match="different run: seed"):
        air.noise_montecarlo("1", conditions, n=6, seed=1, t_final=2.0, chunk_size=2, checkpoint=path)


def test_a_controller_block_of_another_origin_flies_like_the_packages_own():
    """A plain `control.nlsys` controller (no kernel of its own: `kernel_of` wraps its output
    function, one state at a time) flies run by run and gives the native block's flight."""
    import control as ct

    from pvtol_design.controllers.algorithms import make_controller

    native = make_controller(1)
    foreign = ct.nlsys(None, lambda t, x, u, params: native.output(t, x, u), name="foreign",
                       inputs=native.input_labels, outputs=native.output_labels)
    conditions = Conditions(gust=Gust(0.05, 1.0))
    a = fly(native, conditions=conditions, scenario="paper-alg1", t_final=1.0, n_runs=2)
    b = fly(foreign, conditions=conditions, scenario="paper-alg1", t_final=1.0, n_runs=2)
    np.testing.assert_allclose(b.states, a.states, rtol=0, atol=1e-12)


def test_the_kfs_estimation_error_in_a_noise_only_flight_has_its_lyapunov_covariance():
    """Near hover, without process noise, the KF's filtered error obeys
    e_{k+1} = F e_k + K v_{k+1} (F = (I - K C) Ad, exactly for theta, whose model is linear,
    and to the model's O(theta^3) for x), starting from e_0 = K v_0 (the filter starts at the
    true state): Cov e_k = S_k, S_0 = K R K^T, S_{k+1} = F S_k F^T + K R K^T, and
    Cov(e_i, e_j) = F^{j-i} S_i. The reference K is built here (the hover model written out,
    scipy's DARE), not the package's. The mean of e^2 over T samples and N runs has
    expectation mean_k S_k and, the errors being Gaussian, variance
    (2 / (N T^2)) sum_{i,j} Cov(e_i, e_j)^2: the flight's must be within 5 sd of it. (y is
    left out: the hover model's f (1 - cos theta) bias adds to its error.)"""
    import scipy.linalg
    from reference_model import discrete_covariance, hover_model, noise_input

    prm, ts, n_runs, t_final = PVTOLParams(), 0.01, 20, 3.0
    w = np.diag([0.005, 0.005, 0.0]) + 1e-6 * np.eye(3)
    meas = Measurements.from_sigmas(SIGMAS, ("x", "y", "theta"), ts)
    flight = fly(algorithm=1, conditions=Conditions(measurements=meas, estimator="kf", process_psd=w),
                 t_final=t_final, n_runs=n_runs, seed=4)
    a, _ = hover_model(0.0, prm)
    ad = scipy.linalg.expm(a * ts)
    g = noise_input(prm)
    c, r = np.eye(6)[[0, 2, 4]], np.diag(np.square(SIGMAS))
    p = scipy.linalg.solve_discrete_are(ad.T, c.T, discrete_covariance(a, g @ w @ g.T, ts), r)
    k = p @ c.T @ np.linalg.inv(c @ p @ c.T + r)
    f = (np.eye(6) - k @ c) @ ad
    n = flight.t.size
    s = [k @ r @ k.T]
    for _ in range(n - 1):
        s.append(f @ s[-1] @ f.T + k @ r @ k.T)
    errors = flight.estimation_errors()
    for row in (0, 4):
        expected = np.mean([sk[row, row] for sk in s])
        cross = 0.0
        for i in range(n):
            m = s[i]
            cross += m[row, row] ** 2
            for _ in range(i + 1, n):
                m = f @ m
                cross += 2 * m[row, row] ** 2
        sd = np.sqrt(2 * cross / (n_runs * n**2))
        measured = np.mean(errors[:, row] ** 2)
        assert abs(measured - expected) <= 5 * sd, (row, measured, expected, sd)
        assert sd < 0.25 * expected  # the check is sharp enough to see a wrong gain or noise scale


@pytest.mark.parametrize("t_final, ts, n", [(0.3, 0.1, 4), (0.7, 0.1, 8), (2.0, 0.02, 101), (1.0, 0.3, 4)])
def test_the_sample_grid_ends_at_t_final_despite_rounding(t_final, ts, n):
    """Samples at k Ts for k = 0 .. floor(t_final / Ts) in exact arithmetic: 0.3 / 0.1 and
    0.7 / 0.1 are 2.9999999999999996 and 6.999999999999999 in floating point, and must still
    give the sample at t_final."""
    flight = fly(algorithm=1, conditions=Conditions(sample_time=ts), t_final=t_final)
    assert flight.t.size == n
    np.testing.assert_allclose(flight.t, np.arange(n) * ts, rtol=0, atol=1e-15)
