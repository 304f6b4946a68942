"""The one-file design report (issue 13, item 3): its content, that it is self-contained, the
``report`` command, and a real browser: headless Chromium loads it without console errors,
decodes every image and renders a page that is not blank.

The browser test needs a Chromium executable (Debian's ``chromium`` package; ``.ci/run``
installs it when missing). It is skipped, with the reason, only when none can be found.
"""

from __future__ import annotations

import base64
import html
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pvtol_design.model.actuator import ActuatorSpec
from pvtol_design.outputs.report import package_versions, polynomial_text, write_report

FAST = {"accelerator": "numpy", "basin_grid": (5, 5), "animation_frames": 12}
SECTIONS = ("design", "response", "effort", "basin", "margins", "animation", "provenance")
CHROMIUM_NAMES = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable", "chrome")


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    """Algorithm 1 with poles -1, -1, -2, -2 on its paper scenario (sec 2.1.1), every section."""
    path = tmp_path_factory.mktemp("report") / "report.html"
    result = write_report(path, poles=(-1, -1, -2, -2), command="pvtol-design report --test", **FAST)
    return result, path.read_text(encoding="utf-8")


def data_uris(page: str) -> list[tuple[str, bytes]]:
    return [(mime, base64.b64decode(data)) for mime, data in re.findall(r'src="data:([\w/+.-]+);base64,([^"]+)"', page)]


# --------------------------------------------------------------------------- content


def test_report_has_every_section_in_order(report):
    result, page = report
    assert result.sections == SECTIONS
    positions = [page.index(f'<section id="{sid}">') for sid in SECTIONS]
    assert positions == sorted(positions)
    assert result.size_bytes == result.path.stat().st_size
    assert result.status == "ok"


def test_design_section_has_poles_gains_and_polynomials(report):
    _, page = report
    from pvtol_design.controllers.design import design

    expected = design((-1, -1, -2, -2))
    for name, value in expected.gains.as_dict().items():
        assert f"<td>gain {name} (eq 23)</td><td class=\"num\">{value:.6g}</td>" in page
    assert polynomial_text(expected.desired_char_poly) in page
    assert "s^4 + 6 s^3 + 13 s^2 + 12 s + 4" in page  # (s + 1)^2 (s + 2)^2


def test_response_metrics_effort_margins_and_provenance(report):
    _, page = report
    assert "rise time (10-90 %) [s]" in page and "IAE [rad s]" in page
    assert "peak gimbal |gamma| [deg]" in page
    assert "Ideal actuator" in page
    assert "loop broken at" in page and "input tau" in page and "multi-loop disk margin" in page
    assert "<pre>pvtol-design report --test</pre>" in page
    versions = package_versions()
    for name in ("control", "numpy", "matplotlib", "pvtol_design"):
        assert f"<td>{name}</td><td class=\"num\">{html.escape(versions[name])}</td>" in page


def test_report_is_self_contained(report):
    """Nothing to fetch: every src and href is a data: URI or an anchor, no script, no style sheet link."""
    _, page = report
    references = re.findall(r'(?:src|href)="([^"]*)"', page)
    assert references
    assert all(ref.startswith(("data:", "#")) for ref in references), [r[:40] for r in references
                                                                     if not r.startswith(("data:", "#"))]
    assert "<script" not in page.lower()
    assert not re.search(r"url\(", page)
    images = data_uris(page)
    assert [mime for mime, _ in images] == ["image/png", "image/png", "image/png", "image/gif"]
    for mime, data in images:
        magic = b"\x89PNG\r\n\x1a\n" if mime == "image/png" else b"GIF89a"
        assert data.startswith(magic)


def test_animation_in_the_report_has_the_frame_cap(report):
    import io

    from PIL import Image

    _, page = report
    gif = next(data for mime, data in data_uris(page) if mime == "image/gif")
    with Image.open(io.BytesIO(gif)) as image:
        assert image.n_frames == FAST["animation_frames"]


@pytest.mark.slow
def test_actuator_table_and_unstable_margins(tmp_path):
    """Algorithm 3 with a 10 deg gimbal (actuator table); Algorithm 2 is unstable at hover (no margins)."""
    spec = ActuatorSpec.from_degrees(gimbal_max_deg=10, thrust_max=2.0)
    result = write_report(tmp_path / "alg3.html", algorithm=3, actuator=spec, t_final=60.0, animation=False,
                          **{k: v for k, v in FAST.items() if k != "animation_frames"})
    page = result.path.read_text(encoding="utf-8")
    assert "<h3>Actuator</h3>" in page
    assert '<td>gimbal limit |gamma| [deg]</td><td class="num">10</td>' in page
    assert "share of samples at the gimbal limit" in page
    assert "animation" not in result.sections
    result = write_report(tmp_path / "alg2.html", algorithm=2, t_final=50.0, animation=False, basin_grid=None,
                          accelerator="numpy")
    page = result.path.read_text(encoding="utf-8")
    assert "No margins" in page and "unstable" in page
    assert result.sections == ("design", "response", "effort", "margins", "provenance")
    assert "<td>a</td>" in page and "<td>damping</td>" in page  # Algorithm 2's tuning (eq 34)


