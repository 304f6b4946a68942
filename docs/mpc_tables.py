"""Print the tables of issue 18 item 7: which controllers fly Algorithm 3's climb within
thrust and gimbal limits (`pvtol_design.analysis.limits_study`).

    python docs/mpc_tables.py [--quick]

--quick leaves the nonlinear MPC out of the grid (each of its 300 s runs solves 6000 NLPs).
"""

from __future__ import annotations

import argparse
import time

from pvtol_design.analysis.limits_study import STUDY_CONTROLLERS, format_runs, limited_runs, limits_grid


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    args = parser.parse_args()
    start = time.perf_counter()
    print("Algorithm 3's climb (x0 = 0.4, 0.1, 0.3, 0.2, 0.1, 0.5; y_d = 20), F <= 1.5 N, |gamma| <= 10 deg, 300 s\n")
    print(format_runs(limited_runs()))
    grid_controllers = tuple(c for c in STUDY_CONTROLLERS if not (args.quick and c == "nmpc"))
    print("\nGrid of limits (300 s each): outcome, settled at [s]\n")
    grid = limits_grid(controllers=grid_controllers)
    header = "| F max [N] | gimbal [deg] | " + " | ".join(r.controller for r in next(iter(grid.values()))) + " |"
    print(header)
    print("|" + "---|" * (2 + len(grid_controllers)))
    for (thrust, gimbal), rows in grid.items():
        cells = []
        for r in rows:
            if r.status != "ok":
                cells.append(f"{r.status} {r.t_end:.3g} s")
            elif r.settled_at == r.settled_at:
                cells.append(f"settled {r.settled_at:.3g} s")
            else:
                cells.append(f"off {r.final_position_error:.3g} m")
        print(f"| {thrust:g} | {gimbal:g} | " + " | ".join(cells) + " |")
    print(f"\n({time.perf_counter() - start:.0f} s)")


if __name__ == "__main__":
    main()
