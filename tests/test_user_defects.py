"""Issue 17, item 3: the defects a new user hit (sample limit, track's "feasible",
--max-frames, --animate printing, table1's labels), each checked against a value worked
out independently of the code under test."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pvtol_design.cli import app as cli
from pvtol_design.simulation.outcome import time_grid


def run(capsys, argv):
    code = cli.main(argv)
    out, err = capsys.readouterr()
    return code, out, err


# --- the sample limit: exactly at the boundary and one step beyond --------------------------

# A later check that fails for --rtol 5 shows that the sample check let the run through
# without simulating anything.
_BAD_RTOL = ["--rtol", "5"]


@pytest.mark.parametrize("t_final, dt, steps", [
    (20000.0, 0.01, 2_000_000),      # the issue's run: 2e6 steps after t = 0 (2e6 + 1 samples)
    (20000.01, 0.01, 2_000_001),     # one step beyond
    (30.0, 0.01, 3000),
    (1.0, 0.3, 4),                   # 0, 0.3, 0.6, 0.9 and a short last step to 1
    (0.3, 0.1, 3),                   # 0.3 / 0.1 = 2.9999999999999996 in floating point
])
def test_output_steps_counts_the_samples_of_the_time_grid(t_final, dt, steps):
    """Reference: the hand count above, and the length of the grid the solvers are given."""
    from pvtol_design.cli.simulate import output_steps

    assert output_steps(t_final, dt) == steps == len(time_grid(t_final, dt)) - 1


@pytest.mark.parametrize("backend", [["--backend", "python-control"], []])
def test_simulate_accepts_20000_s_and_refuses_one_step_more(capsys, backend):
    base = ["simulate", "--algorithm", "1", "--dt", "0.01", *backend]
    code, out, err = run(capsys, [*base, "--t-final", "20000", *_BAD_RTOL])
    assert code == 2 and out == "" and err.count("\n") == 1
    assert "--rtol must lie in" in err  # the sample check passed: the next check refused
    code, out, err = run(capsys, [*base, "--t-final", "20000.01", *_BAD_RTOL])
    assert code == 2 and out == "" and err.count("\n") == 1
    assert "--t-final 20000.01 s at --dt 0.01 s gives 2000001 output samples; at most 2e+06 after t = 0" in err


def test_simulate_help_states_the_limit_the_check_applies(capsys):
    code, out, _ = run(capsys, ["simulate", "--help"])
    text = " ".join(out.split())
    assert code == 0
    assert "at most 2e+06 output samples after the one at t = 0, t_final / dt rounded up" in text
    assert "with the default dt 0.01 s, t_final <= 20000 s" in text


def test_compare_accepts_20000_s_and_refuses_one_step_more(capsys):
    base = ["compare", "--controllers", "1", "--backend", "fast"]
    code, out, err = run(capsys, [*base, "--t-final", "20000.01"])
    assert code == 2 and "gives 2000001 output samples per controller at 0.01 s; at most 2e+06" in err
    code, out, err = run(capsys, [*base, "--t-final", "20000", "--tolerance", "-1"])
    assert code == 2 and "output samples" not in err and "--tolerance" in err


# --- --max-frames is bounded ----------------------------------------------------------------


@pytest.mark.parametrize("job", [["simulate", "--algorithm", "1"], ["compare", "--controllers", "1"],
                                 ["track", "--from", "0,1", "--to", "5,3", "--duration", "10"]])
@pytest.mark.parametrize("frames, ok", [("2400", True), ("2401", False), ("100000000", False)])
def test_max_frames_is_bounded_in_every_job(capsys, tmp_path, job, frames, ok):
    """2400 passes the animation check (the next, a bad --fps, refuses); above it is refused."""
    argv = [*job, "--animate", str(tmp_path / "a.gif"), "--max-frames", frames, *(["--fps", "0"] if ok else [])]
    code, out, err = run(capsys, argv)
    assert code == 2 and out == "" and err.count("\n") == 1, err
    if ok:
        assert "--fps must be a finite number > 0" in err
    else:
        assert f"--max-frames must lie in 2..2400, got {frames}" in err
    assert not (tmp_path / "a.gif").exists()


def test_max_frames_help_states_the_bound_and_why(capsys):
    code, out, _ = run(capsys, ["simulate", "--help"])
    text = " ".join(out.split())
    assert code == 0 and "2 <= N <= 2400" in text and "about 6 minutes" in text and "0.4 GB" in text


# --- table1 labels the paper's runs as the paper's scenarios ----------------------------------


def test_table1_runs_keep_the_paper_scenario_names_unless_shortened():
    """The paper's durations (sections 2.1.1-2.3.1): 30, 1000 and 1500 s; --fast cuts to 120 s."""
    from pvtol_design.analysis.table1 import shortened_t_final

    assert [shortened_t_final(k, False) for k in (1, 2, 3)] == [None, None, None]
    assert [shortened_t_final(k, True) for k in (1, 2, 3)] == [None, 120.0, 120.0]


