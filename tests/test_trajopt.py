"""Trajectory optimization between hovers (issue 18 items 3 and 5)."""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("casadi")

from pvtol_design.controllers.trajopt import (  # noqa: E402
    TransferLimits,
    fastest_flat_plan,
    flat_limit_excess,
    optimize_transfer,
)
from pvtol_design.model.params import PVTOLParams  # noqa: E402

LIMITS = TransferLimits(thrust_max=1.5, gimbal_max=math.radians(10), thrust_rate=2.0, gimbal_rate=math.radians(30))


@pytest.fixture(scope="module")
def fastest():
    return optimize_transfer((0.0, 1.0), (5.0, 3.0), limits=LIMITS)


def test_the_minimum_time_transfer_meets_every_limit_exactly(fastest):
    """F and gamma are linear between nodes: their node values and the rates bound them
    everywhere; every limit holds to IPOPT's 1e-9 and the binding ones are reached."""
    assert fastest.success, fastest.status
    ratios = LIMITS.excess(fastest.time, fastest.thrust, fastest.gamma)
    assert max(ratios.values()) <= 1 + 1e-8
    assert ratios["thrust_max"] > 1 - 1e-6 and ratios["gimbal_max"] > 1 - 1e-6  # bang-bang: at its limits
    assert fastest.thrust.min() >= -1e-9
    # the plan flown on the model by DOP853 (rtol 1e-10) ends within the RK4 discretization
    # error of the end hover (O(h^4) with h = T / 120: ~1e-6 m)
    assert fastest.end_error < 1e-4


def test_the_optimum_is_not_slower_than_the_fastest_flat_plan_that_respects_the_limits(fastest):
    """Item 5: bisection over the flat planner's durations (smoothstep plans; each checked on
    a dense grid) gives the quickest limit-respecting flat plan: the optimizer beats it."""
    flat = fastest_flat_plan((0.0, 1.0), (5.0, 3.0), limits=LIMITS)
    assert all(v <= 1.0 for v in flat_limit_excess((0.0, 1.0), (5.0, 3.0), flat, limits=LIMITS).values())
    assert any(v > 1.0 for v in flat_limit_excess((0.0, 1.0), (5.0, 3.0), flat * 0.99, limits=LIMITS).values())
    assert fastest.duration <= flat
    assert fastest.duration < 0.9 * flat  # measured 9.44 s against 12.18 s


def test_the_flat_plan_breaks_the_limits_by_the_amounts_reported():
    """`flat_limit_excess` against the smoothstep's closed form: with n_basis = 10 the flat
    outputs follow p(s) = 126 s^5 - 420 s^6 + 540 s^7 - 315 s^8 + 70 s^9, s = t / T; for a
    purely vertical climb theta stays 0 while ybar'' > -g (slow enough not to flip over to
    brake), so F = m (g + ybar'') and gamma = 0."""
    duration, rise = 6.0, 3.0
    excess = flat_limit_excess((0.0, 1.0), (0.0, 1.0 + rise), duration, limits=TransferLimits(thrust_max=1.5))
    s = np.linspace(0.0, 1.0, 200001)
    second = (126 * 20 * s**3 - 420 * 30 * s**4 + 540 * 42 * s**5 - 315 * 56 * s**6 + 70 * 72 * s**7)
    assert rise / duration**2 * second.min() > -1.0  # never brakes harder than gravity
    peak_thrust = 1.0 + rise / duration**2 * second.max()  # m = g = 1
    assert excess["thrust_max"] == pytest.approx(peak_thrust / 1.5, rel=1e-5)


def test_the_minimum_effort_transfer_costs_less_than_the_flat_plan_of_the_same_duration():
    """At T = 20 s the flat plan respects the limits, so it is a candidate: the optimizer's
    effort (the same integral, trapezoid on its nodes) is no larger than the flat plan's
    (computed here on a dense grid)."""
    from pvtol_design.model.flat import plan_point_to_point

    duration = 20.0
    assert all(v <= 1.0 for v in flat_limit_excess((0.0, 1.0), (5.0, 3.0), duration, limits=LIMITS).values())
    best = optimize_transfer((0.0, 1.0), (5.0, 3.0), limits=LIMITS, mode="min-effort", duration=duration, intervals=80)
    assert best.success and best.duration == duration
    plan = plan_point_to_point((0.0, 1.0), (5.0, 3.0), duration)
    t = np.linspace(0.0, duration, 20001)
    _, u = plan.eval(t)
    thrust, gamma = np.hypot(u[0], u[1]), np.arctan2(u[1], u[0])
    flat_effort = np.trapezoid((thrust - 1.0) ** 2 + gamma**2, t)
    assert best.effort <= flat_effort
    assert max(LIMITS.excess(best.time, best.thrust, best.gamma).values()) <= 1 + 1e-8


@pytest.mark.parametrize("kwargs, error, message", [
    (dict(limits=TransferLimits(thrust_max=1.0)), ValueError, "cannot hold the vehicle"),
    (dict(limits=TransferLimits(gimbal_max=0.1)), ValueError, "needs a thrust limit"),
    (dict(start=(0.0, "a")), TypeError, "start must be a pair of numbers"),
    (dict(end=(math.nan, 1.0)), ValueError, "end must be finite"),
    (dict(mode="fast"), ValueError, "mode must be"),
    (dict(intervals=2, limits=LIMITS), ValueError, "intervals must be an integer >= 4"),
    (dict(duration=-1.0, limits=LIMITS), ValueError, "duration must be a finite number > 0"),
    (dict(params=PVTOLParams(), limits="1.5"), TypeError, "limits must be a TransferLimits"),
])
def test_bad_transfers_are_refused(kwargs, error, message):
    with pytest.raises(error, match=message):
        optimize_transfer(**kwargs)


def test_the_flat_excess_of_a_vehicle_with_another_arm_uses_its_gimbal_angle():
    """gamma = atan2(tau / l, f) (eqs 4-6) with l = 0.5: the excess over a gimbal limit equals
    the planner's own dense F and gamma (`Trajectory.thrust`, `.gamma`, computed by the flat
    module's map) to the grids' resolution (1001 against 2001 points: 1e-3 relative)."""
    from pvtol_design.model.flat import plan_point_to_point

    params = PVTOLParams(mass=2.0, gravity=9.81, inertia=0.3, arm_length=0.5)
    limits = TransferLimits(thrust_max=30.0, gimbal_max=math.radians(1))
    excess = flat_limit_excess((0.0, 1.0), (4.0, 2.0), 6.0, params=params, limits=limits)
    plan = plan_point_to_point((0.0, 1.0), (4.0, 2.0), 6.0, params=params)
    assert excess["gimbal_max"] == pytest.approx(np.abs(plan.gamma).max() / math.radians(1), rel=1e-3)
    assert excess["thrust_max"] == pytest.approx(plan.thrust.max() / 30.0, rel=1e-3)
    assert excess["gimbal_max"] > 0.1  # a real tilt to compare, not zero against zero
