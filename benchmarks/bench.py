"""Benchmarks of issue 4: single simulations, the 100x100 basin, the quick design CLI.

Run by hand (not a test)::

    python benchmarks/bench.py            # full run (several minutes: python-control is slow)
    python benchmarks/bench.py --quick    # fewer repeats
    python benchmarks/bench.py --write-readme   # also put the tables into benchmarks/README.md

Every timing is the median of interleaved repeats (method A, B, C, D, then A, B, C, D ...),
so a change in machine load hits every method alike. numba compilation is excluded from
the timings (each compiled path is run once first) and reported separately.

Baselines measured in the same run:

- ``python-control``: `simulate(..., backend="python-control")`, i.e.
  `control.input_output_response` on the interconnected blocks;
- ``solve_ivp``: a plain numpy right-hand side written here, `numeric.plant_rhs` (the
  lambdified model) fed by the law function (`controllers.algorithm1_law` ...), under
  `scipy.integrate.solve_ivp` (RK45, same tolerances, output at the same times);
- ``fast/numpy`` and ``fast/numba``: `simulate(..., backend="fast")` with each accelerator.
"""

from __future__ import annotations

import argparse
import datetime
import math
import os
import platform
import re
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp

HERE = Path(__file__).resolve().parent
README = HERE / "README.md"
MARK_BEGIN = "<!-- results: begin (written by bench.py --write-readme) -->"
MARK_END = "<!-- results: end -->"


# ------------------------------------------------------------------------------ helpers


def _timed(function):
    start = time.perf_counter()
    value = function()
    return time.perf_counter() - start, value


def interleaved(methods: dict, repeats: dict[str, int] | int) -> dict[str, tuple[float, object]]:
    """Median wall time [s] of each method over interleaved repeats, and its last value."""
    counts = repeats if isinstance(repeats, dict) else {name: repeats for name in methods}
    times: dict[str, list[float]] = {name: [] for name in methods}
    values: dict[str, object] = {}
    for round_ in range(max(counts.values())):
        for name, function in methods.items():
            if round_ < counts[name]:
                elapsed, values[name] = _timed(function)
                times[name].append(elapsed)
    return {name: (statistics.median(times[name]), values[name]) for name in methods}


def _fmt_time(seconds: float) -> str:
    if seconds >= 1:
        return f"{seconds:.2f} s"
    if seconds >= 1e-3:
        return f"{seconds * 1e3:.1f} ms"
    return f"{seconds * 1e6:.0f} us"


def machine() -> dict[str, str]:
    import control
    import numba
    import scipy

    cpu = "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    load = os.getloadavg() if hasattr(os, "getloadavg") else (math.nan,) * 3
    return {
        "date": datetime.date.today().isoformat(),
        "cpu": cpu,
        "nproc": str(os.cpu_count()),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "numba": numba.__version__,
        "control": control.__version__,
        "load": "{:.1f} / {:.1f} / {:.1f}".format(*load),
    }


# ------------------------------------------------------------------- single simulations


def plain_solve_ivp(algorithm: int, *, rtol: float, atol: float, dt: float = 0.01):
    """The issue's baseline: a plain numpy RHS (lambdified plant + law function) under solve_ivp."""
    from pvtol_design.controllers.algorithms import controller_law, make_controller
    from pvtol_design.model import numeric
    from pvtol_design.model.params import PVTOLParams
    from pvtol_design.simulation.scenarios import paper_scenario

    scenario = paper_scenario(algorithm)
    law, p_ctrl = controller_law(make_controller(algorithm))
    plant = numeric.plant_rhs()
    p_plant = numeric.param_vector(PVTOLParams())
    y_d = scenario.y_d

    def rhs(t, x):
        return plant(x, law(x, y_d, p_ctrl), p_plant)

    n = int(round(scenario.t_final / dt))
    times = np.linspace(0.0, scenario.t_final, n + 1)
    sol = solve_ivp(rhs, (0.0, scenario.t_final), np.array(scenario.x0), method="RK45", t_eval=times,
                    rtol=rtol, atol=atol)
    return sol.y


