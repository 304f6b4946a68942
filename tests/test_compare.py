"""Every controller on the same ground, gimbal-limit studies and ``pvtol-design compare`` (issue 5)."""

from __future__ import annotations

import argparse
import json
import math
from types import SimpleNamespace

import numpy as np
import pytest

from pvtol_design.analysis.compare import (
    COMMON_SCENARIO,
    basin_map,
    compare,
    control_effort,
    converged,
    gimbal_study,
    smallest_gimbal_limit,
)
from pvtol_design.analysis.metrics import response_metrics
from pvtol_design.cli import app as cli
from pvtol_design.cli.compare import actuator_from_args, actuator_spec_from_args, add_actuator_options
from pvtol_design.model.actuator import ActuatorSpec, actuator_spec
from pvtol_design.model.params import STATES, PVTOLParams
from pvtol_design.simulation.scenarios import paper_scenario
from pvtol_design.simulation.simulate import simulate

DEG = math.pi / 180


def final_error_by_hand(resp) -> float:
    final = resp.final_state()
    return max(abs(final["y"] - resp.y_d), *(abs(final[s]) for s in STATES if s != "y"))


@pytest.fixture(scope="module")
def short_comparison():
    return compare(t_final=30.0, controllers=(1, "lqr"), actuator=ActuatorSpec.from_degrees(gimbal_max_deg=20))


def test_compare_runs_every_controller_from_the_same_initial_state(short_comparison):
    result = short_comparison
    assert [row.label for row in result.rows] == ["Algorithm 1", "LQR"]
    assert result.scenario.x0 == paper_scenario(1).x0 == COMMON_SCENARIO.x0 and result.scenario.t_final == 30.0
    for row in result.rows:
        resp = result.responses[row.label]
        assert resp.scenario.x0 == result.scenario.x0 and resp.y_d == 1.0
        assert resp.actuator == ActuatorSpec.from_degrees(gimbal_max_deg=20)
        assert row.metrics["y"] == response_metrics(resp)["y"]
        assert row.final_error == final_error_by_hand(resp)
        assert row.converged == (resp.status == "ok" and final_error_by_hand(resp) <= 1e-3)
        assert row.effort["peak_gamma_deg"] == pytest.approx(20.0)  # both hit the 20 deg stop
    assert result.row("Algorithm 1").outcome == "converged"


def test_compare_table_json_and_figure(short_comparison):
    text = short_comparison.format()
    assert "Algorithm 1" in text and "LQR" in text and "|gamma| <= 20 deg" in text
    assert "peak |gamma| deg" in text and "int F dt" in text
    data = json.loads(json.dumps(short_comparison.to_dict(), allow_nan=False))
    assert [c["label"] for c in data["controllers"]] == ["Algorithm 1", "LQR"]
    assert data["actuator"]["gimbal_max_deg"] == pytest.approx(20.0)
    assert data["scenario"]["x0"] == list(paper_scenario(1).x0)
    fig = short_comparison.figure()
    axes = fig.axes
    assert [ax.get_ylabel() for ax in axes] == ["$x$ [m]", "$y$ [m]", r"$\theta$ [rad]", r"$\gamma$ [deg]"]
    assert all(len(ax.get_lines()) >= 2 for ax in axes)
    gamma_line = axes[3].get_lines()[0]
    assert np.max(np.abs(gamma_line.get_ydata())) == pytest.approx(20.0)


def test_control_effort_integrals_by_the_trapezoid_rule():
    """int F dt of F = 1 + t on [0, 2] is 4; int |gamma| dt of gamma = sin t on [0, pi] is 2."""
    t = np.linspace(0, 2, 201)
    u = np.linspace(0, math.pi, 2001)
    thrust = SimpleNamespace(t=t, signal=lambda n: {"F": 1 + t, "gamma": -0.1 * np.ones_like(t)}[n], extra_outputs={})
    effort = control_effort(thrust)
    assert effort["thrust_integral"] == pytest.approx(4.0, rel=1e-14)
    assert effort["gimbal_integral"] == pytest.approx(0.2, rel=1e-13)
    assert effort["peak_thrust"] == 3.0 and math.isnan(effort["gamma_saturated_fraction"])
    flags = (u > 1).astype(float)
    swing = SimpleNamespace(
        t=u, signal=lambda n: {"F": np.ones_like(u), "gamma": np.sin(u)}[n], extra_outputs={"gamma_saturated": flags}
    )
    effort = control_effort(swing)
    assert effort["gimbal_integral"] == pytest.approx(2.0, abs=1e-6)
    assert effort["peak_gamma_deg"] == pytest.approx(90.0 / (math.pi / 2), rel=1e-6)  # 1 rad
    assert effort["gamma_saturated_fraction"] == pytest.approx(np.mean(flags))


