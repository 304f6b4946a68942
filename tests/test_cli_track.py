"""``pvtol-design track`` (issue 6, item 4), called as cli.main([...]) and once as a subprocess."""

from __future__ import annotations

import csv
import json
import math
import re
import subprocess
import sys

import numpy as np
import pytest

from pvtol_design.cli import app as cli
from pvtol_design.model import flat
from pvtol_design.model.params import PVTOLParams

NUMBER = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:e[-+]?\d+)?"
MANEUVER = ["track", "--from=0,1", "--to=5,3", "--duration", "10"]


def run(capsys, argv):
    code = cli.main(argv)
    out, err = capsys.readouterr()
    return code, out, err


def report_value(text: str, label: str) -> float:
    match = re.search(rf"^\s*{re.escape(label)}\s+({NUMBER})", text, flags=re.M)
    assert match, text
    return float(match.group(1))


def test_track_is_a_registered_subcommand():
    cli.load_commands()
    assert "track" in cli.SUBCOMMANDS


def test_issue_maneuver_json_reports_plan_and_tracking_error(capsys):
    """(0, 1) -> (5, 3) in 10 s: the plan's peaks are those of plan_point_to_point, and the
    nominal tracking error is below 1e-2 (issue 6 items 4, 5)."""
    code, out, err = run(capsys, [*MANEUVER, "--hold", "2", "--json"])
    assert code == 0 and err == ""
    data = json.loads(out)
    assert set(data) == {"start", "end", "duration", "hold", "basis", "n_basis", "params",
                         "plant_params", "mass_mismatch", "plan", "tracking", "controller", "files"}
    assert data["start"] == [0, 1] and data["end"] == [5, 3] and data["duration"] == 10
    plan = flat.plan_point_to_point((0, 1), (5, 3), 10.0).feasibility
    assert data["plan"]["feasible"] is True
    assert data["plan"]["thrust_peak"] == pytest.approx(plan.thrust_peak)
    assert data["plan"]["gimbal_peak"] == pytest.approx(plan.gimbal_peak)
    assert data["plan"]["gimbal_peak_deg"] == pytest.approx(math.degrees(plan.gimbal_peak))
    assert data["plan"]["fbar_min"] == pytest.approx(plan.fbar_min)
    assert data["plan"]["thrust_max"] is None and data["plan"]["violations"] == []
    run_ = data["tracking"]
    assert run_["status"] == "ok" and run_["t_end"] == pytest.approx(12.0)
    # the feedforward is exact on the nominal plant: what is left is the integration error,
    # about rtol = 1e-9 times the 5.4 m travelled (measured 1.1e-10 m, states 4.6e-10)
    bound = 10 * 1e-9 * math.hypot(5, 2)
    assert run_["max_position_error"] < bound
    assert run_["max_state_error"] < bound
    assert 0 <= run_["rms_position_error"] <= run_["max_position_error"]
    assert 0 <= run_["final_position_error"] <= run_["max_position_error"]
    assert data["plant_params"] == data["params"] == PVTOLParams().as_dict()
    gains = np.array(data["controller"]["gains"])
    assert gains.shape == (2, 8) and len(data["controller"]["gain_columns"]) == 8
    assert data["files"] == {"plot": None, "csv": None, "animation": None}


def test_text_report_and_a_dash_leading_start_point(capsys):
    """``--from -1,2`` as written (stock argparse would reject it)."""
    code, out, err = run(capsys, ["track", "--from", "-1,2", "--to", "1,2.5", "--duration", "8",
                                  "--hold", "1"])
    assert code == 0 and err == ""
    assert out.startswith("trajectory: (-1, 2) -> (1, 2.5) in 8 s")
    assert "plan (dense check, 1001 points): feasible: the flat map is regular" in out
    assert report_value(out, "max position error") < 10 * 1e-9 * math.hypot(2, 0.5)  # exact feedforward
    plan = flat.plan_point_to_point((-1, 2), (1, 2.5), 8.0).feasibility
    assert report_value(out, "peak gimbal |gamma|") == float(f"{math.degrees(plan.gimbal_peak):.4g}")
    assert report_value(out, "peak thrust F") == float(f"{plan.thrust_peak:.6g}")


def test_mass_mismatch_gives_a_bounded_nonzero_error(capsys):
    """+10 % mass: error between 5 cm and 15 cm (test_tracking derives the bound)."""
    code, out, _ = run(capsys, [*MANEUVER, "--mass-mismatch", "0.1", "--json"])
    assert code == 0
    data = json.loads(out)
    assert data["plant_params"]["mass"] == pytest.approx(1.1)
    assert data["params"]["mass"] == 1.0
    assert data["mass_mismatch"] == 0.1
    assert 0.05 < data["tracking"]["max_position_error"] < 0.15
    code, out, _ = run(capsys, [*MANEUVER, "--mass-mismatch", "-0.1", "--hold", "1"])
    assert code == 0
    assert "mass 0.9 kg (-10.0% of nominal)" in out


