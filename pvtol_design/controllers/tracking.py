"""Tracking a planned flat trajectory: feedforward plus LQR feedback (issue 6, item 3).

The paper (Lozano et al. 2024, sec 5) leaves "a control strategy for tracking a predefined
trajectory" as future work. `pvtol_design.model.flat.plan_point_to_point` plans hover-to-hover
trajectories of the flat point; this module tracks them on the nonlinear coupled plant of
eqs 1-3 with

    (f, tau) = (f_ref(t), tau_ref(t)) - K (e(t), q(t)),     q' = (xbar - xbar_ref, ybar - ybar_ref),

where e = (xbar - xbar_ref, xbar' - xbar'_ref, ybar - ybar_ref, ybar' - ybar'_ref,
theta - theta_ref, thetadot - thetadot_ref) is the error in flat-point coordinates
(xbar = x + eps sin theta, ybar = y + eps cos theta, eps = I / (m l), so that
xbar' = xdot + eps cos(theta) thetadot, ybar' = ydot - eps sin(theta) thetadot), the
reference (state, f_ref, tau_ref) comes from the flat trajectory through the reverse map
(`flat.state_from_flag`), q integrates the flat-point position error and K is the LQR gain
of the hover linearization written in those coordinates (`tracking_gains`).

Blocks (same interface as `pvtol_design.controllers.algorithms`, built with `blocks.make_block`, so
the fast, numba-compiled back end of `pvtol_design.simulation.simulate` runs them):

- `make_tracking_controller`: inputs ``x, xdot, y, ydot, theta, thetadot, y_d``, outputs
  ``f, tau``, states ``xbar_err_int, ybar_err_int``; it evaluates the reference at the time
  t itself, so `closed_loop.closed_loop(plant, controller)` and `simulate.simulate` work
  unchanged. ``y_d`` is read but not used (the reference is the trajectory).
- `make_trajectory_source`: a static block with no inputs and outputs ``x_ref, ...,
  thetadot_ref, f_ref, tau_ref`` (`REFERENCE_SIGNALS`), from the same kernel code.

`track` simulates a controller on a `flat.Trajectory` (optionally with a plant whose
parameters differ from the trajectory's) and returns a `TrackingResult` with the tracking
errors (`TrackingMetrics`); `plot_tracking` draws it.

Notes
-----
Design choice, feedforward + a fixed LQR gain about hover + integral action, in flat-point
error coordinates. Measured on the issue's manoeuvre (0, 1) -> (5, 3) in 10 s
(|theta_ref| <= 0.52 rad, f_ref in [0.94, 1.28] m g, paper units m = g = I = l = 1), peak
centre-of-mass (CM) position errors with a plant 10 % heavier / lighter than the model:

- The feedforward is exact: with the nominal plant started on the reference, the reference
  solves eqs 1-3 and the feedback sees no error (measured 1e-10 m, the integration error);
  the feedback only has to reject initial errors and model errors.
- Flat-point coordinates instead of the CM: in them tau drops out of the translational
  accelerations (xbar'' = fbar sin theta, ybar'' = fbar cos theta - g), so the hover model
  is a chain of integrators x: tau -> theta -> xbar, y: f -> ybar, without the
  non-minimum-phase zero at s = sqrt(m g l / I) of the CM position x (eqs 1-3). A mass
  mismatch leaves only a residual tau coupling (1 / m_nominal - 1 / m_plant) / l into
  xbar''. Same weights in CM coordinates: 0.121 / 0.126 m against 0.104 / 0.111 m; with
  tighter weights (1 cm position scales) the CM design diverged with the lighter plant
  while the flat one stayed bounded (0.18 m).
- A fixed (hover) gain, not gain scheduling: a gain-scheduled LQR (K(t) from the
  linearization along the reference, same weights, on a 201-point grid) gave 0.130 /
  0.138 m. It is not better here, and the fixed gain keeps the kernel small (16 numbers)
  and numba-friendly. Dynamic feedback linearization of (xbar, ybar) would need two more
  controller states (f, f') and the measured flag's f' and f'' for no gain in this role.
- Integral action: a mass mismatch makes the feedforward thrust wrong by the same fraction
  (f_ref = m_nominal (fbar + eps thetadot^2)); without integrators the vehicle hovers with
  an altitude offset (m_nominal - m_plant) g / K[f, ybar]. With them the error decays to 0
  in the end hover (slowest closed-loop pole about -0.17 1/s: 1.3e-3 m after 10 s).
- What feedback of this kind cannot remove: to give the flat point the planned
  acceleration the mismatched vehicle must tilt differently from theta_ref, which moves the
  CM by eps |sin theta - sin theta_ref| along its body axis: about half of the 0.10 m peak
  at +10 % (the other half is the flat point's own lag).

The default weights (`DEFAULT_STATE_SCALES`, `DEFAULT_INPUT_SCALES`, Bryson's rule) were
picked from a grid of 648 weightings: among the 128 whose hover closed loop stays stable
(decay rate > 0.05 1/s) for plant masses 0.8 to 1 times the nominal one, the one with the
smallest peak CM error at +-10 % mass (its residual error in the hold and its peak gimbal
angle are among the smallest too). The loop linearized at hover is stable for plant masses 0.8 to 2 times the nominal
one (unstable at 0.75).

The reference inside the kernels: the flat outputs are polynomials in s = t / T of degree
n_basis - 1 (python-control's `PolyFamily` or `BezierFamily`); `monomial_coefficients`
rewrites them in powers of s (exactly: a_k = T^k z^(k)(0) / k!), and the kernel evaluates
them and their first four derivatives by Horner's scheme, then calls the reverse map
(`flat.flag_reverse_kernel`, the lambdified `flat.flag_reverse_expressions`). The
coefficients sit in the block's ``params`` dict, padded with zeros to `MAX_COEFFS`, so that
one compiled loop serves every trajectory (numba compiles it once per process, about 10 s
with the plant; the numpy accelerator needs no compilation and runs one 15 s manoeuvre in
about 1 s). Outside [0, T] t is clamped, as `flat.Trajectory.flag` does: the vehicle holds
the end hover. theta - theta_ref is not wrapped: the trajectories keep |theta| < pi / 2.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Sequence

import control as ct
import numpy as np
from matplotlib.figure import Figure

from pvtol_design.model import flat, generated, numeric
from pvtol_design.model.blocks import Kernel, jitable, make_block
from pvtol_design.model.params import INPUTS, REFERENCE, STATES, PVTOLParams, check_positive

#: Outputs of the trajectory source block: the reference state and inputs.
REFERENCE_SIGNALS: tuple[str, ...] = tuple(f"{name}_ref" for name in STATES + INPUTS)
#: Flat-point error coordinates of the feedback, in the order of the columns of K.
ERROR_COORDINATES: tuple[str, ...] = ("xbar", "xbardot", "ybar", "ybardot", "theta", "thetadot")
#: States of the tracking controller with integral action: integrals of the flat-point
#: position errors xbar - xbar_ref, ybar - ybar_ref [m s].
INTEGRAL_STATES: tuple[str, ...] = ("xbar_err_int", "ybar_err_int")
#: Columns of the gain matrix K with integral action.
GAIN_COLUMNS: tuple[str, ...] = ERROR_COORDINATES + INTEGRAL_STATES
#: Highest number of polynomial coefficients per flat output a block holds (n_basis <= this).
MAX_COEFFS: int = 24
#: Prefix of the tracking controller's ``params`` keys (no collision with the plant's).
CONTROLLER_PREFIX: str = "trk_"
#: Prefix of the trajectory source's ``params`` keys.
SOURCE_PREFIX: str = "ref_"
#: Controller inputs: the plant states, then the (unused) altitude reference.
CONTROLLER_INPUTS: tuple[str, ...] = STATES + (REFERENCE,)

#: Default LQR weights Q = diag(1 / scale^2) (Bryson's rule): acceptable error of xbar [m],
#: xbar' [m/s], ybar [m], ybar' [m/s], theta [rad], thetadot [rad/s] and, with integral
#: action, of the two integrals [m s].
DEFAULT_STATE_SCALES: tuple[float, ...] = (0.05, 0.1, 0.05, 0.1, 0.05, 0.2, 0.3, 0.3)
#: Default R = diag(1 / scale^2): acceptable feedback in f and tau, in units of m g and
#: m g l.
DEFAULT_INPUT_SCALES: tuple[float, ...] = (0.1, 0.3)
#: Default time [s] the vehicle holds the end hover after the manoeuvre in `track`.
DEFAULT_HOLD: float = 5.0

# Parameter vector layout of both kernels: m, g, I, l, T, xbar coefficients, ybar
# coefficients (then, for the controller, K row by row).
_NOMINAL_KEYS: tuple[str, ...] = ("mass", "gravity", "inertia", "arm_length")
_T_INDEX = 4
_X_OFFSET = 5
_Y_OFFSET = _X_OFFSET + MAX_COEFFS
_K_OFFSET = _Y_OFFSET + MAX_COEFFS
_N_GAINS = len(GAIN_COLUMNS)


def _layout(with_gains: bool) -> tuple[str, ...]:
    names = list(_NOMINAL_KEYS) + ["duration"]
    names += [f"xbar_c{j}" for j in range(MAX_COEFFS)]
    names += [f"ybar_c{j}" for j in range(MAX_COEFFS)]
    if with_gains:
        names += [f"k_{row}_{col}" for row in INPUTS for col in GAIN_COLUMNS]
    return tuple(names)


#: Parameter names (without prefix) of the tracking controller's kernel, in order.
CONTROLLER_PARAMETERS: tuple[str, ...] = _layout(True)
#: Parameter names (without prefix) of the trajectory source's kernel, in order.
SOURCE_PARAMETERS: tuple[str, ...] = _layout(False)


# --------------------------------------------------------------------------------------
# The reference as polynomials
# --------------------------------------------------------------------------------------


def _check_trajectory(traj: object) -> flat.Trajectory:
    if not isinstance(traj, flat.Trajectory):
        raise TypeError(f"trajectory must be a flat.Trajectory, got {type(traj).__name__}")
    if traj.n_basis > MAX_COEFFS:
        raise ValueError(
            f"the trajectory has {traj.n_basis} basis functions per flat output; "
            f"the tracking blocks hold at most {MAX_COEFFS}"
        )
    return traj


def monomial_coefficients(traj: flat.Trajectory) -> np.ndarray:
    """Coefficients of the flat outputs in powers of s = t / T.

    Parameters
    ----------
    traj : flat.Trajectory
        With n_basis <= `MAX_COEFFS`.

    Returns
    -------
    numpy.ndarray
        (2, n_basis): row i holds a_0 .. a_{n-1} with flat output i (xbar, ybar) equal to
        sum_k a_k (t / T)^k on [0, T].

    Notes
    -----
    Both bases of `flat.plan_point_to_point` are polynomials of degree n_basis - 1 in t, so
    the Taylor coefficients at t = 0 give them exactly: a_k = T^k z^(k)(0) / k!, with the
    derivatives z^(k)(0) from the basis (``basis.eval_deriv``).
    """
    traj = _check_trajectory(traj)
    ftraj = traj.flat_trajectory
    basis, duration = ftraj.basis, traj.duration
    out = np.zeros((2, traj.n_basis))
    for i in range(2):
        for k in range(traj.n_basis):
            deriv = sum(
                ftraj.coeffs[i][j] * float(basis.eval_deriv(j, k, 0.0, var=i))
                for j in range(basis.var_ncoefs(i))
            )
            out[i, k] = deriv * duration**k / math.factorial(k)
    return out


def _reference_params(traj: flat.Trajectory) -> dict[str, float]:
    """The reference part of a block's parameter dict (no prefix)."""
    coeffs = np.zeros((2, MAX_COEFFS))
    coeffs[:, : traj.n_basis] = monomial_coefficients(traj)
    values = dict(traj.params.as_dict())
    values["duration"] = traj.duration
    for j in range(MAX_COEFFS):
        values[f"xbar_c{j}"] = float(coeffs[0, j])
        values[f"ybar_c{j}"] = float(coeffs[1, j])
    return values


