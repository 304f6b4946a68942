"""Closed-loop simulation of the PVTOL under the paper's controllers.

`simulate` builds (or takes) a plant and a controller, closes the loop by signal names
(`pvtol_design.simulation.closed_loop.closed_loop`), integrates it and returns a `PVTOLResponse`, a
python-control `TimeResponseData` with the states, the inputs f, tau and the thrust
magnitude F and gimbal angle gamma of eqs 4-6.

The integration itself is one private function per back end (`_BACKENDS`), all with the
same arguments (`_Problem`) and result (`_Trajectory`); only ``"python-control"``
(`control.input_output_response`) is implemented here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Callable, Sequence

import control as ct
import numpy as np

from pvtol_design.controllers.algorithms import ControllerInfo, controller_info, make_controller, parse_algorithm
from pvtol_design.controllers.names import mpc_info
from pvtol_design.model import numeric
from pvtol_design.model.blocks import SINGULAR_MARGIN
from pvtol_design.model.params import INPUTS, REFERENCE, STATES, THRUST_SIGNALS, PVTOLParams, check_positive
from pvtol_design.model.plant import make_plant
from pvtol_design.simulation import fast, integrate, light
from pvtol_design.simulation.closed_loop import closed_loop
from pvtol_design.simulation.outcome import MAX_DELAY_PERIODS, classify, time_grid  # noqa: F401
from pvtol_design.simulation.outcome import Trajectory as _Trajectory
from pvtol_design.simulation.outcome import check_sampling as _check_sampling
from pvtol_design.simulation.outcome import check_theta_bound as _check_theta_bound
from pvtol_design.simulation.outcome import theta_bound_text as _theta_bound_text
from pvtol_design.simulation.scenarios import Scenario, get_scenario, paper_scenario

#: Outputs of every `PVTOLResponse`, in order.
RESPONSE_OUTPUTS: tuple[str, ...] = STATES + INPUTS + THRUST_SIGNALS
#: Values of `PVTOLResponse.status`.
STATUSES: tuple[str, ...] = ("ok", "diverged", "singular", "failed")
#: Methods of `scipy.integrate.solve_ivp` accepted by `simulate`.
METHODS: tuple[str, ...] = ("RK45", "DOP853", "RK23", "Radau", "BDF", "LSODA")


_THETA = STATES.index("theta")


class PVTOLResponse(ct.TimeResponseData):
    """Time response of a PVTOL closed loop, with the outcome of the run.

    A `control.TimeResponseData` (outputs ``x, xdot, y, ydot, theta, thetadot, f, tau, F,
    gamma``, input ``y_d``, the loop's states) with these extra attributes:

    Attributes
    ----------
    status : str
        ``"ok"`` (reached t_final), ``"diverged"`` (a state left ``|s| <= state_bound`` or
        became non-finite, or the vehicle tumbled: |theta| > theta_bound), ``"singular"``
        (|theta| reached pi/2 under a controller that divides by cos theta) or ``"failed"``
        (the ODE solver gave up).
    t_end : float
        Time [s] at which the run ended: t_final, or the time of the event that stopped it
        (which lies after the last output sample).
    message : str or None
        Why the run stopped early (names the time), None when status is ``"ok"``.
    scenario : Scenario
        The initial state, reference and duration actually used.
    algorithm : int or None
        The controller's algorithm (1, 2, 3), None for a controller not made by
        `make_controller`.
    y_d : float
        Desired altitude [m].
    backend : str
        The integration back end.
    extra_outputs : dict of str to ndarray
        The loop's other outputs, by name: with an actuator (``simulate(actuator=...)``)
        the commands ``f_cmd, tau_cmd`` and the actuator's ``F_cmd, gamma_cmd`` and
        saturation flags, and its own applied thrust and gimbal angle as ``actuator.F,
        actuator.gamma`` (the response's ``F, gamma``, recomputed from the f, tau the plant
        receives, agree with them to rounding); empty without one. `signal` reads them too.
    actuator : object or None
        The `pvtol_design.model.actuator.ActuatorSpec` of the actuator in the loop (None without
        one, or for an actuator block not made by `make_actuator`).

    Examples
    --------
    >>> from pvtol_design import simulate
    >>> response = simulate(algorithm=1, t_final=5, accelerator="numpy")
    >>> type(response).__name__, response.status, response.t_end
    ('PVTOLResponse', 'ok', 5.0)
    >>> response.output_labels[:6]
    ['x', 'xdot', 'y', 'ydot', 'theta', 'thetadot']
    >>> response.outputs.shape                     # 10 outputs, one column per 0.01 s sample
    (10, 501)
    """

    def __init__(self, time, outputs, states, inputs, *, status, t_end, message, scenario,
                 algorithm, backend, state_labels, sysname, params, extra_outputs=None,
                 actuator=None):
        super().__init__(
            time, outputs, states, inputs,
            output_labels=list(RESPONSE_OUTPUTS), state_labels=list(state_labels),
            input_labels=[REFERENCE], sysname=sysname, params=params,
            title=f"PVTOL closed loop ({scenario.name})", issiso=False,
            success=status == "ok", message=message,
        )
        self.status = status
        self.t_end = float(t_end)
        self.scenario = scenario
        self.algorithm = algorithm
        self.y_d = scenario.y_d
        self.backend = backend
        self.extra_outputs = dict(extra_outputs or {})
        self.actuator = actuator
        self.sample_time: float | None = None  # a sampled-data controller's period [s]
        self.delay = 0.0  # and its delay [s]

    def signal(self, name: str) -> np.ndarray:
        """The samples of one output (``"x"`` ... ``"gamma"``, or of `extra_outputs`) or of time (``"t"``)."""
        if name == "t":
            return self.t
        try:
            index = RESPONSE_OUTPUTS.index(name)
        except ValueError:
            if name in self.extra_outputs:
                return self.extra_outputs[name]
            valid = ", ".join(("t",) + RESPONSE_OUTPUTS + tuple(self.extra_outputs))
            raise ValueError(f"unknown signal {name!r}; choose one of {valid}") from None
        return self.y[index]

    def final_state(self) -> dict[str, float]:
        """The last sample of each state, by name."""
        return {name: float(self.y[i, -1]) for i, name in enumerate(STATES)}


@dataclass(frozen=True)
class _Problem:
    """Everything a back end needs to integrate one closed loop."""

    loop: ct.InterconnectedSystem
    plant: ct.NonlinearIOSystem
    controller: ct.NonlinearIOSystem
    info: ControllerInfo | None
    x0: np.ndarray  # the loop's initial state
    y_d: float
    times: np.ndarray  # output sample times, times[0] = 0, times[-1] = t_final
    rtol: float
    atol: float
    method: str
    state_bound: float
    theta_index: int  # index of theta in the loop's state vector
    check_singular: bool  # stop when |theta| reaches pi/2
    accelerator: str  # for the fast back end: "auto", "numba" or "numpy"
    actuator: ct.InputOutputSystem | None = None  # the actuator block in the loop, if any
    max_step: float | None = None  # largest solver step [s], None: no cap
    sample_time: float | None = None  # sampled-data controller: its period [s] (None: continuous)
    delay: float = 0.0  # sampled-data controller: computation / transport delay [s]
    theta_bound: float = math.pi  # stop as tumbled when |theta| exceeds it (math.inf: never)

    def tumble_stops(self, singular_state: int | None) -> tuple:
        """The tumble stop for the fast back end (`fast.tumble_stops`), given the fused loop's singular state."""
        return fast.tumble_stops(self.theta_index, self.theta_bound, singular_state)


class _StopEvent:
    """A terminal `solve_ivp` event that remembers where it fired.

    solve_ivp locates a terminal event by root finding on its dense output, but
    python-control's `input_output_response` does not pass ``t_events`` on, so the event
    keeps the earliest (t, x) at which its function was <= 0: the located root, to the
    root finder's tolerance.
    """

    terminal = True
    direction = 0.0

    def __init__(self, function: Callable[[np.ndarray], float]):
        self.function = function
        self.hit: tuple[float, np.ndarray] | None = None

    def __call__(self, t: float, x: np.ndarray) -> float:
        value = self.function(x)
        if value <= 0 and (self.hit is None or t < self.hit[0]):
            self.hit = (float(t), np.array(x, dtype=float))
        return value


def _bound_function(bound: float) -> Callable[[np.ndarray], float]:
    def function(x):
        size = np.max(np.abs(x))
        return float(bound - size) if np.isfinite(size) else -1.0

    return function


def _singular_function(index: int) -> Callable[[np.ndarray], float]:
    def function(x):
        return (math.pi / 2 - SINGULAR_MARGIN) - abs(float(x[index]))

    return function


def _tumble_function(index: int, bound: float) -> Callable[[np.ndarray], float]:
    def function(x):
        return bound - abs(float(x[index]))

    return function


def _run_python_control(problem: _Problem) -> _Trajectory:
    """Integrate with `control.input_output_response` (scipy `solve_ivp` underneath).

    A sampled-data run goes to `_run_python_control_sampled`.

    Early stops are terminal `solve_ivp` events passed through ``solve_ivp_kwargs``
    (python-control 0.10.2 forwards them to `solve_ivp`): the state bound (a non-finite
    state counts as beyond it), |theta| = theta_bound (a tumble) and, under Algorithms 2 and
    3, |theta| = pi/2. The outputs are python-control's, at the sample times reached before
    the stop.
    """
    if problem.sample_time is not None:
        return _run_python_control_sampled(problem)
    bound = _StopEvent(_bound_function(problem.state_bound))
    events = [bound]
    singular = None
    if problem.check_singular:
        singular = _StopEvent(_singular_function(problem.theta_index))
        events.append(singular)
    tumble = None
    if problem.tumble_stops(problem.theta_index if problem.check_singular else None):
        tumble = _StopEvent(_tumble_function(problem.theta_index, problem.theta_bound))
        events.append(tumble)
    solver = {"method": problem.method, "rtol": problem.rtol, "atol": problem.atol, "events": events}
    if problem.max_step is not None:
        solver["max_step"] = problem.max_step
    response = ct.input_output_response(
        problem.loop,
        problem.times,
        problem.y_d,
        problem.x0,
        ignore_errors=True,
        solve_ivp_kwargs=solver,
    )
    t = np.asarray(response.t, dtype=float)
    states = np.asarray(response.x, dtype=float).reshape(problem.x0.size, -1)
    outputs = np.asarray(response.y, dtype=float).reshape(len(problem.loop.output_labels), -1)
    hits = {"diverged": bound.hit, "singular": singular.hit if singular else None,
            "tumbled": tumble.hit if tumble else None}
    return _classify(problem, t, states, outputs, hits, response.success, response.message)


def _classify(problem: _Problem, t, states, outputs, hits, success, message) -> _Trajectory:
    """`outcome.classify` for a problem: status, end time and message of a finished integration."""
    algorithm = problem.info.algorithm if problem.info else "?"
    return classify(float(problem.times[-1]), problem.state_bound, algorithm, t, states, outputs, hits, success, message,
                    theta_bound=problem.theta_bound)


def _run_fast(problem: _Problem) -> _Trajectory:
    """Integrate the fused right-hand side of the same loop (`pvtol_design.simulation.fast`).

    The loop's blocks are evaluated once per call, wired by the interconnection's own
    signal map, by RK45 with scipy's step control: compiled with numba when it is
    installed, else `scipy.integrate.solve_ivp` on the fused numpy function; a tumble
    (|theta| > theta_bound) is one more stop of either (`fast.tumble_stops`). Outputs are
    the fused loop's outputs at the sample times reached.
    """
    if problem.sample_time is not None:
        return _run_fast_sampled(problem)
    loop = fast.fuse(problem.loop)
    light.remember(loop)  # so that later processes can run this loop without python-control
    p = loop.param_vector()
    ext = np.array([problem.y_d], dtype=float)
    ys, n_out, t_end, code = fast.integrate_dense(
        loop, problem.x0, problem.times, ext, p, rtol=problem.rtol, atol=problem.atol,
        bound=problem.state_bound, accelerator=problem.accelerator, method=problem.method,
        max_step=math.inf if problem.max_step is None else problem.max_step,
        extra_stops=problem.tumble_stops(loop.singular_state),
    )
    t = problem.times[:n_out]
    states = ys[:n_out].T
    if loop.native:  # the kernels take every sample at once
        outputs = loop.outputs(t, states, ext[:, None], p[:, None])
    else:
        outputs = np.column_stack([loop.outputs(tk, states[:, k], ext, p) for k, tk in enumerate(t)])
        outputs = outputs.reshape(len(loop.output_labels), t.size)
    message = "step size fell below the resolution of t" if code == integrate.FAILED else None
    return _classify(problem, t, states, outputs, _hits(code, t_end), code == integrate.OK, message)


def _hits(code: int, t_end: float) -> dict:
    """The `classify` hits of a fast back end's stop code."""
    return {
        "diverged": (t_end, None) if code == integrate.DIVERGED else None,
        "singular": (t_end, None) if code == integrate.SINGULAR else None,
        "tumbled": (t_end, None) if code == fast.TUMBLED else None,
    }


def _run_fast_sampled(problem: _Problem) -> _Trajectory:
    """The loop with its controller sampled every Ts and held (after the delay): fused, RK45
    between switching instants (`fast.integrate_sampled`)."""
    loop = fast.fuse(problem.loop, hold=problem.controller.name)
    p = loop.param_vector()
    ext = np.array([problem.y_d], dtype=float)
    ys, us, n_out, t_end, code = fast.integrate_sampled(
        loop, problem.x0, problem.times, ext, p, rtol=problem.rtol, atol=problem.atol,
        bound=problem.state_bound, sample_time=problem.sample_time, delay=problem.delay,
        accelerator=problem.accelerator, max_step=math.inf if problem.max_step is None else problem.max_step,
        extra_stops=problem.tumble_stops(loop.singular_state),
    )
    t = problem.times[:n_out]
    states = ys[:n_out].T
    ext_all = np.vstack([np.broadcast_to(ext[:, None], (ext.size, n_out)), us[:n_out].T])
    outputs = loop.outputs(t, states, ext_all, p[:, None])
    message = "step size fell below the resolution of t" if code == integrate.FAILED else None
    return _classify(problem, t, states, outputs, _hits(code, t_end), code == integrate.OK, message)


def _run_python_control_sampled(problem: _Problem) -> _Trajectory:
    """The reference of sampled-data runs, from python-control pieces only.

    The plant block alone is integrated by `control.input_output_response` between
    switching instants with its inputs held (python-control cannot simulate a continuous
    plant with a discrete controller in one interconnection), and the controller block's
    own output function gives each command at the sample instants; the schedule is
    `fast.run_sampled`'s. Loops with an actuator are not covered.
    """
    if problem.actuator is not None:
        raise ValueError("the python-control reference of a sampled-data run covers loops without an actuator")
    plant, controller = problem.plant, problem.controller
    solver = {"method": problem.method, "rtol": problem.rtol, "atol": problem.atol}
    if problem.max_step is not None:
        solver["max_step"] = problem.max_step

    def segment(t, seg_end, y, held, inside):
        times = np.unique(np.concatenate([[t], inside, [seg_end]]))
        r = ct.input_output_response(plant, times, np.repeat(held[:, None], times.size, axis=1), y,
                                     solve_ivp_kwargs=solver)
        x = np.asarray(r.x, dtype=float)
        values = x[:, np.searchsorted(times, inside)].T if inside.size else None
        return values, x[:, -1], bool(r.success)

    def command(t, y, held):
        return np.asarray(controller.output(t, [], np.concatenate([y, [problem.y_d]])), dtype=float).reshape(-1)

    tumbles = bool(problem.tumble_stops(_THETA if problem.check_singular else None))

    def check(y):
        if problem.check_singular and abs(y[_THETA]) >= math.pi / 2 - SINGULAR_MARGIN:
            return integrate.SINGULAR
        if tumbles and abs(y[_THETA]) > problem.theta_bound:
            return fast.TUMBLED
        return 0

    ys, us, n_out, t_end, code = fast.run_sampled(
        segment, command, check, problem.x0, problem.times, len(INPUTS), problem.state_bound,
        problem.sample_time, problem.delay,
    )
    t = problem.times[:n_out]
    states = ys[:n_out].T
    outputs = np.vstack([states, us[:n_out].T])  # the loop's outputs: the states, then f, tau
    return _classify(problem, t, states, outputs, _hits(code, t_end), code == integrate.OK, None)


#: Largest solver step [s] `simulate` uses by default with an actuator that limits (see its
#: ``max_step``).
ACTUATOR_MAX_STEP = 1.0

#: Integration back ends by name: each maps a `_Problem` to a `_Trajectory`.
_BACKENDS: dict[str, Callable[[_Problem], _Trajectory]] = {
    "fast": _run_fast,
    "python-control": _run_python_control,
}


def _resolve_scenario(scenario: Scenario | str | None) -> Scenario | None:
    if scenario is None or isinstance(scenario, Scenario):
        return scenario
    if isinstance(scenario, str):
        return get_scenario(scenario)
    raise TypeError(f"scenario must be a Scenario or a name, got {type(scenario).__name__}")


def simulate(
    controller: ct.NonlinearIOSystem | None = None,
    *,
    algorithm: int | str | None = None,
    scenario: Scenario | str | None = None,
    x0: Sequence[float] | None = None,
    y_d: float | None = None,
    t_final: float | None = None,
    params: PVTOLParams = PVTOLParams(),
    plant: ct.NonlinearIOSystem | None = None,
    dt: float = 0.01,
    rtol: float = 1e-9,
    atol: float = 1e-11,
    method: str = "RK45",
    backend: str = "fast",
    accelerator: str = "auto",
    state_bound: float = 1e4,
    actuator=None,
    max_step: float | None = None,
    sample_time: float | None = None,
    delay: float = 0.0,
    theta_bound: float = math.pi,
    drag: float = 0.0,
    wind=None,
) -> PVTOLResponse:
    """Simulate the PVTOL under one of the paper's controllers (or any controller block).

    Parameters
    ----------
    controller : control.NonlinearIOSystem, optional
        Inputs ``x, xdot, y, ydot, theta, thetadot, y_d``, outputs ``f, tau``, as made by
        `pvtol_design.controllers.algorithms.make_controller`. Default: ``make_controller(algorithm,
        params=params)`` (paper tuning, nominal model = the plant's).
    algorithm : {1, 2, 3, "lqr"}, optional
        Which paper controller to build when `controller` is not given (or ``"lqr"``, the
        LQR of `pvtol_design.controllers.lqr`, whose scenario is Algorithm 1's); if it is, must agree
        with it. Default: the scenario's algorithm.
    scenario : Scenario or str, optional
        Initial state, reference and duration (a name of `scenarios.PAPER_SCENARIOS`,
        e.g. ``"paper-alg2"``). Default: the paper's scenario of the algorithm.
    x0 : sequence of 6 floats, optional
        Initial state in `params.STATES` order; overrides the scenario's.
    y_d : float, optional
        Desired altitude [m]; overrides the scenario's.
    t_final : float, optional
        Duration [s]; overrides the scenario's.
    params : PVTOLParams, optional
        The vehicle: used for the plant, and for the default controller's nominal model,
        when those are not given.
    plant : control.NonlinearIOSystem, optional
        Plant block (default ``make_plant(params, drag=drag, disturbances=...)``); needs
        inputs ``f, tau``, outputs the states and an ``arm_length`` parameter (for gamma).
    drag : float, optional
        Viscous drag coefficient c >= 0 of the default plant [N s/m] (issue 12; default 0,
        the paper's plant). Not together with `plant`.
    wind : environment.Wind, optional
        A deterministic disturbance (constant wind, step or sinusoidal gust) on the default
        plant, as a source block in the loop (`closed_loop`'s ``disturbance``). Still air
        (None or a `Wind` that is zero) leaves the loop exactly as without it.
    dt : float, optional
        Spacing of the output samples [s] (the solver's steps are adaptive).
    rtol, atol : float, optional
        Solver tolerances (default 1e-9 and 1e-11, see Notes).
    method : str, optional
        `scipy.integrate.solve_ivp` method, one of `METHODS` (default ``"RK45"``).
    backend : {"fast", "python-control"}, optional
        Integration back end. ``"fast"`` (default) integrates one fused right-hand side of
        the same blocks (`pvtol_design.simulation.fast`) with RK45 and scipy's step control;
        ``"python-control"`` is `control.input_output_response`, the reference.
    accelerator : {"auto", "numba", "numpy"}, optional
        For ``backend="fast"``: compile with numba (``"auto"`` does when numba is
        installed) or run the fused numpy function under `scipy.integrate.solve_ivp`.
    state_bound : float, optional
        A run stops as ``"diverged"`` when a state's magnitude exceeds this (default 1e4:
        a tumbling vehicle's spin rate grows without bound, and the solver's steps with it).
    theta_bound : float, optional
        A run stops as ``"diverged"`` when |theta| exceeds this [rad] (default pi: the
        vehicle tumbled, turned past upside down), as `pvtol_design.analysis.sweeps.basin`
        and ``montecarlo`` classify it; the message says it tumbled. Must be > 0;
        ``math.inf`` turns the stop off. Under Algorithms 2 and 3 the |theta| = pi/2 stop
        fires first for any bound >= pi/2.
    actuator : actuator.ActuatorSpec or control.InputOutputSystem, optional
        A thrust-vectoring actuator between controller and plant (issue 5): a spec (its
        block is made for the plant's arm length) or a block with inputs ``f_cmd, tau_cmd``
        and outputs ``f, tau`` (`pvtol_design.model.actuator.make_actuator`). Default: none, the
        paper's ideal actuator. A dynamic actuator starts at rest on the limited command of
        t = 0 (`actuator.actuator_initial_state`). The response's f, tau are then what the
        plant receives, F, gamma follow from them by eqs 4-6, and the actuator's other
        outputs are in ``extra_outputs``.
    max_step : float, optional
        Largest solver step [s]. Default: none, except `ACTUATOR_MAX_STEP` (1 s) with an
        actuator that limits (any block other than a limit-free `make_actuator` one): a
        coast at zero thrust is free fall, which RK45 integrates exactly, so its error
        estimate is 0 and its steps grow tenfold each time until one leaps over the end of
        the coast (seen in the paper's Algorithm 3 scenario at a 66 degree gimbal limit).
        Both back ends cap the step as scipy's ``max_step`` does (the fast one in its own
        RK45, the python-control one through `solve_ivp`).

    sample_time : float, optional
        Run the controller as a sampled-data law: it samples the state every
        `sample_time` [s] (from t = 0) and its command is held (zero-order hold) until the
        next one applies. Default None: continuous. The controller must be static (every
        controller of `make_controller` is).
    delay : float, optional
        Computation / transport delay [s] of a sampled-data controller: the command of the
        sample at t_k applies from t_k + delay (0 <= delay, any number of periods up to
        `MAX_DELAY_PERIODS`); before the first one arrives the command computed at x0 holds.
        The fast back end integrates between switching instants with the fused loop
        (`fast.integrate_sampled`); the python-control one with `input_output_response` on
        the plant block and the controller block's output function (loops without an
        actuator).

    Returns
    -------
    PVTOLResponse
        A `control.TimeResponseData` with outputs ``x, xdot, y, ydot, theta, thetadot,
        f, tau, F, gamma`` (F, gamma by eqs 4-6 from the f, tau the plant receives), plus
        ``status``, ``t_end``, ``message``, ``scenario``, ``algorithm``, ``y_d``.

    Raises
    ------
    ValueError
        Conflicting or missing options, a bad value, or an initial state that is already
        beyond `state_bound`, has |theta| > `theta_bound` or (Algorithms 2, 3) is at
        |theta| >= pi/2.

    Notes
    -----
    Early stops are terminal events of `scipy.integrate.solve_ivp` (python-control 0.10.2
    forwards ``solve_ivp_kwargs`` to it): a state beyond `state_bound` or non-finite gives
    status ``"diverged"``, and so does |theta| beyond `theta_bound` (a tumble: the message
    says "tumbled"); under a controller that divides by cos theta (Algorithms 2 and
    3, eqs 32 and 42) |theta| reaching pi/2 gives ``"singular"``. ``t_end`` is the located
    event time and `message` names it; the samples end at the last sample time before it.
    The run never continues into NaNs.

    Accuracy: python-control's default (RK45 at rtol 1e-3) cannot show the paper's 1e-6
    steady-state errors. At the defaults (RK45, rtol 1e-9, atol 1e-11) the states of the
    paper scenarios stay within 1e-10 (Algorithm 1), 5e-9 (Algorithm 3) and 1.2e-7
    (Algorithm 2, whose limit cycle amplifies every rounding) of a DOP853 reference at
    rtol 1e-12, atol 1e-14, over the whole run; at rtol 1e-8, atol 1e-10 the errors are
    about ten times larger.

    Examples
    --------
    The paper's scenario for Algorithm 1 (sec 2.1.1, Fig 3):

    >>> resp = simulate(algorithm=1)
    >>> resp.status, float(resp.t[-1])
    ('ok', 30.0)
    >>> bool(abs(resp.signal("y")[-1] - 1.0) < 1e-6)
    True

    A retuned Algorithm 2 from another initial state:

    >>> from pvtol_design.controllers.algorithms import make_controller
    >>> resp = simulate(make_controller(2, a=0.05), x0=(1, 0, 0, 0, 0, 0), y_d=5, t_final=20)
    >>> resp.algorithm, resp.y_d
    (2, 5.0)
    >>> resp.outputs.shape
    (10, 2001)

    A spin-up that makes Algorithm 2 singular (|theta| reaches pi/2):

    >>> simulate(algorithm=2, x0=(0, 0, 0, 0, 0, 30), t_final=10).status
    'singular'

    Algorithm 1 from far away (sec 3): the vehicle tumbles, |theta| passes pi:

    >>> resp = simulate(algorithm=1, x0=(10, 0, 1, 0, 0, 0))
    >>> resp.status, resp.message.startswith("tumbled at t = ")
    ('diverged', True)
    """
    _check_choices(accelerator, backend, method)
    dt, rtol, atol = check_positive("dt", dt), check_positive("rtol", rtol), check_positive("atol", atol)
    state_bound = check_positive("state_bound", state_bound)
    theta_bound = _check_theta_bound(theta_bound)
    if not isinstance(params, PVTOLParams):
        raise TypeError(f"params must be a PVTOLParams, got {type(params).__name__}")
    base = _resolve_scenario(scenario)
    controller, algorithm = _resolve_controller(controller, algorithm, base, params)
    info, mpc = controller_info(controller), mpc_info(controller)
    run = _resolve_run(base, algorithm, x0, y_d, t_final)

    plant, source = _open_air_plant(plant, params, drag, wind)
    if "arm_length" not in plant.params:
        raise ValueError(f"plant {plant.name!r} has no 'arm_length' parameter (needed for gamma)")
    actuator_block = _actuator_block(actuator, plant)
    loop = closed_loop(plant, controller, actuator=actuator_block, disturbance=source)
    if max_step is not None:
        max_step = check_positive("max_step", max_step)
    elif actuator_block is not None and _limits(actuator_block):
        max_step = ACTUATOR_MAX_STEP
    x_init, offset = _initial_state(loop, plant, actuator_block, controller, run)
    check_singular = info is not None and info.divides_by_cos
    _check_start(x_init, run, state_bound, theta_bound, algorithm if check_singular else None)
    sample_time, delay = _resolve_sampling(sample_time, delay, mpc)
    problem = _Problem(
        loop=loop, plant=plant, controller=controller, info=info, x0=x_init, y_d=run.y_d,
        times=time_grid(run.t_final, dt), rtol=rtol, atol=atol, method=method,
        state_bound=state_bound, theta_index=offset + _THETA, check_singular=check_singular,
        accelerator=accelerator, actuator=actuator_block, max_step=max_step,
        sample_time=sample_time, delay=delay, theta_bound=theta_bound,
    )
    traj = _BACKENDS[backend](problem)
    return _response(problem, traj, run, algorithm, backend)


def _check_choices(accelerator: str, backend: str, method: str) -> None:
    if accelerator not in fast.ACCELERATORS:
        raise ValueError(f"accelerator must be one of {', '.join(fast.ACCELERATORS)}, got {accelerator!r}")
    if backend not in _BACKENDS:
        raise ValueError(f"unknown backend {backend!r}; choose one of {', '.join(_BACKENDS)}")
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}; choose one of {', '.join(METHODS)}")


