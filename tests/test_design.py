"""Pole placement for Algorithm 1 (eqs 21-25): gains, the two routes, validation.

Expected gains are derived independently of the code under test: by hand from eq 25 (and
its general-parameter form), typed from the paper (sec 2.1), or from python-control.
"""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
import warnings
from fractions import Fraction

import numpy as np
import pytest
import sympy as sp
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from pvtol_design.controllers.design import (
    METHODS,
    Design,
    Gains,
    IllConditionedDesignWarning,
    achieved_polynomial,
    design,
    parse_poles,
    place_gains,
    place_gains_exact,
    placement_accuracy,
    validate_poles,
)
from pvtol_design.model import numeric
from pvtol_design.model.params import PVTOLParams

POLE_SETS = {
    "four-at-minus-1": [-1, -1, -1, -1],
    "distinct-real": [-0.5, -1.5, -2, -4],
    "two-double": [-2, -2, -0.7, -0.7],
    "complex-pair": [-1 + 2j, -1 - 2j, -2, -3],
    "two-complex-pairs": [-0.4 + 0.9j, -3 - 1j, -0.4 - 0.9j, -3 + 1j],
    "repeated-complex-pair": [-1 + 1j, -1 - 1j, -1 + 1j, -1 - 1j],
}
PARAM_SETS = {
    "paper": PVTOLParams(),
    "si-units": PVTOLParams(mass=2.0, gravity=9.81, inertia=0.3, arm_length=0.5),
    "long-arm": PVTOLParams(mass=0.7, gravity=3.0, inertia=2.5, arm_length=1.7),
}


def hand_gains_mg_1(poles) -> tuple[float, float, float, float]:
    """Eq 25 at m g = 1 solved by hand: with prod(s - p) = s^4 + c3 s^3 + c2 s^2 + c1 s + c0,
    k3 = c0, k4 = c1, k2 = c3 + k4, k1 = c2 + k3 + 1."""
    _, c3, c2, c1, c0 = np.real(np.poly(poles))
    k3 = c0
    k4 = c1
    k2 = c3 + k4
    k1 = c2 + k3 + 1
    return k1, k2, k3, k4


def hand_gains(poles, params: PVTOLParams) -> tuple[float, float, float, float]:
    """The general det A_CL, s^4 + (a k2 - k4/m) s^3 + (a k1 - a m g - k3/m) s^2 + a g k4 s
    + a g k3 with a = l/I (derived by hand in test_symbolic), solved for k."""
    mass, grav = params.mass, params.gravity
    a = params.arm_length / params.inertia
    _, c3, c2, c1, c0 = np.real(np.poly(poles))
    k3 = c0 / (a * grav)
    k4 = c1 / (a * grav)
    k2 = (c3 + k4 / mass) / a
    k1 = (c2 + k3 / mass) / a + mass * grav
    return k1, k2, k3, k4


def closed_loop_matrix(gains: Gains, params: PVTOLParams) -> np.ndarray:
    """A + B k of the theta-x model, u1 = +k . z (eq 23)."""
    a_mat, b_mat = numeric.theta_x_matrices(params)
    return a_mat + b_mat @ gains.as_array().reshape(1, 4)


def assert_coefficients_close(got, want, rtol=1e-9):
    got, want = np.asarray(got, dtype=float), np.asarray(want, dtype=float)
    scale = max(1.0, float(np.max(np.abs(want))))
    np.testing.assert_allclose(got, want, rtol=rtol, atol=rtol * scale)


# --- the paper's design ----------------------------------------------------------------------


def test_exact_gains_for_four_poles_at_minus_one_match_paper_sec_2_1():
    """Sec 2.1, eqs 26-30: poles at -1 and m g = 1 give k1 = 8, k2 = 8, k3 = 1, k4 = 4 exactly."""
    gains = place_gains_exact([-1, -1, -1, -1], PVTOLParams())
    assert gains == {"k1": 8, "k2": 8, "k3": 1, "k4": 4}
    assert all(isinstance(k, sp.Integer) for k in gains.values())


@pytest.mark.parametrize("poles", [[Fraction(-1)] * 4, [sp.Integer(-1)] * 4, [-1.0] * 4])
def test_exact_gains_accept_fractions_sympy_and_float_poles(poles):
    assert place_gains_exact(poles) == {"k1": 8, "k2": 8, "k3": 1, "k4": 4}


