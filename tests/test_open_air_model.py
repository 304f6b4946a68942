"""The open-air model: viscous drag and disturbance inputs (`symbolic.derive_open_air_model`).

Checked against python-control's own PVTOL with "damping" (``examples/pvtol.py``), against
today's plant at c = 0, d = 0, and its Jacobian against finite differences.
"""

from __future__ import annotations

import numpy as np
import pytest
import sympy as sp

from pvtol_design.model import generated, numeric, symbolic
from pvtol_design.model.params import DISTURBANCES, INPUTS, OPEN_AIR_INPUTS, STATES, PVTOLParams, check_drag

EPS = np.finfo(float).eps
ODD = PVTOLParams(mass=1.7, gravity=9.81, inertia=0.3, arm_length=0.45)
#: python-control's examples/pvtol.py parameters (its "c" is our drag).
PC = dict(m=4.0, J=0.0475, r=0.25, g=9.8, c=0.05)


def pc_pvtol_update(state, inputs, m, J, r, g, c):
    """python-control's ``_pvtol_update`` (examples/pvtol.py), typed from its source.

    State (x, y, theta, xdot, ydot, thetadot), inputs (F1, F2): F1 across the body, F2 along it.
    """
    x, y, theta, xdot, ydot, thetadot = state
    F1, F2 = inputs
    xddot = (F1 * np.cos(theta) - F2 * np.sin(theta) - c * xdot) / m
    yddot = (F1 * np.sin(theta) + F2 * np.cos(theta) - m * g - c * ydot) / m
    thddot = (r * F1) / J
    return np.array([xdot, ydot, thetadot, xddot, yddot, thddot])


# --- the sympy model --------------------------------------------------------------------------


def test_open_air_model_declares_its_signals_and_parameters():
    air = symbolic.derive_open_air_model()
    assert air is symbolic.derive_open_air_model()  # lru_cached
    assert tuple(s.name for s in air.states) == STATES
    assert tuple(s.name for s in air.inputs) == OPEN_AIR_INPUTS == INPUTS + DISTURBANCES
    assert tuple(s.name for s in air.params) == symbolic.OPEN_AIR_PARAM_SYMBOLS == ("m", "g", "I", "l", "c")
    c = air.symbol("c")
    assert c.is_nonnegative and c.is_real
    symbolic.check_free_symbols(air)


def test_open_air_equations_are_the_briefs_newton_laws():
    air = symbolic.derive_open_air_model()
    x, xdot, y, ydot, th, thdot = air.states
    f, tau, d_x, d_y, d_tau = air.inputs
    m, g, inertia, arm, c = air.params
    expected = sp.Matrix([
        xdot,
        (f * sp.sin(th) - tau / arm * sp.cos(th) - c * xdot + d_x) / m,
        ydot,
        (f * sp.cos(th) + tau / arm * sp.sin(th) - m * g - c * ydot + d_y) / m,
        thdot,
        (tau + d_tau) / inertia,
    ])
    assert sp.simplify(air.rhs - expected) == sp.zeros(6, 1)


def test_open_air_model_without_drag_and_disturbances_is_derive_model():
    air, model = symbolic.derive_open_air_model(), symbolic.derive_model()
    c = air.symbol("c")
    still = {c: 0, **{air.symbol(d): 0 for d in DISTURBANCES}}
    assert air.states == model.states and air.inputs[:2] == model.inputs and air.params[:4] == model.params
    assert sp.simplify(air.rhs.subs(still) - model.rhs) == sp.zeros(6, 1)


def test_open_air_hover_is_an_equilibrium_and_linearizes_with_drag():
    air = symbolic.derive_open_air_model()
    at = symbolic.hover_equilibrium(air)
    assert all(at[air.symbol(d)] == 0 for d in DISTURBANCES)
    assert sp.simplify(air.rhs.subs(at)) == sp.zeros(6, 1)
    a_mat, b_mat = symbolic.linearize_hover(air)
    m, g, inertia, arm, c = air.params
    assert a_mat[1, 1] == -c / m and a_mat[3, 3] == -c / m and a_mat[1, 4] == g
    assert b_mat.shape == (6, 5) and b_mat[1, 2] == 1 / m and b_mat[3, 3] == 1 / m and b_mat[5, 4] == 1 / inertia


