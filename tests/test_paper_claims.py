"""What the paper's simulations show (secs 2.1.1, 2.2.1, 2.3.1, 3; Figs 3-8), reproduced.

Each paper scenario is simulated once per module and back end, over the paper's full
durations (default tolerances rtol 1e-9, atol 1e-11): on the python-control back end
(`control.input_output_response`, the reference; marked slow, about a minute for all three)
and on the fast one (the fused, compiled loop), and every claim must hold on both. Algorithms
2 and 3 run 1000 s and 1500 s; their output grid is 0.1 s to keep python-control's
per-sample output evaluation affordable (the solver steps are adaptive and do not depend on
it).
"""

from __future__ import annotations

import numpy as np
import pytest

from pvtol_design.controllers.algorithms import make_controller
from pvtol_design.simulation.simulate import simulate

MG = 1.0  # the paper's normalized weight (sec 2.1, m g = 1)
#: Both back ends; the reference one is slow (python-control evaluates every output sample).
BACKENDS = [pytest.param("python-control", marks=pytest.mark.slow), "fast"]


@pytest.fixture(scope="module", params=BACKENDS)
def backend(request):
    return request.param


def _paper_run(algorithm, backend, **options):
    resp = simulate(algorithm=algorithm, backend=backend, **options)
    assert resp.backend == backend
    return resp


@pytest.fixture(scope="module")
def alg1(backend):
    return _paper_run(1, backend)  # gains from place_gains at four poles at -1


@pytest.fixture(scope="module")
def alg2(backend):
    return _paper_run(2, backend, dt=0.1)


@pytest.fixture(scope="module")
def alg3(backend):
    return _paper_run(3, backend, dt=0.1)


def window(resp, name, t_from, t_to=np.inf):
    t = resp.signal("t")
    return resp.signal(name)[(t >= t_from) & (t <= t_to)]


# --- Algorithm 1, sec 2.1.1 ------------------------------------------------------------------


def test_algorithm1_x_theta_to_zero_and_y_to_1_within_1e6_at_30s_sec_2_1_1_fig_3(alg1):
    """Sec 2.1.1, Fig 3: "x and theta converge both to zero while y converge to the desired output"."""
    assert alg1.status == "ok" and alg1.t[-1] == 30.0
    end = alg1.final_state()
    assert abs(end["x"]) < 1e-6
    assert abs(end["theta"]) < 1e-6
    assert abs(end["y"] - 1.0) < 1e-6
    assert max(abs(end["xdot"]), abs(end["ydot"]), abs(end["thetadot"])) < 1e-6


def test_algorithm1_f_to_mg_and_tau_to_zero_fig_4(alg1):
    """Fig 4: the inputs settle at hover, f -> m g (u2 -> m g, eq 17) and tau -> 0."""
    assert abs(alg1.signal("f")[-1] - MG) < 1e-6
    assert abs(alg1.signal("tau")[-1]) < 1e-6


# --- Algorithm 2, sec 2.2.1 ------------------------------------------------------------------


def test_algorithm2_y_to_20_fig_5(alg2):
    """Fig 5: y converges to y_d = 20. Eq 33 leaves a forcing tau sin(theta) that x's
    oscillation keeps alive, so y stays within it (|tau sin theta| < 0.06 * 0.15), not 1e-6."""
    assert alg2.status == "ok" and alg2.t[-1] == 1000.0
    assert abs(alg2.final_state()["y"] - 20.0) < 1e-2
    assert np.max(np.abs(window(alg2, "y", 200) - 20.0)) < 1e-2
    forcing = np.abs(window(alg2, "tau", 200) * np.sin(window(alg2, "theta", 200)))
    assert np.max(np.abs(window(alg2, "y", 200) - 20.0)) < np.max(forcing)


def test_algorithm2_theta_stays_below_eps_equal_a_plus_b_sec_2_2(alg2):
    """Sec 2.2: a = 0.1, b = 1.0 "such that after a certain time |theta| < eps, eps = a + b".

    Measured: max |theta| = 0.536 rad during the climb (t < 20 s), 0.135 rad once x
    oscillates (t > 100 s); theta then tracks -(sigma_a + sigma_b) / g (eq 36) with
    |xdot| < 0.45, well inside eps = 1.1.
    """
    eps = 0.1 + 1.0
    assert np.max(np.abs(alg2.signal("theta"))) < eps
    assert np.max(np.abs(window(alg2, "theta", 100))) < 0.15


def test_algorithm2_x_keeps_a_bounded_oscillation_around_zero_sec_2_2_1(alg2):
    """Sec 2.2.1 / sec 3: "x oscillates around zero" and "does not exactly converge".

    Measured: a limit cycle of amplitude 1.2535 m and period 17.90 s (zero crossings every
    8.95 s), reached by t ~ 300 s from x(0) = 0.4 (after a 13.6 m excursion at t = 9 s
    while y climbs to 20). Checked: the amplitude neither decays nor grows between
    [400, 700] s and [700, 1000] s, x changes sign regularly, and its mean is ~0.
    """
    early = np.max(np.abs(window(alg2, "x", 400, 700)))
    late = np.max(np.abs(window(alg2, "x", 700, 1000)))
    assert 1.0 < late < 1.5  # neither converging to 0 nor growing large
    assert late == pytest.approx(early, rel=1e-3)  # steady amplitude
    x = window(alg2, "x", 400)
    t = window(alg2, "t", 400)
    crossings = t[1:][np.diff(np.sign(x)) != 0]
    half_periods = np.diff(crossings)
    assert crossings.size > 50  # ~ 600 s / 8.95 s
    assert np.std(half_periods) < 0.1 * np.mean(half_periods)  # a regular oscillation
    assert 2 * np.mean(half_periods) == pytest.approx(17.9, abs=0.2)
    whole = (t >= crossings[0]) & (t < crossings[-1])
    assert abs(np.mean(x[whole])) < 0.05 * late  # around zero


