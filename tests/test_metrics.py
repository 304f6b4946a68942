"""Step and regulation metrics on signals whose metrics are known analytically."""

from __future__ import annotations

import json
import math

import control as ct
import numpy as np
import pytest
from scipy.optimize import brentq

from pvtol_design.analysis.metrics import (
    RegulationMetrics,
    StepMetrics,
    metrics_to_dict,
    regulation_metrics,
    response_metrics,
    step_metrics,
)


def first_order(t):
    return 1.0 - np.exp(-t)


def second_order(t, zeta=0.3, wn=2.0):
    """Unit step response of wn^2 / (s^2 + 2 zeta wn s + wn^2)."""
    wd = wn * math.sqrt(1.0 - zeta**2)
    return 1.0 - np.exp(-zeta * wn * t) * (
        np.cos(wd * t) + zeta / math.sqrt(1.0 - zeta**2) * np.sin(wd * t)
    )


# ------------------------------------------------------------------ step metrics


def test_first_order_rise_time_is_ln9_and_settling_time_is_ln50():
    """1 - exp(-t): 10 % at ln(10/9), 90 % at ln 10, so rise = ln 9; 2 % band at ln 50."""
    t = np.linspace(0.0, 20.0, 2001)
    m = step_metrics(t, first_order(t), y_final=1.0)
    assert m.rise_time == pytest.approx(math.log(9.0), abs=1e-4)
    assert m.settling_time == pytest.approx(math.log(50.0), abs=1e-4)
    assert m.overshoot == 0.0
    assert m.peak_time == t[-1]
    assert m.steady_state_error == pytest.approx(math.exp(-20.0), rel=1e-9)
    assert (m.y_initial, m.y_final) == (0.0, 1.0)


def test_second_order_overshoot_and_peak_time_match_closed_form():
    """Overshoot exp(-zeta pi / sqrt(1 - zeta^2)), peak at pi / wd."""
    zeta, wn = 0.3, 2.0
    t = np.linspace(0.0, 30.0, 30001)
    m = step_metrics(t, second_order(t, zeta, wn), y_final=1.0)
    wd = wn * math.sqrt(1 - zeta**2)
    expected_os = 100.0 * math.exp(-zeta * math.pi / math.sqrt(1 - zeta**2))
    assert m.overshoot == pytest.approx(expected_os, rel=1e-6)
    assert m.peak == pytest.approx(1.0 + expected_os / 100.0, abs=1e-6)  # sampled peak
    assert m.peak_time == pytest.approx(math.pi / wd, abs=1e-3)


def test_second_order_rise_and_settling_times_match_root_finding():
    """Crossing times computed independently by brentq on the closed form."""
    zeta, wn = 0.3, 2.0
    t = np.linspace(0.0, 30.0, 3001)
    m = step_metrics(t, second_order(t, zeta, wn), y_final=1.0)
    wd = wn * math.sqrt(1 - zeta**2)
    t_peak = math.pi / wd
    t10 = brentq(lambda s: second_order(s, zeta, wn) - 0.1, 0.0, t_peak)
    t90 = brentq(lambda s: second_order(s, zeta, wn) - 0.9, 0.0, t_peak)
    assert m.rise_time == pytest.approx(t90 - t10, abs=1e-4)
    # settling: the last crossing of the band edge; dense scan, then a root on that bracket
    dense = np.linspace(0.0, 30.0, 300001)
    outside = np.nonzero(np.abs(second_order(dense, zeta, wn) - 1.0) > 0.02)[0][-1]
    a, b = dense[outside], dense[outside + 1]
    edge = math.copysign(0.02, second_order(a, zeta, wn) - 1.0)
    ts = brentq(lambda s: second_order(s, zeta, wn) - 1.0 - edge, a, b)
    assert m.settling_time == pytest.approx(ts, abs=1e-4)


def test_response_that_never_reaches_90_percent_has_nan_rise_time():
    """0.8 (1 - exp(-t)) towards a set-point of 1: rise and settling are nan, no IndexError."""
    t = np.linspace(0.0, 10.0, 101)
    m = step_metrics(t, 0.8 * first_order(t), y_final=1.0)
    assert math.isnan(m.rise_time)
    assert math.isnan(m.settling_time)
    assert m.steady_state_error == pytest.approx(1.0 - 0.8 * (1 - math.exp(-10.0)))


