"""Flying an optimized transfer (`controllers.transfer_flight`) and the plan as a reference
(`trajopt.Transfer.inputs`, `Transfer.reference`), against references that share no code with
the package:

- a plain RK4 loop written here on the hand-written eqs 1-3 (`tests/reference_model.rhs`);
- the package's own flat tracking controller (`tracking.make_tracking_controller`, numba-style
  kernels on polynomial flat outputs), which the reference-driven law must equal on a flat plan;
- the tracking MPC's QP written again in cvxpy (states as variables, the thrust polygon's
  chords and the gimbal cone written out from their definitions) and solved by Clarabel;
- the discrete LQR gain from scipy's expm discretization and DARE.

Tolerances: IPOPT solves the plan to tol 1e-9 with no bound relaxation, so the node equations
(RK4, 2 substeps) hold to ~1e-10; the same RK4 scheme here differs from CasADi's only by
rounding, hence 1e-8. A finer RK4 differs from the nodes by the plan's discretization error,
estimated by step doubling (Richardson: err(h) ~ 16/15 |x_h - x_h/2|). The cubic Hermite
reference has error O(h^4): halving h must divide it by ~16 (accepted 10 to 24: the
leading-term ratio, not a tuned bound). DAQP solves the condensed QP exactly (active set,
rounding ~1e-12 on moves of order 1) and Clarabel to 1e-10 gap, so the first moves agree to
1e-6 (the QP's Hessian has condition ~1e6: sqrt(1e-10 * 1e6) ... to 1e-7 in practice, 1e-6
accepted). The unconstrained MPC equals u_ref - K e to 1e-8 (DARE to rounding, a 40 x 40
Cholesky at condition ~1e6: 1e-10).
"""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
import reference_model as ref
import scipy.linalg

from pvtol_design.cli import app as cli
from pvtol_design.cli import optimize as optimize_cli
from pvtol_design.controllers import transfer_flight as tf
from pvtol_design.controllers.mpc import SLACK_CURVATURE
from pvtol_design.controllers.trajopt import Transfer, TransferLimits, optimize_transfer
from pvtol_design.model.params import PVTOLParams

ODD = PVTOLParams(mass=1.5, gravity=9.81, inertia=0.2, arm_length=0.4)


def _rk4(x, t0, t1, steps, inputs, prm):
    """x(t1) from x(t0) by `steps` classical RK4 steps; inputs(t) -> (f, tau)."""
    x = np.array(x, dtype=float)
    h = (t1 - t0) / steps
    zero = (0.0, 0.0, 0.0)
    for j in range(steps):
        t = t0 + j * h

        def rhs(s, time):
            f, tau = inputs(time)
            return ref.rhs(s, f, tau, zero, 0.0, prm)

        k1 = rhs(x, t)
        k2 = rhs(x + h / 2 * k1, t + h / 2)
        k3 = rhs(x + h / 2 * k2, t + h / 2)
        k4 = rhs(x + h * k3, t + h)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


def _fly_nodes(transfer, substeps):
    """The plan's inputs (`Transfer.inputs`) integrated interval by interval from its first node."""
    inputs = lambda t: tuple(float(v) for v in transfer.inputs(t))  # noqa: E731
    out = [transfer.states[:, 0]]
    for k in range(transfer.time.size - 1):
        out.append(_rk4(out[-1], transfer.time[k], transfer.time[k + 1], substeps, inputs, transfer.params))
    return np.array(out).T


@pytest.fixture(scope="module")
def min_time():
    limits = TransferLimits(thrust_max=1.5, gimbal_max=math.radians(10), thrust_rate=2.0, gimbal_rate=math.radians(30))
    return optimize_transfer((0, 1), (2, 2), limits=limits, intervals=30)


@pytest.fixture(scope="module")
def min_effort():
    limits = TransferLimits(thrust_max=1.3 * ODD.mass * ODD.gravity, gimbal_max=math.radians(15))
    return optimize_transfer((0, 1), (1.5, 0.5), params=ODD, limits=limits, mode="min-effort", duration=4.0,
                             intervals=24)


# ---------------------------------------------------------------------------------------
# the plan's inputs and states


