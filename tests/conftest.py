"""Shared test configuration.

- a non-interactive matplotlib backend for every test;
- under CI (CI=true) hypothesis runs derandomized, so a CI run is reproducible; locally it
  explores new examples each run.
"""

import os

from hypothesis import settings

os.environ.setdefault("MPLBACKEND", "Agg")

settings.register_profile("ci", derandomize=True, print_blob=True)
if os.environ.get("CI", "").lower() in ("1", "true", "yes"):
    settings.load_profile("ci")
