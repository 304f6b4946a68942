"""Margins about hover (`pvtol_design.analysis.margins`) against independent facts (issue 11, item 1).

- the plant's linearization by `control.linearize` is the exact Jacobian of eqs 1-3;
- Algorithm 1's loops, derived by hand from the theta-x model (eqs 19-25) and the altitude
  loop (eq 18), give the margins the module reports, and their return differences are
  det A_CL / s^4 and (s^2 + y_kd s + y_kp) / s^2;
- the LQR (Q = I, R = I) has the classical guarantee: |1 + L| >= 1, so gain margin
  [1/2, inf) and phase margin >= 60 degrees in each input (Kalman's return-difference
  inequality), on the full six-state loop;
- the stable gain interval is the interval of gains at which the closed-loop eigenvalues
  cross the imaginary axis;
- the structured singular value is the D-scaled bound, found here by brute force.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys

import control as ct
import numpy as np
import pytest
from scipy import optimize

from pvtol_design.analysis import margins as mg
from pvtol_design.cli import app as cli
from pvtol_design.cli import margins as _margins_cli  # noqa: F401  (registers the subcommand)
from pvtol_design.controllers.algorithms import make_controller
from pvtol_design.controllers.design import place_gains
from pvtol_design.model import numeric
from pvtol_design.model.params import PVTOLParams

PHYSICAL = PVTOLParams(mass=2.0, gravity=9.81, inertia=0.5, arm_length=0.3)
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def paper_margins():
    """hover_margins of every controller at the paper's defaults, computed once."""
    controllers = {key: make_controller(key) for key in (1, 2, 3, "lqr")}
    controllers["tracking"] = mg.hover_tracking_controller()
    return {key: mg.hover_margins(c) for key, c in controllers.items()}


def _response(system, omega):
    return np.asarray(system(1j * np.asarray(omega)), dtype=complex).reshape(-1)


# ---------------------------------------------------------------------------------------
# linearization


@pytest.mark.parametrize("params", [PVTOLParams(), PHYSICAL], ids=["paper", "physical"])
def test_plant_linearization_by_control_linearize_is_the_exact_hover_jacobian(params):
    loop = mg.hover_loop(make_controller(1, params=params), params=params, y_d=3.0)
    a_exact, b_exact = numeric.hover_linearization(params)
    scale = max(1.0, np.abs(a_exact).max(), np.abs(b_exact).max())
    np.testing.assert_allclose(loop.plant.A, a_exact, rtol=0, atol=1e-9 * scale)
    np.testing.assert_allclose(loop.plant.B, b_exact, rtol=0, atol=1e-9 * scale)
    np.testing.assert_allclose(loop.plant.C, np.eye(6), rtol=0, atol=1e-9)  # (y_d + h - (y_d - h)) / 2h rounds
    np.testing.assert_array_equal(loop.plant.D, np.zeros((6, 2)))


@pytest.mark.parametrize("params", [PVTOLParams(), PHYSICAL], ids=["paper", "physical"])
def test_algorithm1_controller_linearization_is_eq16_linearized_about_hover(params):
    gains = place_gains([-1, -2, -1 + 1j, -1 - 1j], params)
    k1, k2, k3, k4 = gains.as_tuple()
    loop = mg.hover_loop(make_controller(1, params=params, gains=gains), params=params)
    m, g, arm = params.mass, params.gravity, params.arm_length
    # f = m g + m (-y_kd ydot - y_kp (y - y_d)); tau = l (m g theta - u1), u1 = k . (theta, thetadot, x, xdot)
    expected = np.array([[0, 0, -m * 1.0, -m * 2.0, 0, 0], [-arm * k3, -arm * k4, 0, 0, arm * (m * g - k1), -arm * k2]])
    np.testing.assert_allclose(loop.controller.D, expected, rtol=0, atol=1e-8 * np.abs(expected).max())
    assert loop.controller.nstates == 0


def test_a_controller_whose_law_is_not_finite_at_hover_cannot_be_linearized():
    bad = ct.nlsys(None, lambda t, x, u, p: np.array([np.nan, 0.0]), name="bad",
                   inputs=["x", "xdot", "y", "ydot", "theta", "thetadot", "y_d"], outputs=["f", "tau"])
    with pytest.raises(ValueError, match="cannot be linearized at hover"):
        mg.hover_loop(bad)
    wrong = ct.nlsys(None, lambda t, x, u, p: u[:2], name="wrong", inputs=["a", "b"], outputs=["f", "tau"])
    with pytest.raises(ValueError, match="must have inputs"):
        mg.hover_loop(wrong)