@pytest.mark.parametrize("name", ["min_time", "min_effort"])
def test_plan_inputs_flown_by_the_plans_rk4_scheme_reproduce_its_nodes(request, name):
    transfer = request.getfixturevalue(name)
    assert transfer.success
    flown = _fly_nodes(transfer, 2)  # the optimizer's scheme: 2 RK4 substeps per interval
    assert np.max(np.abs(flown - transfer.states)) < 1e-8


@pytest.mark.parametrize("name", ["min_time", "min_effort"])
def test_plan_inputs_flown_accurately_reproduce_the_nodes_to_the_discretization_error(request, name):
    transfer = request.getfixturevalue(name)
    fine, finer = _fly_nodes(transfer, 32), _fly_nodes(transfer, 64)
    assert np.max(np.abs(fine - finer)) < 1e-9  # 32 substeps are converged
    x2, x4 = _fly_nodes(transfer, 2), _fly_nodes(transfer, 4)
    # Richardson: the 2-substep scheme's error is ~16/15 |x2 - x4|; the plan is that scheme's solution
    # (to 1e-8, test above), the factor 2 covers the next term of the expansion
    estimate = 16 / 15 * np.max(np.abs(x2 - x4))
    assert np.max(np.abs(fine - transfer.states)) <= 2 * estimate + 1e-8
    assert estimate > 0


def _synthetic_transfer(nodes, params=ODD, duration=3.0):
    """A Transfer whose nodes lie on the exact solution for F, gamma linear between them
    (not an optimizer's: the test's own RK4 at 200 substeps per interval)."""
    t = np.linspace(0.0, duration, nodes)
    weight = params.mass * params.gravity
    thrust = weight * (1.0 + 0.2 * np.sin(1.3 * t))
    gamma = 0.15 * np.sin(2.1 * t + 0.3)
    probe = Transfer(time=t, states=np.zeros((6, nodes)), thrust=thrust, gamma=gamma, duration=duration, effort=0.0,
                     mode="min-effort", status="synthetic", success=True, solve_time=0.0, end_error=0.0,
                     params=params, limits=TransferLimits())
    inputs = lambda s: tuple(float(v) for v in probe.inputs(s))  # noqa: E731
    states = [np.array([0.3, 0.1, 1.0, -0.2, 0.05, 0.1])]
    for k in range(nodes - 1):
        states.append(_rk4(states[-1], t[k], t[k + 1], 200, inputs, params))
    return dataclasses.replace(probe, states=np.array(states).T), inputs


def _midpoint_error(nodes):
    transfer, inputs = _synthetic_transfer(nodes)
    worst = 0.0
    for k in range(nodes - 1):
        a, b = transfer.time[k], transfer.time[k + 1]
        exact = _rk4(transfer.states[:, k], a, (a + b) / 2, 100, inputs, transfer.params)
        worst = max(worst, float(np.max(np.abs(transfer.reference((a + b) / 2)[0][:, 0] - exact))))
    return transfer, worst


def test_reference_passes_through_the_nodes_and_converges_at_fourth_order():
    transfer, coarse = _midpoint_error(11)
    states, inputs = transfer.reference(transfer.time)
    assert np.max(np.abs(states - transfer.states)) < 1e-13
    assert np.allclose(inputs, [transfer.thrust * np.cos(transfer.gamma),
                                ODD.arm_length * transfer.thrust * np.sin(transfer.gamma)], rtol=1e-13, atol=1e-13)
    _, fine = _midpoint_error(21)
    assert 10 < coarse / fine < 24  # O(h^4): 16 at leading order
    held, _ = transfer.reference([-1.0, transfer.duration + 2.0])
    assert np.allclose(held[:, 0], transfer.states[:, 0], rtol=1e-13, atol=1e-13)
    assert np.allclose(held[:, 1], transfer.states[:, -1], rtol=1e-13, atol=1e-13)


# ---------------------------------------------------------------------------------------
# the tracking law on a reference


