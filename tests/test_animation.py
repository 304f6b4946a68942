"""Animations of runs (issue 13, item 2): frame count and cap, frames that differ, the drawn
vehicle's angle and thrust direction against the state, GIF and MP4, atomic writes, the
--animate options."""

from __future__ import annotations

import argparse
import math
import os

import numpy as np
import pytest
from PIL import Image, ImageSequence

from pvtol_design.outputs import animation
from pvtol_design.outputs.animation import (
    MAX_FRAMES,
    animate_many,
    animate_response,
    animate_tracking,
    available_formats,
    frame_geometry,
    frame_times,
    render_frame,
)
from pvtol_design.outputs.plotting import CONTROLLER_COLORS
from pvtol_design.simulation.simulate import simulate

SIM = {"accelerator": "numpy"}  # no numba compile in the tests


@pytest.fixture(scope="module")
def alg1():
    """Algorithm 1 on its paper scenario (sec 2.1.1), the first 6 s."""
    return simulate(algorithm=1, t_final=6.0, **SIM)


@pytest.fixture(scope="module")
def tilted():
    """Algorithm 1 from hover at y_d = 1 tilted by theta(0) = 0.8 rad (46 deg): large drawn angles."""
    return simulate(algorithm=1, x0=(0.0, 0.0, 1.0, 0.0, 0.8, 0.0), t_final=4.0, **SIM)


def gif_frames(path) -> list[np.ndarray]:
    with Image.open(path) as image:
        return [np.asarray(frame.convert("RGB")) for frame in ImageSequence.Iterator(image)]


# --------------------------------------------------------------------------- frame times


def test_frame_times_step_by_speedup_over_fps_and_end_at_the_last_sample():
    times, speedup = frame_times(0.0, 10.0, fps=20, speedup=2.0)
    assert speedup == 2.0
    assert times.size == 101  # every 0.1 s of simulated time, both ends
    np.testing.assert_allclose(np.diff(times), 0.1)
    assert times[0] == 0.0 and times[-1] == 10.0


def test_default_speedup_plays_the_run_in_about_15_s_and_never_slower_than_real_time():
    _, speedup = frame_times(0.0, 1500.0, fps=20, max_frames=10_000)
    assert speedup == pytest.approx(100.0)
    _, speedup = frame_times(0.0, 3.0, fps=20)
    assert speedup == 1.0


def test_frame_cap_subsamples_by_raising_the_speedup():
    times, speedup = frame_times(0.0, 1000.0, fps=20, speedup=1.0, max_frames=50)
    assert times.size == 50
    assert speedup == pytest.approx(1000.0 * 20 / 49)
    assert times[-1] == 1000.0
    times, _ = frame_times(0.0, 1000.0, fps=20, speedup=1.0)
    assert times.size == MAX_FRAMES


@pytest.mark.parametrize(
    "kwargs, error",
    [({"fps": 0}, ValueError), ({"speedup": -1.0}, ValueError), ({"max_frames": 1}, ValueError),
     ({"fps": "fast"}, TypeError), ({"speedup": math.nan}, ValueError)],
)
def test_frame_times_reject_bad_options(kwargs, error):
    with pytest.raises(error):
        frame_times(0.0, 1.0, **kwargs)


# --------------------------------------------------------------------------- geometry


def test_drawn_angle_and_thrust_direction_match_the_state_at_the_frame_time(tilted):
    """theta from the vertical, nose to +x (README conventions); the force F (cos gamma b - sin gamma a)."""
    arm = tilted.params["arm_length"]
    for t in (0.0, 0.37, 1.234, 3.9):
        geo = frame_geometry(tilted, t)
        theta = np.interp(t, tilted.t, tilted.signal("theta"))
        gamma = np.interp(t, tilted.t, tilted.signal("gamma"))
        thrust = np.interp(t, tilted.t, tilted.signal("F"))
        assert geo.drawn_angle == pytest.approx(theta, abs=1e-12)
        assert geo.thrust_angle == pytest.approx(theta - gamma, abs=1e-9)
        # the thruster a distance l below the centre of mass, the arrow ending there, l long at m g
        assert math.dist(geo.center, geo.thruster) == pytest.approx(arm)
        assert geo.thrust_head == pytest.approx(geo.thruster)
        weight = tilted.params["mass"] * tilted.params["gravity"]
        # l F / (m g), drawn at most 2.5 l long (this run's F reaches 6.5 m g: both cases occur)
        assert math.dist(geo.thrust_tail, geo.thrust_head) == pytest.approx(arm * min(thrust / weight, 2.5))
    assert max(tilted.signal("F")) / weight > 2.5 > np.interp(3.9, tilted.t, tilted.signal("F")) / weight