def test_step_info_raises_index_error_where_we_return_nan():
    """The python-control behaviour the module docstring warns about."""
    t = np.linspace(0.0, 10.0, 101)
    y = 0.8 * first_order(t)
    with pytest.raises(IndexError):
        ct.step_info(y, t, yfinal=1.0)


@pytest.mark.parametrize("n", [201, 2001, 20001])
def test_crossing_times_do_not_depend_on_the_sample_rate(n):
    """Linear interpolation: the same crossing times at 0.1 s, 0.01 s and 0.001 s steps."""
    t = np.linspace(0.0, 20.0, n)
    m = step_metrics(t, first_order(t), y_final=1.0)
    assert m.rise_time == pytest.approx(math.log(9.0), abs=2e-3)
    assert m.settling_time == pytest.approx(math.log(50.0), abs=2e-3)


def test_falling_step_mirrors_rising_step():
    t = np.linspace(0.0, 30.0, 3001)
    up = step_metrics(t, 2.0 + second_order(t), y_initial=2.0, y_final=3.0)
    down = step_metrics(t, 2.0 - second_order(t), y_initial=2.0, y_final=1.0)
    assert down.rise_time == pytest.approx(up.rise_time, abs=1e-12)
    assert down.settling_time == pytest.approx(up.settling_time, abs=1e-12)
    assert down.overshoot == pytest.approx(up.overshoot, abs=1e-9)
    assert down.peak == pytest.approx(4.0 - up.peak, abs=1e-12)


def test_rise_time_is_measured_from_y_initial():
    """From y_initial = 0.5 the levels are 0.55 and 0.95: for 0.5 + 0.5(1 - e^-t), ln 9."""
    t = np.linspace(0.0, 20.0, 2001)
    y = 0.5 + 0.5 * first_order(t)
    assert step_metrics(t, y, y_initial=0.5, y_final=1.0).rise_time == pytest.approx(
        math.log(9.0), abs=1e-4
    )
    # from 0 (default): 10 % = 0.1 is already passed at t = 0; 90 % = 0.9 at ln 5
    assert step_metrics(t, y, y_final=1.0).rise_time == pytest.approx(math.log(5.0), abs=1e-4)


def test_y_final_defaults_to_last_sample():
    t = np.linspace(0.0, 5.0, 501)
    m = step_metrics(t, first_order(t))
    assert m.y_final == pytest.approx(1.0 - math.exp(-5.0))
    assert m.steady_state_error == 0.0


@pytest.mark.parametrize("zeta", [0.2, 0.5, 0.9])
def test_step_metrics_agree_with_python_control_step_info_within_one_sample(zeta):
    """From y_initial = 0 with a positive final value the conventions of step_info coincide
    (10-90 % of the final value, band relative to |final value|, overshoot relative to the
    final value); step_info reports sample times where we interpolate."""
    sys = ct.tf([4.0], [1.0, 4.0 * zeta, 4.0])
    t = np.linspace(0.0, 40.0, 8001)
    dt = t[1] - t[0]
    resp = ct.step_response(sys, t)
    y = np.squeeze(resp.outputs)
    ref = ct.step_info(y, t, yfinal=1.0)
    m = step_metrics(t, y, y_final=1.0)
    assert m.rise_time == pytest.approx(ref["RiseTime"], abs=dt)
    assert m.settling_time == pytest.approx(ref["SettlingTime"], abs=dt)
    assert m.overshoot == pytest.approx(ref["Overshoot"], abs=1e-9)
    assert m.peak == pytest.approx(ref["Peak"], abs=1e-12)
    assert m.peak_time == pytest.approx(ref["PeakTime"], abs=1e-12)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"y_final": 0.0}, "no step"),
        ({"rise_limits": (0.9, 0.1)}, "increasing"),
        ({"rise_limits": (0.0, 0.9)}, "between 0 and 1"),
        ({"settling_band": 1.5}, "between 0 and 1"),
        ({"y_final": float("nan")}, "finite"),
    ],
)
def test_step_metrics_rejects_bad_options(kwargs, message):
    t = np.linspace(0.0, 1.0, 11)
    with pytest.raises(ValueError, match=message):
        step_metrics(t, t, **kwargs)


