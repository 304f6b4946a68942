"""The open-air options of simulate, compare and montecarlo (issue 12 items 5 and 6)."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from pvtol_design.cli import app as cli
from pvtol_design.model.params import PVTOLParams

NOISE = ["--noise", "0.01,0.01,0.005"]


def run(capsys, argv):
    code = cli.main(argv)
    out, err = capsys.readouterr()
    return code, out, err


def refused(capsys, argv, *needles):
    code, out, err = run(capsys, argv)
    assert code == 2 and out == "", err
    assert len(err.splitlines()) == 1 and err.startswith("pvtol-design: error: "), err
    for needle in needles:
        assert needle in err, err


BAD = [
    (["--drag", "-0.1"], "--drag must be a finite number >= 0"),
    (["--drag", "nan"], "--drag must be a finite number >= 0"),
    (["--noise", "-0.01,0.01,0.005", "--estimator", "kf"], "--noise standard deviations must be >= 0"),
    (["--noise", "0.01,0.01"], "--noise takes 3 or 9 comma-separated numbers"),
    (["--noise", "1,2,0,2,1,0,0,0,1", "--estimator", "kf"], "not positive semidefinite"),
    (["--noise", "1,2,0,0,1,0,0,0,1", "--estimator", "kf"], "not symmetric"),
    (["--gust", "0.1,0"], "--gust time constant must be > 0"),
    (["--gust", "0.1,-2"], "--gust time constant must be > 0"),
    (["--gust", "-0.1,1"], "--gust intensity must be >= 0"),
    (["--estimator", "kf"], "--estimator kf needs measurements"),
    (["--estimator", "ekf"], "--estimator ekf needs measurements"),
    (NOISE, "give --estimator kf or ekf"),
    (["--noise", "0,0.01,0.01", "--estimator", "kf"], "needs positive sensor noise"),
    (["--wind", "0.1"], "--wind takes 2 comma-separated numbers"),
    (["--wind", "inf,0"], "--wind values must be finite"),
    (NOISE + ["--estimator", "kf", "--dt", "0.1"], "--dt does not apply to a flight"),
    (NOISE + ["--estimator", "kf", "--backend", "python-control"], "--backend does not apply to a flight"),
    (NOISE + ["--estimator", "kf", "--gimbal-limit", "10"], "--gimbal-limit does not apply to a flight"),
    (NOISE + ["--estimator", "kf", "--sample-time", "0.01", "--delay", "0.01"], "--delay does not apply"),
    (["--wind", "1e308,0"], "beyond 1e+12"),
    (["--drag", "1e300"], "beyond 1e+12"),
    (NOISE + ["--estimator", "kf", "--drag", "300"], "too short for the flight computer's RK4 step"),
]
#: Options a job does not have (compare has no --dt; montecarlo none of these).
_ABSENT = {"simulate": (), "compare": ("--dt",), "montecarlo": ("--backend", "--delay", "--gimbal-limit", "--dt")}
CASES = [(job, argv, needle) for job in ("simulate", "compare", "montecarlo") for argv, needle in BAD
         if not any(a in argv for a in _ABSENT[job])]


@pytest.mark.parametrize("job, argv, needle", CASES)
def test_bad_open_air_options_are_one_line_errors(capsys, job, argv, needle):
    """Item 6: negative drag or noise, a non-positive correlation time, a covariance that is
    not positive semidefinite, an estimator without measurements: exit status 2, one line."""
    base = {"simulate": ["simulate", "--algorithm", "1"], "compare": ["compare"],
            "montecarlo": ["montecarlo", "--algorithm", "1"]}[job]
    refused(capsys, base + argv, needle)


def test_a_stiff_drag_counts_in_the_run_time_limit(capsys):
    """c / m = 1e5: RK45's steps shrink to the drag's time constant; the estimate of the run
    time (numpy, where `auto` starts a cold loop) refuses 1000 s of four controllers."""
    refused(capsys, ["compare", "--drag", "1e5"], "the limit is 10 minutes", "with numpy")


def test_simulate_in_wind_reports_the_open_air_and_the_offset(capsys):
    code, out, _ = run(capsys, ["simulate", "--algorithm", "1", "--wind", "0.1,0", "--t-final", "40",
                                "--accelerator", "numpy", "--json"])
    data = json.loads(out)
    assert code == 0 and data["status"] == "ok"
    assert data["open_air"]["wind"] == [0.1, 0.0] and data["open_air"]["drag"] == 0.0
    assert data["final_state"]["x"] == pytest.approx(-0.1 + 8 * math.atan(0.1), abs=1e-7)
    assert data["plant"] == {"mass": 1.0, "gravity": 1.0, "inertia": 1.0, "arm_length": 1.0}


def test_simulate_without_open_air_options_prints_what_it_printed_before(capsys):
    """Still air: the JSON has no open-air entry and the same numbers as --drag 0."""
    _, plain, _ = run(capsys, ["simulate", "--algorithm", "1", "--accelerator", "numpy", "--json"])
    _, drag0, _ = run(capsys, ["simulate", "--algorithm", "1", "--accelerator", "numpy", "--drag", "0", "--json"])
    a, b = json.loads(plain), json.loads(drag0)
    assert "open_air" not in a
    b.pop("open_air")
    a["timing"] = b["timing"] = None
    assert a == b


def test_simulate_flight_with_an_estimator_reports_rms_errors_and_writes_files(capsys, tmp_path):
    csv, png = tmp_path / "flight.csv", tmp_path / "flight.png"
    argv = ["simulate", "--algorithm", "1", "--gust", "0.05,1", *NOISE, "--estimator", "kf", "--seed", "3",
            "--t-final", "3", "--csv", str(csv), "--plot", str(png), "--json"]
    code, out, err = run(capsys, argv)
    assert code == 0, err
    data = json.loads(out)
    assert data["status"] == "ok"
    assert data["open_air"]["seed"] == 3 and data["open_air"]["estimator"] == "kf"
    table = np.loadtxt(csv, delimiter=",", skiprows=1)
    assert table.shape == (301, 1 + 6 + 6 + 2 + 3)
    # the summary's RMS figures recomputed with plain numpy from the CSV's own columns (written
    # with 10 significant digits: relative agreement 1e-8 leaves room for that rounding only)
    t, true, est = table[:, 0], table[:, 1:7], table[:, 7:13]
    np.testing.assert_allclose(t, np.arange(301) * 0.01, rtol=0, atol=1e-12)
    rms = lambda v: float(np.sqrt(np.mean(v ** 2)))  # noqa: E731
    for name, col in (("x", 0), ("y", 2), ("theta", 4)):
        assert data["rms_estimation_error"][name] == pytest.approx(rms(est[:, col] - true[:, col]), rel=1e-8)
    for name, err in (("x", true[:, 0]), ("y", true[:, 2] - 1.0), ("theta", true[:, 4])):
        assert data["rms_regulation_error"][name] == pytest.approx(rms(err), rel=1e-8)
    # filtered: the estimate is closer to the truth than the raw 1 cm / 5 mrad readings are
    assert data["rms_estimation_error"]["x"] < 0.01 and data["rms_estimation_error"]["theta"] < 0.005
    # the gust columns hold an OU path of intensity 0.05 N on x and y and none on the torque
    assert np.all(table[:, 17] == 0.0) and np.std(table[:, 15]) > 0.0 and np.std(table[:, 16]) > 0.0
    assert png.stat().st_size > 10_000
    _, again, _ = run(capsys, argv[:-5] + ["--json"])
    assert json.loads(again)["rms_estimation_error"] == data["rms_estimation_error"]  # same seed, same run
    _, other, _ = run(capsys, [a if a != "3" else "4" for a in argv[:-5]] + ["--json"])
    assert json.loads(other)["rms_estimation_error"] != data["rms_estimation_error"]


def test_compare_flies_every_controller_on_the_estimate(capsys):
    code, out, _ = run(capsys, ["compare", *NOISE, "--estimator", "ekf", "--t-final", "3", "--json"])
    data = json.loads(out)
    assert code == 0 and set(data["controllers"]) == {"Algorithm 1", "Algorithm 2", "Algorithm 3", "LQR"}
    for row in data["controllers"].values():
        assert row["status"] == "ok" and row["rms_estimation_error"]["x"] < 0.01


def test_montecarlo_over_noise_seeds(capsys):
    code, out, _ = run(capsys, ["montecarlo", "--algorithm", "1", "--n", "4", "--gust", "0.05,1", *NOISE,
                                "--estimator", "kf", "--t-final", "3", "--json"])
    data = json.loads(out)
    assert code == 0 and data["counts"] == {"ok": 4, "diverged": 0, "singular": 0}
    # runs 0..3 of seed 0 flown one at a time through the API (first_run=i), their RMS figures
    # computed with plain numpy from the states, and the summary's statistics recomputed from them
    from pvtol_design.analysis.open_air import table_controller
    from pvtol_design.controllers.estimators import Measurements
    from pvtol_design.model.environment import Gust
    from pvtol_design.simulation.open_air import Conditions, fly

    conditions = Conditions(gust=Gust((0.05, 0.05, 0.0), 1.0), estimator="kf",
                            measurements=Measurements(names=("x", "y", "theta"),
                                                      covariance=np.diag([0.01, 0.01, 0.005]) ** 2,
                                                      sample_time=0.01))
    controller, scenario = table_controller("1", PVTOLParams(), None)
    from dataclasses import replace
    scenario = replace(scenario, t_final=3.0)
    clean = fly(controller, scenario=scenario, conditions=conditions.still())
    dev_x, est_x = [], []
    for i in range(4):
        one = fly(controller, scenario=scenario, conditions=conditions, n_runs=1, first_run=i, seed=0)
        dev_x.append(np.sqrt(np.mean((one.states[0, 0] - clean.states[0, 0]) ** 2)))
        est_x.append(np.sqrt(np.mean((one.estimates[0, 0] - one.states[0, 0]) ** 2)))
    for key, values in (("rms_x", dev_x), ("est_rms_x", est_x)):
        stats = data["rms"][key]
        assert stats["mean"] == pytest.approx(np.mean(values), rel=1e-12)
        assert stats["std"] == pytest.approx(np.std(values), rel=1e-9)
        assert stats["p95"] == pytest.approx(np.percentile(values, 95), rel=1e-12)
    assert len(set(dev_x)) == 4  # four different noise paths, not one repeated


def test_a_flight_error_in_a_subprocess_has_no_traceback():
    proc = subprocess.run([sys.executable, "-m", "pvtol_design", "simulate", "--algorithm", "2", "--estimator", "kf"],
                          capture_output=True, text=True)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr and proc.stdout == ""


# --- property: the open-air options never traceback ------------------------------------------

from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

_VALUES = {
    "--drag": ["0", "0.05", "-1", "nan", "inf", "1e308", "x", ""],
    "--wind": ["0.1,0", "-0.1,0.2", "1e308,0", "nan,0", "1", "1,2,3", "", "a,b"],
    "--gust": ["0.05,1", "0,1", "0.1,0", "0.1,-1", "-1,1", "1e308,1e-308", "nan,1", "1", ""],
    "--noise": ["0.01,0.01,0.005", "0,0,0", "-1,0,0", "1,2,0,2,1,0,0,0,1", "1,0,0,0,1,0,0,0,1", "nan,0,0",
                "1e308,1,1", "1,2", ""],
    "--estimator": ["none", "kf", "ekf", "ukf", ""],
    "--seed": ["0", "7", "-1", "x", "1e3"],
}
_BASES = {
    "simulate": ["simulate", "--algorithm", "1", "--t-final", "0.2"],
    "compare": ["compare", "--controllers", "1", "--t-final", "0.2"],
    "montecarlo": ["montecarlo", "--algorithm", "1", "--n", "2", "--t-final", "0.2", "--no-progress"],
}


@settings(max_examples=60, derandomize=True, database=None, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(job=st.sampled_from(sorted(_BASES)),
       options=st.dictionaries(st.sampled_from(sorted(_VALUES)), st.none(), min_size=1, max_size=4),
       data=st.data())
def test_open_air_options_never_traceback(capsys, job, options, data):
    """Random combinations of the open-air options on each job: exit status 0 or 2, never a
    traceback; status 2 is one error line and nothing on stdout. (Deterministic: derandomized.)"""
    argv = list(_BASES[job])
    for option in options:
        if job == "montecarlo" and option == "--seed":
            argv += ["--seed", data.draw(st.sampled_from(["0", "3"]))]
            continue
        argv += [option, data.draw(st.sampled_from(_VALUES[option]))]
    code, out, err = run(capsys, argv)
    assert code in (0, 2), (argv, err)
    assert "Traceback" not in err and "internal error" not in err, (argv, err)
    if code == 2:
        assert out == "" and len(err.splitlines()) == 1 and err.startswith("pvtol-design: error: "), (argv, err)


def test_montecarlo_over_noise_seeds_resumes_from_a_checkpoint(capsys, tmp_path):
    path = tmp_path / "mc.ckpt"
    argv = ["montecarlo", "--algorithm", "1", "--n", "4", *NOISE, "--estimator", "kf", "--t-final", "2",
            "--checkpoint", str(path), "--json"]
    _, first, _ = run(capsys, argv)
    _, again, _ = run(capsys, argv)  # every chunk read back
    assert json.loads(first) == json.loads(again)
    refused(capsys, [a if a != "4" else "5" for a in argv], "different run: n 4 there, 5 here")
