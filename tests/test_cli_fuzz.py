"""The command line never tracebacks (issue 10 item 5): random argv at every job.

For each job a cheap base command line (short runs, small grids, numpy or python-control
back ends: no numba compile) is extended by random options: the job's own option names
(overriding the base) and made-up ones, with values of every form (huge, tiny, nan, inf,
empty, lists of the wrong length, unicode, garbage). `pvtol_design.cli.app.main` runs
in-process. Required of every case: exit status 0, 1 or 2; no traceback and no "internal
error" on stderr; on status 2 exactly one line ``pvtol-design: error: ...`` and nothing on
stdout; no file left behind by a refused run and never a temporary file; valid JSON on
stdout for a successful ``--json`` run. ``FUZZ_N=200`` runs 200 random (not derandomized)
cases per job instead, to look for new failures.

Runtime is bounded by the values drawn for the options that set the amount of work
(duration, grid, number of runs, output spacing): small valid values, or values the limits
of issue 10 item 6 must refuse at once (huge, nan, inf, negative). Deterministic everywhere:
derandomized, no example database.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from unittest import mock

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pvtol_design.cli import app as cli

cli.load_commands()

#: Job -> a cheap command line (the random options come after it, and override it).
BASES: dict[str, list[str]] = {
    "design": ["--poles", "-1,-1,-1,-1"],
    "simulate": ["simulate", "--algorithm", "1", "--t-final", "0.5", "--accelerator", "numpy"],
    "table1": ["table1", "--bogus-flag"],  # a full table1 takes minutes: every case here is refused
    "basin": ["basin", "--algorithm", "1", "--grid", "3x2", "--t-final", "0.5", "--accelerator", "numpy",
              "--no-progress"],
    "montecarlo": ["montecarlo", "--algorithm", "1", "--n", "2", "--t-final", "0.5", "--dt", "0.05",
                   "--accelerator", "numpy", "--no-progress"],
    "compare": ["compare", "--t-final", "0.5", "--controllers", "1,lqr", "--backend", "python-control"],
    "track": ["track", "--from", "0,1", "--to", "1,1.5", "--duration", "1", "--hold", "0"],
    "cache": ["cache", "--info"],
    "margins": ["margins", "--algorithm", "1"],
    "codegen": ["codegen", "--algorithm", "1", "--out", "."],
    "report": ["report", "--out", "report.html", "--t-final", "0.5", "--no-basin", "--no-margins",
               "--no-animation", "--accelerator", "numpy"],
    "optimize": ["optimize", "--from", "0,1", "--to", "0.5,1", "--thrust-max", "1.5", "--intervals", "4"],
    # a certificate takes ~30 s of SDP solves: the base is refused (degree 3), a case may override it
    "certify": ["certify", "--algorithm", "1", "--degree", "3", "--samples", "1000", "--runs", "5"],
}
#: Fewer cases for the jobs whose successful runs take seconds (figures, HTML, an NLP).
EXAMPLES = {"report": 12, "optimize": 12, "certify": 12}

#: Options that set the amount of work: their values are small, or refused at once.
WORK = {"--t-final", "--duration", "--hold", "--grid", "--n", "--dt", "--chunk-size", "--workers",
        "--sample-time", "--delay"}
#: Choices kept out of the cases (each would compile a numba loop, ~10 s, or run minutes).
SLOW_CHOICES = {"--accelerator": {"numba", "auto"}, "--backend": {"fast"}}
#: Flags kept out of the cases (minutes of bisections).
SLOW_FLAGS = {"--sampling-limits"}

HUGE = ["1e308", "1.7976931348623157e308", "1e12", "1e300", "1e999", "9" * 400, "-1e308"]
TINY = ["1e-300", "5e-324", "-1e-300", "1e-12", "-0", "0"]
ODD = ["nan", "-nan", "inf", "-inf", "", " ", ",", "1,2", "1,2,3", "1,,2", "x", "--", "-", "1e", "0x10",
       "١٢", "∞", "½", "𝟙", "1_000", "é", "0,1,2,3,4,5,6", "nan,nan", "1;2", "\x00", "1e5,0,0,0,0,0"]
SMALL_WORK = ["0.001", "0.01", "0.1", "0.3", "1", "2", "2x2", "3", "2x3x4", "1x1", "10x2"]


def plausible() -> st.SearchStrategy[str]:
    """Values a user would type for a numeric option (so that many cases run)."""
    return st.one_of(
        st.floats(min_value=0.01, max_value=10).map(lambda v: f"{v:.3g}"),
        st.sampled_from(["0.1", "0.5", "1", "2", "-1", "1,2", "0.1,0.2,1,0,0.1,0"]),
    )


def numbers() -> st.SearchStrategy[str]:
    hostile = st.one_of(
        st.sampled_from(HUGE + TINY + ODD),
        st.floats(allow_nan=True, allow_infinity=True).map(repr),
        st.integers(min_value=-10**6, max_value=10**6).map(str),
        st.lists(st.floats(min_value=-1e3, max_value=1e3).map(lambda v: f"{v:g}"), min_size=0, max_size=7).map(",".join),
        st.text(max_size=6),
    )
    return st.one_of(plausible(), plausible(), hostile)  # two in three cases plausible


def work_values() -> st.SearchStrategy[str]:
    return st.one_of(st.sampled_from(SMALL_WORK),
                     st.sampled_from(HUGE + ["nan", "inf", "-1", "0", "", "x", "1e7", "100000x100000"]),
                     st.floats(min_value=1e7, allow_infinity=True).map(repr))


def _options(parser) -> dict[str, object]:
    """The parser's long options: option -> its action."""
    return {o: a for a in parser._actions for o in a.option_strings if o.startswith("--") and o not in ("--help", "--version")}