# --- (a) python-control's PVTOL with damping c = 0.05 -----------------------------------------


def _ours_from_theirs(state_t, inputs_t, r):
    """Our state and inputs for theirs: theta_ours = -theta, f = F2, tau = -r F1, d = 0."""
    x, y, th, xdot, ydot, thdot = state_t
    F1, F2 = inputs_t
    return np.array([x, xdot, y, ydot, -th, -thdot]), np.array([F2, -r * F1, 0.0, 0.0, 0.0])


def test_open_air_rhs_equals_python_controls_pvtol_with_damping():
    """Under ours.theta = -theirs.theta, f = F2, tau = -r F1, I = J, l = r, c = c, the
    derivatives agree to a few ulps of the size of the terms summed (random states, seeded)."""
    rng = np.random.default_rng(20240611)
    m, J, r, g, c = (PC[k] for k in ("m", "J", "r", "g", "c"))
    p5 = numeric.open_air_param_vector(PVTOLParams(mass=m, gravity=g, inertia=J, arm_length=r), c)
    rhs = numeric.open_air_rhs()
    for _ in range(500):
        state_t = np.concatenate([rng.uniform(-10, 10, 2), rng.uniform(-np.pi, np.pi, 1), rng.uniform(-20, 20, 3)])
        inputs_t = np.array([rng.uniform(-20, 20), rng.uniform(0, 80)])
        theirs = pc_pvtol_update(state_t, inputs_t, m, J, r, g, c)
        state, inputs = _ours_from_theirs(state_t, inputs_t, r)
        ours = rhs(state, inputs, p5)
        expected = np.array([theirs[0], theirs[3], theirs[1], theirs[4], -theirs[2], -theirs[5]])
        F1, F2 = np.abs(inputs_t)
        accel = (F1 + F2 + m * g + c * (abs(state_t[3]) + abs(state_t[4]))) / m
        scale = np.array([0.0, accel, 0.0, accel, 0.0, r * F1 / J])
        np.testing.assert_array_less(np.abs(ours - expected), 8 * EPS * scale + 1e-300)
        assert ours[0] == expected[0] and ours[2] == expected[2] and ours[4] == expected[4]


# --- (b) no drag, no disturbance: today's plant ----------------------------------------------


@pytest.mark.parametrize("params", [PVTOLParams(), ODD], ids=["unit", "odd"])
def test_open_air_rhs_without_drag_and_disturbances_is_the_plant_rhs(params):
    """Rows x', x'', y', theta', theta'' are bitwise equal (up to the sign of a zero); y'' sums the
    same three terms in another order (-g + tau/l sin + f cos vs f cos - g + tau/l sin): to rounding."""
    rng = np.random.default_rng(7)
    states = rng.uniform(-3, 3, (6, 400))
    inputs = rng.uniform(-3, 3, (2, 400))
    ours = numeric.open_air_rhs()(states, np.vstack([inputs, np.zeros((3, 400))]), numeric.open_air_param_vector(params, 0.0))
    today = numeric.plant_rhs()(states, inputs, numeric.param_vector(params))
    exact = [0, 1, 2, 4, 5]
    np.testing.assert_array_equal(ours[exact], today[exact])
    scale = np.abs(inputs[0]) / params.mass + np.abs(inputs[1]) / (params.arm_length * params.mass) + params.gravity
    np.testing.assert_array_less(np.abs(ours[3] - today[3]), 4 * EPS * scale)


# --- (c) the Jacobian -------------------------------------------------------------------------


