"""The public API (issue 21 item 1): what a user imports, and that each name is documented.

The decision is `pvtol_design.STAGES` (stage -> name -> defining module), rendered by
``docs/api/index.md`` ("API overview by stage"). Documentation rule, checked here:

- every function and class in ``pvtol_design.__all__`` has a numpydoc docstring with an
  *Examples* section holding at least one doctest, and the doctests pass with their printed
  output checked;
- a constant (an UPPER_CASE name) is documented by the ``#:`` comment at its definition and
  needs no example;
- names defined in a module of ``docs/conf.py``'s ``PENDING_DOCSTRING_FIXES`` (modules other
  engineers are editing) are exempt from the Examples rule until that list is emptied.

The built site's pages are checked in tests/test_docs.py (slow: it builds the site).
"""

from __future__ import annotations

import ast
import contextlib
import doctest
import importlib
import inspect
import io
import re
import subprocess
import sys
from pathlib import Path

import pytest

import pvtol_design

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"

#: The names pvtol_design exported before issue 21 (a literal copy of the old _EXPORTS keys):
#: none may disappear without a deprecation path.
NAMES_BEFORE_ISSUE_21 = (
    "PVTOLParams STATES INPUTS derive_model linearize_hover hover_equilibrium theta_x_subsystem "
    "closed_loop_polynomial thrust_from_inputs inputs_from_thrust virtual_input_matrix "
    "virtual_input_inverse Gains Design place_gains place_gains_exact validate_poles parse_poles "
    "make_plant make_controller PVTOLResponse Scenario PAPER_SCENARIOS paper_scenario step_metrics "
    "regulation_metrics response_metrics plot_response plot_states plot_inputs make_flat_system "
    "plan_point_to_point ActuatorSpec make_actuator lqr_design make_lqr_controller "
    "make_tracking_controller make_trajectory_source track"
).split()

#: One capability of the issue per entry: a name a user imports for it.
CAPABILITIES = {
    "design": "place_gains", "blocks and loops": "closed_loop", "simulate": "simulate",
    "metrics": "response_metrics", "compare": "compare", "basin": "basin", "Monte Carlo": "montecarlo",
    "margins": "hover_margins", "sampling limits": "largest_sample_time", "open-air flights": "fly",
    "estimators": "KalmanFilter", "tracking": "track", "planning": "plan_point_to_point",
    "code generation": "generate_c", "animation": "animate_response", "report": "write_report",
    "MPC": "LinearMPC", "trajectory optimization": "optimize_transfer", "Table 1": "table1",
}


def pending_modules() -> tuple[str, ...]:
    """``PENDING_DOCSTRING_FIXES`` of docs/conf.py, read without running the file."""
    tree = ast.parse((DOCS / "conf.py").read_text(encoding="utf-8"))
    for node in tree.body:
        if isinstance(node, ast.AnnAssign) and getattr(node.target, "id", "") == "PENDING_DOCSTRING_FIXES":
            return tuple(ast.literal_eval(node.value))
    raise AssertionError("docs/conf.py defines no PENDING_DOCSTRING_FIXES")


def defining_module(name: str) -> str:
    return next(f"pvtol_design.{names[name]}" for names in pvtol_design.STAGES.values() if name in names)


def is_pending(name: str) -> bool:
    path = defining_module(name).replace(".", "/") + ".py"
    return path in pending_modules()


def is_constant(name: str) -> bool:
    """An UPPER_CASE name that is not a class (LTVMPC and NMPC are classes named by acronyms)."""
    return name.isupper() and not inspect.isclass(getattr(pvtol_design, name))


def documented_names() -> list[str]:
    """Functions and classes of __all__ under the Examples rule."""
    return [n for n in pvtol_design.__all__ if not is_constant(n) and not is_pending(n)]


# --------------------------------------------------------------------------- the names


def test_stages_hold_every_name_once_and_all_is_their_union():
    seen = [name for names in pvtol_design.STAGES.values() for name in names]
    assert len(seen) == len(set(seen)), [n for n in seen if seen.count(n) > 1]
    assert sorted(seen) == pvtol_design.__all__
    assert list(pvtol_design.STAGES) == ["model", "controllers", "simulation", "analysis", "outputs"]


