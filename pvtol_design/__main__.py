"""`python -m pvtol_design` runs the command-line interface (`pvtol_design.cli.app.console`)."""

from pvtol_design.cli.app import console

console()
