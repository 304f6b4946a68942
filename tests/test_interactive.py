"""The interactive gain design (issue 13, item 1), driven without a browser.

The update function is a plain function (`evaluate_design`); the widgets are ipywidgets
objects in this process: the tests set their values, which runs the observers as a notebook
would, and check that the gains, the figures and the text change accordingly. Timings are
recorded but not asserted (benchmarks/interactive.py measures them).
"""

from __future__ import annotations

import io
import math

import numpy as np
import pytest
from matplotlib.figure import Figure
from PIL import Image
from reference_equations import algorithm1, algorithm1_gain, event_time, hover_model  # noqa: E402  (eqs 1-3, 16, 17, 23 by hand)

from pvtol_design.analysis.sweeps import OUTCOMES
from pvtol_design.controllers.design import place_gains
from pvtol_design.model.params import STATES, PVTOLParams
from pvtol_design.outputs import interactive
from pvtol_design.outputs.interactive import (
    DesignFigure,
    evaluate_design,
    interactive_design,
    pair_poles,
    widgets_available,
)

FAST = {"fast": True}  # numpy simulations, 9x9 basin: no numba compile


def pixels(png: bytes) -> np.ndarray:
    with Image.open(io.BytesIO(png)) as image:
        return np.asarray(image.convert("RGB"))


# --------------------------------------------------------------------------- poles


def test_pole_pairs_from_natural_frequency_and_damping():
    assert pair_poles(1, 1, 1, 1) == (-1, -1, -1, -1)  # the paper's poles (sec 2.1)
    p = pair_poles(2.0, 0.5, 3.0, 2.0)
    assert p[0] == pytest.approx(complex(-1.0, math.sqrt(3))) and p[1] == p[0].conjugate()
    assert abs(p[0]) == pytest.approx(2.0)
    assert p[2].imag == p[3].imag == 0 and p[2].real * p[3].real == pytest.approx(9.0)
    assert -(p[2].real + p[3].real) == pytest.approx(2 * 2.0 * 3.0)  # 2 zeta wn
    with pytest.raises(ValueError, match="> 0"):
        pair_poles(0, 1, 1, 1)


def test_poles_back_to_pairs():
    """(wn, zeta) of the two factors, read back from the four poles, give the same poles."""
    def ordered(poles):
        return sorted(poles, key=lambda z: (round(z.real, 9), round(z.imag, 9)))

    for wn1, z1, wn2, z2 in ((1, 1, 1, 1), (2.0, 0.3, 0.7, 1.5), (1.2, 0.9, 3.0, 0.2)):
        poles = pair_poles(wn1, z1, wn2, z2)
        back = interactive._pairs_of(poles)
        assert back is not None
        np.testing.assert_allclose(ordered(pair_poles(*back)), ordered(poles), atol=1e-9)
    assert interactive._pairs_of([1.0, -1.0, -1.0, -1.0]) is None  # an unstable real pole has no pair


# --------------------------------------------------------------------------- the update function