@pytest.mark.parametrize("stage", ["model", "controllers", "simulation", "analysis", "outputs"])
def test_each_name_is_defined_in_its_stage(stage):
    for name, module in pvtol_design.STAGES[stage].items():
        assert module.split(".")[0] == stage, (name, module)
        obj = getattr(importlib.import_module(f"pvtol_design.{module}"), name)
        assert getattr(pvtol_design, name) is obj
        if inspect.isfunction(obj) or inspect.isclass(obj):
            assert obj.__module__ == f"pvtol_design.{module}", (name, obj.__module__)


def test_every_earlier_name_is_still_exported():
    missing = [n for n in NAMES_BEFORE_ISSUE_21 if n not in pvtol_design.__all__]
    assert missing == []
    assert sorted(NAMES_BEFORE_ISSUE_21) == sorted(set(NAMES_BEFORE_ISSUE_21)) and len(NAMES_BEFORE_ISSUE_21) == 39


def test_every_capability_of_the_issue_has_a_name():
    for capability, name in CAPABILITIES.items():
        assert name in pvtol_design.__all__, capability
        assert callable(getattr(pvtol_design, name)), capability


def test_the_naming_scheme():
    """Classes: CapWords (or an acronym); constants: UPPER_CASE, not callable; functions: lower_case."""
    for name in pvtol_design.__all__:
        obj = getattr(pvtol_design, name)
        if inspect.isclass(obj):
            assert re.fullmatch(r"[A-Z][A-Za-z0-9]*", name), name
        elif name[0].isupper():
            assert name.isupper() and not callable(obj), name
        else:
            assert callable(obj) and inspect.isroutine(inspect.unwrap(obj)), name
            assert re.fullmatch(r"[a-z][a-z0-9_]*", name), name


def test_an_unknown_name_is_an_attribute_error():
    with pytest.raises(AttributeError, match="no attribute 'place_gain'"):
        pvtol_design.place_gain  # noqa: B018
    assert "place_gains" in dir(pvtol_design) and "basin" in dir(pvtol_design)


def test_importing_the_package_stays_cheap():
    """The exports are lazy: `import pvtol_design` loads none of the heavy stack."""
    code = ("import sys, pvtol_design; heavy = {'control', 'sympy', 'numba', 'matplotlib', 'scipy', 'numpy'}; "
            "print(sorted(heavy & set(sys.modules)))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                          env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"})
    assert done.stdout.strip() == "[]"


# --------------------------------------------------------------------------- docstrings


def examples_section(obj) -> str:
    from numpydoc.docscrape import ClassDoc, FunctionDoc

    doc = ClassDoc(obj) if inspect.isclass(obj) else FunctionDoc(obj)
    return "\n".join(doc["Examples"])


@pytest.mark.parametrize("name", documented_names())
def test_each_function_and_class_has_an_examples_section_with_a_doctest(name):
    obj = getattr(pvtol_design, name)
    assert inspect.getdoc(obj), f"{name} has no docstring"
    examples = examples_section(obj)
    assert ">>>" in examples, f"{name}: no doctest in an Examples section"


@pytest.mark.parametrize("name", [n for n in pvtol_design.__all__ if is_constant(n)])
def test_each_constant_has_a_definition_comment(name):
    from sphinx.pycode import ModuleAnalyzer

    docs = ModuleAnalyzer.for_module(defining_module(name)).find_attr_docs()
    assert any(line.strip() for line in docs.get(("", name), [])), f"{name} has no #: comment"


def test_the_pending_list_names_existing_modules_only():
    for path in pending_modules():
        assert path.startswith("pvtol_design/") and path.endswith(".py"), path


def run_doctests(obj, name: str) -> doctest.TestResults:
    finder = doctest.DocTestFinder(recurse=False)
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    module = inspect.getmodule(inspect.unwrap(obj))
    globs = dict(vars(module)) if module is not None else {}  # as doctest.testmod runs them
    out = io.StringIO()
    for test in finder.find(obj, name, module=False, globs=globs):
        runner.run(test, out=out.write)
    result = runner.summarize(verbose=False)
    assert result.failed == 0, out.getvalue()
    return result


