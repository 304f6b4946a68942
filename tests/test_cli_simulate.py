"""``pvtol-design simulate`` and ``pvtol-design table1``, called as main([...]) and once as a
subprocess.

The CLI is a thin layer over `simulate`: its numbers are checked against `simulate` called
here with the same arguments, and its paper-scenario results against values typed from the
paper (sec 2.1.1, 2.3.1, Table 1).
"""

from __future__ import annotations

import inspect
import json
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import pvtol_design.simulation.simulate as simulate_module
from pvtol_design.analysis.metrics import metrics_to_dict, response_metrics
from pvtol_design.cli import app as cli
from pvtol_design.cli import simulate as cli_simulate
from pvtol_design.controllers.algorithms import make_controller
from pvtol_design.controllers.design import place_gains
from pvtol_design.model.params import STATES, PVTOLParams
from pvtol_design.simulation.simulate import simulate

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
PDF_MAGIC = b"%PDF-"
HEADER = "t,x,xdot,y,ydot,theta,thetadot,f,tau,F,gamma"
PAPER_X0_ALG1 = (0.1, 0.2, 0.1, 0.2, 0.1, 0.12)  # sec 2.1.1
ARGV_X0 = ["simulate", "--algorithm", "1", "--x0", "-0.1,0.2,0.1,0.2,0.1,0.12"]


def run(capsys, argv):
    code = cli.main(argv)
    out, err = capsys.readouterr()
    return code, out, err


def run_json(capsys, argv):
    code, out, err = run(capsys, [*argv, "--json"])
    assert code == 0, err
    assert err == ""
    return json.loads(out)


def read_csv(path: Path) -> tuple[str, np.ndarray]:
    text = path.read_text()
    header = text.split("\n", 1)[0]
    return header, np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)


def expected_columns(response) -> np.ndarray:
    return np.column_stack([response.signal(name) for name in HEADER.split(",")])


def no_temporary_files(directory: Path) -> bool:
    return not [p for p in directory.iterdir() if p.name.endswith(".tmp")]


@pytest.fixture
def no_simulation(monkeypatch):
    """Make any simulation fail loudly: for checks that must happen before simulating."""

    def refuse(*args, **kwargs):
        raise AssertionError("simulate was called")

    monkeypatch.setattr(simulate_module, "simulate", refuse)


# --- the text summary ------------------------------------------------------------------------


def test_exact_argv_with_negative_x0_runs_and_prints_the_final_state(capsys):
    """`--x0 -0.1,...` as typed (stock argparse would take the value for an option)."""
    code, out, err = run(capsys, ARGV_X0)
    assert code == 0 and err == ""
    expected = simulate(algorithm=1, x0=(-0.1, 0.2, 0.1, 0.2, 0.1, 0.12)).final_state()
    lines = out.split("final state", 1)[1].splitlines()
    printed = {}
    for line in lines[1:]:
        parts = line.split()
        if len(parts) == 2 and parts[0] in STATES:
            printed[parts[0]] = float(parts[1])
    assert sorted(printed) == sorted(STATES)
    for name in STATES:
        assert printed[name] == pytest.approx(expected[name], rel=1e-5, abs=1e-300)
    assert "x -0.1, xdot 0.2, y 0.1, ydot 0.2, theta 0.1, thetadot 0.12" in out
    assert "outcome: completed (status ok, t_end = 30 s); converged" in out


def test_text_summary_of_paper_scenario_alg1_cites_sec_2_1_1_and_table1_rise_time(capsys):
    """Algorithm 1's paper scenario (sec 2.1.1): the summary names it; its rise time of y is
    the paper's 3.52 s (Table 1) within 2 %, and every metric line is present."""
    code, out, err = run(capsys, ["simulate", "--algorithm", "1"])
    assert code == 0 and err == ""
    assert "scenario paper-alg1 (the paper's, sec 2.1.1)" in out
    assert "controller: k1 8, k2 8, k3 1, k4 4" in out  # sec 2.1: four poles at -1
    rise = float(out.split("rise time (10-90 %) ")[1].split(" s")[0])
    assert rise == pytest.approx(3.52, rel=0.02)
    for label in ("y (step 0 -> 1)", "x (regulated to 0)", "theta (regulated to 0)"):
        assert label in out


