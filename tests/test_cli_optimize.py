"""``pvtol-design optimize`` (issue 18 items 3 and 8)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from pvtol_design.cli import app as cli

pytest.importorskip("casadi")


def run(capsys, argv):
    code = cli.main(argv)
    out, err = capsys.readouterr()
    return code, out, err


@pytest.mark.parametrize("argv, message", [
    (["--thrust-max", "1.0"], "cannot hold the vehicle"),
    (["--mode", "min-effort", "--thrust-max", "1.5"], "needs --duration"),
    ([], "needs --thrust-max or --thrust-rate"),
    (["--thrust-max", "1.5", "--gimbal-limit", "95"], "--gimbal-limit must be between 0 and 90"),
    (["--thrust-max", "1.5", "--intervals", "2"], "--intervals must be between 4 and 400"),
    (["--thrust-max", "1.5", "--thrust-rate", "-1"], "--thrust-rate must be a finite number > 0"),
    (["--thrust-max", "1.5", "--csv", "/proc/plan.csv"], "--csv"),
])
def test_bad_input_is_refused_with_one_line_and_nothing_planned(capsys, monkeypatch, argv, message):
    import pvtol_design.controllers.trajopt as trajopt

    monkeypatch.setattr(trajopt, "optimize_transfer", lambda *a, **k: pytest.fail("planned"))
    code, out, err = run(capsys, ["optimize", "--from", "0,1", "--to", "5,3", *argv])
    assert code == 2 and out == "" and len(err.splitlines()) == 1 and message in err, err


def test_a_min_effort_plan_is_printed_and_its_nodes_written(capsys, tmp_path):
    csv = tmp_path / "plan.csv"
    code, out, err = run(capsys, ["optimize", "--from", "0,1", "--to", "2,1", "--mode", "min-effort",
                                  "--duration", "8", "--thrust-max", "1.2", "--gimbal-limit", "20",
                                  "--intervals", "30", "--csv", str(csv), "--json"])
    assert code == 0, err
    data = json.loads(out)
    table = np.loadtxt(csv, delimiter=",", skiprows=1)
    assert table.shape == (31, 9) and data["files"]["csv"] == str(csv)
    # the JSON's peaks and ratios are the CSV's nodes (written with 17 digits)
    assert data["optimized"]["thrust_peak"] == pytest.approx(table[:, 7].max(), rel=1e-15)
    assert data["optimized"]["gimbal_peak_deg"] == pytest.approx(math.degrees(np.abs(table[:, 8]).max()), rel=1e-15)
    assert data["optimized"]["limit_ratios"]["thrust_max"] == pytest.approx(table[:, 7].max() / 1.2, rel=1e-15)
    # it starts and ends in hover at the asked points, within the limits
    np.testing.assert_allclose(table[0, 1:7], [0, 0, 1, 0, 0, 0], atol=1e-9)
    np.testing.assert_allclose(table[-1, 1:7], [2, 0, 1, 0, 0, 0], atol=1e-9)
    assert table[:, 7].max() <= 1.2 * (1 + 1e-9) and np.abs(table[:, 8]).max() <= math.radians(20) * (1 + 1e-9)
    assert data["optimized"]["success"] and err == ""
    assert data["fastest_flat"] is None and data["optimized"]["duration"] == 8.0
    assert data["params"] == {"mass": 1.0, "gravity": 1.0, "inertia": 1.0, "arm_length": 1.0}


def test_an_infeasible_transfer_is_reported_and_no_plan_written(capsys, tmp_path):
    """2 m sideways in 8 s with |gamma| <= 8 deg and F <= 1.2 N cannot be done: IPOPT says
    so, the report says so on stderr, and no CSV is written (exit 0: the job ran)."""
    csv = tmp_path / "plan.csv"
    code, out, err = run(capsys, ["optimize", "--from", "0,1", "--to", "2,1", "--mode", "min-effort",
                                  "--duration", "8", "--thrust-max", "1.2", "--gimbal-limit", "8",
                                  "--intervals", "30", "--csv", str(csv)])
    assert code == 0 and "Infeasible" in out and not csv.exists()
    assert "no transfer found within the limits" in err and "--csv not written" in err
