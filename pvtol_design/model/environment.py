"""The air around the vehicle: deterministic wind and a stochastic gust (no python-control here).

The open-air plant (`pvtol_design.model.plant.make_plant` with ``disturbances=True``) takes
disturbance forces d_x, d_y [N] and a torque d_tau [N m] (`params.DISTURBANCES`). This
module makes them:

- `Wind`: a deterministic disturbance d(t) = constant + step (t >= step_time)
  + amplitude sin(2 pi frequency t + phase), built by `constant_wind`, `step_gust` and
  `sinusoidal_gust` and added with ``+``. `Wind.block` is a python-control source block
  (outputs d_x, d_y, d_tau) whose kernel the fused simulation path compiles.
- `Gust`: a stochastic gust, one Ornstein-Uhlenbeck process per channel,
  dd = -d / T dt + sigma sqrt(2 / T) dW, stationary N(0, sigma^2), correlation
  E[d(t) d(t + s)] = sigma^2 exp(-|s| / T) (a first-order Dryden-like spectrum,
  PSD 2 sigma^2 T / (1 + (omega T)^2)). `Gust.path` samples it on a grid by the exact
  discretization d_{k+1} = a d_k + sigma sqrt(1 - a^2) xi_k, a = exp(-h / T),
  xi_k ~ N(0, 1): the grid values have exactly the process's joint distribution at any
  step h (no Euler-Maruyama bias); between grid points the simulation holds the force.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from numbers import Integral, Real
from typing import Sequence

import numpy as np

from pvtol_design.model.blocks import Kernel, jitable, make_block
from pvtol_design.model.params import DISTURBANCES, check_finite, check_positive

#: Keys of a `Wind` block's params dict, in the order of its kernel's parameter vector.
WIND_PARAM_KEYS: tuple[str, ...] = (
    "wind_d_x", "wind_d_y", "wind_d_tau",
    "wind_step_d_x", "wind_step_d_y", "wind_step_d_tau", "wind_step_time",
    "wind_sin_d_x", "wind_sin_d_y", "wind_sin_d_tau", "wind_frequency", "wind_phase",
)


def _triple(name: str, values: object) -> tuple[float, float, float]:
    """(d_x, d_y, d_tau) from 2 forces (torque 0) or 3 values, each finite."""
    if isinstance(values, (str, bytes)) or not isinstance(values, Sequence):
        try:
            values = tuple(np.asarray(values, dtype=float).reshape(-1))
        except (TypeError, ValueError):
            raise TypeError(f"{name} must be 2 forces (d_x, d_y) or 3 values (d_x, d_y, d_tau), got {values!r}") from None
    if len(values) not in (2, 3):
        raise ValueError(f"{name} must be 2 forces (d_x, d_y) or 3 values (d_x, d_y, d_tau), got {len(values)} values")
    triple = tuple(check_finite(f"{name}[{i}]", v) for i, v in enumerate(values))
    return triple if len(triple) == 3 else (*triple, 0.0)


@jitable
def wind_output(t, x, u, p):
    """Kernel of a `Wind` block: (d_x, d_y, d_tau) at time t (parameters `WIND_PARAM_KEYS`)."""
    on = (t >= p[6]) * 1.0
    s = np.sin(2.0 * np.pi * p[10] * t + p[11])
    return (
        p[0] + p[3] * on + p[7] * s,
        p[1] + p[4] * on + p[8] * s,
        p[2] + p[5] * on + p[9] * s,
    )


@dataclass(frozen=True)
class Wind:
    """A deterministic disturbance d(t) on the body (forces [N], torque [N m]).

    d(t) = constant + step * (t >= step_time) + amplitude * sin(2 pi frequency t + phase),
    each term a (d_x, d_y, d_tau) triple. Make one with `constant_wind`, `step_gust`,
    `sinusoidal_gust`; ``a + b`` adds two (steps must share their time and sinusoids their
    frequency and phase, else ValueError).

    Examples
    --------
    >>> from pvtol_design import Wind
    >>> wind = Wind(constant=(0.1, 0, 0), step=(0, 0.05, 0), step_time=2.0)
    >>> wind.value(1.0).tolist(), wind.value(3.0).tolist()
    ([0.1, 0.0, 0.0], [0.1, 0.05, 0.0])
    >>> wind.block().output_labels
    ['d_x', 'd_y', 'd_tau']
    """

    constant: tuple[float, float, float] = (0.0, 0.0, 0.0)
    step: tuple[float, float, float] = (0.0, 0.0, 0.0)
    step_time: float = 0.0
    amplitude: tuple[float, float, float] = (0.0, 0.0, 0.0)
    frequency: float = 0.0  # [Hz]
    phase: float = 0.0  # [rad]

    def __post_init__(self) -> None:
        for name in ("constant", "step", "amplitude"):
            object.__setattr__(self, name, _triple(name, getattr(self, name)))
        for name in ("step_time", "frequency", "phase"):
            object.__setattr__(self, name, check_finite(name, getattr(self, name)))
        if self.frequency < 0:
            raise ValueError(f"the gust's frequency must be >= 0 [Hz], got {self.frequency:g}")

    @property
    def is_still(self) -> bool:
        """Whether d(t) is 0 at all times."""
        return not any(self.constant) and not any(self.step) and not any(self.amplitude)

    def __add__(self, other: "Wind") -> "Wind":
        if not isinstance(other, Wind):
            return NotImplemented
        if any(self.step) and any(other.step) and self.step_time != other.step_time:
            raise ValueError("two step gusts at different times cannot be added into one Wind")
        if any(self.amplitude) and any(other.amplitude) and (self.frequency, self.phase) != (other.frequency, other.phase):
            raise ValueError("two sinusoidal gusts of different frequency or phase cannot be added into one Wind")
        add = lambda a, b: tuple(x + y for x, y in zip(a, b, strict=False))  # noqa: E731
        return Wind(
            constant=add(self.constant, other.constant),
            step=add(self.step, other.step),
            step_time=self.step_time if any(self.step) else other.step_time,
            amplitude=add(self.amplitude, other.amplitude),
            frequency=self.frequency if any(self.amplitude) else other.frequency,
            phase=self.phase if any(self.amplitude) else other.phase,
        )

    def param_vector(self) -> np.ndarray:
        """The kernel's parameters, in the order of `WIND_PARAM_KEYS`."""
        return np.array([*self.constant, *self.step, self.step_time, *self.amplitude, self.frequency, self.phase])

    def as_dict(self) -> dict[str, float]:
        """The block's params dict (keys `WIND_PARAM_KEYS`)."""
        return dict(zip(WIND_PARAM_KEYS, self.param_vector().tolist(), strict=False))

    def value(self, t) -> np.ndarray:
        """d(t): (3,) for a scalar t, (3, N) for N times."""
        return np.stack(np.broadcast_arrays(*wind_output(np.asarray(t, dtype=float), None, (), self.param_vector())))

    def block(self, name: str = "wind"):
        """A python-control source block: no inputs, outputs d_x, d_y, d_tau (`DISTURBANCES`)."""
        kernel = Kernel(update=None, output=wind_output, param_names=WIND_PARAM_KEYS, feedthrough=False)
        return make_block(kernel, name=name, inputs=(), outputs=DISTURBANCES, params=self.as_dict())


