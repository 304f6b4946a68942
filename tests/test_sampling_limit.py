"""The sampling-limit search (`analysis.sampling.search_limit`) and its callers (issue 17).

The search is checked with synthetic predicates whose answer is known in closed form
(a threshold, a threshold with a second converging band above it, nothing, everything),
including the exact number of calls: the grid, then bisection at geometric midpoints of
the bracket [g_k, g_(k+1)] until hi / lo <= 1 + resolution, which takes
ceil(log2(ln(g_(k+1) / g_k) / ln(1 + resolution))) halvings of the log width. The real
searches (`largest_sample_time`, `largest_delay`) are cross-checked by a plain loop of
`simulate` + `compare.converged` at the grid values and the ends of the bracket.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from pvtol_design.analysis import sampling
from pvtol_design.analysis.compare import converged
from pvtol_design.simulation.simulate import simulate

GRID = tuple(float(v) for v in np.geomspace(1e-3, 10.0, 21))  # the default grid's shape


class Counting:
    """A predicate that records where it was asked."""

    def __init__(self, rule):
        self.rule, self.calls = rule, []

    def __call__(self, value):
        self.calls.append(value)
        return self.rule(value)


def _halvings(lo, hi, resolution):
    return max(0, math.ceil(math.log2(math.log(hi / lo) / math.log1p(resolution))))


@pytest.mark.parametrize("threshold", [0.0123, 0.3, 0.31622776601683794 * 1.0001, 7.5])
@pytest.mark.parametrize("resolution", [0.01, 0.1])
def test_a_threshold_is_bracketed_with_the_predicted_number_of_runs(threshold, resolution):
    ok = Counting(lambda v: v <= threshold)
    value, bracket, runs, monotone = sampling.search_limit(ok, GRID, resolution)
    k = max(i for i, g in enumerate(GRID) if g <= threshold)
    lo, hi = bracket
    assert GRID[k] <= lo <= threshold < hi <= GRID[k + 1]
    assert hi / lo - 1 <= resolution * (1 + 1e-12) and value == lo
    assert monotone is True
    assert runs == len(ok.calls) == len(GRID) + _halvings(GRID[k], GRID[k + 1], resolution)
    assert sorted(ok.calls[: len(GRID)]) == list(GRID)  # the grid first, then only inside the bracket
    assert all(GRID[k] < c < GRID[k + 1] for c in ok.calls[len(GRID):])


def test_the_bisection_asks_at_geometric_midpoints_of_the_current_bracket():
    threshold = 0.0777
    ok = Counting(lambda v: v <= threshold)
    value, bracket, _, _ = sampling.search_limit(ok, GRID, 0.001)
    k = max(i for i, g in enumerate(GRID) if g <= threshold)
    lo, hi = GRID[k], GRID[k + 1]
    for asked in ok.calls[len(GRID):]:  # a plain bisection, replayed
        assert asked == pytest.approx(math.sqrt(lo * hi), rel=1e-15)
        lo, hi = (asked, hi) if asked <= threshold else (lo, asked)
    assert (value, bracket) == (lo, (lo, hi))


def test_a_threshold_on_a_grid_point_is_found_exactly():
    ok = Counting(lambda v: v <= GRID[5])
    value, bracket, runs, _ = sampling.search_limit(ok, GRID, 0.01)
    assert value == GRID[5] and bracket[0] == GRID[5] and bracket[1] / GRID[5] - 1 <= 0.01
    assert runs == len(GRID) + _halvings(GRID[5], GRID[6], 0.01)


def test_non_monotone_convergence_keeps_the_first_band_and_says_so():
    """Converges up to 0.3 and again on [2, 3]: the answer is the first band's end, not 3."""
    ok = Counting(lambda v: v <= 0.3 or 2.0 <= v <= 3.0)
    value, (lo, hi), runs, monotone = sampling.search_limit(ok, GRID, 0.01)
    assert lo <= 0.3 < hi and hi / lo - 1 <= 0.01 and value == lo
    assert monotone is False
    # converging again right at the grid point after the first failing one
    k = max(i for i, g in enumerate(GRID) if g <= 0.3)
    again = sampling.search_limit(lambda v: v <= 0.3 or v == GRID[k + 2], GRID, 0.01)
    assert again[0] == value and again[3] is False
    # a band above that fails on every grid point is invisible to the scan: then it is "monotone"
    narrow = sampling.search_limit(lambda v: v <= 0.3 or 2.01 <= v <= 2.02, GRID, 0.01)
    assert narrow[0] == value and narrow[3] is True


def test_nothing_converges():
    ok = Counting(lambda v: False)
    assert sampling.search_limit(ok, GRID, 0.01) == (None, None, len(GRID), True)
    assert len(ok.calls) == len(GRID)
    # the smallest fails but larger ones pass: no answer, and not monotone
    later = sampling.search_limit(lambda v: v >= 1.0, GRID, 0.01)
    assert later == (None, None, len(GRID), False)