def _resolve_controller(controller, algorithm, base, params: PVTOLParams):
    """(controller block, algorithm): the block given or made for `algorithm` (default the
    scenario's), and the algorithm it runs (None for a block not made by `make_controller`)."""
    if algorithm is not None:
        algorithm = parse_algorithm(algorithm)
    if controller is None:
        if algorithm is None:
            algorithm = base.algorithm if base is not None else None
        if algorithm is None:
            raise ValueError("give a controller, an algorithm or a scenario with an algorithm")
        controller = make_controller(algorithm, params=params)
    info, mpc = controller_info(controller), mpc_info(controller)
    if info is None and mpc is None:
        if algorithm is not None:
            raise ValueError("algorithm applies only to controllers made by make_controller")
        return controller, None
    kind = info.algorithm if info is not None else mpc.kind
    if algorithm is not None and algorithm != kind:
        raise ValueError(f"algorithm={algorithm} conflicts with the controller, which runs Algorithm {kind}")
    return controller, kind


def _resolve_run(base, algorithm, x0, y_d, t_final) -> Scenario:
    """The run: the scenario (default the algorithm's paper scenario) with x0, y_d, t_final
    overriding it; all three without a scenario."""
    if base is None and algorithm is not None:
        base = paper_scenario(algorithm)
    overrides = {"x0": x0, "y_d": y_d, "t_final": t_final}
    given = {k: v for k, v in overrides.items() if v is not None}
    if base is None:
        missing = [k for k in overrides if k not in given]
        if missing:
            raise ValueError(f"give {', '.join(missing)} (or a scenario): the controller has no paper scenario")
        return Scenario("custom", None, x0, y_d, t_final)
    if given:
        return replace(base, name=f"{base.name}-custom", algorithm=algorithm, **given)
    return base


