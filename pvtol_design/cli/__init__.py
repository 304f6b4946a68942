"""Stage 6, the command line: one module per group of subcommands, parsing and printing only.

`app` holds main(), the shared option helpers and the design job; the others register
their subcommands when loaded. May import every stage, heavy ones only inside run functions.
"""

from pvtol_design.cli.app import main

__all__ = ["main"]