# ---------------------------------------------------------------------------------------
# Algorithm 1 by hand (eqs 18-25)


def _hand_loops(params, poles):
    """L_f and L_tau of Algorithm 1 at the plant inputs, from the theta-x model (eqs 19-22).

    theta-x model: z' = A z + B u1, z = (theta, thetadot, x, xdot). Near hover eq 16 gives
    tau = l (m g theta - u1), so the plant seen from tau is z' = (A + m g B e_theta') z - (B / l) tau,
    and the controller returns tau_c = -l (k - m g e_theta) . z: L_tau = -tau_c / tau =
    -(k - m g e_theta) (sI - A - m g B e_theta')^-1 B. The altitude loop (eq 18):
    y'' = delta f / m, f_c = -m (y_kd s + y_kp) y, so L_f = (y_kd s + y_kp) / s^2.
    """
    a_mat, b_mat = numeric.theta_x_matrices(params)
    k = place_gains(poles, params).as_array().reshape(1, 4)
    e_theta = np.array([[1.0, 0.0, 0.0, 0.0]])
    weight = params.weight
    tau_loop = ct.ss(a_mat + weight * b_mat @ e_theta, b_mat, -(k - weight * e_theta), 0)
    f_loop = ct.tf([2.0, 1.0], [1.0, 0.0, 0.0])
    return f_loop, tau_loop


def _hand_margins(loop, omega):
    """Crossings of a SISO loop found by brentq on its frequency response (no python-control margins)."""
    resp = _response(loop, omega)
    gains, crossovers = [], []
    for i in np.flatnonzero(np.diff(np.sign(resp.imag)) != 0):
        w = optimize.brentq(lambda w: _response(loop, [w])[0].imag, omega[i], omega[i + 1], xtol=1e-14)
        value = _response(loop, [w])[0]
        if value.real < 0:
            gains.append((1 / abs(value), w))
    for i in np.flatnonzero(np.diff(np.sign(np.abs(resp) - 1)) != 0):
        w = optimize.brentq(lambda w: abs(_response(loop, [w])[0]) - 1, omega[i], omega[i + 1], xtol=1e-14)
        crossovers.append((180 + math.degrees(np.angle(_response(loop, [w])[0])), w))
    sens = np.abs(1 / (1 + resp) - 0.5)
    alpha = 1 / sens.max()
    return gains, crossovers, alpha


@pytest.mark.parametrize(
    ("params", "poles"),
    [(PVTOLParams(), (-1, -1, -1, -1)), (PHYSICAL, (-2, -2, -1, -1)), (PHYSICAL, (-1 + 1j, -1 - 1j, -3, -0.5))],
    ids=["paper", "physical", "complex-poles"],
)
def test_algorithm1_input_loops_match_the_hand_derivation_from_the_theta_x_model(params, poles):
    result = mg.hover_margins(make_controller(1, params=params, poles=poles), params=params)
    loop = mg.hover_loop(make_controller(1, params=params, poles=poles), params=params)
    f_hand, tau_hand = _hand_loops(params, poles)
    omega = np.logspace(-3, 3, 4001)
    at_inputs = loop.loop_at_inputs()
    for k, hand in enumerate((f_hand, tau_hand)):
        ours = _response(mg.loop_at_a_time(at_inputs, k), omega)
        np.testing.assert_allclose(ours, _response(hand, omega), rtol=1e-7)
    # the return difference 1 + L_tau is det A_CL(s) / s^4 = prod(s - p_i) / s^4 (eqs 24-25)
    s = 1j * omega
    np.testing.assert_allclose(1 + _response(tau_hand, omega), np.prod([s - p for p in poles], axis=0) / s**4, rtol=1e-9)

    for margins, hand in zip(result.inputs, (f_hand, tau_hand), strict=False):
        gains, crossovers, alpha = _hand_margins(hand, omega)
        below = [g for g in gains if g[0] < 1]
        above = [g for g in gains if g[0] > 1]
        assert margins.gain_low == pytest.approx(max(below)[0] if below else 0.0, rel=1e-6)
        assert margins.gain_high == pytest.approx(min(above)[0] if above else math.inf, rel=1e-6)
        phase, wgc = min(crossovers, key=lambda c: abs(c[0]))
        assert margins.phase == pytest.approx(abs(phase), rel=1e-6)
        assert margins.crossover_frequency == pytest.approx(wgc, rel=1e-6)
        delay = min(math.radians(p % 360) / w for p, w in crossovers)
        assert margins.delay == pytest.approx(delay, rel=1e-6)
        assert margins.disk.alpha == pytest.approx(alpha, rel=1e-4)  # grid maximum vs refined maximum
        assert margins.disk.alpha <= alpha * (1 + 1e-9)  # the refined worst case is at least as bad


