"""Table 1 of the paper next to ours: rise time, settling time, steady-state error.

`table1` simulates the paper's three scenarios (sections 2.1.1, 2.2.1, 2.3.1) and lays out,
for each algorithm (1, 2, 3), signal (x, y, theta) and metric (rise time, settling time,
steady-state error), our value and the paper's side by side, with our definition and a note
saying whether they agree and, where they do not, why.

The paper's values (`PAPER_TABLE1`) are typed in from Table 1 of Lozano et al. (2024); they
are the reference, not output of this code. The table as printed is garbled: in the
Algorithm 2 and Algorithm 3 blocks the row labels are shifted down by one (the first
unlabelled row holds the rise times, the row labelled "Rise time" the settling times, the row
labelled "Settling Time" the steady-state errors, and a "Steady state error" label is left
over on a row of column headers or an empty row); the Algorithm 3 header also lacks its
theta column. We read the numbers in that shifted order.

Our definitions (see `pvtol_design.analysis.metrics`, "Definitions"):

- y (a step to the set-point y_d): rise time 10-90 % of y_d measured from 0 (MATLAB
  ``stepinfo`` convention; this reproduces the paper's 3.52 s for Algorithm 1), settling time
  into a band of 2 % of y_d, steady-state error y_d - y(t_end).
- x and theta (regulated to 0): the paper gives no definition of a "rise time" for a signal
  that starts away from 0 and is driven to 0. Our interpretation: the **decay time**, the
  first time, at or after the peak deviation, at which |e| falls to 10 % of its peak
  deviation. Settling time: |e| stays within 2 % of the peak deviation afterwards.
  Steady-state error: 0 - e(t_end).

We do not tune the definitions to hit the paper's numbers: most of its entries follow no
standard definition we could identify, and the notes say so.
"""

from __future__ import annotations

import math
import textwrap
from dataclasses import asdict, dataclass, field
from typing import Any, Mapping

import numpy as np

from pvtol_design.analysis.metrics import regulation_metrics, response_signal, step_metrics

__all__ = [
    "PAPER_TABLE1",
    "METRICS",
    "SIGNALS",
    "Table1Row",
    "Table1Run",
    "Table1Result",
    "shortened_t_final",
    "table1",
    "table1_from_responses",
]

#: Algorithms, signals and metrics of Table 1, in the paper's order.
ALGORITHMS: tuple[int, ...] = (1, 2, 3)
SIGNALS: tuple[str, ...] = ("x", "y", "theta")
METRICS: tuple[str, ...] = ("rise_time", "settling_time", "steady_state_error")

_METRIC_TITLES = {
    "rise_time": "rise time [s]",
    "settling_time": "settling time [s]",
    "steady_state_error": "steady-state error",
}

#: Table 1 of the paper, typed in: {(algorithm, signal, metric): value}. The Algorithm 2 and
#: 3 blocks are read with their row labels shifted back by one (see the module docstring).
PAPER_TABLE1: dict[tuple[int, str, str], float] = {
    (1, "x", "rise_time"): 1.16,
    (1, "y", "rise_time"): 3.52,
    (1, "theta", "rise_time"): 1.26,
    (1, "x", "settling_time"): 10.26,
    (1, "y", "settling_time"): 7.58,
    (1, "theta", "settling_time"): 10.79,
    (1, "x", "steady_state_error"): 1.8e-6,
    (1, "y", "steady_state_error"): 0.0,
    (1, "theta", "steady_state_error"): 1.17e-5,
    (2, "x", "rise_time"): 24.09,
    (2, "y", "rise_time"): 3.87,
    (2, "theta", "rise_time"): 0.061,
    (2, "x", "settling_time"): 384.66,
    (2, "y", "settling_time"): 10.93,
    (2, "theta", "settling_time"): 78.69,
    (2, "x", "steady_state_error"): 0.75,
    (2, "y", "steady_state_error"): 0.0,
    (2, "theta", "steady_state_error"): -2.55e-2,
    (3, "x", "rise_time"): 24.086,
    (3, "y", "rise_time"): 3.87,
    (3, "theta", "rise_time"): 0.05,
    (3, "x", "settling_time"): 690.73,
    (3, "y", "settling_time"): 9.06,
    (3, "theta", "settling_time"): 77.25,
    (3, "x", "steady_state_error"): 9.57e-8,
    (3, "y", "steady_state_error"): 0.0,
    (3, "theta", "steady_state_error"): -9.49e-6,
}