def test_reference_tracking_law_equals_the_flat_tracking_controller_on_a_flat_plan():
    from pvtol_design.controllers.tracking import make_tracking_controller
    from pvtol_design.model.flat import plan_point_to_point

    traj = plan_point_to_point((0.0, 1.0), (3.0, 2.0), 6.0, params=ODD)
    package = make_tracking_controller(traj)

    def reference(t):
        states, inputs = traj.eval(np.atleast_1d(t))
        return states, inputs

    mine = tf.make_reference_tracking_controller(reference, ODD)
    rng = np.random.default_rng(18)
    for _ in range(20):
        t = rng.uniform(-1.0, 7.0)
        states, _ = traj.eval(np.array([np.clip(t, 0, 6.0)]))
        u = np.append(states[:, 0] + rng.normal(scale=[0.2, 0.2, 0.2, 0.2, 0.1, 0.2]), 2.0)
        q = rng.normal(size=2)
        expected = package.output(t, q, u)
        assert np.allclose(mine.output(t, q, u), expected, rtol=1e-10, atol=1e-10 * np.max(np.abs(expected)))
        assert np.allclose(mine._rhs(t, q, u), package._rhs(t, q, u), rtol=1e-10, atol=1e-12)


def test_sampled_tracking_law_integrates_the_flat_errors_by_forward_euler():
    reference = lambda t: (np.array([[0.0], [0.0], [1.0], [0.0], [0.0], [0.0]]), np.array([[ODD.weight], [0.0]]))  # noqa: E731
    cont = tf.make_reference_tracking_controller(reference, ODD)
    sampled = tf.make_reference_tracking_controller(reference, ODD, sample_time=0.01)
    eps = ODD.inertia / (ODD.mass * ODD.arm_length)
    u0, u1 = [0.1, 0, 1.2, 0, 0.05, 0, 1.0], [0.3, 0, 0.9, 0, -0.02, 0, 1.0]
    sampled.output(0.0, [], u0)
    sampled.output(0.01, [], u1)
    got = sampled.output(0.03, [], u1)  # two periods later: q = e(0) 0.01 + e(0.01) 0.02
    e0 = np.array([0.1 + eps * math.sin(0.05), 1.2 + eps * math.cos(0.05) - (1 + eps)])
    e1 = np.array([0.3 + eps * math.sin(-0.02), 0.9 + eps * math.cos(-0.02) - (1 + eps)])
    assert np.allclose(got, cont.output(0.03, e0 * 0.01 + e1 * 0.02, u1), rtol=1e-12, atol=1e-14)
    restart = sampled.output(0.0, [], u0)  # an earlier time: a new run, q = 0
    assert np.allclose(restart, cont.output(0.0, [0.0, 0.0], u0), rtol=1e-12, atol=1e-14)


# ---------------------------------------------------------------------------------------
# the tracking MPC


def _lqr_gain(params, ts, q, r):
    a, b = ref.hover_model(0.0, params)
    block = np.zeros((8, 8))
    block[:6, :6], block[:6, 6:] = a * ts, b * ts
    e = scipy.linalg.expm(block)
    a_d, b_d = e[:6, :6], e[:6, 6:]
    p = scipy.linalg.solve_discrete_are(a_d, b_d, q, r)
    return a_d, b_d, p, np.linalg.solve(r + b_d.T @ p @ b_d, b_d.T @ p @ a_d)


def _mean_input(transfer, t, ts):
    u = [transfer.reference(t + frac * ts)[1][:, 0] for frac in (0.0, 0.5, 1.0)]
    return (u[0] + 4 * u[1] + u[2]) / 6


def test_unconstrained_tracking_mpc_is_the_plans_input_minus_the_discrete_lqr_of_the_error(min_effort):
    free = dataclasses.replace(min_effort, limits=TransferLimits())
    block = tf.make_tracking_mpc(free, sample_time=0.1, horizon=15)
    mpc = block.tracking_mpc
    _, _, _, k = _lqr_gain(ODD, 0.1, mpc.design.q, mpc.design.r)
    rng = np.random.default_rng(7)
    for t in (0.0, 1.3, 2.9, 3.95):
        s_ref = free.reference(t)[0][:, 0]
        state = s_ref + rng.normal(scale=0.02, size=6)
        expected = _mean_input(free, t, 0.1) - k @ (state - s_ref)
        got = mpc.command(t, state)
        assert np.allclose(got, expected, rtol=1e-8, atol=1e-8 * np.max(np.abs(expected)))


