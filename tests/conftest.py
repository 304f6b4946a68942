"""Shared test configuration.

- a non-interactive matplotlib backend for every test;
- one numba compile cache for the whole session (`PVTOL_DESIGN_CACHE_DIR`, a fresh temporary
  folder unless the caller set one), inherited by the CLI subprocesses and notebook kernels
  the tests start, so that each loop compiles once per run; no background compiles and no
  compile notices (tests/test_compile_cache.py checks both in processes of its own);
- hypothesis runs derandomized everywhere (the same examples on every machine and run, with
  or without CI=true), so a property test that passes once passes again.
"""

import atexit
import os
import shutil
import tempfile

from hypothesis import settings

os.environ.setdefault("MPLBACKEND", "Agg")
os.environ["PVTOL_DESIGN_BACKGROUND_COMPILE"] = "0"
os.environ["PVTOL_DESIGN_NOTICES"] = "0"  # tests/test_compile_cache.py turns them on to check them
if "PVTOL_DESIGN_CACHE_DIR" not in os.environ:
    _CACHE = tempfile.mkdtemp(prefix="pvtol-design-test-cache-")
    os.environ["PVTOL_DESIGN_CACHE_DIR"] = _CACHE
    atexit.register(shutil.rmtree, _CACHE, ignore_errors=True)

settings.register_profile("deterministic", derandomize=True, print_blob=True)
settings.load_profile("deterministic")