# --------------------------------------------------------------------------------------
# Kernels (numba-compatible numpy; t, signals and p rows may be floats or arrays of N)
# --------------------------------------------------------------------------------------


@jitable
def _flat_output_flag(t, p, offset):
    """z, z', z'', z''', z'''' of the flat output whose coefficients start at p[offset].

    Horner's scheme with derivatives: after the loop d_k = P^(k)(s) / k! at s = t / T
    clamped to [0, 1]; d/dt = (1 / T) d/ds.
    """
    duration = p[_T_INDEX]
    s = np.minimum(np.maximum(t / duration, 0.0), 1.0)
    d0 = 0.0 * s
    d1 = 0.0 * s
    d2 = 0.0 * s
    d3 = 0.0 * s
    d4 = 0.0 * s
    for j in range(MAX_COEFFS - 1, -1, -1):
        d4 = d4 * s + d3
        d3 = d3 * s + d2
        d2 = d2 * s + d1
        d1 = d1 * s + d0
        d0 = d0 * s + p[offset + j]
    rate = 1.0 / duration
    return d0, d1 * rate, 2.0 * d2 * rate**2, 6.0 * d3 * rate**3, 24.0 * d4 * rate**4


# The block kernels: module-level functions (so that numba caches the loops that call them
# on disk, see pvtol_design.simulation.compile_cache), calling the generated reverse flag map.
_reverse = jitable(generated.flag_reverse)

