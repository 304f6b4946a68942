"""``pvtol-design basin`` and ``pvtol-design montecarlo``: argument parsing and printing only.

``pvtol-design basin --algorithm 1 --vary x=-10,10 --vary theta=-1.5,1.5 --grid 100x100``
maps where a controller converges (`pvtol_design.analysis.sweeps.basin`; ``--algorithm mpc`` and
``nmpc``: `pvtol_design.analysis.mpc_sweeps.mpc_basin`); ``pvtol-design montecarlo
--algorithm 3 --n 200 --spread mass=0.1,inertia=0.1`` runs it on plants drawn around its
nominal model (`pvtol_design.analysis.sweeps.montecarlo`). Both print a text summary or ``--json``,
and write ``--csv`` and ``--plot`` files atomically.

Both register themselves with `pvtol_design.cli.app` on import and import the simulation stack
only when they run.

Exit status: 0 when the sweep ran; 2 for bad input (one line on stderr, checked before
running, including the output paths); 1 when an output file could not be written after
the run.
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import re
import sys
from typing import Any

from pvtol_design.cli import app as cli
from pvtol_design.model.params import STATES

__all__ = ["parse_vary", "parse_grid", "parse_spread", "parse_state"]

#: Figure formats of ``--plot``.
PLOT_SUFFIXES = cli.PLOT_SUFFIXES
#: Exit status for an output file that could not be written after the run.
EXIT_WRITE_FAILED = 1
#: Controller options: CLI option -> keyword of `controllers.make_controller`.
CONTROLLER_OPTIONS: dict[str, str] = {
    "--a": "a",
    "--b": "b",
    "--kp": "kp",
    "--damping": "damping",
    "--c": "c",
    "--x-weight": "x_weight",
}
_DEFAULT_VARY = ("x=-10,10", "theta=-1.5,1.5")
_DEFAULT_SPREAD = "mass=0.1,inertia=0.1,arm_length=0.1"
_SPREAD_KEYS = ("mass", "gravity", "inertia", "arm_length")
#: Most runs of one sweep (grid points or plants): memory (a few hundred bytes per run for
#: its final state, outcome and metrics, plus the batch of the integrator).
MAX_RUNS = 1_000_000
#: Wall time per run-second [s] (one run integrated for one simulated second), the worst of
#: the paper loops on the batch integrators (2-core AMD EPYC: 2.3e-6 compiled, 1.7e-5 numpy),
#: with a margin.
SECONDS_PER_RUN_SECOND: dict[str, float] = {"numba": 3e-6, "numpy": 2.5e-5,
                                             # the MPC sweeps (`analysis.mpc_sweeps`, one QP / NLP per run and
                                             # 0.05 s sample): 1.7e-3 (mpc, 121 runs x 30 s in 6 s) and 0.25
                                             # (nmpc, the corners of x +-10, theta +-1.5) measured, with a margin
                                             "mpc": 4e-3, "nmpc": 0.4}
#: And per RK4 substep beyond `mpc_sweeps.SUBSTEPS` (a dynamic actuator needs many: `substeps_for`):
#: four evaluations of the fused loop per substep, ~55 us for a lockstep batch of 128 runs (mpc),
#: ~45 us for the NMPC's batches of 2; 20 samples per second; with a margin of 2.
SECONDS_PER_RUN_SECOND_PER_SUBSTEP: dict[str, float] = {"mpc": 7e-5, "nmpc": 4e-3}
#: The controllers of --algorithm: the paper's, the LQR (the compiled sweeps) and the MPCs.
ALGORITHM_CHOICES = ("1", "2", "3", "lqr", "mpc", "nmpc")
#: Most output samples of one Monte Carlo metrics run (t_final / dt): the numpy path keeps
#: 16 of them at once, 6 states of 8 bytes each (at this limit about 0.4 GB).
MAX_METRIC_SAMPLES = 500_000
#: Relative tolerances the integrators accept (as ``simulate``).
RTOL_RANGE = (2.3e-14, 1.0)
#: Largest --workers (processes): more than this many per core only adds start-up time.
MAX_WORKERS_PER_CORE = 4

_LIMITS_HELP = f"""\
limits (refused up front, one line saying why): at most {MAX_RUNS:g} runs (grid points or
plants; memory); an estimated run time of at most 10 minutes, runs x t_final x
{SECONDS_PER_RUN_SECOND["numba"]:g} s compiled (numba) or {SECONDS_PER_RUN_SECOND["numpy"]:g} s (numpy) per run-second (Monte Carlo with
metrics: twice that, the converged runs are integrated again); Monte Carlo metrics at most
{MAX_METRIC_SAMPLES:g} samples per run (t_final / dt; memory); --rtol in [{RTOL_RANGE[0]:g}, {RTOL_RANGE[1]:g});
--workers at most {MAX_WORKERS_PER_CORE} per core; --seed a non-negative integer.
"""  # noqa: E501 (help text: its lines print as written)


# ---------------------------------------------------------------------------------------
# parsing


def _float(option: str, text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise cli.CLIError(f"{option}: not a number: {text.strip()!r}") from None
    if not math.isfinite(value):
        raise cli.CLIError(f"{option}: must be finite, got {text.strip()!r}")
    return value


def parse_vary(text: str) -> tuple[str, float, float]:
    """``NAME=LOW,HIGH`` of ``--vary`` -> (name, low, high); CLIError for bad text."""
    name, sep, rest = str(text).partition("=")
    name = name.strip()
    if not sep:
        raise cli.CLIError(f"--vary {text}: expected STATE=LOW,HIGH (e.g. x=-10,10)")
    if name not in STATES:
        raise cli.CLIError(f"--vary {text}: unknown state {name!r}; choose from {', '.join(STATES)}")
    parts = rest.split(",")
    if len(parts) != 2:
        raise cli.CLIError(f"--vary {text}: expected two comma-separated numbers LOW,HIGH after '='")
    low, high = (_float(f"--vary {name}", part) for part in parts)
    if not low < high:
        raise cli.CLIError(f"--vary {text}: LOW must be below HIGH")
    return name, low, high


def parse_grid(text: str) -> tuple[int, int]:
    """``N1xN2`` (or ``N`` for NxN) of ``--grid``; each >= 2."""
    match = re.fullmatch(r"\s*(\d+)\s*(?:[xX]\s*(\d+)\s*)?", str(text))
    if not match:
        raise cli.CLIError(f"--grid {text}: expected N1xN2, e.g. 100x100")
    n1 = int(match.group(1))
    n2 = int(match.group(2)) if match.group(2) is not None else n1
    if n1 < 2 or n2 < 2:
        raise cli.CLIError(f"--grid {text}: each size must be at least 2")
    return n1, n2


def parse_spread(text: str) -> dict[str, float]:
    """``KEY=VALUE,KEY=VALUE`` of ``--spread`` (keys mass, gravity, inertia, arm_length)."""
    out: dict[str, float] = {}
    for item in str(text).split(","):
        key, sep, value = item.partition("=")
        key = key.strip()
        if not sep:
            raise cli.CLIError(f"--spread {text}: expected KEY=VALUE pairs, e.g. mass=0.1,inertia=0.1")
        if key not in _SPREAD_KEYS:
            raise cli.CLIError(f"--spread: unknown parameter {key!r}; choose from {', '.join(_SPREAD_KEYS)}")
        if key in out:
            raise cli.CLIError(f"--spread: {key} given twice")
        number = _float(f"--spread {key}", value)
        if number < 0:
            raise cli.CLIError(f"--spread {key}: must be >= 0, got {value.strip()}")
        out[key] = number
    return out


def parse_state(text: str) -> tuple[float, ...]:
    """The six comma-separated numbers of ``--x0``."""
    parts = str(text).split(",")
    if len(parts) != len(STATES):
        raise cli.CLIError(
            f"--x0 needs {len(STATES)} comma-separated values ({', '.join(STATES)}), got {len(parts)}"
        )
    return tuple(_float(f"--x0 {name}", part) for name, part in zip(STATES, parts, strict=False))


def _positive(option: str, value: float | None) -> float | None:
    if value is not None and not (math.isfinite(value) and value > 0):
        raise cli.CLIError(f"{option} must be a positive finite number, got {value:g}")
    return value


def _positive_int(option: str, value: int | None) -> int | None:
    if value is not None and value < 1:
        raise cli.CLIError(f"{option} must be a positive integer, got {value}")
    return value


# ---------------------------------------------------------------------------------------
# shared options


def _takes(key: str) -> str:
    """Which algorithms take tuning option `key`."""
    return "Algorithm 2" if key in ("a", "b") else "Algorithm 3" if key in ("c", "x_weight") else "Algorithms 2, 3"


def _add_common_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--algorithm",
        required=True,
        choices=ALGORITHM_CHOICES,
        help="the paper's controller: 1 change of inputs and pole placement (sec 2.1), "
        "2 two saturations (sec 2.2), 3 one saturation (sec 2.3); lqr (default weights); mpc / nmpc, "
        "the linear / nonlinear MPC sampled at --sample-time (default 0.05 s) with the actuator options "
        "as its hard limits (flown by fixed-step RK4 between samples, analysis.mpc_sweeps)",
    )
    ctrl = parser.add_argument_group("controller (default: the paper's tuning)")
    ctrl.add_argument("--poles", metavar="P1,P2,P3,P4",
                      help="Algorithm 1: poles of the linear theta-x loop (default -1,-1,-1,-1)")
    for option, key in CONTROLLER_OPTIONS.items():
        ctrl.add_argument(
            option,
            type=cli._number,
            metavar=key.upper(),
            help=f"make_controller's {key} ({_takes(key)})",
        )
    cli.add_plant_options(parser)
    from pvtol_design.cli.mpc_options import add_mpc_options

    add_mpc_options(parser)

    crit = parser.add_argument_group("classification (pvtol_design.analysis.sweeps)")
    crit.add_argument("--converge-tol", type=cli._number, default=1e-3,
                      help="converged: every final state within this of hover (at y_d, shifted by a mass or "
                      "gravity mismatch; default 1e-3)")
    crit.add_argument("--state-bound", type=cli._number, default=1e4,
                      help="diverged: a state beyond this magnitude (default 1e4)")
    crit.add_argument("--theta-bound", type=cli._number, default=math.pi,
                      help="diverged: |theta| beyond this [rad] (tumbled; default pi; inf for none)")
    crit.add_argument("--rtol", type=cli._number, default=1e-6, help="RK45 relative tolerance (default 1e-6)")
    crit.add_argument("--atol", type=cli._number, default=1e-9, help="RK45 absolute tolerance (default 1e-9)")

    run = parser.add_argument_group("execution")
    run.add_argument("--accelerator", choices=("auto", "numba", "numpy"), default="auto",
                     help="numba (auto: when installed; compiles once per process, ~10 s) or numpy")
    run.add_argument("--workers", type=int, default=1, metavar="N",
                     help="1 (default): this process, numba's threads on every core; N > 1: N worker "
                     "processes (one thread each, each compiling numba once), the chunks spread over them")
    run.add_argument("--chunk-size", type=int, metavar="N", help="runs per chunk (default 1000)")
    run.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    run.add_argument(
        "--checkpoint", metavar="PATH",
        help="record each finished chunk in PATH (appended, fsync'ed); a run that was killed or "
        "interrupted resumes from it when started again with the same command (a checkpoint of "
        "other arguments is refused); Ctrl-C exits 130 with the chunks kept",
    )

    out = parser.add_argument_group("output")
    out.add_argument("--csv", metavar="PATH", help="write one row per run as CSV")
    out.add_argument("--plot", metavar="PATH", help="write the figure (.png or .pdf)")
    out.add_argument("--json", action="store_true", help="print one JSON object instead of text")


def _controller_options(args: argparse.Namespace, algorithm: int | str, params: Any) -> dict[str, Any]:
    options: dict[str, Any] = {}
    for option, key in CONTROLLER_OPTIONS.items():
        value = getattr(args, key)
        if value is not None:
            if not isinstance(algorithm, int):
                raise cli.CLIError(f"{option} applies to the paper's Algorithms 1, 2, 3, not --algorithm {algorithm}")
            options[key] = value
    if isinstance(algorithm, str) and algorithm in ("mpc", "nmpc"):
        from pvtol_design.cli import mpc_options

        return mpc_options.mpc_kwargs(args, params)
    if args.poles is not None:
        if algorithm != 1:
            raise cli.CLIError(f"--poles applies to Algorithm 1 only, not Algorithm {algorithm}")
        from pvtol_design.controllers.design import parse_poles, place_gains

        options["gains"] = tuple(float(k) for k in place_gains(parse_poles(args.poles), params).as_array())
    return options


def _common(args: argparse.Namespace) -> dict[str, Any]:
    """Keyword arguments shared by basin and montecarlo (inside core_errors)."""
    algorithm = cli_algorithm(args)
    params = cli.params_from_args(args)
    _positive_int("--workers", args.workers)
    _positive_int("--chunk-size", args.chunk_size)
    _positive("--converge-tol", args.converge_tol)
    _positive("--state-bound", args.state_bound)
    if not args.theta_bound > 0:
        raise cli.CLIError(f"--theta-bound must be positive (inf for none), got {args.theta_bound:g}")
    _positive("--rtol", args.rtol)
    _positive("--atol", args.atol)
    return {
        "params": params,
        "controller_options": _controller_options(args, algorithm, params),
        "converge_tol": args.converge_tol,
        "state_bound": args.state_bound,
        "theta_bound": args.theta_bound,
        "rtol": args.rtol,
        "atol": args.atol,
        "accelerator": args.accelerator,
        "chunk_size": args.chunk_size,
        "progress": False if args.no_progress else None,
    }


def _executor(workers: int):
    """None for one worker (this process), else a process pool of `workers` (spawned) that the
    sweep replaces, a bounded number of times, if a worker dies (`sweeps.ProcessPool`)."""
    if workers <= 1:
        return None
    from pvtol_design.analysis.sweeps import ProcessPool

    return ProcessPool(workers)


#: Exit status of a sweep stopped by Ctrl-C (the shell's 128 + SIGINT).
EXIT_INTERRUPTED = cli.EXIT_INTERRUPTED


def _run_with_executor(workers: int, function, *args, **kwargs):
    """`function(*args, executor=..., **kwargs)` with the sweep's faults turned into one line:
    Ctrl-C (also inside compiled code, `cli.is_interrupt`) exits 130 naming the checkpoint; a
    checkpoint that could not be appended to (disk full, file size limit) and a worker that died
    too often exit 1."""
    from pvtol_design.analysis.checkpoint import CheckpointWriteError

    executor = None
    try:
        executor = _executor(workers)
        return function(*args, executor=executor, **kwargs)
    except CheckpointWriteError as exc:  # the chunks before it are on disk, intact
        print(f"{cli.PROG}: error: could not write --checkpoint {kwargs.get('checkpoint')}: {exc.reason}; "
              f"{exc.kept} finished chunk(s) kept, run the same command again to resume", file=sys.stderr)
        raise SystemExit(cli.EXIT_FAILED) from None
    except BaseException as exc:
        if cli.is_interrupt(exc):  # printed now, not with the warnings held for the end
            getattr(executor, "terminate", lambda: None)()  # the workers ignore Ctrl-C: stop them
            raise SystemExit(cli.interrupted(kwargs.get("checkpoint"))) from None
        if isinstance(exc, RuntimeError):  # a worker died more often than the sweep respawns its pool
            print(f"{cli.PROG}: error: {exc}", file=sys.stderr)
            raise SystemExit(1) from None
        raise
    finally:
        if executor is not None:
            executor.shutdown(wait=False, cancel_futures=True)


#: Approximate CSV row sizes [bytes] (for the notice of a large file).
_CSV_ROW_BYTES = {"basin": 60, "montecarlo": 300}


def _write_outputs(args: argparse.Namespace, result: Any, files: dict[str, str | None]) -> int | None:
    """Write --csv and --plot; on failure one line naming the user's path, status 1, and the
    file that failed (and any after it) set to None in `files` (the "wrote:" list)."""
    option, path = "--csv", args.csv
    try:
        if args.csv is not None:
            rows = int(getattr(result, "n_runs", 0) or getattr(result, "n", 0) or 0)
            per_row = _CSV_ROW_BYTES["montecarlo" if hasattr(result, "plant_params") else "basin"]
            cli.announce_large_file("--csv", args.csv, rows * per_row, f"{rows} rows")
            result.to_csv(args.csv)
        option, path = "--plot", args.plot
        if args.plot is not None:
            from pvtol_design.outputs.plotting import save_figure

            save_figure(result.figure(), args.plot)
    except OSError as exc:
        cli.error(cli.write_failure(option, path, exc))
        files["plot"] = None
        if option == "--csv":
            files["csv"] = None
        return EXIT_WRITE_FAILED
    return None


def _label(algorithm: Any) -> str:
    return {"lqr": "LQR", "mpc": "MPC", "nmpc": "NMPC"}.get(algorithm, f"Algorithm {algorithm}")


def _failure_lines(d: dict[str, Any]) -> list[str]:
    """The runs whose QP or NLP failed (time and state), first few, from a result's to_dict."""
    failures = d.get("solver_failures") or []
    if not failures:
        return []
    lines = [f"  {len(failures)} run(s) stopped undecided: the MPC's solver failed (not replaced by another command):"]
    lines += [f"    run {f['run']}: {f['message']}" for f in failures[:5]]
    return lines + ([f"    ... and {len(failures) - 5} more (--json lists them all)"] if len(failures) > 5 else [])


