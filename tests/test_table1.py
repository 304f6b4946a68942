"""Table 1 of the paper (Lozano et al. 2024) next to our measurements."""

from __future__ import annotations

import itertools
import json
import math
from types import SimpleNamespace

import numpy as np
import pytest
from scipy.optimize import brentq

from pvtol_design.analysis.metrics import step_metrics
from pvtol_design.analysis.table1 import Table1Result, table1, table1_from_responses
from pvtol_design.simulation.scenarios import paper_scenario
from pvtol_design.simulation.simulate import simulate

# Table 1 of the paper, typed in again here (not read from the module under test), with the
# Alg 2/3 row labels shifted back by one (see the table1 module docstring).
PAPER = {
    1: {"rise_time": (1.16, 3.52, 1.26), "settling_time": (10.26, 7.58, 10.79),
        "steady_state_error": (1.8e-6, 0.0, 1.17e-5)},
    2: {"rise_time": (24.09, 3.87, 0.061), "settling_time": (384.66, 10.93, 78.69),
        "steady_state_error": (0.75, 0.0, -2.55e-2)},
    3: {"rise_time": (24.086, 3.87, 0.05), "settling_time": (690.73, 9.06, 77.25),
        "steady_state_error": (9.57e-8, 0.0, -9.49e-6)},
}
SIGNALS = ("x", "y", "theta")


@pytest.fixture(scope="module")
def responses():
    """Each paper scenario simulated once for this file (secs 2.1.1, 2.2.1, 2.3.1)."""
    return {k: simulate(algorithm=k) for k in (1, 2, 3)}


@pytest.fixture(scope="module")
def result(responses):
    return table1(responses=responses)


def test_table_has_all_27_rows_in_order(result):
    keys = [(r.algorithm, r.signal, r.metric) for r in result.rows]
    expected = [
        (a, s, m)
        for a in (1, 2, 3)
        for m in ("rise_time", "settling_time", "steady_state_error")
        for s in SIGNALS
    ]
    assert keys == expected
    assert len(set(keys)) == 27


def test_paper_values_are_table_1_of_the_paper(result):
    """The reference column is the paper's Table 1, whatever we measure."""
    for algorithm, metric, (k, signal) in itertools.product(
        (1, 2, 3), ("rise_time", "settling_time", "steady_state_error"), enumerate(SIGNALS)
    ):
        assert result.row(algorithm, signal, metric).paper == PAPER[algorithm][metric][k]


def test_y_rise_time_of_algorithm_1_matches_table_1_from_zero(result, responses):
    """Table 1, Algorithm 1, y: 3.52 s follows from 10-90 % of y_d measured from 0."""
    row = result.row(1, "y", "rise_time")
    assert row.ours == pytest.approx(3.52, rel=0.02)
    assert row.agrees
    # independently, eq 18 from y(0) = 0.1, ydot(0) = 0.2 (sec 2.1.1):
    # y = 1 - (0.9 + 0.7 t) exp(-t); 10 % = 0.1 is y(0), 90 % = 0.9 at the root below
    t90 = brentq(lambda t: (0.9 + 0.7 * t) * math.exp(-t) - 0.1, 0.0, 10.0)
    assert row.ours == pytest.approx(t90, abs=1e-3)


def test_y_rise_time_from_the_initial_value_would_not_match_table_1(responses):
    """The convention matters: measured from y(0) = 0.1 the rise time misses 3.52 s by > 2 %."""
    resp = responses[1]
    y = resp.outputs[list(resp.output_labels).index("y")]
    from_y0 = step_metrics(resp.time, y, y_initial=y[0], y_final=1.0).rise_time
    assert abs(from_y0 - 3.52) > 0.02 * 3.52


def test_algorithm_1_steady_state_errors_are_below_1e_6_unlike_table_1(result):
    """Table 1 reports 1.8e-6 (x) and 1.17e-5 (theta) for Algorithm 1; ours are <= 1e-6."""
    for signal in ("x", "theta"):
        row = result.row(1, signal, "steady_state_error")
        assert abs(row.ours) <= 1e-6
        assert not row.agrees
        assert "solver" in row.note
    assert result.row(1, "x", "steady_state_error").paper == 1.8e-6
    assert result.row(1, "theta", "steady_state_error").paper == 1.17e-5
    assert abs(result.row(1, "y", "steady_state_error").ours) <= 1e-6


def test_algorithm_2_x_and_theta_do_not_settle(result):
    """Sec 2.2.1: x oscillates around zero, so our settling time is undefined and says why."""
    for signal in ("x", "theta"):
        row = result.row(2, signal, "settling_time")
        assert row.ours is None
        assert "oscillat" in row.note and "2.2.1" in row.note


def test_every_row_has_a_definition_and_a_note(result):
    for row in result.rows:
        assert row.definition and row.note
        if not row.agrees:
            assert "differs" in row.note or "undefined" in row.note


def test_json_round_trips(result):
    text = json.dumps(result.to_dict(), allow_nan=False)
    back = Table1Result.from_dict(json.loads(text))
    assert back == result
    assert back.to_rows() == result.to_rows()
    assert len(result.to_rows()) == 27


def test_from_dict_rejects_other_data():
    with pytest.raises(ValueError, match="not a Table1Result"):
        Table1Result.from_dict({"rows": []})


def test_format_is_a_fixed_width_table(result):
    text = result.format()
    assert "ours" in text and "paper" in text and "note" in text
    assert "garbled" in text
    assert len([ln for ln in text.splitlines() if ln[:4].strip() in {"1", "2", "3"}]) == 27
    assert all(len(ln) <= 120 for ln in text.splitlines()[3:])


def test_full_runs_are_comparable(result):
    assert result.comparable and not result.fast
    assert [(r.algorithm, r.status) for r in result.runs] == [(1, "ok"), (2, "ok"), (3, "ok")]
    # final times of secs 2.1.1, 2.2.1, 2.3.1 as we chose them (30 s, 1000 s, 1500 s)
    assert [r.t_end for r in result.runs] == pytest.approx([30.0, 1000.0, 1500.0])


def test_stopped_run_is_not_comparable(responses):
    """A run that ended early (here: a diverged copy) makes the table not comparable."""
    good = responses[1]
    n = good.time.size // 2
    stopped = SimpleNamespace(
        time=good.time[:n], outputs=good.outputs[:, :n], output_labels=good.output_labels,
        status="diverged", t_end=float(good.time[n - 1]), scenario=paper_scenario(1),
    )
    res = table1_from_responses({1: stopped, 2: responses[2], 3: responses[3]})
    assert not res.comparable
    assert "NOT COMPARABLE" in res.format()


def test_table1_requires_three_algorithms(responses):
    with pytest.raises(ValueError, match="missing"):
        table1_from_responses({1: responses[1]})


def test_fast_mode_is_marked_not_comparable():
    res = table1(fast=True)
    assert res.fast and not res.comparable
    assert len(res.rows) == 27
    # only the shortened runs (Algorithms 2 and 3) are marked; Algorithm 1 runs its full 30 s
    assert all(row.note.startswith("[fast mode") == (row.algorithm != 1) for row in res.rows)
    assert max(run.t_end for run in res.runs) < 1000.0
    assert np.isfinite(res.row(1, "y", "rise_time").ours)
