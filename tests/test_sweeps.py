"""Region-of-attraction maps and parameter-mismatch Monte Carlo (pvtol_design.analysis.sweeps, issue 4).

Expected values come from outside the code under test: an independent per-trajectory
`scipy.integrate.solve_ivp` on the paper's equations typed in here (eqs 1-3 with
m = I = l = 1, Algorithm 1 by eqs 16, 17, 23 with k = (8, 8, 1, 4)), hand derivations
(the altitude offset a mass mismatch leaves), and `simulate` + `metrics` for the metrics.
numba compiles once per process: the grids are module-scoped fixtures.
"""

from __future__ import annotations

import concurrent.futures
import csv
import json
import math
import os
import pickle

import numpy as np
import pytest
from matplotlib.figure import Figure
from scipy.integrate import solve_ivp

from pvtol_design.analysis import sweeps
from pvtol_design.controllers.algorithms import make_controller
from pvtol_design.model.blocks import HAVE_NUMBA
from pvtol_design.model.params import PVTOLParams

needs_numba = pytest.mark.skipif(not HAVE_NUMBA, reason="numba is not installed")

GRID = (16, 16)
VARY = {"x": (-10.0, 10.0), "theta": (-1.5, 1.5)}


# ------------------------------------------------------------------ independent reference


def _paper_alg1_rhs(t, s, y_d):
    """Eqs 1-3 (m = I = l = 1, g = 1) under Algorithm 1: eq 23 with k = (8, 8, 1, 4), eqs 16-17."""
    x, xd, y, yd, th, thd = s
    u1 = 8 * th + 8 * thd + 1 * x + 4 * xd
    u2 = -2 * yd - (y - y_d) + 1.0
    f = math.sin(th) * u1 + math.cos(th) * u2
    tau = -math.cos(th) * u1 + math.sin(th) * u2
    return [xd, f * math.sin(th) - tau * math.cos(th), yd, f * math.cos(th) + tau * math.sin(th) - 1.0, thd, tau]


def _reference_outcome(s0, *, t_final=30.0, y_d=1.0, rtol=1e-6, atol=1e-9, theta_bound=math.pi):
    """Classify one run with plain solve_ivp and terminal events (the documented criterion)."""

    def tumbled(t, s, y_d):
        return theta_bound - abs(s[4])

    def left_bound(t, s, y_d):
        return 1e4 - max(abs(v) for v in s) if all(math.isfinite(v) for v in s) else -1.0

    tumbled.terminal = left_bound.terminal = True
    sol = solve_ivp(_paper_alg1_rhs, (0.0, t_final), s0, method="RK45", rtol=rtol, atol=atol,
                    events=[tumbled, left_bound], args=(y_d,))
    if sol.status == 1:
        return "diverged"
    if sol.status != 0:
        return "undecided"
    distance = np.max(np.abs(sol.y[:, -1] - np.array([0, 0, y_d, 0, 0, 0])))
    return "converged" if distance <= 1e-3 else "undecided"


# -------------------------------------------------------------------------------- fixtures


@pytest.fixture(scope="module")
def grid_numpy():
    return sweeps.basin(1, vary=VARY, grid=GRID, accelerator="numpy")


@pytest.fixture(scope="module")
def grid_numba():
    if not HAVE_NUMBA:
        pytest.skip("numba is not installed")
    return sweeps.basin(1, vary=VARY, grid=GRID, accelerator="numba")


# ------------------------------------------------------------------------------------ basin


def test_basin_result_shapes_axes_and_counts(grid_numpy):
    r = grid_numpy
    assert r.names == ("x", "theta")
    np.testing.assert_array_equal(r.values[0], np.linspace(-10, 10, GRID[0]))
    np.testing.assert_array_equal(r.values[1], np.linspace(-1.5, 1.5, GRID[1]))
    assert r.outcome.shape == GRID and r.t_end.shape == GRID and r.final_state.shape == GRID + (6,)
    assert sum(r.counts.values()) == GRID[0] * GRID[1]
    assert r.counts == {name: int(np.sum(r.outcome == k)) for k, name in enumerate(sweeps.OUTCOMES)}
    assert r.base_state == (0.0, 0.0, 1.0, 0.0, 0.0, 0.0)  # hover at y = y_d = 1 (sec 2.1.1)
    # runs that did not stop early end at t_final
    finished = np.isin(r.outcome, [sweeps.CONVERGED, sweeps.UNDECIDED])
    assert np.all(r.t_end[finished] == 30.0) and np.all(r.t_end[~finished] < 30.0)


