"""Flights in the open air: drag, wind, a stochastic gust, noisy sensors and an estimator.

`fly` runs N flights at once (one per noise seed) of the open-air plant
(`pvtol_design.model.numeric.open_air_rhs`: drag c, disturbance forces d_x, d_y and torque
d_tau) under a sampled-data flight computer: every Ts it reads the sensors
(`pvtol_design.controllers.estimators.Measurements`, additive Gaussian noise), corrects
its estimate (none, the steady-state Kalman filter or the extended Kalman filter of
`pvtol_design.controllers.estimators`), evaluates the controller block's own kernel on the
estimate and holds the command (f, tau) until the next sample, while the estimator
predicts the next sample with that command.

Between samples the plant is integrated by the classical fourth-order Runge-Kutta method
with ``substeps`` equal steps h = Ts / substeps (default 2), the command held, the deterministic wind
evaluated at each stage time and the stochastic gust (`pvtol_design.model.environment.Gust`,
exact discretization on the grid of steps h) held over each step. A step gust resolves
exactly when it starts on that grid (a multiple of h; each step's last stage takes the wind's
left limit), and to O(h) elsewhere. With h = 5 ms and the
loops' time scales of about 1 s the local error (h omega)^5 / 120 is ~1e-13: the
integration error is far below any noise effect (``tests/test_open_air.py`` checks a
noise-free flight against `simulate`'s adaptive RK45 at rtol 1e-10).

Randomness: run i of seed s draws its gust and its sensor noise from
``numpy.random.SeedSequence(s).spawn(n)[i]``-style children
(`run_generators`), so a flight does not depend on how many others run with it or in
which chunk.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from numbers import Integral
from typing import Any, Mapping, Sequence

import numpy as np

from pvtol_design.model.blocks import SINGULAR_MARGIN, kernel_of
from pvtol_design.model.environment import Gust, Wind
from pvtol_design.model.params import INPUTS, REFERENCE, STATES, PVTOLParams, check_positive

#: Estimators by name (``"none"``: the controller reads the measurements as the state).
ESTIMATORS: tuple[str, ...] = ("none", "kf", "ekf")
#: Run outcomes of a flight.
OUTCOMES: tuple[str, ...] = ("ok", "diverged", "singular")
_THETA = STATES.index("theta")


@dataclass(frozen=True)
class Conditions:
    """The air and the sensors of a flight.

    Attributes
    ----------
    drag : float
        Viscous drag coefficient c of the plant [N s/m] (>= 0).
    wind : Wind
        Deterministic disturbance (default still air).
    gust : Gust or None
        Stochastic gust (default none).
    measurements : Measurements or None
        What the flight computer reads, with what noise, at which rate; None: the exact
        state at `sample_time`.
    estimator : {"none", "kf", "ekf"}
        State estimator of the flight computer.
    process_psd : array_like (3, 3) or None
        PSD of the white disturbance the filters assume on (d_x, d_y, d_tau); default the
        gust's low-frequency PSD (`Gust.psd`) plus a floor of 1e-6 on the diagonal.
    model_drag : float or None
        Drag of the estimators' model (default: the plant's; mismatch studies set another).
    sample_time : float
        Period Ts of the flight computer [s] when `measurements` is None (else theirs).
    """

    drag: float = 0.0
    wind: Wind = field(default_factory=Wind)
    gust: Gust | None = None
    measurements: Any = None
    estimator: str = "none"
    process_psd: Any = None
    model_drag: float | None = None
    sample_time: float = 0.01

    def __post_init__(self) -> None:
        from pvtol_design.model.params import check_drag

        object.__setattr__(self, "drag", check_drag(self.drag))
        if self.model_drag is not None:
            object.__setattr__(self, "model_drag", check_drag(self.model_drag))
        if not isinstance(self.wind, Wind):
            raise TypeError(f"wind must be a Wind, got {type(self.wind).__name__}")
        if self.gust is not None and not isinstance(self.gust, Gust):
            raise TypeError(f"gust must be a Gust or None, got {type(self.gust).__name__}")
        if self.estimator not in ESTIMATORS:
            raise ValueError(f"estimator must be one of {', '.join(ESTIMATORS)}, got {self.estimator!r}")
        if self.estimator != "none" and self.measurements is None:
            raise ValueError(f"the {self.estimator} estimator needs measurements (which states, their noise, a rate)")
        if self.measurements is not None:
            if self.estimator == "none" and tuple(self.measurements.names) != STATES:
                raise ValueError(
                    "without an estimator the controller needs all six states measured "
                    f"(measured: {', '.join(self.measurements.names)}): choose the kf or ekf estimator"
                )
        object.__setattr__(self, "sample_time", check_positive("sample_time", self.sample_time))

    def still(self) -> "Conditions":
        """The same vehicle (drag) and flight computer rate in still air with exact sensors:
        the reference flight the RMS deviations are measured from."""
        return Conditions(drag=self.drag, sample_time=self.period)

    @property
    def period(self) -> float:
        """The flight computer's period Ts [s]."""
        return float(self.measurements.sample_time) if self.measurements is not None else self.sample_time


