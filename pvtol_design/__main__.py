"""`python -m pvtol_design` runs the command-line interface."""

import os
import sys

from pvtol_design.cli.app import EXIT_INTERRUPTED, main

status = main()
if status == EXIT_INTERRUPTED:
    # Ctrl-C: the line is printed and the checkpoint is on disk; leave without the interpreter's
    # finalization, which an interrupt inside an import or a compile can leave unable to finish
    # (it aborted, or died of the signal, instead of exiting 130).
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(status)
sys.exit(status)