def test_algorithm_1_fails_far_from_the_origin_sec_2_1_1(grid_numpy):
    """Sec 2.1.1: Algorithm 1 converges near hover but "fails if x(0) is far from the origin"."""
    r = grid_numpy
    names = r.outcome_names()
    mid = np.argmin(np.abs(r.values[1]))  # theta(0) closest to 0
    near = np.abs(r.values[0]) <= 3
    assert set(names[near, mid]) == {"converged"}
    assert names[0, mid] == "diverged" and names[-1, mid] == "diverged"  # x(0) = -10 and 10
    assert r.counts["converged"] > 0 and r.counts["diverged"] > 0


def test_basin_agrees_with_an_independent_solve_ivp_on_the_paper_equations(grid_numpy):
    r = grid_numpy
    rng = np.random.default_rng(7)
    picks = rng.choice(r.outcome.size, size=40, replace=False)
    disagree = []
    for k in picks:
        i, j = np.unravel_index(k, r.outcome.shape)
        s0 = [r.values[0][i], 0.0, 1.0, 0.0, r.values[1][j], 0.0]
        expected = _reference_outcome(s0)
        if expected != r.outcome_names()[i, j]:
            disagree.append((s0, expected, r.outcome_names()[i, j]))
    assert not disagree


@needs_numba
def test_numba_and_numpy_batches_give_the_same_classification(grid_numba, grid_numpy):
    assert grid_numba.accelerator == "numba" and grid_numpy.accelerator == "numpy"
    np.testing.assert_array_equal(grid_numba.outcome, grid_numpy.outcome)
    # Same RK45 formulas, summed in another order: the stop times agree to rounding unless a
    # step's error estimate lands within rounding of the acceptance threshold (err = 1); from
    # then on the two step sequences differ and a stop time (a step end) may move by up to a
    # step. So: nearly all agree to rounding, the rest within a few per cent (a step of a
    # diverging run near its stop is a small fraction of the stop time).
    close = np.isclose(grid_numba.t_end, grid_numpy.t_end, rtol=1e-9, atol=1e-12)
    assert close.mean() >= 0.97
    np.testing.assert_allclose(grid_numba.t_end, grid_numpy.t_end, rtol=0.05)
    assert grid_numba.compile_time >= 0 and grid_numba.elapsed > 0


def test_classification_is_the_same_at_tighter_tolerances(grid_numpy):
    tight = sweeps.basin(1, vary=VARY, grid=GRID, accelerator="numpy", rtol=1e-9, atol=1e-11)
    np.testing.assert_array_equal(tight.outcome, grid_numpy.outcome)


def test_the_tumbling_bound_changes_no_outcome_only_the_stop_time(grid_numpy):
    """|theta| > pi as a stop (the default) against no theta bound at all (state bound only)."""
    unbounded = sweeps.basin(1, vary=VARY, grid=GRID, accelerator="numpy", theta_bound=math.inf)
    np.testing.assert_array_equal(unbounded.outcome, grid_numpy.outcome)
    diverged = grid_numpy.outcome == sweeps.DIVERGED
    assert np.all(grid_numpy.t_end[diverged] <= unbounded.t_end[diverged])
    assert "|theta| > 3.14159" in grid_numpy.criterion and "|theta| >" not in unbounded.criterion


def test_algorithm_2_singular_where_theta_reaches_half_pi_eq_32():
    """Eq 32 divides by cos(theta): |theta(0)| >= pi/2 is singular at once; hover converges."""
    r = sweeps.basin(2, vary={"theta": (-1.6, 1.6), "thetadot": (-1.0, 1.0)}, grid=(5, 3),
                     t_final=1.0, accelerator="numpy")
    names = r.outcome_names()
    assert r.base_state == (0.0, 0.0, 20.0, 0.0, 0.0, 0.0)  # paper scenario's y_d = 20 (sec 2.2.1)
    assert set(names[[0, -1], :].ravel()) == {"singular"}
    np.testing.assert_array_equal(r.t_end[[0, -1], :], 0.0)
    assert names[2, 1] == "converged"  # theta = thetadot = 0 at hover: the equilibrium itself
    assert set(names[1:-1, [0, 2]].ravel()) == {"undecided"}  # still moving after 1 s
    assert "singular: |theta| reached pi/2" in r.criterion