def test_everything_converges():
    ok = Counting(lambda v: True)
    assert sampling.search_limit(ok, list(reversed(GRID)), 0.01) == (GRID[-1], None, len(GRID), True)
    assert len(ok.calls) == len(GRID)  # no bisection


@pytest.mark.parametrize("grid", [[], [0.1, 0.0], [0.1, -1.0], [0.1, math.nan], [0.1, math.inf]])
def test_a_bad_grid_is_a_value_error(grid):
    with pytest.raises(ValueError, match="grid must hold"):
        sampling.search_limit(lambda v: True, grid, 0.01)


def test_a_bad_resolution_is_a_value_error():
    with pytest.raises(ValueError, match="resolution"):
        sampling.largest_sample_time(1, resolution=0.0)
    with pytest.raises(ValueError, match="sample_time"):
        sampling.largest_delay(1, sample_time=-0.01)


# ---------------------------------------------------------------------------------------
# real searches against a plain loop


def _plain_ok(algorithm, t_final, tol, **sampling_options):
    reference = simulate(algorithm=algorithm, t_final=t_final) if algorithm == 2 else None
    return converged(simulate(algorithm=algorithm, t_final=t_final, **sampling_options), reference, tol=tol)


@pytest.mark.parametrize(("algorithm", "tol", "t_final"), [(1, 1e-3, 20.0), (1, 3e-2, 20.0), (3, 1e-3, None),
                                                        (2, 1e-3, None)])
def test_largest_sample_time_against_a_plain_loop(algorithm, tol, t_final):
    """t_final None: the paper's scenario (1000 s for Algorithm 2, 1500 s for Algorithm 3)."""
    grid, resolution = (0.02, 0.05, 0.1, 0.2, 0.4, 0.8, 1.6), 0.02
    limit = sampling.largest_sample_time(algorithm, t_final=t_final, grid=grid, resolution=resolution, tol=tol)
    assert limit.quantity == "sample_time" and limit.sample_time is None and limit.algorithm == algorithm
    flags = [_plain_ok(algorithm, t_final, tol, sample_time=ts) for ts in grid]
    if all(flags):
        assert (limit.value, limit.bracket) == (grid[-1], None)
        return
    k = flags.index(False) - 1
    assert k >= 0, flags  # the scenario converges at 20 ms for every controller here
    lo, hi = limit.bracket
    assert grid[k] <= lo < hi <= grid[k + 1] and hi / lo - 1 <= resolution and limit.value == lo
    assert _plain_ok(algorithm, t_final, tol, sample_time=lo) and not _plain_ok(algorithm, t_final, tol, sample_time=hi)
    assert limit.monotone == (not any(flags[k + 2:]))
    assert limit.runs == len(grid) + _halvings(grid[k], grid[k + 1], resolution)
    assert limit.to_dict() == {"algorithm": algorithm, "quantity": "sample_time", "value": lo, "bracket": [lo, hi],
                               "sample_time": None, "runs": limit.runs, "monotone": limit.monotone}


def test_largest_delay_against_a_plain_loop_and_the_linear_delay_margin():
    grid, t_final, ts = (0.01, 0.03, 0.1, 0.3, 1.0), 20.0, 0.01
    limit = sampling.largest_delay(1, sample_time=ts, t_final=t_final, grid=grid, resolution=0.02)
    assert limit.quantity == "delay" and limit.sample_time == ts
    flags = [_plain_ok(1, t_final, 1e-3, sample_time=ts, delay=d) for d in grid]
    k = flags.index(False) - 1
    lo, hi = limit.bracket
    assert grid[k] <= lo < hi <= grid[k + 1]
    assert _plain_ok(1, t_final, 1e-3, sample_time=ts, delay=lo)
    assert not _plain_ok(1, t_final, 1e-3, sample_time=ts, delay=hi)
    # the linear prediction: the smaller loop-at-a-time input delay margin; Algorithm 1's
    # L_tau = ((s + 1)^4 - s^4) / s^4 for the paper's poles and L_f = (2 s + 1) / s^2
    w = np.logspace(-2, 2, 400_001)
    s = 1j * w
    margins = []
    for response in (((s + 1) ** 4 - s**4) / s**4, (2 * s + 1) / s**2):
        crossing = np.flatnonzero(np.diff(np.sign(np.abs(response) - 1)) != 0)
        margins += [(np.angle(response[i]) % (2 * np.pi) - np.pi) % (2 * np.pi) / w[i] for i in crossing]
    # grid crossings: 1e-5 relative in w, so ~1e-5 relative in the margin
    assert sampling.delay_margin(1) == pytest.approx(min(margins), rel=1e-4)
    assert sampling.delay_margin(2) is None  # Algorithm 2's hover is unstable: no margin
