"""Animations of simulated runs: the vehicle to scale, its thrust vector, the trail, the reference, a clock.

- `animate_response`: one run (`simulate.simulate`), with its set-point y_d, or any
  reference path given as ``reference=(t, x, y)``;
- `animate_tracking`: a tracking run (`controllers.tracking.track`) with its planned path
  and the moving reference point;
- `animate_many`: several runs on one canvas (`analysis.compare.compare`), one vehicle each
  in its controller's colour (`plotting.controller_color`);
- `frame_geometry` and `render_frame`: what a frame draws (the vehicle's outline, thruster
  and thrust vector at a time) and the frame itself as a Figure, so that tests and notebooks
  can check and show single frames.

What is drawn (in the plane x [m] horizontal, y [m] vertical, equal scales, so the vehicle
is to scale and its drawn angle is theta):

- the body: a rectangle of length 2 l and width `BODY_WIDTH` l along the body axis, centred
  on the centre of mass (CM), with the thruster at its lower end, a distance l (the arm
  length) below the CM (README, "The model and its conventions"); a dot marks the CM;
- the thrust vector: the force of the thruster on the body, F (cos gamma b - sin gamma a)
  for the body axis b = (sin theta, cos theta) and the body's cross axis a = (cos theta,
  -sin theta) (eqs 4-6: f = F cos gamma along the body, -tau / l = -F sin gamma across it),
  drawn as an arrow that ends at the thruster, of length `THRUST_SCALE` l F / (m g) (at
  hover, F = m g, as long as the arm), at most `THRUST_CAP` l (2.5 l: a larger thrust is
  drawn at that length, so that the arrow stays inside the axes);
- the trail of the CM since the start, the reference (the set-point: a dashed line at
  y = y_d and a cross at the hover point (0, y_d); or the planned path and the moving
  reference point), and a clock (simulated time and the playback speed, "playback x2.5
  real time": simulated seconds per second of movie).
- several runs (`animate_many`) are drawn side by side, one panel each with the same
  limits and its controller's colour, so that vehicles flying the same path do not hide
  each other.

Frames, speed and size: a frame every ``speedup / fps`` seconds of simulated time from the
first sample to the last; the default speed-up plays the whole run in about
`DEFAULT_DURATION` (15 s). At most ``max_frames`` frames (`MAX_FRAMES`, 240, by default):
a longer movie is subsampled, i.e. the speed-up is raised until the run fits (the result
reports the speed-up used). The state at a frame's time is the linear interpolation of the
samples. A GIF of 240 frames at the default size (480 x 360 pixels) takes 1-3 MB.

Formats, by the extension of the path: ``.gif`` (matplotlib's `PillowWriter`; pillow is a
dependency of matplotlib) and ``.mp4`` (matplotlib's `FFMpegWriter`, H.264), the latter only
when an ffmpeg executable is available: on the PATH, or from the ``imageio-ffmpeg`` package
(``pip install 'pvtol_design[animation]'``); `available_formats` says which. Files are
written atomically: a temporary file in the destination directory, then ``os.replace``.
"""

from __future__ import annotations

import contextlib
import math
import os
import textwrap
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np
from matplotlib.animation import FFMpegWriter, PillowWriter
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from PIL import Image

from pvtol_design.outputs.files import atomic_path
from pvtol_design.outputs.plotting import REFERENCE_COLOR, controller_color, controller_label, controller_name

__all__ = [
    "AnimationResult",
    "BODY_WIDTH",
    "DEFAULT_DURATION",
    "DEFAULT_FPS",
    "MAX_FRAMES",
    "FONT_SIZE",
    "THRUST_CAP",
    "THRUST_SCALE",
    "VehicleGeometry",
    "animate_many",
    "animate_response",
    "animate_tracking",
    "available_formats",
    "clock_text",
    "frame_geometry",
    "frame_times",
    "render_frame",
]

#: Default frame rate [frames per second of movie].
DEFAULT_FPS = 20
#: Default movie length [s] when no speed-up is given (the speed-up is at least 1).
DEFAULT_DURATION = 15.0
#: Default cap on the number of frames (the run is subsampled to fit).
MAX_FRAMES = 240
#: Width of the drawn body, in arm lengths l (its length is 2 l).
BODY_WIDTH = 0.3
#: Length of the thrust arrow at hover thrust F = m g, in arm lengths l.
THRUST_SCALE = 1.0
#: Default figure size [in] and resolution [dpi] of the frames (480 x 360 pixels).
FIGSIZE = (6.4, 4.8)
DPI = 75
#: Colour of the thrust arrow.
THRUST_COLOR = "#ff4500"
#: Longest thrust arrow drawn, in arm lengths l (F = THRUST_CAP m g at THRUST_SCALE = 1): a
#: larger thrust is drawn at this length, so the arrow stays on the canvas (the axes leave
#: room for it around every trail).
THRUST_CAP = 2.5
#: Font sizes of the frames [pt]: legend, clock and panel titles. At the default 75 dpi,
#: 9 pt is 9.4 pixels, the smallest text that stays legible in a 480 x 360 GIF.
FONT_SIZE = 9.0
#: Size of one panel [in] when several runs are drawn side by side (`animate_many`).
PANEL_SIZE = (4.8, 3.6)

