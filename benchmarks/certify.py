"""Benchmark of the Lyapunov certificates (issue 19 item 6, first cut).

Run by hand (not a test)::

    python benchmarks/certify.py [--quick] [--solver CLARABEL|SCS]

For Algorithm 1 (the paper's poles -1, -1, -1, -1) and the LQR (Q = I, R = I) on the paper's
vehicle: the wall time of a quadratic certificate, `pvtol_design.analysis.certify.certify`,
split into the SOS part (the bisection's solves, summed) and the whole call with its checks
(10^6 falsification samples, 1000 simulations), wall and CPU time of this process; medians of 3 interleaved repeats (1 with
--quick), the solver named. The issue's target: under 10 s for a quadratic certificate.
Degree 4 (alternation) is not implemented yet: nothing to time.

With --basin: also the comparison with the simulated basin (issue 19 item 3: the x-theta and
y-ydot maps, 100x100, and their zooms, 41x41; the Monte Carlo volume, 10^6 samples, 2000
flights). With --optimize: the pole search of item 4 (`optimize_poles`, 10 candidates on
a, b in 0.5, 1, 1.5, 2, then the paper's and the best design with the checks); target < 10 min.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time
import warnings


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="one repeat instead of three")
    parser.add_argument("--solver", default="CLARABEL", choices=("CLARABEL", "SCS"))
    parser.add_argument("--no-check", action="store_true", help="time the SOS part only (no falsification, no flights)")
    parser.add_argument("--basin", action="store_true", help="also time the comparison with the simulated basin")
    parser.add_argument("--optimize", action="store_true", help="only time the pole search of item 4")
    args = parser.parse_args()
    if args.optimize:
        return _optimize(args.solver)
    import cvxpy

    from pvtol_design.analysis.certify import certify
    from pvtol_design.controllers.algorithms import make_controller

    repeats = 1 if args.quick else 3
    cases = {"Algorithm 1": make_controller(1), "LQR": make_controller("lqr")}
    rows: dict[str, list] = {name: [] for name in cases}
    for _ in range(repeats):
        for name, ctrl in cases.items():
            start, cpu = time.perf_counter(), time.process_time()
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # cvxpy's "solution may be inaccurate" at infeasible levels
                cert = certify(ctrl, solver=args.solver, check=not args.no_check)
            rows[name].append((cert, time.perf_counter() - start, time.process_time() - cpu))
    print(f"Measured {time.strftime('%Y-%m-%d %H:%M')} on {os.cpu_count()} cores, Python {platform.python_version()}, "
          f"cvxpy {cvxpy.__version__}, solver {args.solver}; load average {os.getloadavg()[0]:.1f}")
    print(f"{'controller':12} {'level':>9} {'status':>10} {'solves':>6} {'SOS wall [s]':>13} {'total wall [s]':>15} "
          f"{'total CPU [s]':>14}")
    for name, results in rows.items():
        cert = results[-1][0]
        sos_time = statistics.median(c.solve_time for c, _, _ in results)
        total = statistics.median(t for _, t, _ in results)
        cpu = statistics.median(c for _, _, c in results)
        print(f"{name:12} {cert.level:9.4g} {('proved' if cert.proved else cert.status[:10]):>10} "
              f"{len(cert.steps):6d} {sos_time:13.2f} {total:15.2f} {cpu:14.2f}")
    print("degree 4: not implemented (no alternation yet)")
    if args.basin:
        _basin(cases, {name: results[-1][0] for name, results in rows.items()})


def _basin(cases, certs) -> None:
    from pvtol_design.analysis.certify import BASIN_SLICES, box_volume, compare_slice, polynomial_loop

    print(f"{'controller':12} {'slice':8} {'share':>10} {'inside':>7} {'diverged':>8} {'wall [s]':>9}")
    for name, ctrl in cases.items():
        for slice_name in BASIN_SLICES:
            start = time.perf_counter()
            comp = compare_slice(certs[name], ctrl, slice_name=slice_name, progress=False)
            print(f"{name:12} {slice_name:8} {comp.share:10.3g} {comp.inside_points:7d} {comp.inside_diverged:8d} "
                  f"{time.perf_counter() - start:9.2f}")
        start = time.perf_counter()
        vol = box_volume(certs[name], polynomial_loop(ctrl))
        print(f"{name:12} {'6-D box':8} volume {vol.volume:.4g} +- {vol.std_error:.2g} (closed form {vol.closed_form}), "
              f"converged share {vol.converged_share:.3g}, {time.perf_counter() - start:.2f} s")


def _optimize(solver: str) -> None:
    from pvtol_design.analysis.certify import optimize_poles

    start, cpu = time.perf_counter(), time.process_time()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        search = optimize_poles(solver=solver)
    print(f"Measured {time.strftime('%Y-%m-%d %H:%M')}, solver {solver}, load average {os.getloadavg()[0]:.1f}: "
          f"pole search {time.perf_counter() - start:.1f} s wall, {time.process_time() - cpu:.1f} s CPU, "
          f"{len(search.candidates)} candidates")
    for label, d in (("paper", search.paper), ("best", search.best)):
        print(f"  {label:6} poles {d.poles}: level {d.certificate.level:.4g}, volume {d.volume:.4g}, "
              f"proved {d.certificate.proved}, settling {d.settling_time:.3g} s")


if __name__ == "__main__":
    main()
