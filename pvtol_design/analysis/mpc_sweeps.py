"""Region-of-attraction maps and Monte Carlo of the model predictive controllers (issue 18, item 4).

The MPCs (`controllers.mpc.LinearMPC`, `controllers.nmpc.NMPC`) solve a QP or an NLP every
sample, in Python: they cannot go into the compiled kernels of `analysis.sweeps`. This
module flies many initial states (or drawn plants) in *lockstep*: at each sample instant
every live run's controller computes its command (each run has its own solver object, reset
at the run's start, so its warm starts follow the run as in `simulate`), then the fused loop
of the same plant and actuator blocks as `simulate` (`fast.fuse(closed_loop(plant, mpc,
actuator), hold=<mpc>)`, the command held, zero-order hold) is integrated over the period by
fixed-step RK4 (`substeps` steps per period), all live runs as the columns of one numpy array.

Schedule and stops are `simulate`'s sampled-data ones (`fast.run_sampled`, no delay): the
commands are computed at t_k = k Ts from t = 0 and held until t_{k+1} (the last period ends
at t_final); after each period a run stops as diverged when a loop state left
``|s| <= state_bound`` or became non-finite, or |theta| > theta_bound (tumbled). Runs are
then classified by `sweeps.classify` with the convergence rule of `basin` (every plant state
within converge_tol of hover at t_final), so the maps compare with the paper's controllers'.
A step whose QP or NLP fails stops that run as undecided and is reported with its time and
state (`BasinResult.failures`), never replaced by another command.

Integration error: RK4 at h = Ts / substeps against `scipy.integrate.solve_ivp` (DOP853, rtol
1e-12, atol 1e-14) with the same held commands, Algorithm 1's scenario under the MPC with
--thrust-max 1.5 --gimbal-limit 10: see `SUBSTEPS` (measured in tests/test_basin_mpc.py).
"""

from __future__ import annotations

import concurrent.futures
import functools
import math
import os
import sys
import time
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np

from pvtol_design.analysis import sweeps
from pvtol_design.model.params import STATES, PVTOLParams, check_finite, check_positive
from pvtol_design.simulation import integrate
from pvtol_design.simulation.compile_cache import Stop

__all__ = [
    "MPCSpec",
    "SUBSTEPS",
    "STEPS_PER_TIME_CONSTANT",
    "substeps_for",
    "FlightBatch",
    "flight_loop",
    "fly",
    "mpc_basin",
    "mpc_montecarlo",
    "mpc_hover_altitude",
    "CHUNK_SIZE",
]

#: RK4 steps per sample period. At Ts = 0.05 s (h = 12.5 ms) the plant states of Algorithm 1's
#: scenario under the limited MPC (30 s) stay within 2e-10 of a DOP853 solve at rtol 1e-12 with
#: the same held commands (tests/test_basin_mpc.py measures it): far below the 1e-3 of
#: "converged", so the runner's integration does not move a classification except on a
#: boundary, as the adaptive RK45's 1e-6 tolerance does not in `basin`.
SUBSTEPS = 4
#: RK4 steps per time constant of a dynamic actuator (its servo lag, or without one the tracking
#: loop of a gimbal rate limit, `actuator.RATE_LIMIT_TAU` = 1 ms): `substeps_for`. With a 0.05 s
#: servo lag at Ts = 0.05 s (16 substeps) the states stay within 4e-8 of simulate's at rtol 1e-12
#: (1.1e-5 at 4 substeps, the error falling 16-fold per halving: measured, tests/test_basin_mpc.py).
STEPS_PER_TIME_CONSTANT = 16
#: Runs flown in lockstep (one chunk): the linear MPC's QP costs ~0.05 ms, so one numpy RK4
#: over many columns amortizes the Python overhead; the NMPC's NLP (~4 ms) dominates anyway
#: and each of its solver objects costs ~0.7 s to build, so it flies few runs at once.
CHUNK_SIZE: dict[str, int] = {"mpc": 128, "nmpc": 2}
_THETA = STATES.index("theta")
_Y = STATES.index("y")


