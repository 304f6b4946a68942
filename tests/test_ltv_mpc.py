"""The MPC relinearized about its predicted trajectory (issue 18 item 2, `controllers.ltv_mpc`).

References: the same QP assembled here from the hand-written model of `tests/reference_model.py`
(its RK4 rollout, its Jacobian, the input matrix written out, scipy's expm, the Riccati P from
python-control's dlqr) and solved by cvxpy + Clarabel; near hover the LTV and the hover MPC
differ by O(|z|^2) (the relinearization's own order); on the nonlinear plant the commands stay
within the limits and the closed-loop cost is below the hover MPC's, as `benchmarks/ltv_mpc.py`
measures.
"""

from __future__ import annotations

import math

import control as ct
import numpy as np
import pytest
import scipy.linalg

from pvtol_design.controllers.ltv_mpc import LTVMPC
from pvtol_design.controllers.mpc import SLACK_CURVATURE, LinearMPC, MPCLimits, mpc_design
from pvtol_design.controllers.mpc_block import make_mpc_controller
from pvtol_design.model.params import PVTOLParams
from tests import reference_model as ref

PARAMS = [PVTOLParams(), PVTOLParams(mass=2.0, gravity=9.81, inertia=0.3, arm_length=0.5)]


def _input_matrix(x, prm):
    """d rhs / d (f, tau) at x, from eqs 1-3 (the rhs is affine in f and tau)."""
    m, inertia, arm = prm.mass, prm.inertia, prm.arm_length
    s, c = math.sin(x[4]), math.cos(x[4])
    b = np.zeros((6, 2))
    b[1] = [s / m, -c / (m * arm)]
    b[3] = [c / m, s / (m * arm)]
    b[5, 1] = 1.0 / inertia
    return b


def _reference_plan(prm, limits, ts, horizon, q, r, x0, y_d, penalty, u_bar=None, previous=None):
    """The LTV step about the moves `u_bar` (default hover), assembled from the reference model
    and solved by Clarabel: the optimal moves (N, 2)."""
    import cvxpy as cp

    mg = prm.mass * prm.gravity
    u_bar = np.tile([mg, 0.0], (horizon, 1)) if u_bar is None else u_bar
    xs = [np.asarray(x0, dtype=float)]
    for k in range(horizon):  # the rollout: RK4, two steps per period, no drag, no wind
        x = xs[-1]
        for _ in range(2):
            x = ref.rk4(x, u_bar[k, 0], u_bar[k, 1], np.zeros((3, 3)), 0.0, ts / 2, prm)
        xs.append(x)
    a_h, b_h = ref.hover_model(0.0, prm)
    disc = ct.c2d(ct.ss(a_h, b_h, np.eye(6), np.zeros((6, 2))), ts, method="zoh")
    p = ct.dlqr(disc.A, disc.B, q, r)[1]
    du = cp.Variable((horizon, 2))
    dz = [np.zeros(6)]
    slack = cp.Variable(horizon, nonneg=True)
    goal = np.array([0, 0, y_d, 0, 0, 0.0])
    cost = penalty * cp.sum(slack) + SLACK_CURVATURE * cp.sum_squares(slack)
    angles = np.linspace(-limits.gimbal_max, limits.gimbal_max, limits.sides + 1)
    mid, half = (angles[1:] + angles[:-1]) / 2, (angles[1] - angles[0]) / 2
    cons = []
    for k in range(horizon):
        block = np.zeros((8, 8))
        block[:6, :6] = ref.jacobian(xs[k], u_bar[k, 0], u_bar[k, 1], 0.0, prm) * ts
        block[:6, 6:] = _input_matrix(xs[k], prm) * ts
        e = scipy.linalg.expm(block)
        dz.append(e[:6, :6] @ dz[-1] + e[:6, 6:] @ du[k])
        z = xs[k + 1] + dz[-1] - goal
        u = u_bar[k] + du[k]
        # z_1..z_{N-1} weighted by Q and z_N by P (z_0 is fixed: the same argmin)
        cost += cp.quad_form(z, p if k == horizon - 1 else q) + cp.quad_form(u - [mg, 0.0], r)
        f, t = u[0], u[1] / prm.arm_length
        cons += [math.cos(c) * f + math.sin(c) * t <= limits.thrust_max * math.cos(half) for c in mid]
        cons += [cp.abs(t) <= math.tan(limits.gimbal_max) * f, f >= limits.f_min]
        cons.append(cp.abs(z[4]) <= limits.theta_max + slack[k])
        last = (u_bar[k - 1, 0] + du[k - 1, 0]) if k else (mg if previous is None else previous[0])
        cons.append(cp.abs(u[0] - last) <= limits.thrust_rate * ts)
    cp.Problem(cp.Minimize(cost), cons).solve(solver=cp.CLARABEL, tol_gap_abs=1e-10, tol_gap_rel=1e-10,
                                              tol_feas=1e-10)
    return u_bar + du.value


