"""The certified set against the simulated basin, and the design for the largest proved region
(issue 19, items 3 and 4: pvtol_design.analysis.certify, `certify --basin / --plot / --optimize`).

References, none of them the code under test:
- closed forms: the area pi level / sqrt(det M) of a 2-D slice (M the 2x2 block of P, taken
  here by explicit index), the volume pi^3/6 r^6 of a 6-D ball and prod(semi-axes) pi^3/6 of
  an axis-aligned ellipsoid, exp(-t) of a linear loop, expm(A T) of a linear loop;
- points counted on a fine grid (area) and seeded uniform samples (volume), compared with the
  closed forms within their error bounds;
- the basin's own numba RK45 runs against a plain RK4 loop (`converged_mask`) on the exact
  nonlinear model, and the certified ellipse against a fine basin grid over it (no state in
  the certified set may be one the basin calls diverged or undecided).
"""

from __future__ import annotations

import importlib.util
import json
import math
import warnings
from types import SimpleNamespace

import numpy as np
import pytest
from scipy.linalg import expm

from pvtol_design.analysis import certify as C
from pvtol_design.cli.app import main
from pvtol_design.controllers.algorithms import make_controller

HAVE_CVXPY = importlib.util.find_spec("cvxpy") is not None
needs_cvxpy = pytest.mark.skipif(not HAVE_CVXPY, reason="cvxpy is not installed")

#: error index of each state name, written out here (not the module's table)
INDEX = {"x": 0, "xdot": 1, "y": 2, "ydot": 3, "theta": 4, "thetadot": 5}