# --- --json ------------------------------------------------------------------------------------


def test_json_summary_matches_simulate_paper_alg1_sec_2_1_1(capsys):
    summary = run_json(capsys, ["simulate", "--algorithm", "1"])
    response = simulate(algorithm=1)
    for key in ("final_state", "metrics", "diverged", "t_diverged", "status", "message", "scenario"):
        assert key in summary
    assert summary["final_state"] == response.final_state()
    assert summary["metrics"] == json.loads(json.dumps(metrics_to_dict(response_metrics(response))))
    assert summary["status"] == "ok" and summary["message"] is None
    assert summary["diverged"] is False and summary["t_diverged"] is None
    assert summary["t_end"] == 30.0 and summary["samples"] == 3001
    assert summary["scenario"] == {
        "name": "paper-alg1", "algorithm": 1, "paper_section": "2.1.1",
        "x0": dict(zip(STATES, PAPER_X0_ALG1, strict=False)), "y_d": 1.0, "t_final": 30.0,
    }
    # sec 2.1.1: x, theta -> 0 and y -> y_d = 1 (within 1e-6 at 30 s)
    final = summary["final_state"]
    assert abs(final["x"]) < 1e-6 and abs(final["theta"]) < 1e-6 and abs(final["y"] - 1) < 1e-6
    assert summary["converged"] is True and summary["final_error"] < 1e-6
    assert summary["plant"] == {"mass": 1.0, "gravity": 1.0, "inertia": 1.0, "arm_length": 1.0}
    assert {k: summary["controller"][k] for k in ("k1", "k2", "k3", "k4")} == {
        "k1": 8.0, "k2": 8.0, "k3": 1.0, "k4": 4.0}  # sec 2.1, eq 31
    assert summary["files"] == {"csv": None, "plot": None}


def test_json_of_a_diverging_alg1_run_reports_when_it_stopped_sec_3(capsys):
    """Sec 3: Algorithm 1 fails when x(0) is far from the origin; the run stops as
    diverged (the vehicle tumbles past |theta| = pi), exit status 0, and the summary says
    when. Both runs on numpy: `auto` may pick numba in one process and numpy in the other
    once the loop is compiled on disk, and the two agree only to the solver's tolerance."""
    x0 = (10.0, 0.0, 1.0, 0.0, 0.0, 0.0)
    summary = run_json(capsys, ["simulate", "--algorithm", "1", "--x0", "10,0,1,0,0,0", "--accelerator", "numpy"])
    response = simulate(algorithm=1, x0=x0, accelerator="numpy")
    assert response.status == "diverged"
    assert summary["status"] == "diverged" and summary["diverged"] is True
    assert summary["t_diverged"] == summary["t_end"] == response.t_end
    assert 0 < summary["t_diverged"] < 30
    assert summary["final_time"] <= summary["t_diverged"]
    assert summary["message"] == response.message and "tumbled at t =" in summary["message"]
    assert summary["converged"] is False
    assert summary["final_state"] == response.final_state()


def test_json_of_a_singular_alg2_run(capsys):
    """Algorithm 2 divides by cos(theta) (eq 32): a spin-up to |theta| = pi/2 stops the run."""
    argv = ["simulate", "--algorithm", "2", "--x0", "0,0,0,0,0,30", "--t-final", "10"]
    summary = run_json(capsys, argv)
    response = simulate(algorithm=2, x0=(0, 0, 0, 0, 0, 30), t_final=10)
    assert summary["status"] == response.status == "singular"
    assert summary["diverged"] is True and summary["t_diverged"] == response.t_end
    assert "cos(theta)" in summary["message"]


def test_a_run_that_stops_before_its_second_sample_still_reports(capsys, tmp_path):
    """A spin-up of 1000 rad/s reaches |theta| = pi/2 within 2 ms: one sample, no metrics,
    a one-row CSV, exit status 0."""
    path = tmp_path / "one.csv"
    argv = ["simulate", "--algorithm", "2", "--x0", "0,0,0,0,0,1000", "--accelerator", "numpy",
            "--csv", str(path)]
    summary = run_json(capsys, argv)
    # theta = pi/2 - 1e-6 (the singular margin) at 1000 rad/s takes 1.5708 ms; the controller's
    # torque only slows the spin (measured: 0.8 % later), never speeds it up
    spin_time = (math.pi / 2 - 1e-6) / 1000.0
    assert summary["status"] == "singular" and spin_time <= summary["t_diverged"] <= 1.02 * spin_time
    assert summary["samples"] == 1 and summary["metrics"] == {}
    assert set(summary["metrics_notes"]) == {"x", "y", "theta"}
    _, data = read_csv(path)
    assert data.shape == (1, 11) and data[0, 6] == 1000.0


