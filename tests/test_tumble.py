"""`simulate` stops a tumbling vehicle (|theta| > theta_bound, default pi) as "diverged", as
`basin` and `montecarlo` classify it, on every back end (issue 10).

Algorithm 1 from x(0) = 10 m (sec 3: it "fails if x(0) is far") turns past upside down at
t = 2.04 s; without the stop it ran on to the state bound at 3.27 s. Under a thrust limit
below the weight it fell and spun to theta = -28.8 rad and was reported "completed".
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from reference_equations import algorithm1, event_time, gains_of, sampled_event_time

from pvtol_design.model.actuator import ActuatorSpec
from pvtol_design.model.params import PVTOLParams
from pvtol_design.simulation import fast, light
from pvtol_design.simulation.simulate import simulate

FAR = (10.0, 0.0, 1.0, 0.0, 0.0, 0.0)  # Algorithm 1 tumbles from here (sec 3)
CONTINUOUS = {
    "fast-numba": {"backend": "fast", "accelerator": "numba"},
    "fast-numpy": {"backend": "fast", "accelerator": "numpy"},
    "python-control": {"backend": "python-control"},
}
SAMPLED = {
    "sampled-fast-numba": {"backend": "fast", "accelerator": "numba", "sample_time": 0.01},
    "sampled-fast-numpy": {"backend": "fast", "accelerator": "numpy", "sample_time": 0.01},
    "sampled-python-control": {"backend": "python-control", "sample_time": 0.01},
}
TUMBLE_MESSAGE = "tumbled at t = {:.6g} s: |theta| exceeded pi rad (3.14159)"


def full_tier(*names):
    """`names` as parameters, all but the first in the full tier only (``slow``): the quick
    tier checks one back end, the full suite every one."""
    return [names[0]] + [pytest.param(n, marks=pytest.mark.slow) for n in names[1:]]


def _light(accelerator: str, **kwargs):
    """The quick path's run of Algorithm 1 (its loop recorded by a full run first)."""
    simulate(algorithm=1, t_final=0.1, accelerator=accelerator)  # writes the record if missing
    quick = light.simulate_light(1, accelerator=accelerator, **kwargs)
    assert quick is not None
    return quick


def _crossing(z):
    return math.pi - abs(z[4])


#: Where Algorithm 1 from FAR turns past |theta| = pi, by DOP853 at rtol 1e-12 on eqs 1-3 and
#: the law written out (tests/reference_equations.py): continuous, and held every 0.01 s
#: (the crossing, and the end of the sample period it falls in).
TUMBLE_AT = event_time(algorithm1(gains_of(PVTOLParams()), PVTOLParams()), PVTOLParams(), FAR, 1.0, 30.0, _crossing)[0]
SAMPLED_TUMBLE_AT, SAMPLED_PERIOD_END = sampled_event_time(
    algorithm1(gains_of(PVTOLParams()), PVTOLParams()), PVTOLParams(), FAR, 1.0, 30.0, 0.01, _crossing)


def _check_tumbled(resp, *, located: bool = True, sampled: str | None = None, rtol: float = 1e-9) -> None:
    """A tumble stop where the reference crossing is.

    Continuous: t_end is the located crossing; its error is the state error there (at most
    ~1e2-1e3 rtol at these tolerances, the simulate docstring's DOP853 comparison) over the
    spin rate (> 1 rad/s): allowed 1e3 rtol max(1, t) (measured: 2.5e-10 at rtol 1e-9).
    Sampled: a run checked at the switching instants stops at the end of the period of the
    crossing (exactly, to rounding); the compiled one at the end of the RK45 step past it,
    inside that period.
    """
    assert resp.status == "diverged"
    assert resp.message == TUMBLE_MESSAGE.format(resp.t_end)
    assert resp.t[-1] <= resp.t_end
    if sampled is None:
        assert abs(resp.t_end - TUMBLE_AT) <= 1e3 * rtol * max(1.0, TUMBLE_AT), (resp.t_end, TUMBLE_AT)
    elif sampled == "period":
        assert resp.t_end == pytest.approx(SAMPLED_PERIOD_END, abs=1e-12)
    else:
        assert SAMPLED_TUMBLE_AT - 1e-6 <= resp.t_end <= SAMPLED_PERIOD_END, (resp.t_end, SAMPLED_TUMBLE_AT)
    theta = resp.signal("theta")
    assert np.all(np.isfinite(resp.outputs))
    assert np.max(np.abs(theta)) > 3.0  # it did turn over
    if located:  # the stop is located where |theta| = pi: no sample beyond it
        assert np.max(np.abs(theta)) <= math.pi