def test_algorithm1_paper_margins_in_closed_form(paper_margins):
    """Poles at -1, m g = I = l = 1: L_f = (2 s + 1) / s^2 and L_tau = ((s + 1)^4 - s^4) / s^4."""
    f, tau = paper_margins[1].inputs
    wc = math.sqrt(2 + math.sqrt(5))  # |2 j w + 1| = w^2
    assert f.crossover_frequency == pytest.approx(wc, rel=1e-10)
    assert f.phase == pytest.approx(math.degrees(math.atan(2 * wc)), rel=1e-9)
    assert f.delay == pytest.approx(math.atan(2 * wc) / wc, rel=1e-9)
    assert (f.gain_low, f.gain_high) == (0.0, math.inf)  # s^2 + 2 k s + k is stable for every k > 0
    assert tau.gain_low == pytest.approx(0.2, rel=1e-9)  # L_tau(j) = ((1 + j)^4 - 1) / 1 = -5
    assert tau.gain_low_frequency == pytest.approx(1.0, rel=1e-9)
    assert tau.gain_high == math.inf
    # L_f: |S - 1/2| = |(s^2 - 2 s - 1) / (2 (s + 1)^2)|, largest at w = 1: 1 / sqrt(2), alpha = sqrt(2)
    assert f.disk.alpha == pytest.approx(math.sqrt(2), rel=1e-9)
    assert f.disk.frequency == pytest.approx(1.0, rel=1e-4)


def test_algorithm1_input_margins_depend_only_on_the_poles_when_the_model_is_the_plant(paper_margins):
    """1 + L_tau = prod(s - p) / s^4 and 1 + L_f = (s^2 + 2 s + 1) / s^2 for any m, g, I, l."""
    other = mg.hover_margins(make_controller(1, params=PHYSICAL), params=PHYSICAL)
    for ours, paper in zip(other.inputs, paper_margins[1].inputs, strict=False):
        for key in ("gain_low", "phase", "crossover_frequency", "delay", "sensitivity_peak"):
            assert getattr(ours, key) == pytest.approx(getattr(paper, key), rel=1e-6)
        assert ours.disk.alpha == pytest.approx(paper.disk.alpha, rel=1e-6)


def _broken_at_tau(a_mat, b_mat, gain):
    """L_tau = -K_tau (sI - A - B_f K_f)^-1 B_tau: the loop u = gain x broken at tau, f closed."""
    closed = a_mat + b_mat[:, [0]] @ gain[[0], :]
    return ct.ss(closed, b_mat[:, [1]], -gain[[1], :], 0)


