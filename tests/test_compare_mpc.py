"""The MPCs in ``pvtol-design compare`` and ``pvtol-design report`` (issue 18, item 4).

References, none of them the code under test:
- the MPC row of compare against a direct ``pvtol-design simulate --algorithm mpc`` with the
  same options (another path through the CLI), its numbers recomputed here from the CSV by
  plain loops (trapezoid thrust integral, peak |theta|, settling time, final error);
- the time in saturation against a plain loop over the actuator's flags and over the
  commands F_cmd, gamma_cmd against the limits;
- the report's unconstrained gain against python-control's ``dlqr`` on the hand-written
  hover model (`reference_model.hover_model`) discretized by ``control.c2d`` (zero-order hold).
"""

from __future__ import annotations

import html
import json
import math
import re
import sys

import numpy as np
import pytest
from reference_model import hover_model

from pvtol_design.cli import app as cli
from pvtol_design.model.params import PVTOLParams

CLIMB = ["--x0", "0.4,0.1,0.3,0.2,0.1,0.5", "--y-d", "20"]
LIMITS = ["--thrust-max", "1.5", "--gimbal-limit", "10"]
#: Non-default MPC options, so that a row built with the defaults could not pass.
MPC_OPTIONS = ["--horizon", "15", "--q", "1,1,2,1,1,1", "--r", "1,2", "--theta-max", "0.35"]
TOL = 1e-3  # compare's default convergence tolerance (--tolerance)


def run(capsys, argv):
    code = cli.main(argv)
    out, err = capsys.readouterr()
    return code, out, err


def _settled_at(t, states, y_d, tol):
    """Plain loop: the first time after which every state stays within tol of hover at y_d."""
    target = np.array([0.0, 0.0, y_d, 0.0, 0.0, 0.0])
    last_outside = None
    for k in range(len(t)):
        if np.max(np.abs(states[k] - target)) > tol:
            last_outside = k
    if last_outside is None:
        return 0.0
    return math.nan if last_outside == len(t) - 1 else float(t[last_outside + 1])


def _trapezoid(t, v):
    total = 0.0
    for k in range(1, len(t)):
        total += 0.5 * (v[k] + v[k - 1]) * (t[k] - t[k - 1])
    return total


@pytest.fixture(scope="module")
def climb_cli(tmp_path_factory):
    """compare (Algorithm 3 and the MPC) and a direct simulate of the MPC, 60 s of the climb."""
    import contextlib  # capsys is function-scoped: capture by hand
    import io

    folder = tmp_path_factory.mktemp("climb")
    csv = folder / "mpc.csv"
    outputs = {}
    for key, argv in (
        ("compare", ["compare", "--controllers", "3,mpc", *CLIMB, *LIMITS, *MPC_OPTIONS, "--t-final", "60", "--json"]),
        ("simulate", ["simulate", "--algorithm", "mpc", *CLIMB, *LIMITS, *MPC_OPTIONS, "--t-final", "60",
                      "--csv", str(csv), "--json"]),
    ):
        out, err = io.StringIO(), io.StringIO()
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            code = cli.main(argv)
        assert code == 0, err.getvalue()
        outputs[key] = json.loads(out.getvalue())
    header = csv.read_text().splitlines()[0].split(",")
    table = np.loadtxt(csv, delimiter=",", skiprows=1)
    return outputs["compare"], outputs["simulate"], {name: table[:, i] for i, name in enumerate(header)}


