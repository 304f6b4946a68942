"""Lyapunov certificates of the region of attraction (issue 19, pvtol_design.analysis.certify).

References, none of them the code under test:
- the hover linearization from tests/reference_equations.py (differentiated by hand) and the
  Lyapunov equation solved by scipy's solve_continuous_lyapunov;
- the closed loop written out in this file from the paper's eqs 1-3, 16, 17, 23 (Algorithm 1)
  and f = m g - K0 e, tau = -K1 e (LQR), in plain vectorized numpy;
- a brute-force estimate of the best level of V: the smallest V over sampled states with
  dV/dt >= 0 (rays from hover, a radius grid refined by bisection), on that reference loop;
- small SOS problems whose answer is known by hand (a sum of squares, an indefinite form,
  the Motzkin polynomial: nonnegative but not SOS).
"""

from __future__ import annotations

import importlib.util
import json
import math

import numpy as np
import pytest
from reference_equations import algorithm1_gain, hover_model
from scipy.linalg import solve_continuous_lyapunov

from pvtol_design.analysis import certify as C
from pvtol_design.analysis import sos
from pvtol_design.cli import certify as cli_certify
from pvtol_design.cli.app import main
from pvtol_design.controllers.algorithms import make_controller
from pvtol_design.controllers.design import place_gains
from pvtol_design.model.params import PVTOLParams

HAVE_CVXPY = importlib.util.find_spec("cvxpy") is not None
needs_cvxpy = pytest.mark.skipif(not HAVE_CVXPY, reason="cvxpy is not installed")

ODD = PVTOLParams(mass=2.0, gravity=9.81, inertia=0.5, arm_length=0.3)


# --- the reference closed loop, written out from the paper's equations -------------------

def _reference_alg1(gains, params):
    k1, k2, k3, k4 = gains
    m, g, arm = params.mass, params.gravity, params.arm_length

    def law(e):
        x, xdot, ye, ydot, th, thdot = e
        u1 = k1 * th + k2 * thdot + k3 * x + k4 * xdot               # eq 23
        u2 = m * (-2.0 * ydot - ye) + m * g                           # eq 17, gains (1, 2)
        s, c = np.sin(th), np.cos(th)
        return s * u1 + c * u2, arm * (-c * u1 + s * u2)              # eq 16
    return law


def _reference_lqr(gain, params):
    def law(e):
        return params.mass * params.gravity - gain[0] @ e, -(gain[1] @ e)
    return law


def _reference_field(law, params, e):
    """Eqs 1-3 with the law's (f, tau), for errors e of shape (6, N)."""
    m, g, inertia, arm = params.mass, params.gravity, params.inertia, params.arm_length
    f, tau = law(e)
    s, c = np.sin(e[4]), np.cos(e[4])
    return np.array([e[1], (f * s - tau / arm * c) / m, e[3], (f * c + tau / arm * s) / m - g, e[5], tau / inertia])


def _cases():
    out = []
    for params in (PVTOLParams(), ODD):
        gains = place_gains([-1, -1, -1, -1], params).as_tuple()
        out.append(("alg1", make_controller(1, params=params), params, _reference_alg1(gains, params),
                    hover_model(params)[0] + hover_model(params)[1] @ algorithm1_gain(gains, params)))
        ctrl = make_controller("lqr", params=params)
        gain = ctrl.lqr_design.gain                     # the numbers of the design, read
        a, b = hover_model(params)
        out.append(("lqr", ctrl, params, _reference_lqr(gain, params), a - b @ gain))
    return out


CASES = _cases()
IDS = [f"{name}-{'paper' if params == PVTOLParams() else 'odd'}" for name, _, params, _, _ in CASES]


# --- the polynomial loop and the quadratic V ---------------------------------------------

@pytest.mark.parametrize("name, ctrl, params, law, a_cl", CASES, ids=IDS)
def test_polynomial_field_is_the_paper_loop(name, ctrl, params, law, a_cl):
    """The sympy field with s = sin theta, q = cos theta - 1 against eqs 1-3 and the law.
    Both sides are the same sums in float64 of terms of size <= ~|K| |e| m g: agreement to
    1e-12 relative to the largest derivative (a few hundred rounding errors)."""
    loop = C.polynomial_loop(ctrl, params)
    rng = np.random.default_rng(5)
    e = rng.uniform(-1.5, 1.5, (6, 500))
    z = np.vstack([e, np.sin(e[4]), np.cos(e[4]) - 1.0])
    field = np.array([sos.poly_eval(p, z) for p in loop.field])
    ref = _reference_field(law, params, e)
    assert np.max(np.abs(field - ref)) <= 1e-12 * np.max(np.abs(ref))
    # and the exact numeric loop the checks use
    assert np.max(np.abs(loop.rhs(e) - ref)) <= 1e-12 * np.max(np.abs(ref))


