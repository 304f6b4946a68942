"""What the open air does to each controller: wind offsets, RMS errors, noise-seed Monte Carlo.

- `wind_offsets`: the steady-state offset of x, y and theta under a constant wind force,
  for each controller on its paper scenario (deterministic, `simulate`'s fast path).
  A constant force d_x is balanced only by a tilt theta* = -atan(d_x / (m g)) (every
  controller that holds position ends there). A static law (Algorithms 1-3, the LQR) makes
  that tilt only from a position error, so it holds an offset in x, or drifts downwind
  when its saturations cannot command the tilt (Algorithm 3 beyond ~0.1 m g); the
  tracking controller integrates the flat-point position error, so the flat point
  xbar = x + eps sin theta returns to its reference and x keeps only the geometric
  lever -eps sin theta* forced by the tilt.
- `rms_table`: the RMS deviation of x, y, theta from the same controller's still-air,
  noise-free flight under a stochastic gust and under sensor noise with each estimator,
  and the RMS estimation errors, averaged over noise seeds.
- `noise_montecarlo`: per-seed RMS errors of one controller under given conditions, in
  chunks of independent seeds (`pvtol_design.simulation.open_air.run_generators`), on an
  optional executor.
"""

from __future__ import annotations

import concurrent.futures
import math
from dataclasses import dataclass, replace
from typing import Any, Mapping, Sequence

import numpy as np

from pvtol_design.model.environment import Gust, constant_wind
from pvtol_design.model.params import PVTOLParams
from pvtol_design.simulation.open_air import Conditions, fly

#: Controllers the tables fly, by name.
TABLE_CONTROLLERS: tuple[str, ...] = ("1", "2", "3", "lqr", "tracking")
#: Duration of the tracking controller's hover-hold flight [s].
TRACKING_HOLD = 120.0
#: A mean speed over the last tenth of a run above this [m/s] means the vehicle is drifting
#: downwind: Algorithm 3 beyond its tilt limit drifts at ~3 m/s under d_x = 0.1 N, while
#: Algorithm 2's slow limit cycle (sec 2.2; a period of thousands of seconds here) moves at
#: ~0.02 m/s and is not a drift.
DRIFT_SPEED = 0.1


def table_controller(name: str, params: PVTOLParams = PVTOLParams(), options: Mapping[str, Any] | None = None):
    """(controller block, scenario) of a table row: the paper controllers on their paper
    scenarios; ``"tracking"`` holds hover at (0, 1) for `TRACKING_HOLD` s with integral action,
    from Algorithm 1's initial state. `options` go to `make_controller`."""
    from pvtol_design.controllers.algorithms import make_controller
    from pvtol_design.simulation.scenarios import Scenario, paper_scenario, parse_algorithm

    if name == "tracking":
        from pvtol_design.controllers.tracking import make_tracking_controller
        from pvtol_design.model.flat import plan_point_to_point

        traj = plan_point_to_point((0.0, 1.0), (0.0, 1.0), TRACKING_HOLD, params=params)
        x0 = paper_scenario(1).x0
        return make_tracking_controller(traj), Scenario("tracking-hover", None, x0, 1.0, TRACKING_HOLD)
    algorithm = parse_algorithm(name)
    return make_controller(algorithm, params=params, **dict(options or {})), paper_scenario(algorithm)


@dataclass(frozen=True)
class OffsetRow:
    """Final errors of one controller under a constant wind.

    x, y (= y - y_d), theta: the state's errors; xbar, ybar: the flat point's
    (x + eps sin theta, y + eps cos theta - (y_d + eps), eps = I / (m l)), which the
    tracking controller's integral action drives to zero; xdot: the drift speed, the mean
    of xdot over the last tenth of the run (a limit cycle, as Algorithm 2's, does not drift).
    """

    controller: str
    scenario: str
    status: str
    x: float
    y: float
    theta: float
    xbar: float
    ybar: float
    xdot: float
    t_final: float

    @property
    def drifts(self) -> bool:
        """Whether the vehicle is still moving downwind at the end (|xdot| > `DRIFT_SPEED`)."""
        return abs(self.xdot) > DRIFT_SPEED

    def as_dict(self) -> dict[str, Any]:
        keys = ("controller", "scenario", "status", "x", "y", "theta", "xbar", "ybar", "xdot", "t_final")
        return {**{k: getattr(self, k) for k in keys}, "drifts": self.drifts}