def test_exact_gains_for_a_complex_pair_are_integers():
    """(s^2 + 2 s + 5)(s^2 + 5 s + 6) = s^4 + 7 s^3 + 21 s^2 + 37 s + 30, so by eq 25 at
    m g = 1: k3 = 30, k4 = 37, k2 = 7 + 37 = 44, k1 = 21 + 30 + 1 = 52."""
    poles = [-1 + 2 * sp.I, -1 - 2 * sp.I, -2, -3]
    assert place_gains_exact(poles) == {"k1": 52, "k2": 44, "k3": 30, "k4": 37}


def test_exact_gains_for_rational_parameters_match_the_hand_formula():
    params = PVTOLParams(mass=2.0, gravity=9.81, inertia=0.3, arm_length=0.5)
    poles = [Fraction(-1, 2), Fraction(-3, 2), -2, -4]
    mass, grav, inertia, arm = (sp.Rational(v) for v in ("2", "9.81", "0.3", "0.5"))
    a = arm / inertia
    s = sp.Symbol("s")
    _, c3, c2, c1, c0 = sp.Poly(sp.expand(sp.prod([s - sp.Rational(p) for p in poles])), s).all_coeffs()
    k3 = c0 / (a * grav)
    k4 = c1 / (a * grav)
    k2 = (c3 + k4 / mass) / a
    k1 = (c2 + k3 / mass) / a + mass * grav
    assert place_gains_exact(poles, params) == {"k1": k1, "k2": k2, "k3": k3, "k4": k4}


@pytest.mark.parametrize("method", METHODS)
def test_float_gains_for_four_poles_at_minus_one_match_paper_sec_2_1(method):
    gains = place_gains([-1, -1, -1, -1], method=method)
    np.testing.assert_allclose(gains.as_tuple(), (8, 8, 1, 4), rtol=1e-12)


def test_python_control_refuses_the_paper_poles_with_place_but_acker_places_them():
    """The reason for the acker fallback: place will not repeat a pole more than rank(B) = 1 times."""
    import control as ct

    a_mat, b_mat = numeric.theta_x_matrices(PVTOLParams())
    with pytest.raises(ValueError, match="repeated"):
        ct.place(a_mat, b_mat, [-1, -1, -1, -1])
    k_row = np.atleast_2d(ct.acker(a_mat, b_mat, [-1, -1, -1, -1])).reshape(-1)
    np.testing.assert_allclose(-k_row, (8, 8, 1, 4), rtol=1e-12)