def _initial_state(loop, plant, actuator_block, controller, run: Scenario) -> tuple[np.ndarray, int]:
    """The loop's initial state (the plant's x0, the actuator at its start) and the plant's offset in it."""
    x_init = np.zeros(loop.nstates)
    offset = _state_offset(loop, plant)
    x_init[offset:offset + len(STATES)] = run.x0
    if actuator_block is not None and actuator_block.nstates:
        x_init[_state_offset(loop, actuator_block):][:actuator_block.nstates] = _actuator_start(
            actuator_block, controller, run
        )
    return x_init, offset


def _check_start(x_init, run: Scenario, state_bound: float, theta_bound: float, singular_algorithm) -> None:
    """ValueError when the run would stop at its start: beyond the state bound, at a law's
    singularity |theta| = pi/2 (`singular_algorithm`: the algorithm dividing by cos theta), or tumbled."""
    if np.max(np.abs(x_init)) >= state_bound:
        raise ValueError(f"x0 is already beyond state_bound = {state_bound:g}")
    theta0 = abs(run.x0[_THETA])
    if singular_algorithm is not None and theta0 >= math.pi / 2 - SINGULAR_MARGIN:
        raise ValueError(f"|theta(0)| = {theta0:.6g} >= pi/2: Algorithm {singular_algorithm} divides by cos(theta)")
    if theta0 > theta_bound:
        raise ValueError(
            f"|theta(0)| = {theta0:.6g} > theta_bound = {_theta_bound_text(theta_bound)}: the run "
            "would count as tumbled from the start (theta_bound=math.inf turns that stop off)"
        )