def test_default_command_is_the_python_call(tmp_path):
    result = write_report(tmp_path / "r.html", basin_grid=None, margins=False, animation=False, accelerator="numpy")
    page = result.path.read_text(encoding="utf-8")
    assert "pvtol_design.outputs.report.write_report(" in page


@pytest.mark.parametrize(
    "kwargs, message",
    [({"path": "r.txt"}, "use .html"), ({"path": "missing/r.html"}, "does not exist"),
     ({"algorithm": 2, "poles": (-1, -1, -1, -1)}, "Algorithm 1 only"),
     ({"poles": (1, -1, -1, -1)}, "non-negative real part"), ({"basin_grid": (1, 5)}, "basin_grid")],
)
def test_bad_options_raise_and_write_nothing(tmp_path, kwargs, message):
    kwargs = dict(kwargs)
    path = tmp_path / kwargs.pop("path", "r.html")
    with pytest.raises(ValueError, match=message):
        write_report(path, animation=False, accelerator="numpy", **kwargs)
    assert os.listdir(tmp_path) == []


# --------------------------------------------------------------------------- the command


@pytest.fixture()
def main():
    import pvtol_design.cli.report  # noqa: F401  (registers the subcommand)
    from pvtol_design.cli import app as cli

    return cli.main


@pytest.mark.slow
def test_report_command_writes_the_page(main, tmp_path, capsys):
    out = tmp_path / "cli.html"
    code = main(["report", "--poles", "-1,-1,-2,-2", "--mass", "2", "--basin-grid", "5x5", "--max-frames", "6",
                 "--accelerator", "numpy", "--out", str(out), "--json"])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    summary = json.loads(captured.out)
    assert summary["path"] == str(out) and summary["size_bytes"] == out.stat().st_size
    assert summary["sections"] == list(SECTIONS)
    page = out.read_text(encoding="utf-8")
    assert "pvtol-design report --algorithm 1 --poles=-1,-1,-2,-2" in page
    assert "--mass=2" in page and "--basin-grid 5x5" in page


@pytest.mark.parametrize(
    "argv, message",
    [(["--out", "r.txt"], "unsupported file type"), (["--out", "missing/r.html"], "does not exist"),
     (["--algorithm", "2", "--poles", "-1,-1,-1,-1", "--out", "r.html"], "--poles does not apply"),
     (["--poles", "1,-1,-1,-1", "--out", "r.html"], "non-negative real part"),
     (["--x0", "1,2", "--out", "r.html"], "--x0 needs 6"), (["--basin-grid", "4", "--out", "r.html"], "N1xN2"),
     (["--mass", "-1", "--out", "r.html"], "mass"), ([], "--out"),
     (["--algorithm", "3", "--basin-grid", "400x400", "--out", "r.html"], "the limit is 10 minutes"),
     (["--max-frames", "1", "--out", "r.html"], "--max-frames must lie in 2..2400, got 1"),
     (["--max-frames", "2401", "--out", "r.html"], "--max-frames must lie in 2..2400, got 2401")],
)
def test_report_command_bad_input_is_one_line_and_exit_2(main, tmp_path, monkeypatch, capsys, argv, message):
    monkeypatch.chdir(tmp_path)
    code = main(["report", *argv])
    captured = capsys.readouterr()
    assert code == 2
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("pvtol-design: error: ") and message in lines[0]
    assert os.listdir(tmp_path) == []


@pytest.mark.slow
def test_report_command_in_a_subprocess(tmp_path):
    out = tmp_path / "sub.html"
    code = ("import sys, pvtol_design.cli.report; from pvtol_design.cli.app import main; "
            "sys.exit(main(sys.argv[1:]))")
    done = subprocess.run(
        [sys.executable, "-c", code, "report", "--algorithm", "lqr", "--no-basin", "--no-animation",
         "--accelerator", "numpy", "--out", str(out)],
        capture_output=True, text=True, timeout=300,
    )
    assert done.returncode == 0, done.stderr
    assert f"wrote {out}" in done.stdout
    assert "LQR on the hover linearization" in out.read_text(encoding="utf-8")


# --------------------------------------------------------------------------- a real browser