def test_controller_plant_and_scenario_options_reach_simulate(capsys):
    argv = ["simulate", "--algorithm", "2", "--a", "0.05", "--damping", "8", "--x0", "1,0,0,0,0,0",
            "--y-d", "5", "--t-final", "20", "--dt", "0.05", "--mass", "2", "--gravity", "9.81"]
    summary = run_json(capsys, argv)
    params = PVTOLParams(mass=2.0, gravity=9.81)
    response = simulate(make_controller(2, a=0.05, damping=8.0, params=params), params=params,
                        x0=(1, 0, 0, 0, 0, 0), y_d=5, t_final=20, dt=0.05)
    assert summary["final_state"] == response.final_state()
    assert summary["samples"] == 401
    assert summary["controller"]["a"] == 0.05 and summary["controller"]["damping"] == 8.0
    assert summary["controller"]["b"] == 1.0  # the paper's (eq 34)
    assert summary["plant"]["mass"] == 2.0 and summary["controller"]["mass"] == 2.0
    assert summary["scenario"]["name"] == "paper-alg2-custom"
    assert summary["scenario"]["paper_section"] is None


def test_poles_option_places_the_gains(capsys):
    argv = ["simulate", "--algorithm", "1", "--poles", "-2,-2,-1,-1", "--t-final", "5"]
    summary = run_json(capsys, argv)
    gains = place_gains([-2, -2, -1, -1]).as_dict()
    assert {k: summary["controller"][k] for k in gains} == gains
    response = simulate(make_controller(1, gains=place_gains([-2, -2, -1, -1])), t_final=5)
    assert summary["final_state"] == response.final_state()


def test_unstable_poles_need_allow_unstable_and_warn(capsys):
    argv = ["simulate", "--algorithm", "1", "--poles", "0.1,-1,-1,-1", "--t-final", "5"]
    code, out, err = run(capsys, argv)
    assert code == 2 and out == "" and "allow" in err and len(err.splitlines()) == 1
    code, out, err = run(capsys, [*argv, "--allow-unstable", "--json"])
    assert code == 0
    assert err.startswith("pvtol-design: warning:") and len(err.splitlines()) == 1
    summary = json.loads(out)
    # a pole at +0.1 grows like e^(0.1 t): over 5 s the run completes, unconverged
    assert summary["status"] == "ok" and summary["converged"] is False and summary["t_end"] == 5.0


def test_python_control_backend_agrees_with_fast_backend(capsys):
    argv = ["simulate", "--algorithm", "1", "--t-final", "5", "--rtol", "1e-10", "--atol", "1e-12"]
    fast = run_json(capsys, [*argv, "--backend", "fast"])
    reference = run_json(capsys, [*argv, "--backend", "python-control"])
    assert reference["backend"] == "python-control"
    for name in STATES:
        assert reference["final_state"][name] == pytest.approx(fast["final_state"][name], abs=1e-8)


def test_numpy_accelerator_agrees(capsys):
    argv = ["simulate", "--algorithm", "3", "--t-final", "20"]
    compiled = run_json(capsys, argv)
    plain = run_json(capsys, [*argv, "--accelerator", "numpy"])
    for name in STATES:
        assert plain["final_state"][name] == pytest.approx(compiled["final_state"][name], abs=1e-9)


def test_y_d_zero_has_no_step_metrics_but_regulation_metrics(capsys):
    summary = run_json(capsys, ["simulate", "--algorithm", "1", "--y-d", "0", "--t-final", "5"])
    assert "y" not in summary["metrics"] and "no step" in summary["metrics_notes"]["y"]
    assert set(summary["metrics"]) == {"x", "theta"}
    code, out, _ = run(capsys, ["simulate", "--algorithm", "1", "--y-d", "0", "--t-final", "5"])
    assert code == 0 and "no metrics: y_final equals y_initial" in out