@pytest.mark.parametrize(
    "t, y, message",
    [
        ([0.0, 1.0], [0.0, 1.0, 2.0], "same length"),
        ([0.0], [0.0], "at least 2"),
        ([0.0, 0.0, 1.0], [0.0, 0.5, 1.0], "strictly increasing"),
        ([0.0, 1.0], [0.0, float("nan")], "finite"),
        ([[0.0, 1.0]], [[0.0, 1.0]], "1-D"),
    ],
)
def test_step_metrics_rejects_malformed_data(t, y, message):
    with pytest.raises(ValueError, match=message):
        step_metrics(t, y, y_final=1.0)


def test_step_metrics_rejects_non_numeric_y_final():
    with pytest.raises(TypeError, match="y_final"):
        step_metrics([0.0, 1.0], [0.0, 1.0], y_final="1")


# ------------------------------------------------------------------ regulation metrics


def test_regulation_of_exponential_decay_has_closed_form_metrics():
    """e0 exp(-t): peak e0 at 0, |e| <= f e0 from ln(1/f), IAE e0 (1 - exp(-T))."""
    e0, horizon = 0.4, 12.0
    t = np.linspace(0.0, horizon, 12001)
    m = regulation_metrics(t, e0 * np.exp(-t))
    assert m.peak_deviation == e0
    assert m.peak_time == 0.0
    assert m.band == pytest.approx(0.02 * e0)
    assert m.settling_time == pytest.approx(math.log(1 / 0.02), abs=1e-5)
    assert m.decay_time == pytest.approx(math.log(1 / 0.1), abs=1e-5)
    assert m.iae == pytest.approx(e0 * (1 - math.exp(-horizon)), rel=1e-6)
    assert m.final_value == pytest.approx(e0 * math.exp(-horizon))
    assert m.steady_state_error == pytest.approx(-e0 * math.exp(-horizon))


def test_regulation_band_options():
    e0 = 0.4
    t = np.linspace(0.0, 12.0, 12001)
    e = -e0 * np.exp(-t)  # sign must not matter
    absolute = regulation_metrics(t, e, band=0.004)
    assert absolute.band == 0.004
    assert absolute.settling_time == pytest.approx(math.log(e0 / 0.004), abs=1e-5)
    relative = regulation_metrics(t, e, band_fraction=0.05)
    assert relative.settling_time == pytest.approx(math.log(20.0), abs=1e-5)


def test_regulation_to_non_zero_target():
    t = np.linspace(0.0, 12.0, 12001)
    m = regulation_metrics(t, 3.0 + 0.4 * np.exp(-t), target=3.0)
    assert m.peak_deviation == pytest.approx(0.4)
    assert m.settling_time == pytest.approx(math.log(50.0), abs=1e-5)


def test_regulation_iae_of_oscillation_is_exact_across_zero_crossings():
    """|sin t| over [0, 2 pi] integrates to 4; coarse sampling with crossings between samples."""
    t = np.linspace(0.0, 2 * math.pi, 4001)
    assert regulation_metrics(t, np.sin(t)).iae == pytest.approx(4.0, rel=1e-6)
    # piecewise-linear signal through zero between samples: exact by construction
    m = regulation_metrics([0.0, 1.0, 2.0], [1.0, -1.0, 0.0])
    assert m.iae == pytest.approx(0.25 + 0.25 + 0.5)


def test_damped_oscillation_peak_after_start():
    """e = sin(t) exp(-t/5): peak deviation at tan t = 5 (first maximum), not at t = 0."""
    t = np.linspace(0.0, 60.0, 60001)
    m = regulation_metrics(t, np.sin(t) * np.exp(-t / 5.0))
    t_peak = math.atan(5.0)
    assert m.peak_time == pytest.approx(t_peak, abs=1e-3)
    assert m.peak_deviation == pytest.approx(math.sin(t_peak) * math.exp(-t_peak / 5.0), rel=1e-6)
    assert m.settling_time > m.decay_time > m.peak_time


def test_regulation_unsettled_signal_has_nan_settling_time():
    t = np.linspace(0.0, 10.0, 1001)
    m = regulation_metrics(t, np.cos(t))
    assert math.isnan(m.settling_time)
    assert m.peak_deviation == 1.0


