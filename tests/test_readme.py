"""The README checked against the code (issue 17): every dotted name resolves, every quoted
command transcript is what the command prints, the Python API block's commented results are
what it returns, and the tables the README copies from the code are the code's.

Transcripts (code blocks whose lines start with ``$ ``) are run the way a fresh install runs
them: ``python -m pvtol_design`` in a new empty folder, with a new empty compile cache (so the
default ``--accelerator auto`` picks what it picks on a first run: numpy for single paper
runs) and no background compile. Only stdout is compared (stderr carries compile notices
and warnings that depend on the cache); every command must exit 0. The comparison
(`match_transcript`):

- text is exact up to whitespace (a run of spaces or line breaks matches any other, so a
  wrapped line may wrap elsewhere); ``...`` in the quoted text matches any output;
- a number matches when it is the printed one rounded to the quoted digits (within half a
  unit of its last quoted digit: the README may quote fewer digits), equal when both have as
  many digits, or within the block's stated tolerance (`TOLERANCES`, each justified there).

To re-sync the README after a change of output, print every transcript as the commands
print it now and paste what changed::

    python tests/test_readme.py --update        # all transcripts
    python tests/test_readme.py --update poles  # those whose commands contain "poles"
"""

from __future__ import annotations

import ast
import importlib
import math
import os
import re
import subprocess
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"

#: Modules a dotted name in the README may belong to without being ours.
EXTERNAL = {"control", "os", "concurrent", "math", "np", "numpy", "scipy", "sympy", "numba", "dask"}
#: Endings that make a dotted backtick span a file name, not a Python name.
FILE_ENDINGS = {"py", "md", "ipynb", "png", "pdf", "gif", "mp4", "csv", "html", "h", "c", "json", "toml"}
#: Where a dotted name without the package prefix may live (the README writes
#: `simulation.open_air.fly`, `fast.fuse`, `Wind.block` in the sections of their stage).
STAGES = ("", "model.", "controllers.", "simulation.", "analysis.", "outputs.", "cli.")

NUMBER = r"[-+]?(?:\d+\.\d*|\.\d+|\d+)(?:[eE][-+]?\d+)?"


# --------------------------------------------------------------------------- README parsing


@dataclass
class Block:
    """A fenced code block: its info string, its lines (dedented to the fence) and where it starts."""

    info: str
    lines: list[str]
    line_number: int


def code_blocks(text: str) -> list[Block]:
    """Every fenced code block of `text`, indented fences (inside list items) included."""
    blocks, current, indent = [], None, 0
    for number, line in enumerate(text.splitlines(), 1):
        stripped = line.strip()
        if current is None and stripped.startswith("```"):
            current, indent = Block(stripped[3:].strip(), [], number), len(line) - len(line.lstrip())
        elif current is not None and stripped == "```":
            blocks.append(current)
            current = None
        elif current is not None:
            current.lines.append(line[indent:] if line[:indent].strip() == "" else line)
    return blocks


@dataclass
class Command:
    """One ``$ command`` of a transcript and the output the README quotes for it."""

    command: str
    expected: str
    line_number: int


@dataclass
class Transcript:
    commands: list[Command]
    line_number: int
    tolerances: list[tuple[str, float, float]] = field(default_factory=list)

    @property
    def name(self) -> str:
        return self.commands[0].command.split("#")[0].strip()


#: Stated tolerances beyond the rounding of the quoted digits, by a regular expression on the
#: transcript's first command, then on a quoted output line (the first that matches): (relative,
#: absolute).
TOLERANCES: dict[str, list[tuple[str, float, float]]] = {
    # The scattered eigenvalues of the 4-fold root at -1: A + B k is defective, so a rounding
    # perturbation delta = eps ||A + B k|| (~ 2.2e-16 * 12) moves them by ~ delta^(1/4) = 2.3e-4,
    # in a direction that depends on the LAPACK build (measured on two builds: 1.9e-4 and
    # 2.2e-4). Any two builds agree within 2 x 4 x 2.3e-4 ~ 2e-3.
    r"--poles -1,-1,-1,-1$": [(r"j$", 0.0, 2e-3)],
    # Integrated values: two correct builds (numpy and numba paths, other libm) differ by
    # rounding amplified by the adaptive RK45, bounded by its error control, rtol 1e-9 and
    # atol 1e-11 (measured numpy vs numba: t_diverged 5e-11 relative). Except the CSV rows:
    # they are the shortest text of each float, quoted as the fresh-install (numpy) path
    # prints them, and compared exactly, so that the README cannot quote the numba path's
    # digits (they differ by up to 1.3e-14 relative, tau being a difference of larger terms);
    # another libm may need `--update`.
    r"^pvtol-design simulate": [(r"^[-+0-9.,e]+$", 0.0, 0.0), (r"", 1e-9, 1e-11)],
}


def transcripts(text: str | None = None) -> list[Transcript]:
    """The README's transcripts: blocks with lines starting with ``$ ``, split into commands."""
    text = README.read_text() if text is None else text
    out = []
    for block in code_blocks(text):
        if not any(line.startswith("$ ") for line in block.lines):
            continue
        commands: list[Command] = []
        for offset, line in enumerate(block.lines, 1):
            if line.startswith("$ "):
                commands.append(Command(line[2:], "", block.line_number + offset))
            else:
                assert commands, f"README line {block.line_number}: output before the first command"
                commands[-1].expected += line + "\n"
        transcript = Transcript(commands, block.line_number)
        for pattern, tolerances in TOLERANCES.items():
            if re.search(pattern, transcript.name):
                transcript.tolerances += tolerances
        out.append(transcript)
    return out