def test_paper_design_gains_responses_basin_and_margins():
    """Four poles at -1 with m g = 1: k = (8, 8, 1, 4) (sec 2.1); linear and nonlinear agree near hover."""
    view = evaluate_design(**FAST)
    assert view.gains == pytest.approx((8.0, 8.0, 1.0, 4.0))
    assert view.error is None
    run = view.nonlinear
    assert run.status == "ok" and run.t[-1] == pytest.approx(30.0)
    assert view.linear.shape == (6, view.t.size)
    np.testing.assert_allclose(view.linear[:, 0], run.outputs[:6, 0])  # same initial state (sec 2.1.1)
    # the linear responses: exp((A + B K) t) (x0 - hover) of the hover model and the law's
    # gain differentiated by hand. The view steps exp(A_cl dt) 3000 times: an error of the
    # step matrix (expm's, ~1e-14 relative, plus the product's rounding) recurs each step and
    # is carried by exp(A_cl t), whose norm peaks at 3.87: 3000 x 1e-14 x 3.87 x |x0 - hover|
    # (0.9) = 1e-10 allowed (measured 4.2e-11)
    from scipy.linalg import expm

    a, b = hover_model(PVTOLParams())
    a_cl = a + b @ algorithm1_gain((8.0, 8.0, 1.0, 4.0), PVTOLParams())
    hover = np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
    x0 = np.array([0.1, 0.2, 0.1, 0.2, 0.1, 0.12])  # sec 2.1.1
    expected = np.column_stack([expm(a_cl * t) @ (x0 - hover) for t in view.t]) + hover[:, None]
    np.testing.assert_allclose(view.linear, expected, rtol=0, atol=1e-10)
    gap = max(np.max(np.abs(run.signal(n) - view.linear[STATES.index(n)])) for n in ("x", "y", "theta"))
    assert gap < 0.1  # the paper's initial state is close to hover
    # the linearized loop: the four placed poles and the altitude loop's double pole at -1 (eq 18)
    # (a six-fold root scatters: compare the polynomial, as the README says)
    np.testing.assert_allclose(np.poly(view.loop_poles).real, np.poly(-np.ones(6)), atol=1e-6)
    assert view.basin.outcome.shape == interactive.FAST_BASIN_GRID
    # the basin's column theta(0) = 0 against the equations and the law written out (DOP853 at
    # rtol 1e-12, stopped where |theta| = pi): converged cells end at the reference's state
    # (1e-6: the basin's rtol, damped by the converging loop; measured 1e-10), diverged ones
    # stop at the end of the RK45 step (rtol 1e-6) past the reference's tumble: within 0.02 s
    # after it (measured 0.0074 s at most)
    basin = view.basin
    assert basin.names == ("x", "theta") and basin.values[1][4] == 0.0
    law = algorithm1((8.0, 8.0, 1.0, 4.0), PVTOLParams())
    classes = []
    for i, x in enumerate(basin.values[0]):
        x0 = np.array(basin.base_state, dtype=float)
        x0[0] = x
        t_ref, z_ref = event_time(law, PVTOLParams(), x0, 1.0, 30.0, lambda z: math.pi - abs(z[4]))
        outcome = OUTCOMES[basin.outcome[i, 4]]
        classes.append(outcome)
        if t_ref is None:
            assert outcome == "converged", x
            np.testing.assert_allclose(basin.final_state[i, 4], z_ref, rtol=0, atol=1e-6)
        else:
            assert outcome == "diverged" and -1e-6 <= basin.t_end[i, 4] - t_ref <= 0.02, (x, basin.t_end[i, 4], t_ref)
    assert classes.count("converged") == 5  # |x(0)| <= 5 m comes back, |x(0)| >= 7.5 m tumbles
    assert view.margins.stable and [m.channel for m in view.margins.inputs] == ["f", "tau"]
    assert {"design", "linear", "nonlinear", "responses", "basin", "margins"} <= set(view.timings)


def test_other_poles_and_parameters_change_the_gains_like_place_gains():
    params = PVTOLParams(mass=2.0, gravity=9.81, inertia=0.5, arm_length=0.3)
    poles = pair_poles(2.0, 0.7, 3.0, 1.2)
    view = evaluate_design(poles, params, extras=False, **FAST)
    assert view.gains == pytest.approx(place_gains(poles, params).as_tuple())
    assert view.basin is None and view.margins is None
    assert view.nonlinear.params["mass"] == 2.0


def test_a_failing_design_is_reported_not_raised():
    view = evaluate_design((1.0, -1.0, -1.0, -1.0), **FAST)  # an unstable pole
    assert view.design is None and "non-negative real part" in view.error
    assert view.nonlinear is None and np.all(np.isnan(view.linear))
    assert "no design" in interactive._text(view)
    DesignFigure(view).png()  # still drawable