@jitable
def source_output(t, x, u, p):
    """Reference x, xdot, y, ydot, theta, thetadot, f, tau at t."""
    zx = _flat_output_flag(t, p, _X_OFFSET)
    zy = _flat_output_flag(t, p, _Y_OFFSET)
    r = _reverse(zx + zy, p[0:4])
    return r[0], r[1], r[2], r[3], r[4], r[5], r[6], r[7]

@jitable
def errors(t, state, p):
    """Flat-coordinate errors (`ERROR_COORDINATES`) and the reference f, tau at t."""
    zx = _flat_output_flag(t, p, _X_OFFSET)
    zy = _flat_output_flag(t, p, _Y_OFFSET)
    r = _reverse(zx + zy, p[0:4])
    eps = p[2] / (p[0] * p[3])
    theta = state[4]
    thetadot = state[5]
    sin_th = np.sin(theta)
    cos_th = np.cos(theta)
    e_xbar = state[0] + eps * sin_th - zx[0]
    e_xbardot = state[1] + eps * cos_th * thetadot - zx[1]
    e_ybar = state[2] + eps * cos_th - zy[0]
    e_ybardot = state[3] - eps * sin_th * thetadot - zy[1]
    return e_xbar, e_xbardot, e_ybar, e_ybardot, theta - r[4], thetadot - r[5], r[6], r[7]

