"""margins --algorithm mpc|nmpc: the unconstrained MPC's sampled loop, against references that
share no code with `pvtol_design.analysis.margins`.

The reference loop is built by hand: A, B of the hover model written out from eqs 1-3
(`tests/reference_model.hover_model`), discretized by scipy's `expm` of the block matrix
[[A, B], [0, 0]] Ts, K from `scipy.linalg.solve_discrete_are`, and the loop broken at the
plant inputs L(z) = K (zI - A_d)^-1 B_d evaluated by a dense linear solve at each point of
the unit circle. Loop-at-a-time at f is L_f = L11 - L12 L21 / (1 + L22) (the tau loop
closed), and at tau the same with the indices swapped. A brute-force sweep of 200 001
frequencies up to the Nyquist frequency pi / Ts, every sign change refined by brentq, gives
the gain and phase margins, and the Nyquist point z = -1 (where L is real) is checked on
its own. Independent of the sweep, the closed-loop eigenvalues of A_d - B_d diag(g) K (a
gain factor g in one channel) and of A_d - B_d diag(e^(j phi)) K (a phase rotation) cross
the unit circle exactly at the gain and phase margins.

Tolerances: brentq runs to xtol 1e-14 on frequencies of order 0.1-60 rad/s, and L is a
ratio of matrix solves with condition numbers below 1e4 here (|z - eig A_d| >= 1e-4 on the
grid), so the sweep's crossings carry ~1e-12 relative error; the package takes its classical
margins from python-control's polynomial roots of the w-plane form (a sixth-order loop
after the state-space -> transfer-function conversion), which lose about sqrt(eps) ~ 1e-8
near double roots: rel 1e-7, as in tests/test_reference_margins.py. The disk margins are a
smooth minimum refined on both sides (an error dw gives O(dw^2)): rel 1e-8. The eigenvalue
checks step 1e-6 off the margin; the eigenvalue moves by O(1e-6) there, far above rounding.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import reference_model as ref
import scipy.linalg
from scipy import optimize

from pvtol_design.analysis import margins as mg
from pvtol_design.cli import app as cli
from pvtol_design.controllers.mpc import mpc_design
from pvtol_design.model.params import PVTOLParams

CLASSICAL_RTOL = 1e-7  # module docstring
DISK_RTOL = 1e-8
N_GRID = 200_001

CASES = {
    "paper-Ts0.05": (PVTOLParams(), 0.05, None, None),
    "heavy-Ts0.2-weights": (PVTOLParams(mass=2.0, gravity=9.81, inertia=0.3, arm_length=0.5), 0.2,
                            np.diag([1.0, 0.5, 10.0, 1.0, 3.0, 0.2]), np.diag([0.1, 2.0])),
}


def _reference_loop(params, ts, q, r):
    """(A_d, B_d, K) built by hand: expm of the block matrix, scipy's DARE."""
    a, b = ref.hover_model(0.0, params)
    block = np.zeros((8, 8))
    block[:6, :6], block[:6, 6:] = a * ts, b * ts
    e = scipy.linalg.expm(block)
    a_d, b_d = e[:6, :6], e[:6, 6:]
    q = np.eye(6) if q is None else q
    r = np.eye(2) if r is None else r
    p = scipy.linalg.solve_discrete_are(a_d, b_d, q, r)
    k = np.linalg.solve(r + b_d.T @ p @ b_d, b_d.T @ p @ a_d)
    return a_d, b_d, k


def _input_loop(a_d, b_d, k, ts):
    """L(z) = K (zI - A_d)^-1 B_d at z = exp(j w Ts): (n, 2, 2)."""
    def response(w):
        z = np.exp(1j * np.atleast_1d(np.asarray(w, dtype=float)) * ts)
        resolvent = np.linalg.solve(z[:, None, None] * np.eye(6) - a_d, np.broadcast_to(b_d, (z.size, 6, 2)))
        return k @ resolvent
    return response


