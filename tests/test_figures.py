"""Figures people would show (issue 13, item 4): units on every axis, legends that name the
controller and every reference, one colour per controller, a zoomed start of long runs, the
actuator's F, gamma and saturation, outcome maps in colour with a legend, Monte Carlo
histograms with words, units and whole counts."""

from __future__ import annotations

import re

import control as ct
import numpy as np
import pytest
from matplotlib.colors import to_hex
from matplotlib.figure import Figure

from pvtol_design.model.actuator import ActuatorSpec
from pvtol_design.outputs.plotting import (
    AXIS_LABELS,
    CONTROLLER_COLORS,
    OUTCOME_COLORS,
    ZOOM_SPAN,
    controller_label,
    plot_basin,
    plot_compare,
    plot_montecarlo,
    plot_response,
    plot_states,
)
from pvtol_design.simulation.scenarios import paper_scenario
from pvtol_design.simulation.simulate import simulate

SIM = {"accelerator": "numpy"}
UNIT = re.compile(r"\[[^\]]+\]")


def all_axes(fig: Figure):
    """Every visible data axes of a figure, subfigures included."""
    found = list(fig.axes)
    for sub in getattr(fig, "subfigs", []):
        found += sub.axes
    return [ax for ax in dict.fromkeys(found) if ax.get_visible()]


def legend_texts(fig: Figure) -> list[str]:
    texts = []
    for holder in [fig, *getattr(fig, "subfigs", []), *all_axes(fig)]:
        for legend in getattr(holder, "legends", []) + ([holder.get_legend()] if hasattr(holder, "get_legend") else []):
            if legend is not None:
                texts += [t.get_text() for t in legend.get_texts()]
    return texts


def assert_units_everywhere(fig: Figure) -> None:
    """Every axis label has a unit; every axes but a zoomed panel (labelled by its row) has a y label."""
    for ax in all_axes(fig):
        for label in (ax.get_xlabel(), ax.get_ylabel()):
            if label:
                assert UNIT.search(label), f"no unit in axis label {label!r}"
        zoomed = "first" in ax.get_title() or ax.get_xlim()[1] <= ZOOM_SPAN + 1e-9
        assert ax.get_ylabel() or zoomed, "an axes without a y label"


@pytest.fixture(scope="module")
def alg1():
    return simulate(algorithm=1, **SIM)


@pytest.fixture(scope="module")
def alg3_long():
    """Algorithm 3's paper scenario (sec 2.3.1), 400 s: long enough for the zoomed panel."""
    return simulate(algorithm=3, t_final=400.0, dt=0.1, **SIM)


def test_response_figure_has_units_legend_with_controller_and_set_point(alg1):
    fig = plot_response(alg1)
    assert_units_everywhere(fig)
    texts = legend_texts(fig)
    assert "Algorithm 1 (k = 8, 8, 1, 4)" in texts  # the controller and its gains (eq 23)
    assert "$y_d$ = 1 m (set-point)" in texts
    ylabels = [ax.get_ylabel() for ax in fig.subfigs[0].axes]
    assert ylabels[:3] == [AXIS_LABELS["x"], AXIS_LABELS["y"], AXIS_LABELS["theta"]] == [
        "$x$ [m]", "$y$ [m]", r"$\theta$ [rad]"]
    assert [ax.get_ylabel() for ax in fig.subfigs[1].axes] == [r"$\tau$ [N m]", "$f$ [N]"]
    for ax in fig.subfigs[0].axes:
        assert to_hex(ax.get_lines()[0].get_color()) == CONTROLLER_COLORS["Algorithm 1"]


def test_long_run_gets_a_zoomed_panel_of_its_start(alg3_long):
    fig = plot_states(alg3_long)
    axes = fig.axes
    assert len(axes) == 6  # three full-run axes first, then their zoomed panels
    main, zoom = axes[:3], axes[3:]
    for full, near, name in zip(main, zoom, ("x", "y", "theta"), strict=False):
        assert full.get_xlim()[1] >= 400.0 - 1e-9
        assert near.get_xlim() == pytest.approx((0.0, ZOOM_SPAN))
        np.testing.assert_array_equal(near.get_lines()[0].get_ydata(), alg3_long.signal(name))
        # the zoom's y range fits the start, not the whole run
        start = alg3_long.signal(name)[alg3_long.t <= ZOOM_SPAN]
        low, high = near.get_ylim()
        assert low <= start.min() and high >= start.max()
    assert "first 30 s" in zoom[0].get_title()
    assert plot_states(alg3_long, zoom=None).axes.__len__() == 3
    assert len(plot_states(alg3_long, zoom=10.0).axes) == 6
    with pytest.raises(ValueError, match="zoom"):
        plot_states(alg3_long, zoom="yes")