@jitable
def law(t, state, qx, qy, p):
    """(f, tau) = (f_ref, tau_ref) - K (e, q)."""
    e0, e1, e2, e3, e4, e5, f_ref, tau_ref = errors(t, state, p)
    k = _K_OFFSET
    f = f_ref - (
        p[k] * e0 + p[k + 1] * e1 + p[k + 2] * e2 + p[k + 3] * e3
        + p[k + 4] * e4 + p[k + 5] * e5 + p[k + 6] * qx + p[k + 7] * qy
    )
    k = _K_OFFSET + _N_GAINS
    tau = tau_ref - (
        p[k] * e0 + p[k + 1] * e1 + p[k + 2] * e2 + p[k + 3] * e3
        + p[k + 4] * e4 + p[k + 5] * e5 + p[k + 6] * qx + p[k + 7] * qy
    )
    return f, tau

@jitable
def integral_output(t, x, u, p):
    return law(t, u, x[0], x[1], p)

@jitable
def integral_update(t, x, u, p):
    e = errors(t, u, p)
    return e[0], e[2]

@jitable
def static_output(t, x, u, p):
    return law(t, u, 0.0, 0.0, p)


def _kernels() -> dict:
    """The kernel functions by role."""
    return {
        "source_output": source_output,
        "integral_output": integral_output,
        "integral_update": integral_update,
        "static_output": static_output,
    }


# --------------------------------------------------------------------------------------
# Gains
# --------------------------------------------------------------------------------------


def _scales(name: str, values: object, n: int) -> np.ndarray:
    if isinstance(values, (str, bytes)) or not isinstance(values, (Sequence, np.ndarray)):
        raise TypeError(f"{name} must be a sequence of {n} positive numbers, got {values!r}")
    values = list(values)
    if len(values) != n:
        raise ValueError(f"{name} must have {n} entries, got {len(values)}")
    return np.array([check_positive(f"{name}[{i}]", v) for i, v in enumerate(values)])


def _check_params(params: object, name: str = "params") -> PVTOLParams:
    if not isinstance(params, PVTOLParams):
        raise TypeError(f"{name} must be a PVTOLParams, got {type(params).__name__}")
    return params


def flat_error_jacobian(params: PVTOLParams = PVTOLParams()) -> np.ndarray:
    """Jacobian of the flat-point coordinates with respect to the state, at hover.

    Parameters
    ----------
    params : PVTOLParams, optional

    Returns
    -------
    numpy.ndarray
        (6, 6): d (xbar, xbar', ybar, ybar', theta, thetadot) / d (x, xdot, y, ydot, theta,
        thetadot) at theta = thetadot = 0, with xbar = x + eps sin(theta),
        xbar' = xdot + eps cos(theta) thetadot, ybar = y + eps cos(theta),
        ybar' = ydot - eps sin(theta) thetadot and eps = I / (m l): the identity plus eps
        in the (xbar, theta) and (xbar', thetadot) entries.
    """
    params = _check_params(params)
    eps = params.inertia / (params.mass * params.arm_length)
    jac = np.eye(len(STATES))
    jac[0, STATES.index("theta")] = eps
    jac[1, STATES.index("thetadot")] = eps
    return jac


def tracking_gains(
    params: PVTOLParams = PVTOLParams(),
    *,
    integral: bool = True,
    state_scales: Sequence[float] | None = None,
    input_scales: Sequence[float] | None = None,
) -> np.ndarray:
    """LQR gain of the hover linearization in flat-point coordinates, with integral action.

    Parameters
    ----------
    params : PVTOLParams, optional
        Nominal model (the controller's).
    integral : bool, optional
        Augment the state with the integrals of the xbar and ybar errors (default True).
    state_scales : sequence of float, optional
        Largest acceptable error of each coordinate of `GAIN_COLUMNS` (6 without integral
        action, 8 with): Q = diag(1 / scale^2) (Bryson's rule). Default
        `DEFAULT_STATE_SCALES`.
    input_scales : sequence of float, optional
        Acceptable feedback in f and tau, in units of m g and m g l of `params`:
        R = diag(1 / (scale m g)^2, 1 / (scale m g l)^2). Default `DEFAULT_INPUT_SCALES`.

    Returns
    -------
    numpy.ndarray
        K, (2, 8) with integral action (columns `GAIN_COLUMNS`), else (2, 6) (columns
        `ERROR_COORDINATES`); rows f, tau; python-control sign: u - u_ref = -K (e, q).

    Notes
    -----
    ``control.lqr(A_bar, B_bar, Q, R)`` with A_bar = J A J^-1, B_bar = J B, where A, B are
    `numeric.hover_linearization` (eqs 1-3 about hover, f = m g) and J is
    `flat_error_jacobian`; the integrals add q' = (xbar, ybar). In these coordinates the
    hover model is xbar'' = g theta, theta'' = tau / I, ybar'' = (f - m g) / m: tau no
    longer enters the translation, and the pair is controllable.

    Examples
    --------
    >>> tracking_gains().shape
    (2, 8)
    """
    params = _check_params(params)
    if not isinstance(integral, bool):
        raise TypeError(f"integral must be a bool, got {integral!r}")
    n = _N_GAINS if integral else len(ERROR_COORDINATES)
    qs = _scales(
        "state_scales", DEFAULT_STATE_SCALES[:n] if state_scales is None else state_scales, n
    )
    rs = _scales("input_scales", DEFAULT_INPUT_SCALES if input_scales is None else input_scales, 2)
    rs = rs * np.array([params.weight, params.weight * params.arm_length])
    a_mat, b_mat = numeric.hover_linearization(params)
    jac = flat_error_jacobian(params)
    a_mat = jac @ a_mat @ np.linalg.inv(jac)
    b_mat = jac @ b_mat
    if integral:
        pick = np.zeros((2, len(STATES)))
        pick[0, ERROR_COORDINATES.index("xbar")] = pick[1, ERROR_COORDINATES.index("ybar")] = 1.0
        a_mat = np.block([[a_mat, np.zeros((6, 2))], [pick, np.zeros((2, 2))]])
        b_mat = np.vstack([b_mat, np.zeros((2, 2))])
    gain, _, _ = ct.lqr(a_mat, b_mat, np.diag(1.0 / qs**2), np.diag(1.0 / rs**2))
    return np.asarray(gain, dtype=float)


