"""The thrust-vectoring actuator (issue 5): eqs 4-6 with limits, rate and lag, in the loop."""

from __future__ import annotations

import doctest
import math

import control as ct
import numpy as np
import pytest

from pvtol_design.controllers.algorithms import make_controller
from pvtol_design.model import actuator as actuator_module
from pvtol_design.model.actuator import (
    ACTUATOR_OUTPUTS,
    ActuatorSpec,
    actuator_spec,
    limited_command,
    make_actuator,
)
from pvtol_design.model.params import STATES, PVTOLParams
from pvtol_design.model.plant import make_plant
from pvtol_design.simulation.closed_loop import COMMAND_SIGNALS, closed_loop
from pvtol_design.simulation.simulate import simulate

ODD = PVTOLParams(mass=1.7, gravity=9.81, inertia=0.3, arm_length=0.45)
DEG = math.pi / 180


def _outputs(block, f_cmd, tau_cmd, x=()):
    return dict(zip(ACTUATOR_OUTPUTS, np.asarray(block.output(0.0, np.asarray(x, float), [f_cmd, tau_cmd])), strict=False))


# --- the block ----------------------------------------------------------------------------


def test_block_reads_the_commands_and_outputs_f_tau_F_gamma_and_flags():
    for spec in (ActuatorSpec(), ActuatorSpec(gimbal_rate=1.0), ActuatorSpec(servo_tau=0.05)):
        block = spec.block()
        assert block.input_labels == list(COMMAND_SIGNALS) == ["f_cmd", "tau_cmd"]
        assert block.output_labels == [
            "f", "tau", "F", "gamma", "F_cmd", "gamma_cmd", "F_saturated", "gamma_saturated", "rate_saturated",
        ]
        assert actuator_spec(block) == spec
    assert make_actuator().nstates == 0
    assert make_actuator(gimbal_rate=1.0).state_labels == ["gamma"]
    assert make_actuator(servo_tau=0.05, gimbal_rate=1.0).state_labels == ["F", "gamma"]


def test_without_limits_the_block_hands_the_commands_through_bit_for_bit():
    """Limits off: f, tau out are f_cmd, tau_cmd exactly; F, gamma are eqs 4-6 of them."""
    rng = np.random.default_rng(5)
    block = make_actuator(params=ODD)
    for f_cmd, tau_cmd in rng.normal(size=(200, 2)) * 10.0 ** rng.uniform(-4, 3, size=(200, 1)):
        out = _outputs(block, f_cmd, tau_cmd)
        assert out["f"] == f_cmd and out["tau"] == tau_cmd
        f_t = tau_cmd / ODD.arm_length  # eq 4
        assert out["F"] == pytest.approx(math.sqrt(f_cmd**2 + f_t**2), rel=1e-15)  # F = sqrt(f^2 + f_T^2)
        assert out["gamma"] == pytest.approx(math.atan2(f_t, f_cmd), rel=1e-15, abs=1e-300)  # tan gamma = f_T / f
        assert out["F_saturated"] == out["gamma_saturated"] == out["rate_saturated"] == 0.0


def _nearest_in_sector(f, f_t, thrust_max, gimbal_max):
    """Brute force: the point of {F cos g, F sin g : 0 <= F <= F_max, |g| <= g_max} nearest (f, f_t)."""
    g = np.linspace(-gimbal_max, gimbal_max, 2001)[:, None]
    r = np.linspace(0.0, thrust_max, 2001)[None, :]
    d2 = (r * np.cos(g) - f) ** 2 + (r * np.sin(g) - f_t) ** 2
    i, j = np.unravel_index(np.argmin(d2), d2.shape)
    return r[0, j] * np.cos(g[i, 0]), r[0, j] * np.sin(g[i, 0])


def test_limited_command_is_the_achievable_thrust_vector_nearest_the_command():
    """The static map projects the commanded (f, f_T) onto the sector 0 <= F <= F_max, |gamma| <= gamma_max."""
    spec = ActuatorSpec(thrust_max=2.0, gimbal_max=15 * DEG)
    rng = np.random.default_rng(1)
    commands = np.vstack([rng.uniform(-3, 3, size=(40, 2)), [[-1.0, 0.0], [1.0, 1.0], [3.0, 0.1], [0.5, -0.05]]])
    for f, f_t in commands:
        thrust, gamma = limited_command(f, f_t * ODD.arm_length, spec=spec, params=ODD)
        got = (float(thrust * np.cos(gamma)), float(thrust * np.sin(gamma)))
        want = _nearest_in_sector(f, f_t, 2.0, 15 * DEG)
        assert got == pytest.approx(want, abs=2e-3), (f, f_t)


