"""Numeric functions of the model, from the generated module (no sympy at run time).

Every numeric function of the model in the package comes from `pvtol_design.model.generated`,
which `pvtol_design.model.generate` prints from the sympy derivation of
`pvtol_design.model.symbolic` (a test checks that regenerating it reproduces the checked-in
file exactly), so there is no second hand-written copy of the equations and importing this
module does not import sympy. Parameters stay arguments of the generated functions (ordered
m, g, I, l, as `param_vector` gives them), so numeric values are never baked into symbols.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Callable

import numpy as np

from pvtol_design.model import generated
from pvtol_design.model.blocks import jitable
from pvtol_design.model.generated import open_air_rhs as _open_air_rhs
from pvtol_design.model.params import PVTOLParams, check_drag

# Registered here, at import, not in `open_air_rhs_kernel`: `drag_only_rhs` calls it, and a
# compiled loop module that imports `drag_only_rhs` by name marks only that one.
jitable(generated.open_air_rhs)


def param_vector(params: PVTOLParams) -> np.ndarray:
    """(m, g, I, l) as a float array, the parameter argument of the generated functions."""
    return np.array([params.mass, params.gravity, params.inertia, params.arm_length])


@lru_cache(maxsize=None)
def plant_rhs_kernel() -> Callable:
    """The generated right-hand side ``kernel(t, state, inputs, p) -> tuple`` of six derivatives.

    `generated.plant_rhs` (plain numpy code printed by sympy's lambdify, with common
    subexpressions), with the block kernel signature of `pvtol_design.model.blocks` and
    marked `jitable`, so numba can compile it into a fused loop; `plant_rhs` stacks its
    result. (t is unused: the plant is time-invariant.)
    """
    return jitable(generated.plant_rhs)


@lru_cache(maxsize=None)
def plant_rhs() -> Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]:
    """Numeric right-hand side `rhs(state, inputs, p)` of `symbolic.derive_model`.

    `state` is (6,) or (6, N) in the order of `params.STATES`, `inputs` is (2,) or (2, N)
    (f, tau) and `p` is `param_vector(params)`; the result has the shape of `state`.
    """
    kernel = generated.plant_rhs

    def rhs(state, inputs, p):
        return np.stack(np.broadcast_arrays(*kernel(0.0, state, inputs, p)))

    return rhs


def thrust_map() -> Callable[[np.ndarray, np.ndarray, float], tuple[np.ndarray, np.ndarray]]:
    """Numeric `(F, gamma) = thrust(f, tau, l)` of eqs 4-6 (`symbolic.thrust_from_inputs`)."""
    return generated.thrust


def _matrix(func: Callable, params: PVTOLParams) -> np.ndarray:
    return np.asarray(func(param_vector(params)), dtype=float)


def hover_linearization(params: PVTOLParams) -> tuple[np.ndarray, np.ndarray]:
    """Numeric A (6x6) and B (6x2) of the plant linearized about hover."""
    return _matrix(generated.hover_a, params), _matrix(generated.hover_b, params)


def theta_x_matrices(params: PVTOLParams) -> tuple[np.ndarray, np.ndarray]:
    """Numeric A (4x4) and B (4x1) of the Algorithm 1 design model, z = (theta, thetadot, x, xdot)."""
    return _matrix(generated.theta_x_a, params), _matrix(generated.theta_x_b, params)


def char_poly_map(params: PVTOLParams) -> tuple[np.ndarray, np.ndarray]:
    """The affine map k -> coefficients of det A_CL (eq 25): coeffs = M k + c.

    Returns M (4x4) and c (4,) with coeffs = (c3, c2, c1, c0) of
    s^4 + c3 s^3 + c2 s^2 + c1 s + c0, for k = (k1, k2, k3, k4) in the paper's sign.
    """
    return _matrix(generated.char_poly_m, params), _matrix(generated.char_poly_c, params).reshape(-1)


# --- The open-air model: viscous drag c and disturbance inputs (symbolic.derive_open_air_model)


def open_air_param_vector(params: PVTOLParams, drag: float) -> np.ndarray:
    """(m, g, I, l, c) as a float array, the parameter argument of the generated open_air_ functions.

    Raises
    ------
    TypeError, ValueError
        If `drag` (c [N s/m]) is not a finite number >= 0 (`params.check_drag`).
    """
    return np.array([params.mass, params.gravity, params.inertia, params.arm_length, check_drag(drag)])


@lru_cache(maxsize=None)
def open_air_rhs_kernel() -> Callable:
    """The generated open-air right-hand side ``kernel(t, state, inputs, p) -> tuple`` of six derivatives.

    `generated.open_air_rhs`, marked `jitable` like `plant_rhs_kernel`: inputs
    (f, tau, d_x, d_y, d_tau), p = `open_air_param_vector`.
    """
    return jitable(generated.open_air_rhs)


@jitable
def drag_only_rhs(t, x, u, p):
    """Block kernel of the open-air plant without disturbance inputs: inputs (f, tau), d = 0.

    p = (m, g, I, l, c) as for `open_air_rhs_kernel`.
    """
    return _open_air_rhs(t, x, (u[0], u[1], 0.0, 0.0, 0.0), p)


@lru_cache(maxsize=None)
def open_air_rhs() -> Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]:
    """Numeric right-hand side `rhs(state, inputs, p)` of `symbolic.derive_open_air_model`.

    `state` is (6,) or (6, N) in the order of `params.STATES`, `inputs` is (5,) or (5, N)
    (f, tau, d_x, d_y, d_tau) and `p` is `open_air_param_vector(params, drag)`; the result has
    the shape of `state`.
    """
    kernel = generated.open_air_rhs

    def rhs(state, inputs, p):
        return np.stack(np.broadcast_arrays(*kernel(0.0, state, inputs, p)))

    return rhs


def open_air_jacobian(state, inputs, p) -> np.ndarray:
    """d open_air_rhs / d state of the open-air model (for an EKF).

    Parameters
    ----------
    state : array_like, shape (6,) or (6, N)
    inputs : array_like, shape (5,) or (5, N)
        (f, tau, d_x, d_y, d_tau).
    p : array_like, shape (5,)
        `open_air_param_vector(params, drag)`.

    Returns
    -------
    ndarray
        (6, 6) for one state, (N, 6, 6) for N states (or N inputs): the constant entries
        are repeated for every point.
    """
    state = np.asarray(state, dtype=float)
    inputs = np.asarray(inputs, dtype=float)
    rows = generated.open_air_jacobian(state, inputs, p)
    entries = np.broadcast_arrays(*(np.asarray(e, dtype=float) for row in rows for e in row))
    jac = np.stack(entries).reshape((6, 6) + entries[0].shape)
    return np.moveaxis(jac, (0, 1), (-2, -1)).copy() if jac.ndim > 2 else jac


def open_air_linearization(params: PVTOLParams, drag: float) -> tuple[np.ndarray, np.ndarray]:
    """Numeric A (6x6) and B (6x5, columns f, tau, d_x, d_y, d_tau) of the open-air plant about hover.

    Hover: theta = 0, all rates 0, f = m g, tau = 0, d = 0 (the drag vanishes with the rates).
    """
    p = open_air_param_vector(params, drag)
    a_mat = np.asarray(generated.open_air_hover_a(p), dtype=float)
    b_mat = np.asarray(generated.open_air_hover_b(p), dtype=float)
    return a_mat, b_mat