_SUFFIXES = {".gif": "gif", ".mp4": "mp4"}
_STATE_NAMES = ("x", "y", "theta", "F", "gamma")


# ---------------------------------------------------------------------------------------
# geometry


@dataclass(frozen=True)
class VehicleGeometry:
    """What one frame draws for one vehicle, in the plane (x [m], y [m]).

    Attributes
    ----------
    time : float
        Simulated time [s].
    center : (float, float)
        Centre of mass (x, y) [m].
    theta : float
        Body angle from the vertical [rad] (positive: nose towards +x), interpolated.
    nose, thruster : (float, float)
        Upper end of the body and the thruster (lower end), l above and below the CM.
    outline : ndarray, shape (4, 2)
        Corners of the drawn body rectangle.
    thrust_tail, thrust_head : (float, float)
        The thrust arrow; its head is at the thruster, its direction is the force's.
    thrust : float
        Thrust magnitude F [N] (eqs 4-6).
    gamma : float
        Gimbal angle [rad].
    """

    time: float
    center: tuple[float, float]
    theta: float
    nose: tuple[float, float]
    thruster: tuple[float, float]
    outline: np.ndarray
    thrust_tail: tuple[float, float]
    thrust_head: tuple[float, float]
    thrust: float
    gamma: float

    @property
    def drawn_angle(self) -> float:
        """The body axis' angle from the vertical as drawn, from thruster to nose [rad]."""
        dx = self.nose[0] - self.thruster[0]
        dy = self.nose[1] - self.thruster[1]
        return math.atan2(dx, dy)

    @property
    def thrust_angle(self) -> float:
        """The drawn thrust force's angle from the vertical [rad] (theta - gamma)."""
        dx = self.thrust_head[0] - self.thrust_tail[0]
        dy = self.thrust_head[1] - self.thrust_tail[1]
        return math.atan2(dx, dy)


def _vehicle_params(response: Any) -> tuple[float, float]:
    """(arm length l [m], hover thrust m g [N]) of the simulated vehicle."""
    params = getattr(response, "params", None) or {}
    arm = float(params.get("arm_length", 1.0))
    weight = float(params.get("mass", 1.0)) * float(params.get("gravity", 1.0))
    if not (math.isfinite(arm) and arm > 0):
        arm = 1.0
    if not (math.isfinite(weight) and weight > 0):
        weight = 1.0
    return arm, weight


def _signals(response: Any) -> dict[str, np.ndarray]:
    t = np.asarray(response.time, dtype=float)
    out = {"t": t}
    for name in _STATE_NAMES:
        out[name] = np.asarray(response.signal(name), dtype=float)
    return out


def _geometry(sig: dict[str, np.ndarray], arm: float, weight: float, t: float) -> VehicleGeometry:
    x, y, theta, thrust, gamma = (float(np.interp(t, sig["t"], sig[n])) for n in _STATE_NAMES)
    body = np.array([math.sin(theta), math.cos(theta)])  # nose direction
    cross = np.array([math.cos(theta), -math.sin(theta)])  # the body's +x axis
    center = np.array([x, y])
    nose, thruster = center + arm * body, center - arm * body
    half = 0.5 * BODY_WIDTH * arm
    outline = np.array([thruster - half * cross, thruster + half * cross, nose + half * cross, nose - half * cross])
    direction = math.cos(gamma) * body - math.sin(gamma) * cross  # the force's direction
    length = arm * min(THRUST_SCALE * max(thrust, 0.0) / weight, THRUST_CAP)
    tail = thruster - length * direction
    return VehicleGeometry(
        time=float(t), center=(x, y), theta=theta, nose=tuple(nose), thruster=tuple(thruster),
        outline=outline, thrust_tail=tuple(tail), thrust_head=tuple(thruster), thrust=thrust, gamma=gamma,
    )