def _gain_matrix(gains: object, integral: bool) -> np.ndarray:
    n = _N_GAINS if integral else len(ERROR_COORDINATES)
    try:
        gain = np.asarray(gains, dtype=float)
    except (TypeError, ValueError):
        raise TypeError(f"gains must be a (2, {n}) array of numbers, got {gains!r}") from None
    if gain.shape != (2, n):
        raise ValueError(f"gains must have shape (2, {n}), got {gain.shape}")
    if not np.all(np.isfinite(gain)):
        raise ValueError("gains must be finite")
    return gain


# --------------------------------------------------------------------------------------
# Blocks
# --------------------------------------------------------------------------------------


def _check_name(name: object) -> str:
    if not isinstance(name, str) or not name:
        raise TypeError(f"name must be a non-empty string, got {name!r}")
    return name


def make_trajectory_source(
    traj: flat.Trajectory, *, name: str = "trajectory"
) -> ct.NonlinearIOSystem:
    """Make a static block without inputs that outputs the reference of a trajectory.

    Parameters
    ----------
    traj : flat.Trajectory
        From `flat.plan_point_to_point`, with n_basis <= `MAX_COEFFS`.
    name : str, optional
        System name.

    Returns
    -------
    control.NonlinearIOSystem
        No inputs, no states; outputs ``x_ref, xdot_ref, y_ref, ydot_ref, theta_ref,
        thetadot_ref, f_ref, tau_ref`` (`REFERENCE_SIGNALS`) at time t, equal to
        ``traj.eval(t)`` (t clamped to [0, T]). Its ``params`` keys start with ``ref_``
        (`SOURCE_PARAMETERS`), so it can join an interconnection with a tracking controller.

    Examples
    --------
    >>> from pvtol_design.model.flat import plan_point_to_point
    >>> src = make_trajectory_source(plan_point_to_point((0, 1), (5, 3), 10.0))
    >>> (src.output(12.0, [], []).round(9) + 0.0).tolist()  # after T: the end hover
    [5.0, 0.0, 3.0, 0.0, 0.0, 0.0, 1.0, 0.0]
    """
    traj = _check_trajectory(traj)
    name = _check_name(name)
    values = _reference_params(traj)
    kernel = Kernel(
        update=None,
        output=_kernels()["source_output"],
        param_names=tuple(SOURCE_PREFIX + key for key in SOURCE_PARAMETERS),
        feedthrough=False,
    )
    params = {SOURCE_PREFIX + key: values[key] for key in SOURCE_PARAMETERS}
    return make_block(kernel, name=name, inputs=(), outputs=REFERENCE_SIGNALS, params=params)