def test_limited_actuator_figure_shows_thrust_gimbal_limits_and_saturation():
    spec = ActuatorSpec.from_degrees(gimbal_max_deg=10, thrust_max=2.0)
    run = simulate(algorithm=3, actuator=spec, t_final=40.0, **SIM)
    fig = plot_response(run)  # F and gamma by default with an actuator
    inputs = fig.subfigs[1]
    assert [ax.get_ylabel() for ax in inputs.axes] == [r"$\tau$ [N m]", "$f$ [N]", "$F$ [N]", r"$\gamma$ [rad]"]
    assert "F <= 2, |gamma| <= 10 deg" in inputs.get_suptitle()  # not only "paper scenario"
    assert "F <= 2, |gamma| <= 10 deg" in fig.subfigs[0].get_suptitle()
    gamma_ax = inputs.axes[3]
    limits = sorted(line.get_ydata()[0] for line in gamma_ax.get_lines() if line.get_label() == "gamma_limit")
    assert limits == pytest.approx([-np.radians(10), np.radians(10)])
    assert any(line.get_label() == "gamma_cmd" for line in gamma_ax.get_lines())
    assert any(c.get_label() == "gamma_saturated" for c in gamma_ax.collections)
    texts = legend_texts(fig)
    assert "limit (10 deg)" in texts and "limit (2 N)" in texts and "at the limit" in texts
    assert "commanded (before the limits)" in texts


def test_controller_labels_name_the_parameters(alg1):
    assert controller_label(alg1) == "Algorithm 1 (k = 8, 8, 1, 4)"
    alg2 = simulate(algorithm=2, t_final=1.0, **SIM)
    assert controller_label(alg2) == "Algorithm 2 (a = 0.1, b = 1, kp = 1, damping = 10)"
    alg3 = simulate(algorithm=3, t_final=1.0, **SIM)
    assert controller_label(alg3) == "Algorithm 3 (c = 0.1, x_weight = 0.01, kp = 1, damping = 10)"
    bare = ct.TimeResponseData(np.arange(3.0), np.zeros((1, 3)), output_labels=["x"], issiso=False)
    assert controller_label(bare) in ("controller", bare.sysname or "controller")


# --------------------------------------------------------------------------- compare


@pytest.fixture(scope="module")
def comparison():
    from pvtol_design.analysis.compare import compare

    # from x(0) = 10 m Algorithm 1 and the LQR are local designs and diverge (sec 3); Algorithm 3 holds
    return compare(x0=(10.0, 0.0, 1.0, 0.0, 0.0, 0.0), t_final=300.0, controllers=(1, 3, "lqr"), **SIM)


def test_compare_figure_units_colours_outcomes_and_zoom(comparison):
    fig = plot_compare(comparison)
    assert_units_everywhere(fig)
    main = fig.axes[:4]
    assert [ax.get_ylabel() for ax in main] == ["$x$ [m]", "$y$ [m]", r"$\theta$ [rad]", r"$\gamma$ [deg]"]
    assert len(fig.axes) == 8  # 300 s: a zoomed column of the first 30 s
    texts = legend_texts(fig)
    for row in comparison.rows:
        response = comparison.responses[row.label]
        entry = next(t for t in texts if t.startswith(controller_label(response)))
        if response.status != "ok":
            assert f"{response.status} at t = " in entry and entry.endswith(" s")
        else:
            assert entry.endswith("converged")
    assert "run stopped early (diverged)" in texts
    colours = {to_hex(line.get_color()) for line in main[0].get_lines() if line.get_label() != "y_d"}
    assert {CONTROLLER_COLORS["Algorithm 1"], CONTROLLER_COLORS["Algorithm 3"], CONTROLLER_COLORS["LQR"]} <= colours


# --------------------------------------------------------------------------- basin maps


def test_basin_map_in_colour_with_units_and_a_legend_of_counts():
    from pvtol_design.analysis.sweeps import basin

    region = basin(1, grid=(9, 9), accelerator="numpy", progress=False)
    fig = plot_basin(region)
    (ax,) = fig.axes
    assert ax.get_xlabel() == "$x(0)$ [m]" and ax.get_ylabel() == r"$\theta(0)$ [rad]"
    legend = ax.get_legend()
    texts = [t.get_text() for t in legend.get_texts()]
    assert f"converged ({region.counts['converged']})" in texts
    assert f"diverged ({region.counts['diverged']})" in texts
    facecolors = {to_hex(p.get_facecolor()) for p in legend.get_patches()}
    assert {OUTCOME_COLORS["converged"], OUTCOME_COLORS["diverged"]} <= facecolors
    assert "Algorithm 1" in ax.get_title() and "9x9" in ax.get_title()


