"""numba-compiled loops cached on disk, so that a machine compiles each loop once.

numba caches compiled code only for functions defined in real source files, so the fused
right-hand side of a loop (`pvtol_design.simulation.fast`), its stop check and the RK45
integrators (`rk45_template.py`) are written together as one module file in the cache
folder, named by a hash of everything the compiled code depends on (`module_key`: the generated
source, the source files of the kernels it calls and of the modules it imports constants
and helpers from, the package, numba, numpy and Python versions),
and imported from there with ``numba.njit(cache=True)``. A later process that builds the
same loop finds the same file and numba's cache next to it, and loads instead of compiling.

The cache folder is the platform's user cache folder (``platformdirs``, e.g.
``~/.cache/pvtol_design`` on Linux), or ``$PVTOL_DESIGN_CACHE_DIR``; ``pvtol-design cache
--info | --clear`` shows and empties it. The cache cannot hurt: a missing, stale or
corrupted file is rewritten, a folder that cannot be written (or a numba cache that cannot
be read) makes the loop compile in memory, uncached, with one line on stderr; concurrent
writers write identical files atomically.
"""

from __future__ import annotations

import hashlib
import importlib.util
import inspect
import os
import shutil
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Callable, Sequence

#: Environment variable that moves the cache folder.
CACHE_ENV = "PVTOL_DESIGN_CACHE_DIR"
#: Environment variable: "0" stops `auto` runs from compiling in a background process.
BACKGROUND_ENV = "PVTOL_DESIGN_BACKGROUND_COMPILE"
#: Environment variable: "0" silences the one-line notices (compiling, falling back).
NOTICES_ENV = "PVTOL_DESIGN_NOTICES"
#: Prefix of every generated loop module (file and module name).
MODULE_PREFIX = "loop_"
#: Rough compile times on a 2-core machine [s] (numba 0.6x), for the notices and `auto`
#: (a controller's flight loop: measured 65-100 s on the 2-core machine under a load of 6-7).
COMPILE_SECONDS = {"dense": 6.0, "batch": 10.0, "sampled": 8.0, "batch_sampled": 12.0, "flight": 90.0,
                   "flight_serial": 90.0}
#: Rough cost [s] of a process's first call of a cached numba function (numba initializes
#: its typing and target registries then: ~0.37 s measured on a 2-core AMD EPYC).
LOAD_SECONDS = 0.4

#: The RK45 integrators appended to every loop module (part of its key).
TEMPLATE = Path(__file__).with_name("rk45_template.py")
#: Modules the generated loop module imports from besides the kernels' own: numba freezes
#: their constants (the RK45 tableau) and inlines their functions into the compiled code,
#: so their source files are part of the key too.
SUPPORT_MODULES: tuple[str, ...] = ("pvtol_design.model.blocks", "pvtol_design.simulation.integrate")
_LOADED: dict[str, ModuleType] = {}
_NOTIFIED: set[str] = set()


def cache_dir() -> Path:
    """The cache folder: ``$PVTOL_DESIGN_CACHE_DIR`` or the platform's user cache folder."""
    override = os.environ.get(CACHE_ENV)
    if override:
        return Path(override).expanduser()
    import platformdirs

    return Path(platformdirs.user_cache_dir("pvtol_design", appauthor=False))


def notify(message: str, *, key: str | None = None) -> None:
    """One line on stderr, at most once per process for each `key` (default: the message)."""
    key = message if key is None else key
    if key in _NOTIFIED or os.environ.get(NOTICES_ENV, "1") == "0":
        return
    _NOTIFIED.add(key)
    print(f"pvtol-design: {message}", file=sys.stderr, flush=True)


@dataclass(frozen=True)
class Stop:
    """A stop condition of the compiled integrators: |y[index]| beyond `limit` ends a run.

    ``inclusive`` selects ``>=`` (else ``>``); `code` is the status the run ends with
    (`integrate.SINGULAR`, `integrate.DIVERGED`). Conditions are tested in order.
    """

    index: int
    limit: float
    code: int
    inclusive: bool = True

    def source(self) -> str:
        op = ">=" if self.inclusive else ">"
        return f"    if abs(y[{int(self.index)}]) {op} {float(self.limit)!r}:\n        return {int(self.code)}\n"