def test_algorithm_2_converges_to_its_own_limit_cycle_but_not_with_a_30_degree_gimbal():
    """Sec 2.2: x never settles (Fig 5): judged against the unlimited run's limit cycle."""
    reference = simulate(algorithm=2)
    assert not converged(reference)  # final-state criterion: the limit cycle fails it
    assert converged(reference, reference)
    x = reference.signal("x")[reference.t >= 750]
    assert 1.0 < (x.max() - x.min()) / 2 < 1.5  # amplitude ~1.25
    limited = simulate(algorithm=2, actuator=ActuatorSpec.from_degrees(gimbal_max_deg=30))
    assert limited.status == "ok" and not converged(limited, reference)
    xdot = limited.signal("xdot")[limited.t >= 750]
    assert np.allclose(xdot, 0.1, atol=1e-6)  # drifts at xdot = a = 0.1, where sigma_a + sigma_b = 0


def test_gimbal_study_of_algorithm_1():
    study = gimbal_study(1, (30.0, 10.0))
    assert study.reference.limit_deg is None and study.reference.converged
    assert study.reference.effort["peak_gamma_deg"] == pytest.approx(54.85, abs=0.01)  # t = 0 command
    wide, narrow = study.runs
    assert (wide.limit_deg, wide.converged, narrow.limit_deg, narrow.converged) == (30.0, True, 10.0, False)
    assert wide.effort["peak_gamma_deg"] <= 30.0 + 1e-12
    assert "Algorithm 1" in study.format() and "10 deg" in study.format()
    json.dumps(study.to_dict(), allow_nan=False)


def test_smallest_gimbal_limit_is_bracketed_by_a_failing_and_a_converging_run():
    """Algorithm 1, paper scenario: coarse grid, then bisection to 0.25 deg; each end re-checked by hand."""
    search = smallest_gimbal_limit(1, grid_deg=(10, 12, 14, 16, 20, 30, 89), resolution_deg=0.25)
    lo, hi = search.bracket
    assert 12 <= lo < hi <= 14 and hi - lo <= 0.25 and search.limit_deg == hi
    assert search.monotone and search.reference_converged
    assert dict(search.grid) == {10.0: False, 12.0: False, 14.0: True, 16.0: True, 20.0: True, 30.0: True, 89.0: True}
    for limit, expected in ((lo, False), (hi, True)):
        resp = simulate(algorithm=1, actuator=ActuatorSpec(gimbal_max=limit * DEG))
        assert (resp.status == "ok" and final_error_by_hand(resp) <= 1e-3) is expected
    assert f"{hi:.2f} deg" in search.format()


def test_smallest_gimbal_limit_is_na_when_even_the_largest_limit_fails():
    search = smallest_gimbal_limit(1, grid_deg=(5.0, 10.0), resolution_deg=1.0)
    assert search.limit_deg is None and search.bracket is None
    assert "n/a" in search.format()


def test_basin_map_without_actuator_agrees_with_sweeps_basin():
    sweeps = pytest.importorskip("pvtol_design.analysis.sweeps")
    vary = {"x": (-3.0, 3.0), "theta": (-1.0, 1.0)}
    ours = basin_map(1, vary=vary, grid=(7, 7))
    theirs = sweeps.basin(1, vary=vary, grid=(7, 7), t_final=30.0, y_d=1.0, progress=False)
    np.testing.assert_array_equal(ours.converged, theirs.outcome == sweeps.CONVERGED)
    limited = basin_map(1, vary=vary, grid=(7, 7), actuator=ActuatorSpec.from_degrees(gimbal_max_deg=10))
    assert limited.fraction < ours.fraction
    assert len(limited.figure().axes) == 1


