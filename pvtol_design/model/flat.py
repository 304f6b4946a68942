"""Differential flatness of the coupled PVTOL and point-to-point trajectories.

The paper (Lozano et al. 2024, section 5) leaves trajectory tracking as future work. The
coupled model of eqs 1-3 is differentially flat: the point

    xbar = x + eps sin(theta),  ybar = y + eps cos(theta),  eps = I / (m l),

which lies on the body axis a distance eps above the centre of mass (on the side away
from the thruster), moves as a point mass pushed along the body axis,

    xbar'' = fbar sin(theta),  ybar'' = fbar cos(theta) - g,  fbar = f / m - eps theta'^2,

so tau drops out of its acceleration (the construction of Olfati-Saber 2002 and of
python-control's ``examples/pvtol.py``, there with the opposite sign of theta). Nothing is
typed in here: `flat_output_expressions` derives eps from `symbolic.derive_model` by asking
that tau vanish from xbar'' and ybar'', and `flat_identity_residuals` returns the
identities above as residuals that simplify to zero.

Layout: sympy first (`flat_output_expressions`, `flat_identity_residuals`,
`flag_reverse_expressions`), then the one lambdify of this module (`_numeric_maps`), then
the numeric maps (`flag_from_state`, `state_from_flag`), the python-control flat system
(`make_flat_system`) and the planner (`plan_point_to_point`, returning a `Trajectory`).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from functools import lru_cache
from numbers import Integral, Real

import control.flatsys as fs
import numpy as np
import scipy.optimize

from pvtol_design._lazy import LazyModule
from pvtol_design.model import numeric
from pvtol_design.model.params import INPUTS, STATES, PVTOLParams, check_positive

sp = LazyModule("sympy")  # imported on first use: keeps sympy off the quick paths
symbolic = LazyModule("pvtol_design.model.symbolic")  # imported on first use: keeps sympy off the quick paths

#: Flat outputs: the point (xbar, ybar) on the body axis, eps = I / (m l) above the CM.
FLAT_OUTPUTS: tuple[str, ...] = ("xbar", "ybar")
#: Highest derivative of each flat output in a flag: tau = I theta'' needs the 4th.
FLAG_ORDER: int = 4
#: Input derivatives that the 3rd and 4th derivatives of the flat outputs depend on.
INPUT_RATES: tuple[str, ...] = ("f_dot", "f_ddot", "tau_dot")
#: The reverse map refuses flags with fbar <= FBAR_TOLERANCE * g (free fall, see Notes of
#: `state_from_flag`).
FBAR_TOLERANCE: float = 1e-9
#: Fewest basis functions per flat output that can meet a flag of order 4 at both ends.
MIN_BASIS: int = 2 * (FLAG_ORDER + 1)


# --------------------------------------------------------------------------------------
# Symbolic part (sympy only)
# --------------------------------------------------------------------------------------


def _rate_symbols() -> tuple[sp.Symbol, sp.Symbol, sp.Symbol]:
    return sp.symbols(INPUT_RATES, real=True)


def time_derivative(expr: sp.Expr, model: symbolic.PVTOLModel | None = None) -> sp.Expr:
    """Time derivative of `expr` along the plant, with the inputs as smooth signals.

    Parameters
    ----------
    expr : sympy.Expr
        A function of the states, the inputs f, tau, their rates ``f_dot, f_ddot,
        tau_dot`` (`INPUT_RATES`) and the parameters.
    model : PVTOLModel, optional
        Default `symbolic.derive_model()`.

    Returns
    -------
    sympy.Expr
        d expr / dt = (d expr / d state) rhs + (d expr / d f) f_dot
        + (d expr / d f_dot) f_ddot + (d expr / d tau) tau_dot.

    Raises
    ------
    ValueError
        If `expr` depends on ``f_ddot`` or ``tau_dot``, whose derivatives are not modelled.
    """
    model = model or symbolic.derive_model()
    f, tau = model.inputs
    f_dot, f_ddot, tau_dot = _rate_symbols()
    if expr.has(f_ddot) or expr.has(tau_dot):
        raise ValueError("time_derivative: the derivatives of f_ddot and tau_dot are not modelled")
    out = sum(sp.diff(expr, s) * r for s, r in zip(model.states, model.rhs, strict=False))
    for signal, rate in ((f, f_dot), (f_dot, f_ddot), (tau, tau_dot)):
        out += sp.diff(expr, signal) * rate
    return out


@dataclass(frozen=True)
class FlatOutputExpressions:
    """The flat outputs of the coupled PVTOL as sympy expressions.

    Attributes
    ----------
    model : PVTOLModel
        The model they were derived from (`symbolic.derive_model`).
    offset : sympy.Expr
        eps = I / (m l), solved for (not assumed).
    fbar : sympy.Expr
        The specific thrust of the flat point, f / m - eps thetadot^2.
    flag : sympy.Matrix
        2 x 5: row i holds flat output i (xbar, ybar) and its time derivatives 0..4 along
        the plant, in the states, inputs, `INPUT_RATES` and parameters.
    input_rates : tuple of Symbol
        ``f_dot, f_ddot, tau_dot``.
    """

    model: symbolic.PVTOLModel
    offset: sp.Expr
    fbar: sp.Expr
    flag: sp.Matrix
    input_rates: tuple[sp.Symbol, ...]

    @property
    def xbar(self) -> sp.Expr:
        """x + eps sin(theta)."""
        return self.flag[0, 0]

    @property
    def ybar(self) -> sp.Expr:
        """y + eps cos(theta)."""
        return self.flag[1, 0]


@lru_cache(maxsize=None)
def flat_output_expressions() -> FlatOutputExpressions:
    """Derive the flat outputs of the coupled PVTOL and their flag from the sympy model.

    Returns
    -------
    FlatOutputExpressions

    Raises
    ------
    RuntimeError
        If no unique offset removes tau from both accelerations (the model changed).

    Notes
    -----
    The candidate point is xbar = x + e sin(theta), ybar = y + e cos(theta) with e unknown.
    Its second derivatives along eqs 1-3 are affine in tau; e is the solution of
    d xbar'' / d tau = d ybar'' / d tau = 0, which gives e = I / (m l) (I / l in the
    paper's units with m = 1), i.e. the point lies eps above the centre of mass on the
    body axis, on the side away from the thruster. The 3rd and 4th derivatives depend on
    the input rates f_dot, f_ddot and tau_dot (the flag needs them; at hover they are 0).
    """
    model = symbolic.derive_model()
    x, _, y, _, theta, thetadot = model.states
    f, _ = model.inputs
    m, _, _, _ = model.params
    e = sp.Symbol("e", real=True)
    xbar = x + e * sp.sin(theta)
    ybar = y + e * sp.cos(theta)
    tau = model.inputs[1]
    accel = [time_derivative(time_derivative(z, model), model) for z in (xbar, ybar)]
    solutions = sp.solve([sp.diff(a, tau) for a in accel], e, dict=True)
    if len(solutions) != 1:
        raise RuntimeError(f"expected one flat-output offset, found {solutions}")
    offset = sp.simplify(solutions[0][e])
    rows = []
    for z in (xbar.subs(e, offset), ybar.subs(e, offset)):
        row = [z]
        for _ in range(FLAG_ORDER):
            row.append(sp.expand(time_derivative(row[-1], model)))
        rows.append(row)
    fbar = f / m - offset * thetadot**2
    return FlatOutputExpressions(
        model=model, offset=offset, fbar=fbar, flag=sp.Matrix(rows), input_rates=_rate_symbols()
    )


def flat_identity_residuals() -> sp.Matrix:
    """The flatness identities as residuals that simplify to 0.

    Returns
    -------
    sympy.Matrix
        Column of four residuals:
        xbar'' - fbar sin(theta), ybar'' - (fbar cos(theta) - g), d xbar'' / d tau and
        d ybar'' / d tau, with fbar = f / m - eps thetadot^2 and eps = I / (m l).

    Notes
    -----
    The expected right-hand sides are built here from the model's symbols (theta, g, f, m,
    I, l), independently of `flat_output_expressions`, which only differentiates.
    """
    out = flat_output_expressions()
    model = out.model
    _, _, _, _, theta, thetadot = model.states
    f, tau = model.inputs
    m, g, inertia, arm = model.params
    fbar = f / m - inertia / (m * arm) * thetadot**2
    xbar_dd, ybar_dd = out.flag[0, 2], out.flag[1, 2]
    return sp.Matrix(
        [
            xbar_dd - fbar * sp.sin(theta),
            ybar_dd - (fbar * sp.cos(theta) - g),
            sp.diff(xbar_dd, tau),
            sp.diff(ybar_dd, tau),
        ]
    )


def flag_symbols() -> sp.Matrix:
    """2 x 5 matrix of flag symbols xbar0..xbar4 (row 0) and ybar0..ybar4 (row 1)."""
    return sp.Matrix([sp.symbols(f"{name}0:{FLAG_ORDER + 1}", real=True) for name in FLAT_OUTPUTS])


@lru_cache(maxsize=None)
def flag_reverse_expressions() -> dict[str, sp.Expr]:
    """The reverse map, flag -> states and inputs, as sympy expressions.

    Returns
    -------
    dict
        Keys ``x, xdot, y, ydot, theta, thetadot, f, tau`` (`STATES`, `INPUTS`) and
        ``fbar, fbar_dot, thetaddot``; expressions in `flag_symbols()` and m, g, I, l.

    Notes
    -----
    With a = (xbar'', ybar'' + g) = fbar b, b = (sin theta, cos theta) and
    n = (cos theta, -sin theta) (so b' = theta' n, n' = -theta' b):
    fbar = |a|, theta = atan2(xbar'', ybar'' + g); z''' = fbar' b + fbar theta' n gives
    fbar' = b . z''' and theta' = n . z''' / fbar; n . z'''' = 2 fbar' theta' + fbar theta''
    gives theta''. Then x = xbar - eps sin theta, y = ybar - eps cos theta,
    xdot = xbar' - eps cos(theta) theta', ydot = ybar' + eps sin(theta) theta',
    f = m (fbar + eps theta'^2) and tau = I theta'' (eq 1). Singular where fbar = 0.
    """
    out = flat_output_expressions()
    m, g, inertia, _ = out.model.params
    eps = out.offset
    z = flag_symbols()
    ax, ay = z[0, 2], z[1, 2] + g
    fbar = sp.sqrt(ax**2 + ay**2)
    sin_t, cos_t = ax / fbar, ay / fbar
    fbar_dot = sin_t * z[0, 3] + cos_t * z[1, 3]
    thetadot = (cos_t * z[0, 3] - sin_t * z[1, 3]) / fbar
    thetaddot = (cos_t * z[0, 4] - sin_t * z[1, 4] - 2 * fbar_dot * thetadot) / fbar
    return {
        "x": z[0, 0] - eps * sin_t,
        "xdot": z[0, 1] - eps * cos_t * thetadot,
        "y": z[1, 0] - eps * cos_t,
        "ydot": z[1, 1] + eps * sin_t * thetadot,
        "theta": sp.atan2(ax, ay),
        "thetadot": thetadot,
        "f": m * (fbar + eps * thetadot**2),
        "tau": inertia * thetaddot,
        "fbar": fbar,
        "fbar_dot": fbar_dot,
        "thetaddot": thetaddot,
    }


def flag_round_trip_residuals() -> dict[str, sp.Expr]:
    """Residuals of reverse(forward(state, inputs)) - (state, inputs), symbolically.

    Returns
    -------
    dict
        Keys ``x, xdot, y, ydot, sin_theta, cos_theta, thetadot, f, tau, fbar``; each
        value simplifies to 0. theta is compared through its sine and cosine (atan2
        returns it modulo 2 pi).

    Notes
    -----
    The flag of `flat_output_expressions` (with arbitrary input rates) is substituted
    into `flag_reverse_expressions`, with f = m (Fb + eps thetadot^2) for a positive
    symbol Fb: the round trip is an identity on the branch fbar > 0.
    """
    out = flat_output_expressions()
    rev = flag_reverse_expressions()
    model = out.model
    x, xdot, y, ydot, theta, thetadot = model.states
    f, tau = model.inputs
    m = model.params[0]
    fbar = sp.Symbol("Fb", positive=True)
    on_flag = dict(zip(flag_symbols(), out.flag, strict=False))
    f_of_fbar = m * (fbar + out.offset * thetadot**2)

    def back(key: str) -> sp.Expr:
        return rev[key].xreplace(on_flag).subs(f, f_of_fbar)

    targets = {"x": x, "xdot": xdot, "y": y, "ydot": ydot, "thetadot": thetadot}
    residuals = {key: back(key) - value for key, value in targets.items()}
    residuals["sin_theta"] = sp.sin(back("theta")) - sp.sin(theta)
    residuals["cos_theta"] = sp.cos(back("theta")) - sp.cos(theta)
    residuals["f"] = back("f") - f_of_fbar
    residuals["tau"] = back("tau") - tau
    residuals["fbar"] = back("fbar") - fbar
    return residuals


# --------------------------------------------------------------------------------------
# sympy -> numpy crossing of this module (the lead may move it into numeric.py)
# --------------------------------------------------------------------------------------

REVERSE_KEYS: tuple[str, ...] = (*STATES, *INPUTS, "fbar")


def _numeric_maps():
    """The forward and reverse flag maps, from `pvtol_design.model.generated`.

    Returns ``(forward, reverse)``: ``forward(state, inputs, rates, p)`` -> the 10 flag
    entries (row-major, xbar first) and ``reverse(flag10, p)`` -> the values named in
    `REVERSE_KEYS`; ``p`` is `numeric.param_vector(params)`. Arguments may carry a trailing
    axis of N points. Both are printed from `flat_output_expressions` and
    `flag_reverse_expressions` by `pvtol_design.model.generate`.
    """
    from pvtol_design.model import generated

    return generated.flag_forward, generated.flag_reverse


@lru_cache(maxsize=None)
def flag_reverse_kernel():
    """The reverse map as numba-compilable numpy code, for block kernels.

    Returns
    -------
    callable
        ``reverse(flag10, p) -> tuple`` of the 9 values named in `REVERSE_KEYS`
        (``x, xdot, y, ydot, theta, thetadot, f, tau, fbar``), with ``flag10`` the tuple
        (xbar0..xbar4, ybar0..ybar4) and ``p`` the sequence (m, g, I, l); entries may be
        floats or arrays of N values. Marked `blocks.jitable`.

    Notes
    -----
    The same expressions as `state_from_flag` (`flag_reverse_expressions`), printed into
    `pvtol_design.model.generated` with a tuple result so that numba can compile a kernel
    that calls it. No check of fbar > 0 here (a kernel cannot raise): its caller must
    guarantee it, as a planned `Trajectory` does.
    """
    from pvtol_design.model import generated
    from pvtol_design.model.blocks import jitable

    return jitable(generated.flag_reverse)


def _stack(values) -> np.ndarray:
    return np.stack(np.broadcast_arrays(*values)).astype(float)


# --------------------------------------------------------------------------------------
# Numeric flag maps
# --------------------------------------------------------------------------------------


def _check_params(params: object) -> PVTOLParams:
    if not isinstance(params, PVTOLParams):
        raise TypeError(f"params must be a PVTOLParams, got {type(params).__name__}")
    return params


def _as_array(name: str, value: object, rows: tuple[int, ...]) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise TypeError(f"{name} must be an array of numbers, got {value!r}") from None
    if arr.shape[: len(rows)] != rows or arr.ndim > len(rows) + 1:
        raise ValueError(f"{name} must have shape {rows} or {rows + ('N',)}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite")
    return arr


def flag_from_state(
    state: object,
    inputs: object,
    params: PVTOLParams = PVTOLParams(),
    *,
    input_rates: object | None = None,
) -> np.ndarray:
    """Flat outputs and their derivatives 0..4 from the state and inputs (forward map).

    Parameters
    ----------
    state : array_like
        (6,) or (6, N), in the order of `params.STATES`.
    inputs : array_like
        (2,) or (2, N): f [N], tau [N m].
    params : PVTOLParams, optional
        Vehicle parameters (default: the paper's normalized values).
    input_rates : array_like, optional
        (3,) or (3, N): f_dot [N/s], f_ddot [N/s^2], tau_dot [N m/s]. Default zeros, which
        is exact at an equilibrium such as hover.

    Returns
    -------
    numpy.ndarray
        (2, 5) or (2, 5, N): row 0 is xbar, xbar', ..., xbar'''', row 1 the same for ybar.

    Notes
    -----
    Generated from `flat_output_expressions` (no hand-written copy). Defined everywhere,
    also where fbar <= 0; but a flag does not tell fbar from -fbar, so there the reverse
    map returns the other branch (theta + pi), see `state_from_flag`. The 3rd and 4th
    derivatives depend on the input rates: a tracking controller that feeds the flag of
    a measured state back must supply them (or estimate them).
    """
    params = _check_params(params)
    state = _as_array("state", state, (len(STATES),))
    inputs = _as_array("inputs", inputs, (len(INPUTS),))
    if input_rates is None:
        input_rates = np.zeros((len(INPUT_RATES),) + state.shape[1:])
    rates = _as_array("input_rates", input_rates, (len(INPUT_RATES),))
    forward, _ = _numeric_maps()
    flat = _stack(forward(state, inputs, rates, numeric.param_vector(params)))
    return flat.reshape((2, FLAG_ORDER + 1) + flat.shape[1:])


def _reverse_all(zflag: object, params: PVTOLParams) -> np.ndarray:
    z = _as_array("zflag", zflag, (2, FLAG_ORDER + 1))
    p = numeric.param_vector(params)
    fbar = np.hypot(z[0, 2], z[1, 2] + params.gravity)
    singular = fbar <= FBAR_TOLERANCE * params.gravity
    if np.any(singular):
        raise ValueError(
            "flat flag is singular: fbar = |(xbar'', ybar'' + g)| <= 0 (free fall), "
            "theta is undefined there"
        )
    _, reverse = _numeric_maps()
    flat = z.reshape((2 * (FLAG_ORDER + 1),) + z.shape[2:])
    return _stack(reverse(list(flat), p))


def state_from_flag(
    zflag: object, params: PVTOLParams = PVTOLParams()
) -> tuple[np.ndarray, np.ndarray]:
    """States and inputs from the flat flag (reverse map).

    Parameters
    ----------
    zflag : array_like
        (2, 5) or (2, 5, N): xbar and ybar with their derivatives 0..4, as returned by
        `flag_from_state`.
    params : PVTOLParams, optional
        Vehicle parameters.

    Returns
    -------
    state : numpy.ndarray
        (6,) or (6, N), order of `params.STATES`; theta in (-pi, pi].
    inputs : numpy.ndarray
        (2,) or (2, N): f, tau.

    Raises
    ------
    ValueError
        Where fbar = |(xbar'', ybar'' + g)| <= `FBAR_TOLERANCE` g (free fall), if the flag
        has the wrong shape or is not finite.

    Notes
    -----
    Formulas in `flag_reverse_expressions`. The map is singular at fbar = 0: the flat
    point falls freely and theta is undefined. The flag only determines fbar up to sign,
    so the map takes the branch fbar > 0 (thrust pushing the flat point along the body
    axis, away from the thruster); a state with fbar = f / m - eps thetadot^2 < 0
    (inverted thrust) is returned as its twin with theta + pi (wrapped into (-pi, pi]),
    fbar > 0 and other x, y, f, which has the same flag (given its own input rates).
    """
    params = _check_params(params)
    values = _reverse_all(zflag, params)
    return values[: len(STATES)], values[len(STATES) : len(STATES) + len(INPUTS)]


# --------------------------------------------------------------------------------------
# python-control flat system
# --------------------------------------------------------------------------------------


def make_flat_system(
    params: PVTOLParams = PVTOLParams(), *, name: str = "pvtol_flat"
) -> fs.FlatSystem:
    """Make the PVTOL as a `control.flatsys.FlatSystem` with flat outputs (xbar, ybar).

    Parameters
    ----------
    params : PVTOLParams, optional
        Vehicle parameters, fixed in the system (its ``params`` dict is empty, so it adds
        no keys to an interconnection and ignores the ones it is given).
    name : str, optional
        System name.

    Returns
    -------
    control.flatsys.FlatSystem
        States ``x, xdot, y, ydot, theta, thetadot``, inputs ``f, tau`` (as the plant),
        outputs ``xbar, ybar``. ``forward(x, u, params)`` returns a list of two arrays of
        length 5 (flag with zero input rates, exact at hover); ``reverse(zflag, params)``
        returns ``(x, u)`` and raises `ValueError` at fbar <= 0. The update function is
        the plant's right-hand side (`numeric.plant_rhs`).

    Notes
    -----
    Built with ``control.flatsys.flatsys(forward, reverse, updfcn=...)`` (python-control
    0.10.2); the output function defaults to the flat outputs.

    Examples
    --------
    >>> from pvtol_design import make_flat_system
    >>> flat = make_flat_system()
    >>> flat.nstates, flat.ninputs
    (6, 2)
    """
    params = _check_params(params)
    if not isinstance(name, str) or not name:
        raise TypeError(f"name must be a non-empty string, got {name!r}")
    vehicle = params
    p = numeric.param_vector(params)

    def forward(x, u, params=None):  # noqa: ARG001 - parameters are fixed at construction
        zflag = flag_from_state(x, u, vehicle)
        return [zflag[0], zflag[1]]

    def reverse(zflag, params=None):  # noqa: ARG001
        return state_from_flag(np.asarray(zflag, dtype=float), vehicle)

    def updfcn(t, x, u, params):  # noqa: ARG001
        return numeric.plant_rhs()(x, u, p)

    return fs.flatsys(
        forward,
        reverse,
        updfcn=updfcn,
        states=list(STATES),
        inputs=list(INPUTS),
        outputs=list(FLAT_OUTPUTS),
        name=name,
    )


# --------------------------------------------------------------------------------------
# Point-to-point planning
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Feasibility:
    """Dense feasibility check of a planned trajectory.

    Attributes
    ----------
    feasible : bool
        True if F, |gamma| and fbar passed their checks on the dense grid. A solver that
        reports failure (see `solver_success`) with a trajectory that passes them still
        gives a feasible, if not optimal, trajectory: it meets the boundary conditions
        whatever the solver did.
    thrust_peak : float
        max F over the grid [N].
    gimbal_peak : float
        max |gamma| over the grid [rad].
    fbar_min : float
        min fbar = f / m - eps thetadot^2 [m/s^2]; the reverse map needs it > 0.
    thrust_max, gimbal_max : float or None
        The limits asked for (None: not checked).
    enforced_thrust_max, enforced_gimbal_max : float or None
        The limits imposed at the collocation points in the last solve: the asked ones,
        tightened after a solve whose dense check failed (see `plan_point_to_point`).
    solves : int
        Number of optimizer runs (0: n_basis = 10, the boundary conditions fixed the
        trajectory).
    solver_success : bool or None
        Outcome of the last optimizer run (None if none ran).
    solver_message : str
        Its message, or why no solver ran.
    violations : tuple of str
        One line per failed dense check.
    """

    feasible: bool
    thrust_peak: float
    gimbal_peak: float
    fbar_min: float
    thrust_max: float | None
    gimbal_max: float | None
    enforced_thrust_max: float | None
    enforced_gimbal_max: float | None
    solves: int
    solver_success: bool | None
    solver_message: str
    violations: tuple[str, ...]


@dataclass(frozen=True, eq=False)
class Trajectory:
    """A planned hover-to-hover trajectory of the PVTOL.

    Attributes
    ----------
    time : numpy.ndarray
        (n,) dense grid on [0, duration] [s].
    states : numpy.ndarray
        (6, n) in the order of `params.STATES`.
    inputs : numpy.ndarray
        (2, n): f [N], tau [N m].
    thrust, gamma : numpy.ndarray
        (n,) thrust magnitude F [N] and gimbal angle gamma [rad] (eqs 4-6).
    fbar : numpy.ndarray
        (n,) f / m - eps thetadot^2 [m/s^2].
    flat_trajectory : control.flatsys.SystemTrajectory
        The python-control result; ``flat_trajectory.eval(t)`` gives (states, inputs)
        for a 1-D array of times too (slower than `eval`, and not clamped).
    params : PVTOLParams
    start, end : tuple of float
        (x, y) of the initial and final hover [m].
    duration : float
        [s].
    basis : str
        ``"polynomial"`` or ``"bezier"``.
    n_basis : int
        Basis functions per flat output.
    feasibility : Feasibility

    Notes
    -----
    `flag` and `eval` are what a trajectory-source block and a tracking controller need:
    the flat flag (xbar, ybar and derivatives 0..4) and the feedforward state and inputs
    at any time.
    """

    time: np.ndarray
    states: np.ndarray
    inputs: np.ndarray
    thrust: np.ndarray
    gamma: np.ndarray
    fbar: np.ndarray
    flat_trajectory: fs.SystemTrajectory
    params: PVTOLParams
    start: tuple[float, float]
    end: tuple[float, float]
    duration: float
    basis: str
    n_basis: int
    feasibility: Feasibility

    def flag(self, t: object) -> np.ndarray:
        """Flat flag at time(s) `t` [s]: (2, 5) for a scalar, (2, 5, N) for a 1-D array.

        Outside [0, duration] the vehicle hovers at the end points: t is clamped, which is
        exact because the planned flag derivatives 1..4 vanish at both ends.
        """
        return _flag_at(self.flat_trajectory, t, self.duration)

    def eval(self, t: object) -> tuple[np.ndarray, np.ndarray]:
        """States (6,) or (6, N) and inputs (2,) or (2, N) at time(s) `t` (clamped as `flag`)."""
        return state_from_flag(self.flag(t), self.params)


def _flag_at(traj: fs.SystemTrajectory, t: object, duration: float) -> np.ndarray:
    try:
        tt = np.asarray(t, dtype=float)
    except (TypeError, ValueError):
        raise TypeError(f"t must be a number or a 1-D array of numbers, got {t!r}") from None
    if tt.ndim > 1 or not np.all(np.isfinite(tt)):
        raise ValueError("t must be a finite scalar or 1-D array")
    tc = np.clip(np.atleast_1d(tt), 0.0, duration)
    z = np.zeros((2, FLAG_ORDER + 1, tc.size))
    for i in range(2):
        for j in range(traj.basis.var_ncoefs(i)):
            for k in range(FLAG_ORDER + 1):
                z[i, k] += traj.coeffs[i][j] * traj.basis.eval_deriv(j, k, tc, var=i)
    return z[..., 0] if tt.ndim == 0 else z


def _check_point(name: str, value: object) -> tuple[float, float]:
    try:
        pt = tuple(value)  # type: ignore[arg-type]
    except TypeError:
        raise TypeError(f"{name} must be a pair (x, y), got {value!r}") from None
    if len(pt) != 2 or any(isinstance(v, bool) or not isinstance(v, Real) for v in pt):
        raise TypeError(f"{name} must be a pair of real numbers (x, y), got {value!r}")
    if not all(math.isfinite(v) for v in pt):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return float(pt[0]), float(pt[1])


def _check_count(name: str, value: object, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, Integral):
        raise TypeError(f"{name} must be an integer, got {value!r}")
    if value < minimum:
        raise ValueError(f"{name} must be at least {minimum}, got {value}")
    return int(value)


def _hover(point: tuple[float, float], params: PVTOLParams) -> tuple[np.ndarray, np.ndarray]:
    x, y = point
    return np.array([x, 0.0, y, 0.0, 0.0, 0.0]), np.array([params.weight, 0.0])


def _thrust_and_gimbal(inputs: np.ndarray, params: PVTOLParams) -> tuple[np.ndarray, np.ndarray]:
    thrust, gamma = numeric.thrust_map()(inputs[0], inputs[1], params.arm_length)
    return np.asarray(thrust, dtype=float), np.asarray(gamma, dtype=float)


#: Durations `plan_point_to_point` accepts [s]. The basis is polynomial in t / T and the
#: boundary conditions weigh its derivatives by T^-k (k up to 4): outside this range their
#: matrix is singular to double precision (python-control: "basis too small"), for short
#: manoeuvres the thrust is astronomical anyway (2e11 N for 5 m in 0.1 s at m = 1 kg).
MIN_DURATION = 0.1
MAX_DURATION = 3000.0

#: Relative slack of the dense limit check (rounding of F and gamma, not a tolerance).
_LIMIT_RTOL = 1e-9
#: Extra relative tightening of a violated limit before the next solve.
_TIGHTEN_MARGIN = 0.01


def _solve(system, timepts, ends, basis_obj, params, thrust_max, gimbal_max):
    """One call of `control.flatsys.point_to_point`; returns (trajectory, success, message)."""
    x0, u0, xf, uf = ends
    kwargs = {}
    weight = params.weight
    if basis_obj.N > MIN_BASIS:

        def effort(x, u):  # gamma^2 + ((F - m g) / (m g))^2, integrated by point_to_point
            thrust, gamma = _thrust_and_gimbal(np.asarray(u, dtype=float), params)
            return float(gamma**2 + ((thrust - weight) / weight) ** 2)

        kwargs["integral_cost"] = effort
    if thrust_max is not None or gimbal_max is not None:
        lb, ub, picks = [], [], []
        if thrust_max is not None:
            lb.append(-np.inf)
            ub.append(thrust_max)
            picks.append(0)
        if gimbal_max is not None:
            lb.append(-gimbal_max)
            ub.append(gimbal_max)
            picks.append(1)

        def limits(x, u):
            thrust, gamma = _thrust_and_gimbal(np.asarray(u, dtype=float), params)
            return np.array([thrust, gamma])[picks]

        kwargs["trajectory_constraints"] = [
            (scipy.optimize.NonlinearConstraint, limits, np.array(lb), np.array(ub))
        ]
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            traj = fs.point_to_point(system, timepts, x0, u0, xf, uf, basis=basis_obj, **kwargs)
        except ValueError as exc:
            if "fbar" not in str(exc):
                raise
            raise ValueError(
                "the trajectory solver reached fbar <= 0 (free fall) at a collocation "
                "point; try a longer duration or looser limits"
            ) from exc
    messages = [" ".join(str(w.message).split()) for w in caught]
    if not kwargs:
        if messages:
            raise ValueError(
                "the planner could not meet the boundary conditions in double precision "
                f"(python-control: {'; '.join(messages)}); the duration {timepts[-1]:g} s is too "
                "extreme for the polynomial basis"
            )
        return traj, None, "boundary conditions fix the trajectory: no solver ran"
    success = bool(traj.success) and not messages
    return traj, success, "; ".join(messages) if messages else str(traj.message)


def _check_plan_limits(params, duration, basis, thrust_max, gimbal_max):
    """(duration, thrust_max, gimbal_max) checked (ValueError naming the problem)."""
    duration = check_positive("duration", duration)
    if not MIN_DURATION <= duration <= MAX_DURATION:
        raise ValueError(
            f"duration must lie between {MIN_DURATION:g} and {MAX_DURATION:g} s, got {duration:g}: the "
            "planner's polynomial basis in t / T is singular to double precision beyond them"
        )
    if basis not in ("polynomial", "bezier"):
        raise ValueError(f"basis must be 'polynomial' or 'bezier', got {basis!r}")
    if thrust_max is not None:
        thrust_max = check_positive("thrust_max", thrust_max)
        if thrust_max <= params.weight:
            raise ValueError(
                f"thrust_max = {thrust_max} must exceed the hover thrust m g = {params.weight}"
            )
    if gimbal_max is not None:
        gimbal_max = check_positive("gimbal_max", gimbal_max)
        if gimbal_max >= math.pi / 2:
            raise ValueError(f"gimbal_max must be below pi/2 rad (90 deg), got {gimbal_max}")
    return duration, thrust_max, gimbal_max


def _solve_tightening(system, timepts, ends, basis_obj, params, time_grid, duration, thrust_max, gimbal_max,
                      max_tightenings):
    """Solve, and while a successful solve breaks a limit between collocation points, tighten
    the enforced limits with a margin and solve again (at most `max_tightenings` times).
    Returns (traj, values on time_grid, success, message, enforced thrust, enforced gimbal, solves)."""
    weight = params.weight
    enforced_thrust, enforced_gimbal = thrust_max, gimbal_max
    solves = 0
    while True:
        traj, success, message = _solve(
            system, timepts, ends, basis_obj, params, enforced_thrust, enforced_gimbal
        )
        solves += success is not None
        values = _reverse_all(_flag_at(traj, time_grid, duration), params)
        thrust, gamma = _thrust_and_gimbal(values[len(STATES):len(STATES) + len(INPUTS)], params)
        thrust_peak, gimbal_peak = float(np.max(thrust)), float(np.max(np.abs(gamma)))
        over_thrust = thrust_max is not None and thrust_peak > thrust_max * (1 + _LIMIT_RTOL)
        over_gimbal = gimbal_max is not None and gimbal_peak > gimbal_max * (1 + _LIMIT_RTOL)
        if not success or not (over_thrust or over_gimbal) or solves > max_tightenings:
            return traj, values, success, message, enforced_thrust, enforced_gimbal, solves
        if over_thrust:
            shrink = (thrust_max - weight) / (thrust_peak - weight) * (1 - _TIGHTEN_MARGIN)
            enforced_thrust = weight + (enforced_thrust - weight) * shrink
        if over_gimbal:
            enforced_gimbal *= gimbal_max / gimbal_peak * (1 - _TIGHTEN_MARGIN)


def _violations(fbar_min: float, thrust, gimbal) -> list[str]:
    """The plan's violations: fbar <= 0, and (peak, limit) of the thrust and the gimbal when broken (else False)."""
    violations = []
    if fbar_min <= 0:
        violations.append(f"fbar reaches {fbar_min:.3g} <= 0 (free fall / inverted thrust)")
    if thrust:
        violations.append(f"thrust F peaks at {thrust[0]:.6g} N > thrust_max = {thrust[1]:.6g} N")
    if gimbal:
        violations.append(f"gimbal |gamma| peaks at {gimbal[0]:.6g} rad > gimbal_max = {gimbal[1]:.6g} rad")
    return violations