def wind_offsets(
    force: Sequence[float] = (0.1, 0.0),
    *,
    controllers: Sequence[str] = TABLE_CONTROLLERS,
    params: PVTOLParams = PVTOLParams(),
    drag: float = 0.0,
    t_final: float | None = None,
    accelerator: str = "auto",
) -> list[OffsetRow]:
    """Final regulation errors (x, y - y_d, theta) under a constant wind `force` (d_x, d_y) [N].

    Each controller flies its table scenario (`table_controller`) to its end, or to
    `t_final` [s] when that is shorter.

    Examples
    --------
    >>> from pvtol_design import wind_offsets
    >>> (row,) = wind_offsets((0.1, 0.0), controllers=["1"], accelerator="numpy")
    >>> round(row.theta, 5)      # tan(theta*) = -d_x / (m g) = -0.1
    -0.09967
    >>> round(row.x, 4)          # -d_x / k3 - (k1 / k3) theta*
    0.6973
    """
    from pvtol_design.simulation.simulate import simulate

    wind = constant_wind(force)
    rows = []
    for name in controllers:
        controller, run = table_controller(name, params)
        duration = run.t_final if t_final is None else min(run.t_final, t_final)
        r = simulate(controller, scenario=run, t_final=duration, params=params, drag=drag, wind=wind,
                     accelerator=accelerator)
        f = r.final_state()
        eps = params.inertia / (params.mass * params.arm_length)
        xbar = f["x"] + eps * math.sin(f["theta"])
        ybar = f["y"] + eps * math.cos(f["theta"]) - (run.y_d + eps)
        x, t = r.signal("x"), np.asarray(r.t)
        tail = t >= 0.9 * t[-1]
        drift = float((x[tail][-1] - x[tail][0]) / (t[tail][-1] - t[tail][0]))
        rows.append(OffsetRow(name, run.name, r.status, f["x"], f["y"] - run.y_d, f["theta"], xbar, ybar, drift, r.t_end))
    return rows


def standard_cases(*, gust: Gust = Gust(0.05, 1.0), sigmas: Sequence[float] = (0.01, 0.01, 0.005),
                   sample_time: float = 0.01, drag: float = 0.0) -> dict[str, Conditions]:
    """The table's cases: the gust on true-state feedback, and noisy x, y, theta with the KF and
    the EKF, with and without the gust."""
    from pvtol_design.controllers.estimators import Measurements

    meas = Measurements.from_sigmas(sigmas, ("x", "y", "theta"), sample_time)
    return {
        "gust, true state": Conditions(drag=drag, gust=gust, sample_time=sample_time),
        "noise, kf": Conditions(drag=drag, measurements=meas, estimator="kf", process_psd=gust.psd() + 1e-6 * np.eye(3)),
        "noise, ekf": Conditions(drag=drag, measurements=meas, estimator="ekf", process_psd=gust.psd() + 1e-6 * np.eye(3)),
        "gust + noise, kf": Conditions(drag=drag, gust=gust, measurements=meas, estimator="kf"),
        "gust + noise, ekf": Conditions(drag=drag, gust=gust, measurements=meas, estimator="ekf"),
    }