#: Our definition of each (signal kind, metric), as printed in the table.
DEFINITIONS: dict[tuple[str, str], str] = {
    ("step", "rise_time"): "10-90 % of y_d, measured from 0",
    ("step", "settling_time"): "|y - y_d| <= 2 % of y_d from then on",
    ("step", "steady_state_error"): "y_d - y(t_end)",
    ("regulation", "rise_time"): "decay time: |e| first <= 10 % of its peak, after the peak",
    ("regulation", "settling_time"): "|e| <= 2 % of its peak deviation from then on",
    ("regulation", "steady_state_error"): "0 - e(t_end)",
}

#: Relative difference up to which two times are said to agree.
TIME_TOLERANCE = 0.02
#: Absolute difference up to which two steady-state errors are said to agree (the issue's
#: accuracy target for the steady state, 1e-6).
ERROR_TOLERANCE = 1e-6
#: Final time used for Algorithms 2 and 3 by ``table1(fast=True)`` [s].
FAST_T_FINAL = 120.0


def _kind(signal: str) -> str:
    return "step" if signal == "y" else "regulation"


@dataclass(frozen=True)
class Table1Row:
    """One cell pair of Table 1: our value and the paper's.

    Attributes
    ----------
    algorithm : int
        1, 2 or 3.
    signal : str
        ``"x"``, ``"y"`` or ``"theta"``.
    metric : str
        ``"rise_time"``, ``"settling_time"`` or ``"steady_state_error"``.
    ours : float or None
        Our value; None where it is undefined (e.g. a signal that never settles).
    paper : float
        The paper's value (`PAPER_TABLE1`).
    agrees : bool
        Whether the two agree (times within `TIME_TOLERANCE` relative, steady-state errors
        within `ERROR_TOLERANCE` absolute).
    definition : str
        Our definition of the metric.
    note : str
        Agreement, or the difference and its explanation.
    """

    algorithm: int
    signal: str
    metric: str
    ours: float | None
    paper: float
    agrees: bool
    definition: str
    note: str


@dataclass(frozen=True)
class Table1Run:
    """The simulation behind one algorithm's block of the table.

    Attributes
    ----------
    algorithm : int
        1, 2 or 3.
    scenario : str
        Scenario name.
    t_final : float
        Final time simulated [s].
    paper_t_final : float
        The paper's final time for the scenario [s].
    status : str
        ``"ok"``, ``"diverged"`` or ``"singular"`` (from the simulation).
    t_end : float
        Time the run reached [s].
    samples : int
        Number of time samples the metrics were computed on.
    """

    algorithm: int
    scenario: str
    t_final: float
    paper_t_final: float
    status: str
    t_end: float
    samples: int