def _cvxpy_first_move(mpc, transfer, t, state, previous):
    """The tracking MPC's QP, written again: sparse (errors as variables), Clarabel."""
    import cvxpy as cp

    d = mpc.design
    n, ts, prm, lim = d.horizon, d.sample_time, d.params, d.limits
    a_d, b_d, p, _ = _lqr_gain(prm, ts, d.q, d.r)
    s_ref = transfer.reference(t)[0][:, 0]
    u_ref = np.array([_mean_input(transfer, t + j * ts, ts) for j in range(n)])
    e, du = cp.Variable((n + 1, 6)), cp.Variable((n, 2))
    u = u_ref + du
    margin = 1e-9  # mpc.LIMIT_MARGIN: the limits are held this much inside
    cons = [e[0] == state - s_ref] + [e[j + 1] == a_d @ e[j] + b_d @ du[j] for j in range(n)]
    edges = np.linspace(-lim.gimbal_max, lim.gimbal_max, lim.sides + 1)  # chords of the thrust disc
    mids, width = (edges[1:] + edges[:-1]) / 2, edges[1] - edges[0]
    tg = math.tan(lim.gimbal_max * (1 - margin))
    for j in range(n):
        for c in mids:
            cons.append(math.cos(c) * u[j, 0] + math.sin(c) * u[j, 1] / prm.arm_length
                        <= lim.thrust_max * math.cos(width / 2) * (1 - margin))
        cons += [cp.abs(u[j, 1]) / prm.arm_length <= tg * u[j, 0], u[j, 0] >= lim.f_min]
    step = lim.thrust_rate * ts
    f_prev = previous[0]
    cons += [cp.abs(u[0, 0] - f_prev) <= step] + [cp.abs(u[j, 0] - u[j - 1, 0]) <= step for j in range(1, n)]
    cost = sum(cp.quad_form(e[j], d.q) + cp.quad_form(du[j], d.r) for j in range(n)) + cp.quad_form(e[n], p)
    if lim.gimbal_rate is not None:  # soft |gamma_j - gamma_(j-1)| <= rate Ts, gamma to first order about u_ref
        def angle(f, tau):
            return math.atan2(tau / prm.arm_length, f)

        slack, gammas, h = cp.Variable(n, nonneg=True), [], 1e-6
        for j in range(n):
            f0, t0 = max(u_ref[j, 0], lim.f_min), u_ref[j, 1]
            grad = [(angle(f0 + h, t0) - angle(f0 - h, t0)) / (2 * h), (angle(f0, t0 + h) - angle(f0, t0 - h)) / (2 * h)]
            gammas.append(angle(f0, t0) + grad[0] * du[j, 0] + grad[1] * du[j, 1])
        last = angle(previous[0], previous[1])
        g_step = lim.gimbal_rate * ts * (1 - margin)
        if math.hypot(previous[0], previous[1] / prm.arm_length) >= 0.5 * lim.f_min:  # else no direction before
            cons += [cp.abs(gammas[0] - last) <= g_step + slack[0]]
        cons += [cp.abs(gammas[j] - gammas[j - 1]) <= g_step + slack[j] for j in range(1, n)]
        cost = cost + d.soft_penalty * cp.sum(slack) + SLACK_CURVATURE * cp.sum_squares(slack)
    problem = cp.Problem(cp.Minimize(cost), cons)
    problem.solve(solver=cp.CLARABEL, tol_gap_abs=1e-12, tol_gap_rel=1e-12, tol_feas=1e-12)
    assert problem.status == "optimal"
    return u.value[0]