def make_tracking_controller(
    traj: flat.Trajectory,
    *,
    integral: bool = True,
    gains: object | None = None,
    state_scales: Sequence[float] | None = None,
    input_scales: Sequence[float] | None = None,
    name: str = "tracking_controller",
) -> ct.NonlinearIOSystem:
    """Make the trajectory-tracking controller: flat feedforward plus LQR feedback.

    Parameters
    ----------
    traj : flat.Trajectory
        The trajectory to track (`flat.plan_point_to_point`, n_basis <= `MAX_COEFFS`); its
        ``params`` are the controller's nominal model (feedforward, eps, default gains).
    integral : bool, optional
        Integral action on the flat-point position errors (default True, module Notes).
    gains : array_like, optional
        K, (2, 8) with integral action (columns `GAIN_COLUMNS`), else (2, 6), in the
        python-control sign u - u_ref = -K (e, q). Default `tracking_gains(traj.params,
        ...)`. Not together with `state_scales` or `input_scales`.
    state_scales, input_scales : sequence of float, optional
        LQR weights, see `tracking_gains`.
    name : str, optional
        System name.

    Returns
    -------
    control.NonlinearIOSystem
        Inputs ``x, xdot, y, ydot, theta, thetadot, y_d`` (``y_d`` unused), outputs
        ``f, tau``; states ``xbar_err_int, ybar_err_int`` with integral action (start them
        at 0), none without. Its ``params`` keys start with ``trk_`` (the nominal model
        ``trk_mass`` .. ``trk_arm_length``, ``trk_duration``, the coefficients
        ``trk_xbar_c<j>``, ``trk_ybar_c<j>`` and the gains ``trk_k_<input>_<column>``;
        `CONTROLLER_PARAMETERS`).

    Raises
    ------
    TypeError, ValueError
        A bad trajectory, gains of the wrong shape, or gains together with weights.

    Notes
    -----
    (f, tau) = (f_ref(t), tau_ref(t)) - K (e, q), q' = (xbar - xbar_ref, ybar - ybar_ref),
    e in flat-point coordinates (module docstring). With the nominal plant started on the
    reference, s = s_ref(t) solves the closed loop (eqs 1-3) and e = q = 0 throughout.

    Examples
    --------
    >>> from pvtol_design.model.flat import plan_point_to_point
    >>> ctrl = make_tracking_controller(plan_point_to_point((0, 1), (5, 3), 10.0))
    >>> ctrl.input_labels[-1], ctrl.output_labels, ctrl.nstates
    ('y_d', ['f', 'tau'], 2)
    >>> (ctrl.output(0.0, [0, 0], [0, 0, 1, 0, 0, 0, 1]).round(9) + 0.0).tolist()  # on the reference
    [1.0, 0.0]
    """
    traj = _check_trajectory(traj)
    name = _check_name(name)
    if not isinstance(integral, bool):
        raise TypeError(f"integral must be a bool, got {integral!r}")
    if gains is None:
        gain = tracking_gains(
            traj.params, integral=integral, state_scales=state_scales, input_scales=input_scales
        )
    elif state_scales is not None or input_scales is not None:
        raise ValueError("give either gains or the LQR weights (state_scales, input_scales), not both")
    else:
        gain = _gain_matrix(gains, integral)
    full = np.zeros((2, _N_GAINS))
    full[:, : gain.shape[1]] = gain
    values = _reference_params(traj)
    for r, row in enumerate(INPUTS):
        for c, col in enumerate(GAIN_COLUMNS):
            values[f"k_{row}_{col}"] = float(full[r, c])
    kernels = _kernels()
    kernel = Kernel(
        update=kernels["integral_update"] if integral else None,
        output=kernels["integral_output"] if integral else kernels["static_output"],
        param_names=tuple(CONTROLLER_PREFIX + key for key in CONTROLLER_PARAMETERS),
        feedthrough=True,
    )
    params = {CONTROLLER_PREFIX + key: values[key] for key in CONTROLLER_PARAMETERS}
    return make_block(
        kernel,
        name=name,
        inputs=CONTROLLER_INPUTS,
        outputs=INPUTS,
        states=INTEGRAL_STATES if integral else (),
        params=params,
    )


def controller_gains(controller: ct.NonlinearIOSystem) -> np.ndarray:
    """The (2, 8) gain matrix K a block made by `make_tracking_controller` holds.

    Zeros in the integral columns for a controller without integral action.
    """
    try:
        return np.array(
            [[controller.params[f"{CONTROLLER_PREFIX}k_{row}_{col}"] for col in GAIN_COLUMNS]
             for row in INPUTS],
            dtype=float,
        )
    except (AttributeError, KeyError):
        raise TypeError("controller was not made by make_tracking_controller") from None


# --------------------------------------------------------------------------------------
# Simulation and metrics
# --------------------------------------------------------------------------------------


def flat_point(states: np.ndarray, params: PVTOLParams) -> np.ndarray:
    """(xbar, ybar) = (x + eps sin theta, y + eps cos theta), eps = I / (m l) of `params`.

    `states` is (6,) or (6, n); returns (2,) or (2, n).
    """
    states = np.asarray(states, dtype=float)
    eps = params.inertia / (params.mass * params.arm_length)
    x, y, theta = states[STATES.index("x")], states[STATES.index("y")], states[STATES.index("theta")]
    return np.array([x + eps * np.sin(theta), y + eps * np.cos(theta)])


@dataclass(frozen=True)
class TrackingMetrics:
    """Tracking errors of a simulated run (every sample of the run, manoeuvre and hold).

    Attributes
    ----------
    max_position_error : float
        max over t of |(x, y) - (x_ref, y_ref)|, the centre-of-mass position error [m].
    rms_position_error : float
        Root mean square of that error over the (uniform) samples [m].
    final_position_error : float
        The error at the last sample [m].
    max_state_error : float
        max over t and the six states of |s_i - s_ref,i| (mixed units: m, m/s, rad, rad/s).
    max_flat_error : float
        max over t of |(xbar, ybar) - (xbar_ref, ybar_ref)|, flat point of the controller's
        nominal model [m].
    thrust_peak : float
        max F of the commands the plant received [N] (eqs 4-6).
    gimbal_peak : float
        max |gamma| of those commands [rad].
    """

    max_position_error: float
    rms_position_error: float
    final_position_error: float
    max_state_error: float
    max_flat_error: float
    thrust_peak: float
    gimbal_peak: float

    def to_dict(self) -> dict[str, float]:
        """The fields by name."""
        return {key: float(val) for key, val in asdict(self).items()}