def test_a_controller_block_gives_the_same_map_as_its_algorithm_and_options():
    block = make_controller(1, poles=(-2, -2, -1, -1))
    by_block = sweeps.basin(block, grid=(6, 6), accelerator="numpy")
    by_options = sweeps.basin(1, grid=(6, 6), accelerator="numpy", controller_options={"poles": (-2, -2, -1, -1)})
    np.testing.assert_array_equal(by_block.outcome, by_options.outcome)
    np.testing.assert_array_equal(by_block.t_end, by_options.t_end)


def test_x0_sets_the_other_states_and_y_d_the_target():
    r = sweeps.basin(1, vary={"x": (-1, 1), "y": (0, 4)}, grid=(3, 3), x0=(0, 0, 0, 0, 0, 0.1),
                     y_d=2.0, t_final=40.0, accelerator="numpy")
    assert r.base_state == (0.0, 0.0, 0.0, 0.0, 0.0, 0.1) and r.y_d == 2.0
    assert r.counts["converged"] == 9
    np.testing.assert_allclose(r.final_state[..., 2], 2.0, atol=1e-3)


@pytest.mark.parametrize("algorithm", [1, 3])
def test_the_default_convergence_tolerance_is_1e_3_pinned_by_runs_either_side_of_it(algorithm):
    """Issue 10 item 2: the criterion's tolerance times 100 passed every sweep test. Runs that
    start 1 % inside and 1 % outside 1e-3 of hover, over 1e-6 s (they barely move), must be
    converged and undecided: x(0) = 0.99e-3 with theta(0) = -0.99e-3 converges, any 1.01e-3
    does not."""
    r = sweeps.basin(algorithm, vary={"x": (0.99e-3, 1.01e-3), "theta": (-0.99e-3, 1.01e-3)},
                     grid=(2, 2), t_final=1e-6, accelerator="numpy", progress=False)
    assert np.max(np.abs(r.final_state[..., 0] - r.values[0][:, None])) < 1e-9  # they barely moved
    expected = np.array([["converged", "undecided"], ["undecided", "undecided"]])
    np.testing.assert_array_equal(np.array(sweeps.OUTCOMES)[r.outcome], expected)
    assert "within 0.001 of the hover equilibrium" in r.criterion


@pytest.mark.parametrize("tol", [1e-3, 0.05])
def test_classify_counts_a_state_just_inside_the_tolerance_and_not_one_just_outside(tol):
    for index in range(6):
        inside, outside = np.zeros((2, 6)), np.zeros((2, 6))
        inside[:, 2] = outside[:, 2] = 4.0  # y at y_hover
        inside[0, index] += 0.99 * tol
        inside[1, index] -= 0.99 * tol
        outside[0, index] += 1.01 * tol
        outside[1, index] -= 1.01 * tol
        status = np.full(2, sweeps.integrate.OK)
        assert list(sweeps.classify(status, inside, 4.0, converge_tol=tol)) == [sweeps.CONVERGED] * 2
        assert list(sweeps.classify(status, outside, 4.0, converge_tol=tol)) == [sweeps.UNDECIDED] * 2


def test_basin_csv_has_the_documented_header_and_one_row_per_point(grid_numpy, tmp_path):
    path = tmp_path / "basin.csv"
    path.write_text("old contents\n")
    assert grid_numpy.to_csv(path) == path
    with open(path, newline="") as handle:
        rows = list(csv.reader(handle))
    assert rows[0] == ["x", "theta", "outcome", "t_end"]
    assert len(rows) == 1 + GRID[0] * GRID[1]
    i, j = 3, 5
    row = rows[1 + i * GRID[1] + j]
    assert float(row[0]) == grid_numpy.values[0][i] and float(row[1]) == grid_numpy.values[1][j]
    assert row[2] == sweeps.OUTCOMES[grid_numpy.outcome[i, j]] and float(row[3]) == grid_numpy.t_end[i, j]
    assert sorted(os.listdir(tmp_path)) == ["basin.csv"]  # no temporary file left
    with pytest.raises(FileNotFoundError):
        grid_numpy.to_csv(tmp_path / "missing" / "basin.csv")


def test_basin_figure_and_json_summary(grid_numpy):
    fig = grid_numpy.figure()
    assert isinstance(fig, Figure) and len(fig.axes) == 1
    d = json.loads(json.dumps(grid_numpy.to_dict(), allow_nan=False))
    assert d["grid"] == list(GRID) and d["vary"] == {"x": [-10.0, 10.0], "theta": [-1.5, 1.5]}
    assert d["counts"] == grid_numpy.counts and math.isclose(sum(d["fractions"].values()), 1.0)
    assert d["criterion"].startswith("converged: at t = 30 s")
    assert set(d["timing"]) == {"elapsed_s", "sims_per_second", "compile_s"}


