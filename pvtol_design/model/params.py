"""Physical parameters of the PVTOL and the signal names shared by every block.

The defaults are the paper's normalized values (Lozano et al. 2024, Assumption 1 and
section 2.1: I = l = 1 and mg = 1), i.e. mass = gravity = inertia = arm_length = 1.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from numbers import Real

#: Names of the controller's commands when an actuator sits between it and the plant.
COMMAND_SIGNALS: tuple[str, ...] = ("f_cmd", "tau_cmd")
#: Names of the Algorithm 1 gains (eq 23).
GAIN_NAMES: tuple[str, ...] = ("k1", "k2", "k3", "k4")

#: Plant states, in the order of every state vector in the package.
STATES: tuple[str, ...] = ("x", "xdot", "y", "ydot", "theta", "thetadot")
#: Plant inputs: force along the body axis f [N] and torque tau [N m] (eqs 1-3).
INPUTS: tuple[str, ...] = ("f", "tau")
#: Disturbance inputs of the open-air plant: forces d_x, d_y [N] on the centre of mass and
#: torque d_tau [N m] (`symbolic.derive_open_air_model`; not in the paper).
DISTURBANCES: tuple[str, ...] = ("d_x", "d_y", "d_tau")
#: Inputs of the open-air plant with disturbance inputs: `INPUTS` then `DISTURBANCES`.
OPEN_AIR_INPUTS: tuple[str, ...] = INPUTS + DISTURBANCES
#: Thrust magnitude F [N] and gimbal angle gamma [rad] (eqs 4-6).
THRUST_SIGNALS: tuple[str, ...] = ("F", "gamma")
#: Reference input of every controller: the desired altitude.
REFERENCE: str = "y_d"


def check_finite(name: str, value: object) -> float:
    """Return `value` as a float if it is a finite real number.

    Raises
    ------
    TypeError
        If `value` is not a real number (bools are rejected too).
    ValueError
        If `value` is NaN or infinite.
    """
    if isinstance(value, bool) or not isinstance(value, Real):
        raise TypeError(f"{name} must be a real number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{name} must be finite, got {value}")
    return value


def check_positive(name: str, value: object) -> float:
    """Return `value` as a float if it is a finite number > 0.

    Raises
    ------
    TypeError
        If `value` is not a real number (bools are rejected too).
    ValueError
        If `value` is zero, negative, NaN or infinite.
    """
    value = check_finite(name, value)
    if value <= 0:
        raise ValueError(f"{name} must be positive, got {value}")
    return value


def check_drag(value: object, name: str = "drag") -> float:
    """Return the viscous drag coefficient c [N s/m] as a float if it is finite and >= 0.

    Raises
    ------
    TypeError
        If `value` is not a real number (bools are rejected too).
    ValueError
        If `value` is negative, NaN or infinite.
    """
    value = check_finite(name, value)
    if value < 0:
        raise ValueError(f"{name} must be nonnegative, got {value}")
    return value + 0.0  # -0.0 -> 0.0


@dataclass(frozen=True)
class PVTOLParams:
    """Physical parameters of the PVTOL with a steerable thruster.

    Parameters
    ----------
    mass : float
        Mass m [kg].
    gravity : float
        Gravitational acceleration g [m/s^2].
    inertia : float
        Moment of inertia I about the centre of mass [kg m^2].
    arm_length : float
        Distance l from the centre of mass down to the thruster [m].

    Notes
    -----
    The defaults are the paper's normalized values (Assumption 1, I = l = 1, and mg = 1
    used for the gains of section 2.1). Every value must be finite and positive.

    Examples
    --------
    >>> PVTOLParams().weight
    1.0
    >>> PVTOLParams(mass=2.0, gravity=9.81).weight
    19.62
    """

    mass: float = 1.0
    gravity: float = 1.0
    inertia: float = 1.0
    arm_length: float = 1.0

    def __post_init__(self) -> None:
        for fld in fields(self):
            object.__setattr__(self, fld.name, check_positive(fld.name, getattr(self, fld.name)))

    @property
    def weight(self) -> float:
        """Weight m g [N]: the force f that holds hover."""
        return self.mass * self.gravity

    def as_dict(self) -> dict[str, float]:
        """The four parameters by name."""
        return {fld.name: getattr(self, fld.name) for fld in fields(self)}
