"""Figures carry the response's data; saving is atomic."""

from __future__ import annotations

import os

import control as ct
import matplotlib
import numpy as np
import pytest
from matplotlib.figure import Figure

from pvtol_design.outputs.plotting import (
    paper_figures,
    plot_inputs,
    plot_response,
    plot_states,
    save_figure,
)
from pvtol_design.simulation.scenarios import Scenario, paper_scenario

LABELS = ["x", "xdot", "y", "ydot", "theta", "thetadot", "f", "tau", "F", "gamma"]
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def fake_response(scenario=None, status="ok", t_end=None):
    """A TimeResponseData with the PVTOLResponse outputs, each a distinct known signal."""
    t = np.linspace(0.0, 10.0, 201)
    outputs = np.vstack([np.sin(t + k) * (k + 1) for k in range(len(LABELS))])
    resp = ct.TimeResponseData(t, outputs, output_labels=LABELS, issiso=False)
    resp.scenario = scenario
    resp.y_d = None if scenario is None else scenario.y_d
    resp.status = status
    resp.t_end = t[-1] if t_end is None else t_end
    return resp


def line(ax, label):
    found = [ln for ln in ax.get_lines() if ln.get_label() == label]
    assert len(found) == 1, f"expected one line labelled {label!r} on {ax}"
    return found[0]


def assert_line_is_signal(ax, resp, name):
    ln = line(ax, name)
    np.testing.assert_array_equal(ln.get_xdata(), resp.time)
    np.testing.assert_array_equal(ln.get_ydata(), resp.outputs[LABELS.index(name)])


def test_plot_states_has_one_axes_per_state_with_the_response_data():
    """Figs 3, 5, 7: x, y, theta against time."""
    resp = fake_response()
    fig = plot_states(resp)
    assert isinstance(fig, Figure)
    assert len(fig.axes) == 3
    for ax, name in zip(fig.axes, ("x", "y", "theta"), strict=False):
        assert_line_is_signal(ax, resp, name)
    assert fig.axes[-1].get_xlabel() == "time [s]"
    assert [ax.get_ylabel() for ax in fig.axes] == ["$x$ [m]", "$y$ [m]", r"$\theta$ [rad]"]  # units on every axis (issue 13)


def test_plot_inputs_has_tau_and_f():
    """Figs 4, 6, 8: tau, f against time."""
    resp = fake_response()
    fig = plot_inputs(resp)
    assert len(fig.axes) == 2
    assert_line_is_signal(fig.axes[0], resp, "tau")
    assert_line_is_signal(fig.axes[1], resp, "f")


def test_paper_scenario_titles_cite_the_figures():
    """Algorithm k's scenario (secs 2.1.1, 2.2.1, 2.3.1) is shown in Figs 2k+1 and 2k+2."""
    for algorithm, (fig_states, fig_inputs) in {1: (3, 4), 2: (5, 6), 3: (7, 8)}.items():
        resp = fake_response(paper_scenario(algorithm))
        assert paper_figures(resp) == (fig_states, fig_inputs)
        assert f"Fig. {fig_states}" in plot_states(resp).get_suptitle()
        assert f"Fig. {fig_inputs}" in plot_inputs(resp).get_suptitle()


def test_other_scenarios_cite_no_figure():
    other = Scenario("mine", 1, (1.0, 0, 0, 0, 0, 0), y_d=1.0, t_final=5.0)
    resp = fake_response(other)
    assert paper_figures(resp) is None
    assert "Fig." not in plot_states(resp).get_suptitle()
    assert paper_figures(fake_response()) is None


def test_y_axis_shows_set_point_when_known():
    resp = fake_response(paper_scenario(2))
    ax_y = plot_states(resp).axes[1]
    ref = line(ax_y, "y_d")
    assert set(ref.get_ydata()) == {20.0}


def test_diverged_run_says_so_in_the_title():
    resp = fake_response(status="diverged", t_end=4.5)
    assert "diverged at t = 4.5 s" in plot_states(resp).get_suptitle()


def test_plot_response_with_thrust_has_states_inputs_and_thrust():
    resp = fake_response(paper_scenario(1))
    fig = plot_response(resp, thrust=True)
    assert len(fig.subfigs) == 2
    states, inputs = fig.subfigs
    assert [ax.get_lines()[0].get_label() for ax in states.axes] == ["x", "y", "theta"]
    assert [ax.get_lines()[0].get_label() for ax in inputs.axes] == ["tau", "f", "F", "gamma"]
    for ax, name in zip(inputs.axes, ("tau", "f", "F", "gamma"), strict=False):
        assert_line_is_signal(ax, resp, name)
    assert "Fig. 3" in states.get_suptitle() and "Fig. 4" in inputs.get_suptitle()
    assert len(plot_response(resp).subfigs[1].axes) == 2


