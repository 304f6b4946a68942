"""Pole placement for Algorithm 1: the gains k1..k4 of u1 = k1 theta + k2 thetadot + k3 x + k4 xdot.

Given four closed-loop poles of the linear theta-x design model (eqs 21-22) and the plant
parameters, the gains follow from matching the coefficients of det A_CL (eqs 24-25) with the
desired characteristic polynomial prod(s - p_i). Two independent routes compute them:

* ``method="sympy"`` solves the linear equations coeffs(det A_CL) = M k + c = desired, with
  M and c generated from the symbolic det A_CL (`pvtol_design.model.numeric.char_poly_map`);
* ``method="control"`` applies python-control's `acker` to the state-space matrices of the
  theta-x model (`pvtol_design.model.numeric.theta_x_matrices`); `place_gains` explains why not
  `place`.

`place_gains_exact` solves the same equations in exact sympy arithmetic, so that the paper's
gains for four poles at -1 come out as the integers 8, 8, 1, 4 (section 2.1).

This module does not import python-control at import time (only the ``"control"`` route
does), so a design query from the command line stays quick.
"""

from __future__ import annotations


import math
import warnings
from dataclasses import dataclass
from fractions import Fraction
from functools import lru_cache
from typing import Iterable

import numpy as np

from pvtol_design.model import numeric

from pvtol_design.model.params import GAIN_NAMES, PVTOLParams
from pvtol_design._lazy import LazyModule

sp = LazyModule("sympy")  # imported on first use: keeps sympy off the quick paths
symbolic = LazyModule("pvtol_design.model.symbolic")  # sympy only when symbols are asked for

#: Pole-placement routes accepted by `place_gains` and `design`.
METHODS: tuple[str, ...] = ("sympy", "control")
#: Number of closed-loop poles of the theta-x design model (eqs 21-22).
N_POLES: int = 4
#: Relative tolerance for "this complex number is real" and "these two poles are conjugates".
CONJUGATE_RTOL: float = 1e-9
#: Poles closer than this (relative) count as repeated (their eigenvalues are ill-conditioned).
REPEATED_RTOL: float = 1e-3


@dataclass(frozen=True)
class Gains:
    """The Algorithm 1 state-feedback gains in the paper's sign (eq 23).

    u1 = k1 theta + k2 thetadot + k3 x + k4 xdot, i.e. u1 = +k . z for
    z = (theta, thetadot, x, xdot); python-control's convention u = -K z has K = -k.

    Parameters
    ----------
    k1, k2, k3, k4 : float
        Gains on theta [N/rad], thetadot [N s/rad], x [N/m] and xdot [N s/m].
    """

    k1: float
    k2: float
    k3: float
    k4: float

    def __post_init__(self) -> None:
        for name in GAIN_NAMES:
            object.__setattr__(self, name, float(getattr(self, name)))

    def as_tuple(self) -> tuple[float, float, float, float]:
        """(k1, k2, k3, k4)."""
        return (self.k1, self.k2, self.k3, self.k4)

    def as_dict(self) -> dict[str, float]:
        """The four gains by name, {"k1": ..., "k4": ...}."""
        return dict(zip(GAIN_NAMES, self.as_tuple()))

    def as_array(self) -> np.ndarray:
        """k = (k1, k2, k3, k4) as a float array of shape (4,), paper sign (u1 = +k . z)."""
        return np.array(self.as_tuple(), dtype=float)


def _as_complex(index: int, value: object) -> complex:
    """One pole as a complex number; `TypeError` naming it if it is not a number."""
    if isinstance(value, (str, bytes, bool, np.bool_)):
        raise TypeError(f"pole {index} is not a number: {value!r}")
    try:
        return complex(value)
    except (TypeError, ValueError):
        raise TypeError(f"pole {index} is not a number: {value!r}") from None


def _format_pole(pole: complex) -> str:
    if pole.imag == 0:
        return f"{pole.real:g}"
    return f"{pole.real:g}{pole.imag:+g}j"


