"""The documentation site, checked like code (issue 21 item 3).

Builds ``docs/`` with the documented command (``python -m sphinx -W --keep-going -n -b html
docs OUT``: warnings are errors, nitpicky cross-references) into a temporary folder, or reuses
a built site given by ``PVTOL_DOCS_BUILD_DIR`` (the folder holding ``index.html``; CI builds it
once). Then: every public name has its reference page, with its Examples; the CLI reference
holds every option of every job; and headless Chromium opens the index, an API page, a
notebook page and the search page: no console errors, every image decodes, and a search for
``place_gains`` lists its page.

Slow: a cold build executes the notebooks (``docs/conf.py`` caches them in
``docs/_build/.jupyter_cache``, so a rebuild with unchanged notebooks takes well under a minute).
Chromium is Debian's ``chromium`` package (``.ci/run`` installs it); the browser tests are
skipped, with the reason, only when no Chromium can be found.
"""

from __future__ import annotations

import functools
import html
import http.server
import json
import os
import re
import shutil
import subprocess
import sys
import threading
from pathlib import Path

import pytest

import pvtol_design

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[1]
BUILD_DIR_ENV = "PVTOL_DOCS_BUILD_DIR"
CHROMIUM_NAMES = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable", "chrome")
#: The pages the browser opens (relative to the site's root).
PAGES = ("index.html", "api/generated/pvtol_design.place_gains.html", "notebooks/02_gain_design.html")

#: Injected at the start of <head> of a copy of a page (in the same folder, so its relative
#: links resolve): records uncaught errors, console.error and console.warn calls and failed
#: resources, and from the load event on (every image loaded or failed) keeps a
#: <pre id="probe"> element up to date with them and each image's natural size (the search
#: page fills its results after the load event).
PROBE = """<script>
window.__problems = [];
window.__loaded = false;
window.__report = function () {
  if (!window.__loaded) return;
  var probe = document.getElementById("probe");
  if (!probe) { probe = document.createElement("pre"); probe.id = "probe"; document.body.appendChild(probe); }
  probe.textContent = JSON.stringify({
    problems: window.__problems,
    images: Array.from(document.images).map(function (img) {
      return {src: img.src.slice(-80), complete: img.complete, width: img.naturalWidth, height: img.naturalHeight};
    })
  });
};
window.__problem = function (text) { window.__problems.push(text); window.__report(); };
window.addEventListener("error", function (e) {
  var where = e.target && e.target.tagName ? e.target.tagName : "script";
  window.__problem(where + ": " + (e.message || "failed to load " + (e.target.src || e.target.href)));
}, true);
window.addEventListener("unhandledrejection", function (e) { window.__problem("unhandled rejection: " + e.reason); });
console.error = function () { window.__problem("console.error: " + Array.from(arguments).join(" ")); };
console.warn = function () { window.__problem("console.warn: " + Array.from(arguments).join(" ")); };
window.addEventListener("load", function () { window.__loaded = true; window.__report(); });
</script>"""


def build_command(out: Path, doctrees: Path) -> list[str]:
    """The documented build command (getting started, docs/conf.py), into `out`."""
    return [sys.executable, "-m", "sphinx", "-W", "--keep-going", "-n", "-b", "html",
            "-d", str(doctrees), str(ROOT / "docs"), str(out)]


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> Path:
    """A built site in a folder of its own (probe pages are written into it)."""
    copy = tmp_path_factory.mktemp("site") / "html"
    given = os.environ.get(BUILD_DIR_ENV)
    if given:
        assert (Path(given) / "index.html").is_file(), f"{BUILD_DIR_ENV}={given} holds no index.html"
        shutil.copytree(given, copy)
        return copy
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in (str(ROOT), os.environ.get("PYTHONPATH", "")) if p))
    done = subprocess.run(build_command(copy, copy.parent / "doctrees"), cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=3000)
    assert done.returncode == 0, f"the docs build failed:\n{done.stdout[-3000:]}\n{done.stderr[-6000:]}"
    # -W already fails the build on a warning; this names it (the notebook kernels' own
    # "[IPKernelApp] WARNING | ..." lines are not Sphinx's)
    warnings = [line for line in done.stderr.splitlines() if re.search(r"(^|: )WARNING: ", line)]
    assert warnings == [], warnings
    return copy


