"""Faults of the sweeps and of the output files (issue 17, item 2).

- Ctrl-C ends every sweep path (numba, numpy, worker processes, flights) in one line and exit
  status 130, naming the checkpoint to resume from; the signal is sent to the process group,
  as a terminal's Ctrl-C is, at seeded random moments.
- A checkpoint that cannot be created is refused before anything runs (exit 2); one whose
  append fails mid-run (file size limit, disk full) ends in one line and exit 1, with the
  chunks already on disk intact, and the same command resumes from them to the same answer.
- Every output path of every subcommand (--csv, --plot, --out, --checkpoint, --animate) is
  checked, by creating a file there, before anything is simulated.
"""

from __future__ import annotations

import errno
import importlib
import json
import os
import resource
import signal
import subprocess
import sys
import time
from pathlib import Path
from unittest import mock

import numpy as np
import pytest

from pvtol_design.cli import app as cli


def _popen(args, **kwargs):
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return subprocess.Popen([sys.executable, "-m", "pvtol_design", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env, start_new_session=True, **kwargs)


def _finish(proc, timeout=300):
    try:
        return proc.communicate(timeout=timeout)
    finally:
        try:  # the group we started: no worker outlives the test
            os.killpg(proc.pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass


# --- (a) Ctrl-C ---------------------------------------------------------------------------------

#: Sweeps long enough that a signal in the first 14 s finds them running on a quiet machine
#: too (measured there, warm cache: the basin 1000x600 x 200 s runs over 20 s; the noise Monte
#: Carlo of 400 seeds x 20 s 20 s alone and 13 s on two workers, so 1600 seeds), within the
#: run-time limits that are checked up front.
CTRL_C_PATHS = {
    "basin-numba": ["basin", "--algorithm", "1", "--grid", "1000x600", "--t-final", "200", "--chunk-size", "2000",
                    "--accelerator", "numba"],
    "basin-numpy": ["basin", "--algorithm", "1", "--grid", "200x100", "--t-final", "100", "--chunk-size", "200",
                    "--accelerator", "numpy"],
    "basin-workers": ["basin", "--algorithm", "1", "--grid", "1000x600", "--t-final", "200", "--chunk-size", "2000",
                      "--workers", "2"],
    "montecarlo-numba": ["montecarlo", "--algorithm", "1", "--n", "400000", "--t-final", "100", "--chunk-size", "2000",
                         "--accelerator", "numba"],
    "montecarlo-flights": ["montecarlo", "--algorithm", "1", "--n", "1600", "--t-final", "20", "--noise",
                           "0.01,0.01,0.005", "--estimator", "kf", "--gust", "0.05,1"],
    "montecarlo-flights-workers": ["montecarlo", "--algorithm", "1", "--n", "1600", "--t-final", "20", "--noise",
                                   "0.01,0.01,0.005", "--estimator", "kf", "--gust", "0.05,1", "--workers", "2"],
}
#: Two moments per path, seeded: some land in the start-up (imports, compile cache), some mid-run.
_RNG = np.random.default_rng(17)
MOMENTS = [(name, float(delay)) for name in CTRL_C_PATHS for delay in _RNG.uniform(0.5, 12.0, 2)]
MOMENTS += [("basin-numba", 14.0), ("basin-workers", 14.0),  # surely mid-run: chunks on disk, workers busy
            ("montecarlo-flights-workers", 12.0)]


@pytest.mark.slow
@pytest.mark.parametrize("name, delay", MOMENTS, ids=[f"{n}-{d:.1f}s" for n, d in MOMENTS])
def test_ctrl_c_exits_130_with_the_resume_line(tmp_path, name, delay):
    path = tmp_path / "run.ckpt"
    proc = _popen([*CTRL_C_PATHS[name], "--no-progress", "--checkpoint", str(path)])
    time.sleep(delay)
    if proc.poll() is not None:
        out, err = _finish(proc)  # read and close its pipes before failing
        pytest.fail(f"{name} ended (status {proc.returncode}) before the signal: make it longer\n{err}")
    os.killpg(proc.pid, signal.SIGINT)  # as Ctrl-C in a terminal: the whole process group
    out, err = _finish(proc)
    assert proc.returncode == cli.EXIT_INTERRUPTED, err
    assert "Traceback" not in err and "internal error" not in err, err
    lines = [line for line in err.splitlines() if "interrupted" in line]
    assert len(lines) == 1 and lines[0].startswith("pvtol-design: interrupted"), err
    if path.exists():  # the chunks kept are named, and the file is clean
        assert f"the checkpoint {path} holds every finished chunk; run the same command again to resume" in lines[0]
        assert all(json.loads(line) for line in path.read_text().splitlines())
    else:
        assert "nothing was kept" in lines[0]  # before the checkpoint was created (or the options parsed)
    assert out == ""


def _interrupting(exc_factory):
    def run(*args, **kwargs):
        raise exc_factory()
    return run


def _wrapped_by_numba():
    """What numba's dispatcher raises when Ctrl-C arrives inside compiled code."""
    try:
        raise KeyboardInterrupt
    except KeyboardInterrupt as interrupt:
        error = SystemError("CPUDispatcher(<function batch>) returned a result with an exception set")
        error.__cause__ = interrupt
        return error


@pytest.mark.parametrize("exc", [KeyboardInterrupt, _wrapped_by_numba], ids=["plain", "numba-SystemError"])
@pytest.mark.parametrize("job, function", [("basin", "basin"), ("montecarlo", "montecarlo")])
def test_an_interrupt_in_the_sweep_exits_130_naming_the_checkpoint(capsys, tmp_path, monkeypatch, exc, job, function):
    from pvtol_design.analysis import sweeps

    path = tmp_path / "run.ckpt"
    path.write_text("")  # as if the sweep had created it
    monkeypatch.setattr(sweeps, function, _interrupting(exc))
    code = cli.main([job, "--algorithm", "1", "--accelerator", "numpy", "--checkpoint", str(path), "--no-progress"]
                    + (["--grid", "3x3"] if job == "basin" else ["--n", "3"]))
    out, err = capsys.readouterr()
    assert code == 130 and out == ""
    assert err == (f"pvtol-design: interrupted: the checkpoint {path} holds every finished chunk; "
                   "run the same command again to resume\n")


def test_an_interrupt_of_the_noise_montecarlo_exits_130(capsys, monkeypatch):
    from pvtol_design.analysis import open_air

    monkeypatch.setattr(open_air, "noise_montecarlo", _interrupting(_wrapped_by_numba))
    code = cli.main(["montecarlo", "--algorithm", "1", "--n", "3", "--t-final", "1", "--noise", "0.01,0.01,0.01",
                     "--estimator", "kf"])
    out, err = capsys.readouterr()
    assert (code, out, err) == (130, "", "pvtol-design: interrupted (no --checkpoint: nothing was kept)\n")


def test_an_interrupt_outside_a_sweep_also_exits_130(capsys, monkeypatch):
    """simulate has no checkpoint: the same status, the plain line (not an internal error)."""
    from pvtol_design.simulation import light

    monkeypatch.setattr(light, "simulate_light", _interrupting(_wrapped_by_numba))
    monkeypatch.setattr("pvtol_design.simulation.simulate.simulate", _interrupting(_wrapped_by_numba))
    code = cli.main(["simulate", "--algorithm", "1", "--t-final", "1"])
    out, err = capsys.readouterr()
    assert (code, err) == (130, "pvtol-design: interrupted (no --checkpoint: nothing was kept)\n")


def test_an_other_system_error_is_still_an_internal_error(capsys, monkeypatch):
    from pvtol_design.analysis import sweeps

    monkeypatch.setattr(sweeps, "basin", _interrupting(lambda: SystemError("something else")))
    code = cli.main(["basin", "--algorithm", "1", "--grid", "3x3", "--accelerator", "numpy"])
    _, err = capsys.readouterr()
    assert code == 1 and err.startswith("pvtol-design: internal error: SystemError: something else")


# --- (b) checkpoints that cannot be written --------------------------------------------------------

#: The entry points that simulate: a refused request reaches none of them.
SIMULATING = [
    ("pvtol_design.simulation.simulate", "simulate"), ("pvtol_design.simulation.light", "simulate_light"),
    ("pvtol_design.analysis.sweeps", "basin"), ("pvtol_design.analysis.sweeps", "montecarlo"),
    ("pvtol_design.analysis.compare", "compare"), ("pvtol_design.controllers.tracking", "track"),
    ("pvtol_design.simulation.open_air", "fly"), ("pvtol_design.analysis.open_air", "noise_montecarlo"),
    ("pvtol_design.analysis.margins", "hover_margins"), ("pvtol_design.outputs.codegen", "generate_c"),
    ("pvtol_design.outputs.report", "write_report"), ("pvtol_design.controllers.trajopt", "optimize_transfer"),
]


def refused(capsys, argv, *needles):
    """Exit status 2, one error line with `needles`, nothing simulated, nothing printed."""
    def forbidden(*args, **kwargs):
        raise AssertionError(f"{argv}: refused requests must not simulate")

    patches = [mock.patch.object(importlib.import_module(module), name, forbidden) for module, name in SIMULATING]
    for patch in patches:
        patch.start()
    try:
        code = cli.main(argv)
    finally:
        for patch in patches:
            patch.stop()
    out, err = capsys.readouterr()
    assert code == 2 and out == "", err
    assert len(err.splitlines()) == 1 and err.startswith("pvtol-design: error: "), err
    for needle in needles:
        assert needle in err, err
    return err


@pytest.fixture
def regular_file(tmp_path):
    path = tmp_path / "a-file"
    path.write_text("not a directory\n")
    return path


@pytest.mark.parametrize("job", ["basin", "montecarlo"])
def test_a_checkpoint_that_cannot_be_created_is_refused_before_running(capsys, tmp_path, regular_file, job):
    sizes = ["--grid", "3x3"] if job == "basin" else ["--n", "3"]
    base = [job, "--algorithm", "1", *sizes, "--checkpoint"]
    refused(capsys, base + [str(tmp_path / "missing" / "x.ckpt")], "--checkpoint", "does not exist")
    refused(capsys, base + ["/proc/x.ckpt"], "--checkpoint /proc/x.ckpt", "cannot create a file in '/proc'")
    refused(capsys, base + [str(regular_file / "x.ckpt")], "is not a directory")


def test_the_api_refuses_an_uncreatable_checkpoint_in_one_value_error():
    from pvtol_design.analysis.sweeps import basin

    with pytest.raises(ValueError, match=r"checkpoint /proc/x.ckpt: cannot create a file in '/proc'"):
        basin(1, grid=(2, 2), t_final=1.0, accelerator="numpy", checkpoint="/proc/x.ckpt")


BASIN_JOB = ["basin", "--algorithm", "1", "--grid", "20x10", "--t-final", "5", "--chunk-size", "20",
             "--accelerator", "numpy", "--json", "--no-progress"]


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The job's answer and its complete checkpoint (10 chunks), uninterrupted."""
    path = tmp_path_factory.mktemp("ref") / "ref.ckpt"
    proc = _popen(BASIN_JOB + ["--checkpoint", str(path)])
    out, err = _finish(proc)
    assert proc.returncode == 0, err
    return _answer(out), path.read_bytes().split(b"\n")[:-1]


def _answer(out):
    d = json.loads(out)
    d.pop("timing")
    d.pop("files")
    return d


def _limit_file_size(limit):
    def preexec():  # in the child, before exec: SIGXFSZ ignored, so a write past the limit is EFBIG
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    return preexec


@pytest.mark.parametrize("kept", [0, 3])
def test_a_file_size_limit_mid_run_is_one_line_exit_1_and_the_chunks_on_disk_resume(tmp_path, reference, kept):
    """ulimit -f: the limit falls in the middle of chunk line `kept` (after the header and
    `kept` chunk lines): the append fails part-way, the torn part is cut off again."""
    answer, lines = reference
    size = sum(len(line) + 1 for line in lines[: 1 + kept]) + len(lines[1 + kept]) // 2
    path = tmp_path / "run.ckpt"
    proc = _popen(BASIN_JOB + ["--checkpoint", str(path)], preexec_fn=_limit_file_size(size))
    out, err = _finish(proc)
    assert proc.returncode == 1 and out == "", err
    assert err == (f"pvtol-design: error: could not write --checkpoint {path}: File too large; {kept} finished "
                   "chunk(s) kept, run the same command again to resume\n")
    assert path.read_bytes() == b"".join(line + b"\n" for line in lines[: 1 + kept])  # intact, nothing torn
    proc = _popen(BASIN_JOB + ["--checkpoint", str(path)])  # room again: resume
    out, err = _finish(proc)
    assert proc.returncode == 0, err
    assert _answer(out) == answer
    assert sorted(json.loads(line)["chunk"] for line in path.read_bytes().split(b"\n")[1:-1]) == list(range(10))


def test_a_full_disk_mid_run_is_one_line_exit_1_and_the_file_stays_clean(capsys, tmp_path, monkeypatch, reference):
    """ENOSPC on the third chunk, after half its line reached the disk (a short write)."""
    from pvtol_design.analysis import checkpoint

    answer, lines = reference
    real, calls = checkpoint._write_all, []

    def full_disk(fd, data):
        calls.append(len(data))
        if len(calls) == 4:  # the header, two chunks, then half of the third and no more room
            os.write(fd, data[: len(data) // 2])
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        real(fd, data)

    monkeypatch.setattr(checkpoint, "_write_all", full_disk)
    path = tmp_path / "run.ckpt"
    code = cli.main(BASIN_JOB + ["--checkpoint", str(path)])
    out, err = capsys.readouterr()
    assert code == 1 and out == ""
    assert err == (f"pvtol-design: error: could not write --checkpoint {path}: No space left on device; 2 finished "
                   "chunk(s) kept, run the same command again to resume\n")
    assert path.read_bytes() == b"".join(line + b"\n" for line in lines[:3])
    monkeypatch.setattr(checkpoint, "_write_all", real)
    assert cli.main(BASIN_JOB + ["--checkpoint", str(path)]) == 0
    assert _answer(capsys.readouterr()[0]) == answer


def test_a_checkpoint_write_error_names_the_chunks_kept():
    from pvtol_design.analysis.checkpoint import CheckpointWriteError

    exc = CheckpointWriteError(Path("/x/run.ckpt"), 4, OSError(errno.EFBIG, "File too large"))
    assert isinstance(exc, OSError) and exc.errno == errno.EFBIG and exc.kept == 4
    assert str(exc) == ("could not append a chunk to the checkpoint /x/run.ckpt: File too large "
                        "(4 finished chunk(s) kept; the same call resumes from them)")


# --- (c) every output path, checked before anything is simulated ------------------------------------

#: Enough arguments to make each subcommand's request valid (the output option is added).
JOBS = {
    "simulate": ["--algorithm", "1", "--t-final", "2"],
    "basin": ["--algorithm", "1", "--grid", "3x3"],
    "montecarlo": ["--algorithm", "1", "--n", "3"],
    "compare": [],
    "track": ["--from", "0,1", "--to", "1,1", "--duration", "5"],
    "margins": ["--algorithm", "1"],
    "codegen": ["--algorithm", "1"],
    "report": [],
    "optimize": ["--from", "0,1", "--to", "1,1", "--thrust-max", "1.5"],
    "certify": ["--algorithm", "1"],
}
OUTPUT_OPTIONS = ("--csv", "--plot", "--out", "--checkpoint", "--animate")
SUFFIX = {"--csv": "/x.csv", "--plot": "/x.png", "--checkpoint": "/x.ckpt", "--animate": "/x.gif", "--out": "/x.html"}


def _output_options():
    cli.load_commands()
    found = []
    for job in cli.SUBCOMMANDS:
        parser = cli._subcommand_parser(job)
        for action in parser._actions:
            found += [(job, option) for option in action.option_strings if option in OUTPUT_OPTIONS]
    return found


def test_every_subcommand_with_an_output_option_is_listed():
    assert {job for job, _ in _output_options()} == set(JOBS)


def _bad_path(job, option, base):
    if job == "codegen":  # --out is a directory there
        return base
    return base + SUFFIX[option]


@pytest.mark.parametrize("job, option", _output_options())
def test_an_output_path_in_proc_is_refused_before_simulating(capsys, job, option):
    refused(capsys, [job, *JOBS[job], option, _bad_path(job, option, "/proc")], option, "'/proc'")


@pytest.mark.parametrize("job, option", _output_options())
def test_an_output_path_under_a_regular_file_is_refused_before_simulating(capsys, regular_file, job, option):
    refused(capsys, [job, *JOBS[job], option, _bad_path(job, option, str(regular_file))], option, "not a directory")


def test_the_probe_leaves_nothing_behind(tmp_path):
    cli.check_output_path("--csv", str(tmp_path / "x.csv"))
    assert list(tmp_path.iterdir()) == []