def _pole_list(poles: Iterable[object]) -> list[object]:
    """The poles as a list; `TypeError` for a string or a non-iterable."""
    if isinstance(poles, (str, bytes)):
        raise TypeError(
            f"poles must be a sequence of numbers, got the string {poles!r} (use parse_poles)"
        )
    try:
        return list(poles)
    except TypeError:
        raise TypeError(f"poles must be a sequence of numbers, got {poles!r}") from None


def validate_poles(poles: Iterable[object], *, allow_unstable: bool = False) -> np.ndarray:
    """Check a set of four closed-loop poles and return them as a complex array.

    Parameters
    ----------
    poles : iterable of numbers
        Four real or complex poles (ints, floats, complex, Fractions, numpy or sympy numbers).
    allow_unstable : bool, optional
        Accept poles with non-negative real part, with a `UserWarning` instead of an error.

    Returns
    -------
    numpy.ndarray
        Complex array of shape (4,), in the given order. A pole whose imaginary part is within
        `CONJUGATE_RTOL` (relative) of zero is made real, and the partner of each complex pole
        is made its exact conjugate, so that the desired polynomial has real coefficients.

    Raises
    ------
    TypeError
        If `poles` is not an iterable of numbers (a string is rejected: see `parse_poles`).
    ValueError
        If there are not exactly four poles, a pole is NaN or infinite, a complex pole has no
        conjugate partner (pairs must match in multiplicity), or a pole has a non-negative real
        part and `allow_unstable` is false.

    Examples
    --------
    >>> validate_poles([-1, -2, -1 + 2j, -1 - 2j]).tolist()
    [(-1+0j), (-2+0j), (-1+2j), (-1-2j)]
    """
    values = [_as_complex(i, p) for i, p in enumerate(_pole_list(poles), start=1)]
    if len(values) != N_POLES:
        raise ValueError(f"expected {N_POLES} poles, got {len(values)}")
    for i, p in enumerate(values, start=1):
        if not (math.isfinite(p.real) and math.isfinite(p.imag)):
            raise ValueError(f"pole {i} is not finite: {_format_pole(p)}")

    out = np.array(values, dtype=complex)
    scale = np.maximum(1.0, np.abs(out))
    tol = CONJUGATE_RTOL * scale
    out[np.abs(out.imag) <= tol] = out.real[np.abs(out.imag) <= tol]
    upper = [i for i in range(N_POLES) if out[i].imag > 0]
    lower = [i for i in range(N_POLES) if out[i].imag < 0]
    for i in upper:
        match = next((j for j in lower if abs(out[j] - np.conj(out[i])) <= tol[i]), None)
        if match is None:
            raise ValueError(
                f"complex pole {_format_pole(out[i])} has no conjugate "
                f"{_format_pole(np.conj(out[i]))} (complex poles must come in conjugate pairs)"
            )
        lower.remove(match)
        out[match] = np.conj(out[i])
    if lower:
        p = out[lower[0]]
        raise ValueError(
            f"complex pole {_format_pole(p)} has no conjugate {_format_pole(np.conj(p))} "
            "(complex poles must come in conjugate pairs)"
        )

    unstable = [p for p in out if p.real >= 0]
    if unstable:
        listed = ", ".join(_format_pole(p) for p in unstable)
        if not allow_unstable:
            raise ValueError(
                f"poles with non-negative real part: {listed}; the closed loop would not be "
                "stable (allow it with allow_unstable=True, or --allow-unstable)"
            )
        warnings.warn(
            f"poles with non-negative real part: {listed}; the closed loop is not stable",
            UserWarning,
            stacklevel=2,
        )
    return out