@pytest.mark.parametrize("name", list(CONTINUOUS) + list(SAMPLED))
def test_the_tumble_stop_fires_on_every_back_end(name):
    options = {**CONTINUOUS, **SAMPLED}[name]
    resp = simulate(algorithm=1, x0=FAR, **options)
    # a sampled run on the numpy / python-control path checks its stops at the switching
    # instants (as for every other stop), so its last samples may lie past pi
    sampled = None if name in CONTINUOUS else ("step" if name == "sampled-fast-numba" else "period")
    _check_tumbled(resp, located=name in CONTINUOUS or name == "sampled-fast-numba", sampled=sampled)
    assert resp.success is False


@pytest.mark.parametrize("accelerator", ["numba", "numpy"])
def test_the_tumble_stop_fires_on_the_quick_path(accelerator):
    _check_tumbled(_light(accelerator, x0=FAR))


@pytest.mark.parametrize("rtol", [1e-6, 1e-9])
def test_the_continuous_back_ends_agree_on_where_the_vehicle_tumbled(rtol):
    """The stop is located to the solver's tolerance on each (a numba run that stops at the
    end of a step locates the crossing in it), so the four agree to a multiple of rtol."""
    atol = rtol * 1e-2
    runs = {name: simulate(algorithm=1, x0=FAR, rtol=rtol, atol=atol, **options) for name, options in CONTINUOUS.items()}
    runs["light"] = _light("numba", x0=FAR, rtol=rtol, atol=atol)
    reference = runs["python-control"].t_end
    tolerance = 1e3 * rtol * max(1.0, reference)
    for name, resp in runs.items():
        _check_tumbled(resp, rtol=rtol)
        assert abs(resp.t_end - reference) <= tolerance, (name, resp.t_end, reference)
        np.testing.assert_array_equal(resp.t, runs["python-control"].t)
    assert runs["light"].t_end == runs["fast-numba"].t_end


def test_the_sampled_back_ends_agree_on_where_the_vehicle_tumbled_to_a_sample_period():
    """numpy and python-control check at the sample instants, numba after each step."""
    ts = SAMPLED["sampled-fast-numpy"]["sample_time"]
    runs = {name: simulate(algorithm=1, x0=FAR, **options) for name, options in SAMPLED.items()}
    numpy_end, reference = runs["sampled-fast-numpy"].t_end, runs["sampled-python-control"].t_end
    assert numpy_end == pytest.approx(reference, abs=1e-12)
    assert reference - ts <= runs["sampled-fast-numba"].t_end <= reference
    continuous = simulate(algorithm=1, x0=FAR, accelerator="numpy").t_end
    assert abs(continuous - reference) <= 2 * ts  # the hold changes the run at first order in ts


@pytest.mark.parametrize("name", full_tier("fast-numba", "fast-numpy", "python-control", "sampled-fast-numba",
                                           "sampled-fast-numpy", "light"))
def test_an_infinite_theta_bound_restores_the_run_without_the_stop(name):
    if name == "light":
        bounded, free = _light("numpy", x0=FAR), _light("numpy", x0=FAR, theta_bound=math.inf)
    else:
        options = {**CONTINUOUS, **SAMPLED}[name]
        bounded = simulate(algorithm=1, x0=FAR, **options)
        free = simulate(algorithm=1, x0=FAR, theta_bound=math.inf, **options)
    assert "tumbled" in bounded.message
    assert free.status == "diverged" and free.message.startswith("diverged at t = ")
    assert "left |state| <= 10000" in free.message and free.t_end > bounded.t_end + 1.0
    n = bounded.t.size - 1  # the samples before the tumble are the same
    np.testing.assert_array_equal(free.outputs[:, :n], bounded.outputs[:, :n])


