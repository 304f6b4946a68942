"""Fused right-hand side of an interconnected system of kernel blocks.

`fuse` reads a `control.InterconnectedSystem` built from blocks that carry a
`pvtol_design.model.blocks.Kernel` (the plant, the controllers, the actuator) and generates one
Python function that evaluates the whole loop: each block once per call, in signal order,
wired by the interconnection's own ``connect_map``, ``input_map`` and ``output_map``. The
same generated source serves two back ends:

- numpy: the function works on one state vector or on N of them side by side, for
  `scipy.integrate.solve_ivp` or the vectorized `integrate.rk45_batch`;
- numba (when installed): the function and the RK45 integrator of
  `integrate.make_compiled_rk45` are compiled, and trajectories run in parallel.

Parameters follow python-control's rule for interconnected systems: a block's value, then
the system's merged ``params``, then values passed to the call.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

from pvtol_design.model.blocks import HAVE_NUMBA, SINGULAR_MARGIN, kernel_of, stack_signals
from pvtol_design.simulation import compile_cache, integrate
from pvtol_design.simulation.compile_cache import CompiledLoop, Stop

ACCELERATORS = ("auto", "numba", "numpy")
#: |state| at which a loop with a cos-dividing block is singular (see `blocks.SINGULAR_MARGIN`).
SINGULAR_LIMIT = math.pi / 2 - SINGULAR_MARGIN
#: Stop code of a run that tumbled: |theta| beyond `simulate`'s ``theta_bound`` (`tumble_stops`).
#: One past `integrate`'s codes, so that a tumble is told apart from a state beyond the bound
#: (both are reported as status "diverged"; a sweep's tumble stop uses `integrate.DIVERGED`).
TUMBLED = 4


def tumble_stops(theta_index: int, theta_bound: float, singular_state: int | None = None) -> tuple[Stop, ...]:
    """The extra stop of a run that ends when |theta| > `theta_bound` (code `TUMBLED`), for
    the ``extra_stops`` of `integrate_dense` / `integrate_sampled`.

    Empty when it can never fire first: an infinite bound, or a loop that is singular on the
    same state at `SINGULAR_LIMIT` <= `theta_bound` (its own stop, tested first, fires no
    later); such loops then keep their own compiled integrators.
    """
    theta_bound = float(theta_bound)
    if not math.isfinite(theta_bound):
        return ()
    if singular_state is not None and singular_state == theta_index and theta_bound >= SINGULAR_LIMIT:
        return ()
    return (Stop(int(theta_index), theta_bound, TUMBLED, inclusive=False),)


@dataclass(frozen=True)
class FusedLoop:
    """An interconnected system turned into one generated right-hand side.

    Attributes
    ----------
    system : control.InterconnectedSystem
        The system it was made from.
    state_labels, input_labels, output_labels : tuple of str
        The system's signal names.
    params : ndarray
        Default parameter vector ``p`` (every block's kernel parameters, concatenated).
    param_labels : tuple of str
        ``"<block>.<key>"`` for each entry of `params`.
    singular_state : int or None
        Index of the state whose cosine a block divides by, if any.
    native : bool
        Whether every block has a native kernel (then numba can compile the loop, and the
        numpy functions accept N states side by side).
    source : str
        The generated Python source.
    rhs : callable
        ``rhs(t, x, ext, p) -> dx`` with numpy; x (n,) or (n, N), ext (n_in,) or (n_in, N),
        p (P,) or (P, N).
    outputs : callable
        ``outputs(t, x, ext, p) -> y`` (the system's outputs), same shapes.
    kernels : dict
        The block kernel functions `source` calls, by the names it calls them
        (``K<block>_upd``, ``K<block>_out``).
    held : tuple of str
        Outputs of the sampled-and-held block (``fuse(..., hold=...)``), read from
        ``ext[len(input_labels):]`` by `rhs`; empty for a continuous loop.
    command : callable or None
        ``command(t, x, ext, p)``: the held block's outputs now (with `held`).
    """

    system: object
    state_labels: tuple[str, ...]
    input_labels: tuple[str, ...]
    output_labels: tuple[str, ...]
    params: np.ndarray
    param_labels: tuple[str, ...]
    singular_state: int | None
    native: bool
    source: str
    rhs: Callable = field(repr=False)
    outputs: Callable = field(repr=False)
    kernels: dict = field(repr=False)
    held: tuple[str, ...] = ()
    command: Callable | None = field(default=None, repr=False)

    def param_vector(self, overrides: dict | None = None) -> np.ndarray:
        """`params` with python-control style overrides by key (applied to every block)."""
        if not overrides:
            return self.params.copy()
        return _param_vector(self.system, overrides)[0]

    def stops(self, extra: Sequence[Stop] = ()) -> tuple[Stop, ...]:
        """The loop's stop conditions: |theta| >= `SINGULAR_LIMIT` if a block divides by its cosine, then `extra`."""
        own = ()
        if self.singular_state is not None:
            own = (Stop(self.singular_state, SINGULAR_LIMIT, integrate.SINGULAR, inclusive=True),)
        return own + tuple(extra)

    def stop_check(self, extra: Sequence[Stop] = ()) -> Callable[[np.ndarray], np.ndarray]:
        """``check(y) -> codes`` for `integrate.rk45_batch`: the numpy form of `stops(extra)`."""
        stops = self.stops(extra)

        def check(y):
            y = np.asarray(y)
            codes = np.zeros(y.shape[1:] or (), dtype=int).reshape(-1)
            with np.errstate(invalid="ignore"):
                for stop in stops:
                    value = np.abs(y[stop.index]).reshape(-1)
                    hit = (value >= stop.limit) if stop.inclusive else (value > stop.limit)
                    codes[(codes == 0) & hit] = stop.code
            return codes

        return check

    def check(self, y: np.ndarray) -> np.ndarray:
        """`integrate.SINGULAR` where |theta| >= `SINGULAR_LIMIT` (if a block divides by its cosine)."""
        return self.stop_check()(y)

    def compiled(self, extra_stops: Sequence[Stop] = ()) -> CompiledLoop:
        """The numba-compiled integrators (``dense``, ``batch``) of this loop, cached on disk.

        `extra_stops` are stop conditions after the loop's own (a sweep's tumbling bound);
        see `compile_cache.load` for where the compiled code lives and how faults are handled.
        """
        if not HAVE_NUMBA:
            raise RuntimeError("numba is not installed: pip install numba")
        if not self.native:
            raise ValueError("numba cannot compile this loop: a block has no native kernel")
        return compile_cache.load(self.source, self.kernels, self.stops(extra_stops))


def _local_params(system, block, overrides=None) -> dict:
    """A block's parameters as python-control sees them in `system`."""
    local = dict(block.params)
    local.update(system.params)
    if overrides:
        local.update(overrides)
    return local


def _param_vector(system, overrides=None):
    values, labels, slices = [], [], []
    for block in system.syslist:
        local = _local_params(system, block, overrides)
        kernel = kernel_of(block, local)
        start = len(values)
        values.extend(float(local[key]) for key in kernel.param_names)
        labels.extend(f"{block.name}.{key}" for key in kernel.param_names)
        slices.append((start, len(values)))
    return np.array(values, dtype=float), tuple(labels), slices


def _signal_sum(row: np.ndarray, names: list[str]) -> str:
    terms = []
    for j in np.flatnonzero(row):
        gain = float(row[j])
        terms.append(names[j] if gain == 1.0 else f"({gain!r} * {names[j]})")
    return " + ".join(terms) if terms else "0.0"


def fuse(system, *, hold: str | None = None) -> FusedLoop:
    """Generate the fused right-hand side of `system`.

    Parameters
    ----------
    system : control.InterconnectedSystem
        Made with `control.interconnect` from blocks that carry a `blocks.Kernel` (every
        block of this package does).
    hold : str, optional
        Name of a static block (the controller) to run as a sampled-data law: the generated
        right-hand side reads that block's outputs from ``ext[n_in:]`` (the held values), and
        ``command(t, x, ext, p)`` / ``command_into`` compute them (see `integrate_sampled`).

    Returns
    -------
    FusedLoop

    Raises
    ------
    TypeError
        If a block has no kernel.
    ValueError
        If the blocks form an algebraic loop, or a cos-singular input is not a state.
    """
    writer = _LoopWriter(system)
    held_index = writer.held_index(hold)
    lines, derivs, done_inputs = writer.build(held_index)
    source = writer.source(lines, derivs, done_inputs)
    held_labels: tuple[str, ...] = ()
    if held_index is not None:  # the held block's outputs now, from the loop with every block computed
        held_labels = tuple(writer.blocks[held_index].output_labels)
        source += writer.command_source(held_index)
    namespace: dict = {"_stack": stack_signals, "np": np}
    for j, kernel in enumerate(writer.kernels):
        if kernel.update is not None:
            namespace[f"K{j}_upd"] = kernel.update
        if kernel.output is not None:
            namespace[f"K{j}_out"] = kernel.output
    ns = dict(namespace)
    exec(compile(source, "<fused>", "exec"), ns)  # noqa: S102 - our own generated code
    return FusedLoop(
        system=system,
        state_labels=tuple(system.state_labels),
        input_labels=tuple(system.input_labels),
        output_labels=tuple(system.output_labels),
        params=writer.p0,
        param_labels=writer.labels,
        singular_state=writer.singular_state(),
        native=all(k.native for k in writer.kernels),
        source=source,
        rhs=ns["rhs"],
        outputs=ns["outputs"],
        kernels={k: v for k, v in namespace.items() if k.startswith("K")},
        held=held_labels,
        command=ns.get("command"),
    )


class _LoopWriter:
    """The source text of a fused loop's functions, from its blocks' kernels and connection maps."""

    def __init__(self, system) -> None:
        self.blocks = blocks = list(system.syslist)
        self.kernels = [kernel_of(b, _local_params(system, b)) for b in blocks]
        self.cmap, self.imap, self.omap = system.connect_map, system.input_map, system.output_map
        self.p0, self.labels, self.p_slices = _param_vector(system)
        self.st_off, self.in_off, self.out_off = [], [], []
        s = i = o = 0
        for b in blocks:
            self.st_off.append(s)
            self.in_off.append(i)
            self.out_off.append(o)
            s, i, o = s + b.nstates, i + b.ninputs, o + b.noutputs
        self.y_names = [f"y{j}" for j in range(o)]
        self.ext_names = [f"ext[{k}]" for k in range(system.ninputs)]
        self.n_ext = system.ninputs

    def input_expr(self, idx: int) -> str:
        parts = [p for p in (_signal_sum(self.cmap[idx], self.y_names), _signal_sum(self.imap[idx], self.ext_names))
                 if p != "0.0"]
        return " + ".join(parts) if parts else "0.0"

    def held_index(self, hold: str | None) -> int | None:
        """The index of the static block `hold` (ValueError if there is none or it has states)."""
        if hold is None:
            return None
        names = [b.name for b in self.blocks]
        if hold not in names:
            raise ValueError(f"hold: no block named {hold!r} in the loop (blocks: {', '.join(names)})")
        if self.blocks[names.index(hold)].nstates:
            raise ValueError(f"hold: block {hold!r} has states; only a static block can be sampled and held")
        return names.index(hold)

    def x_slice(self, b: int) -> str:
        return f"x[{self.st_off[b]}:{self.st_off[b] + self.blocks[b].nstates}]"

    def p_slice(self, b: int) -> str:
        lo, hi = self.p_slices[b]
        return f"p[{lo}:{hi}]"

    def owner(self, j: int) -> int:
        """The block whose outputs include loop output `j`."""
        return next(k for k in range(len(self.blocks)) if self.out_off[k] <= j < self.out_off[k] + self.blocks[k].noutputs)

    def build(self, held: int | None):
        """(body lines, derivative names, inputs computed) of the generated functions; `held`
        is the index of a block whose outputs are read from ext[n_ext:] instead of computed
        (None: every block computed)."""
        lines: list[str] = []
        done_inputs: set[int] = set()
        ready = [False] * len(self.blocks)

        def emit_inputs(b):
            names = []
            for idx in range(self.in_off[b], self.in_off[b] + self.blocks[b].ninputs):
                if idx not in done_inputs:
                    lines.append(f"    u{idx} = {self.input_expr(idx)}")
                    done_inputs.add(idx)
                names.append(f"u{idx}")
            return "(" + "".join(f"{n}, " for n in names) + ")"

        def emit_outputs(b, u_tuple):
            first, count = self.out_off[b], self.blocks[b].noutputs
            if b == held:
                lines.extend(f"    y{first + k} = ext[{self.n_ext + k}]" for k in range(count))
            elif self.kernels[b].output is None:
                lines.extend(f"    y{first + k} = x[{self.st_off[b] + k}]" for k in range(count))
            else:
                lines.append(f"    o{b} = K{b}_out(t, {self.x_slice(b)}, {u_tuple}, {self.p_slice(b)})")
                lines.extend(f"    y{first + k} = o{b}[{k}]" for k in range(count))
            ready[b] = True

        # Blocks whose outputs do not depend on their inputs come first (a held one too).
        for b, kernel in enumerate(self.kernels):
            if kernel.output is None or not kernel.feedthrough or b == held:
                emit_outputs(b, "(" + "0.0, " * self.blocks[b].ninputs + ")")
        # Then blocks with feedthrough, each once all its sources are ready.
        while not all(ready):
            progressed = False
            for b in range(len(self.blocks)):
                if ready[b]:
                    continue
                rows = self.cmap[self.in_off[b]:self.in_off[b] + self.blocks[b].ninputs]
                owners = {self.owner(j) for j in np.flatnonzero(np.any(rows != 0, axis=0))}
                if all(ready[k] for k in owners):
                    emit_outputs(b, emit_inputs(b))
                    progressed = True
            if not progressed:
                raise ValueError("the blocks form an algebraic loop: the fused path cannot order them")
        derivs = []
        for b, kernel in enumerate(self.kernels):
            if kernel.update is not None:
                lines.append(f"    d{b} = K{b}_upd(t, {self.x_slice(b)}, {emit_inputs(b)}, {self.p_slice(b)})")
                derivs.extend(f"d{b}[{k}]" for k in range(self.blocks[b].nstates))
        return lines, derivs, done_inputs

    def source(self, lines, derivs, done_inputs) -> str:
        """``rhs``, ``rhs_into`` and ``outputs``."""
        body = "\n".join(lines)
        sig_names = self.y_names + [f"u{idx}" for idx in range(self.cmap.shape[0])]
        all_inputs = "\n".join(f"    u{idx} = {self.input_expr(idx)}" for idx in range(self.cmap.shape[0])
                               if idx not in done_inputs)
        out_exprs = [_signal_sum(row, sig_names) for row in self.omap]
        return (
            "def rhs(t, x, ext, p):\n" + body + "\n    return _stack((" + ", ".join(derivs) + ",))\n\n"
            "def rhs_into(t, x, ext, p, out):\n" + body + "\n"
            + "".join(f"    out[{k}] = {d}\n" for k, d in enumerate(derivs))
            + "\n"
            "def outputs(t, x, ext, p):\n" + body + "\n" + (all_inputs + "\n" if all_inputs else "")
            + "    return _stack((" + ", ".join(out_exprs) + ",))\n"
        )

    def command_source(self, held: int) -> str:
        """``command`` and ``command_into``: the held block's outputs from the loop with every block computed."""
        full, _, _ = self.build(None)
        outs = [f"y{self.out_off[held] + k}" for k in range(self.blocks[held].noutputs)]
        return (
            "\ndef command(t, x, ext, p):\n" + "\n".join(full) + "\n    return _stack((" + ", ".join(outs) + ",))\n"
            "\ndef command_into(t, x, ext, p, out):\n" + "\n".join(full) + "\n"
            + "".join(f"    out[{k}] = {o}\n" for k, o in enumerate(outs))
        )

    def singular_state(self) -> int | None:
        """The loop state a law divides by cos of (ValueError if that input is not a plant state)."""
        singular = None
        for b, kernel in enumerate(self.kernels):
            if kernel.cos_singular_input is None:
                continue
            idx = self.in_off[b] + self.blocks[b].input_labels.index(kernel.cos_singular_input)
            sources = np.flatnonzero(self.cmap[idx])
            owner = [self.owner(int(sources[0]))] if len(sources) == 1 else []
            if not owner or self.kernels[owner[0]].output is not None:
                raise ValueError(f"input {kernel.cos_singular_input!r} of {self.blocks[b].name!r} is not a plant state")
            singular = self.st_off[owner[0]] + int(sources[0] - self.out_off[owner[0]])
        return singular


def resolve_accelerator(accelerator: str, loop: FusedLoop | None = None, method: str = "RK45") -> str:
    """'numba' or 'numpy' for an `accelerator` option.

    ``"auto"`` picks numba when it is installed, every block of `loop` has a native kernel
    and the method is RK45 (the compiled integrator's); else numpy, which integrates with
    `scipy.integrate.solve_ivp` and any of its methods.
    """
    if accelerator not in ACCELERATORS:
        raise ValueError(f"accelerator must be one of {', '.join(ACCELERATORS)}, got {accelerator!r}")
    native = loop is None or loop.native
    if accelerator == "auto":
        return "numba" if HAVE_NUMBA and native and method == "RK45" else "numpy"
    if accelerator == "numba":
        if not HAVE_NUMBA:
            raise ValueError("accelerator 'numba' needs numba, which cannot be imported here (pip install numba)")
        if not native:
            raise ValueError("accelerator 'numba' needs blocks made by pvtol_design (a block has no kernel)")
        if method != "RK45":
            raise ValueError(f"accelerator 'numba' integrates with RK45 only, got method {method!r}")
    return accelerator


#: Seconds the numpy path takes per simulated second of one trajectory at rtol 1e-9
#: (measured: Algorithm 1 1.6e-3, Algorithm 3 0.8e-3 on a 2-core AMD EPYC; benchmarks/).
NUMPY_SECONDS_PER_SECOND = 2e-3
_NUMPY_SPENT: dict[str, float] = {}  # loop key -> estimated numpy seconds spent in this process
_BACKGROUND: set[str] = set()  # loops compiling in a background process started by this one


def _worth_compiling(loop: FusedLoop, duration: float, extra_stops: Sequence[Stop] = ()) -> bool:
    """For ``accelerator="auto"``: whether one trajectory should wait for numba to compile.

    True when the numpy path would take longer (this run and the earlier numpy runs of the
    same loop in this process together: a notebook's loop of simulations) than loading the
    dense integrator from the disk cache (`compile_cache.LOAD_SECONDS`, numba's first
    dispatch in a process) or, with nothing cached, than compiling it. Otherwise the run takes the numpy path,
    says so once, and the integrator is compiled in a background process for later runs
    (`compile_cache.warm_in_background`; ``PVTOL_DESIGN_BACKGROUND_COMPILE=0`` turns it off).
    """
    estimate = NUMPY_SECONDS_PER_SECOND * float(duration)
    compiled = loop.compiled(extra_stops)
    if getattr(compiled.module.dense, "signatures", None):
        return True  # compiled or loaded in this process already
    spent = _NUMPY_SPENT.get(compiled.key, 0.0) + estimate  # this process's numpy work on the loop
    if compiled.is_compiled("dense"):
        worth = spent >= compile_cache.LOAD_SECONDS  # loading costs more than short numpy runs
    else:
        worth = spent >= compile_cache.COMPILE_SECONDS["dense"]
    if worth:
        return True
    _NUMPY_SPENT[compiled.key] = spent
    if compiled.is_compiled("dense"):
        return False
    if compiled.path is not None and compiled.key not in _BACKGROUND:
        _BACKGROUND.add(compiled.key)  # one background compile per loop and process
        background = compile_cache.warm_in_background(
            compiled.path, "dense", len(loop.state_labels), len(loop.input_labels), loop.params.size
        )
        if background:
            compile_cache.notify(
                f"numba has not compiled this loop yet: running it with numpy (about {max(estimate, 0.01):.2g} s) "
                f"instead of compiling now (about {compile_cache.COMPILE_SECONDS['dense']:.0f} s); "
                "compiling it in the background for later runs",
                key=f"auto-numpy-{compiled.key}",
            )
    return False


def integrate_dense(
    loop: FusedLoop,
    x0: np.ndarray,
    t_eval: np.ndarray,
    ext: np.ndarray,
    p: np.ndarray,
    *,
    rtol: float,
    atol: float,
    bound: float,
    accelerator: str = "auto",
    method: str = "RK45",
    max_step: float = math.inf,
    extra_stops: Sequence[Stop] = (),
) -> tuple[np.ndarray, int, float, int]:
    """One trajectory at the times `t_eval` (RK45, scipy's step control).

    `extra_stops` are stop conditions after the loop's own (`FusedLoop.stops`), e.g.
    `tumble_stops`: the compiled integrator tests them after each step (through
    `FusedLoop.compiled`), the numpy path as terminal `solve_ivp` events. Where such a stop
    ends a compiled run, its time is then located as solve_ivp locates an event (a short
    numpy run over the last step from the last sample before it, to the solver's
    tolerance), and the samples end before it, as on the numpy path.

    Returns
    -------
    states : ndarray, shape (len(t_eval), n)
        States at `t_eval`; rows past the stop are NaN.
    n_reached : int
        How many rows of `states` were reached.
    t_end : float
        Where the run stopped.
    status : int
        `integrate.OK`, `DIVERGED`, `SINGULAR` or `FAILED`, or the code of an extra stop.
    """
    x0 = np.asarray(x0, dtype=float)
    t_eval = np.asarray(t_eval, dtype=float)
    ext = np.asarray(ext, dtype=float)
    extra_stops = tuple(extra_stops)
    chosen = resolve_accelerator(accelerator, loop, method)
    if chosen == "numba" and accelerator == "auto" and not _worth_compiling(loop, t_eval[-1] - t_eval[0], extra_stops):
        chosen = "numpy"
    if chosen == "numba":
        ys, n_out, t_end, status = loop.compiled(extra_stops).call(
            "dense", x0, t_eval, ext, p, float(rtol), float(atol), float(bound), float(max_step)
        )
        n_out, t_end, status = int(n_out), float(t_end), int(status)
        extra = [stop for stop in extra_stops if stop.code == status]
        if extra and n_out and t_end > t_eval[0]:
            n_out, t_end = _locate_stop(loop, ys, n_out, t_end, t_eval, ext, p, extra[0], rtol=rtol, atol=atol,
                                        max_step=max_step)
        elif status == integrate.DIVERGED and n_out and t_end > t_eval[0] and math.isfinite(bound):
            n_out, t_end = _locate_bound(loop, ys, n_out, t_end, t_eval, ext, p, float(bound), rtol=rtol,
                                         atol=atol, max_step=max_step)
        return ys, n_out, t_end, status
    return _solve_ivp_dense(
        loop, x0, t_eval, ext, p, rtol=rtol, atol=atol, bound=bound, method=method, max_step=max_step,
        extra_stops=extra_stops,
    )


def _stop_event(stop: Stop):
    """A terminal solve_ivp event that crosses zero where |y[stop.index]| = stop.limit."""
    index, limit = int(stop.index), float(stop.limit)

    def event(t, x):
        return limit - abs(x[index])

    event.terminal = True
    return event


def _locate_stop(loop, ys, n_out, t_end, t_eval, ext, p, stop, *, rtol, atol, max_step):
    """(n_reached, t_stop) of a compiled run that `stop` ended at the end of a step, t_end.

    The crossing lies after the last sample at which `stop` does not hold: from there to
    t_end, solve_ivp (RK45, same tolerances) locates it as an event. The rows of `ys` after
    it are set to NaN. When the short run does not cross (its error puts the crossing just
    past t_end), t_end stands.
    """
    from scipy.integrate import solve_ivp  # lazy: only a run that such a stop ended needs scipy

    def holds(row):
        value = abs(row[stop.index])
        return value >= stop.limit if stop.inclusive else value > stop.limit

    start = n_out - 1
    while start > 0 and holds(ys[start]):
        start -= 1
    t0 = float(t_eval[start])
    if not t0 < t_end:
        return n_out, t_end
    sol = solve_ivp(lambda t, x: loop.rhs(t, x, ext, p), (t0, t_end), ys[start], method="RK45", rtol=rtol,
                    atol=atol, events=[_stop_event(stop)], max_step=max_step)
    if sol.status == 1 and sol.t_events[0].size:
        t_end = float(sol.t_events[0][0])
    reached = start + 1 + int(np.count_nonzero(t_eval[start + 1:n_out] <= t_end))
    ys[reached:n_out] = np.nan
    return reached, t_end


def _locate_bound(loop, ys, n_out, t_end, t_eval, ext, p, bound: float, *, rtol, atol, max_step):
    """`_locate_stop` for the state bound: where max |state| reaches `bound`, located by a
    short solve_ivp run from the last sample, as the numpy path's terminal event locates it
    (the compiled run stops at the end of the step that crossed it). A non-finite state
    (no crossing to locate) leaves t_end as it is."""
    from scipy.integrate import solve_ivp  # lazy

    start = n_out - 1
    while start > 0 and not np.max(np.abs(ys[start])) < bound:
        start -= 1
    t0 = float(t_eval[start])
    if not (t0 < t_end and np.all(np.isfinite(ys[start]))):
        return n_out, t_end

    def diverge(t, x):
        return bound - np.max(np.abs(x)) if np.all(np.isfinite(x)) else -1.0

    diverge.terminal = True
    sol = solve_ivp(lambda t, x: loop.rhs(t, x, ext, p), (t0, t_end), ys[start], method="RK45", rtol=rtol,
                    atol=atol, events=[diverge], max_step=max_step)
    if sol.status == 1 and sol.t_events[0].size:
        t_end = float(sol.t_events[0][0])
    reached = start + 1 + int(np.count_nonzero(t_eval[start + 1:n_out] <= t_end))
    ys[reached:n_out] = np.nan
    return reached, t_end


def _solve_ivp_dense(loop, x0, t_eval, ext, p, *, rtol, atol, bound, method, max_step, extra_stops=()):
    from scipy.integrate import solve_ivp  # lazy: the compiled paths do not need scipy
    ys = np.full((t_eval.size, x0.size), np.nan)
    status0 = integrate._stop_codes(x0[:, None], loop.stop_check(extra_stops), bound)[0]
    if status0:
        ys[0] = x0
        return ys, 1, float(t_eval[0]), int(status0)

    def fun(t, x):
        return loop.rhs(t, x, ext, p)

    def diverge(t, x):
        return bound - np.max(np.abs(x)) if np.all(np.isfinite(x)) else -1.0

    diverge.terminal = True
    events = [diverge]
    codes = [integrate.DIVERGED]
    if loop.singular_state is not None:
        idx = loop.singular_state

        def singular(t, x):
            return SINGULAR_LIMIT - abs(x[idx])

        singular.terminal = True
        events.append(singular)
        codes.append(integrate.SINGULAR)
    for stop in extra_stops:
        events.append(_stop_event(stop))
        codes.append(int(stop.code))
    sol = solve_ivp(
        fun, (t_eval[0], t_eval[-1]), x0, method=method, t_eval=t_eval, rtol=rtol, atol=atol, events=events, max_step=max_step
    )
    t_out = np.asarray(sol.t, dtype=float)  # a solver that fails on its first step returns lists
    n_out = t_out.size
    if n_out:
        ys[:n_out] = np.asarray(sol.y).reshape(x0.size, n_out).T
    else:  # not even t_eval[0] recorded: the run starts there, and stops
        ys[0], n_out, t_out = x0, 1, t_eval[:1]
    if sol.status == 1:
        fired = [(float(times[0]), k) for k, times in enumerate(sol.t_events) if times.size]
        t_end, first = min(fired)
        status = codes[first]
    elif sol.status == 0:
        status, t_end = integrate.OK, float(t_eval[-1])
    else:
        status, t_end = integrate.FAILED, float(t_out[-1])
    return ys, n_out, t_end, status


def integrate_many(
    loop: FusedLoop,
    x0s: np.ndarray,
    t_final: float,
    exts: np.ndarray,
    ps: np.ndarray,
    *,
    rtol: float,
    atol: float,
    bound: float,
    accelerator: str = "auto",
    max_step: float = math.inf,
    progress: Callable[[int], None] | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Many trajectories to `t_final`: final states (N, n), stop times (N,), status codes (N,).

    `x0s` is (N, n); `exts` (N, n_in) and `ps` (N, P) hold each trajectory's external inputs
    and parameters.
    """
    x0s = np.ascontiguousarray(x0s, dtype=float)
    exts = np.ascontiguousarray(exts, dtype=float)
    ps = np.ascontiguousarray(ps, dtype=float)
    if not loop.native:
        raise ValueError("batch integration needs blocks made by pvtol_design (a block has no kernel)")
    if resolve_accelerator(accelerator, loop) == "numba":
        y_end, t_end, status = loop.compiled().call(
            "batch", x0s, float(t_final), exts, ps, float(rtol), float(atol), float(bound), float(max_step)
        )
        if progress is not None:
            progress(x0s.shape[0])
        return y_end, t_end, status
    y_end, t_end, status = integrate.rk45_batch(
        loop.rhs,
        x0s.T,
        float(t_final),
        args=(exts.T, ps.T),
        rtol=rtol,
        atol=atol,
        check=loop.check,
        bound=bound,
        max_step=max_step,
        progress=progress,
    )
    return y_end.T, t_end, status


def integrate_sampled(
    loop: FusedLoop,
    x0: np.ndarray,
    t_eval: np.ndarray,
    ext: np.ndarray,
    p: np.ndarray,
    *,
    rtol: float,
    atol: float,
    bound: float,
    sample_time: float,
    delay: float = 0.0,
    accelerator: str = "auto",
    max_step: float = math.inf,
    extra_stops: Sequence[Stop] = (),
) -> tuple[np.ndarray, np.ndarray, int, float, int]:
    """One sampled-data trajectory of a loop fused with ``hold=`` (zero-order hold, delay).

    The held block samples the state every `sample_time` (from t_eval[0]) and its output
    drives the loop from `delay` later until the next command applies; before the first,
    the command computed at x0 holds. Between switching instants the loop is integrated by
    RK45 (scipy's step control) with the held values constant. `extra_stops` are stop
    conditions after the loop's own (e.g. `tumble_stops`), tested where the loop's own are:
    after each step compiled, at each switching instant on the numpy path.

    Returns
    -------
    states : ndarray, shape (len(t_eval), n)
    held : ndarray, shape (len(t_eval), len(loop.held))
        The held values applied at each output time.
    n_reached, t_end, status
        As `integrate_dense`.
    """
    if not loop.held:
        raise ValueError("integrate_sampled needs a loop fused with hold=<controller name>")
    args = [np.asarray(a, dtype=float) for a in (x0, t_eval, ext, p)]
    scalars = (float(rtol), float(atol), float(bound), float(max_step), float(sample_time), float(delay))
    extra_stops = tuple(extra_stops)
    if resolve_accelerator(accelerator, loop) == "numba":
        ys, us, n_out, t_end, status, _ = loop.compiled(extra_stops).call("sampled", *args, *scalars, len(loop.held))
        return ys, us, int(n_out), float(t_end), int(status)
    check = None
    if extra_stops:
        stops = loop.stop_check(extra_stops)

        def check(y):
            return int(stops(y[:, None])[0])

    return sampled_numpy(loop, *args, *scalars, check=check)


def sampled_numpy(loop, x0, t_eval, ext, p, rtol, atol, bound, max_step, ts, delay, *, check=None, final=False):
    """`integrate_sampled` with scipy's solve_ivp between switching instants (`run_sampled`).

    `check(y)` replaces the loop's stop check (a sweep adds its tumbling bound); with
    `final` the state where the run ended is returned last too.
    """
    from scipy.integrate import solve_ivp

    n_held = len(loop.held)

    def segment(t, seg_end, y, held, inside):
        e = np.concatenate([ext, held])
        sol = solve_ivp(lambda tt, xx: loop.rhs(tt, xx, e, p), (t, seg_end), y, method="RK45", rtol=rtol,
                        atol=atol, max_step=max_step, dense_output=bool(inside.size))
        return (sol.sol(inside).T if inside.size and sol.success else None), sol.y[:, -1], sol.success

    def command(t, y, held):
        return np.asarray(loop.command(t, y, np.concatenate([ext, held]), p), dtype=float)

    if check is None:
        own = loop.stop_check()

        def check(y):
            return int(own(y[:, None])[0])

    return run_sampled(segment, command, check, x0, t_eval, n_held, bound, ts, delay, final=final)


def run_sampled(segment, command, check, x0, t_eval, n_held, bound, ts, delay, *, final=False):
    """The sampled-data schedule of ``rk45_template.sampled``, driving any segment integrator.

    ``segment(t, t_end, y, held, inside) -> (states at inside or None, y(t_end), success)``
    integrates with the held values constant; ``command(t, y, held)`` is the held block's
    output now; ``check(y)`` a stop code (0: go on). Returns as `integrate_sampled`.
    """
    t0, t_final = float(t_eval[0]), float(t_eval[-1])
    held = command(t0, np.asarray(x0, dtype=float), np.zeros(n_held))
    queue: list[tuple[float, np.ndarray]] = []
    ys = np.full((t_eval.size, x0.size), np.nan)
    us = np.full((t_eval.size, n_held), np.nan)
    ys[0], us[0] = x0, held
    n_out, t, y, sample = 1, t0, np.array(x0, dtype=float), 1
    while t < t_final:
        next_sample = t0 + sample * ts
        seg_end = min(next_sample, t_final, queue[0][0] if queue else math.inf)
        inside = t_eval[n_out:][t_eval[n_out:] <= seg_end]
        values, y, ok = segment(t, seg_end, y, held, inside)
        if values is not None:
            ys[n_out:n_out + inside.size], us[n_out:n_out + inside.size] = values, held
            n_out += inside.size
        if not ok:
            return _sampled_result(ys, us, n_out, t, integrate.FAILED, y, final)
        t = seg_end
        if not np.all(np.abs(y) <= bound):
            return _sampled_result(ys, us, n_out, t, integrate.DIVERGED, y, final)
        code = check(y)
        if code:
            return _sampled_result(ys, us, n_out, t, code, y, final)
        if t >= t_final:
            break
        if queue and queue[0][0] == t:  # an older command arrives first
            held = queue.pop(0)[1]
        if t == next_sample:
            cmd = command(t, y, held)
            sample += 1
            if delay == 0.0:
                held = cmd
            else:
                arrive = t + delay
                grid = t0 + round((arrive - t0) / ts) * ts
                queue.append((grid if abs(arrive - grid) <= 1e-9 * ts else arrive, cmd))
    return _sampled_result(ys, us, n_out, t, integrate.OK, y, final)


def _sampled_result(ys, us, n_out, t, code, y, final):
    return (ys, us, n_out, t, code, y) if final else (ys, us, n_out, t, code)
