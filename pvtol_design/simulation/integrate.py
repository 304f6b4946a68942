"""Adaptive Dormand-Prince RK45, the same method and step control as scipy's ``RK45``.

Two implementations of one algorithm:

- `rk45_batch`, plain numpy: N trajectories advance together, each with its own step size
  (a trial step for every unfinished trajectory per iteration, accepted or rejected per
  trajectory).
- `make_compiled_rk45`, the same per trajectory compiled with numba (optional dependency),
  in parallel over trajectories, with dense output at requested times.

Both copy scipy's ``RK45`` step by step (Butcher tableau, error norm, initial step, safety
factor 0.9, step factor limits 0.2 and 10, 4th-order dense output), so a run takes the same
steps as ``scipy.integrate.solve_ivp(method="RK45")`` (and hence python-control's
``input_output_response``) up to rounding.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

# Outcome codes of an integration, per trajectory.
RUNNING = -1
#: Reached the final time.
OK = 0
#: A state left the bound or became non-finite.
DIVERGED = 1
#: The check function reported a singular state (|theta| >= pi/2 for Algorithms 2, 3).
SINGULAR = 2
#: The step size fell below the resolution of t (the solver could not go on).
FAILED = 3
STATUS_NAMES = {OK: "ok", DIVERGED: "diverged", SINGULAR: "singular", FAILED: "failed"}

# Dormand-Prince 5(4) tableau, as in scipy.integrate._ivp.rk.RK45.
C = np.array([0, 1 / 5, 3 / 10, 4 / 5, 8 / 9, 1])
A = np.array(
    [
        [0, 0, 0, 0, 0],
        [1 / 5, 0, 0, 0, 0],
        [3 / 40, 9 / 40, 0, 0, 0],
        [44 / 45, -56 / 15, 32 / 9, 0, 0],
        [19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729, 0],
        [9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656],
    ]
)
B = np.array([35 / 384, 0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84])
E = np.array([-71 / 57600, 0, 71 / 16695, -71 / 1920, 17253 / 339200, -22 / 525, 1 / 40])
P = np.array(
    [
        [1, -8048581381 / 2820520608, 8663915743 / 2820520608, -12715105075 / 11282082432],
        [0, 0, 0, 0],
        [0, 131558114200 / 32700410799, -68118460800 / 10900136933, 87487479700 / 32700410799],
        [0, -1754552775 / 470086768, 14199869525 / 1410260304, -10690763975 / 1880347072],
        [0, 127303824393 / 49829197408, -318862633887 / 49829197408, 701980252875 / 199316789632],
        [0, -282668133 / 205662961, 2019193451 / 616988883, -1453857185 / 822651844],
        [0, 40617522 / 29380423, -110615467 / 29380423, 69997945 / 29380423],
    ]
)
SAFETY = 0.9
MIN_FACTOR = 0.2
MAX_FACTOR = 10.0
ERROR_EXPONENT = -1 / 5  # -1 / (error estimator order + 1)


def _rms(v: np.ndarray) -> np.ndarray:
    """RMS over the state axis (axis 0), as scipy's ``norm``."""
    return np.sqrt(np.sum(v * v, axis=0) / v.shape[0])


def _initial_step(fun, t0, y0, f0, t_bound, rtol, atol, args):
    """scipy's ``select_initial_step`` for every column of y0."""
    interval = t_bound - t0
    if np.all(interval == 0):  # as scipy: no step on an empty interval
        return np.zeros_like(interval, dtype=float)
    scale = atol + np.abs(y0) * rtol
    d0 = _rms(y0 / scale)
    d1 = _rms(f0 / scale)
    h0 = np.where((d0 < 1e-5) | (d1 < 1e-5), 1e-6, 0.01 * d0 / np.where(d1 == 0, 1.0, d1))
    h0 = np.minimum(h0, interval)
    f1 = fun(t0 + h0, y0 + h0 * f0, *args)
    d2 = _rms((f1 - f0) / scale) / h0
    dmax = np.maximum(d1, d2)
    with np.errstate(divide="ignore"):
        h1 = np.where(
            (d1 <= 1e-15) & (d2 <= 1e-15),
            np.maximum(1e-6, h0 * 1e-3),
            (0.01 / np.where(dmax == 0, 1.0, dmax)) ** (1 / 5),
        )
    return np.minimum(np.minimum(100 * h0, h1), interval)


def _subset(args, idx):
    """Columns idx of every per-trajectory argument (2-D arrays whose last axis is N)."""
    return tuple(a[:, idx] if a.ndim == 2 and a.shape[1] > 1 else a for a in args)