def test_compare_basin_map_is_in_colour_too():
    from pvtol_design.analysis.compare import basin_map

    limited = basin_map(1, grid=(4, 4), actuator=ActuatorSpec.from_degrees(gimbal_max_deg=15), **SIM)
    host = Figure()
    ax = host.add_subplot()
    assert plot_basin(limited, ax=ax) is host
    assert ax.get_xlabel() == "$x(0)$ [m]"
    assert "|gamma| <= 15 deg" in ax.get_title()
    mesh = ax.collections[0]
    assert mesh.cmap.N == len(OUTCOME_COLORS)  # outcome colours, not black and white
    total = sum(int(t.get_text().split("(")[1].rstrip(")")) for t in ax.get_legend().get_texts())
    assert total == 16


# --------------------------------------------------------------------------- Monte Carlo


def test_montecarlo_histograms_have_words_units_whole_counts_and_an_explained_median():
    from matplotlib.ticker import MaxNLocator

    from pvtol_design.analysis.sweeps import METRIC_NAMES, montecarlo

    result = montecarlo(1, n=12, seed=3, accelerator="numpy", t_final=20.0)
    fig = plot_montecarlo(result)
    axes = fig.axes
    assert len(axes) == len(METRIC_NAMES)
    titles = [ax.get_title() for ax in axes]
    assert not any("." in title.split(" ")[0] for title in titles)  # no identifiers like y.rise_time
    assert titles[0] == "y: rise time (10-90 %)"
    for ax in axes:
        assert UNIT.search(ax.get_xlabel()), ax.get_title()
        assert ax.get_ylabel() == "runs"
        assert isinstance(ax.yaxis.get_major_locator(), MaxNLocator)
        ticks = [t for t in ax.get_yticks() if ax.get_ylim()[0] <= t <= ax.get_ylim()[1]]
        assert all(float(t).is_integer() for t in ticks), ticks
        legend = ax.get_legend()
        if legend is not None:
            texts = [t.get_text() for t in legend.get_texts()]
            assert texts[0].startswith("median ") and texts[1] == "5-95 %"
    assert "12 plants" in fig.get_suptitle()


def test_paper_scenario_titles_still_cite_the_figures():
    fig = plot_response(simulate(algorithm=2, t_final=5.0, **SIM))
    assert "Fig. 5" in fig.subfigs[0].get_suptitle() and "Fig. 6" in fig.subfigs[1].get_suptitle()
    assert paper_scenario(2).y_d == 20.0


# --- the open-air flight figure (issue 17, item 3): units in the title, the run named by its seed


@pytest.fixture(scope="module")
def gusty_flights():
    from pvtol_design.controllers.estimators import Measurements
    from pvtol_design.model.environment import Gust, constant_wind
    from pvtol_design.simulation.open_air import Conditions, fly

    meas = Measurements(names=("x", "y", "theta"), covariance=np.diag([0.02, 0.03, 0.004]) ** 2, sample_time=0.01)
    conditions = Conditions(drag=0.1, wind=constant_wind((0.05, 0.0)), gust=Gust((0.2, 0.2, 0.0), 2.0),
                            measurements=meas, estimator="kf")
    one = fly(algorithm=1, t_final=2.0, conditions=conditions, seed=3)
    three = fly(algorithm=1, t_final=2.0, conditions=conditions, seed=3, n_runs=3)
    return one, three


def _legend_texts(ax):
    return [t.get_text() for t in ax.get_legend().get_texts()]


def test_flight_figure_title_gives_every_condition_with_its_unit(gusty_flights):
    from pvtol_design.outputs.open_air_plots import plot_flight

    title = plot_flight(gusty_flights[0]).get_suptitle()
    assert title == ("open-air flight: drag 0.1 N s/m; estimator kf; Ts 0.01 s; gust sd 0.2 N, time constant 2 s; "
                     "wind 0.05, 0 N; noise sd x 0.02 m, y 0.03 m, theta 0.004 rad")


def test_flight_figure_legend_names_the_seed_not_run_0(gusty_flights):
    from pvtol_design.outputs.open_air_plots import plot_flight

    one, three = gusty_flights
    fig = plot_flight(one)
    true_axes, error_axes = fig.axes[0::2], fig.axes[1::2]
    for ax in true_axes:
        assert _legend_texts(ax)[0] == "true (seed 3)" and "run 0" not in " ".join(_legend_texts(ax))
    for ax in error_axes:
        assert _legend_texts(ax) == ["seed 3"]
    fig = plot_flight(three, run=2)
    assert _legend_texts(fig.axes[0])[:2] == ["true, mean +- 2 sd of 3 runs", "true (seed 3, run 2)"]
    assert _legend_texts(fig.axes[1]) == ["+- 2 sd over runs", "seed 3, run 2"]
    # the line labelled run 2 is run 2's data (not run 0's)
    line = [ln for ln in fig.axes[0].get_lines() if ln.get_label() == "true (seed 3, run 2)"][0]
    np.testing.assert_array_equal(line.get_ydata(), three.states[2, 0])
    assert not np.array_equal(three.states[2, 0], three.states[0, 0])
