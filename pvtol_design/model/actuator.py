"""The thrust-vectoring actuator: thrust magnitude and gimbal angle, with limits, rate and lag.

The paper's controllers command the body-axis force f and the torque tau (eqs 1-3), but
the vehicle has one steerable thruster: it commands a thrust magnitude F and a gimbal
angle gamma, with f = F cos gamma, f_T = F sin gamma and tau = l f_T (eqs 4-6). An
actuator block sits between controller and plant (`pvtol_design.simulation.closed_loop.closed_loop`
with ``actuator=...``): it reads the commands ``f_cmd, tau_cmd``, turns them into
(F, gamma), applies the limits and hardware dynamics, and outputs the ``f, tau`` the
plant actually receives.

Typical values (orders of magnitude quoted as typical for thrust-vector-controlled
vehicles, not taken from one source; check them against the vehicle at hand):

- gimbal angle limit: 5 to 15 degrees (solid and liquid rocket engines gimbal a few
  degrees to about ten; vanes and tail-sitter control surfaces deflect more);
- gimbal slew rate: tens of degrees per second (e.g. 20-60 deg/s for electromechanical
  servos);
- servo (and engine thrust) time constant: 20 to 100 ms;
- thrust limit: a thrust-to-weight ratio F_max / (m g) of about 1.2 to 2.

In the paper's normalized units (m g = 1, l = 1, time in units of its figures), these are
applied as they stand: ``--gimbal-limit 10`` is 10 degrees whatever the units of time.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from numbers import Real
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # the annotations only: control is imported where a block is made
    import control

from pvtol_design.model.blocks import Kernel, jitable, make_block
from pvtol_design.model.params import COMMAND_SIGNALS, INPUTS, THRUST_SIGNALS, PVTOLParams

__all__ = [
    "ActuatorSpec",
    "ACTUATOR_OUTPUTS",
    "FLAG_SIGNALS",
    "RATE_LIMIT_TAU",
    "actuator_spec",
    "actuator_initial_state",
    "limited_command",
    "make_actuator",
]

#: Saturation flags (0 or 1) among the actuator's outputs.
FLAG_SIGNALS: tuple[str, ...] = ("F_saturated", "gamma_saturated", "rate_saturated")
#: Outputs of every actuator block, in order: what the plant receives (f, tau), the
#: applied thrust magnitude and gimbal angle (F, gamma), the commanded ones before the
#: limits (F_cmd, gamma_cmd) and the saturation flags.
ACTUATOR_OUTPUTS: tuple[str, ...] = INPUTS + THRUST_SIGNALS + ("F_cmd", "gamma_cmd") + FLAG_SIGNALS
#: Time constant [s] of the tracking loop that models a gimbal rate limit without a servo
#: lag (see `make_actuator`): short against the closed loops' time scales (about 1 s).
RATE_LIMIT_TAU = 1e-3
#: Prefix of the actuator block's parameter keys (no clash with plant or controller).
PARAM_PREFIX = "actuator_"

_INF = math.inf


# ---------------------------------------------------------------------------------------
# kernels (numba-compatible: ufuncs and arithmetic only, scalars or arrays of N values)


@jitable
def _clip(value, low, high):
    """value clipped to [low, high] (np.clip is not in numba's ufunc set for scalars)."""
    return np.minimum(np.maximum(value, low), high)


@jitable
def _polar(f_cmd, tau_cmd, arm):
    """(F_cmd, gamma_cmd) of eqs 4-6: F = hypot(f, tau / l), gamma = atan2(tau / l, f)."""
    f_t = tau_cmd / arm
    return np.hypot(f_cmd, f_t), np.arctan2(f_t, f_cmd)


@jitable
def _limited(f_cmd, tau_cmd, arm, thrust_max, gimbal_max):
    """The achievable (F, gamma) nearest the command, and the commanded ones.

    Returns F_lim, gamma_lim, F_cmd, gamma_cmd, F_saturated, gamma_saturated.
    """
    thrust_cmd, gamma_cmd = _polar(f_cmd, tau_cmd, arm)
    gamma_lim = _clip(gamma_cmd, -gimbal_max, gimbal_max)
    along = thrust_cmd * np.cos(gamma_cmd - gamma_lim)  # component along the gimbal direction
    thrust_lim = _clip(along, 0.0, thrust_max)
    thrust_sat = np.maximum(1.0 * (along > thrust_max), 1.0 * (along < 0.0))
    gamma_sat = 1.0 * (np.abs(gamma_cmd) > gimbal_max)
    return thrust_lim, gamma_lim, thrust_cmd, gamma_cmd, thrust_sat, gamma_sat


@jitable
def _static_output(t, x, u, p):
    """Static actuator: inputs (f_cmd, tau_cmd), p = (l, F_max, gamma_max)."""
    f_cmd, tau_cmd = u[0], u[1]
    arm, thrust_max, gimbal_max = p[0], p[1], p[2]
    thrust, gamma, thrust_cmd, gamma_cmd, thrust_sat, gamma_sat = _limited(
        f_cmd, tau_cmd, arm, thrust_max, gimbal_max
    )
    active = np.maximum(thrust_sat, gamma_sat)
    idle = 1.0 - active
    # Exactly one term is non-zero: unsaturated, the plant gets the command itself, bit for
    # bit; saturated, exactly F cos gamma and l F sin gamma of the limited F, gamma.
    f = idle * f_cmd + active * (thrust * np.cos(gamma))
    tau = idle * tau_cmd + active * (arm * thrust * np.sin(gamma))
    return f, tau, thrust, gamma, thrust_cmd, gamma_cmd, thrust_sat, gamma_sat, 0.0 * thrust_cmd


@jitable
def _rate_update(t, x, u, p):
    """Rate-limited gimbal, state (gamma,); p = (l, F_max, gamma_max, rate, rate_tau)."""
    arm, thrust_max, gimbal_max, rate, rate_tau = p[0], p[1], p[2], p[3], p[4]
    gamma_lim = _limited(u[0], u[1], arm, thrust_max, gimbal_max)[1]
    return (_clip((gamma_lim - x[0]) / rate_tau, -rate, rate),)


@jitable
def _rate_output(t, x, u, p):
    """Outputs of the rate-limited gimbal: F follows its (limited) command at once."""
    arm, thrust_max, gimbal_max, rate, rate_tau = p[0], p[1], p[2], p[3], p[4]
    thrust, gamma_lim, thrust_cmd, gamma_cmd, thrust_sat, gamma_sat = _limited(
        u[0], u[1], arm, thrust_max, gimbal_max
    )
    gamma = _clip(x[0], -gimbal_max, gimbal_max)
    rate_sat = 1.0 * (np.abs(gamma_lim - x[0]) > rate * rate_tau)
    f = thrust * np.cos(gamma)
    tau = arm * thrust * np.sin(gamma)
    return f, tau, thrust, gamma, thrust_cmd, gamma_cmd, thrust_sat, gamma_sat, rate_sat


@jitable
def _lag_update(t, x, u, p):
    """Servo lag on F and gamma (plus rate limit), states (F, gamma); p = (l, F_max, gamma_max, rate, tau_s)."""
    arm, thrust_max, gimbal_max, rate, servo_tau = p[0], p[1], p[2], p[3], p[4]
    lim = _limited(u[0], u[1], arm, thrust_max, gimbal_max)
    thrust_dot = (lim[0] - x[0]) / servo_tau
    gamma_dot = _clip((lim[1] - x[1]) / servo_tau, -rate, rate)
    return thrust_dot, gamma_dot


@jitable
def _lag_output(t, x, u, p):
    """Outputs of the lagged actuator: f, tau from the states F, gamma only."""
    arm, thrust_max, gimbal_max, rate, servo_tau = p[0], p[1], p[2], p[3], p[4]
    _, gamma_lim, thrust_cmd, gamma_cmd, thrust_sat, gamma_sat = _limited(
        u[0], u[1], arm, thrust_max, gimbal_max
    )
    thrust = _clip(x[0], 0.0, thrust_max)
    gamma = _clip(x[1], -gimbal_max, gimbal_max)
    rate_sat = 1.0 * (np.abs(gamma_lim - x[1]) > rate * servo_tau)
    f = thrust * np.cos(gamma)
    tau = arm * thrust * np.sin(gamma)
    return f, tau, thrust, gamma, thrust_cmd, gamma_cmd, thrust_sat, gamma_sat, rate_sat


# ---------------------------------------------------------------------------------------
# specification


def _limit(name: str, value: object, unit: str) -> float | None:
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, Real):
        raise TypeError(f"{name} must be a real number or None, got {value!r}")
    value = float(value)
    if not math.isfinite(value) or value <= 0:
        raise ValueError(f"{name} must be a finite number > 0 [{unit}] (or None for no limit), got {value:g}")
    return value