@pytest.mark.parametrize(
    ("kwargs", "error", "message"),
    [
        ({"vary": {"x": (-1, 1)}}, ValueError, "exactly two states"),
        ({"vary": {"x": (-1, 1), "z": (0, 1)}}, ValueError, "unknown state 'z'"),
        ({"vary": {"x": (1, -1), "y": (0, 1)}}, ValueError, "low must be below high"),
        ({"vary": {"x": (0, 1), "y": (0, math.nan)}}, ValueError, "must be finite"),
        ({"vary": {"x": 1, "y": (0, 1)}}, TypeError, "must be a pair"),
        ({"grid": (1, 5)}, ValueError, "grid sizes must be integers >= 2"),
        ({"grid": (5.5, 5)}, ValueError, "grid sizes"),
        ({"grid": 10}, TypeError, "grid must be a pair"),
        ({"t_final": -1}, ValueError, "t_final must be positive"),
        ({"converge_tol": 0}, ValueError, "converge_tol must be positive"),
        ({"theta_bound": 0}, ValueError, "theta_bound must be a positive number"),
        ({"accelerator": "gpu"}, ValueError, "accelerator must be one of"),
        ({"x0": (0, 0, 0)}, ValueError, "x0 must have 6 entries"),
        ({"chunk_size": 0}, ValueError, "chunk_size must be a positive integer"),
        ({"executor": "pool"}, TypeError, "executor must be a concurrent.futures.Executor"),
        ({"controller_options": {"c": 0.2}}, ValueError, "option c does not apply to Algorithm 1"),
    ],
)
def test_bad_basin_options_are_one_line_errors(kwargs, error, message):
    with pytest.raises(error, match=message) as info:
        sweeps.basin(1, **{"grid": (3, 3), "accelerator": "numpy", **kwargs})
    assert "\n" not in str(info.value)


def test_a_controller_that_is_not_a_kernel_block_is_refused():
    import control as ct

    foreign = ct.nlsys(None, lambda t, x, u, p: np.array([1.0, 0.0]), name="foreign",
                       inputs=["x", "xdot", "y", "ydot", "theta", "thetadot", "y_d"], outputs=["f", "tau"])
    with pytest.raises(ValueError, match="native kernel"):
        sweeps.basin(foreign, grid=(3, 3), y_d=1.0)
    with pytest.raises(ValueError, match="controller_options apply only"):
        sweeps.basin(make_controller(1), grid=(3, 3), controller_options={"poles": (-1, -1, -1, -1)})


def test_progress_bar_counts_every_run(capsys):
    sweeps.basin(1, grid=(4, 4), accelerator="numpy", chunk_size=5, progress=True)
    assert "16/16" in capsys.readouterr().err


# --------------------------------------------------------------------------- scale-out


def test_a_chunk_pickles_and_the_worker_function_rebuilds_its_loop():
    """`run_chunk` gets only picklable data (plain pickle, as ProcessPoolExecutor uses) and
    rebuilds the loop from the algorithm number: the same result as the caller's loop."""
    setup = sweeps._setup(1, PVTOLParams(), {"poles": (-2, -1.5, -1, -1)})
    x0s = np.array([[1.0, 0, 1, 0, 0.2, 0], [9.0, 0, 1, 0, 1.0, 0]])
    exts = np.ones((2, 1))
    ps = np.tile(setup.params, (2, 1))
    chunk = sweeps.Chunk(spec=setup.spec, x0s=x0s, exts=exts, ps=ps, t_final=30.0, rtol=1e-6, atol=1e-9,
                         state_bound=1e4, theta_bound=math.pi, converge_tol=1e-3, y_d=np.ones(2),
                         y_hover=np.ones(2), accelerator="numpy", plant_offset=0)
    copy = pickle.loads(pickle.dumps(chunk))
    sweeps._loop_from_spec.cache_clear()
    remote = sweeps.run_chunk(copy)
    local = sweeps._execute(setup.loop, chunk)
    np.testing.assert_array_equal(remote.outcome, local.outcome)
    np.testing.assert_array_equal(remote.final_state, local.final_state)
    assert list(remote.outcome) == [sweeps.CONVERGED, sweeps.DIVERGED]