@pytest.mark.parametrize("backend", full_tier("fast", "python-control"))
def test_a_thrust_limit_below_the_weight_tumbles_and_completed_before(backend):
    """The CLI's --thrust-max 0.5 case: with theta_bound=inf the old "ok" run, theta -28.8 rad."""
    options = {"backend": backend, "actuator": ActuatorSpec(thrust_max=0.5)}
    if backend == "fast":
        options["accelerator"] = "numpy"
    resp = simulate(algorithm=1, **options)
    assert resp.status == "diverged" and "tumbled" in resp.message and resp.t_end < 30.0
    old = simulate(algorithm=1, theta_bound=math.inf, **options)
    assert old.status == "ok" and old.t_end == 30.0 and old.message is None
    assert old.final_state()["theta"] == pytest.approx(-28.84, abs=0.01)


@pytest.mark.parametrize("bad", [0.0, -1.0, -math.inf, math.nan, "pi", None, True])
def test_a_bad_theta_bound_is_a_value_error_naming_it(bad):
    with pytest.raises(ValueError, match="theta_bound") as err:
        simulate(algorithm=1, t_final=1.0, theta_bound=bad)
    assert "\n" not in str(err.value)
    with pytest.raises(ValueError, match="theta_bound"):
        light.simulate_light(1, t_final=1.0, theta_bound=bad)


def test_an_initial_state_beyond_the_theta_bound_is_refused_unless_the_bound_is_off():
    x0 = (0.0, 0.0, 1.0, 0.0, 3.5, 0.0)
    with pytest.raises(ValueError, match=r"\|theta\(0\)\| = 3.5 > theta_bound = pi rad"):
        simulate(algorithm=1, x0=x0, t_final=1.0)
    assert simulate(algorithm=1, x0=x0, t_final=1.0, theta_bound=math.inf, accelerator="numpy").status == "ok"
    with pytest.raises(ValueError, match=r"theta_bound = 2 rad"):
        simulate(algorithm=1, x0=(0, 0, 1, 0, 2.5, 0), t_final=1.0, theta_bound=2.0)


@pytest.mark.parametrize("backend", ["fast", "python-control"])
def test_under_algorithms_2_and_3_the_half_pi_stop_fires_first_and_a_smaller_bound_before_it(backend):
    spin = {"x0": (0, 0, 0, 0, 0, 30.0), "y_d": 0.0, "t_final": 5.0, "backend": backend}
    if backend == "fast":
        spin["accelerator"] = "numpy"
    for algorithm in (2, 3):
        resp = simulate(algorithm=algorithm, **spin)
        assert resp.status == "singular" and "pi/2" in resp.message
        early = simulate(algorithm=algorithm, theta_bound=1.0, **spin)
        assert early.status == "diverged" and early.message == f"tumbled at t = {early.t_end:.6g} s: |theta| exceeded 1 rad"
        assert early.t_end < resp.t_end and np.max(np.abs(early.signal("theta"))) <= 1.0
    assert fast.tumble_stops(4, math.pi, singular_state=4) == ()  # the loop keeps its own integrators
    assert fast.tumble_stops(4, math.inf) == ()


PAPER = {  # duration of each paper scenario the check runs (python-control: shortened for time)
    "fast-numba": {1: None, 2: None, 3: None},
    "fast-numpy": {1: None, 2: None, 3: None},
    "python-control": {1: None, 2: 50.0, 3: 50.0},
}


@pytest.mark.parametrize("name", full_tier(*PAPER))
@pytest.mark.parametrize("algorithm", [1, 2, 3])
def test_the_paper_scenarios_never_tumble_and_are_unchanged_bit_for_bit(name, algorithm):
    options = dict(CONTINUOUS[name])
    if PAPER[name][algorithm] is not None:
        options["t_final"] = PAPER[name][algorithm]
    bounded = simulate(algorithm=algorithm, **options)
    free = simulate(algorithm=algorithm, theta_bound=math.inf, **options)
    assert bounded.status == free.status == "ok" and bounded.message is None
    assert bounded.t_end == free.t_end
    np.testing.assert_array_equal(bounded.t, free.t)
    np.testing.assert_array_equal(bounded.outputs, free.outputs)
    np.testing.assert_array_equal(bounded.states, free.states)


@pytest.mark.parametrize("backend", full_tier("fast", "python-control"))
def test_the_sampled_paper_scenario_of_algorithm_1_is_unchanged_bit_for_bit(backend):
    options = {"backend": backend, "sample_time": 0.01, "t_final": 10.0}
    bounded = simulate(algorithm=1, **options)
    free = simulate(algorithm=1, theta_bound=math.inf, **options)
    assert bounded.status == free.status == "ok"
    np.testing.assert_array_equal(bounded.outputs, free.outputs)
