"""pvtol_design: control design for the planar VTOL with a steerable thruster.

Implements Lozano, Eulopa-Hernandez and Salazar-Cruz, "Control of the PVTOL with Strong Input
Coupling", J. Intell. Robot. Syst. (2024). The public names are imported lazily, so that a
design query from the command line does not pay for the simulation and plotting stack.

Functions named like their module are imported from it: ``from pvtol_design.simulate
import simulate``, ``from pvtol_design.closed_loop import closed_loop``,
``from pvtol_design.table1 import table1``, ``from pvtol_design.design import design``.
"""

from __future__ import annotations

import importlib

__version__ = "0.1.0"

# public name -> module that defines it
_EXPORTS = {
    "PVTOLParams": "params",
    "STATES": "params",
    "INPUTS": "params",
    "derive_model": "symbolic",
    "linearize_hover": "symbolic",
    "hover_equilibrium": "symbolic",
    "theta_x_subsystem": "symbolic",
    "closed_loop_polynomial": "symbolic",
    "thrust_from_inputs": "symbolic",
    "inputs_from_thrust": "symbolic",
    "virtual_input_matrix": "symbolic",
    "virtual_input_inverse": "symbolic",
    "Gains": "design",
    "Design": "design",
    "place_gains": "design",
    "place_gains_exact": "design",
    "validate_poles": "design",
    "parse_poles": "design",
    "make_plant": "plant",
    "make_controller": "controllers",
    "PVTOLResponse": "simulate",
    "Scenario": "scenarios",
    "PAPER_SCENARIOS": "scenarios",
    "paper_scenario": "scenarios",
    "step_metrics": "metrics",
    "regulation_metrics": "metrics",
    "response_metrics": "metrics",
    "plot_response": "plotting",
    "plot_states": "plotting",
    "plot_inputs": "plotting",
    "make_flat_system": "flat",
    "plan_point_to_point": "flat",
    "ActuatorSpec": "actuator",
    "make_actuator": "actuator",
    "lqr_design": "lqr",
    "make_lqr_controller": "lqr",
    "make_tracking_controller": "tracking",
    "make_trajectory_source": "tracking",
    "track": "tracking",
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