@dataclass(frozen=True)
class MPCSpec:
    """How to build the MPC block (`controllers.make_controller(kind, ...)`), picklable and hashable.

    Attributes
    ----------
    kind : {"mpc", "nmpc"}
    params : PVTOLParams
        The controller's nominal model.
    state_weight, input_weight : tuple of tuples, or None
        Q (6x6) and R (2x2) row by row (None: the defaults).
    options : tuple of (key, value)
        The `mpc` keywords of `make_controller` (``sample_time``, ``horizon``, ``limits``...).
    """

    kind: str
    params: PVTOLParams = PVTOLParams()
    state_weight: tuple | None = None
    input_weight: tuple | None = None
    options: tuple = ()

    @classmethod
    def of(cls, kind: str, params: PVTOLParams = PVTOLParams(), *, state_weight=None, input_weight=None,
           mpc: Mapping[str, Any] | None = None) -> "MPCSpec":
        """A spec from `make_controller`'s arguments (weights as arrays or diagonals)."""
        if kind not in ("mpc", "nmpc"):
            raise ValueError(f"kind must be 'mpc' or 'nmpc', got {kind!r}")
        if not isinstance(params, PVTOLParams):
            raise TypeError(f"params must be a PVTOLParams, got {type(params).__name__}")

        def rows(w):
            if w is None:
                return None
            w = np.atleast_1d(np.asarray(w, dtype=float))
            w = np.diag(w) if w.ndim == 1 else w
            return tuple(tuple(float(v) for v in row) for row in w)

        return cls(kind, params, rows(state_weight), rows(input_weight), tuple(sorted(dict(mpc or {}).items())))

    @classmethod
    def of_block(cls, block) -> "MPCSpec":
        """The spec of an MPC block made by `make_controller` (its design's Ts, horizon,
        weights, limits, drag and penalty; relinearized when its solver is the LTV MPC)."""
        from pvtol_design.controllers.names import mpc_info

        info = mpc_info(block)
        if info is None:
            raise TypeError(f"{getattr(block, 'name', block)!r} is not an MPC block made by make_controller")
        d = info.design
        mpc = {"sample_time": d.sample_time, "horizon": d.horizon, "limits": d.limits, "drag": d.drag,
               "soft_penalty": d.soft_penalty}
        if type(info.solver).__name__ == "LTVMPC":
            mpc["relinearize"] = True
        return cls.of(info.kind, d.params, state_weight=d.q, input_weight=d.r, mpc=mpc)

    def block(self):
        """A new MPC block (its own solver)."""
        from pvtol_design.controllers.algorithms import make_controller

        def weight(w):
            return None if w is None else np.array(w, dtype=float)

        return make_controller(self.kind, params=self.params, state_weight=weight(self.state_weight),
                               input_weight=weight(self.input_weight), mpc=dict(self.options))


@dataclass(frozen=True, eq=False)
class FlightLoop:
    """The fused loop (plant, MPC held, actuator) and where its pieces sit."""

    loop: Any  # fast.FusedLoop, fused with hold=<the MPC block>
    info: Any  # the block's mpc_block.MPCInfo
    actuator: Any  # the actuator block, or None
    plant_offset: int
    actuator_offset: int
    params: np.ndarray  # the loop's parameter vector (nominal plant)
    plant_index: tuple[int, ...]  # indices of the plant's mass, gravity, inertia, arm_length in params
    actuator_arm: int | None  # index of the actuator's arm length in params (None: no actuator)


def flight_loop(spec: MPCSpec, plant_params: PVTOLParams | None = None, actuator: Any = None) -> FlightLoop:
    """The loop `simulate` flies for this MPC: `make_plant(plant_params)` (default the
    controller's model), the MPC block, `actuator` (an `ActuatorSpec`, its block made for the
    plant's arm) in between."""
    from pvtol_design.controllers.names import mpc_info
    from pvtol_design.model.actuator import ActuatorSpec
    from pvtol_design.model.plant import make_plant
    from pvtol_design.simulation import fast
    from pvtol_design.simulation.closed_loop import closed_loop

    plant_params = spec.params if plant_params is None else plant_params
    if actuator is not None and not isinstance(actuator, ActuatorSpec):
        raise TypeError(f"actuator must be an ActuatorSpec, got {type(actuator).__name__}")
    block = spec.block()
    plant = make_plant(plant_params)
    act = None if actuator is None else actuator.block(plant_params)
    system = closed_loop(plant, block, actuator=act)
    loop = fast.fuse(system, hold=block.name)
    offsets, start = {}, 0
    for sys_ in system.syslist:
        offsets[id(sys_)] = start
        start += sys_.nstates
    labels = loop.param_labels
    arm = None
    if act is not None:
        arm = next(
            (k for k, label in enumerate(labels) if label.startswith(f"{act.name}.") and label.endswith("arm_length")), None
        )
    return FlightLoop(loop, mpc_info(block), act, offsets[id(plant)], offsets.get(id(act), 0), loop.param_vector(),
                      tuple(labels.index(f"{plant.name}.{key}") for key in sweeps.SPREAD_KEYS), arm)


def substeps_for(sample_time: float, actuator: Any = None, substeps: int = SUBSTEPS) -> int:
    """RK4 substeps per period: `substeps`, or more so that a dynamic actuator's time constant
    spans `STEPS_PER_TIME_CONSTANT` of them (RK4 would be inaccurate, at 1 ms unstable, beyond)."""
    tau = None
    if actuator is not None:
        tau = actuator.servo_tau if actuator.servo_tau is not None else (
            actuator.rate_tau if actuator.gimbal_rate is not None else None)
    if tau is None:
        return int(substeps)
    return max(int(substeps), math.ceil(STEPS_PER_TIME_CONSTANT * sample_time / tau - 1e-9))