def _check_source(stops: Sequence[Stop]) -> str:
    body = "".join(stop.source() for stop in stops)
    return f"@numba.njit(cache=CACHE)\ndef check(y):\n{body}    return 0\n"


def importable_name(func: Callable) -> tuple[str, str] | None:
    """(module, name) under which `func` can be imported, or None (a closure, exec'd code)."""
    module_name, qualname = getattr(func, "__module__", None), getattr(func, "__qualname__", "")
    if not module_name or "." in qualname or "<" in qualname:
        return None
    module = sys.modules.get(module_name)
    if module is None or getattr(module, qualname, None) is not func:
        return None
    if not getattr(module, "__file__", None):
        return None
    return module_name, qualname


def _jit_lines(fused_source: str) -> str:
    """The njit lines of the fused functions the integrators call (`command_into` of a held loop too)."""
    names = ["rhs_into"] + (["command_into"] if "\ndef command_into(" in fused_source else [])
    return "\n".join(f"{name} = numba.njit(cache=CACHE)({name})" for name in names)


def module_source(fused_source: str, kernels: dict[str, Callable], stops: Sequence[Stop]) -> str | None:
    """The text of the loop module, or None when a kernel cannot be imported by name."""
    lines = [
        '"""A fused PVTOL loop and its RK45 integrators, generated by pvtol_design.simulation.compile_cache."""',
        "import numba",
        "import numpy as np",
        "from pvtol_design.model.blocks import jitable, stack_signals as _stack",
        "from pvtol_design.simulation.integrate import (",
        "    A, B, C, DIVERGED, E, ERROR_EXPONENT, FAILED, MAX_FACTOR, MIN_FACTOR, OK, P, SAFETY,",
        ")",
    ]
    for alias, func in sorted(kernels.items()):
        name = importable_name(func)
        if name is None:
            return None
        lines.append(f"from {name[0]} import {name[1]} as {alias}")
    for alias in sorted(kernels):
        lines.append(f"jitable({alias})")
    lines += ["", "CACHE = True", "", fused_source.rstrip(), "", _jit_lines(fused_source), ""]
    lines.append(_check_source(stops))
    return "\n".join(lines) + "\n" + TEMPLATE.read_text()


def versions() -> dict[str, str]:
    """The versions the compiled code depends on: the package, numba, numpy and Python."""
    import numba
    import numpy

    from pvtol_design import __version__

    return {"pvtol_design": __version__, "numba": numba.__version__, "numpy": numpy.__version__,
            "python": sys.version}


def dependency_files(kernels: dict[str, Callable]) -> list[Path]:
    """The source files a loop module's compiled code depends on, besides its own text:
    the integrator template, the `SUPPORT_MODULES` and the file of every kernel."""
    files = {inspect.getsourcefile(func) for func in kernels.values()}
    support = [inspect.getsourcefile(importlib.import_module(name)) for name in SUPPORT_MODULES]
    return [TEMPLATE] + [Path(p) for p in support] + [Path(p) for p in sorted(f for f in files if f)]


def _dependency_digest(kernels: dict[str, Callable]) -> str:
    digest = hashlib.sha256()
    for name, version in versions().items():
        digest.update(f"{name}={version}\n".encode())
    for path in dependency_files(kernels):
        digest.update(path.read_bytes() + b"\0")  # contents, not paths: clones share a cache
    return digest.hexdigest()


def module_key(source: str, kernels: dict[str, Callable]) -> str:
    """The hash that names a loop module (its text and everything its compiled code uses)."""
    return hashlib.sha256((source + _dependency_digest(kernels)).encode()).hexdigest()[:24]


def _write_once(path: Path, text: str) -> None:
    """Create `path` with `text` atomically; replace it only if it holds something else."""
    if path.exists():
        try:
            if path.read_text() == text:
                return
        except (OSError, UnicodeDecodeError):
            pass
        replace = True  # stale or corrupted: rewrite
    else:
        replace = False
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as handle:
            handle.write(text)
            handle.flush()
            os.fsync(handle.fileno())
        if replace:
            os.replace(tmp, path)
        else:
            try:
                os.link(tmp, path)  # fails if a concurrent writer created it first: keep theirs
            except FileExistsError:
                pass
    finally:
        with _suppress(OSError):
            os.unlink(tmp)


class _suppress:
    def __init__(self, *exc):
        self.exc = exc

    def __enter__(self):
        return self

    def __exit__(self, kind, value, tb):
        return kind is not None and issubclass(kind, self.exc)