def rms_table(
    cases: Mapping[str, Conditions] | None = None,
    *,
    controllers: Sequence[str] = TABLE_CONTROLLERS,
    params: PVTOLParams = PVTOLParams(),
    n_runs: int = 20,
    seed: int = 0,
    t_final: float | None = 60.0,
) -> list[dict[str, Any]]:
    """Rows (controller, case, RMS deviations and estimation errors, means over `n_runs` seeds).

    Each flight lasts its scenario's duration capped at `t_final` [s] (None: no cap).

    Examples
    --------
    >>> from pvtol_design import Conditions, Measurements, rms_table
    >>> cases = {"noise, kf": Conditions(measurements=Measurements.from_sigmas((0.01, 0.01, 0.005)), estimator="kf")}
    >>> rows = rms_table(cases, controllers=["1"], n_runs=2, t_final=2)
    >>> len(rows), sorted(rows[0])[:4]
    (1, ['case', 'controller', 'est_rms_theta', 'est_rms_x'])
    """
    cases = standard_cases() if cases is None else cases
    rows = []
    for name in controllers:
        controller, run = table_controller(name, params)
        duration = run.t_final if t_final is None else min(run.t_final, t_final)
        for case, conditions in cases.items():
            clean = fly(controller, scenario=run, t_final=duration, params=params, conditions=conditions.still())
            flight = fly(controller, scenario=run, t_final=duration, params=params, conditions=conditions,
                         n_runs=n_runs, seed=seed)
            dev, est = flight.deviation_rms(clean), flight.estimation_rms()
            rows.append({
                "controller": name, "case": case, "t_final": duration,
                "runs_ok": int(np.sum(flight.outcome == 0)), "runs": n_runs,
                **{f"rms_{k}": float(np.mean(v)) for k, v in dev.items()},
                **({f"est_rms_{k}": float(np.mean(v)) for k, v in est.items()} if conditions.estimator != "none" else {}),
            })
    return rows


@dataclass(frozen=True)
class NoiseMonteCarlo:
    """Per-seed results of `noise_montecarlo`: RMS deviations from the clean flight, outcome."""

    seed: int
    rms: dict[str, np.ndarray]
    estimation_rms: dict[str, np.ndarray] | None
    outcome: np.ndarray
    t_final: float

    def summary(self) -> dict[str, dict[str, float]]:
        out = {}
        tables = [("rms", self.rms)] + ([("est_rms", self.estimation_rms)] if self.estimation_rms else [])
        for prefix, table in tables:
            for key, values in table.items():
                out[f"{prefix}_{key}"] = {"mean": float(np.mean(values)), "std": float(np.std(values)),
                                          "p95": float(np.percentile(values, 95))}
        return out


def _chunk(task: tuple) -> tuple:
    """One chunk of seeds (a top-level function, so that a process pool can run it)."""
    spec, conditions, first, count, seed = task
    controller, run = table_controller(spec["controller"], spec["params"], spec["options"])
    run = replace(run, **spec["run"])
    clean = fly(controller, scenario=run, params=spec["params"], conditions=conditions.still())
    flight = fly(controller, scenario=run, params=spec["params"], conditions=conditions,
                 n_runs=count, first_run=first, seed=seed)
    est = flight.estimation_rms() if conditions.estimator != "none" else None
    return first, flight.deviation_rms(clean), est, flight.outcome