# --- --csv and --plot --------------------------------------------------------------------------


def test_csv_has_the_header_and_simulates_samples(capsys, tmp_path):
    path = tmp_path / "alg1.csv"
    code, out, err = run(capsys, [*ARGV_X0, "--csv", str(path)])
    assert code == 0 and err == "" and str(path) in out
    header, data = read_csv(path)
    assert header == HEADER
    response = simulate(algorithm=1, x0=(-0.1, 0.2, 0.1, 0.2, 0.1, 0.12))
    assert data.shape == (3001, 11) == (response.t.size, len(HEADER.split(",")))
    np.testing.assert_array_equal(data, expected_columns(response))  # repr round-trips exactly
    np.testing.assert_allclose(data[:, 0], np.linspace(0.0, 30.0, 3001), rtol=0, atol=1e-12)
    np.testing.assert_array_equal(data[0, 1:7], [-0.1, 0.2, 0.1, 0.2, 0.1, 0.12])
    assert no_temporary_files(tmp_path)


def test_csv_of_a_diverged_run_holds_the_samples_up_to_the_stop(capsys, tmp_path):
    path = tmp_path / "diverged.csv"
    code, _, _ = run(capsys, ["simulate", "--algorithm", "1", "--x0", "10,0,1,0,0,0", "--csv", str(path)])
    assert code == 0
    response = simulate(algorithm=1, x0=(10, 0, 1, 0, 0, 0))
    _, data = read_csv(path)
    assert data.shape[0] == response.t.size and data[-1, 0] <= response.t_end < 30
    np.testing.assert_array_equal(data, expected_columns(response))


@pytest.mark.parametrize("suffix, magic", [(".png", PNG_MAGIC), (".pdf", PDF_MAGIC), (".PNG", PNG_MAGIC)])
def test_plot_writes_a_real_figure(capsys, tmp_path, suffix, magic):
    path = tmp_path / f"alg1{suffix}"
    code, _, err = run(capsys, ["simulate", "--algorithm", "1", "--t-final", "10", "--plot", str(path)])
    assert code == 0 and err == ""
    assert path.read_bytes().startswith(magic)
    assert path.stat().st_size > 5000
    assert no_temporary_files(tmp_path)


def test_bad_plot_extension_fails_before_simulating(capsys, tmp_path, no_simulation):
    code, out, err = run(capsys, ["simulate", "--algorithm", "1", "--plot", str(tmp_path / "f.svg")])
    assert code == 2 and out == ""
    assert err == f"pvtol-design: error: --plot {tmp_path / 'f.svg'}: unsupported file type '.svg'; use .png or .pdf\n"
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("option", ["--csv", "--plot"])
def test_missing_output_directory_fails_before_simulating(capsys, tmp_path, no_simulation, option):
    target = tmp_path / "missing" / "out.png"
    code, out, err = run(capsys, ["simulate", "--algorithm", "1", option, str(target)])
    assert code == 2 and out == "" and "does not exist" in err and len(err.splitlines()) == 1


@pytest.mark.parametrize("option, name", [("--csv", "a.csv"), ("--plot", "a.png")])
def test_unwritable_output_path_fails_before_simulating(capsys, tmp_path, no_simulation, option, name):
    """A path under a regular file cannot be written by anyone, root included (CI runs as
    root, where a chmod 0500 directory is writable): refused up front, nothing written."""
    blocker = tmp_path / "blocker"
    blocker.write_text("a regular file")
    code, out, err = run(capsys, ["simulate", "--algorithm", "1", option, str(blocker / name)])
    assert code == 2 and out == "" and len(err.splitlines()) == 1
    assert f"{option} {blocker / name}" in err and "is not a directory" in err
    assert [p.name for p in tmp_path.iterdir()] == ["blocker"] and blocker.read_text() == "a regular file"