def _import_file(name: str, path: Path) -> ModuleType:
    """Import the module file at `path` as `name` (registered in sys.modules: numba's cache
    refers to a function's module by name when it loads)."""
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    try:
        spec.loader.exec_module(module)
    except BaseException:
        del sys.modules[name]
        raise
    return module


def _in_memory(name: str, text: str) -> ModuleType:
    module = ModuleType(name)
    sys.modules[name] = module
    code = compile(text.replace("\nCACHE = True\n", "\nCACHE = False\n", 1), f"<{name}>", "exec")
    exec(code, module.__dict__)  # noqa: S102 - our own generated code
    return module


@dataclass
class CompiledLoop:
    """The compiled integrators of one loop, loaded from the cache or compiled in memory.

    Attributes
    ----------
    key : str
        Hash naming the module (`module_key`).
    path : Path or None
        The module file, None when compiled in memory (uncached).
    module : module
        Holds ``dense`` and ``batch`` (see `rk45_template.py`).
    """

    key: str
    path: Path | None
    module: ModuleType

    @property
    def cached(self) -> bool:
        return self.path is not None

    def is_compiled(self, function: str) -> bool:
        """Whether numba holds `function` on disk already (then a call loads, not compiles)."""
        if self.path is None:
            return False
        pattern = f"{self.path.stem}.{function}-*.nbi"
        return any((self.path.parent / "__pycache__").glob(pattern))

    def call(self, function: str, *args):
        """Call ``dense`` or ``batch``; one notice when it compiles; recover from a bad numba cache."""
        func = getattr(self.module, function)
        if func.signatures:  # compiled or loaded in this process already
            return func(*args)
        if not self.is_compiled(function):
            where = f"later runs reuse it from {self.path.parent}" if self.path else "uncached"
            notify(
                f"compiling the closed loop's {function} integrator with numba (once, about "
                f"{COMPILE_SECONDS[function]:.0f} s; {where})",
                key=f"compile-{self.key}-{function}",
            )
        try:
            return func(*args)
        except Exception as exc:  # a corrupted numba cache entry: compile again, in memory
            if self.path is None or not _is_cache_error(exc):
                raise
            notify(f"numba cache entry for {self.path.name} unreadable ({type(exc).__name__}); recompiling uncached")
            _remove_numba_entries(self.path)
            self.module = _in_memory(f"{MODULE_PREFIX}{self.key}_mem", module_text_of(self.path))
            self.path = None
            return getattr(self.module, function)(*args)


def _is_cache_error(exc: Exception) -> bool:
    import pickle

    return isinstance(
        exc, (pickle.UnpicklingError, EOFError, OSError, ValueError, KeyError, AttributeError, ImportError, IndexError, TypeError)
    )


def module_text_of(path: Path) -> str:
    return path.read_text()


def _remove_numba_entries(path: Path) -> None:
    for entry in (path.parent / "__pycache__").glob(f"{path.stem}.*"):
        with _suppress(OSError):
            entry.unlink()


def load(source: str, kernels: dict[str, Callable], stops: Sequence[Stop]) -> CompiledLoop:
    """The compiled integrators of a fused loop: from the disk cache when possible.

    Parameters
    ----------
    source : str
        The fused loop's generated source (defines ``rhs_into``).
    kernels : dict
        Name in `source` -> kernel function it calls.
    stops : sequence of Stop
        The loop's stop conditions (a singular angle, a sweep's tumbling bound).
    """
    from pvtol_design.model.blocks import register_pending

    register_pending()
    text = module_source(source, kernels, stops)
    if text is None:  # a kernel is a closure: numba cannot cache it
        key = hashlib.sha256((source + repr(stops)).encode()).hexdigest()[:24]
        if key not in _LOADED:
            _LOADED[key] = _in_memory_from_parts(source, kernels, stops, key)
        return CompiledLoop(key, None, _LOADED[key])
    return load_module(text, kernels)