def _channel(full, channel):
    """Loop-at-a-time: the other input's loop closed, L_c = L_cc - L_co L_oc / (1 + L_oo)."""
    o = 1 - channel

    def response(w):
        m = full(w)
        return m[:, channel, channel] - m[:, channel, o] * m[:, o, channel] / (1 + m[:, o, o])
    return response


def _sweep(response, nyquist, points=N_GRID):
    grid = np.concatenate([np.geomspace(1e-4, nyquist, points)[:-1], [nyquist]])
    values = response(grid)
    phase = []
    for i in np.flatnonzero(np.diff(np.sign(values.imag)) != 0):
        w = optimize.brentq(lambda v: response(v)[0].imag, grid[i], grid[i + 1], xtol=1e-14)
        value = response(w)[0]
        if abs(value.imag) <= 1e-6 * abs(value) and value.real < 0:
            phase.append((1.0 / abs(value), w))
    end = response(nyquist)[0]  # z = -1: L is real there
    if end.real < 0 and not any(abs(w - nyquist) < 1e-9 * nyquist for _, w in phase):
        phase.append((1.0 / abs(end.real), nyquist))
    gain = []
    for i in np.flatnonzero(np.diff(np.sign(np.abs(values) - 1.0)) != 0):
        w = optimize.brentq(lambda v: abs(response(v)[0]) - 1.0, grid[i], grid[i + 1], xtol=1e-14)
        gain.append((math.degrees(np.angle(response(w)[0])) % 360.0 - 180.0, w))

    def peak(function):
        vals = function(grid)
        i = int(np.argmax(vals))
        if i in (0, grid.size - 1):
            return float(vals[i])
        found = optimize.minimize_scalar(lambda lw: -function(math.exp(lw))[0],
                                         bounds=(math.log(grid[i - 1]), math.log(grid[i + 1])),
                                         method="bounded", options={"xatol": 1e-12})
        return max(float(vals[i]), -float(found.fun))

    below = [c for c in phase if c[0] < 1]
    above = [c for c in phase if c[0] > 1]
    return {
        "gain_low": max(below)[0] if below else 0.0,
        "gain_high": min(above)[0] if above else math.inf,
        "gain_high_frequency": min(above)[1] if above else math.nan,
        "phase": min(abs(p) for p, _ in gain) if gain else math.inf,
        "crossover_frequency": min(gain, key=lambda c: abs(c[0]))[1] if gain else math.nan,
        "delay": min(math.radians(p % 360.0) / w for p, w in gain) if gain else math.inf,
        "sensitivity_peak": peak(lambda w: np.abs(1 / (1 + response(w)))),
        "alpha": 1 / peak(lambda w: np.abs(1 / (1 + response(w)) - 0.5)),
    }


def _schur_stable(a_d, b_d, k, factors) -> bool:
    return bool(np.max(np.abs(np.linalg.eigvals(a_d - b_d @ np.diag(factors) @ k))) < 1.0)


@pytest.fixture(scope="module", params=list(CASES))
def case(request):
    params, ts, q, r = CASES[request.param]
    design = mpc_design(params, sample_time=ts, state_weight=q, input_weight=r)
    return params, ts, _reference_loop(params, ts, q, r), mg.mpc_hover_margins(design, y_d=2.0)