def _resolve_sampling(sample_time, delay, mpc) -> tuple[float | None, float]:
    """(sample_time, delay) checked; an MPC's own Ts when none is given (it must match if given)."""
    sample_time, delay = _check_sampling(sample_time, delay)
    if mpc is not None:  # an MPC is a sampled-data law at the period it was designed for
        if sample_time is None:
            sample_time = mpc.sample_time
        elif not math.isclose(sample_time, mpc.sample_time, rel_tol=1e-12):
            raise ValueError(f"sample_time={sample_time:g} s differs from the MPC's Ts = {mpc.sample_time:g} s "
                             "(it predicts over periods of Ts): leave sample_time out or design it for this period")
    if sample_time is None and delay:
        raise ValueError("delay applies to a sampled-data controller: give sample_time too")
    return sample_time, delay


def _open_air_plant(plant, params: PVTOLParams, drag: float, wind):
    """The plant of a run and its disturbance source (None in still air)."""
    from pvtol_design.model.params import check_drag

    drag = check_drag(drag)
    if wind is not None:
        from pvtol_design.model.environment import Wind

        if not isinstance(wind, Wind):
            raise TypeError(f"wind must be an environment.Wind, got {type(wind).__name__}")
        wind = None if wind.is_still else wind
    if plant is not None:
        if drag or wind is not None:
            raise ValueError("give drag and wind for the default plant, or a plant, not both")
        return plant, None
    plant = make_plant(params, drag=drag, disturbances=wind is not None)
    return plant, None if wind is None else wind.block()


