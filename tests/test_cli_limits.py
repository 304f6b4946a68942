"""Long and huge requests are refused up front; answers that look valid but are not warn or
fail (issue 10 items 6 and 7), called as `cli.main([...])`.

Every refusal is one line ``pvtol-design: error: ...`` naming the limit and why (memory or a
time estimate), with exit status 2 and nothing run: the cases that used to die with a numpy
_ArrayMemoryError, take 7.4 GB, hang, or end in a RuntimeError traceback.
"""

from __future__ import annotations

import json
import math
import time

import pytest

from pvtol_design.cli import app as cli


def run(capsys, argv):
    start = time.perf_counter()
    code = cli.main(argv)
    out, err = capsys.readouterr()
    return code, out, err, time.perf_counter() - start


#: The entry points that simulate: a refused request reaches none of them.
SIMULATING = [
    ("pvtol_design.simulation.simulate", "simulate"), ("pvtol_design.simulation.light", "simulate_light"),
    ("pvtol_design.analysis.sweeps", "basin"), ("pvtol_design.analysis.sweeps", "montecarlo"),
    ("pvtol_design.analysis.compare", "compare"), ("pvtol_design.controllers.tracking", "track"),
    ("pvtol_design.simulation.open_air", "fly"),
]


def refused(capsys, argv, *needles):
    """Exit status 2, one error line with `needles`, and nothing simulated (every simulating
    entry point is replaced by one that fails the test if called)."""
    import importlib
    from unittest import mock

    def forbidden(*args, **kwargs):
        raise AssertionError(f"{argv}: refused requests must not simulate")

    patches = [mock.patch.object(importlib.import_module(module), name, forbidden) for module, name in SIMULATING]
    for patch in patches:
        patch.start()
    try:
        code, out, err, _ = run(capsys, argv)
    finally:
        for patch in patches:
            patch.stop()
    assert code == 2 and out == "", err
    assert len(err.splitlines()) == 1 and err.startswith("pvtol-design: error: "), err
    for needle in needles:
        assert needle in err, err
    return err


# --- item 6: bounded -------------------------------------------------------------------------------


@pytest.mark.parametrize("t_final", ["1e12", "1e10", "1e9", "2e5"])
def test_simulate_refuses_more_samples_than_memory_allows_without_dt(capsys, t_final):
    """The sample cap applied only with --dt: 1e9 to 1e12 died with _ArrayMemoryError, 2e5 took 7.4 GB."""
    refused(capsys, ["simulate", "--algorithm", "1", "--t-final", t_final],
            "output samples; at most 2e+06", "memory: about", "GB")


@pytest.mark.parametrize("algorithm", ["1", "2"])
def test_simulate_refuses_a_run_that_would_hang(capsys, algorithm):
    """--t-final 1e12 --dt 1e7: few samples, but 1e12 s to integrate (it hung)."""
    refused(capsys, ["simulate", "--algorithm", algorithm, "--t-final", "1e12", "--dt", "1e7"],
            "would take about", "per simulated second", "the limit is 10 minutes")


def test_the_time_estimate_depends_on_the_back_end(capsys):
    """1e5 s is minutes compiled, hours on python-control."""
    refused(capsys, ["simulate", "--algorithm", "2", "--t-final", "1e5", "--dt", "1", "--backend", "python-control"],
            "with python-control", "or --backend fast")


@pytest.mark.parametrize("grid", ["100000x100000", "5000x5000"])
def test_basin_refuses_grids_beyond_the_run_limit(capsys, grid):
    """100000x100000 tracebacked, 5000x5000 hung silently."""
    refused(capsys, ["basin", "--algorithm", "1", "--grid", grid], f"--grid {grid} is", "at most 1e+06", "memory")


def test_basin_refuses_a_grid_whose_time_estimate_is_too_long(capsys):
    refused(capsys, ["basin", "--algorithm", "1", "--grid", "1000x1000", "--t-final", "1000", "--accelerator", "numpy"],
            "would take about", "run-second", "the limit is 10 minutes")


def test_montecarlo_refuses_huge_runs_and_metric_trajectories(capsys):
    refused(capsys, ["montecarlo", "--algorithm", "1", "--n", "10000000"], "at most 1e+06")
    refused(capsys, ["montecarlo", "--algorithm", "3", "--dt", "0.0001"], "samples per metrics run", "--no-metrics")


@pytest.mark.parametrize("duration", ["1e-6", "1e9"])
def test_track_refuses_durations_the_planner_cannot_handle(capsys, duration):
    """They ended in a RuntimeError traceback from python-control's "basis too small"."""
    refused(capsys, ["track", "--from", "0,1", "--to", "5,3", "--duration", duration], "outside 0.1..3000 s")


@pytest.mark.parametrize(
    "job, needles",
    [
        ("simulate", ["limits (refused up front", "2e+06 output samples", "10 minutes"]),
        ("basin", ["limits (refused up front", "1e+06 runs", "10 minutes"]),
        ("montecarlo", ["limits (refused up front", "samples per run"]),
        ("track", ["limits (refused up front", "0.1 s <= --duration <= 3000 s"]),
        ("compare", ["limits (refused up front"]),
    ],
)
def test_the_limits_are_documented_in_help(capsys, job, needles):
    code, out, _, _ = run(capsys, [job, "--help"])
    assert code == 0
    flat = " ".join(out.split())
    for needle in needles:
        assert " ".join(needle.split()) in flat