@dataclass(frozen=True)
class ActuatorSpec:
    """Limits and dynamics of the thrust-vectoring actuator (SI units, angles in radians).

    Parameters
    ----------
    thrust_max : float or None
        Largest thrust magnitude F_max [N]; None: unlimited. (F >= 0 always.)
    gimbal_max : float or None
        Largest |gamma| [rad], 0 < gimbal_max < pi/2; None: unlimited (then the thrust may
        point anywhere, reverse thrust included).
    gimbal_rate : float or None
        Largest |dgamma/dt| [rad/s]; None: unlimited.
    servo_tau : float or None
        Time constant [s] of a first-order lag on both F and gamma; None: no lag.
    rate_tau : float
        Time constant [s] of the tracking loop of a rate limit without a servo lag
        (default `RATE_LIMIT_TAU`); unused otherwise.

    Raises
    ------
    ValueError
        A limit that is not finite and positive, or gimbal_max >= pi/2 (90 degrees).
    TypeError
        A value that is not a number.

    Examples
    --------
    >>> spec = ActuatorSpec.from_degrees(gimbal_max_deg=10, gimbal_rate_deg=30, servo_tau=0.05)
    >>> round(spec.gimbal_max, 6), spec.is_dynamic, spec.active
    (0.174533, True, True)
    >>> ActuatorSpec().active
    False
    """

    thrust_max: float | None = None
    gimbal_max: float | None = None
    gimbal_rate: float | None = None
    servo_tau: float | None = None
    rate_tau: float = RATE_LIMIT_TAU

    def __post_init__(self) -> None:
        object.__setattr__(self, "thrust_max", _limit("thrust_max", self.thrust_max, "N"))
        gimbal_max = _limit("gimbal_max", self.gimbal_max, "rad")
        if gimbal_max is not None and gimbal_max >= math.pi / 2:
            raise ValueError(
                f"gimbal_max must be below 90 degrees (pi/2 rad), got {math.degrees(gimbal_max):g} degrees"
            )
        object.__setattr__(self, "gimbal_max", gimbal_max)
        object.__setattr__(self, "gimbal_rate", _limit("gimbal_rate", self.gimbal_rate, "rad/s"))
        object.__setattr__(self, "servo_tau", _limit("servo_tau", self.servo_tau, "s"))
        object.__setattr__(self, "rate_tau", _limit("rate_tau", self.rate_tau, "s"))

    @classmethod
    def from_degrees(
        cls,
        *,
        thrust_max: float | None = None,
        gimbal_max_deg: float | None = None,
        gimbal_rate_deg: float | None = None,
        servo_tau: float | None = None,
        rate_tau: float = RATE_LIMIT_TAU,
    ) -> ActuatorSpec:
        """A spec with the gimbal limit in degrees and its rate in degrees per second."""
        gimbal_max = _limit("gimbal limit", gimbal_max_deg, "deg")
        gimbal_rate = _limit("gimbal rate", gimbal_rate_deg, "deg/s")
        if gimbal_max is not None and gimbal_max >= 90.0:
            raise ValueError(f"gimbal limit must be below 90 degrees, got {gimbal_max:g}")
        return cls(
            thrust_max=thrust_max,
            gimbal_max=None if gimbal_max is None else math.radians(gimbal_max),
            gimbal_rate=None if gimbal_rate is None else math.radians(gimbal_rate),
            servo_tau=servo_tau,
            rate_tau=rate_tau,
        )

    @property
    def active(self) -> bool:
        """Whether any limit or lag is set (False: the block passes the commands through)."""
        return any(v is not None for v in (self.thrust_max, self.gimbal_max, self.gimbal_rate, self.servo_tau))

    @property
    def is_dynamic(self) -> bool:
        """Whether the block has states (a gimbal rate limit or a servo lag)."""
        return self.gimbal_rate is not None or self.servo_tau is not None

    @property
    def states(self) -> tuple[str, ...]:
        """The block's state names: (F, gamma) with a lag, (gamma,) with a rate limit only."""
        if self.servo_tau is not None:
            return THRUST_SIGNALS
        if self.gimbal_rate is not None:
            return ("gamma",)
        return ()

    def to_dict(self) -> dict[str, float | None]:
        """The fields, plus the gimbal values in degrees (None when not set)."""
        out = asdict(self)
        out["gimbal_max_deg"] = None if self.gimbal_max is None else math.degrees(self.gimbal_max)
        out["gimbal_rate_deg"] = None if self.gimbal_rate is None else math.degrees(self.gimbal_rate)
        return out

    def describe(self) -> str:
        """One line, e.g. ``gimbal |gamma| <= 10 deg, rate <= 30 deg/s, servo lag 0.05 s``."""
        parts = []
        if self.thrust_max is not None:
            parts.append(f"F <= {self.thrust_max:g}")
        if self.gimbal_max is not None:
            parts.append(f"|gamma| <= {math.degrees(self.gimbal_max):g} deg")
        if self.gimbal_rate is not None:
            parts.append(f"|dgamma/dt| <= {math.degrees(self.gimbal_rate):g} deg/s")
        if self.servo_tau is not None:
            parts.append(f"servo lag {self.servo_tau:g} s")
        return ", ".join(parts) if parts else "ideal (no limits)"

    def block(self, params: PVTOLParams = PVTOLParams(), *, name: str = "actuator") -> "control.NonlinearIOSystem":
        """The actuator block of this spec for a vehicle (its arm length l)."""
        return make_actuator(
            thrust_max=self.thrust_max, gimbal_max=self.gimbal_max, gimbal_rate=self.gimbal_rate,
            servo_tau=self.servo_tau, rate_tau=self.rate_tau, params=params, name=name,
        )