@dataclass
class Flight:
    """N flights on one time grid (the flight computer's samples).

    Attributes
    ----------
    t : (T,) sample times [s]
    states : (N, 6, T) true states at the samples
    estimates : (N, 6, T) the flight computer's (corrected) estimates
    commands : (N, 2, T) f, tau held from each sample
    disturbances : (N, 3, T) d_x, d_y, d_tau at the samples
    outcome : (N,) index into `OUTCOMES`; t_end : (N,) when each run stopped
    """

    t: np.ndarray
    states: np.ndarray
    estimates: np.ndarray
    commands: np.ndarray
    disturbances: np.ndarray
    outcome: np.ndarray
    t_end: np.ndarray
    y_d: float
    conditions: Conditions
    seed: int | None = None

    def signal(self, name: str, *, estimate: bool = False) -> np.ndarray:
        """(N, T) of a state (its estimate with ``estimate=True``), f, tau, d_x, d_y or d_tau."""
        if name in STATES:
            return (self.estimates if estimate else self.states)[:, STATES.index(name)]
        if name in INPUTS:
            return self.commands[:, INPUTS.index(name)]
        names = ("d_x", "d_y", "d_tau")
        if name in names:
            return self.disturbances[:, names.index(name)]
        raise KeyError(f"no signal {name!r}; choose a state, f, tau, d_x, d_y or d_tau")

    def errors(self) -> np.ndarray:
        """(N, 3, T) regulation errors (x, y - y_d, theta) of the true states."""
        s = self.states
        return np.stack([s[:, 0], s[:, 2] - self.y_d, s[:, _THETA]], axis=1)

    def estimation_errors(self) -> np.ndarray:
        """(N, 6, T) estimate minus true state."""
        return self.estimates - self.states

    def rms(self, start: float = 0.0) -> dict[str, np.ndarray]:
        """Per-run RMS of the regulation errors x, y - y_d, theta from `start` [s] on."""
        keep = self.t >= start
        return _rms_of(self.errors()[:, :, keep], (0, 1, 2))

    def deviation_rms(self, reference: "Flight") -> dict[str, np.ndarray]:
        """Per-run RMS over the flight of x, y, theta minus `reference`'s (its first run: the
        still-air, noise-free flight of `Conditions.still`)."""
        n = min(self.t.size, reference.t.size)
        return _rms_of(self.states[:, :, :n] - reference.states[:1, :, :n], (0, 2, 4))

    def estimation_rms(self) -> dict[str, np.ndarray]:
        """Per-run RMS of the estimation errors of x, y, theta."""
        return _rms_of(self.estimation_errors(), (0, 2, 4))

    @property
    def outcome_names(self) -> np.ndarray:
        return np.asarray(OUTCOMES)[self.outcome]