def load_module(text: str, kernels: dict[str, Callable]) -> CompiledLoop:
    """The module of generated `text` (which imports `kernels` by name), cached on disk as
    `load` caches a loop's: the public hook for other generated loops (the flights of
    `pvtol_design.simulation.flight_kernel`)."""
    key = module_key(text, kernels)
    if key in _LOADED:
        module = _LOADED[key]
        return CompiledLoop(key, getattr(module, "__pvtol_path__", None), module)
    name = f"{MODULE_PREFIX}{key}"
    path = cache_dir() / f"{name}.py"
    try:
        _write_once(path, text)
        module = _import_file(name, path)
        module.__pvtol_path__ = path
    except (OSError, RuntimeError) as exc:  # unwritable folder, or numba found no cache locator
        notify(f"cannot use the compile cache {path.parent} ({type(exc).__name__}: {exc}); compiling uncached",
               key="cache-unusable")
        module = _in_memory(name, text)
        module.__pvtol_path__ = None
    _LOADED[key] = module
    return CompiledLoop(key, module.__pvtol_path__, module)


def _in_memory_from_parts(source, kernels, stops, key) -> ModuleType:
    """Uncached module for kernels that are closures: the kernels are passed in, not imported."""
    import numba
    import numpy as np

    from pvtol_design.simulation import integrate

    module = ModuleType(f"{MODULE_PREFIX}{key}_mem")
    module.__dict__.update({name: getattr(integrate, name) for name in (
        "A", "B", "C", "DIVERGED", "E", "ERROR_EXPONENT", "FAILED", "MAX_FACTOR", "MIN_FACTOR", "OK", "P", "SAFETY")})
    from pvtol_design.model.blocks import stack_signals

    module.__dict__.update(kernels, numba=numba, np=np, _stack=stack_signals, CACHE=False)
    text = source + "\n" + _jit_lines(source) + "\n\n" + _check_source(stops) + "\n" + TEMPLATE.read_text()
    exec(compile(text, f"<{module.__name__}>", "exec"), module.__dict__)  # noqa: S102
    return module


def warm_in_background(path: Path, function: str, n_states: int, n_inputs: int, n_params: int) -> bool:
    """Compile `function` of the cached module at `path` in a detached process; False if turned off."""
    if os.environ.get(BACKGROUND_ENV, "1") == "0":
        return False
    import subprocess

    subprocess.Popen(  # noqa: S603 - our own interpreter and module
        [sys.executable, "-m", "pvtol_design.simulation.compile_cache", str(path), function,
         str(n_states), str(n_inputs), str(n_params)],
        stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    return True


def warm(path: Path, function: str, n_states: int, n_inputs: int, n_params: int) -> float:
    """Compile (or load) `function` of the module at `path` with the argument types runs use.

    The call integrates 1 ms from a zero state with unit inputs and parameters (values only
    matter in that they keep every kernel finite); returns the seconds it took.
    """
    import numpy as np

    module = _import_file(path.stem, path)
    ext, p = np.ones(n_inputs), np.ones(n_params)
    start = time.perf_counter()
    if function == "dense":
        module.dense(np.zeros(n_states), np.array([0.0, 1e-3]), ext, p, 1e-6, 1e-8, 1e4, np.inf)
    else:
        module.batch(np.zeros((1, n_states)), 1e-3, ext[None, :], p[None, :], 1e-6, 1e-8, 1e4, np.inf)
    return time.perf_counter() - start


def info() -> dict[str, object]:
    """What the cache folder holds: path, number of loop modules, compiled entries, bytes."""
    root = cache_dir()
    files = [p for p in root.rglob("*") if p.is_file()] if root.exists() else []
    return {
        "path": str(root),
        "exists": root.exists(),
        "loop_modules": sum(1 for p in files if p.suffix == ".py" and p.name.startswith(MODULE_PREFIX)),
        "compiled_entries": sum(1 for p in files if p.suffix == ".nbi"),
        "bytes": sum(p.stat().st_size for p in files),
    }


def clear() -> int:
    """Delete the cache folder's contents; return how many files were removed."""
    root = cache_dir()
    if not root.exists():
        return 0
    count = sum(1 for p in root.rglob("*") if p.is_file())
    shutil.rmtree(root)
    _LOADED.clear()
    return count


def _main(argv: list[str]) -> int:  # python -m ...compile_cache PATH FUNCTION N_STATES N_INPUTS N_PARAMS
    warm(Path(argv[0]), argv[1], *(int(a) for a in argv[2:5]))
    return 0


if __name__ == "__main__":  # pragma: no cover - run by warm_in_background
    sys.exit(_main(sys.argv[1:]))
