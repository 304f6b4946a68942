"""Margins (`pvtol_design.analysis.margins`) against references that share no code with it (issue 17).

The package takes its classical margins from `control.stability_margins` (roots of the
polynomials of L(jw) after a state-space -> transfer-function conversion) and its disk
margins from `control.disk_margins` refined by `scipy.optimize.minimize_scalar`. The
references here are:

- closed forms (k / (s (s + 1) (s + 2)): GM = 6 / k at w = sqrt(2); k / s: PM = 90 deg at
  w = k, delay margin pi / (2 k); balanced disk phase 2 atan(alpha / 2));
- a brute-force frequency sweep: L(jw) evaluated with `numpy.polyval` (or a dense matrix
  solve for the hover loops) on a fine log grid, every sign change of Im L (with Re L < 0)
  and of |L| - 1 bracketed and refined by `scipy.optimize.brentq`;
- closed-loop roots: the stable gain factors are where den + k num has every root in the
  left half plane; the delay margin is where a high-order Pade model of the delay first
  gives an unstable closed loop.

Tolerances: brentq is run to xtol 1e-14 on frequencies of order 0.01-10 and the
polynomials here have coefficients within a few decades of 1, so crossings agree to ~1e-12
relative; python-control's polynomial roots of the squared-magnitude polynomial lose about
sqrt(eps) ~ 1e-8 where a root is close to double (the conditionally stable loop's near
tangencies), hence rel = 1e-7 for classical margins. Disk margins: both sides refine a
smooth minimum of alpha(w), where an error dw in w gives an error O(dw^2) in alpha, so
rel = 1e-8.
"""

from __future__ import annotations

import math

import control as ct
import numpy as np
import pytest
from scipy import optimize

from pvtol_design.analysis import margins as mg
from pvtol_design.controllers.algorithms import make_controller
from pvtol_design.model.params import INPUTS, STATES

CLASSICAL_RTOL = 1e-7  # see the module docstring
DISK_RTOL = 1e-8
GRID = np.logspace(-4, 4, 200_001)  # 25 000 points per decade: brackets every crossing here


# ---------------------------------------------------------------------------------------
# brute-force references


def _poly_response(num, den):
    def response(w):
        s = 1j * np.asarray(w, dtype=float)
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.polyval(num, s) / np.polyval(den, s)

    return response


def _crossings(response, grid=GRID):
    """Phase crossings [(gain factor 1/|L|, w)] where L is real negative, and gain crossovers
    [(signed PM deg = angle L + 180 in [-180, 180), w)], each refined by brentq."""
    values = response(grid)
    phase = []
    for i in np.flatnonzero(np.diff(np.sign(values.imag)) != 0):
        w = optimize.brentq(lambda v: response(np.array([v]))[0].imag, grid[i], grid[i + 1], xtol=1e-14)
        value = response(np.array([w]))[0]
        # a sign change of Im L through a pole on the axis (|L| -> inf) is no crossing
        if np.isfinite(value) and abs(value.imag) <= 1e-6 * abs(value) and value.real < 0:
            phase.append((1.0 / abs(value), w))
    gain = []
    for i in np.flatnonzero(np.diff(np.sign(np.abs(values) - 1.0)) != 0):
        w = optimize.brentq(lambda v: abs(response(np.array([v]))[0]) - 1.0, grid[i], grid[i + 1], xtol=1e-14)
        angle = math.degrees(np.angle(response(np.array([w]))[0]))
        gain.append((angle % 360.0 - 180.0, w))
    return phase, gain


def _peak(function, grid=GRID):
    """max over w of function(w) > 0: on the grid, then refined between the grid neighbours."""
    values = function(grid)
    i = int(np.argmax(values))
    lo, hi = grid[max(i - 1, 0)], grid[min(i + 1, grid.size - 1)]
    found = optimize.minimize_scalar(lambda lw: -function(np.array([math.exp(lw)]))[0],
                                     bounds=(math.log(lo), math.log(hi)), method="bounded",
                                     options={"xatol": 1e-12})
    return max(float(values[i]), -float(found.fun))