def frame_geometry(response: Any, t: float) -> VehicleGeometry:
    """The vehicle as a frame at time `t` draws it (see the module docstring).

    Parameters
    ----------
    response : PVTOLResponse
        A simulated run (outputs x, y, theta, F, gamma; ``params`` with the vehicle's
        ``arm_length``, ``mass``, ``gravity``, else 1).
    t : float
        Time [s]; the state is the linear interpolation of the samples (held at the ends).

    Returns
    -------
    VehicleGeometry
        Its ``drawn_angle`` equals the interpolated theta.
    """
    arm, weight = _vehicle_params(response)
    return _geometry(_signals(response), arm, weight, float(t))


def frame_times(
    t_start: float, t_end: float, *, fps: float = DEFAULT_FPS, speedup: float | None = None,
    max_frames: int = MAX_FRAMES,
) -> tuple[np.ndarray, float]:
    """The simulated times of the frames, and the speed-up they play at.

    A frame every ``speedup / fps`` s from `t_start`, the last one at `t_end`. Default
    speed-up: the run in `DEFAULT_DURATION` s, at least 1 (real time). With more than
    `max_frames` frames the speed-up is raised so that the run fits in `max_frames`.

    Returns
    -------
    times : ndarray
        At least one frame (two when t_end > t_start).
    speedup : float
        Simulated seconds per second of movie.
    """
    fps = _positive("fps", fps)
    if isinstance(max_frames, bool) or not isinstance(max_frames, (int, np.integer)) or max_frames < 2:
        raise ValueError(f"max_frames must be an integer >= 2, got {max_frames!r}")
    duration = float(t_end) - float(t_start)
    if not math.isfinite(duration) or duration < 0:
        raise ValueError(f"need t_end >= t_start, got {t_start!r}, {t_end!r}")
    if speedup is None:
        speedup = max(1.0, duration / DEFAULT_DURATION)
    speedup = _positive("speedup", speedup)
    if duration == 0:
        return np.array([float(t_start)]), speedup
    step = speedup / fps
    n = int(math.ceil(duration / step - 1e-9)) + 1
    if n > max_frames:
        n = int(max_frames)
        step = duration / (n - 1)
        speedup = step * fps
    times = np.minimum(float(t_start) + np.arange(n) * step, float(t_end))
    times[-1] = float(t_end)
    return times, float(speedup)