# --------------------------------------------------------------------------- comparison


def _last_digit_unit(text: str) -> float:
    """One unit of the last digit of a quoted number: 0.00021772 -> 1e-8, 2.1e-12 -> 1e-13, 8 -> 1."""
    mantissa, _, exponent = text.lower().partition("e")
    decimals = len(mantissa.partition(".")[2])
    return 10.0 ** (int(exponent or 0) - decimals)


def _pattern(quoted: str, tolerances: list[tuple[str, float, float]]):
    """A regular expression for `quoted` with a group per number, and each group's tolerance."""
    parts, allowed = [], []
    token = re.compile(rf"(\.\.\.)|(\s+)|({NUMBER})|(.)", re.S)
    lines = quoted.split("\n")
    line_of = [i for i, line in enumerate(lines) for _ in range(len(line) + 1)]
    for m in token.finditer(quoted):
        if m.group(1):
            parts.append(r".*?")
        elif m.group(2):
            parts.append(r"\s+")
        elif m.group(3):
            parts.append(f"({NUMBER})")
            line = lines[line_of[m.start()]]
            rel, abs_ = next(((r, a) for p, r, a in tolerances if re.search(p, line)), (0.0, 0.0))  # first match
            allowed.append((m.group(3), rel, abs_))
        else:
            parts.append(re.escape(m.group(4)))
    return re.compile("".join(parts), re.S), allowed


def match_transcript(quoted: str, actual: str, tolerances: list[tuple[str, float, float]] = ()) -> str | None:
    """None when `actual` output matches the `quoted` text (module docstring), else why not."""
    pattern, allowed = _pattern(quoted.strip(), list(tolerances))
    m = pattern.fullmatch(actual.strip())
    if m is None:
        return "the text differs (beyond numbers, whitespace and ...)"
    for (text, rel, abs_), got in zip(allowed, m.groups(), strict=False):
        want, value = float(text), float(got)
        unit = _last_digit_unit(text)
        rounding = 0.5 * unit * (1 + 1e-12) if unit > _last_digit_unit(got) else 0.0
        if not abs(value - want) <= max(rounding, rel * abs(value) + abs_):
            return f"quoted {text}, printed {got}"
    return None


# --------------------------------------------------------------------------- running


def run_command(command: str, cwd: Path, env: dict[str, str]) -> subprocess.CompletedProcess:
    """Run a README command line in bash, ``pvtol-design`` as ``python -m pvtol_design``."""
    line = re.sub(r"^pvtol-design\b", f"{sys.executable} -m pvtol_design", command)
    for word in line.split():  # output folders of the README's paths (docs/figures/...)
        if "/" in word and not word.startswith(("-", "/")) and not (cwd / word).exists():
            (cwd / word).parent.mkdir(parents=True, exist_ok=True)
    return subprocess.run(["bash", "-c", line], cwd=cwd, env=env, capture_output=True, text=True, timeout=900)


def fresh_install_env(cache: Path) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("PVTOL_DESIGN_")}
    env.update(PYTHONPATH=str(ROOT), PVTOL_DESIGN_CACHE_DIR=str(cache), PVTOL_DESIGN_BACKGROUND_COMPILE="0",
               MPLBACKEND="Agg")
    return env


def run_transcript(transcript: Transcript) -> list[tuple[Command, subprocess.CompletedProcess]]:
    """Each command of `transcript` run in one new folder with one new, empty compile cache."""
    with tempfile.TemporaryDirectory(prefix="pvtol-readme-") as tmp:
        work, cache = Path(tmp) / "work", Path(tmp) / "cache"
        work.mkdir()
        cache.mkdir()
        env = fresh_install_env(cache)
        return [(c, run_command(c.command, work, env)) for c in transcript.commands]