@pytest.mark.parametrize("params", [PARAMS[0], pytest.param(PARAMS[1], marks=pytest.mark.slow)],
                         ids=["paper", "general"])
def test_two_steps_equal_the_qp_assembled_from_the_reference_model(params):
    """Tilted states far from hover, limits (thrust polygon, gimbal, thrust rate, soft tilt)
    active: the first move of a fresh LTV MPC, and the
    second (about its own previous plan shifted by one period), equal the reference assembly's
    to solver tolerance (Clarabel stops at 1e-10 gaps; the moves are O(m g) and the QP's vertex
    conditioning costs about 1e4: 1e-6 m g)."""
    mg = params.mass * params.gravity
    ts, horizon = 0.05, 10
    limits = MPCLimits(thrust_max=1.5 * mg, gimbal_max=math.radians(12), theta_max=0.3, sides=12,
                       thrust_rate=3 * mg)
    q, r = np.diag([1.0, 1.0, 2.0, 1.0, 5.0, 1.0]), np.diag([1.0, 0.5])
    design = mpc_design(params, sample_time=ts, horizon=horizon, state_weight=q, input_weight=r, limits=limits,
                        soft_penalty=50.0)
    rng = np.random.default_rng(23)
    for _ in range(2):
        x0 = np.array([1.0, 0.3, 0.5, 0.4, 0.35, 0.5]) * rng.uniform(0.5, 1.5, 6)
        mpc = LTVMPC(design)
        plan = _reference_plan(params, limits, ts, horizon, q, r, x0, 2.0, 50.0)
        np.testing.assert_allclose(mpc.command(x0, 2.0), plan[0], rtol=0, atol=1e-6 * mg)
        x1 = x0 * (1 + 0.01 * rng.standard_normal(6))  # the next measured state
        applied, shifted = plan[0], np.vstack([plan[1:], plan[-1:]])
        plan = _reference_plan(params, limits, ts, horizon, q, r, x1, 2.0, 50.0, u_bar=shifted, previous=applied)
        np.testing.assert_allclose(mpc.command(x1, 2.0, previous=applied), plan[0], rtol=0, atol=1e-6 * mg)


def test_near_hover_it_differs_from_the_hover_mpc_at_second_order():
    """Without limits the two MPCs solve QPs whose models differ by O(|z|) about a trajectory
    O(|z|) from hover: their first moves differ by O(|z|^2); halving z quarters the difference
    (ratio within 3.5..4.5) and at |z| = 1e-3 it is below 1e-5."""
    design = mpc_design(sample_time=0.05, horizon=15)
    direction = np.array([0.6, -0.3, 0.5, 0.2, 0.8, -0.4])
    hover = np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
    diffs = []
    for scale in (4e-3, 2e-3, 1e-3):
        state = hover + scale * direction
        diffs.append(np.abs(LTVMPC(design).command(state, 1.0) - LinearMPC(design).command(state, 1.0)).max())
    assert 3.5 < diffs[0] / diffs[1] < 4.5 and 3.5 < diffs[1] / diffs[2] < 4.5, diffs
    assert diffs[2] < 1e-5


@pytest.mark.slow
def test_on_the_climb_it_stays_within_the_limits_and_costs_less_than_the_hover_mpc():
    """Algorithm 3's climb within F <= 1.5 N and |gamma| <= 10 deg, 60 s, DOP853 between
    samples (`test_mpc._climb`): F and gamma within 1e-9 relative of their limits, the limits
    reached, and the closed-loop cost sum z'Qz + v'Rv below the hover MPC's on the same run."""
    from tests.test_mpc import _climb

    params = PVTOLParams()
    limits = MPCLimits(thrust_max=1.5, gimbal_max=math.radians(10), theta_max=0.3)
    design = mpc_design(params, sample_time=0.05, horizon=20, limits=limits)
    costs = []
    for controller in (LTVMPC(design), LinearMPC(design)):
        commands, states = _climb(controller, params, [0.4, 0.1, 0.3, 0.2, 0.1, 0.5], 20.0, 60.0)
        z = states - [0, 0, 20.0, 0, 0, 0]
        v = commands - [1.0, 0.0]
        costs.append(float(np.einsum("ki,ij,kj->", z, design.q, z) + np.einsum("ki,ij,kj->", v, design.r, v)))
        if isinstance(controller, LTVMPC):
            thrust = np.hypot(commands[:, 0], commands[:, 1])
            gamma = np.arctan2(commands[:, 1], commands[:, 0])
            assert thrust.max() <= 1.5 * (1 + 1e-9) and thrust.max() > 1.5 * 0.99
            assert np.abs(gamma).max() <= math.radians(10) * (1 + 1e-9)
            assert np.abs(gamma).max() > math.radians(10) * 0.999
    assert costs[0] < costs[1], costs