def parse_poles(text: str) -> list[complex]:
    """Parse a comma-separated list of poles such as ``"-1,-1,-1,-1"`` or ``"-1+2j,-1-2j,-2,-3"``.

    Whitespace is ignored; the imaginary unit is written ``j`` (or ``i``). Only the syntax is
    checked here: pass the result to `validate_poles` (or `place_gains`) for the pole rules.

    Raises
    ------
    TypeError
        If `text` is not a string.
    ValueError
        Naming the first token that is not a number.

    Examples
    --------
    >>> parse_poles("-1+2j, -1-2j, -2, -3")
    [(-1+2j), (-1-2j), (-2+0j), (-3+0j)]
    """
    if not isinstance(text, str):
        raise TypeError(f"poles text must be a string, got {text!r}")
    if not text.strip():
        raise ValueError("no poles given (expected e.g. -1,-1,-1,-1)")
    poles = []
    for token in text.split(","):
        compact = "".join(token.split())
        if compact.endswith("i") and not compact.lower().endswith("inf"):
            compact = compact[:-1] + "j"
        try:
            poles.append(complex(compact))
        except ValueError:
            if not compact:
                raise ValueError(f"empty pole in {text.strip()!r}") from None
            raise ValueError(f"pole {token.strip()!r} is not a number") from None
    return poles


def _check_params(params: object) -> PVTOLParams:
    if not isinstance(params, PVTOLParams):
        raise TypeError(f"params must be a PVTOLParams, got {params!r}")
    return params


def _check_method(method: object) -> str:
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}, expected one of {', '.join(METHODS)}")
    return method


def _has_repeated(poles: np.ndarray) -> bool:
    """True if two poles are closer than `REPEATED_RTOL` relative to their magnitude."""
    for i in range(len(poles)):
        for j in range(i + 1, len(poles)):
            scale = max(1.0, abs(poles[i]), abs(poles[j]))
            if abs(poles[i] - poles[j]) < REPEATED_RTOL * scale:
                return True
    return False


def _gains_by_coefficients(poles: np.ndarray, params: PVTOLParams) -> Gains:
    """Solve coeffs(det A_CL) = M k + c = coeffs(prod(s - p)) for k (eq 25)."""
    m_mat, c_vec = numeric.char_poly_map(params)
    desired = np.real(np.poly(poles))[1:]
    return Gains(*np.linalg.solve(m_mat, desired - c_vec))


def _gains_by_python_control(poles: np.ndarray, params: PVTOLParams) -> Gains:
    """python-control pole placement on the theta-x state-space model (eqs 21-22)."""
    import control  # deferred: only this route needs python-control

    a_mat, b_mat = numeric.theta_x_matrices(params)
    k_mat = control.acker(a_mat, b_mat, poles)  # not control.place: see Notes of place_gains
    # acker returns shape (4,) in python-control 0.10.2 and (1, 4) later.
    k_row = np.atleast_2d(np.asarray(k_mat, dtype=float)).reshape(-1)
    return Gains(*(-k_row))  # u = -K z (python-control) is u1 = +k z (eq 23) with k = -K


def place_gains(
    poles: Iterable[object],
    params: PVTOLParams = PVTOLParams(),
    *,
    method: str = "sympy",
    allow_unstable: bool = False,
) -> Gains:
    """Gains k1..k4 that place the poles of the Algorithm 1 theta-x loop (eqs 21-25).

    Parameters
    ----------
    poles : iterable of numbers
        Four desired closed-loop poles; real, repeated or complex-conjugate pairs.
    params : PVTOLParams, optional
        Plant parameters (default: the paper's m g = 1, I = l = 1).
    method : {"sympy", "control"}, optional
        ``"sympy"``: solve the coefficient equations of the symbolic det A_CL.
        ``"control"``: python-control's Ackermann formula on the state-space theta-x model.
    allow_unstable : bool, optional
        Accept poles with non-negative real part (with a `UserWarning`).

    Returns
    -------
    Gains
        In the paper's sign, u1 = k1 theta + k2 thetadot + k3 x + k4 xdot (eq 23).

    Raises
    ------
    TypeError, ValueError
        See `validate_poles`; also for params that are not a `PVTOLParams` and an unknown
        method.

    Notes
    -----
    The design model is theta'' = (l/I)(m g theta - u1), x'' = u1/m (eqs 21-22 at
    m = I = l = 1), and det A_CL (eqs 24-25) is
    s^4 + (l k2/I - k4/m) s^3 + (l k1/I - l m g/I - k3/m) s^2 + (l g/I) k4 s + (l g/I) k3,
    whose coefficients are affine in k with an invertible matrix for every positive m, g, I, l:
    any four poles can be placed, and the gains are unique (one input).

    The ``"control"`` route uses `control.acker` (Ackermann's formula) for every pole set.
    `control.place` will not place a pole more than rank(B) = 1 times, so it refuses the
    paper's -1, -1, -1, -1; and for this single-input model its eigenvector-based solution
    (scipy's ``place_poles``) was accurate only to ~1e-9 relative on random pole sets with
    parameters in [0.2, 5], and to ~5e-7 with two poles 1e-3 apart: its error grows like
    machine epsilon / pole separation. Ackermann's formula inverts the controllability matrix, whose
    conditioning degrades with the system order and with widely spread poles or extreme
    parameters; for this fourth-order model with moderate parameters it agrees with the
    ``"sympy"`` route to ~1e-15 relative. The single-input gain is unique, so both routes
    compute the same k.

    Examples
    --------
    >>> place_gains([-1, -1, -1, -1]).as_tuple()
    (8.0, 8.0, 1.0, 4.0)
    """
    params = _check_params(params)
    method = _check_method(method)
    checked = validate_poles(poles, allow_unstable=allow_unstable)
    if method == "sympy":
        return _gains_by_coefficients(checked, params)
    return _gains_by_python_control(checked, params)