@pytest.mark.parametrize("name, ctrl, params, law, a_cl", CASES, ids=IDS)
def test_quadratic_v_solves_the_lyapunov_equation(name, ctrl, params, law, a_cl):
    """P against scipy's solve_continuous_lyapunov on the hand-differentiated A + B K.
    P is rounded to 10 significant digits (relative 5e-10 of its largest entry); the
    Lyapunov operator's condition number here is < 1e4 (|P| |A| / lambda_min-ish), so the two
    solutions agree to ~1e-12 before rounding: tolerance 1e-9 of max |P|."""
    loop = C.polynomial_loop(ctrl, params)
    np.testing.assert_allclose(loop.jacobian, a_cl, rtol=0, atol=1e-12 * np.max(np.abs(a_cl)))
    p_ref = solve_continuous_lyapunov(a_cl.T, -np.eye(6))
    p_mat = C.quadratic_lyapunov(loop.jacobian)
    scale = np.max(np.abs(p_ref))
    assert np.max(np.abs(p_mat - p_ref)) <= 1e-9 * scale
    residual = a_cl.T @ p_mat + p_mat @ a_cl + np.eye(6)
    assert np.max(np.abs(residual)) <= 1e-8 * scale * np.max(np.abs(a_cl))
    assert np.min(np.linalg.eigvalsh(p_mat)) > 0


def test_an_unstable_loop_gets_no_quadratic_v():
    jac = np.diag([-1.0, -1.0, 0.5, -1.0, -1.0, -1.0])
    with pytest.raises(ValueError, match="not stable at hover"):
        C.quadratic_lyapunov(jac)


def test_laws_with_branches_have_no_polynomial_form():
    for alg in (2, 3):
        with pytest.raises(ValueError, match="no polynomial form"):
            C.polynomial_loop(make_controller(alg))


def test_angle_constraints_hold_on_the_true_curve():
    """h = 0 and g_i >= 0 at (theta, sin theta, cos theta - 1) for theta on a dense grid of
    [-4 pi, 4 pi] (the relaxation is sound for every theta, not only near hover). Values are
    O(theta^4) sums of O(1) terms: rounding at most ~1e-12 relative, allowed as -1e-12 (1 + theta^4)."""
    h, gs = C.angle_constraints()
    theta = np.linspace(-4 * np.pi, 4 * np.pi, 200_001)
    z = np.zeros((8, theta.size))
    z[4], z[6], z[7] = theta, np.sin(theta), np.cos(theta) - 1.0
    slack = 1e-12 * (1 + theta**4)
    assert np.all(np.abs(sos.poly_eval(h, z)) <= slack)
    for g in gs:
        assert np.all(sos.poly_eval(g, z) >= -slack)
    # g4 holds on its bound |theta| <= theta_bar (and fails beyond some larger theta)
    theta_bar = 0.7
    _, with_bound = C.angle_constraints(theta_bar)
    inside = np.abs(theta) <= theta_bar
    assert np.all(sos.poly_eval(with_bound[4], z[:, inside]) >= -slack[inside])
    assert np.min(sos.poly_eval(with_bound[4], z)) < 0
    # and they bind: each is within 1e-3 of 0 somewhere near hover (not vacuous)
    near = np.abs(theta) < 0.1
    for g in gs:
        assert np.min(np.abs(sos.poly_eval(g, z[:, near]))) < 1e-3


def _linear_loop(a_mat):
    field = tuple({tuple(int(k == j) for k in range(8)): float(a_mat[i, j]) for j in range(6) if a_mat[i, j]}
                  for i in range(6))
    return C.PolynomialLoop("linear", field, a_mat, None, None, PVTOLParams())


@needs_cvxpy
@pytest.mark.parametrize("margin, provable", [(2.0, True), (0.5, False)])
def test_the_level_program_on_a_linear_loop_has_the_closed_form_answer(margin, provable):
    """e' = A e with A = -(margin eps / 2) I and V = |e|^2: dV/dt = -margin eps |e|^2 exactly, so
    dV/dt <= -eps |e|^2 holds at every level if margin >= 1 and at none if margin < 1."""
    a_mat = -(margin * C.EPSILON / 2) * np.eye(6)
    v_poly = sos.quadratic_poly(np.eye(6), 8)
    level = C.level_program(_linear_loop(a_mat), v_poly, 2, 1.0)
    for rho in (0.01, 1.0):
        assert C.solve_level(level, rho, "CLARABEL").feasible is provable


