"""Wind and gust sources (`pvtol_design.model.environment`, issue 12 item 2)."""

import math

import numpy as np
import pytest

from pvtol_design.model.environment import Gust, Wind, constant_wind, sinusoidal_gust, step_gust


def test_deterministic_sources_give_their_formulas():
    wind = constant_wind((0.3, -0.1)) + step_gust((0.0, 0.5), at=2.0, torque=0.05) + sinusoidal_gust((0.2, 0, 0), 0.5)
    t = np.array([0.0, 1.0, 2.0, 3.25])
    d = wind.value(t)
    s = np.sin(2 * np.pi * 0.5 * t)
    np.testing.assert_allclose(d[0], 0.3 + 0.2 * s, rtol=0, atol=1e-15)
    np.testing.assert_allclose(d[1], -0.1 + 0.5 * (t >= 2.0), rtol=0, atol=1e-15)
    np.testing.assert_allclose(d[2], 0.05 * (t >= 2.0), rtol=0, atol=1e-15)
    assert Wind().is_still and not wind.is_still


def test_wind_block_outputs_the_disturbance_signals():
    block = constant_wind((0.3, -0.1)).block()
    assert block.output_labels == ["d_x", "d_y", "d_tau"] and block.ninputs == 0
    np.testing.assert_allclose(np.asarray(block.output(1.0, [], [])).ravel(), [0.3, -0.1, 0.0])


@pytest.mark.parametrize("bad, message", [
    (lambda: Gust(0.1, 0.0), "time constant must be positive"),
    (lambda: Gust(0.1, -1.0), "time constant must be positive"),
    (lambda: Gust(-0.1, 1.0), "intensity must be >= 0"),
    (lambda: constant_wind((1.0,)), "2 forces"),
    (lambda: constant_wind((1.0, math.nan)), "finite"),
    (lambda: sinusoidal_gust((1.0, 0.0), 0.0), "positive"),
    (lambda: step_gust((1, 0), at=1) + step_gust((1, 0), at=2), "different times"),
])
def test_bad_sources_are_refused_in_one_line(bad, message):
    with pytest.raises((ValueError, TypeError), match=message) as err:
        bad()
    assert "\n" not in str(err.value)


def test_gust_path_has_the_stationary_variance_and_correlation():
    """Exact discretization: the grid values are an AR(1) with a = exp(-h/T) and variance
    sigma^2, for any step h. Tolerance: the standard error of a sample variance of an AR(1)
    sequence, sd(s^2) = sigma^2 sqrt(2 (1 + a^2) / ((1 - a^2) n_total)), times 5 (and the
    lag-one correlation, whose sd is ~ sqrt((1 - a^2) / n_total) by Bartlett's formula)."""
    sigma, tc, h, n_steps, runs = 0.7, 1.5, 0.2, 2000, 200
    path = Gust((sigma, sigma, 0.0), tc).path(n_steps, h, np.random.default_rng(1), n_runs=runs)
    a = math.exp(-h / tc)
    values = path[:, 0, :]
    n_total = values.size
    sd_var = sigma**2 * math.sqrt(2 * (1 + a**2) / ((1 - a**2) * n_total))
    assert abs(values.var() - sigma**2) < 5 * sd_var
    lag1 = np.mean(values[1:] * values[:-1]) / values.var()
    assert abs(lag1 - a) < 5 * math.sqrt((1 - a**2) / n_total)  # Bartlett: var(r1) ~ (1 - a^2) / n
    assert np.all(path[:, 2, :] == 0.0)  # no torque intensity: no torque


def test_gust_path_is_reproducible_from_its_seed_and_the_large_step_limit_is_exact():
    gust = Gust(0.5, 0.1)
    one = gust.path(10, 0.05, np.random.default_rng(7))
    two = gust.path(10, 0.05, np.random.default_rng(7))
    assert np.array_equal(one, two)
    # a step of 40 correlation times: the samples are (numerically) independent N(0, sigma^2)
    wide = gust.path(20000, 4.0, np.random.default_rng(3))[:, 0, 0]
    assert abs(wide.std() - 0.5) < 5 * 0.5 / math.sqrt(2 * wide.size)


def test_a_gust_block_plays_its_path_held_between_grid_points():
    from pvtol_design.model.environment import gust_block

    gust = Gust((0.2, 0.1, 0.01), 0.5)
    block = gust_block(gust, 2.0, 0.1, np.random.default_rng(4))
    path = gust.path(20, 0.1, np.random.default_rng(4))[:, :, 0]
    assert block.output_labels == ["d_x", "d_y", "d_tau"] and block.ninputs == 0
    for t, k in ((0.0, 0), (0.05, 0), (0.1, 1), (1.99, 19), (2.0, 20), (5.0, 20)):
        np.testing.assert_array_equal(np.asarray(block.output(t, [], [])).ravel(), path[k])


def test_a_gust_block_drives_a_closed_loop_by_signal_names():
    """The source block joins `closed_loop` (disturbance=) with the open-air plant by the names
    d_x, d_y, d_tau, and python-control's own simulation of that loop is the loop integrated
    here grid interval by grid interval (the written-out model of `reference_model`, the gust
    value of each interval held, DOP853 at rtol 1e-12). python-control's RK45 at rtol 1e-9
    steps across the 40 jumps of the held gust; its global error is bounded by its few
    hundred steps times ~1e-9 of the unit-size states: bound 1e-6 (measured 3e-8). Holding
    the wrong grid value would move x by ~1e-3."""
    import control as ct
    import scipy.integrate
    from reference_model import rhs

    from pvtol_design.controllers.algorithms import make_controller
    from pvtol_design.model.environment import gust_block
    from pvtol_design.model.params import PVTOLParams
    from pvtol_design.model.plant import make_plant
    from pvtol_design.simulation.closed_loop import closed_loop

    plant = make_plant(disturbances=True)
    loop = closed_loop(plant, make_controller(1), disturbance=gust_block(Gust(0.3, 0.5), 2.0, 0.05, np.random.default_rng(0)))
    assert loop.input_labels == ["y_d"] and loop.output_labels[-3:] == ["d_x", "d_y", "d_tau"]
    t = np.linspace(0, 2, 41)
    x0 = [0, 0, 1, 0, 0, 0]
    gusty = ct.input_output_response(loop, t, 1.0, x0, solve_ivp_kwargs={"rtol": 1e-9, "atol": 1e-12, "max_step": 0.05})
    values = Gust(0.3, 0.5).path(40, 0.05, np.random.default_rng(0))[:, :, 0]
    controller, params = make_controller(1), PVTOLParams()
    x, ref = np.array(x0, dtype=float), [np.array(x0, dtype=float)]
    for k in range(40):
        def closed(tt, s, d=values[k]):
            f, tau = np.asarray(controller.output(tt, [], np.r_[s, 1.0]), dtype=float).ravel()
            return rhs(s, f, tau, d, 0.0, params)
        x = scipy.integrate.solve_ivp(closed, (k * 0.05, (k + 1) * 0.05), x, method="DOP853", rtol=1e-12, atol=1e-14).y[:, -1]
        ref.append(x)
    np.testing.assert_allclose(gusty.states[:6], np.array(ref).T, rtol=0, atol=1e-6)
    np.testing.assert_array_equal(gusty.outputs[-3:].T[:-1], values[:-1])
    assert np.abs(gusty.y[0]).max() > 0.05  # the hover at (0, 1) is disturbed by far more than the bound