def test_the_block_and_bad_arguments():
    block = make_mpc_controller(relinearize=True)
    assert isinstance(block.pvtol_mpc.solver, LTVMPC) and block.pvtol_mpc.kind == "mpc"
    with pytest.raises(ValueError, match="relinearize applies to the linear MPC"):
        make_mpc_controller(relinearize=True, nonlinear=True)
    with pytest.raises(TypeError, match="relinearize must be True or False"):
        make_mpc_controller(relinearize="yes")
    with pytest.raises(ValueError, match="gimbal rate limit needs f_min > 0"):
        LTVMPC(mpc_design(limits=MPCLimits(gimbal_rate=0.5)))
    with pytest.raises(ValueError, match="substeps"):
        LTVMPC(mpc_design(), substeps=0)


@pytest.mark.parametrize("argv, message", [
    (["--algorithm", "nmpc", "--relinearize"], "--relinearize applies to --algorithm mpc"),
    (["--algorithm", "1", "--relinearize"], "--relinearize applies to --algorithm mpc or nmpc only"),
])
def test_the_cli_refuses_relinearize_elsewhere(capsys, argv, message):
    from pvtol_design.cli import app as cli

    assert cli.main(["simulate", *argv, "--t-final", "1"]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.splitlines()) == 1


def test_the_cli_flies_it_and_says_so(capsys):
    """simulate --relinearize: the JSON says it and the run equals the API's block simulated
    directly (same sampled-data machinery) to rounding."""
    import json

    from pvtol_design.cli import app as cli
    from pvtol_design.simulation.simulate import simulate

    assert cli.main(["simulate", "--algorithm", "mpc", "--relinearize", "--t-final", "3", "--dt", "0.05",
                     "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["mpc"]["relinearize"] is True
    block = make_mpc_controller(relinearize=True, limits=MPCLimits(theta_max=0.3))
    direct = simulate(block, x0=[0.1, 0.2, 0.1, 0.2, 0.1, 0.12], y_d=1.0, t_final=3.0, dt=0.05)
    final = [out["final_state"][k] for k in ("x", "xdot", "y", "ydot", "theta", "thetadot")]
    np.testing.assert_allclose(final, direct.states[:, -1], rtol=0, atol=1e-12)


def test_on_the_climb_the_rate_limits_hold_on_every_applied_move():
    """5 s of the climb with thrust rate 2 N/s and gimbal rate 20 deg/s: every applied move
    changes f by at most 2 Ts and the angle by at most 20 deg Ts (1e-9 relative), both reached."""
    from tests.test_mpc import _climb

    params = PVTOLParams()
    rate, thrust_rate = math.radians(20), 2.0
    limits = MPCLimits(thrust_max=1.5, gimbal_max=math.radians(10), theta_max=0.3, thrust_rate=thrust_rate,
                       gimbal_rate=rate, f_min=0.05)
    commands, states = _climb(LTVMPC(mpc_design(params, limits=limits)), params, [0.4, 0.1, 0.3, 0.2, 0.1, 0.5],
                              20.0, 5.0)
    start = np.array([[1.0, 0.0]])  # hover: the last command assumed before the first
    steps = np.abs(np.diff(np.vstack([start, commands]), axis=0))
    gamma = np.arctan2(commands[:, 1], commands[:, 0])
    turns = np.abs(np.diff(np.concatenate([[0.0], gamma])))
    assert steps[:, 0].max() <= thrust_rate * 0.05 * (1 + 1e-9) and steps[:, 0].max() > thrust_rate * 0.05 * 0.999
    assert turns.max() <= rate * 0.05 * (1 + 1e-9) and turns.max() > rate * 0.05 * 0.999