@pytest.mark.parametrize("rate, violations", [(1e-7, 20_000), (-1e-7, 0)])
def test_falsify_counts_every_state_where_v_grows(rate, violations):
    """e' = rate e, V = e' P e: dV/dt = 2 rate V, of the sign of rate at every state (however small)."""
    from types import SimpleNamespace

    p_mat = np.diag([1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    loop = SimpleNamespace(rhs=lambda e: rate * e)
    result = C.falsify(p_mat, 0.5, loop, samples=20_000)
    assert result.violations == violations and result.passed is (violations == 0)
    assert result.min_v > 0 and np.sign(result.max_vdot) == np.sign(rate)


# --- the SOS helper on problems with known answers ---------------------------------------

def _solve_sos(poly, nvars, basis):
    prog = sos.SOSProgram(nvars, poly)
    prog.gram(basis, main=True)
    problem = prog.problem()
    problem.solve(solver="CLARABEL")
    return problem.status, (prog.post_check() if problem.status == "optimal" else None)


def test_monomial_bases_count():
    for n, d in ((8, 1), (8, 2), (8, 3), (3, 4)):
        assert len(sos.monomials(n, [d])) == math.comb(n + d - 1, d)
        assert len(set(sos.monomials(n, [d]))) == math.comb(n + d - 1, d)


@needs_cvxpy
def test_sos_helper_on_known_polynomials():
    # (x - y)^2 + (x y - 1)^2 = x^2 - 2 x y + y^2 + x^2 y^2 - 2 x y + 1: SOS
    poly = {(2, 0): 1.0, (1, 1): -4.0, (0, 2): 1.0, (2, 2): 1.0, (0, 0): 1.0}
    newton = [(0, 0), (1, 0), (0, 1), (1, 1)]          # the half Newton polytope of poly
    status, check = _solve_sos(poly, 2, newton)
    assert status == "optimal"
    # + 0.1 (1 + x^2 + y^2 + x^2 y^2) = b' (0.1 I) b is strictly inside the cone: post-check passes
    strict = sos.poly_add(poly, {(2, 0): 0.1, (0, 2): 0.1, (0, 0): 0.1, (2, 2): 0.1})
    status, check = _solve_sos(strict, 2, newton)
    assert status == "optimal" and check.passed
    # x^2 - y^2 is indefinite
    status, _ = _solve_sos({(2, 0): 1.0, (0, 2): -1.0}, 2, sos.monomials(2, [1]))
    assert status != "optimal"
    # Motzkin: x^4 y^2 + x^2 y^4 - 3 x^2 y^2 + 1 >= 0 but not a sum of squares
    motzkin = {(4, 2): 1.0, (2, 4): 1.0, (2, 2): -3.0, (0, 0): 1.0}
    status, check = _solve_sos(motzkin, 2, sos.monomials(2, [0, 1, 2, 3]))
    assert status != "optimal" or not check.passed


@needs_cvxpy
def test_post_check_rejects_a_doctored_gram_matrix():
    poly = {(2, 0): 1.1, (1, 1): -4.0, (0, 2): 1.1, (2, 2): 1.1, (0, 0): 1.1}
    prog = sos.SOSProgram(2, poly)
    gram = prog.gram([(0, 0), (1, 0), (0, 1), (1, 1)], main=True)
    prog.problem().solve(solver="CLARABEL")
    assert prog.post_check().passed
    # a small error of the solver is absorbed (the polynomial is still SOS): passes
    solved = gram.value.copy()
    gram.value = solved + 1e-3 * np.eye(4)
    assert prog.post_check().passed
    # the rule is lambda_min > N max|residual| (N = 4 here): a residual of 0.03 on one
    # coefficient with lambda_min ~ 0.1 passes, one of 0.03 * 4 > 0.1 would not be absorbed
    lam = float(np.linalg.eigvalsh(solved)[0])
    gram.value = solved
    prog.target[(2, 2)] += 0.9 * lam / 4
    assert prog.post_check().passed
    prog.target[(2, 2)] += 0.2 * lam / 4   # now 1.1 lambda_min / N
    assert not prog.post_check().passed
    prog.target[(2, 2)] = poly[(2, 2)]
    # the same Gram matrix for a polynomial that is negative at x = y = 1 (-0.6): fails
    gram.value = solved
    prog.target[(1, 1)] = -5.0
    assert not prog.post_check().passed


# --- the certificate against the brute-force level ---------------------------------------

def _brute_force_level(p_mat, law, params, *, rays=3000, seed=11):
    """min V over sampled states with dV/dt >= 0: rays e = r d (d' P d = 1) from hover, the first
    radius with dV/dt >= 0 on a grid of 300 up to V = 1, refined by 30 bisections (a plain
    loop over radii on the reference loop). >= the true best level."""
    rng = np.random.default_rng(seed)
    u = rng.standard_normal((6, rays))
    d = np.linalg.solve(np.linalg.cholesky(p_mat).T, u / np.linalg.norm(u, axis=0))

    def vdot(r):
        e = d * r
        return 2.0 * np.einsum("ij,ik,kj->j", e, p_mat, _reference_field(law, params, e))

    radii = np.linspace(1e-3, 1.0, 300)
    signs = np.array([vdot(np.full(rays, r)) >= 0 for r in radii])
    hit = signs.any(axis=0)
    first = np.argmax(signs, axis=0)
    hi = radii[first][hit]
    lo = np.where(first > 0, radii[np.maximum(first - 1, 0)], 0.0)[hit]
    d = d[:, hit]
    for _ in range(30):
        mid = (lo + hi) / 2
        up = vdot(mid) >= 0
        hi, lo = np.where(up, mid, hi), np.where(up, lo, mid)
    return float(np.min(hi) ** 2)           # V(r d) = r^2


@pytest.fixture(scope="module")
def alg1_certificate():
    return C.certify(make_controller(1))


@needs_cvxpy
@pytest.mark.slow
def test_alg1_certificate_is_proved_and_below_the_brute_force_level(alg1_certificate):
    cert = alg1_certificate
    assert cert.proved and cert.status == "proved"
    assert cert.falsification.samples == 10**6 and cert.falsification.violations == 0
    assert cert.simulation.runs == 1000 and cert.simulation.converged == 1000
    gains = place_gains([-1, -1, -1, -1]).as_tuple()
    bound = _brute_force_level(cert.p_matrix, _reference_alg1(gains, PVTOLParams()), PVTOLParams())
    ratio = cert.level / bound
    # sound: at most the sampled best level; measured 0.01103 / 0.0263 = 0.42 (the quadratic
    # multiplier of the degree-4 S-procedure is the limit), so not absurdly smaller: > 0.1
    assert ratio <= 1.0
    assert ratio > 0.1, ratio


@needs_cvxpy
@pytest.mark.slow
def test_the_falsification_search_flags_inflated_levels(alg1_certificate):
    """10x the certified level, and 2x the brute-force best level, contain states with
    dV/dt >= 0 (2x the *certified* level does not: the true best level is ~2.4x it)."""
    cert = alg1_certificate
    loop = C.polynomial_loop(make_controller(1))
    gains = place_gains([-1, -1, -1, -1]).as_tuple()
    bound = _brute_force_level(cert.p_matrix, _reference_alg1(gains, PVTOLParams()), PVTOLParams())
    for level in (10 * cert.level, 2 * bound):
        result = C.falsify(cert.p_matrix, level, loop, samples=200_000)
        assert not result.passed and result.violations > 0 and result.max_vdot > 0
    assert C.falsify(cert.p_matrix, cert.level, loop, samples=200_000).passed


@needs_cvxpy
def test_a_lying_solver_is_caught_and_never_reported_as_proved(monkeypatch):
    """Every level 'proved' by the solver, below a bound inflated 10x: the falsification
    search finds the counterexamples and the certificate says failed."""
    def lie(level, rho, solver):
        return C.LevelStep(rho, "optimal", sos.PostCheck(True, 0.0, 1.0, 44), 0.0)

    real_bound = C.ray_level_bound
    monkeypatch.setattr(C, "solve_level", lie)
    monkeypatch.setattr(C, "ray_level_bound", lambda *a, **k: 10 * real_bound(*a, **k))
    cert = C.certify(make_controller(1), samples=100_000, runs=50)
    assert not cert.proved and cert.status.startswith("failed")
    assert cert.falsification.violations > 0


# --- the command line ---------------------------------------------------------------------

@needs_cvxpy
@pytest.mark.slow
def test_certify_json(capsys):
    code = main(["certify", "--algorithm", "lqr", "--json", "--samples", "20000", "--runs", "20"])
    out = json.loads(capsys.readouterr().out)
    assert code == 0
    cert = out["certificate"]
    assert set(cert["variables"]) <= set(C.VARIABLES) and cert["level"] > 0
    assert all(len(e) == len(cert["variables"]) and all(isinstance(k, int) for k in e) for _, e in cert["terms"])
    # V from the JSON terms against e' P e, P of scipy's Lyapunov solve of the hand A - B K
    a, b = hover_model(PVTOLParams())
    a_cl = a - b @ make_controller("lqr").lqr_design.gain
    p_ref = solve_continuous_lyapunov(a_cl.T, -np.eye(6))
    e = np.random.default_rng(3).standard_normal((6, 50))
    v_json = sum(c * np.prod([e[i] ** k for i, k in enumerate(exps)], axis=0) for c, exps in cert["terms"])
    np.testing.assert_allclose(v_json, np.einsum("ij,ik,kj->j", e, p_ref, e), rtol=1e-8)
    assert out["proved"] is True and out["status"] == "proved"
    assert out["check"]["falsification"]["violations"] == 0 and out["check"]["falsification"]["samples"] == 20000
    assert out["check"]["simulation"]["converged"] == 20
    assert out["check"]["post_check"]["passed"] is True
    assert out["solver"] == "CLARABEL" and out["solve_time"] > 0
    assert out["params"] == PVTOLParams().as_dict()
    # below the brute-force best level of the same V (measured 0.01552 / 0.0359 = 0.43)
    bound = _brute_force_level(p_ref, _reference_lqr(make_controller("lqr").lqr_design.gain, PVTOLParams()),
                               PVTOLParams())
    assert 0.1 < cert["level"] / bound <= 1.0


@pytest.mark.parametrize("argv, words", [
    (["--algorithm", "2"], "Algorithm 2 has no polynomial form"),
    (["--algorithm", "3"], "Algorithm 3 has no polynomial form"),
    (["--algorithm", "tracking"], "tracking controller"),
    (["--algorithm", "1", "--degree", "3"], "--degree 3 is not offered"),
    (["--algorithm", "1", "--degree", "4"], "--degree 4 is not offered"),
    (["--algorithm", "1", "--solver", "mosek"], "invalid choice: 'mosek'"),
    (["--algorithm", "1", "--samples", "-1"], "--samples must be"),
    (["--algorithm", "1", "--mass", "0"], "--mass must be positive"),
    (["--algorithm", "lqr", "--poles", "-1,-1,-1,-1"], "--poles does not apply"),
])
def test_bad_input_is_one_line_and_status_2(argv, words, capsys):
    code = main(["certify", *argv])
    err = capsys.readouterr().err
    assert code == 2 and words in err
    assert err.count("\n") == 1 and "Traceback" not in err


def test_missing_cvxpy_is_one_line_and_status_2(monkeypatch, capsys):
    real = importlib.util.find_spec
    monkeypatch.setattr(cli_certify.importlib.util, "find_spec",
                        lambda name, *a: None if name == "cvxpy" else real(name, *a))
    code = main(["certify", "--algorithm", "1"])
    err = capsys.readouterr().err
    assert code == 2 and "needs cvxpy" in err and err.count("\n") == 1


def test_api_bad_input(monkeypatch):
    with pytest.raises(ValueError, match="degree 4 is not offered"):
        C.certify(make_controller(1), degree=4)
    with pytest.raises(ValueError, match="not one of"):
        C.certify(make_controller(1), solver="MOSEK")
    with pytest.raises(ValueError, match="samples must be"):
        C.certify(make_controller(1), samples=-5)
    if HAVE_CVXPY:
        with pytest.raises(ValueError, match="no polynomial form"):
            C.certify(make_controller(2))
    real = importlib.util.find_spec
    monkeypatch.setattr(sos.importlib.util, "find_spec", lambda name, *a: None if name == "cvxpy" else real(name, *a))
    with pytest.raises(ValueError, match="need cvxpy"):
        C.certify(make_controller(1))


_LOADED = """
import sys
from pvtol_design.cli.app import main
code = main(sys.argv[1:])
print(code, sorted({m.split('.')[0] for m in sys.modules} & {'control', 'sympy', 'scipy', 'cvxpy', 'numba', 'matplotlib'}))
"""


@pytest.mark.parametrize("argv", [["--algorithm", "2"], ["--algorithm", "1", "--degree", "4"]])
def test_a_refusal_loads_nothing_heavy(argv):
    import subprocess
    import sys

    proc = subprocess.run([sys.executable, "-c", _LOADED, "certify", *argv], capture_output=True, text=True, timeout=120)
    assert proc.stdout.split()[0] == "2" and proc.stdout.strip().endswith("[]"), proc.stdout