def _mpc_sweep_options(options: dict[str, Any]) -> dict[str, Any]:
    """`_common`'s keywords for `mpc_sweeps.mpc_basin` / `mpc_montecarlo` (no RK45 tolerances or
    accelerator: `_check_mpc_sweep` refused them; the MPC's keywords as controller_options)."""
    out = {k: v for k, v in options.items() if k not in ("rtol", "atol", "accelerator")}
    return out


def _count_lines(counts: dict[str, int], total: int) -> list[str]:
    return [f"  {name:<10} {count:>8}  ({100 * count / total:5.1f} %)" for name, count in counts.items()]


def _route(args: argparse.Namespace) -> str:
    if args.accelerator == "numpy" or (args.accelerator == "auto" and not cli.have_numba()):
        return "numpy"
    return "numba"


def _check_common(args: argparse.Namespace, runs: int, t_final: float, passes: int, what: str) -> None:
    """The checks basin and montecarlo share (before any heavy import): values and limits."""
    import os

    if getattr(args, "checkpoint", None) is not None:
        cli.check_output_path("--checkpoint", args.checkpoint)

    algorithm = cli_algorithm(args)
    params = cli.params_from_args(args)
    _positive_int("--workers", args.workers)
    _positive_int("--chunk-size", args.chunk_size)
    cores = os.cpu_count() or 1
    if args.workers > MAX_WORKERS_PER_CORE * cores:
        raise cli.CLIError(
            f"--workers {args.workers}: at most {MAX_WORKERS_PER_CORE * cores} ({MAX_WORKERS_PER_CORE} per core "
            f"on {cores} cores; each is a process that compiles the loop once)"
        )
    _positive("--converge-tol", args.converge_tol)
    _positive("--state-bound", args.state_bound)
    if not args.theta_bound > 0:
        raise cli.CLIError(f"--theta-bound must be positive (inf for none), got {args.theta_bound:g}")
    _positive("--rtol", args.rtol)
    _positive("--atol", args.atol)
    if not RTOL_RANGE[0] <= args.rtol < RTOL_RANGE[1]:
        raise cli.CLIError(
            f"--rtol must lie in [{RTOL_RANGE[0]:g}, {RTOL_RANGE[1]:g}), got {args.rtol:g} (a relative tolerance)"
        )
    if args.y_d is not None and not math.isfinite(args.y_d):
        raise cli.CLIError(f"--y-d must be finite, got {args.y_d}")
    if args.poles is not None and algorithm != 1:
        raise cli.CLIError(f"--poles applies to Algorithm 1 only, not Algorithm {algorithm}")
    if runs > MAX_RUNS:
        raise cli.CLIError(
            f"{what} is {runs:.3g} runs; at most {MAX_RUNS:g} (memory: every run keeps its final state, "
            "outcome and end time)"
        )
    route = args.algorithm if is_mpc(args) else _route(args)
    extra = 0.0
    if is_mpc(args):
        extra = _check_mpc_sweep(args, params)
    else:
        from pvtol_design.cli import mpc_options

        mpc_options.check_mpc_args(args, params, 0.0)  # refuses the MPC options without an MPC
    cost = SECONDS_PER_RUN_SECOND[route] + extra
    cli.check_run_time(
        f"{what} of {t_final:g} s each", passes * runs * t_final * cost,
        f"{runs:.3g} runs x {t_final:g} s x {cost:g} s per run-second with {route}",
        "use fewer runs or a shorter --t-final" + (", or --accelerator numba" if route == "numpy" else "")
        + (", or --workers" if is_mpc(args) and args.workers == 1 else ""),
    )
    thrust_max = getattr(args, "thrust_max", None)
    if thrust_max is not None and math.isfinite(thrust_max) and 0 < thrust_max < params.weight:
        cli.warn(
            f"--thrust-max {thrust_max:g} N is below the weight m g = {params.weight:g} N: the vehicle "
            "cannot hover, no run can converge"
        )