def _reference(response, grid=GRID):
    """Every number of `LoopMargins` from the brute-force sweep (definitions: margins docstring)."""
    phase, gain = _crossings(response, grid)
    phase = [(g, w) for g, w in phase if 1 / mg.GAIN_LIMIT < g < mg.GAIN_LIMIT]
    below = [c for c in phase if c[0] < 1]
    above = [c for c in phase if c[0] > 1]
    out = {
        "gain_low": max(below)[0] if below else 0.0,
        "gain_high": min(above)[0] if above else math.inf,
        "phase": min(abs(p) for p, _ in gain) if gain else math.inf,
        "delay": min(math.radians(p % 360.0) / w for p, w in gain) if gain else math.inf,
        "delay_frequency": min(gain, key=lambda c: math.radians(c[0] % 360.0) / c[1])[1] if gain else math.nan,
        "sensitivity_peak": _peak(lambda w: np.abs(1 / (1 + response(w))), grid),
        "alpha": 1 / _peak(lambda w: np.abs(1 / (1 + response(w)) - 0.5), grid),
        "alpha_t": 1 / _peak(lambda w: np.abs(response(w) / (1 + response(w))), grid),
    }
    return out, phase, gain


def _stable_roots(num, den, factor=1.0) -> bool:
    padded = np.zeros(len(den))
    padded[len(den) - len(num):] = num
    return bool(np.all(np.roots(np.asarray(den, float) + factor * padded).real < 0))


def _largest_root_with_delay(num, den, delay, order=10) -> float:
    """Largest real part of the closed-loop roots of L(s) e^(-s delay), the delay as a Pade model
    of `order` (order 6 and 14 agree with 10 to 1e-11 on the loops here)."""
    pade_num, pade_den = ct.pade(delay, order)
    return float(np.max(np.roots(np.polyadd(np.polymul(den, pade_den), np.polymul(num, pade_num))).real))


def _check_against_reference(margins, ref):
    for key in ("gain_low", "gain_high", "phase", "delay", "delay_frequency"):
        assert getattr(margins, key) == pytest.approx(ref[key], rel=CLASSICAL_RTOL, abs=0), key
    assert margins.sensitivity_peak == pytest.approx(ref["sensitivity_peak"], rel=DISK_RTOL)
    assert margins.disk.alpha == pytest.approx(ref["alpha"], rel=DISK_RTOL)


def _loop(num, den):
    return ct.ss(ct.tf(num, den))


# the loop families
CUBIC_DEN = [1.0, 3.0, 2.0, 0.0]  # s (s + 1) (s + 2)
# conditionally stable at k = 1.5: the closed loop is stable for gains (0, 0.045) and (1.12, 2.13)
COND_NUM = 1.5 * np.polymul([1, 3], [1, 0.15])
COND_DEN = np.polymul([1, 0], np.polymul([1, 0.2, 11], [1, 0.02, 0.065]))
# a right-half-plane zero at s = 0.2 and a resonance at 2 rad/s: three gain crossovers
RHP_NUM = 0.07 * np.polymul([-1 / 0.2, 1], [1, 4])
RHP_DEN = np.polymul([1, 0], [1, 2 * 0.14 * 2, 4])
OMEGA = np.logspace(-4, 4, 4001)  # the grid handed to the package (40 points per decade)


# ---------------------------------------------------------------------------------------
# closed forms


@pytest.mark.parametrize("k", [0.5, 1.0, 2.0, 4.0, 5.5])
def test_third_order_type_one_loop_in_closed_form(k):
    """L = k / (s (s + 1) (s + 2)): phase -180 deg at w = sqrt(2), where |L| = k / 6, so GM = 6 / k;
    |L| = 1 where u = w^2 solves u^3 + 5 u^2 + 4 u = k^2, PM = 90 - atan(w) - atan(w / 2)."""
    m = mg.loop_margins(_loop([k], CUBIC_DEN), OMEGA)
    assert m.gain_high == pytest.approx(6.0 / k, rel=1e-12)
    assert m.gain_high_frequency == pytest.approx(math.sqrt(2.0), rel=1e-12)
    assert m.gain_low == 0.0 and math.isnan(m.gain_low_frequency)
    u = max(r.real for r in np.roots([1, 5, 4, -k * k]) if abs(r.imag) < 1e-12 and r.real > 0)
    wc = math.sqrt(u)
    pm = 90.0 - math.degrees(math.atan(wc) + math.atan(wc / 2))
    assert m.crossover_frequency == pytest.approx(wc, rel=1e-10)
    assert m.phase == pytest.approx(pm, rel=1e-10)
    assert m.delay == pytest.approx(math.radians(pm) / wc, rel=1e-10)
    ref, _, _ = _reference(_poly_response([k], CUBIC_DEN))
    _check_against_reference(m, ref)
    # the gain margin is where the closed-loop roots cross: s^3 + 3 s^2 + 2 s + k g
    assert _stable_roots([k], CUBIC_DEN, m.gain_high * (1 - 1e-6))
    assert not _stable_roots([k], CUBIC_DEN, m.gain_high * (1 + 1e-6))