def noise_montecarlo(
    controller: str,
    conditions: Conditions,
    *,
    n: int = 100,
    seed: int = 0,
    params: PVTOLParams = PVTOLParams(),
    t_final: float | None = 60.0,
    x0: Sequence[float] | None = None,
    y_d: float | None = None,
    controller_options: Mapping[str, Any] | None = None,
    chunk_size: int = 25,
    executor: concurrent.futures.Executor | None = None,
    checkpoint: Any = None,
) -> NoiseMonteCarlo:
    """Per-seed RMS errors of `controller` (a `TABLE_CONTROLLERS` name) under `conditions`.

    Runs 0 .. n-1 of `seed`, `chunk_size` at a time (in this process or on `executor`);
    every run's noise depends only on (seed, run index), so the result does not depend on
    the chunking or the executor (to rounding). Each run lasts the scenario's duration
    (overridden by x0, y_d) capped at `t_final` [s] (None: no cap). With `checkpoint` (a
    path) every finished chunk is appended durably (`analysis.checkpoint`); the same call
    resumes from it, and a checkpoint of other arguments is refused naming the difference.

    Examples
    --------
    >>> from pvtol_design import Conditions, Measurements, noise_montecarlo
    >>> conditions = Conditions(measurements=Measurements.from_sigmas((0.01, 0.01, 0.005)), estimator="kf")
    >>> result = noise_montecarlo("1", conditions, n=3, t_final=2)
    >>> result.outcome.tolist(), sorted(result.rms)
    ([0, 0, 0], ['theta', 'x', 'y'])
    """
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ValueError(f"n must be an integer >= 1, got {n!r}")
    if isinstance(chunk_size, bool) or not isinstance(chunk_size, int) or chunk_size < 1:
        raise ValueError(f"chunk_size must be an integer >= 1, got {chunk_size!r}")
    _, run = table_controller(controller, params, controller_options)
    given = {"x0": tuple(x0) if x0 is not None else None, "y_d": y_d,
             "t_final": min(run.t_final, t_final) if t_final is not None else None}
    spec = {"controller": controller, "params": params, "options": dict(controller_options or {}),
            "run": {k: v for k, v in given.items() if v is not None}}
    duration = spec["run"].get("t_final", run.t_final)
    tasks = [(spec, conditions, i, min(chunk_size, n - i), seed) for i in range(0, n, chunk_size)]
    store = _noise_checkpoint(checkpoint, spec, conditions, n, seed, chunk_size)
    results = _run_noise_chunks(tasks, executor, store)
    rms = {k: np.concatenate([r[1][:, i] for r in results]) for i, k in enumerate(("x", "y", "theta"))}
    est = None if results[0][2] is None else {
        k: np.concatenate([r[2][:, i] for r in results]) for i, k in enumerate(("x", "y", "theta"))}
    return NoiseMonteCarlo(seed, rms, est, np.concatenate([r[3] for r in results]).astype(np.int8), float(duration))


#: The arrays a noise Monte Carlo chunk stores in a checkpoint.
_NOISE_KEYS = ("outcome", "rms", "estimation_rms")


def _noise_checkpoint(path, spec, conditions, n, seed, chunk_size):
    """The `Checkpoint` of a noise Monte Carlo (None without a path)."""
    if path is None:
        return None
    from pvtol_design.analysis import checkpoint as ckpt

    run = spec["run"]  # named as noise_montecarlo's arguments; `conditions` field by field (arrays in full)
    fields = ckpt.fingerprint(kind="noise montecarlo", controller=spec["controller"], params=spec["params"].as_dict(),
                              controller_options=spec["options"], x0=run.get("x0"), y_d=run.get("y_d"),
                              t_final=run.get("t_final"), conditions=conditions, n=n, seed=seed, chunk_size=chunk_size)
    return ckpt.Checkpoint(path, fields, keys=_NOISE_KEYS)


def _run_noise_chunks(tasks, executor, store) -> list[tuple]:
    """Every chunk's (first, rms (k, 3), estimation rms (k, 3) or None, outcome), in order;
    chunks in `store` are read back, the others run (here or on `executor`) and recorded."""
    done = {}
    if store is not None:
        for index, entry in store.finished.items():
            done[index] = (tasks[index][2], entry["rms"], entry["estimation_rms"], entry["outcome"])
    todo = [i for i in range(len(tasks)) if i not in done]

    def keep(index, result):
        first, rms, est, outcome = result
        rms = np.column_stack([rms[k] for k in ("x", "y", "theta")])
        est = None if est is None else np.column_stack([est[k] for k in ("x", "y", "theta")])
        done[index] = (first, rms, est, outcome)
        if store is not None:
            store.record(index, {"outcome": outcome, "rms": rms, "estimation_rms": est})

    if executor is None:
        for i in todo:
            keep(i, _chunk(tasks[i]))
    else:
        futures = {executor.submit(_chunk, tasks[i]): i for i in todo}
        for future in concurrent.futures.as_completed(futures):
            keep(futures[future], future.result())
    return [done[i] for i in range(len(tasks))]


__all__ = ["TABLE_CONTROLLERS", "wind_offsets", "rms_table", "standard_cases", "noise_montecarlo",
           "NoiseMonteCarlo", "OffsetRow", "table_controller"]