def _parser(job: str):
    return cli._design_parser() if job == "design" else cli._subcommand_parser(job)


@st.composite
def extra_argv(draw, job: str, tmp: Path) -> list[str]:
    options = _options(_parser(job))
    out: list[str] = []
    for _ in range(draw(st.integers(min_value=0, max_value=3))):
        if draw(st.integers(0, 14)) == 0:  # a made-up option
            out.append("--" + draw(st.text(alphabet="abcdefghijklmnopqrstuvwxyz-_é", min_size=1, max_size=10)))
            continue
        name = draw(st.sampled_from(sorted(options)))
        action = options[name]
        if action.nargs == 0:  # a flag
            if name not in SLOW_FLAGS:
                out.append(name)
            continue
        if name in ("--csv", "--plot", "--out", "--checkpoint"):
            value = draw(st.sampled_from([
                str(tmp / "out.csv"), str(tmp / "out.png"), str(tmp / "out.pdf"), str(tmp / "out.txt"),
                str(tmp / "out.html"),
                str(tmp / "blocker" / "out.png"), str(tmp / "missing" / "out.csv"), str(tmp), "", "/",
            ]))
        elif action.choices is not None:
            allowed = [c for c in action.choices if c not in SLOW_CHOICES.get(name, ())]
            value = draw(st.one_of(st.sampled_from(allowed), st.sampled_from(allowed), st.sampled_from(ODD)))
        elif action.type is int:
            value = draw(st.one_of(st.integers(min_value=-2, max_value=3).map(str),
                                   st.sampled_from(["1e3", "1.5", "", "x", "99999999999999999999", "-0"])))
        elif name in WORK:
            value = draw(work_values())
        elif name == "--controllers":
            value = draw(st.sampled_from(["1", "2", "3", "lqr", "1,2,3,lqr", "4", "", "1,,2", "lqr,x"]))
        elif name == "--algorithm":
            value = draw(st.sampled_from(["1", "2", "3", "lqr", "tracking", "mpc", "nmpc", "1", "2", "3", "0", "x", ""]))
        elif name in ("--from", "--to"):
            value = draw(st.sampled_from(["0,1", "1,2", "-1,2", "1e300,1", "nan,1", "1", "1,2,3", ""]))
        elif name == "--poles":
            value = draw(st.sampled_from(["-1,-1,-1,-1", "-2,-2,-1,-1", "-1+2j,-1-2j,-2,-3", "-1e300,-1,-1,-1",
                                          "1,-1,-1,-1", "-1,-1,-1", "-1+2j,-1,-2,-3", "nan,-1,-1,-1", "", "-5e3,-1,-1,-1"]))
        elif name in ("--x0", "--lqr-q"):
            value = draw(st.one_of(
                st.lists(st.sampled_from(["0", "0.1", "-0.2", "1", "1e5", "nan", "inf", "1e308", "x", ""]),
                         min_size=6, max_size=6).map(",".join), numbers()))
        elif name == "--vary":
            value = draw(st.sampled_from(["x=-1,1", "theta=-1,1", "y=0,2", "x=1,-1", "q=0,1", "x=nan,1", "x=", "x"]))
        elif name == "--spread":
            value = draw(st.sampled_from(["mass=0.1", "mass=1e300", "mass=-1", "bogus=1", "mass=nan", "", "mass"]))
        else:
            value = draw(numbers())
        out += [name, value]
    return out