@pytest.mark.parametrize(("k", "a"), [(2.0, 0.0), (0.5, 0.0), (3.0, 1.0), (1.0, 0.2)])
def test_delay_margin_of_first_order_loops_in_closed_form_and_by_a_pade_delay(k, a):
    """L = k / (s + a), k > a: |L| = 1 at w = sqrt(k^2 - a^2), PM = 180 - atan(w / a) (90 at a = 0),
    delay margin PM / w; a delay just below it keeps the closed loop stable, just above it does not."""
    num, den = [k], [1.0, a]
    m = mg.loop_margins(_loop(num, den), OMEGA)
    wc = math.sqrt(k * k - a * a)
    pm = 180.0 - math.degrees(math.atan2(wc, a))
    assert m.crossover_frequency == pytest.approx(wc, rel=1e-12)
    assert m.phase == pytest.approx(pm, rel=1e-12)
    assert m.delay == pytest.approx(math.radians(pm) / wc, rel=1e-12)
    assert m.delay_frequency == pytest.approx(wc, rel=1e-12)
    assert (m.gain_low, m.gain_high) == (0.0, math.inf)  # s + a + g k: stable for every g > 0
    assert _largest_root_with_delay(num, den, m.delay * 0.99) < 0
    assert _largest_root_with_delay(num, den, m.delay * 1.01) > 0


# ---------------------------------------------------------------------------------------
# a conditionally stable loop


def _stable_gain_edges():
    """The gain factors where the closed loop changes stability, from its roots: a scan, then bisection."""
    factors = np.geomspace(1e-3, 1e3, 3001)
    flags = np.array([_stable_roots(COND_NUM, COND_DEN, g) for g in factors])
    edges = []
    for i in np.flatnonzero(flags[1:] != flags[:-1]):
        lo, hi = factors[i], factors[i + 1]
        for _ in range(80):
            mid = math.sqrt(lo * hi)
            if _stable_roots(COND_NUM, COND_DEN, mid) == flags[i]:
                lo = mid
            else:
                hi = mid
        edges.append(math.sqrt(lo * hi))
    return edges, bool(flags[0])


def test_conditionally_stable_loop_gain_range_is_the_interval_around_one():
    edges, stable_at_small_gain = _stable_gain_edges()
    # the premise: stable for small gains, unstable, stable again around 1, unstable beyond
    assert stable_at_small_gain and len(edges) == 3 and edges[0] < edges[1] < 1 < edges[2]
    ref, phase, _ = _reference(_poly_response(COND_NUM, COND_DEN))
    assert sorted(g for g, _ in phase if g < 1) == pytest.approx(edges[:2], rel=1e-9)  # two crossings below 1
    m = mg.loop_margins(_loop(COND_NUM, COND_DEN), OMEGA)
    # root locus: bisection to 80 halvings of a log bracket, so edges are good to ~1e-12
    assert m.gain_low == pytest.approx(edges[1], rel=CLASSICAL_RTOL)  # the upper of the two below 1
    assert m.gain_high == pytest.approx(edges[2], rel=CLASSICAL_RTOL)
    low_w = [w for g, w in phase if g == pytest.approx(edges[1], rel=1e-9)]
    assert m.gain_low_frequency == pytest.approx(low_w[0], rel=CLASSICAL_RTOL)
    _check_against_reference(m, ref)
    assert _stable_roots(COND_NUM, COND_DEN, 1.0)


