"""The MPC sweeps (`analysis.mpc_sweeps`: basin and montecarlo of --algorithm mpc / nmpc).

References, none of them the runner itself:
- `simulate` of the same MPC block (the sampled-data machinery: solve_ivp between samples);
- a plain loop of the discrete LQR written here from the hand-written model (tests/reference_model),
  its gain from a Riccati recursion iterated here, integrated by DOP853 over each period;
- the closed-form hover shift y* = y_d + (m0 g0 - m g) / K_fy of a mass mismatch.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import reference_model
import scipy.integrate
import scipy.signal

from pvtol_design.analysis import mpc_sweeps as ms
from pvtol_design.analysis import sweeps
from pvtol_design.cli import app as cli
from pvtol_design.controllers.mpc import MPCLimits, MPCSolveError
from pvtol_design.model.actuator import ActuatorSpec
from pvtol_design.model.params import PVTOLParams
from pvtol_design.simulation.simulate import simulate

LIM = MPCLimits(thrust_max=1.5, gimbal_max=math.radians(10), theta_max=0.3)
ACT = ActuatorSpec.from_degrees(thrust_max=1.5, gimbal_max_deg=10)
SPEC = ms.MPCSpec.of("mpc", mpc={"limits": LIM})
X0 = (0.1, 0.2, 0.1, 0.2, 0.1, 0.12)  # Algorithm 1's scenario, the MPC's default


def _flight(substeps, t_final=30.0, x0=X0):
    fl = ms.flight_loop(SPEC, None, ACT)
    return ms.fly(fl, ms._solvers(fl.info, 1), np.array([x0]), np.array([1.0]), t_final=t_final,
                  substeps=substeps, record_stride=substeps)


def test_a_runner_flight_equals_simulate_of_the_same_mpc_block_to_its_rk4_error():
    # Reference: simulate's sampled-data path (solve_ivp RK45 at rtol 1e-12 between samples,
    # its error < 1e-12 here), the MPC block's own output function every Ts, the same actuator.
    ref = simulate(SPEC.block(), actuator=ACT, dt=0.05, rtol=1e-12, atol=1e-14)
    assert ref.status == "ok"
    errors = {}
    for substeps in (4, 8):
        batch = _flight(substeps)
        assert batch.status[0] == 0 and batch.t_end[0] == 30.0
        assert batch.records.shape[1] == ref.t.size
        errors[substeps] = np.max(np.abs(batch.records[0] - ref.states[:6].T))
    # RK4 is 4th order: halving h divides the error by ~16 (8..32 allows the QP's switching);
    # at h = Ts / 4 the budget 1e-9 is a millionth of the 1e-3 that decides "converged".
    assert 8 <= errors[4] / errors[8] <= 32, errors
    assert errors[4] <= 1e-9, errors


def test_classifications_of_grid_points_match_direct_simulate_runs():
    result = ms.mpc_basin(SPEC, vary={"x": (-2, 8), "thetadot": (0, 12)}, grid=(3, 4), t_final=20.0, actuator=ACT)
    outcomes = set()
    for i, j in [(0, 0), (2, 0), (1, 1), (0, 3)]:
        x0 = (result.values[0][i], 0.0, 1.0, 0.0, 0.0, result.values[1][j])
        resp = simulate(SPEC.block(), actuator=ACT, x0=x0, t_final=20.0)
        end = resp.states[:6, -1]
        if resp.status == "diverged":
            expected = sweeps.DIVERGED
            assert result.t_end[i, j] == pytest.approx(resp.t_end, abs=1e-9)
        else:  # the rule written out: every state within 1e-3 of hover (y = 1) at t_final
            near = np.all(np.abs(end - np.array([0, 0, 1, 0, 0, 0])) <= 1e-3)
            expected = sweeps.CONVERGED if near else sweeps.UNDECIDED
            np.testing.assert_allclose(result.final_state[i, j], end, atol=1e-8)
        assert result.outcome[i, j] == expected, (i, j, resp.status)
        outcomes.add(expected)
    assert outcomes == {sweeps.CONVERGED, sweeps.UNDECIDED, sweeps.DIVERGED}  # the points cover all three


def _lqr_gain(prm, ts, q, r):
    """The discrete LQR gain of the hand-written hover linearization, Riccati recursion to a fixed point."""
    m, g, inertia, arm = prm.mass, prm.gravity, prm.inertia, prm.arm_length
    a = np.zeros((6, 6))
    a[0, 1] = a[2, 3] = a[4, 5] = 1.0
    a[1, 4] = g  # x'' = (f sin th - tau/l cos th) / m ~ g th - tau / (l m)
    b = np.zeros((6, 2))
    b[1, 1], b[3, 0], b[5, 1] = -1.0 / (arm * m), 1.0 / m, 1.0 / inertia
    ad, bd, *_ = scipy.signal.cont2discrete((a, b, np.eye(6), np.zeros((6, 2))), ts, method="zoh")
    p = q.copy()
    for _ in range(100000):
        k = np.linalg.solve(r + bd.T @ p @ bd, bd.T @ p @ ad)
        nxt = q + ad.T @ p @ (ad - bd @ k)
        if np.max(np.abs(nxt - p)) <= 1e-13 * np.max(np.abs(p)):
            break
        p = nxt
    return np.linalg.solve(r + bd.T @ p @ bd, bd.T @ p @ ad)


def _plain_lqr_flight(x0, prm, k, ts, t_final, y_d=1.0):
    s, hover = np.array(x0, dtype=float), np.array([0, 0, y_d, 0, 0, 0.0])
    for _ in range(int(round(t_final / ts))):
        f, tau = np.array([prm.mass * prm.gravity, 0.0]) - k @ (s - hover)
        sol = scipy.integrate.solve_ivp(lambda t, x, f=f, tau=tau: reference_model.rhs(x, f, tau, (0, 0, 0), 0.0, prm),
                                        (0, ts), s, method="DOP853", rtol=1e-12, atol=1e-14)
        s = sol.y[:, -1]
        if not np.all(np.abs(s) <= 1e4) or abs(s[4]) > math.pi:
            return sweeps.DIVERGED, s
    near = np.all(np.abs(s - hover) <= 1e-3)
    return (sweeps.CONVERGED if near else sweeps.UNDECIDED), s


def test_without_limits_the_mpc_basin_is_the_discrete_lqr_loop_flown_by_hand():
    prm = PVTOLParams()
    k = _lqr_gain(prm, 0.05, np.eye(6), np.eye(2))
    result = ms.mpc_basin("mpc", vary={"x": (-3, 3), "theta": (-0.6, 0.6)}, grid=(3, 3), t_final=12.0)
    for i, x in enumerate(result.values[0]):
        for j, th in enumerate(result.values[1]):
            outcome, end = _plain_lqr_flight((x, 0, 1, 0, th, 0), prm, k, 0.05, 12.0)
            assert result.outcome[i, j] == outcome
            # the budget of the runner's RK4 at h = Ts / 4 (4e-11 measured in the first test, 1e-9
            # allowed there); the QP's unconstrained first move is -K z to rounding (DAQP is exact)
            np.testing.assert_allclose(result.final_state[i, j], end, atol=1e-9, rtol=0)
    assert 0 < result.counts["converged"] < 9  # a mix: the comparison sees both outcomes


def test_montecarlo_runs_converge_to_the_closed_form_shifted_hover():
    prm = PVTOLParams()
    k = _lqr_gain(prm, 0.05, np.eye(6), np.eye(2))
    result = ms.mpc_montecarlo("mpc", n=6, spread={"mass": 0.1}, seed=3, t_final=40.0, dt=0.05)
    assert isinstance(result, sweeps.MonteCarloResult) and result.algorithm == "mpc"
    np.testing.assert_array_equal(result.plant_params, sweeps.draw_parameters(prm, {"mass": 0.1}, n=6, seed=3))
    # the MPC is the LQR at rest: f = m0 g0 - K_fy (y - y_d) = m g  =>  y* = y_d + (m0 g0 - m g) / K_fy
    y_star = 1.0 + (prm.mass * prm.gravity - result.plant_params[:, 0] * prm.gravity) / k[0, 2]
    assert result.counts["converged"] == 6
    # after 40 s the slowest closed-loop mode has decayed far below 1e-6 (5e-14 measured)
    np.testing.assert_allclose(result.final_state[:, 2], y_star, atol=1e-6, rtol=0)
    assert np.ptp(y_star) > 0.02  # the shifts differ by far more than the tolerance
    err = result.metrics["y.steady_state_error"]
    np.testing.assert_allclose(err, 1.0 - result.final_state[:, 2], atol=1e-12)


@pytest.mark.parametrize("mass", [0.8, 1.0, 1.3])
def test_the_hover_altitude_of_a_mismatched_plant_is_the_closed_form_one(mass):
    prm = PVTOLParams()
    k = _lqr_gain(prm, 0.05, np.eye(6), np.eye(2))
    fl = ms.flight_loop(ms.MPCSpec.of("mpc"), None, None)
    y = ms.mpc_hover_altitude(ms._solvers(fl.info, 1)[0], 5.0, mass * prm.gravity)
    # the secant is exact for the affine unconstrained law; K from the hand recursion (to 1e-11)
    assert y == pytest.approx(5.0 + (prm.mass - mass) * prm.gravity / k[0, 2], abs=1e-9)


class _FailingSolver:
    """A solver that fails at its `at`-th call (a QP that fails at run time)."""

    def __init__(self, inner, at):
        self.inner, self.at, self.calls = inner, at, 0

    def reset(self):
        self.calls = 0
        self.inner.reset()

    def command(self, state, y_d, previous=None):
        self.calls += 1
        if self.calls == self.at:
            raise MPCSolveError(f"MPC: the QP was not solved (infeasible) at the state {np.asarray(state)}")
        return self.inner.command(state, y_d, previous=previous)


def test_a_failed_qp_stops_its_run_undecided_and_is_reported_with_time_and_state():
    fl = ms.flight_loop(SPEC, None, ACT)
    good, bad = ms._solvers(fl.info, 2)
    x0s = np.array([X0, X0])
    batch = ms.fly(fl, [good, _FailingSolver(bad, 11)], x0s, np.ones(2), t_final=2.0)
    assert list(batch.status) == [0, sweeps.integrate.FAILED]
    assert batch.t_end[1] == pytest.approx(0.5)  # the 11th sample is at t = 10 Ts
    (run, message), = batch.failures
    assert run == 1 and "at t = 0.5 s" in message and "infeasible" in message
    alone = ms.fly(fl, [good], x0s[:1], np.ones(1), t_final=2.0)
    np.testing.assert_array_equal(batch.final_state[0], alone.final_state[0])  # the other run is untouched


def test_a_checkpointed_basin_resumes_to_the_same_map(tmp_path):
    path = tmp_path / "mpc.ckpt"
    kwargs = dict(grid=(3, 2), t_final=3.0, actuator=ACT, chunk_size=2)
    first = ms.mpc_basin(SPEC, checkpoint=path, **kwargs)
    lines = path.read_text().splitlines()
    assert len(lines) == 1 + 3  # the header and three chunks
    path.write_text("\n".join(lines[:2]) + "\n")  # killed after the first chunk
    again = ms.mpc_basin(SPEC, checkpoint=path, **kwargs)
    np.testing.assert_array_equal(again.outcome, first.outcome)
    np.testing.assert_array_equal(again.final_state, first.final_state)
    with pytest.raises(ValueError, match="different run"):
        ms.mpc_basin(SPEC, checkpoint=path, **{**kwargs, "t_final": 4.0})


def run(capsys, argv):
    code = cli.main(argv)
    out, err = capsys.readouterr()
    return code, out, err


def test_cli_basin_mpc_flies_the_actuator_limits_as_the_mpc_limits(capsys, tmp_path):
    import json

    argv = ["basin", "--algorithm", "mpc", "--vary", "x=-2,8", "--vary", "thetadot=0,12", "--grid", "3x4",
            "--t-final", "20", "--thrust-max", "1.5", "--gimbal-limit", "10", "--no-progress", "--json",
            "--csv", str(tmp_path / "b.csv")]
    code, out, err = run(capsys, argv)
    assert code == 0, err
    d = json.loads(out)
    kwargs = dict(vary={"x": (-2, 8), "thetadot": (0, 12)}, grid=(3, 4), t_final=20.0)
    api = ms.mpc_basin(SPEC, actuator=ACT, **kwargs)  # --theta-max's default is 0.3, as SPEC's
    assert d["counts"] == api.counts and d["algorithm"] == "mpc" and d["accelerator"] == "rk4"
    free = ms.mpc_basin(ms.MPCSpec.of("mpc", mpc={"limits": MPCLimits(theta_max=0.3)}), **kwargs)
    assert free.counts != api.counts  # the limits change the map: the CLI passed them to the MPC
    rows = (tmp_path / "b.csv").read_text().splitlines()
    assert len(rows) == 1 + 12


@pytest.mark.parametrize(
    "argv, message",
    [
        (["basin", "--algorithm", "1", "--grid", "3x3", "--horizon", "10"], "--horizon applies to --algorithm mpc"),
        (["basin", "--algorithm", "2", "--grid", "3x3", "--q", "1,1,1,1,1,1"], "--q applies to --algorithm mpc"),
        (["basin", "--algorithm", "mpc", "--grid", "400x400"], "would take about"),
        (["basin", "--algorithm", "nmpc", "--grid", "20x20"], "would take about"),
        (["basin", "--algorithm", "mpc", "--grid", "3x3", "--thrust-max", "1"], "cannot hold the vehicle"),
        (["basin", "--algorithm", "mpc", "--grid", "3x3", "--horizon", "0"], "--horizon must lie in"),
        (["basin", "--algorithm", "mpc", "--grid", "3x3", "--rtol", "1e-8"], "fixed-step RK4"),
        (["basin", "--algorithm", "mpc", "--grid", "3x3", "--sample-time", "0.05", "--delay", "0.01"], "--delay"),
        (["basin", "--algorithm", "mpc", "--grid", "3x3", "--y-min", "2"], "above the target"),
        (["basin", "--algorithm", "mpc", "--grid", "3x3", "--r", "1,-1"], "--r"),
        (["basin", "--algorithm", "mpc", "--grid", "3x3", "--a", "0.2"], "applies to the paper's Algorithms"),
        (["montecarlo", "--algorithm", "1", "--n", "3", "--thrust-max", "1.5"], "applies to --algorithm mpc or nmpc"),
        (["montecarlo", "--algorithm", "mpc", "--n", "3", "--dt", "0.03"], "must divide the MPC's period"),
        (["montecarlo", "--algorithm", "mpc", "--n", "100000"], "would take about"),
    ],
)
def test_bad_mpc_sweep_input_is_one_line_with_status_2_and_nothing_written(capsys, tmp_path, argv, message):
    csv_path = tmp_path / "out.csv"
    code, out, err = run(capsys, [*argv, "--csv", str(csv_path)])
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and err.startswith("pvtol-design: error: ") and message in err, err
    assert not csv_path.exists()


def test_cli_montecarlo_mpc_gives_what_the_api_gives(capsys):
    import json

    code, out, err = run(capsys, ["montecarlo", "--algorithm", "mpc", "--n", "3", "--t-final", "5", "--no-metrics",
                                  "--thrust-max", "1.5", "--gimbal-limit", "10", "--no-progress", "--json"])
    assert code == 0, err
    d = json.loads(out)
    api = ms.mpc_montecarlo(SPEC, n=3, t_final=5.0, metrics=False, actuator=ACT)
    assert d["counts"] == api.counts and d["algorithm"] == "mpc" and d["n"] == 3


def test_cli_basin_lqr_is_the_compiled_sweep_of_the_lqr(capsys):
    import json

    code, out, err = run(capsys, ["basin", "--algorithm", "lqr", "--grid", "4x3", "--accelerator", "numpy",
                                  "--no-progress", "--json"])
    assert code == 0, err
    api = sweeps.basin("lqr", grid=(4, 3), accelerator="numpy")
    assert json.loads(out)["counts"] == api.counts


@pytest.mark.parametrize(
    "limits, actuator, t_final",
    [
        (MPCLimits(thrust_max=1.5, gimbal_max=math.radians(10), theta_max=0.3, thrust_rate=0.5), ACT, 10.0),
        (LIM, ActuatorSpec.from_degrees(thrust_max=1.5, gimbal_max_deg=10, servo_tau=0.05), 10.0),
        (LIM, ACT, 2.02),  # the last period is short: it ends at t_final
    ],
    ids=["thrust-rate", "servo-lag", "short-last-period"],
)
def test_runner_variants_end_where_simulate_ends(limits, actuator, t_final):
    # the thrust rate limit needs each run's last command, a servo lag the actuator's states started
    # at rest on the first command (as simulate), a t_final off the sample grid a short last period
    spec = ms.MPCSpec.of("mpc", mpc={"limits": limits})
    fl = ms.flight_loop(spec, None, actuator)
    substeps = ms.substeps_for(0.05, actuator)
    batch = ms.fly(fl, ms._solvers(fl.info, 1), np.array([X0]), np.ones(1), t_final=t_final, substeps=substeps)
    ref = simulate(spec.block(), actuator=actuator, t_final=t_final, rtol=1e-12, atol=1e-14)
    assert ref.status == "ok" and batch.status[0] == 0
    # RK4 at h = Ts / 4: the 1e-9 budget of the first test. With the servo lag h = tau / 16
    # (16 substeps): 4e-8 measured (RK4's error at h / tau = 1/16, amplified through the lag and
    # the loop; 1.1e-5 at 4 substeps, 16 times less per halving), so 1e-7 for it
    atol = 1e-7 if actuator.servo_tau is not None else 1e-9
    np.testing.assert_allclose(batch.final_state[0], ref.states[:6, -1], atol=atol, rtol=0)


def test_a_montecarlo_run_is_the_nominal_mpc_flying_its_drawn_plant():
    spread = {"mass": 0.1, "inertia": 0.2, "arm_length": 0.2}
    result = ms.mpc_montecarlo(SPEC, n=3, spread=spread, seed=5, t_final=6.0, actuator=ACT, metrics=False)
    for r in range(3):
        m, g, inertia, arm = result.plant_params[r]
        plant = PVTOLParams(mass=m, gravity=g, inertia=inertia, arm_length=arm)
        # simulate builds the plant and the actuator's arm from `params`; the controller keeps its nominal model
        ref = simulate(SPEC.block(), params=plant, actuator=ACT, t_final=6.0, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(result.final_state[r], ref.states[:6, -1], atol=1e-9, rtol=0)


def test_a_dynamic_actuator_gets_substeps_for_its_time_constant():
    assert ms.substeps_for(0.05, ACT) == ms.SUBSTEPS  # static limits: the plant's own 4
    assert ms.substeps_for(0.05, ActuatorSpec(servo_tau=0.05)) == 16
    assert ms.substeps_for(0.05, ActuatorSpec(servo_tau=0.005)) == 160
    # a rate limit without a lag tracks with RATE_LIMIT_TAU = 1 ms: RK4 at h = 12.5 ms would be unstable
    assert ms.substeps_for(0.05, ActuatorSpec(gimbal_rate=0.5)) == 800


def test_the_run_time_estimate_counts_a_dynamic_actuators_substeps(capsys, monkeypatch):
    def never(*args, **kwargs):  # the check must refuse before any run
        raise AssertionError("ran")

    monkeypatch.setattr(ms, "mpc_basin", never)
    # 400 runs x 30 s: 48 s at the static actuator's 4 substeps; a 30 deg/s gimbal rate limit tracks
    # with a 1 ms loop, 800 substeps per Ts: hours
    code, out, err = run(capsys, ["basin", "--algorithm", "mpc", "--grid", "20x20", "--gimbal-rate", "30"])
    assert code == 2 and "would take about" in err and err.count("\n") == 1, err


@pytest.mark.slow  # two spawned workers import the stack: ~20 s on a loaded two-core machine
def test_worker_processes_rebuild_the_mpc_and_give_the_same_map_bit_for_bit():
    pool = sweeps.ProcessPool(2)
    try:
        spread = ms.mpc_basin(SPEC, grid=(3, 2), t_final=3.0, actuator=ACT, chunk_size=2, executor=pool)
    finally:
        pool.shutdown()
    here = ms.mpc_basin(SPEC, grid=(3, 2), t_final=3.0, actuator=ACT, chunk_size=2)
    np.testing.assert_array_equal(spread.outcome, here.outcome)
    np.testing.assert_array_equal(spread.final_state, here.final_state)


def test_basin_comparison_maps_every_controller_on_the_same_grid_and_limits():
    from pvtol_design.analysis.limits_study import basin_comparison, format_basins

    kwargs = dict(grid=(3, 2), t_final=3.0, y_d=1.0)
    results = basin_comparison(controllers=(1, "mpc"), **kwargs)
    assert list(results) == ["Algorithm 1", "MPC"]
    direct = sweeps.basin(1, actuator=ACT, accelerator="numpy", **kwargs)
    np.testing.assert_array_equal(results["Algorithm 1"].outcome, direct.outcome)
    mpc = ms.mpc_basin(SPEC, actuator=ACT, **kwargs)  # STUDY_MPC: Ts 0.05, N 20, theta_max 0.3, as SPEC
    np.testing.assert_array_equal(results["MPC"].final_state, mpc.final_state)
    table = format_basins(results)
    assert table.count("\n") == 3 and "| MPC |" in table


def test_montecarlo_metrics_in_lockstep_groups_are_those_of_simulated_flights(monkeypatch):
    monkeypatch.setitem(ms.CHUNK_SIZE, "mpc", 2)  # a chunk of 3 runs flies as groups of 2 and 1
    ms._context.cache_clear()
    try:
        result = ms.mpc_montecarlo(SPEC, n=3, spread={"mass": 0.05, "inertia": 0.1}, seed=1, t_final=30.0, dt=0.01,
                                   actuator=ACT, chunk_size=3)
    finally:
        ms._context.cache_clear()
    assert result.counts["converged"] == 2  # run 0 (inertia +14 %) still swings at 30 s, as simulate shows
    for r in range(3):
        m, g, inertia, arm = result.plant_params[r]
        plant = PVTOLParams(mass=m, gravity=g, inertia=inertia, arm_length=arm)
        ref = simulate(SPEC.block(), params=plant, actuator=ACT, t_final=30.0, dt=0.01)  # rtol 1e-9
        np.testing.assert_allclose(result.final_state[r], ref.states[:6, -1], atol=1e-8, rtol=0)
        if result.outcome[r] != sweeps.CONVERGED:
            assert np.max(np.abs(ref.states[:6, -1] - [0, 0, result.final_state[r, 2], 0, 0, 0])) > 1e-3
            continue
        y_hover = float(result.final_state[r, 2])  # converged: within 1e-3; the metrics' step target
        expected = sweeps.run_metrics(ref.t, ref.states[:6].T, 1.0, y_hover)
        got = np.array([result.metrics[name][r] for name in sweeps.METRIC_NAMES])
        # the metrics read crossings interpolated between samples of states that agree to 1e-9
        np.testing.assert_allclose(got, expected, rtol=1e-6, atol=1e-8)


def test_the_map_figure_names_the_mpc_and_its_limits():
    import matplotlib

    matplotlib.use("Agg")
    result = ms.mpc_basin(SPEC, grid=(3, 2), t_final=1.0, actuator=ACT)
    title = result.figure().axes[0].get_title()
    assert title.startswith("MPC, F <= 1.5, |gamma| <= 10 deg: ")
    plain = sweeps.basin(1, grid=(3, 2), t_final=1.0, actuator=ACT, accelerator="numpy")
    assert "F <= 1.5" in plain.figure().axes[0].get_title()  # the compiled sweeps record their actuator too