def _solvers(info, size: int) -> list:
    """`size` independent solver objects of the block's design (the block's own first)."""
    from pvtol_design.controllers.mpc import LinearMPC

    out = [info.solver]
    for _ in range(size - 1):
        if info.kind == "mpc":
            out.append(LinearMPC(info.design, solver=info.solver.solver))
        else:
            from pvtol_design.controllers.nmpc import NMPC

            out.append(NMPC(info.design, substeps=info.solver.substeps))
    return out


@dataclass
class FlightBatch:
    """What `fly` returns for B runs."""

    status: np.ndarray  # (B,) integrate.OK / DIVERGED / FAILED (a failed QP or NLP)
    t_end: np.ndarray  # (B,)
    final_state: np.ndarray  # (B, 6) plant states where each run stopped
    failures: list = field(default_factory=list)  # (run index, message) of failed solver steps
    records: np.ndarray | None = None  # (B, n_rec, 6) plant states at the record times, nan after a stop
    record_times: np.ndarray | None = None


def _rk4(rhs, t, x, e, p, h, substeps, record=None, stride=0):
    """`substeps` RK4 steps of size h / substeps; `record(x, time)` after every `stride`-th."""
    step = h / substeps
    for j in range(substeps):
        tj = t + j * step
        k1 = rhs(tj, x, e, p)
        k2 = rhs(tj + step / 2, x + step / 2 * k1, e, p)
        k3 = rhs(tj + step / 2, x + step / 2 * k2, e, p)
        k4 = rhs(tj + step, x + step * k3, e, p)
        x = x + step / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        if record is not None and (j + 1) % stride == 0:
            record(x, t + (j + 1) * step)
    return x


def _commands(fl: FlightLoop, solvers, x, y_d, previous, live, t, batch: FlightBatch, run_ids):
    """Each live run's command (f, tau) at time t; a failed solve stops that run (FAILED)."""
    from pvtol_design.controllers.mpc import MPCSolveError

    off = fl.plant_offset
    cmds = np.zeros((2, x.shape[1]))
    for i in np.flatnonzero(live):
        try:
            cmds[:, i] = solvers[i].command(x[off:off + 6, i], float(y_d[i]), previous=previous[i])
        except MPCSolveError as exc:
            live[i] = False
            batch.status[i], batch.t_end[i] = integrate.FAILED, t
            batch.final_state[i] = x[off:off + 6, i]
            batch.failures.append((int(run_ids[i]), f"{exc} at t = {t:.6g} s"))
    return cmds


