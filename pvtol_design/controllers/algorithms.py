"""The paper's three control algorithms as static python-control blocks.

Every controller reads the plant states and the altitude reference (inputs
``x, xdot, y, ydot, theta, thetadot, y_d``) and commands ``f, tau``. Each law is also a
module-level function of arrays (`algorithm1_law`, `algorithm2_law`, `algorithm3_law`)
that the block's output function calls, so that a fused or compiled simulation path can
reuse exactly the same law.

A controller carries its own *nominal* model (mass, gravity, inertia, arm length), kept in
its ``params`` dict under keys prefixed with ``ctrl_``, so it never collides with the
plant's ``mass, gravity, inertia, arm_length`` when `control.interconnect` merges the
dicts: a plant/controller mismatch is just a plant and a controller made with different
`PVTOLParams`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Callable, Sequence

import numpy as np

if TYPE_CHECKING:  # the annotations only: control is imported where a block is made
    import control

from pvtol_design.controllers.names import (  # noqa: F401  (re-exported: defined there for lqr and mpc)
    ALGORITHMS,
    CONTROLLER_INPUTS,
    NOMINAL_KEYS,
    PARAM_PREFIX,
    ControllerInfo,
    parse_algorithm,
)
from pvtol_design.model.blocks import Kernel, jitable, make_block
from pvtol_design.model.params import INPUTS, PVTOLParams, check_finite, check_positive

#: Layout of the parameter vector ``p`` of each law (without the ``ctrl_`` prefix).
LAW_PARAMETERS: dict[int, tuple[str, ...]] = {
    1: NOMINAL_KEYS + ("k1", "k2", "k3", "k4", "y_kp", "y_kd"),
    2: NOMINAL_KEYS + ("a", "b", "kp", "damping", "y_kp", "y_kd"),
    3: NOMINAL_KEYS + ("c", "x_weight", "kp", "damping", "y_kp", "y_kd"),
}
#: Smallest |cos theta| the laws of Algorithms 2 and 3 divide by (see `algorithm2_law`).
COS_FLOOR = 1e-12

_DEFAULT_POLES = (-1.0, -1.0, -1.0, -1.0)
# Options that belong to only some algorithms, with their defaults (signature of make_controller).
_OPTION_DEFAULTS = {"a": 0.1, "b": 1.0, "kp": 1.0, "damping": 10.0, "c": 0.1, "x_weight": 0.01}
_OPTIONS_OF = {1: (), 2: ("a", "b", "kp", "damping"), 3: ("c", "x_weight", "kp", "damping")}


@jitable
def _altitude_force(y, ydot, y_d, mass, gravity, y_kp, y_kd):
    """u2 = m (-y_kd ydot - y_kp (y - y_d)) + m g (eqs 17, 32 in general units)."""
    return mass * (-y_kd * ydot - y_kp * (y - y_d)) + mass * gravity


@jitable
def _safe_cos(theta):
    """cos theta with its magnitude kept >= `COS_FLOOR` (sign kept, +0 counted as +)."""
    cos_th = np.cos(theta)
    return np.copysign(np.maximum(np.abs(cos_th), COS_FLOOR), cos_th)


@jitable
def _sat(value, limit):
    """The saturation sigma_limit(value) of eq 35: value clipped to [-limit, limit]."""
    return np.minimum(np.maximum(value, -limit), limit)


def _pair(f, tau):
    """(f, tau) stacked to shape (2,) or (2, N)."""
    if np.shape(f) == np.shape(tau):
        return np.array((f, tau))
    return np.stack(np.broadcast_arrays(f, tau))


def algorithm1_law(state, y_d, p):
    """(f, tau) of Algorithm 1: altitude by eq 17, theta-x by state feedback eq 23.

    Parameters
    ----------
    state : array_like, shape (6,) or (6, N)
        x, xdot, y, ydot, theta, thetadot.
    y_d : float or array_like, shape (N,)
        Desired altitude [m].
    p : array_like, shape (10,)
        ``m, g, I, l, k1, k2, k3, k4, y_kp, y_kd`` (`LAW_PARAMETERS[1]`): the nominal model,
        the gains in the paper's sign and the altitude-loop gains.

    Returns
    -------
    ndarray, shape (2,) or (2, N)
        f [N] and tau [N m].

    Notes
    -----
    u2 = m (-y_kd ydot - y_kp (y - y_d)) + m g (eq 17 with m written out; paper: y_kp = 1,
    y_kd = 2), u1 = k1 theta + k2 thetadot + k3 x + k4 xdot (eq 23) and, inverting eq 12
    for general l, f = sin(theta) u1 + cos(theta) u2, tau = l (-cos(theta) u1 + sin(theta) u2)
    (eq 16). Then m x'' = u1 and m y'' = u2 - m g exactly when the nominal model is the
    plant's.
    """
    return _pair(*_algorithm1(state, y_d, p))


@jitable
def _algorithm1(state, y_d, p):
    """`algorithm1_law` as a kernel: the tuple (f, tau)."""
    x, xdot, y, ydot, theta, thetadot = state
    mass, gravity, _, arm, k1, k2, k3, k4, y_kp, y_kd = p
    u1 = k1 * theta + k2 * thetadot + k3 * x + k4 * xdot
    u2 = _altitude_force(y, ydot, y_d, mass, gravity, y_kp, y_kd)
    sin_th, cos_th = np.sin(theta), np.cos(theta)
    f = sin_th * u1 + cos_th * u2
    tau = arm * (-cos_th * u1 + sin_th * u2)
    return f, tau


@jitable
def _algorithm1_output(t, x, u, p):
    """Block kernel of Algorithm 1: inputs (6 states, y_d) -> (f, tau)."""
    return _algorithm1(u[:6], u[6], p)


def algorithm2_law(state, y_d, p):
    """(f, tau) of Algorithm 2: eqs 32 and 34 with two saturations.

    Parameters
    ----------
    state : array_like, shape (6,) or (6, N)
        x, xdot, y, ydot, theta, thetadot.
    y_d : float or array_like, shape (N,)
        Desired altitude [m].
    p : array_like, shape (10,)
        ``m, g, I, l, a, b, kp, damping, y_kp, y_kd`` (`LAW_PARAMETERS[2]`).

    Returns
    -------
    ndarray, shape (2,) or (2, N)
        f [N] and tau [N m].

    Notes
    -----
    f = (m (-y_kd ydot - y_kp (y - y_d)) + m g) / cos(theta) (eq 32) and
    tau = I (-kp theta - damping thetadot - (sigma_a(xdot + x) + sigma_b(xdot)) / g)
    (eq 34), sigma_a the saturation at +-a (eq 35).

    Generalization to m, I, l != 1: with f cos(theta) ~ m g, x'' ~ g theta, so theta must
    track -sigma / g for x'' ~ -sigma (eq 37). The factor I makes
    theta'' + damping thetadot + kp theta = -sigma / g (eq 36) for any inertia. With
    m = I = l = 1 this is the paper's law exactly (its 1/(m g) is 1/g at m = 1).

    The division by cos(theta) uses |cos theta| >= `COS_FLOOR`, so the law stays finite
    everywhere (python-control evaluates blocks at zero inputs, and at |theta| = pi/2);
    `pvtol_design.simulation.simulate` stops a run when |theta| reaches pi/2.
    """
    return _pair(*_algorithm2(state, y_d, p))


@jitable
def _algorithm2(state, y_d, p):
    """`algorithm2_law` as a kernel: the tuple (f, tau)."""
    x, xdot, y, ydot, theta, thetadot = state
    mass, gravity, inertia, _, a, b, kp, damping, y_kp, y_kd = p
    f = _altitude_force(y, ydot, y_d, mass, gravity, y_kp, y_kd) / _safe_cos(theta)
    sigma = _sat(xdot + x, a) + _sat(xdot, b)
    tau = inertia * (-kp * theta - damping * thetadot - sigma / gravity)
    return f, tau


@jitable
def _algorithm2_output(t, x, u, p):
    """Block kernel of Algorithm 2: inputs (6 states, y_d) -> (f, tau)."""
    return _algorithm2(u[:6], u[6], p)


def algorithm3_law(state, y_d, p):
    """(f, tau) of Algorithm 3: eqs 42 and 43 with one saturation.

    Parameters
    ----------
    state : array_like, shape (6,) or (6, N)
        x, xdot, y, ydot, theta, thetadot.
    y_d : float or array_like, shape (N,)
        Desired altitude [m].
    p : array_like, shape (10,)
        ``m, g, I, l, c, x_weight, kp, damping, y_kp, y_kd`` (`LAW_PARAMETERS[3]`).

    Returns
    -------
    ndarray, shape (2,) or (2, N)
        f [N] and tau [N m].

    Notes
    -----
    f = (m (-y_kd ydot - y_kp (y - y_d)) + m g) / cos(theta) (eq 42) and
    tau = I (-kp theta - damping thetadot - sigma_c(x_weight x + xdot) / g) (eq 43; paper:
    kp = 1, damping = 10, x_weight = 0.01, c = 0.1). The generalization and the guarded
    division are those of `algorithm2_law`.
    """
    return _pair(*_algorithm3(state, y_d, p))


@jitable
def _algorithm3(state, y_d, p):
    """`algorithm3_law` as a kernel: the tuple (f, tau)."""
    x, xdot, y, ydot, theta, thetadot = state
    mass, gravity, inertia, _, c, x_weight, kp, damping, y_kp, y_kd = p
    f = _altitude_force(y, ydot, y_d, mass, gravity, y_kp, y_kd) / _safe_cos(theta)
    sigma = _sat(x_weight * x + xdot, c)
    tau = inertia * (-kp * theta - damping * thetadot - sigma / gravity)
    return f, tau


@jitable
def _algorithm3_output(t, x, u, p):
    """Block kernel of Algorithm 3: inputs (6 states, y_d) -> (f, tau)."""
    return _algorithm3(u[:6], u[6], p)


_LAWS: dict[int, Callable] = {1: algorithm1_law, 2: algorithm2_law, 3: algorithm3_law}
_OUTPUT_KERNELS: dict[int, Callable] = {1: _algorithm1_output, 2: _algorithm2_output, 3: _algorithm3_output}


def controller_info(controller) -> ControllerInfo | None:
    """The `ControllerInfo` of a block made by `make_controller`, or None for another block."""
    info = getattr(controller, "pvtol_info", None)
    return info if isinstance(info, ControllerInfo) else None


def controller_law(controller) -> tuple[Callable, np.ndarray]:
    """The pure law of a controller block and its current parameter vector ``p``.

    Raises
    ------
    TypeError
        If `controller` was not made by `make_controller`.
    """
    info = controller_info(controller)
    if info is None:
        raise TypeError("controller was not made by make_controller: its law is unknown")
    return info.law, info.param_vector(controller.params)


def _is_default_poles(poles: object) -> bool:
    try:
        return tuple(poles) == _DEFAULT_POLES  # type: ignore[arg-type]
    except TypeError:
        return False




def _gain_vector(gains: object) -> tuple[float, float, float, float]:
    """(k1, k2, k3, k4) from a `design.Gains` (anything with ``as_array()``) or 4 numbers."""
    values = gains.as_array() if hasattr(gains, "as_array") else gains
    if isinstance(values, (str, bytes)) or not isinstance(values, (Sequence, np.ndarray)):
        raise TypeError(f"gains must be a Gains or a sequence of 4 numbers, got {gains!r}")
    values = list(np.asarray(values, dtype=object).reshape(-1))
    if len(values) != 4:
        raise ValueError(f"gains must have 4 entries (k1, k2, k3, k4), got {len(values)}")
    return tuple(check_finite(f"k{i + 1}", v) for i, v in enumerate(values))  # type: ignore[return-value]


def _altitude_gains(y_gains: object) -> tuple[float, float]:
    if isinstance(y_gains, (str, bytes)) or not isinstance(y_gains, (Sequence, np.ndarray)):
        raise TypeError(f"y_gains must be a pair (y_kp, y_kd), got {y_gains!r}")
    values = list(y_gains)
    if len(values) != 2:
        raise ValueError(f"y_gains must be a pair (y_kp, y_kd), got {len(values)} values")
    return check_positive("y_gains[0] (y_kp)", values[0]), check_positive("y_gains[1] (y_kd)", values[1])


def _law_values(algorithm: int, params: PVTOLParams, gains, poles, options: dict, y_gains) -> dict[str, float]:
    """The law's parameter values by name, in the order of `LAW_PARAMETERS[algorithm]`."""
    y_kp, y_kd = _altitude_gains(y_gains)
    values: dict[str, float] = dict(params.as_dict())
    if algorithm == 1:
        if gains is not None and not _is_default_poles(poles):
            raise ValueError("give either gains or poles for Algorithm 1, not both")
        if gains is None:
            from pvtol_design.controllers.design import place_gains  # lazy: design imports nothing from here

            gains = place_gains(poles, params)
        values.update(zip(("k1", "k2", "k3", "k4"), _gain_vector(gains), strict=False))
    else:
        for key in _OPTIONS_OF[algorithm]:
            values[key] = check_positive(key, options[key])
    values["y_kp"], values["y_kd"] = y_kp, y_kd
    return {key: values[key] for key in LAW_PARAMETERS[algorithm]}