def _state_offset(loop: ct.InterconnectedSystem, plant: ct.NonlinearIOSystem) -> int:
    """Index of the plant's (or another block's) first state in the loop's state vector."""
    offset = 0
    for sys in loop.syslist:
        if sys is plant:
            return offset
        offset += sys.nstates
    raise ValueError("the plant is not part of the closed loop")


def _actuator_block(actuator, plant: ct.NonlinearIOSystem):
    """The actuator block for `simulate`'s ``actuator`` option (None: no actuator)."""
    if actuator is None:
        return None
    from pvtol_design.model.actuator import ActuatorSpec  # lazy: the actuator is optional

    if isinstance(actuator, ActuatorSpec):
        arm = float(plant.params["arm_length"])
        return actuator.block(PVTOLParams(arm_length=arm))
    if isinstance(actuator, ct.InputOutputSystem):
        return actuator
    raise TypeError(
        f"actuator must be an ActuatorSpec or a control.InputOutputSystem, got {type(actuator).__name__}"
    )


def _limits(actuator: ct.InputOutputSystem) -> bool:
    """Whether an actuator block may limit (False only for a limit-free `make_actuator` block)."""
    from pvtol_design.model.actuator import actuator_spec

    spec = actuator_spec(actuator)
    return spec is None or spec.active


