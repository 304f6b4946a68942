"""`python -m pvtol_design` runs the command-line interface."""

import sys

from pvtol_design.cli.app import main

sys.exit(main())