def test_rendered_frame_draws_the_body_polygon_at_theta(tilted):
    t = 0.5
    fig, (geo,) = render_frame(tilted, t)
    ax = fig.axes[0]
    assert ax.get_aspect() == 1.0  # equal scales: the angle on screen is the angle in the plane
    body = next(p for p in ax.patches if p.get_gid() == "body-0")
    corners = body.get_xy()[:4]
    bottom = (corners[0] + corners[1]) / 2
    top = (corners[2] + corners[3]) / 2
    drawn = math.atan2(top[0] - bottom[0], top[1] - bottom[1])
    assert drawn == pytest.approx(np.interp(t, tilted.t, tilted.signal("theta")), abs=1e-12)
    trail = next(line for line in ax.get_lines() if line.get_gid() == "trail-0")
    assert trail.get_xdata()[-1] == pytest.approx(geo.center[0])


def _body_angle_from_pixels(frame: np.ndarray, color: str) -> float:
    """Orientation of the largest blob of the body colour (principal axis), from the vertical."""
    from scipy import ndimage

    rgb = np.array([int(color[i:i + 2], 16) for i in (1, 3, 5)])
    mask = np.max(np.abs(frame.astype(int) - rgb), axis=2) <= 24
    labels, count = ndimage.label(mask)
    assert count > 0, "no pixel of the body colour in the frame"
    sizes = ndimage.sum(mask, labels, range(1, count + 1))
    rows, cols = np.nonzero(labels == 1 + int(np.argmax(sizes)))
    coords = np.column_stack([cols, rows]).astype(float)
    coords -= coords.mean(axis=0)
    values, vectors = np.linalg.eigh(coords.T @ coords)
    u_col, u_row = vectors[:, -1]
    angle = math.atan2(u_col, -u_row)  # image rows grow downwards
    return (angle + math.pi / 2) % math.pi - math.pi / 2


def test_gif_frames_show_the_vehicle_at_the_state_angle(tilted, tmp_path):
    """The pixels of a GIF frame: the body's principal axis is at theta(t) of that frame."""
    result = animate_response(tilted, tmp_path / "tilted.gif", fps=10, speedup=1.0, max_frames=50)
    frames = gif_frames(result.path)
    assert len(frames) == result.n_frames == 41
    color = CONTROLLER_COLORS["Algorithm 1"]
    for k in (0, 5, 12):
        theta = float(np.interp(result.times[k], tilted.t, tilted.signal("theta")))
        assert abs(theta) > 0.15  # a clearly tilted frame
        measured = _body_angle_from_pixels(frames[k], color)
        assert measured == pytest.approx(theta, abs=math.radians(3)), f"frame {k} at t = {result.times[k]:g} s"


# --------------------------------------------------------------------------- files


def test_gif_has_the_reported_frame_count_and_every_frame_differs(alg1, tmp_path):
    result = animate_response(alg1, tmp_path / "run.gif", fps=10, speedup=1.0, max_frames=25)
    assert result.format == "gif"
    assert result.n_frames == 25 and result.times.size == 25
    assert result.speedup == pytest.approx(6.0 * 10 / 24)  # capped: the whole 6 s in 25 frames
    frames = gif_frames(result.path)
    assert len(frames) == 25
    assert frames[0].shape == (360, 480, 3)
    for k in range(1, len(frames)):
        assert np.any(frames[k] != frames[k - 1]), f"frames {k - 1} and {k} are identical"
    assert result.size_bytes == os.path.getsize(result.path)
    assert os.listdir(tmp_path) == ["run.gif"]  # no temporary file left


def test_gif_frame_rate_is_the_requested_one(alg1, tmp_path):
    result = animate_response(alg1, tmp_path / "run.gif", fps=10, max_frames=5)
    with Image.open(result.path) as image:
        assert image.info["duration"] == 100  # ms per frame at 10 frames/s
        assert image.info.get("loop") == 0


