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
