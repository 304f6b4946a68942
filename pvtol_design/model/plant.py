"""The PVTOL with a steerable thruster as a python-control block.

The right-hand side is `pvtol_design.model.numeric.plant_rhs_kernel`, printed from the sympy
model of `pvtol_design.model.symbolic.derive_model` (eqs 1-3): there is no second copy of the
equations here. With drag or disturbance inputs (``make_plant(drag=..., disturbances=True)``)
the block runs `numeric.open_air_rhs_kernel`, printed from
`symbolic.derive_open_air_model`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # the annotations only: control is imported where a block is made
    import control

from pvtol_design.model import numeric
from pvtol_design.model.blocks import Kernel, make_block
from pvtol_design.model.params import INPUTS, OPEN_AIR_INPUTS, STATES, PVTOLParams, check_drag

#: Keys of the plant block's ``params`` dict, in the order of `numeric.param_vector`.
PLANT_PARAM_KEYS: tuple[str, ...] = ("mass", "gravity", "inertia", "arm_length")
#: Key of the viscous drag coefficient c [N s/m] in an open-air plant's ``params`` dict.
DRAG_KEY: str = "drag"
#: Keys of an open-air plant's ``params`` dict, in the order of `numeric.open_air_param_vector`.
OPEN_AIR_PARAM_KEYS: tuple[str, ...] = PLANT_PARAM_KEYS + (DRAG_KEY,)


def plant_param_vector(params: dict) -> np.ndarray:
    """(m, g, I, l) from a plant ``params`` dict (keys `PLANT_PARAM_KEYS`)."""
    return np.array([params[key] for key in PLANT_PARAM_KEYS], dtype=float)


def plant_params(plant: "control.NonlinearIOSystem") -> PVTOLParams:
    """The physical parameters a plant block made by `make_plant` carries."""
    return PVTOLParams(**{key: plant.params[key] for key in PLANT_PARAM_KEYS})


def plant_drag(plant: "control.NonlinearIOSystem") -> float:
    """The viscous drag coefficient c [N s/m] of a plant block made by `make_plant` (0 without)."""
    return check_drag(plant.params.get(DRAG_KEY, 0.0))


def make_plant(
    params: PVTOLParams = PVTOLParams(), *, drag: float = 0.0, disturbances: bool = False, name: str = "pvtol"
) -> "control.NonlinearIOSystem":
    """Make the PVTOL plant block (eqs 1-3), optionally in open air (drag, disturbances).

    Parameters
    ----------
    params : PVTOLParams, optional
        Mass [kg], gravity [m/s^2], inertia [kg m^2] and arm length [m] of the vehicle.
        Default: the paper's normalized values (all 1).
    drag : float, optional
        Viscous drag coefficient c >= 0 [N s/m]: a force -c (xdot, ydot) on the centre of
        mass (`symbolic.derive_open_air_model`). Default 0.
    disturbances : bool, optional
        Whether the block has the disturbance inputs ``d_x, d_y`` [N] and ``d_tau`` [N m]
        after ``f, tau`` (`params.DISTURBANCES`). Default False.
    name : str, optional
        System name (default ``"pvtol"``).

    Returns
    -------
    control.NonlinearIOSystem
        States and outputs ``x, xdot, y, ydot, theta, thetadot`` (`params.STATES`),
        inputs ``f, tau`` (then ``d_x, d_y, d_tau`` with `disturbances`); its ``params``
        dict has the keys ``mass, gravity, inertia, arm_length`` (then ``drag`` for an
        open-air block), so a value can be overridden at simulation time.

    Notes
    -----
    The dynamics are m x'' = f sin theta - (tau / l) cos theta,
    m y'' = f cos theta + (tau / l) sin theta - m g and I theta'' = tau (eqs 1-3 with
    general m, I, l). With ``drag == 0`` and no disturbances the block is exactly that
    (kernel `numeric.plant_rhs_kernel`, four parameters). Otherwise it is the open-air
    plant m x'' = ... - c xdot + d_x, m y'' = ... - c ydot + d_y, I theta'' = tau + d_tau,
    with kernel `numeric.open_air_rhs_kernel` (inputs f, tau, d_x, d_y, d_tau) or, without
    disturbance inputs, `numeric.drag_only_rhs` (inputs f, tau; d = 0). The update function
    accepts a state of shape (6,) or (6, N) and an input of shape (n_in,) or (n_in, N), so
    that it can be evaluated on many states at once.

    Examples
    --------
    >>> plant = make_plant()
    >>> plant.input_labels
    ['f', 'tau']
    >>> plant.dynamics(0, [0, 0, 0, 0, 0, 0], [1.0, 0.0])  # hover: f = m g
    array([0., 0., 0., 0., 0., 0.])
    >>> make_plant(drag=0.1, disturbances=True).input_labels
    ['f', 'tau', 'd_x', 'd_y', 'd_tau']
    """
    if not isinstance(params, PVTOLParams):
        raise TypeError(f"params must be a PVTOLParams, got {type(params).__name__}")
    drag = check_drag(drag)
    if not isinstance(disturbances, bool):
        raise TypeError(f"disturbances must be True or False, got {disturbances!r}")
    if not isinstance(name, str) or not name:
        raise TypeError(f"name must be a non-empty string, got {name!r}")
    if drag == 0.0 and not disturbances:
        kernel = Kernel(
            update=numeric.plant_rhs_kernel(),
            output=None,
            param_names=PLANT_PARAM_KEYS,
            feedthrough=False,
        )
        return make_block(
            kernel, name=name, states=STATES, inputs=INPUTS, outputs=STATES, params=params.as_dict()
        )
    kernel = Kernel(
        update=numeric.open_air_rhs_kernel() if disturbances else numeric.drag_only_rhs,
        output=None,
        param_names=OPEN_AIR_PARAM_KEYS,
        feedthrough=False,
    )
    return make_block(
        kernel,
        name=name,
        states=STATES,
        inputs=OPEN_AIR_INPUTS if disturbances else INPUTS,
        outputs=STATES,
        params={**params.as_dict(), DRAG_KEY: drag},
    )
