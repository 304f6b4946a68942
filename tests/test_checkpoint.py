"""Sweeps that lose nothing: checkpoint and resume, worker faults (issue 10 items 3, 4)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from pvtol_design.analysis.sweeps import ProcessPool, basin, montecarlo

BASIN_ARGS = dict(grid=(30, 10), t_final=10.0, chunk_size=20, accelerator="numpy")


def test_a_resumed_basin_is_identical_to_an_uninterrupted_one(tmp_path):
    whole = basin(1, **BASIN_ARGS)
    path = tmp_path / "basin.ckpt"
    basin(1, **BASIN_ARGS, checkpoint=path)
    lines = path.read_text().splitlines(keepends=True)
    for kept in (1, 4, len(lines) - 1):  # header only, some chunks, all but one
        path.write_text("".join(lines[:kept]) + lines[kept][: len(lines[kept]) // 2])  # a torn last line
        resumed = basin(1, **BASIN_ARGS, checkpoint=path)
        np.testing.assert_array_equal(resumed.outcome, whole.outcome)
        np.testing.assert_array_equal(resumed.t_end, whole.t_end)
        np.testing.assert_array_equal(resumed.final_state, whole.final_state)
        assert len(path.read_text().splitlines()) == len(lines)  # every chunk recorded once


def test_a_resumed_montecarlo_has_the_same_metrics(tmp_path):
    kwargs = dict(n=12, t_final=30.0, seed=1, chunk_size=4, accelerator="numpy")
    whole = montecarlo(1, **kwargs)
    path = tmp_path / "mc.ckpt"
    montecarlo(1, **kwargs, checkpoint=path)
    lines = path.read_text().splitlines(keepends=True)
    path.write_text("".join(lines[:2]))
    resumed = montecarlo(1, **kwargs, checkpoint=path)
    for name in whole.metrics:
        np.testing.assert_array_equal(resumed.metrics[name], whole.metrics[name])
    np.testing.assert_array_equal(resumed.plant_params, whole.plant_params)


@pytest.mark.parametrize(
    "change, named",
    [({"grid": (30, 11)}, "grid"), ({"t_final": 11.0}, "t_final"), ({"rtol": 1e-7}, "rtol"),
     ({"chunk_size": 25}, "chunk_size"), ({"params": None}, "params.mass")],
)
def test_a_checkpoint_of_other_arguments_is_refused_naming_the_difference(tmp_path, change, named):
    from pvtol_design.model.params import PVTOLParams

    path = tmp_path / "basin.ckpt"
    basin(1, **BASIN_ARGS, checkpoint=path)
    kwargs = {**BASIN_ARGS, **change}
    if "params" in change:
        kwargs["params"] = PVTOLParams(mass=1.1)
    with pytest.raises(ValueError, match=rf"different run: {named} "):
        basin(1, **kwargs, checkpoint=path)


# --- resume runs exactly the missing chunks, and leaves a clean file (issue 17, item 1) ---------


def _spy(monkeypatch, module, name):
    """Count the calls of `module.name` (the function that runs one chunk)."""
    calls = []
    real = getattr(module, name)

    def counted(*args, **kwargs):
        calls.append(args)
        return real(*args, **kwargs)

    monkeypatch.setattr(module, name, counted)
    return calls


def _entries(path):
    """Every line of a checkpoint parsed (a line that does not parse fails the test)."""
    lines = path.read_bytes().split(b"\n")
    assert lines[-1] == b"", "the file must end with a complete line"
    return [json.loads(line) for line in lines[:-1]]


@pytest.mark.parametrize("kept", [0, 1, 3, 4])
def test_a_resume_runs_exactly_the_missing_basin_chunks_and_cleans_a_torn_line(tmp_path, monkeypatch, kept):
    """300 runs in chunks of 20: 15 chunks; keep `kept` of them (in the order written) and a
    torn half line; the resume runs the other 15 - kept, and the file ends with 15 chunk lines
    that all parse, each chunk once."""
    from pvtol_design.analysis import sweeps

    kwargs = dict(grid=(30, 10), t_final=3.0, chunk_size=20, accelerator="numpy")
    path = tmp_path / "basin.ckpt"
    whole = basin(1, **kwargs, checkpoint=path)
    lines = path.read_bytes().split(b"\n")[:-1]
    assert len(lines) == 1 + 15
    complete = b"\n".join(lines[: 1 + kept]) + b"\n"
    path.write_bytes(complete + lines[1 + kept][: len(lines[1 + kept]) // 2])  # torn
    calls = _spy(monkeypatch, sweeps, "_execute")
    resumed = basin(1, **kwargs, checkpoint=path)
    assert len(calls) == 15 - kept
    kept_chunks = {json.loads(line)["chunk"] for line in lines[1 : 1 + kept]}
    ran = {next(i for i, piece in enumerate(_pieces(300, 20)) if np.array_equal(chunk.x0s, _x0s(whole)[piece]))
           for _, chunk in calls}
    assert ran == set(range(15)) - kept_chunks  # exactly the missing ones
    entries = _entries(path)
    assert sorted(e["chunk"] for e in entries[1:]) == list(range(15))
    np.testing.assert_array_equal(resumed.outcome, whole.outcome)
    np.testing.assert_array_equal(resumed.final_state, whole.final_state)
    calls.clear()
    basin(1, **kwargs, checkpoint=path)  # complete now: nothing runs
    assert calls == []


def _pieces(n_runs, size):
    """The sweep's chunk layout, written out: a fixed permutation (seed 0), then slices."""
    order = np.random.default_rng(0).permutation(n_runs)
    return [order[i : i + size] for i in range(0, n_runs, size)]


