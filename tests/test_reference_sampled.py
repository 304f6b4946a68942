"""Sampled-data runs against references written here from the equations (issue 17, item 1).

Nothing below calls the package's plant, fused loop, schedule (`fast.run_sampled`) or
controller kernels for the reference side: the plant is eqs 1-3 with m, l and I written
out (`plant_rhs`), the laws are the paper's (Algorithm 1: eqs 16, 17, 23; Algorithm 3:
eqs 42, 43), the zero-order hold and the delay buffer are a plain loop (`reference_run`),
and the plant is integrated between switching instants by scipy's DOP853 at rtol 1e-12.
Only the controller's numbers (its gains) are read from the package.

References:

1. `reference_run`: the nonlinear sampled-data loop, against `simulate(sample_time=...,
   delay=...)` on the numba, numpy and python-control back ends.
2. The exact discrete-time linear loop: the ZOH discretization of a hover linearization
   assembled here (`scipy.linalg.expm` of block matrices), a fractional delay included,
   iterated; the nonlinear loop at the samples must agree to second order in the
   amplitude (the error ratio is 4 when the amplitude halves).
3. A delay of exactly one period: the held command on [t_k, t_k+1) is the law at x(t_(k-1)).
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np
import pytest
from reference_equations import algorithm1, algorithm1_gain, algorithm3, gains_of, hover_model, plant_rhs
from scipy.integrate import solve_ivp
from scipy.linalg import expm

from pvtol_design.model.actuator import ActuatorSpec
from pvtol_design.model.params import PVTOLParams
from pvtol_design.simulation.simulate import simulate

PHYSICAL = PVTOLParams(mass=2.0, gravity=9.81, inertia=0.5, arm_length=0.3)
PAPER = PVTOLParams()
REF_RTOL, REF_ATOL = 1e-12, 1e-14  # the reference's DOP853
RUN_RTOL, RUN_ATOL = 1e-11, 1e-13  # the back ends' RK45 under test


# ---------------------------------------------------------------------------------------
# the sampled-data loop, written out


def reference_run(law, rhs, z0, y_d, t_out, ts, delay, method="DOP853", rtol=REF_RTOL, atol=REF_ATOL):
    """States at `t_out` and the applied command there, of a plain sampled-data loop.

    Every ts (from 0) the law is evaluated on the plant state z[:6]; its command enters a
    FIFO buffer and is applied from delay later. Before the first one arrives, the command
    of x(0) applies (as `simulate` documents). Between switching instants solve_ivp
    (`method`) integrates ``rhs(z, command)`` with the command constant. A delay that is a
    whole number n of periods arrives exactly on the sample n periods later (computed with
    integers, so no sliver of a segment).
    """
    t_final = float(t_out[-1])
    n_samples = int(math.floor(t_final / ts + 1e-9))
    periods = delay / ts
    whole = abs(periods - round(periods)) <= 1e-9
    events = []  # (time, order, sample index): order 0 = arrival, 1 = sample
    for k in range(n_samples + 1):
        events.append((k * ts, 1, k))
        if delay > 0:
            arrive = (k + round(periods)) * ts if whole else k * ts + delay
            events.append((arrive, 0, k))
    events = sorted(e for e in events if e[0] < t_final)
    z = np.array(z0, dtype=float)
    applied = law(z[:6], y_d)  # before the first arrival
    buffer: deque = deque()
    states = np.full((t_out.size, z.size), np.nan)
    commands = np.full((t_out.size, 2), np.nan)
    states[0], commands[0] = z, applied
    t = 0.0
    for time, order, _ in events + [(t_final, 2, -1)]:
        if time > t:
            inside = (t_out > t) & (t_out <= time)
            sol = solve_ivp(lambda _, w, u=applied: rhs(w, u), (t, time), z, method=method, rtol=rtol, atol=atol,
                            dense_output=True)
            assert sol.success, sol.message
            if inside.any():
                states[inside] = sol.sol(t_out[inside]).T
                commands[inside] = applied
            z, t = sol.y[:, -1], time
        if order == 0:
            applied = buffer.popleft()
        elif order == 1:
            command = law(z[:6], y_d)
            if delay == 0:
                applied = command
            else:
                buffer.append(command)
    return states, commands


def plain_plant(params):
    return lambda z, u: plant_rhs(z, u[0], u[1], params)


CASES = {
    # name: (algorithm, law factory, params, x0, y_d, t_final, Ts, delay)
    "alg1-paper-fractional-delay": (1, lambda: algorithm1(gains_of(PAPER), PAPER), PAPER,
                                    (0.1, 0.2, 0.1, 0.2, 0.1, 0.12), 1.0, 8.0, 0.05, 0.03),
    "alg1-physical-no-delay": (1, lambda: algorithm1(gains_of(PHYSICAL), PHYSICAL), PHYSICAL,
                               (0.1, -0.2, 0.3, 0.1, -0.05, 0.1), 1.5, 6.0, 0.02, 0.0),
    "alg1-physical-2.5-periods": (1, lambda: algorithm1(gains_of(PHYSICAL), PHYSICAL), PHYSICAL,
                                  (0.1, -0.2, 0.3, 0.1, -0.05, 0.1), 1.5, 6.0, 0.02, 0.05),
    "alg3-physical-two-periods": (3, lambda: algorithm3(PHYSICAL), PHYSICAL,
                                  (0.4, -0.3, 0.0, 0.5, 0.05, -0.1), 2.0, 10.0, 0.05, 0.1),
}


def grid(t_final):
    return np.round(np.arange(0.0, t_final + 1e-9, 0.01), 12)


def references_of(law, rhs, z0, y_d, t_out, ts, delay):
    """The DOP853 reference (states, commands) and the error bound for a back end's RK45 run.

    Bound: the back ends integrate with RK45 at RUN_RTOL, whose global error on this loop
    is measured here by the same plain loop with solve_ivp's RK45 at RUN_RTOL against the
    DOP853 one (e_45). The back ends take other step sequences (the compiled one keeps its
    step size across switching instants, solve_ivp restarts), so their error is of the
    size of e_45 but not equal to it: allowed 10 e_45, and at least 10 (RUN_RTOL max|z| +
    RUN_ATOL) (ten steps' local-error allowance) where e_45 happens to be tiny. A schedule
    one period off, or the state sampled at the wrong time, changes the states by
    ~Ts max|ydot| ~ 1e-3, 10^5 times the bound; an RK45 that restarts a segment with the
    derivative of the old command ~1e-8 (measured), 10-100 times it.
    """
    ref, commands = reference_run(law, rhs, z0, y_d, t_out, ts, delay)
    rk45, _ = reference_run(law, rhs, z0, y_d, t_out, ts, delay, method="RK45", rtol=RUN_RTOL, atol=RUN_ATOL)
    e_45 = float(np.max(np.abs(rk45 - ref)))
    return ref, commands, max(10 * e_45, 10 * (RUN_RTOL * float(np.max(np.abs(ref))) + RUN_ATOL))


@pytest.fixture(scope="module")
def references():
    out = {}
    for name, (_, factory, params, x0, y_d, t_final, ts, delay) in CASES.items():
        out[name] = references_of(factory(), plain_plant(params), x0, y_d, grid(t_final), ts, delay)
    return out


@pytest.mark.parametrize("name", list(CASES))
@pytest.mark.parametrize("backend, accelerator", [("fast", "numba"), ("fast", "numpy"), ("python-control", "auto")])
def test_sampled_run_matches_the_plain_loop_from_the_equations(references, name, backend, accelerator):
    algorithm, _, params, x0, y_d, t_final, ts, delay = CASES[name]
    ref_states, ref_commands, tol = references[name]
    run = simulate(algorithm=algorithm, params=params, x0=x0, y_d=y_d, t_final=t_final, dt=0.01,
                   sample_time=ts, delay=delay, rtol=RUN_RTOL, atol=RUN_ATOL, backend=backend,
                   accelerator=accelerator)
    assert run.status == "ok" and run.t.size == ref_states.shape[0]
    np.testing.assert_allclose(run.t, grid(t_final), rtol=0, atol=1e-12)
    error = np.max(np.abs(run.states[:6].T - ref_states))
    assert error <= tol, (error, tol)
    # the applied command is the held one, the reference's to the law's sensitivity (gains
    # <= 10 m g per unit of state) times the bound. Output times within rounding of a
    # switching instant (2.03 s vs 40 x 0.05 + 0.03 s) are left out: which side of the switch
    # they fall on is decided by the last bit of two sums
    switching = np.zeros(run.t.size, bool)
    for s in (np.arange(0.0, t_final + ts, ts), np.arange(0.0, t_final + ts, ts) + delay):
        switching |= np.min(np.abs(run.t[:, None] - s[None, :]), axis=1) < 1e-9
    applied = np.vstack([run.signal("f"), run.signal("tau")]).T
    command_error = np.max(np.abs(applied - ref_commands)[~switching])
    assert command_error <= 10 * tol * params.mass * params.gravity, command_error


# ---------------------------------------------------------------------------------------
# the exact discrete-time linear loop


def zoh(a, b, h):
    """(exp(A h), int_0^h exp(A s) ds B): one block exponential (Van Loan)."""
    n, m = b.shape
    block = np.zeros((n + m, n + m))
    block[:n, :n], block[:n, n:] = a * h, b * h
    e = expm(block)
    return e[:n, :n], e[:n, n:]


def linear_samples(params, k, dx0, ts, delay, n):
    """Deviation at t_j = j ts of the ZOH loop with a delay 0 <= d < ts (u_(-1) = u_0).

    On [t_j, t_j + d) the plant still gets u_(j-1) = K x_(j-1), on [t_j + d, t_(j+1)) u_j:
    x_(j+1) = Phi x_j + Phi(ts - d) Gamma(d) u_(j-1) + Gamma(ts - d) u_j.
    """
    a, b = hover_model(params)
    phi, _ = zoh(a, b, ts)
    phi_late, gamma_late = zoh(a, b, ts - delay)
    _, gamma_early = zoh(a, b, delay)
    xs = [np.array(dx0, float)]
    previous = k @ xs[0]
    for _ in range(n):
        now = k @ xs[-1]
        xs.append(phi @ xs[-1] + phi_late @ gamma_early @ previous + gamma_late @ now)
        previous = now
    return np.array(xs)


@pytest.mark.parametrize("delay", [0.0, 0.04])
def test_small_deviations_follow_the_zoh_discretization_to_second_order(delay):
    """Nonlinear sampled loop at the samples = linear ZOH recursion + O(amplitude^2).

    Each halving of the amplitude must divide the error by 4. Allowed: 3.9 to 4.1. The next
    term is O(amplitude^3): it moves the ratio by O(amplitude) relative, 4e-3 times a
    constant of order 1-10 at the largest amplitude (measured: 3.9991 and 3.9996); the
    integrators' ~1e-12 errors are 1e-5 of the smallest error compared (1.5e-7). A wrong
    hold or delay leaves an O(amplitude) error: ratio 2.
    """
    params, ts, t_final, y_d = PHYSICAL, 0.1, 6.0, 1.0
    k = algorithm1_gain(gains_of(params), params)
    direction = np.array([0.3, -0.2, 0.5, 0.1, 0.2, -0.4])
    n = int(round(t_final / ts))
    errors = []
    for amplitude in (4e-3, 2e-3, 1e-3):
        dx0 = amplitude * direction
        x0 = dx0 + np.array([0.0, 0.0, y_d, 0.0, 0.0, 0.0])
        run = simulate(algorithm=1, params=params, x0=x0, y_d=y_d, t_final=t_final, dt=ts, sample_time=ts,
                       delay=delay, rtol=1e-12, atol=1e-15)
        assert run.status == "ok" and run.t.size == n + 1
        deviation = run.states[:6].T - np.array([0.0, 0.0, y_d, 0.0, 0.0, 0.0])
        linear = linear_samples(params, k, dx0, ts, delay, n)
        assert np.max(np.abs(linear)) > 0.5 * amplitude  # the comparison is not of zeros
        errors.append(float(np.max(np.abs(np.asarray(deviation) - linear))))
    ratios = np.array(errors[:-1]) / np.array(errors[1:])
    assert np.all((ratios > 3.9) & (ratios < 4.1)), (errors, ratios)
    # and the quadratic term is small: at amplitude 1e-3 the error is under 1 % of it (measured 0.015 %)
    assert errors[-1] < 1e-2 * 1e-3


# ---------------------------------------------------------------------------------------
# a delay of exactly one period


@pytest.mark.parametrize("accelerator", ["numba", "numpy"])
def test_a_delay_of_one_period_applies_the_previous_samples_command(accelerator):
    """With delay = Ts the command held on (t_k, t_(k+1)] is the law at x(t_(k-1)), u_0 on the first two periods."""
    params, ts = PHYSICAL, 0.1
    x0, y_d = (0.1, -0.2, 0.3, 0.1, -0.05, 0.1), 1.5
    law = algorithm1(gains_of(params), params)
    run = simulate(algorithm=1, params=params, x0=x0, y_d=y_d, t_final=4.0, dt=0.02, sample_time=ts, delay=ts,
                   accelerator=accelerator, rtol=RUN_RTOL, atol=RUN_ATOL)
    assert run.status == "ok"
    applied = np.vstack([run.signal("f"), run.signal("tau")]).T
    at_sample = {int(round(t / ts)): run.states[:6, i] for i, t in enumerate(run.t) if abs(t / ts - round(t / ts)) < 1e-9}
    changes = 0
    for i, t in enumerate(run.t):
        period = int(math.ceil(t / ts - 1e-9)) - 1  # t in (t_period, t_period+1]
        source = max(period - 1, 0)
        expected = law(at_sample[source], y_d)
        np.testing.assert_allclose(applied[i], expected, rtol=1e-12, atol=1e-12 * params.mass * params.gravity)
        changes += i > 0 and not np.array_equal(applied[i], applied[i - 1])
    assert changes == 4.0 / ts - 2  # one new command per period, from the third period on

    # and the states: the same loop fed with the one-step shifted command sequence
    ref_states, _, tol = references_of(law, plain_plant(params), x0, y_d, run.t, ts, ts)
    assert np.max(np.abs(run.states[:6].T - ref_states)) <= tol


# ---------------------------------------------------------------------------------------
# a lagged, limited actuator behind the held controller


def lag_actuator(params, spec):
    """The servo lag of `make_actuator` written out: F' = (F_lim - F)/T, gamma' = clip((g_lim - gamma)/T, +-rate)."""
    arm, t_servo = params.arm_length, spec.servo_tau

    def limited(f_cmd, tau_cmd):
        thrust, gamma = math.hypot(f_cmd, tau_cmd / arm), math.atan2(tau_cmd / arm, f_cmd)
        gamma_lim = min(max(gamma, -spec.gimbal_max), spec.gimbal_max)
        return min(max(thrust * math.cos(gamma - gamma_lim), 0.0), spec.thrust_max), gamma_lim

    def rhs(z, f_cmd, tau_cmd):
        thrust_lim, gamma_lim = limited(f_cmd, tau_cmd)
        thrust, gamma = z[6], z[7]
        rate = min(max((gamma_lim - gamma) / t_servo, -spec.gimbal_rate), spec.gimbal_rate)
        f, tau = thrust * math.cos(gamma), arm * thrust * math.sin(gamma)
        return np.concatenate([plant_rhs(z[:6], f, tau, params), [(thrust_lim - thrust) / t_servo, rate]])

    return limited, rhs


@pytest.mark.parametrize("accelerator", ["numba", "numpy"])
def test_sampled_run_with_a_lagged_limited_actuator_matches_the_plain_loop(accelerator):
    """Controller held every Ts (delay 0.03 s), a servo with gimbal, rate and thrust limits after it."""
    params, ts, delay, t_final, y_d = PHYSICAL, 0.05, 0.03, 5.0, 1.5
    x0 = (1.0, -0.5, 0.3, 0.1, -0.1, 0.2)  # asks for up to 1.2 deg of gimbal and F = 1.1 m g
    spec = ActuatorSpec.from_degrees(gimbal_max_deg=0.8, gimbal_rate_deg=1, servo_tau=0.05,
                                     thrust_max=1.08 * params.mass * params.gravity)
    law = algorithm1(gains_of(params), params)
    limited, rhs = lag_actuator(params, spec)
    # the plain loop on the eight states (plant, F, gamma), the servo at rest on the limited command of t = 0
    z0 = np.concatenate([x0, limited(*law(np.array(x0), y_d))])
    ref, _, tol = references_of(law, lambda z, u: rhs(z, u[0], u[1]), z0, y_d, grid(t_final), ts, delay)
    run = simulate(algorithm=1, params=params, x0=x0, y_d=y_d, t_final=t_final, sample_time=ts, delay=delay,
                   actuator=spec, accelerator=accelerator, rtol=RUN_RTOL, atol=RUN_ATOL)
    assert run.status == "ok"
    for flag in ("F_saturated", "gamma_saturated", "rate_saturated"):  # every limit is reached somewhere
        assert np.max(run.signal(flag)) == 1.0, flag
    error = np.max(np.abs(run.states.T - ref))
    assert error <= tol, (error, tol)
