"""``--animate PATH``, ``--fps``, ``--speedup``, ``--max-frames``: the animation options of the jobs that simulate.

Shared by ``pvtol-design simulate``, ``compare`` and ``track`` (and ``report``'s frame cap):
`add_animation_options` adds them, `check_animation_args` checks them before anything is
simulated (one line and exit status 2 for a bad value, a missing directory, another
extension or ``.mp4`` without an ffmpeg executable), `write_animation` writes the file
after the run (`pvtol_design.outputs.animation`). No heavy import at module level.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

from pvtol_design.cli import app as cli

#: Defaults, as `pvtol_design.outputs.animation` (repeated here so that --help needs no matplotlib).
DEFAULT_FPS = 20
MAX_FRAMES = 240
#: Largest --max-frames accepted: 2 minutes of movie at the default 20 fps. Each frame takes
#: about 0.15 s to draw (measured: 600 frames in 90 s on a shared 2-core machine), so this
#: many take about 6 minutes, and the GIF writer holds every frame in memory until it writes
#: the file (173 kB each at 480 x 360 pixels: 0.4 GB).
FRAME_LIMIT = 2400
SUFFIXES = (".gif", ".mp4")


def add_animation_options(parser: argparse.ArgumentParser) -> None:
    """Add ``--animate PATH``, ``--fps``, ``--speedup``, ``--max-frames`` to `parser`."""
    group = parser.add_argument_group("animation (pvtol_design.outputs.animation)")
    group.add_argument(
        "--animate", metavar="PATH",
        help="write an animation of the run: the vehicle to scale, the thrust vector (length l at F = m g), "
        "the trail of the centre of mass, the reference and a clock; .gif, or .mp4 when an ffmpeg executable "
        "is available (on the PATH or from pip install imageio-ffmpeg)",
    )
    group.add_argument("--fps", type=cli._number, default=None, metavar="N",
                       help=f"frames per second of the animation (default {DEFAULT_FPS})")
    group.add_argument("--speedup", type=cli._number, default=None, metavar="X",
                       help="simulated seconds per second of animation (default: the whole run in about 15 s, "
                       "at least real time)")
    group.add_argument("--max-frames", type=int, default=None, metavar="N",
                       help=f"at most N frames, 2 <= N <= {FRAME_LIMIT} (default {MAX_FRAMES}); a longer animation "
                       f"is subsampled by raising the speed-up. The bound: {FRAME_LIMIT} frames take about 6 minutes "
                       "to draw (0.15 s each) and the GIF writer holds them all in memory (0.4 GB)")


def check_animation_args(args: argparse.Namespace) -> None:
    """Fail (`cli.CLIError`) before any work for a bad animation option."""
    given = [opt for opt, key in (("--fps", "fps"), ("--speedup", "speedup"), ("--max-frames", "max_frames"))
             if getattr(args, key, None) is not None]
    if getattr(args, "animate", None) is None:
        if given:
            raise cli.CLIError(f"{given[0]} needs --animate PATH")
        return
    target = cli.check_output_path("--animate", args.animate, SUFFIXES).resolve()
    for option in ("--csv", "--plot"):
        other = getattr(args, cli._dest(option), None)
        if other is not None and Path(other).resolve() == target:
            raise cli.CLIError(f"--animate and {option} name the same file")
    if args.max_frames is not None and not 2 <= args.max_frames <= FRAME_LIMIT:
        raise cli.CLIError(
            f"--max-frames must lie in 2..{FRAME_LIMIT}, got {args.max_frames} (each frame takes about 0.15 s "
            f"to draw and the GIF writer holds every frame in memory: {FRAME_LIMIT} take 6 minutes and 0.4 GB)"
        )
    for option, key in (("--fps", "fps"), ("--speedup", "speedup")):
        value = getattr(args, key)
        if value is not None and (not math.isfinite(value) or value <= 0):
            raise cli.CLIError(f"{option} must be a finite number > 0, got {value:g}")
    if args.animate.lower().endswith(".mp4"):
        from pvtol_design.outputs.animation import available_formats

        if "mp4" not in available_formats():
            raise cli.CLIError(
                f"--animate {args.animate}: .mp4 needs an ffmpeg executable (on the PATH, or pip install "
                "imageio-ffmpeg); use .gif"
            )


def _options(args: argparse.Namespace) -> dict[str, Any]:
    out: dict[str, Any] = {}
    if args.fps is not None:
        out["fps"] = args.fps
    if args.speedup is not None:
        out["speedup"] = args.speedup
    if args.max_frames is not None:
        out["max_frames"] = args.max_frames
    return out


def write_animation(args: argparse.Namespace, run: Any, *, kind: str = "response") -> str | None:
    """Write the ``--animate`` file of `run` (nothing without --animate); returns its path.

    Parameters
    ----------
    args : argparse.Namespace
        Parsed options of a parser with `add_animation_options`.
    run : PVTOLResponse, dict of label -> PVTOLResponse, or TrackingResult
        What to animate, for `kind` ``"response"`` (`animate_response`), ``"many"``
        (`animate_many`, e.g. ``CompareResult.responses``) or ``"tracking"``
        (`animate_tracking`).

    Raises
    ------
    OSError
        When the file cannot be written (the caller reports it and exits 1).
    """
    if getattr(args, "animate", None) is None:
        return None
    from pvtol_design.outputs import animation

    options = _options(args)
    if kind == "response":
        animation.animate_response(run, args.animate, **options)
    elif kind == "many":
        animation.animate_many(run, None, args.animate, **options)
    elif kind == "tracking":
        animation.animate_tracking(run, args.animate, **options)
    else:
        raise ValueError(f"kind must be 'response', 'many' or 'tracking', got {kind!r}")
    return args.animate