@pytest.mark.parametrize(
    "kwargs, error, message",
    [
        ({"controllers": ()}, ValueError, "controllers must not be empty"),
        ({"controllers": (1, "1")}, ValueError, "controllers given twice"),
        ({"controllers": 1}, TypeError, "controllers must be a sequence"),
        ({"controllers": (4,)}, ValueError, "algorithm must be one of 1, 2, 3, lqr"),
        ({"x0": (0, 0)}, ValueError, "x0 must have 6 entries"),
        ({"t_final": -1.0}, ValueError, "t_final must be positive"),
    ],
)
def test_bad_compare_options_are_one_line_errors(kwargs, error, message):
    with pytest.raises(error, match=message):
        compare(**kwargs)


def test_bad_gimbal_study_limits_are_errors():
    with pytest.raises(ValueError, match=r"gimbal limits must be in \(0, 90\) degrees, got 90"):
        gimbal_study(1, (90.0,))
    with pytest.raises(ValueError, match="gimbal limits must be in"):
        smallest_gimbal_limit(1, grid_deg=(-1.0,))


# --- CLI -------------------------------------------------------------------------------------


def test_actuator_options_make_a_spec_or_none():
    parser = argparse.ArgumentParser()
    add_actuator_options(parser)
    assert actuator_from_args(parser.parse_args([])) is None
    args = parser.parse_args(["--gimbal-limit", "10", "--thrust-max", "2", "--gimbal-rate", "30", "--servo-tau", "0.05"])
    spec = actuator_spec_from_args(args)
    assert spec == ActuatorSpec(thrust_max=2.0, gimbal_max=10 * DEG, gimbal_rate=30 * DEG, servo_tau=0.05)
    block = actuator_from_args(args, PVTOLParams(arm_length=0.5))
    assert actuator_spec(block) == spec and block.params["actuator_arm_length"] == 0.5
    for bad, message in ((["--gimbal-limit", "95"], "below 90"), (["--servo-tau", "-1"], "--servo-tau must be")):
        with pytest.raises(ValueError, match=message):
            actuator_spec_from_args(parser.parse_args(bad))
    assert "typical: 5-15 deg" in parser.format_help()


def run(capsys, argv):
    code = cli.main(argv)
    out, err = capsys.readouterr()
    return code, out, err


def test_cli_compare_prints_one_json_object(capsys):
    code, out, err = run(capsys, ["compare", "--controllers", "1,lqr", "--t-final", "20", "--gimbal-limit", "20", "--json"])
    assert code == 0 and err == ""
    data = json.loads(out)
    assert [c["label"] for c in data["controllers"]] == ["Algorithm 1", "LQR"]
    assert data["actuator"]["gimbal_max_deg"] == pytest.approx(20.0)
    assert data["scenario"]["t_final"] == 20.0


def test_cli_compare_table_and_plot_written_atomically(capsys, tmp_path):
    path = tmp_path / "all.png"
    code, out, err = run(
        capsys, ["compare", "--controllers", "1", "--x0", "-0.1,0,1,0,0,0", "--y-d", "1", "--t-final", "10",
                 "--plot", str(path)],
    )
    assert code == 0, err
    assert "Algorithm 1" in out and "x0 = (-0.1, 0, 1, 0, 0, 0)" in out
    assert path.stat().st_size > 1000 and [p.name for p in tmp_path.iterdir()] == ["all.png"]


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--gimbal-limit", "90"], "--gimbal-limit must be below 90 degrees"),
        (["--gimbal-limit=-5"], "--gimbal-limit must be a finite number > 0"),
        (["--thrust-max", "nan"], "--thrust-max must be a finite number > 0"),
        (["--gimbal-rate", "inf"], "--gimbal-rate must be a finite number > 0"),
        (["--lqr-r", "1,0"], "--lqr-r: each weight must be > 0"),
        (["--lqr-q", "1,1,1"], "--lqr-q needs 6 comma-separated values"),
        (["--controllers", "1", "--lqr-q", "1,1,1,1,1,1"], "--lqr-q and --lqr-r need lqr"),
        (["--controllers", "5"], "algorithm must be one of 1, 2, 3, lqr"),
        (["--x0", "1,2"], "--x0 needs 6 comma-separated values"),
        (["--plot", "out.txt"], "use .png or .pdf"),
        (["--mass", "-1"], "mass must be positive"),
    ],
)
def test_cli_compare_bad_input_is_one_line_and_exit_status_2(capsys, argv, message):
    code, out, err = run(capsys, ["compare", "--t-final", "1", *argv])
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and err.startswith("pvtol-design: error: ") and message in err
