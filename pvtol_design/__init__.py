"""pvtol_design: control design for the planar VTOL with a steerable thruster.

Implements Lozano, Eulopa-Hernandez and Salazar-Cruz, "Control of the PVTOL with Strong Input
Coupling", J. Intell. Robot. Syst. (2024). The public names are imported lazily, so that a
design query from the command line does not pay for the simulation and plotting stack.

Functions named like their module are imported from it: ``from pvtol_design.simulation.simulate
import simulate``, ``from pvtol_design.simulation.closed_loop import closed_loop``,
``from pvtol_design.analysis.table1 import table1``, ``from pvtol_design.controllers.design import design``.
"""

from __future__ import annotations

import importlib

__version__ = "0.2.0.dev0"

# public name -> module that defines it
_EXPORTS = {
    "PVTOLParams": "model.params",
    "STATES": "model.params",
    "INPUTS": "model.params",
    "derive_model": "model.symbolic",
    "linearize_hover": "model.symbolic",
    "hover_equilibrium": "model.symbolic",
    "theta_x_subsystem": "model.symbolic",
    "closed_loop_polynomial": "model.symbolic",
    "thrust_from_inputs": "model.symbolic",
    "inputs_from_thrust": "model.symbolic",
    "virtual_input_matrix": "model.symbolic",
    "virtual_input_inverse": "model.symbolic",
    "Gains": "controllers.design",
    "Design": "controllers.design",
    "place_gains": "controllers.design",
    "place_gains_exact": "controllers.design",
    "validate_poles": "controllers.design",
    "parse_poles": "controllers.design",
    "make_plant": "model.plant",
    "make_controller": "controllers.algorithms",
    "PVTOLResponse": "simulation.simulate",
    "Scenario": "simulation.scenarios",
    "PAPER_SCENARIOS": "simulation.scenarios",
    "paper_scenario": "simulation.scenarios",
    "step_metrics": "analysis.metrics",
    "regulation_metrics": "analysis.metrics",
    "response_metrics": "analysis.metrics",
    "plot_response": "outputs.plotting",
    "plot_states": "outputs.plotting",
    "plot_inputs": "outputs.plotting",
    "make_flat_system": "model.flat",
    "plan_point_to_point": "model.flat",
    "ActuatorSpec": "model.actuator",
    "make_actuator": "model.actuator",
    "lqr_design": "controllers.lqr",
    "make_lqr_controller": "controllers.lqr",
    "make_tracking_controller": "controllers.tracking",
    "make_trajectory_source": "controllers.tracking",
    "track": "controllers.tracking",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    try:
        module = _EXPORTS[name]
    except KeyError:
        raise AttributeError(f"module 'pvtol_design' has no attribute {name!r}") from None
    return getattr(importlib.import_module(f".{module}", __name__), name)


def __dir__():
    return sorted(set(globals()) | set(__all__))
