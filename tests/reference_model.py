"""The PVTOL's open-air model written out by hand from the paper's eqs 1-3 (a test helper).

Shares no code with the package (not the sympy derivation, not the generated module): the
reference flights and estimator references compare the package against these.
prm is a `PVTOLParams` (m, g, I, l); c the viscous drag [N s/m].
"""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg


def rhs(x, f, tau, d, c, prm):
    """Eqs 1-3 with drag and disturbances: m x'' = f sin th - (tau / l) cos th - c x' + d_x,
    m y'' = f cos th + (tau / l) sin th - m g - c y' + d_y, I th'' = tau + d_tau."""
    m, g, inertia, arm = prm.mass, prm.gravity, prm.inertia, prm.arm_length
    th = x[4]
    return np.array([
        x[1],
        (f * math.sin(th) - tau / arm * math.cos(th) - c * x[1] + d[0]) / m,
        x[3],
        (f * math.cos(th) + tau / arm * math.sin(th) - m * g - c * x[3] + d[1]) / m,
        x[5],
        (tau + d[2]) / inertia,
    ])


def jacobian(x, f, tau, c, prm):
    """d rhs / d x (no disturbance)."""
    m, arm = prm.mass, prm.arm_length
    s, co = math.sin(x[4]), math.cos(x[4])
    jac = np.zeros((6, 6))
    jac[0, 1] = jac[2, 3] = jac[4, 5] = 1.0
    jac[1, 1] = jac[3, 3] = -c / m
    jac[1, 4] = (f * co + tau / arm * s) / m
    jac[3, 4] = (-f * s + tau / arm * co) / m
    return jac


def hover_model(c, prm):
    """A (6x6) and B (6x2: f, tau) about hover theta = 0, f = m g, tau = 0."""
    m, g, inertia, arm = prm.mass, prm.gravity, prm.inertia, prm.arm_length
    a = np.zeros((6, 6))
    a[0, 1] = a[2, 3] = a[4, 5] = 1.0
    a[1, 1] = a[3, 3] = -c / m
    a[1, 4] = g
    b = np.zeros((6, 2))
    b[1, 1] = -1.0 / (m * arm)
    b[3, 0] = 1.0 / m
    b[5, 1] = 1.0 / inertia
    return a, b


def noise_input(prm):
    """G: d_x and d_y accelerate xdot and ydot by 1/m, d_tau accelerates thetadot by 1/I."""
    g = np.zeros((6, 3))
    g[1, 0] = g[3, 1] = 1.0 / prm.mass
    g[5, 2] = 1.0 / prm.inertia
    return g


def discrete_covariance(a, qc, ts, nodes=5):
    """int_0^ts e^{A s} Qc e^{A^T s} ds by Gauss-Legendre. The integrand is entire; an n-point
    rule is exact for polynomials of degree 2n - 1, so its relative error is ~ ||2 A ts||^{2n} /
    (2n)! : with ||A ts|| < 0.05 here and n = 5, < 1e-19, below rounding."""
    xs, ws = np.polynomial.legendre.leggauss(nodes)
    total = np.zeros_like(qc)
    for x, w in zip(xs, ws, strict=False):
        e = scipy.linalg.expm(a * ts * (x + 1) / 2)
        total += w * ts / 2 * e @ qc @ e.T
    return total


def rk4(x, f, tau, d3, c, h, prm):
    """One classical RK4 step; d3 = the disturbance at the step's start, middle and end."""
    k1 = rhs(x, f, tau, d3[0], c, prm)
    k2 = rhs(x + h / 2 * k1, f, tau, d3[1], c, prm)
    k3 = rhs(x + h / 2 * k2, f, tau, d3[1], c, prm)
    k4 = rhs(x + h * k3, f, tau, d3[2], c, prm)
    return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