def test_static_block_hands_the_plant_the_nearest_achievable_force_and_torque():
    """With l != 1: saturated, the plant gets f = F cos gamma and tau = l F sin gamma of the
    sector's nearest point (found by brute force on a 2001 x 2001 grid: 2e-3 of accuracy);
    inside the sector, the command itself."""
    spec = ActuatorSpec(thrust_max=2.0, gimbal_max=15 * DEG)
    block = spec.block(ODD)
    rng = np.random.default_rng(7)
    saturated = 0
    for f, f_t in np.vstack([rng.uniform(-3, 3, size=(30, 2)), [[1.0, 0.1], [1.5, -0.3]]]):
        out = _outputs(block, f, f_t * ODD.arm_length)
        want = _nearest_in_sector(f, f_t, 2.0, 15 * DEG)
        assert (out["f"], out["tau"] / ODD.arm_length) == pytest.approx(want, abs=2e-3), (f, f_t)
        inside = math.hypot(f, f_t) <= 2.0 and f > 0 and abs(math.atan2(f_t, f)) <= 15 * DEG
        if inside:
            assert (out["f"], out["tau"]) == (f, f_t * ODD.arm_length)
        saturated += not inside
    assert saturated >= 20  # most of these commands are outside the sector


def test_flags_say_which_limit_holds():
    block = make_actuator(thrust_max=2.0, gimbal_max=10, degrees=True)
    inside = _outputs(block, 1.0, 0.1)  # F = 1.005, gamma = 5.7 deg
    assert (inside["F_saturated"], inside["gamma_saturated"]) == (0.0, 0.0)
    assert (inside["f"], inside["tau"]) == (1.0, 0.1)
    wide = _outputs(block, 1.0, 0.5)  # gamma_cmd = atan(0.5) = 26.6 deg
    assert (wide["F_saturated"], wide["gamma_saturated"]) == (0.0, 1.0)
    assert wide["gamma"] == 10 * DEG
    assert wide["F"] == pytest.approx(math.hypot(1.0, 0.5) * math.cos(math.atan(0.5) - 10 * DEG), rel=1e-14)
    strong = _outputs(block, 3.0, 0.0)
    assert (strong["F_saturated"], strong["gamma_saturated"], strong["F"], strong["f"]) == (1.0, 0.0, 2.0, 2.0)
    down = _outputs(block, -1.0, 0.0)  # reverse thrust asked: the sector's nearest point is F = 0
    assert (down["F_saturated"], down["gamma_saturated"], down["F"], down["f"], down["tau"]) == (1.0, 1.0, 0.0, 0.0, 0.0)
    assert down["gamma_cmd"] == pytest.approx(math.pi)


def _drive(block, f_cmd, tau_cmd, t, x0):
    """Response of a lone actuator block to constant commands (python-control, tight tolerances)."""
    u = np.tile(np.array([[f_cmd], [tau_cmd]]), (1, t.size))
    return ct.input_output_response(block, t, u, x0, solve_ivp_kwargs={"rtol": 1e-11, "atol": 1e-13, "max_step": 1e-3})


def test_servo_lag_is_first_order_on_F_and_gamma():
    """F' = (F_cmd - F) / T and gamma' = (gamma_cmd - gamma) / T: F(t) = F_c (1 - exp(-t / T)) from rest."""
    block = make_actuator(servo_tau=0.05)
    t = np.linspace(0, 0.3, 61)
    f_cmd, tau_cmd = 2.0, 0.4
    resp = _drive(block, f_cmd, tau_cmd, t, [0.0, 0.0])
    thrust_c, gamma_c = math.hypot(f_cmd, tau_cmd), math.atan2(tau_cmd, f_cmd)
    decay = np.exp(-t / 0.05)
    np.testing.assert_allclose(resp.outputs[2], thrust_c * (1 - decay), atol=1e-8)
    np.testing.assert_allclose(resp.outputs[3], gamma_c * (1 - decay), atol=1e-8)