def _positive(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise TypeError(f"{name} must be a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value) or value <= 0:
        raise ValueError(f"{name} must be a finite number > 0, got {value:g}")
    return value


# ---------------------------------------------------------------------------------------
# the scene


@dataclass(frozen=True)
class _Track:
    """One vehicle of a scene: its signals, vehicle size, colour and label."""

    sig: dict
    arm: float
    weight: float
    color: str
    label: str
    stopped: str | None  # "diverged at t = ..." when the run ended early


def _arrow_reach(track: _Track) -> float:
    """Longest arrow of `track` in arm lengths (capped), plus its head's half width."""
    peak = float(np.nanmax(np.maximum(track.sig["F"], 0.0))) if track.sig["F"].size else 0.0
    return min(THRUST_SCALE * peak / track.weight, THRUST_CAP) + 0.1


def _bounds(tracks: Sequence[_Track], references: Sequence[tuple[np.ndarray, np.ndarray]]) -> tuple[float, ...]:
    """Axis limits holding every trail and reference, plus the vehicle's size around it.

    A run that stopped early whose trail reaches more than 5 times farther than the others'
    does not set the limits (it leaves the canvas), unless every run stopped early.
    """
    def box(xs, ys):
        return float(np.min(xs)), float(np.max(xs)), float(np.min(ys)), float(np.max(ys))

    good = [t for t in tracks if t.stopped is None] or list(tracks)
    boxes = [box(t.sig["x"], t.sig["y"]) for t in good] + [box(x, y) for x, y in references if len(x)]
    x0, x1 = min(b[0] for b in boxes), max(b[1] for b in boxes)
    y0, y1 = min(b[2] for b in boxes), max(b[3] for b in boxes)
    margin = max(t.arm * (1.0 + _arrow_reach(t)) for t in tracks)
    x0, x1, y0, y1 = x0 - margin, x1 + margin, y0 - margin, y1 + margin
    # the canvas' aspect (4:3 minus the margins): widen the short side, so that nothing is cut
    w, h = x1 - x0, y1 - y0
    aspect = 1.25
    if w / h < aspect:
        pad = (aspect * h - w) / 2
        x0, x1 = x0 - pad, x1 + pad
    else:
        pad = (w / aspect - h) / 2
        y0, y1 = y0 - pad, y1 + pad
    return x0, x1, y0, y1


class _Scene:
    """The figure of an animation and its artists, updated in place frame by frame.

    One vehicle: one axes. Several: one panel each (two columns), with the same limits, so
    that vehicles on the same path do not hide each other; ``self.axes[k]`` is vehicle k's.
    """

    def __init__(self, tracks, *, set_point, reference, title, figsize, dpi, clock_digits, speedup,
                 animated=False):
        from matplotlib.patches import Polygon

        self.tracks = tracks
        self.reference = reference
        self.speedup = speedup
        self.clock_digits = clock_digits
        self.animated = animated
        self.background = None
        panels = len(tracks) > 1
        cols = 2 if panels else 1
        rows = -(-len(tracks) // cols)
        if panels and tuple(figsize) == FIGSIZE:
            figsize = (PANEL_SIZE[0] * cols, PANEL_SIZE[1] * rows + 0.5)
        self.fig = Figure(figsize=figsize, dpi=dpi, layout="constrained")
        grid = self.fig.subplots(rows, cols, squeeze=False, sharex=True, sharey=True)
        for extra in grid.flat[len(tracks):]:
            extra.set_visible(False)
        self.axes = list(grid.flat[: len(tracks)])
        self.ax = self.axes[0]
        refs = [] if reference is None else [(reference[1], reference[2])]
        if set_point is not None:
            refs.append((np.array([0.0]), np.array([set_point])))
        limits = _bounds(tracks, refs)
        handles, texts = self._references(set_point, reference, limits)
        self.trails, self.bodies, self.centers, self.arrows = [], [], [], []
        for k, (track, ax) in enumerate(zip(tracks, self.axes, strict=False)):
            (trail,) = ax.plot([], [], color=track.color, lw=1.0, alpha=0.55, gid=f"trail-{k}")
            body = Polygon(np.zeros((4, 2)), closed=True, facecolor=track.color, edgecolor="k", lw=0.6,
                           zorder=4, gid=f"body-{k}")
            ax.add_patch(body)
            (center,) = ax.plot([], [], "o", color="k", ms=2.5, zorder=5, gid=f"center-{k}")
            self.trails.append(trail)
            self.bodies.append(body)
            self.centers.append(center)
            self.arrows.append(None)
            label = track.label if track.stopped is None else f"{track.label} ({track.stopped})"
            if panels:
                ax.set_title(textwrap.fill(label, 48), fontsize=FONT_SIZE, color=track.color)
            else:
                handles.append(Line2D([], [], color=track.color, lw=6))
                texts.append(label)
        handles.append(Line2D([], [], color=THRUST_COLOR, lw=2))
        texts.append(f"thrust F (length l at F = m g, at most {THRUST_CAP:g} l)")
        if panels:
            self.fig.legend(handles, texts, loc="outside lower center", ncols=len(texts), fontsize=FONT_SIZE,
                            frameon=False)
        else:
            self.ax.legend(handles, texts, loc="upper left", fontsize=FONT_SIZE, framealpha=0.85)
        self.clock = self.ax.text(0.98, 0.02, "", transform=self.ax.transAxes, ha="right", va="bottom",
                                  fontsize=FONT_SIZE, family="monospace",
                                  bbox={"facecolor": "white", "alpha": 0.8, "edgecolor": "0.7"}, zorder=6)
        if title:
            self.fig.suptitle(title, fontsize=FONT_SIZE)
        for artist in self._moving():
            artist.set_animated(animated)

    def _references(self, set_point, reference, limits) -> tuple[list, list[str]]:
        """Limits, labels, grid, set-point and reference path on every axes; legend handles."""
        x0, x1, y0, y1 = limits
        handles, texts = [], []
        self.ref_point = None
        for ax in self.axes:
            ax.set_xlim(x0, x1)
            ax.set_ylim(y0, y1)
            ax.set_aspect("equal", adjustable="box")
            ax.set_xlabel("x [m]")
            ax.set_ylabel("y [m]")
            ax.grid(True, alpha=0.3)
            if len(self.axes) > 1:
                ax.label_outer()  # panels share their limits: the outer labels say it
            if set_point is not None:
                ax.axhline(set_point, color=REFERENCE_COLOR, ls="--", lw=0.9, gid="set-point")
                (mark,) = ax.plot([0.0], [set_point], "+", color=REFERENCE_COLOR, ms=12, mew=1.5, gid="hover-point")
        if set_point is not None:
            handles.append(mark)
            texts.append(f"hover target (0, {set_point:.4g}) m")
        if reference is not None:  # a tracking run: one vehicle, one axes
            (path,) = self.ax.plot(reference[1], reference[2], "--", color=REFERENCE_COLOR, lw=1.0,
                                   gid="reference-path")
            (self.ref_point,) = self.ax.plot([], [], "o", mfc="none", mec=REFERENCE_COLOR, ms=9, mew=1.5,
                                             gid="reference-point")
            handles.append(path)
            texts.append("reference path and point")
        return handles, texts

    def _moving(self) -> list:
        """The artists that change from frame to frame."""
        moving = list(self.trails) + ([self.ref_point] if self.ref_point is not None else [])
        moving += [a for a in self.arrows if a is not None]
        return moving + [*self.bodies, *self.centers, self.clock]  # in drawing order

    def start(self) -> None:
        """Draw the still parts once (axes, grid, references, legend) and keep them as the background.

        The layout is fixed from here on (constrained layout would otherwise be recomputed
        at every frame); `frame` then draws only the moving artists over the background.
        """
        from matplotlib.backends.backend_agg import FigureCanvasAgg

        canvas = FigureCanvasAgg(self.fig)
        canvas.draw()
        self.fig.set_layout_engine("none")
        self.background = canvas.copy_from_bbox(self.fig.bbox)

    def frame(self, t: float) -> np.ndarray:
        """The RGBA pixels of the frame at time `t` (after `start`)."""
        canvas = self.fig.canvas
        self.update(t)
        canvas.restore_region(self.background)
        for artist in self._moving():
            self.ax.draw_artist(artist)
        return np.asarray(canvas.buffer_rgba())

    def update(self, t: float) -> list[VehicleGeometry]:
        """Move every artist to time `t`; the geometries drawn."""
        from matplotlib.patches import FancyArrow

        drawn = []
        for k, track in enumerate(self.tracks):
            end = min(t, float(track.sig["t"][-1]))
            geo = _geometry(track.sig, track.arm, track.weight, end)
            drawn.append(geo)
            upto = track.sig["t"] <= end
            self.trails[k].set_data(np.append(track.sig["x"][upto], geo.center[0]),
                                    np.append(track.sig["y"][upto], geo.center[1]))
            self.bodies[k].set_xy(geo.outline)
            self.bodies[k].set_alpha(0.35 if t > end else 1.0)
            self.centers[k].set_data([geo.center[0]], [geo.center[1]])
            if self.arrows[k] is not None:
                self.arrows[k].remove()
            dx = geo.thrust_head[0] - geo.thrust_tail[0]
            dy = geo.thrust_head[1] - geo.thrust_tail[1]
            width = 0.06 * track.arm
            self.arrows[k] = self.axes[k].add_patch(FancyArrow(
                geo.thrust_tail[0], geo.thrust_tail[1], dx, dy, width=width, head_width=3 * width,
                head_length=min(4 * width, 0.9 * math.hypot(dx, dy)) if math.hypot(dx, dy) > 0 else 0.0,
                length_includes_head=True, color=THRUST_COLOR, zorder=3, gid=f"thrust-{k}",
                animated=self.animated,
            ))
        if self.ref_point is not None:
            rt, rx, ry = self.reference
            self.ref_point.set_data([float(np.interp(t, rt, rx))], [float(np.interp(t, rt, ry))])
        self.clock.set_text(clock_text(t, self.clock_digits, self.speedup))
        return drawn


def clock_text(t: float, digits: int, speedup: float) -> str:
    """The clock of a frame: ``t = 12.50 s, playback x2.51 real time`` (simulated seconds per
    second of movie)."""
    return f"t = {t:.{digits}f} s, playback x{speedup:.3g} real time"


def _clock_digits(times: np.ndarray) -> int:
    """Decimals of the clock so that consecutive frames show different times."""
    if times.size < 2:
        return 1
    step = float(np.min(np.diff(times)))
    if step <= 0:
        return 3
    return int(min(3, max(1, math.ceil(-math.log10(step) - 1e-9))))


def _tracks(responses: Sequence[Any], labels: Sequence[str] | None) -> list[_Track]:
    tracks = []
    for index, response in enumerate(responses):
        if len(np.asarray(response.time)) < 1:
            raise ValueError("a response has no samples to animate")
        arm, weight = _vehicle_params(response)
        name = controller_name(response)
        label = controller_label(response) if labels is None else str(labels[index])
        status = getattr(response, "status", "ok")
        stopped = None if status in (None, "ok") else f"{status} at t = {float(response.t_end):.4g} s"
        tracks.append(_Track(_signals(response), arm, weight, controller_color(name, index), label, stopped))
    return tracks


def _set_point(responses: Sequence[Any]) -> float | None:
    from pvtol_design.analysis.metrics import response_set_point

    values = {response_set_point(r) for r in responses}
    values.discard(None)
    return float(values.pop()) if len(values) == 1 else None


# ---------------------------------------------------------------------------------------
# writing


def _ffmpeg_path() -> str | None:
    """An ffmpeg executable: matplotlib's (rcParams, on the PATH) or imageio-ffmpeg's."""
    import shutil

    import matplotlib

    configured = matplotlib.rcParams.get("animation.ffmpeg_path", "ffmpeg")
    found = shutil.which(configured)
    if found:
        return found
    try:
        import imageio_ffmpeg  # optional: pip install 'pvtol_design[animation]'
    except ImportError:
        return None
    try:
        exe = imageio_ffmpeg.get_ffmpeg_exe()
    except RuntimeError:
        return None
    return exe if exe and os.path.exists(exe) else None


def available_formats() -> tuple[str, ...]:
    """The animation formats this installation can write: ``("gif",)`` or ``("gif", "mp4")``."""
    return ("gif", "mp4") if _ffmpeg_path() else ("gif",)


def _format_of(path: Path) -> str:
    fmt = _SUFFIXES.get(path.suffix.lower())
    if fmt is None:
        raise ValueError(
            f"cannot write an animation as {path.suffix or 'a file without extension'!r}: use .gif or .mp4"
        )
    if fmt == "mp4" and "mp4" not in available_formats():
        raise ValueError(
            "writing .mp4 needs an ffmpeg executable (on the PATH, or pip install imageio-ffmpeg); "
            "use .gif instead"
        )
    return fmt


def check_animation_path(path: str | os.PathLike) -> Path:
    """`path` as a Path if an animation can be written there (format, directory); else ValueError."""
    path = Path(path)
    _format_of(path)
    if not path.parent.is_dir():
        raise ValueError(f"directory {str(path.parent)!r} does not exist")
    if path.is_dir():
        raise ValueError(f"{str(path)!r} is a directory")
    return path


class _GIFWriter(PillowWriter):
    """matplotlib's PillowWriter fed with ready frames, kept as 256-colour images.

    `add_frame` takes the RGBA pixels of a frame (drawn by blitting, `_Scene.frame`)
    instead of re-drawing the whole figure as `grab_frame` does; PillowWriter holds every
    frame until it writes the GIF, and GIF frames have 256 colours anyway, so each is
    reduced when it arrives (a third of the memory).
    """

    def add_frame(self, rgba: np.ndarray) -> None:
        image = Image.fromarray(np.ascontiguousarray(rgba[..., :3]))
        self._frames.append(image.quantize(colors=256, method=Image.Quantize.MEDIANCUT))


class _MP4Writer(FFMpegWriter):
    """matplotlib's FFMpegWriter (H.264) fed with ready RGBA frames (see `_GIFWriter`)."""

    def add_frame(self, rgba: np.ndarray) -> None:
        self._proc.stdin.write(np.ascontiguousarray(rgba).tobytes())


def _writer(fmt: str, fps: float):
    if fmt == "gif":
        return _GIFWriter(fps=fps)
    # H.264 in yuv420p needs even dimensions: pad by one pixel where needed
    return _MP4Writer(fps=fps, codec="libx264",
                      extra_args=["-pix_fmt", "yuv420p", "-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2"])


@dataclass(frozen=True)
class AnimationResult:
    """What `animate_response` / `animate_many` wrote.

    Attributes
    ----------
    path : pathlib.Path
    format : str
        ``"gif"`` or ``"mp4"``.
    n_frames : int
    fps : float
        Frames per second of movie.
    speedup : float
        Simulated seconds per second of movie (raised from the requested one when the
        frame cap applied).
    times : ndarray
        Simulated time of each frame [s].
    size_bytes : int
        Size of the file written.
    """

    path: Path
    format: str
    n_frames: int
    fps: float
    speedup: float
    times: np.ndarray
    size_bytes: int


def _write(scene_args: dict, times: np.ndarray, path: Path, fmt: str, fps: float) -> int:
    """Render every frame into a temporary file next to `path`, then rename it over `path`."""
    import matplotlib

    scene = _Scene(**scene_args, animated=True)
    with atomic_path(path, suffix=path.suffix) as tmp:
        ffmpeg = _ffmpeg_path() if fmt == "mp4" else None
        context = matplotlib.rc_context({"animation.ffmpeg_path": ffmpeg}) if ffmpeg else contextlib.nullcontext()
        with context:
            writer = _writer(fmt, fps)
            with writer.saving(scene.fig, str(tmp), dpi=scene.fig.dpi):
                scene.start()
                for t in times:
                    writer.add_frame(scene.frame(float(t)))
    return path.stat().st_size


def _animate(responses, labels, path, *, fps, speedup, max_frames, reference, title, figsize, dpi):
    path = check_animation_path(path)
    fmt = _format_of(path)
    if not responses:
        raise ValueError("nothing to animate: no responses")
    if labels is not None and len(labels) != len(responses):
        raise ValueError(f"got {len(labels)} labels for {len(responses)} responses")
    tracks = _tracks(responses, labels)
    t_start = min(float(t.sig["t"][0]) for t in tracks)
    t_end = max(float(t.sig["t"][-1]) for t in tracks)
    if reference is not None:
        reference = tuple(np.asarray(v, dtype=float).reshape(-1) for v in reference)
        if len(reference) != 3 or not (reference[0].size == reference[1].size == reference[2].size > 0):
            raise ValueError("reference must be three arrays (t, x, y) of the same length")
    times, used = frame_times(t_start, t_end, fps=fps, speedup=speedup, max_frames=max_frames)
    fps = _positive("fps", fps)
    scene_args = {
        "tracks": tracks, "set_point": None if reference is not None else _set_point(responses),
        "reference": reference, "title": title, "figsize": figsize, "dpi": dpi,
        "clock_digits": _clock_digits(times), "speedup": used,
    }
    size = _write(scene_args, times, path, fmt, fps)
    return AnimationResult(path=path, format=fmt, n_frames=int(times.size), fps=fps, speedup=used,
                           times=times, size_bytes=size)


def _default_title(response: Any) -> str:
    scenario = getattr(response, "scenario", None)
    name = getattr(scenario, "name", None)
    actuator = getattr(response, "actuator", None)
    parts = [controller_label(response)]
    if name:
        parts.append(f"scenario {name}")
    if actuator is not None and hasattr(actuator, "describe"):
        parts.append(f"actuator {actuator.describe()}")
    return ", ".join(parts)


def animate_response(
    response: Any,
    path: str | os.PathLike,
    *,
    fps: float = DEFAULT_FPS,
    speedup: float | None = None,
    max_frames: int = MAX_FRAMES,
    reference: tuple[Any, Any, Any] | None = None,
    label: str | None = None,
    title: str | None = None,
    figsize: tuple[float, float] = FIGSIZE,
    dpi: float = DPI,
) -> AnimationResult:
    """Write an animation of one run: the vehicle to scale, thrust vector, trail, reference, clock.

    Parameters
    ----------
    response : PVTOLResponse
        A run of `simulate.simulate` (or any response with outputs x, y, theta, F, gamma).
    path : str or os.PathLike
        ``.gif`` or ``.mp4`` (see `available_formats`); written atomically.
    fps : float, optional
        Frames per second of movie (default 20).
    speedup : float, optional
        Simulated seconds per second of movie. Default: the run in about 15 s, at least
        real time.
    max_frames : int, optional
        Cap on the frames (default `MAX_FRAMES`, 240); more are subsampled by raising the
        speed-up.
    reference : (t, x, y), optional
        A reference path to draw (dashed) with its moving point, instead of the set-point.
    label : str, optional
        Legend text of the vehicle (default `plotting.controller_label`).
    title : str, optional
        Figure title (default: the controller, scenario and actuator).
    figsize, dpi : optional
        Frame size (default 6.4 x 4.8 in at 75 dpi: 480 x 360 pixels).

    Returns
    -------
    AnimationResult

    Raises
    ------
    ValueError
        Another extension, .mp4 without ffmpeg, a missing directory, bad fps, speedup or
        max_frames.

    Examples
    --------
    >>> from pvtol_design import animate_response, simulate
    >>> result = animate_response(simulate(algorithm=1, t_final=2, accelerator="numpy"), "alg1.gif", max_frames=5)
    >>> result.format, result.n_frames, result.path.name
    ('gif', 5, 'alg1.gif')
    """
    return _animate(
        [response], None if label is None else [label], path, fps=fps, speedup=speedup,
        max_frames=max_frames, reference=reference, title=_default_title(response) if title is None else title,
        figsize=figsize, dpi=dpi,
    )


def animate_many(
    responses: Sequence[Any] | dict,
    labels: Sequence[str] | None,
    path: str | os.PathLike,
    *,
    fps: float = DEFAULT_FPS,
    speedup: float | None = None,
    max_frames: int = MAX_FRAMES,
    title: str | None = None,
    figsize: tuple[float, float] = FIGSIZE,
    dpi: float = DPI,
) -> AnimationResult:
    """Write an animation of several runs on one canvas (e.g. every controller of `compare`).

    Parameters
    ----------
    responses : sequence of PVTOLResponse, or dict label -> PVTOLResponse
        The runs (a `CompareResult.responses` dict works as it is).
    labels : sequence of str or None
        Legend text per run (default `plotting.controller_label`: the controller and its
        parameters, as in the figures).
    path, fps, speedup, max_frames, title, figsize, dpi
        As `animate_response`. The movie lasts until the longest run ends; a run that
        stopped early stays where it stopped, faded, and the legend says when it stopped.
        Each vehicle has its controller's colour (`plotting.controller_color`).

    Returns
    -------
    AnimationResult

    Examples
    --------
    >>> from pvtol_design import animate_many, simulate
    >>> runs = [simulate(algorithm=k, t_final=2, accelerator="numpy") for k in (1, 3)]
    >>> result = animate_many(runs, ["Algorithm 1", "Algorithm 3"], "both.gif", max_frames=4)
    >>> result.format, result.n_frames
    ('gif', 4)
    """
    if isinstance(responses, dict):
        responses = list(responses.values())
    responses = list(responses)
    if title is None:
        title = f"{len(responses)} runs from the same initial state" if len(responses) > 1 else None
    return _animate(responses, labels, path, fps=fps, speedup=speedup, max_frames=max_frames,
                    reference=None, title=title, figsize=figsize, dpi=dpi)


def animate_tracking(
    result: Any,
    path: str | os.PathLike,
    *,
    fps: float = DEFAULT_FPS,
    speedup: float | None = None,
    max_frames: int = MAX_FRAMES,
    title: str | None = None,
    figsize: tuple[float, float] = FIGSIZE,
    dpi: float = DPI,
) -> AnimationResult:
    """Write an animation of a tracking run: the vehicle, the planned path and the moving reference.

    Parameters
    ----------
    result : controllers.tracking.TrackingResult
        Of `tracking.track`: its ``response`` and ``reference_states`` (the planned x, y).
    path, fps, speedup, max_frames, title, figsize, dpi
        As `animate_response`.

    Returns
    -------
    AnimationResult
    """
    response = result.response
    t = np.asarray(response.time, dtype=float)
    ref = np.asarray(result.reference_states, dtype=float)
    traj = result.trajectory
    if title is None:
        title = (f"tracking ({traj.start[0]:g}, {traj.start[1]:g}) -> ({traj.end[0]:g}, {traj.end[1]:g}) m "
                 f"in {traj.duration:g} s, max error {result.metrics.max_position_error:.3g} m")
    return _animate([response], ["tracking controller"], path, fps=fps, speedup=speedup, max_frames=max_frames,
                    reference=(t, ref[0], ref[2]), title=title, figsize=figsize, dpi=dpi)


def render_frame(
    responses: Any,
    t: float,
    *,
    labels: Sequence[str] | None = None,
    reference: tuple[Any, Any, Any] | None = None,
    figsize: tuple[float, float] = FIGSIZE,
    dpi: float = DPI,
    speedup: float = 1.0,
) -> tuple[Figure, list[VehicleGeometry]]:
    """One frame as a Figure (the same drawing as the animations) and the vehicles it draws.

    Parameters
    ----------
    responses : PVTOLResponse or a sequence of them
    t : float
        Simulated time [s].
    labels, reference, figsize, dpi
        As `animate_many` and `animate_response` (several runs: one panel each).
    speedup : float, optional
        The playback speed the clock states (default 1: real time).

    Returns
    -------
    (matplotlib.figure.Figure, list of VehicleGeometry)
        The body of vehicle k is the Polygon with gid ``body-k``, its thrust arrow
        ``thrust-k``, its trail the line ``trail-k``, all in ``fig.axes[k]`` for several runs
        (``fig.axes[0]`` for one).
    """
    responses = [responses] if hasattr(responses, "time") else list(responses)
    tracks = _tracks(responses, labels)
    if reference is not None:
        reference = tuple(np.asarray(v, dtype=float).reshape(-1) for v in reference)
    scene = _Scene(tracks, set_point=None if reference is not None else _set_point(responses),
                   reference=reference, title=None, figsize=figsize, dpi=dpi, clock_digits=2,
                   speedup=_positive("speedup", speedup))
    drawn = scene.update(float(t))
    return scene.fig, drawn