def test_the_mpc_row_of_compare_equals_a_direct_simulate(climb_cli):
    """Same MPC, same plant, same actuator, same output grid (0.01 s): compare's row and the
    numbers recomputed from simulate's CSV agree to 1e-12 relative. Both integrate the same
    sampled-data loop with the same solver settings, so they agree to rounding; a different
    design (horizon, weights, Ts, limits) or grid moves these numbers by 1e-3 or more."""
    compared, simulated, csv = climb_cli
    row = {r["label"]: r for r in compared["controllers"]}["MPC"]
    t = csv["t"]
    states = np.column_stack([csv[s] for s in ("x", "xdot", "y", "ydot", "theta", "thetadot")])
    assert row["sample_time"] == 0.05 and simulated["sampling"]["sample_time"] == 0.05
    assert row["status"] == simulated["status"] == "ok"
    final = float(np.max(np.abs(states[-1] - [0, 0, 20.0, 0, 0, 0])))
    assert row["final_error"] == pytest.approx(final, rel=1e-12, abs=1e-15)
    assert row["final_error"] == pytest.approx(simulated["final_error"], rel=1e-12, abs=1e-15)
    assert row["effort"]["thrust_integral"] == pytest.approx(_trapezoid(t, csv["F"]), rel=1e-12)
    assert row["effort"]["peak_gamma_deg"] == pytest.approx(math.degrees(np.max(np.abs(csv["gamma"]))), rel=1e-12)
    assert row["metrics"]["theta"]["peak_deviation"] == pytest.approx(np.max(np.abs(csv["theta"])), rel=1e-12)
    settled = _settled_at(t, states, 20.0, TOL)
    assert math.isfinite(settled) and row["settled_at"] == pytest.approx(settled, abs=1e-12)
    assert row["metrics"]["y"] == simulated["metrics"]["y"]
    # the row's design is the one asked for, not the defaults
    mpc = row["mpc"]
    assert mpc["horizon"] == 15 and np.allclose(np.diag(mpc["q"]), [1, 1, 2, 1, 1, 1])
    assert np.allclose(np.diag(mpc["r"]), [1, 2]) and mpc["theta_max"] == 0.35
    assert mpc["thrust_max"] == 1.5 and mpc["gimbal_max_deg"] == pytest.approx(10.0, rel=1e-15)
    # the paper's row next to it is continuous
    assert {r["label"]: r for r in compared["controllers"]}["Algorithm 3"]["sample_time"] is None


def test_compare_time_in_saturation_against_plain_loops(climb_cli):
    """The MPC's row says 0 s clipped and the simulate CSV's commands are within the limits
    (1e-9 relative, the MPC's LIMIT_MARGIN); Algorithm 3's clipped seconds equal a plain
    loop over the samples whose command F_cmd, gamma_cmd breaks a limit, within one output
    step per crossing (the actuator's flag and the command's comparison may disagree at the
    one sample where the command meets the limit)."""
    compared, _, csv = climb_cli
    rows = {r["label"]: r for r in compared["controllers"]}
    assert rows["MPC"]["saturation"]["any"] == {"seconds": 0.0, "fraction": 0.0}
    assert np.max(csv["F_cmd"]) <= 1.5 * (1 + 1e-9)
    thrusting = csv["F_cmd"] > 1e-6
    assert np.max(np.abs(csv["gamma_cmd"][thrusting])) <= math.radians(10) * (1 + 1e-9)
    # it rides the limits without crossing them: the share of samples at a limit (F or |gamma|
    # within 1e-6 relative of it, gamma only while thrusting) by a plain loop over the CSV
    at_limit = 0
    for f, g in zip(csv["F"], csv["gamma"], strict=False):
        at_limit += f >= 1.5 * (1 - 1e-6) or (abs(g) >= math.radians(10) * (1 - 1e-6) and f > 1e-6)
    assert at_limit > 0 and rows["MPC"]["at_limit_fraction"] == pytest.approx(at_limit / len(csv["F"]), rel=1e-12)
    thrust_only = sum(f >= 1.5 * (1 - 1e-6) for f in csv["F"])
    assert 0 < thrust_only < at_limit  # both limits are reached

    from pvtol_design.analysis.compare import compare
    from pvtol_design.model.actuator import ActuatorSpec

    spec = ActuatorSpec.from_degrees(thrust_max=1.5, gimbal_max_deg=10)
    result = compare(x0=(0.4, 0.1, 0.3, 0.2, 0.1, 0.5), y_d=20.0, t_final=60.0, controllers=(3,), actuator=spec)
    response = result.responses["Algorithm 3"]
    extra = response.extra_outputs
    t = response.t
    over = (extra["F_cmd"] > 1.5) | ((np.abs(extra["gamma_cmd"]) > math.radians(10)) & (extra["F_cmd"] > 0))
    seconds = sum(t[k + 1] - t[k] for k in range(len(t) - 1) if over[k])
    crossings = int(np.sum(over[1:] != over[:-1]))
    assert seconds > 1.0
    clipped = result.row("Algorithm 3").saturation["any"]["seconds"]
    assert clipped == pytest.approx(rows["Algorithm 3"]["saturation"]["any"]["seconds"], rel=1e-12)
    assert abs(clipped - seconds) <= (crossings + 1) * 0.01 + 1e-12
    flags = np.maximum(extra["F_saturated"], np.maximum(extra["gamma_saturated"], extra["rate_saturated"])) > 0.5
    by_flags = sum(t[k + 1] - t[k] for k in range(len(t) - 1) if flags[k])
    assert clipped == pytest.approx(by_flags, rel=1e-12, abs=1e-12)