def test_the_package_loop_is_the_hand_built_discrete_lqr_loop(case):
    params, ts, (a_d, b_d, k), result = case
    # the MPC's model and gain are tested to 1e-8 elsewhere; here: the loop the margins are of
    assert np.allclose(result.loop.plant.A, a_d, rtol=0, atol=1e-12)
    assert np.allclose(result.loop.plant.B, b_d, rtol=0, atol=1e-12)
    assert np.allclose(-result.loop.controller.D, k, rtol=1e-9, atol=1e-9 * np.abs(k).max())
    assert result.loop.sample_time == ts and result.stable
    poles = np.sort_complex(np.linalg.eigvals(a_d - b_d @ k))
    assert np.allclose(np.sort_complex(np.array(result.closed_loop_poles)), poles, atol=1e-9)
    w = np.linspace(0.1, math.pi / ts, 7)
    package = mg._frequency_matrices(result.loop.loop_at_inputs(), w)
    assert np.allclose(package, _input_loop(a_d, b_d, k, ts)(w), rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("channel", [0, 1], ids=["f", "tau"])
def test_input_margins_equal_a_brute_force_sweep_of_the_unit_circle(case, channel):
    params, ts, (a_d, b_d, k), result = case
    expected = _sweep(_channel(_input_loop(a_d, b_d, k, ts), channel), math.pi / ts)
    m = result.inputs[channel]
    for key in ("gain_low", "gain_high", "gain_high_frequency", "phase", "crossover_frequency", "delay"):
        assert getattr(m, key) == pytest.approx(expected[key], rel=CLASSICAL_RTOL, abs=0, nan_ok=True), key
    assert m.sensitivity_peak == pytest.approx(expected["sensitivity_peak"], rel=DISK_RTOL)
    assert m.disk.alpha == pytest.approx(expected["alpha"], rel=DISK_RTOL)


@pytest.mark.parametrize("channel", [0, 1], ids=["f", "tau"])
def test_gain_margins_are_where_the_closed_loop_eigenvalues_leave_the_unit_circle(case, channel):
    params, ts, (a_d, b_d, k), result = case
    m = result.inputs[channel]
    scale = np.ones(2)
    for edge, inside, outside in ((m.gain_high, 1 - 1e-6, 1 + 1e-6), (m.gain_low, 1 + 1e-6, 1 - 1e-6)):
        if edge in (0.0, math.inf):
            continue
        assert _schur_stable(a_d, b_d, k, np.where(np.arange(2) == channel, edge * inside, scale))
        assert not _schur_stable(a_d, b_d, k, np.where(np.arange(2) == channel, edge * outside, scale))
    assert math.isfinite(m.gain_high)  # a sampled LQR has a finite upper gain margin (here at Nyquist or below)


@pytest.mark.parametrize("channel", [0, 1], ids=["f", "tau"])
def test_phase_margin_is_the_smallest_phase_rotation_that_destabilizes(case, channel):
    params, ts, (a_d, b_d, k), result = case
    phi = math.radians(result.inputs[channel].phase)

    def stable(angle):
        factors = np.where(np.arange(2) == channel, np.exp(1j * angle), 1.0 + 0j)
        return _schur_stable(a_d, b_d, k, factors)

    assert stable(phi * (1 - 1e-6)) and stable(-phi * (1 - 1e-6))
    assert not (stable(phi * (1 + 1e-6)) and stable(-phi * (1 + 1e-6)))


def test_state_loop_at_theta_equals_a_brute_force_sweep(case):
    """The loop broken at the measured theta, L_o = P K with the other five states closed."""
    params, ts, (a_d, b_d, k), result = case
    j = 4

    def response(w):
        z = np.exp(1j * np.atleast_1d(np.asarray(w, dtype=float)) * ts)
        p = np.linalg.solve(z[:, None, None] * np.eye(6) - a_d, np.broadcast_to(b_d, (z.size, 6, 2)))
        loop = p @ k  # (n, 6, 6)
        others = np.eye(6)
        others[j, j] = 0.0
        closed = np.linalg.solve(np.eye(6) + loop @ others, loop)
        return closed[:, j, j]

    expected = _sweep(response, math.pi / ts, 50_001)  # 8 000 points per decade: 6 x 6 solves at each
    m = result.outputs[j]
    assert m.channel == "theta"
    for key in ("gain_low", "gain_high", "phase", "delay"):
        assert getattr(m, key) == pytest.approx(expected[key], rel=CLASSICAL_RTOL, abs=0), key
    assert m.disk.alpha == pytest.approx(expected["alpha"], rel=DISK_RTOL)


def test_sampled_margins_tend_to_the_continuous_lqr_as_ts_shrinks():
    """A zero-order hold costs phase ~ w Ts / 2: at Ts -> 0 the sampled LQR's margins approach
    the continuous LQR's (python-control's lqr on the same Q, R); the PM error is O(Ts)."""
    from pvtol_design.controllers.lqr import make_lqr_controller

    continuous = mg.hover_margins(make_lqr_controller())
    errors = []
    for ts in (0.02, 0.005):
        sampled = mg.mpc_hover_margins(mpc_design(sample_time=ts))
        errors.append(abs(sampled.inputs[1].phase - continuous.inputs[1].phase))
    assert errors[1] < 0.35 * errors[0]  # roughly linear in Ts (ratio 0.25 expected)


def test_nmpc_near_hover_is_the_same_discrete_lqr():
    """What margins --algorithm nmpc relies on: near hover the NMPC's first move is u = -K z to
    second order (its RK4 prediction of the hover model, the same Q, R and terminal P). The
    deviation from -K z is O(|z|^2): dividing z by 10 divides it by ~100 (50 accepted), and at
    |z| ~ 1e-4 it is below 1e-3 of |K z| (IPOPT's tol 1e-10 is far below both)."""
    pytest.importorskip("casadi")
    from pvtol_design.controllers.nmpc import NMPC

    design = mpc_design()
    nmpc = NMPC(design)
    _, _, k = _reference_loop(PVTOLParams(), 0.05, None, None)
    direction = np.random.default_rng(1).normal(size=6)
    errors = []
    for scale in (1e-3, 1e-4):
        z = direction * scale
        nmpc.reset()
        command = nmpc.command(z + np.array([0, 0, 1.0, 0, 0, 0]), 1.0)
        linear = np.array([1.0, 0.0]) - k @ z
        errors.append(float(np.max(np.abs(command - linear))))
    assert errors[1] < errors[0] / 50
    assert errors[1] < 1e-3 * float(np.max(np.abs(k @ (direction * 1e-4))))


def test_unstable_sampled_loop_reports_its_z_poles_and_no_margins():
    a_d, b_d, k = _reference_loop(PVTOLParams(), 0.05, None, None)
    loop = mg.sampled_hover_loop(a_d, b_d, -k, 0.05)  # positive feedback: unstable
    result = mg.margins_of_loop(loop)
    assert not result.stable and result.inputs == () and "unstable" in result.note
    assert max(abs(p) for p in result.closed_loop_poles) == pytest.approx(
        np.max(np.abs(np.linalg.eigvals(a_d + b_d @ k))), rel=1e-12)


def test_a_gain_past_the_nyquist_gain_margin_is_unstable_with_a_negative_real_pole():
    """|z| > 1 at Re z < 0: the f loop's gain margin lies at Nyquist (L(-1) < 0), so a thrust gain
    beyond it puts a closed-loop pole on the negative real axis outside the unit circle."""
    a_d, b_d, k = _reference_loop(PVTOLParams(), 0.05, None, None)
    margin = mg.mpc_hover_margins(mpc_design()).inputs[0].gain_high
    assert margin == pytest.approx(1 / abs(_channel(_input_loop(a_d, b_d, k, 0.05), 0)(math.pi / 0.05)[0]), rel=1e-9)
    result = mg.margins_of_loop(mg.sampled_hover_loop(a_d, b_d, np.diag([1.01 * margin, 1.0]) @ k, 0.05))
    worst = max(result.closed_loop_poles, key=abs)
    assert not result.stable and worst.real < -1.0 and result.inputs == ()
    assert mg.margins_of_loop(mg.sampled_hover_loop(a_d, b_d, np.diag([0.99 * margin, 1.0]) @ k, 0.05)).stable


def test_w_plane_form_has_the_sampled_frequency_response():
    a_d, b_d, k = _reference_loop(PVTOLParams(), 0.1, None, None)
    loop = mg.sampled_hover_loop(a_d, b_d, k, 0.1).loop_at_inputs()
    w = np.array([0.05, 1.0, 10.0, 31.0])
    nu = 2 / 0.1 * np.tan(w * 0.1 / 2)
    direct = _input_loop(a_d, b_d, k, 0.1)(w)
    wplane = mg._frequency_matrices(mg.w_plane(loop), nu)
    assert np.allclose(wplane, direct, rtol=1e-8, atol=1e-10)
    assert np.allclose(mg.from_w_plane(nu, 0.1), w, rtol=1e-14)


# ---------------------------------------------------------------------------------------
# command line


def run(capsys, argv):
    code = cli.main(argv)
    out, err = capsys.readouterr()
    return code, out, err


@pytest.mark.parametrize("kind", ["mpc", "nmpc"])
def test_cli_json_is_the_unconstrained_sampled_loop(capsys, kind):
    code, out, err = run(capsys, ["margins", "--algorithm", kind, "--sample-time", "0.2", "--mass", "2",
                                  "--q", "1,0.5,10,1,3,0.2", "--r", "0.1,2", "--json"])
    assert code == 0 and err == ""
    data = json.loads(out)
    a_d, b_d, k = _reference_loop(PVTOLParams(mass=2.0), 0.2, np.diag([1, 0.5, 10, 1, 3, 0.2]), np.diag([0.1, 2]))
    assert data["sampled"]["sample_time"] == 0.2 and data["sampled"]["unconstrained"] is True
    assert np.allclose(data["sampled"]["gain_k"], k, rtol=1e-9, atol=1e-12)
    expected = _sweep(_channel(_input_loop(a_d, b_d, k, 0.2), 1), math.pi / 0.2)
    assert data["inputs"][1]["phase_deg"] == pytest.approx(expected["phase"], rel=CLASSICAL_RTOL)
    assert data["inputs"][1]["gain_high"] == pytest.approx(expected["gain_high"], rel=CLASSICAL_RTOL)


def test_cli_text_says_the_limits_are_inactive(capsys):
    code, out, err = run(capsys, ["margins", "--algorithm", "nmpc"])
    assert code == 0 and err == ""
    assert "UNCONSTRAINED" in out and "in z" in out and "Ts = 0.05 s" in out and "same linearization" in out


@pytest.mark.parametrize(("argv", "message"), [
    (["--algorithm", "mpc", "--sample-time", "0"], "--sample-time must be a finite number > 0"),
    (["--algorithm", "mpc", "--horizon", "0"], "--horizon must lie in"),
    (["--algorithm", "mpc", "--q", "1,1,1,1,1,-1"], "--q must be positive semidefinite"),
    (["--algorithm", "mpc", "--r", "1,2,3,1"], "--r"),
    (["--algorithm", "mpc", "--poles", "-1,-1,-1,-1"], "--poles does not apply to --algorithm mpc"),
    (["--algorithm", "nmpc", "--kp", "2"], "--kp does not apply to --algorithm nmpc"),
    (["--algorithm", "1", "--sample-time", "0.1"], "--sample-time applies to --algorithm mpc or nmpc"),
    (["--algorithm", "lqr", "--horizon", "3"], "--horizon applies to --algorithm mpc or nmpc only"),
])
def test_cli_bad_input_is_one_line_and_exit_status_2(capsys, argv, message):
    code, out, err = run(capsys, ["margins", *argv])
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and err.startswith("pvtol-design: error: ") and message in err


def test_cli_plot_of_the_sampled_loop_ends_at_the_nyquist_frequency(capsys, tmp_path):
    path = tmp_path / "mpc.png"
    code, out, err = run(capsys, ["margins", "--algorithm", "mpc", "--sample-time", "0.2", "--plot", str(path)])
    assert code == 0 and err == "" and path.stat().st_size > 0
    result = mg.mpc_hover_margins(mpc_design(sample_time=0.2))
    fig = result.figure()
    line = fig.axes[0].get_lines()[0]
    assert line.get_xdata()[-1] == pytest.approx(math.pi / 0.2, rel=1e-12)  # the Bode plot stops at pi / Ts
    a_d, b_d, k = _reference_loop(PVTOLParams(), 0.2, None, None)
    w = np.asarray(line.get_xdata())[::50]
    assert np.allclose(np.asarray(line.get_ydata())[::50], np.abs(_channel(_input_loop(a_d, b_d, k, 0.2), 0)(w)),
                       rtol=1e-9)
