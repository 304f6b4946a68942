"""The PVTOL with a steerable thruster as a python-control block.

The right-hand side is `pvtol_design.model.numeric.plant_rhs`, the cached `lambdify` of the
sympy model of `pvtol_design.model.symbolic.derive_model` (eqs 1-3): there is no second copy of
the equations here.
"""

from __future__ import annotations


import numpy as np

from pvtol_design.model import numeric
from pvtol_design.model.blocks import Kernel, make_block
from pvtol_design.model.params import INPUTS, STATES, PVTOLParams

#: Keys of the plant block's ``params`` dict, in the order of `numeric.param_vector`.
PLANT_PARAM_KEYS: tuple[str, ...] = ("mass", "gravity", "inertia", "arm_length")


def plant_param_vector(params: dict) -> np.ndarray:
    """(m, g, I, l) from a plant ``params`` dict (keys `PLANT_PARAM_KEYS`)."""
    return np.array([params[key] for key in PLANT_PARAM_KEYS], dtype=float)


def plant_params(plant: "control.NonlinearIOSystem") -> PVTOLParams:
    """The physical parameters a plant block made by `make_plant` carries."""
    return PVTOLParams(**{key: plant.params[key] for key in PLANT_PARAM_KEYS})


def make_plant(params: PVTOLParams = PVTOLParams(), *, name: str = "pvtol") -> "control.NonlinearIOSystem":
    """Make the PVTOL plant block (eqs 1-3).

    Parameters
    ----------
    params : PVTOLParams, optional
        Mass [kg], gravity [m/s^2], inertia [kg m^2] and arm length [m] of the vehicle.
        Default: the paper's normalized values (all 1).
    name : str, optional
        System name (default ``"pvtol"``).

    Returns
    -------
    control.NonlinearIOSystem
        States and outputs ``x, xdot, y, ydot, theta, thetadot`` (`params.STATES`),
        inputs ``f, tau``; its ``params`` dict has the keys ``mass, gravity, inertia,
        arm_length``, so a value can be overridden at simulation time.

    Notes
    -----
    The dynamics are m x'' = f sin theta - (tau / l) cos theta,
    m y'' = f cos theta + (tau / l) sin theta - m g and I theta'' = tau (eqs 1-3 with
    general m, I, l). The update function accepts a state of shape (6,) or (6, N) and an
    input of shape (2,) or (2, N), so that it can be evaluated on many states at once.

    Examples
    --------
    >>> plant = make_plant()
    >>> plant.input_labels
    ['f', 'tau']
    >>> plant.dynamics(0, [0, 0, 0, 0, 0, 0], [1.0, 0.0])  # hover: f = m g
    array([0., 0., 0., 0., 0., 0.])
    """
    if not isinstance(params, PVTOLParams):
        raise TypeError(f"params must be a PVTOLParams, got {type(params).__name__}")
    if not isinstance(name, str) or not name:
        raise TypeError(f"name must be a non-empty string, got {name!r}")
    kernel = Kernel(
        update=numeric.plant_rhs_kernel(),
        output=None,
        param_names=PLANT_PARAM_KEYS,
        feedthrough=False,
    )
    return make_block(
        kernel, name=name, states=STATES, inputs=INPUTS, outputs=STATES, params=params.as_dict()
    )