def test_the_compare_table_says_which_rows_are_sampled_and_the_mpc_settings(capsys):
    code, out, err = run(capsys, ["compare", "--controllers", "1,mpc", "--t-final", "5", *LIMITS, "--horizon", "12"])
    assert code == 0, err
    lines = out.splitlines()
    rule = next(i for i, line in enumerate(lines) if line.startswith("-----"))
    spans = [m.span() for m in re.finditer(r"-+", lines[rule])]  # the columns, from the rule under the header
    columns = [lines[rule - 1][a:b].strip() for a, b in spans]
    cells = {line[:spans[0][1]].strip(): [line[a:b].strip() for a, b in spans] for line in lines[rule + 1:rule + 3]}
    ts = columns.index("Ts")
    assert cells["MPC"][ts] == "0.05" and cells["Algorithm 1"][ts] == "-"
    assert "sampled-data rows (zero-order hold): MPC at Ts = 0.05 s; continuous: Algorithm 1" in out
    assert "N = 12" in out and "F <= 1.5 N" in out and "|gamma| <= 10 deg" in out and "|theta| <= 0.3 rad" in out


def test_nmpc_in_compare_never_clipped(capsys):
    """The NMPC's own commands through the same actuator block: 0 s clipped, and its row next
    to the MPC's (the issue's table: both converge on the climb within the limits)."""
    pytest.importorskip("casadi")
    code, out, err = run(capsys, ["compare", "--controllers", "mpc,nmpc", *CLIMB, *LIMITS, "--t-final", "20",
                                  "--json"])
    assert code == 0, err
    rows = {r["label"]: r for r in json.loads(out)["controllers"]}
    for label in ("MPC", "NMPC"):
        assert rows[label]["saturation"]["any"]["seconds"] == 0.0
        assert rows[label]["status"] == "ok" and rows[label]["sample_time"] == 0.05
        assert rows[label]["effort"]["peak_thrust"] <= 1.5 * (1 + 1e-9)
        assert rows[label]["effort"]["peak_gamma_deg"] <= 10 * (1 + 1e-9)
    assert rows["NMPC"]["mpc"]["kind"] == "nmpc" and rows["NMPC"]["mpc"]["thrust_polygon_sides"] is None


# --------------------------------------------------------------------------- bad input

def _no_casadi(monkeypatch):
    monkeypatch.setitem(sys.modules, "casadi", None)  # import casadi raises ImportError


@pytest.mark.parametrize("argv, message, setup", [
    (["--controllers", "1,lqr", "--horizon", "5"], "--horizon applies to the MPC rows only", None),
    (["--controllers", "1", "--q", "1,1,1,1,1,1"], "--q applies to the MPC rows only", None),
    (["--controllers", "2", "--theta-max", "0.2"], "--theta-max applies to the MPC rows only", None),
    (["--controllers", "1,nmpc"], "--algorithm nmpc needs CasADi", _no_casadi),
    (["--controllers", "1,mpc", "--thrust-max", "0.9"], "--thrust-max (0.9 N) cannot hold the vehicle", None),
    (["--controllers", "mpc", "--horizon", "0"], "--horizon must lie in 1..400", None),
    (["--controllers", "mpc", "--sample-time", "0"], "--sample-time must be a finite number > 0", None),
    (["--controllers", "mpc", "--r", "1,0"], "--r must be positive definite", None),
    (["--controllers", "mpc", "--y-min", "2"], "--y-min 2 m is above the target y_d = 1 m", None),
    (["--controllers", "1,mpc,mpc"], "names a controller twice", None),
    (["--controllers", "1,mpx"], "algorithm must be one of 1, 2, 3, lqr, mpc, nmpc, got 'mpx'", None),
    (["--controllers", "mpc", "--sampling-limits"], "--sampling-limits applies to the continuous controllers", None),
    (["--controllers", "mpc", "--noise", "0.01,0.01,0.005", "--estimator", "kf"], "give --sample-time", None),
    (["--controllers", "1,nmpc", "--relinearize"], "--relinearize applies to the mpc row", None),
])
def test_bad_mpc_input_to_compare_is_one_line_exit_2_nothing_simulated(capsys, monkeypatch, argv, message, setup):
    import pvtol_design.analysis.compare as analysis
    import pvtol_design.simulation.simulate as simulate

    if setup is not None:
        setup(monkeypatch)
    monkeypatch.setattr(simulate, "simulate", lambda *a, **k: pytest.fail("simulated"))
    monkeypatch.setattr(analysis, "compare", lambda *a, **k: pytest.fail("compared"))
    code, out, err = run(capsys, ["compare", *argv])
    assert code == 2 and out == "" and len(err.splitlines()) == 1, err
    assert err.startswith("pvtol-design: error: ") and message in err, err
    assert "Traceback" not in err


