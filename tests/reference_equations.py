"""The PVTOL's equations and the paper's laws written out by hand, for reference tests.

Nothing here calls the package's plant, generated model or controller kernels: the plant is
eqs 1-3 with m, g, I and l written out, the laws are the paper's (Algorithm 1: eqs 16, 17,
23; Algorithms 2, 3: eqs 32, 34, 35, 42, 43), the hover linearization is differentiated by
hand. Only the numbers of a design (the Algorithm 1 gains) are read from the package
(`gains_of`). `event_time` integrates a continuous loop with DOP853 to a stop condition.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.integrate import solve_ivp

from pvtol_design.controllers.algorithms import make_controller


def plant_rhs(state, f, tau, params):
    """Eqs 1-3 with mass m, inertia I and arm l: m x'' = f sin(th) - (tau/l) cos(th), etc."""
    _, xdot, _, ydot, theta, thetadot = state
    m, g, inertia, arm = params.mass, params.gravity, params.inertia, params.arm_length
    s, c = math.sin(theta), math.cos(theta)
    return np.array([
        xdot,
        (f * s - tau / arm * c) / m,
        ydot,
        (f * c + tau / arm * s) / m - g,
        thetadot,
        tau / inertia,
    ])


def altitude_force(state, y_d, params):
    """u2 = m (-2 ydot - (y - y_d)) + m g: eq 17 with the paper's altitude gains (1, 2)."""
    return params.mass * (-2.0 * state[3] - (state[2] - y_d)) + params.mass * params.gravity


def algorithm1(gains, params):
    """Eqs 16, 23: u1 = k1 th + k2 thdot + k3 x + k4 xdot, f = s u1 + c u2, tau = l (-c u1 + s u2)."""
    k1, k2, k3, k4 = gains

    def law(state, y_d):
        x, xdot, _, _, theta, thetadot = state
        u1 = k1 * theta + k2 * thetadot + k3 * x + k4 * xdot
        u2 = altitude_force(state, y_d, params)
        s, c = math.sin(theta), math.cos(theta)
        return np.array([s * u1 + c * u2, params.arm_length * (-c * u1 + s * u2)])

    return law


def algorithm3(params, c_sat=0.1, x_weight=0.01, kp=1.0, damping=10.0):
    """Eqs 42, 43: f = u2 / cos(th), tau = I (-kp th - damping thdot - sat_c(w x + xdot) / g)."""

    def law(state, y_d):
        x, xdot, _, _, theta, thetadot = state
        sigma = min(max(x_weight * x + xdot, -c_sat), c_sat)
        tau = params.inertia * (-kp * theta - damping * thetadot - sigma / params.gravity)
        return np.array([altitude_force(state, y_d, params) / math.cos(theta), tau])

    return law


def gains_of(params):
    """The Algorithm 1 gains the package places for poles at -1 (read, not re-derived)."""
    p = make_controller(1, params=params).params
    return tuple(p[f"ctrl_k{i}"] for i in range(1, 5))


def algorithm2(params, a=0.1, b=1.0, kp=1.0, damping=10.0):
    """Eqs 32, 34, 35: f = u2 / cos(th), tau = I (-kp th - damping thdot - (sat_a(xdot + x) + sat_b(xdot)) / g)."""

    def law(state, y_d):
        x, xdot, _, _, theta, thetadot = state
        sigma = min(max(xdot + x, -a), a) + min(max(xdot, -b), b)
        tau = params.inertia * (-kp * theta - damping * thetadot - sigma / params.gravity)
        return np.array([altitude_force(state, y_d, params) / math.cos(theta), tau])

    return law


def event_time(law, params, x0, y_d, t_final, stop, rtol=1e-12, atol=1e-14):
    """First time the continuous loop (eqs 1-3 under `law`) reaches ``stop(state) = 0``, by DOP853.

    The event is located by solve_ivp's root finder on the dense output (to ~1e-12 s here).
    Returns (t, state) at the event, or (None, final state) if it does not happen.
    """
    def rhs(_, z):
        f, tau = law(z, y_d)
        return plant_rhs(z, f, tau, params)

    def event(_, z):
        return stop(z)

    event.terminal = True
    sol = solve_ivp(rhs, (0.0, t_final), np.array(x0, float), method="DOP853", rtol=rtol, atol=atol, events=event)
    assert sol.status in (0, 1), sol.message
    if sol.t_events[0].size:
        return float(sol.t_events[0][0]), sol.y_events[0][0]
    return None, sol.y[:, -1]


def sampled_event_time(law, params, x0, y_d, t_final, ts, stop, rtol=1e-12, atol=1e-14):
    """`event_time` of the sampled-data loop: the law held over each period [k ts, (k+1) ts), no delay.

    Returns (t of the event, the sample instant that ends its period), or (None, None).
    """
    z = np.array(x0, float)

    def event(_, w):
        return stop(w)

    event.terminal = True
    k = 0
    while k * ts < t_final:
        f, tau = law(z, y_d)
        end = min((k + 1) * ts, t_final)
        sol = solve_ivp(lambda _, w, f=f, tau=tau: plant_rhs(w, f, tau, params), (k * ts, end), z, method="DOP853",
                        rtol=rtol, atol=atol, events=event)
        if sol.t_events[0].size:
            return float(sol.t_events[0][0]), end
        z, k = sol.y[:, -1], k + 1
    return None, None


def hover_model(params):
    """A, B of eqs 1-3 about hover (theta = 0, f = m g, tau = 0), differentiated by hand.

    x'' = (f sin th - (tau/l) cos th)/m ~ g th - tau/(m l); y'' ~ (f - m g)/m; th'' = tau/I.
    """
    m, g, inertia, arm = params.mass, params.gravity, params.inertia, params.arm_length
    a = np.zeros((6, 6))
    a[0, 1] = a[2, 3] = a[4, 5] = 1.0
    a[1, 4] = g
    b = np.zeros((6, 2))
    b[1, 1] = -1.0 / (m * arm)
    b[3, 0] = 1.0 / m
    b[5, 1] = 1.0 / inertia
    return a, b


def algorithm1_gain(gains, params):
    """d(f, tau) = K d(state) of eqs 16, 17, 23 at hover: f ~ u2, tau ~ l (-u1 + m g th)."""
    k1, k2, k3, k4 = gains
    m, g, arm = params.mass, params.gravity, params.arm_length
    k = np.zeros((2, 6))
    k[0, 2], k[0, 3] = -m, -2.0 * m  # u2 = m (-2 ydot - (y - y_d)) + m g
    k[1] = -arm * np.array([k3, k4, 0.0, 0.0, k1 - m * g, k2])
    return k
