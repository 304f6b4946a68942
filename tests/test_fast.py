"""The fused closed loop (pvtol_design.simulation.fast) and its RK45 integrators (pvtol_design.simulation.integrate).

References are outside the code under test: python-control's own evaluation of the same
interconnected system (`dynamics`, `output`, `input_output_response`), and
`scipy.integrate.solve_ivp` (method RK45, whose step control the integrators copy).
"""

from __future__ import annotations

import math
import warnings

import control as ct
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from pvtol_design.controllers.algorithms import CONTROLLER_INPUTS, algorithm1_law, controller_law, make_controller
from pvtol_design.model.blocks import HAVE_NUMBA
from pvtol_design.model.params import PVTOLParams
from pvtol_design.model.plant import make_plant
from pvtol_design.simulation import fast, integrate
from pvtol_design.simulation.closed_loop import closed_loop
from pvtol_design.simulation.scenarios import paper_scenario
from pvtol_design.simulation.simulate import simulate

needs_numba = pytest.mark.skipif(not HAVE_NUMBA, reason="numba is not installed")
PARAMS = PVTOLParams(mass=1.3, gravity=9.81, inertia=0.2, arm_length=0.4)


def _system(algorithm, plant_params=PVTOLParams(), ctrl_params=PVTOLParams()):
    return closed_loop(make_plant(plant_params), make_controller(algorithm, params=ctrl_params))


@pytest.mark.parametrize("algorithm", [1, 2, 3])
def test_fused_rhs_and_outputs_equal_python_controls_evaluation(algorithm):
    """The generated function and `InterconnectedSystem.dynamics/output` on random states,
    with a plant unlike the controller's nominal model (so every parameter is exercised)."""
    system = _system(algorithm, PARAMS, PVTOLParams(mass=1.1, gravity=9.7, inertia=0.25, arm_length=0.35))
    loop = fast.fuse(system)
    assert loop.native and loop.state_labels == tuple(system.state_labels)
    p = loop.param_vector()
    rng = np.random.default_rng(algorithm)
    states = rng.uniform(-1.2, 1.2, size=(6, 25))
    y_d = rng.uniform(-5, 5, size=25)
    for k in range(states.shape[1]):
        u = np.array([y_d[k]])
        np.testing.assert_allclose(loop.rhs(0.0, states[:, k], u, p), system.dynamics(0.0, states[:, k], u),
                                   rtol=1e-13, atol=1e-13)
        np.testing.assert_allclose(loop.outputs(0.0, states[:, k], u, p), system.output(0.0, states[:, k], u),
                                   rtol=1e-13, atol=1e-13)
    # N states side by side give the same columns
    batch = loop.rhs(0.0, states, y_d[None, :], p[:, None])
    single = np.column_stack([loop.rhs(0.0, states[:, k], y_d[k:k + 1], p) for k in range(25)])
    np.testing.assert_allclose(batch, single, rtol=1e-15, atol=0)


def test_parameter_labels_name_the_plant_and_controller_entries():
    loop = fast.fuse(_system(3, PARAMS))
    assert loop.param_labels[:4] == ("pvtol.mass", "pvtol.gravity", "pvtol.inertia", "pvtol.arm_length")
    np.testing.assert_array_equal(loop.params[:4], [1.3, 9.81, 0.2, 0.4])
    assert "alg3_controller.ctrl_c" in loop.param_labels
    assert loop.singular_state == loop.state_labels.index("pvtol_theta")
    # python-control style overrides by key
    p = loop.param_vector({"mass": 2.0})
    assert p[0] == 2.0 and p[loop.param_labels.index("alg3_controller.ctrl_mass")] == 1.0


@pytest.mark.parametrize(("algorithm", "t_final"), [(1, None), (2, 40.0), (3, 40.0)])
def test_fast_backend_matches_python_control_on_the_paper_scenarios(algorithm, t_final):
    """Issue 4 item 1: both back ends' states within 1e-7, from the paper's initial states
    (secs 2.1.1, 2.2.1, 2.3.1; Algorithms 2 and 3 over their first 40 s: python-control
    takes ~10-20 s for the full 1000-1500 s)."""
    reference = simulate(algorithm=algorithm, t_final=t_final, backend="python-control", dt=0.1)
    fused = simulate(algorithm=algorithm, t_final=t_final, backend="fast", dt=0.1)
    assert reference.status == fused.status == "ok"
    np.testing.assert_array_equal(fused.t, reference.t)
    np.testing.assert_allclose(fused.states, reference.states, rtol=0, atol=1e-7)
    np.testing.assert_allclose(fused.outputs, reference.outputs, rtol=0, atol=1e-7)