def _rms_of(values: np.ndarray, rows: tuple[int, int, int]) -> dict[str, np.ndarray]:
    """Per-run RMS over time (NaN samples left out) of rows x, y, theta of (N, k, T) values."""
    rms = np.sqrt(np.nanmean(values[:, list(rows)] ** 2, axis=2))
    return {"x": rms[:, 0], "y": rms[:, 1], "theta": rms[:, 2]}


def run_generators(seed: int | None, first: int, count: int) -> list[tuple[np.random.Generator, np.random.Generator]]:
    """(gust, noise) generators of runs first .. first + count - 1 of `seed` (chunk-independent)."""
    root = np.random.SeedSequence(seed)
    out = []
    for i in range(first, first + count):
        gust_seq, noise_seq = np.random.SeedSequence(root.entropy, spawn_key=(i,)).spawn(2)
        out.append((np.random.default_rng(gust_seq), np.random.default_rng(noise_seq)))
    return out


class _Controller:
    """A controller block evaluated from its kernel on (6, N) estimates (forward Euler for its states)."""

    def __init__(self, block, n_runs: int, period: float):
        self.kernel = kernel_of(block)
        self.p = self.kernel.param_vector(block.params) if self.kernel.native else np.zeros(0)
        self.inputs = list(block.input_labels)
        unknown = [s for s in self.inputs if s not in STATES + (REFERENCE,)]
        if unknown:
            raise ValueError(f"controller {block.name!r} reads signals a flight cannot give: {', '.join(unknown)}")
        labels = list(block.output_labels)
        self.rows = [labels.index(s) for s in INPUTS]
        self.x = np.zeros((block.nstates, n_runs))
        self.period = period

    def __call__(self, t: float, xhat: np.ndarray, y_d: float) -> np.ndarray:
        signals = {name: xhat[i] for i, name in enumerate(STATES)}
        signals[REFERENCE] = np.full(xhat.shape[1], y_d)
        u = tuple(signals[name] for name in self.inputs)
        out = self._evaluate(self.kernel.output, t, u)
        if self.kernel.update is not None and self.x.shape[0]:
            self.x = self.x + self.period * self._evaluate(self.kernel.update, t, u)
        return out[self.rows].reshape(len(INPUTS), -1) * np.ones((1, xhat.shape[1]))

    def _evaluate(self, function, t: float, u: tuple) -> np.ndarray:
        """(k, N) of a kernel function: all runs at once for a native kernel, else run by run
        (a wrapper around another block's python-control functions takes one state)."""
        if self.kernel.native:
            return np.stack(np.broadcast_arrays(*function(t, self.x, u, self.p)))
        return np.column_stack([np.asarray(function(t, self.x[:, r], tuple(v[r] for v in u), self.p), dtype=float)
                                for r in range(self.x.shape[1])])