def test_the_api_refuses_mpc_options_without_an_mpc_row():
    from pvtol_design.analysis.compare import compare

    with pytest.raises(ValueError, match="mpc options for 'nmpc' but no nmpc among the controllers"):
        compare(controllers=(1, "mpc"), t_final=1.0, mpc={"nmpc": {}})
    with pytest.raises(ValueError, match="mpc takes the options of 'mpc' and 'nmpc'"):
        compare(controllers=(1,), t_final=1.0, mpc={"lqr": {}})


def test_an_mpc_that_fails_in_compare_is_one_line_exit_1(capsys, monkeypatch):
    from pvtol_design.controllers import mpc

    def failing(self, z0, y_d, previous):
        return None, {"status": "infeasible"}

    monkeypatch.setattr(mpc._CondensedQP, "solve", failing)
    code, out, err = run(capsys, ["compare", "--controllers", "1,mpc", "--t-final", "2"])
    assert code == 1 and out == "" and len(err.splitlines()) == 1, err
    assert "the QP was not solved (infeasible)" in err and " at t = 0 s" in err
    assert err.startswith("pvtol-design: error: ")  # reported as the run's failure, not as a bug


# --------------------------------------------------------------------------- report

def _text(page: str) -> str:
    page = re.sub(r"<img[^>]*>", "", page)
    return html.unescape(re.sub(r"<[^>]+>", " ", page))


def _dlqr_gain(ts, q, r):
    """python-control's dlqr on the hand-written hover model, discretized by control.c2d (ZOH)."""
    import control as ct

    a, b = hover_model(0.0, PVTOLParams())
    sys_d = ct.c2d(ct.ss(a, b, np.eye(6), np.zeros((6, 2))), ts, method="zoh")
    k, _, poles = ct.dlqr(sys_d.A, sys_d.B, q, r)
    return np.asarray(k), np.asarray(poles)


@pytest.fixture(scope="module")
def mpc_report(tmp_path_factory):
    import contextlib
    import io

    path = tmp_path_factory.mktemp("report") / "mpc.html"
    out, err = io.StringIO(), io.StringIO()
    argv = ["report", "--algorithm", "mpc", *CLIMB, *LIMITS, "--t-final", "30", "--sample-time", "0.04",
            "--horizon", "15", "--q", "1,1,2,1,1,1", "--r", "1,2", "--max-frames", "10", "--basin-grid", "3x3",
            "--out", str(path), "--json"]
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = cli.main(argv)
    assert code == 0, err.getvalue()
    return json.loads(out.getvalue()), path.read_text(encoding="utf-8")


def test_the_mpc_report_renders_its_sections_and_states_its_design(mpc_report):
    summary, page = mpc_report
    assert summary["sections"] == ["design", "response", "effort", "basin", "margins", "animation", "provenance"]
    assert summary["status"] == "ok" and summary["images"] == 4
    text = _text(page)
    assert "linear MPC (a QP every sample)" in text
    assert "Ts = 0.04 s, N = 15, Q = diag(1, 1, 2, 1, 1, 1), R = diag(1, 2)" in text
    assert "F <= 1.5 N (inner 16-sided polygon of the disc), |gamma| <= 10 deg" in text
    assert "the controller sampled every 0.04 s (zero-order hold)" in text
    assert "The MPC's unconstrained loop about hover (no limit active)" in text
    assert "--algorithm mpc" in text and "--horizon=15" in text and "--sample-time=0.04" in text
    ratio = float(re.search(r"largest commanded F / F_max\s+([0-9.e-]+)", text).group(1))
    assert 0.99 < ratio <= 1 + 1e-9  # it reaches the thrust limit, and the actuator never clips it
    assert float(re.search(r"time the actuator changed the command \[s\]\s+([0-9.e-]+)", text).group(1)) == 0.0