def test_csv_write_failing_midway_leaves_no_file(capsys, tmp_path, monkeypatch):
    """A failure after part of the rows were written: no file, no temporary file, exit 1."""
    calls = {"n": 0}

    def failing_repr(value):
        calls["n"] += 1
        if calls["n"] > 5000:
            raise OSError(28, "No space left on device")
        return repr(value)

    monkeypatch.setattr(cli_simulate, "repr", failing_repr, raising=False)
    path = tmp_path / "out.csv"
    code, out, err = run(capsys, [*ARGV_X0, "--csv", str(path)])
    assert calls["n"] > 5000  # the writer did get part of the way
    assert code == cli_simulate.EXIT_WRITE_FAILED == 1
    assert err.startswith("pvtol-design: error: could not write") and len(err.splitlines()) == 1
    assert str(path) in err and ".tmp" not in err  # the user's path, not the temporary file
    assert list(tmp_path.iterdir()) == []


def test_a_failed_write_still_prints_the_summary_of_the_run(capsys, tmp_path, monkeypatch):
    """Issue 10 item 9: the run succeeded, only its file did not: its summary is printed."""
    def failing_fsync(fd):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(cli_simulate.os, "fsync", failing_fsync)
    path = tmp_path / "out.csv"
    code, out, err = run(capsys, [*ARGV_X0, "--csv", str(path)])
    assert code == 1 and out.startswith("Algorithm 1, scenario")
    assert err == f"pvtol-design: error: could not write --csv {path}: No space left on device " \
                  "(no partial file left; an existing file is unchanged)\n"


def test_failed_write_keeps_an_existing_good_file(capsys, tmp_path, monkeypatch):
    """The good file from an earlier run survives a run whose write fails at the sync."""
    path = tmp_path / "out.csv"
    assert cli.main([*ARGV_X0, "--csv", str(path)]) == 0
    good = path.read_bytes()
    capsys.readouterr()

    def failing_fsync(fd):
        raise OSError(5, "Input/output error")

    monkeypatch.setattr(cli_simulate.os, "fsync", failing_fsync)
    code, out, err = run(capsys, ["simulate", "--algorithm", "1", "--t-final", "3", "--csv", str(path)])
    assert code == 1 and out.startswith("Algorithm 1, scenario") and "Input/output error" in err
    assert path.read_bytes() == good
    assert [p.name for p in tmp_path.iterdir()] == ["out.csv"]


def test_failed_figure_keeps_an_existing_good_figure(capsys, tmp_path, monkeypatch):
    from matplotlib.figure import Figure

    path = tmp_path / "fig.png"
    assert cli.main(["simulate", "--algorithm", "1", "--t-final", "3", "--plot", str(path)]) == 0
    good = path.read_bytes()
    capsys.readouterr()

    def broken_savefig(self, handle, **kwargs):
        handle.write(PNG_MAGIC + b"partial")
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(Figure, "savefig", broken_savefig)
    code, _, err = run(capsys, ["simulate", "--algorithm", "1", "--t-final", "3", "--plot", str(path)])
    assert code == 1 and "No space left" in err
    assert path.read_bytes() == good
    assert [p.name for p in tmp_path.iterdir()] == ["fig.png"]


def test_atomic_write_text_replaces_and_keeps_permissions(tmp_path):
    path = tmp_path / "a.txt"
    cli_simulate.atomic_write_text(path, "one\n")
    cli_simulate.atomic_write_text(path, "two\n")
    assert path.read_text() == "two\n"
    umask = os.umask(0)
    os.umask(umask)
    assert path.stat().st_mode & 0o777 == 0o666 & ~umask
    with pytest.raises(RuntimeError):
        with cli_simulate.atomic_open(path) as handle:
            handle.write("three, half")
            raise RuntimeError("interrupted")
    assert path.read_text() == "two\n"
    assert [p.name for p in tmp_path.iterdir()] == ["a.txt"]


# --- bad input ---------------------------------------------------------------------------------

