"""The MPC options of the jobs that run a controller (``--algorithm mpc`` and ``nmpc``).

``--horizon N``, ``--q``, ``--r`` (the weights), ``--theta-max`` (a soft tilt limit),
``--y-min`` (a soft floor), ``--thrust-rate``, ``--relinearize`` (mpc: the LTV MPC); ``--sample-time`` is the MPC's period Ts
(default `DEFAULT_MPC_PERIOD`); the actuator options (``--thrust-max``, ``--gimbal-limit``,
``--gimbal-rate``) are its hard input limits, and the same actuator block is put in the loop,
where it never has to clip. No heavy import at module level.

Weights: ``--q`` takes the 6 diagonal entries of Q (x, xdot, y, ydot, theta, thetadot) or
all 36 entries row by row, ``--r`` the 2 diagonal entries of R (f, tau) or all 4; both
symmetric, Q positive semidefinite, R positive definite (default identities, as the LQR's).
"""

from __future__ import annotations

import argparse
import math
from typing import Any

from pvtol_design.cli import app as cli

#: The MPC controllers' names on the command line.
MPC_ALGORITHMS: tuple[str, ...] = ("mpc", "nmpc")
#: Default MPC period Ts [s] and horizon N (a 1 s preview).
DEFAULT_MPC_PERIOD = 0.05
DEFAULT_HORIZON = 20
#: Largest horizon accepted (the condensed QP grows as N^2, the NLP as N).
MAX_HORIZON = 400
#: Default soft tilt limit [rad]: without one the linear MPC tumbles under a 5 or 10 degree
#: gimbal limit on the paper's scenarios (its 1 s preview does not see how slowly a small
#: torque stops a rotation); with 0.3 rad it settles (measured, `analysis.limits_study`).
DEFAULT_THETA_MAX = 0.3

_OPTIONS = ("--horizon", "--q", "--r", "--theta-max", "--y-min", "--thrust-rate", "--relinearize")
#: The MPC options, which apply to the MPC controllers only.
MPC_OPTIONS: tuple[str, ...] = _OPTIONS


def add_mpc_options(parser: argparse.ArgumentParser, title: str | None = None) -> None:
    """Add the MPC options (module docstring) to `parser`, under `title` (default: for --algorithm)."""
    group = parser.add_argument_group(title or (
        "MPC (--algorithm mpc or nmpc; --sample-time is its period Ts, default "
        f"{DEFAULT_MPC_PERIOD:g} s; the actuator options are its hard input limits)"))
    group.add_argument("--horizon", type=int, metavar="N",
                       help=f"predicted periods, 1..{MAX_HORIZON} (default {DEFAULT_HORIZON})")
    group.add_argument("--q", metavar="Q", help="state weight: 6 diagonal entries (x, xdot, y, ydot, theta, "
                       "thetadot) or 36 entries row by row, comma-separated (default 1,1,1,1,1,1)")
    group.add_argument("--r", metavar="R", help="input weight: 2 diagonal entries (f, tau) or 4, comma-separated "
                       "(default 1,1)")
    group.add_argument("--theta-max", metavar="RAD",
                       help=f"soft limit on |theta| [rad] over the horizon, or 'none' (default {DEFAULT_THETA_MAX:g}: "
                       "without it the linear MPC tumbles under a tight gimbal limit)")
    group.add_argument("--y-min", type=cli._number, metavar="Y", help="soft floor on y [m] (at most y_d)")
    group.add_argument("--thrust-rate", type=cli._number, metavar="N_PER_S",
                       help="|df/dt| <= this [N/s], as a limit on successive moves")
    group.add_argument("--relinearize", action="store_true", default=None,
                       help="mpc: relinearize the model about the predicted trajectory every sample (one QP per "
                       "step on the nonlinear rollout; settles as the NMPC does at about a third of its time per step)")


def is_mpc(args: argparse.Namespace) -> bool:
    return getattr(args, "algorithm", None) in MPC_ALGORITHMS


def _numbers(option: str, text: str, sizes: tuple[int, ...]) -> list[float]:
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        raise cli.CLIError(f"{option} takes comma-separated numbers, got {text!r}") from None
    if len(values) not in sizes:
        raise cli.CLIError(f"{option} takes {' or '.join(map(str, sizes))} comma-separated numbers, got {len(values)}")
    if not all(math.isfinite(v) for v in values):
        raise cli.CLIError(f"{option} must be finite, got {text!r}")
    return values


def _weight(option: str, text: str | None, n: int):
    if text is None:
        return None
    import numpy as np

    values = _numbers(option, text, (n, n * n))
    return np.diag(values) if len(values) == n else np.array(values).reshape(n, n)


