"""Controller options shared by ``pvtol-design margins`` and ``pvtol-design codegen``.

The same options as ``pvtol-design simulate`` (`pvtol_design.cli.simulate`): ``--poles`` and
``--allow-unstable`` (Algorithm 1), ``--a``, ``--b`` (Algorithm 2), ``--c``, ``--x-weight``
(Algorithm 3), ``--kp``, ``--damping`` (Algorithms 2 and 3); an option of another algorithm
is an error. The controller's nominal model is the plant's (``--mass`` ... ``--arm``).
No heavy import at module level: `controller_from_args` imports the controllers when called.
"""

from __future__ import annotations

import argparse
from typing import Any

from pvtol_design.cli import app as cli

#: Tuning options: CLI option -> keyword of `controllers.algorithms.make_controller`.
TUNING_OPTIONS: dict[str, str] = {
    "--a": "a",
    "--b": "b",
    "--kp": "kp",
    "--damping": "damping",
    "--c": "c",
    "--x-weight": "x_weight",
}
#: Which algorithm takes which tuning option.
TAKES: dict[Any, tuple[str, ...]] = {
    1: ("--poles", "--allow-unstable"),
    2: ("--a", "--b", "--kp", "--damping"),
    3: ("--c", "--x-weight", "--kp", "--damping"),
}
#: Help of each tuning option (also `pvtol-design simulate`'s).
TUNING_HELP: dict[str, str] = {
    "--a": "Algorithm 2: saturation limit a of sigma_a(xdot + x) (eq 34; paper 0.1)",
    "--b": "Algorithm 2: saturation limit b of sigma_b(xdot) (eq 34; paper 1)",
    "--kp": "Algorithms 2, 3: theta stiffness kp [1/s^2] (eqs 34, 43; paper 1)",
    "--damping": "Algorithms 2, 3: theta damping [1/s] (eqs 34, 43; paper 10)",
    "--c": "Algorithm 3: saturation limit c of sigma_c(x_weight x + xdot) (eq 43; paper 0.1)",
    "--x-weight": "Algorithm 3: weight of x inside sigma_c (eq 43; paper 0.01)",
}


def add_tuning_options(parser: argparse.ArgumentParser) -> None:
    """Add the controller group: ``--poles``, ``--allow-unstable`` and the tuning options."""
    ctrl = parser.add_argument_group(
        "controller (default: the paper's tuning; an option of another algorithm is an error)"
    )
    ctrl.add_argument(
        "--poles", metavar="P1,P2,P3,P4",
        help="Algorithm 1: the four poles of the linear theta-x loop the gains place (eqs 21-25; "
        "default -1,-1,-1,-1, i.e. k = (8, 8, 1, 4) at m g = 1)",
    )
    ctrl.add_argument("--allow-unstable", action="store_true",
                      help="Algorithm 1: accept --poles with non-negative real part (a warning on stderr)")
    for option in TUNING_OPTIONS:
        ctrl.add_argument(option, type=cli._number, metavar=option[2:].upper().replace("-", "_"),
                          help=TUNING_HELP[option] + ", > 0")


def add_controller_options(parser: argparse.ArgumentParser, algorithms: tuple[str, ...]) -> None:
    """Add ``--algorithm`` (one of `algorithms`), the tuning options and the plant options."""
    parser.add_argument(
        "--algorithm", required=True, choices=algorithms,
        help="the controller: 1 change of inputs and pole placement (sec 2.1), 2 two saturations "
        "(sec 2.2), 3 one saturation (sec 2.3), lqr an LQR on the hover linearization"
        + (", tracking the trajectory-tracking controller holding hover" if "tracking" in algorithms else ""),
    )
    add_tuning_options(parser)
    cli.add_plant_options(parser)


def _given(args: argparse.Namespace) -> list[str]:
    """The controller options given on the command line, in a fixed order."""
    given = [option for option, key in TUNING_OPTIONS.items() if getattr(args, key) is not None]
    if args.poles is not None:
        given.insert(0, "--poles")
    if args.allow_unstable:
        given.insert(1 if args.poles is not None else 0, "--allow-unstable")
    return given


def _label(algorithm: Any) -> str:
    return {"lqr": "the LQR controller", "tracking": "the tracking controller"}.get(algorithm, f"Algorithm {algorithm}")


def controller_from_args(args: argparse.Namespace):
    """(controller block, plant params, algorithm) from the options; `CLIError` for a misplaced option.

    Raises
    ------
    pvtol_design.cli.app.CLIError
        An option the algorithm does not take.
    ValueError, TypeError
        A bad value (use inside ``with cli.core_errors():`` for one line and exit status 2).
    """
    algorithm = args.algorithm if args.algorithm in ("lqr", "tracking") else int(args.algorithm)
    takes = TAKES.get(algorithm, ())
    for option in _given(args):
        if option not in takes:
            hint = f"it takes {', '.join(takes)}" if takes else "it takes none of the tuning options"
            raise cli.CLIError(f"{option} does not apply to {_label(algorithm)} ({hint})")
    params = cli.params_from_args(args)
    import numpy as np

    try:
        with np.errstate(over="raise", invalid="raise", divide="raise"):
            return _make(algorithm, args, params)
    except (FloatingPointError, OverflowError) as exc:
        raise ValueError(f"the parameters are out of range for {_label(algorithm)}: {exc}") from None


def _make(algorithm: Any, args: argparse.Namespace, params: Any):
    """The block of `controller_from_args`, once the options are checked."""
    if algorithm == "tracking":
        from pvtol_design.analysis.margins import hover_tracking_controller

        return hover_tracking_controller(params, y_d=getattr(args, "y_d", 1.0)), params, algorithm
    from pvtol_design.controllers.algorithms import make_controller

    kwargs: dict[str, Any] = {
        key: getattr(args, key) for key in TUNING_OPTIONS.values() if getattr(args, key) is not None
    }
    if args.poles is not None:
        from pvtol_design.controllers.design import parse_poles, place_gains

        kwargs["gains"] = place_gains(parse_poles(args.poles), params, allow_unstable=args.allow_unstable)
    return make_controller(algorithm, params=params, **kwargs), params, algorithm