def test_an_executor_needs_a_controller_it_can_rebuild():
    import control as ct

    from pvtol_design.model.blocks import Kernel, make_block

    def law(t, x, u, p):
        return p[0] * (1.0 + 0.0 * u[0]), 0.0 * u[0] - p[1] * u[4] - p[2] * u[5]

    custom = make_block(Kernel(update=None, output=law, param_names=("g0", "kth", "kw")), name="custom",
                        inputs=["x", "xdot", "y", "ydot", "theta", "thetadot", "y_d"], outputs=["f", "tau"],
                        params={"g0": 1.0, "kth": 2.0, "kw": 3.0})
    assert isinstance(custom, ct.NonlinearIOSystem)
    local = sweeps.basin(custom, vary={"theta": (-0.5, 0.5), "thetadot": (-0.5, 0.5)}, grid=(3, 3),
                         t_final=2.0, y_d=0.0, accelerator="numpy")
    assert local.algorithm is None and local.outcome.shape == (3, 3)
    with concurrent.futures.ThreadPoolExecutor(1) as pool:
        with pytest.raises(ValueError, match="an executor needs a controller made by make_controller"):
            sweeps.basin(custom, grid=(3, 3), y_d=0.0, accelerator="numpy", executor=pool)


def test_a_dask_local_cluster_gives_the_local_answer(grid_numpy):
    """Issue 4 item 4: the same call through ``Client(LocalCluster(...)).get_executor()``."""
    distributed = pytest.importorskip("distributed")
    import warnings

    with warnings.catch_warnings():
        # dask may warn about its own start-up on a busy machine (an unresponsive event
        # loop, a port in use); those are dask's diagnostics, not our results.
        warnings.filterwarnings("ignore", message=".*event loop was unresponsive.*")
        warnings.filterwarnings("ignore", message=".*[Pp]ort .* is already in use.*")
        with distributed.LocalCluster(n_workers=2, processes=True, threads_per_worker=1,
                                      dashboard_address=None) as cluster, distributed.Client(cluster) as client:
            remote = sweeps.basin(1, vary=VARY, grid=GRID, accelerator="numpy", chunk_size=64,
                                  executor=client.get_executor())
    np.testing.assert_array_equal(remote.outcome, grid_numpy.outcome)
    # other chunks, other numpy array sizes: the same steps up to rounding
    np.testing.assert_allclose(remote.t_end, grid_numpy.t_end, rtol=1e-9)


# --------------------------------------------------------------------------- Monte Carlo


def test_draws_are_seeded_positive_and_per_parameter_independent():
    nominal = PVTOLParams(mass=2.0, gravity=9.81, inertia=0.5, arm_length=0.3)
    a = sweeps.draw_parameters(nominal, {"mass": 0.1, "inertia": 0.2}, n=20_000, seed=3)
    b = sweeps.draw_parameters(nominal, {"mass": 0.1, "inertia": 0.2}, n=20_000, seed=3)
    np.testing.assert_array_equal(a, b)
    assert a.shape == (20_000, 4)
    np.testing.assert_array_equal(a[:, 1], 9.81)  # no spread: nominal exactly
    np.testing.assert_array_equal(a[:, 3], 0.3)
    # normal: mean nominal, standard deviation spread * nominal (4 standard errors)
    for col, centre, rel in ((0, 2.0, 0.1), (2, 0.5, 0.2)):
        sd = rel * centre
        assert abs(a[:, col].mean() - centre) < 4 * sd / math.sqrt(a.shape[0])
        assert abs(a[:, col].std() - sd) < 4 * sd / math.sqrt(2 * a.shape[0])
    # changing another parameter's spread leaves the mass draws alone
    c = sweeps.draw_parameters(nominal, {"mass": 0.1, "inertia": 0.05, "gravity": 0.3}, n=20_000, seed=3)
    np.testing.assert_array_equal(c[:, 0], a[:, 0])
    assert not np.array_equal(c[:, 1], a[:, 1])


def test_uniform_draws_lie_within_the_half_width_and_wide_spreads_stay_positive():
    nominal = PVTOLParams()
    u = sweeps.draw_parameters(nominal, {"mass": 0.25}, n=5000, distribution="uniform", seed=1)
    assert u[:, 0].min() >= 0.75 and u[:, 0].max() <= 1.25
    assert u[:, 0].min() < 0.76 and u[:, 0].max() > 1.24
    wide = sweeps.draw_parameters(nominal, {"mass": 2.0, "inertia": 3.0}, n=5000, seed=2)
    assert np.all(wide > 0)
    # truncation, not clipping: no mass piles up on a boundary value
    assert np.unique(wide[:, 0]).size == 5000