def test_rate_limited_servo_slews_at_the_rate_then_settles_exponentially():
    """gamma' = clip((gamma_c - gamma) / T, -rate, rate): from 0 to 10 deg at 30 deg/s with T = 50 ms.

    The slew ends where (gamma_c - gamma) / T = rate, i.e. 1.5 deg short of the command at
    t1 = 8.5 / 30 s; then gamma = gamma_c - 1.5 deg exp(-(t - t1) / T).
    """
    block = make_actuator(gimbal_rate=30, servo_tau=0.05, degrees=True)
    t = np.linspace(0, 0.6, 121)
    gamma_c = 10 * DEG
    resp = _drive(block, math.cos(gamma_c), math.sin(gamma_c), t, [1.0, 0.0])
    t1 = 8.5 / 30
    want = np.where(t <= t1, 30 * DEG * t, gamma_c - 1.5 * DEG * np.exp(-(t - t1) / 0.05))
    np.testing.assert_allclose(resp.outputs[3], want, atol=1e-7)
    rate_flag = resp.outputs[ACTUATOR_OUTPUTS.index("rate_saturated")]
    assert np.all(rate_flag[(t > 0.01) & (t < t1 - 0.01)] == 1.0) and np.all(rate_flag[t > t1 + 0.01] == 0.0)


@pytest.mark.parametrize("direction", [1.0, -1.0])
def test_rate_limit_without_lag_tracks_at_the_rate_and_then_holds_the_command(direction):
    """From rest at -6 deg * direction to +6 deg * direction at 30 deg/s: 0.4 s of slew, either way."""
    block = make_actuator(gimbal_rate=30, degrees=True)  # tracking loop of RATE_LIMIT_TAU = 1 ms
    t = np.linspace(0, 0.6, 121)
    gamma_c, start = 6 * DEG * direction, -6 * DEG * direction
    resp = _drive(block, math.cos(gamma_c), math.sin(gamma_c), t, [start])
    gamma = resp.outputs[3]
    slewing = t <= 0.39  # 12 deg at 30 deg/s, less the tracking loop's last 1 ms
    np.testing.assert_allclose(gamma[slewing], start + direction * 30 * DEG * t[slewing], atol=1e-9)
    np.testing.assert_allclose(gamma[t >= 0.45], gamma_c, atol=1e-9)
    np.testing.assert_allclose(resp.outputs[2], 1.0, rtol=1e-14)  # F follows its command at once


# --- bad input ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "kwargs, error, message",
    [
        ({"thrust_max": -1.0}, ValueError, "thrust_max must be a finite number > 0"),
        ({"thrust_max": 0.0}, ValueError, "thrust_max must be a finite number > 0"),
        ({"thrust_max": math.inf}, ValueError, "thrust_max must be a finite number > 0"),
        ({"gimbal_max": math.nan}, ValueError, "gimbal_max must be a finite number > 0"),
        ({"gimbal_max": math.pi / 2}, ValueError, "gimbal_max must be below 90 degrees"),
        ({"gimbal_max": 2.0}, ValueError, "gimbal_max must be below 90 degrees"),
        ({"gimbal_max": 90.0, "degrees": True}, ValueError, "gimbal limit must be below 90 degrees"),
        ({"gimbal_max": -5.0, "degrees": True}, ValueError, "gimbal limit must be a finite number > 0"),
        ({"gimbal_rate": -1.0}, ValueError, "gimbal_rate must be a finite number > 0"),
        ({"servo_tau": 0.0}, ValueError, "servo_tau must be a finite number > 0"),
        ({"servo_tau": "0.05"}, TypeError, "servo_tau must be a real number"),
        ({"gimbal_max": True}, TypeError, "gimbal_max must be a real number"),
        ({"degrees": 1}, TypeError, "degrees must be True or False"),
        ({"params": "paper"}, TypeError, "params must be a PVTOLParams"),
        ({"name": ""}, TypeError, "name must be a non-empty string"),
    ],
)
def test_bad_actuator_options_are_one_line_errors(kwargs, error, message):
    with pytest.raises(error, match=message) as info:
        make_actuator(**kwargs)
    assert "\n" not in str(info.value)


def test_simulate_rejects_an_actuator_of_the_wrong_type():
    with pytest.raises(TypeError, match="actuator must be an ActuatorSpec or a control.InputOutputSystem"):
        simulate(algorithm=1, t_final=1.0, actuator="gimbal")


# --- in the loop ----------------------------------------------------------------------------


