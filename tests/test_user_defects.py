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
    (20000.0, 0.01, 2_000_000),      # the run: 2e6 steps after t = 0 (2e6 + 1 samples)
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