@pytest.mark.parametrize(
    ("kwargs", "error", "message"),
    [
        ({"spread": {"mass": -0.1}}, ValueError, "spread\\['mass'\\] must be >= 0"),
        ({"spread": {"length": 0.1}}, ValueError, "unknown parameter 'length'"),
        ({"distribution": "cauchy"}, ValueError, "distribution must be one of normal, uniform"),
        ({"n": 0}, ValueError, "n must be a positive integer"),
    ],
)
def test_bad_draw_options_are_errors(kwargs, error, message):
    options = {"spread": {"mass": 0.1}, "n": 3, **kwargs}
    with pytest.raises(error, match=message):
        sweeps.draw_parameters(PVTOLParams(), options.pop("spread"), **options)
    with pytest.raises(error, match=message):
        sweeps.montecarlo(1, accelerator="numpy", **{"n": 3, **kwargs})


@pytest.fixture(scope="module")
def mc_alg1():
    return sweeps.montecarlo(1, n=12, spread={"mass": 0.1, "inertia": 0.1, "arm_length": 0.1},
                             seed=5, accelerator="numpy")


def test_mass_mismatch_leaves_the_altitude_offset_of_eq_17(mc_alg1):
    """u2 = m0 (-2 ydot - (y - y_d)) + m0 g (eq 17, nominal m0 = g = 1) balances m g at
    y* = y_d + (m0 - m) / m0: the steady-state error y_d - y(t_end) is m - 1 (not 0), and
    the run still counts as converged to that (shifted) hover."""
    r = mc_alg1
    assert r.counts["converged"] == r.n
    mass = r.plant_params[:, 0]
    np.testing.assert_allclose(r.metrics["y.steady_state_error"], mass - 1.0, atol=1e-6)
    np.testing.assert_allclose(r.final_state[:, 2], 1.0 + (1.0 - mass), atol=1e-6)
    np.testing.assert_allclose(r.final_state[:, [0, 1, 3, 4, 5]], 0.0, atol=1e-3)


def test_without_spread_the_metrics_are_those_of_simulate(mc_alg1):
    """Zero spread: every run is the paper's Algorithm 1 scenario (sec 2.1.1); the metrics
    equal `metrics.response_metrics` of `simulate` at the same tolerances."""
    from pvtol_design.analysis.metrics import response_metrics
    from pvtol_design.simulation.simulate import simulate

    r = sweeps.montecarlo(1, n=2, spread={}, accelerator="numpy")
    response = simulate(algorithm=1, rtol=1e-6, atol=1e-9, accelerator="numpy")
    expected = response_metrics(response)
    for name in sweeps.METRIC_NAMES:
        signal, key = name.split(".")
        value = getattr(expected[signal], key)
        np.testing.assert_allclose(r.metrics[name], value, rtol=1e-6, atol=1e-9, err_msg=name)


def test_montecarlo_summary_csv_figure_and_json(mc_alg1, tmp_path):
    r = mc_alg1
    s = r.summary()
    x_settle = r.metrics["x.settling_time"]
    assert s["x.settling_time"]["median"] == pytest.approx(float(np.median(x_settle)))
    assert s["x.settling_time"]["p5"] <= s["x.settling_time"]["median"] <= s["x.settling_time"]["p95"]
    assert s["x.settling_time"]["n"] == 12
    d = json.loads(json.dumps(r.to_dict(), allow_nan=False))
    assert d["fraction_converged"] == 1.0 and d["n"] == 12 and d["seed"] == 5
    assert d["spread"] == {"mass": 0.1, "gravity": 0.0, "inertia": 0.1, "arm_length": 0.1}
    assert d["scenario"]["t_final"] == 30.0 and d["scenario"]["y_d"] == 1.0
    path = r.to_csv(tmp_path / "mc.csv")
    with open(path, newline="") as handle:
        rows = list(csv.reader(handle))
    assert rows[0][:7] == ["run", "mass", "gravity", "inertia", "arm_length", "outcome", "t_end"]
    assert rows[0][7:] == list(sweeps.METRIC_NAMES) and len(rows) == 13
    assert float(rows[4][1]) == r.plant_params[3, 0] and rows[4][5] == "converged"
    fig = r.figure()
    assert isinstance(fig, Figure) and len(fig.axes) == len(sweeps.METRIC_NAMES)