@dataclass(frozen=True, eq=False)
class TrackingResult:
    """A tracking simulation (`track`).

    Attributes
    ----------
    trajectory : flat.Trajectory
        The reference.
    response : simulate.PVTOLResponse
        The closed-loop run (outputs x .. thetadot, f, tau, F, gamma; ``status``).
    plant_params : PVTOLParams
        The simulated vehicle (the controller's model is ``trajectory.params``).
    reference_states : numpy.ndarray
        (6, n) ``trajectory.eval(response.time)``.
    reference_inputs : numpy.ndarray
        (2, n) f_ref, tau_ref.
    position_error : numpy.ndarray
        (n,) |(x, y) - (x_ref, y_ref)| [m].
    flat_points : numpy.ndarray
        (2, n) (xbar, ybar) of the run, with the nominal eps.
    reference_flat_points : numpy.ndarray
        (2, n) (xbar_ref, ybar_ref).
    metrics : TrackingMetrics
    """

    trajectory: flat.Trajectory
    response: object
    plant_params: PVTOLParams
    reference_states: np.ndarray
    reference_inputs: np.ndarray
    position_error: np.ndarray
    flat_points: np.ndarray
    reference_flat_points: np.ndarray
    metrics: TrackingMetrics

    @property
    def time(self) -> np.ndarray:
        """Sample times [s]."""
        return np.asarray(self.response.time, dtype=float)

    def table(self) -> tuple[tuple[str, ...], np.ndarray]:
        """Column names and an (n, k) array of the run, for a CSV file.

        Columns: ``t``, the response outputs (x .. thetadot, f, tau, F, gamma),
        `REFERENCE_SIGNALS`, ``xbar, ybar, xbar_ref, ybar_ref`` and ``position_error``.
        """
        resp = self.response
        names = ("t", *resp.output_labels, *REFERENCE_SIGNALS,
                 "xbar", "ybar", "xbar_ref", "ybar_ref", "position_error")
        data = np.vstack([
            self.time[None, :], np.asarray(resp.outputs, dtype=float), self.reference_states,
            self.reference_inputs, self.flat_points, self.reference_flat_points,
            self.position_error[None, :],
        ]).T
        return names, data


def track(
    traj: flat.Trajectory,
    *,
    plant_params: PVTOLParams | None = None,
    controller: ct.NonlinearIOSystem | None = None,
    x0: Sequence[float] | None = None,
    hold: float = DEFAULT_HOLD,
    dt: float = 0.01,
    rtol: float = 1e-9,
    atol: float = 1e-11,
    backend: str = "fast",
    accelerator: str = "auto",
) -> TrackingResult:
    """Simulate the tracking of a planned trajectory on the nonlinear plant (eqs 1-3).

    Parameters
    ----------
    traj : flat.Trajectory
        The reference (`flat.plan_point_to_point`).
    plant_params : PVTOLParams, optional
        The simulated vehicle; default ``traj.params`` (no mismatch). E.g.
        ``dataclasses.replace(traj.params, mass=1.1 * traj.params.mass)`` for +10 % mass.
    controller : control.NonlinearIOSystem, optional
        Default ``make_tracking_controller(traj)``; any block with the controller interface.
    x0 : sequence of 6 floats, optional
        Initial plant state; default the reference's, ``traj.states[:, 0]`` (the start
        hover). Controller states start at 0.
    hold : float, optional
        Time [s] simulated after the manoeuvre, holding the end hover (>= 0, default 5).
    dt, rtol, atol, backend, accelerator
        As `simulate.simulate` (``accelerator="numpy"`` avoids numba's compilation, about
        10 s per process, for a single run).

    Returns
    -------
    TrackingResult
        If the run stopped early (``result.response.status``), the metrics cover the
        samples reached.

    Raises
    ------
    TypeError, ValueError
        Bad arguments (from here or `simulate.simulate`).

    Examples
    --------
    >>> from pvtol_design import plan_point_to_point, track
    >>> result = track(plan_point_to_point((0.0, 1.0), (1.0, 1.5), 4.0), hold=1.0)
    >>> result.response.status, bool(result.position_error.max() < 1e-6)
    ('ok', True)
    """
    from pvtol_design.model.plant import make_plant
    from pvtol_design.simulation.simulate import simulate

    traj = _check_trajectory(traj)
    plant_params = traj.params if plant_params is None else _check_params(plant_params, "plant_params")
    if isinstance(hold, bool) or not isinstance(hold, (int, float)) or not math.isfinite(hold) or hold < 0:
        raise ValueError(f"hold must be a finite number >= 0, got {hold!r}")
    if controller is None:
        controller = make_tracking_controller(traj)
    if x0 is None:
        x0 = traj.states[:, 0]
    response = simulate(
        controller,
        plant=make_plant(plant_params),
        x0=tuple(float(v) for v in np.asarray(x0, dtype=float).reshape(-1)),
        y_d=traj.end[1],
        t_final=traj.duration + float(hold),
        dt=dt,
        rtol=rtol,
        atol=atol,
        backend=backend,
        accelerator=accelerator,
    )
    t = np.asarray(response.time, dtype=float)
    ref_states, ref_inputs = traj.eval(t)
    states = np.vstack([response.signal(name) for name in STATES])
    position_error = np.hypot(states[0] - ref_states[0], states[2] - ref_states[2])
    points = flat_point(states, traj.params)
    ref_points = traj.flag(t)[:, 0, :]
    metrics = TrackingMetrics(
        max_position_error=float(np.max(position_error)),
        rms_position_error=float(np.sqrt(np.mean(position_error**2))),
        final_position_error=float(position_error[-1]),
        max_state_error=float(np.max(np.abs(states - ref_states))),
        max_flat_error=float(np.max(np.hypot(*(points - ref_points)))),
        thrust_peak=float(np.max(response.signal("F"))),
        gimbal_peak=float(np.max(np.abs(response.signal("gamma")))),
    )
    for arr in (ref_states, ref_inputs, position_error, points, ref_points):
        arr.setflags(write=False)
    return TrackingResult(
        trajectory=traj,
        response=response,
        plant_params=plant_params,
        reference_states=ref_states,
        reference_inputs=ref_inputs,
        position_error=position_error,
        flat_points=points,
        reference_flat_points=ref_points,
        metrics=metrics,
    )


