"""Print the open-air tables of the README (issue 12): wind offsets and RMS errors.

    python docs/open_air_tables.py [--runs 20] [--t-final 60]

Wind offsets: each controller on its paper scenario (the tracking controller: a hover hold of
120 s from Algorithm 1's initial state) under a constant d_x, `simulate`'s fast path, rtol 1e-9.
RMS: `analysis.open_air.rms_table` with its standard cases (gust sd 0.05 N, T = 1 s; sensor
noise sd 1 cm, 1 cm, 5 mrad at 100 Hz), means over --runs seeds, each flight capped at
--t-final s of its scenario. A row of the RMS table is also one command line, a noise Monte
Carlo of the same seeds (README: "pvtol-design montecarlo --algorithm K --n 20 --t-final 60"
with the case's options: "gust, true state" --gust 0.05,1; "noise, kf" / "noise, ekf"
--noise 0.01,0.01,0.005 --estimator kf / ekf --process-psd 0.005001,0.005001,1e-6 (the gust's
2 sigma^2 T plus the floor 1e-6, as `standard_cases` gives the filters); "gust + noise, ..." the
same with --gust 0.05,1 in place of --process-psd).
"""

from __future__ import annotations

import argparse
import time

from pvtol_design.analysis import open_air as air

OFFSET_HEADER = (
    "| d_x [N] | controller | status | x [m] | y - y_d [m] | theta [rad] | flat-point xbar [m] | drift [m/s] | t_final [s] |\n"
    "|---|---|---|---|---|---|---|---|---|"
)
RMS_HEADER = (
    "| controller | case | runs ok | RMS dev x [m] | y [m] | theta [rad] | RMS est. error x [m] | y [m] | theta [rad] |\n"
    "|---|---|---|---|---|---|---|---|---|"
)


def offset_table(forces=(0.02, 0.1)) -> str:
    """The wind-offset table (markdown) for constant forces d_x in `forces` [N]."""
    lines = [OFFSET_HEADER]
    for force in forces:
        for r in air.wind_offsets((force, 0.0)):
            lines.append(f"| {force:g} | {r.controller} | {r.status}{' (drifts)' if r.drifts else ''} | {r.x:.4g} | {r.y:.2g} | "
                         f"{r.theta:.5f} | {r.xbar:.3g} | {r.xdot:.2g} | {r.t_final:g} |")
    return "\n".join(lines)


def rms_markdown(rows) -> str:
    """The RMS table (markdown) of `analysis.open_air.rms_table` rows."""
    lines = [RMS_HEADER]
    for r in rows:
        est = " | ".join(f"{r[f'est_rms_{k}']:.3g}" if f"est_rms_{k}" in r else "-" for k in ("x", "y", "theta"))
        lines.append(f"| {r['controller']} | {r['case']} | {r['runs_ok']}/{r['runs']} | {r['rms_x']:.3g} | {r['rms_y']:.3g} | "
                     f"{r['rms_theta']:.3g} | {est} |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=20)
    parser.add_argument("--t-final", type=float, default=60.0)
    parser.add_argument("--forces", default="0.02,0.1")
    args = parser.parse_args()
    start = time.perf_counter()
    print(offset_table(tuple(float(f) for f in args.forces.split(","))))
    print(f"\n(wind offsets: {time.perf_counter() - start:.1f} s)\n")
    start = time.perf_counter()
    print(rms_markdown(air.rms_table(n_runs=args.runs, t_final=args.t_final)))
    print(f"\n(RMS table: {time.perf_counter() - start:.1f} s, {args.runs} seeds, flights of at most {args.t_final:g} s)")


if __name__ == "__main__":
    main()