def test_a_large_mismatch_is_classified_without_metrics_for_failed_runs():
    """Algorithm 1's gains assume I = l = 1 (sec 2.1); far larger arm lengths and inertias
    make some runs fail: they get no metrics (nan) and are left out of the summary."""
    r = sweeps.montecarlo(1, n=16, spread={"arm_length": 1.5, "inertia": 1.5}, seed=0, accelerator="numpy",
                          x0=(3.0, 0.0, 1.0, 0.0, 0.5, 0.0))
    failed = r.outcome != sweeps.CONVERGED
    assert 0 < np.sum(failed) < r.n
    assert np.all(np.isnan(r.metrics["x.iae"][failed]))
    assert np.all(np.isfinite(r.metrics["x.iae"][~failed]))
    assert r.summary()["x.iae"]["n"] == r.n - int(np.sum(failed))


@needs_numba
def test_montecarlo_numba_matches_numpy(mc_alg1):
    fast_run = sweeps.montecarlo(1, n=12, spread={"mass": 0.1, "inertia": 0.1, "arm_length": 0.1},
                                 seed=5, accelerator="numba")
    np.testing.assert_array_equal(fast_run.outcome, mc_alg1.outcome)
    np.testing.assert_array_equal(fast_run.plant_params, mc_alg1.plant_params)
    for name in sweeps.METRIC_NAMES:
        np.testing.assert_allclose(fast_run.metrics[name], mc_alg1.metrics[name], rtol=1e-6, atol=1e-8, err_msg=name)


def test_hover_altitude_with_a_gravity_mismatch_matches_the_hand_derivation():
    """y* = y_d + (m0 g0 - m g) / (m0 y_kp) for the altitude loop of eq 32 (Algorithm 2)."""
    setup = sweeps._setup(2, PVTOLParams(), None)
    ps = np.tile(setup.params, (3, 1))
    plant = list(setup.plant_index)
    ps[:, plant] = [[1.2, 1.0, 1.0, 1.0], [1.0, 0.9, 1.0, 1.0], [0.8, 1.1, 2.0, 0.5]]
    y = sweeps.hover_altitude(setup.loop, np.full((3, 1), 20.0), ps)
    m, g = ps[:, plant[0]], ps[:, plant[1]]
    np.testing.assert_allclose(y, 20.0 + (1.0 - m * g) / 1.0, rtol=1e-12)


def test_docstring_examples_run():
    import doctest

    failures, tried = doctest.testmod(sweeps, optionflags=doctest.ELLIPSIS)
    assert tried > 0 and failures == 0


@pytest.mark.slow
def test_basin_with_gimbal_limit_matches_point_by_point_simulations():
    """Issue 5 item 2: the region of attraction with a 15 degree gimbal limit (static limit
    in the batch loop) is the one `simulate` gives point by point (compare.basin_map), and it
    is smaller than without the limit."""
    from pvtol_design.analysis.compare import basin_map
    from pvtol_design.model.actuator import ActuatorSpec

    spec = ActuatorSpec.from_degrees(gimbal_max_deg=15)
    vary = {"x": (-3.0, 3.0), "theta": (-1.0, 1.0)}
    limited = sweeps.basin(1, vary=vary, grid=(9, 9), actuator=spec, accelerator="numpy")
    free = sweeps.basin(1, vary=vary, grid=(9, 9), accelerator="numpy")
    per_point = basin_map(1, vary=vary, actuator=spec, grid=(9, 9), accelerator="numpy")
    assert limited.names == per_point.names
    np.testing.assert_array_equal(limited.outcome == sweeps.OUTCOMES.index("converged"), per_point.converged)
    assert limited.counts["converged"] < free.counts["converged"]
    lagged = ActuatorSpec.from_degrees(gimbal_max_deg=15, servo_tau=0.05)
    batch = sweeps.basin(1, vary=vary, grid=(3, 3), actuator=lagged, accelerator="numpy")
    one_by_one = basin_map(1, vary=vary, actuator=lagged, grid=(3, 3), accelerator="numpy")
    np.testing.assert_array_equal(batch.outcome == sweeps.OUTCOMES.index("converged"), one_by_one.converged)


# ----------------------------------------------------------- compile time is not run time (issue 17)


class _FakeClock:
    """`time.perf_counter` of the sweep: advanced by the fake compiled loop only."""

    def __init__(self):
        self.now = 0.0

    def __call__(self):
        return self.now


