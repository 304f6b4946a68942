"""Regenerate the README's figures, and print the text the README quotes with them.

Run from anywhere (the paths are relative to this file)::

    python docs/make_figures.py            # figures + the example's output + Table 1 (markdown)
    python docs/make_figures.py --figures  # figures only

Each figure is made by the README's own command line, ``pvtol-design simulate --algorithm K
--plot docs/figures/algK_paper_scenario.png`` (called as ``cli.main``), on the paper's
scenario of that algorithm (secs 2.1.1, 2.2.1, 2.3.1: Figs 3-8 of the paper, states x, y,
theta on the left and inputs tau, f on the right). Nothing here holds model logic.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import os
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
FIGURES = HERE / "figures"
ALGORITHMS = (1, 2, 3)


def figure_path(algorithm: int) -> Path:
    """docs/figures/alg<K>_paper_scenario.png."""
    return FIGURES / f"alg{algorithm}_paper_scenario.png"


def simulate_command(algorithm: int, path: Path) -> list[str]:
    """The argv of the README's example, with the figure written to `path`."""
    return ["simulate", "--algorithm", str(algorithm), "--plot", str(path)]


def make_figures() -> dict[int, str]:
    """Write the three figures; return the text summary each run printed."""
    from pvtol_design.cli import app as cli

    FIGURES.mkdir(parents=True, exist_ok=True)
    outputs = {}
    for algorithm in ALGORITHMS:
        path = figure_path(algorithm)
        buffer = io.StringIO()
        with contextlib.redirect_stdout(buffer):
            code = cli.main(simulate_command(algorithm, path))
        if code != 0:
            raise SystemExit(f"simulate --algorithm {algorithm} failed with exit status {code}")
        # the README shows the command with a relative path
        rel = os.path.relpath(path, HERE.parent)
        outputs[algorithm] = buffer.getvalue().replace(str(path), rel)
        print(f"wrote {rel}", file=sys.stderr)
    return outputs


def _cell(value: float | None) -> str:
    if value is None:
        return "n/a"
    if value == 0:
        return "0"
    if 1e-3 <= abs(value) < 1e4:
        return f"{value:.4g}"
    return f"{value:.2e}"


def table1_markdown() -> str:
    """Table 1 (full runs) as a markdown table: ours, the paper's, agreement, note."""
    from pvtol_design.analysis.table1 import table1

    result = table1()
    titles = {"rise_time": "rise time [s]", "settling_time": "settling time [s]",
              "steady_state_error": "steady-state error"}
    lines = [
        "| alg | signal | metric | ours | paper | note |",
        "|---|---|---|---:|---:|---|",
    ]
    for row in result.rows:
        note = row.note.replace("|", "\\|")
        lines.append(
            f"| {row.algorithm} | {row.signal} | {titles[row.metric]} | {_cell(row.ours)} | "
            f"{_cell(row.paper)} | {note} |"
        )
    status = "comparable with the paper" if result.comparable else "NOT comparable with the paper"
    runs = ", ".join(f"alg {r.algorithm}: {r.t_end:g} s {r.status}" for r in result.runs)
    return "\n".join(lines) + f"\n\n({status}; runs: {runs})\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--figures", action="store_true", help="only write the figures")
    args = parser.parse_args(argv)
    outputs = make_figures()
    if not args.figures:
        for algorithm, text in outputs.items():
            rel = os.path.relpath(figure_path(algorithm), HERE.parent)
            print(f"$ pvtol-design simulate --algorithm {algorithm} --plot {rel}")
            print(text)
        print(table1_markdown())
    return 0


if __name__ == "__main__":
    sys.exit(main())