def _basin_axes(args: argparse.Namespace) -> tuple[list, tuple[int, int]]:
    """The two --vary axes (name, low, high) and the --grid, checked (`CLIError` names the option)."""
    texts = args.vary if args.vary else list(_DEFAULT_VARY)
    if len(texts) != 2:
        raise cli.CLIError(f"--vary must be given exactly twice (two states), got {len(texts)}")
    axes = [parse_vary(text) for text in texts]
    if axes[0][0] == axes[1][0]:
        raise cli.CLIError(f"--vary names {axes[0][0]} twice: vary two different states")
    return axes, parse_grid(args.grid)


def _check_basin(args: argparse.Namespace) -> None:
    """Everything `_run_basin` can be refused for without running (no heavy import)."""
    cli.check_csv_and_plot(args)
    _, (n1, n2) = _basin_axes(args)
    if args.x0 is not None:
        parse_state(args.x0)
    _positive("--t-final", args.t_final)
    _check_common(args, n1 * n2, basin_t_final(args), 1, f"--grid {n1}x{n2}")


def basin_t_final(args: argparse.Namespace) -> float:
    """--t-final, or the algorithm's paper scenario length (30, 1000, 1500 s) without it."""
    if args.t_final is not None:
        return args.t_final
    from pvtol_design.simulation.scenarios import paper_scenario

    return paper_scenario(cli_algorithm(args)).t_final