def _files(tmp: Path) -> set[str]:
    return {str(p.relative_to(tmp)) for p in tmp.rglob("*")}


def _check_case(capsys, argv: list[str], tmp: Path) -> None:
    before = _files(tmp)
    code = cli.main(argv)
    out, err = capsys.readouterr()
    assert code in (0, 1, 2), (argv, code, err)
    assert "Traceback" not in err, (argv, err)
    assert "internal error" not in err, (argv, err)
    if code == 2:
        lines = err.splitlines()
        assert len(lines) == 1 and lines[0].startswith("pvtol-design: error: "), (argv, err)
        assert out == "", (argv, out)
        assert _files(tmp) == before, (argv, _files(tmp) - before)
    assert not [name for name in _files(tmp) if name.endswith(".tmp")], argv
    if code == 0 and "--json" in argv and "--help" not in argv and "-h" not in argv:
        json.loads(out)
    for name in _files(tmp) - before:  # a run that succeeded leaves its own files only
        path = tmp / name
        path.unlink() if path.is_file() else None


@pytest.fixture(scope="module")
def sandbox(tmp_path_factory):
    """A working folder with a regular file to put paths under (unwritable even as root)."""
    tmp = tmp_path_factory.mktemp("fuzz")
    (tmp / "blocker").write_text("a regular file, not a directory")
    return tmp


def test_every_job_is_fuzzed():
    assert set(BASES) == set(cli.SUBCOMMANDS) | {"design"}


@pytest.mark.parametrize("job", sorted(BASES))
def test_random_argv_never_tracebacks(job, capsys, sandbox, monkeypatch):
    monkeypatch.chdir(sandbox)
    cache = sandbox / "cache-dir"  # `cache --clear` must not empty the session's compile cache
    environ = {"PVTOL_DESIGN_CACHE_DIR": str(cache)} if job == "cache" else {}

    @settings(max_examples=int(os.environ.get("FUZZ_N", EXAMPLES.get(job, 40))),
              derandomize=not os.environ.get("FUZZ_N"), database=None, deadline=None,
              suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
    @given(extra=extra_argv(job, sandbox))
    def case(extra):
        with mock.patch.dict(os.environ, environ):
            _check_case(capsys, BASES[job] + extra, sandbox)

    case()


@pytest.mark.parametrize(
    "argv",
    [
        ["simulate", "--algorithm", "1", "--t-final", "1e12"],
        ["simulate", "--algorithm", "2", "--t-final", "1e12", "--dt", "1e7"],
        ["simulate", "--algorithm", "1", "--rtol", "nan"],
        ["basin", "--algorithm", "1", "--grid", "100000x100000"],
        ["montecarlo", "--algorithm", "1", "--seed", "-1"],
        ["track", "--from", "0,1", "--to", "5,3", "--duration", "1e-6"],
        ["--poles", "-1e300,-1e300,-1e300,-1e300"],
        ["--poles", "-1,-1,-1,-1", "--mass", "1e-308"],
        ["compare", "--lqr-r", "0,1"],
        ["margins", "--algorithm", "1", "--mass", "1e308"],
        ["codegen", "--algorithm", "1", "--out", ".", "--prefix", "1x"],
    ],
)
def test_known_hard_cases_are_one_line_refusals(argv, capsys, sandbox, monkeypatch):
    monkeypatch.chdir(sandbox)
    code = cli.main(argv)
    out, err = capsys.readouterr()
    assert code == 2 and out == "", (code, err)
    assert len(err.splitlines()) == 1 and err.startswith("pvtol-design: error: "), err
