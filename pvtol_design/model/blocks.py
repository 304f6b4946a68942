"""Array kernels behind the package's python-control blocks.

A block made here is an ordinary `control.NonlinearIOSystem`; it also carries its
`Kernel`: the pure functions its update and output functions call. The fast simulation
path (`pvtol_design.simulation.fast`) fuses the kernels of an interconnected system into one
right-hand side, following the interconnection's own signal map, so the fast and the
python-control backends integrate the same blocks.

Kernel functions take ``(t, x, u, p)``: time, the block's state (a slice of an array),
its inputs as a tuple of signals and its parameter vector, and return a tuple of signals.
Each signal may be a float or an array of N values (N trajectories at once). They are
written with numpy ufuncs only and decorated with `jitable`, so that numba, when it is
installed, compiles them too.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np


def _find_numba() -> bool:
    """Whether numba can be imported, found without importing it (that costs ~0.15-0.3 s)."""
    import importlib.util

    try:
        return importlib.util.find_spec("numba") is not None
    except (ImportError, ValueError):
        return False


#: Whether numba is there (the kernels stay plain numpy functions where it is not).
HAVE_NUMBA = _find_numba()

_PENDING: list[Callable] = []
_JITABLE: set[int] = set()


def jitable(func):
    """Mark `func` as callable from numba-compiled code (identity without numba).

    The registration with numba (``numba.extending.register_jitable``) waits until numba
    is imported (`register_pending`, called before anything compiles), so that importing a
    block module does not import numba; it is idempotent, as the generated loop modules of
    `pvtol_design.simulation.compile_cache` mark the kernels they import again.
    """
    if HAVE_NUMBA and id(func) not in _JITABLE:
        _PENDING.append(func)
        if "numba" in sys.modules:
            register_pending()
    return func


def register_pending() -> None:
    """Register every function marked `jitable` so far with numba (imports numba)."""
    from numba.extending import register_jitable

    while _PENDING:
        func = _PENDING.pop()
        if id(func) not in _JITABLE:
            register_jitable(func)
            _JITABLE.add(id(func))


#: A loop with a block that divides by cos(signal) is singular once
#: |signal| >= pi/2 - SINGULAR_MARGIN [rad]: an adaptive solver cannot step onto the pole
#: of 1 / cos itself (its steps shrink to nothing just before it).
SINGULAR_MARGIN = 1e-6

#: Attribute of a block that holds its `Kernel`.
KERNEL_ATTRIBUTE = "pvtol_kernel"


@dataclass(frozen=True)
class Kernel:
    """Pure functions of a block, for the fused simulation path.

    Attributes
    ----------
    update : callable or None
        ``update(t, x, u, p) -> tuple`` of state derivatives; None for a static block.
    output : callable or None
        ``output(t, x, u, p) -> tuple`` of outputs; None when the outputs are the states.
    param_names : tuple of str
        Keys of the block's ``params`` dict that make up ``p``, in order.
    feedthrough : bool
        Whether the outputs depend on the inputs (True for static blocks).
    cos_singular_input : str or None
        Name of an input signal whose cosine the block divides by (theta for Algorithms 2
        and 3): |signal| >= pi/2 is a singularity of any loop containing the block.
    native : bool
        True for the package's own kernels (numpy ufuncs, numba-compilable); False for a
        wrapper around another block's python-control functions (see `kernel_of`).
    """

    update: Callable | None
    output: Callable | None
    param_names: tuple[str, ...]
    feedthrough: bool = True
    cos_singular_input: str | None = None
    native: bool = True

    def param_vector(self, params: dict) -> np.ndarray:
        """``p`` from a params dict."""
        return np.array([params[key] for key in self.param_names], dtype=float)


def stack_signals(signals: Sequence) -> np.ndarray:
    """Stack a tuple of signals (floats or equal-length arrays) into one array."""
    return np.stack(np.broadcast_arrays(*signals))


def make_block(
    kernel: Kernel,
    *,
    name: str,
    inputs: Sequence[str],
    outputs: Sequence[str],
    states: Sequence[str] = (),
    params: dict[str, float],
):
    """Make a `control.NonlinearIOSystem` that evaluates `kernel` and carries it.

    The update and output functions accept a state of shape (n,) or (n, N) and inputs of
    shape (m,) or (m, N) and return (k,) or (k, N).
    """
    import control as ct

    missing = [key for key in kernel.param_names if key not in params]
    if missing:
        raise ValueError(f"block {name}: params lack {', '.join(missing)}")

    def _inputs(u):
        return tuple(np.asarray(u, dtype=float))

    updfcn = outfcn = None
    if kernel.update is not None:

        def updfcn(t, x, u, params):
            x = np.asarray(x, dtype=float)
            return stack_signals(kernel.update(t, x, _inputs(u), kernel.param_vector(params)))

    if kernel.output is not None:

        def outfcn(t, x, u, params):
            x = np.asarray(x, dtype=float)
            return stack_signals(kernel.output(t, x, _inputs(u), kernel.param_vector(params)))

    dims = {"states": list(states)} if kernel.update is not None else {}
    block = ct.nlsys(
        updfcn, outfcn, name=name, inputs=list(inputs), outputs=list(outputs), params=dict(params), **dims
    )
    setattr(block, KERNEL_ATTRIBUTE, kernel)
    return block


def kernel_of(block, params: dict | None = None) -> Kernel:
    """The `Kernel` of a block.

    A block made by `make_block` carries its own. Any other python-control block gets a
    wrapper around its own update and output functions, called with `params` (default:
    the block's ``params``); such a kernel is not `native`: it runs on one state vector at
    a time and numba cannot compile it.
    """
    kernel = getattr(block, KERNEL_ATTRIBUTE, None)
    if isinstance(kernel, Kernel):
        return kernel
    local = dict(block.params if params is None else params)
    update = output = None
    if block.nstates:

        def update(t, x, u, p):
            return tuple(np.asarray(block.updfcn(t, x, np.asarray(u, dtype=float), local), dtype=float).reshape(-1))

    if block.outfcn is not None:

        def output(t, x, u, p):
            return tuple(np.asarray(block.outfcn(t, x, np.asarray(u, dtype=float), local), dtype=float).reshape(-1))

    return Kernel(update=update, output=output, param_names=(), feedthrough=True, native=False)