def cli_algorithm(args: argparse.Namespace) -> int | str:
    """--algorithm's value: 1, 2, 3 as ints; "lqr", "mpc", "nmpc" as they are."""
    return int(args.algorithm) if args.algorithm in ("1", "2", "3") else args.algorithm


def is_mpc(args: argparse.Namespace) -> bool:
    return getattr(args, "algorithm", None) in ("mpc", "nmpc")


def _check_mpc_sweep(args: argparse.Namespace, params: Any) -> float:
    """What the MPC sweeps refuse: options of the compiled integrators, a delay, bad MPC options.
    Returns the extra cost per run-second [s] of the RK4 substeps a dynamic actuator needs."""
    from pvtol_design.cli import mpc_options
    from pvtol_design.simulation.scenarios import paper_scenario

    for option, value, default in (("--rtol", args.rtol, 1e-6), ("--atol", args.atol, 1e-9),
                                   ("--accelerator", args.accelerator, "auto")):
        if value != default:
            raise cli.CLIError(f"{option} applies to the adaptive RK45 of Algorithms 1, 2, 3 and lqr; the MPC sweeps "
                               "integrate each sample period by fixed-step RK4 (analysis.mpc_sweeps)")
    if getattr(args, "delay", None) is not None:
        raise cli.CLIError("--delay: the MPC sweeps fly the MPC without a computation delay (simulate models one)")
    y_d = args.y_d if args.y_d is not None else paper_scenario(args.algorithm).y_d
    mpc_options.check_mpc_args(args, params, y_d)
    from pvtol_design.analysis.mpc_sweeps import SUBSTEPS, substeps_for
    from pvtol_design.cli.actuator_options import actuator_spec_from_args

    with cli.core_errors():
        actuator = actuator_spec_from_args(args)
    ts = args.sample_time if args.sample_time is not None else mpc_options.DEFAULT_MPC_PERIOD
    substeps = substeps_for(ts, actuator)
    return max(0, substeps - SUBSTEPS) * SECONDS_PER_RUN_SECOND_PER_SUBSTEP[args.algorithm]