def fly(fl: FlightLoop, solvers: Sequence, x0s: np.ndarray, y_d: np.ndarray, ps: np.ndarray | None = None, *,
        t_final: float, substeps: int = SUBSTEPS, state_bound: float = sweeps.STATE_BOUND,
        theta_bound: float = sweeps.THETA_BOUND, record_stride: int | None = None,
        run_ids: Sequence[int] | None = None) -> FlightBatch:
    """Fly B runs in lockstep from plant states `x0s` (B, 6), targets `y_d` (B,), parameter rows
    `ps` (B, P; default the loop's), `solvers[i]` the controller of run i (reset here).

    With `record_stride` the plant states are recorded at t = 0 and after every
    `record_stride`-th RK4 substep (substeps must be a multiple of it).
    """
    x0s = np.atleast_2d(np.asarray(x0s, dtype=float))
    n_runs, loop, ts = x0s.shape[0], fl.loop, fl.info.sample_time
    y_d = np.broadcast_to(np.asarray(y_d, dtype=float), (n_runs,))
    p = np.tile(fl.params[:, None], (1, n_runs)) if ps is None else np.ascontiguousarray(np.asarray(ps, dtype=float).T)
    run_ids = np.arange(n_runs) if run_ids is None else np.asarray(run_ids)
    x = np.zeros((len(loop.state_labels), n_runs))
    off = fl.plant_offset
    x[off:off + 6] = x0s.T
    batch = FlightBatch(np.full(n_runs, integrate.OK), np.full(n_runs, float(t_final)), x0s.copy())
    stop = loop.stop_check((Stop(off + _THETA, float(theta_bound), integrate.DIVERGED, inclusive=False),))
    n_samples = _n_periods(t_final, ts)
    records, rec = None, [0]
    if record_stride:
        if substeps % record_stride:
            raise ValueError(f"substeps ({substeps}) must be a multiple of record_stride ({record_stride})")
        per = substeps // record_stride
        records = np.full((n_runs, n_samples * per + 1, 6), np.nan)
        records[:, 0] = x0s
        batch.record_times = _record_times(t_final, ts, n_samples, substeps, record_stride)
    for s in solvers[:n_runs]:
        s.reset()
    live = np.ones(n_runs, dtype=bool)
    previous = [None] * n_runs
    for k in range(n_samples):
        t, t_next = k * ts, min((k + 1) * ts, float(t_final))
        cmds = _commands(fl, solvers, x, y_d, previous, live, t, batch, run_ids)
        if k == 0 and fl.actuator is not None and fl.actuator.nstates:
            _start_actuator(fl, x, cmds)
        previous = [cmds[:, i].copy() for i in range(n_runs)]
        cols = np.flatnonzero(live)
        if not cols.size:
            break
        e = np.vstack([y_d[cols][None, :], cmds[:, cols]])

        def keep(xs, when, cols=cols):
            rec[0] += 1
            records[cols, rec[0]] = xs[off:off + 6].T

        x[:, cols] = _rk4(loop.rhs, t, x[:, cols], e, p[:, cols], t_next - t, substeps,
                          keep if records is not None else None, record_stride or 0)
        if records is not None:
            rec[0] = (k + 1) * (substeps // record_stride)
        with np.errstate(invalid="ignore"):
            bad = ~np.all(np.abs(x[:, cols]) <= state_bound, axis=0)
            codes = np.where(bad, integrate.DIVERGED, np.asarray(stop(x[:, cols]), dtype=np.int64))
        for c, code in zip(cols, codes, strict=False):
            if code:
                live[c] = False
                batch.status[c], batch.t_end[c] = code, t_next
    batch.final_state[:] = x[off:off + 6].T  # a stopped run's columns were left where it stopped
    batch.records = records
    return batch


def _record_times(t_final: float, ts: float, n_samples: int, substeps: int, stride: int) -> np.ndarray:
    """The times `fly` records at: t = 0, then every `stride`-th substep of each period (the
    substeps of the last, shorter period are shorter too)."""
    times = [0.0]
    for k in range(n_samples):
        t, h = k * ts, min((k + 1) * ts, float(t_final)) - k * ts
        times += [t + j * h / substeps for j in range(stride, substeps + 1, stride)]
    return np.array(times)


def _n_periods(t_final: float, ts: float) -> int:
    """Sample periods of a run of t_final s (the last one ends at t_final), as `fast.run_sampled`."""
    n = int(math.floor(t_final / ts))
    return n + (1 if t_final - n * ts > 1e-12 * max(1.0, t_final) else 0)


def _start_actuator(fl: FlightLoop, x: np.ndarray, cmds: np.ndarray) -> None:
    """A dynamic actuator at rest on each run's first command (`actuator.actuator_initial_state`)."""
    from pvtol_design.model.actuator import actuator_initial_state

    n = fl.actuator.nstates
    for i in range(x.shape[1]):
        x[fl.actuator_offset:fl.actuator_offset + n, i] = actuator_initial_state(fl.actuator, cmds[0, i], cmds[1, i])


def mpc_hover_altitude(solver, y_d: float, weight: float) -> float:
    """Altitude y* at which the MPC, at rest there (x = theta = 0, no motion), commands the
    thrust f = `weight` (the flown plant's m g) with no torque: y_d when the plant is the
    controller's model; shifted by a mass or gravity mismatch (the MPC has no integral action).

    Secant steps on f(y) - weight (affine while no limit binds: exact in one step), accepted
    when |f - weight| and |tau| are below 1e-9 there; y_d otherwise (as `sweeps.hover_altitude`).
    """
    def residual(y):
        solver.reset()
        f, tau = solver.command((0.0, 0.0, y, 0.0, 0.0, 0.0), y_d, previous=(weight, 0.0))
        return f - weight, tau

    y0, y1 = float(y_d), float(y_d) + 1.0
    (r0, _), (r1, _) = residual(y0), residual(y1)
    for _ in range(20):
        if r1 == r0 or not math.isfinite(r1 - r0):
            break
        y0, r0, y1 = y1, r1, y1 - r1 * (y1 - y0) / (r1 - r0)
        r1, tau = residual(y1)
        if abs(r1) <= 1e-12:
            break
    r1, tau = residual(y1)
    solver.reset()
    return y1 if abs(r1) <= 1e-9 and abs(tau) <= 1e-9 and math.isfinite(y1) else float(y_d)


# ------------------------------------------------------------------------- chunks and sweeps


@dataclass(frozen=True, eq=False)
class Task:
    """One chunk of an MPC sweep: only numbers, arrays and frozen specs, so that it pickles."""

    spec: MPCSpec
    plant_params: PVTOLParams  # the nominal plant (a Monte Carlo's draws are in ps)
    actuator: Any  # ActuatorSpec or None
    x0s: np.ndarray  # (B, 6) plant initial states
    y_d: np.ndarray  # (B,)
    ps: np.ndarray | None  # (B, P) parameter rows, None: the loop's
    y_hover: np.ndarray  # (B,) target altitude of "converged"
    t_final: float
    substeps: int
    state_bound: float
    theta_bound: float
    converge_tol: float
    run_ids: np.ndarray  # (B,) indices of the runs in the sweep
    record_stride: int | None = None  # Monte Carlo metrics: record every this many substeps


@functools.lru_cache(maxsize=4)
def _context(spec: MPCSpec, plant_params: PVTOLParams, actuator: Any, size: int):
    """The flight loop and `size` solvers (cached per process: an NMPC's costs ~0.7 s to build)."""
    fl = flight_loop(spec, plant_params, actuator)
    return fl, _solvers(fl.info, size)


def run_task(task: Task) -> dict[str, Any]:
    """Fly and classify one chunk (a module-level function: any executor can run it)."""
    size = CHUNK_SIZE[task.spec.kind]
    fl, solvers = _context(task.spec, task.plant_params, task.actuator, size)
    parts = [fly(fl, solvers, task.x0s[i:i + size], task.y_d[i:i + size], None if task.ps is None else task.ps[i:i + size],
                 t_final=task.t_final, substeps=task.substeps, state_bound=task.state_bound,
                 theta_bound=task.theta_bound, record_stride=task.record_stride, run_ids=task.run_ids[i:i + size])
             for i in range(0, len(task.x0s), size)]  # lockstep groups of at most `size` runs
    batch = _joined(parts)
    outcome = sweeps.classify(batch.status, batch.final_state, task.y_hover, converge_tol=task.converge_tol)
    metrics = None
    if task.record_stride:
        metrics = np.full((outcome.size, len(sweeps.METRIC_NAMES)), np.nan)
        for r in np.flatnonzero(outcome == sweeps.CONVERGED):
            metrics[r] = sweeps.run_metrics(batch.record_times, batch.records[r], float(task.y_d[r]),
                                            float(task.y_hover[r]))
    fail_time = np.full(outcome.size, np.nan)
    failed = batch.status == integrate.FAILED
    fail_time[failed] = batch.t_end[failed]
    return {"outcome": outcome, "t_end": batch.t_end, "final_state": batch.final_state, "metrics": metrics,
            "fail_time": fail_time, "failures": batch.failures}


def _joined(parts: list[FlightBatch]) -> FlightBatch:
    """One `FlightBatch` of consecutive groups."""
    if len(parts) == 1:
        return parts[0]
    records = None if parts[0].records is None else np.concatenate([b.records for b in parts])
    return FlightBatch(np.concatenate([b.status for b in parts]), np.concatenate([b.t_end for b in parts]),
                       np.concatenate([b.final_state for b in parts]), [f for b in parts for f in b.failures],
                       records, parts[0].record_times)


_KEYS = ("outcome", "t_end", "final_state", "metrics", "fail_time")


def _failures_of(entry: dict, rows: np.ndarray, kind: str) -> list:
    """The failure notes of a chunk read back from a checkpoint (time and state, no solver status)."""
    out = []
    for j in np.flatnonzero(np.isfinite(entry["fail_time"])):
        state = np.array2string(np.asarray(entry["final_state"][j], dtype=float), precision=6)
        out.append((int(rows[j]), f"{kind.upper()}: the solver failed at the state {state} "
                                  f"at t = {float(entry['fail_time'][j]):.6g} s (resumed from the checkpoint)"))
    return out


def _run_tasks(tasks: list[Task], pieces: list[np.ndarray], n_runs: int, *, executor, progress, checkpoint):
    """Run every task (in order, or on `executor`), with an optional checkpoint (path, fields);
    returns the merged arrays by key, the failure notes (run order) and the wall time."""
    from tqdm import tqdm

    merged = {"outcome": np.empty(n_runs, dtype=np.int8), "t_end": np.empty(n_runs),
              "final_state": np.empty((n_runs, len(STATES))), "metrics": None}
    failures: list = []
    if checkpoint is not None:
        from pvtol_design.analysis import checkpoint as ckpt

        checkpoint = ckpt.Checkpoint(checkpoint[0], ckpt.fingerprint(**checkpoint[1]), keys=_KEYS)
    finished = checkpoint.finished if checkpoint is not None else {}
    if progress is None:
        progress = len(tasks) > 1 and sys.stderr.isatty()
    start = time.perf_counter()
    with tqdm(total=n_runs, unit="run", disable=not progress, file=sys.stderr) as bar:

        def done(i, result, stored=False):
            if checkpoint is not None and not stored:
                checkpoint.record(i, result)
            rows = pieces[i]
            for key in ("outcome", "t_end", "final_state"):
                merged[key][rows] = result[key]
            if result.get("metrics") is not None:
                if merged["metrics"] is None:
                    merged["metrics"] = np.full((n_runs, len(sweeps.METRIC_NAMES)), np.nan)
                merged["metrics"][rows] = result["metrics"]
            failures.extend(result["failures"] if "failures" in result else _failures_of(result, rows, tasks[i].spec.kind))
            bar.update(rows.size)

        for i in sorted(finished):
            done(i, finished[i], stored=True)
        todo = [i for i in range(len(tasks)) if i not in finished]
        if executor is None:
            for i in todo:
                done(i, run_task(tasks[i]))
        else:
            futures = {executor.submit(run_task, tasks[i]): i for i in todo}
            for future in concurrent.futures.as_completed(futures):
                done(futures[future], future.result())
    return merged, sorted(failures), time.perf_counter() - start


def _common_checks(t_final, converge_tol, state_bound, theta_bound, substeps, chunk_size, executor):
    t_final = check_positive("t_final", t_final)
    converge_tol = check_positive("converge_tol", converge_tol)
    state_bound = check_positive("state_bound", state_bound)
    if isinstance(theta_bound, bool) or not isinstance(theta_bound, (int, float)) or not theta_bound > 0:
        raise ValueError(f"theta_bound must be a positive number (inf for none), got {theta_bound!r}")
    if isinstance(substeps, bool) or not isinstance(substeps, (int, np.integer)) or substeps < 1:
        raise ValueError(f"substeps must be an integer >= 1, got {substeps!r}")
    if chunk_size is not None and (isinstance(chunk_size, bool) or not isinstance(chunk_size, (int, np.integer))
                                   or chunk_size < 1):
        raise ValueError(f"chunk_size must be a positive integer, got {chunk_size!r}")
    if executor is not None and not hasattr(executor, "submit"):
        raise TypeError(f"executor must be a concurrent.futures.Executor, got {type(executor).__name__}")
    return t_final, converge_tol, state_bound, float(theta_bound), int(substeps)


def _criterion(t_final, converge_tol, state_bound, theta_bound, ts, substeps) -> str:
    text = sweeps.criterion_text(t_final=t_final, converge_tol=converge_tol, state_bound=state_bound,
                                 theta_bound=theta_bound, singular=False, rtol=0.0, atol=0.0)
    head, _, _ = text.rpartition("; RK45")
    return (head + "; undecided also when a QP/NLP step failed (reported)"
            f"; the command held over each Ts = {ts:g} s, fixed-step RK4 with {substeps} substeps per period, "
            "stops tested at the sample instants")


def _spec_of(controller, params: PVTOLParams, controller_options: Mapping | None) -> MPCSpec:
    if isinstance(controller, MPCSpec):
        if controller_options:
            raise ValueError("controller_options apply only when the controller is given as 'mpc' or 'nmpc'")
        return controller
    if controller not in ("mpc", "nmpc"):
        raise ValueError(f"controller must be 'mpc', 'nmpc' or an MPCSpec, got {controller!r}")
    options = dict(controller_options or {})
    unknown = set(options) - {"state_weight", "input_weight", "mpc"}
    if unknown:
        raise ValueError(f"unknown MPC option(s) {', '.join(sorted(unknown))}: give state_weight, input_weight, mpc")
    return MPCSpec.of(controller, params, **options)


def _chunks(n_runs: int, kind: str, chunk_size: int | None) -> list[np.ndarray]:
    size = CHUNK_SIZE[kind] if chunk_size is None else int(chunk_size)
    return [np.arange(i, min(i + size, n_runs)) for i in range(0, n_runs, size)]


def mpc_basin(
    controller: str | MPCSpec = "mpc",
    *,
    vary: Mapping[str, tuple[float, float]] | None = None,
    grid: tuple[int, int] = (21, 21),
    t_final: float | None = None,
    x0: Sequence[float] | None = None,
    y_d: float | None = None,
    params: PVTOLParams = PVTOLParams(),
    controller_options: Mapping[str, Any] | None = None,
    actuator: Any = None,
    converge_tol: float = sweeps.CONVERGE_TOL,
    state_bound: float = sweeps.STATE_BOUND,
    theta_bound: float = sweeps.THETA_BOUND,
    substeps: int = SUBSTEPS,
    executor: concurrent.futures.Executor | None = None,
    chunk_size: int | None = None,
    progress: bool | None = None,
    checkpoint: str | os.PathLike | None = None,
) -> sweeps.BasinResult:
    """`sweeps.basin` of the linear or nonlinear MPC: its region of attraction under the limits.

    Parameters
    ----------
    controller : {"mpc", "nmpc"} or MPCSpec
        The MPC; with a name, ``make_controller(controller, params=params, **controller_options)``
        (options ``state_weight``, ``input_weight``, ``mpc``: its Ts, horizon, limits...).
    actuator : actuator.ActuatorSpec, optional
        The actuator block between the MPC and the plant, as in `simulate` (give the MPC the
        same limits through ``mpc={"limits": ...}``: then it never clips).
    substeps : int
        RK4 steps per period (module docstring).
    vary, grid, t_final, x0, y_d, params, converge_tol, state_bound, theta_bound, executor,
    chunk_size, progress, checkpoint
        As `sweeps.basin` (defaults: Algorithm 1's scenario, 30 s, y_d = 1, as the LQR's).
        The executor's workers rebuild the MPC from its spec.

    Returns
    -------
    sweeps.BasinResult
        ``accelerator`` is ``"rk4"``; ``failures`` lists the runs whose QP or NLP failed.
    """
    from pvtol_design.simulation.scenarios import paper_scenario

    spec = _spec_of(controller, params, controller_options)
    scenario = paper_scenario(spec.kind)
    t_final, converge_tol, state_bound, theta_bound, substeps = _common_checks(
        scenario.t_final if t_final is None else t_final, converge_tol, state_bound, theta_bound, substeps,
        chunk_size, executor)
    axes = sweeps.check_vary({"x": (-10.0, 10.0), "theta": (-1.5, 1.5)} if vary is None else vary)
    n1, n2 = sweeps.check_grid(grid)
    y_d = check_finite("y_d", scenario.y_d if y_d is None else y_d)
    base = np.zeros(len(STATES))
    base[_Y] = y_d
    if x0 is not None:
        base = sweeps.state_vector("x0", x0)
    (name1, lo1, hi1), (name2, lo2, hi2) = axes
    v1, v2 = np.linspace(lo1, hi1, n1), np.linspace(lo2, hi2, n2)
    a1, a2 = np.meshgrid(v1, v2, indexing="ij")
    x0s = np.tile(base, (a1.size, 1))
    x0s[:, STATES.index(name1)], x0s[:, STATES.index(name2)] = a1.ravel(), a2.ravel()
    fl, solvers = _context(spec, params, actuator, CHUNK_SIZE[spec.kind])  # also checks the spec in this process
    substeps = substeps_for(fl.info.sample_time, actuator, substeps)
    y_hover = mpc_hover_altitude(solvers[0], y_d, params.mass * params.gravity)
    pieces = _chunks(x0s.shape[0], spec.kind, chunk_size)
    tasks = [Task(spec, params, actuator, x0s[rows], np.full(rows.size, y_d), None, np.full(rows.size, y_hover),
                  t_final, substeps, state_bound, theta_bound, converge_tol, rows) for rows in pieces]
    fields = {"job": "mpc-basin", "spec": spec, "actuator": actuator, "grid": [n1, n2],
              "vary": [list(a) for a in axes], "params": params.as_dict(), "y_d": y_d, "x0": list(base),
              "t_final": t_final, "substeps": substeps, "state_bound": state_bound, "theta_bound": theta_bound,
              "converge_tol": converge_tol, "chunks": [int(p.size) for p in pieces]}
    merged, failures, wall = _run_tasks(tasks, pieces, x0s.shape[0], executor=executor, progress=progress,
                                        checkpoint=None if checkpoint is None else (checkpoint, fields))
    outcome = merged["outcome"].reshape(n1, n2)
    return sweeps.BasinResult(
        names=(name1, name2), values=(v1, v2), outcome=outcome, t_end=merged["t_end"].reshape(n1, n2),
        final_state=merged["final_state"].reshape(n1, n2, len(STATES)), counts=sweeps.outcome_counts(outcome),
        criterion=_criterion(t_final, converge_tol, state_bound, theta_bound, fl.info.sample_time, substeps),
        base_state=tuple(float(v) for v in base), y_d=y_d, t_final=t_final, algorithm=spec.kind,
        accelerator="rk4", elapsed=wall, compile_time=0.0, failures=tuple(failures), actuator=actuator,
    )


def metric_substeps(sample_time: float, dt: float, substeps: int = SUBSTEPS) -> tuple[int, int]:
    """(substeps, record stride) so that the records of a Monte Carlo's metrics fall every `dt`:
    Ts / dt must be an integer m; substeps is the smallest multiple of m >= `substeps`."""
    m = sample_time / dt
    if not (m >= 1 - 1e-9 and abs(m - round(m)) <= 1e-9 * max(1.0, m)):
        raise ValueError(f"dt ({dt:g} s) must divide the MPC's period Ts = {sample_time:g} s into whole steps "
                         "(the metrics are read from the RK4 substeps)")
    m = int(round(m))
    total = m * math.ceil(substeps / m)
    return total, total // m


def mpc_montecarlo(
    controller: str | MPCSpec = "mpc",
    *,
    n: int = 200,
    spread: Mapping[str, float] | None = None,
    distribution: str = "normal",
    seed: int | None = 0,
    x0: Sequence[float] | None = None,
    y_d: float | None = None,
    t_final: float | None = None,
    params: PVTOLParams = PVTOLParams(),
    controller_options: Mapping[str, Any] | None = None,
    actuator: Any = None,
    metrics: bool = True,
    dt: float = 0.01,
    converge_tol: float = sweeps.CONVERGE_TOL,
    state_bound: float = sweeps.STATE_BOUND,
    theta_bound: float = sweeps.THETA_BOUND,
    substeps: int = SUBSTEPS,
    executor: concurrent.futures.Executor | None = None,
    chunk_size: int | None = None,
    progress: bool | None = None,
    checkpoint: str | os.PathLike | None = None,
) -> sweeps.MonteCarloResult:
    """`sweeps.montecarlo` of the MPC: designed on the nominal `params`, flown on plants drawn
    around them (`sweeps.draw_parameters`, the same draws as the other controllers').

    A run converges to the hover where the nominal MPC's thrust balances the drawn weight
    (`mpc_hover_altitude`: the MPC has no integral action, so a mass mismatch shifts it).
    Metrics are read from the RK4 substeps every `dt` (Ts / dt a whole number,
    `metric_substeps`). Other arguments as `mpc_basin` and `sweeps.montecarlo` (default
    scenario Algorithm 1's, as the LQR's). ``accelerator`` of the result is ``"rk4"``.
    """
    from pvtol_design.simulation.scenarios import paper_scenario

    spec = _spec_of(controller, params, controller_options)
    scenario = paper_scenario(spec.kind)
    t_final, converge_tol, state_bound, theta_bound, substeps = _common_checks(
        scenario.t_final if t_final is None else t_final, converge_tol, state_bound, theta_bound, substeps,
        chunk_size, executor)
    x0_vec = sweeps.state_vector("x0", scenario.x0 if x0 is None else x0)
    y_d = check_finite("y_d", scenario.y_d if y_d is None else y_d)
    spread = sweeps.check_spread(sweeps.DEFAULT_SPREAD if spread is None else spread)
    dt = check_positive("dt", dt)
    fl, solvers = _context(spec, params, actuator, CHUNK_SIZE[spec.kind])
    substeps = substeps_for(fl.info.sample_time, actuator, substeps)
    stride = None
    if metrics:
        substeps, stride = metric_substeps(fl.info.sample_time, dt, substeps)
    draws = sweeps.draw_parameters(params, spread, n=n, distribution=distribution, seed=seed)
    ps = np.tile(fl.params, (n, 1))
    ps[:, list(fl.plant_index)] = draws
    if fl.actuator_arm is not None:  # the actuator turns (f, tau) into F, gamma with the plant's arm
        ps[:, fl.actuator_arm] = draws[:, sweeps.SPREAD_KEYS.index("arm_length")]
    weights = draws[:, 0] * draws[:, 1]
    y_hover = np.array([mpc_hover_altitude(solvers[0], y_d, w) for w in weights])
    pieces = _chunks(n, spec.kind, chunk_size)
    tasks = [Task(spec, params, actuator, np.tile(x0_vec, (rows.size, 1)), np.full(rows.size, y_d), ps[rows],
                  y_hover[rows], t_final, substeps, state_bound, theta_bound, converge_tol, rows, stride)
             for rows in pieces]
    fields = {"job": "mpc-montecarlo", "spec": spec, "actuator": actuator, "n": n, "spread": spread,
              "distribution": distribution, "seed": seed, "params": params.as_dict(), "x0": list(x0_vec),
              "y_d": y_d, "t_final": t_final, "metrics": bool(metrics), "dt": dt if metrics else None,
              "substeps": substeps, "state_bound": state_bound, "theta_bound": theta_bound,
              "converge_tol": converge_tol, "chunks": [int(p.size) for p in pieces]}
    merged, failures, wall = _run_tasks(tasks, pieces, n, executor=executor, progress=progress,
                                        checkpoint=None if checkpoint is None else (checkpoint, fields))
    values = merged["metrics"] if merged["metrics"] is not None else np.full((n, len(sweeps.METRIC_NAMES)), np.nan)
    return sweeps.MonteCarloResult(
        plant_params=draws, outcome=merged["outcome"], t_end=merged["t_end"], final_state=merged["final_state"],
        metrics={name: values[:, k].copy() for k, name in enumerate(sweeps.METRIC_NAMES)},
        counts=sweeps.outcome_counts(merged["outcome"]),
        criterion=_criterion(t_final, converge_tol, state_bound, theta_bound, fl.info.sample_time, substeps),
        nominal=params, spread=spread, distribution=distribution, seed=seed, x0=tuple(float(v) for v in x0_vec),
        y_d=y_d, t_final=t_final, algorithm=spec.kind, accelerator="rk4", elapsed=wall, compile_time=0.0,
        failures=tuple(failures),
    )