# ---------------------------------------------------------------------------------------
# a loop with a right-half-plane zero whose delay margin is set by a negative phase margin


def test_rhp_zero_loop_delay_margin_is_set_by_the_crossover_with_negative_phase_margin():
    ref, _, gain = _reference(_poly_response(RHP_NUM, RHP_DEN))
    assert _stable_roots(RHP_NUM, RHP_DEN)
    # the premise: three crossovers; the delay margin comes from one with PM < 0 that is
    # neither the first crossover nor the one of the smallest |PM|
    delays = [math.radians(p % 360.0) / w for p, w in gain]
    worst = int(np.argmin(delays))
    assert len(gain) == 3 and gain[worst][0] < 0 and worst != 0
    assert worst != int(np.argmin([abs(p) for p, _ in gain]))
    m = mg.loop_margins(_loop(RHP_NUM, RHP_DEN), OMEGA)
    assert m.delay == pytest.approx(delays[worst], rel=CLASSICAL_RTOL)
    assert m.delay_frequency == pytest.approx(gain[worst][1], rel=CLASSICAL_RTOL)
    smallest = min(gain, key=lambda c: abs(c[0]))
    assert m.phase == pytest.approx(abs(smallest[0]), rel=CLASSICAL_RTOL)
    assert m.crossover_frequency == pytest.approx(smallest[1], rel=CLASSICAL_RTOL)
    _check_against_reference(m, ref)
    # the delay margin is the first destabilizing delay (Pade model of the delay, order 10)
    assert _largest_root_with_delay(RHP_NUM, RHP_DEN, m.delay * 0.99) < 0
    assert _largest_root_with_delay(RHP_NUM, RHP_DEN, m.delay * 1.01) > 0


# ---------------------------------------------------------------------------------------
# disk margins


@pytest.mark.parametrize(
    ("num", "den"),
    [([1.0], CUBIC_DEN), ([4.0], CUBIC_DEN), (COND_NUM, COND_DEN), (RHP_NUM, RHP_DEN), ([2.0, 1.0], [1.0, 0, 0])],
    ids=["cubic-1", "cubic-4", "conditional", "rhp-zero", "alg1-altitude"],
)
def test_disk_margins_of_each_skew_against_brute_force(num, den):
    """alpha = 1 / max |S + (skew - 1) / 2|: skew 0 -> |S - 1/2|, 1 -> |S|, -1 -> |S - 1| = |T|."""
    loop = _loop(num, den)
    response = _poly_response(num, den)
    ref, _, _ = _reference(response)
    balanced = mg.disk_margin(loop, OMEGA)
    assert balanced.alpha == pytest.approx(ref["alpha"], rel=DISK_RTOL)
    assert mg.disk_margin(loop, OMEGA, skew=1.0).alpha == pytest.approx(1 / ref["sensitivity_peak"], rel=DISK_RTOL)
    assert mg.disk_margin(loop, OMEGA, skew=-1.0).alpha == pytest.approx(ref["alpha_t"], rel=DISK_RTOL)
    # balanced disk in closed form: gains (1 - a/2) / (1 + a/2) .. (1 + a/2) / (1 - a/2), phase 2 atan(a/2)
    a = balanced.alpha
    assert balanced.gain_low == pytest.approx((1 - a / 2) / (1 + a / 2), rel=1e-12)
    assert balanced.gain_high == pytest.approx((1 + a / 2) / (1 - a / 2), rel=1e-12)
    assert balanced.phase == pytest.approx(math.degrees(2 * math.atan(a / 2)), rel=1e-12)
    # at the worst frequency a complex gain on the disk's edge puts the loop through -1:
    # f L = -1 with f = (1 + d/2) / (1 - d/2), |d| = alpha
    factor = -1 / response(np.array([balanced.frequency]))[0]
    assert abs(2 * (factor - 1) / (factor + 1)) == pytest.approx(a, rel=1e-6)  # w to xatol 1e-10 in log w