def _exact_number(value: object) -> sp.Expr:
    """A number as an exact sympy number; floats are read as their shortest decimal repr."""
    if isinstance(value, sp.Basic):
        return value
    if isinstance(value, (int, np.integer)):
        return sp.Integer(int(value))
    if isinstance(value, Fraction):
        return sp.Rational(value.numerator, value.denominator)
    if isinstance(value, (float, np.floating)):
        return sp.Rational(repr(float(value)))
    z = complex(value)
    return sp.Rational(repr(z.real)) + sp.I * sp.Rational(repr(z.imag))


@lru_cache(maxsize=None)
def _exact_coefficient_map() -> tuple[sp.Matrix, sp.Matrix, tuple[sp.Symbol, ...]]:
    """Symbolic M, c with coeffs(det A_CL) = M k + c (s^3 .. s^0) and the parameter symbols."""
    model = symbolic.derive_model()
    coeffs = symbolic.closed_loop_polynomial(model).all_coeffs()[1:]
    matrix, rhs = sp.linear_eq_to_matrix(coeffs, symbolic.gain_symbols())
    return matrix, -rhs, model.params


def place_gains_exact(
    poles: Iterable[object], params: PVTOLParams = PVTOLParams(), *, allow_unstable: bool = False
) -> dict[str, sp.Expr]:
    """Gains k1..k4 in exact sympy arithmetic, by coefficient matching on det A_CL (eq 25).

    Parameters
    ----------
    poles : iterable of numbers
        Four poles; ints, Fractions and sympy numbers (e.g. ``-1 + 2*sympy.I``) are exact,
        floats are read as their shortest decimal representation (0.1 as 1/10).
    params : PVTOLParams, optional
        Plant parameters, read the same way as float poles.
    allow_unstable : bool, optional
        As for `place_gains`.

    Returns
    -------
    dict of str to sympy.Expr
        {"k1": ..., "k4": ...} in the paper's sign (eq 23).

    Raises
    ------
    TypeError, ValueError
        As `validate_poles`; `ValueError` also if the complex poles are conjugate only within
        the numeric tolerance, not exactly.

    Examples
    --------
    >>> place_gains_exact([-1, -1, -1, -1])
    {'k1': 8, 'k2': 8, 'k3': 1, 'k4': 4}
    """
    params = _check_params(params)
    items = _pole_list(poles)
    validate_poles(items, allow_unstable=allow_unstable)  # the rules and messages of place_gains
    exact_poles = [_exact_number(p) for p in items]
    s = sp.Symbol("s")
    desired = sp.Poly(sp.expand(sp.prod([s - p for p in exact_poles])), s).all_coeffs()[1:]
    desired = [sp.nsimplify(sp.expand(c)) for c in desired]
    if any(sp.im(c) != 0 for c in desired):
        raise ValueError("complex poles must come in exact conjugate pairs for exact gains")
    matrix, offset, symbols = _exact_coefficient_map()
    values = dict(zip(symbols, (_exact_number(v) for v in params.as_dict().values())))
    gains = matrix.subs(values).LUsolve(sp.Matrix(desired) - offset.subs(values))
    return {name: sp.simplify(k) for name, k in zip(GAIN_NAMES, gains)}


