"""pvtol_design: control design for the planar VTOL with a steerable thruster.

Implements Lozano, Eulopa-Hernandez and Salazar-Cruz, "Control of the PVTOL with Strong Input
Coupling", J. Intell. Robot. Syst. (2024). The public names are imported lazily, so that a
design query from the command line does not pay for the simulation and plotting stack.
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