def test_open_air_jacobian_equals_a_central_finite_difference():
    """Central differences err by h^2/6 |f'''| (f''' bounded by (|f| + |tau|/l)/m on the theta
    column, zero elsewhere: the rhs is linear in the other states) plus rounding ~ eps |rhs| / h."""
    rng = np.random.default_rng(11)
    h = 2.0**-12
    rhs = numeric.open_air_rhs()
    for _ in range(50):
        params = PVTOLParams(*rng.uniform(0.3, 3.0, 4))
        drag = rng.uniform(0.0, 2.0)
        p5 = numeric.open_air_param_vector(params, drag)
        state = rng.uniform(-2, 2, 6)
        inputs = rng.uniform(-3, 3, 5)
        jac = numeric.open_air_jacobian(state, inputs, p5)
        assert jac.shape == (6, 6)
        m, g, inertia, arm, c = p5
        third = (abs(inputs[0]) + abs(inputs[1]) / arm) / m
        size = (abs(inputs[0]) + abs(inputs[1]) / arm + np.abs(inputs[2:4]).max() + c * 4.0) / m + g + 2.0
        tol = h**2 / 6 * third * 1.01 + 16 * EPS * size / h
        for j in range(6):
            plus, minus = state.copy(), state.copy()
            plus[j] += h
            minus[j] -= h
            fd = (rhs(plus, inputs, p5) - rhs(minus, inputs, p5)) / (plus[j] - minus[j])
            np.testing.assert_array_less(np.abs(fd - jac[:, j]), tol)


def test_open_air_jacobian_at_hover_is_open_air_hover_a():
    """f cos(0)/m with f = m g is g up to one rounding of m g / m."""
    for params, drag in [(PVTOLParams(), 0.0), (ODD, 0.37), (PVTOLParams(4.0, 9.8, 0.0475, 0.25), 0.05)]:
        p5 = numeric.open_air_param_vector(params, drag)
        hover = np.array([1.5, 0.0, -2.0, 0.0, 0.0, 0.0])
        jac = numeric.open_air_jacobian(hover, [params.weight, 0.0, 0.0, 0.0, 0.0], p5)
        a_mat, _ = numeric.open_air_linearization(params, drag)
        np.testing.assert_allclose(jac, a_mat, rtol=2 * EPS, atol=0)


def test_open_air_jacobian_and_rhs_are_vectorized_over_columns():
    rng = np.random.default_rng(5)
    p5 = numeric.open_air_param_vector(ODD, 0.2)
    states, inputs = rng.uniform(-2, 2, (6, 7)), rng.uniform(-2, 2, (5, 7))
    jacs = numeric.open_air_jacobian(states, inputs, p5)
    derivs = numeric.open_air_rhs()(states, inputs, p5)
    assert jacs.shape == (7, 6, 6) and derivs.shape == (6, 7)
    for k in range(7):
        np.testing.assert_array_equal(jacs[k], numeric.open_air_jacobian(states[:, k], inputs[:, k], p5))
        np.testing.assert_array_equal(derivs[:, k], numeric.open_air_rhs()(states[:, k], inputs[:, k], p5))
    # one input for N states broadcasts too
    assert numeric.open_air_jacobian(states, inputs[:, 0], p5).shape == (7, 6, 6)


# --- (d) the hover linearization --------------------------------------------------------------


@pytest.mark.parametrize("params", [PVTOLParams(), ODD], ids=["unit", "odd"])
def test_open_air_hover_linearization_without_drag_is_hover_linearization(params):
    a_air, b_air = numeric.open_air_linearization(params, 0.0)
    a_mat, b_mat = numeric.hover_linearization(params)
    np.testing.assert_array_equal(a_air, a_mat)  # -0.0 == 0.0 in the drag entries
    np.testing.assert_array_equal(b_air[:, :2], b_mat)
    m, inertia = params.mass, params.inertia
    expected_d = np.zeros((6, 3))
    expected_d[1, 0] = expected_d[3, 1] = 1 / m
    expected_d[5, 2] = 1 / inertia
    np.testing.assert_allclose(b_air[:, 2:], expected_d, rtol=EPS)