def main(argv: list[str]) -> int:
    """``--update [WORD]``: print the transcripts as the commands print them now."""
    if not argv or argv[0] != "--update":
        print(__doc__)
        return 2
    for transcript in transcripts():
        if len(argv) > 1 and not any(argv[1] in c.command for c in transcript.commands):
            continue
        print(f"--- README line {transcript.line_number}")
        for command, done in run_transcript(transcript):
            print(f"$ {command.command}")
            print(done.stdout, end="")
            if done.returncode != 0:
                print(f"(exit status {done.returncode}; stderr: {done.stderr.strip()})")
            verdict = match_transcript(command.expected, done.stdout, transcript.tolerances)
            print(f"--- {'matches the README' if verdict is None else 'DIFFERS from the README: ' + verdict}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))


# --------------------------------------------------------------------------- tests

import numpy as np  # noqa: E402
import pytest  # noqa: E402

#: Transcripts that take over ~20 s on the 2-core machine.
SLOW = ("montecarlo",)


def _transcript_params():
    for t in transcripts():
        marks = [pytest.mark.slow] if any(word in t.name for word in SLOW) else []
        yield pytest.param(t, id=t.name[:70], marks=marks)


@pytest.mark.parametrize("transcript", list(_transcript_params()))
def test_transcript_is_what_the_command_prints(transcript):
    for command, done in run_transcript(transcript):
        where = f"README line {command.line_number}: $ {command.command}"
        assert done.returncode == 0, f"{where}\nexit status {done.returncode}\n{done.stderr}"
        verdict = match_transcript(command.expected, done.stdout, transcript.tolerances)
        assert verdict is None, f"{where}\n{verdict}\nprinted:\n{done.stdout}"


def test_readme_has_the_transcripts_this_file_knows():
    names = [t.name for t in transcripts()]
    assert "pvtol-design --poles -1,-1,-1,-1" in names
    assert any(n.startswith("pvtol-design simulate --algorithm 1 --plot") for n in names)
    assert any("--process-psd" in n for n in names)
    assert len(names) >= 5


# --- the comparison itself, on texts whose verdict is known

@pytest.mark.parametrize("quoted, actual, ok", [
    ("k1 = 8\nk2 = 8", "k1 = 8\nk2 = 8", True),
    ("k1 = 8\nk2 = 8", "k1 = 8\nk2 = 9", False),           # a wrong number
    ("k1 = 8", "k1 = 8.6", False),                         # more digits printed than quoted
    ("k1 = 8", "k1 = 8.0", True),
    ("x 0.98264", "x 0.982637", True),                     # fewer digits quoted, rounded
    ("x 0.98263", "x 0.982637", False),                    # ... wrongly rounded
    ("x 0.982636", "x 0.982637", False),                   # as many digits: equal
    ("gain 1.2e-10", "gain 1.24e-10", True),
    ("gain 1.2e-10", "gain 1.4e-10", False),
    ("status ok", "status diverged", False),               # text is exact
    ("a  b\nc", "a b c", True),                            # whitespace is not
    ('{"a": 1, ..., "c": 3, ...}', '{"a": 1, "b": 2, "c": 3, "d": 4}', True),
    ('{"a": 1, ..., "c": 3, ...}', '{"a": 1, "b": 2, "c": 4, "d": 4}', False),
    ("", "anything", False),                               # no quoted output: none printed
    ("...", "anything\nat all", True),
])
def test_match_transcript_verdicts(quoted, actual, ok):
    assert (match_transcript(quoted, actual) is None) == ok


def test_match_transcript_line_tolerances():
    quoted = "k1 = 8\n  -1.00022 - 0.00021772j\n"
    tol = TOLERANCES[r"--poles -1,-1,-1,-1$"]
    assert match_transcript(quoted, "k1 = 8\n  -1.00019 - 0.000185396j\n", tol) is None
    assert match_transcript(quoted, "k1 = 8\n  -1.01 - 0.000185396j\n", tol) is not None
    assert match_transcript(quoted, "k1 = 9\n  -1.00022 - 0.00021772j\n", tol) is not None  # not on the gains


def test_last_digit_unit():
    assert [_last_digit_unit(t) for t in ("8", "0.00021772", "2.1e-12", "1.5E3", "-3.0")] == pytest.approx(
        [1.0, 1e-8, 1e-13, 100.0, 0.1])


# --- dotted names

def _backtick_spans(text: str) -> list[str]:
    """Inline code spans (one may wrap onto the next line), fenced blocks left out."""
    prose = "\n".join(line for line in _outside_fences(text))
    return [" ".join(span.split()) for span in re.findall(r"`([^`]+)`", prose)]


def _outside_fences(text: str):
    inside = False
    for line in text.splitlines():
        if line.strip().startswith("```"):
            inside = not inside
        elif not inside:
            yield line


def package_names(text: str) -> set[str]:
    """Every ``pvtol_design.a.b`` in the README (prose, backticks, code blocks)."""
    return set(re.findall(r"\bpvtol_design(?:\.[A-Za-z_]\w*)+", text))


def stage_names(text: str) -> set[str]:
    """Backtick spans that are dotted Python names of ours without the package prefix."""
    out = set()
    for span in _backtick_spans(text):
        m = re.fullmatch(r"([A-Za-z_]\w*(?:\.[A-Za-z_]\w*)+)(\(.*\))?", span.strip())
        if not m or span.startswith("pvtol_design"):
            continue
        name = m.group(1)
        if name.split(".")[0] in EXTERNAL or name.rsplit(".", 1)[1] in FILE_ENDINGS:
            continue
        out.add(name)
    return out


def resolve(dotted: str):
    """The object `dotted` names: the longest importable module prefix, then attributes."""
    parts = dotted.split(".")
    for cut in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:cut]))
        except ModuleNotFoundError:
            continue
        for attr in parts[cut:]:
            obj = getattr(obj, attr)
        return obj
    raise ModuleNotFoundError(dotted)


@pytest.mark.parametrize("name", sorted(package_names(README.read_text())))
def test_every_package_name_in_the_readme_resolves(name):
    try:
        resolve(name)
    except (ImportError, AttributeError) as exc:
        pytest.fail(f"README names {name}, which does not resolve: {exc}")