@pytest.mark.skipif("mp4" not in available_formats(), reason="no ffmpeg executable (pip install imageio-ffmpeg)")
def test_mp4_when_an_ffmpeg_writer_is_available(alg1, tmp_path):
    result = animate_response(alg1, tmp_path / "run.mp4", fps=10, max_frames=15)
    data = result.path.read_bytes()
    assert data[4:8] == b"ftyp"  # an ISO media file
    try:
        import imageio_ffmpeg
    except ImportError:
        return
    frames, _ = imageio_ffmpeg.count_frames_and_secs(str(result.path))
    assert frames == result.n_frames == 15


def test_mp4_without_ffmpeg_is_refused_before_any_work(alg1, tmp_path, monkeypatch):
    monkeypatch.setattr(animation, "_ffmpeg_path", lambda: None)
    assert available_formats() == ("gif",)
    with pytest.raises(ValueError, match="ffmpeg"):
        animate_response(alg1, tmp_path / "run.mp4")
    assert os.listdir(tmp_path) == []


@pytest.mark.parametrize("name, message", [("run.avi", "use .gif or .mp4"), ("missing/run.gif", "does not exist")])
def test_bad_paths_are_refused(alg1, tmp_path, name, message):
    with pytest.raises(ValueError, match=message):
        animate_response(alg1, tmp_path / name)


def test_a_failed_write_leaves_no_file_and_keeps_the_old_one(alg1, tmp_path, monkeypatch):
    path = tmp_path / "run.gif"
    animate_response(alg1, path, max_frames=3)
    before = path.read_bytes()
    calls = {"n": 0}
    original = animation._Scene.frame

    def failing(self, t):
        calls["n"] += 1
        if calls["n"] == 3:
            raise RuntimeError("disk full")
        return original(self, t)

    monkeypatch.setattr(animation._Scene, "frame", failing)
    with pytest.raises(RuntimeError, match="disk full"):
        animate_response(alg1, path, max_frames=10)
    assert path.read_bytes() == before
    assert os.listdir(tmp_path) == ["run.gif"]


# --------------------------------------------------------------------------- several vehicles, tracking


def test_several_vehicles_side_by_side_in_their_controllers_colours(alg1, tmp_path):
    """Two vehicles on the same path hid each other on one canvas: one panel each, the same
    limits, the body and title in the controller's colour, the legend below the panels."""
    from matplotlib.colors import to_hex

    lqr = simulate(algorithm="lqr", t_final=6.0, **SIM)
    runs = {"Algorithm 1": alg1, "LQR": lqr}
    result = animate_many(runs, None, tmp_path / "both.gif", fps=10, max_frames=12)
    assert result.n_frames == len(gif_frames(result.path)) == 12
    fig, drawn = render_frame(list(runs.values()), 2.0)
    assert len(drawn) == 2 and len([ax for ax in fig.axes if ax.get_visible()]) == 2
    for k, (name, run) in enumerate(runs.items()):
        ax = fig.axes[k]
        bodies = [p for p in ax.patches if str(p.get_gid()).startswith("body-")]
        assert [p.get_gid() for p in bodies] == [f"body-{k}"]  # alone in its panel, with its arrow
        assert [p.get_gid() for p in ax.patches if str(p.get_gid()).startswith("thrust-")] == [f"thrust-{k}"]
        assert to_hex(bodies[0].get_facecolor()) == CONTROLLER_COLORS[name]
        assert ax.get_title().startswith(name) and to_hex(ax.title.get_color()) == CONTROLLER_COLORS[name]
        assert drawn[k].drawn_angle == pytest.approx(np.interp(2.0, run.t, run.signal("theta")))
        assert ax.get_xlim() == fig.axes[0].get_xlim() and ax.get_ylim() == fig.axes[0].get_ylim()
    assert CONTROLLER_COLORS["Algorithm 1"] != CONTROLLER_COLORS["LQR"]
    assert [t.get_text() for t in fig.legends[0].get_texts()] == [
        "hover target (0, 1) m", "thrust F (length l at F = m g, at most 2.5 l)"]


def test_three_runs_leave_the_fourth_panel_empty(alg1):
    lqr = simulate(algorithm="lqr", t_final=6.0, **SIM)
    fig, drawn = render_frame([alg1, lqr, alg1], 1.0, labels=["a", "b", "c"])
    assert [ax.get_visible() for ax in fig.axes] == [True, True, True, False]
    assert [ax.get_title() for ax in fig.axes[:3]] == ["a", "b", "c"]


