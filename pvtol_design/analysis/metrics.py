"""Step and regulation metrics of simulated responses, with stated definitions.

The altitude y is driven to a set-point y_d (a step); x and theta are regulated to 0 from
non-zero initial values. The two kinds of signal get two kinds of metric:
`step_metrics` for y, `regulation_metrics` for x and theta. `response_metrics` applies
both to a simulated `PVTOLResponse`.

Definitions
-----------
All times are read on the time axis of the data (our simulations start at t = 0). Level
crossings are interpolated linearly between samples, so a crossing time does not depend
on the sampling beyond the interpolation error (second order in the step); a value that
needs the whole record to settle reads "nan" when the record ends before it happens.

Step metrics (`step_metrics`, for y), following MATLAB ``stepinfo`` for data
(``yinit = 0`` unless given):

- **y_initial**: the value the step starts from, 0 by default (MATLAB ``stepinfo`` and
  python-control ``step_info`` both measure from 0). **y_final**: the value the step goes
  to: the set-point (y_d) when given, else the last sample.
- **Rise time** (10-90 %): the time between the first instants at which y reaches
  y_initial + 0.1 (y_final - y_initial) and y_initial + 0.9 (y_final - y_initial).
  A sample already beyond a level counts as reaching it at the first sample. If y never
  reaches the 90 % level the rise time is nan (python-control's ``step_info`` raises
  ``IndexError`` instead).
- **Settling time** (2 % band): the first time after which |y - y_final| stays
  <= 0.02 |y_final - y_initial| until the end of the record; nan if the last sample is
  outside the band (not settled within the record); the first sample time if no sample is
  ever outside.
- **Overshoot** [%]: 100 max(0, peak - y_final) / |y_final - y_initial| for a rising step
  (signs mirrored for a falling one), i.e. relative to the change, as MATLAB.
- **Peak** and **peak time**: the sample of y farthest in the direction of the step (the
  maximum for a rising step, the minimum for a falling one) and its time (first
  occurrence; not interpolated).
- **Steady-state error**: y_final - y(t_end), the set-point minus the last sample
  (0 by construction when y_final defaults to the last sample).

With y_initial = 0 these coincide with python-control ``step_info`` for a response that
rises from 0 to a positive final value: its rise levels are fractions of the final value,
its settling band is relative to |final value| and its overshoot is relative to the final
value. The differences are that ``step_info`` reports sample times (the first sample at or
beyond a level, the first sample after the last one outside the band) where we
interpolate, so the values agree to within one sample step.

Regulation metrics (`regulation_metrics`, for x and theta, regulated to a target 0):

- **Deviation** d(t) = e(t) - target.
- **Peak deviation** max |d| and its time (first occurrence).
- **Settling time**: the first time after which |d| stays <= band until the end of the
  record. The band is absolute; by default 2 % of the peak deviation (``band_fraction``),
  or given directly (``band``). nan if the last sample is outside the band.
- **Decay time**: the first time, at or after the peak, at which |d| falls to <= 10 % of
  the peak deviation (``decay_fraction``); nan if it never does. This is our reading of a
  "rise time" for a regulated signal (Table 1 of the paper gives one for x and theta
  without a definition).
- **Final value** e(t_end) and **steady-state error** target - e(t_end).
- **IAE**: the integral of |d| over the record, by the trapezoid rule on the linear
  interpolant of d, split exactly at its zero crossings.

Why not ``step_info`` for x and theta: a signal regulated to 0 has final value 0, and
step-response metrics are relative to the change towards the final value, which is
zero-sized here. python-control's ``step_info`` then gives meaningless numbers: its
overshoot divides by the (tiny, nearly-zero) last sample and comes out as huge
percentages; passing ``yfinal=0`` does nothing because it tests ``if yfinal:`` and falls
back to the last sample; and when the signal never crosses 90 % of that last value its
index search raises ``IndexError``.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

__all__ = [
    "StepMetrics",
    "RegulationMetrics",
    "step_metrics",
    "regulation_metrics",
    "response_metrics",
    "metrics_to_dict",
    "response_signal",
    "response_set_point",
]


def _json_float(value: float) -> float | None:
    """A float for JSON: nan and infinities become None."""
    value = float(value)
    return value if math.isfinite(value) else None


@dataclass(frozen=True)
class StepMetrics:
    """Step-response characteristics of a set-point output (see the module's Definitions).

    Attributes
    ----------
    rise_time : float
        10-90 % rise time [s] (limits settable), nan if the upper level is never reached.
    settling_time : float
        Time [s] after which y stays within the band around y_final, nan if never.
    overshoot : float
        Overshoot [%] relative to |y_final - y_initial|, >= 0.
    peak : float
        Extreme sample of y in the direction of the step.
    peak_time : float
        Time [s] of `peak`.
    steady_state_error : float
        y_final - y(t_end).
    final_value : float
        y(t_end), the last sample.
    y_initial : float
        Value the step is measured from.
    y_final : float
        Value the step goes to (the set-point when given).
    """

    rise_time: float
    settling_time: float
    overshoot: float
    peak: float
    peak_time: float
    steady_state_error: float
    final_value: float
    y_initial: float
    y_final: float

    def to_dict(self) -> dict[str, float | None]:
        """The fields by name, nan/inf as None (JSON-friendly)."""
        return {key: _json_float(val) for key, val in asdict(self).items()}


@dataclass(frozen=True)
class RegulationMetrics:
    """Characteristics of a signal regulated to a target (see the module's Definitions).

    Attributes
    ----------
    peak_deviation : float
        max |e - target| over the record.
    peak_time : float
        Time [s] of the peak deviation (first occurrence).
    settling_time : float
        Time [s] after which |e - target| stays <= `band`, nan if never.
    band : float
        Absolute settling band used.
    decay_time : float
        First time [s] at or after `peak_time` at which |e - target| <= decay fraction of
        the peak deviation, nan if never.
    steady_state_error : float
        target - e(t_end).
    final_value : float
        e(t_end).
    iae : float
        Integral of |e - target| dt over the record.
    target : float
        Value the signal is regulated to.
    """

    peak_deviation: float
    peak_time: float
    settling_time: float
    band: float
    decay_time: float
    steady_state_error: float
    final_value: float
    iae: float
    target: float

    def to_dict(self) -> dict[str, float | None]:
        """The fields by name, nan/inf as None (JSON-friendly)."""
        return {key: _json_float(val) for key, val in asdict(self).items()}


# ----------------------------------------------------------------------------- helpers


def _as_signal(t: Any, y: Any, y_name: str) -> tuple[np.ndarray, np.ndarray]:
    """Validate a time vector and a signal: 1-D, same length >= 2, finite, t increasing."""
    try:
        t = np.asarray(t, dtype=float)
        y = np.asarray(y, dtype=float)
    except (TypeError, ValueError):
        raise TypeError(f"t and {y_name} must be arrays of real numbers") from None
    if t.ndim != 1 or y.ndim != 1:
        raise ValueError(f"t and {y_name} must be 1-D, got shapes {t.shape} and {y.shape}")
    if t.size != y.size:
        raise ValueError(f"t and {y_name} must have the same length, got {t.size} and {y.size}")
    if t.size < 2:
        raise ValueError(f"need at least 2 samples, got {t.size}")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(y))):
        raise ValueError(f"t and {y_name} must be finite (no nan or inf)")
    if np.any(np.diff(t) <= 0):
        raise ValueError("t must be strictly increasing")
    return t, y


def _real(name: str, value: Any) -> float:
    """A finite real number, or a clear error."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise TypeError(f"{name} must be a real number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{name} must be finite, got {value}")
    return value


def _fraction(name: str, value: Any) -> float:
    value = _real(name, value)
    if not 0.0 < value < 1.0:
        raise ValueError(f"{name} must be between 0 and 1 (exclusive), got {value}")
    return value


def _first_reach(t: np.ndarray, s: np.ndarray, level: float, start: int = 0) -> float:
    """First time at or after sample `start` at which `s` >= `level`, interpolated; nan if never.

    If the sample `start` already satisfies it, that sample's time is returned.
    """
    hits = np.nonzero(s[start:] >= level)[0]
    if hits.size == 0:
        return math.nan
    k = start + int(hits[0])
    if k == start:
        return float(t[k])
    s0, s1 = s[k - 1], s[k]
    return float(t[k - 1] + (level - s0) * (t[k] - t[k - 1]) / (s1 - s0))


def _settle_time(t: np.ndarray, dev: np.ndarray, tol: float) -> float:
    """First time after which |dev| <= tol until the end, interpolated; nan if never."""
    outside = np.nonzero(np.abs(dev) > tol)[0]
    if outside.size == 0:
        return float(t[0])
    k = int(outside[-1])
    if k == dev.size - 1:
        return math.nan
    # dev[k] is outside, dev[k+1] inside: cross the edge of the band on dev[k]'s side.
    edge = math.copysign(tol, dev[k])
    d0, d1 = dev[k], dev[k + 1]
    return float(t[k] + (edge - d0) * (t[k + 1] - t[k]) / (d1 - d0))


def _integral_abs(t: np.ndarray, d: np.ndarray) -> float:
    """Integral of |d| for d linear between samples (exact split at sign changes)."""
    d0, d1 = d[:-1], d[1:]
    dt = np.diff(t)
    same = d0 * d1 >= 0
    area = np.where(same, 0.5 * (np.abs(d0) + np.abs(d1)) * dt, 0.0)
    cross = ~same
    if np.any(cross):
        a, b, h = np.abs(d0[cross]), np.abs(d1[cross]), dt[cross]
        # two triangles meeting at the zero crossing
        area[cross] = 0.5 * (a * a + b * b) / (a + b) * h
    return float(np.sum(area))


# ----------------------------------------------------------------------------- metrics


def step_metrics(
    t: Any,
    y: Any,
    *,
    y_initial: float | None = None,
    y_final: float | None = None,
    rise_limits: tuple[float, float] = (0.1, 0.9),
    settling_band: float = 0.02,
) -> StepMetrics:
    """Rise time, settling time, overshoot and steady-state error of a step response.

    Parameters
    ----------
    t : array_like
        Sample times [s], 1-D, strictly increasing.
    y : array_like
        The response, same length as `t`.
    y_initial : float, optional
        Value the step starts from. Default 0, as MATLAB ``stepinfo`` for data and
        python-control ``step_info``; pass ``y[0]`` to measure from the starting value.
    y_final : float, optional
        Value the step goes to: give the set-point (e.g. y_d). Default: the last sample.
    rise_limits : (float, float)
        Lower and upper fractions of the change for the rise time, default (0.1, 0.9).
    settling_band : float
        Settling band as a fraction of |y_final - y_initial|, default 0.02.

    Returns
    -------
    StepMetrics

    Raises
    ------
    ValueError
        For malformed data, fractions outside (0, 1), ``rise_limits`` not increasing, or
        y_final equal to y_initial (no step to measure).

    Notes
    -----
    Definitions in the module docstring ("Definitions"). A response that never reaches the
    upper rise level has ``rise_time = nan``; one still outside the band at the last sample
    has ``settling_time = nan``.

    Examples
    --------
    >>> import numpy as np
    >>> t = np.linspace(0.0, 20.0, 2001)
    >>> m = step_metrics(t, 1.0 - np.exp(-t), y_final=1.0)
    >>> round(m.rise_time, 3), round(m.settling_time, 3)   # ln 9, ln 50
    (2.197, 3.912)
    """
    t, y = _as_signal(t, y, "y")
    y0 = 0.0 if y_initial is None else _real("y_initial", y_initial)
    yf = float(y[-1]) if y_final is None else _real("y_final", y_final)
    try:
        lo, hi = rise_limits
    except (TypeError, ValueError):
        raise TypeError(f"rise_limits must be a pair (low, high), got {rise_limits!r}") from None
    lo, hi = _fraction("rise_limits[0]", lo), _fraction("rise_limits[1]", hi)
    if not lo < hi:
        raise ValueError(f"rise_limits must be increasing, got {rise_limits!r}")
    band = _fraction("settling_band", settling_band)
    change = yf - y0
    if change == 0.0:
        raise ValueError(f"y_final equals y_initial ({yf}): no step to measure")

    sign = 1.0 if change > 0 else -1.0
    # progress of the step: 0 at y_initial, 1 at y_final, whatever the direction
    progress = (y - y0) / change
    rise_time = _first_reach(t, progress, hi) - _first_reach(t, progress, lo)
    settling_time = _settle_time(t, y - yf, band * abs(change))
    k_peak = int(np.argmax(sign * y))
    peak = float(y[k_peak])
    overshoot = 100.0 * max(0.0, sign * (peak - yf)) / abs(change)
    return StepMetrics(
        rise_time=float(rise_time),
        settling_time=settling_time,
        overshoot=overshoot,
        peak=peak,
        peak_time=float(t[k_peak]),
        steady_state_error=yf - float(y[-1]),
        final_value=float(y[-1]),
        y_initial=y0,
        y_final=yf,
    )


def regulation_metrics(
    t: Any,
    e: Any,
    *,
    band: float | None = None,
    band_fraction: float = 0.02,
    decay_fraction: float = 0.1,
    target: float = 0.0,
) -> RegulationMetrics:
    """Peak deviation, settling time, steady-state error and IAE of a regulated signal.

    Parameters
    ----------
    t : array_like
        Sample times [s], 1-D, strictly increasing.
    e : array_like
        The regulated signal (e.g. x or theta), same length as `t`.
    band : float, optional
        Absolute settling band (>= 0) on |e - target|. Default: ``band_fraction`` times the
        peak deviation.
    band_fraction : float
        Settling band as a fraction of the peak deviation when `band` is not given,
        default 0.02.
    decay_fraction : float
        Fraction of the peak deviation defining the decay time, default 0.1.
    target : float
        The value the signal is regulated to, default 0.

    Returns
    -------
    RegulationMetrics

    Notes
    -----
    Definitions in the module docstring ("Definitions"), which also explains why
    ``step_info`` is meaningless for a signal regulated to 0 (absurd overshoots,
    ``yfinal=0`` ignored, ``IndexError`` when 90 % of the last value is never reached).

    Examples
    --------
    >>> import numpy as np
    >>> t = np.linspace(0.0, 10.0, 10001)
    >>> m = regulation_metrics(t, 0.5 * np.exp(-t))
    >>> m.peak_deviation, m.peak_time, round(m.settling_time, 4)   # ln(1/0.02) = ln 50
    (0.5, 0.0, 3.912)
    """
    t, e = _as_signal(t, e, "e")
    target = _real("target", target)
    band_fraction = _fraction("band_fraction", band_fraction)
    decay_fraction = _fraction("decay_fraction", decay_fraction)
    dev = e - target
    mag = np.abs(dev)
    k_peak = int(np.argmax(mag))
    peak = float(mag[k_peak])
    if band is None:
        band_used = band_fraction * peak
    else:
        band_used = _real("band", band)
        if band_used < 0:
            raise ValueError(f"band must be >= 0, got {band_used}")
    # decay: first time at/after the peak with |d| <= decay_fraction * peak
    decay_time = _first_reach(t, -mag, -decay_fraction * peak, start=k_peak)
    return RegulationMetrics(
        peak_deviation=peak,
        peak_time=float(t[k_peak]),
        settling_time=_settle_time(t, dev, band_used),
        band=band_used,
        decay_time=decay_time,
        steady_state_error=target - float(e[-1]),
        final_value=float(e[-1]),
        iae=_integral_abs(t, dev),
        target=target,
    )


def response_metrics(
    response: Any,
    *,
    y_d: float | None = None,
    settling_band: float = 0.02,
    band_fraction: float = 0.02,
) -> dict[str, StepMetrics | RegulationMetrics]:
    """Step metrics of y and regulation metrics of x and theta of a simulated response.

    Parameters
    ----------
    response : PVTOLResponse or control.TimeResponseData
        A simulation result with outputs named ``x``, ``y``, ``theta`` (``response.time``,
        ``response.outputs``, ``response.output_labels``).
    y_d : float, optional
        The altitude set-point. Default: the response's ``y_d`` (attribute, or the
        scenario's), else the last sample of y.
    settling_band : float
        Settling band of y, fraction of the step, default 0.02.
    band_fraction : float
        Settling band of x and theta, fraction of their peak deviation, default 0.02.

    Returns
    -------
    dict
        ``{"y": StepMetrics, "x": RegulationMetrics, "theta": RegulationMetrics}``;
        `metrics_to_dict` makes it JSON-friendly.

    Notes
    -----
    y is measured from 0 (``y_initial = 0``), the MATLAB/python-control convention; x and
    theta are regulated to 0. A run that stopped early (diverged) is measured over the
    samples it has.

    Examples
    --------
    >>> from pvtol_design import response_metrics, simulate
    >>> metrics = response_metrics(simulate(algorithm=1, accelerator="numpy"))
    >>> sorted(metrics)
    ['theta', 'x', 'y']
    >>> round(metrics["y"].rise_time, 2)            # Table 1 of the paper: 3.52 s
    3.51
    """
    t = np.asarray(response.time, dtype=float)
    if y_d is None:
        y_d = response_set_point(response)
    y = response_signal(response, "y")
    x = response_signal(response, "x")
    theta = response_signal(response, "theta")
    return {
        "y": step_metrics(t, y, y_final=y_d, settling_band=settling_band),
        "x": regulation_metrics(t, x, band_fraction=band_fraction),
        "theta": regulation_metrics(t, theta, band_fraction=band_fraction),
    }


def metrics_to_dict(metrics: dict[str, StepMetrics | RegulationMetrics]) -> dict[str, dict]:
    """`response_metrics` output as nested plain dicts (nan as None), for JSON."""
    return {name: m.to_dict() for name, m in metrics.items()}


def response_signal(response: Any, name: str) -> np.ndarray:
    """One named output of a response (``output_labels`` / ``outputs``) as a 1-D array.

    Raises
    ------
    ValueError
        If the response has no output of that name.
    """
    labels = list(getattr(response, "output_labels", None) or [])
    if name not in labels:
        raise ValueError(f"response has no output named {name!r} (outputs: {labels})")
    outputs = np.asarray(response.outputs, dtype=float)
    return outputs.reshape(1, -1)[0] if outputs.ndim == 1 else outputs[labels.index(name)]


def response_set_point(response: Any) -> float | None:
    """The set-point recorded on a response, if any."""
    for holder in (response, getattr(response, "scenario", None)):
        value = getattr(holder, "y_d", None) if holder is not None else None
        if value is not None and not callable(value):
            try:
                return float(np.asarray(value, dtype=float).reshape(-1)[-1])
            except (TypeError, ValueError):
                continue
    return None