def bench_single(quick: bool) -> list[dict]:
    from pvtol_design.simulation.simulate import simulate

    rows = []
    for rtol, atol in ((1e-9, 1e-11), (1e-8, 1e-10)):
        for algorithm in (1, 3):
            def sim(backend, accelerator="auto", algorithm=algorithm, rtol=rtol, atol=atol):
                return lambda: simulate(algorithm=algorithm, backend=backend, accelerator=accelerator,
                                        rtol=rtol, atol=atol).states

            methods = {
                "python-control": sim("python-control"),
                "solve_ivp": lambda algorithm=algorithm, rtol=rtol, atol=atol: plain_solve_ivp(
                    algorithm, rtol=rtol, atol=atol),
                "fast/numpy": sim("fast", "numpy"),
                "fast/numba": sim("fast", "numba"),
            }
            compile_time, _ = _timed(methods["fast/numba"])  # first call compiles (if not yet)
            slow = 1 if quick else (3 if algorithm == 3 else 5)
            fast_repeats = 3 if quick else 7
            repeats = {"python-control": slow, "solve_ivp": 3 if quick else 5, "fast/numpy": 3 if quick else 5,
                       "fast/numba": fast_repeats}
            result = interleaved(methods, repeats)
            reference = np.asarray(result["python-control"][1])
            agreement = {name: float(np.max(np.abs(np.asarray(value) - reference)))
                         for name, (_, value) in result.items() if name != "python-control"}
            rows.append({
                "algorithm": algorithm, "rtol": rtol, "atol": atol,
                "times": {name: t for name, (t, _) in result.items()},
                "agreement": agreement, "first_numba_call": compile_time,
            })
            t = rows[-1]["times"]
            print(f"Algorithm {algorithm}, rtol {rtol:g}, atol {atol:g}: " + ", ".join(
                f"{name} {_fmt_time(v)}" for name, v in t.items())
                + f"; python-control / fast/numba = {t['python-control'] / t['fast/numba']:.0f}x"
                + "; max |state - python-control|: " + ", ".join(f"{k} {v:.1e}" for k, v in agreement.items()),
                flush=True)
    return rows


# ------------------------------------------------------------------------------- basin


def _reference_outcome(s0, *, algorithm=1, t_final=30.0, rtol=1e-6, atol=1e-9, theta_bound=math.pi,
                       state_bound=1e4, converge_tol=1e-3):
    """Classify one run with plain solve_ivp on the lambdified plant and the law function."""
    from pvtol_design.controllers.algorithms import controller_law, make_controller
    from pvtol_design.model import numeric
    from pvtol_design.model.params import PVTOLParams

    law, p_ctrl = controller_law(make_controller(algorithm))
    plant = numeric.plant_rhs()
    p_plant = numeric.param_vector(PVTOLParams())
    y_d = 1.0

    def rhs(t, x):
        return plant(x, law(x, y_d, p_ctrl), p_plant)

    def tumbled(t, x):
        return theta_bound - abs(x[4])

    def left(t, x):
        return state_bound - np.max(np.abs(x)) if np.all(np.isfinite(x)) else -1.0

    tumbled.terminal = left.terminal = True
    sol = solve_ivp(rhs, (0.0, t_final), np.asarray(s0, dtype=float), method="RK45", rtol=rtol, atol=atol,
                    events=[tumbled, left])
    if sol.status == 1:
        return "diverged"
    if sol.status != 0:
        return "undecided"
    distance = np.max(np.abs(sol.y[:, -1] - np.array([0, 0, y_d, 0, 0, 0])))
    return "converged" if distance <= converge_tol else "undecided"


def _on_boundary(outcome: np.ndarray, i: int, j: int) -> bool:
    """Whether a grid point has a neighbour (8-connected) with another outcome."""
    block = outcome[max(i - 1, 0) : i + 2, max(j - 1, 0) : j + 2]
    return bool(np.any(block != outcome[i, j]))