def test_margins_respond_to_the_poles_and_to_a_plant_model_mismatch(paper_margins):
    omega = np.logspace(-3, 3, 4001)
    faster = mg.hover_margins(make_controller(1, poles=(-2, -2, -1, -1)))
    _, tau_hand = _hand_loops(PVTOLParams(), (-2, -2, -1, -1))  # 1 + L_tau = (s + 2)^2 (s + 1)^2 / s^4
    gains, crossovers, _ = _hand_margins(tau_hand, omega)
    assert faster.inputs[1].gain_low == pytest.approx(max(g for g, _ in gains if g < 1), rel=1e-6)
    phase, wgc = min(crossovers, key=lambda c: abs(c[0]))
    assert faster.inputs[1].crossover_frequency == pytest.approx(wgc, rel=1e-6)
    assert faster.inputs[1].phase == pytest.approx(abs(phase), rel=1e-6)
    assert faster.inputs[1].gain_low != pytest.approx(paper_margins[1].inputs[1].gain_low, rel=1e-3)

    plant = PVTOLParams(mass=1.2)
    heavier = mg.hover_margins(make_controller(1), params=plant)  # controller designed for m = 1
    assert heavier.stable
    # the loop hovers where u2 = -(y - y_d) + m_nominal g = m_plant g (eq 17): y = 0.8, and there
    # d tau / d theta = l u2 = l m_plant g (eq 16 linearized at that hover), not l m_nominal g
    assert heavier.altitude == pytest.approx(0.8, rel=1e-9)
    assert heavier.loop.controller.D[1, 4] == pytest.approx(1.2 - 8.0, rel=1e-8)
    # L_f = (m_nominal / m_plant) (2 s + 1) / s^2: |L_f| = 1 where 1.44 w^4 = 4 w^2 + 1
    wc = math.sqrt((4 + math.sqrt(16 + 4 * 1.44)) / (2 * 1.44))
    assert heavier.inputs[0].crossover_frequency == pytest.approx(wc, rel=1e-9)
    assert heavier.inputs[0].phase == pytest.approx(math.degrees(math.atan(2 * wc)), rel=1e-9)
    # L_tau from the exact hover Jacobian of the plant and eq 16 linearized by hand at u2 = m_plant g
    k1, k2, k3, k4 = place_gains((-1, -1, -1, -1), PVTOLParams()).as_tuple()
    gain = np.array([[0, 0, -1.0, -2.0, 0, 0], [-k3, -k4, 0, 0, plant.weight - k1, -k2]])  # m_nom = l = 1
    a_mat, b_mat = numeric.hover_linearization(plant)
    gains, crossovers, alpha = _hand_margins(_broken_at_tau(a_mat, b_mat, gain), omega)
    phase, wgc = min(crossovers, key=lambda c: abs(c[0]))
    assert heavier.inputs[1].phase == pytest.approx(abs(phase), rel=1e-6)
    assert heavier.inputs[1].crossover_frequency == pytest.approx(wgc, rel=1e-6)
    assert heavier.inputs[1].gain_low == pytest.approx(max(g for g, _ in gains if g < 1), rel=1e-6)
    assert heavier.inputs[1].disk.alpha == pytest.approx(alpha, rel=1e-4)  # grid maximum vs refined


def test_algorithm1_multiloop_disk_margin_is_the_smaller_loop_margin_because_the_loops_decouple(paper_margins):
    result = paper_margins[1]
    at_inputs = result.loop.loop_at_inputs()
    omega = np.logspace(-2, 2, 50)
    off_diagonal = np.asarray(at_inputs(1j * omega))[[0, 1], [1, 0]]  # f -> tau and tau -> f
    assert np.abs(off_diagonal).max() < 1e-9
    assert result.input_disk.alpha == pytest.approx(min(m.disk.alpha for m in result.inputs), rel=1e-9)


# ---------------------------------------------------------------------------------------
# LQR guarantee


@pytest.mark.parametrize("params", [PVTOLParams(), PHYSICAL], ids=["paper", "physical"])
def test_lqr_has_the_classical_guarantee_at_each_input(params, paper_margins):
    """Kalman: R = I gives |1 + L_i| >= 1 at each input, so gains [1/2, inf) and PM >= 60 deg."""
    result = paper_margins["lqr"] if params == PVTOLParams() else mg.hover_margins(
        make_controller("lqr", params=params), params=params)
    assert result.stable
    for loop in result.inputs:
        assert loop.gain_low <= 0.5
        assert loop.gain_high == math.inf
        assert loop.phase >= 60.0
        assert loop.sensitivity_peak <= 1 + 1e-6  # |S| <= 1: the return-difference inequality
        assert loop.disk.alpha >= 2 / 3 - 1e-9  # |S - 1/2| <= 3/2: gains [1/2, 2], +-36.87 deg at least
    omega = mg.frequency_grid(result.closed_loop_poles)
    both = mg.multiloop_disk_margin(result.loop.loop_at_inputs(), omega, skew=1.0)
    assert both.alpha >= 1 - 1e-6  # sigma_max(S) <= 1 for the full loop
    assert both.gain_low <= 0.5 + 1e-6 and both.gain_high == math.inf


# ---------------------------------------------------------------------------------------
# gain margins are where the closed-loop eigenvalues cross the imaginary axis


def _stable_with_gain(loop: mg.HoverLoop, side: str, channel: int, factor: float) -> bool:
    n = 2 if side == "inputs" else 6
    scale = np.eye(n)
    scale[channel, channel] = factor
    gain = ct.ss([], [], [], scale)
    controller = gain * loop.controller if side == "inputs" else loop.controller * gain
    closed = ct.feedback(loop.plant, controller, sign=1)
    return bool(np.all(np.linalg.eigvals(closed.A).real < -1e-9))