def test_algorithm2_tau_small_and_f_near_mg_fig_6(alg2):
    """Fig 6 (the text says "tau and f converge both to zero"; f cannot: hovering needs
    f cos(theta) ~ m g, eq 33). Measured over t > 200 s: |tau| < 0.057, 1.0002 < f < 1.0115."""
    assert np.max(np.abs(window(alg2, "tau", 200))) < 0.06
    f = window(alg2, "f", 200)
    assert np.all(np.abs(f - MG) < 0.02 * MG)


# --- Algorithm 3, sec 2.3.1 ------------------------------------------------------------------


def test_algorithm3_x_theta_to_zero_y_to_20_at_1500s_fig_7(alg3):
    """Fig 7: "y converges to its desired value, theta and x converge both to zero"."""
    assert alg3.status == "ok" and alg3.t[-1] == 1500.0
    end = alg3.final_state()
    assert abs(end["x"]) < 1e-3
    assert abs(end["theta"]) < 1e-6
    assert abs(end["y"] - 20.0) < 1e-6


def test_algorithm3_f_to_mg_and_tau_to_zero_fig_8(alg3):
    """Fig 8: tau -> 0 and f -> a constant, which is m g."""
    assert abs(alg3.signal("f")[-1] - MG) < 1e-6
    assert abs(alg3.signal("tau")[-1]) < 1e-6


def test_algorithm3_x_decays_at_the_slow_root_of_eq_47(alg3):
    """Eq 47, x'' + xdot + 0.01 x = 0: its slow root (-1 + sqrt(0.96)) / 2 = -0.010102 sets the
    final decay of x. The exact rate is the slowest eigenvalue of the loop linearized by hand
    (eqs 42-43 into eqs 1-3 at I = l = m = g = 1), -0.0100916; eq 47 drops the tau cos(theta)
    coupling, hence the 0.1 % difference."""
    t = window(alg3, "t", 800)
    slope = np.polyfit(t, np.log(np.abs(window(alg3, "x", 800))), 1)[0]
    assert slope == pytest.approx((-1 + np.sqrt(0.96)) / 2, rel=5e-3)
    tau_row = np.array([-0.01, -1, 0, 0, -1, -10])  # d tau / d (x, xdot, y, ydot, theta, thetadot)
    a_mat = np.zeros((6, 6))
    a_mat[0, 1] = a_mat[2, 3] = a_mat[4, 5] = 1
    a_mat[5] = tau_row  # theta'' = tau
    a_mat[1] = -tau_row  # x'' = f sin(theta) - tau cos(theta) ~ theta - tau
    a_mat[1, 4] += 1
    a_mat[3, 2], a_mat[3, 3] = -1, -2  # eq 44 without the second-order tau sin(theta)
    slowest = max(np.linalg.eigvals(a_mat), key=lambda z: z.real)
    assert slope == pytest.approx(slowest.real, rel=1e-5)


# --- Algorithm 1 fails far from the origin, sec 3 ---------------------------------------------

#: Measured boundary of x(0) (hover at y = y_d, every other state 0) between convergence and
#: divergence under Algorithm 1 at the paper's gains: 6.98694 < x* < 6.98706 (bisection, t_final
#: 100 s, state bound 1e3, converged = |x|, |xdot|, |theta|, |thetadot| < 1e-6 at the end).
#: The largest |theta| on a converging run near it is 1.024 rad.
ALG1_BOUNDARY = 6.987


def _alg1_from(x0, backend):
    return simulate(
        make_controller(1), x0=(x0, 0.0, 1.0, 0.0, 0.0, 0.0), y_d=1.0, t_final=60.0,
        state_bound=1e3, dt=0.05, backend=backend,
    )


@pytest.mark.parametrize("x0", [ALG1_BOUNDARY - 0.007, -(ALG1_BOUNDARY - 0.007)])
def test_algorithm1_converges_just_inside_its_x0_boundary_sec_3(x0, backend):
    """Sec 3: convergence is only local; just inside the measured boundary it still converges."""
    end = _alg1_from(x0, backend).final_state()
    assert max(abs(end[k]) for k in ("x", "xdot", "theta", "thetadot")) < 1e-6


@pytest.mark.parametrize("x0", [ALG1_BOUNDARY + 0.008, -(ALG1_BOUNDARY + 0.008)])
def test_algorithm1_fails_when_x0_is_far_from_the_origin_sec_3(x0, backend):
    """Sec 3: "if the initial position x(0) is chosen far from the origin, then the controller
    will fail to stabilize the system": just outside the boundary the vehicle tumbles."""
    resp = _alg1_from(x0, backend)
    assert resp.status == "diverged"
    assert np.max(np.abs(resp.signal("theta"))) > np.pi / 2


def test_the_claims_run_on_the_back_end_they_name(alg1, alg2, alg3, backend):
    """The module docstring names the back ends; every run used the one of its fixture."""
    assert {alg1.backend, alg2.backend, alg3.backend} == {backend}
    assert (alg1.t[-1], alg2.t[-1], alg3.t[-1]) == (30.0, 1000.0, 1500.0)