def constant_wind(force: Sequence[float], torque: float = 0.0) -> Wind:
    """A constant wind: forces (d_x, d_y) [N] (and a torque [N m]) at all times.

    Examples
    --------
    >>> from pvtol_design import constant_wind
    >>> wind = constant_wind((0.1, 0.0))
    >>> wind.value(0.0).tolist(), wind.value(100.0).tolist()
    ([0.1, 0.0, 0.0], [0.1, 0.0, 0.0])
    """
    fx, fy, _ = _triple("wind force", force)
    return Wind(constant=(fx, fy, check_finite("wind torque", torque)))


def step_gust(force: Sequence[float], *, at: float = 1.0, torque: float = 0.0) -> Wind:
    """A step gust: forces (d_x, d_y) [N] (and a torque) from time `at` [s] on.

    Examples
    --------
    >>> from pvtol_design import step_gust
    >>> gust = step_gust((0.0, 0.2), at=1.0)
    >>> gust.value([0.5, 1.5]).tolist()
    [[0.0, 0.0], [0.0, 0.2], [0.0, 0.0]]
    """
    fx, fy, _ = _triple("gust force", force)
    return Wind(step=(fx, fy, check_finite("gust torque", torque)), step_time=check_finite("gust time", at))


def sinusoidal_gust(amplitude: Sequence[float], frequency: float, *, phase: float = 0.0) -> Wind:
    """A sinusoidal gust: amplitude (d_x, d_y[, d_tau]) times sin(2 pi frequency t + phase).

    Examples
    --------
    >>> from pvtol_design import sinusoidal_gust
    >>> gust = sinusoidal_gust((0.1, 0.0), frequency=0.5)     # 0.1 sin(2 pi 0.5 t) on x
    >>> [round(float(v), 12) + 0.0 for v in gust.value([0.0, 0.5, 1.0])[0]]
    [0.0, 0.1, 0.0]
    """
    frequency = check_positive("gust frequency", frequency)
    return Wind(amplitude=_triple("gust amplitude", amplitude), frequency=frequency, phase=check_finite("phase", phase))


def _intensity(intensity: object) -> tuple[float, float, float]:
    if isinstance(intensity, Real) and not isinstance(intensity, bool):
        value = check_finite("gust intensity", intensity)
        triple = (value, value, 0.0)  # one number: the same force intensity on x and y, no torque
    else:
        triple = _triple("gust intensity", intensity)
    if min(triple) < 0:
        raise ValueError(f"gust intensity must be >= 0 (a standard deviation), got {min(triple):g}")
    return triple