def controller_params(
    algorithm: int | str,
    *,
    params: PVTOLParams = PVTOLParams(),
    poles: Sequence[complex] = _DEFAULT_POLES,
    gains=None,
    y_gains: tuple[float, float] = (1.0, 2.0),
    **options: float,
) -> dict[str, float]:
    """The ``params`` dict a `make_controller` block of Algorithm 1, 2 or 3 carries, without building it.

    Same arguments and checks as `make_controller` (no python-control import): keys
    ``ctrl_<name>`` in the order of `LAW_PARAMETERS[algorithm]`.

    Examples
    --------
    >>> controller_params(1)["ctrl_k1"]
    8.0
    """
    algorithm = parse_algorithm(algorithm)
    if algorithm not in ALGORITHMS:
        raise ValueError(f"controller_params covers Algorithms 1-3, not {algorithm!r}")
    unknown = set(options) - set(_OPTION_DEFAULTS)
    if unknown:
        raise TypeError(f"unknown controller option {sorted(unknown)[0]!r}")
    full = {**_OPTION_DEFAULTS, **options}
    for key, value in options.items():
        if key not in _OPTIONS_OF[algorithm] and value != _OPTION_DEFAULTS[key]:
            raise ValueError(f"option {key} does not apply to Algorithm {algorithm}")
    values = _law_values(algorithm, params, gains, poles, full, y_gains)
    return {PARAM_PREFIX + key: value for key, value in values.items()}