def test_table1_json_fast_labels(capsys):
    import json

    code, out, _ = run(capsys, ["table1", "--json", "--fast"])
    assert code == 0
    runs = json.loads(out)["runs"]
    assert [(r["scenario"], r["t_final"]) for r in runs] == [
        ("paper-alg1", 30.0), ("paper-alg2-custom", 120.0), ("paper-alg3-custom", 120.0)]


@pytest.mark.slow
def test_table1_json_labels_the_paper_runs_paper_alg(capsys):
    import json

    code, out, _ = run(capsys, ["table1", "--json"])
    assert code == 0
    runs = json.loads(out)["runs"]
    assert [(r["scenario"], r["t_final"], r["samples"]) for r in runs] == [
        ("paper-alg1", 30.0, 3001), ("paper-alg2", 1000.0, 100001), ("paper-alg3", 1500.0, 150001)]


# --- track: what "feasible" means, and a warning for a plan no vehicle could fly ---------------

U = np.finfo(float).eps


def smoothstep_plan(start, end, duration, params, n=1001):
    """F, gamma, theta, fbar of the unlimited plan, written out from the equations.

    Without limits the planner's 10 coefficients are fixed by the boundary conditions: each
    flat output is the C4 smoothstep s(tau) = 126 tau^5 - 420 tau^6 + 540 tau^7 - 315 tau^8
    + 70 tau^9 (s(0) = 0, s(1) = 1, s^(k) = 0 at both ends for k = 1..4) scaled by the
    distance. Then theta = atan2(xbar'', ybar'' + g), fbar = |(xbar'', ybar'' + g)|, theta' and
    theta'' by the quotient rule, f = m (fbar + eps theta'^2), tau = I theta'' and
    (eqs 4-6) F = |(f, tau / l)|, gamma = atan2(tau / l, f).
    """
    from numpy.polynomial import Polynomial

    s = Polynomial([0, 0, 0, 0, 0, 126, -420, 540, -315, 70])
    tau_ = np.linspace(0.0, 1.0, n)
    d = {k: s.deriv(k)(tau_) / duration**k for k in (2, 3, 4)}
    dx, dy = end[0] - start[0], end[1] - start[1]
    x2, x3, x4 = (dx * d[k] for k in (2, 3, 4))
    y2, y3, y4 = (dy * d[k] for k in (2, 3, 4))
    yg = y2 + params.gravity
    fb2 = x2**2 + yg**2
    num, dnum = x3 * yg - x2 * y3, x4 * yg - x2 * y4
    theta1 = num / fb2
    theta2 = (dnum * fb2 - num * 2 * (x2 * x3 + yg * y3)) / fb2**2
    eps = params.inertia / (params.mass * params.arm_length)
    f = params.mass * (np.sqrt(fb2) + eps * theta1**2)
    side = params.inertia * theta2 / params.arm_length
    accel = float(np.max(np.hypot(x2, y2)))
    return {"F": np.hypot(f, side), "gamma": np.arctan2(side, f), "theta": np.arctan2(x2, yg),
            "fbar": np.sqrt(fb2), "accel": accel}


def _boundary_condition_number(duration: float) -> float:
    """cond of the 10 x 10 system that fixes the coefficients of sum_j c_j (t / T)^j from the
    flag (derivatives 0..4) at t = 0 and t = T: 4e6 for T = 1 s, 6e4 for T = 4 s."""
    m = np.zeros((10, 10))
    for k in range(5):
        for j in range(k, 10):
            c = math.factorial(j) / math.factorial(j - k) / duration**k
            m[5 + k, j] = c
            m[k, j] = c if j == k else 0.0
    return float(np.linalg.cond(m))


def _rtol(ref, duration) -> float:
    """Two rounding sources, the larger decides: the coefficient solve (relative error cond u)
    and the reverse map, whose theta', theta'' divide by fbar^2 (relative error u (max flat
    acceleration / min fbar)^2: 1.4e9 u for 5 km in 1 s); times 10 for the chain of operations."""
    amplification = max(_boundary_condition_number(duration), (ref["accel"] / float(np.min(ref["fbar"]))) ** 2)
    return 10 * U * amplification


PLANS = [((0.0, 1.0), (5000.0, 3.0), 1.0, {}),                    # the issue's plan
         ((0.0, 1.0), (5.0, 3.0), 10.0, {}),                      # the README's
         ((-1.0, 2.0), (3.0, 2.5), 4.0, dict(mass=2.0, gravity=9.81, inertia=0.5, arm_length=0.3))]


