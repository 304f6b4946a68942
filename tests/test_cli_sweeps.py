"""``pvtol-design basin`` and ``pvtol-design montecarlo``, called as main([...]).

The CLI is a thin layer over `sweeps.basin` / `sweeps.montecarlo`: its counts are checked
against those functions called here with the same arguments. The numpy accelerator keeps
these tests free of numba compile time (the two accelerators agree: test_sweeps.py).
"""

from __future__ import annotations

import csv
import json
import os

import numpy as np
import pytest

from pvtol_design.analysis import sweeps
from pvtol_design.cli import app as cli

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
BASIN = ["basin", "--algorithm", "1", "--vary", "x=-10,10", "--vary", "theta=-1.5,1.5", "--grid", "8x6",
         "--accelerator", "numpy", "--no-progress"]
MC = ["montecarlo", "--algorithm", "1", "--n", "6", "--spread", "mass=0.1,inertia=0.1", "--seed", "2",
      "--accelerator", "numpy", "--no-progress"]


def run(capsys, argv):
    code = cli.main(argv)
    out, err = capsys.readouterr()
    return code, out, err


def test_basin_json_gives_the_counts_of_sweeps_basin(capsys):
    code, out, err = run(capsys, [*BASIN, "--json"])
    assert code == 0 and err == ""
    d = json.loads(out)
    expected = sweeps.basin(1, vary={"x": (-10, 10), "theta": (-1.5, 1.5)}, grid=(8, 6), accelerator="numpy")
    assert d["counts"] == expected.counts
    assert d["grid"] == [8, 6] and d["vary"] == {"x": [-10.0, 10.0], "theta": [-1.5, 1.5]}
    assert d["algorithm"] == 1 and d["t_final"] == 30.0 and d["accelerator"] == "numpy"
    assert d["criterion"] == expected.criterion
    assert set(d["timing"]) == {"elapsed_s", "sims_per_second", "compile_s"}
    assert d["files"] == {"csv": None, "plot": None}


def test_basin_text_report_csv_and_plot(capsys, tmp_path):
    csv_path, png_path = tmp_path / "b.csv", tmp_path / "b.png"
    code, out, err = run(capsys, [*BASIN, "--csv", str(csv_path), "--plot", str(png_path), "--t-final", "20"])
    assert code == 0 and err == ""
    assert out.startswith("Algorithm 1 basin: x(0) in [-10, 10] x theta(0) in [-1.5, 1.5], 8x6 grid, 20 s")
    assert "converged" in out and "criterion: converged: at t = 20 s" in out
    with open(csv_path, newline="") as handle:
        rows = list(csv.reader(handle))
    assert rows[0] == ["x", "theta", "outcome", "t_end"] and len(rows) == 1 + 48
    assert png_path.read_bytes().startswith(PNG_MAGIC)
    assert sorted(os.listdir(tmp_path)) == ["b.csv", "b.png"]


def test_basin_defaults_and_options_reach_the_core(capsys):
    code, out, _ = run(capsys, ["basin", "--algorithm", "2", "--vary", "theta=-1.6,1.6", "--vary", "thetadot=-1,1",
                                "--grid", "5x3", "--t-final", "1", "--accelerator", "numpy", "--json"])
    assert code == 0
    d = json.loads(out)
    assert d["y_d"] == 20.0 and d["base_state"]["y"] == 20.0  # hover at the paper's y_d (sec 2.2.1)
    assert d["counts"]["singular"] == 6  # |theta(0)| = 1.6 > pi/2: eq 32 divides by cos theta
    code, out, _ = run(capsys, [*BASIN, "--x0", "0,0,-1,0,0,0.1", "--y-d", "-1", "--poles", "-2,-2,-1,-1",
                                "--theta-bound", "inf", "--rtol", "1e-7", "--json"])
    assert code == 0
    d = json.loads(out)
    expected = sweeps.basin(1, grid=(8, 6), x0=(0, 0, -1, 0, 0, 0.1), y_d=-1.0, theta_bound=float("inf"),
                            rtol=1e-7, controller_options={"poles": (-2, -2, -1, -1)}, accelerator="numpy")
    assert d["counts"] == expected.counts and d["base_state"]["thetadot"] == 0.1