@dataclass(frozen=True)
class Gust:
    """A stochastic gust: independent Ornstein-Uhlenbeck forces (and torque) on the body.

    Parameters
    ----------
    intensity : float or 2 or 3 floats
        Stationary standard deviation sigma of d_x, d_y [N] (and d_tau [N m]); one number
        means the same sigma on d_x and d_y and no torque.
    time_constant : float
        Correlation time T [s] (> 0): E[d(t) d(t + s)] = sigma^2 exp(-|s| / T).
    stationary_start : bool
        Draw d(0) from the stationary law N(0, sigma^2) (default) or start at 0.

    Notes
    -----
    The process is seeded by the caller's numpy Generator (`path`), so a run is
    reproducible from its seed.

    Examples
    --------
    >>> import numpy as np
    >>> from pvtol_design import Gust
    >>> gust = Gust(0.05, time_constant=1.0)
    >>> gust.intensity
    (0.05, 0.05, 0.0)
    >>> path = gust.path(20000, 0.01, np.random.default_rng(0))
    >>> path.shape
    (20001, 3, 1)
    """

    intensity: tuple[float, float, float] = (0.0, 0.0, 0.0)
    time_constant: float = 1.0
    stationary_start: bool = True

    def __post_init__(self) -> None:
        object.__setattr__(self, "intensity", _intensity(self.intensity))
        if isinstance(self.time_constant, bool) or not isinstance(self.time_constant, Real):
            raise TypeError(f"gust time constant must be a number [s], got {self.time_constant!r}")
        if not math.isfinite(self.time_constant) or self.time_constant <= 0:
            raise ValueError(f"gust time constant must be positive and finite [s], got {self.time_constant}")
        object.__setattr__(self, "time_constant", float(self.time_constant))

    @property
    def sigma(self) -> np.ndarray:
        """(3,) stationary standard deviations."""
        return np.asarray(self.intensity, dtype=float)

    def psd(self) -> np.ndarray:
        """(3, 3) low-frequency two-sided PSD, 2 sigma^2 T per channel: the white noise a
        Kalman filter can take for this gust when T is short against the loop's time scale."""
        return np.diag(2.0 * self.sigma**2 * self.time_constant)

    def path(self, n_steps: int, step: float, rng: np.random.Generator, n_runs: int = 1) -> np.ndarray:
        """Sample (n_steps + 1, 3, n_runs) values at t = 0, h, ..., n_steps h (exact discretization)."""
        if isinstance(n_steps, bool) or not isinstance(n_steps, Integral) or n_steps < 0:
            raise ValueError(f"n_steps must be an integer >= 0, got {n_steps!r}")
        step = check_positive("gust step", step)
        if not isinstance(rng, np.random.Generator):
            raise TypeError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
        a = math.exp(-step / self.time_constant)
        scale = self.sigma[:, None] * math.sqrt(-math.expm1(-2.0 * step / self.time_constant))
        out = np.empty((n_steps + 1, 3, n_runs))
        out[0] = self.sigma[:, None] * rng.standard_normal((3, n_runs)) if self.stationary_start else 0.0
        noise = rng.standard_normal((n_steps, 3, n_runs))
        _recursion(out, a, scale * noise)
        return out


#: Up to this many channels x runs `_recursion` steps channel by channel in Python floats.
_SCALAR_CHANNELS = 16


def _recursion(out: np.ndarray, a: float, kicks: np.ndarray) -> None:
    """out[k + 1] = a out[k] + kicks[k] in place: the same IEEE operations (one product, one
    sum per value) in Python floats channel by channel when there are few channels (a
    flight's one run: ~15x faster than an array operation per step), else array by array."""
    flat, steps = out.reshape(out.shape[0], -1), kicks.reshape(kicks.shape[0], -1)
    if flat.shape[1] > _SCALAR_CHANNELS:
        for k in range(steps.shape[0]):
            flat[k + 1] = a * flat[k] + steps[k]
        return
    for c in range(flat.shape[1]):
        value = float(flat[0, c])
        column = [value]
        for kick in steps[:, c].tolist():
            value = a * value + kick
            column.append(value)
        flat[:, c] = column


def gust_block(gust: Gust, t_final: float, step: float, rng: np.random.Generator, *, name: str = "gust"):
    """A python-control source block playing one sampled path of `gust` (outputs d_x, d_y, d_tau).

    The path is drawn now (`Gust.path` on the grid 0, step, ..., covering t_final) and held
    between grid points (zero-order hold): a deterministic block, so that any python-control
    simulation of a loop with it sees the same gust. Not a native kernel (the path is data),
    so the fused path runs it through python-control's own output function.
    """
    import control as ct

    if not isinstance(gust, Gust):
        raise TypeError(f"gust must be a Gust, got {type(gust).__name__}")
    t_final, step = check_positive("t_final", t_final), check_positive("gust step", step)
    n_steps = int(math.ceil(t_final / step))
    values = gust.path(n_steps, step, rng)[:, :, 0]  # (n_steps + 1, 3)

    def output(t, x, u, params):
        k = min(max(int(math.floor(float(t) / step + 1e-9)), 0), n_steps)
        return values[k]

    return ct.nlsys(None, output, name=name, inputs=0, outputs=list(DISTURBANCES))


__all__ = [
    "WIND_PARAM_KEYS", "Wind", "Gust", "constant_wind", "step_gust", "sinusoidal_gust", "wind_output",
    "gust_block",
]