def test_the_mpc_report_gain_and_poles_are_the_discrete_lqr(mpc_report):
    """The gain table (5 significant digits: |error| <= 5e-5 relative of the entry, plus the
    1e-12 zeroing of the decoupled entries) equals dlqr on the hand-written model, and the
    z-plane poles (4 digits) its closed-loop eigenvalues."""
    _, page = mpc_report
    k_ref, poles_ref = _dlqr_gain(0.04, np.diag([1, 1, 2, 1, 1, 1.0]), np.diag([1, 2.0]))
    text = _text(page)
    rows = []
    for name in ("f - m g", "tau"):
        found = re.search(re.escape(name) + r"((?:\s+-?[0-9.e+-]+){6})", text)
        rows.append([float(v) for v in found.group(1).split()])
    k = np.array(rows)
    assert np.all(np.abs(k - k_ref) <= 5e-5 * np.abs(k_ref) + 1e-12 * np.abs(k_ref).max())
    found = re.search(r"in z at Ts: (.*?)\.</p>", html.unescape(page)).group(1)
    values = [complex(p.replace(" ", "")) for p in found.split(", ")]
    assert len(values) == 6
    for p in poles_ref:
        assert min(abs(p - v) for v in values) <= 5e-4 * abs(p)


@pytest.mark.parametrize("argv, message, setup", [
    (["--algorithm", "mpc", "--poles=-1,-1,-2,-2"], "--poles does not apply to the MPC", None),
    (["--algorithm", "nmpc", "--kp", "2"], "--kp does not apply to the NMPC", None),
    (["--algorithm", "1", "--sample-time", "0.05"], "--sample-time applies to --algorithm mpc or nmpc only", None),
    (["--algorithm", "2", "--horizon", "5"], "--horizon applies to --algorithm mpc or nmpc only", None),
    (["--algorithm", "mpc", "--horizon", "0"], "--horizon must lie in 1..400", None),
    (["--algorithm", "mpc", "--thrust-max", "0.95"], "--thrust-max (0.95 N) cannot hold the vehicle", None),
    (["--algorithm", "mpc", "--q", "1,1"], "--q takes 6 or 36 comma-separated numbers", None),
    (["--algorithm", "nmpc"], "--algorithm nmpc needs CasADi", _no_casadi),
])
def test_bad_mpc_input_to_report_is_one_line_exit_2_nothing_written(capsys, monkeypatch, tmp_path, argv, message,
                                                                    setup):
    import pvtol_design.simulation.simulate as simulate

    if setup is not None:
        setup(monkeypatch)
    monkeypatch.setattr(simulate, "simulate", lambda *a, **k: pytest.fail("simulated"))
    out_file = tmp_path / "r.html"
    code, out, err = run(capsys, ["report", *argv, "--out", str(out_file)])
    assert code == 2 and out == "" and len(err.splitlines()) == 1, err
    assert message in err and not out_file.exists()


def test_the_mpc_report_in_headless_chromium(mpc_report, tmp_path):
    """The MPC's page loads in a real browser without console errors and every image decodes."""
    from test_report import PROBE, console_messages, find_chromium, run_chromium

    executable = find_chromium()
    if executable is None:
        pytest.skip("no Chromium executable on the PATH")
    summary, page = mpc_report
    probe_page = tmp_path / "probe.html"
    probe_page.write_text(page.replace("<head>\n", "<head>\n" + PROBE + "\n", 1), encoding="utf-8")
    for _ in range(3):
        done = run_chromium(executable, tmp_path / "profile", "--dump-dom", "--virtual-time-budget=10000",
                            probe_page.resolve().as_uri())
        found = re.search(r'<pre id="probe">(.*?)</pre>', done.stdout, flags=re.S)
        if found:
            break
    assert found, done.stderr[-3000:]
    probe = json.loads(html.unescape(found.group(1)))
    assert probe["problems"] == [] and console_messages(done.stderr) == []
    assert len(probe["images"]) == summary["images"] == 4
    assert all(i["complete"] and i["width"] > 0 and i["height"] > 0 for i in probe["images"])