def test_evaluations_are_cached():
    first = evaluate_design(pair_poles(1.3, 0.8, 1.1, 1.0), extras=False, **FAST)
    again = evaluate_design(pair_poles(1.3, 0.8, 1.1, 1.0), extras=False, **FAST)
    assert again.nonlinear is first.nonlinear


def test_text_panel_has_the_gains_and_the_margins():
    view = evaluate_design(**FAST)
    text = interactive._text(view)
    assert "gains (eq 23): k1 8, k2 8, k3 1, k4 4" in text
    assert "margins at the plant inputs" in text and "tau:" in text


# --------------------------------------------------------------------------- the figure


def test_design_figure_has_every_panel_with_units():
    fig = interactive.design_figure(evaluate_design(**FAST), note="a note")
    assert isinstance(fig, Figure)
    labels = {ax.get_ylabel() for ax in fig.axes}
    assert {"x [m]", "y [m]", "\u03b8 [rad]", "Im s [rad/s]", r"$\theta(0)$ [rad]"} <= labels
    assert "a note" in fig.get_suptitle()


def test_redraw_over_the_cached_background_gives_the_same_pixels():
    figure = DesignFigure(evaluate_design(**FAST), parts="x")
    figure.png()
    other = evaluate_design(pair_poles(1.05, 1.0, 1.0, 1.0), extras=False, **FAST)
    figure.update(other)
    key = figure._limits_key()
    fast = figure.png()  # limits kept: the lines are drawn over the cached background
    assert figure._background_key == key
    figure._background_key = None  # force a full redraw
    full = figure.png()
    np.testing.assert_array_equal(pixels(fast), pixels(full))


def test_nice_and_stable_limits():
    lo, hi = interactive._nice_limits(0.1, 0.97)
    assert lo <= 0.1 and hi >= 0.97 and hi - lo <= 1.5
    assert interactive._stable_limits((0.0, 1.2), 0.1, 0.97) == (0.0, 1.2)  # still fits: kept
    assert interactive._stable_limits((0.0, 1.2), 0.1, 2.0) != (0.0, 1.2)  # outside: new limits
    assert interactive._stable_limits((0.0, 10.0), 0.1, 0.9) != (0.0, 10.0)  # too loose: new limits


# --------------------------------------------------------------------------- widgets

widgets = pytest.importorskip("ipywidgets")


@pytest.fixture()
def ui():
    return interactive.InteractiveDesign(**FAST)


def test_widgets_start_at_the_paper_design(ui):
    assert ui.widgets["mode"].value == "pairs"
    assert [ui.widgets[n].value for n in ("wn1", "zeta1", "wn2", "zeta2")] == [1.0, 1.0, 1.0, 1.0]
    assert ui.view.gains == pytest.approx((8.0, 8.0, 1.0, 4.0))
    assert set(ui.images) == set(interactive.PANELS)
    assert all(image.value[:8] == b"\x89PNG\r\n\x1a\n" for image in ui.images.values())


def test_moving_a_pole_slider_changes_gains_figures_and_text(ui):
    before = {name: image.value for name, image in ui.images.items()}
    text = ui.text.value
    ui.widgets["wn1"].value = 2.0  # the observer runs the update
    assert ui.poles == pytest.approx(pair_poles(2.0, 1.0, 1.0, 1.0))
    assert ui.view.gains == pytest.approx(place_gains(pair_poles(2.0, 1.0, 1.0, 1.0)).as_tuple())
    # the gains place the design model's poles at (-2, -2, -1, -1): det(sI - A_cl) of the
    # theta-x loop differentiated by hand (theta'' = (l/I)(m g theta - u1), x'' = u1/m) is
    # (s + 2)^2 (s + 1)^2 = s^4 + 6 s^3 + 13 s^2 + 12 s + 4
    k1, k2, k3, k4 = ui.view.gains
    a_cl = np.array([[0, 1, 0, 0], [1 - k1, -k2, -k3, -k4], [0, 0, 0, 1], [k1, k2, k3, k4]], dtype=float)
    np.testing.assert_allclose(np.poly(a_cl), [1, 6, 13, 12, 4], rtol=0, atol=1e-9)
    for name in ("x", "theta", "poles"):
        assert ui.images[name].value != before[name], name
    assert ui.text.value != text and "k1 18" in ui.text.value
    (record,) = ui.history
    # the documented sums: responses = compute + draw, total = responses + extras (to rounding of
    # the perf_counter differences, 1e-9 s)
    assert record["responses"] == pytest.approx(record["compute"] + record["draw"], abs=1e-9)
    assert record["total"] == pytest.approx(record["responses"] + record["extras"], abs=1e-9)
    assert min(record.values()) >= 0.0


