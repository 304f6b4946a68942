"""Plant and controller joined by signal names with `control.interconnect`.

The controller reads the plant's states (``x, xdot, y, ydot, theta, thetadot``) and the
external reference ``y_d``, and commands ``f, tau``, which the plant reads. Every
connection is made by matching those names; no positional lists.

An actuator block (issue 5) goes between controller and plant through the ``actuator``
argument: the controller's outputs are then renamed to the command signals
``f_cmd, tau_cmd`` (`COMMAND_SIGNALS`), which the actuator reads, and the actuator's
``f, tau`` outputs drive the plant.

An open-air plant with disturbance inputs ``d_x, d_y, d_tau``
(``make_plant(..., disturbances=True)``) gets them from outside the loop: they become the
loop's external inputs after ``y_d``.
"""

from __future__ import annotations

import control as ct

from pvtol_design.model.params import (  # noqa: F401 (COMMAND_SIGNALS re-exported)
    COMMAND_SIGNALS,
    DISTURBANCES,
    INPUTS,
    REFERENCE,
    STATES,
)


def _signal_set(sys, kind: str) -> set[str]:
    return set(getattr(sys, f"{kind}_labels"))


def _check_block(sys, role: str, *, inputs: tuple[str, ...], outputs: tuple[str, ...]) -> None:
    if not isinstance(sys, ct.InputOutputSystem):
        raise TypeError(f"{role} must be a control.InputOutputSystem, got {type(sys).__name__}")
    missing_in = [s for s in inputs if s not in _signal_set(sys, "input")]
    missing_out = [s for s in outputs if s not in _signal_set(sys, "output")]
    if missing_in or missing_out:
        parts = []
        if missing_in:
            parts.append("inputs " + ", ".join(missing_in))
        if missing_out:
            parts.append("outputs " + ", ".join(missing_out))
        raise ValueError(f"{role} {sys.name!r} lacks the signals: {'; '.join(parts)}")


def closed_loop(
    plant: ct.NonlinearIOSystem,
    controller: ct.NonlinearIOSystem,
    *,
    actuator: ct.InputOutputSystem | None = None,
    disturbance: ct.InputOutputSystem | None = None,
    name: str = "pvtol_closed_loop",
) -> ct.InterconnectedSystem:
    """Close the loop of a PVTOL plant and a controller by signal names.

    Parameters
    ----------
    plant : control.NonlinearIOSystem
        Inputs ``f, tau``, outputs the six states (`pvtol_design.model.plant.make_plant`).
        If it also has the disturbance inputs ``d_x, d_y, d_tau`` (`params.DISTURBANCES`),
        they are inputs of the loop.
    controller : control.NonlinearIOSystem
        Inputs the six states and ``y_d``, outputs ``f, tau``
        (`pvtol_design.controllers.algorithms.make_controller`).
    actuator : control.InputOutputSystem, optional
        A block with inputs ``f_cmd, tau_cmd`` and outputs ``f, tau`` (and any others)
        placed between controller and plant. A renamed copy of the controller (outputs
        ``f_cmd, tau_cmd``) is used then; `controller` itself is not changed.
    disturbance : control.InputOutputSystem, optional
        A source block with outputs ``d_x, d_y, d_tau`` (`pvtol_design.model.environment.Wind.block`)
        driving a plant with disturbance inputs; they are then internal signals (and loop
        outputs, after the others) instead of external inputs.
    name : str, optional
        Name of the closed loop.

    Returns
    -------
    control.InterconnectedSystem
        Input ``y_d`` (then ``d_x, d_y, d_tau`` for a plant with disturbance inputs);
        outputs the six states and the ``f, tau`` the plant receives (then,
        with an actuator, ``f_cmd, tau_cmd`` and the actuator's other outputs). Its states
        are the plant's (and the actuator's, if it has any); its ``params`` are the union
        of the blocks' dicts, which share no key.

    Raises
    ------
    ValueError
        If a block lacks a signal the loop needs, or two blocks have a parameter key in
        common (`control.interconnect` would keep only the last value).

    Examples
    --------
    >>> from pvtol_design.model.plant import make_plant
    >>> from pvtol_design.controllers.algorithms import make_controller
    >>> loop = closed_loop(make_plant(), make_controller(1, gains=(8, 8, 1, 4)))
    >>> loop.input_labels
    ['y_d']
    >>> loop.output_labels[-2:]
    ['f', 'tau']
    >>> closed_loop(make_plant(disturbances=True), make_controller(1, gains=(8, 8, 1, 4))).input_labels
    ['y_d', 'd_x', 'd_y', 'd_tau']
    """
    _check_block(plant, "plant", inputs=INPUTS, outputs=STATES)
    _check_block(controller, "controller", inputs=STATES + (REFERENCE,), outputs=INPUTS)
    blocks = [plant, controller]
    outputs = list(STATES) + list(INPUTS)
    if actuator is not None:
        _check_block(actuator, "actuator", inputs=COMMAND_SIGNALS, outputs=INPUTS)
        controller = controller.copy(name=controller.name)
        controller.output_labels = [
            COMMAND_SIGNALS[INPUTS.index(s)] if s in INPUTS else s for s in controller.output_labels
        ]
        blocks = [plant, controller, actuator]
        extra = [s for s in actuator.output_labels if s not in INPUTS]
        outputs += list(COMMAND_SIGNALS) + extra

    if disturbance is not None:
        if not all(s in _signal_set(plant, "input") for s in DISTURBANCES):
            raise ValueError(f"a disturbance source needs a plant with inputs {', '.join(DISTURBANCES)} "
                             "(make_plant(..., disturbances=True))")
        _check_block(disturbance, "disturbance", inputs=(), outputs=DISTURBANCES)
        blocks.append(disturbance)
        outputs += list(DISTURBANCES)

    seen: dict[str, str] = {}
    for block in blocks:
        for key in block.params:
            if key in seen:
                raise ValueError(
                    f"parameter {key!r} is in both {seen[key]!r} and {block.name!r}: "
                    "interconnect would keep only one value"
                )
            seen[key] = block.name
    external = [REFERENCE]
    if disturbance is None and all(s in _signal_set(plant, "input") for s in DISTURBANCES):
        external += list(DISTURBANCES)
    return ct.interconnect(blocks, inputs=external, outputs=outputs, name=name)
