"""The actuator options shared by the subcommands that simulate a loop: ``--gimbal-limit DEG``,
``--thrust-max N``, ``--gimbal-rate DEG_PER_S``, ``--servo-tau S`` (`add_actuator_options`),
read back as a block (`actuator_from_args`) or an `actuator.ActuatorSpec`
(`actuator_spec_from_args`). No heavy import at module level.
"""

from __future__ import annotations

import argparse
import math

from pvtol_design.cli import app as cli

#: The actuator options and their argparse destinations.
ACTUATOR_OPTIONS: tuple[str, ...] = ("--gimbal-limit", "--thrust-max", "--gimbal-rate", "--servo-tau")


def parse_number(text: str) -> float:
    """An argparse ``type``: the float of `text` (argparse's one-line error otherwise)."""
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None


def add_actuator_options(parser: argparse.ArgumentParser) -> None:
    """Add ``--gimbal-limit``, ``--thrust-max``, ``--gimbal-rate``, ``--servo-tau`` (all off by default).

    Read them back with `actuator_from_args` (a block) or `actuator_spec_from_args` (an
    `actuator.ActuatorSpec`); with none given there is no actuator (the paper's ideal one).
    """
    group = parser.add_argument_group(
        "actuator: thrust magnitude F and gimbal angle gamma, eqs 4-6 (default: ideal, no limits)"
    )
    group.add_argument(
        "--gimbal-limit", type=parse_number, metavar="DEG",
        help="largest gimbal angle |gamma| [deg], 0 < DEG < 90 (typical: 5-15 deg)",
    )
    group.add_argument(
        "--thrust-max", type=parse_number, metavar="N",
        help="largest thrust magnitude F [N], > 0 (typical: 1.2-2 times the weight m g)",
    )
    group.add_argument(
        "--gimbal-rate", type=parse_number, metavar="DEG_PER_S",
        help="largest gimbal rate |dgamma/dt| [deg/s], > 0 (typical: tens of deg/s)",
    )
    group.add_argument(
        "--servo-tau", type=parse_number, metavar="S",
        help="time constant of a first-order lag on F and gamma [s], > 0 (typical: 0.02-0.1 s)",
    )


def actuator_spec_from_args(args: argparse.Namespace):
    """The `actuator.ActuatorSpec` of the actuator options, or None when none is given.

    Raises
    ------
    ValueError, TypeError
        A bad value (negative, non-finite, gimbal limit >= 90 degrees): use inside
        ``with cli.core_errors():`` for a one-line error and exit status 2.
    """
    values = {opt: getattr(args, cli._dest(opt), None) for opt in ACTUATOR_OPTIONS}
    if all(v is None for v in values.values()):
        return None
    from pvtol_design.model.actuator import ActuatorSpec

    for option, value in values.items():
        if value is not None and (not math.isfinite(value) or value <= 0):
            raise ValueError(f"{option} must be a finite number > 0, got {value:g}")
    if values["--gimbal-limit"] is not None and values["--gimbal-limit"] >= 90:
        raise ValueError(f"--gimbal-limit must be below 90 degrees, got {values['--gimbal-limit']:g}")
    return ActuatorSpec.from_degrees(
        thrust_max=values["--thrust-max"], gimbal_max_deg=values["--gimbal-limit"],
        gimbal_rate_deg=values["--gimbal-rate"], servo_tau=values["--servo-tau"],
    )


def actuator_from_args(args: argparse.Namespace, params=None):
    """The actuator block of the actuator options (None when none is given).

    Parameters
    ----------
    args : argparse.Namespace
        Parsed options of a parser with `add_actuator_options`.
    params : PVTOLParams, optional
        The vehicle (its arm length). Default: `cli.params_from_args(args)` when the parser
        has the plant options, else the paper's.

    Raises
    ------
    ValueError, TypeError
        As `actuator_spec_from_args`.
    """
    spec = actuator_spec_from_args(args)
    if spec is None:
        return None
    if params is None:
        from pvtol_design.model.params import PVTOLParams

        params = cli.params_from_args(args) if hasattr(args, "arm") else PVTOLParams()
    return spec.block(params)