@pytest.mark.parametrize("gimbal_rate", [False, True], ids=["no-gimbal-rate", "soft-gimbal-rate"])
def test_constrained_tracking_mpc_first_move_equals_an_independent_qp(min_time, gimbal_rate):
    limits = min_time.limits if gimbal_rate else dataclasses.replace(min_time.limits, gimbal_rate=None)
    # another vehicle (m g = 1, l != 1, I != 1) under the same plan: the QP's l and I enter
    transfer = dataclasses.replace(min_time, limits=limits, params=PVTOLParams(inertia=0.7, arm_length=0.5))
    mpc = tf.make_tracking_mpc(transfer, sample_time=0.05, horizon=12).tracking_mpc
    rng = np.random.default_rng(3)
    active = slewing = 0
    for t in np.linspace(0.0, transfer.duration, 7):
        mpc.reset()
        state = transfer.reference(t)[0][:, 0] + rng.normal(scale=[0.05, 0.05, 0.05, 0.05, 0.02, 0.05])
        previous = transfer.reference(t)[1][:, 0] * 0.98
        got = mpc.command(t, state, previous)
        expected = _cvxpy_first_move(mpc, transfer, t, state, previous)
        assert np.allclose(got, expected, rtol=0, atol=1e-6), t
        active += math.hypot(got[0], got[1] / 0.5) > 1.5 * (1 - 1e-6) or abs(got[0] - previous[0]) > 0.1 * (1 - 1e-6)
        turn = abs(math.atan2(got[1] / 0.5, got[0]) - math.atan2(previous[1] / 0.5, previous[0]))
        slewing += gimbal_rate and min(got[0], previous[0]) > 0.3 and turn > math.radians(30) * 0.05 * 0.9
    assert active >= 2  # the limits were active at some of these states: the test is not the unconstrained one
    assert slewing >= 1 or not gimbal_rate  # and the gimbal-rate rows bind at one at least


# ---------------------------------------------------------------------------------------
# flights


def test_settle_time_is_the_first_time_after_which_the_distance_stays_inside():
    t = np.arange(6.0)
    assert tf.settle_time(t, np.array([1, 0.5, 0.001, 0.02, 0.005, 0.0])) == 4.0
    assert tf.settle_time(t, np.array([1, 0.5, 0.001, 0.002, 0.005, 0.02])) is None
    assert tf.settle_time(t, np.zeros(6)) == 0.0


@pytest.mark.parametrize("controller", tf.FLY_CONTROLLERS)
def test_a_feasible_plan_is_flown_within_the_limits_and_arrives(min_effort, controller):
    """The min-effort plan keeps far from its limits (F <= 1.3 m g, 15 deg): both controllers
    track it and no command exceeds a limit; errors measured against the test's own RK4 flight
    of the plan's inputs."""
    flight = tf.fly_transfer(min_effort, controller, hold=2.0)
    r = flight.response
    assert flight.status == "ok" and flight.exceeded == ()
    t = r.time
    inputs = lambda s: tuple(float(v) for v in min_effort.inputs(s))  # noqa: E731
    checks = np.searchsorted(t, [1.0, 2.5, 4.0])
    x = min_effort.states[:, 0]
    for k, index in enumerate(checks):
        x = _rk4(x, 0.0 if k == 0 else t[checks[k - 1]], t[index], 400, inputs, ODD)
        assert math.hypot(r.signal("x")[index] - x[0], r.signal("y")[index] - x[2]) <= flight.max_position_error + 1e-9
    assert flight.max_position_error < 0.02
    end = min_effort.states[[0, 2], -1]
    assert flight.final_error == pytest.approx(math.hypot(r.signal("x")[-1] - end[0], r.signal("y")[-1] - end[1]))
    assert flight.settle_time is not None and flight.settle_time <= min_effort.duration + 2.0
    assert set(flight.command_ratios) == {"thrust_max", "gimbal_max"}
    assert max(flight.command_ratios.values()) < 1.0


def test_mpc_commands_never_exceed_thrust_and_gimbal_limits_on_a_min_time_plan(min_time):
    flight = tf.fly_transfer(min_time, "mpc", hold=2.0)
    assert flight.command_ratios["thrust_max"] <= 1 + 1e-9 and flight.command_ratios["gimbal_max"] <= 1 + 1e-9
    f_cmd, g_cmd = flight.response.signal("F_cmd"), flight.response.signal("gamma_cmd")
    assert np.max(f_cmd) <= 1.5 * (1 + 1e-9) and np.max(np.abs(g_cmd)) <= math.radians(10) * (1 + 1e-9)
    assert flight.status == "ok"
    # the rates of the commands: one command per period Ts = 0.05 s (every 5th output sample)
    t = flight.response.time
    held = np.isclose(np.mod(t + 1e-9, 0.05), 0.0, atol=1e-6)
    rate = np.max(np.abs(np.diff(f_cmd[held]))) / 0.05
    assert flight.command_ratios["thrust_rate"] == pytest.approx(rate / 2.0, rel=1e-12)
    g_rate = np.max(np.abs(np.diff(g_cmd[held]))) / 0.05
    assert flight.command_ratios["gimbal_rate"] == pytest.approx(g_rate / math.radians(30), rel=1e-12)