def _modules() -> list[str]:
    """Every module of the package, as a prefix ("model.environment.") for a relative name."""
    import pkgutil

    import pvtol_design

    names = [m.name for m in pkgutil.walk_packages(pvtol_design.__path__, "pvtol_design.")]
    # not __main__ (importing it runs the command line) nor private modules
    return [n.removeprefix("pvtol_design.") + "." for n in names if not n.rsplit(".", 1)[1].startswith("_")]


@pytest.mark.parametrize("name", sorted(stage_names(README.read_text())))
def test_every_stage_relative_name_in_the_readme_resolves(name):
    """A name the README writes relative to its section's stage (`fast.fuse`) or module
    (`Wind.block`, in the section on `model.environment`) is one of ours."""
    for prefix in (*STAGES, *_modules()):
        try:
            resolve(f"pvtol_design.{prefix}{name}")
            return
        except (ImportError, AttributeError):
            continue
    pytest.fail(f"README names `{name}`, found in no stage or module of pvtol_design")


def test_name_finders_see_the_names_and_reject_wrong_ones():
    text = ("see `pvtol_design.metrics`, `fast.fuse(loop, hold=...)`, `control.dlqe`, `math.h`, "
            "and python -m pvtol_design.model.generate\n")
    assert package_names(text) == {"pvtol_design.metrics", "pvtol_design.model.generate"}
    assert stage_names(text) == {"fast.fuse"}
    with pytest.raises((ImportError, AttributeError)):
        resolve("pvtol_design.metrics")
    with pytest.raises((ImportError, AttributeError)):
        resolve("pvtol_design.design.design")
    assert resolve("pvtol_design.controllers.design.design").__name__ == "design"


# --- the Python API block

def _python_block() -> Block:
    (block,) = [b for b in code_blocks(README.read_text()) if b.info == "python"]
    return block


def _commented_literal(comment: str):
    """The Python literal a result comment starts with (``(8.0, ...)``, ``{'k1': 8} (sympy)``), or None."""
    for end in range(len(comment), 0, -1):
        try:
            return ast.literal_eval(comment[:end].strip())
        except (ValueError, SyntaxError, MemoryError, RecursionError):
            continue
    return None


def test_python_api_block_runs_and_returns_its_commented_results():
    source = "\n".join(_python_block().lines)
    namespace: dict = {}
    checked = 0
    for node in ast.parse(source).body:
        line = source.splitlines()[node.lineno - 1]
        code = ast.Module(body=[node], type_ignores=[])
        if isinstance(node, ast.Expr):
            value = eval(compile(ast.Expression(node.value), "README", "eval"), namespace)
        else:
            exec(compile(code, "README", "exec"), namespace)
            continue
        comment = line.partition("#")[2]
        expected = _commented_literal(comment) if comment.strip()[:1] in "([{" else None
        if expected is None:
            continue
        checked += 1
        if isinstance(expected, dict):
            assert {k: float(v) for k, v in value.items()} == expected, line
            assert all(type(v).__module__.startswith("sympy") for v in value.values()), "(sympy): exact numbers"
        else:
            # pole placement on integer data: the gains are exact integers up to a few ulps
            np.testing.assert_allclose(value, expected, rtol=1e-12, atol=0, err_msg=line)
    assert checked == 2
    # the comments that are words: shapes, the model's fields, the polynomial's symbols
    shapes = re.search(r"# (\d+)x(\d+) and (\d+)x(\d+)", source).groups()
    assert (namespace["A"].shape, namespace["B"].shape) == ((int(shapes[0]), int(shapes[1])), (int(shapes[2]), int(shapes[3])))
    for name in re.search(r"# (states, inputs, params, rhs)", source).group(1).split(", "):
        assert getattr(namespace["model"], name) is not None
    import sympy

    poly = namespace["closed_loop_polynomial"](namespace["model"])
    assert isinstance(poly, sympy.Poly) and [str(g) for g in poly.gens] == ["s"]
    names = {str(s) for s in poly.free_symbols}
    assert {"k1", "k2", "k3", "k4", "m", "g", "I", "l"} <= names, names


def test_python_result_comments_are_found():
    assert _commented_literal(" {'k1': 8, 'k2': 8} (sympy)") == {"k1": 8, "k2": 8}
    assert _commented_literal(" (8.0, 8.0, 1.0, 4.0)") == (8.0, 8.0, 1.0, 4.0)


# --- text the README copies from the code

def _normalized(text: str) -> str:
    return " ".join(text.replace("``", "`").split())


def test_metrics_section_is_the_docstring_definitions():
    from pvtol_design.analysis import metrics

    definitions = metrics.__doc__.split("Definitions\n-----------\n", 1)[1]
    readme = README.read_text()
    section = readme[readme.index("## Metrics"):readme.index("## Table 1")]
    assert "`pvtol_design.analysis.metrics`" in section
    assert _normalized(definitions) in _normalized(section)


def _readme_table(header: str) -> list[str]:
    lines = README.read_text().splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith(header))
    end = next(i for i in range(start, len(lines)) if not lines[i].startswith("|"))
    return lines[start:end]


@pytest.mark.slow
def test_table1_is_what_make_figures_prints():
    table = _docs_module("make_figures").table1_markdown()
    readme = README.read_text()
    assert table.strip() in readme, "python docs/make_figures.py prints another Table 1 than the README's"