# --- item 7: answers that look valid ------------------------------------------------------------------


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["--poles", "-1e300,-1e300,-1e300,-1e300"], "prod(s - p) overflows"),
        (["--poles", "-1,-1,-1,-1", "--mass", "1e308"], "the loop is unstable"),
        (["--poles", "-1,-1,-1,-1", "--inertia", "1e-300"], "the loop is unstable"),
        (["--poles", "-1,-1,-1,-1", "--mass", "1e-308"], "the gains overflow"),
        (["simulate", "--algorithm", "1", "--poles", "-1,-1,-1,-1", "--mass", "1e308"], "do not place these poles"),
    ],
)
def test_a_design_that_fails_in_double_precision_is_an_error(capsys, argv, needle):
    """They printed a polynomial without its s^2 term and a pole at +6.6e284, or numpy
    RuntimeWarnings and an error about NaN."""
    refused(capsys, argv, needle)


def test_an_ill_conditioned_design_is_printed_with_a_warning(capsys):
    code, out, err, _ = run(capsys, ["--poles", "-1,-1,-1,-1", "--mass", "1e9", "--json"])
    assert code == 0 and json.loads(out)["accuracy"]["relative_bound"] > 1e-8
    assert err.startswith("pvtol-design: warning: ill-conditioned design") and len(err.splitlines()) == 1


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["--rtol", "10"], "--rtol must lie in [2.3e-14, 1)"),
        (["--rtol", "1e-20"], "--rtol must lie in"),
        (["--backend", "python-control", "--accelerator", "numba"], "--accelerator numba applies to --backend fast only"),
        (["--allow-unstable"], "--allow-unstable applies to --poles"),
    ],
)
def test_options_that_would_be_ignored_or_meaningless_are_errors(capsys, argv, needle):
    refused(capsys, ["simulate", "--algorithm", "1", "--t-final", "1", *argv], needle)


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["--dt", "5"], "--dt 5 s gives 7 samples over 30 s: the metrics are read from the samples"),
        (["--rtol", "0.01"], "--rtol 0.01 is loose"),
        (["--thrust-max", "0.5"], "--thrust-max 0.5 N is below the weight m g = 1 N"),
    ],
)
def test_answers_that_look_valid_but_are_not_get_a_warning(capsys, argv, needle):
    code, out, err, _ = run(capsys, ["simulate", "--algorithm", "1", "--accelerator", "numpy", *argv])
    assert code == 0 and out
    assert needle in err and err.startswith("pvtol-design: warning: ")


def test_a_thrust_limit_below_the_weight_warns_in_basin_and_compare(capsys):
    code, _, err, _ = run(capsys, ["basin", "--algorithm", "1", "--grid", "2x2", "--t-final", "1", "--thrust-max", "0.5",
                                   "--accelerator", "numpy", "--no-progress", "--json"])
    assert code == 0 and "below the weight m g = 1 N" in err


def test_a_vehicle_that_tumbles_is_a_failure_in_simulate_as_in_basin(capsys):
    """--thrust-max below m g: was reported "completed" while the vehicle fell to y = -302 and
    theta = -28.8 rad (four and a half turns); now it stops where |theta| passes pi."""
    code, out, _, _ = run(capsys, ["simulate", "--algorithm", "1", "--thrust-max", "0.5", "--accelerator", "numpy",
                                   "--json"])
    data = json.loads(out)
    assert code == 0
    assert data["status"] == "diverged" and "tumbled" in data["message"]
    assert data["diverged"] and data["t_diverged"] == data["t_end"] < 30.0
    assert f"t = {data['t_end']:.6g} s" in data["message"]
    assert abs(data["final_state"]["theta"]) <= math.pi


def test_a_noise_montecarlo_is_estimated_per_run_of_the_batch(capsys, monkeypatch):
    """The runs of a noise Monte Carlo fly side by side: 1600 KF seeds x 20 s take about a minute
    (24 us per sample and run measured), but were refused as 0.62 hours at a lone flight's 0.7 ms
    per sample; 100000 seeds are still refused, per run."""
    from pvtol_design.cli import flight as cli_flight

    class Reached(Exception):
        pass

    def reached(*args, **kwargs):
        raise Reached

    flight = ["montecarlo", "--algorithm", "1", "--t-final", "20", "--noise", "0.01,0.01,0.005",
              "--estimator", "kf", "--gust", "0.05,1"]
    monkeypatch.setattr(cli_flight, "run_noise_montecarlo", reached)
    code, _, err, _ = run(capsys, [*flight, "--n", "1600"])
    assert code == 1 and "internal error: Reached" in err, err  # accepted: the flights were about to start
    refused(capsys, [*flight, "--n", "100000"], "100000 flights of 20 s", "per run", "a smaller --n")
