"""A fourth controller: LQR state feedback on the hover linearization.

The paper's three algorithms cancel or saturate nonlinearities by hand; the textbook
alternative is a linear-quadratic regulator designed on the plant linearized about hover
(`pvtol_design.model.numeric.hover_linearization`), applied to the nonlinear plant as

    (f, tau) = (m g, 0) - K (s - s_eq),   s_eq = (x, xdot, y, ydot, theta, thetadot) = (0, 0, y_d, 0, 0, 0),

with K from python-control's `control.lqr`. The controller is a static block with the
interface of the paper's (inputs the six states and ``y_d``, outputs ``f, tau``), made by
`make_lqr_controller` or ``make_controller("lqr", ...)``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from numbers import Real

import control as ct
import numpy as np

from pvtol_design.controllers.names import CONTROLLER_INPUTS, NOMINAL_KEYS, PARAM_PREFIX, ControllerInfo
from pvtol_design.model import numeric
from pvtol_design.model.blocks import Kernel, jitable, make_block
from pvtol_design.model.params import INPUTS, STATES, PVTOLParams

__all__ = [
    "LQR",
    "LQR_PARAMETERS",
    "LQRDesign",
    "bryson_weights",
    "check_weights",
    "lqr_design",
    "lqr_law",
    "make_lqr_controller",
]

#: The controller's name where the paper's are 1, 2, 3 (``make_controller("lqr")``).
LQR = "lqr"
#: Layout of the law's parameter vector ``p``: the nominal model, then K row by row
#: (``k_f_x`` ... ``k_tau_thetadot``: the gain from each state error to f, then to tau).
LQR_PARAMETERS: tuple[str, ...] = NOMINAL_KEYS + tuple(f"k_{u}_{s}" for u in INPUTS for s in STATES)
#: Relative tolerance of the symmetry and definiteness checks of the weights.
WEIGHT_TOLERANCE = 1e-10


def _weight_matrix(name: str, value, n: int) -> np.ndarray:
    """An n x n float matrix from a matrix or a vector of diagonal entries."""
    if isinstance(value, (str, bytes, bool)) or isinstance(value, Real):
        raise TypeError(f"{name} must be a {n}x{n} matrix or {n} diagonal entries, got {value!r}")
    try:
        matrix = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise TypeError(f"{name} must be a {n}x{n} matrix of numbers or {n} diagonal entries, got {value!r}") from None
    if matrix.shape == (n,):
        matrix = np.diag(matrix)
    if matrix.shape != (n, n):
        raise ValueError(f"{name} must be {n}x{n} (or {n} diagonal entries), got shape {matrix.shape}")
    if not np.all(np.isfinite(matrix)):
        raise ValueError(f"{name} must be finite")
    return matrix


def check_weights(state_weight=None, input_weight=None) -> tuple[np.ndarray, np.ndarray]:
    """Q (6x6) and R (2x2) from the options of `lqr_design`, checked.

    Each is a square matrix or a vector of its diagonal entries; None gives the identity.

    Raises
    ------
    ValueError
        Wrong shape, non-finite entries, Q not symmetric positive semidefinite, R not
        symmetric positive definite.
    TypeError
        Not numbers.
    """
    q = np.eye(len(STATES)) if state_weight is None else _weight_matrix("state_weight Q", state_weight, len(STATES))
    r = np.eye(len(INPUTS)) if input_weight is None else _weight_matrix("input_weight R", input_weight, len(INPUTS))
    for name, matrix, definite in (("state_weight Q", q, False), ("input_weight R", r, True)):
        scale = max(1.0, float(np.max(np.abs(matrix))))
        if not np.allclose(matrix, matrix.T, rtol=0.0, atol=WEIGHT_TOLERANCE * scale):
            raise ValueError(f"{name} must be symmetric")
        smallest = float(np.min(np.linalg.eigvalsh((matrix + matrix.T) / 2)))
        if definite and smallest <= WEIGHT_TOLERANCE * scale:
            raise ValueError(f"{name} must be positive definite (smallest eigenvalue {smallest:.3g})")
        if not definite and smallest < -WEIGHT_TOLERANCE * scale:
            raise ValueError(f"{name} must be positive semidefinite (smallest eigenvalue {smallest:.3g})")
    return (q + q.T) / 2, (r + r.T) / 2


def bryson_weights(max_state, max_input) -> tuple[np.ndarray, np.ndarray]:
    """Q and R by Bryson's rule: diag(1 / max^2) of the largest acceptable values.

    Parameters
    ----------
    max_state : sequence of 6 floats > 0
        Largest acceptable |x|, |xdot|, |y - y_d|, |ydot|, |theta|, |thetadot|.
    max_input : sequence of 2 floats > 0
        Largest acceptable |f - m g| [N] and |tau| [N m].

    Examples
    --------
    >>> q, r = bryson_weights((1, 1, 1, 1, 0.5, 1), (1, 0.25))
    >>> float(q[4, 4]), float(r[1, 1])
    (4.0, 16.0)
    """
    out = []
    for name, values, n in (("max_state", max_state, len(STATES)), ("max_input", max_input, len(INPUTS))):
        if isinstance(values, (str, bytes)) or np.ndim(values) != 1:
            raise TypeError(f"{name} must be a sequence of {n} numbers, got {values!r}")
        vector = np.diag(_weight_matrix(name, values, n))
        if np.any(vector <= 0):
            raise ValueError(f"{name} entries must be positive, got {vector.tolist()}")
        out.append(np.diag(1.0 / vector**2))
    return out[0], out[1]


@dataclass(frozen=True)
class LQRDesign:
    """An LQR gain on the hover linearization and what `control.lqr` reports with it.

    Attributes
    ----------
    gain : ndarray, shape (2, 6)
        K in u = u_hover - K (s - s_eq) (python-control's sign), rows f, tau.
    riccati : ndarray, shape (6, 6)
        The solution S of the algebraic Riccati equation.
    poles : ndarray, shape (6,)
        Closed-loop poles eig(A - B K) as `control.lqr` returns them.
    state_weight, input_weight : ndarray
        Q (6x6) and R (2x2).
    params : PVTOLParams
        The nominal model the design used.
    a_matrix, b_matrix : ndarray
        The hover linearization A (6x6), B (6x2).
    """

    gain: np.ndarray
    riccati: np.ndarray
    poles: np.ndarray
    state_weight: np.ndarray
    input_weight: np.ndarray
    params: PVTOLParams
    a_matrix: np.ndarray = field(repr=False)
    b_matrix: np.ndarray = field(repr=False)

    def char_poly(self) -> np.ndarray:
        """Coefficients of det(sI - (A - B K)), highest power first."""
        return np.real(np.poly(self.a_matrix - self.b_matrix @ self.gain))

    def to_dict(self) -> dict:
        """Plain lists (poles as [re, im]) for JSON."""
        return {
            "gain": self.gain.tolist(),
            "poles": [[float(p.real), float(p.imag)] for p in np.asarray(self.poles, dtype=complex)],
            "state_weight": self.state_weight.tolist(),
            "input_weight": self.input_weight.tolist(),
            "params": self.params.as_dict(),
        }


def lqr_design(params: PVTOLParams = PVTOLParams(), *, state_weight=None, input_weight=None) -> LQRDesign:
    """LQR gain for the PVTOL linearized about hover.

    Parameters
    ----------
    params : PVTOLParams, optional
        Nominal model (m, g, I, l).
    state_weight : array_like, optional
        Q: 6x6 symmetric positive semidefinite, or its 6 diagonal entries, in the order of
        `params.STATES`. Default: the identity (equal weights in the paper's normalized
        units; with physical units, `bryson_weights` is a better start).
    input_weight : array_like, optional
        R: 2x2 symmetric positive definite, or its 2 diagonal entries (f, tau). Default:
        the identity.

    Returns
    -------
    LQRDesign

    Raises
    ------
    ValueError
        Bad weights (see `check_weights`), or no stabilizing solution (e.g. Q too
        degenerate: (A, Q) not detectable).

    Notes
    -----
    The hover linearization (A, B) = `numeric.hover_linearization(params)` is about
    theta = 0, all rates 0, f = m g, tau = 0, at any x, y; it minimizes
    int (e' Q e + v' R v) dt with e = s - s_eq, v = u - (m g, 0). With the defaults at the
    paper's m g = I = l = 1 the closed-loop poles are about -1.03 +- 0.75j,
    -0.75 +- 0.24j and -0.87 +- 0.5j: as fast as Algorithm 1's four poles at -1.

    Examples
    --------
    >>> design = lqr_design()
    >>> bool(np.all(design.poles.real < 0))
    True
    """
    if not isinstance(params, PVTOLParams):
        raise TypeError(f"params must be a PVTOLParams, got {type(params).__name__}")
    q, r = check_weights(state_weight, input_weight)
    a_mat, b_mat = numeric.hover_linearization(params)
    try:
        gain, riccati, poles = ct.lqr(a_mat, b_mat, q, r)
    except Exception as exc:  # python-control raises ControlArgument / ValueError / LinAlgError
        raise ValueError(f"LQR has no stabilizing solution for these weights: {' '.join(str(exc).split())}") from None
    gain = np.asarray(gain, dtype=float).reshape(len(INPUTS), len(STATES))
    poles = np.asarray(poles).reshape(-1)
    if not np.all(np.isfinite(gain)) or not np.all(np.real(poles) < 0):
        raise ValueError("LQR has no stabilizing solution for these weights ((A, Q) not detectable)")
    return LQRDesign(
        gain=gain, riccati=np.asarray(riccati, dtype=float), poles=poles, state_weight=q,
        input_weight=r, params=params, a_matrix=a_mat, b_matrix=b_mat,
    )


def lqr_law(state, y_d, p):
    """(f, tau) of the LQR controller.

    Parameters
    ----------
    state : array_like, shape (6,) or (6, N)
        x, xdot, y, ydot, theta, thetadot.
    y_d : float or array_like, shape (N,)
        Desired altitude [m].
    p : array_like, shape (16,)
        ``m, g, I, l`` then K (2x6) row by row (`LQR_PARAMETERS`).

    Returns
    -------
    ndarray, shape (2,) or (2, N)
        f = m g - K[0] . e and tau = -K[1] . e with e = (x, xdot, y - y_d, ydot, theta,
        thetadot).
    """
    f, tau = _lqr(state, y_d, p)
    if np.shape(f) == np.shape(tau):
        return np.array((f, tau))
    return np.stack(np.broadcast_arrays(f, tau))


@jitable
def _lqr(state, y_d, p):
    """`lqr_law` as a kernel: the tuple (f, tau)."""
    x, xdot, y, ydot, theta, thetadot = state[0], state[1], state[2], state[3], state[4], state[5]
    dy = y - y_d
    f = p[0] * p[1] - (p[4] * x + p[5] * xdot + p[6] * dy + p[7] * ydot + p[8] * theta + p[9] * thetadot)
    tau = -(p[10] * x + p[11] * xdot + p[12] * dy + p[13] * ydot + p[14] * theta + p[15] * thetadot)
    return f, tau


@jitable
def _lqr_output(t, x, u, p):
    """Block kernel of the LQR controller: inputs (6 states, y_d) -> (f, tau)."""
    return _lqr(u[:6], u[6], p)


def make_lqr_controller(
    *,
    params: PVTOLParams = PVTOLParams(),
    state_weight=None,
    input_weight=None,
    design: LQRDesign | None = None,
    name: str | None = None,
) -> ct.NonlinearIOSystem:
    """Make the LQR controller as a static python-control block.

    Parameters
    ----------
    params : PVTOLParams, optional
        Nominal model of the design and of u_hover = (m g, 0).
    state_weight, input_weight : array_like, optional
        Q and R (see `lqr_design`; default identities).
    design : LQRDesign, optional
        A ready design (then give no weights; its params are used).
    name : str, optional
        Block name, default ``"lqr_controller"``.

    Returns
    -------
    control.NonlinearIOSystem
        Inputs ``x, xdot, y, ydot, theta, thetadot, y_d``, outputs ``f, tau``; params
        ``ctrl_mass`` ... ``ctrl_arm_length`` and ``ctrl_k_<input>_<state>``; its
        `controllers.ControllerInfo` has ``algorithm == "lqr"``, and ``lqr_design`` holds
        the `LQRDesign`.

    Examples
    --------
    >>> ctrl = make_lqr_controller()
    >>> ctrl.output(0, [], [0, 0, 2, 0, 0, 0, 2]) + 0.0  # hover at y = y_d: f = m g, tau = 0
    array([1., 0.])
    """
    if design is None:
        design = lqr_design(params, state_weight=state_weight, input_weight=input_weight)
    elif not isinstance(design, LQRDesign):
        raise TypeError(f"design must be an LQRDesign, got {type(design).__name__}")
    elif state_weight is not None or input_weight is not None:
        raise ValueError("give either a design or weights, not both")
    if name is None:
        name = "lqr_controller"
    elif not isinstance(name, str) or not name:
        raise TypeError(f"name must be a non-empty string, got {name!r}")
    values = dict(design.params.as_dict())
    for i, u in enumerate(INPUTS):
        for j, s in enumerate(STATES):
            values[f"k_{u}_{s}"] = float(design.gain[i, j])
    keys = tuple(PARAM_PREFIX + key for key in LQR_PARAMETERS)
    kernel = Kernel(update=None, output=_lqr_output, param_names=keys)
    controller = make_block(
        kernel, name=name, inputs=CONTROLLER_INPUTS, outputs=INPUTS,
        params={key: values[key[len(PARAM_PREFIX):]] for key in keys},
    )
    controller.pvtol_info = ControllerInfo(
        algorithm=LQR, law=lqr_law, param_names=LQR_PARAMETERS, divides_by_cos=False
    )
    controller.lqr_design = design
    return controller
