"""The controllers by name: the paper's three algorithms, the LQR and the MPCs, and what every
controller block shares (its inputs, its parameter layout, `ControllerInfo`): a light module,
no control import, that every controller module imports (so they need not import each other)."""

from __future__ import annotations

from dataclasses import dataclass
from numbers import Real
from typing import Callable

import numpy as np

from pvtol_design.model.params import REFERENCE, STATES

#: The paper's control algorithms (sections 2.1, 2.2, 2.3).
ALGORITHMS: tuple[int, ...] = (1, 2, 3)
#: The LQR controller on the hover linearization (`pvtol_design.controllers.lqr`), not the paper's.
LQR: str = "lqr"
#: The model predictive controllers (`pvtol_design.controllers.mpc`, `.nmpc`), sampled at their Ts.
MPC: str = "mpc"
NMPC: str = "nmpc"
MPC_CONTROLLERS: tuple[str, ...] = (MPC, NMPC)
#: Every controller `controllers.make_controller` builds: the paper's three, the LQR, the MPCs.
CONTROLLERS: tuple[int | str, ...] = ALGORITHMS + (LQR, MPC, NMPC)


def parse_algorithm(algorithm: object) -> int | str:
    """1, 2 or 3 from an int or a string such as ``"2"``, or ``"lqr"``, ``"mpc"``, ``"nmpc"``
    (any case); ValueError otherwise."""
    valid = ", ".join(str(a) for a in CONTROLLERS)
    if isinstance(algorithm, str):
        if algorithm.strip() in {str(a) for a in ALGORITHMS}:
            return int(algorithm.strip())
        if algorithm.strip().lower() in (LQR, MPC, NMPC):
            return algorithm.strip().lower()
    elif not isinstance(algorithm, bool) and isinstance(algorithm, Real) and algorithm in ALGORITHMS:
        return int(algorithm)
    raise ValueError(f"algorithm must be one of {valid}, got {algorithm!r}")


def mpc_info(block: object):
    """The `pvtol_design.controllers.mpc_block.MPCInfo` of a block made by `make_mpc_controller`
    (kind, design, solver), or None for another block (no import of the MPC machinery)."""
    info = getattr(block, "pvtol_mpc", None)
    return info if getattr(info, "kind", None) in MPC_CONTROLLERS else None


#: Prefix of every key of a controller's ``params`` dict.
PARAM_PREFIX = "ctrl_"
#: Nominal model entries of every law's parameter vector (its first four entries).
NOMINAL_KEYS: tuple[str, ...] = ("mass", "gravity", "inertia", "arm_length")
#: Controller inputs: the plant states, then the reference.
CONTROLLER_INPUTS: tuple[str, ...] = STATES + (REFERENCE,)


@dataclass(frozen=True)
class ControllerInfo:
    """What a block made by `make_controller` is, for simulation back ends.

    Attributes
    ----------
    algorithm : int or str
        1, 2 or 3, or ``"lqr"`` (`pvtol_design.controllers.lqr`).
    law : callable
        ``law(state, y_d, p) -> (f, tau)``, one of `algorithm1_law` .. `algorithm3_law`
        (or `pvtol_design.controllers.lqr.lqr_law`).
    param_names : tuple of str
        Layout of ``p`` (`LAW_PARAMETERS[algorithm]`); the block's ``params`` dict holds
        each under ``"ctrl_" + name``.
    divides_by_cos : bool
        True when the law divides by cos(theta) (Algorithms 2 and 3): |theta| = pi/2 is a
        singularity of the closed loop.
    """

    algorithm: int | str
    law: Callable
    param_names: tuple[str, ...]
    divides_by_cos: bool

    def param_vector(self, params: dict) -> np.ndarray:
        """The law's ``p`` from a controller ``params`` dict (keys ``ctrl_<name>``)."""
        return np.array([params[PARAM_PREFIX + key] for key in self.param_names], dtype=float)