def _x0s(result):
    """The loop initial states of a 2-state basin, in row order (x varied, theta varied)."""
    a1, a2 = np.meshgrid(result.values[0], result.values[1], indexing="ij")
    x0s = np.zeros((a1.size, 6))
    x0s[:, 2] = result.y_d
    x0s[:, 0], x0s[:, 4] = a1.reshape(-1), a2.reshape(-1)
    return x0s


def test_a_noise_resume_runs_exactly_the_missing_chunks(tmp_path, monkeypatch):
    from pvtol_design.analysis import open_air as air
    from pvtol_design.model.environment import Gust
    from pvtol_design.simulation.open_air import Conditions

    kwargs = dict(conditions=Conditions(gust=Gust(0.05, 1.0)), n=5, chunk_size=1, t_final=0.5)
    path = tmp_path / "noise.ckpt"
    whole = air.noise_montecarlo("1", **kwargs, checkpoint=path)
    lines = path.read_bytes().split(b"\n")[:-1]
    keep = [0, 2, 4]  # drop the chunk lines of runs 1 and 3, tear the end
    path.write_bytes(b"\n".join([lines[0]] + [lines[1 + i] for i in keep]) + b"\n" + lines[2][:10])
    calls = _spy(monkeypatch, air, "_chunk")
    resumed = air.noise_montecarlo("1", **kwargs, checkpoint=path)
    assert sorted(task[2] for (task,) in calls) == [1, 3]  # first run index of each chunk run
    assert sorted(e["chunk"] for e in _entries(path)[1:]) == [0, 1, 2, 3, 4]
    for key in whole.rms:
        np.testing.assert_array_equal(resumed.rms[key], whole.rms[key])
    calls.clear()
    air.noise_montecarlo("1", **kwargs, checkpoint=path)
    assert calls == []