def test_basin_with_worker_processes(capsys):
    """--workers 2: a ProcessPoolExecutor of spawned processes runs the chunks (plain pickle)."""
    code, out, _ = run(capsys, [*BASIN, "--workers", "2", "--chunk-size", "16", "--json"])
    assert code == 0
    d = json.loads(out)
    code, local, _ = run(capsys, [*BASIN, "--json"])
    assert d["counts"] == json.loads(local)["counts"]


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--vary", "x=-1,1"], "--vary must be given exactly twice"),
        (["--vary", "x=-1,1", "--vary", "q=0,1"], "unknown state 'q'"),
        (["--vary", "x=-1,1", "--vary", "x=0,1"], "--vary names x twice"),
        (["--vary", "x=1,-1", "--vary", "y=0,1"], "LOW must be below HIGH"),
        (["--vary", "x=1", "--vary", "y=0,1"], "expected two comma-separated numbers"),
        (["--vary", "x:1,2", "--vary", "y=0,1"], "expected STATE=LOW,HIGH"),
        (["--vary", "x=a,2", "--vary", "y=0,1"], "not a number: 'a'"),
        (["--grid", "10by10"], "--grid 10by10: expected N1xN2"),
        (["--grid", "1x10"], "each size must be at least 2"),
        (["--t-final", "0"], "--t-final must be a positive finite number"),
        (["--x0", "0,0,0"], "--x0 needs 6 comma-separated values"),
        (["--converge-tol", "-1"], "--converge-tol must be a positive"),
        (["--theta-bound", "0"], "--theta-bound must be positive"),
        (["--workers", "0"], "--workers must be a positive integer"),
        (["--chunk-size", "0"], "--chunk-size must be a positive integer"),
        (["--mass", "-1"], "mass must be positive"),
        (["--c", "0.2"], "option c does not apply to Algorithm 1"),
        (["--plot", "map.txt"], "unsupported file type '.txt'"),
        (["--csv", "/no/such/dir/b.csv"], "directory '/no/such/dir' does not exist"),
        (["--accelerator", "gpu"], "invalid choice: 'gpu'"),
    ],
)
def test_bad_basin_input_is_one_line_with_status_2(capsys, extra, message):
    argv = ["basin", "--algorithm", "1", "--grid", "3x3", *extra]
    code, out, err = run(capsys, argv)
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and err.startswith("pvtol-design: error: ") and message in err


def test_basin_poles_apply_to_algorithm_1_only(capsys):
    code, _, err = run(capsys, ["basin", "--algorithm", "3", "--poles", "-1,-1,-1,-1", "--grid", "3x3"])
    assert code == 2 and "--poles applies to Algorithm 1 only" in err


def test_montecarlo_json_gives_what_sweeps_montecarlo_gives(capsys):
    code, out, err = run(capsys, [*MC, "--json"])
    assert code == 0 and err == ""
    d = json.loads(out)
    expected = sweeps.montecarlo(1, n=6, spread={"mass": 0.1, "inertia": 0.1}, seed=2, accelerator="numpy")
    assert d["counts"] == expected.counts and d["n"] == 6 and d["seed"] == 2
    assert d["spread"] == {"mass": 0.1, "gravity": 0.0, "inertia": 0.1, "arm_length": 0.0}
    assert d["metrics"]["x.settling_time"] == expected.summary()["x.settling_time"]
    assert d["scenario"]["t_final"] == 30.0  # the paper's Algorithm 1 scenario (sec 2.1.1)


def test_montecarlo_text_csv_plot_and_uniform_draws(capsys, tmp_path):
    csv_path, png_path = tmp_path / "mc.csv", tmp_path / "mc.png"
    code, out, err = run(capsys, [*MC, "--distribution", "uniform", "--t-final", "20", "--csv", str(csv_path),
                                  "--plot", str(png_path)])
    assert code == 0 and err == ""
    assert out.startswith("Algorithm 1 Monte Carlo: 6 plants, uniform relative spread (mass 0.1, inertia 0.1), seed 2")
    assert "x.settling_time" in out
    with open(csv_path, newline="") as handle:
        rows = list(csv.reader(handle))
    assert len(rows) == 7 and rows[0][:7] == ["run", "mass", "gravity", "inertia", "arm_length", "outcome", "t_end"]
    masses = np.array([float(row[1]) for row in rows[1:]])
    assert np.all((masses >= 0.9) & (masses <= 1.1))
    assert png_path.read_bytes().startswith(PNG_MAGIC)