#: Injected at the start of <head> of a copy of the report (the report itself has no script):
#: records uncaught errors, console.error calls and failed resources, then, at the load event
#: (every image loaded or failed), each image's natural size, into a <pre id="probe"> element.
PROBE = """<script>
window.__problems = [];
window.addEventListener("error", function (e) {
  var where = e.target && e.target.tagName ? e.target.tagName : "script";
  window.__problems.push(where + ": " + (e.message || "failed to load"));
}, true);
var __consoleError = console.error;
console.error = function () { window.__problems.push("console.error: " + Array.from(arguments).join(" ")); };
window.addEventListener("load", function () {
  // synchronously at load: every image has loaded or failed by then (naturalWidth 0 when
  // broken); waiting for img.decode() promises raced chromium's virtual-time budget (a
  // flaky "probe did not run" under load)
  var images = Array.from(document.images);
  var probe = document.createElement("pre");
  probe.id = "probe";
  probe.textContent = JSON.stringify({
    problems: window.__problems,
    images: images.map(function (img) {
      return {alt: img.alt, complete: img.complete, width: img.naturalWidth, height: img.naturalHeight};
    })
  });
  document.body.appendChild(probe);
});
</script>"""


def find_chromium() -> str | None:
    for name in CHROMIUM_NAMES:
        found = shutil.which(name)
        if found:
            return found
    return None


def run_chromium(executable: str, profile: Path, *args: str) -> subprocess.CompletedProcess:
    command = [
        executable, "--headless", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
        "--hide-scrollbars", "--no-first-run", "--no-default-browser-check", "--disable-extensions",
        "--disable-background-networking", "--disable-sync", f"--user-data-dir={profile}",
        "--enable-logging=stderr", "--v=0", *args,
    ]
    return subprocess.run(command, capture_output=True, text=True, timeout=180)


def console_messages(stderr: str) -> list[str]:
    """Chromium's log lines of the page's console (``...:CONSOLE(12)] "message", source: ...``)."""
    return [line for line in stderr.splitlines() if re.search(r":CONSOLE[:(]\d*", line)]


@pytest.fixture(scope="module")
def chromium():
    executable = find_chromium()
    if executable is None:
        pytest.skip("no Chromium executable on the PATH (apt-get install chromium; .ci/run installs it)")
    return executable


def test_report_in_headless_chromium(report, chromium, tmp_path):
    """The page loads without console errors, every image decodes, and the screenshot is not blank."""
    from PIL import Image

    result, page = report
    profile = tmp_path / "profile"
    # 1. the report as it is: a screenshot and the console
    screenshot = tmp_path / "page.png"
    done = run_chromium(chromium, profile, "--window-size=1280,2400", f"--screenshot={screenshot}",
                        "--virtual-time-budget=10000", result.path.resolve().as_uri())
    assert screenshot.exists(), f"no screenshot; chromium said:\n{done.stderr[-3000:]}"
    assert console_messages(done.stderr) == []
    with Image.open(screenshot) as image:
        shot = np.asarray(image.convert("RGB"))
    assert shot.shape[:2] == (2400, 1280)
    inked = np.mean(np.any(shot < 240, axis=2))  # share of pixels that are not (nearly) white
    assert inked > 0.05, f"the screenshot is (nearly) blank: {inked:.1%} of the pixels drawn"
    assert len(np.unique(shot.reshape(-1, 3)[::97], axis=0)) > 50  # text, figures and colours, not one fill
    # 2. an instrumented copy: errors and the natural size of every image, dumped with the DOM
    probe_page = tmp_path / "probe.html"
    probe_page.write_text(page.replace("<head>\n", "<head>\n" + PROBE + "\n", 1), encoding="utf-8")
    for _ in range(3):  # a loaded machine can make chromium dump the DOM before the load event:
        # try again (a broken page still writes its probe, so this hides no fault of the page)
        done = run_chromium(chromium, profile, "--dump-dom", "--virtual-time-budget=10000", probe_page.resolve().as_uri())
        found = re.search(r'<pre id="probe">(.*?)</pre>', done.stdout, flags=re.S)
        if found:
            break
    assert found, f"the probe did not run; chromium said:\n{done.stderr[-3000:]}"
    probe = json.loads(html.unescape(found.group(1)))
    assert probe["problems"] == []
    assert console_messages(done.stderr) == []
    assert len(probe["images"]) == result.images == 4
    for image in probe["images"]:
        assert image["complete"] and image["width"] > 0 and image["height"] > 0, image


def test_the_browser_check_catches_a_broken_page(chromium, tmp_path):
    """The same checks fail on a page with a broken image and a script error (the test can fail)."""
    bad = tmp_path / "bad.html"
    bad.write_text("<!DOCTYPE html><html><head>\n" + PROBE + "\n<script>undefinedFunction();</script></head>"
                   '<body><img alt="broken" src="data:image/png;base64,AAAA"></body></html>', encoding="utf-8")
    done = run_chromium(chromium, tmp_path / "profile", "--dump-dom", "--virtual-time-budget=5000", bad.resolve().as_uri())
    probe = json.loads(html.unescape(re.search(r'<pre id="probe">(.*?)</pre>', done.stdout, flags=re.S).group(1)))
    assert any("undefinedFunction" in problem for problem in probe["problems"])
    assert probe["images"][0]["width"] == 0
    assert console_messages(done.stderr)
