"""Numeric functions of the PVTOL model, generated from its sympy derivation. Do not edit.

Written by `pvtol_design.model.generate` from `pvtol_design.model.symbolic` and
`pvtol_design.model.flat` (``python -m pvtol_design.model.generate``); a test checks that
regenerating it reproduces this file exactly. Parameter vectors ``p`` are (m, g, I, l), and
(m, g, I, l, c) for the open_air_ functions (c: viscous drag).
Functions of scalars accept numpy arrays of N values in their place (N points at once).
"""

import numpy



def plant_rhs(t, _arg0, _arg1, _arg2):
    """Derivatives of (x, xdot, y, ydot, theta, thetadot) for inputs (f, tau): eqs 1-3 (a block kernel; t unused)."""
    [x, xdot, y, ydot, theta, thetadot] = _arg0
    [f, tau] = _arg1
    [m, g, I, l] = _arg2
    x0 = numpy.sin(theta)
    x1 = m**(-1.0)
    x2 = f*x1
    x3 = numpy.cos(theta)
    x4 = tau*x1/l
    return (xdot, x0*x2 - x3*x4, ydot, -g + x0*x4 + x2*x3, thetadot, tau/I,)


def hover_a(_arg0):
    """A (6x6) of the plant linearized about hover."""
    [m, g, I, l] = _arg0
    return numpy.array([[0, 1, 0, 0, 0, 0], [0, 0, 0, 0, g, 0], [0, 0, 0, 1, 0, 0], [0, 0, 0, 0, 0, 0], [0, 0, 0, 0, 0, 1], [0, 0, 0, 0, 0, 0]])


def hover_b(_arg0):
    """B (6x2) of the plant linearized about hover."""
    [m, g, I, l] = _arg0
    x0 = m**(-1.0)
    return numpy.array([[0, 0], [0, -x0/l], [0, 0], [x0, 0], [0, 0], [0, I**(-1.0)]])


def theta_x_a(_arg0):
    """A (4x4) of the Algorithm 1 design model, z = (theta, thetadot, x, xdot) (eqs 19-22)."""
    [m, g, I, l] = _arg0
    return numpy.array([[0, 1, 0, 0], [g*l*m/I, 0, 0, 0], [0, 0, 0, 1], [0, 0, 0, 0]])


def theta_x_b(_arg0):
    """B (4x1) of the Algorithm 1 design model (eqs 19-22)."""
    [m, g, I, l] = _arg0
    return numpy.array([[0], [-l/I], [0], [m**(-1.0)]])


def char_poly_m(_arg0):
    """M (4x4) of coeffs(det A_CL) = M k + c (eq 25), coeffs = (c3, c2, c1, c0)."""
    [m, g, I, l] = _arg0
    x0 = l/I
    x1 = -1/m
    x2 = g*x0
    return numpy.array([[0, x0, 0, x1], [x0, 0, x1, 0], [0, 0, 0, x2], [0, 0, x2, 0]])


def char_poly_c(_arg0):
    """c (4x1) of coeffs(det A_CL) = M k + c (eq 25)."""
    [m, g, I, l] = _arg0
    return numpy.array([[0], [-g*l*m/I], [0], [0]])


def thrust(f, tau, l):
    """(F, gamma) of the thrust vector for inputs (f, tau) and arm length l (eqs 4-6)."""
    return (numpy.sqrt(f**2 + tau**2/l**2), numpy.arctan2(tau/l, f),)


def flag_forward(_arg0, _arg1, _arg2, _arg3):
    """The 10 flat flag entries (xbar0..xbar4, ybar0..ybar4) from state, inputs and input rates."""
    [x, xdot, y, ydot, theta, thetadot] = _arg0
    [f, tau] = _arg1
    [f_dot, f_ddot, tau_dot] = _arg2
    [m, g, I, l] = _arg3
    x0 = m**(-1.0)
    x1 = numpy.sin(theta)
    x2 = x0*x1
    x3 = l**(-1.0)
    x4 = I*x3
    x5 = x2*x4
    x6 = numpy.cos(theta)
    x7 = x0*x6
    x8 = x4*x7
    x9 = thetadot**2
    x10 = tau*x3
    x11 = 2*thetadot
    x12 = x11*x2
    x13 = thetadot**3
    x14 = f_dot*x7
    x15 = f*x2
    x16 = f*x7
    x17 = I**(-1.0)
    x18 = tau*x17
    x19 = tau_dot*x3
    x20 = thetadot**4
    x21 = x10*x7
    x22 = 2*tau**2*x17*x3
    return (x + x5, thetadot*x8 + xdot, f*x0*x1 - x5*x9, f*thetadot*x0*x6 + f_dot*x0*x1 - x10*x12 - x13*x8, f_ddot*x2 + x11*x14 - x12*x19 - x15*x9 + x16*x18 - x2*x22 + x20*x5 - 5*x21*x9, x8 + y, -thetadot*x5 + ydot, f*x0*x6 - g - x8*x9, -thetadot*x15 - x11*x21 + x13*x5 + x14, I*x0*x20*x3*x6 + f_ddot*x0*x6 - f_dot*x11*x2 + 5*tau*x0*x1*x3*x9 - x11*x19*x7 - x15*x18 - x16*x9 - x22*x7,)