@dataclass(frozen=True)
class Table1Result:
    """Table 1, ours next to the paper's, with the runs it was measured on.

    Attributes
    ----------
    rows : tuple of Table1Row
        27 rows: algorithm x signal x metric, in the paper's order.
    runs : tuple of Table1Run
        The three simulations.
    fast : bool
        Made with shortened simulations (``table1(fast=True)``).
    comparable : bool
        Whether the values are comparable with the paper's: every run covered the paper's
        duration and ended "ok". False for fast mode.
    """

    rows: tuple[Table1Row, ...]
    runs: tuple[Table1Run, ...]
    fast: bool
    comparable: bool
    garbling_note: str = field(
        default=(
            "Table 1 as printed is garbled: in the Algorithm 2 and 3 blocks the row labels "
            "are shifted by one (first unlabelled row = rise time, 'Rise time' row = settling "
            "time, 'Settling Time' row = steady-state error); read in that order here."
        )
    )

    def row(self, algorithm: int, signal: str, metric: str) -> Table1Row:
        """The row for (algorithm, signal, metric); KeyError if there is none."""
        for r in self.rows:
            if (r.algorithm, r.signal, r.metric) == (algorithm, signal, metric):
                return r
        raise KeyError((algorithm, signal, metric))

    def to_rows(self) -> list[dict[str, Any]]:
        """The rows as plain dicts (keys: the `Table1Row` fields)."""
        return [asdict(r) for r in self.rows]

    def to_dict(self) -> dict[str, Any]:
        """The whole result as JSON-friendly nested dicts (`from_dict` reads it back)."""
        return {
            "fast": self.fast,
            "comparable": self.comparable,
            "garbling_note": self.garbling_note,
            "runs": [asdict(run) for run in self.runs],
            "rows": self.to_rows(),
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "Table1Result":
        """Rebuild a result from `to_dict` output (e.g. after a JSON round trip)."""
        try:
            rows = tuple(Table1Row(**r) for r in data["rows"])
            runs = tuple(Table1Run(**r) for r in data["runs"])
            return cls(
                rows=rows,
                runs=runs,
                fast=bool(data["fast"]),
                comparable=bool(data["comparable"]),
                garbling_note=str(data["garbling_note"]),
            )
        except (KeyError, TypeError) as exc:
            raise ValueError(f"not a Table1Result dict: {exc}") from None

    def format(self, *, width: int = 120) -> str:
        """A fixed-width text table: algorithm, signal, metric, ours | paper | note."""
        head = f"{'alg':<4}{'signal':<7}{'metric':<20}{'ours':>12}{'paper':>12}  note"
        indent = len(head) - len("note")
        note_width = max(30, width - indent)
        lines = [
            "Table 1 of Lozano et al. (2024): our values next to the paper's",
            _status_line(self),
            "",
            head,
            "-" * min(width, indent + note_width),
        ]
        for r in self.rows:
            left = (
                f"{r.algorithm:<4}{r.signal:<7}{_METRIC_TITLES[r.metric]:<20}"
                f"{_fmt(r.ours):>12}{_fmt(r.paper):>12}  "
            )
            wrapped = textwrap.wrap(r.note, note_width) or [""]
            lines.append(left + wrapped[0])
            lines.extend(" " * indent + more for more in wrapped[1:])
        lines += ["", "Definitions (ours):"]
        for (kind, metric), text in DEFINITIONS.items():
            who = "y" if kind == "step" else "x, theta"
            lines.append(f"  {who:<9}{_METRIC_TITLES[metric]:<20}{text}")
        lines += ["", *textwrap.wrap(self.garbling_note, width)]
        return "\n".join(lines)


def _status_line(result: Table1Result) -> str:
    runs = ", ".join(
        f"alg {r.algorithm}: {r.t_end:g} of {r.paper_t_final:g} s, {r.status}" for r in result.runs
    )
    if result.comparable:
        return f"Simulated the paper's scenarios ({runs})."
    why = "fast mode, shortened runs" if result.fast else "a run did not cover the paper's duration"
    return f"NOT COMPARABLE with the paper ({why}: {runs})."


def _fmt(value: float | None) -> str:
    if value is None:
        return "-"
    if value == 0:
        return "0"
    if 1e-3 <= abs(value) < 1e4:
        return f"{value:.4g}"
    return f"{value:.3e}"


# ----------------------------------------------------------------------------- measuring


@dataclass(frozen=True)
class _Measured:
    """Our metrics of one run, plus what the notes need."""

    t: np.ndarray
    signals: dict[str, np.ndarray]
    y_d: float
    values: dict[tuple[str, str], float | None]
    peak_time: dict[str, float]
    peak: dict[str, float]
    y_rise_from_start: float


def _finite_or_none(value: float) -> float | None:
    value = float(value)
    return value if math.isfinite(value) else None


def _measure(response: Any, y_d: float) -> _Measured:
    t = np.asarray(response.time, dtype=float)
    signals = {name: response_signal(response, name) for name in SIGNALS}
    values: dict[tuple[str, str], float | None] = {}
    peak_time, peak = {}, {}
    step = step_metrics(t, signals["y"], y_final=y_d)
    values["y", "rise_time"] = _finite_or_none(step.rise_time)
    values["y", "settling_time"] = _finite_or_none(step.settling_time)
    values["y", "steady_state_error"] = step.steady_state_error
    for name in ("x", "theta"):
        reg = regulation_metrics(t, signals[name])
        values[name, "rise_time"] = _finite_or_none(reg.decay_time)
        values[name, "settling_time"] = _finite_or_none(reg.settling_time)
        values[name, "steady_state_error"] = reg.steady_state_error
        peak_time[name], peak[name] = reg.peak_time, reg.peak_deviation
    from_start = step_metrics(t, signals["y"], y_initial=float(signals["y"][0]), y_final=y_d)
    return _Measured(t, signals, y_d, values, peak_time, peak, from_start.rise_time)


def _agrees(metric: str, ours: float | None, paper: float) -> bool:
    if ours is None:
        return False
    if metric == "steady_state_error":
        return abs(ours - paper) <= ERROR_TOLERANCE
    return abs(ours - paper) <= TIME_TOLERANCE * abs(paper)


def _band_after(m: _Measured, signal: str, t_from: float) -> float | None:
    """max |deviation| from t_from on, as a fraction of the metric's reference size."""
    if t_from > m.t[-1]:
        return None
    if signal == "y":
        dev, scale = m.signals["y"] - m.y_d, abs(m.y_d)
    else:
        dev, scale = m.signals[signal], m.peak[signal]
    after = np.abs(dev[m.t >= t_from])
    at = abs(float(np.interp(t_from, m.t, dev)))
    worst = max(at, float(after.max()) if after.size else 0.0)
    return worst / scale if scale > 0 else None


def _oscillation_amplitude(m: _Measured, signal: str) -> float:
    """Half the peak-to-peak range of a signal over the second half of the run."""
    tail = m.signals[signal][m.t >= 0.5 * m.t[-1]]
    return 0.5 * float(tail.max() - tail.min())


def _note(algorithm: int, signal: str, metric: str, m: _Measured, ours: float | None,
          paper: float, agrees: bool) -> str:
    """Agreement, or the difference and its explanation, for one row."""
    parts: list[str] = []
    if agrees:
        if metric == "steady_state_error":
            parts.append(f"agrees (within {ERROR_TOLERANCE:g}).")
        else:
            parts.append(f"agrees ({100 * abs(ours - paper) / abs(paper):.1f} % apart).")
    elif ours is not None and metric != "steady_state_error" and paper != 0:
        rel = (ours - paper) / abs(paper)
        if abs(rel) < 1.0:
            side = "above" if rel > 0 else "below"
            parts.append(f"differs: ours is {100 * abs(rel):.0f} % {side} the paper's.")
        else:
            parts.append(f"differs: ours is {ours / paper:.3g} times the paper's.")
    elif ours is not None:
        parts.append(f"differs by {ours - paper:+.2e}.")
    else:
        parts.append("ours is undefined.")

    if signal == "y":
        parts.append(_y_note(algorithm, metric, m, ours, paper, agrees))
    else:
        parts.append(_regulated_note(algorithm, signal, metric, m, ours, paper, agrees))
    return " ".join(p for p in parts if p)


def _y_note(algorithm: int, metric: str, m: _Measured, ours, paper, agrees) -> str:
    if metric == "rise_time":
        if agrees:
            return (
                f"The paper's value follows the 10-90 % convention measured from 0 "
                f"(y(0) = {m.signals['y'][0]:g} is already the 10 % level, so this is the "
                "time to reach 90 % of y_d)."
            )
        return (
            "The paper's value follows no convention we identified: measured from y(0) "
            f"instead of 0 our 10-90 % rise time is {m.y_rise_from_start:.3g} s. The y loop "
            "is eq 33 (eq 18 plus the small term tau sin theta), and the paper gives the same "
            "3.87 s for Algorithms 2 and 3 although their y(0) differ (0.03 and 0.3)."
        )
    if metric == "settling_time":
        if agrees:
            return ""
        band = _band_after(m, "y", paper)
        tail = (f" From the paper's time on, our |y - y_d| stays within {100 * band:.2g} % "
                "of y_d.") if band is not None else ""
        return "The paper states no band; ours is 2 % of y_d." + tail
    # steady-state error
    if algorithm == 2:
        return (
            "Under Algorithm 2, x and theta keep oscillating (sec 2.2.1), so the term "
            "tau sin theta of eq 33 keeps y slightly off y_d; the paper's 0 is presumably "
            "rounded."
        )
    return "" if agrees else "The paper's 0 is presumably rounded."


def _regulated_note(algorithm: int, signal: str, metric: str, m: _Measured, ours, paper,
                    agrees) -> str:
    oscillating = algorithm == 2
    amplitude = _oscillation_amplitude(m, signal)
    if metric == "rise_time":
        return (
            f"No standard rise time for a signal regulated to 0, and the paper gives no "
            f"definition; ours is the decay time (our interpretation). Our peak deviation "
            f"|{signal}| = {m.peak[signal]:.3g} is at t = {m.peak_time[signal]:.3g} s."
        )
    if metric == "settling_time":
        if ours is None and oscillating:
            return (
                f"{signal} does not settle under Algorithm 2: it keeps oscillating around "
                f"zero (sec 2.2.1) with amplitude {amplitude:.3g} over the second half of "
                "the run, more than 2 % of its peak deviation."
            )
        if agrees:
            return ""
        band = _band_after(m, signal, paper)
        tail = (f" From the paper's time on, our |{signal}| stays within {100 * band:.2g} % "
                "of its peak deviation.") if band is not None else ""
        return "The paper states no band; ours is 2 % of the peak deviation." + tail
    # steady-state error
    if oscillating:
        return (
            f"{signal} oscillates (amplitude {amplitude:.3g} over the second half of the run), "
            "so its value at the final time is a sample of the oscillation, not a steady "
            "state; it depends on exactly when the run stops."
        )
    if agrees:
        return ""
    if algorithm == 1:
        return (
            "Both are zero at simulation precision. The linear theta-x loop has 4 poles at -1, "
            "so the exact residual at 30 s is of order t^3 e^-t ~ 1e-9; the paper's larger "
            "value is presumably its solver's error (our run: rtol 1e-8 or tighter)."
        )
    if signal == "x" and ours is not None and ours != 0 and paper != 0:
        slow = (-1.0 + math.sqrt(1.0 - 4 * 0.01)) / 2.0  # slow root of eq 47
        extra = math.log(abs(ours) / abs(paper)) / abs(slow)
        return (
            f"x decays with the slow root s = {slow:.4f} of eq 47 (time constant "
            f"{1 / abs(slow):.0f} s), so its final value depends strongly on the final time: "
            f"at that rate ours would reach the paper's value about {extra:.0f} s later."
        )
    if signal == "theta":
        slow = (-1.0 + math.sqrt(1.0 - 4 * 0.01)) / 2.0  # slow root of eq 47
        x_end = float(m.signals["x"][-1])
        predicted = -(0.01 + slow) * x_end  # theta ~ -(0.01 x + xdot) / (m g), eqs 45-46
        return (
            "Once x decays along the slow root s of eq 47, theta tracks "
            "-(0.01 x + xdot)/(m g) = -(0.01 + s) x (eqs 45-46): with our x(t_end) that is "
            f"{predicted:.2g}, matching our theta(t_end) = {m.signals['theta'][-1]:.2g}; the "
            "paper's larger value is presumably its solver's error."
        )
    return ""


# ----------------------------------------------------------------------------- table


def table1_from_responses(
    responses: Mapping[int, Any], *, fast: bool = False
) -> Table1Result:
    """Lay out Table 1 from simulations already made (one per algorithm 1, 2, 3).

    Parameters
    ----------
    responses : mapping {1: response, 2: response, 3: response}
        Results of ``simulate(algorithm=k)`` (``PVTOLResponse``), normally of the paper's
        scenarios. Their ``scenario`` (if recorded) gives y_d; else the paper's.
    fast : bool
        Mark the result as made from shortened runs.

    Returns
    -------
    Table1Result
    """
    from pvtol_design.simulation.scenarios import paper_scenario

    missing = [k for k in ALGORITHMS if k not in responses]
    if missing:
        raise ValueError(f"responses must have one entry per algorithm 1, 2, 3; missing {missing}")
    rows: list[Table1Row] = []
    runs: list[Table1Run] = []
    comparable = not fast
    for algorithm in ALGORITHMS:
        response = responses[algorithm]
        paper = paper_scenario(algorithm)
        scenario = getattr(response, "scenario", None) or paper
        t = np.asarray(response.time, dtype=float)
        status = str(getattr(response, "status", "ok"))
        t_end = float(getattr(response, "t_end", t[-1]))
        runs.append(Table1Run(algorithm, str(scenario.name), float(scenario.t_final),
                              paper.t_final, status, t_end, int(t.size)))
        if status != "ok" or t_end < paper.t_final * (1 - 1e-9):
            comparable = False
        measured = _measure(response, float(scenario.y_d))
        for metric in METRICS:
            for signal in SIGNALS:
                ours = measured.values[signal, metric]
                ref = PAPER_TABLE1[algorithm, signal, metric]
                agrees = _agrees(metric, ours, ref)
                note = _note(algorithm, signal, metric, measured, ours, ref, agrees)
                if fast and t_end < paper.t_final * (1 - 1e-9):
                    note = (f"[fast mode: {t_end:g} s instead of {paper.t_final:g} s, not "
                            f"comparable] {note}")
                rows.append(Table1Row(algorithm, signal, metric, ours, ref, agrees,
                                      DEFINITIONS[_kind(signal), metric], note))
    return Table1Result(rows=tuple(rows), runs=tuple(runs), fast=fast, comparable=comparable)


def shortened_t_final(algorithm: int, fast: bool) -> float | None:
    """The t_final to simulate `algorithm` with for Table 1: None (the paper's scenario as it
    is, so that the run keeps its name ``paper-algK``) unless `fast` shortens it to `FAST_T_FINAL`."""
    from pvtol_design.simulation.scenarios import paper_scenario

    paper = paper_scenario(algorithm).t_final
    return FAST_T_FINAL if fast and paper > FAST_T_FINAL else None


def table1(*, fast: bool = False, responses: Mapping[int, Any] | None = None) -> Table1Result:
    """Simulate the paper's three scenarios and lay out Table 1, ours next to the paper's.

    Parameters
    ----------
    fast : bool
        Shorten the Algorithm 2 and 3 runs to `FAST_T_FINAL` seconds (Algorithm 1 keeps its
        30 s), e.g. for notebooks under test. The result is then marked not comparable.
    responses : mapping {1: response, 2: response, 3: response}, optional
        Use these simulations instead of running ``simulate(algorithm=k)``.

    Returns
    -------
    Table1Result
        ``.format()`` gives a text table, ``.to_dict()`` a JSON-friendly dict.

    Notes
    -----
    Runs ``pvtol_design.simulation.simulate.simulate(algorithm=k)`` for k = 1, 2, 3: the scenarios of
    sections 2.1.1 (y_d = 1, 30 s), 2.2.1 (y_d = 20, 1000 s) and 2.3.1 (y_d = 20, 1500 s).
    The definitions are those of the module docstring; the paper's values are
    `PAPER_TABLE1`.

    Examples
    --------
    >>> from pvtol_design import simulate, table1
    >>> runs = {k: simulate(algorithm=k, t_final=30 if k == 1 else 60, accelerator="numpy") for k in (1, 2, 3)}
    >>> result = table1(responses=runs)
    >>> row = next(r for r in result.rows if (r.algorithm, r.signal, r.metric) == (1, "y", "rise_time"))
    >>> round(row.ours, 2), row.paper
    (3.51, 3.52)
    """
    if not isinstance(fast, bool):
        raise TypeError(f"fast must be a bool, got {fast!r}")
    if responses is None:
        from pvtol_design.simulation.simulate import simulate

        responses = {}
        for algorithm in ALGORITHMS:
            responses[algorithm] = simulate(algorithm=algorithm, t_final=shortened_t_final(algorithm, fast))
    return table1_from_responses(responses, fast=fast)