def test_every_public_name_has_a_reference_page_with_its_examples(site):
    from test_public_api import documented_names, is_constant

    checked = set(documented_names())
    for name in pvtol_design.__all__:
        page = site / "api" / "generated" / f"pvtol_design.{name}.html"
        assert page.is_file(), f"{name} has no API reference page"
        text = page.read_text(encoding="utf-8")
        assert f'id="pvtol_design.{name}"' in text, f"{name}'s page does not document it"
        if name in checked:
            assert ">Examples<" in text and "&gt;&gt;&gt;" in text, f"{name}'s page shows no example"
        elif is_constant(name):
            from sphinx.pycode import ModuleAnalyzer
            from test_public_api import defining_module

            comment = " ".join(ModuleAnalyzer.for_module(defining_module(name)).find_attr_docs()[("", name)]).split()
            assert " ".join(comment[:4]) in html.unescape(re.sub(r"<[^>]+>|\s+", " ", text)), name
            assert "Defined in" in text, name
    overview = (site / "api" / "index.html").read_text(encoding="utf-8")
    for name in pvtol_design.__all__:
        assert f'href="generated/pvtol_design.{name}.html' in overview, f"the overview does not link {name}"


def test_the_cli_reference_has_every_option_of_every_job(site):
    from pvtol_design.cli.reference import job_names, parser

    text = html.unescape(re.sub(r"<[^>]+>", "", (site / "cli.html").read_text(encoding="utf-8")))
    for job in ("",) + job_names():
        heading = f"pvtol-design {job}".strip()
        assert heading in text, heading
        for action in parser(job)._actions:  # argparse keeps no public list of its actions
            for option in action.option_strings:
                if option.startswith("--"):
                    assert option in text, (job, option)


def test_the_cli_reference_shows_help_texts_as_written(site):
    page = (site / "cli.html").read_text(encoding="utf-8")
    pres = [html.unescape(re.sub(r"<[^>]+>", "", pre)) for pre in re.findall(r"<pre>(.*?)</pre>", page, flags=re.DOTALL)]
    assert any("pvtol-design --poles -1,-1,-1,-1" in pre and "exit status" in pre for pre in pres)  # the epilog
    assert "\u2013allow-unstable" not in page and "--allow-unstable" in html.unescape(page)  # no smart dashes


def test_the_model_page_shows_its_equations_as_mathml(site):
    text = (site / "model.html").read_text(encoding="utf-8")
    assert (
        text.count('<math xmlns="http://www.w3.org/1998/Math/MathML" display="block">') >= 4
    )  # eqs 1-3, eqs 4-6, the change of inputs, eq 25
    assert text.count('<math xmlns="http://www.w3.org/1998/Math/MathML">') >= 10  # inline
    assert not re.search(r"<script[^>]*mathjax", text, flags=re.IGNORECASE)  # nothing fetched from a CDN


def test_the_notebooks_are_rendered_with_their_outputs(site):
    for notebook in sorted((ROOT / "notebooks").glob("*.ipynb")):
        page = site / "notebooks" / f"{notebook.stem}.html"
        assert page.is_file(), notebook.name
        assert "cell_output" in page.read_text(encoding="utf-8"), f"{notebook.name} shows no output"


# --------------------------------------------------------------------------- a real browser


def find_chromium() -> str | None:
    return next((found for name in CHROMIUM_NAMES if (found := shutil.which(name))), None)


def run_chromium(executable: str, profile: Path, *args: str) -> subprocess.CompletedProcess:
    command = [
        executable, "--headless", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
        "--no-first-run", "--no-default-browser-check", "--disable-extensions",
        "--disable-background-networking", "--disable-sync", f"--user-data-dir={profile}",
        "--enable-logging=stderr", "--v=0", *args,
    ]
    return subprocess.run(command, capture_output=True, text=True, timeout=180)


def console_messages(stderr: str) -> list[str]:
    """Chromium's log lines of the page's console (``...:CONSOLE(12)] "message", source: ...``)."""
    return [line for line in stderr.splitlines() if re.search(r":CONSOLE[:(]\d*", line)]


def console_errors(stderr: str) -> list[str]:
    """The console lines of uncaught errors. Chromium's log does not tell console.log (the
    theme logs its colour mode and search focus) from console.error: those are read by the
    probe, which replaces console.error and console.warn."""
    return [line for line in console_messages(stderr) if "Uncaught" in line]