def _check_montecarlo(args: argparse.Namespace) -> None:
    """Everything `_run_montecarlo` can be refused for without running (no heavy import)."""
    from pvtol_design.simulation.scenarios import paper_scenario

    cli.check_csv_and_plot(args)
    _positive_int("--n", args.n)
    if args.seed < 0:
        raise cli.CLIError(f"--seed must be a non-negative integer, got {args.seed}")
    parse_spread(args.spread)
    if args.x0 is not None:
        parse_state(args.x0)
    _positive("--t-final", args.t_final)
    _positive("--dt", args.dt)
    t_final = args.t_final if args.t_final is not None else paper_scenario(cli_algorithm(args)).t_final
    samples = t_final / args.dt + 1
    if not args.no_metrics and samples > MAX_METRIC_SAMPLES:
        raise cli.CLIError(
            f"--t-final {t_final:g} s at --dt {args.dt:g} s gives {samples:.3g} samples per metrics run; at most "
            f"{MAX_METRIC_SAMPLES:g} (memory: 16 runs at once, 48 bytes per sample): use a larger --dt, "
            "a shorter --t-final or --no-metrics"
        )
    from pvtol_design.cli import open_air_options as air

    air.check_magnitudes(args)
    _check_mc_mpc(args, t_final)
    if air.is_flight(args):
        _positive_int("--workers", args.workers)
        air.check_open_air(args, defaults={"dt": 0.01, "rtol": 1e-6, "atol": 1e-9}, params=cli.params_from_args(args))
        if args.spread != _DEFAULT_SPREAD or args.distribution != "normal":
            raise cli.CLIError("--spread and --distribution draw plants; a noise Monte Carlo (--gust, --noise, "
                               "--estimator) flies the nominal plant over --n seeds: leave them out")
        air.check_flight_time(args, min(t_final, NOISE_MC_T_FINAL) if args.t_final is None else t_final, runs=args.n,
                              batched=True)
        return
    if air.is_open_air(args):
        raise cli.CLIError("--drag and --wind apply to montecarlo's noise Monte Carlo (with --gust, --noise or "
                           "--estimator); its parameter draws fly in still air")
    _check_common(args, args.n, t_final, 1 if args.no_metrics or is_mpc(args) else 2, f"--n {args.n}")


