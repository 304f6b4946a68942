"""``pvtol-design margins``: stability margins of a controller about hover (issue 11, item 1).

Argument parsing and printing only, over `pvtol_design.analysis.margins.hover_margins`
(definitions and sign convention in its module docstring). Registers itself with
`pvtol_design.cli.app` on import; control and matplotlib are imported inside `_run_margins`.

Exit status (the rule of every job, `pvtol_design.cli.app`): 0 when the margins were
computed (also when the loop is unstable at hover and so has none: the report says so); 1
when the --plot file could not be written (the report is still printed); 2 for bad input
(one line ``pvtol-design: error: ...`` on stderr): an option of another algorithm, a
non-positive parameter, a controller that cannot be linearized, a --plot path that cannot be
written (checked first).
"""

from __future__ import annotations

import argparse
import json

from pvtol_design.cli import app as cli
from pvtol_design.cli import mpc_options
from pvtol_design.cli.controller_options import TUNING_OPTIONS, add_controller_options, controller_from_args

#: Controllers ``--algorithm`` accepts.
MARGIN_CONTROLLERS: tuple[str, ...] = ("1", "2", "3", "lqr", "tracking") + mpc_options.MPC_ALGORITHMS

_EPILOG = """\
examples:
  pvtol-design margins --algorithm 1
      the paper's Algorithm 1 (poles at -1): margins at f, tau and at each measured state
  pvtol-design margins --algorithm 1 --poles -2,-2,-1,-1 --mass 2 --gravity 9.81 --json
  pvtol-design margins --algorithm lqr --plot lqr_margins.png
      Bode and Nyquist plots of the loops at f and tau, and the Gang of Four
  pvtol-design margins --algorithm mpc --sample-time 0.05 --q 1,1,10,1,1,1
      the MPC's unconstrained loop about hover: its discrete LQR u = -K z sampled at Ts
      with a zero-order hold (no limit is active at hover); nmpc has the same loop

The loop is linearized about hover at y = y_d and broken at the plant inputs (L = -K P)
or at the measured states (L = -P K), one channel at a time with the others closed;
S = (I + L)^-1. Reported per channel: gain margins (the loop gain may be multiplied by any
factor between "gain low" and "gain high"), phase margin with its gain crossover, delay
margin (the smallest destabilizing delay, PM / wgc), the sensitivity peak Ms, and the
balanced disk margin as a gain range and a phase range (+- degrees); and the multi-loop
disk margin of f and tau perturbed together. A loop that is unstable at hover (Algorithm 2
at the paper's tuning) has no margins: its closed-loop poles are printed instead.
Definitions: pydoc pvtol_design.analysis.margins.

--algorithm mpc and nmpc: the margins of the unconstrained loop (limits inactive): near
hover the MPC's first move is the discrete LQR's, so the loop is the sampled-data one
L(z) = K (zI - A_d)^-1 B_d (ZOH at --sample-time Ts), its poles in z, its frequencies up to
the Nyquist frequency pi / Ts. The constraint options (--theta-max, --y-min, --thrust-rate)
are accepted as for simulate but change nothing here.
"""


def _add_margins_arguments(parser: argparse.ArgumentParser) -> None:
    parser.epilog = _EPILOG
    add_controller_options(parser, MARGIN_CONTROLLERS)
    mpc_options.add_mpc_options(parser)
    parser.add_argument("--sample-time", type=cli._number, metavar="TS",
                        help=f"--algorithm mpc or nmpc: the period Ts [s] of the sampled loop (default "
                        f"{mpc_options.DEFAULT_MPC_PERIOD:g})")
    parser.add_argument("--y-d", type=cli._number, default=1.0, metavar="Y_D",
                        help="hover altitude y_d [m] (the margins do not depend on it; default 1)")
    out = parser.add_argument_group("output")
    out.add_argument("--json", action="store_true",
                     help="print one JSON object (controller, params, closed_loop_poles, stable, note, "
                     "inputs, input_disk, outputs, files; inf and nan as null) instead of the text report")
    out.add_argument("--plot", metavar="PATH",
                     help="write Bode and Nyquist plots of the loops at f and tau and the Gang of Four (.png or .pdf)")