def make_actuator(
    *,
    thrust_max: float | None = None,
    gimbal_max: float | None = None,
    gimbal_rate: float | None = None,
    servo_tau: float | None = None,
    rate_tau: float = RATE_LIMIT_TAU,
    degrees: bool = False,
    params: PVTOLParams = PVTOLParams(),
    name: str = "actuator",
) -> "control.NonlinearIOSystem":
    """Make the thrust-vectoring actuator block (eqs 4-6 with limits, rate and lag).

    Parameters
    ----------
    thrust_max : float, optional
        Thrust limit F_max [N] (typical: 1.2-2 times the weight m g). Default: none.
    gimbal_max : float, optional
        Gimbal limit on |gamma|, below 90 degrees: in radians, or in degrees when
        ``degrees=True`` (typical: 5-15 degrees). Default: none.
    gimbal_rate : float, optional
        Gimbal rate limit on |dgamma/dt| [rad/s], or [deg/s] when ``degrees=True``
        (typical: tens of deg/s). Default: none.
    servo_tau : float, optional
        Time constant [s] of a first-order lag on F and on gamma (typical: 0.02-0.1 s).
        Default: none.
    rate_tau : float, optional
        Time constant [s] of the rate limiter's tracking loop when there is no servo lag
        (default `RATE_LIMIT_TAU` = 1 ms).
    degrees : bool, optional
        Read `gimbal_max` and `gimbal_rate` in degrees and degrees per second.
    params : PVTOLParams, optional
        The vehicle; its arm length l converts tau to f_T = tau / l (eq 4).
    name : str, optional
        Block name (default ``"actuator"``).

    Returns
    -------
    control.NonlinearIOSystem
        Inputs ``f_cmd, tau_cmd`` (`closed_loop.COMMAND_SIGNALS`), outputs `ACTUATOR_OUTPUTS`:
        ``f, tau`` (to the plant), ``F, gamma`` (applied), ``F_cmd, gamma_cmd``
        (commanded) and the flags ``F_saturated, gamma_saturated, rate_saturated`` (1.0
        while that limit is active, else 0.0). States: none, ``gamma`` (rate limit only) or
        ``F, gamma`` (servo lag). Its ``params`` keys start with ``actuator_``; its spec is
        `actuator_spec` (block).

    Raises
    ------
    ValueError, TypeError
        See `ActuatorSpec`.

    Notes
    -----
    Commands: F_cmd = sqrt(f^2 + (tau/l)^2), gamma_cmd = atan2(tau/l, f) (eqs 4-6; for
    f > 0 this is tan gamma = f_T / f).

    Limits (the static map, also the command of the dynamic variants):
    gamma_lim = clip(gamma_cmd, -gamma_max, gamma_max) and
    F_lim = clip(F_cmd cos(gamma_cmd - gamma_lim), 0, F_max): the component of the
    commanded thrust vector (f, f_T) along the achievable direction. (F_lim, gamma_lim) is
    then the achievable thrust vector nearest to the commanded one (Euclidean projection on
    the sector 0 <= F <= F_max, |gamma| <= gamma_max). Clipping F_cmd alone would turn a
    command with f < 0 (gamma_cmd near 180 degrees, e.g. Algorithms 2 and 3 braking a climb
    to y_d = 20) into full thrust at the gimbal stop: upwards, with a torque nobody asked
    for; the projection gives F = 0 there instead.

    Dynamics: with ``servo_tau`` T, states F and gamma follow
    F' = (F_lim - F) / T and gamma' = clip((gamma_lim - gamma) / T, -rate, rate) (no rate
    limit: rate = inf). A rate limit without a servo lag is the same tracking loop with the
    short time constant `rate_tau` on gamma only, F following F_lim at once: the gimbal
    then moves at the full rate towards its command and stops on it (a pure
    rate-limiter, gamma' = rate sign(gamma_lim - gamma), is discontinuous and makes an
    adaptive solver chatter). The plant receives f = F cos gamma, tau = l F sin gamma
    (eqs 4-6) from the applied F, gamma, which are clipped to the limits once more, so the
    plant never sees them outside the limits, whatever the solver's stage values. The
    dynamic block starts at rest at the limited command of t = 0 (`actuator_initial_state`,
    used by `pvtol_design.simulation.simulate.simulate`).

    Exactness: the static block hands the plant ``f_cmd, tau_cmd`` themselves whenever no
    limit is active (in particular with all limits off), so a loop with it integrates
    bit for bit like the loop without actuator; F and gamma are then the command's.

    The flags read the commands: ``F_saturated`` when F_lim != F_cmd cos(...) (clipped at
    0 or F_max), ``gamma_saturated`` when |gamma_cmd| > gamma_max, ``rate_saturated`` when
    the gimbal tracking loop demands more than the rate. The outputs depend on the inputs
    (flags, commands; F at once under a rate limit), so every variant declares
    feedthrough; the loop has no algebraic loop since the controller is fed by the plant's
    states.

    Examples
    --------
    >>> act = make_actuator(gimbal_max=10, degrees=True)
    >>> out = act.output(0, [], [1.0, 0.5])  # asks for gamma = atan(0.5) = 26.6 deg
    >>> [round(float(v), 4) for v in out[:4]]  # f, tau, F, gamma: gamma held at 10 deg
    [1.0554, 0.1861, 1.0716, 0.1745]
    >>> out[6:].tolist()  # F_saturated, gamma_saturated, rate_saturated
    [0.0, 1.0, 0.0]
    """
    if not isinstance(degrees, bool):
        raise TypeError(f"degrees must be True or False, got {degrees!r}")
    if degrees:
        spec = ActuatorSpec.from_degrees(
            thrust_max=thrust_max, gimbal_max_deg=gimbal_max, gimbal_rate_deg=gimbal_rate,
            servo_tau=servo_tau, rate_tau=rate_tau,
        )
    else:
        spec = ActuatorSpec(
            thrust_max=thrust_max, gimbal_max=gimbal_max, gimbal_rate=gimbal_rate,
            servo_tau=servo_tau, rate_tau=rate_tau,
        )
    if not isinstance(params, PVTOLParams):
        raise TypeError(f"params must be a PVTOLParams, got {type(params).__name__}")
    if not isinstance(name, str) or not name:
        raise TypeError(f"name must be a non-empty string, got {name!r}")

    def off(value):
        return _INF if value is None else value

    values = {
        "arm_length": params.arm_length,
        "thrust_max": off(spec.thrust_max),
        "gimbal_max": off(spec.gimbal_max),
    }
    if spec.servo_tau is not None:
        values.update(gimbal_rate=off(spec.gimbal_rate), servo_tau=spec.servo_tau)
        update, output = _lag_update, _lag_output
    elif spec.gimbal_rate is not None:
        values.update(gimbal_rate=spec.gimbal_rate, rate_tau=spec.rate_tau)
        update, output = _rate_update, _rate_output
    else:
        update, output = None, _static_output
    keys = tuple(PARAM_PREFIX + key for key in values)
    kernel = Kernel(update=update, output=output, param_names=keys, feedthrough=True)
    block = make_block(
        kernel,
        name=name,
        inputs=COMMAND_SIGNALS,
        outputs=ACTUATOR_OUTPUTS,
        states=spec.states,
        params={PARAM_PREFIX + key: float(v) for key, v in values.items()},
    )
    block.pvtol_actuator = spec
    return block