@pytest.mark.parametrize("start, end, duration, params", PLANS)
def test_plan_peaks_match_the_closed_form_smoothstep(start, end, duration, params):
    from pvtol_design.cli.track import _theta_peak
    from pvtol_design.model import flat
    from pvtol_design.model.params import PVTOLParams

    p = PVTOLParams(**params)
    traj = flat.plan_point_to_point(start, end, duration, params=p)
    ref = smoothstep_plan(start, end, duration, p)
    rtol = _rtol(ref, duration)
    feas = traj.feasibility
    assert feas.thrust_peak == pytest.approx(float(np.max(ref["F"])), rel=rtol)
    assert feas.gimbal_peak == pytest.approx(float(np.max(np.abs(ref["gamma"]))), rel=rtol)
    assert feas.fbar_min == pytest.approx(float(np.min(ref["fbar"])), rel=rtol)
    assert _theta_peak(traj) == pytest.approx(float(np.max(np.abs(ref["theta"]))), rel=rtol)


def test_issue_plan_is_feasible_in_its_meaning_and_warned_once(capsys):
    """5 km in 1 s: regular flat map (feasible), but 1.55e11 N for 1 kg, |gamma| 88.9 deg and
    |theta| just past 90 deg: one warning line, exit 0, the numbers the closed form gives."""
    import json

    from pvtol_design.model.params import PVTOLParams

    ref = smoothstep_plan((0, 1), (5000, 3), 1.0, PVTOLParams())
    peak_f, peak_gamma = float(np.max(ref["F"])), math.degrees(float(np.max(np.abs(ref["gamma"]))))
    peak_theta = math.degrees(float(np.max(np.abs(ref["theta"]))))
    assert 1.5e11 < peak_f < 1.6e11 and 88 < peak_gamma < 89 and 90 < peak_theta < 90.1  # the issue's
    argv = ["track", "--from", "0,1", "--to", "5000,3", "--duration", "1", "--hold", "0"]
    code, out, err = run(capsys, argv)
    assert code == 0
    assert "plan (dense check, 1001 points): feasible: the flat map is regular (fbar > 0 throughout)" in out
    plan_lines = [line for line in err.splitlines() if "more than a vehicle could give" in line]
    assert len(plan_lines) == 1
    line = plan_lines[0]
    assert f"peak thrust {peak_f:.3g} N = {peak_f:.3g} m g (above 10 m g" in line
    assert f"peak gimbal {peak_gamma:.4g} deg (above 45 deg" in line
    assert f"peak body angle |theta| {peak_theta:.4g} deg (beyond 90 deg" in line
    code, out, err = run(capsys, [*argv, "--json"])
    plan = json.loads(out)["plan"]
    assert code == 0 and plan["feasible"] is True and len(plan["warnings"]) == 3 and plan["points"] == 1001
    assert plan["theta_peak"] == pytest.approx(math.radians(peak_theta), rel=_rtol(ref, 1.0))


def test_a_gentle_plan_gets_no_warning(capsys):
    code, out, err = run(capsys, ["track", "--from", "0,1", "--to", "5,3", "--duration", "10", "--hold", "0"])
    assert code == 0 and err == ""
    assert "feasible: the flat map is regular (fbar > 0 throughout) and no limits given" in out


def _fake_plan(thrust_ratio, gimbal_deg, theta, weight=2.0):
    from types import SimpleNamespace

    feas = SimpleNamespace(thrust_peak=thrust_ratio * weight, gimbal_peak=math.radians(gimbal_deg))
    states = np.zeros((6, 3))
    states[4] = [0.0, -theta, 0.5 * theta]  # the peak of |theta| is at a negative angle
    return SimpleNamespace(params=SimpleNamespace(weight=weight), feasibility=feas, states=states)


@pytest.mark.parametrize("ratio, gimbal, theta, limits, expected", [
    (10.01, 44.9, 1.57, {}, ["thrust"]),
    (9.99, 45.1, 1.57, {}, ["gimbal"]),
    (9.99, 44.9, 1.5709, {}, ["theta"]),
    (9.99, 44.9, 1.5707, {}, []),
    (50.0, 80.0, 2.0, {"thrust_max": 200.0, "gimbal_limit_deg": 85.0}, ["theta"]),
])
def test_plan_warning_thresholds(ratio, gimbal, theta, limits, expected):
    """10 m g, 45 deg and pi/2 = 1.570796 rad; the given limits replace the first two."""
    from pvtol_design.cli.track import plan_warnings

    found = plan_warnings(_fake_plan(ratio, gimbal, theta), **limits)
    kinds = [w.split()[1] if w.startswith("peak body") is False else "theta" for w in found]
    assert kinds == expected, found
    if "thrust" in expected:
        assert f"= {ratio:.3g} m g" in found[0] and f"peak thrust {2 * ratio:.3g} N" in found[0]


@pytest.mark.parametrize("job", [
    ["track", "--from", "0,1", "--to", "1,1", "--duration", "2", "--hold", "0"],
    ["compare", "--controllers", "1,lqr", "--t-final", "2"],
])
def test_compare_and_track_print_the_animation_they_wrote(capsys, tmp_path, job):
    path = tmp_path / "movie.gif"
    code, out, err = run(capsys, [*job, "--animate", str(path), "--max-frames", "3"])
    assert code == 0 and path.stat().st_size > 0
    assert f"wrote:\n  animation: {path}" in out