def _check_margins(args: argparse.Namespace) -> None:
    """The checks before any heavy import: the --plot path, the plant and the altitude."""
    import math

    if args.plot is not None:
        cli.check_output_path("--plot", args.plot, cli.PLOT_SUFFIXES)
    params = cli.params_from_args(args)
    if not math.isfinite(args.y_d):
        raise cli.CLIError(f"--y-d must be finite, got {args.y_d}")
    if not mpc_options.is_mpc(args):
        if args.sample_time is not None:
            raise cli.CLIError("--sample-time applies to --algorithm mpc or nmpc (the other controllers' margins "
                               "are of their continuous loops)")
    else:
        _check_no_tuning(args)
    mpc_options.check_mpc_args(args, params, args.y_d)


def _check_no_tuning(args: argparse.Namespace) -> None:
    """Refuse the tuning options of Algorithms 1-3 with an MPC (its tuning is --q, --r, --horizon)."""
    given = [option for option, key in TUNING_OPTIONS.items() if getattr(args, key) is not None]
    given = (["--poles"] if args.poles is not None else []) + (["--allow-unstable"] if args.allow_unstable else []) + given
    if given:
        raise cli.CLIError(f"{given[0]} does not apply to --algorithm {args.algorithm} (it takes --q, --r, "
                           "--horizon and --sample-time)")


def _mpc_margins(args: argparse.Namespace):
    """The margins of the MPC's unconstrained loop (`analysis.margins.mpc_hover_margins`)."""
    from pvtol_design.analysis.margins import mpc_hover_margins
    from pvtol_design.controllers.mpc import mpc_design

    params = cli.params_from_args(args)
    spec = mpc_options.mpc_kwargs(args, params)
    design = mpc_design(params, state_weight=spec["state_weight"], input_weight=spec["input_weight"], **spec["mpc"])
    return mpc_hover_margins(design, y_d=args.y_d, kind=args.algorithm), design


def _mpc_preface(args: argparse.Namespace, design) -> str:
    import math as m

    return "\n".join([
        f"--algorithm {args.algorithm}: margins of the UNCONSTRAINED loop about hover (every limit inactive): "
        f"the first move is the discrete LQR's, u = -K z,",
        f"  sampled every Ts = {design.sample_time:g} s with a zero-order hold"
        + (" (the NMPC has the same linearization: same Q, R and terminal P)" if args.algorithm == "nmpc" else ""),
        f"  closed-loop poles below are in z (stable inside the unit circle); frequencies up to the Nyquist "
        f"frequency pi / Ts = {m.pi / design.sample_time:.4g} rad/s",
        "",
    ])


def _run_margins(args: argparse.Namespace) -> int:
    _check_margins(args)
    from pvtol_design.analysis.margins import hover_margins

    design = None
    with cli.core_errors():
        if mpc_options.is_mpc(args):
            result, design = _mpc_margins(args)
        else:
            controller, params, _ = controller_from_args(args)
            result = hover_margins(controller, params=params, y_d=args.y_d)
    failure = None
    if args.plot is not None:
        from pvtol_design.outputs.plotting import save_figure

        try:
            save_figure(result.figure(), args.plot)
        except OSError as exc:  # the margins were computed: still printed, status 1
            failure = cli.write_failure("--plot", args.plot, exc)
    plot = args.plot if failure is None else None
    if args.json:
        extra = {} if design is None else {"sampled": {
            "sample_time": design.sample_time, "unconstrained": True, "poles_in": "z",
            "gain_k": design.k.tolist(), "mpc": mpc_options.describe(args, design.params)}}
        print(json.dumps({**result.to_dict(), **extra, "files": {"plot": plot}}, allow_nan=False))
    else:
        print(("" if design is None else _mpc_preface(args, design)) + result.format())
        if plot is not None:
            print(f"\nfigure: {plot}")
    if failure is not None:
        cli.error(failure)
        return cli.EXIT_FAILED
    return 0


cli.register_subcommand(
    "margins", _add_margins_arguments, _run_margins, check=_check_margins,
    help="gain, phase, delay and disk margins of a controller about hover, at the plant inputs and outputs",
)
