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
    # TODO(issue 21): use the public hook app.build_parser(name) once cli/app.py has it (the
    # docs-site report gives the exact change); until then the two private builders.
    return app._subcommand_parser(name) if name else app._design_parser()


def __getattr__(attr: str):
    """``NAME_parser``: a function of no argument returning job NAME's parser (sphinx-argparse)."""
    if attr.endswith("_parser"):
        name = attr[: -len("_parser")]
        name = "" if name == TOP else name
        if name == "" or name in job_names():
            return lambda: parser(name)
    raise AttributeError(f"module {__name__!r} has no attribute {attr!r}")
