"""Whole-process wall times of the CLI jobs, cold and warm cache (issue 9 item 7).

Each command is timed as a user runs it: a new ``pvtol-design`` process, from start to exit.
"cold" is the first run on an empty compile cache (``PVTOL_DESIGN_CACHE_DIR`` a fresh
folder for each job, no background compile); "warm" runs after the cache was filled (each job once with
its compiled path, untimed). Every figure is the median of interleaved repeats, next to
``python -c "import control"`` timed in the same run (the floor any python-control tool
pays), and the ratio to it is what the targets of issue 9 are written in. A plain
python-control script of Algorithm 3's paper run (`input_output_response`, rtol 1e-9, the
package's own blocks) is the "same study by hand".

    python benchmarks/whole_process.py            # about 10 minutes
    python benchmarks/whole_process.py --quick    # fewer repeats, no Monte Carlo
    python benchmarks/whole_process.py --write-readme

Run by hand; it is not a test. It prints a Markdown table and exits 1 if a target is missed.
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
CLI = [sys.executable, "-m", "pvtol_design"]
BASIN = [
    "basin",
    "--algorithm",
    "1",
    "--vary",
    "x=-10,10",
    "--vary",
    "theta=-1.5,1.5",
    "--grid",
    "100x100",
    "--t-final",
    "30",
    "--json",
]
MONTECARLO = [
    "montecarlo",
    "--algorithm",
    "3",
    "--n",
    "200",
    "--spread",
    "mass=0.1,inertia=0.1",
    "--distribution",
    "normal",
    "--seed",
    "0",
    "--json",
]
PLAIN_SCRIPT = """
import numpy as np, control as ct
from pvtol_design.model.plant import make_plant
from pvtol_design.controllers.algorithms import make_controller
from pvtol_design.simulation.closed_loop import closed_loop
loop = closed_loop(make_plant(), make_controller(3))
t = np.linspace(0, 1500, 150001)
r = ct.input_output_response(loop, t, 20.0, [0.1, 0.2, 0.3, 0.2, 0.1, 0.12],
                             solve_ivp_kwargs=dict(rtol=1e-9, atol=1e-11))