def plan_point_to_point(
    start: tuple[float, float] = (0.0, 1.0),
    end: tuple[float, float] = (5.0, 3.0),
    duration: float = 10.0,
    *,
    params: PVTOLParams = PVTOLParams(),
    basis: str = "polynomial",
    n_basis: int | None = None,
    thrust_max: float | None = None,
    gimbal_max: float | None = None,
    n_points: int = 1001,
    n_collocation: int = 41,
    max_tightenings: int = 3,
) -> Trajectory:
    """Plan a hover-to-hover trajectory with python-control's flat point-to-point solver.

    Parameters
    ----------
    start, end : pair of float
        (x, y) of the initial and final hover [m]; theta = 0, all rates 0, f = m g,
        tau = 0 there.
    duration : float
        Manoeuvre time T [s], between `MIN_DURATION` (0.1 s) and `MAX_DURATION` (3000 s):
        beyond them the basis is numerically singular (see those constants).
    params : PVTOLParams, optional
        Vehicle parameters.
    basis : {"polynomial", "bezier"}
        `control.flatsys.PolyFamily` (powers of t / T) or `BezierFamily`, both of degree
        n_basis - 1 on [0, T].
    n_basis : int, optional
        Basis functions per flat output, >= 10 (the flag of order 4 at both ends fixes 10
        coefficients). Default 10 without limits (the unique degree-9 polynomial: the C4
        smoothstep in each flat output, no optimization) and 14 with limits.
    thrust_max : float, optional
        Upper bound on the thrust magnitude F [N], > m g (hover needs F = m g).
    gimbal_max : float, optional
        Upper bound on |gamma| [rad], in (0, pi/2).
    n_points : int, optional
        Size of the dense grid on which the result is stored and checked (>= 2).
    n_collocation : int, optional
        Time points of the solver (>= 3): the limits are imposed and the cost is summed at
        the interior ones.
    max_tightenings : int, optional
        Re-solves allowed with tightened limits when the dense check of a successful solve
        fails between collocation points (>= 0).

    Returns
    -------
    Trajectory
        With its `Feasibility` report, checked on the dense grid.

    Raises
    ------
    TypeError, ValueError
        On invalid arguments, e.g. a non-positive duration, ``thrust_max <= m g``,
        ``gimbal_max >= pi/2``, or limits with n_basis = 10 (no freedom left).

    Notes
    -----
    Calls ``control.flatsys.point_to_point(sys, timepts, x0, u0, xf, uf, basis=...,
    integral_cost=..., trajectory_constraints=[(scipy.optimize.NonlinearConstraint,
    fun, lb, ub)])`` (python-control 0.10.2) with ``fun(x, u) = (F, gamma)`` (eqs 4-6).
    With n_basis > 10 the free coefficients minimize the sum over the collocation points
    of gamma^2 + ((F - m g) / (m g))^2 (an effort cost that does not depend on the basis).

    The solver imposes the limits only at the interior collocation points, and a failed
    solve is only a warning in python-control. Hence the warnings are caught and reported
    in `Feasibility`; F, |gamma| and fbar > 0 are checked on the dense grid of n_points
    (this check, not the solver's verdict, decides ``feasible``); and when a successful
    solve violates a limit between collocation points, it is solved again with that limit
    tightened by the ratio of the violation (F: its excess over m g) and 1 % more, at most
    `max_tightenings` times. The report gives the limits the last solve imposed. An
    infeasible request (e.g. a gimbal limit too small for the distance and duration) comes
    back with ``feasibility.feasible = False`` and the reasons in ``violations``; its
    trajectory still joins the two hovers (the boundary conditions are met exactly).

    Cost: about 0.01 s without limits (a linear solve); with limits the optimizer
    (scipy SLSQP with finite differences, through python-control) takes 0.2-10 s per
    solve and more for n_basis > 16. Polynomial and Bezier bases of the same size span the
    same polynomials but condition the optimizer differently; when one fails, try the other.

    Examples
    --------
    >>> import numpy as np
    >>> from pvtol_design import plan_point_to_point
    >>> traj = plan_point_to_point((0.0, 1.0), (5.0, 3.0), 10.0)
    >>> start, end = traj.states[[0, 2], 0], traj.states[[0, 2], -1]
    >>> bool(np.allclose(start, [0, 1], atol=1e-9)), bool(np.allclose(end, [5, 3], atol=1e-9))
    (True, True)
    >>> bool(traj.thrust.min() > 0)
    True
    """
    params = _check_params(params)
    start, end = _check_point("start", start), _check_point("end", end)
    duration, thrust_max, gimbal_max = _check_plan_limits(params, duration, basis, thrust_max, gimbal_max)
    limited = thrust_max is not None or gimbal_max is not None
    if n_basis is None:
        n_basis = MIN_BASIS + 4 if limited else MIN_BASIS
    n_basis = _check_count("n_basis", n_basis, MIN_BASIS)
    if limited and n_basis == MIN_BASIS:
        raise ValueError(
            f"limits need n_basis > {MIN_BASIS}: with {MIN_BASIS} the trajectory is fixed"
        )
    n_points = _check_count("n_points", n_points, 2)
    n_collocation = _check_count("n_collocation", n_collocation, 3)
    max_tightenings = _check_count("max_tightenings", max_tightenings, 0)

    family = fs.PolyFamily if basis == "polynomial" else fs.BezierFamily
    system = make_flat_system(params)
    ends = (*_hover(start, params), *_hover(end, params))
    timepts = np.linspace(0.0, duration, n_collocation)
    time_grid = np.linspace(0.0, duration, n_points)
    solved = _solve_tightening(system, timepts, ends, family(n_basis, duration), params, time_grid, duration,
                               thrust_max, gimbal_max, max_tightenings)
    traj, values, success, message, enforced_thrust, enforced_gimbal, solves = solved
    inputs = values[len(STATES):len(STATES) + len(INPUTS)]
    thrust, gamma = _thrust_and_gimbal(inputs, params)
    thrust_peak, gimbal_peak = float(np.max(thrust)), float(np.max(np.abs(gamma)))
    over_thrust = thrust_max is not None and thrust_peak > thrust_max * (1 + _LIMIT_RTOL)
    over_gimbal = gimbal_max is not None and gimbal_peak > gimbal_max * (1 + _LIMIT_RTOL)
    states = values[: len(STATES)]
    fbar = values[-1]
    fbar_min = float(np.min(fbar))
    violations = _violations(fbar_min, over_thrust and (thrust_peak, thrust_max), over_gimbal and (gimbal_peak, gimbal_max))
    report = Feasibility(
        feasible=not violations,
        thrust_peak=thrust_peak,
        gimbal_peak=gimbal_peak,
        fbar_min=fbar_min,
        thrust_max=thrust_max,
        gimbal_max=gimbal_max,
        enforced_thrust_max=enforced_thrust,
        enforced_gimbal_max=enforced_gimbal,
        solves=solves,
        solver_success=success,
        solver_message=message,
        violations=tuple(violations),
    )
    for arr in (time_grid, states, inputs, thrust, gamma, fbar):
        arr.setflags(write=False)
    return Trajectory(
        time=time_grid,
        states=states,
        inputs=inputs,
        thrust=thrust,
        gamma=gamma,
        fbar=fbar,
        flat_trajectory=traj,
        params=params,
        start=start,
        end=end,
        duration=duration,
        basis=basis,
        n_basis=n_basis,
        feasibility=report,
    )