@pytest.mark.parametrize("name", documented_names())
def test_the_examples_run_and_print_what_they_say(name, monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)  # an example that writes a file writes it here
    monkeypatch.setenv("MPLBACKEND", "Agg")
    with contextlib.redirect_stderr(io.StringIO()):
        result = run_doctests(getattr(pvtol_design, name), name)
    assert result.attempted > 0


def test_a_wrong_printed_output_fails_the_doctest_check():
    """The runner compares the printed output: a docstring claiming a wrong value fails."""

    def wrong():
        """Examples
        --------
        >>> from pvtol_design import place_gains
        >>> place_gains([-1, -1, -1, -1]).as_tuple()
        (8.0, 8.0, 1.0, 5.0)
        """

    with pytest.raises(AssertionError, match="Expected"):
        run_doctests(wrong, "wrong")


# --------------------------------------------------------------------------- the docs sources


def autosummary_names(text: str) -> list[str]:
    names, inside = [], False
    for line in text.splitlines():
        if line.startswith(".. autosummary::"):
            inside = True
        elif inside and line.startswith("   ") and not line.strip().startswith(":"):
            if line.strip():
                names.append(line.strip())
        elif inside and line.strip() and not line.startswith("   "):
            inside = False
    return names


def test_the_api_overview_lists_every_name_by_stage():
    text = (DOCS / "api" / "index.md").read_text(encoding="utf-8")
    listed = autosummary_names(text)
    assert sorted(listed) == pvtol_design.__all__
    for stage, names in pvtol_design.STAGES.items():
        block = text.split(f"## Stage: {stage}", 1)[1].split("## Stage:", 1)[0]
        assert autosummary_names(block) == list(names), stage


def test_the_cli_reference_has_every_job():
    from pvtol_design.cli.reference import job_names

    text = (DOCS / "cli.md").read_text(encoding="utf-8")
    funcs = re.findall(r"^:func: (\w+)$", text, flags=re.M)
    assert funcs == ["top_parser"] + [f"{name}_parser" for name in job_names()]


@pytest.mark.parametrize("job", ["", "simulate", "basin", "codegen"])
def test_the_cli_reference_parser_is_the_help_parser(job, capsys):
    """`reference.parser(NAME)` prints exactly `pvtol-design NAME --help`."""
    from pvtol_design.cli import app
    from pvtol_design.cli.reference import parser

    status = app.main(([job] if job else []) + ["--help"])
    assert status == 0
    printed = capsys.readouterr().out
    assert parser(job).format_help() == printed
    assert printed.startswith(f"usage: pvtol-design{' ' + job if job else ''} ")


def test_every_job_reference_parser_matches_help(capsys):
    from pvtol_design.cli import app
    from pvtol_design.cli.reference import job_names, parser

    for job in job_names():
        assert app.main([job, "--help"]) == 0
        assert parser(job).format_help() == capsys.readouterr().out, job


def test_the_documented_parser_keeps_every_option_and_help_text():
    from pvtol_design.cli.reference import documented_parser, job_names, parser

    unescape = re.compile(r"\\(.)")
    for job in ("",) + job_names():
        plain, documented = parser(job), documented_parser(job)
        assert [a.option_strings for a in plain._actions] == [a.option_strings for a in documented._actions]
        for a, b in zip(plain._actions, documented._actions, strict=False):
            assert a.help == (unescape.sub(r"\1", b.help) if b.help else b.help), (job, a.option_strings)
        assert documented.description.startswith("As ``--help`` prints it:\n\n    ")
        assert documented.epilog is None
        for text in (plain.description, plain.epilog):  # both shown, line for line
            for line in (text or "").strip("\n").splitlines():
                assert ("    " + line).rstrip() in documented.description.splitlines(), (job, line)


def test_a_bad_job_name_is_a_value_error():
    from pvtol_design.cli import reference

    with pytest.raises(ValueError, match="no job 'simulat': the jobs are simulate, "):
        reference.parser("simulat")
    with pytest.raises(AttributeError):
        reference.simulat_parser  # noqa: B018


def markdown_doctests(path: Path) -> list[str]:
    """The ```python blocks of a Markdown page that hold doctests."""
    blocks = re.findall(r"^```python\n(.*?)^```", path.read_text(encoding="utf-8"), flags=re.S | re.M)
    return [block for block in blocks if block.lstrip().startswith(">>>")]