def test_fly_transfer_refuses_bad_input(min_effort):
    with pytest.raises(ValueError, match="controller must be one of"):
        tf.fly_transfer(min_effort, "lqr")
    with pytest.raises(ValueError, match="hold must be"):
        tf.fly_transfer(min_effort, "mpc", hold=-1.0)
    with pytest.raises(ValueError, match="divides the controller's period"):
        tf.fly_transfer(min_effort, "mpc", dt=0.03)
    with pytest.raises(ValueError, match="was not solved"):
        tf.fly_transfer(dataclasses.replace(min_effort, success=False, status="Infeasible_Problem_Detected"))
    with pytest.raises(TypeError, match="trajopt.Transfer"):
        tf.fly_transfer("plan")


# ---------------------------------------------------------------------------------------
# command line


def run(capsys, argv):
    code = cli.main(argv)
    out, err = capsys.readouterr()
    return code, out, err


def test_cli_fly_choices_are_the_modules():
    assert optimize_cli.FLY_CHOICES == tf.FLY_CONTROLLERS


def test_cli_fly_mpc_json_reports_the_flight(capsys):
    code, out, err = run(capsys, ["optimize", "--from", "0,1", "--to", "1.5,1.5", "--mode", "min-effort",
                                  "--duration", "6", "--thrust-max", "1.5", "--gimbal-limit", "20", "--intervals", "20",
                                  "--fly", "mpc", "--hold", "1", "--json"])
    assert code == 0 and err == "", err
    data = json.loads(out)
    (flight,) = data["flights"]
    assert flight["controller"] == "mpc" and flight["status"] == "ok" and flight["exceeded"] == []
    assert flight["max_position_error"] < 0.05 and flight["command_ratios"]["thrust_max"] <= 1 + 1e-9
    assert data["plan_margin"] == 0.0


def test_cli_an_infeasible_plan_is_not_flown(capsys):
    code, out, err = run(capsys, ["optimize", "--from", "0,1", "--to", "1.5,1.5", "--mode", "min-effort",
                                  "--duration", "4", "--thrust-max", "1.4", "--gimbal-limit", "15", "--intervals", "20",
                                  "--fly", "mpc", "--json"])
    assert code == 0 and "no transfer found" in err
    assert json.loads(out)["flights"] == []


def test_cli_plan_margin_plans_inside_and_judges_against_the_full_limits(capsys):
    code, out, err = run(capsys, ["optimize", "--from", "0,1", "--to", "1,1", "--thrust-max", "1.5",
                                  "--gimbal-limit", "10", "--intervals", "20", "--plan-margin", "0.2", "--json"])
    assert code == 0, err
    data = json.loads(out)
    assert data["limits"]["thrust_max"] == 1.5 and data["limits"]["gimbal_max_deg"] == pytest.approx(10.0)
    ratios = data["optimized"]["limit_ratios"]
    assert ratios["thrust_max"] == pytest.approx((1 + 0.8 * 0.5) / 1.5, rel=1e-6)  # at the margin's limit: min-time
    assert ratios["gimbal_max"] <= 0.8 * (1 + 1e-6)


@pytest.mark.parametrize(("argv", "message"), [
    (["--plan-margin", "1"], "--plan-margin must lie in [0, 1)"),
    (["--hold", "-1"], "--hold must be a finite number >= 0"),
    (["--horizon", "5"], "--horizon applies to --fly mpc only"),
    (["--fly", "mpc", "--sample-time", "0.033"], "--sample-time must be a positive multiple of 0.01"),
    (["--fly", "mpc", "--horizon", "0"], "--horizon must lie in 1..400"),
    (["--fly", "lqr"], "invalid choice"),
])
def test_cli_bad_fly_input_is_one_line_and_exit_status_2(capsys, argv, message):
    code, out, err = run(capsys, ["optimize", "--from", "0,1", "--to", "1,1", "--thrust-max", "1.5", *argv])
    assert code == 2 and out == ""
    assert err.strip().count("\n") == 0 and message in err