def test_plot_on_given_axes():
    resp = fake_response()
    host = Figure()
    one = host.add_subplot()
    assert plot_states(resp, ax=one) is host
    assert [ln.get_label() for ln in one.get_lines()] == ["x", "y", "theta"]
    assert one.get_legend() is not None
    host2 = Figure()
    axes = host2.subplots(2, 1)
    assert plot_inputs(resp, ax=axes) is host2
    assert_line_is_signal(axes[1], resp, "f")
    with pytest.raises(ValueError, match="sequence of 3 Axes"):
        plot_states(resp, ax=axes)


def test_plotting_does_not_use_pyplot_figures():
    """Figures are built without pyplot, so nothing accumulates in its registry."""
    import matplotlib.pyplot as plt

    before = plt.get_fignums()
    plot_response(fake_response(), thrust=True)
    assert plt.get_fignums() == before


@pytest.mark.parametrize(
    "signals, error, message",
    [
        (("x", "nope"), ValueError, "'nope'"),
        ((), ValueError, "at least one"),
        ("x", TypeError, "sequence of names"),
    ],
)
def test_plot_rejects_bad_signals(signals, error, message):
    with pytest.raises(error, match=message):
        plot_states(fake_response(), signals=signals)


# ------------------------------------------------------------------ save_figure


def small_figure():
    fig = Figure(figsize=(2, 2))
    fig.add_subplot().plot([0, 1], [0, 1])
    return fig


def test_save_figure_writes_png(tmp_path):
    path = save_figure(small_figure(), tmp_path / "fig.png")
    assert path.read_bytes()[:8] == PNG_MAGIC
    assert os.listdir(tmp_path) == ["fig.png"]


def test_save_figure_writes_pdf_whatever_the_case_of_the_extension(tmp_path):
    path = save_figure(small_figure(), tmp_path / "fig.PDF")
    data = path.read_bytes()
    assert data.startswith(b"%PDF-") and b"%%EOF" in data[-32:]


def test_save_figure_rejects_other_extensions(tmp_path):
    with pytest.raises(ValueError, match="use .png or .pdf"):
        save_figure(small_figure(), tmp_path / "fig.svg")
    with pytest.raises(ValueError, match="use .png or .pdf"):
        save_figure(small_figure(), tmp_path / "fig")
    assert os.listdir(tmp_path) == []


def test_save_figure_rejects_non_figure_and_missing_directory(tmp_path):
    with pytest.raises(TypeError, match="matplotlib Figure"):
        save_figure("not a figure", tmp_path / "fig.png")
    with pytest.raises(FileNotFoundError, match="does not exist"):
        save_figure(small_figure(), tmp_path / "missing" / "fig.png")


def broken_figure():
    """A figure whose rendering fails part-way (invalid mathtext in a label)."""
    fig = small_figure()
    fig.axes[0].set_title(r"$\notacommand{$")
    return fig


@pytest.mark.parametrize("name", ["fig.png", "fig.pdf"])
def test_failed_save_leaves_no_file(tmp_path, name):
    with pytest.raises(ValueError):
        save_figure(broken_figure(), tmp_path / name)
    assert os.listdir(tmp_path) == []


def test_failed_save_does_not_overwrite_a_good_file(tmp_path):
    good = save_figure(small_figure(), tmp_path / "fig.png")
    before = good.read_bytes()
    with pytest.raises(ValueError):
        save_figure(broken_figure(), good)
    assert good.read_bytes() == before
    assert os.listdir(tmp_path) == ["fig.png"]


def test_backend_is_not_switched_by_the_package():
    """Importing and using the plotting module does not select a GUI backend."""
    backend = matplotlib.get_backend()
    plot_states(fake_response())
    assert matplotlib.get_backend() == backend


def test_figures_of_a_real_simulation_show_its_signals():
    """Algorithm 1, sec 2.1.1: plot_response draws Figs 3 and 4 from the simulated data."""
    from pvtol_design.simulation.simulate import simulate

    resp = simulate(algorithm=1)
    fig = plot_response(resp, thrust=True)
    states, inputs = fig.subfigs
    assert "Fig. 3" in states.get_suptitle() and "Fig. 4" in inputs.get_suptitle()
    for ax, name in zip(states.axes + inputs.axes, ("x", "y", "theta", "tau", "f", "F", "gamma"), strict=False):
        ln = line(ax, name)
        np.testing.assert_array_equal(ln.get_xdata(), resp.time)
        np.testing.assert_array_equal(ln.get_ydata(), resp.signal(name))
    assert set(line(states.axes[1], "y_d").get_ydata()) == {1.0}
