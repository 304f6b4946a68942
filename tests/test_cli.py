"""The ``pvtol-design`` command line, called as main([...]) and once as a subprocess."""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pvtol_design.cli import app as cli
from pvtol_design.controllers.design import parse_poles, place_gains
from pvtol_design.model.params import PVTOLParams

NUMBER = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:e[-+]?\d+)?"
OPTIONS = ["--poles", "--mass", "--gravity", "--inertia", "--arm", "--method", "--allow-unstable", "--json"]


def run(capsys, argv):
    code = cli.main(argv)
    out, err = capsys.readouterr()
    return code, out, err


def parse_gains(text: str) -> tuple[float, ...]:
    """k1..k4 from the lines 'k1 = 8' of the text report."""
    found = dict(re.findall(rf"^\s*(k[1-4]) = ({NUMBER})\s*$", text, flags=re.M))
    assert sorted(found) == ["k1", "k2", "k3", "k4"], text
    return tuple(float(found[f"k{i}"]) for i in range(1, 5))


def parse_law(text: str) -> tuple[float, ...]:
    """The four signed numbers of 'u1 = a theta +/- b thetadot +/- c x +/- d xdot'."""
    pattern = (
        rf"u1 = ({NUMBER}) theta ([+-]) ({NUMBER}) thetadot ([+-]) ({NUMBER}) x "
        rf"([+-]) ({NUMBER}) xdot"
    )
    match = re.search(pattern, text)
    assert match, text
    g = match.groups()
    return (float(g[0]), *(float(sign + value) for sign, value in zip(g[1::2], g[2::2], strict=False)))


def line_after(text: str, header: str) -> str:
    lines = text.splitlines()
    index = next(i for i, line in enumerate(lines) if line.startswith(header))
    return lines[index + 1].strip()


# --- the design job ------------------------------------------------------------------------


def test_exact_argv_poles_minus_one_prints_paper_gains_sec_2_1(capsys):
    """`pvtol-design --poles -1,-1,-1,-1` as written (stock argparse rejects it) prints
    k = (8, 8, 1, 4) and u1 = 8 theta + 8 thetadot + x + 4 xdot (sec 2.1, eq 31)."""
    code, out, err = run(capsys, ["--poles", "-1,-1,-1,-1"])
    assert code == 0 and err == ""
    assert parse_gains(out) == (8.0, 8.0, 1.0, 4.0)
    assert parse_law(out) == (8.0, 8.0, 1.0, 4.0)
    assert "u1 = 8 theta + 8 thetadot + 1 x + 4 xdot" in out
    # eq 26: (s + 1)^4
    assert line_after(out, "desired characteristic polynomial") == "s^4 + 4 s^3 + 6 s^2 + 4 s + 1"
    assert line_after(out, "achieved characteristic polynomial") == "s^4 + 4 s^3 + 6 s^2 + 4 s + 1"
    poles = re.findall(rf"^\s+({NUMBER})(?: ([+-]) ({NUMBER})j)?$", out.split("closed-loop poles")[1], re.M)
    assert len(poles) == 4
    assert all(abs(float(re_) + 1) < 1e-3 for re_, _, _ in poles)


def test_stock_argparse_rejects_the_paper_argv():
    """Why join_list_options exists."""
    parser = argparse.ArgumentParser(exit_on_error=False)
    parser.add_argument("--poles")
    with pytest.raises((argparse.ArgumentError, SystemExit)):
        parser.parse_args(["--poles", "-1,-1,-1,-1"])


def test_equals_form_of_poles(capsys):
    code, out, _ = run(capsys, ["--poles=-1,-1,-1,-1"])
    assert code == 0
    assert parse_gains(out) == (8.0, 8.0, 1.0, 4.0)


def test_complex_poles(capsys):
    """(s^2 + 2 s + 5)(s^2 + 5 s + 6) = s^4 + 7 s^3 + 21 s^2 + 37 s + 30; eq 25 at m g = 1
    gives k3 = 30, k4 = 37, k2 = 7 + 37, k1 = 21 + 30 + 1."""
    code, out, _ = run(capsys, ["--poles", "-1+2j,-1-2j,-2,-3"])
    assert code == 0
    np.testing.assert_allclose(parse_gains(out), (52, 44, 30, 37), rtol=1e-6)
    assert line_after(out, "desired characteristic polynomial") == "s^4 + 7 s^3 + 21 s^2 + 37 s + 30"


