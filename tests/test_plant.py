"""The plant block: interface, right-hand side (eqs 1-3) and hover linearization."""

from __future__ import annotations

import math

import control as ct
import numpy as np
import pytest
import sympy as sp

from pvtol_design.model import numeric, symbolic
from pvtol_design.model.params import INPUTS, STATES, PVTOLParams
from pvtol_design.model.plant import make_plant, plant_params

ODD = PVTOLParams(mass=1.7, gravity=9.81, inertia=0.3, arm_length=0.45)


def paper_rhs(state, inputs, p: PVTOLParams):
    """Eqs 1-3 typed from the paper, with m, I, l written out (plain Python floats)."""
    x, xdot, y, ydot, theta, thetadot = state
    f, tau = inputs
    m, g, inertia, arm = p.mass, p.gravity, p.inertia, p.arm_length
    xddot = (f * math.sin(theta) - tau / arm * math.cos(theta)) / m
    yddot = (f * math.cos(theta) + tau / arm * math.sin(theta) - m * g) / m
    return [xdot, xddot, ydot, yddot, thetadot, tau / inertia]


def test_plant_block_has_the_paper_signals_and_named_parameters():
    plant = make_plant()
    assert plant.name == "pvtol"
    assert plant.state_labels == list(STATES)
    assert plant.output_labels == list(STATES)
    assert plant.input_labels == list(INPUTS)
    assert plant.params == {"mass": 1.0, "gravity": 1.0, "inertia": 1.0, "arm_length": 1.0}
    assert plant_params(make_plant(ODD)) == ODD
    assert make_plant(name="vehicle").name == "vehicle"


@pytest.mark.parametrize("p", [PVTOLParams(), ODD], ids=["unit", "odd"])
def test_rhs_matches_paper_eqs_1_to_3_typed_by_hand(p):
    plant = make_plant(p)
    rng = np.random.default_rng(1)
    for _ in range(20):
        state = rng.uniform(-2, 2, 6)
        inputs = rng.uniform(-3, 3, 2)
        np.testing.assert_allclose(
            plant.dynamics(0.0, state, inputs), paper_rhs(state, inputs, p), rtol=1e-12, atol=1e-12
        )


def test_rhs_matches_sympy_model_evaluated_by_substitution():
    """The lambdified block against `derive_model().rhs` evaluated by `subs` (no lambdify)."""
    model = symbolic.derive_model()
    plant = make_plant(ODD)
    rng = np.random.default_rng(2)
    for _ in range(5):
        state = rng.uniform(-1.5, 1.5, 6)
        inputs = rng.uniform(-3, 3, 2)
        subs = dict(zip(model.states, state, strict=False)) | dict(zip(model.inputs, inputs, strict=False))
        subs |= dict(zip(model.params, (ODD.mass, ODD.gravity, ODD.inertia, ODD.arm_length), strict=False))
        expected = [float(sp.N(e.subs(subs))) for e in model.rhs]
        np.testing.assert_allclose(plant.dynamics(0.0, state, inputs), expected, rtol=1e-12, atol=1e-12)


def test_update_function_is_vectorized_over_columns():
    plant = make_plant(ODD)
    rng = np.random.default_rng(3)
    states = rng.uniform(-1, 1, (6, 7))
    inputs = rng.uniform(-1, 1, (2, 7))
    together = plant.updfcn(0.0, states, inputs, plant.params)
    assert together.shape == (6, 7)
    for j in range(7):
        np.testing.assert_allclose(together[:, j], paper_rhs(states[:, j], inputs[:, j], ODD), atol=1e-12)


def test_hover_is_an_equilibrium_at_f_equal_mg():
    plant = make_plant(ODD)
    hover = np.array([0.3, 0, -2.0, 0, 0, 0])  # any x, y
    np.testing.assert_allclose(plant.dynamics(0, hover, [ODD.weight, 0.0]), np.zeros(6), atol=1e-15)


@pytest.mark.parametrize("p", [PVTOLParams(), ODD], ids=["unit", "odd"])
def test_python_control_linearization_matches_symbolic_hover_linearization(p):
    plant = make_plant(p)
    lin = ct.linearize(plant, np.zeros(6), [p.weight, 0.0], eps=1e-7)
    a_mat, b_mat = numeric.hover_linearization(p)
    np.testing.assert_allclose(lin.A, a_mat, atol=1e-6)
    np.testing.assert_allclose(lin.B, b_mat, atol=1e-6)
    # typed from eqs 1-3 at hover: x'' = g theta - tau/(m l), y'' = (f - m g)/m, theta'' = tau/I
    assert a_mat[1, 4] == pytest.approx(p.gravity)
    assert b_mat[1, 1] == pytest.approx(-1 / (p.mass * p.arm_length))
    assert b_mat[3, 0] == pytest.approx(1 / p.mass)
    assert b_mat[5, 1] == pytest.approx(1 / p.inertia)


def _responses(p: PVTOLParams, eps: float):
    """Nonlinear plant and its hover linearization driven by the same small inputs.

    After python-control's ``nlsys_test.py::test_lti_nlsys_response``: same time grid,
    same initial deviation and input deviation (scaled by eps) for both systems.
    """
    plant = make_plant(p)
    a_mat, b_mat = numeric.hover_linearization(p)
    linear = ct.ss(a_mat, b_mat, np.eye(6), np.zeros((6, 2)))
    t = np.linspace(0, 1, 101)
    du = eps * np.vstack([np.sin(2 * t), 0.5 * np.cos(3 * t)])
    dx0 = eps * np.array([0.1, -0.2, 0.3, 0.1, 0.2, -0.1])
    opts = {"solve_ivp_kwargs": {"rtol": 1e-10, "atol": 1e-13}}
    nonlinear = ct.input_output_response(plant, t, du + np.array([[p.weight], [0.0]]), dx0, **opts)
    lin = ct.input_output_response(linear, t, du, dx0, **opts)
    return nonlinear.outputs, lin.outputs


@pytest.mark.parametrize("p", [PVTOLParams(), ODD], ids=["unit", "odd"])
def test_nonlinear_block_matches_its_linearization_for_small_inputs(p):
    y_nl, y_lin = _responses(p, 1e-3)
    size = np.max(np.abs(y_lin))
    gap = np.max(np.abs(y_nl - y_lin))
    assert gap < 1e-2 * size  # agreement to first order...
    y_nl2, y_lin2 = _responses(p, 5e-4)
    gap2 = np.max(np.abs(y_nl2 - y_lin2))
    assert gap2 == pytest.approx(gap / 4, rel=0.05)  # ...with a second-order remainder


def test_bad_arguments_are_rejected():
    with pytest.raises(TypeError, match="PVTOLParams"):
        make_plant({"mass": 1.0})
    with pytest.raises(TypeError, match="name"):
        make_plant(name="")
