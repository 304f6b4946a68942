"""Sampled-data controllers with a zero-order hold and a computation delay (issue 11 items 2, 3, 5).

The fast back end (`fast.integrate_sampled`, numba and numpy) is checked against a reference
built from python-control pieces only (`input_output_response` on the plant block between
switching instants, the controller block's output function at the samples), and the
continuous loop is recovered as Ts -> 0 at first order (a zero-order hold delays the command
by Ts/2 on average, so the state error is O(Ts)).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from pvtol_design.analysis.sampling import _search
from pvtol_design.cli.app import main
from pvtol_design.controllers.algorithms import make_controller
from pvtol_design.simulation.simulate import simulate


@pytest.mark.parametrize("algorithm", [1, 2, 3, "lqr"])
def test_fast_sampled_run_matches_the_python_control_reference(algorithm):
    options = dict(t_final=8.0, sample_time=0.05, delay=0.03, rtol=1e-10, atol=1e-12)
    fast_run = simulate(algorithm=algorithm, accelerator="numba", **options)
    numpy_run = simulate(algorithm=algorithm, accelerator="numpy", **options)
    reference = simulate(algorithm=algorithm, backend="python-control", **options)
    assert fast_run.status == reference.status == "ok"
    # every integrator at rtol 1e-10 on states of order 1: agreement to ~1e-8 (a few
    # hundred segments, each restarting RK45, add their local errors)
    np.testing.assert_allclose(fast_run.outputs, reference.outputs, rtol=0, atol=1e-7)
    np.testing.assert_allclose(numpy_run.outputs, reference.outputs, rtol=0, atol=1e-7)


def test_continuous_behaviour_is_recovered_at_first_order_as_ts_shrinks():
    t_final = 10.0
    continuous = simulate(algorithm=1, t_final=t_final, rtol=1e-11, atol=1e-13)
    errors = []
    for ts in (0.04, 0.02, 0.01):
        run = simulate(algorithm=1, t_final=t_final, sample_time=ts, rtol=1e-11, atol=1e-13)
        errors.append(np.max(np.abs(run.states - continuous.states)))
    ratios = np.array(errors[:-1]) / np.array(errors[1:])
    assert np.all((ratios > 1.7) & (ratios < 2.3)), (errors, ratios)


def test_held_command_is_the_law_at_the_sample_delayed():
    """Between t_k + d and t_(k+1) + d the plant sees the law evaluated at x(t_k)."""
    ts, delay = 0.1, 0.15  # 1.5 periods late
    run = simulate(algorithm=1, t_final=3.0, dt=0.05, sample_time=ts, delay=delay)
    assert run.status == "ok"
    controller = make_controller(1)
    t = run.t
    for k in range(3, 25):
        t_k = k * ts
        i_sample = int(np.argmin(np.abs(t - t_k)))
        state = run.states[:6, i_sample]
        expected = controller.output(t_k, [], np.concatenate([state, [run.y_d]]))
        i_applied = int(np.searchsorted(t, t_k + delay + 0.01))  # inside the hold interval
        got = np.array([run.signal("f")[i_applied], run.signal("tau")[i_applied]])
        np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-12)


def test_a_long_delay_destabilizes_and_a_short_one_does_not():
    assert simulate(algorithm=1, sample_time=0.01, delay=0.1).status == "ok"
    late = simulate(algorithm=1, sample_time=0.01, delay=0.6)
    # beyond the 0.272 s delay limit (README): the oscillation grows until the vehicle tumbles
    assert late.status == "diverged" and late.message.startswith("tumbled at t = ")


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"sample_time": 0.0}, "sample_time"),
        ({"sample_time": -1.0}, "sample_time"),
        ({"sample_time": 0.1, "delay": -0.1}, "delay"),
        ({"sample_time": 0.1, "delay": float("nan")}, "delay"),
        ({"sample_time": 0.001, "delay": 5.0}, "sample periods"),
        ({"delay": 0.1}, "sample_time"),
    ],
)
def test_bad_sampling_is_a_value_error(kwargs, match):
    with pytest.raises(ValueError, match=match):
        simulate(algorithm=1, t_final=1.0, **kwargs)


@pytest.mark.parametrize(
    "argv",
    [
        ["simulate", "--sample-time", "0"],
        ["simulate", "--sample-time", "-0.1"],
        ["simulate", "--sample-time", "0.1", "--delay", "-1"],
        ["simulate", "--delay", "0.1"],
        ["simulate", "--sample-time", "nan"],
    ],
)
def test_bad_sampling_options_exit_2_with_one_line(argv, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("pvtol-design: error: ")


def test_cli_prints_the_sampling(capsys):
    assert main(["simulate", "--algorithm", "1", "--t-final", "5", "--sample-time", "0.1", "--delay", "0.05"]) == 0
    assert "sampling:   every 0.1 s (zero-order hold), delay 0.05 s" in capsys.readouterr().out


def test_limit_search_brackets_the_largest_converging_value():
    calls = []

    def ok(v):
        calls.append(v)
        return v <= 0.3

    value, bracket, runs, monotone = _search(ok, [0.01, 0.1, 1.0], 0.01)
    assert bracket[0] <= 0.3 < bracket[1] and bracket[1] / bracket[0] - 1 <= 0.01
    assert value == bracket[0] and monotone and runs == len(calls)


def _bisections(lo, hi, resolution):
    """Geometric bisections until hi / lo <= 1 + resolution: each halves log(hi / lo)."""
    return max(0, math.ceil(math.log2(math.log(hi / lo) / math.log1p(resolution))))


@pytest.mark.parametrize("limit", [0.3, 0.05, 2.0])
def test_limit_search_runs_the_grid_then_the_bisections_and_no_more(limit):
    grid = [0.01, 0.1, 1.0, 10.0]
    value, bracket, runs, monotone = _search(lambda v: v <= limit, grid, 0.01)
    lo = max(g for g in grid if g <= limit)
    hi = min(g for g in grid if g > limit)
    assert runs == len(grid) + _bisections(lo, hi, 0.01)
    assert bracket[0] <= limit < bracket[1] and bracket[1] <= bracket[0] * 1.01 and value == bracket[0]
    assert monotone


def test_limit_search_branches_none_all_and_not_monotone():
    grid = [0.01, 0.1, 1.0, 10.0]
    assert _search(lambda v: False, grid, 0.01) == (None, None, 4, True)  # even the smallest fails
    assert _search(lambda v: True, grid, 0.01) == (10.0, None, 4, True)  # the grid's end converges
    # converges up to 0.3 and again at 10: the bracket is the first failure's, flagged not monotone
    value, bracket, runs, monotone = _search(lambda v: v <= 0.3 or v >= 5.0, grid, 0.01)
    assert bracket[0] <= 0.3 < bracket[1] <= 1.0 and value == bracket[0]
    assert runs == 4 + _bisections(0.1, 1.0, 0.01) and monotone is False


def test_sampled_basin_gives_the_same_classes_on_numba_and_numpy():
    from pvtol_design.analysis.sweeps import basin

    kwargs = dict(grid=(6, 5), t_final=15.0, sample_time=0.05, delay=0.02)
    fast_map, numpy_map = basin(1, accelerator="numba", **kwargs), basin(1, accelerator="numpy", **kwargs)
    np.testing.assert_array_equal(fast_map.outcome, numpy_map.outcome)
    slow = basin(1, grid=(6, 5), t_final=15.0, sample_time=0.5, accelerator="numba")
    assert slow.counts["converged"] < fast_map.counts["converged"]  # a slow computer loses ground


def test_compare_cli_runs_sampled_and_reports_the_limits(capsys):
    import json

    argv = ["compare", "--controllers", "1", "--t-final", "20", "--sample-time", "0.05", "--delay", "0.02",
            "--sampling-limits", "--json"]
    assert main(argv) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["sampling"] == {"sample_time": 0.05, "delay": 0.02}
    (row,) = out["sampling_limits"]
    # the linear prediction: the smaller delay margin of the hover loops broken at f and at
    # tau, by a brute-force frequency sweep of the hand-built hover model (to 1e-9 relative)
    assert row["linear_delay_margin"] == pytest.approx(min(_swept_delay_margins()), rel=1e-6)
    # the nonlinear limits: a run of the paper scenario (30 s) at the reported value converges
    # (every state within 1e-3 of hover at the end, the search's criterion), one 1.5 % beyond
    # it (past the 1 % bracket) does not; the delay is searched at the run's period (0.05 s), the period without a delay
    assert row["delay_at_sample_time"] == 0.05
    for key, sampling in (("largest_delay", lambda v: {"sample_time": 0.05, "delay": v}),
                          ("largest_sample_time", lambda v: {"sample_time": v})):
        value = row[key]
        assert _settles(sampling(value)), key
        assert not _settles(sampling(1.015 * value)), key
    assert row["largest_delay"] < row["linear_delay_margin"]  # the scenario is not small-signal


def _settles(sampling) -> bool:
    run = simulate(algorithm=1, **sampling)
    final = run.states[:6, -1] - np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
    return run.status == "ok" and bool(np.max(np.abs(final)) <= 1e-3)


def _swept_delay_margins():
    """Delay margins of Algorithm 1's hover loops broken at f and at tau, the other closed.

    L(jw) = -K_i (jw I - A - B_o K_o)^-1 B_i from the hover model and gain differentiated
    by hand (tests/reference_equations.py); each crossing |L| = 1 on a log sweep of 20,000
    points in 1e-3 .. 1e3 rad/s is refined by bisection, and the margin is the smallest
    (pi + arg L) / w over them (arg wrapped to [0, 2 pi) after adding pi).
    """
    from reference_equations import algorithm1_gain, gains_of, hover_model

    from pvtol_design.model.params import PVTOLParams

    params = PVTOLParams()
    a, b = hover_model(params)
    k = algorithm1_gain(gains_of(params), params)
    margins = []
    for i in (0, 1):
        o = 1 - i
        closed = a + np.outer(b[:, o], k[o])

        def loop(w, i=i, closed=closed):
            return -k[i] @ np.linalg.solve(1j * w * np.eye(6) - closed, b[:, i])

        w = np.logspace(-3, 3, 20_001)
        mag = np.abs([loop(v) for v in w]) - 1.0
        best = np.inf
        for j in np.flatnonzero(np.sign(mag[:-1]) != np.sign(mag[1:])):
            lo, hi = w[j], w[j + 1]
            for _ in range(60):
                mid = math.sqrt(lo * hi)
                lo, hi = (mid, hi) if np.sign(abs(loop(mid)) - 1.0) == np.sign(mag[j]) else (lo, mid)
            wc = math.sqrt(lo * hi)
            phase = (np.angle(loop(wc)) + math.pi) % (2 * math.pi)
            best = min(best, phase / wc)
        margins.append(best)
    return margins