BAD_INPUT = [
    (["--algorithm", "4"], "invalid choice: '4'"),
    ([], "required: --algorithm"),
    (["--algorithm", "1", "--x0", "-0.1,0.2,0.1,0.2,0.1"], "--x0 needs 6 comma-separated values"),
    (["--algorithm", "1", "--x0", "0,0,zero,0,0,0"], "--x0: not a number: 'zero'"),
    (["--algorithm", "1", "--x0", "nan,0,0,0,0,0"], "must be finite"),
    (["--algorithm", "1", "--x0"], "expected one argument"),
    (["--algorithm", "1", "--t-final", "-5"], "--t-final must be positive"),
    (["--algorithm", "1", "--t-final", "0"], "--t-final must be positive"),
    (["--algorithm", "1", "--t-final", "abc"], "not a number: 'abc'"),
    (["--algorithm", "1", "--y-d", "inf"], "--y-d must be finite"),
    (["--algorithm", "1", "--dt", "0"], "--dt must be positive"),
    (["--algorithm", "3", "--dt", "1e-6"], "at most"),
    (["--algorithm", "1", "--rtol", "0"], "rtol must be positive"),
    (["--algorithm", "1", "--atol", "-1"], "atol must be positive"),
    (["--algorithm", "1", "--mass", "-1"], "mass must be positive"),
    (["--algorithm", "1", "--arm", "0"], "--arm must be positive"),
    (["--algorithm", "2", "--poles", "-1,-1,-1,-1"], "--poles applies to Algorithm 1 only"),
    (["--algorithm", "1", "--poles", "-1,-1,-1"], "expected 4 poles, got 3"),
    (["--algorithm", "1", "--poles", "-1,-1,-1,x"], "pole"),
    (["--algorithm", "1", "--c", "0.2"], "--c does not apply to Algorithm 1"),
    (["--algorithm", "3", "--a", "0.2"], "--a does not apply to Algorithm 3"),
    (["--algorithm", "2", "--x-weight", "0.1"], "--x-weight does not apply to Algorithm 2"),
    (["--algorithm", "2", "--kp", "-1"], "kp must be positive"),
    (["--algorithm", "3", "--c", "nan"], "c must be finite"),
    (["--algorithm", "2", "--x0", "0,0,0,0,2,0"], "divides by cos(theta)"),
    (["--algorithm", "1", "--x0", "1e5,0,0,0,0,0"], "--x0 is already beyond the state bound"),
    (["--algorithm", "1", "--backend", "scipy"], "invalid choice: 'scipy'"),
    (["--algorithm", "1", "--tolerance", "0"], "--tolerance must be positive"),
    (["--algorithm", "1", "--bogus"], "unrecognized option --bogus"),
]


@pytest.mark.parametrize("argv, message", BAD_INPUT, ids=[" ".join(a) or "none" for a, _ in BAD_INPUT])
def test_bad_input_is_one_line_on_stderr_with_status_2(capsys, argv, message):
    code, out, err = run(capsys, ["simulate", *argv])
    assert code == 2
    assert out == ""
    assert len(err.splitlines()) == 1, err
    assert err.startswith("pvtol-design: error: ")
    assert message in err
    assert "Traceback" not in err


def test_csv_and_plot_on_the_same_file_is_bad_input(capsys, tmp_path, no_simulation):
    code, _, err = run(capsys, ["simulate", "--algorithm", "1", "--csv", str(tmp_path / "a.png"),
                                "--plot", str(tmp_path / "a.png")])
    assert code == 2 and "same file" in err


def test_help_documents_exit_status_and_the_defaults_it_states(capsys):
    code, out, _ = run(capsys, ["simulate", "--help"])
    assert code == 0
    text = " ".join(out.split())
    assert "exit status: 0 when the simulation ran, whatever its outcome; 2 for bad input" in text
    # the defaults the help states are simulate's and make_controller's
    sim = inspect.signature(simulate).parameters

    def stated(before: str, after: str) -> float:
        return float(text.split(before, 1)[1].split(after, 1)[0])

    assert stated("relative tolerance (default ", ")") == sim["rtol"].default
    assert stated("absolute tolerance (default ", ")") == sim["atol"].default
    assert stated("(the solver's steps are adaptive; default ", ";") == sim["dt"].default
    ctrl = inspect.signature(make_controller).parameters
    # the paper's values (eqs 34, 43) are make_controller's defaults, as the help says
    paper = {"a": 0.1, "b": 1.0, "kp": 1.0, "damping": 10.0, "c": 0.1, "x_weight": 0.01}
    for key, value in paper.items():
        assert ctrl[key].default == value
        assert f"paper {value:g})" in text
    for option in ("--poles", "--x0", "--y-d", "--t-final", "--csv", "--plot", "--json", "--backend"):
        assert option in out