@pytest.mark.parametrize(
    "algorithm, accelerator", [(1, "numba"), (1, "numpy"), (2, "numpy"), (3, "numpy"), ("lqr", "numpy")]
)
def test_with_limits_off_the_loop_integrates_exactly_like_the_unlimited_loop(algorithm, accelerator):
    """Issue 5 'done when': no limits -> the same states, f, tau, F, gamma, bit for bit."""
    options = {"t_final": 20.0, "accelerator": accelerator}
    plain = simulate(algorithm=algorithm, **options)
    ideal = simulate(algorithm=algorithm, actuator=ActuatorSpec(), **options)
    assert ideal.status == plain.status == "ok"
    assert np.array_equal(ideal.t, plain.t)
    assert np.array_equal(ideal.outputs, plain.outputs)  # x .. thetadot, f, tau, F, gamma
    assert np.array_equal(ideal.states, plain.states)
    assert np.array_equal(ideal.signal("f_cmd"), plain.signal("f"))


def test_with_limits_off_the_python_control_backend_is_exact_too():
    plain = simulate(algorithm=3, t_final=2.0, backend="python-control")
    ideal = simulate(algorithm=3, t_final=2.0, backend="python-control", actuator=make_actuator())
    assert np.array_equal(ideal.outputs, plain.outputs)


SPECS = {
    "static": ActuatorSpec.from_degrees(gimbal_max_deg=15, thrust_max=2.0),
    "rate": ActuatorSpec.from_degrees(gimbal_max_deg=15, thrust_max=2.0, gimbal_rate_deg=40),
    "lag": ActuatorSpec.from_degrees(gimbal_max_deg=15, thrust_max=2.0, gimbal_rate_deg=40, servo_tau=0.05),
}


#: (algorithm, actuator) pairs run on their paper scenarios (20 s); each pair is one numba compile.
LIMITED = [(1, "static"), (1, "rate"), (1, "lag"), (3, "static"), ("lqr", "lag")]


@pytest.fixture(scope="module")
def limited_runs():
    return {(a, kind): simulate(algorithm=a, t_final=20.0, actuator=SPECS[kind]) for a, kind in LIMITED}


@pytest.mark.parametrize("algorithm, kind", LIMITED)
def test_with_limits_on_the_plant_never_sees_F_or_gamma_outside_them(limited_runs, algorithm, kind):
    """Issue 5 'done when': 0 <= F <= F_max and |gamma| <= gamma_max over the whole run."""
    resp = limited_runs[(algorithm, kind)]
    spec = SPECS[kind]
    # the actuator's own applied values: inside the limits exactly
    thrust, gamma = resp.signal("actuator.F"), resp.signal("actuator.gamma")
    assert np.all((thrust >= 0) & (thrust <= spec.thrust_max))
    assert np.max(np.abs(gamma)) <= spec.gimbal_max
    # what the plant receives, turned back into F, gamma by eqs 4-6 here: inside to rounding
    f, tau = resp.signal("f"), resp.signal("tau")
    f_t = tau / PVTOLParams().arm_length
    assert np.max(np.hypot(f, f_t)) <= spec.thrust_max * (1 + 1e-14)
    assert np.max(np.abs(np.arctan2(f_t, f))) <= spec.gimbal_max * (1 + 1e-14)
    assert np.min(f) >= 0.0  # |gamma| < 90 deg: no reverse thrust
    # the response's F, gamma (recomputed by simulate from f, tau) agree
    assert np.max(np.abs(resp.signal("gamma"))) <= spec.gimbal_max * (1 + 1e-14)
    # ... and the limits were really reached in this run (the test is not vacuous)
    assert np.max(resp.signal("gamma_saturated")) == 1.0
    assert np.max(np.abs(resp.signal("gamma_cmd"))) > spec.gimbal_max


@pytest.mark.parametrize("algorithm, kind", [(1, "rate"), (1, "lag"), ("lqr", "lag")])
def test_the_gimbal_never_moves_faster_than_its_rate_limit(limited_runs, algorithm, kind):
    """Finite differences of the applied gimbal angle stay within the rate (and reach it)."""
    resp = limited_runs[(algorithm, kind)]
    rate = SPECS[kind].gimbal_rate
    slope = np.diff(resp.signal("actuator.gamma")) / np.diff(resp.t)
    assert np.max(np.abs(slope)) <= rate * (1 + 1e-6)
    assert np.max(np.abs(slope)) >= 0.99 * rate  # it slews at the rate somewhere
    assert np.max(resp.signal("rate_saturated")) == 1.0


def test_a_dynamic_actuator_starts_at_rest_on_the_limited_command_of_t0(limited_runs):
    resp = limited_runs[(1, "lag")]
    ctrl = make_controller(1)
    x0 = resp.scenario.x0
    f_cmd, tau_cmd = ctrl.output(0.0, [], list(x0) + [resp.y_d])
    thrust, gamma = limited_command(f_cmd, tau_cmd, spec=SPECS["lag"])
    labels = list(resp.state_labels)
    assert resp.states[labels.index("actuator_F"), 0] == thrust
    assert resp.states[labels.index("actuator_gamma"), 0] == gamma
    assert gamma == -15 * DEG  # Algorithm 1 asks for -55 deg at t = 0 (sec 2.1.1 scenario)


