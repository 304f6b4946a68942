"""Benchmark of the open-air flights (issues 12 and 20): the flight computer's cost per sample,
numpy loop against the compiled loop (`pvtol_design.simulation.flight_kernel`), side by side.

Run by hand (not a test)::

    python benchmarks/flights.py [--quick] [--t-final 60] [--batch 100] [--paper] [--compile]

- one run and one batch of --batch seeds, exact state / KF / EKF (gust + noise), Algorithm 1
  on its paper scenario cut to --t-final seconds, Ts = 0.01 s: medians of interleaved repeats
  (numpy, numba, numpy, numba, ...), per sample (and per sample and run), the ratio, and the
  largest difference between the two loops' states;
- ``--paper``: Algorithm 3's paper-length flight (1500 s at Ts = 0.01 s, gust + noise, EKF)
  compiled, wall time; the numpy loop's time for it from its measured per-sample cost;
- ``--compile``: the cold compile of one controller's flight loop, in a fresh cache folder
  (a subprocess).

The numba loop is loaded (compiled) before the timings; the machine's load is printed.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time


def _timed(function) -> tuple[float, object]:
    start = time.perf_counter()
    out = function()
    return time.perf_counter() - start, out


def _cases(t_final: float, batch: int):
    from pvtol_design.controllers.estimators import Measurements
    from pvtol_design.model.environment import Gust
    from pvtol_design.simulation.open_air import Conditions

    meas = Measurements.from_sigmas((0.01, 0.01, 0.005), ("x", "y", "theta"), 0.01)
    gust = Gust(0.05, 1.0)
    conditions = {
        "exact state, gust": Conditions(gust=gust),
        "gust + noise, KF": Conditions(gust=gust, measurements=meas, estimator="kf"),
        "gust + noise, EKF": Conditions(gust=gust, measurements=meas, estimator="ekf"),
    }
    return [(f"{name}, {runs} run{'s' if runs > 1 else ''}", cond, runs)
            for runs in (1, batch) for name, cond in conditions.items()]


def side_by_side(t_final: float, batch: int, repeats: int) -> list[dict]:
    """Per-sample medians of the numpy and the compiled loop for each case."""
    import numpy as np

    from pvtol_design.simulation.open_air import fly

    rows = []
    samples = int(round(t_final / 0.01)) + 1
    for name, cond, runs in _cases(t_final, batch):
        def run(acc, cond=cond, runs=runs):
            return fly(algorithm=1, t_final=t_final, conditions=cond, n_runs=runs, seed=0, accelerator=acc)

        run("numba")  # compile or load, first calls
        times = {"numpy": [], "numba": []}
        flights = {}
        for _ in range(repeats):
            for acc in ("numpy", "numba"):
                seconds, flights[acc] = _timed(lambda acc=acc: run(acc))
                times[acc].append(seconds)
        diff = float(np.nanmax(np.abs(flights["numpy"].states - flights["numba"].states)))
        med = {acc: statistics.median(v) for acc, v in times.items()}
        rows.append({"case": name, "runs": runs, "numpy": med["numpy"], "numba": med["numba"],
                     "per_sample_numpy": med["numpy"] / samples, "per_sample_numba": med["numba"] / samples,
                     "ratio": med["numpy"] / med["numba"], "diff": diff})
    return rows


def paper_flight(per_sample_numpy: float) -> dict:
    """Algorithm 3, 1500 s at Ts = 0.01 s, gust + noise, EKF, compiled: wall time."""
    from pvtol_design.controllers.estimators import Measurements
    from pvtol_design.model.environment import Gust
    from pvtol_design.simulation.open_air import Conditions, fly

    meas = Measurements.from_sigmas((0.01, 0.01, 0.005), ("x", "y", "theta"), 0.01)
    cond = Conditions(gust=Gust(0.05, 1.0), measurements=meas, estimator="ekf")
    fly(algorithm=3, t_final=1.0, conditions=cond, accelerator="numba")  # load
    seconds, flight = _timed(lambda: fly(algorithm=3, conditions=cond, accelerator="numba"))
    samples = flight.t.size
    return {"samples": samples, "seconds": seconds, "numpy_estimate": samples * per_sample_numpy,
            "outcome": str(flight.outcome_names[0])}


def cold_compile() -> float:
    """Seconds of a fresh process's first compiled flight (Algorithm 1, EKF) in an empty cache."""
    code = ("import time; t = time.perf_counter()\n"
            "from pvtol_design.controllers.estimators import Measurements\n"
            "from pvtol_design.simulation.open_air import Conditions, fly\n"
            "m = Measurements.from_sigmas((0.01, 0.01, 0.005), ('x', 'y', 'theta'), 0.01)\n"
            "fly(algorithm=1, t_final=0.1, conditions=Conditions(measurements=m, estimator='ekf'), accelerator='numba')\n"
            "print(time.perf_counter() - t)\n")
    with tempfile.TemporaryDirectory() as folder:
        env = {**os.environ, "PVTOL_DESIGN_CACHE_DIR": folder, "PVTOL_DESIGN_NOTICES": "0"}
        out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    return float(out.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="3 repeats instead of 5")
    parser.add_argument("--t-final", type=float, default=60.0)
    parser.add_argument("--batch", type=int, default=100)
    parser.add_argument("--paper", action="store_true", help="also Algorithm 3's 1500 s EKF flight")
    parser.add_argument("--compile", action="store_true", help="also a cold compile in a fresh cache")
    args = parser.parse_args()

    repeats = 3 if args.quick else 5
    rows = side_by_side(args.t_final, args.batch, repeats)
    samples = int(round(args.t_final / 0.01)) + 1
    print(f"Algorithm 1, {args.t_final:g} s at Ts = 0.01 s ({samples} samples), medians of {repeats} "
          f"interleaved repeats; load average before: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores\n")
    print("| case | numpy per sample | compiled per sample | per sample and run (compiled) | numpy / compiled | max state diff |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['case']} | {r['per_sample_numpy'] * 1e6:.4g} us | {r['per_sample_numba'] * 1e6:.4g} us | "
              f"{r['per_sample_numba'] / r['runs'] * 1e6:.3g} us | {r['ratio']:.3g}x | {r['diff']:.1e} |")
    if args.paper:
        ekf = next(r for r in rows if r["case"] == "gust + noise, EKF, 1 run")
        p = paper_flight(ekf["per_sample_numpy"])
        print(f"\nAlgorithm 3, 1500 s at Ts = 0.01 s ({p['samples']} samples), gust + noise, EKF, compiled: "
              f"{p['seconds']:.3g} s ({p['outcome']}); the numpy loop at its measured {ekf['per_sample_numpy'] * 1e3:.3g} "
              f"ms per sample: about {p['numpy_estimate']:.0f} s")
    if args.compile:
        print(f"\ncold compile of one controller's flight loop (fresh process, empty cache): {cold_compile():.1f} s")
    print(f"\nload average after: {' / '.join(f'{v:.1f}' for v in os.getloadavg())} (other jobs share the machine)")


if __name__ == "__main__":
    main()
