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

from pvtol_design._lazy import LazyModule
from pvtol_design.model import numeric
from pvtol_design.model.params import GAIN_NAMES, PVTOLParams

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
#: Unit roundoff u of IEEE double precision.
UNIT_ROUNDOFF: float = 2.0**-53
#: The constant C of the accuracy bound C u (|M| |k| + |c|) (Notes of `place_gains`).
ACCURACY_CONSTANT: float = 8.0
#: A design whose guaranteed or achieved relative accuracy is worse than this warns
#: (`IllConditionedDesignWarning`): more than half the digits of a coefficient are lost.
TRUST_RTOL: float = 1e-8
#: A design whose achieved polynomial is farther than this (relative) from the desired one
#: is refused: the gains do not place the poles asked for.
FAIL_RTOL: float = 1e-3


class IllConditionedDesignWarning(UserWarning):
    """The gains place the poles only to a few digits: too ill-conditioned to trust fully."""


@dataclass(frozen=True)
class Gains:
    """The Algorithm 1 state-feedback gains in the paper's sign (eq 23).

    u1 = k1 theta + k2 thetadot + k3 x + k4 xdot, i.e. u1 = +k . z for
    z = (theta, thetadot, x, xdot); python-control's convention u = -K z has K = -k.

    Parameters
    ----------
    k1, k2, k3, k4 : float
        Gains on theta [N/rad], thetadot [N s/rad], x [N/m] and xdot [N s/m].

    Examples
    --------
    >>> from pvtol_design import Gains
    >>> gains = Gains(k1=8, k2=8, k3=1, k4=4)      # the paper's gains after eq 23
    >>> gains.as_tuple()
    (8.0, 8.0, 1.0, 4.0)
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
        return dict(zip(GAIN_NAMES, self.as_tuple(), strict=False))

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
                "stable (allow_unstable=True accepts them)"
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
    m_mat, c_vec = _coefficient_map(params)
    desired = _desired(poles)[1:]
    with np.errstate(all="ignore"):
        return Gains(*np.linalg.solve(m_mat, desired - c_vec))


def _gains_by_python_control(poles: np.ndarray, params: PVTOLParams) -> Gains:
    """python-control pole placement on the theta-x state-space model (eqs 21-22)."""
    import control  # deferred: only this route needs python-control

    a_mat, b_mat = numeric.theta_x_matrices(params)
    try:
        with np.errstate(all="ignore"):
            k_mat = control.acker(a_mat, b_mat, poles)  # not control.place: see Notes of place_gains
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise ValueError(f"python-control's acker failed for these parameters: {exc}") from None
    # acker returns shape (4,) in python-control 0.10.2 and (1, 4) later.
    k_row = np.atleast_2d(np.asarray(k_mat, dtype=float)).reshape(-1)
    return Gains(*(-k_row))  # u = -K z (python-control) is u1 = +k z (eq 23) with k = -K


def _coefficient_map(params: PVTOLParams) -> tuple[np.ndarray, np.ndarray]:
    """M, c of eq 25 for `params`; ValueError when they overflow or underflow to 0."""
    with np.errstate(all="ignore"):
        m_mat, c_vec = numeric.char_poly_map(params)
        a_mat, b_mat = numeric.theta_x_matrices(params)
    nonzero = (m_mat[0, 1], m_mat[0, 3], m_mat[2, 3])  # l/I, 1/m and g l/I: the map's pivots
    if not (np.all(np.isfinite(m_mat)) and np.all(np.isfinite(c_vec)) and np.all(np.isfinite(a_mat))
            and np.all(np.isfinite(b_mat)) and all(v != 0 for v in nonzero)):
        raise ValueError(
            f"the parameters are out of range for the design model in double precision "
            f"(mass {params.mass:g}, gravity {params.gravity:g}, inertia {params.inertia:g}, "
            f"arm_length {params.arm_length:g}: l/I = {nonzero[0]:g}, 1/m = {-nonzero[1]:g}, "
            f"m g l/I = {a_mat[1, 0]:g} overflow or underflow)"
        )
    return m_mat, c_vec


def _desired(poles: np.ndarray) -> np.ndarray:
    """prod(s - p) highest power first; ValueError when it overflows."""
    with np.errstate(all="ignore"):
        desired = np.real(np.poly(poles))
    if not np.all(np.isfinite(desired)):
        largest = float(np.max(np.abs(poles)))
        raise ValueError(
            f"the desired polynomial prod(s - p) overflows double precision (|p| up to "
            f"{largest:g}: its constant term is the product of the four poles, at most ~1.8e308)"
        )
    return desired


def _fraction_matrix(matrix: np.ndarray) -> list[list[Fraction]]:
    return [[Fraction(float(v)) for v in row] for row in np.atleast_2d(matrix)]


def achieved_polynomial(gains: Gains, params: PVTOLParams = PVTOLParams()) -> tuple[float, ...]:
    """det(sI - (A + B k)) of the theta-x model with `gains`, highest power first.

    Computed exactly: the entries of A and B (`numeric.theta_x_matrices`) and the gains are
    converted to fractions, A + B k is formed and its characteristic polynomial expanded by
    the Faddeev-LeVerrier recursion in rational arithmetic, and only the coefficients are
    rounded. So unlike ``np.poly(A + B k)``, which goes through the eigenvalues and loses
    digits when they are ill-conditioned (repeated poles, gains of 1e7), the only errors are
    the roundings of A, B and of the result: at most ``4 u (|M| |k| + |c|)`` per
    coefficient (see Notes of `place_gains`).
    """
    with np.errstate(all="ignore"):
        a_mat, b_mat = numeric.theta_x_matrices(params)
    k = gains.as_array()
    if not (np.all(np.isfinite(a_mat)) and np.all(np.isfinite(b_mat)) and np.all(np.isfinite(k))):
        return tuple([1.0] + [math.nan] * N_POLES)
    a_fr, b_fr = _fraction_matrix(a_mat), _fraction_matrix(b_mat)
    k_fr = [Fraction(float(v)) for v in k]
    n = len(a_fr)
    a_cl = [[a_fr[i][j] + b_fr[i][0] * k_fr[j] for j in range(n)] for i in range(n)]
    # every entry is an integer over a power of two: scale to integers, A = S / d
    d = max(entry.denominator for row in a_cl for entry in row)
    scaled = [[entry.numerator * (d // entry.denominator) for entry in row] for row in a_cl]
    # Faddeev-LeVerrier on S: M_1 = I, c_1 = -tr(S); M_k = S M_{k-1} + c_{k-1} I,
    # c_k = -tr(S M_k) / k (exact integer divisions for an integer matrix)
    coeffs = [1]
    m_k = [[int(i == j) for j in range(n)] for i in range(n)]
    for step in range(1, n + 1):
        sm = [[sum(scaled[i][r] * m_k[r][j] for r in range(n)) for j in range(n)] for i in range(n)]
        c = -sum(sm[i][i] for i in range(n)) // step
        coeffs.append(c)
        m_k = [[sm[i][j] + (c if i == j else 0) for j in range(n)] for i in range(n)]

    def rounded(value: int, power: int) -> float:  # value / d^power, correctly rounded
        try:
            return float(Fraction(value, d**power))
        except OverflowError:
            return math.copysign(math.inf, value)

    return tuple(rounded(c, power) for power, c in enumerate(coeffs))


@dataclass(frozen=True)
class Accuracy:
    """How closely a design's characteristic polynomial matches the desired one.

    Per coefficient of s^3, s^2, s, 1 (eq 25): the achieved error ``error`` =
    |achieved - desired| (`achieved_polynomial`, exact), the guaranteed bound ``bound`` =
    C u (|M| |k| + |c|) (Notes of `place_gains`) and the natural size ``scale`` of the
    coefficient, that of prod(s + |p|) (>= |desired|, the size its rounding is relative to).

    Attributes
    ----------
    error, bound, scale : tuple of float
    relative_error : float
        max(error / scale).
    relative_bound : float
        max(bound / scale): the accuracy the design guarantees, whatever route computed k.
    worst : int
        Power of s of the coefficient with the largest relative bound.
    """

    error: tuple[float, ...]
    bound: tuple[float, ...]
    scale: tuple[float, ...]
    relative_error: float
    relative_bound: float
    worst: int

    def to_dict(self) -> dict[str, float | None]:
        def finite(v):
            return float(v) if math.isfinite(v) else None

        return {"relative_error": finite(self.relative_error), "relative_bound": finite(self.relative_bound)}


def placement_accuracy(
    poles: Iterable[object], gains: Gains, params: PVTOLParams = PVTOLParams(), *,
    achieved: Iterable[float] | None = None,
) -> Accuracy:
    """The `Accuracy` of `gains` as a placement of `poles` (validated as `validate_poles`).

    `achieved` is `achieved_polynomial(gains, params)` when already computed.
    """
    if isinstance(poles, np.ndarray) and poles.dtype == complex:
        checked = poles
    else:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # unstable poles: the caller decides
            checked = validate_poles(poles, allow_unstable=True)
    desired = _desired(checked)[1:]
    achieved = np.array(tuple(achieved_polynomial(gains, params) if achieved is None else achieved)[1:])
    with np.errstate(all="ignore"):
        m_mat, c_vec = numeric.char_poly_map(params)
        size = np.abs(m_mat) @ np.abs(gains.as_array()) + np.abs(c_vec)
        scale = np.real(np.poly(-np.abs(checked)))[1:]  # prod(s + |p|)
        scale = np.maximum(scale, UNIT_ROUNDOFF * max(1.0, float(np.max(scale))))
        bound = ACCURACY_CONSTANT * UNIT_ROUNDOFF * (size + np.abs(desired))
        error = np.abs(achieved - desired)
        rel_error = error / scale
        rel_bound = bound / scale
    rel_error = np.where(np.isfinite(rel_error), rel_error, math.inf)
    rel_bound = np.where(np.isfinite(rel_bound), rel_bound, math.inf)
    return Accuracy(
        error=tuple(map(float, error)), bound=tuple(map(float, bound)), scale=tuple(map(float, scale)),
        relative_error=float(np.max(rel_error)), relative_bound=float(np.max(rel_bound)),
        worst=int(N_POLES - 1 - int(np.argmax(rel_bound))),
    )


def _size(value: float) -> str:
    return f"{value:.3g}" if math.isfinite(value) else "beyond 1.8e308"


def _power(power: int) -> str:
    return {0: "the constant term", 1: "s"}.get(power, f"s^{power}")


def _check_placement(poles: np.ndarray, gains: Gains, params: PVTOLParams) -> Accuracy:
    """Refuse gains that do not place `poles`; warn when they place them only to few digits."""
    k = gains.as_array()
    if not np.all(np.isfinite(k)):
        raise ValueError(
            f"the gains overflow double precision ({', '.join(f'{n} = {v:g}' for n, v in gains.as_dict().items())}): "
            "the poles are too large or the parameters too extreme for this design"
        )
    achieved = achieved_polynomial(gains, params)
    accuracy = placement_accuracy(poles, gains, params, achieved=achieved)
    worst_error = int(N_POLES - 1 - int(np.argmax(np.array(accuracy.error) / np.array(accuracy.scale))))
    desired = _desired(poles)
    stable_asked = all(p.real < 0 for p in poles)
    with np.errstate(all="ignore"):
        roots = np.roots(achieved) if np.all(np.isfinite(achieved)) else np.array([math.nan])
    unstable = stable_asked and not np.all(roots.real < 0)
    if accuracy.relative_error > FAIL_RTOL or unstable:
        i = N_POLES - worst_error
        raise ValueError(
            "the gains do not place these poles in double precision: the achieved characteristic "
            f"polynomial has {achieved[i]:.6g} for the coefficient of {_power(worst_error)} where "
            f"prod(s - p) has {desired[i]:.6g}"
            + (" and the loop is unstable" if unstable else "")
            + f" (terms of size {_size(accuracy.bound[N_POLES - 1 - accuracy.worst] / (ACCURACY_CONSTANT * UNIT_ROUNDOFF))} "
            "cancel in eq 25: the poles or the parameters are too extreme for this design)"
        )
    level = max(accuracy.relative_error, accuracy.relative_bound)
    if level > TRUST_RTOL:
        i = N_POLES - 1 - accuracy.worst
        warnings.warn(
            f"ill-conditioned design: eq 25 cancels terms of size "
            f"{_size(accuracy.bound[i] / (ACCURACY_CONSTANT * UNIT_ROUNDOFF))} down to the coefficient "
            f"{desired[i + 1]:.6g} of {_power(accuracy.worst)}, so the placement is guaranteed only to about "
            f"{accuracy.relative_bound:.1g} relative (achieved on the model: {accuracy.relative_error:.1g}); "
            f"the gains (up to {float(np.max(np.abs(k))):.3g}) are that sensitive to the model",
            IllConditionedDesignWarning,
            stacklevel=3,
        )
    return accuracy


def _place(poles: np.ndarray, params: PVTOLParams, method: str) -> tuple[Gains, Accuracy]:
    _coefficient_map(params)  # parameters the design model can represent
    _desired(poles)
    gains = _gains_by_coefficients(poles, params) if method == "sympy" else _gains_by_python_control(poles, params)
    return gains, _check_placement(poles, gains, params)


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
        See `validate_poles`; also for params that are not a `PVTOLParams`, an unknown
        method, and gains that do not place the poles in double precision (see Notes).

    Warns
    -----
    IllConditionedDesignWarning
        When the placement is accurate to less than `TRUST_RTOL` relative (see Notes).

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

    Accuracy, as a function of conditioning. Write eq 25 as coeffs = M k + c and d for the
    coefficients of prod(s - p). The ``"sympy"`` route solves M k = d - c by LU with partial
    pivoting, which is backward stable, so whatever the condition number of M the computed
    k places the polynomial to within

        |achieved_i - d_i| <= C u ((|M| |k|)_i + |c_i| + |d_i|),   C = 8, u = 2^-53,

    coefficient by coefficient, where achieved is det(sI - (A + B k)) of the model with the
    computed k (`achieved_polynomial`, evaluated exactly; its own roundings are inside the
    bound). Relative to the size of the coefficient, s_i (that of prod(s + |p|), >= |d_i|),
    the guaranteed accuracy is C u kappa_i with kappa_i = ((|M| |k|)_i + |c_i| + |d_i|) / s_i,
    the cancellation ratio of eq 25: about 1 for the paper's design, 3e4 for poles near -5
    with I/l = 23 and m = g = 0.22 (gains ~1e7, accuracy ~1e-11), and beyond 1 / u when
    terms of size m g l / I ~ 1e308 must cancel down to a coefficient of 6 (--mass 1e308,
    --inertia 1e-300). Every design checks this: `placement_accuracy` gives the bound and the
    achieved error; when either exceeds `TRUST_RTOL` (1e-8) relative, `place_gains` warns
    (`IllConditionedDesignWarning`); when the achieved polynomial is off by more than
    `FAIL_RTOL` (1e-3) relative, or the loop is unstable although every requested pole is
    stable, or the gains or prod(s - p) overflow, it raises ValueError. The closed-loop poles
    follow from the coefficients with the usual root sensitivity (a 4-fold root moves by
    ~(relative error)^(1/4)). The ``"control"`` route (Ackermann) is not backward stable in
    general; its gains are checked against the same bound and warnings.

    Examples
    --------
    >>> place_gains([-1, -1, -1, -1]).as_tuple()
    (8.0, 8.0, 1.0, 4.0)
    """
    params = _check_params(params)
    method = _check_method(method)
    checked = validate_poles(poles, allow_unstable=allow_unstable)
    return _place(checked, params, method)[0]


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
    values = dict(zip(symbols, (_exact_number(v) for v in params.as_dict().values()), strict=False))
    gains = matrix.subs(values).LUsolve(sp.Matrix(desired) - offset.subs(values))
    return {name: sp.simplify(k) for name, k in zip(GAIN_NAMES, gains, strict=False)}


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
    accuracy : Accuracy
        The achieved error and guaranteed bound of the placement (Notes of `place_gains`).

    Examples
    --------
    >>> from pvtol_design import design
    >>> result = design([-1, -1, -1, -1])
    >>> result.gains.as_tuple()
    (8.0, 8.0, 1.0, 4.0)
    >>> result.desired_char_poly                 # (s + 1)^4 = s^4 + 4 s^3 + 6 s^2 + 4 s + 1
    (1.0, 4.0, 6.0, 4.0, 1.0)
    """

    poles: tuple[complex, ...]
    gains: Gains
    params: PVTOLParams
    method: str
    desired_char_poly: tuple[float, ...]
    achieved_char_poly: tuple[float, ...]
    closed_loop_poles: tuple[complex, ...]
    accuracy: Accuracy | None = None

    @property
    def has_repeated_poles(self) -> bool:
        """True if two requested poles (nearly) coincide."""
        return _has_repeated(np.array(self.poles))

    def to_dict(self) -> dict[str, object]:
        """A JSON-ready dict: complex numbers as [re, im], polynomials highest power first.

        Keys: poles, params, method, gains, desired_char_poly, achieved_char_poly,
        char_poly (the achieved one), closed_loop_poles, accuracy (relative_error,
        relative_bound).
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
            "accuracy": self.accuracy.to_dict() if self.accuracy is not None else None,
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
        The gains with the desired and achieved characteristic polynomials (the achieved
        one exact, `achieved_polynomial`), the achieved closed-loop poles of the linear
        theta-x model and the accuracy of the placement; the checks and warnings of
        `place_gains` apply.

    Examples
    --------
    >>> d = design([-1, -1, -1, -1])
    >>> d.gains.as_tuple(), [round(c, 9) for c in d.achieved_char_poly]
    ((8.0, 8.0, 1.0, 4.0), [1.0, 4.0, 6.0, 4.0, 1.0])
    """
    params = _check_params(params)
    method = _check_method(method)
    checked = validate_poles(poles, allow_unstable=allow_unstable)
    gains, accuracy = _place(checked, params, method)
    a_mat, b_mat = numeric.theta_x_matrices(params)
    achieved = achieved_polynomial(gains, params)
    with np.errstate(all="ignore"):
        a_cl = a_mat + b_mat @ gains.as_array()[np.newaxis, :]
    eigs = np.linalg.eigvals(a_cl) if np.all(np.isfinite(a_cl)) else np.roots(achieved)
    return Design(
        poles=tuple(complex(p) for p in checked),
        gains=gains,
        params=params,
        method=method,
        desired_char_poly=tuple(float(c) for c in _desired(checked)),
        achieved_char_poly=achieved,
        closed_loop_poles=tuple(complex(p) for p in sorted(eigs, key=lambda z: (z.real, z.imag))),
        accuracy=accuracy,
    )