@pytest.mark.parametrize("method", ["sympy", "control"])
def test_physical_parameters_and_method(capsys, method):
    params = PVTOLParams(mass=2.0, gravity=9.81, inertia=0.3, arm_length=0.5)
    argv = ["--poles", "-0.5,-1.5,-2,-4", "--mass", "2", "--gravity", "9.81", "--inertia", "0.3",
            "--arm", "0.5", "--method", method]
    code, out, _ = run(capsys, argv)
    assert code == 0
    assert f"method:     {method}" in out
    # the hand formula from the general det A_CL (see test_design.hand_gains)
    a = 0.5 / 0.3
    _, c3, c2, c1, c0 = np.poly([-0.5, -1.5, -2, -4])
    k3, k4 = c0 / (a * 9.81), c1 / (a * 9.81)
    expected = ((c2 + k3 / 2) / a + 2 * 9.81, (c3 + k4 / 2) / a, k3, k4)
    np.testing.assert_allclose(parse_gains(out), expected, rtol=1e-5)  # printed to 6 digits
    np.testing.assert_allclose(parse_gains(out), place_gains([-0.5, -1.5, -2, -4], params).as_tuple(), rtol=1e-5)


def test_json_output(capsys):
    argv = ["--poles", "-1,-1,-1,-1", "--json"]
    code, out, err = run(capsys, argv)
    assert code == 0 and err == ""
    data = json.loads(out)
    for key in ("poles", "gains", "char_poly", "closed_loop_poles", "params",
                "desired_char_poly", "achieved_char_poly"):
        assert key in data
    assert data["poles"] == [[-1.0, 0.0]] * 4
    assert data["gains"] == pytest.approx({"k1": 8, "k2": 8, "k3": 1, "k4": 4}, rel=1e-12)
    assert data["char_poly"] == pytest.approx([1, 4, 6, 4, 1], rel=1e-12)
    assert data["desired_char_poly"] == [1, 4, 6, 4, 1]
    assert data["params"] == {"mass": 1.0, "gravity": 1.0, "inertia": 1.0, "arm_length": 1.0}
    assert len(data["closed_loop_poles"]) == 4
    for re_, im in data["closed_loop_poles"]:
        assert abs(complex(re_, im) + 1) < 1e-3  # a 4-fold root scatters ~2e-4


@pytest.mark.parametrize("method", ["sympy", "control"])
def test_json_matches_place_gains_for_complex_poles_and_general_params(capsys, method):
    argv = ["--poles=-1+2j,-1-2j,-2,-3", "--mass", "0.7", "--gravity", "3", "--inertia", "2.5",
            "--arm", "1.7", "--json", "--method", method]
    code, out, _ = run(capsys, argv)
    assert code == 0
    data = json.loads(out)
    params = PVTOLParams(mass=0.7, gravity=3.0, inertia=2.5, arm_length=1.7)
    expected = place_gains([-1 + 2j, -1 - 2j, -2, -3], params).as_dict()
    assert data["gains"] == pytest.approx(expected, rel=1e-10)
    assert data["method"] == method
    assert data["params"] == params.as_dict()
    assert data["poles"] == [[-1, 2], [-1, -2], [-2, 0], [-3, 0]]
    assert data["desired_char_poly"] == [1, 7, 21, 37, 30]
    assert data["char_poly"] == pytest.approx([1, 7, 21, 37, 30], rel=1e-10)
    got = sorted((complex(*z) for z in data["closed_loop_poles"]), key=lambda z: (z.real, z.imag))
    assert got == pytest.approx([-3, -2, -1 - 2j, -1 + 2j], rel=1e-9)


def test_allow_unstable_runs_and_warns_on_stderr(capsys):
    """(s - 0.5)(s + 1)(s + 2)(s + 3) = s^4 + 5.5 s^3 + 8 s^2 + 0.5 s - 3, so at m g = 1
    k3 = -3, k4 = 0.5, k2 = 5.5 + 0.5 = 6, k1 = 8 - 3 + 1 = 6: a negative gain in the law."""
    code, out, err = run(capsys, ["--poles", "0.5,-1,-2,-3", "--allow-unstable"])
    assert code == 0
    assert err.count("\n") == 1 and err.startswith("pvtol-design: warning: ")
    assert "non-negative real part" in err
    np.testing.assert_allclose(parse_gains(out), (6, 6, -3, 0.5), rtol=1e-9)
    assert "u1 = 6 theta + 6 thetadot - 3 x + 0.5 xdot" in out
    assert line_after(out, "desired characteristic polynomial") == "s^4 + 5.5 s^3 + 8 s^2 + 0.5 s - 3"


