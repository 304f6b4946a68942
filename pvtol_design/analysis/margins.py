"""Stability margins of every controller about hover: classical and disk margins (issue 11, item 1).

Near hover every closed loop of the package is linear to first order (the saturations of
Algorithms 2 and 3 are inactive there, and their 1 / cos(theta) has zero slope at
theta = 0), so its robustness is that of the linearized loop:

- `hover_loop` linearizes the plant block (`pvtol_design.model.plant.make_plant`, eqs 1-3)
  and a controller block (`controllers.algorithms.make_controller`, or the tracking
  controller of `hover_tracking_controller`) about hover at y = y_d with python-control's
  `control.linearize`, by central differences (see its Notes);
- `hover_margins` breaks that loop at the plant inputs (f, tau) and at the plant outputs
  (the six measured states), one loop at a time, and reports the classical margins
  (`control.stability_margins`) and disk margins (`control.disk_margins`) of each, plus
  the multi-loop disk margin at the inputs (both inputs perturbed at once).

Sign convention: the controller's linearization is u = K(s) s_err (u = (f, tau) about
(m g, 0), s_err the state about hover), the plant's is s_err = P(s) u. The loop broken at
the plant inputs is L_i = -K P (2x2), at the plant outputs L_o = -P K (6x6): the closed
loop is the negative-feedback loop of L, with sensitivity S = (I + L)^-1 (python-control's
convention for `stability_margins` and `disk_margins`). A margin is a factor (or phase, or
delay) the loop broken at one point tolerates there before the closed loop loses
stability: loop-at-a-time means one channel is broken and perturbed while every other one
stays closed; multi-loop means independent simultaneous perturbations in every channel of
the break point.

Definitions (every number `LoopMargins.to_dict` reports):

- ``gain_low``, ``gain_high``: the closed loop with the broken channel's loop gain
  multiplied by k is stable for every k in (gain_low, gain_high) (gain_low = 0: any
  reduction; gain_high = inf: any increase). They are the phase crossings of
  `control.stability_margins` (``returnall=True``): the largest crossing gain below 1 and
  the smallest above 1, with their frequencies ``gain_low_frequency``,
  ``gain_high_frequency`` [rad/s].
- ``phase`` [deg] and ``crossover_frequency`` wgc [rad/s]: the smallest |phase margin|
  over the gain crossovers of `control.stability_margins`, and where. It is unsigned: the
  smallest pure phase change, lag or lead, that destabilizes. (python-control's signed PM
  can be negative at a crossover of a broken loop that is itself unstable or marginal, such
  as the loop at ydot under Algorithm 1, whose closed altitude loop leaves poles at +-j;
  there a phase lead destabilizes.)
- ``delay`` [s]: the smallest pure delay in the channel that destabilizes the loop, the
  minimum over every gain crossover of (phase margin in rad, taken in [0, 2 pi)) / wgc
  (PM / wgc when there is one crossover), at ``delay_frequency``.
- ``sensitivity_peak`` Ms = max |S(j w)| = 1 / min |1 + L(j w)|.
- ``disk``: the balanced (skew 0) disk margin alpha = 1 / max |S - 1/2| (Blight, Dailey and
  Gangsaas 1994; Seiler, Packard and Gahinet 2020): every complex gain factor in the disk
  through the real gains [gain_low, gain_high] = [(1 - alpha/2) / (1 + alpha/2),
  (1 + alpha/2) / (1 - alpha/2)] keeps the loop stable, which includes every pure gain in
  that range and every pure phase within +-``phase`` = +-2 atan(alpha / 2) degrees, and
  any combination inside the disk. It is the worst case over frequency, found on a grid of
  `GRID_POINTS_PER_DECADE` points per decade and refined around the worst grid point.

Plant outputs: the controllers are state feedback (the tracking controller adds two
integrators of the same states), so the plant's "outputs" are the six measured states;
each is broken loop-at-a-time (a sensor gain or delay error in that state alone). A
multi-loop disk margin at the outputs is not reported: six simultaneous perturbations on a
rank-2 loop are dominated by the structure, and the structured singular value with six
blocks has no exact closed form (python-control computes it only with slycot, which is not
a dependency). At the inputs the two-block structured singular value is computed exactly
(`multiloop_disk_margin`).

An unstable nominal closed loop has no margins (a margin is the distance to the boundary
of the stable set): `HoverMargins` then reports its closed-loop poles and no margins. This
is the case of Algorithm 2 at the paper's tuning: hover is unstable (poles 0.187 +- 0.572j),
which is why its x keeps oscillating on a limit cycle (sec 2.2.1).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, Sequence

import control as ct
import numpy as np
from scipy import optimize

from pvtol_design.controllers.algorithms import controller_info
from pvtol_design.model.params import INPUTS, REFERENCE, STATES, PVTOLParams, check_finite
from pvtol_design.model.plant import make_plant

__all__ = [
    "DiskMargin",
    "HoverLoop",
    "HoverMargins",
    "LoopMargins",
    "disk_margin",
    "disk_range",
    "frequency_grid",
    "hover_loop",
    "hover_margins",
    "hover_tracking_controller",
    "loop_at_a_time",
    "loop_frequency_grid",
    "loop_margins",
    "margins_of_loop",
    "mpc_hover_margins",
    "multiloop_disk_margin",
    "sampled_frequency_grid",
    "sampled_hover_loop",
    "from_w_plane",
    "w_plane",
    "structured_singular_value",
]

#: Step of the one-sided differences of `control.linearize`; `hover_loop` averages the
#: steps +eps and -eps (a central difference, error O(eps^2) + rounding O(1e-16 / eps)).
LINEARIZATION_STEP = 1e-5
#: Points per decade of the frequency grid of the disk margins and the plots.
GRID_POINTS_PER_DECADE = 50
#: Decades the frequency grid extends below the slowest and above the fastest closed-loop pole.
GRID_DECADES_OUTSIDE = 3
#: A closed-loop pole with a real part above -this (relative to the fastest pole, at
#: least 1e-9) counts as unstable: the loop is not asymptotically stable.
STABILITY_TOLERANCE = 1e-9
#: Gain factors beyond this (or below its inverse) are reported as inf (or 0): a crossing
#: there is rounding of a loop gain that is 0 or infinite (e.g. L(0) = 0 read as 1e-16), and
#: a linear model says nothing about a gain change of 120 dB anyway.
GAIN_LIMIT = 1e6
#: Duration [s] of the zero-length manoeuvre of `hover_tracking_controller`.
TRACKING_HOLD = 1.0


def _json(value: float) -> float | None:
    value = float(value)
    return value if math.isfinite(value) else None


# ---------------------------------------------------------------------------------------
# linearization


@dataclass(frozen=True)
class HoverLoop:
    """The plant and a controller linearized about hover at y = y_d.

    Attributes
    ----------
    plant : control.StateSpace
        P: inputs ``f, tau`` (about m g, 0), states and outputs ``x .. thetadot`` (C = I).
    controller : control.StateSpace
        K: inputs the six states (about hover; y_d held at its value), outputs ``f, tau``;
        static (D only) for Algorithms 1-3 and the LQR, with two states for the tracking
        controller. The loop is u = K(s) P(s) u, no sign in between.
    label : str
        Which controller (``"Algorithm 1"``, ..., ``"LQR"``, ``"tracking"``).
    params : PVTOLParams
        The plant's parameters.
    y_d : float
        The controller's altitude reference [m].
    altitude : float
        The altitude of the closed loop's hover [m]: y_d, or off it when the controller's
        nominal model is not the plant (`hover_loop`).
    """

    plant: ct.StateSpace
    controller: ct.StateSpace
    label: str
    params: PVTOLParams
    y_d: float
    altitude: float

    def loop_at_inputs(self) -> ct.StateSpace:
        """L_i = -K P (2x2): the loop broken at the plant inputs (f, tau)."""
        return ct.ss(-self.controller * self.plant, inputs=list(INPUTS), outputs=list(INPUTS))

    def loop_at_outputs(self) -> ct.StateSpace:
        """L_o = -P K (6x6): the loop broken at the measured states."""
        return ct.ss(-self.plant * self.controller, inputs=list(STATES), outputs=list(STATES))

    def closed_loop_poles(self) -> np.ndarray:
        """Poles of the closed loop, the eigenvalues of its state matrix, sorted by real part."""
        closed = ct.feedback(self.plant, self.controller, sign=1)
        poles = np.linalg.eigvals(closed.A) if closed.nstates else np.zeros(0, complex)
        return poles[np.lexsort((poles.imag, poles.real))]

    @property
    def sample_time(self) -> float | None:
        """The period Ts [s] of a sampled loop (`sampled_hover_loop`), None for a continuous one."""
        dt = self.plant.dt
        return None if dt in (0, None, True) else float(dt)

    def is_stable(self) -> bool:
        """Whether every closed-loop pole has a real part < 0 (a sampled loop: |z| < 1), by
        `STABILITY_TOLERANCE`."""
        poles = self.closed_loop_poles()
        if self.sample_time is not None:
            return bool(np.all(np.abs(poles) < 1.0 - STABILITY_TOLERANCE))
        scale = max(1.0, float(np.max(np.abs(poles)))) if poles.size else 1.0
        return bool(np.all(poles.real < -STABILITY_TOLERANCE * scale))


def _central_linearization(system, x0, u0, t: float) -> ct.StateSpace:
    """`control.linearize` by central differences: the mean of its steps +h and -h."""
    try:
        with np.errstate(over="raise", invalid="raise", divide="raise"):
            ahead = ct.linearize(system, x0, u0, t=t, eps=LINEARIZATION_STEP)
            behind = ct.linearize(system, x0, u0, t=t, eps=-LINEARIZATION_STEP)
    except (FloatingPointError, ZeroDivisionError, OverflowError) as exc:
        raise ValueError(f"{system.name} cannot be linearized at hover: {exc}") from None
    mats = [(getattr(ahead, name) + getattr(behind, name)) / 2 for name in ("A", "B", "C", "D")]
    if not all(np.all(np.isfinite(m)) for m in mats):
        raise ValueError(f"{system.name} cannot be linearized at hover: non-finite derivatives")
    return ct.ss(*mats, inputs=system.input_labels, outputs=system.output_labels, states=system.state_labels)


def _controller_label(controller) -> str:
    info = controller_info(controller)
    if info is None:
        return "tracking" if controller.name.startswith("tracking") else controller.name
    return "LQR" if info.algorithm == "lqr" else f"Algorithm {info.algorithm}"


def hover_loop(
    controller: ct.NonlinearIOSystem, *, params: PVTOLParams = PVTOLParams(), y_d: float = 1.0, t: float = 0.0
) -> HoverLoop:
    """Linearize the plant and `controller` about hover at y = y_d.

    Parameters
    ----------
    controller : control.NonlinearIOSystem
        A controller block with inputs ``x, xdot, y, ydot, theta, thetadot, y_d`` and
        outputs ``f, tau`` (`make_controller`, `hover_tracking_controller`); its states, if
        any, are linearized at 0.
    params : PVTOLParams, optional
        The plant's parameters (default: the paper's).
    y_d : float, optional
        Hover altitude [m] (the linearization does not depend on it).
    t : float, optional
        Time of the linearization (for a time-varying controller).

    Returns
    -------
    HoverLoop

    Raises
    ------
    TypeError
        If `params` is not a `PVTOLParams` or `controller` not a python-control block.
    ValueError
        If the controller's signals are not those of the package's controllers, or its
        law has non-finite derivatives at hover (it cannot be linearized there).

    Notes
    -----
    Hover: theta = 0, all rates 0, x = 0, y = y_d, f = m g, tau = 0 (eqs 1-3); when the
    controller's nominal model differs from the plant, the hover of the closed loop is at
    the altitude where the controller's f equals the plant's m g (`HoverLoop.altitude`).
    The
    linearization is python-control's `control.linearize`, which takes one-sided
    differences (error O(eps)); the mean of its steps +eps and -eps is the central
    difference, with error O(eps^2) + O(1e-16 / eps), about 1e-10 at eps = 1e-5
    (`LINEARIZATION_STEP`). For Algorithm 1 the exact linearized controller follows from
    eq 16: f = m g + m (-y_kd ydot - y_kp (y - y_d)), tau = l (m g theta - k . z).
    """
    if not isinstance(params, PVTOLParams):
        raise TypeError(f"params must be a PVTOLParams, got {type(params).__name__}")
    if not isinstance(controller, ct.NonlinearIOSystem):
        raise TypeError(f"controller must be a python-control NonlinearIOSystem, got {type(controller).__name__}")
    if tuple(controller.input_labels) != STATES + (REFERENCE,) or tuple(controller.output_labels) != INPUTS:
        raise ValueError(
            f"controller {controller.name} must have inputs {', '.join(STATES + (REFERENCE,))} and outputs f, tau"
        )
    y_d = check_finite("y_d", y_d)
    altitude = _hover_altitude(controller, params, y_d, t)
    hover = np.array([0.0, 0.0, altitude, 0.0, 0.0, 0.0])
    plant = _central_linearization(make_plant(params), hover, [params.weight, 0.0], t)
    full = _central_linearization(controller, np.zeros(controller.nstates), np.append(hover, y_d), t)
    n_states = len(STATES)
    gain = ct.ss(full.A, full.B[:, :n_states], full.C, full.D[:, :n_states], inputs=list(STATES),
                 outputs=list(INPUTS), states=full.state_labels)
    return HoverLoop(plant=plant, controller=gain, label=_controller_label(controller), params=params, y_d=y_d,
                     altitude=altitude)


def _hover_altitude(controller, params: PVTOLParams, y_d: float, t: float) -> float:
    """The altitude y at which a static controller's f holds the plant's weight m g (theta = 0, at rest).

    y_d when the controller's nominal model is the plant's; with a mismatch (say a heavier
    plant) the closed loop settles off y_d, where f(y) = m g. Every static law of the
    package is affine in y there (eqs 17, 32, 42; the LQR), so one Newton step is exact; the
    result is checked. A dynamic controller (the tracking controller) is linearized at
    y = y_d: its integrators take up the mismatch and its law is affine in them.
    """
    if controller.nstates:
        return y_d

    def command(y):
        with np.errstate(over="raise", invalid="raise", divide="raise"):
            return np.asarray(controller.output(t, [], [0.0, 0.0, y, 0.0, 0.0, 0.0, y_d]), dtype=float)

    try:
        step = LINEARIZATION_STEP * max(1.0, abs(y_d))
        force = float(command(y_d)[0])
        slope = (float(command(y_d + step)[0]) - float(command(y_d - step)[0])) / (2 * step)
        altitude = y_d if force == params.weight else y_d + (params.weight - force) / slope
        residual = command(altitude)
    except (FloatingPointError, ZeroDivisionError, OverflowError) as exc:
        raise ValueError(f"{controller.name} cannot be linearized at hover: {exc}") from None
    if not (math.isfinite(force) and math.isfinite(slope) and np.all(np.isfinite(residual))):
        raise ValueError(f"{controller.name} cannot be linearized at hover: its output is not finite there")
    scale = max(1.0, params.weight)
    if not (math.isfinite(altitude) and abs(residual[0] - params.weight) <= 1e-9 * scale
            and abs(residual[1]) <= 1e-9 * scale * params.arm_length):
        raise ValueError(f"{controller.name} holds this plant in no hover: f = m g, tau = 0 has no solution at rest")
    return float(altitude)


def hover_tracking_controller(params: PVTOLParams = PVTOLParams(), *, y_d: float = 1.0) -> ct.NonlinearIOSystem:
    """The trajectory-tracking controller (`controllers.tracking`) holding hover at (0, y_d).

    Its reference is a zero-length manoeuvre from (0, y_d) to (0, y_d) (no solver runs:
    the boundary conditions fix the trajectory), so the controller is time-invariant and
    its linearization about hover is that of the loop the tracking controller closes at the
    end of every manoeuvre: feedforward m g plus the LQR in flat-point coordinates with
    integral action (default weights).
    """
    from pvtol_design.controllers.tracking import make_tracking_controller
    from pvtol_design.model.flat import plan_point_to_point

    y_d = check_finite("y_d", y_d)
    traj = plan_point_to_point((0.0, y_d), (0.0, y_d), TRACKING_HOLD, params=params)
    return make_tracking_controller(traj)


def sampled_hover_loop(
    a_d, b_d, gain, sample_time: float, *, params: PVTOLParams = PVTOLParams(), y_d: float = 1.0,
    label: str = "sampled state feedback",
) -> HoverLoop:
    """The loop of a sampled state feedback u = -K z about hover, held by a zero-order hold.

    Parameters
    ----------
    a_d, b_d : array_like, (6, 6) and (6, 2)
        The plant's hover linearization discretized at Ts: z_{k+1} = A_d z_k + B_d v_k,
        z the state about hover, v = (f - m g, tau).
    gain : array_like, (2, 6)
        K of v_k = -K z_k.
    sample_time : float
        Ts [s], > 0.
    params, y_d, label
        As `HoverLoop`.

    Returns
    -------
    HoverLoop
        With discrete-time P (dt = Ts) and K = -gain, so that the loop broken at the plant
        inputs is L_i(z) = gain (zI - A_d)^-1 B_d (`HoverLoop.loop_at_inputs`).

    Notes
    -----
    The sampled loop is exactly this discrete one at the sampling instants (ZOH at Ts); its
    margins are taken on the unit circle up to the Nyquist frequency (`margins_of_loop`).
    """
    ts = check_finite("sample_time", sample_time)
    if ts <= 0:
        raise ValueError(f"sample_time must be > 0, got {ts:g}")
    a_d, b_d, gain = (np.asarray(m, dtype=float) for m in (a_d, b_d, gain))
    n, m = len(STATES), len(INPUTS)
    if a_d.shape != (n, n) or b_d.shape != (n, m) or gain.shape != (m, n):
        raise ValueError(f"a_d, b_d, gain must be ({n}, {n}), ({n}, {m}), ({m}, {n}), "
                         f"got {a_d.shape}, {b_d.shape}, {gain.shape}")
    if not all(np.all(np.isfinite(x)) for x in (a_d, b_d, gain)):
        raise ValueError("a_d, b_d and gain must be finite")
    plant = ct.ss(a_d, b_d, np.eye(n), np.zeros((n, m)), ts, inputs=list(INPUTS), outputs=list(STATES),
                  states=list(STATES))
    controller = ct.ss(np.zeros((0, 0)), np.zeros((0, n)), np.zeros((m, 0)), -gain, ts, inputs=list(STATES),
                       outputs=list(INPUTS))
    y_d = check_finite("y_d", y_d)
    return HoverLoop(plant=plant, controller=controller, label=label, params=params, y_d=y_d, altitude=y_d)


def mpc_hover_margins(design, *, y_d: float = 1.0, kind: str = "mpc") -> HoverMargins:
    """Margins of an MPC's unconstrained loop about hover: its discrete LQR sampled at Ts.

    Near hover no limit of the MPC is active, and there its first move is exactly the
    discrete LQR's, v = -K z (`controllers.mpc`: the terminal cost is the Riccati P), held
    for Ts by a zero-order hold; the nonlinear MPC (`kind` ``"nmpc"``) has the same
    linearization (its RK4 prediction of the hover model, the same Q, R and P; without drag
    the hover A is nilpotent, so RK4 of it is the ZOH model exactly, and its first move
    near hover is -K z to second order: tests/test_margins_mpc.py). These are
    the margins of that loop (`sampled_hover_loop`, `margins_of_loop`), with the limits
    inactive: they say nothing about a manoeuvre that meets a limit.

    Parameters
    ----------
    design : controllers.mpc.MPCDesign
        From `controllers.mpc.mpc_design` (a, b: the ZOH model at Ts; k: the LQR gain).
    y_d : float, optional
        Hover altitude [m] (the margins do not depend on it).
    kind : {"mpc", "nmpc"}, optional
        Which controller, for the label.
    """
    from pvtol_design.controllers.mpc import MPCDesign

    if not isinstance(design, MPCDesign):
        raise TypeError(f"design must be an MPCDesign, got {type(design).__name__}")
    if kind not in ("mpc", "nmpc"):
        raise ValueError(f"kind must be 'mpc' or 'nmpc', got {kind!r}")
    label = (f"{'MPC' if kind == 'mpc' else 'NMPC'} (unconstrained: the discrete LQR sampled at "
             f"Ts = {design.sample_time:g} s, ZOH, horizon {design.horizon})")
    loop = sampled_hover_loop(design.a, design.b, design.k, design.sample_time, params=design.params, y_d=y_d,
                              label=label)
    return margins_of_loop(loop)


# ---------------------------------------------------------------------------------------
# disk margins


@dataclass(frozen=True)
class DiskMargin:
    """A disk margin and the gains and phases it guarantees.

    Attributes
    ----------
    alpha : float
        Disk size: 1 / max_w mu(S(jw) + (skew - 1) / 2 I) (|.| for one loop).
    skew : float
        0 balanced (the default), 1 the sensitivity S, -1 the complementary sensitivity T.
    gain_low, gain_high : float
        Real-axis intercepts of the disk of gain factors: every gain in
        [gain_low, gain_high] is tolerated (in every perturbed channel at once).
    phase : float
        Every phase change within +-phase [deg] is tolerated (at unit gain).
    frequency : float
        Where the worst case occurs [rad/s].
    """

    alpha: float
    skew: float
    gain_low: float
    gain_high: float
    phase: float
    frequency: float

    def to_dict(self) -> dict:
        """Plain floats, inf and nan as None (``gain_high`` None: any increase)."""
        return {
            "alpha": _json(self.alpha), "skew": self.skew, "gain_low": _json(self.gain_low),
            "gain_high": _json(self.gain_high), "phase_deg": _json(self.phase), "frequency": _json(self.frequency),
        }


def disk_range(alpha: float, skew: float = 0.0) -> tuple[float, float, float]:
    """Gain range [low, high] and phase [deg] guaranteed by a disk margin `alpha` of skew `skew`.

    The formulas of `control.disk_margins` (Seiler, Packard and Gahinet 2020): the
    disk of gain factors meets the real axis at
    low = (1 - alpha (1 - skew) / 2) / (1 + alpha (1 + skew) / 2) and
    high = (1 + alpha (1 - skew) / 2) / (1 - alpha (1 + skew) / 2) (inf when the
    denominator is <= 0), and the largest pure phase in it is
    arccos((1 + low high) / (low + high)) (90 degrees when high is inf). A high above
    `GAIN_LIMIT` is reported as inf and a low below its inverse as 0.

    Examples
    --------
    >>> low, high, phase = disk_range(2 / 3)
    >>> round(low, 12), round(high, 12), round(phase, 6)
    (0.5, 2.0, 36.869898)
    """
    low = (1 - alpha * (1 - skew) / 2) / (1 + alpha * (1 + skew) / 2)
    denominator = 1 - alpha * (1 + skew) / 2
    high = (1 + alpha * (1 - skew) / 2) / denominator if denominator > 0 else math.inf
    if math.isinf(high):
        phase = 90.0
    else:
        cosine = (1 + low * high) / (low + high)
        phase = math.degrees(math.acos(cosine)) if abs(cosine) < 1 else math.inf
    if high >= GAIN_LIMIT:
        high, phase = math.inf, 90.0
    return (0.0 if low <= 1 / GAIN_LIMIT else low), high, phase


def structured_singular_value(matrices: np.ndarray) -> np.ndarray:
    """mu of 1x1 or 2x2 matrices for a diagonal structure of complex scalars, exactly.

    Parameters
    ----------
    matrices : array_like, shape (N, n, n), n = 1 or 2
        Complex matrices M.

    Returns
    -------
    ndarray, shape (N,)
        mu(M) for Delta = diag(delta_1, ..., delta_n), delta_i complex.

    Notes
    -----
    For two complex scalar blocks (2 S + F = 2 <= 3) mu equals its D-scaled upper bound
    min_d sigma_max(D M D^-1), D = diag(d, 1) (Packard and Doyle 1993). D M D^-1 keeps
    det M and the diagonal and scales the off-diagonal entries by d and 1 / d; for a 2x2
    matrix sigma_max^2 = (F + sqrt(F^2 - 4 |det M|^2)) / 2 grows with the Frobenius norm
    squared F = |m11|^2 + |m22|^2 + d^2 |m12|^2 + |m21|^2 / d^2, smallest at
    d^2 = |m21| / |m12|, where F = |m11|^2 + |m22|^2 + 2 |m12| |m21|. This is what
    python-control's MIMO `disk_margins` gets from slycot's ``ab13md`` (an upper bound
    that is exact here), without needing slycot.
    """
    m = np.asarray(matrices, dtype=complex)
    if m.ndim != 3 or m.shape[1] != m.shape[2] or m.shape[1] not in (1, 2):
        raise ValueError(f"matrices must have shape (N, 1, 1) or (N, 2, 2), got {m.shape}")
    if m.shape[1] == 1:
        return np.abs(m[:, 0, 0])
    frob = np.abs(m[:, 0, 0]) ** 2 + np.abs(m[:, 1, 1]) ** 2 + 2 * np.abs(m[:, 0, 1]) * np.abs(m[:, 1, 0])
    det = np.abs(m[:, 0, 0] * m[:, 1, 1] - m[:, 0, 1] * m[:, 1, 0])
    return np.sqrt((frob + np.sqrt(np.maximum(frob**2 - 4 * det**2, 0.0))) / 2)


def _frequency_matrices(system: ct.StateSpace, omega: np.ndarray) -> np.ndarray:
    """G(j w) as an array of shape (N, outputs, inputs); G(exp(j w Ts)) for a sampled system."""
    omega = np.asarray(omega, dtype=float)
    dt = system.dt
    points = 1j * omega if dt in (0, None, True) else np.exp(1j * omega * float(dt))
    response = system(points, squeeze=False)
    return np.moveaxis(np.asarray(response, dtype=complex), -1, 0)


def frequency_grid(poles: Sequence[complex]) -> np.ndarray:
    """Log-spaced frequencies [rad/s] around the closed-loop poles (`GRID_POINTS_PER_DECADE`)."""
    sizes = np.abs(np.asarray(poles, dtype=complex))
    sizes = sizes[sizes > 0]
    low, high = (float(sizes.min()), float(sizes.max())) if sizes.size else (1.0, 1.0)
    start, stop = math.log10(low) - GRID_DECADES_OUTSIDE, math.log10(high) + GRID_DECADES_OUTSIDE
    return np.logspace(start, stop, int(math.ceil((stop - start) * GRID_POINTS_PER_DECADE)) + 1)


def sampled_frequency_grid(poles: Sequence[complex], sample_time: float) -> np.ndarray:
    """`frequency_grid` of a loop sampled every Ts, cut at the Nyquist frequency pi / Ts.

    The z-plane poles are mapped to their continuous equivalents s = log(z) / Ts (a pole at
    z = 0, a deadbeat mode, has none and is left out) for the grid's span; frequencies above
    pi / Ts alias onto those below it, so the grid ends at pi / Ts itself.
    """
    z = np.asarray(poles, dtype=complex)
    z = z[np.abs(z) > 0]
    nyquist = math.pi / sample_time
    omega = frequency_grid(np.log(z) / sample_time)
    omega = omega[omega < nyquist]
    return np.append(omega, nyquist)


def loop_frequency_grid(loop: HoverLoop, poles: Sequence[complex]) -> np.ndarray:
    """The frequency grid [rad/s] of a loop's margins: `frequency_grid` of its closed-loop
    poles, or `sampled_frequency_grid` for a sampled loop."""
    ts = loop.sample_time
    return frequency_grid(poles) if ts is None else sampled_frequency_grid(poles, ts)


def _worst_case(alpha_of: Callable[[np.ndarray], np.ndarray], omega: np.ndarray) -> tuple[float, float]:
    """The smallest disk size over frequency: on the grid, then refined between the neighbours."""
    values = alpha_of(omega)
    i = int(np.argmin(values))
    best, where = float(values[i]), float(omega[i])
    if 0 < i < omega.size - 1:
        found = optimize.minimize_scalar(
            lambda logw: float(alpha_of(np.array([math.exp(logw)]))[0]),
            bounds=(math.log(omega[i - 1]), math.log(omega[i + 1])), method="bounded",
            options={"xatol": 1e-10},
        )
        if found.fun < best:
            best, where = float(found.fun), math.exp(found.x)
    return best, where


def _disk(alpha: float, skew: float, frequency: float) -> DiskMargin:
    low, high, phase = disk_range(alpha, skew)
    return DiskMargin(alpha=alpha, skew=skew, gain_low=low, gain_high=high, phase=phase, frequency=frequency)


def disk_margin(loop: ct.StateSpace, omega: np.ndarray, *, skew: float = 0.0) -> DiskMargin:
    """Disk margin of a SISO loop by `control.disk_margins`, the worst case refined off the grid.

    Parameters
    ----------
    loop : control.StateSpace
        SISO loop transfer L (negative feedback: S = 1 / (1 + L)).
    omega : array_like
        Frequency grid [rad/s] (`frequency_grid`).
    skew : float, optional
        0 balanced (default), 1 for S, -1 for T.

    Returns
    -------
    DiskMargin
    """
    omega = np.asarray(omega, dtype=float)

    def alpha_of(w):
        return np.asarray(ct.disk_margins(loop, np.asarray(w, dtype=float), skew=skew, returnall=True)[0], float)

    alpha, frequency = _worst_case(alpha_of, omega)
    return _disk(alpha, skew, frequency)


def multiloop_disk_margin(loop: ct.StateSpace, omega: np.ndarray, *, skew: float = 0.0) -> DiskMargin:
    """Multi-loop disk margin of a 1x1 or 2x2 loop: independent disks in every channel at once.

    alpha = 1 / max_w mu(S(jw) + (skew - 1) / 2 I), S = (I + L)^-1, with mu of the diagonal
    structure of complex scalars (`structured_singular_value`, exact for two channels):
    the definition of python-control's MIMO `disk_margins`, which needs slycot.
    """
    omega = np.asarray(omega, dtype=float)
    n = loop.ninputs
    if loop.noutputs != n:
        raise ValueError("the loop must be square")
    eye = np.eye(n)

    def alpha_of(w):
        sens = np.linalg.inv(eye + _frequency_matrices(loop, w))
        with np.errstate(divide="ignore"):
            return 1.0 / structured_singular_value(sens + (skew - 1) / 2 * eye)

    alpha, frequency = _worst_case(alpha_of, omega)
    return _disk(alpha, skew, frequency)


# ---------------------------------------------------------------------------------------
# classical margins of one broken loop


@dataclass(frozen=True)
class LoopMargins:
    """Margins of one loop broken at one channel (the others closed); see the module docstring.

    Attributes
    ----------
    channel : str
        The broken signal (``f``, ``tau`` or a state name).
    gain_low, gain_high : float
        Stable for every gain factor in (gain_low, gain_high) in this channel.
    gain_low_frequency, gain_high_frequency : float
        Phase crossover frequencies of those limits [rad/s] (nan: none).
    phase : float
        Phase margin [deg], unsigned: the smallest |PM| over the gain crossovers (inf: |L|
        never crosses 1).
    crossover_frequency : float
        Gain crossover frequency of the phase margin [rad/s] (nan: none).
    delay : float
        Delay margin [s] (inf: no gain crossover).
    delay_frequency : float
        Gain crossover at which the delay margin is reached [rad/s].
    sensitivity_peak : float
        Ms = max |1 / (1 + L(jw))|.
    disk : DiskMargin
        Balanced disk margin of this channel.
    """

    channel: str
    gain_low: float
    gain_high: float
    gain_low_frequency: float
    gain_high_frequency: float
    phase: float
    crossover_frequency: float
    delay: float
    delay_frequency: float
    sensitivity_peak: float
    disk: DiskMargin

    def to_dict(self) -> dict:
        """Plain floats; inf and nan as None (gain_high None: any increase)."""
        out = {key: _json(getattr(self, key)) for key in (
            "gain_low", "gain_high", "gain_low_frequency", "gain_high_frequency", "phase",
            "crossover_frequency", "delay", "delay_frequency", "sensitivity_peak")}
        out["phase_deg"] = out.pop("phase")
        return {"channel": self.channel, **out, "disk": self.disk.to_dict()}


def loop_at_a_time(loop: ct.StateSpace, channel: int) -> ct.StateSpace:
    """The SISO loop of `channel` of a square loop `loop`, every other channel closed.

    L_k = [(I + L E)^-1 L]_kk with E the identity without its k-th diagonal entry: the
    response at channel k to an injection at channel k, the other channels fed back with
    the negative sign of S = (I + L)^-1.
    """
    n = loop.ninputs
    others = np.eye(n)
    others[channel, channel] = 0.0
    closed = ct.feedback(loop, ct.ss(np.zeros((0, 0)), np.zeros((0, n)), np.zeros((n, 0)), others))
    return ct.ss(closed.A, closed.B[:, [channel]], closed.C[[channel], :], closed.D[[channel]][:, [channel]], loop.dt)


def w_plane(loop: ct.StateSpace) -> ct.StateSpace:
    """The continuous system whose frequency response on the imaginary axis is a sampled
    system's on the unit circle: H(s) = H_d(z) at z = (1 + s Ts / 2) / (1 - s Ts / 2).

    The inverse of the bilinear (Tustin) map, exact: with M = (I + A)^-1 (A - I), A_c =
    (2 / Ts) M, B_c = (2 / Ts) (I + A)^-1 B, C_c = C (I - M), D_c = D - C (I + A)^-1 B.
    H_d(exp(j w Ts)) = H(j nu) with nu = (2 / Ts) tan(w Ts / 2) (`from_w_plane` maps nu
    back). Needs no pole at z = -1.
    """
    ts = float(loop.dt)
    a, b, c, d = (np.asarray(getattr(loop, name), dtype=float) for name in ("A", "B", "C", "D"))
    eye = np.eye(a.shape[0])
    try:
        inv_b = np.linalg.solve(eye + a, b)
        m = np.linalg.solve(eye + a, a - eye)
    except np.linalg.LinAlgError:
        raise ValueError("the sampled loop has a pole at z = -1 (the Nyquist frequency): no w-plane form") from None
    return ct.ss(2.0 / ts * m, 2.0 / ts * inv_b, c @ (eye - m), d - c @ inv_b)


def from_w_plane(nu, sample_time: float):
    """Frequencies w [rad/s] of a sampled system from those nu of its `w_plane` form:
    w = (2 / Ts) atan(nu Ts / 2) (nan stays nan)."""
    return 2.0 / sample_time * np.arctan(np.asarray(nu, dtype=float) * sample_time / 2.0)


def _nyquist_crossing(loop: ct.StateSpace, ts: float, gms: np.ndarray, wpcs: np.ndarray):
    """Add the phase crossing a sampled loop may have at the Nyquist frequency pi / Ts.

    There z = -1 and L(-1) is real: negative, it is a phase crossing with gain margin
    1 / |L(-1)|, which the `w_plane` form reaches only as nu -> inf (its D), where
    `control.stability_margins` does not look.
    """
    value = complex(np.asarray(loop(-1.0 + 0j, squeeze=True)))
    if math.isfinite(value.real) and value.real < 0:
        gms, wpcs = np.append(gms, 1.0 / abs(value.real)), np.append(wpcs, math.pi / ts)
    return gms, wpcs


def _classical(loop: ct.StateSpace) -> dict[str, float]:
    """Gain, phase and delay margins from `control.stability_margins(loop, returnall=True)`;
    a sampled loop's from those of its `w_plane` form (python-control's own discrete-time
    path works on polynomials in z and falls back to a coarse frequency grid on these
    loops), its crossover frequencies mapped back by `from_w_plane`."""
    ts = None if loop.dt in (0, None, True) else float(loop.dt)
    gms, pms, _, wpcs, wgcs, _ = (np.atleast_1d(np.asarray(v, dtype=float)) for v in ct.stability_margins(
        loop if ts is None else w_plane(loop), returnall=True))
    if ts is not None:
        wpcs, wgcs = from_w_plane(wpcs, ts), from_w_plane(wgcs, ts)
        gms, wpcs = _nyquist_crossing(loop, ts, gms, wpcs)
    keep = (gms < GAIN_LIMIT) & (gms > 1 / GAIN_LIMIT)  # beyond: rounding of a loop gain that is ~0 or ~inf
    gms, wpcs = gms[keep], wpcs[keep]
    above, below = gms > 1, gms < 1
    out = {"gain_low": 0.0, "gain_low_frequency": math.nan, "gain_high": math.inf, "gain_high_frequency": math.nan}
    if np.any(above):
        k = np.flatnonzero(above)[np.argmin(gms[above])]
        out["gain_high"], out["gain_high_frequency"] = float(gms[k]), float(wpcs[k])
    if np.any(below):
        k = np.flatnonzero(below)[np.argmax(gms[below])]
        out["gain_low"], out["gain_low_frequency"] = float(gms[k]), float(wpcs[k])
    out.update(phase=math.inf, crossover_frequency=math.nan, delay=math.inf, delay_frequency=math.nan)
    if pms.size:
        k = int(np.argmin(np.abs(pms)))
        out["phase"], out["crossover_frequency"] = float(abs(pms[k])), float(wgcs[k])
        delays = np.radians(np.mod(pms, 360.0)) / wgcs
        k = int(np.argmin(delays))
        out["delay"], out["delay_frequency"] = float(delays[k]), float(wgcs[k])
    return out


def loop_margins(loop: ct.StateSpace, omega: np.ndarray, *, channel: str = "") -> LoopMargins:
    """Classical and disk margins of a SISO loop transfer `loop` (negative feedback).

    Parameters
    ----------
    loop : control.StateSpace
        SISO L; the nominal closed loop 1 / (1 + L) must be stable (margins are distances
        to instability).
    omega : array_like
        Frequency grid of the disk margin and the sensitivity peak [rad/s].
    channel : str, optional
        Name of the broken signal.

    Returns
    -------
    LoopMargins
    """
    omega = np.asarray(omega, dtype=float)
    if not np.any(np.abs(_frequency_matrices(loop, omega[:: max(1, omega.size // 16)])) > 0):  # L = 0: not fed back
        nothing = DiskMargin(math.inf, 0.0, 0.0, math.inf, 90.0, math.nan)
        classical = {"gain_low": 0.0, "gain_low_frequency": math.nan, "gain_high": math.inf,
                     "gain_high_frequency": math.nan, "phase": math.inf, "crossover_frequency": math.nan,
                     "delay": math.inf, "delay_frequency": math.nan}
        return LoopMargins(channel=channel, sensitivity_peak=1.0, disk=nothing, **classical)
    sensitivity = disk_margin(loop, omega, skew=1.0)
    return LoopMargins(
        channel=channel, sensitivity_peak=1.0 / sensitivity.alpha, disk=disk_margin(loop, omega),
        **_classical(loop),
    )


# ---------------------------------------------------------------------------------------
# every margin of one controller


@dataclass(frozen=True)
class HoverMargins:
    """Every margin of one controller about hover (`hover_margins`).

    Attributes
    ----------
    label : str
        The controller.
    params : PVTOLParams
        The plant's parameters.
    y_d : float
        The controller's altitude reference [m].
    altitude : float
        Altitude of the hover the loop is linearized about [m] (`HoverLoop.altitude`).
    closed_loop_poles : tuple of complex
        Poles of the linearized closed loop.
    stable : bool
        Whether they all have negative real parts. Without it there are no margins.
    inputs : tuple of LoopMargins
        Loop-at-a-time at f and at tau (empty when unstable).
    input_disk : DiskMargin or None
        Multi-loop disk margin at (f, tau) together (None when unstable).
    outputs : tuple of LoopMargins
        Loop-at-a-time at each measured state (empty when unstable).
    note : str
        Why there are no margins, or "".
    loop : HoverLoop
        The linearized loop the margins are of (for `figure`).
    """

    label: str
    params: PVTOLParams
    y_d: float
    altitude: float
    closed_loop_poles: tuple[complex, ...]
    stable: bool
    inputs: tuple[LoopMargins, ...]
    input_disk: DiskMargin | None
    outputs: tuple[LoopMargins, ...]
    note: str = ""
    loop: HoverLoop | None = field(default=None, repr=False, compare=False)

    def to_dict(self) -> dict:
        """JSON-ready: poles as [re, im], inf and nan as None."""
        return {
            "controller": self.label, "params": self.params.as_dict(), "y_d": self.y_d,
            "altitude": self.altitude,
            "closed_loop_poles": [[float(p.real), float(p.imag)] for p in self.closed_loop_poles],
            "stable": self.stable, "note": self.note,
            "convention": "L = -K P at the plant inputs, -P K at the plant outputs; S = (I + L)^-1",
            "inputs": [m.to_dict() for m in self.inputs],
            "input_disk": None if self.input_disk is None else self.input_disk.to_dict(),
            "outputs": [m.to_dict() for m in self.outputs],
        }

    def format(self) -> str:
        """A text report: one table of the loops at the inputs, one at the outputs."""
        return _format_margins(self)

    def figure(self):
        """Bode and Nyquist plots of each loop broken at an input, and the Gang of Four (`margins_figure`)."""
        return margins_figure(self)


def hover_margins(
    controller: ct.NonlinearIOSystem, *, params: PVTOLParams = PVTOLParams(), y_d: float = 1.0, t: float = 0.0
) -> HoverMargins:
    """Classical and disk margins of `controller` on the plant, about hover at y = y_d.

    Parameters
    ----------
    controller : control.NonlinearIOSystem
        See `hover_loop`.
    params : PVTOLParams, optional
        The plant's parameters (default: the paper's).
    y_d : float, optional
        Hover altitude [m].
    t : float, optional
        Time of the linearization (time-varying controllers).

    Returns
    -------
    HoverMargins

    Notes
    -----
    Definitions and sign convention: module docstring. With m g = I = l = 1 the
    Algorithm 1 loops at the inputs are L_f = (y_kd s + y_kp) / s^2 (eq 18) and
    L_tau = ((s + 1)^4 - s^4) / s^4 for the paper's poles at -1 (eqs 21-25): the loop
    gain whose return difference 1 + L_tau is det A_CL / s^4.

    Examples
    --------
    >>> from pvtol_design.controllers.algorithms import make_controller
    >>> m = hover_margins(make_controller(1))
    >>> round(m.inputs[0].phase, 2), round(m.inputs[1].gain_low, 6)
    (76.35, 0.2)
    """
    return margins_of_loop(hover_loop(controller, params=params, y_d=y_d, t=t))


def margins_of_loop(loop: HoverLoop) -> HoverMargins:
    """Every margin of a linearized loop (`hover_loop` or `sampled_hover_loop`); see `hover_margins`.

    A sampled loop's margins are those of its frequency response on the unit circle,
    z = exp(j w Ts), for w up to the Nyquist frequency pi / Ts (`sampled_frequency_grid`);
    its closed-loop poles are in z and it is stable when they lie inside the unit circle.
    """
    poles = loop.closed_loop_poles()
    if not loop.is_stable():
        worst = poles[np.argmax(poles.real if loop.sample_time is None else np.abs(poles))]
        shown = _pole_text(complex(worst.real, abs(worst.imag))).replace("+", " +- ")
        note = (f"the linearized closed loop is unstable (pole {shown}): hover is not asymptotically "
                "stable, so there is no stability margin to measure")
        return HoverMargins(
            loop.label, loop.params, loop.y_d, loop.altitude, tuple(complex(p) for p in poles), False, (), None, (), note,
            loop,
        )
    omega = loop_frequency_grid(loop, poles)
    at_inputs, at_outputs = loop.loop_at_inputs(), loop.loop_at_outputs()
    inputs = tuple(loop_margins(loop_at_a_time(at_inputs, k), omega, channel=name) for k, name in enumerate(INPUTS))
    outputs = tuple(loop_margins(loop_at_a_time(at_outputs, k), omega, channel=name) for k, name in enumerate(STATES))
    return HoverMargins(
        label=loop.label, params=loop.params, y_d=loop.y_d, altitude=loop.altitude,
        closed_loop_poles=tuple(complex(p) for p in poles),
        stable=True, inputs=inputs, input_disk=multiloop_disk_margin(at_inputs, omega), outputs=outputs,
        loop=loop,
    )


# ---------------------------------------------------------------------------------------
# text report and figure


def _g(value: float, digits: int = 4) -> str:
    if math.isnan(value):
        return "-"
    if math.isinf(value):
        return "inf" if value > 0 else "-inf"
    text = f"{value:.{digits}g}"
    return "0" if text in ("0", "-0") else text


def _pole_text(pole: complex) -> str:
    if abs(pole.imag) <= 1e-12 * max(1.0, abs(pole)):
        return _g(pole.real)
    return f"{_g(pole.real)}{'+' if pole.imag > 0 else '-'}{_g(abs(pole.imag))}j"


def _loop_row(m: LoopMargins) -> list[str]:
    low_at = f" @{_g(m.gain_low_frequency)}" if math.isfinite(m.gain_low_frequency) else ""
    high_at = f" @{_g(m.gain_high_frequency)}" if math.isfinite(m.gain_high_frequency) else ""
    return [
        m.channel, f"{_g(m.gain_low)}{low_at}", f"{_g(m.gain_high)}{high_at}",
        f"{_g(m.phase)} @{_g(m.crossover_frequency)}", _g(m.delay), _g(m.sensitivity_peak),
        f"[{_g(m.disk.gain_low)}, {_g(m.disk.gain_high)}]", f"+-{_g(m.disk.phase)} @{_g(m.disk.frequency)}",
    ]


def _table(rows: list[list[str]]) -> list[str]:
    header = ["channel", "gain low (w)", "gain high (w)", "phase deg (wgc)", "delay s", "Ms", "disk gain",
              "disk phase deg (w)"]
    widths = [max(len(r[i]) for r in [header, *rows]) for i in range(len(header))]
    return ["  " + "  ".join(c.ljust(w) for c, w in zip(r, widths, strict=False)).rstrip() for r in [header, *rows]]


def _format_margins(result: HoverMargins) -> str:
    """The text report of `HoverMargins.format`."""
    plant = ", ".join(f"{k} {_g(v, 6)}" for k, v in result.params.as_dict().items())
    lines = [
        f"{result.label}: margins about hover at y_d = {_g(result.y_d, 6)} (plant: {plant})",
        *([f"the closed loop hovers at y = {_g(result.altitude, 6)}: the controller's model is not the plant"]
          if abs(result.altitude - result.y_d) > 1e-9 * max(1.0, abs(result.y_d)) else []),
        f"closed-loop poles: {', '.join(_pole_text(p) for p in result.closed_loop_poles)}",
    ]
    if not result.stable:
        return "\n".join(lines + [f"no margins: {result.note}"])
    lines += [
        "convention: L = -K P broken at the plant inputs, -P K at the plant outputs, S = (I + L)^-1;",
        "  one channel broken at a time, the others closed; frequencies w in rad/s; gains are factors",
        "  (stable between gain low and gain high); disk: balanced disk margin (skew 0)",
        "",
        "plant inputs:",
        *_table([_loop_row(m) for m in result.inputs]),
    ]
    disk = result.input_disk
    lines += [
        f"  both inputs at once (multi-loop disk margin): gain [{_g(disk.gain_low)}, {_g(disk.gain_high)}], "
        f"phase +-{_g(disk.phase)} deg, alpha {_g(disk.alpha)} @{_g(disk.frequency)}",
        "",
        "plant outputs (the measured states):",
        *_table([_loop_row(m) for m in result.outputs]),
    ]
    return "\n".join(lines)


def _gang_of_four(loop: HoverLoop, omega: np.ndarray) -> dict[str, np.ndarray]:
    """Largest singular values of S, T (at the plant input), P S and C S, C = -K."""
    plant = _frequency_matrices(loop.plant, omega)
    ctrl = -_frequency_matrices(loop.controller, omega)
    sens = np.linalg.inv(np.eye(len(INPUTS)) + ctrl @ plant)
    parts = {"S": sens, "T": ctrl @ plant @ sens, "PS": plant @ sens, "CS": sens @ ctrl}
    return {name: np.linalg.svd(value, compute_uv=False)[:, 0] for name, value in parts.items()}


def _draw_nyquist(ax, response: np.ndarray, disk: DiskMargin | None) -> None:
    ax.plot(response.real, response.imag, lw=1.2, label="L(jw), w > 0")
    ax.plot(response.real, -response.imag, lw=0.8, ls="--", color="C0", label="w < 0")
    ax.plot([-1], [0], "r+", ms=10, mew=2, label="-1")
    if disk is not None and math.isfinite(disk.gain_high) and disk.gain_low > 0:
        left, right = -1 / disk.gain_low, -1 / disk.gain_high  # L avoids -1 / k for k in the disk
        centre, radius = (left + right) / 2, (right - left) / 2
        angle = np.linspace(0, 2 * np.pi, 200)
        ax.fill(centre + radius * np.cos(angle), radius * np.sin(angle), color="r", alpha=0.15,
                label="disk-margin exclusion")
    ax.set_xlim(-4, 2)
    ax.set_ylim(-3, 3)
    ax.set_aspect("equal")
    ax.grid(True, lw=0.3)
    ax.set_xlabel("Re L")
    ax.set_ylabel("Im L")


def margins_figure(result: HoverMargins):
    """Bode (magnitude, phase) and Nyquist plots of the loops at f and at tau, and the Gang of Four.

    Each loop is broken at one plant input with the other closed (L = -K P, negative
    feedback, so the critical point is -1); the Gang of Four is the largest singular value
    of S = (I + C P)^-1 and T = C P S at the plant input, P S (input disturbance to the
    states) and C S (measurement noise to the inputs), with C = -K. Returns a matplotlib
    Figure (not shown).
    """
    from matplotlib.figure import Figure

    loop = result.loop
    omega = loop_frequency_grid(loop, result.closed_loop_poles)
    fig = Figure(figsize=(12.0, 10.0), layout="constrained")
    grid = fig.add_gridspec(3, 3)
    at_inputs = loop.loop_at_inputs()
    margins = dict(zip(INPUTS, result.inputs, strict=False)) if result.stable else {}
    for row, name in enumerate(INPUTS):
        response = _frequency_matrices(loop_at_a_time(at_inputs, row), omega)[:, 0, 0]
        mag_ax, phase_ax, nyq_ax = (fig.add_subplot(grid[row, col]) for col in range(3))
        mag_ax.loglog(omega, np.abs(response))
        mag_ax.axhline(1.0, color="k", lw=0.6)
        mag_ax.set_ylabel(f"|L_{name}|")
        phase = np.degrees(np.unwrap(np.angle(response)))
        phase_ax.semilogx(omega, phase)
        for level in range(int(np.floor(phase.min() / 360.0)) * 360 - 180, int(phase.max()) + 181, 360):
            if phase.min() - 10 <= level <= phase.max() + 10:  # the critical phases -180 + k 360 in view
                phase_ax.axhline(level, color="k", lw=0.6)
        phase_ax.set_ylabel(f"phase L_{name} [deg]")
        for ax in (mag_ax, phase_ax):
            ax.set_xlabel("w [rad/s]")
            ax.grid(True, which="both", lw=0.3)
        found = margins.get(name)
        if found is not None:  # a gain margin is read off |L| at a phase crossover, a PM off the phase at |L| = 1
            mag_ax.set_title(f"loop at {name}: gain margin [{_g(found.gain_low)}, {_g(found.gain_high)}]")
            phase_ax.set_title(f"loop at {name}: PM {_g(found.phase)} deg at {_g(found.crossover_frequency)} rad/s")
        _draw_nyquist(nyq_ax, response, None if found is None else found.disk)
        nyq_ax.set_title(f"Nyquist, loop at {name}")
    nyq_ax.legend(loc="lower right", fontsize="small")
    gang = fig.add_subplot(grid[2, :])
    for name, values in _gang_of_four(loop, omega).items():
        gang.loglog(omega, values, label=f"max sv {name}")
    gang.set_xlabel("w [rad/s]")
    gang.set_ylabel("largest singular value [-]")
    gang.set_title("Gang of Four at the plant input (largest singular values)")
    gang.grid(True, which="both", lw=0.3)
    gang.legend(fontsize="small")
    fig.suptitle(f"{result.label}: loops about hover" + ("" if result.stable else " (closed loop UNSTABLE)"))
    return fig