@pytest.mark.parametrize("kind", ["static", "lag"])
def test_fast_and_python_control_backends_agree_with_the_actuator_in_the_loop(kind):
    options = {"t_final": 1.0, "rtol": 1e-11, "atol": 1e-13, "actuator": SPECS[kind]}
    fast = simulate(algorithm=1, **options)
    reference = simulate(algorithm=1, backend="python-control", **options)
    assert fast.status == reference.status == "ok"
    assert np.max(np.abs(fast.states - reference.states)) < 1e-7
    assert np.max(fast.signal("gamma_saturated")) == 1.0


def test_the_numpy_accelerator_agrees_with_numba_with_a_rate_limited_gimbal():
    options = {"t_final": 3.0, "actuator": SPECS["rate"]}
    numba = simulate(algorithm=1, **options)
    numpy = simulate(algorithm=1, accelerator="numpy", **options)
    assert np.max(np.abs(numba.states - numpy.states)) < 1e-7


def test_a_coast_at_zero_thrust_does_not_let_the_solver_leap_over_its_end():
    """Algorithm 3, paper scenario, gimbal 66 deg: f_cmd < 0 at t ~ 1.3-12 s gives F = 0, free fall.

    RK45 integrates free fall exactly (error estimate 0), so without a step cap its steps
    grow tenfold per step; one of them once jumped from t ~ 11 to t = 96 over the end of the
    coast. With simulate's cap (1 s with a limiting actuator) the run matches one with a
    ten times smaller cap.
    """
    spec = ActuatorSpec.from_degrees(gimbal_max_deg=66)
    capped = simulate(algorithm=3, t_final=100.0, actuator=spec)
    finer = simulate(algorithm=3, t_final=100.0, actuator=spec, max_step=0.1)
    assert capped.status == finer.status == "ok"
    coast = capped.signal("F") == 0.0
    assert coast[int(2 / 0.01)] and not coast[int(15 / 0.01)]
    assert np.max(np.abs(capped.states - finer.states)) < 1e-5
    assert abs(capped.final_state()["y"] - 20.0) < 1e-3


def test_step_cap_keeps_the_zero_thrust_coast_from_leaping_ahead():
    """Algorithm 3, paper scenario, 66 degree gimbal limit: its climb is braked by a coast at
    F = 0 (free fall, which RK45 integrates exactly, so uncapped steps grow tenfold each
    time). Without the 1 s cap the compiled run once leapt from t ~ 11 s to 96 s and ended
    'singular', while 65 and 67 degrees converged. With the cap every limit converges, and
    the two back ends agree."""
    spec = ActuatorSpec.from_degrees(gimbal_max_deg=66)
    fast_run = simulate(algorithm=3, actuator=spec, dt=1.0)
    assert fast_run.status == "ok"
    final = fast_run.final_state()
    assert abs(final["x"]) < 1e-3 and abs(final["y"] - 20) < 1e-6
    reference = simulate(algorithm=3, actuator=spec, dt=1.0, t_final=200, backend="python-control")
    short = simulate(algorithm=3, actuator=spec, dt=1.0, t_final=200)
    np.testing.assert_allclose(short.states, reference.states, atol=1e-6)


def test_actuator_signals_are_in_the_response_by_name(limited_runs):
    resp = limited_runs[(1, "static")]
    for name in ("f_cmd", "tau_cmd", "F_cmd", "gamma_cmd", "F_saturated", "gamma_saturated", "rate_saturated"):
        assert resp.signal(name).shape == resp.t.shape
    assert resp.actuator == SPECS["static"]
    with pytest.raises(ValueError, match="unknown signal 'q'"):
        resp.signal("q")


def test_closed_loop_with_actuator_exposes_its_states_after_the_plants():
    loop = closed_loop(make_plant(), make_controller(1), actuator=make_actuator(servo_tau=0.1))
    assert loop.state_labels == [f"pvtol_{s}" for s in STATES] + ["actuator_F", "actuator_gamma"]


def test_docstring_examples_run():
    for module in (actuator_module,):
        failures, tried = doctest.testmod(module, optionflags=doctest.NORMALIZE_WHITESPACE)
        assert tried > 0 and failures == 0