@pytest.mark.parametrize("page", ["getting_started.md"])
def test_the_guide_examples_run(page, monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)
    blocks = markdown_doctests(DOCS / page)
    assert blocks
    parser = doctest.DocTestParser()
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    globs: dict = {}
    out = io.StringIO()
    for i, block in enumerate(blocks):
        runner.run(parser.get_doctest(block, globs, f"{page}[{i}]", page, 0), out=out.write, clear_globs=False)
    result = runner.summarize(verbose=False)
    assert result.failed == 0, out.getvalue()
    assert result.attempted >= 4


def test_the_reference_module_doctests_pass():
    from pvtol_design.cli import reference

    failures, tried = doctest.testmod(reference, optionflags=doctest.ELLIPSIS)
    assert failures == 0 and tried >= 8


def test_sphinx_argparse_gets_each_job_parser_by_name():
    from pvtol_design.cli import reference

    assert reference.top_parser().prog == "pvtol-design"
    assert reference.simulate_parser().prog == "pvtol-design simulate"
    assert reference.table1_parser().description.startswith("As ``--help`` prints it:\n\n    ")
    text = reference.codegen_parser().format_help()
    assert "--prefix" in text


@pytest.fixture
def conf(monkeypatch):
    """docs/conf.py's namespace; the environment variables it sets are restored afterwards."""
    import os
    import runpy

    saved = dict(os.environ)
    try:
        yield runpy.run_path(str(DOCS / "conf.py"))
    finally:
        os.environ.clear()
        os.environ.update(saved)


def test_conf_escapes_absolute_values_but_not_literals_or_doctests(conf):
    lines = ["peak |theta| and |y - y_d| <= 1", "``|x|`` and `|x|`", ">>> abs(-1) | 0", "| a | b |", "a|b| c"]
    conf["_escape_absolute_values"](None, "function", "f", None, None, lines)
    assert lines == ["peak \\|theta\\| and \\|y - y_d\\| <= 1", "``|x|`` and `|x|`", ">>> abs(-1) | 0", "| a | b |", "a|b| c"]


def test_conf_gives_a_constant_its_definition_comment(conf):
    lines = ["Built-in immutable sequence."]
    conf["_constant_doc"](None, "data", "pvtol_design.STATES", pvtol_design.STATES, None, lines)
    assert lines[0] == "Plant states, in the order of every state vector in the package."
    assert "Defined in ``pvtol_design.model.params``." in lines
    other = ["unchanged"]
    conf["_constant_doc"](None, "function", "pvtol_design.simulate", None, None, other)
    assert other == ["unchanged"]


def test_conf_renders_math_as_mathml_and_refuses_what_it_cannot(conf):
    block = conf["_mathml"](r"\frac{\tau}{l} \cos\theta", block=True)
    inline = conf["_mathml"](r"\theta", block=False)
    assert block.startswith("<math") and 'display="block"' in block and "<mfrac>" in block
    assert inline.startswith("<math") and 'display="block"' not in inline
    dots = conf["_mathml"](r"\ddot\theta + \dot y", block=False)
    assert dots.count("<mover>") == 2 and "¨" in dots and "˙" in dots and "accent" not in dots
    assert "<mo>°</mo>" not in conf["_mathml"]("10°", block=False)  # the degree sign as ^\circ
    with pytest.raises(ValueError, match="cannot render this LaTeX as MathML"):
        conf["_mathml"](r"\begin{nonsense} x", block=True)


def test_conf_drops_only_warnings_located_in_pending_modules(conf):
    import logging

    keep = conf["_PendingDocstringFilter"]()
    pending = conf["PENDING_DOCSTRING_FIXES"][0]

    def record(location: str) -> logging.LogRecord:
        rec = logging.LogRecord("sphinx", logging.WARNING, "", 0, "a warning", None, None)
        rec.location = location
        return rec

    assert keep.filter(record(f"/repo/{pending}:docstring of x:3")) is False
    assert keep.filter(record("/repo/pvtol_design/controllers/design.py:docstring of x:3")) is True