def bench_basin(quick: bool) -> dict:
    from pvtol_design.analysis import sweeps

    grid = (100, 100)
    n = grid[0] * grid[1]
    first, compile_run = _timed(lambda: sweeps.basin(1, grid=grid, accelerator="numba"))
    repeats = 3 if quick else 5
    result = interleaved({
        "fast/numba": lambda: sweeps.basin(1, grid=grid, accelerator="numba"),
        "fast/numpy": lambda: sweeps.basin(1, grid=grid, accelerator="numpy"),
    }, {"fast/numba": repeats, "fast/numpy": 2 if quick else 3})
    numba_map = result["fast/numba"][1]
    numpy_map = result["fast/numpy"][1]
    print(f"basin 100x100: fast/numba {n / result['fast/numba'][0]:.0f} sims/s "
          f"(compile {compile_run.compile_time:.1f} s), fast/numpy {n / result['fast/numpy'][0]:.0f} sims/s; "
          f"counts {numba_map.counts}", flush=True)

    # plain solve_ivp loop on a random sample, extrapolated; and its classification
    sample = 60 if quick else 200
    rng = np.random.default_rng(2024)
    picks = rng.choice(n, size=sample, replace=False)
    disagree = []
    start = time.perf_counter()
    for k in picks:
        i, j = np.unravel_index(k, grid)
        s0 = [numba_map.values[0][i], 0.0, 1.0, 0.0, numba_map.values[1][j], 0.0]
        expected = _reference_outcome(s0)
        if expected != numba_map.outcome_names()[i, j]:
            disagree.append((int(i), int(j), expected, _on_boundary(numba_map.outcome, i, j)))
    ref_time = time.perf_counter() - start
    boundary = sum(_on_boundary(numba_map.outcome, *np.unravel_index(k, grid)) for k in picks)
    print(f"plain solve_ivp loop: {sample / ref_time:.0f} sims/s on {sample} random points (extrapolated); "
          f"{len(disagree)} of {sample} classified differently ({boundary} of the sample lie on a boundary)",
          flush=True)

    tight = sweeps.basin(1, grid=grid, accelerator="numba", rtol=1e-9, atol=1e-11)
    unbounded_time, unbounded = _timed(lambda: sweeps.basin(1, grid=grid, accelerator="numba",
                                                           theta_bound=math.inf))
    half_pi = sweeps.basin(1, grid=grid, accelerator="numba", theta_bound=math.pi / 2)
    checks = {
        "numba_vs_numpy": int(np.sum(numba_map.outcome != numpy_map.outcome)),
        "tight_tolerances": int(np.sum(numba_map.outcome != tight.outcome)),
        "no_theta_bound": int(np.sum(numba_map.outcome != unbounded.outcome)),
        "theta_bound_half_pi": int(np.sum(numba_map.outcome != half_pi.outcome)),
    }
    print(f"classification differences on the 100x100 grid: {checks}; without the theta bound "
          f"{n / unbounded.elapsed:.0f} sims/s", flush=True)
    return {
        "sims_per_s": {"fast/numba": n / result["fast/numba"][0], "fast/numpy": n / result["fast/numpy"][0],
                       "solve_ivp": sample / ref_time},
        "compile_s": compile_run.compile_time,
        "first_call_s": first,
        "counts": numba_map.counts,
        "sample": sample,
        "disagree": disagree,
        "sample_on_boundary": int(boundary),
        "checks": checks,
        "no_theta_bound_sims_per_s": n / unbounded.elapsed,
        "no_theta_bound_tight_s": unbounded_time,
    }


# --------------------------------------------------------------------------- quick CLI