# --- the RMS table: its rows are the CLI's noise Monte Carlo

#: The CLI options of each case of `analysis.open_air.standard_cases`, as the README says.
CASE_OPTIONS = {
    "gust, true state": ["--gust", "0.05,1"],
    "noise, kf": ["--noise", "0.01,0.01,0.005", "--estimator", "kf", "--process-psd", "0.005001,0.005001,1e-6"],
    "noise, ekf": ["--noise", "0.01,0.01,0.005", "--estimator", "ekf", "--process-psd", "0.005001,0.005001,1e-6"],
    "gust + noise, kf": ["--gust", "0.05,1", "--noise", "0.01,0.01,0.005", "--estimator", "kf"],
    "gust + noise, ekf": ["--gust", "0.05,1", "--noise", "0.01,0.01,0.005", "--estimator", "ekf"],
}


def test_process_psd_of_the_readme_is_the_table_cases():
    """The README's --process-psd is the standard cases' filter PSD (gust 2 sigma^2 T plus 1e-6),
    written out here from the Ornstein-Uhlenbeck formula, not read from the code."""
    sigma, t_corr, floor = 0.05, 1.0, 1e-6
    psd = (2 * sigma**2 * t_corr + floor, 2 * sigma**2 * t_corr + floor, floor)
    given = tuple(float(v) for v in CASE_OPTIONS["noise, kf"][-1].split(","))
    assert given == pytest.approx(psd, rel=1e-15)
    assert f"--process-psd\n{CASE_OPTIONS['noise, kf'][-1]}" in README.read_text() or \
        f"--process-psd {CASE_OPTIONS['noise, kf'][-1]}" in README.read_text()


def test_short_rms_rows_equal_the_cli_noise_montecarlo(capsys):
    """Every case of the RMS table, shortened (2 seeds, 3 s), from `rms_table` and from
    ``pvtol-design montecarlo --json`` with the options the README gives: the same flights
    (run i of seed s depends only on (s, i)), so the means agree to rounding."""
    import json

    from pvtol_design.analysis.open_air import rms_table
    from pvtol_design.cli import app as cli

    rows = rms_table(controllers=("1",), n_runs=2, t_final=3.0)
    assert [r["case"] for r in rows] == list(CASE_OPTIONS)
    for row in rows:
        argv = ["montecarlo", "--algorithm", "1", "--n", "2", "--t-final", "3", "--json", *CASE_OPTIONS[row["case"]]]
        assert cli.main(argv) == 0
        got = json.loads(capsys.readouterr().out)["rms"]
        keys = [k for k in row if k.startswith(("rms_", "est_rms_"))]
        assert sorted(keys) == sorted(got), row["case"]
        for key in keys:
            # the same flights, but the CLI's PSD is the decimal 0.005001 and the table's
            # 2 sigma^2 T + 1e-6 in floating point (an ulp apart): the filters' gains differ by
            # rounding, and the RMS values by 1.8e-13 relative (measured); 1e-12 allows that
            assert got[key]["mean"] == pytest.approx(row[key], rel=1e-12, abs=0), (row["case"], key)


def test_readme_rms_row_is_its_transcript_rounded():
    """The table's row "1 | noise, kf" is the quoted montecarlo output rounded to 3 digits."""
    (transcript,) = [t for t in transcripts() if "--process-psd" in t.name]
    means = [
        float(m)
        for m in re.findall(rf"^  (?:deviation|estimation error) \w+\s+({NUMBER})", transcript.commands[0].expected, re.M)
    ]
    row = next(line for line in _readme_table("| controller | case |") if line.startswith("| 1 | noise, kf |"))
    cells = [c.strip() for c in row.strip("|").split("|")][3:]
    assert len(means) == 6 and len(cells) == 6
    for cell, mean in zip(cells, means, strict=False):
        assert float(cell) == float(f"{mean:.3g}"), (cell, mean)


# --- --process-psd: validated, passed through

@pytest.mark.parametrize("value, message", [
    ("-1,1,1", "must be > 0"),
    ("0,1e-6,1e-6", "must be > 0"),
    ("nan,1,1", "must be finite"),
    ("1,1", "takes 3 comma-separated numbers"),
    ("1,x,1", "not a number"),
    ("1e30,1,1", "beyond"),
])
def test_process_psd_bad_values_are_one_line_exit_2(value, message):
    done = subprocess.run([sys.executable, "-m", "pvtol_design", "simulate", "--algorithm", "1", "--noise",
                           "0.01,0.01,0.005", "--estimator", "kf", "--process-psd", value],
                          cwd=ROOT, env={**os.environ, "PYTHONPATH": str(ROOT)}, capture_output=True, text=True)
    assert done.returncode == 2 and done.stdout == ""
    assert done.stderr.count("\n") == 1 and "--process-psd" in done.stderr and message in done.stderr, done.stderr


@pytest.mark.parametrize("argv", [
    ["simulate", "--algorithm", "1"],
    ["simulate", "--algorithm", "1", "--wind", "0.1,0"],
    ["simulate", "--algorithm", "1", "--gust", "0.05,1"],
    ["montecarlo", "--algorithm", "1", "--n", "2", "--gust", "0.05,1"],
])
def test_process_psd_without_a_filter_is_refused(argv, capsys):
    from pvtol_design.cli import app as cli

    assert cli.main([*argv, "--process-psd", "1,1,1"]) == 2
    err = capsys.readouterr().err
    assert "--process-psd" in err and "--estimator kf or ekf" in err