def _theta_max(text: str | None) -> float | None:
    if text is None:
        return DEFAULT_THETA_MAX
    if text.strip().lower() == "none":
        return None
    try:
        value = float(text)
    except ValueError:
        raise cli.CLIError(f"--theta-max takes a number [rad] or 'none', got {text!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise cli.CLIError(f"--theta-max must be a finite number > 0 [rad] (or 'none'), got {text}")
    return value


def check_mpc_args(args: argparse.Namespace, params: Any, y_d: float) -> None:
    """Refuse MPC options without an MPC, and bad MPC options (one line, exit status 2)."""
    given = [o for o in _OPTIONS if getattr(args, cli._dest(o), None) is not None]
    if not is_mpc(args):
        if given:
            raise cli.CLIError(f"{given[0]} applies to --algorithm mpc or nmpc only")
        return
    spec = mpc_kwargs(args, params)  # parses and checks every option
    lim = spec["mpc"]["limits"]
    if lim.y_min is not None and y_d < lim.y_min:
        raise cli.CLIError(f"--y-min {lim.y_min:g} m is above the target y_d = {y_d:g} m")
    if args.algorithm == "nmpc" and getattr(args, "relinearize", None):
        raise cli.CLIError("--relinearize applies to --algorithm mpc (the NMPC predicts with the nonlinear model)")
    if args.algorithm == "nmpc":
        try:
            import casadi  # noqa: F401
        except ImportError:
            raise cli.CLIError("--algorithm nmpc needs CasADi: pip install 'pvtol_design[nmpc]'") from None


def mpc_kwargs(args: argparse.Namespace, params: Any) -> dict[str, Any]:
    """The `make_controller` keywords of the MPC (``mpc``, ``state_weight``, ``input_weight``);
    `CLIError` or ValueError for a bad option."""
    from pvtol_design.controllers.mpc import MPCLimits, mpc_design

    horizon = DEFAULT_HORIZON if args.horizon is None else args.horizon
    if not 1 <= horizon <= MAX_HORIZON:
        raise cli.CLIError(f"--horizon must lie in 1..{MAX_HORIZON}, got {horizon}")
    ts = DEFAULT_MPC_PERIOD if getattr(args, "sample_time", None) is None else args.sample_time
    if not (math.isfinite(ts) and ts > 0):
        raise cli.CLIError(f"--sample-time must be a finite number > 0 [s], got {ts:g}")
    gimbal = getattr(args, "gimbal_limit", None)
    rate = getattr(args, "gimbal_rate", None)
    limits = MPCLimits(
        thrust_max=getattr(args, "thrust_max", None),
        gimbal_max=None if gimbal is None else math.radians(gimbal),
        thrust_rate=args.thrust_rate, theta_max=_theta_max(args.theta_max), y_min=args.y_min,
        gimbal_rate=None if rate is None else math.radians(rate),
        f_min=0.05 * params.weight if rate is not None else 0.0,
    )
    q, r = _weight("--q", args.q, 6), _weight("--r", args.r, 2)
    options = dict(sample_time=ts, horizon=horizon, limits=limits)
    try:
        mpc_design(params, state_weight=q, input_weight=r, **options)  # every check, before any run
    except ValueError as exc:  # name the MPC's options, not the API's (or the LQR's --lqr-q)
        text = str(exc).replace("state_weight Q", "--q").replace("input_weight R", "--r")
        text = text.replace("state_weight", "--q").replace("input_weight", "--r")
        raise cli.CLIError(text.replace("thrust_max", "--thrust-max")) from None
    if getattr(args, "relinearize", None) and args.algorithm == "mpc":
        options["relinearize"] = True
    return {"mpc": options, "state_weight": q, "input_weight": r}


def describe(args: argparse.Namespace, params: Any) -> dict[str, Any]:
    """The MPC's settings for summaries."""
    spec = mpc_kwargs(args, params)
    lim = spec["mpc"]["limits"]
    return {"kind": args.algorithm, "sample_time": spec["mpc"]["sample_time"], "horizon": spec["mpc"]["horizon"],
            "thrust_max": lim.thrust_max, "gimbal_max_deg": None if lim.gimbal_max is None else math.degrees(lim.gimbal_max),
            "thrust_rate": lim.thrust_rate, "gimbal_rate_deg": None if lim.gimbal_rate is None else math.degrees(lim.gimbal_rate),
            "theta_max": lim.theta_max, "y_min": lim.y_min, "relinearize": bool(spec["mpc"].get("relinearize")),
            "q": None if args.q is None else args.q, "r": None if args.r is None else args.r}