def rk45_batch(
    fun: Callable[..., np.ndarray],
    y0: np.ndarray,
    t_final: float,
    *,
    args: tuple[np.ndarray, ...] = (),
    rtol: float = 1e-9,
    atol: float = 1e-11,
    check: Callable[[np.ndarray], np.ndarray] | None = None,
    bound: float = 1e6,
    max_step: float = np.inf,
    progress: Callable[[int], None] | None = None,
    dense: DenseOutput | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Integrate N initial states together from t = 0 to `t_final` with RK45.

    Parameters
    ----------
    fun : callable
        ``fun(t, y, *args) -> dy`` with t of shape (N,), y and dy of shape (n, N).
    y0 : ndarray, shape (n, N)
        Initial states, one column per trajectory.
    t_final : float
        Final time [s].
    args : tuple of ndarray
        Extra arguments of `fun`, each (k, N) per trajectory or (k, 1) shared.
    rtol, atol : float
        Tolerances, as in scipy's ``solve_ivp``.
    check : callable, optional
        ``check(y) -> codes`` (int array of shape (N,), 0 for fine, `SINGULAR` to stop),
        evaluated on every accepted state.
    bound : float
        A trajectory with a state of absolute value above `bound` (or non-finite) stops
        as `DIVERGED`.
    max_step : float
        Largest step [s], as scipy's ``max_step`` (default: no limit).
    progress : callable, optional
        Called with the number of trajectories that finished since the last call.
    dense : DenseOutput, optional
        Record states at given times (scipy's RK45 interpolant), filled in place.

    Returns
    -------
    y_end : ndarray, shape (n, N)
        State where each trajectory stopped.
    t_end : ndarray, shape (N,)
        Time where each trajectory stopped.
    status : ndarray of int, shape (N,)
        `OK`, `DIVERGED`, `SINGULAR` or `FAILED`.
    """
    y = np.array(y0, dtype=float)
    n, n_traj = y.shape
    t = np.zeros(n_traj)
    status = np.full(n_traj, RUNNING)
    codes = _stop_codes(y, check, bound)
    status[codes > 0] = codes[codes > 0]
    f = np.zeros_like(y)
    h = np.zeros(n_traj)
    retry = np.zeros(n_traj, dtype=bool)  # rejected at least once in the current step
    act = np.flatnonzero(status == RUNNING)
    if act.size:
        sub = _subset(args, act)
        f[:, act] = fun(t[act], y[:, act], *sub)
        h[act] = np.minimum(_initial_step(fun, t[act], y[:, act], f[:, act], t_final, rtol, atol, sub), max_step)
    k = np.empty((7, n, n_traj))
    if dense is not None:
        dense.start(y)
    while act.size:
        sub = _subset(args, act)
        ta, ya, fa, ha = t[act], y[:, act], f[:, act], h[act]
        min_step = 10 * np.abs(np.nextafter(ta, np.inf) - ta)
        fresh = ~retry[act]
        ha = np.where(fresh, np.where(ha > max_step, max_step, np.maximum(ha, min_step)), ha)
        too_small = ~fresh & (ha < min_step)
        t_new = np.minimum(ta + ha, t_final)
        hh = t_new - ta
        ka = k[:, :, : act.size]
        ka[0] = fa
        for s in range(1, 6):
            dy = np.tensordot(A[s, :s], ka[:s], axes=1) * hh
            ka[s] = fun(ta + C[s] * hh, ya + dy, *sub)
        y_new = ya + hh * np.tensordot(B, ka[:6], axes=1)
        ka[6] = fun(t_new, y_new, *sub)
        scale = atol + np.maximum(np.abs(ya), np.abs(y_new)) * rtol
        with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
            err = _rms(np.tensordot(E, ka, axes=1) * hh / scale)
            grow = np.where(err == 0, MAX_FACTOR, np.minimum(MAX_FACTOR, SAFETY * err**ERROR_EXPONENT))
            shrink = np.maximum(MIN_FACTOR, np.where(np.isfinite(err), SAFETY * err**ERROR_EXPONENT, MIN_FACTOR))
        accept = (err < 1) & ~too_small
        grow = np.where(retry[act], np.minimum(1.0, grow), grow)

        acc = act[accept]
        if dense is not None and acc.size:
            dense.record(acc, ta[accept], t_new[accept], hh[accept], ya[:, accept], ka[:, :, accept])
        t[acc] = t_new[accept]
        y[:, acc] = y_new[:, accept]
        f[:, acc] = ka[6][:, accept]
        h[acc] = hh[accept] * grow[accept]
        retry[acc] = False
        rej = act[~accept]
        h[rej] = hh[~accept] * shrink[~accept]
        retry[rej] = True
        status[act[too_small]] = FAILED

        if acc.size:
            codes = _stop_codes(y[:, acc], check, bound)
            status[acc[codes > 0]] = codes[codes > 0]
            done = (status[acc] == RUNNING) & (t[acc] >= t_final)
            status[acc[done]] = OK
        before = act.size
        act = act[status[act] == RUNNING]
        if progress is not None and before != act.size:
            progress(before - act.size)
    return y, t, status


class DenseOutput:
    """States of a `rk45_batch` run at the times `t_eval`, from each step's interpolant.

    After the run, ``values[i, :, j]`` is state components `components` of trajectory j at
    ``t_eval[i]`` for i < ``n_out[j]`` (NaN beyond: the trajectory stopped before). The
    interpolant is scipy's RK45 quartic (the matrix `P`), as in the compiled ``dense``.

    Parameters
    ----------
    t_eval : ndarray
        Increasing times within [0, t_final], starting at 0.
    n_traj : int
        Number of trajectories.
    components : sequence of int
        State components to keep (all by default: pass ``range(n)``).
    """

    def __init__(self, t_eval: np.ndarray, n_traj: int, components) -> None:
        self.t_eval = np.asarray(t_eval, dtype=float)
        self.components = np.asarray(list(components), dtype=int)
        self.values = np.full((self.t_eval.size, self.components.size, n_traj), np.nan)
        self.n_out = np.zeros(n_traj, dtype=int)

    def start(self, y0: np.ndarray) -> None:
        self.values[0] = y0[self.components]
        self.n_out[:] = 1

    def record(self, cols, t0, t1, h, y0, k) -> None:
        """Outputs in (t0, t1] (h = t1 - t0) of the accepted steps of trajectories `cols`."""
        lo = self.n_out[cols]
        hi = np.searchsorted(self.t_eval, t1, side="right")
        hi = np.maximum(hi, lo)
        counts = hi - lo
        total = int(counts.sum())
        if not total:
            return
        which = np.repeat(np.arange(cols.size), counts)
        idx = lo[which] + np.arange(total) - np.repeat(np.cumsum(counts) - counts, counts)
        x = (self.t_eval[idx] - t0[which]) / h[which]
        q = np.tensordot(P, k[:, self.components, :], axes=([0], [0]))  # (4, k, m)
        powers = np.stack([x, x**2, x**3, x**4])  # (4, total)
        step = np.einsum("ckr,cr->kr", q[:, :, which], powers)
        self.values[idx, :, cols[which]] = (y0[self.components][:, which] + h[which] * step).T
        self.n_out[cols] = hi


def _stop_codes(y: np.ndarray, check, bound: float) -> np.ndarray:
    """DIVERGED where a column leaves the bound, else the check's code (0 = go on)."""
    with np.errstate(invalid="ignore"):
        bad = ~np.all(np.abs(y) <= bound, axis=0)
    codes = np.zeros(y.shape[1], dtype=int)
    if check is not None:
        codes = np.asarray(check(y), dtype=int).copy()
    codes[bad] = DIVERGED
    return codes


def make_compiled_rk45(rhs_into: Callable, check: Callable | None, n_states: int):
    """Compile RK45 for one right-hand side with numba, in memory (uncached).

    The integrators are the text of ``rk45_template.py`` (the code the disk cache of
    `pvtol_design.simulation.compile_cache` compiles too), executed with `rhs_into` and
    `check` as its globals. For a fused loop use ``FusedLoop.compiled()``, which caches.

    Parameters
    ----------
    rhs_into : numba-compiled callable
        ``rhs_into(t, y, ext, p, out)`` writes dy/dt of one trajectory into ``out``.
    check : numba-compiled callable or None
        ``check(y) -> int`` (0 to go on, `SINGULAR` to stop) on each accepted state.
    n_states : int
        Length of the state vector (unused: the integrators read it from y0).

    Returns
    -------
    dense, batch : callable
        See ``rk45_template.py``.
    """
    from pathlib import Path

    import numba

    from pvtol_design.model.blocks import register_pending

    register_pending()
    if check is None:

        @numba.njit
        def check(y):  # noqa: ARG001 - same signature as a real check
            return 0

    namespace = {name: value for name, value in globals().items() if name.isupper()}
    namespace.update(numba=numba, np=np, rhs_into=rhs_into, check=check, CACHE=False)
    template = Path(__file__).with_name("rk45_template.py").read_text()
    exec(compile(template, "<rk45_template>", "exec"), namespace)  # noqa: S102 - our own code
    return namespace["dense"], namespace["batch"]