@needs_numba
@pytest.mark.parametrize(("algorithm", "atol"), [(1, 1e-9), (3, 1e-7)])
def test_numba_and_numpy_accelerators_agree_on_the_paper_scenarios(algorithm, atol):
    """Full paper scenarios (30 s and 1500 s): compiled RK45 vs solve_ivp on the fused numpy RHS.

    The same step control, but not bit for bit the same steps: the error estimate is a
    difference of nearly equal stage sums, so rounding differences (numba vs numpy
    arithmetic) move it by ~1e-16 / rtol relative, and the step sizes drift apart. Over
    Algorithm 3's 1500 s (x up to ~35 m) the states differ by ~5e-8, within the issue's 1e-7.
    """
    compiled = simulate(algorithm=algorithm, accelerator="numba", dt=0.5)
    plain = simulate(algorithm=algorithm, accelerator="numpy", dt=0.5)
    assert compiled.status == plain.status == "ok"
    np.testing.assert_allclose(compiled.states, plain.states, rtol=0, atol=atol)


def _alg1_loop():
    loop = fast.fuse(_system(1))
    return loop, loop.param_vector()


def test_rk45_batch_takes_the_same_steps_as_solve_ivp():
    """The right-hand side is evaluated at the same times as by scipy's RK45 (initial step,
    stages, rejections), and every trajectory of a batch ends where solve_ivp ends.

    At rtol 1e-5 rounding differences stay at rounding level (the error estimate's
    cancellation amplifies them by ~1/rtol, see the accelerator test above)."""
    loop, p = _alg1_loop()
    rng = np.random.default_rng(0)
    x0s = np.column_stack([rng.uniform(-1, 1, 8), rng.uniform(-0.2, 0.2, 8), rng.uniform(0, 2, 8),
                           rng.uniform(-0.2, 0.2, 8), rng.uniform(-0.2, 0.2, 8), rng.uniform(-0.2, 0.2, 8)])
    ext = np.ones(1)
    ours, theirs = [], []

    def recorded(t, y, *args):
        ours.append(float(np.ravel(t)[0]))
        return loop.rhs(t, y, *args)

    def reference(t, x):
        theirs.append(float(t))
        return loop.rhs(t, x, ext, p)

    integrate.rk45_batch(recorded, x0s[:1].T, 12.0, args=(ext[:, None], p[:, None]), rtol=1e-5, atol=1e-8)
    sol = solve_ivp(reference, (0, 12.0), x0s[0], method="RK45", rtol=1e-5, atol=1e-8)
    assert len(ours) == len(theirs) == sol.nfev
    np.testing.assert_allclose(ours, theirs, rtol=1e-10, atol=1e-15)

    y_end, t_end, status = integrate.rk45_batch(
        loop.rhs, x0s.T, 12.0, args=(np.ones((1, 8)), np.tile(p[:, None], (1, 8))), rtol=1e-5, atol=1e-8, bound=1e6,
    )
    assert np.all(status == integrate.OK) and np.all(t_end == 12.0)
    for k in range(8):
        sol = solve_ivp(lambda t, x: loop.rhs(t, x, ext, p), (0, 12.0), x0s[k], method="RK45", rtol=1e-5, atol=1e-8)
        np.testing.assert_allclose(y_end[:, k], sol.y[:, -1], rtol=1e-10, atol=1e-12)


def test_rk45_batch_stops_diverging_and_checked_trajectories_where_they_leave():
    loop, p = _alg1_loop()
    x0s = np.array([[0.1, 0, 1, 0, 0.1, 0], [10.0, 0, 1, 0, 1.5, 0], [0, 0, 1, 0, 0, 0]]).T
    codes = []

    def check(y):
        codes.append(y.shape[1])
        return np.where(np.abs(y[4]) > 2.0, integrate.SINGULAR, 0)

    y_end, t_end, status = integrate.rk45_batch(loop.rhs, x0s, 30.0, args=(np.ones((1, 3)), p[:, None]),
                                                rtol=1e-6, atol=1e-9, check=check, bound=1e4)
    assert list(status) == [integrate.OK, integrate.SINGULAR, integrate.OK]
    assert abs(y_end[4, 1]) > 2.0 and t_end[1] < 30.0
    assert max(codes) == 3 and min(codes) < 3  # finished trajectories are no longer advanced


def test_integrators_accept_an_empty_interval_like_solve_ivp():
    """t_final = 0: no step, the initial state back, no 0/0 (scipy returns a zero initial step)."""
    loop, p = _alg1_loop()
    x0 = np.array([[0.1, 0.2, 0.1, 0.2, 0.1, 0.12]]).T
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        y_end, t_end, status = integrate.rk45_batch(loop.rhs, x0, 0.0, args=(np.ones((1, 1)), p[:, None]))
    np.testing.assert_array_equal(y_end, x0)
    assert t_end[0] == 0.0 and status[0] == integrate.OK