def test_damping_below_one_gives_complex_poles(ui):
    ui.widgets["zeta2"].value = 0.5
    poles = ui.view.poles
    assert sum(abs(p.imag) > 1e-9 for p in poles) == 2
    placed = ui.figures["poles"].placed.get_offsets()
    assert np.max(np.abs(placed[:, 1])) == pytest.approx(math.sqrt(0.75))


def test_switching_to_real_poles_keeps_the_poles_and_the_real_sliders_take_over(ui):
    ui.widgets["wn2"].value = 2.0  # poles -1, -1, -2, -2
    gains = ui.view.gains
    ui.widgets["mode"].value = "real"
    assert sorted(ui.widgets[f"p{i}"].value for i in range(1, 5)) == [-2.0, -2.0, -1.0, -1.0]
    assert ui.view.gains == pytest.approx(gains)
    assert ui._real_box.layout.display is None and ui._pairs_box.layout.display == "none"
    ui.widgets["p1"].value = -3.0
    assert -3.0 in [p.real for p in ui.poles]
    assert ui.view.gains == pytest.approx(place_gains(ui.poles).as_tuple())
    ui.widgets["mode"].value = "pairs"  # back: the pairs are computed from the real poles
    assert sorted(p.real for p in ui.poles) == pytest.approx(sorted(p.real for p in ui.view.poles))


def test_plant_sliders_change_the_vehicle_and_the_gains(ui):
    ui.widgets["mass"].value = 2.0
    assert ui.params == PVTOLParams(mass=2.0)
    assert ui.view.params.mass == 2.0
    assert ui.view.gains == pytest.approx(place_gains((-1, -1, -1, -1), PVTOLParams(mass=2.0)).as_tuple())
    assert "m 2 kg" in ui.text.value


def test_set_updates_once_and_rejects_unknown_names(ui):
    view = ui.set(wn1=1.5, zeta1=0.7, arm_length=0.5)
    assert len(ui.history) == 1
    assert view.params.arm_length == 0.5
    assert view.gains == pytest.approx(place_gains(pair_poles(1.5, 0.7, 1, 1), PVTOLParams(arm_length=0.5)).as_tuple())
    with pytest.raises(ValueError, match="no widget 'gain'"):
        ui.set(gain=3)


def test_display_bundle_has_the_widget_and_a_static_png(ui):
    bundle = ui._repr_mimebundle_()
    assert "application/vnd.jupyter.widget-view+json" in bundle
    import base64

    assert base64.b64decode(bundle["image/png"])[:4] == b"\x89PNG"
    assert "Interactive Algorithm 1 design" in bundle["text/plain"]


def test_without_a_kernel_it_degrades_to_a_static_figure_with_a_note(monkeypatch):
    ok, why = widgets_available()
    assert not ok and "kernel" in why  # pytest is no Jupyter kernel
    fig = interactive_design(**FAST)
    assert isinstance(fig, Figure)
    assert "static figure" in fig.get_suptitle() and "kernel" in fig.get_suptitle()
    monkeypatch.setenv("PVTOL_WIDGETS", "0")
    assert "PVTOL_WIDGETS=0" in widgets_available()[1]
    assert isinstance(interactive_design(widgets=True, **FAST), interactive.InteractiveDesign)