# --- bad input ----------------------------------------------------------------------------------

BAD_ARGV = [
    (["--poles", "-1,-1,-1"], "expected 4 poles, got 3"),
    (["--poles", "-1,-1,-1,-1,-1"], "expected 4 poles, got 5"),
    (["--poles", "-1,abc,-1,-1"], "pole 'abc' is not a number"),
    (["--poles", "-1,,-1,-1"], "empty pole"),
    (["--poles", "-1+2j,-1,-2,-3"], "complex pole -1+2j has no conjugate -1-2j"),
    (["--poles", "nan,-1,-1,-1"], "pole 1 is not finite"),
    (["--poles", "-1,-inf,-1,-1"], "pole 2 is not finite"),
    (["--poles", "0,-1,-2,-3"], "non-negative real part: 0"),
    (["--poles", "1,-1,-1,-1"], "non-negative real part: 1"),
    (["--poles", "-1,-1,-1,-1", "--mass", "0"], "mass must be positive"),
    (["--poles", "-1,-1,-1,-1", "--gravity", "-9.81"], "gravity must be positive"),
    (["--poles", "-1,-1,-1,-1", "--inertia", "inf"], "inertia must be finite"),
    (["--poles", "-1,-1,-1,-1", "--arm", "-inf"], "--arm must be finite"),
    (["--poles", "-1,-1,-1,-1", "--arm", "nan"], "--arm must be finite"),
    (["--poles", "-1,-1,-1,-1", "--mass", "heavy"], "argument --mass: not a number: 'heavy'"),
    (["--poles", "-1,-1,-1,-1", "--method", "lqr"], "argument --method: invalid choice"),
    (["--poles"], "argument --poles: expected one argument"),
    (["--poles", "--json"], "argument --poles: expected one argument"),
    ([], "no job given: pvtol-design --poles P1,P2,P3,P4 places the Algorithm 1 poles"),
    (["--poles", "-1,-1,-1,-1", "--bogus"], "unrecognized option --bogus"),
]


@pytest.mark.parametrize("argv, message", BAD_ARGV, ids=lambda v: " ".join(v) if isinstance(v, list) else None)
def test_bad_input_is_one_line_on_stderr_with_status_2(capsys, argv, message):
    code, out, err = run(capsys, argv)
    assert code == 2
    assert out == ""
    assert err.count("\n") == 1, err
    assert err.startswith("pvtol-design: error: ")
    assert message in err
    assert "Traceback" not in err


@pytest.mark.parametrize("text", ["-1,-1,-1", "-1,abc,-1,-1", "-1+2j,-1,-2,-3", "nan,-1,-1,-1", "1,-1,-1,-1"])
def test_cli_error_contains_the_api_message(capsys, text):
    with pytest.raises(ValueError) as info:
        place_gains(parse_poles(text))
    code, _, err = run(capsys, ["--poles", text])
    assert code == 2
    assert cli.cli_names(str(info.value)) in err  # with options for Python names


def test_cli_parameter_error_contains_the_api_message(capsys):
    with pytest.raises(ValueError) as info:
        PVTOLParams(mass=-2.0)
    code, _, err = run(capsys, ["--poles", "-1,-1,-1,-1", "--mass", "-2"])
    assert code == 2
    assert str(info.value) in err


def test_help_explains_every_option_with_an_example(capsys):
    code, out, _ = run(capsys, ["--help"])
    assert code == 0
    for option in OPTIONS:
        assert option in out
    assert "pvtol-design --poles -1,-1,-1,-1" in out
    assert "example" in out


# --- formatting and the shared helpers ---------------------------------------------------------


