"""Benchmark of the open-air flights (issue 12): the flight computer's cost per sample.

Run by hand (not a test)::

    python benchmarks/flights.py [--quick]

Medians of interleaved repeats (A, B, C, ... then A, B, C, ...), Algorithm 1 on its paper
scenario cut to --t-final seconds (default 10), Ts = 0.01 s. Baseline measured in the same
run: the same noise-free sampled-data loop through `simulate(..., backend="python-control",
sample_time=0.01)` (python-control's `input_output_response` on the plant between samples),
the nearest thing python-control itself offers; and 20 single flights against one batch of 20.
"""

from __future__ import annotations

import argparse
import statistics
import time


def _timed(function) -> float:
    start = time.perf_counter()
    function()
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="3 repeats instead of 7")
    parser.add_argument("--t-final", type=float, default=10.0)
    args = parser.parse_args()

    from pvtol_design.controllers.estimators import Measurements
    from pvtol_design.model.environment import Gust
    from pvtol_design.simulation.open_air import Conditions, fly
    from pvtol_design.simulation.simulate import simulate

    t_final = args.t_final
    meas = Measurements.from_sigmas((0.01, 0.01, 0.005), ("x", "y", "theta"), 0.01)
    gust = Gust(0.05, 1.0)
    cases = {
        "python-control sampled loop (baseline)": lambda: simulate(algorithm=1, backend="python-control",
                                                                   sample_time=0.01, t_final=t_final),
        "fly: exact state, still air": lambda: fly(algorithm=1, t_final=t_final),
        "fly: gust + noise, KF": lambda: fly(algorithm=1, t_final=t_final,
                                             conditions=Conditions(gust=gust, measurements=meas, estimator="kf")),
        "fly: gust + noise, EKF": lambda: fly(algorithm=1, t_final=t_final,
                                              conditions=Conditions(gust=gust, measurements=meas, estimator="ekf")),
        "fly: EKF, one batch of 20 seeds": lambda: fly(algorithm=1, t_final=t_final, n_runs=20,
                                                       conditions=Conditions(gust=gust, measurements=meas, estimator="ekf")),
    }
    for case in cases.values():  # warm up: imports, first calls
        case()
    repeats = 3 if args.quick else 7
    times: dict[str, list[float]] = {name: [] for name in cases}
    for _ in range(repeats):
        for name, case in cases.items():
            times[name].append(_timed(case))
    samples = int(round(t_final / 0.01)) + 1
    base = statistics.median(times["python-control sampled loop (baseline)"])
    print(f"Algorithm 1, {t_final:g} s at Ts = 0.01 s ({samples} samples), medians of {repeats} interleaved repeats\n")
    print("| case | median [s] | per sample [ms] | vs baseline |")
    print("|---|---|---|---|")
    for name, values in times.items():
        med = statistics.median(values)
        print(f"| {name} | {med:.3g} | {med / samples * 1e3:.3g} | {med / base:.3g}x |")
    single = statistics.median(times["fly: gust + noise, EKF"])
    batch = statistics.median(times["fly: EKF, one batch of 20 seeds"])
    print(f"\nEKF: one batch of 20 seeds takes {batch / single:.2f}x one seed ({20 * single / batch:.1f}x faster "
          "than 20 single flights)")


if __name__ == "__main__":
    main()