def test_open_air_hover_linearization_with_drag():
    a_air, _ = numeric.open_air_linearization(ODD, 0.5)
    a_mat, _ = numeric.hover_linearization(ODD)
    np.testing.assert_allclose(np.diag(a_air)[[1, 3]], -0.5 / ODD.mass, rtol=EPS)
    off = a_air.copy()
    off[1, 1] = off[3, 3] = 0.0
    np.testing.assert_array_equal(off, a_mat)


def test_generated_open_air_rhs_equals_the_sympy_model_at_random_points():
    air = symbolic.derive_open_air_model()
    rng = np.random.default_rng(3)
    for _ in range(10):
        state, inputs, p = rng.normal(size=6), rng.normal(size=5), rng.uniform(0.2, 5.0, size=5)
        subs = dict(zip(air.states + air.inputs + air.params, [*state, *inputs, *p], strict=False))
        expected = np.array([float(sp.N(e.subs(subs), 30)) for e in air.rhs])
        got = np.array(generated.open_air_rhs(0.0, state, inputs, p), dtype=float)
        np.testing.assert_allclose(got, expected, rtol=1e-13, atol=1e-13)
        jac = air.rhs.jacobian(sp.Matrix(air.states))
        expected_j = np.array([[float(sp.N(e.subs(subs), 30)) for e in jac.row(i)] for i in range(6)])
        np.testing.assert_allclose(numeric.open_air_jacobian(state, inputs, p), expected_j, rtol=1e-13, atol=1e-13)


# --- (f) bad drag -----------------------------------------------------------------------------


@pytest.mark.parametrize(
    "bad, error",
    [
        (-0.1, ValueError),
        (float("nan"), ValueError),
        (float("inf"), ValueError),
        ("0.1", TypeError),
        (True, TypeError),
        (None, TypeError),
    ],
)
def test_bad_drag_is_rejected_naming_drag(bad, error):
    with pytest.raises(error, match="drag"):
        check_drag(bad)
    with pytest.raises(error, match="drag"):
        numeric.open_air_param_vector(PVTOLParams(), bad)
    with pytest.raises(error, match="drag"):
        numeric.open_air_linearization(PVTOLParams(), bad)


def test_check_drag_accepts_zero_and_positive_values():
    assert check_drag(0) == 0.0 and check_drag(-0.0) == 0.0 and check_drag(2) == 2.0


# --- (e) the plant block ----------------------------------------------------------------------


def test_make_plant_default_is_todays_block():
    from pvtol_design.model.blocks import KERNEL_ATTRIBUTE
    from pvtol_design.model.plant import PLANT_PARAM_KEYS, make_plant, plant_drag, plant_params

    for plant in (make_plant(), make_plant(ODD, drag=0.0, disturbances=False), make_plant(drag=-0.0)):
        kernel = getattr(plant, KERNEL_ATTRIBUTE)
        assert kernel.update is numeric.plant_rhs_kernel() is generated.plant_rhs
        assert kernel.param_names == PLANT_PARAM_KEYS
        assert plant.input_labels == list(INPUTS) and plant.state_labels == list(STATES)
        assert plant_drag(plant) == 0.0
    assert make_plant().params == {"mass": 1.0, "gravity": 1.0, "inertia": 1.0, "arm_length": 1.0}
    assert make_plant(ODD).params == ODD.as_dict() and plant_params(make_plant(ODD)) == ODD


@pytest.mark.parametrize("drag", [0.0, 0.3])
def test_open_air_plant_block_with_disturbance_inputs(drag):
    from pvtol_design.model.blocks import KERNEL_ATTRIBUTE
    from pvtol_design.model.plant import OPEN_AIR_PARAM_KEYS, make_plant, plant_drag, plant_params

    plant = make_plant(ODD, drag=drag, disturbances=True, name="air")
    kernel = getattr(plant, KERNEL_ATTRIBUTE)
    assert kernel.update is numeric.open_air_rhs_kernel() is generated.open_air_rhs
    assert kernel.param_names == OPEN_AIR_PARAM_KEYS == ("mass", "gravity", "inertia", "arm_length", "drag")
    assert plant.name == "air" and plant.input_labels == list(OPEN_AIR_INPUTS)
    assert plant.params == {**ODD.as_dict(), "drag": drag}
    assert plant_params(plant) == ODD and plant_drag(plant) == drag
    rng = np.random.default_rng(2)
    p5 = numeric.open_air_param_vector(ODD, drag)
    states, inputs = rng.uniform(-2, 2, (6, 9)), rng.uniform(-2, 2, (5, 9))
    np.testing.assert_array_equal(plant.updfcn(0.0, states, inputs, plant.params), numeric.open_air_rhs()(states, inputs, p5))
    np.testing.assert_array_equal(plant.dynamics(0.0, states[:, 0], inputs[:, 0]),
                                  numeric.open_air_rhs()(states[:, 0], inputs[:, 0], p5))


