"""``pvtol-design certify``: a proved region of attraction {V <= level} (issue 19, items 1, 2, 5, 7).

Argument parsing and printing only, over `pvtol_design.analysis.certify.certify` (method and
soundness argument in its module docstring). Registers itself with `pvtol_design.cli.app` on
import; cvxpy, sympy and control are imported inside `_run_certify`.

JSON output (``--json``): ``controller``, ``degree``, ``certificate`` (``variables``: names
out of x, xdot, y_error, ydot, theta, thetadot; ``terms``: [coefficient, [one exponent per
variable]]; ``level``: the certified set is {V <= level}), ``proved``, ``status``, ``check``
(``post_check``, ``falsification``, ``simulation``), ``theta_max`` [rad], ``ray_bound``,
``solver``, ``solve_time`` [s], ``total_time`` [s], ``bisection``, ``params``.

Exit status: 0 the job ran (also when no level could be proved or the check failed: the
report says "failed"); 2 bad input: a controller with no polynomial form (Algorithms 2, 3,
the tracking controller), a degree not offered, a solver or cvxpy not installed, a bad
parameter.
"""

from __future__ import annotations

import argparse
import importlib.util
import json

from pvtol_design.cli import app as cli
from pvtol_design.cli.controller_options import add_controller_options, controller_from_args

#: Controllers ``--algorithm`` accepts (2, 3 and tracking are refused with the reason).
CERTIFY_CONTROLLERS: tuple[str, ...] = ("1", "2", "3", "lqr", "tracking")
#: Controllers that get a certificate.
CERTIFIED: tuple[str, ...] = ("1", "lqr")
#: Why the others get none.
NO_CERTIFICATE = {
    "2": "Algorithm 2 has no polynomial form (two saturations and a division by cos theta)",
    "3": "Algorithm 3 has no polynomial form (a saturation and a division by cos theta)",
    "tracking": "the tracking controller's hover hold is not handled by the certificate yet",
}
_DEGREES = (2,)  # pvtol_design.analysis.certify.DEGREES (not imported here: no heavy import before a refusal)
_SOLVERS = {"clarabel": "CLARABEL", "scs": "SCS"}

_EPILOG = """\
examples:
  pvtol-design certify --algorithm 1
      the paper's Algorithm 1 (poles at -1): a quadratic V from the Lyapunov equation and the
      largest level proved by an SOS program, then checked on 10^6 random states and 1000 flights
  pvtol-design certify --algorithm lqr --json
  pvtol-design certify --algorithm 1 --poles -2,-2,-1,-1 --mass 2 --gravity 9.81 --samples 100000

Only the loop without actuator limits is certified. Method and soundness: pydoc
pvtol_design.analysis.certify.
"""


def _add_certify_arguments(parser: argparse.ArgumentParser) -> None:
    parser.epilog = _EPILOG
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    add_controller_options(parser, CERTIFY_CONTROLLERS)
    cert = parser.add_argument_group("certificate")
    cert.add_argument("--degree", type=int, default=2, metavar="D",
                      help="degree of V (offered: 2; degree 4 by alternation is not implemented yet)")
    cert.add_argument("--solver", type=str.lower, choices=tuple(_SOLVERS), default="clarabel",
                      help="the SDP solver behind cvxpy (default clarabel)")
    cert.add_argument("--samples", type=int, default=10**6, metavar="N",
                      help="random states of the set searched for dV/dt >= 0 on the exact model (default 10^6)")
    cert.add_argument("--runs", type=int, default=1000, metavar="N",
                      help="random states of the set simulated to hover (default 1000)")
    cert.add_argument("--seed", type=int, default=0, help="seed of the random states (default 0)")
    parser.add_argument("--json", action="store_true", help="print one JSON object (keys: pydoc pvtol_design.cli.certify)")


def _check_certify(args: argparse.Namespace) -> None:
    """The checks before any heavy import."""
    if args.algorithm not in CERTIFIED:
        raise cli.CLIError(f"{NO_CERTIFICATE[args.algorithm]}: no certificate (certified: --algorithm 1, lqr)")
    if args.degree not in _DEGREES:
        raise cli.CLIError(f"--degree {args.degree} is not offered (offered: 2; degree 4 is not implemented yet)")
    for option, value in (("--samples", args.samples), ("--runs", args.runs)):
        if value < 0 or value > 10**8:
            raise cli.CLIError(f"{option} must be between 0 and 10^8, got {value}")
    if importlib.util.find_spec("cvxpy") is None:
        raise cli.CLIError("certify needs cvxpy, which is not installed (pip install cvxpy clarabel)")
    cli.params_from_args(args)


def _report(result: dict) -> str:
    check = result["check"]
    lines = [
        f"Lyapunov certificate of {result['controller']}: V of degree {result['degree']} "
        f"(from the hover Lyapunov equation A'P + PA = -I)",
        f"  certified set: {{V <= {result['certificate']['level']:.6g}}}, |theta| <= {result['theta_max']:.4g} rad in it",
        f"  status:        {result['status']}",
        f"  search bound:  {result['ray_bound']:.6g} (first dV/dt >= 0 on sampled rays; "
        f"certified / bound = {result['certificate']['level'] / result['ray_bound']:.3f})",
    ]
    if check["post_check"] is not None:
        post = check["post_check"]
        lines.append(f"  post-check:    {'passed' if post['passed'] else 'FAILED'} (residual {post['residual']:.3g}, "
                     f"smallest eigenvalue of the {post['gram_size']}x{post['gram_size']} Gram matrix "
                     f"{post['min_eig_main_gram']:.3g})")
    if check["falsification"] is not None:
        fal = check["falsification"]
        lines.append(f"  falsification: {fal['samples']} states of the set, {fal['violations']} with dV/dt >= 0 or "
                     f"V <= 0; largest dV/dt / |e|^2 = {fal['max_vdot_ratio']:.4g}")
    if check["simulation"] is not None:
        sim = check["simulation"]
        lines.append(f"  simulations:   {sim['converged']} of {sim['runs']} converged in {sim['t_final']:.3g} s "
                     f"(V decreasing along all: {'yes' if sim['monotone'] else 'NO'})")
    lines.append(f"  solver:        {result['solver']}, {result['solve_time']:.3g} s over "
                 f"{len(result['bisection'])} solves (total {result['total_time']:.3g} s)")
    lines.append(
        "  V = "
        + " + ".join(
            f"{c:.10g} "
            + " ".join(f"{n}^{k}" if k > 1 else n for n, k in zip(result["certificate"]["variables"], e, strict=False) if k)
            for c, e in result["certificate"]["terms"]
        )
    )
    return "\n".join(lines)


def _run_certify(args: argparse.Namespace) -> int:
    _check_certify(args)
    from pvtol_design.analysis.certify import certify

    with cli.core_errors():
        controller, params, _ = controller_from_args(args)
        cert = certify(controller, params, degree=args.degree, solver=_SOLVERS[args.solver],
                       samples=args.samples, runs=args.runs, seed=args.seed)
    result = {**cert.to_dict(), "params": params.as_dict()}
    print(json.dumps(result, allow_nan=False) if args.json else _report(result))
    return 0


cli.register_subcommand(
    "certify", _add_certify_arguments, _run_certify, check=_check_certify,
    help="a proved region of attraction: a Lyapunov function V and the largest level an SOS program proves",
)