class _SlowCompile:
    """The real compiled integrators behind a fake clock: the first call of each function
    "compiles" for 40 s, every call "runs" for 0.5 s (numbers exact in binary)."""

    COMPILE, RUN = 40.0, 0.5

    def __init__(self, real, clock):
        from types import SimpleNamespace

        self.real, self.clock, self.calls = real, clock, []
        self.module = SimpleNamespace(**{f: SimpleNamespace(signatures=[]) for f in ("batch", "batch_sampled", "dense")})

    def call(self, function, *args):
        signatures = getattr(self.module, function).signatures
        if not signatures:
            self.clock.now += self.COMPILE
            signatures.append("compiled")
        self.clock.now += self.RUN
        self.calls.append(function)
        return self.real.call(function, *args)


@pytest.fixture
def slow_compile(monkeypatch):
    clock = _FakeClock()
    made = []
    real_compiled = sweeps._compiled

    def compiled(loop, theta_index, theta_bound):
        if not made:
            made.append(_SlowCompile(real_compiled(loop, theta_index, theta_bound), clock))
        return made[0]

    monkeypatch.setattr(sweeps, "_compiled", compiled)
    monkeypatch.setattr(sweeps.time, "perf_counter", clock)
    return made


@needs_numba
@pytest.mark.parametrize("sampled", [False, True], ids=["continuous", "sampled-data"])
def test_a_basin_counts_the_compile_as_compile_time_not_run_time(slow_compile, sampled):
    """Two chunks: the first call compiles (40 s) and is the warm-up on one trivial run; the
    runs themselves took 2 x 0.5 s. Before the fix the sampled-data batch had no warm-up:
    compile 0 s, and the 40 s counted as run time."""
    options = {"sample_time": 0.05} if sampled else {}
    result = sweeps.basin(1, grid=(4, 4), t_final=2.0, chunk_size=8, accelerator="numba", **options)
    fake = slow_compile[0]
    function = "batch_sampled" if sampled else "batch"
    assert fake.calls == [function] * 3  # warm-up, chunk 0, chunk 1
    assert result.compile_time == 40.0 + 0.5  # the warm-up call: compile and its trivial run
    assert result.elapsed == 2 * 0.5
    assert result.to_dict()["timing"] == {"elapsed_s": 1.0, "sims_per_second": 16.0, "compile_s": 40.5}


@needs_numba
def test_a_montecarlo_counts_both_compiles(slow_compile):
    """batch and dense each compile once (40 s); every call runs 0.5 s: 1 + 2 batch calls, 1 +
    (converged runs) dense calls, of which the two warm-ups are compile time."""
    result = sweeps.montecarlo(1, n=4, t_final=30.0, chunk_size=2, accelerator="numba")
    fake = slow_compile[0]
    converged = result.counts["converged"]
    assert converged == 4  # the paper's scenario, 10 % spreads: every run converges
    assert fake.calls.count("batch") == 3 and fake.calls.count("dense") == 1 + converged
    assert result.compile_time == 2 * (40.0 + 0.5)
    assert result.elapsed == 0.5 * (2 + converged)


# -------------------------------------------- basin's default duration: the algorithm's (issue 17)


class _Captured(Exception):
    pass


@pytest.mark.parametrize("algorithm, seconds", [(1, 30.0), (2, 1000.0), (3, 1500.0)])
def test_basin_defaults_to_the_paper_scenario_length(monkeypatch, algorithm, seconds):
    """Sections 2.1.1, 2.2.1, 2.3.1 of the paper: 30 s, 1000 s, 1500 s."""
    def capture(*args, **kwargs):
        raise _Captured(kwargs["t_final"])

    monkeypatch.setattr(sweeps, "_run_sweep", capture)
    with pytest.raises(_Captured) as caught:
        sweeps.basin(algorithm, grid=(2, 2), accelerator="numpy")
    assert caught.value.args[0] == seconds
    with pytest.raises(_Captured) as caught:
        sweeps.basin(algorithm, grid=(2, 2), t_final=7.0, accelerator="numpy")
    assert caught.value.args[0] == 7.0


def test_basin_of_a_controller_without_a_scenario_runs_30_s():
    """A block that is none of the paper's algorithms has no scenario length: 30 s, as before."""
    assert sweeps._default_t_final(None, None) == 30.0
    assert sweeps._default_t_final(None, 12.5) == 12.5
    assert sweeps._default_t_final(3, 12.5) == 12.5