def _cli(args, **kw):
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return subprocess.Popen([sys.executable, "-m", "pvtol_design", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env, **kw)


def test_kill_and_resume_from_the_command_line_gives_the_same_answer(tmp_path):
    args = ["basin", "--algorithm", "1", "--grid", "40x20", "--t-final", "20", "--chunk-size", "40",
            "--accelerator", "numpy", "--json", "--no-progress"]
    reference = json.loads(_cli(args).communicate(timeout=600)[0])
    path = tmp_path / "run.ckpt"
    kills = 0
    for wait_chunks in (2, 8):  # SIGKILL after some chunks are on disk, twice
        proc = _cli(args + ["--checkpoint", str(path)])
        deadline = time.monotonic() + 300
        while time.monotonic() < deadline and (not path.exists() or len(path.read_text().splitlines()) < wait_chunks + 1):
            time.sleep(0.05)
        proc.send_signal(signal.SIGKILL)
        proc.communicate()
        kills += 1
    out, err = _cli(args + ["--checkpoint", str(path)]).communicate(timeout=600)
    resumed = json.loads(out)
    for d in (reference, resumed):
        d.pop("timing")
        d.pop("files", None)
    assert kills == 2 and resumed == reference


def test_ctrl_c_exits_130_keeping_the_checkpoint(tmp_path):
    path = tmp_path / "run.ckpt"
    # 240 chunks: the signal after the second finds it running even on a loaded machine (with
    # 48 chunks it once finished first there)
    args = ["basin", "--algorithm", "1", "--grid", "120x100", "--t-final", "30", "--chunk-size", "50",
            "--accelerator", "numpy", "--no-progress", "--checkpoint", str(path)]
    proc = _cli(args)
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline and (not path.exists() or len(path.read_text().splitlines()) < 2):
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130
    assert "run the same command again to resume" in err and "Traceback" not in err
    assert len(path.read_text().splitlines()) >= 2


def _die(chunk):  # a worker function that kills its process
    os._exit(3)


def test_a_dead_worker_is_respawned_a_bounded_number_of_times_then_a_clear_error(tmp_path, monkeypatch):
    """With a ProcessPool, a chunk whose worker dies is rerun on a new pool; one that always
    kills its worker fails the sweep with a RuntimeError, the finished chunks checkpointed."""
    from pvtol_design.analysis import sweeps

    pool = ProcessPool(2)
    try:
        path = tmp_path / "ck"
        monkeypatch.setattr(sweeps, "run_chunk", _die)
        with pytest.raises(RuntimeError, match="worker process died"):
            basin(1, grid=(4, 4), t_final=2.0, chunk_size=4, accelerator="numpy", executor=pool, checkpoint=path)
        assert path.exists()
    finally:
        pool.shutdown()


def test_a_dask_worker_killed_mid_sweep_does_not_change_the_answer():
    distributed = pytest.importorskip("distributed")
    import threading
    import warnings

    kwargs = dict(grid=(40, 20), t_final=20.0, chunk_size=40, accelerator="numpy")
    local = basin(1, **kwargs)
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*event loop was unresponsive.*")
        warnings.filterwarnings("ignore", message=".*[Pp]ort .* is already in use.*")
        warnings.filterwarnings("ignore", message=".*[Rr]estarting worker.*")
        with distributed.LocalCluster(n_workers=2, processes=True, threads_per_worker=1,
                                      dashboard_address=None) as cluster, distributed.Client(cluster) as client:
            pids = list(client.run(os.getpid).values())
            killed = []

            def kill_one():  # once the sweep is under way, SIGKILL one worker process
                time.sleep(0.25 * local.elapsed)  # 2 workers: the sweep takes about half of it
                os.kill(pids[0], signal.SIGKILL)
                killed.append(time.monotonic())

            killer = threading.Thread(target=kill_one)
            killer.start()
            remote = basin(1, **kwargs, executor=client.get_executor())
            finished = time.monotonic()
            killer.join()
            assert killed and killed[0] < finished  # the kill came in the middle of the sweep
            assert pids[0] not in client.run(os.getpid).values()
    np.testing.assert_array_equal(remote.outcome, local.outcome)
    np.testing.assert_allclose(remote.t_end, local.t_end, rtol=1e-9)


def test_a_new_checkpoint_has_the_usual_permissions(tmp_path):
    path = tmp_path / "basin.ckpt"
    umask = os.umask(0o022)
    try:
        basin(1, grid=(2, 2), t_final=1.0, accelerator="numpy", checkpoint=path)
    finally:
        os.umask(umask)
    assert path.stat().st_mode & 0o777 == 0o644
    assert [p.name for p in tmp_path.iterdir()] == ["basin.ckpt"]  # no temporary file left


def test_a_last_line_without_its_newline_is_cut_off_even_when_it_parses(tmp_path, monkeypatch):
    """A kill between the JSON and its newline leaves a line that parses: still torn (the next
    append would join it), so it is cut off and its chunk run again."""
    from pvtol_design.analysis import sweeps

    kwargs = dict(grid=(4, 4), t_final=2.0, chunk_size=4, accelerator="numpy")
    path = tmp_path / "basin.ckpt"
    whole = basin(1, **kwargs, checkpoint=path)
    data = path.read_bytes()
    path.write_bytes(data[:-1])  # the last chunk line, whole but for its newline
    calls = _spy(monkeypatch, sweeps, "_execute")
    resumed = basin(1, **kwargs, checkpoint=path)
    assert len(calls) == 1
    assert path.read_bytes() == data  # the same lines again, each whole
    np.testing.assert_array_equal(resumed.final_state, whole.final_state)


def test_a_fingerprint_with_a_field_this_run_lacks_is_refused(tmp_path):
    """E.g. a checkpoint written with an argument this version does not have."""
    kwargs = dict(grid=(2, 2), t_final=1.0, accelerator="numpy")
    path = tmp_path / "basin.ckpt"
    basin(1, **kwargs, checkpoint=path)
    lines = path.read_text().splitlines(keepends=True)
    header = json.loads(lines[0])
    header["fingerprint"]["wind_gust"] = 0.5
    path.write_text(json.dumps(header) + "\n" + "".join(lines[1:]))
    with pytest.raises(ValueError, match=r"different run: wind_gust 0.5 there, null here"):
        basin(1, **kwargs, checkpoint=path)