def test_multiloop_disk_margin_of_a_coupled_two_by_two_loop_by_brute_force():
    """mu of S - I/2 for two complex scalar blocks, maximized over w (D-scaling by brute force)."""
    # P = C (sI - A)^-1 B with coupling both ways; the nominal loop eig(A - B C) is stable
    a = np.diag([-1.0, -2.0, -3.0, -0.1])
    b = np.array([[1.0, 0.0], [0.0, 0.4], [0.0, 1.0], [1.0, 0.5]])
    c = np.array([[1.0, 0.3, 0.0, 0.2], [-0.3, 1.0, 2.0, 0.0]])
    assert np.all(np.linalg.eigvals(a - b @ c).real < 0)
    plant = ct.ss(a, b, c, 0)
    omega = np.logspace(-3, 3, 1201)
    result = mg.multiloop_disk_margin(plant, omega)
    grid = np.logspace(-3, 3, 3001)
    response = np.moveaxis(np.asarray(plant(1j * grid)), -1, 0)
    sens = np.linalg.inv(np.eye(2) + response) - 0.5 * np.eye(2)

    def mu(m):
        return optimize.minimize_scalar(
            lambda logd: np.linalg.norm(np.diag([math.exp(logd), 1]) @ m @ np.diag([math.exp(-logd), 1]), 2),
            bounds=(-15, 15), method="bounded", options={"xatol": 1e-10}).fun

    values = np.array([mu(m) for m in sens[::10]])  # coarse first, then every point near the peak
    i = 10 * int(np.argmax(values))
    fine = max(mu(m) for m in sens[max(i - 10, 0): i + 11])
    # a 3001-point grid: the peak of a smooth mu(w) is found to O(dw^2) ~ 1e-5 relative
    assert result.alpha == pytest.approx(1 / fine, rel=1e-4)
    assert result.alpha <= 1 / fine * (1 + 1e-9)  # the package refines: at least as bad as any grid point


# ---------------------------------------------------------------------------------------
# the hover loops broken at the plant outputs, broken by hand


def _broken_loop_polynomials(big_a, big_b, out):
    """L = -(out (sI - A)^-1 b) as numerator and denominator polynomials, by the matrix
    determinant lemma: det(sI - A - b out) = det(sI - A) (1 - out (sI - A)^-1 b), so
    L = (det(sI - A - b out) - det(sI - A)) / det(sI - A) (1 + L is the closed loop over
    the open loop, as it must be)."""
    den = np.poly(big_a)
    num = np.poly(big_a + big_b @ out) - den
    return np.trim_zeros(num, "f"), den


def _output_loop(loop: mg.HoverLoop, channel: int):
    """L_i of the loop broken at measured state `channel`, from the matrices by hand.

    Plant x' = A x + B u (C = I); controller xc' = Ac xc + Bc y, u = Cc xc + Dc y. The sensor
    of state i is cut: y = E x + e_i v (E = I without e_i e_i'), and the returned signal is
    x_i. The loop gain with the package's sign (negative feedback, S = 1 / (1 + L)) is
    L_i = -(transfer v -> x_i), since closing v = x_i restores the loop.
    """
    a, b = loop.plant.A, loop.plant.B
    c = loop.controller
    n, nc = a.shape[0], c.nstates
    e_i = np.zeros((n, 1))
    e_i[channel] = 1.0
    cut = np.eye(n) - e_i @ e_i.T
    ac = c.A if nc else np.zeros((0, 0))
    bc, cc, dc = (c.B, c.C, c.D) if nc else (np.zeros((0, n)), np.zeros((2, 0)), c.D)
    big_a = np.block([[a + b @ dc @ cut, b @ cc], [bc @ cut, ac]])
    big_b = np.vstack([b @ dc @ e_i, bc @ e_i])
    out = np.hstack([e_i.T, np.zeros((1, nc))])
    return _broken_loop_polynomials(big_a, big_b, out)