def test_a_run_that_stopped_early_stays_where_it_stopped(tmp_path):
    far = simulate(algorithm=1, x0=(10.0, 0, 1, 0, 0, 0), t_final=8.0, **SIM)  # diverges (sec 3)
    near = simulate(algorithm=1, t_final=8.0, **SIM)
    assert far.status == "diverged"
    _, (geo_far, _) = render_frame([far, near], 7.5)
    assert geo_far.time == pytest.approx(float(far.t[-1]))
    result = animate_many([far, near], ["far", "near"], tmp_path / "two.gif", max_frames=6)
    assert result.times[-1] == pytest.approx(8.0)


def test_tracking_animation_draws_the_planned_path_and_the_moving_reference(tmp_path):
    from pvtol_design.controllers.tracking import track
    from pvtol_design.model.flat import plan_point_to_point

    result = track(plan_point_to_point((0.0, 1.0), (2.0, 1.5), 4.0), hold=1.0, accelerator="numpy")
    movie = animate_tracking(result, tmp_path / "track.gif", max_frames=10)
    assert movie.n_frames == len(gif_frames(movie.path)) == 10
    t = result.time
    reference = (t, result.reference_states[0], result.reference_states[2])
    fig, _ = render_frame(result.response, 2.0, reference=reference)
    ax = fig.axes[0]
    path = next(line for line in ax.get_lines() if line.get_gid() == "reference-path")
    np.testing.assert_array_equal(path.get_xdata(), result.reference_states[0])
    point = next(line for line in ax.get_lines() if line.get_gid() == "reference-point")
    assert point.get_xdata()[0] == pytest.approx(np.interp(2.0, t, result.reference_states[0]))


# --------------------------------------------------------------------------- --animate options


def _parser():
    from pvtol_design.cli import app as cli
    from pvtol_design.cli.animate_options import add_animation_options

    parser = cli._Parser(prog="test")
    add_animation_options(parser)
    return parser


def test_animate_options_write_the_file(alg1, tmp_path):
    from pvtol_design.cli.animate_options import check_animation_args, write_animation

    path = tmp_path / "cli.gif"
    args = _parser().parse_args(["--animate", str(path), "--fps", "5", "--max-frames", "4"])
    check_animation_args(args)
    assert write_animation(args, alg1) == str(path)
    assert len(gif_frames(path)) == 4
    nothing = _parser().parse_args([])
    check_animation_args(nothing)
    assert write_animation(nothing, alg1) is None


@pytest.mark.parametrize(
    "argv, message",
    [(["--fps", "5"], "--fps needs --animate"), (["--animate", "x.avi"], "unsupported file type"),
     (["--animate", "run.gif", "--fps", "0"], "--fps must be"),
     (["--animate", "run.gif", "--max-frames", "1"], "--max-frames must lie in 2..2400, got 1"),
     (["--animate", "run.gif", "--max-frames", "2401"], "--max-frames must lie in 2..2400, got 2401"),
     (["--animate", "run.gif", "--max-frames", "100000000"], "--max-frames must lie in 2..2400"),
     (["--animate", "missing/run.gif"], "does not exist")],
)
def test_animate_options_are_checked_before_any_work(argv, message, tmp_path, monkeypatch):
    from pvtol_design.cli import app as cli
    from pvtol_design.cli.animate_options import check_animation_args

    monkeypatch.chdir(tmp_path)
    args = _parser().parse_args(argv)
    with pytest.raises(cli.CLIError, match=message):
        check_animation_args(args)


def test_animate_options_refuse_the_path_of_another_output(tmp_path):
    from pvtol_design.cli import app as cli
    from pvtol_design.cli.animate_options import check_animation_args

    path = str(tmp_path / "run.gif")
    args = _parser().parse_args(["--animate", path])
    args.csv, args.plot = path, None
    with pytest.raises(cli.CLIError, match="--animate and --csv name the same file"):
        check_animation_args(args)


