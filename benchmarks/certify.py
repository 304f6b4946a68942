"""Benchmark of the Lyapunov certificates (issue 19 item 6, first cut).

Run by hand (not a test)::

    python benchmarks/certify.py [--quick] [--solver CLARABEL|SCS]

For Algorithm 1 (the paper's poles -1, -1, -1, -1) and the LQR (Q = I, R = I) on the paper's
vehicle: the wall time of a quadratic certificate, `pvtol_design.analysis.certify.certify`,
split into the SOS part (the bisection's solves, summed) and the whole call with its checks
(10^6 falsification samples, 1000 simulations), wall and CPU time of this process; medians of 3 interleaved repeats (1 with
--quick), the solver named. The issue's target: under 10 s for a quadratic certificate.
Degree 4 (alternation) is not implemented yet: nothing to time.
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
    args = parser.parse_args()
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


if __name__ == "__main__":
    main()