@pytest.mark.parametrize(
    "coeffs, text",
    [
        ([1, 4, 6, 4, 1], "s^4 + 4 s^3 + 6 s^2 + 4 s + 1"),
        ([1, -2.5, 0, 1, -1], "s^4 - 2.5 s^3 + s - 1"),
        ([1.0, 4.000000000000001, 6.000000000000006, 4.000000000000008, 1.0000000000000075],
         "s^4 + 4 s^3 + 6 s^2 + 4 s + 1"),
        ([1, 7, 21, 37, 3e-15], "s^4 + 7 s^3 + 21 s^2 + 37 s"),
        ([-2, 0, 0], "-2 s^2"),
        ([0.0], "0"),
    ],
)
def test_format_polynomial(coeffs, text):
    assert cli.format_polynomial(coeffs) == text


def test_format_linear_law_handles_signs():
    law = cli.format_linear_law({"k1": -8, "k2": -2.5, "k3": 1, "k4": 1234567.0})
    assert law == "u1 = -8 theta - 2.5 thetadot + 1 x + 1.23457e+06 xdot"


def test_join_list_options():
    assert cli.join_list_options(["--poles", "-1,-1,-1,-1", "--json"]) == ["--poles=-1,-1,-1,-1", "--json"]
    assert cli.join_list_options(["--poles", "--json"]) == ["--poles", "--json"]
    assert cli.join_list_options(["--mass", "-inf"]) == ["--mass=-inf"]
    assert cli.join_list_options(["--x0", "-0.1,0,0,0,0.2,0"]) == ["--x0=-0.1,0,0,0,0.2,0"]
    assert cli.join_list_options(["--poles"]) == ["--poles"]
    assert cli.join_list_options(["--json", "-1"]) == ["--json", "-1"]  # not a value option


def test_registered_subcommand_is_dispatched_with_shared_helpers(capsys, monkeypatch):
    monkeypatch.setattr(cli, "SUBCOMMANDS", {})
    seen = {}

    def add_arguments(parser):
        cli.add_plant_options(parser)
        parser.add_argument("--x0", required=True)

    def run_job(args):
        with cli.core_errors():
            seen["params"] = cli.params_from_args(args)
            seen["x0"] = [float(v) for v in args.x0.split(",")]
        return 0

    cli.register_subcommand("simulate", add_arguments, run_job, "simulate a closed loop")
    assert cli.main(["simulate", "--x0", "-0.1,0.2", "--mass", "2"]) == 0
    assert seen == {"params": PVTOLParams(mass=2.0), "x0": [-0.1, 0.2]}
    assert cli.main(["simulate", "--x0", "1", "--mass", "0"]) == 2
    assert capsys.readouterr().err == "pvtol-design: error: --mass must be positive, got 0.0\n"
    assert cli.main(["--help"]) == 0
    assert "simulate  simulate a closed loop" in capsys.readouterr().out
    with pytest.raises(ValueError, match="cannot register"):
        cli.register_subcommand("simulate", add_arguments, run_job, "again")


# --- subprocesses -------------------------------------------------------------------------------


def test_design_query_imports_neither_control_nor_matplotlib():
    code = (
        "import sys; from pvtol_design.cli.app import main; "
        "assert main(['--poles', '-1,-1,-1,-1']) == 0; "
        "assert 'control' not in sys.modules, 'control imported'; "
        "assert 'matplotlib' not in sys.modules, 'matplotlib imported'"
    )
    subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, timeout=120)


def _console_script() -> str:
    bin_dir = Path(sys.executable).parent
    found = shutil.which("pvtol-design", path=str(bin_dir)) or shutil.which("pvtol-design")
    if found is None:
        pytest.fail(f"console script pvtol-design not found in {bin_dir} or on PATH (pip install -e .)")
    return found


@pytest.mark.parametrize("command", ["console-script", "python -m"])
def test_smoke_console_script_and_module(command):
    prefix = [_console_script()] if command == "console-script" else [sys.executable, "-m", "pvtol_design"]
    env = {**os.environ, "PYTHONWARNINGS": "error"}
    proc = subprocess.run(
        [*prefix, "--poles", "-1,-1,-1,-1"], capture_output=True, text=True, timeout=120, env=env
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""
    assert parse_gains(proc.stdout) == (8.0, 8.0, 1.0, 4.0)
    bad = subprocess.run([*prefix, "--poles", "-1,-1,-1"], capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2
    assert bad.stderr == "pvtol-design: error: expected 4 poles, got 3\n"