def _random_spd(seed: int, cond: float = 50.0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    q, _ = np.linalg.qr(rng.standard_normal((6, 6)))
    return q @ np.diag(np.geomspace(1.0, cond, 6)) @ q.T


# --- slices: exact ellipses ----------------------------------------------------------------

@pytest.mark.parametrize("names", [("x", "theta"), ("y", "ydot"), ("theta", "x"), ("xdot", "thetadot")])
def test_slice_ellipse_area_boundary_and_box(names):
    p_mat, level = _random_spd(4), 0.37
    ell = C.slice_ellipse(p_mat, level, names)
    i, j = INDEX[names[0]], INDEX[names[1]]
    m = np.array([[p_mat[i, i], p_mat[i, j]], [p_mat[j, i], p_mat[j, j]]])
    # closed form; cond(M) <= 50: eigvalsh and det agree to ~1e-14 relative, 1e-12 is safe
    assert ell.area == pytest.approx(math.pi * level / math.sqrt(np.linalg.det(m)), rel=1e-12)
    # the contour lies on {V = level} of the full 6-D V with the other errors at 0
    u, v = ell.contour(20001)
    e = np.zeros((6, u.size))
    e[i], e[j] = u, v
    np.testing.assert_allclose(np.einsum("ij,ik,kj->j", e, p_mat, e), level, rtol=1e-12)
    # bounding box: the contour's extreme (20001 points: angle step 3e-4, relative error
    # of the sampled maximum ~ step^2 / 2 = 5e-8 < 1e-6)
    np.testing.assert_allclose([np.max(np.abs(u)), np.max(np.abs(v))], ell.half_widths, rtol=1e-6)
    # area by counting points of a 1601 x 1601 grid over the box: the error is at most the
    # cells the boundary crosses, ~ perimeter / cell side of them (~4 x 1601 / 1601^2 ~ 3e-3)
    hu, hv = ell.half_widths
    gu, gv = np.meshgrid(np.linspace(-hu, hu, 1601), np.linspace(-hv, hv, 1601), indexing="ij")
    counted = np.sum(ell.contains(gu, gv)) * (2 * hu / 1600) * (2 * hv / 1600)
    assert counted == pytest.approx(ell.area, rel=3e-3)


def test_slice_bad_names():
    with pytest.raises(ValueError, match="unknown state 'z'"):
        C.slice_ellipse(np.eye(6), 1.0, ("x", "z"))
    with pytest.raises(ValueError, match="names x twice"):
        C.slice_ellipse(np.eye(6), 1.0, ("x", "x"))


# --- volumes -------------------------------------------------------------------------------

def test_ellipsoid_volume_closed_forms():
    r = 0.3
    assert C.ellipsoid_volume(np.eye(6) / r**2, 1.0) == pytest.approx(math.pi**3 / 6 * r**6, rel=1e-13)
    axes = np.array([0.1, 0.2, 0.3, 0.05, 0.4, 0.7])
    level = 2.5  # {e' diag(1/a^2) e <= level}: semi-axes a sqrt(level)
    vol = C.ellipsoid_volume(np.diag(1 / axes**2), level)
    assert vol == pytest.approx(math.pi**3 / 6 * np.prod(axes * math.sqrt(level)), rel=1e-13)


@pytest.mark.parametrize("seed", [4, 9])
def test_monte_carlo_volume_within_its_standard_error(seed):
    p_mat = _random_spd(seed, cond=8.0)
    level = 1.0
    half = np.sqrt(level * np.diag(np.linalg.inv(p_mat)))
    box = tuple(1.3 * half)
    cert = SimpleNamespace(p_matrix=p_mat, level=level)
    res = C.box_volume(cert, None, box, samples=400_000, flights=0, seed=seed)
    assert res.closed_form == pytest.approx(C.ellipsoid_volume(p_mat, level), rel=1e-14)
    # seeded: a 4-sigma band (a binomial share of ~0.05 .. 0.2 with 4e5 samples)
    assert abs(res.volume - res.closed_form) <= 4 * res.std_error
    assert res.std_error > 0 and res.volume == pytest.approx(res.box_volume * res.certified_share)
    # one axis of the box cut to 0.8 of the ellipsoid's half-width: no closed form (it does not hold the set)
    cut = np.array(box)
    cut[seed % 6] = 0.8 * half[seed % 6]
    assert C.box_volume(cert, None, tuple(cut), samples=1000, flights=0).closed_form is None


def test_monte_carlo_volume_of_a_box_inside_the_set():
    cert = SimpleNamespace(p_matrix=np.eye(6), level=10.0)  # ball of radius 3.16 holds the box 1^6 (corner 2.45)
    res = C.box_volume(cert, None, (1.0,) * 6, samples=10_000, flights=0)
    assert res.certified_share == 1.0 and res.volume == pytest.approx(64.0) and res.closed_form is None
    with pytest.raises(ValueError, match="6 positive half-widths"):
        C.box_volume(cert, None, (1.0,) * 5, samples=10, flights=0)


# --- the RK4 classifier and the settling time on linear loops ------------------------------

def _linear(a_mat):
    return SimpleNamespace(rhs=lambda e: a_mat @ e)


def test_converged_mask_against_the_matrix_exponential():
    rng = np.random.default_rng(3)
    a_mat = np.diag([-0.3, -0.5, -0.4, -1.0, -2.0, -0.6]) + np.triu(rng.standard_normal((6, 6)) * 0.2, 1)
    a_mat[4, 4] = -0.35
    start = rng.uniform(-1, 1, (6, 600)) * np.array([[1], [1], [1], [1], [0.1], [1]]) * 10 ** rng.uniform(-1, 2, 600)
    t_final = 30.0
    final = expm(a_mat * t_final) @ start
    peak = np.max(np.abs(final), axis=0)
    # |theta| > pi at any step is the tumbling stop: the exact trajectory on the RK4 grid
    step, traj, theta_peak = expm(a_mat * 0.01), start.copy(), np.abs(start[4])
    for _ in range(3000):
        traj = step @ traj
        theta_peak = np.maximum(theta_peak, np.abs(traj[4]))
    tumbles = theta_peak > np.pi
    # 5 % away from the tolerance and from pi: RK4's error (~1e-9) cannot flip them
    clear = (np.abs(np.log(peak / 1e-3)) > 0.05) & (np.abs(np.log(theta_peak / np.pi)) > 0.05)
    ref = (peak <= 1e-3) & ~tumbles
    got = C.converged_mask(_linear(a_mat), start, t_final=t_final)
    assert 50 < np.sum(ref & clear) < np.sum(clear) - 50  # both outcomes present
    np.testing.assert_array_equal(got[clear], ref[clear])


def test_converged_mask_stops_tumbling_and_growing_runs():
    grow = _linear(np.diag([0.5, -1, -1, -1, -1, -1]))
    assert not C.converged_mask(grow, np.array([[1e-3], [0], [0], [0], [0], [0]]), t_final=30.0)[0]
    spin = SimpleNamespace(rhs=lambda e: np.vstack([-e[:4], e[5:6], np.full((1, e.shape[1]), 1.0)]))
    # theta'' = 1 from rest: theta = t^2 / 2 passes pi at t = 2.5 s, so the run stops diverged
    assert not C.converged_mask(spin, np.zeros((6, 1)), t_final=30.0)[0]


def test_settling_time_of_a_first_order_decay():
    # x(t) = exp(-t): 2 % settling at ln 50 = 3.912 s, read on a 0.01 s grid
    assert C.settling_time(_linear(-np.eye(6))) == pytest.approx(math.log(50.0), abs=0.011)


# --- the real certificates against the simulated basin -------------------------------------

@pytest.fixture(scope="module", params=["1", "lqr"])
def certified(request):
    ctrl = make_controller(1 if request.param == "1" else "lqr")
    with warnings.catch_warnings():  # cvxpy's "solution may be inaccurate" at the bisection's infeasible levels
        warnings.filterwarnings("ignore", "Solution may be inaccurate")
        return ctrl, C.certify(ctrl, check=False)


@needs_cvxpy
@pytest.mark.slow
@pytest.mark.parametrize("slice_name", ["x-theta", "y-ydot"])
def test_no_state_inside_the_certificate_is_diverged(certified, slice_name):
    ctrl, cert = certified
    comp = C.compare_slice(cert, ctrl, slice_name=slice_name, grid=(40, 40), zoom_grid=(61, 61), progress=False)
    # the zoom grid puts ~area / cell of its points inside (a boundary-cell error of a few %)
    zoom_cell = np.ptp(comp.zoom.values[0]) / 60 * np.ptp(comp.zoom.values[1]) / 60
    assert comp.inside_points >= 0.9 * comp.certified_area / zoom_cell > 500
    assert comp.inside_diverged == 0 and comp.inside_not_converged == 0
    assert comp.share == pytest.approx(comp.certified_area / comp.converged_area)
    # the zoom is centred on hover: y = y_d = 1, every other state 0
    centre = [np.mean(v) for v in comp.zoom.values]
    np.testing.assert_allclose(centre, [1.0 if n == "y" else 0.0 for n in C.BASIN_SLICES[slice_name][0]], atol=1e-12)
    names, _ = C.BASIN_SLICES[slice_name]
    i, j = INDEX[names[0]], INDEX[names[1]]
    m = cert.p_matrix[np.ix_([i, j], [i, j])]
    assert comp.certified_area == pytest.approx(math.pi * cert.level / math.sqrt(np.linalg.det(m)), rel=1e-12)
    # the basin's converged area against a plain RK4 classification of the same grid on the
    # exact loop (other errors at hover): they may differ only on cells at the basin's edge
    u, v = np.meshgrid(comp.basin.values[0] - (1.0 if names[0] == "y" else 0.0), comp.basin.values[1], indexing="ij")
    start = np.zeros((6, u.size))
    start[i], start[j] = u.ravel(), v.ravel()
    ref = C.converged_mask(C.polynomial_loop(ctrl), start).reshape(u.shape)
    basin_conv = comp.basin.outcome == 0
    assert np.mean(ref == basin_conv) >= 0.98
    cell = np.ptp(comp.basin.values[0]) / 39 * np.ptp(comp.basin.values[1]) / 39
    assert comp.converged_area == pytest.approx(np.sum(basin_conv) * cell, rel=1e-12)
    assert abs(comp.converged_area - np.sum(ref) * cell) <= 0.03 * comp.converged_area


@needs_cvxpy
@pytest.mark.slow
def test_certified_volume_in_the_stated_box(certified):
    ctrl, cert = certified
    res = C.box_volume(cert, C.polynomial_loop(ctrl), samples=10**6, flights=300)
    assert res.closed_form is not None  # the stated box holds the paper designs' certified sets
    assert abs(res.volume - res.closed_form) <= 4 * res.std_error
    assert res.converged_share >= res.certified_share  # the box is small: nearly every state converges


# --- the command line ----------------------------------------------------------------------

@pytest.mark.parametrize("argv, words", [
    (["--algorithm", "lqr", "--optimize"], "--optimize searches Algorithm 1's poles"),
    (["--algorithm", "1", "--optimize", "--poles", "-2,-2,-2,-2"], "--optimize chooses the poles itself"),
    (["--algorithm", "1", "--plot", "map.txt"], "--plot"),
])
def test_bad_input_is_one_line_and_status_2(argv, words, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code = main(["certify", *argv])
    err = capsys.readouterr().err
    assert code == 2 and words in err and err.count("\n") == 1 and "Traceback" not in err
    assert list(tmp_path.iterdir()) == []


@needs_cvxpy
@pytest.mark.slow
@pytest.mark.filterwarnings("ignore:Solution may be inaccurate")
def test_certify_plot_and_json(tmp_path, capsys):
    path = tmp_path / "alg1.png"
    code = main(["certify", "--algorithm", "1", "--samples", "2000", "--runs", "5", "--plot", str(path), "--json"])
    out = json.loads(capsys.readouterr().out)
    assert code == 0 and path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert [p.name for p in tmp_path.iterdir()] == ["alg1.png"]  # no temporary file left
    # P rebuilt from the JSON terms, the slice area from it in closed form
    p_mat = np.zeros((6, 6))
    for coef, exps in out["certificate"]["terms"]:
        idx = [k for k, n in enumerate(exps) for _ in range(n)]
        p_mat[idx[0], idx[1]] += coef / (1 if idx[0] == idx[1] else 2)
        p_mat[idx[1], idx[0]] += 0 if idx[0] == idx[1] else coef / 2
    level = out["certificate"]["level"]
    for item in out["basin"]["slices"]:
        i, j = (INDEX[n] for n in item["states"])
        m = p_mat[np.ix_([i, j], [i, j])]
        assert item["certified_area"] == pytest.approx(math.pi * level / math.sqrt(np.linalg.det(m)), rel=1e-9)
        assert item["inside_diverged"] == 0 and item["inside_not_converged"] == 0 and item["inside_points"] > 500
    vol = out["basin"]["volume"]
    assert vol["closed_form"] == pytest.approx(math.pi**3 / 6 / math.sqrt(np.linalg.det(p_mat / level)), rel=1e-9)


# --- item 4: the design for the largest proved region --------------------------------------

@needs_cvxpy
@pytest.mark.slow
@pytest.mark.filterwarnings("ignore:Solution may be inaccurate")
def test_the_best_design_is_proved_and_at_least_the_papers():
    search = C.optimize_poles(grid=(1.0, 1.5), samples=100_000, runs=100)
    assert {c.poles for c in search.candidates} == {(-1.0, -1.0, -1.0, -1.0), (-1.0, -1.0, -1.5, -1.5),
                                                    (-1.5, -1.5, -1.5, -1.5)}
    paper, best = search.paper, search.best
    assert paper.poles == (-1.0, -1.0, -1.0, -1.0) and paper.certificate.proved
    assert best.certificate.proved and best.certificate.falsification.violations == 0
    assert best.volume >= paper.volume
    # the certified loop is the design named: its hover poles are the theta-x chain's four and
    # the altitude loop's (-1, -1 of the paper's y gains: s^2 + 2 s + 1)
    # (compared as characteristic polynomials: a quadruple root moves by eps^(1/4) ~ 1e-4, the
    # coefficients only by ~1e-13 of the largest)
    for d in (paper, best):
        np.testing.assert_allclose(np.real(np.poly(d.loop_poles)), np.poly([*d.poles, -1.0, -1.0]), rtol=1e-9, atol=1e-9)
    # every volume from the semi-axes of its ellipsoid (eigenvalues, not the determinant)
    for d in (paper, best):
        semi = np.sqrt(d.certificate.level / np.linalg.eigvalsh(d.certificate.p_matrix))
        assert d.volume == pytest.approx(math.pi**3 / 6 * np.prod(semi), rel=1e-10)
    # the best is the largest candidate (its check passes here), or the paper's if none is larger
    top = max(search.candidates, key=lambda c: c.volume)
    assert best.poles == (top.poles if top.volume > paper.volume else paper.poles)