def bench_cli(quick: bool) -> dict:
    exe = Path(sys.executable)
    script = exe.with_name("pvtol-design")
    design = [str(script), "--poles", "-1,-1,-1,-1"] if script.exists() else [
        sys.executable, "-m", "pvtol_design", "--poles", "-1,-1,-1,-1"]
    runs = 3 if quick else 5

    def cold(argv):
        times = []
        for _ in range(runs):
            elapsed, proc = _timed(lambda: subprocess.run(argv, capture_output=True, text=True, check=True))
            times.append(elapsed)
        return statistics.median(times)

    probe = (
        "import sys; from pvtol_design.cli.app import main; main(['--poles', '-1,-1,-1,-1']); "
        "print(','.join(m for m in ('control', 'matplotlib', 'numba', 'scipy', 'sympy', 'tqdm') if m in sys.modules))"
    )
    loaded = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True)
    modules = loaded.stdout.strip().splitlines()[-1]
    out = {
        "design_s": cold(design),
        "import_cli_s": cold([sys.executable, "-c", "import pvtol_design.cli.app"]),
        "python_s": cold([sys.executable, "-c", "pass"]),
        "design_imports": modules,
        "argv": " ".join(Path(design[0]).name if i == 0 else a for i, a in enumerate(design)),
        "runs": runs,
    }
    print(f"cold `{out['argv']}` {out['design_s']:.2f} s, `import pvtol_design.cli.app` {out['import_cli_s']:.2f} s "
          f"(bare python {out['python_s']:.2f} s); the design path loads: {modules or 'none of them'}", flush=True)
    return out


# ------------------------------------------------------------------------------ report