@pytest.mark.parametrize("key", [1, 3, "lqr", "tracking"])
def test_gain_margins_bracket_the_stable_gains(key, paper_margins):
    result = paper_margins[key]
    for side, loops in (("inputs", result.inputs), ("outputs", result.outputs)):
        for channel, m in enumerate(loops):
            assert _stable_with_gain(result.loop, side, channel, 1.0)
            if m.gain_low > 0:
                assert _stable_with_gain(result.loop, side, channel, m.gain_low * 1.01)
                assert not _stable_with_gain(result.loop, side, channel, m.gain_low * 0.99)
            else:
                assert _stable_with_gain(result.loop, side, channel, 1e-3)
            if math.isfinite(m.gain_high):
                assert _stable_with_gain(result.loop, side, channel, m.gain_high * 0.99)
                assert not _stable_with_gain(result.loop, side, channel, m.gain_high * 1.01)
            else:
                assert _stable_with_gain(result.loop, side, channel, 1e3)


def test_delay_margin_puts_the_delayed_loop_through_minus_one(paper_margins):
    for key in (1, 3, "lqr"):
        for m in paper_margins[key].inputs:
            loop = mg.loop_at_a_time(paper_margins[key].loop.loop_at_inputs(), ["f", "tau"].index(m.channel))
            w = m.delay_frequency
            value = _response(loop, [w])[0] * np.exp(-1j * w * m.delay)
            assert abs(value + 1) < 1e-8


# ---------------------------------------------------------------------------------------
# disk margin machinery


def test_structured_singular_value_is_the_brute_force_d_scaled_bound():
    rng = np.random.default_rng(11)
    matrices = rng.normal(size=(40, 2, 2)) + 1j * rng.normal(size=(40, 2, 2))
    matrices[0, 0, 1] = 0.0  # triangular: mu is the larger diagonal entry
    mu = mg.structured_singular_value(matrices)
    for m, value in zip(matrices, mu, strict=False):
        def scaled(logd, m=m):
            d = np.diag([math.exp(logd), 1.0])
            return np.linalg.norm(d @ m @ np.linalg.inv(d), 2)

        best = optimize.minimize_scalar(scaled, bounds=(-20, 20), method="bounded", options={"xatol": 1e-12}).fun
        assert value == pytest.approx(best, rel=1e-6)
        assert np.abs(np.diag(m)).max() <= value * (1 + 1e-12) <= np.linalg.norm(m, 2) * (1 + 1e-12)
    assert mu[0] == pytest.approx(np.abs(np.diag(matrices[0])).max(), rel=1e-12)


def test_disk_range_is_what_control_disk_margins_reports_in_db_and_degrees():
    loop = ct.tf([4, 6, 4, 1], [1, 0, 0, 0, 0])  # Algorithm 1's L_tau at the paper's defaults
    omega = np.logspace(-2, 2, 801)
    alpha, dgm, dpm = ct.disk_margins(loop, omega)
    low, high, phase = mg.disk_range(float(alpha))
    assert 20 * math.log10(min(1 / low, high)) == pytest.approx(float(dgm), rel=1e-12)
    assert phase == pytest.approx(float(dpm), rel=1e-12)
    assert mg.disk_range(2 / 3) == pytest.approx((0.5, 2.0, math.degrees(2 * math.atan(1 / 3))), rel=1e-12)


# ---------------------------------------------------------------------------------------
# Algorithm 2, the tracking controller, the result objects


def test_algorithm2_is_unstable_at_hover_so_it_has_no_margins(paper_margins):
    """Saturations inactive: tau = I (-kp theta - damping thetadot - (x + 2 xdot) / g) (eq 34)."""
    result = paper_margins[2]
    a_mat, b_mat = numeric.hover_linearization(PVTOLParams())
    gain = np.array([[0, 0, -1, -2, 0, 0], [-1, -2, 0, 0, -1, -10.0]])
    expected = np.linalg.eigvals(a_mat + b_mat @ gain)
    assert not result.stable and result.inputs == () and result.outputs == () and result.input_disk is None
    # compare polynomials: the double pole at -1 (the altitude loop, eq 18) scatters by sqrt(rounding)
    np.testing.assert_allclose(np.poly(result.closed_loop_poles).real, np.poly(expected).real, rtol=0, atol=1e-8)
    assert max(p.real for p in result.closed_loop_poles) == pytest.approx(0.18658, abs=1e-5)
    assert "unstable" in result.note and "unstable" in result.format()