def _actuator_start(actuator: ct.InputOutputSystem, controller: ct.NonlinearIOSystem, run: Scenario) -> np.ndarray:
    """Initial state of a dynamic actuator: at rest on the controller's command at t = 0."""
    from pvtol_design.model.actuator import actuator_initial_state

    command = np.asarray(
        controller.output(0.0, np.zeros(controller.nstates), np.array(list(run.x0) + [run.y_d])), dtype=float
    ).reshape(-1)
    labels = list(controller.output_labels)
    return actuator_initial_state(actuator, float(command[labels.index("f")]), float(command[labels.index("tau")]))


def _response(problem: _Problem, traj: _Trajectory, run: Scenario, algorithm, backend) -> PVTOLResponse:
    labels = list(problem.loop.output_labels)
    rows = [traj.outputs[labels.index(name)] for name in STATES + INPUTS]
    f, tau = rows[len(STATES)], rows[len(STATES) + 1]
    thrust, gamma = numeric.thrust_map()(f, tau, float(problem.plant.params["arm_length"]))
    outputs = np.vstack(rows + [np.broadcast_to(thrust, f.shape), np.broadcast_to(gamma, f.shape)])
    extra = {
        (f"actuator.{name}" if name in THRUST_SIGNALS else name): np.asarray(traj.outputs[k], dtype=float)
        for k, name in enumerate(labels)
        if name not in STATES + INPUTS
    }
    spec = None
    if problem.actuator is not None:
        from pvtol_design.model.actuator import actuator_spec

        spec = actuator_spec(problem.actuator)
    return PVTOLResponse(
        traj.t, outputs, traj.states, np.full((1, traj.t.size), problem.y_d),
        status=traj.status, t_end=traj.t_end, message=traj.message, scenario=run,
        algorithm=algorithm, backend=backend, state_labels=problem.loop.state_labels,
        sysname=problem.loop.name, params=dict(problem.loop.params),
        extra_outputs=extra, actuator=spec,
    ) if problem.sample_time is None else _sampled_response(problem, traj, run, algorithm, backend, outputs, extra, spec)


def _sampled_response(problem, traj, run, algorithm, backend, outputs, extra, spec) -> PVTOLResponse:
    response = PVTOLResponse(
        traj.t, outputs, traj.states, np.full((1, traj.t.size), problem.y_d),
        status=traj.status, t_end=traj.t_end, message=traj.message, scenario=run,
        algorithm=algorithm, backend=backend, state_labels=problem.loop.state_labels,
        sysname=problem.loop.name, params=dict(problem.loop.params),
        extra_outputs=extra, actuator=spec,
    )
    response.sample_time, response.delay = problem.sample_time, problem.delay
    return response
