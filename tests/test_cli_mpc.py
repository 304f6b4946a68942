"""``--algorithm mpc`` and ``nmpc`` on the command line (issue 18 items 4, 5 and 8)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from pvtol_design.cli import app as cli

CLIMB = ["--x0", "0.4,0.1,0.3,0.2,0.1,0.5", "--y-d", "20"]


def run(capsys, argv):
    code = cli.main(argv)
    out, err = capsys.readouterr()
    return code, out, err


@pytest.mark.parametrize("argv, message", [
    (["--algorithm", "1", "--horizon", "5"], "--horizon applies to --algorithm mpc or nmpc only"),
    (["--algorithm", "lqr", "--q", "1,1,1,1,1,1"], "--q applies to --algorithm mpc or nmpc only"),
    (["--algorithm", "mpc", "--thrust-max", "0.9"], "--thrust-max (0.9 N) cannot hold the vehicle"),
    (["--algorithm", "mpc", "--horizon", "0"], "--horizon must lie in 1..400"),
    (["--algorithm", "mpc", "--sample-time", "0"], "--sample-time must be a finite number > 0"),
    (["--algorithm", "mpc", "--q", "1,2"], "--q takes 6 or 36 comma-separated numbers"),
    (["--algorithm", "mpc", "--q", "-1,1,1,1,1,1"], "--q must be positive semidefinite"),
    (["--algorithm", "mpc", "--q", ",".join(["1", "2"] + ["0"] * 34)], "--q must be symmetric"),
    (["--algorithm", "mpc", "--r", "1,0"], "--r must be positive definite"),
    (["--algorithm", "mpc", "--y-min", "2"], "--y-min 2 m is above the target y_d = 1 m"),
    (["--algorithm", "mpc", "--theta-max", "-0.1"], "--theta-max must be a finite number > 0"),
    (["--algorithm", "mpc", "--thrust-rate", "0"], "thrust_rate must be a finite number > 0"),
    (["--algorithm", "mpc", "--a", "0.2"], "--a does not apply"),
])
def test_bad_mpc_input_is_one_line_exit_2_and_nothing_simulated(capsys, monkeypatch, argv, message):
    import pvtol_design.simulation.simulate as simulate

    monkeypatch.setattr(simulate, "simulate", lambda *a, **k: pytest.fail("simulated"))
    code, out, err = run(capsys, ["simulate", *argv])
    assert code == 2 and out == "" and len(err.splitlines()) == 1 and message in err, err


def test_the_mpc_climb_within_the_limits_is_never_clipped(capsys, tmp_path):
    """Item 5: the CSV's F_cmd and gamma_cmd (the MPC's own commands before the actuator)
    stay within F <= 1.5 N, |gamma| <= 10 deg (where it thrusts), and the JSON's time in
    saturation is zero; the same climb under Algorithm 3 is clipped (its JSON says how long,
    as the CSV's F_cmd above the limit shows)."""
    csv = tmp_path / "mpc.csv"
    limits = ["--thrust-max", "1.5", "--gimbal-limit", "10", "--t-final", "60"]
    code, out, err = run(capsys, ["simulate", "--algorithm", "mpc", *CLIMB, *limits, "--csv", str(csv), "--json"])
    assert code == 0, err
    data = json.loads(out)
    assert data["converged"] and data["saturation"]["any"] == {"seconds": 0.0, "fraction": 0.0}
    assert data["mpc"]["horizon"] == 20 and data["mpc"]["theta_max"] == 0.3
    header = csv.read_text().splitlines()[0].split(",")
    assert header[-2:] == ["F_cmd", "gamma_cmd"]
    table = np.loadtxt(csv, delimiter=",", skiprows=1)
    f_cmd, gamma_cmd = table[:, -2], table[:, -1]
    assert f_cmd.max() <= 1.5 and f_cmd.max() > 1.5 * (1 - 1e-8)
    assert np.abs(gamma_cmd[f_cmd > 1e-6]).max() <= math.radians(10)

    csv3 = tmp_path / "alg3.csv"
    code, out, _ = run(capsys, ["simulate", "--algorithm", "3", *CLIMB, *limits, "--csv", str(csv3), "--json"])
    clipped = json.loads(out)["saturation"]
    table = np.loadtxt(csv3, delimiter=",", skiprows=1)
    over = (table[:, -2] > 1.5) | (np.abs(table[:, -1]) > math.radians(10))
    assert clipped["any"]["fraction"] == pytest.approx(np.mean(over), abs=1.5 / table.shape[0])
    assert clipped["any"]["seconds"] > 1.0


def test_without_an_actuator_the_csv_keeps_its_columns(capsys, tmp_path):
    csv = tmp_path / "plain.csv"
    code, _, err = run(capsys, ["simulate", "--algorithm", "mpc", "--t-final", "1", "--csv", str(csv)])
    assert code == 0, err
    assert csv.read_text().splitlines()[0] == "t,x,xdot,y,ydot,theta,thetadot,f,tau,F,gamma"


def test_the_mpc_flies_the_flight_computer_at_its_period(capsys, tmp_path):
    """With noisy sensors and the KF the MPC runs at its own Ts (0.05 s): the flight CSV has
    one row per period, and its JSON estimation error is the CSV's, recomputed here."""
    csv = tmp_path / "flight.csv"
    code, out, err = run(capsys, ["simulate", "--algorithm", "mpc", "--noise", "0.01,0.01,0.005", "--estimator",
                                  "kf", "--t-final", "2", "--csv", str(csv), "--json"])
    assert code == 0, err
    data = json.loads(out)
    table = np.loadtxt(csv, delimiter=",", skiprows=1)
    np.testing.assert_allclose(table[:, 0], np.arange(41) * 0.05, atol=1e-12)
    rms = float(np.sqrt(np.mean((table[:, 7] - table[:, 1]) ** 2)))
    assert data["status"] == "ok" and data["rms_estimation_error"]["x"] == pytest.approx(rms, rel=1e-8)


def test_an_mpc_flight_at_another_period_is_refused():
    from pvtol_design.controllers.algorithms import make_controller
    from pvtol_design.simulation.open_air import Conditions, fly

    with pytest.raises(ValueError, match="differs from the MPC's Ts = 0.05 s"):
        fly(make_controller("mpc"), conditions=Conditions(sample_time=0.01), t_final=1.0)


def test_a_qp_that_fails_at_run_time_is_reported_with_its_time_and_state(capsys, monkeypatch):
    """Item 8: one line naming the solver's status, the time and the state; exit status 1."""
    from pvtol_design.controllers import mpc

    real = mpc._CondensedQP.solve

    def failing(self, z0, y_d, previous):
        v, info = real(self, z0, y_d, previous)
        if z0[0] > 0.5:  # x passes 0.5 m on its way to its peak of about 1 m (near t = 1.9 s)
            return None, {**info, "status": "infeasible"}
        return v, info

    monkeypatch.setattr(mpc._CondensedQP, "solve", failing)
    code, out, err = run(capsys, ["simulate", "--algorithm", "mpc", "--t-final", "5"])
    assert code == 1 and out == "" and len(err.splitlines()) == 1, err
    assert "the QP was not solved (infeasible) at the state [" in err and " at t = " in err and "s" in err
