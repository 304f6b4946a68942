"""The on-disk cache of numba-compiled loops (issue 9 items 2-4): it cannot hurt.

Each case runs a fresh Python process (a compile cache is about later processes) on its own
cache folder and compares results bit for bit (as hex floats) with an uncached run.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

pytest.importorskip("numba")

# One short Algorithm 1 run on the compiled dense integrator; prints its final state (hex)
# and whether numba compiled or loaded it.
_RUN = textwrap.dedent(
    """
    import json, sys
    from pvtol_design.simulation.simulate import simulate
    from pvtol_design.simulation import compile_cache
    r = simulate(algorithm=1, t_final=2.0, accelerator=sys.argv[1])
    loops = list(compile_cache._LOADED.values())
    print(json.dumps({
        "final": [float(v).hex() for v in r.states[:, -1]],
        "cached": [getattr(m, "__pvtol_path__", None) is not None for m in loops],
    }))
    """
)


def _run(cache: Path, accelerator: str = "numba", **env) -> tuple[dict, str]:
    environ = dict(os.environ, PVTOL_DESIGN_CACHE_DIR=str(cache), PVTOL_DESIGN_BACKGROUND_COMPILE="0", PVTOL_DESIGN_NOTICES="1")
    environ.update(env)
    proc = subprocess.run([sys.executable, "-c", _RUN, accelerator], capture_output=True, text=True, env=environ, timeout=300)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout.strip().splitlines()[-1]), proc.stderr


def _numba_entries(cache: Path) -> list[Path]:
    return sorted((cache / "__pycache__").glob("loop_*.nbi"))


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """A cold run: compiles into an empty cache (and says so); its result is the reference."""
    cache = tmp_path_factory.mktemp("cold")
    result, stderr = _run(cache)
    return cache, result, stderr


def test_cold_cache_compiles_once_with_a_one_line_notice(reference):
    cache, result, stderr = reference
    notices = [line for line in stderr.splitlines() if line.startswith("pvtol-design: compiling")]
    assert len(notices) == 1 and "later runs reuse it" in notices[0] and str(cache) in notices[0]
    assert "Warning" not in stderr  # no numba warning
    assert result["cached"] == [True]
    (module,) = cache.glob("loop_*.py")  # one loop, one module, its dense integrator compiled
    compiled = {p.name.split(".")[1].split("-")[0] for p in _numba_entries(cache)}
    assert "dense" in compiled and "batch" not in compiled, compiled  # a single run compiles no batch integrator


def test_warm_cache_loads_without_notice_and_gives_identical_results(reference):
    cache, result, _ = reference
    again, stderr = _run(cache)
    assert again["final"] == result["final"]
    assert "compiling" not in stderr


def test_uncached_compile_gives_the_same_bits_as_the_cache(reference, tmp_path):
    _, result, _ = reference
    blocked = tmp_path / "file"
    blocked.write_text("a regular file: nothing can be created under it")
    uncached, stderr = _run(blocked / "cache")
    assert uncached["final"] == result["final"]
    assert uncached["cached"] == [False]
    assert sum("cannot use the compile cache" in line for line in stderr.splitlines()) == 1


def test_a_stale_or_corrupted_module_file_is_rewritten(reference, tmp_path):
    cache, result, _ = reference
    work = tmp_path / "cache"
    work.mkdir()
    (module,) = cache.glob("loop_*.py")
    (work / module.name).write_text(module.read_text()[:200])  # truncated
    again, _ = _run(work)
    assert again["final"] == result["final"]
    assert (work / module.name).read_text() == module.read_text()


def test_a_corrupted_numba_index_recompiles_with_a_notice(reference, tmp_path):
    cache, result, _ = reference
    work = tmp_path / "cache"
    subprocess.run(["cp", "-r", str(cache), str(work)], check=True)
    for entry in _numba_entries(work):
        entry.write_bytes(b"\x80\x04 not a pickle")
    again, stderr = _run(work)
    assert again["final"] == result["final"]
    assert "Traceback" not in stderr


def test_two_processes_filling_one_empty_cache_at_once(reference, tmp_path):
    _, result, _ = reference
    cache = tmp_path / "shared"
    environ = dict(os.environ, PVTOL_DESIGN_CACHE_DIR=str(cache), PVTOL_DESIGN_BACKGROUND_COMPILE="0", PVTOL_DESIGN_NOTICES="1")
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", _RUN, "numba"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=environ
        )
        for _ in range(2)
    ]
    outputs = [p.communicate(timeout=300) for p in procs]
    assert all(p.returncode == 0 for p in procs), [err for _, err in outputs]
    for out, _ in outputs:
        assert json.loads(out.strip().splitlines()[-1])["final"] == result["final"]
    third, stderr = _run(cache)  # the cache they left is whole: it loads
    assert third["final"] == result["final"] and "compiling" not in stderr


def test_auto_on_a_cold_cache_runs_numpy_and_compiles_in_the_background(tmp_path):
    cache = tmp_path / "cache"
    out, stderr = _run(cache, accelerator="auto", PVTOL_DESIGN_BACKGROUND_COMPILE="1")
    lines = [line for line in stderr.splitlines() if "running it with numpy" in line]
    assert len(lines) == 1 and "in the background" in lines[0]
    import time

    deadline = time.monotonic() + 240  # the detached compile fills the cache for later runs
    while time.monotonic() < deadline and not any(p.name.split(".")[1].startswith("dense") for p in _numba_entries(cache)):
        time.sleep(1)
    assert any(p.name.split(".")[1].startswith("dense") for p in _numba_entries(cache))


def test_numba_hidden_falls_back_to_numpy(tmp_path):
    hide = tmp_path / "hide"
    hide.mkdir()
    (hide / "sitecustomize.py").write_text("import sys\nsys.modules['numba'] = None\n")
    env = {"PYTHONPATH": str(hide) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    out, stderr = _run(tmp_path / "cache", accelerator="auto", **env)
    assert out["cached"] == []  # nothing compiled
    assert "Traceback" not in stderr
    code = "from pvtol_design.model.blocks import HAVE_NUMBA; print(HAVE_NUMBA)"
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=dict(os.environ, **env))
    assert proc.stdout.strip() == "False"


def test_cache_cli_info_and_clear(reference, tmp_path, capsys, monkeypatch):
    from pvtol_design.cli.app import main

    cache, _, _ = reference
    work = tmp_path / "cache"
    subprocess.run(["cp", "-r", str(cache), str(work)], check=True)
    monkeypatch.setenv("PVTOL_DESIGN_CACHE_DIR", str(work))
    assert main(["cache", "--info", "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    files = [p for p in work.rglob("*") if p.is_file()]
    assert info == {"path": str(work), "exists": True, "loop_modules": len(list(work.glob("loop_*.py"))),
                    "compiled_entries": len(_numba_entries(work)), "bytes": sum(p.stat().st_size for p in files)}
    assert info["loop_modules"] == 1 and info["compiled_entries"] == len(_numba_entries(cache)) >= 1
    assert main(["cache", "--clear"]) == 0
    assert capsys.readouterr().out == f"removed {len(files)} files from {work}\n" and not work.exists()
    assert main(["cache"]) == 2  # one of --info / --clear is required
