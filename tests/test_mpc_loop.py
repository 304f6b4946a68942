"""The MPC as a controller of the toolkit (issue 18 item 4): sampled at its Ts by `simulate`
on both back ends, against a plain loop written here from the equations."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from pvtol_design.controllers.algorithms import make_controller
from pvtol_design.controllers.mpc import LinearMPC, MPCLimits, mpc_design
from pvtol_design.model import generated, numeric
from pvtol_design.model.params import PVTOLParams
from pvtol_design.simulation.simulate import simulate

LIMITS = MPCLimits(thrust_max=1.5, gimbal_max=math.radians(10), thrust_rate=3.0, theta_max=0.3)


def plain_loop(limits, x0, y_d, t_final, ts=0.05, horizon=20):
    """Sample, solve, hold: the MPC's command from the state at t_k (the previous command as
    its last move), held over [t_k, t_k + Ts) on the plant's right-hand side by DOP853."""
    mpc = LinearMPC(mpc_design(sample_time=ts, horizon=horizon, limits=limits))
    p = numeric.open_air_param_vector(PVTOLParams(), 0.0)
    x, previous, states, commands = np.array(x0, dtype=float), None, [], []
    for _ in range(int(round(t_final / ts))):
        u = mpc.command(x, y_d, previous)
        states.append(x)
        commands.append(u)
        previous = u
        x = solve_ivp(lambda t, s, u=u: np.asarray(generated.open_air_rhs(t, s, (u[0], u[1], 0.0, 0.0, 0.0), p), dtype=float),
                      (0.0, ts), x, method="DOP853", rtol=1e-12, atol=1e-13).y[:, -1]
    states.append(x)
    return np.array(states), np.array(commands)


@pytest.mark.parametrize("backend", ["fast", "python-control"])
def test_simulate_samples_the_mpc_at_its_period_as_a_plain_loop_does(backend):
    """Algorithm 1's scenario (the MPC's default) for 6 s with the limits active: the samples
    of `simulate` (RK45 at rtol 1e-9 between samples) equal the plain loop's (DOP853 at
    1e-12); the loop is stable, so the integrator's 1e-9 errors stay O(1e-8)."""
    controller = make_controller("mpc", mpc=dict(limits=LIMITS))
    response = simulate(controller, t_final=6.0, dt=0.05, backend=backend)
    assert response.status == "ok" and response.algorithm == "mpc"
    states, commands = plain_loop(LIMITS, response.states[:, 0], 1.0, 6.0)
    np.testing.assert_allclose(response.states.T, states, rtol=0, atol=1e-7)
    # the command held over [t_k, t_k+1) is the plain loop's: the response shows at t_k the
    # command held up to t_k (the sampled-data convention of `simulate`), so its sample k+1
    # is command k, and its sample 0 the first command
    f_tau = np.vstack([response.signal("f"), response.signal("tau")]).T
    np.testing.assert_allclose(f_tau[1:], commands, rtol=0, atol=1e-6)
    np.testing.assert_allclose(f_tau[0], commands[0], rtol=0, atol=1e-6)
    assert np.ptp(commands[:, 0]) > 0.1  # the limits shaped the run: it is not a hover


def test_the_commands_on_the_nonlinear_plant_respect_the_limits():
    """On Algorithm 3's climb (y_d = 20) the thrust the plant receives stays within F <= 1.5 N
    and |gamma| <= 10 deg to 1e-9, and the vehicle converges (F and gamma of the response are
    eqs 4-6 of what the plant received)."""
    controller = make_controller("mpc", mpc=dict(limits=LIMITS))
    response = simulate(controller, scenario="paper-alg3", t_final=60.0)
    assert response.status == "ok"
    thrust, gamma = response.signal("F"), response.signal("gamma")
    f, t = response.signal("f"), response.signal("tau") / PVTOLParams().arm_length
    assert thrust.max() <= 1.5 * (1 + 1e-9) and thrust.max() > 1.49
    # the cone |tau / l| <= f tan(gamma_max), which also holds where the MPC cuts the thrust
    # to zero (there gamma = atan2 of rounding noise, any angle: measured 90 deg at F = 0)
    assert np.max(np.abs(t) - f * math.tan(math.radians(10))) <= 1e-9 * 1.5
    on = thrust > 1e-6
    assert np.abs(gamma[on]).max() <= math.radians(10) * (1 + 1e-9) and np.abs(gamma[on]).max() > math.radians(9.9)
    assert abs(response.signal("y")[-1] - 20.0) < 1e-3 and abs(response.signal("x")[-1]) < 1e-3


def test_an_mpc_is_sampled_at_the_period_it_was_designed_for():
    controller = make_controller("mpc", mpc=dict(sample_time=0.1))
    with pytest.raises(ValueError, match="differs from the MPC's Ts = 0.1 s"):
        simulate(controller, sample_time=0.05, t_final=1.0)
    assert simulate(controller, t_final=1.0, dt=0.1).status == "ok"
    with pytest.raises(ValueError, match="conflicts with the controller"):
        simulate(controller, algorithm="nmpc", t_final=1.0)


def test_a_second_run_of_the_same_block_starts_afresh():
    """The block keeps the last command for the rate limit; a run that starts at t = 0 again
    must not inherit the previous run's last move: two runs give the same answer."""
    controller = make_controller("mpc", mpc=dict(limits=LIMITS))
    first = simulate(controller, t_final=3.0, dt=0.05)
    second = simulate(controller, t_final=3.0, dt=0.05)
    np.testing.assert_array_equal(first.states, second.states)


def test_with_the_actuator_in_the_loop_it_never_has_to_clip_an_mpc_command():
    """Item 5: the same limits in the actuator block and in the MPC: the actuator's saturation
    flags stay 0 over the climb (its strict tests see commands 1e-9 inside the limits), and
    the commands F_cmd, gamma_cmd come within 1e-8 of the limits (they are active)."""
    from pvtol_design.model.actuator import ActuatorSpec

    controller = make_controller("mpc", mpc=dict(limits=LIMITS))
    spec = ActuatorSpec.from_degrees(thrust_max=1.5, gimbal_max_deg=10)
    response = simulate(controller, scenario="paper-alg3", t_final=30.0, actuator=spec)
    extra = response.extra_outputs
    assert response.status == "ok"
    assert not np.any(extra["F_saturated"]) and not np.any(extra["gamma_saturated"])
    assert 1.5 * (1 - 1e-8) < extra["F_cmd"].max() <= 1.5
    assert math.radians(10) * (1 - 1e-8) < np.abs(extra["gamma_cmd"]).max() <= math.radians(10)