def test_drag_only_plant_block_has_inputs_f_tau_and_zero_disturbances():
    from pvtol_design.model.blocks import KERNEL_ATTRIBUTE
    from pvtol_design.model.plant import OPEN_AIR_PARAM_KEYS, make_plant, plant_drag

    plant = make_plant(ODD, drag=0.4)
    kernel = getattr(plant, KERNEL_ATTRIBUTE)
    assert kernel.update is numeric.drag_only_rhs and kernel.param_names == OPEN_AIR_PARAM_KEYS
    assert plant.input_labels == list(INPUTS) and plant.params["drag"] == 0.4 == plant_drag(plant)
    rng = np.random.default_rng(4)
    p5 = numeric.open_air_param_vector(ODD, 0.4)
    states, inputs = rng.uniform(-2, 2, (6, 9)), rng.uniform(-2, 2, (2, 9))
    full = np.vstack([inputs, np.zeros((3, 9))])
    np.testing.assert_array_equal(plant.updfcn(0.0, states, inputs, plant.params), numeric.open_air_rhs()(states, full, p5))
    # the drag is a parameter: overriding it at simulation time works like the others
    np.testing.assert_array_equal(plant.dynamics(0.0, states[:, 0], inputs[:, 0], params={"drag": 0.0}),
                                  numeric.open_air_rhs()(states[:, 0], full[:, 0], numeric.open_air_param_vector(ODD, 0.0)))


@pytest.mark.parametrize(
    "kwargs, error",
    [(dict(drag=-1.0), ValueError), (dict(drag=float("nan")), ValueError), (dict(drag="0.1"), TypeError),
     (dict(drag=True), TypeError), (dict(disturbances=1), TypeError)],
)
def test_make_plant_rejects_bad_drag_and_disturbances(kwargs, error):
    from pvtol_design.model.plant import make_plant

    with pytest.raises(error, match=next(iter(kwargs))):
        make_plant(**kwargs)


# --- (g) the closed loop ----------------------------------------------------------------------


def _controller():
    from pvtol_design.controllers.algorithms import make_controller

    return make_controller(1, gains=(8, 8, 1, 4))


def test_closed_loop_with_disturbance_inputs_takes_them_after_y_d():
    from pvtol_design.model.plant import make_plant
    from pvtol_design.simulation.closed_loop import closed_loop

    loop = closed_loop(make_plant(ODD, drag=0.2, disturbances=True), _controller())
    assert loop.input_labels == ["y_d", "d_x", "d_y", "d_tau"]
    assert loop.output_labels == list(STATES) + list(INPUTS)
    assert loop.params["drag"] == 0.2
    # without disturbance inputs (drag or not) the loop is unchanged
    assert closed_loop(make_plant(ODD, drag=0.2), _controller()).input_labels == ["y_d"]
    assert closed_loop(make_plant(ODD), _controller()).input_labels == ["y_d"]


def test_closed_loop_disturbances_reach_only_the_plant():
    from pvtol_design.model.plant import make_plant
    from pvtol_design.simulation.closed_loop import closed_loop

    plant = make_plant(ODD, drag=0.2, disturbances=True)
    loop = closed_loop(plant, _controller())
    rng = np.random.default_rng(9)
    state, ext = rng.uniform(-1, 1, 6), np.array([0.5, 0.3, -0.2, 0.1])
    command = loop.output(0.0, state, ext)[6:]
    np.testing.assert_array_equal(loop.dynamics(0.0, state, ext), plant.dynamics(0.0, state, [*command, *ext[1:]]))
    np.testing.assert_array_equal(command, loop.output(0.0, state, [ext[0], 0.0, 0.0, 0.0])[6:])