def _check_mc_mpc(args: argparse.Namespace, t_final: float) -> None:
    """montecarlo's actuator and sampling options are the MPC's; its metrics need Ts / --dt whole."""
    from pvtol_design.cli import open_air_options as air

    given = [o for o in ("--thrust-max", "--gimbal-limit", "--gimbal-rate", "--servo-tau", "--sample-time", "--delay")
             if getattr(args, cli._dest(o), None) is not None]
    if not is_mpc(args):
        if given:
            raise cli.CLIError(f"montecarlo's {given[0]} applies to --algorithm mpc or nmpc (the parameter draws of "
                               "1, 2, 3 and lqr fly the ideal actuator, continuously)")
        return
    if air.is_flight(args) or air.is_open_air(args):
        raise cli.CLIError("montecarlo --algorithm mpc / nmpc draws plants in still air; the noise Monte Carlo "
                           "(--gust, --noise, --estimator, --drag, --wind) flies the paper's controllers and the LQR")
    if not args.no_metrics:  # the test of `mpc_sweeps.metric_substeps`, without its imports
        from pvtol_design.cli.mpc_options import DEFAULT_MPC_PERIOD

        ts = args.sample_time if args.sample_time is not None else DEFAULT_MPC_PERIOD
        m = ts / args.dt if args.dt > 0 and math.isfinite(ts) and ts > 0 else 1.0
        if not (m >= 1 - 1e-9 and abs(m - round(m)) <= 1e-9 * max(1.0, m)):
            raise cli.CLIError(f"--dt {args.dt:g} s must divide the MPC's period Ts = {ts:g} s into whole steps "
                               "(its metrics are read from the RK4 substeps), or give --no-metrics")


#: Duration [s] of a noise Monte Carlo's runs without --t-final: each scenario's, capped here.
NOISE_MC_T_FINAL = 60.0


def actuator_summary(args: argparse.Namespace) -> dict[str, float | None] | None:
    """The actuator limits of the options, for the text and JSON of basin and montecarlo.

    ``{"thrust_max": N, "gimbal_limit_deg": DEG, "gimbal_rate_deg_s": DEG_PER_S,
    "servo_tau": S}`` in the user's units (None: that limit is off), or None without any.
    """
    values = {
        "thrust_max": getattr(args, "thrust_max", None),
        "gimbal_limit_deg": getattr(args, "gimbal_limit", None),
        "gimbal_rate_deg_s": getattr(args, "gimbal_rate", None),
        "servo_tau": getattr(args, "servo_tau", None),
    }
    return values if any(v is not None for v in values.values()) else None


def _actuator_line(actuator: dict[str, float | None] | None) -> list[str]:
    if not actuator:
        return []
    units = {"thrust_max": ("thrust F <=", "N"), "gimbal_limit_deg": ("|gamma| <=", "deg"),
             "gimbal_rate_deg_s": ("|dgamma/dt| <=", "deg/s"), "servo_tau": ("servo lag", "s")}
    parts = [f"{units[k][0]} {v:g} {units[k][1]}" for k, v in actuator.items() if v is not None]
    return [f"  actuator: {', '.join(parts)}"]


# ---------------------------------------------------------------------------------------
# basin

_BASIN_EPILOG = """\
examples:
  pvtol-design basin --algorithm 1 --vary x=-10,10 --vary theta=-1.5,1.5 --grid 100x100 --t-final 30
      where Algorithm 1 (sec 2.1) brings the vehicle back from x(0), theta(0), the other
      states starting at hover (y = y_d)
  pvtol-design basin --algorithm 2 --vary theta=-1.5,1.5 --vary thetadot=-3,3 --grid 60x60 \\
      --t-final 300 --plot alg2.png --csv alg2.csv
  pvtol-design basin --algorithm mpc --grid 15x15 --t-final 300 --y-d 20 --thrust-max 1.5 --gimbal-limit 10
      the linear MPC's region of attraction within the limits it knows (the MPC options --horizon,
      --q, --r, --theta-max, --thrust-rate; --sample-time is its Ts); its runs fly in lockstep,
      each period by fixed-step RK4 with the command held (analysis.mpc_sweeps), about 10-20
      runs of 30 s per second; nmpc about 100 times slower

classification (pvtol_design.analysis.sweeps): converged (at t_final every state within
--converge-tol of hover at y_d), diverged (a state beyond --state-bound, non-finite, or
|theta| > --theta-bound), singular (|theta| reached pi/2 under Algorithms 2, 3, which
divide by cos theta), undecided (none of these by t_final). --json prints the counts per
outcome, the grid, the criterion and the timing. The CSV has one row per grid point:
<state1>,<state2>,outcome,t_end.
"""


def _add_basin_arguments(parser: argparse.ArgumentParser) -> None:
    parser.epilog = _BASIN_EPILOG + "\n" + _LIMITS_HELP
    _add_common_arguments(parser)
    grid = parser.add_argument_group("grid")
    grid.add_argument("--vary", action="append", metavar="STATE=LOW,HIGH",
                      help="a varied initial state and its range; give it twice "
                      f"(default --vary {_DEFAULT_VARY[0]} --vary {_DEFAULT_VARY[1]})")
    grid.add_argument("--grid", default="100x100", metavar="N1xN2", help="points per axis (default 100x100)")
    grid.add_argument("--t-final", type=cli._number, metavar="T",
                      help="duration [s] (default: the algorithm's paper scenario length, 30 s for 1, 1000 s "
                      "for 2, 1500 s for 3; Algorithms 2 and 3 settle x over hundreds of seconds, so at 30 s "
                      "nearly every run would be undecided)")
    grid.add_argument("--x0", metavar="X,XDOT,Y,YDOT,THETA,THETADOT",
                      help="initial values of the other states (default hover at y = y_d)")
    grid.add_argument("--y-d", type=cli._number, metavar="Y_D",
                      help="desired altitude [m] (default the paper scenario's: 1, 20, 20)")
    from pvtol_design.cli.actuator_options import add_actuator_options
    from pvtol_design.cli.simulate import add_sampling_options

    add_actuator_options(parser)
    add_sampling_options(parser)