def _label(algorithm) -> str:
    return {"lqr": "LQR", "mpc": "MPC", "nmpc": "NMPC"}.get(algorithm, f"Algorithm {algorithm}")


def make_controller(
    algorithm: int | str,
    *,
    params: PVTOLParams = PVTOLParams(),
    gains=None,
    poles: Sequence[complex] = _DEFAULT_POLES,
    a: float = 0.1,
    b: float = 1.0,
    kp: float = 1.0,
    damping: float = 10.0,
    c: float = 0.1,
    x_weight: float = 0.01,
    y_gains: tuple[float, float] = (1.0, 2.0),
    name: str | None = None,
    state_weight=None,
    input_weight=None,
    mpc=None,
) -> "control.NonlinearIOSystem":
    """Make one of the paper's controllers as a static python-control block.

    Parameters
    ----------
    algorithm : {1, 2, 3, "lqr", "mpc", "nmpc"} or {"1", "2", "3"}
        1: change of inputs and pole placement (sec 2.1, eqs 12-17, 23); 2: altitude
        compensation and two saturations (sec 2.2, eqs 32, 34); 3: one saturation (sec 2.3,
        eqs 42-43); ``"lqr"``: not the paper's, LQR on the hover linearization
        (`pvtol_design.controllers.lqr.make_lqr_controller`, which takes only `params`,
        `state_weight`, `input_weight` and `name`); ``"mpc"``, ``"nmpc"``: the linear and
        nonlinear MPC within the actuator limits (`pvtol_design.controllers.mpc_block.make_mpc_controller`,
        which takes `params`, `state_weight`, `input_weight`, `name` and the `mpc` options),
        blocks to be sampled at their Ts.
    params : PVTOLParams, optional
        The controller's nominal model (its m, g, I, l), independent of the plant's.
    gains : design.Gains or sequence of 4 floats, optional
        Algorithm 1 only: (k1, k2, k3, k4) in the paper's sign u1 = +k.z (eq 23). Default:
        `design.place_gains(poles, params)`.
    poles : sequence of 4 numbers, optional
        Algorithm 1 only: closed-loop poles of the theta-x design model (default four at -1,
        sec 2.1, which gives k = (8, 8, 1, 4) at m g = 1). Do not give both `poles` and `gains`.
    a, b : float, optional
        Algorithm 2: saturation limits of sigma_a(xdot + x) and sigma_b(xdot) (eq 34;
        paper 0.1 and 1.0).
    kp, damping : float, optional
        Algorithms 2 and 3: theta stiffness and damping of eqs 34 and 43 [1/s^2, 1/s]
        (paper 1 and 10).
    c, x_weight : float, optional
        Algorithm 3: saturation limit and weight of x in sigma_c(x_weight x + xdot) (eq 43;
        paper 0.1 and 0.01).
    y_gains : (float, float), optional
        Altitude loop (y_kp, y_kd): y'' = -y_kd ydot - y_kp (y - y_d) (eqs 17, 32, 42;
        paper (1, 2), a double pole at -1).
    name : str, optional
        System name; default ``"alg<N>_controller"`` (``"lqr_controller"``).
    state_weight, input_weight : array_like, optional
        LQR and MPC only: the weights Q (6x6, or its diagonal) and R (2x2, or its diagonal) of
        `pvtol_design.controllers.lqr.lqr_design` (default identities).
    mpc : mapping, optional
        MPC only: the other keyword arguments of `mpc_block.make_mpc_controller` (``sample_time``,
        ``horizon``, ``limits``, ``drag``, ``soft_penalty``, ``solver``).

    Returns
    -------
    control.NonlinearIOSystem
        Static block, inputs ``x, xdot, y, ydot, theta, thetadot, y_d``, outputs ``f, tau``.
        Its ``params`` dict holds the nominal model and every tuning value under keys
        ``ctrl_<name>`` (`LAW_PARAMETERS`); `controller_info` tells which law it runs.

    Raises
    ------
    ValueError
        Unknown algorithm, a tuning value that is not positive and finite, an option given
        to an algorithm that does not use it, or both `gains` and `poles`.
    TypeError
        A value of the wrong type.

    Notes
    -----
    The laws and their generalization to m, I, l != 1 are documented in `algorithm1_law`,
    `algorithm2_law` and `algorithm3_law`. The output function accepts inputs of shape
    (7,) or (7, N) and returns (2,) or (2, N).

    Examples
    --------
    >>> ctrl = make_controller(1, gains=(8, 8, 1, 4))
    >>> ctrl.output(0, [], [0, 0, 1, 0, 0, 0, 1])  # hover at y = y_d: f = m g, tau = 0
    array([1., 0.])
    >>> make_controller("3", c=0.05).params["ctrl_c"]
    0.05
    """
    algorithm = parse_algorithm(algorithm)
    if not isinstance(params, PVTOLParams):
        raise TypeError(f"params must be a PVTOLParams, got {type(params).__name__}")
    options = {"a": a, "b": b, "kp": kp, "damping": damping, "c": c, "x_weight": x_weight}
    if algorithm not in ("mpc", "nmpc") and mpc is not None:
        raise ValueError(f"the mpc options apply to the MPC controllers only, not {_label(algorithm)}")
    if algorithm in ("lqr", "mpc", "nmpc"):
        unused = [key for key, value in options.items() if value != _OPTION_DEFAULTS[key]]
        if gains is not None:
            unused.append("gains")
        if not _is_default_poles(poles):
            unused.append("poles")
        if tuple(y_gains) != (1.0, 2.0):
            unused.append("y_gains")
        if unused:
            raise ValueError(f"option {unused[0]} does not apply to the {_label(algorithm)} controller")
        if algorithm in ("mpc", "nmpc"):
            from pvtol_design.controllers.mpc_block import make_mpc_controller  # lazy: a solver's import

            return make_mpc_controller(params, state_weight=state_weight, input_weight=input_weight, name=name,
                                       nonlinear=algorithm == "nmpc", **dict(mpc or {}))
        from pvtol_design.controllers.lqr import make_lqr_controller  # lazy: lqr imports this module

        return make_lqr_controller(params=params, state_weight=state_weight, input_weight=input_weight, name=name)
    if state_weight is not None or input_weight is not None:
        raise ValueError(f"state_weight and input_weight apply to the LQR controller only, not Algorithm {algorithm}")
    for key, value in options.items():
        if key not in _OPTIONS_OF[algorithm] and value != _OPTION_DEFAULTS[key]:
            raise ValueError(f"option {key} does not apply to Algorithm {algorithm}")
    if algorithm != 1 and gains is not None:
        raise ValueError(f"gains apply to Algorithm 1 only, not Algorithm {algorithm}")
    if algorithm != 1 and not _is_default_poles(poles):
        raise ValueError(f"poles apply to Algorithm 1 only, not Algorithm {algorithm}")
    values = _law_values(algorithm, params, gains, poles, options, y_gains)
    info = ControllerInfo(
        algorithm=algorithm,
        law=_LAWS[algorithm],
        param_names=LAW_PARAMETERS[algorithm],
        divides_by_cos=algorithm in (2, 3),
    )
    if name is None:
        name = f"alg{algorithm}_controller"
    elif not isinstance(name, str) or not name:
        raise TypeError(f"name must be a non-empty string, got {name!r}")
    keys = tuple(PARAM_PREFIX + key for key in info.param_names)
    kernel = Kernel(
        update=None,
        output=_OUTPUT_KERNELS[algorithm],
        param_names=keys,
        cos_singular_input="theta" if info.divides_by_cos else None,
    )
    controller = make_block(
        kernel, name=name, inputs=CONTROLLER_INPUTS, outputs=INPUTS, params=dict(zip(keys, values.values(), strict=False))
    )
    controller.pvtol_info = info
    return controller
