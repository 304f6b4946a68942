"""Symbolic model of the PVTOL with a steerable thruster (sympy only).

Everything here returns sympy objects; the one crossing into numpy is `pvtol_design.model.plant`.
Equation numbers refer to Lozano, Eulopa-Hernandez and Salazar-Cruz, "Control of the PVTOL
with Strong Input Coupling", J. Intell. Robot. Syst. (2024).

Conventions: theta is the body's angle from the vertical, positive when the nose tilts
towards +x; the thruster sits a distance l below the centre of mass; f is the thrust
component along the body axis and f_T = tau / l the component across it (eqs 4-6).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import sympy as sp

from pvtol_design.model.params import DISTURBANCES, GAIN_NAMES, INPUTS, STATES  # noqa: F401 (GAIN_NAMES re-exported)

#: Display names of the physical parameters, in the order of `PVTOLModel.params`.
PARAM_SYMBOLS: tuple[str, ...] = ("m", "g", "I", "l")
#: Parameters of `derive_open_air_model`: those of `PARAM_SYMBOLS` and the drag coefficient c.
OPEN_AIR_PARAM_SYMBOLS: tuple[str, ...] = PARAM_SYMBOLS + ("c",)


def parameter_symbols() -> tuple[sp.Symbol, sp.Symbol, sp.Symbol, sp.Symbol]:
    """The positive symbols m, g, I, l (mass, gravity, inertia, arm length)."""
    return sp.symbols("m g I l", positive=True)


def drag_symbol() -> sp.Symbol:
    """The nonnegative symbol c of the viscous drag force -c (xdot, ydot) [N s/m]."""
    return sp.Symbol("c", nonnegative=True)


def gain_symbols() -> tuple[sp.Symbol, sp.Symbol, sp.Symbol, sp.Symbol]:
    """The real symbols k1..k4 of the Algorithm 1 feedback law (eq 23)."""
    return sp.symbols("k1:5", real=True)


@dataclass(frozen=True)
class PVTOLModel:
    """The nonlinear PVTOL model x' = rhs(x, u; p) as sympy objects.

    Attributes
    ----------
    states : tuple of Symbol
        x, xdot, y, ydot, theta, thetadot (names as in `pvtol_design.model.params.STATES`).
    inputs : tuple of Symbol
        f [N] along the body axis and tau [N m] (eqs 1-4); then d_x, d_y [N] and d_tau
        [N m] for `derive_open_air_model`.
    params : tuple of Symbol
        m, g, I, l; then c for `derive_open_air_model`.
    rhs : sympy.Matrix
        Column of the six state derivatives.
    """

    states: tuple[sp.Symbol, ...]
    inputs: tuple[sp.Symbol, ...]
    params: tuple[sp.Symbol, ...]
    rhs: sp.Matrix

    def symbol(self, name: str) -> sp.Symbol:
        """The state, input or parameter symbol with this name."""
        for sym in (*self.states, *self.inputs, *self.params):
            if sym.name == name:
                return sym
        raise KeyError(f"no symbol named {name!r} in the model")

    @property
    def accelerations(self) -> tuple[sp.Expr, sp.Expr, sp.Expr]:
        """(x'', y'', theta'') as expressions of the states, inputs and parameters."""
        return self.rhs[1], self.rhs[3], self.rhs[5]


def check_free_symbols(model: PVTOLModel) -> None:
    """Raise `ValueError` if the right-hand side uses a symbol that is not declared.

    Every free symbol of `model.rhs` must be a state, an input or a parameter.
    """
    declared = set(model.states) | set(model.inputs) | set(model.params)
    stray = model.rhs.free_symbols - declared
    if stray:
        names = ", ".join(sorted(s.name for s in stray))
        raise ValueError(f"right-hand side has undeclared symbols: {names}")


@lru_cache(maxsize=None)
def derive_model() -> PVTOLModel:
    """Derive the PVTOL equations of motion from the forces on the body (eqs 1-4).

    Returns
    -------
    PVTOLModel
        With general mass m, gravity g, inertia I and arm length l.

    Notes
    -----
    The body axis is b = (sin theta, cos theta) and the across-body direction
    n = (-cos theta, sin theta). The thrust f b + f_T n acts at r = -l b, below the centre
    of mass; gravity -m g acts at the centre of mass. Newton gives
    m x'' = f sin theta - f_T cos theta and m y'' = f cos theta + f_T sin theta - m g,
    and the clockwise moment of the thrust about the centre of mass is l f_T, so
    I theta'' = l f_T. With tau = l f_T (eq 4) these are eqs 1-3; the paper prints them
    with m = 1 while keeping the weight m g.

    Examples
    --------
    >>> from pvtol_design import derive_model
    >>> model = derive_model()
    >>> model.states
    (x, xdot, y, ydot, theta, thetadot)
    >>> model.rhs[1]       # xdot' = (f sin(theta) - (tau / l) cos(theta)) / m, eq 2
    f*sin(theta)/m - tau*cos(theta)/(l*m)
    """
    return _derive_from_forces(open_air=False)


@lru_cache(maxsize=None)
def derive_open_air_model() -> PVTOLModel:
    """`derive_model` with viscous drag and disturbance inputs (not in the paper).

    Returns
    -------
    PVTOLModel
        Inputs (f, tau, d_x, d_y, d_tau), parameters (m, g, I, l, c):
        m x'' = f sin theta - (tau / l) cos theta - c xdot + d_x,
        m y'' = f cos theta + (tau / l) sin theta - m g - c ydot + d_y and
        I theta'' = tau + d_tau.

    Notes
    -----
    The same derivation from forces as `derive_model`, with two more forces at the centre of
    mass (so without moment): the viscous drag -c (xdot, ydot), c >= 0 (python-control's
    ``examples/pvtol.py`` calls c "damping"), and a disturbance force (d_x, d_y); and a
    disturbance torque d_tau about the centre of mass, in the sense of theta. With c = 0 and
    d = 0 it is `derive_model`'s right-hand side.

    Examples
    --------
    >>> from pvtol_design import derive_open_air_model
    >>> model = derive_open_air_model()
    >>> model.inputs
    (f, tau, d_x, d_y, d_tau)
    >>> model.rhs[1]
    -c*xdot/m + d_x/m + f*sin(theta)/m - tau*cos(theta)/(l*m)
    """
    return _derive_from_forces(open_air=True)


def _derive_from_forces(*, open_air: bool) -> PVTOLModel:
    """The derivation of `derive_model` (and, with `open_air`, of `derive_open_air_model`)."""
    x, xdot, y, ydot, theta, thetadot = sp.symbols(STATES, real=True)
    f, tau = sp.symbols(INPUTS, real=True)
    m, g, inertia, arm = parameter_symbols()
    f_t = sp.Symbol("f_T", real=True)

    body = sp.Matrix([sp.sin(theta), sp.cos(theta), 0])
    across = sp.Matrix([-sp.cos(theta), sp.sin(theta), 0])
    thrust = f * body + f_t * across
    weight = sp.Matrix([0, -m * g, 0])
    lever = -arm * body
    # theta grows clockwise (from +y towards +x): the moment about theta is -z.
    moment = -lever.cross(thrust)[2]

    force = thrust + weight
    torque = sp.simplify(moment)
    inputs: tuple[sp.Symbol, ...] = (f, tau)
    params: tuple[sp.Symbol, ...] = (m, g, inertia, arm)
    if open_air:
        drag = drag_symbol()
        d_x, d_y, d_tau = sp.symbols(DISTURBANCES, real=True)
        # Both act at the centre of mass: no moment. d_tau acts in the sense of theta.
        force = force - drag * sp.Matrix([xdot, ydot, 0]) + sp.Matrix([d_x, d_y, 0])
        torque = torque + d_tau
        inputs += (d_x, d_y, d_tau)
        params += (drag,)

    accel = force / m
    theta_ddot = torque / inertia
    on_tau = {f_t: tau / arm}
    rhs = sp.Matrix(
        [
            xdot,
            sp.expand(accel[0].subs(on_tau)),
            ydot,
            sp.expand(accel[1].subs(on_tau)),
            thetadot,
            sp.simplify(theta_ddot.subs(on_tau)),
        ]
    )
    model = PVTOLModel(
        states=(x, xdot, y, ydot, theta, thetadot),
        inputs=inputs,
        params=params,
        rhs=rhs,
    )
    check_free_symbols(model)
    return model


def thrust_from_inputs(f: sp.Expr, tau: sp.Expr, arm_length: sp.Expr) -> tuple[sp.Expr, sp.Expr]:
    """Thrust magnitude F and gimbal angle gamma from (f, tau) (eqs 4-6).

    F = sqrt(f^2 + f_T^2) and gamma = atan2(f_T, f) with f_T = tau / l; for f > 0 this
    is the paper's tan gamma = f_T / f.

    Examples
    --------
    >>> from pvtol_design import thrust_from_inputs
    >>> F, gamma = thrust_from_inputs(3, 4, 1)     # F = sqrt(f^2 + (tau / l)^2), tan(gamma) = (tau / l) / f
    >>> import math
    >>> F, round(float(gamma), 12) == round(math.atan2(4, 3), 12)
    (5.00000000000000, True)
    """
    f_t = tau / arm_length
    return sp.sqrt(f**2 + f_t**2), sp.atan2(f_t, f)


def inputs_from_thrust(thrust: sp.Expr, gamma: sp.Expr, arm_length: sp.Expr) -> tuple[sp.Expr, sp.Expr]:
    """(f, tau) from thrust magnitude F and gimbal angle gamma (eqs 4-6).

    Examples
    --------
    >>> import sympy as sp
    >>> from pvtol_design import inputs_from_thrust
    >>> inputs_from_thrust(5, sp.atan(sp.Rational(4, 3)), 1)   # f = F cos(gamma), tau = l F sin(gamma)
    (3, 4)
    """
    return thrust * sp.cos(gamma), arm_length * thrust * sp.sin(gamma)


def hover_equilibrium(model: PVTOLModel | None = None) -> dict[sp.Symbol, sp.Expr]:
    """The hover equilibrium: theta = 0, all rates 0, f = m g, tau = 0, any x and y.

    Returns a substitution dict for the states and inputs it fixes (x and y are free); for
    `derive_open_air_model` the disturbances d_x, d_y, d_tau are 0 too (the drag vanishes
    with the rates).

    Examples
    --------
    >>> from pvtol_design import hover_equilibrium
    >>> hover_equilibrium()
    {xdot: 0, ydot: 0, theta: 0, thetadot: 0, f: g*m, tau: 0}
    """
    model = model or derive_model()
    m, g = model.params[:2]
    _, xdot, _, ydot, theta, thetadot = model.states
    f, tau = model.inputs[:2]
    at = {xdot: 0, ydot: 0, theta: 0, thetadot: 0, f: m * g, tau: 0}
    at.update({d: 0 for d in model.inputs[2:]})
    return at


def linearize_hover(model: PVTOLModel | None = None) -> tuple[sp.Matrix, sp.Matrix]:
    """Jacobians A = d rhs / d state and B = d rhs / d input at hover.

    Examples
    --------
    >>> from pvtol_design import linearize_hover
    >>> A, B = linearize_hover()
    >>> A.shape, B.shape
    ((6, 6), (6, 2))
    >>> A[1, 4], B[5, 1]      # x'' = g theta near hover; theta'' = tau / I
    (g, 1/I)
    """
    model = model or derive_model()
    at = hover_equilibrium(model)
    a_mat = model.rhs.jacobian(sp.Matrix(model.states)).subs(at)
    b_mat = model.rhs.jacobian(sp.Matrix(model.inputs)).subs(at)
    return sp.simplify(a_mat), sp.simplify(b_mat)


def virtual_input_matrix(theta: sp.Expr, arm_length: sp.Expr = 1) -> sp.Matrix:
    """The matrix M(theta) of eq 12: (u1, u2) = M (f, tau).

    For general l, u1 = f sin theta - (tau / l) cos theta and
    u2 = f cos theta + (tau / l) sin theta, so that m x'' = u1 and m y'' = u2 - m g
    (eqs 13-15). With l = 1 it is the paper's matrix.

    Examples
    --------
    >>> import sympy as sp
    >>> from pvtol_design import virtual_input_matrix
    >>> theta = sp.Symbol("theta")
    >>> virtual_input_matrix(theta)          # (u1, u2) = M (f, tau), sec 2.1
    Matrix([
    [sin(theta), -cos(theta)],
    [cos(theta),  sin(theta)]])
    >>> virtual_input_matrix(0)
    Matrix([
    [0, -1],
    [1,  0]])
    """
    s, c = sp.sin(theta), sp.cos(theta)
    return sp.Matrix([[s, -c / arm_length], [c, s / arm_length]])


def virtual_input_inverse(theta: sp.Expr, arm_length: sp.Expr = 1) -> sp.Matrix:
    """The inverse of `virtual_input_matrix`: (f, tau) = M^-1 (u1, u2) (eq 16).

    Examples
    --------
    >>> import sympy as sp
    >>> from pvtol_design import virtual_input_inverse, virtual_input_matrix
    >>> theta = sp.Symbol("theta")
    >>> virtual_input_inverse(theta)
    Matrix([
    [ sin(theta), cos(theta)],
    [-cos(theta), sin(theta)]])
    >>> sp.simplify(virtual_input_inverse(theta) * virtual_input_matrix(theta))
    Matrix([
    [1, 0],
    [0, 1]])
    """
    s, c = sp.sin(theta), sp.cos(theta)
    return sp.Matrix([[s, c], [-arm_length * c, arm_length * s]])


def theta_x_subsystem(model: PVTOLModel | None = None) -> tuple[sp.Matrix, sp.Matrix, tuple[sp.Symbol, ...]]:
    """The linear theta-x design model of Algorithm 1 (eqs 19-22), derived from the plant.

    The plant is rewritten in the virtual inputs (eq 16), the altitude loop is taken at its
    steady state u2 = m g (eqs 17-18), and the theta-x equations are linearized about
    theta = 0, u1 = 0.

    Returns
    -------
    A, B : sympy.Matrix
        4x4 and 4x1, for the state z = (theta, thetadot, x, xdot) and input u1:
        theta'' = (l / I)(m g theta - u1) and x'' = u1 / m. With m = I = l = 1 these are
        eqs 21-22.
    z : tuple of Symbol
        The state symbols (theta, thetadot, x, xdot).

    Examples
    --------
    >>> from pvtol_design import theta_x_subsystem
    >>> A, B, states = theta_x_subsystem()
    >>> states
    (theta, thetadot, x, xdot)
    >>> A
    Matrix([
    [      0, 1, 0, 0],
    [g*l*m/I, 0, 0, 0],
    [      0, 0, 0, 1],
    [      0, 0, 0, 0]])
    >>> B
    Matrix([
    [   0],
    [-l/I],
    [   0],
    [ 1/m]])
    """
    if model is None or model is derive_model():
        a_mat, b_mat, z = _theta_x_default()
        return a_mat.as_mutable(), b_mat.as_mutable(), z
    return _theta_x_subsystem(model)


@lru_cache(maxsize=None)
def _theta_x_default():
    a_mat, b_mat, z = _theta_x_subsystem(derive_model())
    return a_mat.as_immutable(), b_mat.as_immutable(), z


def _theta_x_subsystem(model: PVTOLModel) -> tuple[sp.Matrix, sp.Matrix, tuple[sp.Symbol, ...]]:
    """Derive the theta-x design model of `theta_x_subsystem` for `model`."""
    m, g, _, arm = model.params
    x, xdot, _, _, theta, thetadot = model.states
    f, tau = model.inputs
    u1, u2 = sp.symbols("u1 u2", real=True)
    f_u, tau_u = virtual_input_inverse(theta, arm) * sp.Matrix([u1, u2])
    on_u = {f: f_u, tau: tau_u}
    z = (theta, thetadot, x, xdot)
    rhs_z = sp.Matrix([thetadot, model.rhs[5].subs(on_u), xdot, model.rhs[1].subs(on_u)])
    rhs_z = rhs_z.subs(u2, m * g)
    at = {theta: 0, thetadot: 0, x: 0, xdot: 0, u1: 0}
    a_mat = sp.simplify(rhs_z.jacobian(sp.Matrix(z)).subs(at))
    b_mat = sp.simplify(rhs_z.jacobian(sp.Matrix([u1])).subs(at))
    return a_mat, b_mat, z


def closed_loop_polynomial(model: PVTOLModel | None = None) -> sp.Poly:
    """det A_CL of eqs 24-25 as a polynomial in s, for u1 = k1 theta + k2 thetadot + k3 x + k4 xdot.

    Computed as det(s I - (A + B k)) of `theta_x_subsystem` with the paper's sign
    (u1 = +k z, eq 23). Its coefficients are polynomials in k1..k4 and m, g, I, l. With
    m = I = l = 1 it is s^4 + (k2 - k4) s^3 + (k1 - k3 - m g) s^2 + m g k4 s + m g k3, which
    is eq 25 at m g = 1.

    Examples
    --------
    >>> import sympy as sp
    >>> from pvtol_design import closed_loop_polynomial
    >>> poly = closed_loop_polynomial()
    >>> m, g, I, l = sp.symbols("m g I l", positive=True)
    >>> s = sp.Symbol("s")
    >>> sp.Poly(poly.as_expr().subs({m: 1, g: 1, I: 1, l: 1}), s).all_coeffs()   # eq 25
    [1, k2 - k4, k1 - k3 - 1, k4, k3]
    """
    if model is None or model is derive_model():
        return _closed_loop_polynomial_default()
    return _closed_loop_polynomial(model)


@lru_cache(maxsize=None)
def _closed_loop_polynomial_default() -> sp.Poly:
    return _closed_loop_polynomial(derive_model())


def _closed_loop_polynomial(model: PVTOLModel) -> sp.Poly:
    a_mat, b_mat, _ = theta_x_subsystem(model)
    s = sp.Symbol("s")
    k_row = sp.Matrix([gain_symbols()])
    a_cl = a_mat + b_mat * k_row
    det = (s * sp.eye(4) - a_cl).det(method="berkowitz")
    return sp.Poly(sp.expand(det), s)