print(r.states[:, -1])
"""

# name, argv (None: the baseline / the script), target ratio to `import control` (warm)
JOBS: list[tuple[str, list[str] | None, float | None]] = [
    ("pvtol-design --poles -1,-1,-1,-1", ["--poles", "-1,-1,-1,-1"], 0.25),
    ("pvtol-design simulate --algorithm 1", ["simulate", "--algorithm", "1"], 1.25),
    ("pvtol-design simulate --algorithm 3", ["simulate", "--algorithm", "3"], 1.25),
    ("pvtol-design basin (Algorithm 1, 100x100, 30 s)", BASIN, 1.7),
    ("pvtol-design table1", ["table1"], 2.5),
    ("pvtol-design montecarlo (Algorithm 3, n 200)", MONTECARLO, None),
    ("bad value: simulate --t-final -1", ["simulate", "--t-final", "-1"], 0.25),
    ("bad value: basin --grid 0x3", ["basin", "--grid", "0x3"], 0.25),
    ("bad value: montecarlo --n 0", ["montecarlo", "--n", "0"], 0.25),
    ("bad value: compare --gimbal-limit -3", ["compare", "--gimbal-limit", "-3"], 0.25),
    ("bad value: track --duration -1", ["track", "--duration", "-1"], 0.25),
    ("bad value: table1 --bogus", ["table1", "--bogus"], 0.25),
    ("bad value: --poles -1,abc", ["--poles", "-1,abc"], 0.25),
]
# what fills each job's cache before the warm runs (its compiled paths, and the loop records
# of the quick path: `pvtol_design.simulation.light`)
_NUMBA = [["simulate", "--algorithm", str(a), "--accelerator", "numba"] for a in (1, 2, 3)]
FILL = {
    "pvtol-design simulate --algorithm 1": _NUMBA[:1],
    "pvtol-design simulate --algorithm 3": _NUMBA[2:],
    "pvtol-design basin (Algorithm 1, 100x100, 30 s)": [BASIN],
    "pvtol-design table1": _NUMBA,
    "pvtol-design montecarlo (Algorithm 3, n 200)": [MONTECARLO],
}

def _run(argv: list[str], env: dict[str, str]) -> float:
    start = time.perf_counter()
    proc = subprocess.run(argv, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    elapsed = time.perf_counter() - start
    if proc.returncode not in (0, 2):
        raise RuntimeError(f"{' '.join(argv)} exited {proc.returncode}: {proc.stderr[-500:]}")
    return elapsed


def measure(quick: bool) -> dict:
    cache = Path(tempfile.mkdtemp(prefix="pvtol-bench-cache-"))
    env = dict(os.environ, PVTOL_DESIGN_CACHE_DIR=str(cache), PVTOL_DESIGN_BACKGROUND_COMPILE="0")
    jobs = [j for j in JOBS if not (quick and "montecarlo (" in j[0])]
    cold = {}
    for name, argv, _ in jobs:  # cold: the first run on an empty cache of its own
        fresh = Path(tempfile.mkdtemp(prefix="pvtol-bench-cold-"))
        cold[name] = _run(CLI + argv, dict(env, PVTOL_DESIGN_CACHE_DIR=str(fresh)))
        shutil.rmtree(fresh, ignore_errors=True)
    for name, _, _ in jobs:
        for fill in FILL.get(name, ()):
            _run(CLI + fill, env)
    repeats = 3 if quick else 5
    warm: dict[str, list[float]] = {name: [] for name, _, _ in jobs}
    warm["import control"] = []
    for _ in range(repeats):  # interleaved
        warm["import control"].append(_run([sys.executable, "-c", "import control"], env))
        for name, argv, _ in jobs:
            if "montecarlo (" in name and len(warm[name]) >= 1:
                continue  # one warm Monte Carlo run is enough
            warm[name].append(_run(CLI + argv, env))
    script = [_run([sys.executable, "-c", PLAIN_SCRIPT], env) for _ in range(1 if quick else 3)]
    shutil.rmtree(cache, ignore_errors=True)
    return {"cold": cold, "warm": {k: statistics.median(v) for k, v in warm.items()},
            "script": statistics.median(script), "jobs": jobs}


def report(result: dict) -> tuple[str, bool]:
    base = result["warm"]["import control"]
    lines = [
        f"`python -c \"import control\"`: {base:.2f} s (median); ratios are to it.",
        "",
        "| command (whole process) | cold cache | warm cache | warm / import control | target | met |",
        "|---|---|---|---|---|---|",
    ]
    ok = True
    for name, _, target in result["jobs"]:
        warm = result["warm"][name]
        ratio = warm / base
        met = "" if target is None else ("yes" if ratio <= target else "no")
        ok &= met != "no"
        lines.append(f"| {name} | {result['cold'][name]:.2f} s | {warm:.2f} s | {ratio:.2f}x | "
                     f"{'' if target is None else f'<= {target}x'} | {met} |")
    sim3 = result["warm"]["pvtol-design simulate --algorithm 3"]
    slower = result["script"] / sim3
    met = slower >= 6
    ok &= met
    lines.append(f"| plain python-control script, Algorithm 3 paper run (rtol 1e-9) | | {result['script']:.2f} s | "
                 f"{result['script'] / base:.2f}x | >= 6x simulate --algorithm 3 | {'yes' if met else 'no'} ({slower:.1f}x) |")
    return "\n".join(lines), ok


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="3 repeats, no Monte Carlo, one script run")
    parser.add_argument("--write-readme", action="store_true", help="replace the results block of benchmarks/README.md")
    args = parser.parse_args(argv)
    sys.path.insert(0, str(HERE))
    from bench import machine  # the machine description of bench.py

    info = machine()
    result = measure(args.quick)
    table, ok = report(result)
    load = os.getloadavg()
    header = (f"Measured {time.strftime('%Y-%m-%d')} on {info.get('nproc', '?')} cores ({info.get('cpu', '?')}), "
              f"Python {info.get('python', '?')}, numba {info.get('numba', '?')}, python-control {info.get('control', '?')}; "
              f"load average at the end {load[0]:.1f} / {load[1]:.1f} / {load[2]:.1f}.")
    text = header + "\n\n" + table
    print(text)
    if args.write_readme:
        path = HERE / "README.md"
        readme = path.read_text()
        begin, end = "<!-- whole-process: begin -->", "<!-- whole-process: end -->"
        block = f"{begin}\n{text}\n{end}"
        if begin in readme:
            readme = readme[: readme.index(begin)] + block + readme[readme.index(end) + len(end):]
        else:
            readme += "\n## Whole-process wall times (issue 9)\n\n" + block + "\n"
        path.write_text(readme)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