# --- the gain formula and the two routes ----------------------------------------------------


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("name", POLE_SETS)
def test_gains_match_eq_25_solved_by_hand_at_mg_1(name, method):
    poles = POLE_SETS[name]
    gains = place_gains(poles, PVTOLParams(), method=method)
    np.testing.assert_allclose(gains.as_tuple(), hand_gains_mg_1(poles), rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("pname", PARAM_SETS)
@pytest.mark.parametrize("name", POLE_SETS)
def test_gains_match_general_det_a_cl_solved_by_hand(name, pname, method):
    poles, params = POLE_SETS[name], PARAM_SETS[pname]
    gains = place_gains(poles, params, method=method)
    np.testing.assert_allclose(gains.as_tuple(), hand_gains(poles, params), rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("pname", PARAM_SETS)
@pytest.mark.parametrize("name", POLE_SETS)
def test_sympy_and_python_control_routes_agree(name, pname):
    poles, params = POLE_SETS[name], PARAM_SETS[pname]
    by_sympy = place_gains(poles, params, method="sympy").as_array()
    by_control = place_gains(poles, params, method="control").as_array()
    np.testing.assert_allclose(by_sympy, by_control, rtol=1e-10, atol=1e-10 * np.max(np.abs(by_sympy)))


@pytest.mark.parametrize("pname", PARAM_SETS)
@pytest.mark.parametrize("name", ["distinct-real", "complex-pair", "two-complex-pairs"])
def test_control_place_agrees_for_distinct_poles(name, pname):
    """A third, eigenvector-based route (control.place, scipy's place_poles): less accurate
    than acker for one input (see place_gains Notes), but it must agree to ~1e-7."""
    import control as ct

    poles, params = POLE_SETS[name], PARAM_SETS[pname]
    a_mat, b_mat = numeric.theta_x_matrices(params)
    k_place = -np.asarray(ct.place(a_mat, b_mat, poles)).reshape(-1)
    k_sympy = place_gains(poles, params).as_array()
    np.testing.assert_allclose(k_sympy, k_place, rtol=1e-7, atol=1e-7 * np.max(np.abs(k_sympy)))


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("pname", PARAM_SETS)
@pytest.mark.parametrize("name", POLE_SETS)
def test_achieved_characteristic_polynomial_equals_desired(name, pname, method):
    """np.poly(A + B k) against np.poly(poles), coefficient by coefficient."""
    poles, params = POLE_SETS[name], PARAM_SETS[pname]
    result = design(poles, params, method=method)
    assert_coefficients_close(np.poly(closed_loop_matrix(result.gains, params)), np.poly(poles))
    assert_coefficients_close(result.achieved_char_poly, np.real(np.poly(poles)))
    assert_coefficients_close(result.desired_char_poly, np.real(np.poly(poles)), rtol=1e-15)


def test_design_polynomials_for_the_paper_poles_are_s_plus_1_to_the_4th():
    """Eq 26: (s + 1)^4 = s^4 + 4 s^3 + 6 s^2 + 4 s + 1."""
    result = design([-1, -1, -1, -1])
    assert result.desired_char_poly == (1.0, 4.0, 6.0, 4.0, 1.0)
    assert_coefficients_close(result.achieved_char_poly, [1, 4, 6, 4, 1], rtol=1e-12)
    # a 4-fold root is ill-conditioned: eigenvalues scatter ~ eps^(1/4), not ~ eps
    np.testing.assert_allclose(result.closed_loop_poles, [-1] * 4, atol=1e-3)


def test_design_closed_loop_poles_for_distinct_poles():
    poles = [-1 + 2j, -1 - 2j, -2, -3]
    result = design(poles, PARAM_SETS["si-units"], method="control")
    expected = sorted(poles, key=lambda z: (z.real, z.imag))
    np.testing.assert_allclose(result.closed_loop_poles, expected, rtol=1e-9)


# --- property test ---------------------------------------------------------------------------

real_part = st.floats(min_value=-5.0, max_value=-0.2)
imag_part = st.floats(min_value=0.2, max_value=5.0)
positive = st.floats(min_value=0.2, max_value=5.0)


@st.composite
def stable_pole_sets(draw):
    """Four stable poles: 0, 1 or 2 complex-conjugate pairs, the rest real."""
    pairs = draw(st.integers(min_value=0, max_value=2))
    poles = []
    for _ in range(pairs):
        z = complex(draw(real_part), draw(imag_part))
        poles += [z, z.conjugate()]
    poles += [complex(draw(real_part)) for _ in range(4 - 2 * pairs)]
    order = draw(st.permutations(range(4)))
    return [poles[i] for i in order]


@st.composite
def plant_params(draw):
    return PVTOLParams(
        mass=draw(positive), gravity=draw(positive), inertia=draw(positive), arm_length=draw(positive)
    )


U = 2.0**-53  # unit roundoff


def exact_coefficients(gains: Gains, params: PVTOLParams):
    """(c3, c2, c1, c0) of det A_CL for `gains`, exactly: the general eq 25 typed in (see
    `hand_gains`), evaluated in rational arithmetic on the float gains and parameters; and
    the size of the terms each coefficient is a sum of (|a k2| + |k4/m|, ...)."""
    k1, k2, k3, k4 = (Fraction(float(v)) for v in gains.as_tuple())
    m, g, inertia, arm = (Fraction(float(v)) for v in params.as_dict().values())
    a = arm / inertia
    terms = [(a * k2, -k4 / m), (a * k1, -a * m * g, -k3 / m), (a * g * k4,), (a * g * k3,)]
    return [float(sum(t)) for t in terms], [float(sum(abs(x) for x in t)) for t in terms]


def assert_within_the_guaranteed_accuracy(gains, params, poles):
    """Notes of place_gains: |achieved_i - d_i| <= 8 u ((|M| |k|)_i + |c_i| + |d_i|)."""
    desired = np.real(np.poly(poles))[1:]
    achieved, size = exact_coefficients(gains, params)
    bound = 8 * U * (np.array(size) + np.abs(desired))
    error = np.abs(np.array(achieved) - desired)
    assert np.all(error <= bound), (error, bound)


#: Failed a second run with rtol 1e-7 on np.poly(A + B k) (1025.00022 vs 1025, gains ~1e7):
#: the eigenvalue route loses digits on this matrix, the placement does not.
FLAKY_POLES = [-5 + 4j, -5 - 4j, -5, -5]
FLAKY_PARAMS = PVTOLParams(mass=0.21875, gravity=0.21875, inertia=5.0, arm_length=0.21875)


@settings(max_examples=150, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow])
@given(poles=stable_pole_sets(), params=plant_params())
@example(poles=FLAKY_POLES, params=FLAKY_PARAMS)
def test_property_placed_loop_has_the_desired_polynomial_within_the_guaranteed_accuracy(poles, params):
    """For random stable poles (real and conjugate pairs) and parameters in [0.2, 5]: the exact
    characteristic polynomial of the loop with the computed gains (either route) matches
    np.poly(poles) within the accuracy place_gains guarantees (its Notes), design reports the
    same polynomial, no design here warns, and the routes give the same gains."""
    by_sympy = place_gains(poles, params, method="sympy")
    by_control = place_gains(poles, params, method="control")
    for gains in (by_sympy, by_control):
        assert_within_the_guaranteed_accuracy(gains, params, poles)
    result = design(poles, params)
    _, size = exact_coefficients(result.gains, params)
    desired = np.real(np.poly(poles))[1:]
    assert np.all(np.abs(np.array(result.achieved_char_poly[1:]) - desired) <= 8 * U * (np.array(size) + np.abs(desired)))
    assert result.accuracy.relative_error <= result.accuracy.relative_bound < 1e-8
    k_sympy, k_control = by_sympy.as_array(), by_control.as_array()
    np.testing.assert_allclose(k_sympy, k_control, rtol=1e-8, atol=1e-8 * np.max(np.abs(k_sympy)))
    np.testing.assert_allclose(k_sympy, hand_gains(poles, params), rtol=1e-8, atol=1e-8 * np.max(np.abs(k_sympy)))


def test_the_flaky_example_is_placed_to_1e_11_though_its_eigenvalues_scatter_to_2e_7():
    """The saved hypothesis failure: np.poly(A + B k) is off by 2.1e-7 relative, the exact
    polynomial of the same gains by less than the guaranteed 2.5e-11."""
    gains = place_gains(FLAKY_POLES, FLAKY_PARAMS)
    assert_within_the_guaranteed_accuracy(gains, FLAKY_PARAMS, FLAKY_POLES)
    accuracy = placement_accuracy(FLAKY_POLES, gains, FLAKY_PARAMS)
    assert accuracy.relative_error <= accuracy.relative_bound < 3e-11
    assert achieved_polynomial(gains, FLAKY_PARAMS)[-1] == 1025.0


@pytest.mark.parametrize(
    "poles, params, match",
    [
        ([-1e300] * 4, PVTOLParams(), "prod\\(s - p\\) overflows"),
        ([-1, -1, -1, -1], PVTOLParams(mass=1e308), "do not place these poles.*unstable"),
        ([-1, -1, -1, -1], PVTOLParams(inertia=1e-300), "do not place these poles.*unstable"),
        ([-1, -1, -1, -1], PVTOLParams(mass=1e-308), "gains overflow"),
        ([-1e100, -1, -1, -1], PVTOLParams(), "do not place|overflow"),
    ],
    ids=["poles-1e300", "mass-1e308", "inertia-1e-300", "mass-1e-308", "pole-1e100"],
)
@pytest.mark.parametrize("method", METHODS)
def test_a_placement_that_fails_in_double_precision_is_an_error_not_a_silent_result(poles, params, match, method):
    """Issue 10 item 7: these gave a polynomial without its s^2 term, a pole at +6.6e284, an
    unstable loop reported as designed, or numpy RuntimeWarnings (errors under pytest)."""
    if method == "control":
        match += "|acker failed for these parameters"  # python-control refuses some first
    with pytest.raises(ValueError, match=match):
        design(poles, params, method=method)
    with pytest.raises(ValueError, match=match):
        place_gains(poles, params, method=method)


@pytest.mark.parametrize("params", [PVTOLParams(mass=1e9), PVTOLParams(inertia=1e-9), PVTOLParams(mass=1e14)])
def test_an_ill_conditioned_design_warns_with_its_guaranteed_accuracy(params):
    with pytest.warns(IllConditionedDesignWarning, match="guaranteed only to about"):
        result = design([-1, -1, -1, -1], params)
    assert 1e-8 < result.accuracy.relative_bound < 1
    assert_within_the_guaranteed_accuracy(result.gains, params, [-1] * 4)


def test_the_paper_design_is_exact_and_guaranteed_to_a_few_ulps():
    result = design([-1, -1, -1, -1])
    assert result.achieved_char_poly == (1.0, 4.0, 6.0, 4.0, 1.0)
    assert result.accuracy.relative_error == 0.0 and result.accuracy.relative_bound < 1e-14
    assert result.to_dict()["accuracy"] == {"relative_error": 0.0, "relative_bound": result.accuracy.relative_bound}


# --- Gains and Design -------------------------------------------------------------------------


def test_gains_views_and_immutability():
    gains = Gains(8, 8, 1, 4)
    assert gains.as_tuple() == (8.0, 8.0, 1.0, 4.0)
    assert gains.as_dict() == {"k1": 8.0, "k2": 8.0, "k3": 1.0, "k4": 4.0}
    array = gains.as_array()
    assert array.shape == (4,) and array.dtype == float
    assert all(isinstance(k, float) for k in gains.as_tuple())
    with pytest.raises(dataclasses.FrozenInstanceError):
        gains.k1 = 0.0


def test_design_to_dict_is_json_with_the_cli_keys():
    result = design([-1 + 2j, -1 - 2j, -2, -3], PARAM_SETS["si-units"])
    assert isinstance(result, Design)
    data = json.loads(json.dumps(result.to_dict(), allow_nan=False))
    assert data["poles"] == [[-1.0, 2.0], [-1.0, -2.0], [-2.0, 0.0], [-3.0, 0.0]]
    assert data["params"] == {"mass": 2.0, "gravity": 9.81, "inertia": 0.3, "arm_length": 0.5}
    assert data["method"] == "sympy"
    assert set(data["gains"]) == {"k1", "k2", "k3", "k4"}
    np.testing.assert_allclose(list(data["gains"].values()), hand_gains([-1 + 2j, -1 - 2j, -2, -3], result.params))
    assert data["desired_char_poly"] == [1.0, 7.0, 21.0, 37.0, 30.0]
    assert data["char_poly"] == data["achieved_char_poly"]
    assert_coefficients_close(data["char_poly"], [1, 7, 21, 37, 30])
    assert len(data["closed_loop_poles"]) == 4 and all(len(z) == 2 for z in data["closed_loop_poles"])


def test_design_module_does_not_import_python_control_or_matplotlib():
    """The sympy route (the CLI default) stays free of the simulation and plotting stack."""
    code = (
        "import sys\n"
        "from pvtol_design.controllers.design import design\n"
        "design([-1, -1, -1, -1])\n"
        "assert 'control' not in sys.modules, 'control imported'\n"
        "assert 'matplotlib' not in sys.modules, 'matplotlib imported'\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)


# --- bad input ----------------------------------------------------------------------------------

BAD_POLES = [
    ([-1, -1, -1], ValueError, "expected 4 poles, got 3"),
    ([-1] * 5, ValueError, "expected 4 poles, got 5"),
    ([], ValueError, "expected 4 poles, got 0"),
    ([-1, -1, -1, float("nan")], ValueError, "pole 4 is not finite"),
    ([-1, float("-inf"), -1, -1], ValueError, "pole 2 is not finite"),
    ([-1, complex(-1, float("inf")), -1, -1], ValueError, "pole 2 is not finite"),
    ([-1 + 2j, -1, -2, -3], ValueError, "complex pole -1\\+2j has no conjugate -1-2j"),
    ([-1 + 2j, -1 - 2.001j, -2, -3], ValueError, "has no conjugate"),
    ([-1 + 2j, -1 + 2j, -1 - 2j, -3], ValueError, "has no conjugate"),  # multiplicities differ
    ([-1 - 2j, -2, -3, -4], ValueError, "complex pole -1-2j has no conjugate -1\\+2j"),
    ([0, -1, -2, -3], ValueError, "non-negative real part: 0"),
    ([-1, 0.5, -2, -3], ValueError, "non-negative real part: 0.5"),
    ([1j, -1j, -2, -3], ValueError, "non-negative real part"),
    ([-1, -1, -1, "x"], TypeError, "pole 4 is not a number"),
    ([-1, None, -1, -1], TypeError, "pole 2 is not a number"),
    ([-1, True, -1, -1], TypeError, "pole 2 is not a number"),
    ([-1, sp.Symbol("p"), -1, -1], TypeError, "pole 2 is not a number"),
    ("-1,-1,-1,-1", TypeError, "use parse_poles"),
    (-1.0, TypeError, "poles must be a sequence of numbers"),
]


@pytest.mark.parametrize("poles, exc, message", BAD_POLES)
def test_bad_poles_raise_with_a_one_line_message(poles, exc, message):
    for call in (
        lambda: validate_poles(poles),
        lambda: place_gains(poles),
        lambda: place_gains(poles, method="control"),
        lambda: design(poles),
        lambda: place_gains_exact(poles),
    ):
        with pytest.raises(exc, match=message) as info:
            call()
        assert "\n" not in str(info.value)


def test_unstable_poles_are_placed_with_a_warning_when_allowed():
    poles = [0.5, -1, -2, -3]
    with pytest.warns(UserWarning, match="non-negative real part: 0.5"):
        result = design(poles, allow_unstable=True)
    assert_coefficients_close(np.poly(closed_loop_matrix(result.gains, PVTOLParams())), np.poly(poles))
    np.testing.assert_allclose(result.gains.as_tuple(), hand_gains_mg_1(poles), rtol=1e-10)


def test_stable_poles_give_no_warning():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        validate_poles([-1, -2, -3, -4], allow_unstable=True)


def test_conjugates_within_tolerance_are_paired_exactly():
    checked = validate_poles([-1 + 2j, complex(-1, -2 * (1 + 1e-12)), -2 + 1e-13j, -3])
    assert checked[1] == np.conj(checked[0])
    assert checked[2] == -2 and checked[2].imag == 0
    assert checked.dtype == complex and checked.shape == (4,)


def test_bad_params_and_method():
    with pytest.raises(TypeError, match="params must be a PVTOLParams"):
        place_gains([-1] * 4, {"mass": 1})
    with pytest.raises(ValueError, match="unknown method 'acker'"):
        place_gains([-1] * 4, method="acker")
    with pytest.raises(ValueError, match="mass must be positive"):
        PVTOLParams(mass=0)
    with pytest.raises(ValueError, match="arm_length must be finite"):
        PVTOLParams(arm_length=float("inf"))


# --- parse_poles ---------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "text, expected",
    [
        ("-1,-1,-1,-1", [-1, -1, -1, -1]),
        ("-1+2j,-1-2j,-2,-3", [-1 + 2j, -1 - 2j, -2, -3]),
        (" -1 + 2j , -1 - 2j,  -2,-3 ", [-1 + 2j, -1 - 2j, -2, -3]),
        ("-1+2i,-1-2i,-2.5,-3e0", [-1 + 2j, -1 - 2j, -2.5, -3]),
        ("-0.5", [-0.5]),
    ],
)
def test_parse_poles(text, expected):
    assert parse_poles(text) == [complex(p) for p in expected]


@pytest.mark.parametrize(
    "text, message",
    [
        ("-1,abc,-1,-1", "pole 'abc' is not a number"),
        ("-1,-1,-1,-1x", "pole '-1x' is not a number"),
        ("-1,,-1,-1", "empty pole"),
        ("", "no poles given"),
        ("   ", "no poles given"),
    ],
)
def test_parse_poles_names_the_bad_token(text, message):
    with pytest.raises(ValueError, match=message):
        parse_poles(text)


def test_parse_poles_rejects_non_strings():
    with pytest.raises(TypeError, match="must be a string"):
        parse_poles([-1, -1, -1, -1])
