"""How slow and how late may the flight computer be: sampling and delay limits (issue 11 item 3).

`largest_sample_time` and `largest_delay` bisect, on a paper scenario, the longest
sample period (zero-order hold, no delay) and the longest computation delay (at a given
period) at which the controller still converges, by the criterion of
`pvtol_design.analysis.compare.converged` (Algorithm 2: it keeps the continuous loop's limit
cycle within 10 %). Next to them, `delay_margin` is the linear prediction of
`pvtol_design.analysis.margins`: the smallest loop-at-a-time delay margin at the plant
inputs. They differ because the scenario is not a small perturbation (saturations act,
theta leaves the linear range) and because a zero-order hold is not a pure delay (it
behaves like a delay of about Ts/2 plus a gain loss near Nyquist).

Convergence need not be monotone in Ts or d: the search scans a geometric grid first and
bisects the bracket above the largest converging grid point below which everything
converges (the same rule as `compare.smallest_gimbal_limit`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from pvtol_design.model.params import PVTOLParams, check_positive

#: Default grids [s] (geometric, 1 ms to 10 s).
DEFAULT_GRID: tuple[float, ...] = tuple(float(v) for v in np.geomspace(1e-3, 10.0, 21))


@dataclass(frozen=True)
class SamplingLimit:
    """A `largest_sample_time` / `largest_delay` result.

    Attributes
    ----------
    algorithm : int or str
    quantity : str
        ``"sample_time"`` or ``"delay"``.
    value : float or None
        The largest converging value [s] (lower end of the final bracket); None if even the
        smallest grid value fails.
    bracket : (float, float) or None
        Converges at the lower end, not at the upper.
    sample_time : float or None
        The period of a delay search.
    runs : int
        Simulations made.
    monotone : bool
        Whether no grid value above the answer converged again.
    """

    algorithm: int | str
    quantity: str
    value: float | None
    bracket: tuple[float, float] | None
    sample_time: float | None
    runs: int
    monotone: bool

    def to_dict(self) -> dict:
        return {"algorithm": self.algorithm, "quantity": self.quantity, "value": self.value,
                "bracket": list(self.bracket) if self.bracket else None, "sample_time": self.sample_time,
                "runs": self.runs, "monotone": self.monotone}


def search_limit(ok: Callable[[float], bool], grid: Sequence[float],
                 resolution: float) -> tuple[float | None, tuple | None, int, bool]:
    """The largest value of `grid` below which `ok` holds everywhere, refined by bisection.

    Parameters
    ----------
    ok : callable
        ok(value) -> bool: whether the run at `value` converges.
    grid : sequence of float
        Positive values scanned first (any order; sorted here).
    resolution : float
        Relative width hi / lo - 1 at which the bisection (at geometric midpoints) stops.

    Returns
    -------
    (value, bracket, runs, monotone)
        `value` is the lower end of the final bracket (lo, hi), `ok` true at lo and false at
        hi; every grid value up to lo passes. All grid values pass: (grid max, None, ...);
        the smallest fails: (None, None, ...). `runs` counts the calls of `ok`;
        `monotone` is False when a grid value above the first failing one passes again.
    """
    grid = sorted(float(v) for v in grid)
    if not grid or not all(math.isfinite(v) and v > 0 for v in grid):
        raise ValueError("the grid must hold at least one positive finite value")
    flags = [bool(ok(v)) for v in grid]
    runs = len(grid)
    if not flags[0]:
        return None, None, runs, not any(flags[1:])
    k = 0
    while k + 1 < len(grid) and flags[k + 1]:
        k += 1
    if k + 1 == len(grid):
        return grid[-1], None, runs, True
    lo, hi = grid[k], grid[k + 1]
    monotone = not any(flags[k + 2:])
    while hi - lo > resolution * lo:
        mid = math.sqrt(lo * hi)
        runs += 1
        if ok(mid):
            lo = mid
        else:
            hi = mid
    return lo, (lo, hi), runs, monotone


_search = search_limit  # the name tests/test_sampled.py imports


def _judge(algorithm, params, t_final, tol):
    from pvtol_design.analysis.compare import converged
    from pvtol_design.simulation.simulate import simulate

    reference = simulate(algorithm=algorithm, params=params, t_final=t_final) if algorithm == 2 else None

    def ok(**sampling) -> bool:
        run = simulate(algorithm=algorithm, params=params, t_final=t_final, **sampling)
        return converged(run, reference, tol=tol)

    return ok


def largest_sample_time(
    algorithm, *, params: PVTOLParams = PVTOLParams(), t_final: float | None = None,
    grid: Sequence[float] = DEFAULT_GRID, resolution: float = 0.01, tol: float = 1e-3,
) -> SamplingLimit:
    """The longest zero-order-hold period [s] at which the paper scenario still converges.

    `resolution` is the relative width of the final bracket; `t_final` shortens the run.

    Examples
    --------
    >>> from pvtol_design import largest_sample_time
    >>> limit = largest_sample_time(1, grid=(0.05, 0.2, 0.4, 0.8), resolution=0.2)
    >>> limit.quantity, limit.bracket[0] < 0.494 < limit.bracket[1]      # the user guide's 0.494 s
    ('sample_time', True)
    """
    check_positive("resolution", resolution)
    ok = _judge(algorithm, params, t_final, tol)
    value, bracket, runs, monotone = search_limit(lambda ts: ok(sample_time=ts), grid, resolution)
    return SamplingLimit(algorithm, "sample_time", value, bracket, None, runs, monotone)


def largest_delay(
    algorithm, *, sample_time: float = 0.01, params: PVTOLParams = PVTOLParams(),
    t_final: float | None = None, grid: Sequence[float] = DEFAULT_GRID, resolution: float = 0.01,
    tol: float = 1e-3,
) -> SamplingLimit:
    """The longest computation delay [s] at period `sample_time` at which the scenario converges.

    Examples
    --------
    >>> from pvtol_design import largest_delay
    >>> limit = largest_delay(1, grid=(0.05, 0.2, 0.4), resolution=0.2)
    >>> limit.quantity, limit.sample_time, limit.bracket[0] < 0.272 < limit.bracket[1]
    ('delay', 0.01, True)
    """
    check_positive("resolution", resolution)
    ts = check_positive("sample_time", sample_time)
    ok = _judge(algorithm, params, t_final, tol)
    value, bracket, runs, monotone = search_limit(lambda d: ok(sample_time=ts, delay=d), grid, resolution)
    return SamplingLimit(algorithm, "delay", value, bracket, ts, runs, monotone)


def delay_margin(algorithm, *, params: PVTOLParams = PVTOLParams()) -> float | None:
    """The linear prediction: the smallest delay margin [s] of the loops broken at f and tau
    (`margins.hover_margins`); None when the hover loop is unstable (Algorithm 2).

    Examples
    --------
    >>> from pvtol_design import delay_margin
    >>> round(delay_margin(1), 3)          # the smaller of the delay margins at f and tau (0.647 s, 0.297 s)
    0.297
    >>> delay_margin(2) is None            # Algorithm 2's loop is unstable about hover
    True
    """
    from pvtol_design.analysis import margins
    from pvtol_design.controllers.algorithms import make_controller

    result = margins.hover_margins(make_controller(algorithm, params=params), params=params)
    if not result.stable:
        return None
    values = [ch.delay for ch in result.inputs if math.isfinite(ch.delay)]
    return min(values) if values else None