def test_batch_final_states_equal_the_dense_runs_last_samples_numpy():
    loop, p = _alg1_loop()
    x0s = np.array([[0.1, 0.2, 0.1, 0.2, 0.1, 0.12], [2.0, 0, 1, 0, -0.3, 0.1], [-3.0, 0.5, 0, 0, 0.2, 0]])
    y_end, _, status = fast.integrate_many(loop, x0s, 20.0, np.ones((3, 1)), np.tile(p, (3, 1)),
                                           rtol=1e-8, atol=1e-10, bound=1e4, accelerator="numpy")
    assert np.all(status == integrate.OK)
    for k in range(3):
        ys, n_out, t_end, code = fast.integrate_dense(loop, x0s[k], np.linspace(0, 20.0, 41), np.ones(1), p,
                                                      rtol=1e-8, atol=1e-10, bound=1e4, accelerator="numpy")
        assert (n_out, t_end, code) == (41, 20.0, integrate.OK)
        np.testing.assert_allclose(ys[-1], y_end[k], rtol=1e-10, atol=1e-12)


@needs_numba
def test_compiled_batch_equals_compiled_dense_and_numpy_batch():
    """integrate_many with numba (in parallel) against the compiled dense run and the numpy
    batch, on Algorithm 3 (the paper's initial state and two others, 60 s); also t_final = 0."""
    loop = fast.fuse(_system(3))
    p = loop.param_vector()
    x0s = np.array([paper_scenario(3).x0, (1.0, 0, 15, 0, 0.5, 0), (-2.0, 0.3, 25, -1, -0.8, 0.4)])
    exts, ps = np.full((3, 1), 20.0), np.tile(p, (3, 1))
    compiled = fast.integrate_many(loop, x0s, 60.0, exts, ps, rtol=1e-8, atol=1e-10, bound=1e4, accelerator="numba")
    plain = fast.integrate_many(loop, x0s, 60.0, exts, ps, rtol=1e-8, atol=1e-10, bound=1e4, accelerator="numpy")
    np.testing.assert_array_equal(compiled[2], plain[2])
    # the same step control; rounding drifts the step sizes apart (see above): tolerance level
    np.testing.assert_allclose(compiled[0], plain[0], rtol=1e-7, atol=1e-7)
    for k in range(3):
        ys, n_out, _, _ = fast.integrate_dense(loop, x0s[k], np.array([0.0, 30.0, 60.0]), exts[k], p,
                                               rtol=1e-8, atol=1e-10, bound=1e4, accelerator="numba")
        np.testing.assert_allclose(ys[n_out - 1], compiled[0][k], rtol=1e-12, atol=1e-13)
    y_end, t_end, status = fast.integrate_many(loop, x0s, 0.0, exts, ps, rtol=1e-8, atol=1e-10, bound=1e4,
                                               accelerator="numba")
    np.testing.assert_array_equal(y_end, x0s)
    assert np.all(t_end == 0.0) and np.all(status == integrate.OK)


def _foreign_algorithm1():
    """Algorithm 1 as a plain python-control block (no kernel): same law, another route."""
    reference = make_controller(1)
    law, p = controller_law(reference)

    def outfcn(t, x, u, params):
        return law(np.asarray(u[:6]), u[6], p)

    return ct.nlsys(None, outfcn, name="foreign", inputs=list(CONTROLLER_INPUTS), outputs=["f", "tau"])


def test_a_foreign_block_falls_back_to_numpy_and_gives_the_same_run():
    foreign = _foreign_algorithm1()
    loop = fast.fuse(closed_loop(make_plant(), foreign))
    assert not loop.native
    assert fast.resolve_accelerator("auto", loop) == "numpy"
    if HAVE_NUMBA:
        with pytest.raises(ValueError, match="needs blocks made by pvtol_design"):
            fast.resolve_accelerator("numba", loop)
    with pytest.raises(ValueError, match="batch integration needs blocks made by pvtol_design"):
        fast.integrate_many(loop, np.zeros((1, 6)), 1.0, np.ones((1, 1)), np.zeros((1, 0)), rtol=1e-6,
                            atol=1e-9, bound=1e4)
    scenario = paper_scenario(1)
    run = simulate(foreign, x0=scenario.x0, y_d=scenario.y_d, t_final=10.0, dt=0.1)
    ours = simulate(algorithm=1, t_final=10.0, dt=0.1, accelerator="numpy")
    assert run.status == "ok" and run.backend == "fast"
    np.testing.assert_allclose(run.states, ours.states, rtol=0, atol=1e-10)
    np.testing.assert_allclose(algorithm1_law(np.array(scenario.x0), 1.0, controller_law(make_controller(1))[1]),
                               run.outputs[6:8, 0], rtol=1e-12)


def test_singular_limit_is_half_pi_minus_the_margin():
    from pvtol_design.model.blocks import SINGULAR_MARGIN

    assert fast.SINGULAR_LIMIT == pytest.approx(math.pi / 2 - SINGULAR_MARGIN, abs=0)
    loop = fast.fuse(_system(2))
    y = np.zeros((6, 3))
    y[4] = [0.0, fast.SINGULAR_LIMIT, -1.6]
    assert list(loop.check(y)) == [0, integrate.SINGULAR, integrate.SINGULAR]
    assert list(fast.fuse(_system(1)).check(y)) == [0, 0, 0]  # Algorithm 1 does not divide by cos
