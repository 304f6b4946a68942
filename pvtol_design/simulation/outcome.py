"""The outcome of one integration: status, end time and message (no python-control here).

Shared by `pvtol_design.simulation.simulate` (every back end) and the control-free runs of
`pvtol_design.simulation.light`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pvtol_design.model.blocks import SINGULAR_MARGIN
from pvtol_design.model.params import check_positive


@dataclass(frozen=True)
class Trajectory:
    """What a back end returns."""

    t: np.ndarray  # (N,)
    states: np.ndarray  # (n, N), the loop's states
    outputs: np.ndarray  # (len(STATES) + 2, N): the states and f, tau
    status: str
    t_end: float
    message: str | None



def classify(t_final: float, state_bound: float, algorithm, t, states, outputs, hits, success, message, *,
             theta_bound: float = math.pi) -> Trajectory:
    """Status, end time and message of a finished integration.

    `hits` maps "diverged", "singular" and "tumbled" (|theta| beyond `theta_bound`) to the
    (t, x) where that stop condition first held, or None (a missing key: None). A run that
    reached t_final with no hit is "ok"; otherwise the earliest hit names the status (a
    tumble is status "diverged", its message says it tumbled); a solver that gave up with no
    hit is "failed".
    """
    fired = sorted((hit[0], kind) for kind, hit in hits.items() if hit is not None)
    if not fired:
        if success and t.size and t[-1] >= t_final * (1 - 1e-12):
            return Trajectory(t, states, outputs, "ok", t_final, None)
        t_end = float(t[-1]) if t.size else 0.0
        return Trajectory(
            t, states, outputs, "failed", t_end,
            f"the ODE solver stopped at t = {t_end:.6g} s: {message}",
        )
    t_end, kind = fired[0]
    status = "diverged" if kind == "tumbled" else kind
    if kind == "singular":
        reason = (
            f"|theta| reached pi/2 (within {SINGULAR_MARGIN:g} rad) at t = {t_end:.6g} s: the Algorithm {algorithm} "
            "controller divides by cos(theta) = 0"
        )
    elif kind == "tumbled":
        reason = f"tumbled at t = {t_end:.6g} s: |theta| exceeded {theta_bound_text(theta_bound)}"
    else:
        reason = (
            f"diverged at t = {t_end:.6g} s: a state left |state| <= {state_bound:g} "
            "or became non-finite"
        )
    return Trajectory(t, states, outputs, status, t_end, reason)


def theta_bound_text(theta_bound: float) -> str:
    """``"pi rad (3.14159)"`` for pi, else e.g. ``"2 rad"``: the bound of a tumble message."""
    return f"pi rad ({math.pi:.6g})" if theta_bound == math.pi else f"{theta_bound:g} rad"


def check_theta_bound(theta_bound) -> float:
    """`theta_bound` as a float: a number > 0 [rad], math.inf for no bound; ValueError otherwise."""
    if isinstance(theta_bound, bool) or not isinstance(theta_bound, (int, float, np.integer, np.floating)):
        raise ValueError(f"theta_bound must be a number > 0 [rad] (math.inf: no bound), got {theta_bound!r}")
    value = float(theta_bound)
    if not value > 0:  # NaN too
        raise ValueError(f"theta_bound must be > 0 [rad] (math.inf: no bound), got {value:g}")
    return value


def time_grid(t_final: float, dt: float) -> np.ndarray:
    """Sample times 0, dt, 2 dt, ... ending exactly at t_final (the last step may be shorter)."""
    n = int(math.floor(t_final / dt + 1e-9))
    times = np.arange(n + 1) * dt
    if t_final - times[-1] > 1e-9 * max(1.0, t_final):
        times = np.append(times, t_final)
    else:
        times[-1] = t_final
    return times


#: Longest delay a sampled-data run takes, in sample periods (commands in flight at once).
MAX_DELAY_PERIODS = 1000


def check_sampling(sample_time, delay) -> tuple[float | None, float]:
    """(sample_time, delay) checked: Ts > 0 finite, 0 <= delay <= MAX_DELAY_PERIODS Ts."""
    if sample_time is not None:
        sample_time = check_positive("sample_time", sample_time)
    if isinstance(delay, bool) or not isinstance(delay, (int, float)) or not math.isfinite(delay) or delay < 0:
        raise ValueError(f"delay must be a finite number >= 0 [s], got {delay!r}")
    if sample_time is not None and delay > MAX_DELAY_PERIODS * sample_time:
        raise ValueError(f"delay {delay:g} s is more than {MAX_DELAY_PERIODS} sample periods ({sample_time:g} s)")
    return sample_time, float(delay)