def test_animate_options_refuse_mp4_without_ffmpeg(tmp_path, monkeypatch):
    from pvtol_design.cli import app as cli
    from pvtol_design.cli.animate_options import check_animation_args

    monkeypatch.setattr(animation, "_ffmpeg_path", lambda: None)
    args = _parser().parse_args(["--animate", str(tmp_path / "run.mp4")])
    with pytest.raises(cli.CLIError, match="ffmpeg"):
        check_animation_args(args)


def test_gif_writer_is_matplotlibs_pillow_writer():
    from matplotlib.animation import FFMpegWriter, PillowWriter

    assert issubclass(animation._GIFWriter, PillowWriter)
    assert issubclass(animation._MP4Writer, FFMpegWriter)
    assert isinstance(animation._writer("gif", 10), PillowWriter)


def test_argparse_namespace_without_animation_options_is_fine(alg1):
    from pvtol_design.cli.animate_options import check_animation_args, write_animation

    args = argparse.Namespace()
    check_animation_args(args)
    assert write_animation(args, alg1) is None


# ------------------------------------------- legibility (issue 17): fonts, arrow, playback speed

#: Smallest legible text in a 480 x 360 frame at 75 dpi [pt] (9.4 pixels).
MIN_FONT_PT = 9.0


def _texts(fig):
    out = [fig.get_suptitle()] if fig.get_suptitle() else []
    for ax in fig.axes:
        legend = ax.get_legend()
        out += list(legend.get_texts()) if legend else []
        out += [t for t in ax.texts]
        out += [ax.title] if ax.get_title() else []
    for legend in fig.legends:
        out += list(legend.get_texts())
    return [t for t in out if not isinstance(t, str)]


@pytest.mark.parametrize("many", [False, True])
def test_legend_clock_and_titles_are_at_least_9_pt(alg1, many):
    fig, _ = render_frame([alg1, alg1] if many else alg1, 1.0)
    texts = _texts(fig)
    assert len(texts) >= (5 if many else 4)  # legend entries, clock (and panel titles)
    for text in texts:
        assert text.get_fontsize() >= MIN_FONT_PT, (text.get_text(), text.get_fontsize())


def test_the_clock_says_the_playback_speed_in_words(alg1):
    fig, _ = render_frame(alg1, 1.25, speedup=2.51)
    (clock,) = fig.axes[0].texts
    assert clock.get_text() == "t = 1.25 s, playback x2.51 real time"


@pytest.fixture(scope="module")
def full_thrust_climbs():
    """Algorithm 3 from its paper start to y_d = 20 at full thrust: F pinned at 2 m g and at
    5 m g (the drawn arrow capped at 2.5 l) for the first seconds; and LQR on a 0.5 kg vehicle,
    at 2 m g from its lowest point at t = 0."""
    from pvtol_design.model.actuator import ActuatorSpec
    from pvtol_design.model.params import PVTOLParams

    runs = [simulate(algorithm=3, y_d=20.0, t_final=60.0, actuator=ActuatorSpec(thrust_max=cap), **SIM)
            for cap in (2.0, 5.0)]
    light = PVTOLParams(mass=0.5)  # m g = 0.5 N: the arrow's length is F / (m g), not F in newtons
    runs.append(simulate(algorithm="lqr", x0=(0.0,) * 6, y_d=20.0, t_final=30.0,
                         params=light, actuator=ActuatorSpec(thrust_max=2.0 * light.weight), **SIM))
    return runs


def test_the_thrust_arrow_stays_inside_the_axes_on_every_frame(full_thrust_climbs):
    for run in full_thrust_climbs:
        assert np.max(run.signal("F")) == pytest.approx(run.actuator.thrust_max)  # full thrust reached
        times, _ = frame_times(float(run.t[0]), float(run.t[-1]), max_frames=40)
        extra = [float(run.t[int(np.argmax(run.signal("F")))])]  # the frame of the peak thrust
        for t in [*times, *extra]:
            fig, (geo,) = render_frame(run, t)
            ax = fig.axes[0]
            (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
            arrow = next(p for p in ax.patches if p.get_gid() == "thrust-0")
            xy = arrow.get_xy()
            assert np.all((xy[:, 0] >= x0) & (xy[:, 0] <= x1) & (xy[:, 1] >= y0) & (xy[:, 1] <= y1)), t
            length = math.dist(geo.thrust_tail, geo.thrust_head)
            assert length <= 2.5 * run.params["arm_length"] + 1e-12
