"""pvtol_design: control design for the planar VTOL with a steerable thruster.

Implements Lozano, Eulopa-Hernandez and Salazar-Cruz, "Control of the PVTOL with Strong Input
Coupling", J. Intell. Robot. Syst. (2024). The public names are imported lazily, so that a
design query from the command line does not pay for the simulation and plotting stack.

Every capability a user needs is importable from here, by stage (`STAGES` lists them):
``from pvtol_design import place_gains, simulate, basin, hover_margins, fly, generate_c``.
The names follow one scheme: ``make_<thing>`` returns a python-control block or system,
``<method>_design`` a design object, ``plot_<thing>`` a matplotlib figure, ``animate_<thing>``
an animation file, CapWords names are specifications and results (frozen dataclasses), and
UPPER_CASE names are constants. Each name is defined in exactly one stage module
(`_EXPORTS` maps it there); that module's path stays importable too.
"""

from __future__ import annotations

import importlib

__version__ = "0.2.0.dev0"

#: The stages of the package, in data-flow order, and the public names each contributes
#: (the "API overview by stage" page of the documentation is written from this table).
STAGES: dict[str, dict[str, str]] = {
    "model": {
        "PVTOLParams": "model.params",
        "STATES": "model.params",
        "INPUTS": "model.params",
        "DISTURBANCES": "model.params",
        "THRUST_SIGNALS": "model.params",
        "derive_model": "model.symbolic",
        "derive_open_air_model": "model.symbolic",
        "linearize_hover": "model.symbolic",
        "hover_equilibrium": "model.symbolic",
        "theta_x_subsystem": "model.symbolic",
        "closed_loop_polynomial": "model.symbolic",
        "thrust_from_inputs": "model.symbolic",
        "inputs_from_thrust": "model.symbolic",
        "virtual_input_matrix": "model.symbolic",
        "virtual_input_inverse": "model.symbolic",
        "make_plant": "model.plant",
        "ActuatorSpec": "model.actuator",
        "make_actuator": "model.actuator",
        "make_flat_system": "model.flat",
        "plan_point_to_point": "model.flat",
        "Wind": "model.environment",
        "Gust": "model.environment",
        "constant_wind": "model.environment",
        "step_gust": "model.environment",
        "sinusoidal_gust": "model.environment",
    },
    "controllers": {
        "Gains": "controllers.design",
        "Design": "controllers.design",
        "design": "controllers.design",
        "place_gains": "controllers.design",
        "place_gains_exact": "controllers.design",
        "validate_poles": "controllers.design",
        "parse_poles": "controllers.design",
        "make_controller": "controllers.algorithms",
        "controller_params": "controllers.algorithms",
        "lqr_design": "controllers.lqr",
        "bryson_weights": "controllers.lqr",
        "make_lqr_controller": "controllers.lqr",
        "make_tracking_controller": "controllers.tracking",
        "make_trajectory_source": "controllers.tracking",
        "track": "controllers.tracking",
        "Measurements": "controllers.estimators",
        "KalmanFilter": "controllers.estimators",
        "ExtendedKalmanFilter": "controllers.estimators",
        "make_estimator_block": "controllers.estimators",
        "make_flight_computer": "controllers.estimators",
        "MPCLimits": "controllers.mpc",
        "mpc_design": "controllers.mpc",
        "LinearMPC": "controllers.mpc",
        "make_mpc_controller": "controllers.mpc_block",
        "LTVMPC": "controllers.ltv_mpc",
        "NMPC": "controllers.nmpc",
        "TransferLimits": "controllers.trajopt",
        "optimize_transfer": "controllers.trajopt",
    },
    "simulation": {
        "closed_loop": "simulation.closed_loop",
        "simulate": "simulation.simulate",
        "PVTOLResponse": "simulation.simulate",
        "Scenario": "simulation.scenarios",
        "PAPER_SCENARIOS": "simulation.scenarios",
        "paper_scenario": "simulation.scenarios",
        "Conditions": "simulation.open_air",
        "fly": "simulation.open_air",
    },
    "analysis": {
        "step_metrics": "analysis.metrics",
        "regulation_metrics": "analysis.metrics",
        "response_metrics": "analysis.metrics",
        "compare": "analysis.compare",
        "smallest_gimbal_limit": "analysis.compare",
        "basin": "analysis.sweeps",
        "montecarlo": "analysis.sweeps",
        "hover_margins": "analysis.margins",
        "largest_sample_time": "analysis.sampling",
        "largest_delay": "analysis.sampling",
        "delay_margin": "analysis.sampling",
        "table1": "analysis.table1",
        "wind_offsets": "analysis.open_air",
        "rms_table": "analysis.open_air",
        "noise_montecarlo": "analysis.open_air",
    },
    "outputs": {
        "plot_response": "outputs.plotting",
        "plot_states": "outputs.plotting",
        "plot_inputs": "outputs.plotting",
        "plot_compare": "outputs.plotting",
        "plot_basin": "outputs.plotting",
        "plot_montecarlo": "outputs.plotting",
        "plot_flight": "outputs.open_air_plots",
        "animate_response": "outputs.animation",
        "animate_many": "outputs.animation",
        "write_report": "outputs.report",
        "generate_c": "outputs.codegen",
        "interactive_design": "outputs.interactive",
    },
}

#: public name -> module that defines it (relative to this package)
_EXPORTS: dict[str, str] = {name: module for names in STAGES.values() for name, module in names.items()}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    try:
        module = _EXPORTS[name]
    except KeyError:
        raise AttributeError(f"module 'pvtol_design' has no attribute {name!r}") from None
    return getattr(importlib.import_module(f".{module}", __name__), name)


def __dir__():
    return sorted(set(globals()) | set(__all__))