def test_tracking_controller_about_hover_is_stable_with_its_integrators(paper_margins):
    result = paper_margins["tracking"]
    assert result.stable and result.label == "tracking"
    assert result.loop.controller.nstates == 2 and len(result.closed_loop_poles) == 8
    assert all(m.phase > 45 for m in result.inputs)


def _four(value):
    """A number as the text report prints it: 4 significant digits, inf as inf."""
    return "inf" if value == math.inf else ("0" if value == 0 else f"{value:.4g}")


def test_to_dict_is_json_and_format_names_every_channel(paper_margins):
    for result in paper_margins.values():
        data = json.loads(json.dumps(result.to_dict(), allow_nan=False))
        assert data["controller"] == result.label and data["stable"] == result.stable
        assert data["closed_loop_poles"] == [[p.real, p.imag] for p in result.closed_loop_poles]
        text = result.format()
        if not result.stable:
            continue
        assert [m["channel"] for m in data["inputs"]] == ["f", "tau"]
        assert [m["channel"] for m in data["outputs"]] == ["x", "xdot", "y", "ydot", "theta", "thetadot"]
        for got, ours in zip(data["inputs"] + data["outputs"], result.inputs + result.outputs, strict=False):
            for key, value in (("gain_low", ours.gain_low), ("gain_high", ours.gain_high),
                               ("phase_deg", ours.phase), ("delay", ours.delay),
                               ("sensitivity_peak", ours.sensitivity_peak)):
                assert got[key] == (value if math.isfinite(value) else None), key
            assert got["disk"]["alpha"] == ours.disk.alpha
        for m in result.inputs + result.outputs:  # one row per channel with its numbers, 4 digits
            row = next(line.split() for line in text.splitlines() if line.split()[:1] == [m.channel])
            assert row[1] == _four(m.gain_low) and _four(m.delay) in row and _four(m.sensitivity_peak) in row, row
            assert f"{_four(m.phase)}" in row and f"[{_four(m.disk.gain_low)}," in row
        assert "multi-loop disk margin" in text


# ---------------------------------------------------------------------------------------
# command line


def run(capsys, argv):
    code = cli.main(argv)
    out, err = capsys.readouterr()
    return code, out, err


def test_cli_json_is_hover_margins_to_dict(capsys):
    code, out, err = run(capsys, ["margins", "--algorithm", "3", "--kp", "2", "--mass", "2", "--json"])
    assert code == 0 and err == ""
    expected = mg.hover_margins(make_controller(3, params=PVTOLParams(mass=2.0), kp=2.0), params=PVTOLParams(mass=2.0))
    assert json.loads(out) == {**json.loads(json.dumps(expected.to_dict())), "files": {"plot": None}}


def test_cli_text_report_and_atomic_plot(capsys, tmp_path):
    path = tmp_path / "m.png"
    code, out, err = run(capsys, ["margins", "--algorithm", "1", "--poles", "-2,-2,-1,-1", "--plot", str(path)])
    assert code == 0 and err == ""
    assert out.startswith("Algorithm 1: margins about hover") and "plant inputs:" in out and f"figure: {path}" in out
    assert path.read_bytes().startswith(PNG_MAGIC)
    assert [p.name for p in tmp_path.iterdir()] == ["m.png"]
    _, tau_hand = _hand_loops(PVTOLParams(), (-2, -2, -1, -1))
    gains, _, _ = _hand_margins(tau_hand, np.logspace(-3, 3, 4001))
    row = next(line.split() for line in out.splitlines() if line.split()[:1] == ["tau"])
    assert row[1] == f"{max(g for g, _ in gains if g < 1):.4g}"  # the first tau row: the plant input