def test_process_psd_reaches_the_filter_and_the_default_is_unchanged():
    """The Conditions the CLI builds: the PSD given, or None (the flight's default) without it;
    and the filter that flight designs from it has Qc = G W G' with W the given PSD."""
    import argparse

    from pvtol_design import PVTOLParams
    from pvtol_design.cli import open_air_options as air
    from pvtol_design.simulation.open_air import make_estimator

    def args(**extra):
        base = dict(drag=None, wind=None, gust=None, noise="0.01,0.01,0.005", estimator="kf", process_psd=None, seed=0)
        return argparse.Namespace(**{**base, **extra})

    assert air.conditions_from_args(args()).process_psd is None
    conditions = air.conditions_from_args(args(process_psd="2e-3,3e-3,5e-6"))
    assert conditions.process_psd == (2e-3, 3e-3, 5e-6)
    kf = make_estimator(conditions, PVTOLParams())
    # d_x, d_y are forces on x'', y'' (1/m), d_tau a torque on theta'' (1/I): with m = I = 1 the
    # rows xdot, ydot, thetadot of Qc hold the three PSDs
    qc = np.asarray(kf.Qc)
    np.testing.assert_allclose(np.diag(qc)[[1, 3, 5]], [2e-3, 3e-3, 5e-6], rtol=1e-14)
    assert air.describe(args(process_psd="2e-3,3e-3,5e-6"))["process_psd"] == [2e-3, 3e-3, 5e-6]
    assert "process_psd" not in air.describe(args())
    assert "process PSD 0.002,0.003,5e-06" in air.describe_line(air.describe(args(process_psd="2e-3,3e-3,5e-6")))


# --- the margins table: what `pvtol-design margins --json` measures

_MARGIN_ALGORITHMS = {"Algorithm 1": "1", "Algorithm 3": "3", "LQR (Q = I, R = I)": "lqr", "tracking (about hover)": "tracking"}


def _quoted_matches(text: str, value) -> bool:
    """Whether `value` rounds to the quoted `text` (half a unit of its last digit; inf for None)."""
    if text == "inf":
        return value is None or value == math.inf
    return value is not None and abs(float(text) - value) <= 0.5 * _last_digit_unit(text) * (1 + 1e-12)


def _margin_cells(line: str) -> dict[str, str]:
    cells = [c.strip() for c in line.strip("|").split("|")]
    m = re.fullmatch(rf"\[({NUMBER}), (inf|{NUMBER})\)", cells[2])
    p = re.fullmatch(rf"({NUMBER}) deg \(({NUMBER}) rad/s\)", cells[3])
    d = re.fullmatch(rf"\[({NUMBER}), ({NUMBER})\], \+-({NUMBER}) deg", cells[5])
    assert m and p and d and cells[4].endswith(" s"), line
    return {"controller": cells[0], "loop": cells[1], "gain_low": m[1], "gain_high": m[2], "phase_deg": p[1],
            "crossover_frequency": p[2], "delay": cells[4][:-2], "disk gain_low": d[1], "disk gain_high": d[2],
            "disk phase_deg": d[3]}


def test_margins_table_is_what_the_margins_command_prints(capsys):
    import json

    from pvtol_design.cli import app as cli

    rows = [_margin_cells(line) for line in _readme_table("| controller | loop | gain range")[2:]]
    assert [r["controller"] for r in rows] == [name for name in _MARGIN_ALGORITHMS for _ in "ft"]
    measured = {}
    for name, algorithm in _MARGIN_ALGORITHMS.items():
        assert cli.main(["margins", "--algorithm", algorithm, "--json"]) == 0
        measured[name] = {c["channel"]: c for c in json.loads(capsys.readouterr().out)["inputs"]}
    wrong = []
    for row in rows:
        got = measured[row["controller"]][row["loop"]]
        for key, text in row.items():
            if key in ("controller", "loop"):
                continue
            value = got["disk"][key.split()[1]] if key.startswith("disk") else got[key]
            if not _quoted_matches(text, value):
                wrong.append(f"{row['controller']}, {row['loop']}: {key} quoted {text}, measured {value}")
    assert not wrong, "\n".join(wrong)