def report(single: list[dict], basin: dict, cli: dict, info: dict) -> str:
    lines = [
        f"Measured {info['date']} on {info['nproc']} cores ({info['cpu']}), Python {info['python']}, numpy "
        f"{info['numpy']}, scipy {info['scipy']}, numba {info['numba']}, python-control {info['control']}; "
        f"load average at the end {info['load']} (other jobs shared the machine).",
        "",
        "Single simulation, the paper's scenarios (Algorithm 1: 30 s, Algorithm 3: 1500 s), output every 0.01 s,",
        "RK45; median wall time of interleaved repeats; ratios = python-control / fast/numba and",
        "solve_ivp / fast/numba; last columns: max |state - python-control's| over all samples.",
        "",
        "| algorithm | rtol, atol | python-control | solve_ivp (plain numpy RHS) | fast/numpy | fast/numba | "
        "python-control / fast/numba | solve_ivp / fast/numba | diff. solve_ivp | diff. fast/numpy | diff. fast/numba |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for row in single:
        t = row["times"]
        d = row["agreement"]
        lines.append(
            f"| {row['algorithm']} | {row['rtol']:g}, {row['atol']:g} | {_fmt_time(t['python-control'])} | "
            f"{_fmt_time(t['solve_ivp'])} | {_fmt_time(t['fast/numpy'])} | {_fmt_time(t['fast/numba'])} | "
            f"{t['python-control'] / t['fast/numba']:.0f}x | {t['solve_ivp'] / t['fast/numba']:.0f}x | "
            f"{d['solve_ivp']:.1e} | {d['fast/numpy']:.1e} | {d['fast/numba']:.1e} |"
        )
    compile_s = max(row["first_numba_call"] for row in single)
    s = basin["sims_per_s"]
    c = basin["checks"]
    counts = ", ".join(f"{k} {v}" for k, v in basin["counts"].items())
    lines += [
        "",
        "Every integrator here is RK45 with scipy's step control, but none takes bit for bit the",
        "same steps as another: the error estimate is a difference of nearly equal stage sums, so",
        "rounding differences between two equivalent right-hand sides move it by about 1e-16 / rtol",
        "and the step sizes drift apart; the states then differ at the tolerance level (Algorithm",
        "3's x reaches about 35 m: rtol x 35 m). The plain solve_ivp baseline differs from",
        "python-control as much as the fused loop does. The issue's 1e-7 agreement is checked at",
        "`simulate`'s default tolerances (rtol 1e-9, atol 1e-11).",
        "",
        f"numba compiles each loop once per process: the first fast/numba call took up to {compile_s:.1f} s here.",
        "",
        "Basin of Algorithm 1, 100x100 grid x(0) in [-10, 10], theta(0) in [-1.5, 1.5], 30 s, classification "
        "tolerances rtol 1e-6, atol 1e-9 (`sweeps.basin` defaults):",
        "",
        "| method | simulations/s | ratio to solve_ivp |",
        "|---|---|---|",
        f"| fast/numba batch (2 threads) | {s['fast/numba']:.0f} | {s['fast/numba'] / s['solve_ivp']:.0f}x |",
        f"| fast/numpy batch (`integrate.rk45_batch`) | {s['fast/numpy']:.0f} | {s['fast/numpy'] / s['solve_ivp']:.0f}x |",
        f"| plain solve_ivp loop ({basin['sample']} random points, extrapolated) | {s['solve_ivp']:.0f} | 1x |",
        "",
        f"- compile time of the batch integrator (once per process, excluded above): {basin['compile_s']:.1f} s",
        f"- outcomes: {counts}",
        f"- independent per-trajectory solve_ivp reference on {basin['sample']} random grid points: "
        f"{basin['sample'] - len(basin['disagree'])} agree, {len(basin['disagree'])} differ"
        + (f" (of which {sum(d[3] for d in basin['disagree'])} on a basin boundary)" if basin["disagree"] else "")
        + f"; {basin['sample_on_boundary']} of the sampled points lie on a boundary (a neighbour with another outcome)",
        f"- points classified differently over the whole grid: numba vs numpy {c['numba_vs_numpy']}, "
        f"rtol 1e-9 / atol 1e-11 vs the defaults {c['tight_tolerances']}, no theta bound vs |theta| > pi "
        f"{c['no_theta_bound']}, |theta| > pi/2 vs pi {c['theta_bound_half_pi']}",
        f"- without the tumbling bound (state bound 1e4 only) the numba sweep runs at "
        f"{basin['no_theta_bound_sims_per_s']:.0f} simulations/s",
        "",
        f"Quick CLI (issue 4 item 6), cold processes, median of {cli['runs']} runs:",
        "",
        "| command | wall time |",
        "|---|---|",
        f"| `{cli['argv']}` | {cli['design_s']:.2f} s |",
        f"| `python -c \"import pvtol_design.cli.app\"` | {cli['import_cli_s']:.2f} s |",
        f"| `python -c pass` | {cli['python_s']:.2f} s |",
        "",
        "Heavy modules loaded by the design query (of control, matplotlib, numba, scipy, sympy, tqdm): "
        f"{cli['design_imports'] or 'none'}.",
    ]
    return "\n".join(lines)


def write_readme(text: str) -> None:
    current = README.read_text()
    pattern = re.compile(re.escape(MARK_BEGIN) + ".*?" + re.escape(MARK_END), re.S)
    block = f"{MARK_BEGIN}\n{text}\n{MARK_END}"
    updated = pattern.sub(lambda _: block, current) if pattern.search(current) else current + "\n" + block + "\n"
    tmp = README.with_suffix(".md.tmp")
    tmp.write_text(updated)
    os.replace(tmp, README)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="fewer repeats and a smaller reference sample")
    parser.add_argument("--write-readme", action="store_true", help="put the tables into benchmarks/README.md")
    parser.add_argument("--only", choices=("single", "basin", "cli"), action="append",
                        help="run only these parts (repeatable)")
    args = parser.parse_args(argv)
    parts = set(args.only or ("single", "basin", "cli"))
    info = machine()
    print(f"machine: {info}", flush=True)
    single = bench_single(args.quick) if "single" in parts else []
    basin = bench_basin(args.quick) if "basin" in parts else None
    cli = bench_cli(args.quick) if "cli" in parts else None
    info = {**info, "load": machine()["load"]}
    if single and basin and cli:
        text = report(single, basin, cli, info)
        print()
        print(text)
        if args.write_readme:
            write_readme(text)
    ok = True
    for row in single:
        t = row["times"]
        ratio = t["python-control"] / t["fast/numba"]
        difference = max(row["agreement"]["fast/numpy"], row["agreement"]["fast/numba"])
        at_default = (row["rtol"], row["atol"]) == (1e-9, 1e-11)
        if ratio < 10 or (at_default and difference > 1e-7):
            ok = False
            print(f"REQUIREMENT NOT MET: Algorithm {row['algorithm']} at rtol {row['rtol']:g}: {ratio:.1f}x, "
                  f"max difference {difference:.1e}")
    if basin is not None and basin["sims_per_s"]["fast/numba"] < 5000:
        ok = False
        print(f"REQUIREMENT NOT MET: basin at {basin['sims_per_s']['fast/numba']:.0f} sims/s")
    print("required ratios: " + ("met" if ok else "NOT met"))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