def test_limits_are_passed_to_the_planner(capsys):
    code, out, _ = run(capsys, [*MANEUVER, "--gimbal-limit", "16", "--thrust-max", "1.5",
                                "--hold", "1", "--json"])
    assert code == 0
    plan = json.loads(out)["plan"]
    assert plan["feasible"] is True
    assert plan["gimbal_max"] == pytest.approx(math.radians(16))
    assert plan["thrust_max"] == 1.5
    assert plan["gimbal_peak_deg"] <= 16 * (1 + 1e-9)
    assert json.loads(out)["n_basis"] == 14


def test_an_infeasible_plan_is_refused_with_status_2_in_degrees(capsys):
    """5 deg cannot move 5 m in 10 s (see test_flat): one error line with the peaks and the
    limits in the user's units, nothing tracked (issue 10 items 7, 9; it used to print a
    tracking report "ok" with a large error, status 1)."""
    code, out, err = run(capsys, [*MANEUVER, "--gimbal-limit", "5", "--thrust-max", "1.5",
                                  "--basis", "bezier", "--hold", "0"])
    assert code == 2 and out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("pvtol-design: error: the manoeuvre cannot be flown")
    assert re.search(r"gimbal \|gamma\| peaks at [\d.]+ deg > --gimbal-limit 5 deg", lines[0])
    assert " rad" not in lines[0]


def test_the_help_example_with_limits_is_feasible_and_tracked(capsys):
    """The --help example (issue 10 item 7: it was --duration 8, infeasible: 91 N against 1.5 N)."""
    code, out, _ = run(capsys, ["--help"] and ["track", "--help"])
    example = re.search(r"pvtol-design (track --from -1,2 .*--json)", out).group(1).split()
    code, out, err = run(capsys, example)
    assert code == 0, err
    data = json.loads(out)
    assert data["plan"]["feasible"] and data["tracking"]["status"] == "ok"
    assert data["plan"]["gimbal_peak_deg"] <= 20 and data["plan"]["thrust_peak"] <= 1.5
    assert data["tracking"]["max_position_error"] < 1e-6


@pytest.mark.parametrize("duration", ["1e-6", "1e9", "0.05", "5000"])
def test_extreme_durations_are_refused_up_front_with_the_limit(capsys, duration):
    """Issue 10 item 6: --duration 1e-6 and 1e9 ended in a RuntimeError traceback."""
    code, out, err = run(capsys, ["track", "--from", "0,1", "--to", "5,3", "--duration", duration])
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and "outside 0.1..3000 s" in err and "singular" in err


def test_a_long_hold_is_refused_with_the_memory_limit(capsys):
    code, _, err = run(capsys, [*MANEUVER, "--hold", "1e7"])
    assert code == 2 and "at most 500000" in err and "memory" in err


def test_the_duration_limits_are_the_planners():
    from pvtol_design.cli import track

    assert (track.MIN_DURATION, track.MAX_DURATION) == (flat.MIN_DURATION, flat.MAX_DURATION)
    with pytest.raises(ValueError, match="between 0.1 and 3000 s"):
        flat.plan_point_to_point((0, 1), (5, 3), 1e9)


def test_an_early_stop_exits_0_and_says_so(capsys):
    """One exit-status rule (issue 10 item 9): a run that stopped early is a result, status 0
    (it was 1 for track and 0 for simulate)."""
    code, out, err = run(capsys, [*MANEUVER, "--mass-mismatch", "-0.95", "--hold", "0", "--json"])
    data = json.loads(out)
    assert data["tracking"]["status"] == "diverged"  # a plant 20x lighter than planned flies away
    assert code == 0
    assert err.startswith("pvtol-design: warning: the tracking run stopped early")