@pytest.fixture(scope="module")
def chromium():
    executable = find_chromium()
    if executable is None:
        pytest.skip("no Chromium executable on the PATH (apt-get install chromium; .ci/run installs it)")
    return executable


def base_dir(page: Path) -> Path:
    """The site's root folder above `page` (the one holding searchindex.js)."""
    return next(parent for parent in page.parents if (parent / "searchindex.js").is_file())


@pytest.fixture(scope="module")
def server(site):
    """The site over HTTP on 127.0.0.1 (as it is hosted: the search page fetches the pages it
    lists, which a browser refuses for file:// URLs), in a thread of this process."""
    handler = functools.partial(_QuietHandler, directory=str(site))
    httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=httpd.serve_forever, daemon=True)
    thread.start()
    yield f"http://127.0.0.1:{httpd.server_address[1]}/"
    httpd.shutdown()
    httpd.server_close()
    thread.join(timeout=10)


class _QuietHandler(http.server.SimpleHTTPRequestHandler):
    def log_message(self, format, *args):
        pass


def probe(chromium: str, page: Path, profile: Path, query: str = "", base: str | None = None) -> tuple[dict, list[str], str]:
    """Open an instrumented copy of `page` (next to it); its probe, console errors and DOM."""
    copy = page.with_name(f"_probe_{page.name}")
    text = page.read_text(encoding="utf-8")
    assert "<head>" in text, page
    copy.write_text(text.replace("<head>", "<head>\n" + PROBE, 1), encoding="utf-8")
    found = None
    for _ in range(3):  # a loaded machine can dump the DOM before the load event: try again
        url = (base + copy.relative_to(base_dir(copy)).as_posix()) if base else copy.as_uri()
        done = run_chromium(chromium, profile, "--dump-dom", "--virtual-time-budget=20000", url + query)
        found = re.search(r'<pre id="probe"[^>]*>(.*?)</pre>', done.stdout, flags=re.DOTALL)  # the theme adds tabindex
        if found:
            break
    assert found, f"the probe did not run on {page.name}; chromium said:\n{done.stderr[-3000:]}"
    return json.loads(html.unescape(found.group(1))), console_errors(done.stderr), done.stdout


@pytest.mark.parametrize("page", PAGES)
def test_the_page_loads_without_errors_and_its_images_decode(site, server, chromium, tmp_path, page):
    result, console, _ = probe(chromium, site / page, tmp_path / "profile", base=server)
    assert result["problems"] == [], result["problems"]
    assert console == [], console
    images = result["images"]
    if page != PAGES[1]:  # the index shows the paper figure, the notebook its plots
        assert images, f"{page} has no image"
    for image in images:
        assert image["complete"] and image["width"] > 0 and image["height"] > 0, image


def test_a_search_for_place_gains_lists_its_page(site, server, chromium, tmp_path):
    dom = ""
    for _ in range(3):  # the results appear once searchindex.js has loaded and the query ran
        result, console, dom = probe(chromium, site / "search.html", tmp_path / "profile", "?q=place_gains", base=server)
        if "pvtol_design.place_gains.html" in dom:
            break
    assert result["problems"] == [] and console == [], (result["problems"], console)
    results = re.search(r'<div id="search-results".*', dom, flags=re.DOTALL)
    assert results, "the search page has no results element"
    links = re.findall(r'<a href="([^"]+)"', results.group(0).split("</ul>", 1)[0])
    assert any(link.startswith("api/generated/pvtol_design.place_gains.html") for link in links), links[:10]


def test_the_probe_catches_a_broken_image(site, server, chromium, tmp_path):
    """The checks can fail: a copy of the index with a broken image and a script error."""
    bad = site / "broken.html"
    text = (site / "index.html").read_text(encoding="utf-8")
    bad.write_text(text.replace("</body>", '<img alt="broken" src="_images/missing.png">'
                                "<script>undefinedFunction();</script></body>", 1), encoding="utf-8")
    result, console, _ = probe(chromium, bad, tmp_path / "profile", base=server)
    assert any("undefinedFunction" in p for p in result["problems"]), result
    assert any(image["width"] == 0 for image in result["images"])