def test_mpc_settings_text_of_a_block_with_every_limit():
    """Every limit the design holds appears in the statement (a dropped clause fails)."""
    from pvtol_design.analysis.compare import mpc_settings, mpc_settings_text
    from pvtol_design.controllers.algorithms import make_controller
    from pvtol_design.controllers.mpc import MPCLimits

    limits = MPCLimits(thrust_max=2.0, gimbal_max=math.radians(15), f_min=0.1, thrust_rate=3.0,
                       theta_max=0.4, y_min=0.5, sides=12)
    block = make_controller("mpc", mpc={"limits": limits, "sample_time": 0.1, "horizon": 7},
                            state_weight=np.diag([1, 2, 3, 4, 5, 6.0]), input_weight=np.diag([7, 8.0]))
    text = mpc_settings_text(mpc_settings(block))
    for part in ("Ts = 0.1 s", "N = 7", "Q = diag(1, 2, 3, 4, 5, 6)", "R = diag(7, 8)",
                 "F <= 2 N (inner 12-sided polygon of the disc)", "|gamma| <= 15 deg", "f >= 0.1 N",
                 "|df/dt| <= 3 N/s", "|theta| <= 0.4 rad", "y >= 0.5 m"):
        assert part in text, (part, text)
    assert mpc_settings(make_controller(1)) is None


def test_the_api_builds_the_mpc_rows_from_the_actuator_limits_at_the_sample_time():
    """Without MPC options compare's MPC knows the actuator's thrust and gimbal limits (its
    commands stay within them: 1e-9 relative, the MPC's LIMIT_MARGIN) and runs at the common
    sample time; the paper's row beside it is sampled at the same period."""
    from pvtol_design.analysis.compare import compare
    from pvtol_design.model.actuator import ActuatorSpec

    spec = ActuatorSpec.from_degrees(thrust_max=1.5, gimbal_max_deg=10)
    result = compare(x0=(0.4, 0.1, 0.3, 0.2, 0.1, 0.5), y_d=20.0, t_final=10.0, controllers=(1, "mpc"),
                     actuator=spec, sample_time=0.04)
    row = result.row("MPC")
    assert row.sample_time == 0.04 and result.row("Algorithm 1").sample_time == 0.04
    assert row.mpc["sample_time"] == 0.04 and row.mpc["thrust_max"] == 1.5
    assert row.mpc["gimbal_max_deg"] == pytest.approx(10.0, rel=1e-15) and row.mpc["theta_max"] == 0.3
    extra = result.responses["MPC"].extra_outputs
    assert np.max(extra["F_cmd"]) <= 1.5 * (1 + 1e-9)
    thrusting = extra["F_cmd"] > 1e-6
    assert np.max(np.abs(extra["gamma_cmd"][thrusting])) <= math.radians(10) * (1 + 1e-9)
    assert row.saturation["any"]["seconds"] == 0.0 and result.row("Algorithm 1").saturation["any"]["seconds"] > 0
    assert "sampled-data rows (zero-order hold): Algorithm 1 at Ts = 0.04 s, MPC at Ts = 0.04 s" in result.format()
    legend = [text.get_text() for text in result.figure().legends[0].get_texts()]
    assert any(entry.startswith("MPC: ") for entry in legend), legend  # named in the figure like the others


@pytest.mark.parametrize("argv", [
    ["--controllers", "1,nmpc", "--t-final", "700"],  # 700 s of NLPs at 1 s per simulated second
    ["--controllers", "mpc", "--t-final", "1000", "--sample-time", "0.01"],  # 5x the QPs of Ts = 0.05 s
])
def test_compare_counts_the_mpc_rows_in_its_run_time_limit(capsys, monkeypatch, argv):
    import pvtol_design.analysis.compare as analysis

    monkeypatch.setattr(analysis, "compare", lambda *a, **k: pytest.fail("compared"))
    code, out, err = run(capsys, ["compare", *argv])
    assert code == 2 and out == "" and len(err.splitlines()) == 1 and "MPC rows" in err, err