@pytest.mark.parametrize("disturbances", [True, False], ids=["disturbed", "drag-only"])
def test_fused_open_air_loop_integrates_like_python_control(disturbances):
    """A constant disturbance as the fused loop's ext vector (y_d, d_x, d_y, d_tau), solve_ivp
    RK45 at rtol 1e-9, against python-control's input_output_response with the same constant
    inputs and rtol: the right-hand sides agree to rounding, so the runs agree far below the
    integration error."""
    import control as ct

    from pvtol_design.model.plant import make_plant
    from pvtol_design.simulation import fast, integrate
    from pvtol_design.simulation.closed_loop import closed_loop

    system = closed_loop(make_plant(drag=0.35, disturbances=disturbances), _controller())
    loop = fast.fuse(system)
    assert loop.native and loop.input_labels == tuple(system.input_labels)
    ext = np.array([1.0, 0.1, -0.1, 0.02])[: system.ninputs]
    x0 = np.array([0.5, 0.0, -0.2, 0.1, 0.1, 0.0])
    p = loop.param_vector()
    t = np.linspace(0.0, 10.0, 51)
    rng = np.random.default_rng(1)
    for state in rng.uniform(-1, 1, (5, 6)):
        np.testing.assert_allclose(loop.rhs(0.0, state, ext, p), system.dynamics(0.0, state, ext), rtol=1e-14, atol=1e-14)
    ys, n_out, t_end, status = fast.integrate_dense(loop, x0, t, ext, p, rtol=1e-9, atol=1e-12, bound=1e6,
                                                     accelerator="numpy")
    assert (n_out, t_end, status) == (t.size, 10.0, integrate.OK)
    ref = ct.input_output_response(system, t, np.tile(ext[:, None], (1, t.size)), x0,
                                   solve_ivp_method="RK45", solve_ivp_kwargs=dict(rtol=1e-9, atol=1e-12))
    np.testing.assert_allclose(ys, ref.states.T, rtol=0, atol=1e-9)
    if disturbances:  # the disturbance moved the vehicle: it was not fed zeros
        calm = fast.integrate_dense(loop, x0, t, np.array([1.0, 0.0, 0.0, 0.0]), p, rtol=1e-9, atol=1e-12,
                                    bound=1e6, accelerator="numpy")[0]
        assert np.abs(calm[-1] - ys[-1]).max() > 0.05


@pytest.mark.skipif(not __import__("pvtol_design.model.blocks", fromlist=["HAVE_NUMBA"]).HAVE_NUMBA,
                    reason="numba is not installed")
def test_numba_compiles_the_drag_only_kernel_that_calls_the_open_air_kernel():
    """`numeric.drag_only_rhs` calls `generated.open_air_rhs`: both are registered with numba at
    import of `numeric`, so the compiled loop module (which imports the former by name) compiles."""
    from pvtol_design.model.plant import make_plant
    from pvtol_design.simulation import fast
    from pvtol_design.simulation.closed_loop import closed_loop

    loop = fast.fuse(closed_loop(make_plant(drag=0.35), _controller()))
    x0, t, ext, p = np.array([0.5, 0.0, -0.2, 0.1, 0.1, 0.0]), np.linspace(0.0, 10.0, 11), np.ones(1), loop.param_vector()
    kwargs = dict(rtol=1e-9, atol=1e-12, bound=1e6)
    compiled = fast.integrate_dense(loop, x0, t, ext, p, accelerator="numba", **kwargs)
    plain = fast.integrate_dense(loop, x0, t, ext, p, accelerator="numpy", **kwargs)
    assert compiled[1:] == plain[1:]
    np.testing.assert_allclose(compiled[0], plain[0], rtol=0, atol=1e-9)  # same step control, rounding apart
