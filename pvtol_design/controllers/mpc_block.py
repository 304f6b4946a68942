"""The MPCs as python-control blocks (issue 18, item 4): `make_mpc_controller`.

A block for the sampled-data machinery: `simulation.simulate` samples it at its Ts
(`MPCInfo.sample_time`); each sample solves the QP of `mpc.LinearMPC`, the relinearized QP
of `ltv_mpc.LTVMPC` or the NLP of `nmpc.NMPC`. This module sits above the three (they share
`mpc`'s problem data and import nothing from here), so the controllers import one way.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from pvtol_design.controllers.mpc import LinearMPC, MPCDesign, MPCLimits, MPCSolveError, mpc_design
from pvtol_design.model.params import PVTOLParams

__all__ = ["MPCInfo", "make_mpc_controller"]


@dataclass(frozen=True, eq=False)
class MPCInfo:
    """What an MPC block made by `make_mpc_controller` is, for the simulation back ends.

    Attributes
    ----------
    kind : {"mpc", "nmpc"}
    design : MPCDesign
    solver : LinearMPC or nmpc.NMPC
        The object whose ``command(state, y_d, previous)`` the block calls.
    """

    kind: str
    design: MPCDesign
    solver: Any

    @property
    def sample_time(self) -> float:
        return self.design.sample_time

    def __deepcopy__(self, memo) -> "MPCInfo":
        # a copy of the block (`closed_loop` renames its outputs on one) runs the same
        # solver, which holds a solver workspace that cannot be copied
        return self


def make_mpc_controller(params: PVTOLParams = PVTOLParams(), *, sample_time: float = 0.05, horizon: int = 20,
                        state_weight=None, input_weight=None, limits: MPCLimits | None = None, drag: float = 0.0,
                        soft_penalty: float = 1e4, nonlinear: bool = False, solver: str = "daqp",
                        relinearize: bool = False, name: str | None = None):
    """The linear or nonlinear MPC as a python-control block, to be sampled every Ts.

    Inputs ``x, xdot, y, ydot, theta, thetadot, y_d`` and outputs ``f, tau``, as the other
    controllers; a static block for the sampled-data machinery (`simulation.simulate` samples
    it at its Ts, which `mpc_info(block).sample_time` gives): each evaluation at a new time
    is one sample, whose QP (`LinearMPC`; `ltv_mpc.LTVMPC` relinearized about its predicted
    trajectory with ``relinearize=True``) or NLP (`nmpc.NMPC`, ``nonlinear=True``) is solved
    with the previous sample's command as the last move (for the rate limits); a time
    earlier than the last starts a new run (the last move is hover again); the same time
    and inputs again return the same command without solving. Other arguments as
    `mpc_design`; `name` defaults to ``"mpc_controller"`` (``"nmpc_controller"``).

    Examples
    --------
    >>> block = make_mpc_controller(sample_time=0.05)
    >>> block.input_labels, block.output_labels
    (['x', 'xdot', 'y', 'ydot', 'theta', 'thetadot', 'y_d'], ['f', 'tau'])
    >>> block.pvtol_mpc.kind, block.pvtol_mpc.sample_time
    ('mpc', 0.05)
    """
    import control as ct

    from pvtol_design.controllers.names import CONTROLLER_INPUTS
    from pvtol_design.model.params import INPUTS

    design = mpc_design(params, sample_time=sample_time, horizon=horizon, state_weight=state_weight,
                        input_weight=input_weight, limits=limits, drag=drag, soft_penalty=soft_penalty)
    if not isinstance(relinearize, bool):
        raise TypeError(f"relinearize must be True or False, got {relinearize!r}")
    if nonlinear and relinearize:
        raise ValueError("relinearize applies to the linear MPC (the nonlinear MPC uses the nonlinear model)")
    if nonlinear:
        from pvtol_design.controllers.nmpc import NMPC

        controller = NMPC(design)
    elif relinearize:
        from pvtol_design.controllers.ltv_mpc import LTVMPC

        controller = LTVMPC(design)
    else:
        controller = LinearMPC(design, solver=solver)
    memo: dict[str, Any] = {"t": None, "u": None, "value": None, "previous": None}

    def output(t, x, u, p):
        t, key = float(t), tuple(np.asarray(u, dtype=float).ravel())
        if memo["t"] == t and memo["u"] == key:
            return memo["value"].copy()
        if memo["t"] is None or t < memo["t"]:  # a new run
            memo["previous"] = None
            controller.reset()
        elif t > memo["t"]:  # the next sample: the last command was the last move
            memo["previous"] = memo["value"]
        try:
            value = controller.command(key[:6], key[6], previous=memo["previous"])
        except MPCSolveError as exc:
            raise MPCSolveError(f"{exc} at t = {t:.6g} s") from None
        memo.update(t=t, u=key, value=value)
        return value.copy()

    kind = "nmpc" if nonlinear else "mpc"
    block = ct.nlsys(None, output, inputs=list(CONTROLLER_INPUTS), outputs=list(INPUTS),
                     name=name or f"{kind}_controller")
    block.pvtol_mpc = MPCInfo(kind, design, controller)
    return block