# --------------------------------------------------------------------------------------
# Figure
# --------------------------------------------------------------------------------------


def plot_tracking(result: TrackingResult, *, title: str | None = None) -> Figure:
    """Path, position error, gimbal angle and thrust of a tracking run (no pyplot).

    Parameters
    ----------
    result : TrackingResult
    title : str, optional
        Figure title (default: the manoeuvre and the plant mass).

    Returns
    -------
    matplotlib.figure.Figure
        2 x 2 axes: the path in the (x, y) plane (centre of mass and flat point, run and
        reference), |(x, y) - (x_ref, y_ref)| against time, gamma [deg] and F against time
        (run and plan); a dotted line marks the end of the manoeuvre, t = T.
    """
    if not isinstance(result, TrackingResult):
        raise TypeError(f"result must be a TrackingResult, got {type(result).__name__}")
    traj, resp, t = result.trajectory, result.response, result.time
    fig = Figure(figsize=(11.0, 7.5), layout="constrained")
    (ax_path, ax_err), (ax_gamma, ax_thrust) = fig.subplots(2, 2)
    ref = result.reference_states
    ax_path.plot(ref[0], ref[2], "--", color="0.4", label="CM reference")
    ax_path.plot(resp.signal("x"), resp.signal("y"), label="CM")
    ax_path.plot(*result.reference_flat_points, ":", color="0.4", label=r"$(\bar x, \bar y)$ reference")
    ax_path.plot(*result.flat_points, label=r"flat point $(\bar x, \bar y)$")
    ax_path.set_xlabel("x [m]")
    ax_path.set_ylabel("y [m]")
    ax_path.set_aspect("equal", adjustable="datalim")
    ax_path.legend(fontsize="small")
    ax_err.plot(t, result.position_error)
    ax_err.set_ylabel(r"$|(x, y) - (x_{ref}, y_{ref})|$ [m]")
    ax_gamma.plot(t, np.degrees(resp.signal("gamma")), label="run")
    ax_gamma.plot(traj.time, np.degrees(traj.gamma), "--", color="0.4", label="plan")
    ax_gamma.set_ylabel(r"gimbal angle $\gamma$ [deg]")
    ax_gamma.legend(fontsize="small")
    ax_thrust.plot(t, resp.signal("F"), label="run")
    ax_thrust.plot(traj.time, traj.thrust, "--", color="0.4", label="plan")
    ax_thrust.set_ylabel("thrust F [N]")
    ax_thrust.legend(fontsize="small")
    for ax in (ax_err, ax_gamma, ax_thrust):
        ax.axvline(traj.duration, linestyle=":", color="0.5", linewidth=1.0)
        ax.set_xlabel("time [s]")
        ax.grid(True, alpha=0.3)
    ax_path.grid(True, alpha=0.3)
    if title is None:
        mass = result.plant_params.mass / traj.params.mass - 1
        title = (
            f"tracking ({traj.start[0]:g}, {traj.start[1]:g}) -> ({traj.end[0]:g}, "
            f"{traj.end[1]:g}) in {traj.duration:g} s, plant mass {mass:+.0%} of nominal, "
            f"max error {result.metrics.max_position_error:.3g} m"
        )
    fig.suptitle(title)
    return fig