def test_step_info_is_meaningless_for_a_regulated_signal():
    """Why regulation metrics: step_info ignores yfinal=0 (falls back to the last sample)
    and reports an overshoot relative to that nearly-zero last value."""
    t = np.linspace(0.0, 12.0, 1201)
    e = 0.4 * np.exp(-t)
    info = ct.step_info(e, t, yfinal=0.0)
    assert info["SteadyStateValue"] == e[-1]  # yfinal=0 ignored
    assert info["Overshoot"] > 1e6  # percent


@pytest.mark.parametrize(
    "kwargs, error",
    [
        ({"band": -1.0}, ValueError),
        ({"band_fraction": 0.0}, ValueError),
        ({"decay_fraction": 1.0}, ValueError),
        ({"target": None}, TypeError),
    ],
)
def test_regulation_metrics_rejects_bad_options(kwargs, error):
    with pytest.raises(error):
        regulation_metrics([0.0, 1.0], [1.0, 0.0], **kwargs)


# ------------------------------------------------------------------ response metrics


class FakeResponse:
    """Just the parts of a TimeResponseData that response_metrics reads."""

    def __init__(self, t, signals, y_d=None):
        self.time = t
        self.output_labels = list(signals)
        self.outputs = np.vstack([signals[k] for k in signals])
        self.y_d = y_d


def test_response_metrics_from_named_outputs_and_json():
    t = np.linspace(0.0, 20.0, 2001)
    resp = FakeResponse(
        t, {"x": 0.1 * np.exp(-t), "y": 2.0 * first_order(t), "theta": -0.2 * np.exp(-2 * t)}
    )
    metrics = response_metrics(resp, y_d=2.0)
    assert isinstance(metrics["y"], StepMetrics)
    assert isinstance(metrics["x"], RegulationMetrics)
    assert metrics["y"].rise_time == pytest.approx(math.log(9.0), abs=1e-4)
    assert metrics["x"].settling_time == pytest.approx(math.log(50.0), abs=1e-4)
    assert metrics["theta"].settling_time == pytest.approx(math.log(50.0) / 2, abs=1e-4)
    data = metrics_to_dict(metrics)
    assert json.loads(json.dumps(data, allow_nan=False)) == data


def test_response_metrics_uses_the_recorded_set_point():
    t = np.linspace(0.0, 5.0, 501)
    signals = {"x": np.exp(-t), "y": 2.0 * first_order(t), "theta": np.exp(-t)}
    m = response_metrics(FakeResponse(t, signals, y_d=2.0))
    assert m["y"].y_final == 2.0
    assert m["y"].steady_state_error == pytest.approx(2.0 * math.exp(-5.0))


def test_to_dict_turns_nan_into_none():
    t = np.linspace(0.0, 10.0, 101)
    d = step_metrics(t, 0.8 * first_order(t), y_final=1.0).to_dict()
    assert d["rise_time"] is None and d["settling_time"] is None
    assert json.dumps(d, allow_nan=False)


def test_response_metrics_names_a_missing_output():
    t = np.linspace(0.0, 1.0, 11)
    with pytest.raises(ValueError, match="'theta'"):
        response_metrics(FakeResponse(t, {"x": t, "y": t}), y_d=1.0)


def test_response_metrics_of_algorithm_1_paper_run_match_eq_18():
    """Sec 2.1.1: under Algorithm 1, y obeys eq 18 exactly, y = 1 - (0.9 + 0.7 t) e^-t from
    y(0) = 0.1, ydot(0) = 0.2, so its 90 % time (10 % is y(0)) and 2 % settling time are
    roots of that closed form; x and theta end within 1e-6 of 0."""
    from pvtol_design.simulation.simulate import simulate

    metrics = response_metrics(simulate(algorithm=1))  # y_d = 1 read from the response
    dev = lambda t: (0.9 + 0.7 * t) * math.exp(-t)  # noqa: E731  (1 - y)
    assert metrics["y"].y_final == 1.0
    assert metrics["y"].rise_time == pytest.approx(brentq(lambda t: dev(t) - 0.1, 0, 10), abs=1e-4)
    assert metrics["y"].settling_time == pytest.approx(
        brentq(lambda t: dev(t) - 0.02, 1, 20), abs=1e-4
    )
    assert metrics["y"].overshoot == 0.0
    for name in ("x", "theta"):
        assert abs(metrics[name].final_value) < 1e-6
        assert metrics[name].settling_time < 30.0
