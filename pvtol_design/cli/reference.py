"""The parsers of every ``pvtol-design`` job, for the documentation's CLI reference.

sphinx-argparse renders each job's options from the very parser ``--help`` prints, so the
reference cannot drift from the command line: ``:module: pvtol_design.cli.reference`` with
``:func: simulate_parser`` (any job NAME as ``NAME_parser``; the design job, ``pvtol-design
--poles ...``, is ``top_parser``).

Examples
--------
>>> from pvtol_design.cli.reference import job_names, parser
>>> "simulate" in job_names()
True
>>> parser("simulate").prog
'pvtol-design simulate'
>>> parser("").prog
'pvtol-design'
"""

from __future__ import annotations

import argparse
import re
import textwrap

from pvtol_design.cli import app

#: The function name sphinx-argparse is given for the design job (no subcommand).
TOP = "top"


def job_names() -> tuple[str, ...]:
    """Every registered subcommand, in the order ``pvtol-design --help`` lists them.

    Examples
    --------
    >>> from pvtol_design.cli.reference import job_names
    >>> job_names()[:2]
    ('simulate', 'table1')
    """
    app.load_commands()
    return tuple(app.SUBCOMMANDS)


def parser(name: str = "") -> argparse.ArgumentParser:
    """The parser of job `name` (``""``: the design job), as ``pvtol-design NAME --help`` uses it.

    Raises
    ------
    ValueError
        If `name` is not a registered job.

    Examples
    --------
    >>> from pvtol_design.cli.reference import parser
    >>> parser("basin").prog
    'pvtol-design basin'
    >>> parser("nope")
    Traceback (most recent call last):
    ...
    ValueError: no job 'nope': the jobs are ...
    """
    names = job_names()
    if name and name not in names:
        raise ValueError(f"no job {name!r}: the jobs are {', '.join(names)}")
    return app.build_parser(name)


#: reStructuredText's inline markup characters (a ``_`` only before a non-word character).
_RST_MARKUP = re.compile(r"([\\*|`]|_(?!\w))")


def rst_text(text: str) -> str:
    """`text` with reStructuredText's inline markup escaped, so it renders as written.

    Examples
    --------
    >>> from pvtol_design.cli.reference import rst_text
    >>> print(rst_text("largest |gamma| [deg], *not* a_b_ or `x`"))
    largest \\|gamma\\| [deg], \\*not\\* a_b\\_ or \\`x\\`
    """
    return _RST_MARKUP.sub(r"\\\1", text)


def documented_parser(name: str = "") -> argparse.ArgumentParser:
    """`parser` (`name`) for sphinx-argparse, which reads help texts as reStructuredText.

    The options' help texts get their markup characters escaped (`rst_text`). The description
    and the epilog, which ``--help`` prints as preformatted text, become one indented
    (literal) block after a line saying so, shown above the options (sphinx-argparse would
    print the epilog as one run-on paragraph). Nothing else changes.

    Examples
    --------
    >>> from pvtol_design.cli.reference import documented_parser
    >>> documented = documented_parser("simulate")
    >>> documented.description.startswith("As ``--help`` prints it:")
    True
    >>> documented.epilog is None
    True
    """
    built = parser(name)
    for action in built._actions:  # argparse keeps no public list of its actions
        if action.help and action.help is not argparse.SUPPRESS:
            action.help = rst_text(action.help)
    texts = [text.strip("\n") for text in (built.description, built.epilog) if text]
    built.description = "As ``--help`` prints it:\n\n" + textwrap.indent("\n\n".join(texts), "    ") + "\n"
    built.epilog = None
    return built


def __getattr__(attr: str):
    """``NAME_parser``: a function of no argument returning job NAME's `documented_parser`."""
    if attr.endswith("_parser"):
        name = attr[: -len("_parser")]
        name = "" if name == TOP else name
        if name == "" or name in job_names():
            return lambda: documented_parser(name)
    raise AttributeError(f"module {__name__!r} has no attribute {attr!r}")
