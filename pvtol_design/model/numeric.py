"""The one crossing from sympy to numpy: cached `lambdify` of the symbolic model.

Every numeric function of the model in the package comes from here, generated from
`pvtol_design.model.symbolic`, so there is no second hand-written copy of the equations.
Parameters stay arguments of the generated functions (ordered m, g, I, l, as
`PVTOLParams.vector()` gives them), so numeric values are never baked into symbols.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Callable

import numpy as np
import sympy as sp

from pvtol_design.model import symbolic
from pvtol_design.model.params import PVTOLParams


def param_vector(params: PVTOLParams) -> np.ndarray:
    """(m, g, I, l) as a float array, the parameter argument of the generated functions."""
    return np.array([params.mass, params.gravity, params.inertia, params.arm_length])


@lru_cache(maxsize=None)
def plant_rhs_kernel() -> Callable:
    """The generated right-hand side ``kernel(t, state, inputs, p) -> tuple`` of six derivatives.

    Plain numpy code from `sympy.lambdify` (with common subexpressions), with the block
    kernel signature of `pvtol_design.model.blocks` and marked `jitable`, so numba can compile it
    into a fused loop; `plant_rhs` stacks its result. (t is unused: the plant is
    time-invariant.)
    """
    from pvtol_design.model.blocks import jitable

    model = symbolic.derive_model()
    time = sp.Symbol("t", real=True)
    func = sp.lambdify(
        (time, model.states, model.inputs, model.params), tuple(model.rhs), modules="numpy", cse=True
    )
    return jitable(func)


@lru_cache(maxsize=None)
def plant_rhs() -> Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]:
    """Numeric right-hand side `rhs(state, inputs, p)` of `symbolic.derive_model`.

    `state` is (6,) or (6, N) in the order of `params.STATES`, `inputs` is (2,) or (2, N)
    (f, tau) and `p` is `param_vector(params)`; the result has the shape of `state`.
    """
    kernel = plant_rhs_kernel()

    def rhs(state, inputs, p):
        return np.stack(np.broadcast_arrays(*kernel(0.0, state, inputs, p)))

    return rhs


@lru_cache(maxsize=None)
def thrust_map() -> Callable[[np.ndarray, np.ndarray, float], tuple[np.ndarray, np.ndarray]]:
    """Numeric `(F, gamma) = thrust(f, tau, l)` of eqs 4-6 (`symbolic.thrust_from_inputs`)."""
    f, tau, arm = sp.symbols("f tau l", real=True)
    return sp.lambdify((f, tau, arm), symbolic.thrust_from_inputs(f, tau, arm), modules="numpy")


def _matrix_function(matrix: sp.Matrix, params: tuple[sp.Symbol, ...]) -> Callable[[np.ndarray], np.ndarray]:
    func = sp.lambdify([params], matrix, modules="numpy")
    return lambda p: np.asarray(func(p), dtype=float)


@lru_cache(maxsize=None)
def _hover_matrices():
    model = symbolic.derive_model()
    a_mat, b_mat = symbolic.linearize_hover(model)
    return _matrix_function(a_mat, model.params), _matrix_function(b_mat, model.params)


def hover_linearization(params: PVTOLParams) -> tuple[np.ndarray, np.ndarray]:
    """Numeric A (6x6) and B (6x2) of the plant linearized about hover."""
    a_fun, b_fun = _hover_matrices()
    p = param_vector(params)
    return a_fun(p), b_fun(p)


@lru_cache(maxsize=None)
def _theta_x_matrices():
    model = symbolic.derive_model()
    a_mat, b_mat, _ = symbolic.theta_x_subsystem(model)
    return _matrix_function(a_mat, model.params), _matrix_function(b_mat, model.params)


def theta_x_matrices(params: PVTOLParams) -> tuple[np.ndarray, np.ndarray]:
    """Numeric A (4x4) and B (4x1) of the Algorithm 1 design model, z = (theta, thetadot, x, xdot)."""
    a_fun, b_fun = _theta_x_matrices()
    p = param_vector(params)
    return a_fun(p), b_fun(p)


@lru_cache(maxsize=None)
def _char_poly_map():
    model = symbolic.derive_model()
    poly = symbolic.closed_loop_polynomial(model)
    coeffs = poly.all_coeffs()[1:]  # s^3, s^2, s^1, s^0 (the s^4 coefficient is 1)
    gains = symbolic.gain_symbols()
    matrix, rhs = sp.linear_eq_to_matrix(coeffs, gains)  # coeffs = matrix k - rhs
    return _matrix_function(matrix, model.params), _matrix_function(-rhs, model.params)


def char_poly_map(params: PVTOLParams) -> tuple[np.ndarray, np.ndarray]:
    """The affine map k -> coefficients of det A_CL (eq 25): coeffs = M k + c.

    Returns M (4x4) and c (4,) with coeffs = (c3, c2, c1, c0) of
    s^4 + c3 s^3 + c2 s^2 + c1 s + c0, for k = (k1, k2, k3, k4) in the paper's sign.
    """
    m_fun, c_fun = _char_poly_map()
    p = param_vector(params)
    return m_fun(p), c_fun(p).reshape(-1)
