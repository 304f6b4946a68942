"""Benchmark of issue 13, item 1: how long a slider move of the interactive gain design takes.

Run by hand (not a test)::

    python benchmarks/interactive.py            # numba (the default of the notebook), 40 moves of each kind
    python benchmarks/interactive.py --numpy    # the fast mode of the tests: no numba
    python benchmarks/interactive.py --moves 100

It builds `pvtol_design.outputs.interactive.InteractiveDesign` (no browser: ipywidgets
widgets in this process) and moves its sliders the way a user does, each value set through
``widget.value`` so that the widget's observer runs the update exactly as in a notebook:
first one slider step (0.05) at a time, as when a slider is dragged, through the natural
frequencies, dampings and the mass; then random jumps to new values. Every value is new
(the evaluation cache is cleared first), so no move is a cache hit.

Printed per stage, medians, 90th percentiles and maxima over the moves [ms]:

- ``compute``: gains (`design`), linearized loop and its response, the nonlinear
  simulation of the paper's Algorithm 1 scenario (30 s);
- ``draw``: redrawing the responses figure and encoding it as PNG;
- ``responses`` = compute + draw: what a slider move waits for before the responses show
  (the issue's budget: < 200 ms);
- ``extras``: the basin map on a coarse grid and the margins about hover, drawn after the
  responses;
- ``total``: both stages.

numba's compilation (or its load from the compile cache) happens while the widgets are
built, before the first move, and is reported separately.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time

os.environ.setdefault("PVTOL_DESIGN_BACKGROUND_COMPILE", "0")


def _jumps(n: int) -> list[dict[str, float]]:
    """n slider moves to random values: mostly the pole sliders, some plant parameters."""
    import numpy as np

    rng = np.random.default_rng(13)
    moves = []
    for k in range(n):
        kind = k % 5
        if kind in (0, 1):
            moves.append({"wn1" if kind == 0 else "wn2": float(np.round(rng.uniform(0.5, 3.0), 3))})
        elif kind in (2, 3):
            moves.append({"zeta1" if kind == 2 else "zeta2": float(np.round(rng.uniform(0.5, 2.0), 3))})
        else:
            name = ("mass", "inertia", "arm_length")[(k // 5) % 3]
            moves.append({name: float(np.round(rng.uniform(0.6, 2.0), 3))})
    return moves


def _steps(n: int) -> list[dict[str, float]]:
    """n moves of one slider step (0.05) each, as when a slider is dragged notch by notch."""
    moves = []
    sweeps = (("wn1", 1.0, +1), ("zeta2", 1.0, -1), ("mass", 1.0, +1), ("wn2", 1.0, +1), ("zeta1", 1.0, -1))
    per = max(1, n // len(sweeps))
    for name, start, sign in sweeps:
        for k in range(1, per + 1):
            moves.append({name: round(start + sign * 0.05 * k, 4)})
    return moves[:n]


def _percentile(values, q):
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(round(q * (len(ordered) - 1))))]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--moves", type=int, default=40, help="number of slider moves (default 40)")
    parser.add_argument("--numpy", action="store_true", help="numpy instead of numba (the tests' fast mode)")
    args = parser.parse_args(argv)

    from pvtol_design.outputs import interactive

    stages = ("compute", "draw", "responses", "extras", "total")
    for kind, moves in (("slider steps (0.05 each, dragging)", _steps(args.moves)),
                        ("random jumps (new values)", _jumps(args.moves))):
        interactive.clear_cache()
        start = time.perf_counter()
        ui = interactive.InteractiveDesign(fast=args.numpy)
        built = time.perf_counter() - start
        for move in moves:
            (name, value), = move.items()
            ui.widgets[name].value = value  # the observer runs the update
        history = ui.history
        print(f"\ninteractive gain design, {kind}: {len(history)} slider moves, "
              f"{'numpy' if args.numpy else 'numba'} simulations, basin grid "
              f"{ui.view.basin.values[0].size}x{ui.view.basin.values[1].size}, margins on")
        print(f"machine: {os.cpu_count()} cores, {platform.processor() or platform.machine()}, Python "
              f"{platform.python_version()}; load average {', '.join(f'{v:.2f}' for v in os.getloadavg())}")
        print(f"building the widgets and the first view (includes numba's load or compile): {built:.2f} s")
        print(f"{'stage':<10} {'median':>9} {'p90':>9} {'max':>9}   [ms]")
        for stage in stages:
            values = [1000 * record[stage] for record in history]
            print(f"{stage:<10} {statistics.median(values):9.1f} {_percentile(values, 0.9):9.1f} {max(values):9.1f}")
        slow = sum(record["responses"] > 0.2 for record in history)
        print(f"moves whose responses took more than 200 ms: {slow} of {len(history)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