def test_a_failed_write_names_the_path_and_still_prints_the_report(capsys, tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    target = blocker / "track.csv"  # a path under a regular file: unwritable even as root
    code, out, err = run(capsys, [*MANEUVER, "--hold", "0", "--csv", str(target)])
    assert code == 2 and "--csv" in err  # checked before planning: the directory does not exist
    # a failure during the write itself (the directory vanishes after the check)
    from pvtol_design.cli import track

    real = track.write_csv

    def failing(path, names, data):
        raise PermissionError(13, "Permission denied", str(path.parent / ".track.csv.x1y2.tmp"))

    track.write_csv = failing
    try:
        code, out, err = run(capsys, [*MANEUVER, "--hold", "0", "--csv", str(tmp_path / "t.csv")])
    finally:
        track.write_csv = real
    assert code == 1
    assert out.startswith("trajectory: (0, 1) -> (5, 3)")  # the report of the run that succeeded
    assert err.strip().splitlines()[-1] == (
        f"pvtol-design: error: could not write --csv {tmp_path / 't.csv'}: Permission denied "
        "(no partial file left; an existing file is unchanged)"
    )
    assert ".tmp" not in err


def test_plot_and_csv_are_written_atomically(capsys, tmp_path):
    plot, table = tmp_path / "track.png", tmp_path / "track.csv"
    code, out, _ = run(capsys, [*MANEUVER, "--hold", "1", "--mass-mismatch", "0.1",
                                "--plot", str(plot), "--csv", str(table), "--json"])
    assert code == 0
    data = json.loads(out)
    assert data["files"] == {"plot": str(plot), "csv": str(table), "animation": None}
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["track.csv", "track.png"]  # no temp files
    with table.open() as handle:
        rows = list(csv.reader(handle))
    header, values = rows[0], np.array(rows[1:], dtype=float)
    assert header[:3] == ["t", "x", "xdot"] and header[-1] == "position_error"
    assert values.shape == (1101, len(header))  # 11 s at dt = 0.01
    col = {name: values[:, i] for i, name in enumerate(header)}
    np.testing.assert_allclose(col["t"][[0, -1]], [0, 11])
    # the position error column is |(x, y) - (x_ref, y_ref)| of the other columns
    np.testing.assert_allclose(col["position_error"],
                               np.hypot(col["x"] - col["x_ref"], col["y"] - col["y_ref"]), atol=1e-8)
    assert np.max(col["position_error"]) == pytest.approx(data["tracking"]["max_position_error"], rel=1e-6)
    # and the reference columns are the plan's
    states, _ = flat.plan_point_to_point((0, 1), (5, 3), 10.0).eval(col["t"])
    np.testing.assert_allclose(col["theta_ref"], states[4], atol=1e-8)


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--from", "1", "--to", "5,3", "--duration", "10"], "argument --from: expected two numbers"),
        (["--from", "a,b", "--to", "5,3", "--duration", "10"], "expected two numbers"),
        (["--from", "0,nan", "--to", "5,3", "--duration", "10"], "finite"),
        (["--to", "5,3", "--duration", "10"], "--from"),
        (["--from", "0,1", "--to", "5,3", "--duration", "0"], "duration"),
        (["--from", "0,1", "--to", "5,3", "--duration", "-2"], "duration"),
        (["--from", "0,1", "--to", "5,3", "--duration", "10", "--mass-mismatch", "-1"], "--mass-mismatch"),
        (["--from", "0,1", "--to", "5,3", "--duration", "10", "--hold", "-1"], "--hold"),
        (["--from", "0,1", "--to", "5,3", "--duration", "10", "--gimbal-limit", "95"], "--gimbal-limit"),
        (["--from", "0,1", "--to", "5,3", "--duration", "10", "--thrust-max", "0.5"],
         "--thrust-max must be a finite number above the hover thrust m g = 1 N, got 0.5 N"),
        (["--from", "0,1", "--to", "5,3", "--duration", "10", "--mass", "-1"], "mass"),
        (["--from", "0,1", "--to", "5,3", "--duration", "10", "--plot", "out.txt"], "--plot out.txt: unsupported file type"),
        (["--from", "0,1", "--to", "5,3", "--duration", "10", "--plot", "/nonexistent/dir/a.png"], "does not exist"),
        (["--from", "0,1", "--to", "5,3", "--duration", "10", "--csv", "/nonexistent/dir/a.csv"], "does not exist"),
    ],
)
def test_bad_input_exits_2_with_one_line(capsys, extra, message):
    code, out, err = run(capsys, ["track", *extra])
    assert code == 2
    assert out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("pvtol-design: error: ")
    assert message in lines[0]


def test_help_lists_the_options(capsys):
    code, out, _ = run(capsys, ["track", "--help"])
    assert code == 0
    for option in ("--from", "--to", "--duration", "--plot", "--csv", "--json", "--mass-mismatch",
                   "--gimbal-limit", "--thrust-max", "--hold"):
        assert option in out


def test_subprocess_smoke(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "pvtol_design", "track", "--from", "0,1", "--to", "5,3",
         "--duration", "10", "--hold", "1", "--json"],
        capture_output=True, text=True, timeout=300, cwd=tmp_path, check=False,
    )
    assert proc.returncode == 0, proc.stderr
    data = json.loads(proc.stdout)
    assert data["tracking"]["status"] == "ok"
    assert data["tracking"]["max_position_error"] < 10 * 1e-9 * math.hypot(5, 2)  # exact feedforward