def _rk4(kernel, x, u_held, d_start, d_mid, d_end, h: float, p):
    """One classical RK4 step of the open-air plant with (f, tau) held; d at the step's start,
    middle and end (each (3, N) or (3, 1))."""

    def rhs(state, d):
        return np.array(np.broadcast_arrays(*kernel(0.0, state, (u_held[0], u_held[1], d[0], d[1], d[2]), p)))

    k1 = rhs(x, d_start)
    k2 = rhs(x + h / 2 * k1, d_mid)
    k3 = rhs(x + h / 2 * k2, d_mid)
    k4 = rhs(x + h * k3, d_end)
    return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def _stage_winds(wind: Wind, stage_times: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """The wind at every step's start and middle (3, 2 n + 1, 1), and its left limit at every
    step's end (3, n, 1): a step gust within 1e-9 h of a grid point starts exactly there."""
    from dataclasses import replace

    smooth = replace(wind, step=(0.0, 0.0, 0.0))
    step = np.asarray(wind.step, dtype=float)[:, None]
    slack = 1e-9 * h
    winds = smooth.value(stage_times) + step * (stage_times >= wind.step_time - slack)
    end_times = stage_times[2::2]
    ends = smooth.value(end_times) + step * (end_times > wind.step_time + slack)
    return winds[:, :, None], ends[:, :, None]


def make_estimator(conditions: Conditions, params: PVTOLParams):
    """The flight computer's estimator for `conditions` (None for ``"none"``)."""
    if conditions.estimator == "none":
        return None
    from pvtol_design.controllers import estimators

    drag = conditions.drag if conditions.model_drag is None else conditions.model_drag
    psd = conditions.process_psd
    if psd is None:
        psd = (conditions.gust.psd() if conditions.gust is not None else np.zeros((3, 3))) + 1e-6 * np.eye(3)
    if conditions.estimator == "kf":
        return estimators.KalmanFilter.design(params, drag, conditions.measurements, psd)
    # two RK4 steps per period for the model's prediction, as for the plant (module docstring)
    return estimators.ExtendedKalmanFilter(params, drag, conditions.measurements, psd, substeps=2)


def _draws(conditions: Conditions, generators, n_samples: int, substeps: int, h: float):
    """Gust path (n_steps + 1, 3, N) or None, and standard normal sensor draws (T, k, N) or None."""
    gust = None
    if conditions.gust is not None and any(conditions.gust.intensity):
        gust = np.concatenate(
            [conditions.gust.path(n_samples * substeps, h, g) for g, _ in generators], axis=2
        )
    noise = None
    if conditions.measurements is not None:
        k = len(conditions.measurements.names)
        noise = np.stack([rng.standard_normal((n_samples + 1, k)) for _, rng in generators], axis=2)
    return gust, noise


def _check_runs(n_runs: object, first_run: object, substeps: object) -> None:
    for name, value, low in (("n_runs", n_runs, 1), ("first_run", first_run, 0), ("substeps", substeps, 1)):
        if isinstance(value, bool) or not isinstance(value, Integral) or value < low:
            raise ValueError(f"{name} must be an integer >= {low}, got {value!r}")


def fly(
    controller=None,
    *,
    algorithm: int | str | None = None,
    scenario=None,
    x0: Sequence[float] | None = None,
    y_d: float | None = None,
    t_final: float | None = None,
    params: PVTOLParams = PVTOLParams(),
    conditions: Conditions = Conditions(),
    n_runs: int = 1,
    seed: int | None = 0,
    first_run: int = 0,
    substeps: int = 2,
    state_bound: float = 1e4,
    theta_bound: float = math.pi,
    controller_options: Mapping[str, Any] | None = None,
    accelerator: str = "auto",
) -> Flight:
    """Fly N runs (noise seeds) of a controller on the open-air plant (module docstring).

    Parameters
    ----------
    controller : control.NonlinearIOSystem, optional
        Any controller block reading the six states (and ``y_d``) and commanding f, tau
        (Algorithms 1-3, LQR, tracking). Default ``make_controller(algorithm, params=params,
        **controller_options)``.
    algorithm, scenario, x0, y_d, t_final :
        As in `pvtol_design.simulation.simulate.simulate`.
    params : PVTOLParams
        The vehicle (plant, and the estimators' model).
    conditions : Conditions
        Drag, wind, gust, sensors, estimator.
    n_runs, seed, first_run : int
        Runs first_run .. first_run + n_runs - 1 of `seed` (`run_generators`).
    substeps : int
        RK4 steps per sample period (default 2: at Ts = 0.01 s a noise-free flight agrees
        with `simulate`'s sampled-data RK45 at rtol 1e-11 to ~1e-12).
    state_bound, theta_bound : float
        A run is "diverged" when a state's magnitude exceeds `state_bound`, |theta|
        exceeds `theta_bound` (tumbled) or a state is not finite.
    accelerator : {"auto", "numba", "numpy"}
        The compiled loop of `pvtol_design.simulation.flight_kernel` (the same flight to
        rounding, ~1e-13) or this module's numpy loop; ``"auto"`` as
        `flight_kernel.resolve`: numba when it can compile the controller's law and the
        flight is compiled already or long enough to be worth compiling.

    Returns
    -------
    Flight
        Samples at t_k = k Ts for k Ts <= t_final; the estimator starts at the true
        initial state (the vehicle's start is known) with its stationary covariance.
    """
    from pvtol_design.controllers.algorithms import controller_info, make_controller
    from pvtol_design.simulation import flight_kernel

    if not isinstance(conditions, Conditions):
        raise TypeError(f"conditions must be a Conditions, got {type(conditions).__name__}")
    _check_runs(n_runs, first_run, substeps)
    if controller is None and algorithm is None and scenario is None:
        raise ValueError("give a controller, an algorithm or a scenario with an algorithm")
    if controller is None:
        from pvtol_design.simulation.scenarios import get_scenario, parse_algorithm

        if algorithm is None:
            algorithm = (scenario if not isinstance(scenario, str) else get_scenario(scenario)).algorithm
        controller = make_controller(parse_algorithm(algorithm), params=params, **dict(controller_options or {}))
    run = resolve_run(controller, scenario, x0, y_d, t_final)
    info = controller_info(controller)
    ts = conditions.period
    _check_mpc_flight(controller, ts, n_runs)
    n_samples = int(math.floor(run.t_final / ts + 1e-9))
    chosen = flight_kernel.resolve(accelerator, controller, estimator=conditions.estimator, samples=n_samples + 1,
                                   runs=n_runs)
    h = ts / substeps
    est = make_estimator(conditions, params)
    gust, noise = _draws(conditions, run_generators(seed, first_run, n_runs), n_samples, substeps, h)
    from pvtol_design.model import numeric

    winds, ends = _stage_winds(conditions.wind, np.arange(2 * n_samples * substeps + 1) * (h / 2), h)
    meas = conditions.measurements
    loop = flight_kernel.fly_compiled if chosen == "numba" else _fly_numpy
    parts = loop(
        controller, est, x0=np.asarray(run.x0, dtype=float), y_d=float(run.y_d), n_runs=n_runs, ts=ts,
        substeps=substeps, n_samples=n_samples, gust=gust, noise=noise, winds=winds[:, :, 0], ends=ends[:, :, 0],
        p_plant=numeric.open_air_param_vector(params, conditions.drag),
        c_mat=None if meas is None else np.asarray(meas.C, dtype=float),
        root=None if meas is None else meas.noise_root, state_bound=float(state_bound),
        theta_bound=float(theta_bound), check_singular=info is not None and info.divides_by_cos,
    )
    return Flight(np.arange(n_samples + 1) * ts, *parts, run.y_d, conditions, seed)


def _fly_numpy(controller, est, *, x0, y_d, n_runs, ts, substeps, n_samples, gust, noise, winds, ends, p_plant,
               c_mat, root, state_bound, theta_bound, check_singular):
    """`fly`'s numpy loop, all runs side by side (arguments as `flight_kernel.fly_compiled`'s):
    (states, estimates, commands, disturbances, outcome, t_end)."""
    from pvtol_design.model import numeric

    h = ts / substeps
    ctrl = _Controller(controller, n_runs, ts)
    kernel = numeric.open_air_rhs_kernel()
    winds, ends = winds[:, :, None], ends[:, :, None]
    x = np.repeat(x0[:, None], n_runs, axis=1)
    shape = (n_runs, len(STATES), n_samples + 1)
    states, estimates = np.full(shape, np.nan), np.full(shape, np.nan)
    commands = np.full((n_runs, len(INPUTS), n_samples + 1), np.nan)
    dist = np.full((n_runs, 3, n_samples + 1), np.nan)
    outcome = np.zeros(n_runs, dtype=np.int8)
    t_end = np.full(n_runs, n_samples * ts)
    state = None if est is None else est.start(x.copy())
    with np.errstate(all="ignore"):
        for k in range(n_samples + 1):
            t = k * ts
            alive = outcome == 0
            states[:, :, k] = x.T
            xhat = x if c_mat is None else c_mat @ x + root @ noise[k]
            if est is not None:
                xhat = est.correct(state, xhat)
            u = ctrl(t, xhat, y_d)
            estimates[:, :, k], commands[:, :, k] = xhat.T, u.T
            dist[:, :, k] = (winds[:, 2 * k * substeps] + (0.0 if gust is None else gust[k * substeps])).T
            stop = _stops(x, xhat, check_singular, state_bound, theta_bound) * alive
            outcome[stop > 0], t_end[stop > 0] = stop[stop > 0], t
            if k == n_samples or not np.any(outcome == 0):
                break
            if est is not None:
                est.predict(state, u)
            before = x
            for j in range(substeps):
                i = k * substeps + j
                held = 0.0 if gust is None else gust[i]
                x = _rk4(kernel, x, u, winds[:, 2 * i] + held, winds[:, 2 * i + 1] + held, ends[:, i] + held, h,
                         p_plant)
            x = np.where(outcome == 0, x, before)
    return states, estimates, commands, dist, outcome, t_end


def _stops(x, xhat, check_singular: bool, state_bound: float, theta_bound: float) -> np.ndarray:
    """Per run: 0 go on, 1 diverged (bound, tumble, non-finite), 2 singular (|theta_hat| >= pi/2)."""
    finite = np.all(np.isfinite(x), axis=0)
    diverged = ~finite | (np.max(np.abs(x), axis=0) > state_bound) | (np.abs(x[_THETA]) > theta_bound)
    code = diverged.astype(np.int8)
    if check_singular:
        singular = np.abs(xhat[_THETA]) >= math.pi / 2 - SINGULAR_MARGIN
        code = np.where(~diverged & singular, 2, code).astype(np.int8)
    return code


def _check_mpc_flight(controller, ts: float, n_runs: int) -> None:
    """An MPC flies at the period it was designed for; a batch of runs shares its block, whose
    memory of the last move (the thrust-rate limit) belongs to one run."""
    from pvtol_design.controllers.names import mpc_info

    mpc = mpc_info(controller)
    if mpc is None:
        return
    if not math.isclose(ts, mpc.sample_time, rel_tol=1e-12):
        raise ValueError(f"the flight computer's period {ts:g} s differs from the MPC's Ts = {mpc.sample_time:g} s")
    if n_runs > 1 and mpc.design.limits.thrust_rate is not None:
        raise ValueError("an MPC with a thrust-rate limit flies one run at a time (n_runs=1): its block keeps "
                         "the last move of one run")


def resolve_run(controller, scenario, x0, y_d, t_final):
    """The `Scenario` of a flight: the named or given one (default the controller's paper
    scenario), with x0, y_d, t_final overriding it."""
    from dataclasses import replace

    from pvtol_design.controllers.algorithms import controller_info
    from pvtol_design.simulation.scenarios import Scenario, get_scenario, paper_scenario

    base = get_scenario(scenario) if isinstance(scenario, str) else scenario
    if base is not None and not isinstance(base, Scenario):
        raise TypeError(f"scenario must be a Scenario or a name, got {type(base).__name__}")
    from pvtol_design.controllers.names import mpc_info

    info, mpc = controller_info(controller), mpc_info(controller)
    if base is None and (info is not None or mpc is not None):
        base = paper_scenario(info.algorithm if info is not None else mpc.kind)
    given = {k: v for k, v in {"x0": x0, "y_d": y_d, "t_final": t_final}.items() if v is not None}
    if base is None:
        missing = [k for k in ("x0", "y_d", "t_final") if k not in given]
        if missing:
            raise ValueError(f"give {', '.join(missing)} (or a scenario): the controller has no paper scenario")
        return Scenario("custom", None, x0, y_d, t_final)
    return replace(base, name=f"{base.name}-custom", **given) if given else base