def _input_loop(loop: mg.HoverLoop, channel: int):
    """L_j of the loop broken at plant input `channel`: u = K(s) x, the plant driven by u with
    u_j replaced by v, the returned signal u_j; L_j = -(transfer v -> u_j)."""
    a, b, c = loop.plant.A, loop.plant.B, loop.controller
    e_j = np.zeros((2, 1))
    e_j[channel] = 1.0
    cut = np.eye(2) - e_j @ e_j.T
    nc = c.nstates
    ac, bc, cc = (c.A, c.B, c.C) if nc else (np.zeros((0, 0)), np.zeros((0, 6)), np.zeros((2, 0)))
    big_a = np.block([[a + b @ cut @ c.D, b @ cut @ cc], [bc, ac]])
    big_b = np.vstack([b @ e_j, np.zeros((nc, 1))])
    out = e_j.T @ np.hstack([c.D, cc])
    return _broken_loop_polynomials(big_a, big_b, out)


def _dense_like(omega):
    """40 001 points over the package's frequency range: Ms is a supremum over that range, and
    for loops whose |S| tends to 1 as w -> inf it is reached at the range's end."""
    grid = np.logspace(math.log10(omega[0]), math.log10(omega[-1]), 40_001)
    grid[1:-1] *= 1 + 1e-9  # off w = 1 exactly: a broken loop can have poles at +-j (Algorithm 1 at ydot)
    return grid


@pytest.fixture(scope="module")
def hover_results():
    controllers = {key: make_controller(key) for key in (1, 3, "lqr")}
    controllers["tracking"] = mg.hover_tracking_controller()
    return {key: mg.hover_margins(c) for key, c in controllers.items()}


@pytest.mark.parametrize("key", [1, 3, "lqr", "tracking"])
def test_output_loop_margins_against_a_hand_built_loop_break(key, hover_results):
    result = hover_results[key]
    assert result.stable and [m.channel for m in result.outputs] == list(STATES)
    grid = _dense_like(mg.frequency_grid(result.closed_loop_poles))
    for channel, margins in enumerate(result.outputs):
        num, den = _output_loop(result.loop, channel)
        if num.size == 0 or np.max(np.abs(num)) < 1e-12 * np.max(np.abs(den)):  # this state is not fed back
            assert (margins.gain_low, margins.gain_high, margins.phase) == (0.0, math.inf, math.inf)
            continue
        # the linearization is a central difference good to ~1e-10 (margins.LINEARIZATION_STEP)
        # and both sides use the same matrices, so the classical tolerance stands
        _check_against_reference(margins, _reference(_poly_response(num, den), grid)[0])


@pytest.mark.parametrize("key", [1, 3, "lqr", "tracking"])
def test_input_loop_margins_against_a_hand_built_loop_break(key, hover_results):
    result = hover_results[key]
    grid = _dense_like(mg.frequency_grid(result.closed_loop_poles))
    for channel, margins in enumerate(result.inputs):
        assert margins.channel == INPUTS[channel]
        num, den = _input_loop(result.loop, channel)
        _check_against_reference(margins, _reference(_poly_response(num, den), grid)[0])


@pytest.mark.parametrize("skew", [-1.0, -0.5, 0.0, 0.5, 1.0])
@pytest.mark.parametrize("alpha", [0.1, 0.5, 0.9])
def test_disk_range_is_the_extent_of_the_disk_of_gain_factors(alpha, skew):
    """The disk of skew s and size alpha is the image of |d| <= alpha under
    f(d) = (1 + (1 - s) d / 2) / (1 - (1 + s) d / 2); a circle symmetric about the real axis,
    so its real intercepts are the extremes of Re f on |d| = alpha, and the largest pure phase
    is |arg f| where the boundary meets |f| = 1. Sampled at 200 001 angles (0 and pi exact)."""
    angle = np.linspace(0.0, 2 * np.pi, 200_001)

    def image(phi):
        d = alpha * np.exp(1j * np.asarray(phi))
        return (1 + (1 - skew) * d / 2) / (1 - (1 + skew) * d / 2)

    edge = image(angle)
    low, high, phase = mg.disk_range(alpha, skew)
    assert low == pytest.approx(edge.real.min(), rel=1e-12)
    assert high == pytest.approx(edge.real.max(), rel=1e-12)
    unit = [optimize.brentq(lambda p: abs(image(p)) - 1, angle[i], angle[i + 1], xtol=1e-15)
            for i in np.flatnonzero(np.diff(np.sign(np.abs(edge) - 1)) != 0)]
    assert phase == pytest.approx(max(abs(math.degrees(np.angle(image(p)))) for p in unit), rel=1e-9)