@dataclass(frozen=True)
class Design:
    """A placed Algorithm 1 loop: the gains and the checks of the linear theta-x loop.

    Attributes
    ----------
    poles : tuple of complex
        The requested poles, as validated by `validate_poles`.
    gains : Gains
        k1..k4 in the paper's sign (eq 23).
    params : PVTOLParams
        Plant parameters of the design model.
    method : str
        The route that computed the gains ("sympy" or "control").
    desired_char_poly : tuple of float
        Coefficients of prod(s - p_i), highest power first (np.poly of the poles).
    achieved_char_poly : tuple of float
        Coefficients of det(sI - (A + B k)) of the theta-x model (eqs 21-22) with the gains,
        highest power first (np.poly of the closed-loop matrix).
    closed_loop_poles : tuple of complex
        Eigenvalues of A + B k, sorted by real then imaginary part. A repeated root is
        ill-conditioned (a 4-fold root scatters by ~eps^(1/4), about 2e-4): compare the
        polynomials, not these, to check a design.
    """

    poles: tuple[complex, ...]
    gains: Gains
    params: PVTOLParams
    method: str
    desired_char_poly: tuple[float, ...]
    achieved_char_poly: tuple[float, ...]
    closed_loop_poles: tuple[complex, ...]

    @property
    def has_repeated_poles(self) -> bool:
        """True if two requested poles (nearly) coincide."""
        return _has_repeated(np.array(self.poles))

    def to_dict(self) -> dict[str, object]:
        """A JSON-ready dict: complex numbers as [re, im], polynomials highest power first.

        Keys: poles, params, method, gains, desired_char_poly, achieved_char_poly,
        char_poly (the achieved one), closed_loop_poles.
        """

        def pairs(values):
            return [[float(z.real), float(z.imag)] for z in values]

        return {
            "poles": pairs(self.poles),
            "params": self.params.as_dict(),
            "method": self.method,
            "gains": self.gains.as_dict(),
            "desired_char_poly": [float(c) for c in self.desired_char_poly],
            "achieved_char_poly": [float(c) for c in self.achieved_char_poly],
            "char_poly": [float(c) for c in self.achieved_char_poly],
            "closed_loop_poles": pairs(self.closed_loop_poles),
        }


def design(
    poles: Iterable[object],
    params: PVTOLParams = PVTOLParams(),
    *,
    method: str = "sympy",
    allow_unstable: bool = False,
) -> Design:
    """Place the poles of the Algorithm 1 theta-x loop and check the result (eqs 21-25).

    Parameters and errors are those of `place_gains`.

    Returns
    -------
    Design
        The gains with the desired and achieved characteristic polynomials and the
        achieved closed-loop poles of the linear theta-x model.

    Examples
    --------
    >>> d = design([-1, -1, -1, -1])
    >>> d.gains.as_tuple(), [round(c, 9) for c in d.achieved_char_poly]
    ((8.0, 8.0, 1.0, 4.0), [1.0, 4.0, 6.0, 4.0, 1.0])
    """
    params = _check_params(params)
    method = _check_method(method)
    checked = validate_poles(poles, allow_unstable=allow_unstable)
    if method == "sympy":
        gains = _gains_by_coefficients(checked, params)
    else:
        gains = _gains_by_python_control(checked, params)
    a_mat, b_mat = numeric.theta_x_matrices(params)
    a_cl = a_mat + b_mat @ gains.as_array()[np.newaxis, :]
    eigs = np.linalg.eigvals(a_cl)
    return Design(
        poles=tuple(complex(p) for p in checked),
        gains=gains,
        params=params,
        method=method,
        desired_char_poly=tuple(float(c) for c in np.real(np.poly(checked))),
        achieved_char_poly=tuple(float(c) for c in np.real(np.poly(a_cl))),
        closed_loop_poles=tuple(complex(p) for p in sorted(eigs, key=lambda z: (z.real, z.imag))),
    )