def _basin_report(d: dict[str, Any], files: dict[str, str | None]) -> str:
    (n1, r1), (n2, r2) = d["vary"].items()
    base = ", ".join(f"{k} {v:g}" for k, v in d["base_state"].items() if k not in d["vary"])
    timing = d["timing"]
    total = sum(d["counts"].values())
    lines = [
        f"{_label(d['algorithm'])} basin: {n1}(0) in [{r1[0]:g}, {r1[1]:g}] x {n2}(0) in [{r2[0]:g}, {r2[1]:g}], "
        f"{d['grid'][0]}x{d['grid'][1]} grid, {d['t_final']:g} s{d.get('t_final_note', '')}, y_d {d['y_d']:g}",
        f"  other states at t = 0: {base}",
        *_actuator_line(d.get("actuator")),
        "",
        *_count_lines(d["counts"], total),
        "",
        f"criterion: {d['criterion']}",
        f"time: {timing['elapsed_s']:.3g} s for {total} runs ({timing['sims_per_second']:.4g} runs/s, "
        f"{d['accelerator']}), compile {timing['compile_s']:.3g} s",
        *_failure_lines(d),
    ]
    written = [f"  {kind}: {path}" for kind, path in files.items() if path]
    if written:
        lines += ["wrote:", *written]
    return "\n".join(lines)


def _run_basin(args: argparse.Namespace) -> int:
    # the options were checked by `_check_basin` (registered as this job's check, run first)
    axes, grid = _basin_axes(args)
    x0 = parse_state(args.x0) if args.x0 is not None else None

    from pvtol_design.analysis.sweeps import basin
    from pvtol_design.cli.actuator_options import actuator_spec_from_args

    with cli.core_errors():
        options = _common(args)
        actuator = actuator_spec_from_args(args)
        from pvtol_design.cli.simulate import sampling_from_args

        sampling = sampling_from_args(args)
        function = basin
        if is_mpc(args):  # sampled at its own Ts (--sample-time is in its options): the MPC sweep
            from pvtol_design.analysis.mpc_sweeps import mpc_basin as function

            options, sampling = _mpc_sweep_options(options), {}
        result = _run_with_executor(
            args.workers, function, cli_algorithm(args),
            vary={name: (lo, hi) for name, lo, hi in axes}, grid=grid, t_final=basin_t_final(args),
            x0=x0, y_d=args.y_d, actuator=actuator, checkpoint=args.checkpoint, **options, **sampling,
        )
    files = {"csv": args.csv, "plot": args.plot}
    status = _write_outputs(args, result, files)  # prints its one error line, if any, now
    summary = {**result.to_dict(), "actuator": actuator_summary(args), "sampling": sampling or None}
    if args.json:
        print(json.dumps({**summary, "files": files}, allow_nan=False))
    else:
        note = "" if args.t_final is not None else f" ({_label(args.algorithm)}'s paper scenario length; --t-final to change)"
        print(_basin_report({**summary, "t_final_note": note}, files))
        if sampling:
            print(f"controller sampled every {sampling['sample_time']:g} s (zero-order hold), delay {sampling['delay']:g} s")
    return 0 if status is None else status  # a failed write: the run's summary above, status 1


# ---------------------------------------------------------------------------------------
# montecarlo

_MC_EPILOG = """\
examples:
  pvtol-design montecarlo --algorithm 3 --n 200 --spread mass=0.1,inertia=0.1 --distribution normal --seed 0
      Algorithm 3 (sec 2.3) on 200 plants whose mass and inertia are drawn with a 10 %
      relative standard deviation around the controller's nominal model, from the paper's
      scenario (sec 2.3.1, 1500 s)
  pvtol-design montecarlo --algorithm 1 --n 500 --spread mass=0.2,arm_length=0.2 --distribution uniform --json
  pvtol-design montecarlo --algorithm mpc --n 100 --thrust-max 1.5 --gimbal-limit 10
      the MPC designed on the nominal vehicle, flown on drawn plants within its limits (the
      actuator options and --sample-time apply to mpc and nmpc only; --dt must divide Ts)

draws: value = nominal (1 + spread z), z ~ N(0, 1) (normal) or U(-1, 1) (uniform), one
seeded stream per parameter; a non-positive draw is redrawn. The nominal model is the
controller's: the plant options (--mass, --gravity, --inertia, --arm) set it. Each run is classified as
in `pvtol-design basin --help`; for converged runs the metrics of pvtol_design.analysis.metrics
(y: rise, settling time, overshoot; x, theta: peak deviation, settling time, IAE) are
computed on a trajectory sampled every --dt, and summarized by median and 5th / 95th
percentiles. The CSV has one row per run: run, mass, gravity, inertia, arm_length,
outcome, t_end and the metrics.
"""


