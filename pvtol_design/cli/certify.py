"""``pvtol-design certify``: a proved region of attraction {V <= level} (issue 19, items 1, 2, 5, 7).

Argument parsing and printing only, over `pvtol_design.analysis.certify.certify` (method and
soundness argument in its module docstring). Registers itself with `pvtol_design.cli.app` on
import; cvxpy, sympy and control are imported inside `_run_certify`.

JSON output (``--json``): ``controller``, ``degree``, ``certificate`` (``variables``: names
out of x, xdot, y_error, ydot, theta, thetadot; ``terms``: [coefficient, [one exponent per
variable]]; ``level``: the certified set is {V <= level}), ``proved``, ``status``, ``check``
(``post_check``, ``falsification``, ``simulation``), ``theta_max`` [rad], ``ray_bound``,
``solver``, ``solve_time`` [s], ``total_time`` [s], ``bisection``, ``params``; with ``--basin``
or ``--plot`` also ``basin``: ``slices`` (per slice x-theta and y-ydot: ``certified_area``, the
exact area of the certified ellipse; ``converged_area``, converged grid points x cell area of
the simulated basin on ``ranges`` (the basin's absolute states: y the altitude, y_d = 1); ``share``; ``inside_points``,
``inside_not_converged``, ``inside_diverged`` over that grid and a ``zoom_grid`` on 1.25 x the
ellipse's bounding box) and ``volume`` (`analysis.certify.BoxVolume`: the Monte Carlo volume in
the 6-D ``box``, its ``std_error``, the ``closed_form`` volume, the box's ``converged_share``).
``--plot`` writes the basin maps with the certified contour atomically (a failed write leaves
no file, exit status 1).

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
    basin = parser.add_argument_group("against the simulated basin (issue 19 item 3)")
    basin.add_argument("--basin", action="store_true",
                       help="compare the certified set with the simulated basin on the x-theta and y-ydot slices "
                       "(areas, share) and its Monte Carlo volume in a 6-D box with the box's converged share")
    basin.add_argument("--plot", metavar="PATH",
                       help="write the basin maps with the certified contour drawn over them (.png or .pdf; implies --basin)")
    design = parser.add_argument_group("design for the largest proved region (issue 19 item 4)")
    design.add_argument("--optimize", action="store_true",
                        help="Algorithm 1 only: search the poles -a,-a,-b,-b (a, b in 0.5, 1, 1.5, 2) for the largest "
                        "certified volume; the best and the paper's -1,-1,-1,-1 with settling time and margins")
    parser.add_argument("--json", action="store_true", help="print one JSON object (keys: pydoc pvtol_design.cli.certify)")


def _check_certify(args: argparse.Namespace) -> None:
    """The checks before any heavy import."""
    if args.algorithm not in CERTIFIED:
        raise cli.CLIError(f"{NO_CERTIFICATE[args.algorithm]}: no certificate (certified: --algorithm 1, lqr)")
    if args.optimize and args.algorithm != "1":
        raise cli.CLIError("--optimize searches Algorithm 1's poles: use it with --algorithm 1")
    if args.optimize and (args.poles is not None or args.basin or args.plot):
        raise cli.CLIError("--optimize chooses the poles itself: it takes no --poles, --basin or --plot")
    if args.degree not in _DEGREES:
        raise cli.CLIError(f"--degree {args.degree} is not offered (offered: 2; degree 4 is not implemented yet)")
    for option, value in (("--samples", args.samples), ("--runs", args.runs)):
        if value < 0 or value > 10**8:
            raise cli.CLIError(f"{option} must be between 0 and 10^8, got {value}")
    if args.plot is not None:
        cli.check_output_path("--plot", args.plot, cli.PLOT_SUFFIXES)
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


def _basin_lines(basin: dict) -> list[str]:
    lines = []
    for item in basin["slices"]:
        (n1, n2), (r1, r2) = item["states"], item["ranges"]
        lines.append(f"  {n1}-{n2} slice:  certified area {item['certified_area']:.4g}, simulated converged area "
                     f"{item['converged_area']:.4g} ({n1} in [{r1[0]:g}, {r1[1]:g}], {n2} in [{r2[0]:g}, {r2[1]:g}], "
                     f"{item['grid'][0]}x{item['grid'][1]}): share {item['share']:.3g}; {item['inside_points']} grid "
                     f"points inside, {item['inside_not_converged']} not converged, {item['inside_diverged']} diverged")
    vol = basin["volume"]
    closed = "outside the box" if vol["closed_form"] is None else f"{vol['closed_form']:.4g}"
    lines.append(f"  6-D box |e| <= {tuple(vol['box'])}: certified volume {vol['volume']:.4g} +- {vol['std_error']:.2g} "
                 f"(closed form {closed}; {vol['samples']} samples), {vol['certified_share']:.3g} of the box; "
                 f"converged share of the box {vol['converged_share']:.3g} ({vol['flights']} box states simulated), "
                 f"certified / converged {vol['certified_of_converged']:.3g}")
    return lines


def _basin_figure(comparisons):
    """Per slice: the basin map and a zoom over the certified ellipse, the contour drawn on both."""
    from matplotlib.figure import Figure

    from pvtol_design.outputs.plotting import plot_basin

    fig = Figure(figsize=(15.0, 5.0 * len(comparisons)), layout="constrained")
    axes = fig.subplots(len(comparisons), 2, squeeze=False)
    for row, comp in zip(axes, comparisons, strict=False):
        u, v = comp.ellipse.contour()
        if comp.ellipse.names[0] == "y":
            u = u + comp.y_d
        for ax, result in zip(row, (comp.basin, comp.zoom), strict=False):
            plot_basin(result, ax=ax)
            ax.plot(u, v, color="black", lw=1.5, label=f"certified {{V <= {comp.ellipse.level:.4g}}}")
        row[1].set_title(row[1].get_title() + "\nzoom on the certified set (black)", fontsize="small")
    return fig


def _compare(cert, controller, params, seed):
    from pvtol_design.analysis.certify import BASIN_SLICES, box_volume, compare_slice, polynomial_loop

    comparisons = [compare_slice(cert, controller, params, slice_name=name, progress=False) for name in BASIN_SLICES]
    volume = box_volume(cert, polynomial_loop(controller, params), seed=seed + 5)
    return comparisons, {"slices": [c.to_dict() for c in comparisons], "volume": volume.to_dict()}


def _optimize_lines(search: dict) -> list[str]:
    lines = [f"Algorithm 1, poles -a,-a,-b,-b with a, b in [0.5, 2] (decay rate >= 0.5 / s): the largest certified "
             f"volume of {{V <= level}} ({len(search['candidates'])} candidates, {search['seconds']:.0f} s)",
             f"  {'poles':24} {'level':>9} {'volume':>10} {'|theta|max':>10} {'settle x [s]':>12} {'disk alpha':>10} "
             f"{'tau PM [deg]':>12} {'tau DM [s]':>10}"]
    for name in ("paper", "best"):
        d, m = search[name], search[name]["margins"]
        poles = ",".join(f"{p:g}" for p in d["poles"])
        lines.append(f"  {name + ' ' + poles:24} {d['level']:9.4g} {d['volume']:10.4g} {d['theta_max']:10.4g} "
                     f"{d['settling_time']:12.3g} {m['disk_alpha']:10.3g} {m['tau_phase']:12.3g} {m['tau_delay']:10.3g}"
                     f"  {'proved' if d['proved'] else d['status']}")
    lines.append("  candidates (unchecked): " + "; ".join(
        f"{','.join(f'{p:g}' for p in d['poles'][::2])}: {d['volume']:.3g}" for d in search["candidates"]))
    return lines


def _run_optimize(args: argparse.Namespace) -> int:
    from pvtol_design.analysis.certify import optimize_poles

    with cli.core_errors():
        params = cli.params_from_args(args)
        search = {**optimize_poles(params, solver=_SOLVERS[args.solver], samples=args.samples,
                                   runs=args.runs).to_dict(), "params": params.as_dict()}
    print(json.dumps(search, allow_nan=False) if args.json else "\n".join(_optimize_lines(search)))
    return 0


def _run_certify(args: argparse.Namespace) -> int:
    _check_certify(args)
    if args.optimize:
        return _run_optimize(args)
    from pvtol_design.analysis.certify import certify

    with cli.core_errors():
        controller, params, _ = controller_from_args(args)
        cert = certify(controller, params, degree=args.degree, solver=_SOLVERS[args.solver],
                       samples=args.samples, runs=args.runs, seed=args.seed)
        comparisons, basin = _compare(cert, controller, params, args.seed) if (args.basin or args.plot) \
            else (None, None)
    result = {**cert.to_dict(), "params": params.as_dict()}
    if basin is not None:
        result["basin"] = basin
    if args.plot is not None:
        from pvtol_design.outputs.plotting import save_figure

        try:
            save_figure(_basin_figure(comparisons), args.plot)
        except OSError as exc:
            cli.error(cli.write_failure("--plot", args.plot, exc))
            return 1
    print(json.dumps(result, allow_nan=False) if args.json else
          "\n".join([_report(result), *([] if basin is None else _basin_lines(basin))]))
    return 0


cli.register_subcommand(
    "certify", _add_certify_arguments, _run_certify, check=_check_certify,
    help="a proved region of attraction: a Lyapunov function V and the largest level an SOS program proves",
)