def test_algorithm2_has_no_margins_as_the_readme_says(capsys):
    import json

    from pvtol_design.cli import app as cli

    quoted = re.search(rf"unstable \(poles ({NUMBER}) \+- ({NUMBER})j\)", README.read_text())
    assert cli.main(["margins", "--algorithm", "2", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["stable"] is False and d["inputs"] == []
    unstable = [complex(*p) for p in d["closed_loop_poles"] if p[0] > 0]
    assert len(unstable) == 2
    for pole in unstable:
        assert _quoted_matches(quoted[1], pole.real) and _quoted_matches(quoted[2], abs(pole.imag))


# --- the wind-offset table: what docs/open_air_tables.py prints

def _docs_module(name: str):
    sys.path.insert(0, str(ROOT / "docs"))
    try:
        return importlib.import_module(name)
    finally:
        sys.path.remove(str(ROOT / "docs"))


@pytest.mark.slow
def test_wind_offset_table_is_what_open_air_tables_prints():
    """Ten wind runs (about 100 s on the shared 2-core machine). Entries below 1e-8 (y - y_d
    ~ 1e-12 to 1e-14, a drift ~ 1e-9, the tracking flat point ~ 1e-10) are integration noise
    of rtol 1e-9 / atol 1e-11 runs up to 1500 s long, and their digits differ between the
    numpy and numba paths (measured: -4.3e-14 against -3.2e-14): compared to 1e-8 absolute;
    every other entry as printed (equal digits)."""
    table = _docs_module("open_air_tables").offset_table()
    verdict = match_transcript("\n".join(_readme_table("| d_x [N] | controller |")), table, [("", 0.0, 1e-8)])
    assert verdict is None, f"{verdict}\nprinted:\n{table}"


# --- the JSON keys the README lists

def _listed_keys(start: str, end: str) -> list[str]:
    text = README.read_text()
    i = text.index(start) + len(start)
    return [k for k in _backtick_spans(text[i:text.index(end, i)]) if re.fullmatch(r"[a-z_]+", k)]


@pytest.mark.parametrize("argv, start, end", [
    (["--poles", "-1,-1,-1,-1", "--json"], "`--json` prints one JSON object (", ")"),
    (["simulate", "--algorithm", "1", "--t-final", "1", "--json"], "`--json`: the summary as one JSON object:", "A run"),
])
def test_json_keys_the_readme_lists_are_printed(argv, start, end, capsys):
    import json

    from pvtol_design.cli import app as cli

    keys = _listed_keys(start, end)
    assert len(keys) >= 5, keys
    assert cli.main(argv) == 0
    printed = json.loads(capsys.readouterr().out)
    assert set(keys) <= set(printed), sorted(set(keys) - set(printed))


# --- the first two commands: the console script, the extras, .ci/run

def test_first_two_commands_name_what_the_project_declares():
    import tomllib

    text = README.read_text()
    first, second = [line for line in code_blocks(text)[0].lines if line.strip()][:2]
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    # the console script of the first command is the CLI's (main, exiting with its status)
    script = first.split("&& ")[-1].split()[0]
    module, _, function = project["scripts"][script].partition(":")
    from pvtol_design.cli import app

    assert getattr(importlib.import_module(module), function) is app.console
    # every extra the README installs is declared
    extras = set(re.findall(r"pip install '\.\[([a-z]+)\]'", text))
    assert "test" in extras and extras <= set(project["optional-dependencies"]), extras
    assert "pip install '.[test]' && python -m pytest" in second
    # .ci/run runs exactly that
    ci = (ROOT / ".ci" / "run").read_text()
    assert "pip install --quiet '.[test]'" in ci and ci.rstrip().endswith("python -m pytest")


# --- every command line the README shows uses options its job has

def readme_command_lines(text: str) -> list[str]:
    """Every ``pvtol-design ...`` command in a code block or a backtick span."""
    lines = [line.removeprefix("$ ") for b in code_blocks(text) for line in b.lines]
    lines += _backtick_spans(text)
    out = []
    for line in lines:
        m = re.search(r"(?:^|&& )(pvtol-design(?: [^#]*)?)", line.strip())
        if m:
            out.append(m.group(1).strip())
    return out


def _options_by_job(lines: list[str]) -> dict[str, set[str]]:
    jobs: dict[str, set[str]] = {}
    for line in lines:
        words = line.split()[1:]
        job = words[0] if words and not words[0].startswith("-") else ""
        jobs.setdefault(job, set()).update(w.strip("[]").split("=")[0] for w in words if w.strip("[]").startswith("--"))
    return jobs


def test_readme_command_lines_use_options_their_job_has():
    text = README.read_text()
    jobs = _options_by_job(readme_command_lines(text))
    assert {"", "simulate", "basin", "montecarlo", "compare", "track", "margins", "codegen", "report"} <= set(jobs)
    unknown = []
    for job, options in sorted(jobs.items()):
        done = subprocess.run([sys.executable, "-m", "pvtol_design", *([job] if job else []), "--help"], cwd=ROOT,
                              env={**os.environ, "PYTHONPATH": str(ROOT)}, capture_output=True, text=True, timeout=300)
        assert done.returncode == 0, (job, done.stderr)
        known = set(re.findall(r"--[a-z][a-z0-9-]*", done.stdout))
        unknown += [f"pvtol-design {job} {option}".replace("  ", " ") for option in sorted(options - known)]
    assert not unknown, f"README commands use options their job does not have: {unknown}"


def test_command_line_finder():
    text = ("see `pvtol-design simulate --algorithm 1 --poles=-1,-1,-1,-1` and `pvtol-design margins [--json]\n"
            "[--plot PATH]`\n```\npvtol-design basin --grid 3x3   # a comment --no\n```\n")
    assert _options_by_job(readme_command_lines(text)) == {
        "simulate": {"--algorithm", "--poles"}, "margins": {"--json", "--plot"}, "basin": {"--grid"}}


def test_process_psd_magnitude_limit_is_on_its_square_root():
    """Like --noise, the magnitude check (1e12, overflow of the model's terms) applies to the
    square root of a PSD: 1e20 N^2 s (1e10) passes it, 1e25 (3.2e12) does not."""
    import argparse

    from pvtol_design.cli import app as cli
    from pvtol_design.cli import open_air_options as air

    def args(psd):
        return argparse.Namespace(drag=None, wind=None, gust=None, noise="0.01,0.01,0.005", estimator="ekf",
                                  process_psd=psd, seed=0)

    air.check_magnitudes(args("1e20,1,1"))
    with pytest.raises(cli.CLIError, match=r"--process-psd 3\.16\d*e\+12 is beyond 1e\+12"):
        air.check_magnitudes(args("1,1e25,1"))


# --- numbers the prose quotes from runs

def _prose() -> str:
    return " ".join(README.read_text().split())


def test_algorithm1_far_from_the_origin_as_quoted(capsys):
    """sec 3: the bisection's bracket, the tumble time and the time a state reaches 1e4."""
    import json

    from pvtol_design.cli import app as cli
    from pvtol_design.simulation.simulate import simulate

    def run(x0: str) -> dict:
        assert cli.main(["simulate", "--algorithm", "1", "--x0", f"{x0},0,1,0,0,0", "--json"]) == 0
        return json.loads(capsys.readouterr().out)

    text = _prose()
    ok, bad = re.search(rf"converge up to x\(0\) = ({NUMBER}) m and diverge from x\(0\) = ({NUMBER}) m", text).groups()
    tumble, blowup = re.search(
        rf"at t = ({NUMBER}) s; without that stop a state would reach 1e4 at t = ({NUMBER}) s", text
    ).groups()
    assert run(ok)["converged"] is True
    assert run(bad)["status"] == "diverged"
    far = run("10")
    assert far["status"] == "diverged" and _quoted_matches(tumble, far["t_diverged"])
    unbounded = simulate(algorithm=1, x0=(10, 0, 1, 0, 0, 0), theta_bound=math.inf)
    assert unbounded.status == "diverged" and "|state| <= 10000" in unbounded.message and _quoted_matches(blowup, unbounded.t_end)


@pytest.mark.slow
def test_gimbal_limit_basin_counts_as_quoted(capsys):
    """The 21x21 basin with and without the 15 degree gimbal limit (compiles a loop: slow)."""
    import json

    from pvtol_design.cli import app as cli

    m = re.search(r"On a (\d+)x(\d+) grid of x\(0\) in \[(-?\d+), (\d+)\], theta\(0\) in \[(-?[\d.]+), ([\d.]+)\], "
                  r"a (\d+) degree limit shrinks Algorithm 1's region of attraction from (\d+) to (\d+) converging", _prose())
    nx, ny, x0, x1, t0, t1, limit, before, after = m.groups()
    argv = ["basin", "--algorithm", "1", "--vary", f"x={x0},{x1}", "--vary", f"theta={t0},{t1}", "--grid", f"{nx}x{ny}",
            "--t-final", "30", "--json"]
    counts = []
    for extra in ([], ["--gimbal-limit", limit]):
        assert cli.main(argv + extra) == 0
        counts.append(json.loads(capsys.readouterr().out)["counts"]["converged"])
    assert counts == [int(before), int(after)]


@pytest.mark.parametrize("job", ["simulate", "compare", "montecarlo"])
def test_process_psd_is_documented_in_help(job):
    done = subprocess.run([sys.executable, "-m", "pvtol_design", job, "--help"], cwd=ROOT,
                          env={**os.environ, "PYTHONPATH": str(ROOT)}, capture_output=True, text=True, timeout=300)
    text = " ".join(done.stdout.split())
    assert "--process-psd WX,WY,WTAU two-sided PSD > 0" in text and "plus 1e-6 on each of the three)" in text


@pytest.mark.slow
def test_tracking_errors_as_quoted(capsys):
    """(0, 1) -> (5, 3) in 10 s: the nominal error ("about 1e-10": its order of magnitude), the
    +-10 % mass errors (to their quoted digits) and the error left after a 20 s hold ("about
    2e-4": rounds to it at one digit)."""
    import json

    from pvtol_design.cli import app as cli

    m = re.search(rf"error is about ({NUMBER}) m with the nominal mass \(integration error\) and ({NUMBER}) m / "
                  rf"({NUMBER}) m with the plant's mass 10 % above / below the controller's, decaying to about "
                  rf"({NUMBER}) m after a (\d+) s hold", _prose())
    nominal, above, below, left, hold = m.groups()

    def track(mismatch: str, *extra: str) -> dict:
        argv = ["track", "--from", "0,1", "--to", "5,3", "--duration", "10", "--mass-mismatch", mismatch, "--json", *extra]
        assert cli.main(argv) == 0
        return json.loads(capsys.readouterr().out)["tracking"]

    assert round(math.log10(track("0")["max_position_error"])) == round(math.log10(float(nominal)))
    for quoted, mismatch in ((above, "0.1"), (below, "-0.1")):
        held = track(mismatch, "--hold", hold)
        assert _quoted_matches(quoted, held["max_position_error"]), (mismatch, held["max_position_error"])
        assert f"{held['final_position_error']:.0e}" == f"{float(left):.0e}", (mismatch, held["final_position_error"])