def test_compare_flies_the_mpc_on_the_flight_computer_at_its_period(capsys):
    """With --noise and an estimator every controller runs on one flight computer: the MPC is
    designed for its period (--sample-time) and flown beside Algorithm 1."""
    code, out, err = run(capsys, ["compare", "--controllers", "1,mpc", "--noise", "0.01,0.01,0.005",
                                  "--estimator", "kf", "--sample-time", "0.04", "--t-final", "2", "--json"])
    assert code == 0, err
    rows = json.loads(out)["controllers"]
    assert set(rows) == {"Algorithm 1", "MPC"} and rows["MPC"]["status"] == "ok"


def test_an_mpc_that_fails_in_the_report_is_one_line_exit_1_nothing_written(capsys, monkeypatch, tmp_path):
    from pvtol_design.controllers import mpc

    monkeypatch.setattr(mpc._CondensedQP, "solve", lambda self, z0, y_d, previous: (None, {"status": "infeasible"}))
    out_file = tmp_path / "r.html"
    code, out, err = run(capsys, ["report", "--algorithm", "mpc", "--t-final", "2", "--out", str(out_file)])
    assert code == 1 and out == "" and len(err.splitlines()) == 1, err
    assert "the QP was not solved (infeasible)" in err and not out_file.exists()
    assert err.startswith("pvtol-design: error: ")  # reported as the run's failure, not as a bug


def test_relinearize_makes_the_mpc_row_the_ltv_mpc(capsys):
    """--relinearize applies to the mpc row (the LTV MPC, said in its settings), not the NMPC's."""
    pytest.importorskip("casadi")
    code, out, err = run(capsys, ["compare", "--controllers", "mpc,nmpc", "--relinearize", "--t-final", "1",
                                  *LIMITS, "--json"])
    assert code == 0, err
    rows = {r["label"]: r for r in json.loads(out)["controllers"]}
    assert rows["MPC"]["mpc"]["relinearize"] is True and rows["NMPC"]["mpc"]["relinearize"] is False
    from pvtol_design.analysis.compare import mpc_settings_text

    assert mpc_settings_text(rows["MPC"]["mpc"]).startswith("LTV MPC relinearized about its prediction")


def test_the_mpc_report_basin_and_margins_are_the_mpc_sweep_and_the_sampled_loop(mpc_report, tmp_path):
    """The report's basin counts are `mpc_sweeps.mpc_basin`'s on the same grid, limits and
    duration, and its margins table shows the gain margin of `margins.mpc_hover_margins` of the
    same design (both computed here directly, not read from the page's own code)."""
    from pvtol_design.analysis.margins import mpc_hover_margins
    from pvtol_design.analysis.mpc_sweeps import MPCSpec, mpc_basin
    from pvtol_design.controllers.mpc import MPCLimits, mpc_design
    from pvtol_design.model.actuator import ActuatorSpec

    _, page = mpc_report
    text = _text(page)
    limits = MPCLimits(thrust_max=1.5, gimbal_max=math.radians(10), theta_max=0.3)
    q, r = np.diag([1, 1, 2, 1, 1, 1.0]), np.diag([1, 2.0])
    spec = MPCSpec.of("mpc", state_weight=q, input_weight=r,
                      mpc={"sample_time": 0.04, "horizon": 15, "limits": limits})
    region = mpc_basin(spec, grid=(3, 3), t_final=30.0, y_d=20.0,
                       actuator=ActuatorSpec.from_degrees(thrust_max=1.5, gimbal_max_deg=10), progress=False)
    counts = ", ".join(f"{name} {count}" for name, count in region.counts.items())
    assert f"run for 30 s: {counts}." in text
    found = mpc_hover_margins(mpc_design(sample_time=0.04, horizon=15, state_weight=q, input_weight=r,
                                         limits=limits), y_d=20.0)
    assert found.stable
    assert "Ts = 0.04 s by a zero-order hold" in text
    for m in found.inputs:  # the page's row of each input loop: its phase margin and Ms, 4 digits
        row = re.search(r"input " + re.escape(m.channel) + r"\s+\[[^\]]*\]\s+(-?[0-9.e+-]+) at .*? rad/s\s+"
                        r"(-?[0-9.e+-]+|inf)\s+([0-9.e+-]+)", text)
        assert row, m.channel
        assert float(row.group(1)) == pytest.approx(m.phase, rel=5e-4)
        assert float(row.group(3)) == pytest.approx(m.sensitivity_peak, rel=5e-4)