def test_cli_unstable_loop_is_reported_not_an_error(capsys):
    code, out, err = run(capsys, ["margins", "--algorithm", "2"])
    assert code == 0 and err == "" and "no margins: the linearized closed loop is unstable" in out


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--algorithm", "1", "--a", "0.2"], "--a does not apply to Algorithm 1"),
        (["--algorithm", "lqr", "--poles", "-1,-1,-1,-1"], "--poles does not apply to the LQR controller"),
        (["--algorithm", "2", "--c", "0.1"], "--c does not apply to Algorithm 2"),
        (["--algorithm", "tracking", "--damping", "3"], "--damping does not apply to the tracking controller"),
        (["--algorithm", "1", "--mass", "0"], "mass must be positive"),
        (["--algorithm", "3", "--inertia", "-1"], "inertia must be positive"),
        (["--algorithm", "2", "--a", "-0.1"], "a must be positive"),
        (["--algorithm", "1", "--poles", "-1,-1,-1,1"], "non-negative real part"),
        (["--algorithm", "2", "--mass", "1e308", "--gravity", "10"], "cannot be linearized at hover"),
        (["--algorithm", "1", "--plot", "/nonexistent-dir/m.png"], "does not exist"),
        (["--algorithm", "1", "--plot", "m.svg"], "unsupported file type"),
        (["--algorithm", "4"], "invalid choice"),
    ],
)
def test_cli_bad_input_is_one_line_and_exit_status_2(capsys, argv, message):
    code, out, err = run(capsys, ["margins", *argv])
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and err.startswith("pvtol-design: error: ") and message in err


def test_cli_bad_input_in_a_subprocess_prints_no_traceback():
    script = ("import sys, pvtol_design.cli.margins; from pvtol_design.cli.app import main; "
              "sys.exit(main(['margins', '--algorithm', '1', '--mass', '1e200', '--gravity', '1e200']))")
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert done.returncode == 2 and done.stdout == ""
    assert done.stderr.count("\n") == 1 and done.stderr.startswith("pvtol-design: error: ")


# ---------------------------------------------------------------------------------------
# the figure


def test_margins_figure_panels_say_what_they_show_and_plot_the_hand_derived_loops(paper_margins):
    """Each row: |L| (titled with the gain margin, read off |L| at a phase crossover), phase
    (titled with the phase margin, read off the phase at |L| = 1), Nyquist; the curves are
    those of the hand-derived loops L_f = (2 s + 1) / s^2, L_tau = ((s + 1)^4 - s^4) / s^4."""
    result = paper_margins[1]
    fig = result.figure()
    hand = {"f": ct.tf([2.0, 1.0], [1.0, 0.0, 0.0]), "tau": ct.tf([4.0, 6.0, 4.0, 1.0], [1.0, 0.0, 0.0, 0.0, 0.0])}
    wc = math.sqrt(2 + math.sqrt(5))
    expected_pm = {"f": math.degrees(math.atan(2 * wc)), "tau": None}
    for row, (name, _) in enumerate(zip(("f", "tau"), result.inputs, strict=False)):
        mag_ax, phase_ax, nyq_ax = fig.axes[3 * row: 3 * row + 3]
        assert mag_ax.get_ylabel() == f"|L_{name}|" and mag_ax.get_yscale() == "log"
        assert mag_ax.get_title().startswith(f"loop at {name}: gain margin [")
        assert "PM" not in mag_ax.get_title()
        assert phase_ax.get_ylabel() == f"phase L_{name} [deg]" and "gain margin" not in phase_ax.get_title()
        assert phase_ax.get_title().startswith(f"loop at {name}: PM ")
        assert nyq_ax.get_title() == f"Nyquist, loop at {name}"
        w, magnitude = mag_ax.get_lines()[0].get_data()
        response = _response(hand[name], w)
        np.testing.assert_allclose(magnitude, np.abs(response), rtol=1e-7)  # linearization to ~1e-10
        _, phase = phase_ax.get_lines()[0].get_data()
        np.testing.assert_allclose(np.cos(np.radians(phase)), np.cos(np.angle(response)), atol=1e-7)
        np.testing.assert_allclose(np.sin(np.radians(phase)), np.sin(np.angle(response)), atol=1e-7)
        if expected_pm[name] is not None:
            assert f"PM {expected_pm[name]:.4g} deg at {wc:.4g} rad/s" in phase_ax.get_title()
    # L_tau(j) = -5: the lower gain margin 0.2 (1 / 5), no upper one
    assert fig.axes[3].get_title() == "loop at tau: gain margin [0.2, inf]"
    assert fig.axes[0].get_title() == "loop at f: gain margin [0, inf]"
    assert fig.axes[6].get_ylabel() == "largest singular value [-]"
