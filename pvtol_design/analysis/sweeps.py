"""Region-of-attraction maps and parameter-mismatch Monte Carlo of the PVTOL closed loop.

`basin` integrates a grid of initial conditions over two of the six states, `montecarlo`
a set of plants whose mass, inertia, arm length (and g) are drawn around the controller's
nominal model; both classify every run the same way (`classify`, criterion below) and
integrate the fused closed loop of `pvtol_design.simulation.fast` (the same plant and controller
blocks as `simulate`), many trajectories at once:

- ``accelerator="numba"``: the compiled RK45 of `integrate.make_compiled_rk45`, in
  parallel over trajectories on numba's threads;
- ``accelerator="numpy"``: `integrate.rk45_batch`, every trajectory a column of one numpy
  array, each with its own adaptive step.

Both copy scipy's RK45 step control, so they take the same steps and give the same
classification (up to rounding, which matters only for points on a basin boundary).

Scale-out: the runs are split into chunks (`chunk_size`); with ``executor=None`` they run
in this process (numba's threads already use every core), with any
`concurrent.futures.Executor` (a ``ProcessPoolExecutor``, or a dask.distributed
``Client(...).get_executor()``) each chunk is one task of `run_chunk`, a module-level
function whose argument (`Chunk`) holds only numbers and arrays: the worker rebuilds the
loop from the algorithm number, and the parameter rows carry every gain and plant value.

Classification (outcome codes `CONVERGED`, `DIVERGED`, `SINGULAR`, `UNDECIDED`)
--------------------------------------------------------------------------------
A run starts at its initial state and is integrated to ``t_final`` unless it stops first:

- **singular**: |theta| reached pi/2 (within `blocks.SINGULAR_MARGIN`) under a controller
  that divides by cos(theta) (Algorithms 2 and 3, eqs 32 and 42);
- **diverged**: a state left ``|s| <= state_bound`` or became non-finite, or
  ``|theta| > theta_bound`` (default pi: the vehicle has turned upside down; see Notes of
  `basin`);
- **converged**: it reached ``t_final`` and every plant state is within ``converge_tol`` of
  the hover equilibrium x = xdot = ydot = theta = thetadot = 0, y = y* (velocities
  included, so a run still moving at t_final is not converged). y* = y_d when the
  controller's model is the plant's; a mass or gravity mismatch shifts it
  (`hover_altitude`);
- **undecided**: it reached ``t_final`` without converging, or the solver's step fell
  below the resolution of t (`integrate.FAILED`) before any stop condition.

Singular takes precedence over diverged when both hold at the same step. The integration
is RK45 with scipy's step control at ``rtol``, ``atol`` (classification defaults
`CLASSIFY_RTOL` = 1e-6, `CLASSIFY_ATOL` = 1e-9: on the Algorithm 1 map the classification
is the same as at 1e-9, 1e-11, see the tests and ``benchmarks/``).
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import csv
import io
import math
import os
import sys
import time
from dataclasses import dataclass, replace
from functools import lru_cache
from numbers import Integral, Real
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from pvtol_design.model.blocks import SINGULAR_MARGIN
from pvtol_design.model.params import STATES, PVTOLParams, check_finite, check_positive
from pvtol_design.outputs.files import atomic_open
from pvtol_design.simulation import fast, integrate, light
from pvtol_design.simulation.compile_cache import Stop
from pvtol_design.simulation.outcome import time_grid

__all__ = [
    "OUTCOMES",
    "CONVERGED",
    "DIVERGED",
    "SINGULAR",
    "UNDECIDED",
    "METRIC_NAMES",
    "SPREAD_KEYS",
    "BasinResult",
    "MonteCarloResult",
    "Chunk",
    "basin",
    "montecarlo",
    "classify",
    "criterion_text",
    "draw_parameters",
    "run_chunk",
]

#: Outcome names, indexed by outcome code.
OUTCOMES: tuple[str, ...] = ("converged", "diverged", "singular", "undecided")
CONVERGED, DIVERGED, SINGULAR, UNDECIDED = range(4)

#: Default classification tolerances of the integration (see the module docstring).
CLASSIFY_RTOL = 1e-6
CLASSIFY_ATOL = 1e-9
#: Default distance to the equilibrium (every state) that counts as converged.
CONVERGE_TOL = 1e-3
#: Default bound on every state's magnitude.
STATE_BOUND = 1e4
#: Default bound on |theta| [rad] beyond which a run counts as diverged (tumbled).
THETA_BOUND = math.pi
#: Default number of runs per chunk.
CHUNK_SIZE = 1000

#: Plant parameters a Monte Carlo may vary (keys of `PVTOLParams`).
SPREAD_KEYS: tuple[str, ...] = ("mass", "gravity", "inertia", "arm_length")
DEFAULT_SPREAD: dict[str, float] = {"mass": 0.1, "inertia": 0.1, "arm_length": 0.1, "gravity": 0.0}
DISTRIBUTIONS: tuple[str, ...] = ("normal", "uniform")

#: Metrics of each converged Monte Carlo run (`pvtol_design.analysis.metrics` definitions): step
#: metrics of y towards the altitude it settles at, its steady-state error y_d - y(t_end),
#: and regulation metrics of x and theta towards 0.
METRIC_NAMES: tuple[str, ...] = (
    "y.rise_time",
    "y.settling_time",
    "y.overshoot",
    "y.steady_state_error",
    "x.peak_deviation",
    "x.settling_time",
    "x.iae",
    "theta.peak_deviation",
    "theta.settling_time",
    "theta.iae",
)

_THETA = STATES.index("theta")
_Y = STATES.index("y")


# ------------------------------------------------------------------------------- criterion


def criterion_text(
    *,
    t_final: float,
    converge_tol: float,
    state_bound: float,
    theta_bound: float,
    singular: bool,
    rtol: float,
    atol: float,
) -> str:
    """The classification criterion in words, with its numbers (see the module docstring)."""
    parts = [
        f"converged: at t = {t_final:g} s every state is within {converge_tol:g} of the hover equilibrium "
        "(x, xdot, ydot, theta, thetadot = 0, y = y*: y_d, shifted by a mass or gravity mismatch)",
        f"diverged: a state left |s| <= {state_bound:g} or became non-finite"
        + (f", or |theta| > {theta_bound:g} rad (tumbled)" if math.isfinite(theta_bound) else "")
        + f", before t = {t_final:g} s",
    ]
    if singular:
        parts.append(
            f"singular: |theta| reached pi/2 (within {SINGULAR_MARGIN:g} rad), where the controller divides by cos(theta)"
        )
    parts.append(
        f"undecided: none of these by t = {t_final:g} s (still moving), or the solver's step underflowed"
    )
    parts.append(f"RK45 with scipy's step control, rtol {rtol:g}, atol {atol:g}")
    return "; ".join(parts)


def classify(
    status: np.ndarray,
    final_state: np.ndarray,
    y_hover: np.ndarray | float,
    *,
    converge_tol: float,
) -> np.ndarray:
    """Outcome codes from integration status codes and final plant states.

    Parameters
    ----------
    status : ndarray of int, shape (N,)
        `integrate.OK`, `DIVERGED`, `SINGULAR` or `FAILED` per run (a theta-bound stop is
        DIVERGED).
    final_state : ndarray, shape (N, 6)
        Plant state where each run stopped, in `params.STATES` order.
    y_hover : float or ndarray, shape (N,)
        Altitude of each run's hover equilibrium (y_d when the controller's model is the
        plant's; see `hover_altitude`).
    converge_tol : float
        Largest distance of every state from the equilibrium that counts as converged.

    Returns
    -------
    ndarray of int8, shape (N,)
        `CONVERGED`, `DIVERGED`, `SINGULAR` or `UNDECIDED`.
    """
    status = np.asarray(status)
    final_state = np.asarray(final_state, dtype=float).reshape(status.size, len(STATES))
    target = np.zeros_like(final_state)
    target[:, _Y] = y_hover
    with np.errstate(invalid="ignore"):
        near = np.all(np.abs(final_state - target) <= converge_tol, axis=1)
    out = np.full(status.shape, UNDECIDED, dtype=np.int8)
    out[(status == integrate.OK) & near] = CONVERGED
    out[status == integrate.DIVERGED] = DIVERGED
    out[status == integrate.SINGULAR] = SINGULAR
    return out


def hover_altitude(
    loop: fast.FusedLoop, exts: np.ndarray, ps: np.ndarray, *, plant_offset: int = 0
) -> np.ndarray:
    """Altitude at which each run's closed loop rests with x = theta = 0 and no motion.

    Parameters
    ----------
    loop : fast.FusedLoop
        The closed loop (input ``y_d``).
    exts : ndarray, shape (N, n_in)
        External inputs of each run (``y_d``).
    ps : ndarray, shape (N, P)
        Parameter rows of each run.
    plant_offset : int
        Index of the plant's first state in the loop's state.

    Returns
    -------
    ndarray, shape (N,)
        y* such that the loop's right-hand side vanishes at (x, xdot, y, ydot, theta,
        thetadot) = (0, 0, y*, 0, 0, 0); y_d for a run whose loop has no such rest point.

    Notes
    -----
    When the controller's model is the plant's, y* = y_d. Under a mass or gravity mismatch
    the altitude loops of eqs 17, 32, 42, u2 = m0 (-y_kd ydot - y_kp (y - y_d)) + m0 g0,
    balance the weight m g at y* = y_d + (m0 g0 - m g) / (m0 y_kp), so a mismatched plant
    converges to a shifted hover. y* is found by secant steps on the vertical
    acceleration (exact in one step when it is affine in y, as for the paper's laws) and
    accepted when every derivative is below 1e-9 there.
    """
    index = loop.input_labels.index("y_d")
    exts = np.asarray(exts, dtype=float)
    ps = np.asarray(ps, dtype=float)
    y_d = exts[:, index].copy()
    n_states = len(loop.state_labels)
    ydot = plant_offset + STATES.index("ydot")

    def derivatives(y):
        state = np.zeros((n_states, y.size))
        state[plant_offset + _Y] = y
        with np.errstate(all="ignore"):
            e = exts.T
            if loop.held:  # a sampled-data loop: at an equilibrium the held command is the law's
                e = np.vstack([e, np.zeros((len(loop.held), y.size))])
                e[exts.shape[1]:] = np.asarray(loop.command(0.0, state, e, ps.T), dtype=float).reshape(len(loop.held), -1)
            return np.asarray(loop.rhs(0.0, state, e, ps.T), dtype=float).reshape(n_states, y.size)

    y0, y1 = y_d.copy(), y_d + 1.0
    a0, a1 = derivatives(y0)[ydot], derivatives(y1)[ydot]
    for _ in range(50):
        with np.errstate(all="ignore"):
            step = np.where((a1 != a0) & np.isfinite(a1 - a0), a1 * (y1 - y0) / (a1 - a0), 0.0)
        if np.all((step == 0) | ~np.isfinite(step)):
            break
        step = np.where(np.isfinite(step), step, 0.0)
        y0, a0 = y1, a1
        y1 = y1 - step
        a1 = derivatives(y1)[ydot]
        if np.all(np.abs(a1) <= 1e-14):
            break
    with np.errstate(invalid="ignore"):
        rest = np.all(np.abs(derivatives(y1)) <= 1e-9, axis=0) & np.isfinite(y1)
    return np.where(rest, y1, y_d)


def _counts(outcome: np.ndarray) -> dict[str, int]:
    codes = np.bincount(np.asarray(outcome, dtype=np.int64).reshape(-1), minlength=len(OUTCOMES))
    return {name: int(codes[k]) for k, name in enumerate(OUTCOMES)}


# ----------------------------------------------------------------------- loops and workers


@dataclass(frozen=True)
class _LoopSpec:
    """What a worker needs to rebuild a loop made of `make_plant` and `make_controller` blocks."""

    algorithm: int | str
    plant_name: str
    controller_name: str
    param_labels: tuple[str, ...]
    actuator: Any = None  # an actuator.ActuatorSpec of static limits, or None
    hold: str | None = None  # the controller's name when it runs sampled-data (fast.fuse(hold=))


@lru_cache(maxsize=16)
def _loop_from_spec(spec: _LoopSpec) -> fast.FusedLoop:
    """The fused loop of `spec` (cached per process: numba compiles it once per worker)."""
    if spec.actuator is None and spec.hold is None and spec.algorithm in (1, 2, 3) and spec.plant_name == light.PLANT_NAME:
        recorded = light.load_loop(spec.algorithm)  # no python-control in the worker
        if recorded is not None and recorded.param_labels == spec.param_labels:
            return recorded
    from pvtol_design.controllers.algorithms import make_controller
    from pvtol_design.model.plant import make_plant
    from pvtol_design.simulation.closed_loop import closed_loop

    # The tuning values do not matter: every parameter comes with the chunk's rows.
    options = {"gains": (1.0, 1.0, 1.0, 1.0)} if spec.algorithm == 1 else {}
    controller = make_controller(spec.algorithm, name=spec.controller_name, **options)
    actuator = None if spec.actuator is None else spec.actuator.block()
    loop = fast.fuse(closed_loop(make_plant(name=spec.plant_name), controller, actuator=actuator), hold=spec.hold)
    if loop.param_labels != spec.param_labels:
        raise RuntimeError("the rebuilt loop's parameter layout differs from the caller's")
    return loop


@dataclass(frozen=True, eq=False)
class Chunk:
    """One task of a sweep: some runs of one loop, and how to integrate and classify them.

    Only numbers, strings and arrays, so that it pickles for any executor.
    """

    spec: _LoopSpec | None
    x0s: np.ndarray  # (N, n) loop initial states
    exts: np.ndarray  # (N, n_in) external inputs (y_d)
    ps: np.ndarray  # (N, P) parameter rows
    t_final: float
    rtol: float
    atol: float
    state_bound: float
    theta_bound: float
    converge_tol: float
    y_d: np.ndarray  # (N,) altitude reference
    y_hover: np.ndarray  # (N,) altitude of the hover equilibrium (target of "converged")
    accelerator: str  # "numba" or "numpy" (resolved)
    plant_offset: int  # index of the plant's first state in the loop state
    max_step: float = math.inf  # largest solver step (finite with a limiting actuator)
    threads: int | None = None  # numba threads for this task (None: numba's default)
    metric_times: np.ndarray | None = None  # output times for the metrics of converged runs
    sample_time: float | None = None  # sampled-data controller period [s] (None: continuous)
    delay: float = 0.0  # and its delay [s]


@dataclass(frozen=True, eq=False)
class _ChunkResult:
    outcome: np.ndarray  # (N,) int8
    t_end: np.ndarray  # (N,)
    final_state: np.ndarray  # (N, 6) plant states
    metrics: np.ndarray | None  # (N, len(METRIC_NAMES)), nan where not computed
    compile_time: float


def _tumble_stop(theta_index: int, theta_bound: float) -> tuple[Stop, ...]:
    """A sweep's extra stop: |theta| > theta_bound is a tumble (`DIVERGED`)."""
    return (Stop(theta_index, float(theta_bound), integrate.DIVERGED, inclusive=False),)


def _compiled(loop: fast.FusedLoop, theta_index: int, theta_bound: float):
    """The loop's compiled integrators (`FusedLoop.compiled`) that also stop at |theta| > theta_bound.

    When the loop is singular at |theta| = pi/2 and the bound lies beyond that, the bound
    never fires first, and the loop's own compiled integrators (shared with `simulate`)
    are used.
    """
    singular = loop.singular_state
    if singular is not None and singular == theta_index and theta_bound >= fast.SINGULAR_LIMIT:
        return loop.compiled()
    return loop.compiled(_tumble_stop(theta_index, theta_bound))


def _sampled_rows(loop, chunk, x0s, exts, ps, theta_index):
    """Final states, stop times and codes of sampled-data runs on the numpy path, row by row."""
    check = loop.stop_check(_tumble_stop(theta_index, chunk.theta_bound))
    t_eval = np.array([0.0, float(chunk.t_final)])
    y_end, t_end = np.empty_like(x0s), np.empty(x0s.shape[0])
    status = np.empty(x0s.shape[0], dtype=np.int64)
    for r in range(x0s.shape[0]):
        ys, _, n_out, t_end[r], status[r], y_end[r] = fast.sampled_numpy(
            loop, x0s[r], t_eval, exts[r], ps[r], chunk.rtol, chunk.atol, chunk.state_bound, chunk.max_step,
            chunk.sample_time, chunk.delay, check=lambda y: int(check(y[:, None])[0]), final=True,
        )
    return y_end, t_end, status


def _warm_up(compiled, function: str, *args) -> float:
    """Call a compiled integrator once on a trivial input; the seconds it took (compile or load).

    Only the first call per process and function does anything: later ones return 0.
    """
    if getattr(compiled.module, function).signatures:
        return 0.0
    start = time.perf_counter()
    compiled.call(function, *args)
    return time.perf_counter() - start


def _execute(loop: fast.FusedLoop, chunk: Chunk) -> _ChunkResult:
    """Integrate and classify one chunk with `loop` (in this process)."""
    theta_index = chunk.plant_offset + _THETA
    plant = slice(chunk.plant_offset, chunk.plant_offset + len(STATES))
    x0s = np.ascontiguousarray(chunk.x0s, dtype=float)
    exts = np.ascontiguousarray(chunk.exts, dtype=float)
    ps = np.ascontiguousarray(chunk.ps, dtype=float)
    # rtol, atol, bound, max_step: all given as floats, so that numba reuses the signature
    # `fast.integrate_dense` / `integrate_many` compile (an omitted default is another type)
    scalars = (float(chunk.rtol), float(chunk.atol), float(chunk.state_bound), float(chunk.max_step))
    compile_time = 0.0
    dense = None
    if chunk.accelerator == "numba":
        import numba

        if chunk.threads is not None:
            numba.set_num_threads(min(int(chunk.threads), numba.config.NUMBA_NUM_THREADS))
        compiled = _compiled(loop, theta_index, chunk.theta_bound)
        if chunk.sample_time is not None:
            sampling = (float(chunk.sample_time), float(chunk.delay), len(loop.held))
            compile_time += _warm_up(compiled, "batch_sampled", x0s[:1].copy(), 0.0, exts[:1].copy(), ps[:1].copy(),
                                     *scalars, *sampling)
            y_end, t_end, status = compiled.call("batch_sampled", x0s, float(chunk.t_final), exts, ps, *scalars, *sampling)
        else:
            compile_time += _warm_up(compiled, "batch", x0s[:1].copy(), 0.0, exts[:1].copy(), ps[:1].copy(), *scalars)
            y_end, t_end, status = compiled.call("batch", x0s, float(chunk.t_final), exts, ps, *scalars)
        dense = compiled
    elif chunk.sample_time is not None:
        y_end, t_end, status = _sampled_rows(loop, chunk, x0s, exts, ps, theta_index)
    else:
        y_end, t_end, status = integrate.rk45_batch(
            loop.rhs, x0s.T, float(chunk.t_final), args=(exts.T, ps.T), rtol=chunk.rtol,
            atol=chunk.atol, check=loop.stop_check(_tumble_stop(theta_index, chunk.theta_bound)),
            bound=chunk.state_bound, max_step=float(chunk.max_step),
        )
        y_end = y_end.T
    final_state = np.ascontiguousarray(y_end[:, plant])
    outcome = classify(status, final_state, chunk.y_hover, converge_tol=chunk.converge_tol)
    metrics = None
    if chunk.metric_times is not None:
        times = np.ascontiguousarray(chunk.metric_times, dtype=float)
        metrics = np.full((outcome.size, len(METRIC_NAMES)), np.nan)
        rows = np.flatnonzero(outcome == CONVERGED)
        if rows.size and dense is not None:
            compile_time += _warm_up(dense, "dense", x0s[0].copy(), times[:2].copy(), exts[0].copy(), ps[0].copy(), *scalars)
        records = _dense_numba(dense, rows, x0s, times, exts, ps, scalars, plant) if dense is not None else \
            _dense_numpy(loop, chunk, rows, x0s, times, exts, ps, plant)
        for r, (n_out, states) in zip(rows, records, strict=False):
            metrics[r] = _run_metrics(times[:n_out], states[:n_out], float(chunk.y_d[r]), float(chunk.y_hover[r]))
    return _ChunkResult(outcome, np.asarray(t_end, dtype=float), final_state, metrics, compile_time)


#: Trajectories re-run together for metrics on the numpy path (memory: this many x the
#: output samples x 6 states x 8 bytes, 115 MB for 1500 s at dt = 0.01 s).
METRIC_BATCH = 16


def _dense_numba(compiled, rows, x0s, times, exts, ps, scalars, plant):
    """(n_out, plant states) of each converged run, one compiled dense run at a time."""
    for r in rows:
        ys, n_out, _, _ = compiled.call("dense", x0s[r], times, exts[r], ps[r], *scalars)
        yield n_out, ys[:, plant]


def _dense_numpy(loop, chunk, rows, x0s, times, exts, ps, plant):
    """(n_out, plant states) of each converged run: numpy batches of `METRIC_BATCH` runs.

    The same RK45 steps as the classification run, with scipy's interpolant at `times`
    (`integrate.DenseOutput`): one vectorized pass per batch instead of one Python-level
    solve_ivp per run (which cost ~2.6 s per 1500 s run).
    """
    for start in range(0, rows.size, METRIC_BATCH):
        part = rows[start : start + METRIC_BATCH]
        out = integrate.DenseOutput(times, part.size, range(plant.start, plant.stop))
        integrate.rk45_batch(
            loop.rhs, x0s[part].T, float(times[-1]), args=(exts[part].T, ps[part].T), rtol=chunk.rtol,
            atol=chunk.atol, check=loop.stop_check(), bound=chunk.state_bound,
            max_step=float(chunk.max_step), dense=out,
        )
        for j in range(part.size):
            yield int(out.n_out[j]), out.values[:, :, j]


def _run_metrics(t: np.ndarray, states: np.ndarray, y_d: float, y_hover: float) -> np.ndarray:
    """`METRIC_NAMES` of one converged run (the definitions of `pvtol_design.analysis.metrics`).

    y is a step from 0 (as `metrics.response_metrics`) to the altitude it settles at,
    `y_hover`; its steady-state error is y_d - y(t_end), the offset a model mismatch leaves.
    """
    from pvtol_design.analysis.metrics import regulation_metrics, step_metrics

    values = {"y.steady_state_error": y_d - float(states[-1, _Y])}
    try:
        step = step_metrics(t, states[:, _Y], y_final=y_hover)
        values.update({f"y.{k}": getattr(step, k) for k in ("rise_time", "settling_time", "overshoot")})
    except ValueError:  # no step to measure (y_hover = 0) or too short a record: undefined
        pass
    for name in ("x", "theta"):
        try:
            reg = regulation_metrics(t, states[:, STATES.index(name)])
        except ValueError:
            continue
        values.update({f"{name}.{k}": getattr(reg, k) for k in ("peak_deviation", "settling_time", "iae")})
    return np.array([values.get(name, np.nan) for name in METRIC_NAMES], dtype=float)


def run_chunk(chunk: Chunk) -> _ChunkResult:
    """Worker function of a sweep: rebuild the loop from ``chunk.spec`` and run the chunk.

    A module-level function of a picklable argument, so that any
    `concurrent.futures.Executor` (processes, dask) can run it.
    """
    if chunk.spec is None:
        raise ValueError("this chunk's loop cannot be rebuilt in a worker (its controller is not from make_controller)")
    return _execute(_loop_from_spec(chunk.spec), chunk)


# ---------------------------------------------------------------------- the sweep machinery


@dataclass(frozen=True)
class _Setup:
    loop: fast.FusedLoop
    spec: _LoopSpec | None
    algorithm: int | None
    plant_offset: int
    params: np.ndarray  # the loop's parameter vector
    nominal: PVTOLParams  # the controller's nominal model
    plant_index: tuple[int, ...]  # indices of the plant's mass, gravity, inertia, arm_length in params
    max_step: float = math.inf  # largest solver step (see simulate's max_step)
    controller: Any = None  # the controller block
    actuator: Any = None  # the actuator block, or None
    actuator_offset: int = 0  # index of the actuator's first state in the loop state
    sample_time: float | None = None  # sampled-data controller period [s]
    delay: float = 0.0


def _setup(controller: Any, params: PVTOLParams, controller_options: Mapping | None, actuator: Any = None,
           sample_time: float | None = None, delay: float = 0.0) -> _Setup:
    """Build the closed loop of `make_plant(params)`, the controller (or algorithm) and the actuator.

    `actuator` is None or an `actuator.ActuatorSpec`; with a gimbal rate or servo lag the
    actuator has states, which each run starts at rest on its first command (`_start_actuator`).
    """
    if actuator is None and sample_time is None and isinstance(params, PVTOLParams):
        quick = _quick_setup(controller, params, dict(controller_options or {}))
        if quick is not None:
            return quick
    from pvtol_design.controllers.algorithms import PARAM_PREFIX, controller_info, make_controller, parse_algorithm
    from pvtol_design.model.actuator import ActuatorSpec
    from pvtol_design.model.plant import PLANT_PARAM_KEYS, make_plant
    from pvtol_design.simulation.closed_loop import closed_loop
    from pvtol_design.simulation.simulate import ACTUATOR_MAX_STEP

    if not isinstance(params, PVTOLParams):
        raise TypeError(f"params must be a PVTOLParams, got {type(params).__name__}")
    options = dict(controller_options or {})
    if isinstance(controller, (Integral, str)) and not isinstance(controller, bool):
        block = make_controller(parse_algorithm(controller), params=params, **options)
    elif options:
        raise ValueError("controller_options apply only when the controller is given as an algorithm number")
    elif hasattr(controller, "output_labels") and hasattr(controller, "params"):
        block = controller
    else:
        raise TypeError(f"controller must be 1, 2, 3 or a controller block, got {controller!r}")
    actuator_block, max_step = None, math.inf
    if actuator is not None:
        if not isinstance(actuator, ActuatorSpec):
            raise TypeError(f"actuator must be an ActuatorSpec, got {type(actuator).__name__}")
        actuator_block = actuator.block(params)
        if actuator.active:
            max_step = ACTUATOR_MAX_STEP
    plant = make_plant(params)
    system = closed_loop(plant, block, actuator=actuator_block)
    hold = None if sample_time is None else block.name
    loop = fast.fuse(system, hold=hold)
    if not loop.native:
        raise ValueError(
            "sweeps need blocks made by pvtol_design (the controller has no native kernel): "
            "simulate it trajectory by trajectory instead (the MPCs: analysis.mpc_sweeps.mpc_basin, mpc_montecarlo)"
        )
    info = controller_info(block)
    offsets, start = {}, 0
    for sys_ in system.syslist:
        offsets[id(sys_)] = start
        start += sys_.nstates
    offset = offsets[id(plant)]
    actuator_offset = offsets.get(id(actuator_block), 0)
    spec = None
    nominal = params
    if info is not None:
        spec = _LoopSpec(info.algorithm, plant.name, block.name, loop.param_labels, actuator, hold)
        nominal = PVTOLParams(**{k: block.params[PARAM_PREFIX + k] for k in SPREAD_KEYS})
    plant_idx = tuple(loop.param_labels.index(f"{plant.name}.{key}") for key in PLANT_PARAM_KEYS)
    if hold is None:
        light.remember(loop)  # later processes sweep this loop without python-control (`_quick_setup`)
    return _Setup(
        loop, spec, info.algorithm if info else None, offset, loop.param_vector(), nominal, plant_idx, max_step,
        block, actuator_block, actuator_offset, sample_time, delay,
    )


def _quick_setup(controller: Any, params: PVTOLParams, options: dict) -> _Setup | None:
    """`_setup` of Algorithm 1, 2 or 3 without an actuator from the loop's record (no python-control).

    None when the controller is not given by number, or the record is not cached yet
    (`pvtol_design.simulation.light`); the full `_setup` then builds the blocks and records it.
    """
    from pvtol_design.controllers.algorithms import controller_params
    from pvtol_design.controllers.names import parse_algorithm
    from pvtol_design.model.plant import PLANT_PARAM_KEYS

    if isinstance(controller, bool) or not isinstance(controller, (Integral, str)):
        return None
    algorithm = parse_algorithm(controller)
    if algorithm not in (1, 2, 3) or not set(options) <= {
        "poles",
        "gains",
        "y_gains",
        "a",
        "b",
        "kp",
        "damping",
        "c",
        "x_weight",
    }:
        return None
    loop = light.load_loop(algorithm)
    if loop is None:
        return None
    plant_name, controller_name = light.PLANT_NAME, f"alg{algorithm}_controller"
    values = {plant_name: params.as_dict(), controller_name: controller_params(algorithm, params=params, **options)}
    try:
        p = np.array([values[b][k] for b, k in (label.split(".", 1) for label in loop.param_labels)], dtype=float)
    except KeyError:
        return None
    loop = replace(loop, params=p)
    spec = _LoopSpec(algorithm, plant_name, controller_name, loop.param_labels, None)
    plant_idx = tuple(loop.param_labels.index(f"{plant_name}.{key}") for key in PLANT_PARAM_KEYS)
    return _Setup(loop, spec, algorithm, 0, p, params, plant_idx)


def _start_actuator(setup: _Setup, x0s: np.ndarray, y_d: float) -> None:
    """Set a dynamic actuator's states in `x0s` (in place): at rest on each run's first command."""
    if setup.actuator is None or not setup.actuator.nstates:
        return
    from pvtol_design.simulation.scenarios import Scenario
    from pvtol_design.simulation.simulate import _actuator_start

    off, n = setup.plant_offset, len(STATES)
    for row in x0s:
        run = Scenario("sweep", None, tuple(row[off : off + n]), y_d, 1.0)
        row[setup.actuator_offset : setup.actuator_offset + setup.actuator.nstates] = _actuator_start(
            setup.actuator, setup.controller, run
        )


def _chunk_size(chunk_size: object, n_runs: int) -> int:
    if chunk_size is None:
        return min(CHUNK_SIZE, max(n_runs, 1))
    if isinstance(chunk_size, bool) or not isinstance(chunk_size, Integral) or chunk_size < 1:
        raise ValueError(f"chunk_size must be a positive integer, got {chunk_size!r}")
    return int(chunk_size)


def _check_executor(executor: object) -> None:
    if executor is not None and not isinstance(executor, concurrent.futures.Executor) and not hasattr(executor, "submit"):
        raise TypeError(f"executor must be a concurrent.futures.Executor, got {type(executor).__name__}")


def _run_sweep(
    setup: _Setup,
    x0s: np.ndarray,
    exts: np.ndarray,
    ps: np.ndarray,
    *,
    t_final: float,
    rtol: float,
    atol: float,
    state_bound: float,
    theta_bound: float,
    converge_tol: float,
    accelerator: str,
    executor: Any,
    chunk_size: int | None,
    progress: bool | None,
    metric_times: np.ndarray | None = None,
    shuffle: bool = True,
    checkpoint: Any = None,
) -> tuple[_ChunkResult, float, float]:
    """Run every row through chunks (in order, or through `executor`); results in row order.

    Rows are shuffled by a fixed permutation before chunking, so that chunks (and numba's
    threads within one) get similar mixes of short and long runs. Returns the merged
    result, the wall time [s] and the compile time [s] (summed over workers). In this
    process the wall time excludes compilation; with an executor it includes the
    workers' (which overlaps other work).
    """
    from tqdm import tqdm  # the text bar: works in a terminal and in a notebook without widgets

    n_runs = x0s.shape[0]
    size = _chunk_size(chunk_size, n_runs)
    y_d = exts[:, setup.loop.input_labels.index("y_d")]
    y_hover = hover_altitude(setup.loop, exts, ps, plant_offset=setup.plant_offset)
    order = np.random.default_rng(0).permutation(n_runs) if shuffle else np.arange(n_runs)
    pieces = [order[i : i + size] for i in range(0, n_runs, size)]
    if executor is not None and setup.spec is None:
        raise ValueError(
            "an executor needs a controller made by make_controller (or an algorithm number): "
            "its workers rebuild the loop"
        )

    def chunk_of(rows):
        return Chunk(
            spec=setup.spec, x0s=x0s[rows], exts=exts[rows], ps=ps[rows], t_final=t_final,
            rtol=rtol, atol=atol, state_bound=state_bound, theta_bound=theta_bound,
            converge_tol=converge_tol, y_d=y_d[rows], y_hover=y_hover[rows], accelerator=accelerator,
            plant_offset=setup.plant_offset, max_step=setup.max_step,
            threads=None if executor is None else 1, metric_times=metric_times,
            sample_time=setup.sample_time, delay=setup.delay,
        )

    if progress is None:
        progress = len(pieces) > 1 and sys.stderr.isatty()
    outcome = np.empty(n_runs, dtype=np.int8)
    t_end = np.empty(n_runs)
    final_state = np.empty((n_runs, len(STATES)))
    metrics = None if metric_times is None else np.empty((n_runs, len(METRIC_NAMES)))
    compile_time = 0.0

    def store(rows, result: _ChunkResult):
        outcome[rows] = result.outcome
        t_end[rows] = result.t_end
        final_state[rows] = result.final_state
        if metrics is not None:
            metrics[rows] = result.metrics

    if checkpoint is not None:  # (path, the caller's description): open or resume it
        from pvtol_design.analysis import checkpoint as ckpt

        path, describe = checkpoint
        fields = dict(describe)  # the caller's arguments first: a difference is named by them
        for key, value in dict(
            t_final=t_final, rtol=rtol, atol=atol, state_bound=state_bound, theta_bound=theta_bound,
            converge_tol=converge_tol, accelerator=accelerator, chunk_size=size, runs=n_runs,
            sample_time=setup.sample_time, delay=setup.delay, max_step=setup.max_step,
            loop=ckpt.digest(np.frombuffer(setup.loop.source.encode(), dtype=np.uint8)),
            initial_states=ckpt.digest(x0s), inputs=ckpt.digest(exts), parameters=ckpt.digest(ps),
            metric_times=None if metric_times is None else ckpt.digest(metric_times),
        ).items():
            fields.setdefault(key, value)
        checkpoint = ckpt.Checkpoint(path, ckpt.fingerprint(**fields))
    start = time.perf_counter()
    finished = checkpoint.finished if checkpoint is not None else {}
    with tqdm(total=n_runs, unit="run", disable=not progress, file=sys.stderr) as bar:

        def done(i, result):
            nonlocal compile_time
            if checkpoint is not None and i not in finished:
                checkpoint.record(i, result)
            compile_time += result.compile_time
            store(pieces[i], result)
            bar.update(pieces[i].size)

        for i in sorted(finished):  # resumed: these chunks need no work
            done(i, _stored_result(finished[i]))
        todo = [i for i in range(len(pieces)) if i not in finished]
        if executor is None:
            for i in todo:
                done(i, _execute(setup.loop, chunk_of(pieces[i])))
        else:
            _run_on_executor(executor, todo, lambda i: chunk_of(pieces[i]), done)
    wall = time.perf_counter() - start
    if executor is None:
        wall -= compile_time
    return _ChunkResult(outcome, t_end, final_state, metrics, compile_time), wall, compile_time




#: How many times a sweep replaces a process pool whose worker died before it gives up.
MAX_RESPAWNS = 2


def _stored_result(entry: dict) -> _ChunkResult:
    """A chunk's results as read back from a checkpoint (the same values, bit for bit)."""
    return _ChunkResult(entry["outcome"].astype(np.int8), entry["t_end"], entry["final_state"], entry["metrics"], 0.0)


def _run_on_executor(executor, todo: list[int], chunk_of, done) -> None:
    """Run chunks `todo` on `executor`; after a worker death, respawn and rerun what is left.

    A `concurrent.futures.process.BrokenProcessPool` fails every pending chunk; an executor
    with a ``respawn()`` method (`ProcessPool`) is then replaced and the unfinished chunks
    rerun, at most `MAX_RESPAWNS` times; other executors (dask retries on its own) or one
    more death raise RuntimeError. Finished chunks have been passed to `done` (and so to the
    checkpoint) by then.
    """
    from concurrent.futures.process import BrokenProcessPool

    pending, respawns = list(todo), 0
    while pending:
        futures = {executor.submit(run_chunk, chunk_of(i)): i for i in pending}
        pending = []
        for future in concurrent.futures.as_completed(futures):
            try:
                result = future.result()
            except BrokenProcessPool:
                pending.append(futures[future])
                continue
            done(futures[future], result)
        if pending:
            respawn = getattr(executor, "respawn", None)
            if respawn is None or respawns >= MAX_RESPAWNS:
                raise RuntimeError(
                    f"a worker process died and {len(pending)} chunk(s) could not be run "
                    f"(after {respawns} respawn(s)); the finished chunks are kept in the checkpoint, if any"
                )
            respawns += 1
            executor = respawn()


@contextlib.contextmanager
def _sigint_ignored():
    """SIGINT ignored inside the block (main thread only), so that processes spawned in it
    start with it ignored: a terminal's Ctrl-C reaches the whole process group, and a worker
    interrupted in its start-up imports would print a traceback."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


class _ClosedPool:
    """What a terminated `ProcessPool` holds: shutting it down again does nothing."""

    def submit(self, *args, **kwargs):
        raise RuntimeError("this process pool was terminated")

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        return None


class ProcessPool(concurrent.futures.Executor):
    """A process pool (spawned workers) that a sweep can replace when a worker dies (``respawn``)."""

    def __init__(self, max_workers: int) -> None:
        self.max_workers = int(max_workers)
        self._pool = self._new()

    def _new(self):
        import multiprocessing

        return concurrent.futures.ProcessPoolExecutor(
            max_workers=self.max_workers, mp_context=multiprocessing.get_context("spawn")
        )

    def submit(self, fn, /, *args, **kwargs):
        with _sigint_ignored():  # workers start here: they inherit Ctrl-C ignored (see `terminate`)
            return self._pool.submit(fn, *args, **kwargs)

    def terminate(self) -> None:
        """Stop every worker now (SIGTERM) and drop the pool: after Ctrl-C, which the workers
        ignore (the parent handles it, keeping the checkpoint), no chunk runs on."""
        import gc

        processes = getattr(self._pool, "_processes", None) or {}  # the stdlib pool's workers
        for process in list(processes.values()):
            with contextlib.suppress(Exception):
                process.terminate()
        self._pool.shutdown(wait=True, cancel_futures=True)  # quick: the workers are gone
        del processes
        self._pool = _ClosedPool()
        gc.collect()  # the pool's queues release their semaphores now, not at interpreter exit

    def respawn(self) -> "ProcessPool":
        """Drop the broken pool and start a new one; returns self."""
        self._pool.shutdown(wait=False, cancel_futures=True)
        self._pool = self._new()
        return self

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        self._pool.shutdown(wait=wait, cancel_futures=cancel_futures)


def _check_options(t_final, converge_tol, state_bound, theta_bound, rtol, atol, accelerator, loop):
    t_final = check_positive("t_final", t_final)
    converge_tol = check_positive("converge_tol", converge_tol)
    state_bound = check_positive("state_bound", state_bound)
    if isinstance(theta_bound, bool) or not isinstance(theta_bound, Real) or not theta_bound > 0:
        raise ValueError(f"theta_bound must be a positive number (inf for none), got {theta_bound!r}")
    rtol = check_positive("rtol", rtol)
    atol = check_positive("atol", atol)
    accelerator = fast.resolve_accelerator(accelerator, loop)
    return t_final, converge_tol, state_bound, float(theta_bound), rtol, atol, accelerator


def _state_vector(name: str, values: object) -> np.ndarray:
    if isinstance(values, (str, bytes)):
        raise TypeError(f"{name} must be a sequence of {len(STATES)} numbers, got {values!r}")
    try:
        items = list(values)  # type: ignore[call-overload]
    except TypeError:
        raise TypeError(f"{name} must be a sequence of {len(STATES)} numbers, got {values!r}") from None
    if len(items) != len(STATES):
        raise ValueError(f"{name} must have {len(STATES)} entries ({', '.join(STATES)}), got {len(items)}")
    return np.array([check_finite(f"{name}[{s}]", v) for s, v in zip(STATES, items, strict=False)])


def _default_y_d(algorithm: int | None, y_d: object) -> float:
    if y_d is not None:
        return check_finite("y_d", y_d)
    if algorithm is None:
        raise ValueError("give y_d: the controller has no paper scenario")
    from pvtol_design.simulation.scenarios import paper_scenario

    return paper_scenario(algorithm).y_d


#: Default duration [s] of a basin run for a controller without a paper scenario.
BASIN_T_FINAL = 30.0


def _default_t_final(algorithm: int | None, t_final: object) -> object:
    """`t_final`, or when it is None the paper scenario's duration of `algorithm` (`BASIN_T_FINAL`
    for a controller without one)."""
    if t_final is not None:
        return t_final
    if algorithm is None:
        return BASIN_T_FINAL
    from pvtol_design.simulation.scenarios import paper_scenario

    return paper_scenario(algorithm).t_final


def _atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    path = Path(path)
    if not path.parent.is_dir():
        raise FileNotFoundError(f"directory {str(path.parent)!r} does not exist")
    with atomic_open(path, "w") as handle:
        handle.write(text)
    return path


def _failure_dict(failures: tuple) -> dict[str, Any]:
    """``{"solver_failures": [{"run": i, "message": ...}]}`` when an MPC step failed, else {}."""
    return {"solver_failures": [{"run": int(i), "message": str(m)} for i, m in failures]} if failures else {}


def _json_float(value: float) -> float | None:
    value = float(value)
    return value if math.isfinite(value) else None


# ----------------------------------------------------------------------------------- basin


@dataclass(frozen=True, eq=False)
class BasinResult:
    """A region-of-attraction map: the outcome of every initial condition of a grid.

    Attributes
    ----------
    names : (str, str)
        The two varied states.
    values : (ndarray, ndarray)
        Their grid values, shapes (n1,) and (n2,).
    outcome : ndarray of int8, shape (n1, n2)
        Outcome code (index into `OUTCOMES`) of the run from ``names[0] = values[0][i]``,
        ``names[1] = values[1][j]``.
    t_end : ndarray, shape (n1, n2)
        Time [s] at which each run stopped (t_final unless diverged or singular).
    final_state : ndarray, shape (n1, n2, 6)
        Plant state where each run stopped.
    counts : dict
        Number of runs per outcome name.
    criterion : str
        The classification criterion with its numbers.
    base_state : tuple of 6 floats
        The initial state of every run before the two varied entries are set.
    y_d, t_final : float
        Altitude reference [m] and duration [s].
    algorithm : int or None
        The controller's algorithm, None for another controller.
    accelerator : str
        ``"numba"`` or ``"numpy"``.
    elapsed : float
        Wall time [s] of the integrations, excluding numba compilation in this process
        (with an executor: including the workers' start-up and compilation).
    compile_time : float
        Seconds spent compiling numba code (0 when already compiled; with an executor,
        summed over the workers' tasks).
    """

    names: tuple[str, str]
    values: tuple[np.ndarray, np.ndarray]
    outcome: np.ndarray
    t_end: np.ndarray
    final_state: np.ndarray
    counts: dict[str, int]
    criterion: str
    base_state: tuple[float, ...]
    y_d: float
    t_final: float
    algorithm: int | str | None
    accelerator: str
    elapsed: float
    compile_time: float
    failures: tuple = ()  # (run, message) of MPC steps whose QP or NLP failed (`analysis.mpc_sweeps`)
    actuator: Any = None  # the actuator.ActuatorSpec in the loop (None: ideal), for the figure's title

    @property
    def n_runs(self) -> int:
        """Number of grid points."""
        return int(self.outcome.size)

    @property
    def sims_per_second(self) -> float:
        """Runs per second of wall time, compilation excluded."""
        return self.n_runs / self.elapsed if self.elapsed > 0 else math.inf

    def outcome_names(self) -> np.ndarray:
        """`outcome` as an array of names."""
        return np.asarray(OUTCOMES, dtype=object)[self.outcome]

    def to_dict(self) -> dict[str, Any]:
        """A JSON-friendly summary: grid, counts, fractions, criterion, timing."""
        return {
            "algorithm": self.algorithm,
            "vary": {name: [float(v[0]), float(v[-1])] for name, v in zip(self.names, self.values, strict=False)},
            "grid": [int(self.values[0].size), int(self.values[1].size)],
            "base_state": dict(zip(STATES, map(float, self.base_state), strict=False)),
            "y_d": self.y_d,
            "t_final": self.t_final,
            "counts": dict(self.counts),
            "fractions": {k: v / self.n_runs for k, v in self.counts.items()},
            "criterion": self.criterion,
            "accelerator": self.accelerator,
            "timing": {
                "elapsed_s": self.elapsed,
                "sims_per_second": _json_float(self.sims_per_second),
                "compile_s": self.compile_time,
            },
            **_failure_dict(self.failures),
        }

    def to_csv(self, path: str | os.PathLike) -> Path:
        """Write one row per grid point (``<name1>,<name2>,outcome,t_end``), atomically."""
        buffer = io.StringIO()
        writer = csv.writer(buffer, lineterminator="\n")
        writer.writerow([self.names[0], self.names[1], "outcome", "t_end"])
        names = self.outcome_names()
        for i, v1 in enumerate(self.values[0]):
            for j, v2 in enumerate(self.values[1]):
                writer.writerow([repr(float(v1)), repr(float(v2)), names[i, j], repr(float(self.t_end[i, j]))])
        return _atomic_write_text(path, buffer.getvalue())

    def figure(self):
        """The map of outcomes over the grid (`pvtol_design.outputs.plotting.plot_basin`); a Figure."""
        from pvtol_design.outputs.plotting import plot_basin

        return plot_basin(self)


def _check_vary(vary: object) -> tuple[tuple[str, float, float], ...]:
    if not isinstance(vary, Mapping):
        raise TypeError(f"vary must be a mapping {{state: (low, high)}}, got {vary!r}")
    if len(vary) != 2:
        raise ValueError(f"vary must name exactly two states, got {len(vary)}")
    out = []
    for name, bounds in vary.items():
        if name not in STATES:
            raise ValueError(f"unknown state {name!r} in vary; choose from {', '.join(STATES)}")
        try:
            lo, hi = bounds
        except (TypeError, ValueError):
            raise TypeError(f"vary[{name!r}] must be a pair (low, high), got {bounds!r}") from None
        lo, hi = check_finite(f"vary[{name!r}] low", lo), check_finite(f"vary[{name!r}] high", hi)
        if not lo < hi:
            raise ValueError(f"vary[{name!r}]: low must be below high, got {lo:g} >= {hi:g}")
        out.append((name, lo, hi))
    return tuple(out)


def _check_grid(grid: object) -> tuple[int, int]:
    try:
        n1, n2 = grid  # type: ignore[misc]
    except (TypeError, ValueError):
        raise TypeError(f"grid must be a pair of integers (n1, n2), got {grid!r}") from None
    for n in (n1, n2):
        if isinstance(n, bool) or not isinstance(n, Integral) or n < 2:
            raise ValueError(f"grid sizes must be integers >= 2, got {grid!r}")
    return int(n1), int(n2)


def basin(
    controller: int | str | Any,
    *,
    vary: Mapping[str, tuple[float, float]] | None = None,
    grid: tuple[int, int] = (100, 100),
    t_final: float | None = None,
    x0: Sequence[float] | None = None,
    y_d: float | None = None,
    params: PVTOLParams = PVTOLParams(),
    controller_options: Mapping[str, Any] | None = None,
    converge_tol: float = CONVERGE_TOL,
    state_bound: float = STATE_BOUND,
    theta_bound: float = THETA_BOUND,
    rtol: float = CLASSIFY_RTOL,
    atol: float = CLASSIFY_ATOL,
    accelerator: str = "auto",
    executor: concurrent.futures.Executor | None = None,
    chunk_size: int | None = None,
    progress: bool | None = None,
    actuator: Any = None,
    sample_time: float | None = None,
    delay: float = 0.0,
    checkpoint: str | os.PathLike | None = None,
) -> BasinResult:
    """Map the region of attraction of a controller over a grid of two initial states.

    Parameters
    ----------
    controller : {1, 2, 3} or control.NonlinearIOSystem
        An algorithm number (the controller is ``make_controller(algorithm, params=params,
        **controller_options)``) or a controller block (its own nominal model and tuning).
    vary : dict, optional
        Two state names (`params.STATES`) and their ranges ``{name: (low, high)}``; the
        first is the grid's first axis. Default ``{"x": (-10, 10), "theta": (-1.5, 1.5)}``.
    grid : (int, int), optional
        Points per axis (each >= 2), equally spaced including both ends (default 100x100).
    t_final : float, optional
        Duration of every run [s]. Default: the algorithm's paper scenario length (30 s for
        Algorithm 1, 1000 s for 2, 1500 s for 3: their x settles over hundreds of seconds, and
        at 30 s nearly every run would be undecided); 30 s for a controller without one.
    x0 : sequence of 6 floats, optional
        The other states' initial values (the varied ones are overwritten). Default: hover
        at y = y_d, all else 0.
    y_d : float, optional
        Desired altitude [m]. Default: the paper scenario's (1 for Algorithm 1, 20 for 2, 3).
    params : PVTOLParams, optional
        The plant (and, for an algorithm number, the controller's nominal model).
    controller_options : dict, optional
        Keyword arguments of `controllers.make_controller` (``poles``, ``gains``, ``c``...),
        with an algorithm number only.
    converge_tol, state_bound, theta_bound : float, optional
        Classification thresholds (module docstring): 1e-3, 1e4 and pi by default;
        ``theta_bound=math.inf`` disables the tumbling stop.
    rtol, atol : float, optional
        RK45 tolerances (default 1e-6, 1e-9: the classification tolerances).
    accelerator : {"auto", "numba", "numpy"}, optional
        ``"auto"``: numba when installed. Both give the same classification.
    executor : concurrent.futures.Executor, optional
        Runs the chunks (e.g. ``ProcessPoolExecutor()``, or ``Client(...).get_executor()``
        of dask.distributed); each task uses one numba thread. Default: this process, on
        numba's threads (every core). Needs a controller from `make_controller`.
    chunk_size : int, optional
        Runs per chunk (default 1000); progress advances per finished chunk.
    progress : bool, optional
        Show a tqdm progress bar on stderr (default: when stderr is a terminal and there is
        more than one chunk).
    actuator : actuator.ActuatorSpec, optional
        Thrust and gimbal limits, gimbal rate limit, servo lag between controller and plant
        (issue 5): the map with the limits on. A dynamic actuator starts each run at rest on
        its first command, as `simulate` does. Steps are then capped at
        `simulate.ACTUATOR_MAX_STEP` (a coast at zero thrust would otherwise let RK45's
        steps leap ahead).

    sample_time, delay : float, optional
        Run the controller as a sampled-data law (zero-order hold every `sample_time` s,
        commands applied `delay` s after their sample), as `simulate.simulate` does.

    Returns
    -------
    BasinResult

    Raises
    ------
    ValueError, TypeError
        For a bad option: an unknown or repeated state, low >= high, a grid size < 2, ...

    Notes
    -----
    Criterion: see the module docstring (`criterion_text` gives it with the numbers).

    The tumbling bound |theta| > pi keeps a sweep fast and changes no outcome: under
    Algorithm 1, theta'' = (l/I)(u2 sin(theta) - u1 cos(theta)) (eqs 3, 16), and past
    |theta| = pi/2 the sign of the u1 term is reversed, so the theta-x feedback of eq 23
    pushes theta further; a diverging run's spin rate grows without bound and the solver's
    steps shrink with it. On the 100x100 grid x in [-10, 10], theta in [-1.5, 1.5], 30 s,
    the classification is identical with no theta bound (state bound 1e4 only), with pi and
    with pi/2, while the sweep runs about 4 to 9 times faster with the bound (``benchmarks/``).
    Under Algorithms 2 and 3 the singular stop at |theta| = pi/2 comes first.

    A trajectory's outcome is read at t_final: choose t_final long enough for the slowest
    mode (Algorithm 3's x converges over hundreds of seconds: at 30 s nearly every run is
    undecided).

    Examples
    --------
    >>> result = basin(1, grid=(5, 5), accelerator="numpy")
    >>> result.outcome.shape, sum(result.counts.values())
    ((5, 5), 25)
    >>> result.counts["converged"] > 0 and result.counts["diverged"] > 0
    True
    """
    from pvtol_design.simulation.outcome import check_sampling

    sample_time, delay = check_sampling(sample_time, delay)
    if sample_time is None and delay:
        raise ValueError("delay applies to a sampled-data controller: give sample_time too")
    setup = _setup(controller, params, controller_options, actuator, sample_time, delay)
    t_final = _default_t_final(setup.algorithm, t_final)
    t_final, converge_tol, state_bound, theta_bound, rtol, atol, accelerator = _check_options(
        t_final, converge_tol, state_bound, theta_bound, rtol, atol, accelerator, setup.loop
    )
    axes = _check_vary({"x": (-10.0, 10.0), "theta": (-1.5, 1.5)} if vary is None else vary)
    n1, n2 = _check_grid(grid)
    _check_executor(executor)
    y_d = _default_y_d(setup.algorithm, y_d)
    base = np.zeros(len(STATES))
    base[_Y] = y_d
    if x0 is not None:
        base = _state_vector("x0", x0)
    (name1, lo1, hi1), (name2, lo2, hi2) = axes
    v1, v2 = np.linspace(lo1, hi1, n1), np.linspace(lo2, hi2, n2)
    a1, a2 = np.meshgrid(v1, v2, indexing="ij")
    n_runs = a1.size
    x0s = np.zeros((n_runs, len(setup.loop.state_labels)))
    off = setup.plant_offset
    x0s[:, off : off + len(STATES)] = base
    x0s[:, off + STATES.index(name1)] = a1.reshape(-1)
    x0s[:, off + STATES.index(name2)] = a2.reshape(-1)
    _start_actuator(setup, x0s, y_d)
    exts = np.full((n_runs, len(setup.loop.input_labels)), y_d)
    ps = np.tile(setup.params, (n_runs, 1))
    result, wall, compile_time = _run_sweep(
        setup, x0s, exts, ps, t_final=t_final, rtol=rtol, atol=atol, state_bound=state_bound,
        theta_bound=theta_bound, converge_tol=converge_tol, accelerator=accelerator,
        executor=executor, chunk_size=chunk_size, progress=progress,
        checkpoint=None if checkpoint is None else (checkpoint, {
            "job": "basin", "controller": setup.algorithm, "grid": [n1, n2], "vary": [list(a) for a in axes],
            "params": params.as_dict(), "controller_options": dict(controller_options or {}),
            "actuator": actuator, "y_d": y_d, "x0": list(base), "sample_time": sample_time, "delay": delay,
        }),
    )
    outcome = result.outcome.reshape(n1, n2)
    return BasinResult(
        names=(name1, name2),
        values=(v1, v2),
        outcome=outcome,
        t_end=result.t_end.reshape(n1, n2),
        final_state=result.final_state.reshape(n1, n2, len(STATES)),
        counts=_counts(outcome),
        criterion=criterion_text(
            t_final=t_final, converge_tol=converge_tol, state_bound=state_bound,
            theta_bound=theta_bound, singular=setup.loop.singular_state is not None, rtol=rtol, atol=atol,
        ),
        base_state=tuple(float(v) for v in base),
        y_d=y_d,
        t_final=t_final,
        algorithm=setup.algorithm,
        accelerator=accelerator,
        elapsed=wall,
        compile_time=compile_time,
        actuator=actuator,
    )


# ------------------------------------------------------------------------------ Monte Carlo


def _check_spread(spread: object) -> dict[str, float]:
    if not isinstance(spread, Mapping):
        raise TypeError(f"spread must be a mapping {{parameter: relative spread}}, got {spread!r}")
    out = {key: 0.0 for key in SPREAD_KEYS}
    for key, value in spread.items():
        if key not in SPREAD_KEYS:
            raise ValueError(f"unknown parameter {key!r} in spread; choose from {', '.join(SPREAD_KEYS)}")
        value = check_finite(f"spread[{key!r}]", value)
        if value < 0:
            raise ValueError(f"spread[{key!r}] must be >= 0, got {value:g}")
        out[key] = value
    return out


def draw_parameters(
    nominal: PVTOLParams,
    spread: Mapping[str, float],
    *,
    n: int,
    distribution: str = "normal",
    seed: int | None = 0,
) -> np.ndarray:
    """Plant parameters drawn around a nominal model.

    Parameters
    ----------
    nominal : PVTOLParams
        The centre of the distribution (the controller's nominal model).
    spread : dict
        Relative spread per parameter of `SPREAD_KEYS` (missing ones: 0, kept nominal):
        the standard deviation / nominal for ``"normal"``, the half-width / nominal for
        ``"uniform"``.
    n : int
        Number of draws.
    distribution : {"normal", "uniform"}
        value = nominal (1 + spread z), z ~ N(0, 1) or U(-1, 1).
    seed : int or None
        Seed of `numpy.random.SeedSequence`; each parameter has its own child stream, so
        the mass draws do not depend on the other spreads.

    Returns
    -------
    ndarray, shape (n, 4)
        Columns mass, gravity, inertia, arm_length (`SPREAD_KEYS`), all > 0.

    Notes
    -----
    Physical parameters must be positive: a draw <= 0 is redrawn (from the same stream)
    until it is positive, i.e. the distribution is truncated to positive values, not
    clipped (clipping would pile probability on a boundary value). With the default 10 %
    normal spread a redraw has probability 1e-23.
    """
    if distribution not in DISTRIBUTIONS:
        raise ValueError(f"distribution must be one of {', '.join(DISTRIBUTIONS)}, got {distribution!r}")
    if isinstance(n, bool) or not isinstance(n, Integral) or n < 1:
        raise ValueError(f"n must be a positive integer, got {n!r}")
    spread = _check_spread(spread)
    streams = np.random.SeedSequence(seed).spawn(len(SPREAD_KEYS))
    columns = []
    for key, stream in zip(SPREAD_KEYS, streams, strict=False):
        rng = np.random.default_rng(stream)
        centre, rel = getattr(nominal, key), spread[key]

        def draw(size, rng=rng, centre=centre, rel=rel):
            z = rng.standard_normal(size) if distribution == "normal" else rng.uniform(-1.0, 1.0, size)
            return centre * (1.0 + rel * z)

        values = draw(int(n))
        for _ in range(10_000):
            bad = np.flatnonzero(values <= 0)
            if not bad.size:
                break
            values[bad] = draw(bad.size)
        else:  # pragma: no cover - needs a spread so wide that positives are vanishingly rare
            raise ValueError(f"could not draw positive values of {key} with spread {rel:g}")
        columns.append(values)
    return np.column_stack(columns)


@dataclass(frozen=True, eq=False)
class MonteCarloResult:
    """Outcomes and regulation metrics of runs with plant parameters drawn at random.

    Attributes
    ----------
    plant_params : ndarray, shape (n, 4)
        Each run's plant mass, gravity, inertia, arm_length (`SPREAD_KEYS`).
    outcome : ndarray of int8, shape (n,)
        Outcome code per run (index into `OUTCOMES`).
    t_end : ndarray, shape (n,)
        Time [s] each run stopped.
    final_state : ndarray, shape (n, 6)
        Plant state where each run stopped.
    metrics : dict of str to ndarray
        `METRIC_NAMES` -> value per run (nan for runs that did not converge, or when
        metrics were not computed, or a metric undefined for that run).
    counts : dict
        Runs per outcome name.
    criterion : str
        The classification criterion.
    nominal : PVTOLParams
        The controller's nominal model (centre of the draws).
    spread : dict
        Relative spread per parameter.
    distribution : str
    seed : int or None
    x0 : tuple of 6 floats
    y_d, t_final : float
    algorithm : int or None
    accelerator : str
    elapsed, compile_time : float
        Wall time [s] and compile time [s], as in `BasinResult`.
    """

    plant_params: np.ndarray
    outcome: np.ndarray
    t_end: np.ndarray
    final_state: np.ndarray
    metrics: dict[str, np.ndarray]
    counts: dict[str, int]
    criterion: str
    nominal: PVTOLParams
    spread: dict[str, float]
    distribution: str
    seed: int | None
    x0: tuple[float, ...]
    y_d: float
    t_final: float
    algorithm: int | str | None
    accelerator: str
    elapsed: float
    compile_time: float
    failures: tuple = ()  # (run, message) of MPC steps whose QP or NLP failed (`analysis.mpc_sweeps`)

    @property
    def n(self) -> int:
        """Number of runs."""
        return int(self.outcome.size)

    @property
    def fraction_converged(self) -> float:
        """Share of runs that converged."""
        return self.counts["converged"] / self.n

    def summary(self) -> dict[str, dict[str, float | int | None]]:
        """Median, 5th and 95th percentiles and count of each metric over converged runs.

        Runs where a metric is undefined (nan, e.g. never settled within the record) are
        left out of that metric; ``n`` says how many remain.
        """
        out = {}
        for name in METRIC_NAMES:
            values = self.metrics[name][self.outcome == CONVERGED]
            values = values[np.isfinite(values)]
            if values.size:
                p5, med, p95 = np.percentile(values, [5, 50, 95])
                out[name] = {"median": float(med), "p5": float(p5), "p95": float(p95), "n": int(values.size)}
            else:
                out[name] = {"median": None, "p5": None, "p95": None, "n": 0}
        return out

    def to_dict(self) -> dict[str, Any]:
        """A JSON-friendly summary."""
        return {
            "algorithm": self.algorithm,
            "n": self.n,
            "distribution": self.distribution,
            "spread": dict(self.spread),
            "seed": self.seed,
            "nominal": self.nominal.as_dict(),
            "scenario": {"x0": dict(zip(STATES, map(float, self.x0), strict=False)), "y_d": self.y_d, "t_final": self.t_final},
            "counts": dict(self.counts),
            "fraction_converged": self.fraction_converged,
            "metrics": self.summary(),
            "criterion": self.criterion,
            "accelerator": self.accelerator,
            "timing": {"elapsed_s": self.elapsed, "compile_s": self.compile_time},
            **_failure_dict(self.failures),
        }

    def to_csv(self, path: str | os.PathLike) -> Path:
        """One row per run: parameters, outcome, t_end and metrics; written atomically."""
        buffer = io.StringIO()
        writer = csv.writer(buffer, lineterminator="\n")
        writer.writerow(["run", *SPREAD_KEYS, "outcome", "t_end", *METRIC_NAMES])
        for r in range(self.n):
            metrics = [self.metrics[name][r] for name in METRIC_NAMES]
            writer.writerow(
                [r, *(repr(float(v)) for v in self.plant_params[r]), OUTCOMES[self.outcome[r]],
                 repr(float(self.t_end[r])), *("" if not math.isfinite(v) else repr(float(v)) for v in metrics)]
            )
        return _atomic_write_text(path, buffer.getvalue())

    def figure(self):
        """Histograms of the metrics over converged runs (`outputs.plotting.plot_montecarlo`); a Figure."""
        from pvtol_design.outputs.plotting import plot_montecarlo

        return plot_montecarlo(self)


def montecarlo(
    controller: int | str | Any,
    *,
    n: int = 200,
    spread: Mapping[str, float] | None = None,
    distribution: str = "normal",
    seed: int | None = 0,
    scenario: Any = None,
    x0: Sequence[float] | None = None,
    y_d: float | None = None,
    t_final: float | None = None,
    params: PVTOLParams = PVTOLParams(),
    controller_options: Mapping[str, Any] | None = None,
    metrics: bool = True,
    dt: float = 0.01,
    converge_tol: float = CONVERGE_TOL,
    state_bound: float = STATE_BOUND,
    theta_bound: float = THETA_BOUND,
    rtol: float = CLASSIFY_RTOL,
    atol: float = CLASSIFY_ATOL,
    accelerator: str = "auto",
    executor: concurrent.futures.Executor | None = None,
    chunk_size: int | None = None,
    progress: bool | None = None,
    checkpoint: str | os.PathLike | None = None,
) -> MonteCarloResult:
    """Run a controller on plants whose parameters are drawn around its nominal model.

    Parameters
    ----------
    controller : {1, 2, 3} or control.NonlinearIOSystem
        As in `basin`; the draws are centred on the controller's nominal model (``params``
        for an algorithm number, the block's ``ctrl_*`` values for a block).
    n : int, optional
        Number of plants (default 200).
    spread, distribution, seed : optional
        Relative spread per parameter (default mass, inertia, arm_length 0.1, gravity 0),
        ``"normal"`` or ``"uniform"``, seed: see `draw_parameters`.
    scenario : Scenario or str, optional
        Initial state, reference and duration; default the paper scenario of the algorithm.
    x0, y_d, t_final : optional
        Override the scenario's.
    params : PVTOLParams, optional
        The controller's nominal model, for an algorithm number.
    controller_options : dict, optional
        Keyword arguments of `make_controller`, with an algorithm number.
    metrics : bool, optional
        Compute `METRIC_NAMES` for converged runs (default True).
    dt : float, optional
        Output spacing [s] of the runs the metrics are computed on.
    converge_tol, state_bound, theta_bound, rtol, atol, accelerator, executor, chunk_size, progress
        As in `basin`.

    Returns
    -------
    MonteCarloResult

    Notes
    -----
    Every run is classified like a `basin` point, all runs together (the batch
    integrators, one parameter row per run: the plant's entries of ``loop.param_labels``
    replaced by the draw). For converged runs the metrics need a trajectory: the same run
    is integrated once more with output at the times 0, dt, ..., t_final (same steps, same
    tolerances), and the metrics of `pvtol_design.analysis.metrics` are taken of y (step towards
    y_d, measured from 0 as in `metrics.response_metrics`), x and theta (regulation to 0).
    With numba a dense run of the paper's Algorithm 1 scenario takes a few ms, Algorithm 3's
    (1500 s) tens of ms.
    """
    from pvtol_design.simulation.scenarios import Scenario, get_scenario, paper_scenario

    setup = _setup(controller, params, controller_options)
    if scenario is None:
        if setup.algorithm is None and (x0 is None or y_d is None or t_final is None):
            raise ValueError("give a scenario or x0, y_d and t_final: the controller has no paper scenario")
        base = paper_scenario(setup.algorithm) if setup.algorithm is not None else None
    elif isinstance(scenario, str):
        base = get_scenario(scenario)
    elif isinstance(scenario, Scenario):
        base = scenario
    else:
        raise TypeError(f"scenario must be a Scenario or a name, got {type(scenario).__name__}")
    x0_vec = _state_vector("x0", base.x0 if x0 is None else x0)
    y_d = check_finite("y_d", base.y_d if y_d is None else y_d)
    t_final = base.t_final if t_final is None else t_final
    t_final, converge_tol, state_bound, theta_bound, rtol, atol, accelerator = _check_options(
        t_final, converge_tol, state_bound, theta_bound, rtol, atol, accelerator, setup.loop
    )
    spread = _check_spread(DEFAULT_SPREAD if spread is None else spread)
    dt = check_positive("dt", dt)
    _check_executor(executor)
    draws = draw_parameters(setup.nominal, spread, n=n, distribution=distribution, seed=seed)

    x0s = np.zeros((n, len(setup.loop.state_labels)))
    x0s[:, setup.plant_offset : setup.plant_offset + len(STATES)] = x0_vec
    exts = np.full((n, len(setup.loop.input_labels)), y_d)
    ps = np.tile(setup.params, (n, 1))
    ps[:, list(setup.plant_index)] = draws
    times = None
    if metrics:
        times = time_grid(t_final, dt)
    result, wall, compile_time = _run_sweep(
        setup, x0s, exts, ps, t_final=t_final, rtol=rtol, atol=atol, state_bound=state_bound,
        theta_bound=theta_bound, converge_tol=converge_tol, accelerator=accelerator,
        executor=executor, chunk_size=chunk_size, progress=progress, metric_times=times,
        checkpoint=None if checkpoint is None else (checkpoint, {
            "job": "montecarlo", "controller": setup.algorithm, "n": n, "spread": spread,
            "distribution": distribution, "seed": seed, "params": params.as_dict(),
            "controller_options": dict(controller_options or {}), "x0": list(x0_vec), "y_d": y_d,
            "t_final": t_final, "metrics": bool(metrics), "dt": dt if metrics else None,
        }),
    )
    values = result.metrics if result.metrics is not None else np.full((n, len(METRIC_NAMES)), np.nan)
    return MonteCarloResult(
        plant_params=draws,
        outcome=result.outcome,
        t_end=result.t_end,
        final_state=result.final_state,
        metrics={name: values[:, k].copy() for k, name in enumerate(METRIC_NAMES)},
        counts=_counts(result.outcome),
        criterion=criterion_text(
            t_final=t_final, converge_tol=converge_tol, state_bound=state_bound,
            theta_bound=theta_bound, singular=setup.loop.singular_state is not None, rtol=rtol, atol=atol,
        ),
        nominal=setup.nominal,
        spread=spread,
        distribution=distribution,
        seed=seed,
        x0=tuple(float(v) for v in x0_vec),
        y_d=y_d,
        t_final=t_final,
        algorithm=setup.algorithm,
        accelerator=accelerator,
        elapsed=wall,
        compile_time=compile_time,
    )


# ------------------------------------------------------------ public hooks (analysis.mpc_sweeps)

#: The metrics of one converged run (`_run_metrics`), counts per outcome (`_counts`) and the
#: argument checks of `basin` and `montecarlo`, for the MPC sweeps of `analysis.mpc_sweeps`.
run_metrics = _run_metrics
outcome_counts = _counts
check_vary = _check_vary
check_grid = _check_grid
check_spread = _check_spread
state_vector = _state_vector
