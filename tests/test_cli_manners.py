"""CLI manners (issue 10 item 9): jobs listed and suggested, --version, messages in the
user's terms, write failures, validation before heavy imports, one exit-status rule,
actuator limits echoed, large files announced. Called as `cli.main([...])`, and in fresh
interpreters where imports are checked.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

import pvtol_design
from pvtol_design.cli import app as cli

cli.load_commands()
JOBS = sorted(cli.SUBCOMMANDS)


def run(capsys, argv):
    code = cli.main(argv)
    out, err = capsys.readouterr()
    return code, out, err


def one_error(err: str) -> str:
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("pvtol-design: error: "), err
    return lines[0]


# --- jobs, typos, help, version -----------------------------------------------------------------


@pytest.mark.parametrize("argv", [[], ["--bogus"], ["--json"]])
def test_without_a_job_the_jobs_are_listed(capsys, argv):
    """All said "the following arguments are required: --poles"."""
    code, out, err = run(capsys, argv)
    line = one_error(err)
    assert code == 2 and out == ""
    assert "required: --poles" not in line
    if argv == ["--bogus"]:
        assert "unrecognized option --bogus" in line
    for job in JOBS:
        assert job in line


@pytest.mark.parametrize("typo, job", [("simulat", "simulate"), ("basn", "basin"), ("trak", "track"),
                                       ("montecarl", "montecarlo"), ("margin", "margins")])
def test_a_typo_of_a_job_suggests_the_nearest_one(capsys, typo, job):
    code, _, err = run(capsys, [typo, "--algorithm", "1"])
    assert code == 2 and f"unknown job {typo!r}: did you mean {job!r}?" in one_error(err)


@pytest.mark.parametrize("argv, near", [(["simulate", "--algoritm", "1"], "--algorithm"),
                                        (["simulate", "--algorithm", "1", "--tfinal", "3"], "--t-final"),
                                        (["--pole", "-1,-1,-1,-1"], "--poles"),
                                        (["basin", "--algorithm", "1", "--grids", "3x3"], "--grid")])
def test_a_typo_of_an_option_suggests_the_nearest_one(capsys, argv, near):
    code, _, err = run(capsys, argv)
    assert code == 2 and f"did you mean {near}?" in one_error(err)


def test_help_lists_every_job_and_help_name_shows_its_options(capsys):
    code, out, err = run(capsys, ["help"])
    assert code == 0 and err == ""
    for job in JOBS:
        assert f"  {job} " in out
    code, out, _ = run(capsys, ["help", "simulate"])
    assert code == 0 and out.startswith("usage: pvtol-design simulate") and "--t-final" in out
    code, _, err = run(capsys, ["help", "simulat"])
    assert code == 2 and "did you mean 'simulate'?" in one_error(err)


def test_version(capsys):
    code, out, err = run(capsys, ["--version"])
    assert code == 0 and out == f"pvtol-design {pvtol_design.__version__}\n" and err == ""


# --- messages in the user's terms ------------------------------------------------------------------


@pytest.mark.parametrize(
    "argv, wanted, unwanted",
    [
        (["--poles", "1,-1,-1,-1"], "--allow-unstable", "allow_unstable"),
        (["simulate", "--algorithm", "1", "--poles", "1,-1,-1,-1"], "--allow-unstable", "allow_unstable"),
        (["compare", "--t-final", "-1"], "--t-final", "t_final"),
        (["compare", "--lqr-r", "0,1"], "--lqr-r", "input_weight"),
        (["montecarlo", "--algorithm", "1", "--seed", "-1"], "--seed must be a non-negative integer", "expected non-negative"),
        (["simulate", "--algorithm", "1", "--mass", "0"], "--mass must be positive", None),
        (["simulate", "--algorithm", "1", "--gimbal-limit", "95"], "below 90 degrees", "rad"),
        (["track", "--from", "0,1", "--to", "5,3", "--duration", "10", "--gimbal-limit", "95"], "90 degrees", "rad"),
    ],
)
def test_messages_name_options_not_python_names(capsys, argv, wanted, unwanted):
    code, _, err = run(capsys, argv)
    line = one_error(err)
    assert code == 2 and wanted in line
    if unwanted:
        assert unwanted not in line


def test_a_gimbal_limit_given_in_degrees_is_reported_in_degrees(capsys):
    code, _, err = run(capsys, ["track", "--from", "0,1", "--to", "5,3", "--duration", "10", "--gimbal-limit", "5",
                                "--thrust-max", "1.5", "--basis", "bezier"])
    line = one_error(err)
    assert code == 2 and "--gimbal-limit 5 deg" in line and " rad" not in line


# --- write failures: the user's path, the summary, status 1 ------------------------------------------


def _fail_save_figure(monkeypatch, tmp_path):
    import pvtol_design.outputs.plotting as plotting

    def failing(fig, path, *args, **kwargs):
        raise PermissionError(13, "Permission denied", str(tmp_path / ".out.png.k3j2.tmp"))

    monkeypatch.setattr(plotting, "save_figure", failing)


@pytest.mark.parametrize(
    "argv, summary",
    [
        (["compare", "--t-final", "1", "--controllers", "1", "--backend", "python-control"], "controller"),
        (["margins", "--algorithm", "1"], "margin"),
        (
            ["track", "--from", "0,1", "--to", "1,1", "--duration", "10", "--hold", "0"],
            "trajectory:",
        ),  # a plan a vehicle can fly: no warning line
    ],
    ids=["compare", "margins", "track"],
)
def test_a_failed_figure_write_names_the_users_path_and_keeps_the_summary(capsys, monkeypatch, tmp_path, argv, summary):
    _fail_save_figure(monkeypatch, tmp_path)
    target = tmp_path / "out.png"
    code, out, err = run(capsys, [*argv, "--plot", str(target)])
    assert code == 1
    assert summary in out  # the run succeeded: its result is printed
    assert err.splitlines()[-1] == (f"pvtol-design: error: could not write --plot {target}: Permission denied "
                                    "(no partial file left; an existing file is unchanged)")
    assert ".tmp" not in err


def test_a_failed_codegen_write_is_status_1_naming_the_directory(capsys, monkeypatch, tmp_path):
    from pvtol_design.outputs import codegen

    def failing(self, directory):
        raise OSError(28, "No space left on device", str(directory / ".pvtol_alg1.c.tmp"))

    monkeypatch.setattr(codegen.GeneratedCode, "write", failing)
    code, _, err = run(capsys, ["codegen", "--algorithm", "1", "--out", str(tmp_path)])
    assert code == 1 and one_error(err) == (f"pvtol-design: error: could not write --out {tmp_path}: No space left "
                                            "on device (no partial file left; an existing file is unchanged)")


def test_a_failed_sweep_csv_write_names_the_users_path(capsys, monkeypatch, tmp_path):
    from pvtol_design.analysis import sweeps

    def failing(self, path):
        raise OSError(28, "No space left on device", str(tmp_path / ".b.csv.x.tmp"))

    monkeypatch.setattr(sweeps.BasinResult, "to_csv", failing)
    target = tmp_path / "b.csv"
    code, _, err = run(capsys, ["basin", "--algorithm", "1", "--grid", "2x2", "--t-final", "0.5",
                                "--accelerator", "numpy", "--no-progress", "--csv", str(target)])
    assert code == 1 and err.splitlines()[-1] == (
        f"pvtol-design: error: could not write --csv {target}: No space left on device "
        "(no partial file left; an existing file is unchanged)")


def test_a_failed_sweep_write_still_prints_the_summary(capsys, monkeypatch, tmp_path):
    from pvtol_design.analysis import sweeps

    def failing(self, path):
        raise OSError(28, "No space left on device", str(path))

    monkeypatch.setattr(sweeps.BasinResult, "to_csv", failing)
    code, out, _ = run(capsys, ["basin", "--algorithm", "1", "--grid", "2x2", "--t-final", "0.5", "--accelerator",
                                "numpy", "--no-progress", "--csv", str(tmp_path / "b.csv")])
    assert code == 1 and out.startswith("Algorithm 1 basin:")


# --- validation before heavy imports -------------------------------------------------------------------

_SCRIPT = """
import json, sys
from pvtol_design.cli.app import main
code = main(sys.argv[1:])
print(json.dumps({"code": code, "modules": sorted({m.split('.')[0] for m in sys.modules})}))
"""
HEAVY = {"control", "numba", "sympy", "matplotlib", "scipy", "dask", "llvmlite"}


@pytest.mark.parametrize(
    "argv",
    [
        ["simulate", "--algorithm", "1", "--t-final", "1e12"],
        ["simulate", "--algorithm", "2", "--t-final", "1e12", "--dt", "1e7"],
        ["simulate", "--algorithm", "1", "--rtol", "10"],
        ["simulate", "--algorithm", "1", "--backend", "python-control", "--accelerator", "numba"],
        ["simulate", "--algorithm", "2", "--a", "-1"],
        ["basin", "--algorithm", "1", "--grid", "5000x5000"],
        ["montecarlo", "--algorithm", "1", "--seed", "-1"],
        ["track", "--from", "0,1", "--to", "5,3", "--duration", "1e9"],
        ["track", "--from", "0,1", "--to", "5,3", "--duration", "10", "--thrust-max", "0.5"],
        ["compare", "--t-final", "1e9"],
        ["compare", "--lqr-r", "0,1"],
        ["margins", "--algorithm", "1", "--mass", "-1"],
        ["codegen", "--algorithm", "1", "--out", "/nonexistent-dir", "--prefix", "ok"],
        ["simulat"],
        [],
    ],
)
def test_a_refused_request_imports_nothing_heavy(argv):
    proc = subprocess.run([sys.executable, "-c", _SCRIPT, *argv], capture_output=True, text=True,
                          env=dict(os.environ), timeout=120)
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    assert result["code"] == 2, proc.stderr
    assert not set(result["modules"]) & HEAVY, set(result["modules"]) & HEAVY


# --- one exit-status rule --------------------------------------------------------------------------------


@pytest.mark.parametrize("job", JOBS + [None])
def test_every_help_states_the_same_exit_status_rule(capsys, job):
    code, out, _ = run(capsys, [job, "--help"] if job else ["--help"])
    assert code == 0
    assert " ".join(cli.EXIT_STATUS_RULE.split()) in " ".join(out.split())


def test_a_run_that_stopped_early_exits_0_in_simulate_and_track(capsys):
    code, out, _ = run(capsys, ["simulate", "--algorithm", "1", "--x0", "10,0,1,0,0,0", "--accelerator", "numpy", "--json"])
    assert code == 0 and json.loads(out)["status"] == "diverged"
    code, out, err = run(capsys, ["track", "--from", "0,1", "--to", "5,3", "--duration", "10", "--hold", "0",
                                  "--mass-mismatch", "-0.95", "--json"])
    assert code == 0 and json.loads(out)["tracking"]["status"] == "diverged" and "stopped early" in err


# --- actuator limits echoed; large files announced -------------------------------------------------------


def test_actuator_summary_is_in_the_users_units():
    from pvtol_design.cli import sweeps as cli_sweeps

    parser = cli._subcommand_parser("basin")
    args = parser.parse_args(["--algorithm", "1", "--gimbal-limit", "15", "--thrust-max", "2"])
    assert cli_sweeps.actuator_summary(args) == {"thrust_max": 2.0, "gimbal_limit_deg": 15.0,
                                                 "gimbal_rate_deg_s": None, "servo_tau": None}
    assert cli_sweeps._actuator_line(cli_sweeps.actuator_summary(args)) == ["  actuator: thrust F <= 2 N, |gamma| <= 15 deg"]
    assert cli_sweeps.actuator_summary(parser.parse_args(["--algorithm", "1"])) is None


@pytest.mark.parametrize("job", ["basin", "montecarlo"])
def test_actuator_limits_are_echoed_in_sweep_text_and_json(capsys, job):
    """basin takes the actuator options; montecarlo takes none (sweeps.montecarlo has no
    actuator), so it says so: "actuator": null."""
    if job == "basin":
        argv = ["basin", "--algorithm", "1", "--grid", "2x2", "--t-final", "1", "--gimbal-limit", "15",
                "--thrust-max", "2"]
    else:
        argv = ["montecarlo", "--algorithm", "1", "--n", "2", "--t-final", "1", "--no-metrics"]
    argv += ["--accelerator", "numpy", "--no-progress"]
    code, out, _ = run(capsys, [*argv, "--json"])
    data = json.loads(out)
    assert code == 0 and "actuator" in data
    if job == "basin":
        assert data["actuator"]["gimbal_limit_deg"] == 15.0
        _, out, _ = run(capsys, argv)
        assert "actuator: thrust F <= 2 N, |gamma| <= 15 deg" in out
    else:
        assert data["actuator"] is None


def test_a_large_csv_is_announced(capsys, monkeypatch, tmp_path):
    """More than cli.LARGE_FILE_BYTES (10 MB): a notice on stderr before writing (lowered here)."""
    monkeypatch.setattr(cli, "LARGE_FILE_BYTES", 1000)
    for argv in (["simulate", "--algorithm", "1", "--t-final", "2", "--accelerator", "numpy"],
                 ["basin", "--algorithm", "1", "--grid", "10x10", "--t-final", "0.5", "--accelerator", "numpy",
                  "--no-progress"],
                 ["track", "--from", "0,1", "--to", "1,1", "--duration", "2", "--hold", "0"]):
        path = tmp_path / f"{argv[0]}.csv"
        code, _, err = run(capsys, [*argv, "--csv", str(path)])
        assert code == 0 and path.exists()
        assert f"pvtol-design: writing --csv {path}: about" in err and "MB" in err and "rows" in err
    monkeypatch.setattr(cli, "LARGE_FILE_BYTES", 10_000_000)
    code, _, err = run(capsys, ["simulate", "--algorithm", "1", "--t-final", "2", "--accelerator", "numpy",
                                "--csv", str(tmp_path / "small.csv")])
    assert code == 0 and "writing --csv" not in err