def test_subcommands_are_listed_in_the_main_help(capsys):
    code, out, _ = run(capsys, ["--help"])
    assert code == 0 and "simulate" in out and "table1" in out


# --- table1 ------------------------------------------------------------------------------------


def test_table1_json_has_27_rows_with_the_papers_values(capsys):
    code, out, err = run(capsys, ["table1", "--json", "--fast"])
    assert code == 0 and err == ""
    data = json.loads(out)
    assert len(data["rows"]) == 27
    assert data["fast"] is True and data["comparable"] is False
    cells = {(r["algorithm"], r["signal"], r["metric"]): r for r in data["rows"]}
    assert len(cells) == 27
    # typed from Table 1 of the paper
    assert cells[1, "y", "rise_time"]["paper"] == 3.52
    assert cells[3, "x", "settling_time"]["paper"] == 690.73
    assert cells[1, "y", "rise_time"]["ours"] == pytest.approx(3.52, rel=0.02)


def test_table1_full_text(capsys):
    code, out, err = run(capsys, ["table1"])
    assert code == 0 and err == ""
    assert out.startswith("Table 1 of Lozano et al. (2024)")
    assert "Simulated the paper's scenarios (alg 1: 30 of 30 s, ok, alg 2: 1000 of 1000 s, ok, " \
           "alg 3: 1500 of 1500 s, ok)." in out


def test_table1_rejects_unknown_options(capsys):
    code, out, err = run(capsys, ["table1", "--slow"])
    assert code == 2 and out == "" and "unrecognized option --slow" in err


# --- subprocess ----------------------------------------------------------------------------------


def _console_script() -> str:
    bin_dir = Path(sys.executable).parent
    found = shutil.which("pvtol-design", path=str(bin_dir)) or shutil.which("pvtol-design")
    if found is None:
        pytest.fail(f"console script pvtol-design not found in {bin_dir} or on PATH (pip install -e .)")
    return found


def test_smoke_simulate_algorithm_3_json_in_a_subprocess():
    """`pvtol-design simulate --algorithm 3 --json`: the paper's scenario of sec 2.3.1 (1500 s),
    x and theta -> 0 (x within 1e-3), y -> y_d = 20, f -> m g = 1, tau -> 0."""
    env = {**os.environ, "PYTHONWARNINGS": "error", "MPLBACKEND": "Agg"}
    proc = subprocess.run(
        [_console_script(), "simulate", "--algorithm", "3", "--json"],
        capture_output=True, text=True, timeout=300, env=env,
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""
    summary = json.loads(proc.stdout)
    assert summary["status"] == "ok" and summary["diverged"] is False
    assert summary["scenario"]["name"] == "paper-alg3" and summary["t_end"] == 1500.0
    final = summary["final_state"]
    assert abs(final["x"]) < 1e-3 and abs(final["theta"]) < 1e-6 and abs(final["y"] - 20) < 1e-6
    assert summary["final_inputs"]["f"] == pytest.approx(1.0, abs=1e-6)
    assert abs(summary["final_inputs"]["tau"]) < 1e-6
    assert summary["converged"] is True
    assert math.isfinite(summary["metrics"]["y"]["rise_time"])


def test_lqr_and_actuator_options_reach_simulate(capsys):
    """Issue 5: `simulate --algorithm lqr` and the actuator options; with a 15 degree gimbal
    limit the plant never sees |gamma| above it."""
    import math

    from pvtol_design.model.actuator import ActuatorSpec
    from pvtol_design.simulation.simulate import simulate

    assert cli.main(["simulate", "--algorithm", "lqr", "--t-final", "5", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    want = simulate(algorithm="lqr", t_final=5)
    assert out["final_state"] == pytest.approx(want.final_state(), abs=1e-12)
    assert cli.main(["simulate", "--algorithm", "1", "--gimbal-limit", "15", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    want = simulate(algorithm=1, actuator=ActuatorSpec.from_degrees(gimbal_max_deg=15))
    assert out["final_state"] == pytest.approx(want.final_state(), abs=1e-12)
    assert max(abs(want.signal("gamma"))) <= math.radians(15) * (1 + 1e-12)
    assert cli.main(["simulate", "--algorithm", "lqr", "--c", "0.1"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--c does not apply to Algorithm lqr" in err