def flag_reverse(_arg0, _arg1):
    """x, xdot, y, ydot, theta, thetadot, f, tau, fbar from the 10 flag entries (a block kernel)."""
    [xbar0, xbar1, xbar2, xbar3, xbar4, ybar0, ybar1, ybar2, ybar3, ybar4] = _arg0
    [m, g, I, l] = _arg1
    x0 = g + ybar2
    x1 = x0**2 + xbar2**2
    x2 = numpy.sqrt(x1)
    x3 = x2**(-1.0)
    x4 = x3*xbar2
    x5 = I/(l*m)
    x6 = x0*x3*xbar3 - x4*ybar3
    x7 = x5/x1
    x8 = x6*x7
    x9 = x0*x3
    x10 = x3*x6
    return (-x4*x5 + xbar0, -x0*x8 + xbar1, -x5*x9 + ybar0, x8*xbar2 + ybar1, numpy.arctan2(xbar2, x0), x10, m*(x2 + x6**2*x7), I*x3*(x0*x3*xbar4 - x10*(2*x4*xbar3 + 2*x9*ybar3) - x4*ybar4), x2,)


def open_air_rhs(t, _arg0, _arg1, _arg2):
    """Derivatives of the state for inputs (f, tau, d_x, d_y, d_tau) with drag c, p = (m, g, I, l, c) (a block kernel; t unused)."""
    [x, xdot, y, ydot, theta, thetadot] = _arg0
    [f, tau, d_x, d_y, d_tau] = _arg1
    [m, g, I, l, c] = _arg2
    x0 = m**(-1.0)
    x1 = c*x0
    x2 = numpy.sin(theta)
    x3 = numpy.cos(theta)
    x4 = tau*x0/l
    return (xdot, d_x*x0 + f*x0*x2 - x1*xdot - x3*x4, ydot, d_y*x0 + f*x0*x3 - g - x1*ydot + x2*x4, thetadot, (d_tau + tau)/I,)


def open_air_jacobian(_arg0, _arg1, _arg2):
    """d open_air_rhs / d state as 6 rows of 6 entries (a tuple of tuples, so that entries may be arrays), p = (m, g, I, l, c)."""
    [x, xdot, y, ydot, theta, thetadot] = _arg0
    [f, tau, d_x, d_y, d_tau] = _arg1
    [m, g, I, l, c] = _arg2
    return ((0, 1, 0, 0, 0, 0,), (0, -c/m, 0, 0, f*numpy.cos(theta)/m + tau*numpy.sin(theta)/(l*m), 0,), (0, 0, 0, 1, 0, 0,), (0, 0, 0, -c/m, -f*numpy.sin(theta)/m + tau*numpy.cos(theta)/(l*m), 0,), (0, 0, 0, 0, 0, 1,), (0, 0, 0, 0, 0, 0,),)


def open_air_hover_a(_arg0):
    """A (6x6) of the open-air plant linearized about hover, p = (m, g, I, l, c)."""
    [m, g, I, l, c] = _arg0
    x0 = -c/m
    return numpy.array([[0, 1, 0, 0, 0, 0], [0, x0, 0, 0, g, 0], [0, 0, 0, 1, 0, 0], [0, 0, 0, x0, 0, 0], [0, 0, 0, 0, 0, 1], [0, 0, 0, 0, 0, 0]])


def open_air_hover_b(_arg0):
    """B (6x5) of the open-air plant about hover, columns f, tau, d_x, d_y, d_tau, p = (m, g, I, l, c)."""
    [m, g, I, l, c] = _arg0
    x0 = m**(-1.0)
    x1 = I**(-1.0)
    return numpy.array([[0, 0, 0, 0, 0], [0, -x0/l, x0, 0, 0], [0, 0, 0, 0, 0], [x0, 0, 0, x0, 0], [0, 0, 0, 0, 0], [0, x1, 0, 0, x1]])