def _add_montecarlo_arguments(parser: argparse.ArgumentParser) -> None:
    parser.epilog = _MC_EPILOG + "\n" + _LIMITS_HELP
    _add_common_arguments(parser)
    mc = parser.add_argument_group("draws")
    mc.add_argument("--n", type=int, default=200, help="number of plants (default 200)")
    mc.add_argument("--spread", default=_DEFAULT_SPREAD, metavar="KEY=VALUE,...",
                    help="relative spread per parameter: mass, gravity, inertia, arm_length "
                    f"(default {_DEFAULT_SPREAD}; others 0)")
    mc.add_argument("--distribution", choices=("normal", "uniform"), default="normal",
                    help="normal: spread is the relative standard deviation; uniform: the relative "
                    "half-width (default normal)")
    mc.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    run = parser.add_argument_group("scenario (default: the paper's for the algorithm)")
    run.add_argument("--x0", metavar="X,XDOT,Y,YDOT,THETA,THETADOT", help="initial state")
    run.add_argument("--y-d", type=cli._number, metavar="Y_D", help="desired altitude [m]")
    run.add_argument("--t-final", type=cli._number, metavar="T", help="duration [s]")
    run.add_argument("--dt", type=cli._number, default=0.01, help="output spacing of the metric runs [s] (default 0.01)")
    run.add_argument("--no-metrics", action="store_true", help="classify only (no trajectories)")
    from pvtol_design.cli.actuator_options import add_actuator_options
    from pvtol_design.cli.simulate import add_sampling_options

    add_actuator_options(parser)  # --algorithm mpc / nmpc only: their hard limits, the actuator in the loop
    add_sampling_options(parser)  # --sample-time: the MPC's Ts (--algorithm mpc / nmpc only)
    from pvtol_design.cli.open_air_options import add_open_air_options

    add_open_air_options(parser, seed=False)


def _mc_report(d: dict[str, Any], files: dict[str, str | None]) -> str:
    sc = d["scenario"]
    spread = ", ".join(f"{k} {v:g}" for k, v in d["spread"].items() if v) or "none"
    x0 = ", ".join(f"{k} {v:g}" for k, v in sc["x0"].items())
    lines = [
        f"{_label(d['algorithm'])} Monte Carlo: {d['n']} plants, {d['distribution']} relative spread ({spread}), "
        f"seed {d['seed']}",
        "  nominal: " + ", ".join(f"{k} {v:g}" for k, v in d["nominal"].items()),
        f"  scenario: x0 ({x0}), y_d {sc['y_d']:g}, t_final {sc['t_final']:g} s",
        *_actuator_line(d.get("actuator")),
        "",
        *_count_lines(d["counts"], d["n"]),
        "",
    ]
    rows = [(name, m) for name, m in d["metrics"].items() if m["n"]]
    if rows:
        lines.append(f"  {'metric (converged runs)':<24} {'median':>10} {'5 %':>10} {'95 %':>10} {'n':>6}")
        lines += [f"  {name:<24} {m['median']:>10.4g} {m['p5']:>10.4g} {m['p95']:>10.4g} {m['n']:>6}" for name, m in rows]
        lines.append("")
    lines.append(f"criterion: {d['criterion']}")
    lines.append(f"time: {d['timing']['elapsed_s']:.3g} s ({d['accelerator']}), compile {d['timing']['compile_s']:.3g} s")
    lines += _failure_lines(d)
    written = [f"  {kind}: {path}" for kind, path in files.items() if path]
    if written:
        lines += ["wrote:", *written]
    return "\n".join(lines)


def _run_montecarlo(args: argparse.Namespace) -> int:
    from pvtol_design.cli import open_air_options as air

    if air.is_flight(args):
        from pvtol_design.cli.flight import run_noise_montecarlo

        with cli.core_errors():
            params = cli.params_from_args(args)
            options = _controller_options(args, int(args.algorithm), params)
            x0 = parse_state(args.x0) if args.x0 is not None else None
        t_final = args.t_final if args.t_final is not None else NOISE_MC_T_FINAL
        return run_noise_montecarlo(args, args.algorithm, params, t_final, x0=x0, y_d=args.y_d,
                                    controller_options=options,
                                    runner=lambda function, *a, **k: _run_with_executor(args.workers, function, *a, **k))
    # the options were checked by `_check_montecarlo` (registered as this job's check, run first)
    spread = parse_spread(args.spread)
    x0 = parse_state(args.x0) if args.x0 is not None else None

    from pvtol_design.analysis.sweeps import montecarlo

    with cli.core_errors():
        options = _common(args)
        function = montecarlo
        if is_mpc(args):  # designed on the nominal vehicle, sampled at its Ts, the actuator its limits
            from pvtol_design.analysis.mpc_sweeps import mpc_montecarlo
            from pvtol_design.cli.actuator_options import actuator_spec_from_args

            function = functools.partial(mpc_montecarlo, actuator=actuator_spec_from_args(args))
            options = _mpc_sweep_options(options)
        result = _run_with_executor(
            args.workers, function, cli_algorithm(args), n=args.n, spread=spread,
            distribution=args.distribution, seed=args.seed, x0=x0, y_d=args.y_d,
            t_final=args.t_final, metrics=not args.no_metrics, dt=args.dt, checkpoint=args.checkpoint, **options,
        )
    files = {"csv": args.csv, "plot": args.plot}
    status = _write_outputs(args, result, files)  # prints its one error line, if any, now
    summary = {**result.to_dict(), "actuator": actuator_summary(args)}
    if args.json:
        print(json.dumps({**summary, "files": files}, allow_nan=False))
    else:
        print(_mc_report(summary, files))
    return 0 if status is None else status  # a failed write: the run's summary above, status 1


cli.register_subcommand(
    "basin", _add_basin_arguments, _run_basin,
    "map where a controller converges over a grid of two initial states",
    check=_check_basin,
)
cli.register_subcommand(
    "montecarlo", _add_montecarlo_arguments, _run_montecarlo,
    "run a controller on plants with parameters drawn around its nominal model",
    check=_check_montecarlo,
)