def actuator_spec(block) -> ActuatorSpec | None:
    """The `ActuatorSpec` of a block made by `make_actuator`, or None for another block."""
    spec = getattr(block, "pvtol_actuator", None)
    return spec if isinstance(spec, ActuatorSpec) else None


def limited_command(
    f_cmd, tau_cmd, *, spec: ActuatorSpec, params: PVTOLParams = PVTOLParams()
) -> tuple[np.ndarray, np.ndarray]:
    """(F_lim, gamma_lim): the achievable thrust and gimbal angle nearest a command.

    The static map of `make_actuator` (see its Notes), for floats or arrays.
    """
    arm = params.arm_length
    thrust_max = _INF if spec.thrust_max is None else spec.thrust_max
    gimbal_max = _INF if spec.gimbal_max is None else spec.gimbal_max
    lim = _limited(np.asarray(f_cmd, dtype=float), np.asarray(tau_cmd, dtype=float), arm, thrust_max, gimbal_max)
    return lim[0], lim[1]


def actuator_initial_state(block, f_cmd: float, tau_cmd: float) -> np.ndarray:
    """The state of an actuator at rest on the (limited) command ``(f_cmd, tau_cmd)``.

    For a block made by `make_actuator`: (F_lim, gamma_lim) with a servo lag, (gamma_lim,)
    with a rate limit only, () for a static one. Another block with states starts at 0.
    """
    spec = actuator_spec(block)
    if spec is None:
        return np.zeros(block.nstates)
    arm = float(block.params[PARAM_PREFIX + "arm_length"])
    thrust, gamma = limited_command(f_cmd, tau_cmd, spec=spec, params=PVTOLParams(arm_length=arm))
    values = {"F": float(thrust), "gamma": float(gamma)}
    return np.array([values[s] for s in spec.states], dtype=float)