def test_montecarlo_no_metrics_classifies_only(capsys):
    code, out, _ = run(capsys, [*MC, "--no-metrics", "--json"])
    assert code == 0
    d = json.loads(out)
    assert d["counts"]["converged"] == 6 and all(m["n"] == 0 for m in d["metrics"].values())


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--n", "0"], "--n must be a positive integer"),
        (["--n", "many"], "invalid int value: 'many'"),
        (["--spread", "mass=-0.1"], "--spread mass: must be >= 0"),
        (["--spread", "length=0.1"], "unknown parameter 'length'"),
        (["--spread", "mass=0.1,mass=0.2"], "mass given twice"),
        (["--spread", "mass"], "expected KEY=VALUE pairs"),
        (["--distribution", "cauchy"], "invalid choice: 'cauchy'"),
        (["--dt", "0"], "--dt must be a positive finite number"),
    ],
)
def test_bad_montecarlo_input_is_one_line_with_status_2(capsys, extra, message):
    code, out, err = run(capsys, ["montecarlo", "--algorithm", "1", *extra])
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and message in err


def test_both_subcommands_are_listed_in_the_help(capsys):
    code, out, _ = run(capsys, ["--help"])
    assert code == 0 and "basin" in out and "montecarlo" in out
    code, out, _ = run(capsys, ["basin", "--help"])
    assert code == 0 and "--vary STATE=LOW,HIGH" in out


def test_the_cli_default_convergence_tolerance_is_1e_3(capsys):
    """Issue 10 item 2, through the command line's own default (--converge-tol 1e-3)."""
    code = cli.main(["basin", "--algorithm", "1", "--vary", "x=0.00099,0.00101", "--vary", "theta=-0.00099,0.00101",
                     "--grid", "2x2", "--t-final", "1e-6", "--accelerator", "numpy", "--no-progress", "--json"])
    data = json.loads(capsys.readouterr().out)
    assert code == 0
    assert data["counts"] == {"converged": 1, "diverged": 0, "singular": 0, "undecided": 3}


# --- issue 17: the default duration of basin, the compile in the summary, 'wrote:' after a failure ---


@pytest.mark.parametrize("algorithm, seconds", [("1", 30.0), ("2", 1000.0), ("3", 1500.0)])
def test_basin_runs_each_algorithm_for_its_paper_scenario_length(capsys, monkeypatch, algorithm, seconds):
    """Sections 2.1.1, 2.2.1, 2.3.1: 30, 1000, 1500 s; --help says so."""
    seen = []

    def capture(*args, **kwargs):
        seen.append(kwargs["t_final"])
        raise ValueError("captured")  # the job stops here (a refusal, status 2)

    monkeypatch.setattr(sweeps, "basin", capture)
    cli.main(["basin", "--algorithm", algorithm, "--grid", "3x3", "--accelerator", "numpy"])
    cli.main(["basin", "--algorithm", algorithm, "--grid", "3x3", "--t-final", "5", "--accelerator", "numpy"])
    assert seen == [seconds, 5.0]
    capsys.readouterr()
    cli.main(["basin", "--help"])
    assert " ".join(capsys.readouterr().out.split()).count(
        "default: the algorithm's paper scenario length, 30 s for 1, 1000 s for 2, 1500 s for 3") == 1


def test_basin_says_up_front_which_duration_it_chose(capsys):
    code, out, _ = run(capsys, ["basin", "--algorithm", "1", "--grid", "2x2", "--accelerator", "numpy", "--no-progress"])
    assert code == 0
    assert out.splitlines()[0].endswith(
        "2x2 grid, 30 s (Algorithm 1's paper scenario length; --t-final to change), y_d 1")
    code, out, _ = run(capsys, [*BASIN, "--t-final", "3"])
    assert ", 3 s, y_d 1" in out.splitlines()[0]


def test_the_summary_reports_the_compile_apart_from_the_run_time(capsys, monkeypatch):
    """A sweep whose compile took 40.5 s and whose runs took 1 s (fake clock) says so."""
    real = sweeps.basin

    def timed(*args, **kwargs):
        import dataclasses

        result = real(*args, **kwargs)
        return dataclasses.replace(result, elapsed=1.0, compile_time=40.5)

    monkeypatch.setattr(sweeps, "basin", timed)
    code, out, _ = run(capsys, [*BASIN, "--t-final", "2"])
    assert code == 0
    assert out.splitlines()[-1] == "time: 1 s for 48 runs (48 runs/s, numpy), compile 40.5 s"


def test_a_csv_that_failed_is_not_listed_as_written(capsys, monkeypatch, tmp_path):
    def fail(self, path):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(sweeps.BasinResult, "to_csv", fail)
    code, out, err = run(capsys, [*BASIN, "--t-final", "2", "--csv", str(tmp_path / "x.csv"), "--json"])
    assert code == 1
    assert json.loads(out)["files"] == {"csv": None, "plot": None}
    assert err == f"pvtol-design: error: could not write --csv {tmp_path / 'x.csv'}: No space left on device " \
                  "(no partial file left; an existing file is unchanged)\n"
