"""The paper's loops simulated without building python-control blocks (the quick CLI path).

Importing python-control costs a one-shot command more than anything it computes (about
1.4 s on a 2-core AMD EPYC, where Algorithm 3's 1500 s run takes 18 ms compiled). The blocks
are only needed to *derive* a loop's fused right-hand side (`pvtol_design.simulation.fast`):
once a process has fused the standard loop of Algorithm 1, 2 or 3 (the plant of
`make_plant` and the controller of `make_controller`, no actuator), `remember` writes the
result (its generated source, the names of the kernels it calls, its signal and parameter
labels) to the compile cache folder, and later processes rebuild the same `FusedLoop` from
that record with `load_loop`, fill its parameter vector from `controller_params` and the
plant's `PVTOLParams`, and integrate it with the same integrators: the same numbers, bit for
bit (tested), without importing control or sympy.

`simulate_light` returns a `LightResponse` (the attributes the CLI reads: ``t``,
``signal(name)``, ``final_state()``, ``status``, ...), or None when the record is missing,
stale or unreadable; the caller then takes the full path (`simulate.simulate`), which
writes the record for next time.
"""

from __future__ import annotations

import hashlib
import importlib
import json
import math
import os
import tempfile
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from pvtol_design.model import generated
from pvtol_design.model.params import INPUTS, STATES, THRUST_SIGNALS, PVTOLParams
from pvtol_design.simulation import compile_cache, fast, integrate
from pvtol_design.simulation.outcome import check_theta_bound, classify, theta_bound_text, time_grid
from pvtol_design.simulation.scenarios import Scenario, paper_scenario

#: Bumped when the record's layout changes (old records are then ignored).
RECORD_VERSION = 1
PLANT_NAME = "pvtol"
RESPONSE_OUTPUTS: tuple[str, ...] = STATES + INPUTS + THRUST_SIGNALS


def _controller_name(algorithm: int) -> str:
    return f"alg{algorithm}_controller"


def _record_path(algorithm: int) -> Path:
    from pvtol_design import __version__

    digest = hashlib.sha256(f"{RECORD_VERSION}|{__version__}|{algorithm}|{Path(generated.__file__).read_text()}".encode())
    return compile_cache.cache_dir() / f"recipe_alg{algorithm}_{digest.hexdigest()[:16]}.json"


def standard_algorithm(system) -> int | None:
    """1, 2 or 3 when `system` is the standard loop of that algorithm (plant + controller only)."""
    from pvtol_design.controllers.algorithms import controller_info
    from pvtol_design.model.blocks import kernel_of

    blocks = list(system.syslist)
    if len(blocks) != 2 or blocks[0].name != PLANT_NAME:
        return None
    info = controller_info(blocks[1])
    if info is None or info.algorithm not in (1, 2, 3) or blocks[1].name != _controller_name(info.algorithm):
        return None
    if kernel_of(blocks[0]).update is not generated.plant_rhs:
        return None
    return int(info.algorithm)


def remember(loop: fast.FusedLoop) -> None:
    """Write the record of a standard loop (see the module docstring); no-op otherwise or on error."""
    algorithm = standard_algorithm(loop.system)
    if algorithm is None:
        return
    kernels = {}
    for alias, func in loop.kernels.items():
        name = compile_cache.importable_name(func)
        if name is None:
            return
        kernels[alias] = list(name)
    record = {
        "version": RECORD_VERSION, "source": loop.source, "kernels": kernels,
        "state_labels": list(loop.state_labels), "input_labels": list(loop.input_labels),
        "output_labels": list(loop.output_labels), "param_labels": list(loop.param_labels),
        "singular_state": loop.singular_state,
    }
    path = _record_path(algorithm)
    if path.exists():
        return
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
        with os.fdopen(fd, "w") as handle:
            json.dump(record, handle)
        os.replace(tmp, path)
    except OSError:
        return


def load_loop(algorithm: int) -> fast.FusedLoop | None:
    """The standard loop of `algorithm` rebuilt from its record, or None (missing, unreadable, stale)."""
    try:
        record = json.loads(_record_path(algorithm).read_text())
        if record.get("version") != RECORD_VERSION:
            return None
        kernels = {alias: getattr(importlib.import_module(module), name) for alias, (module, name) in record["kernels"].items()}
    except (OSError, ValueError, KeyError, TypeError, AttributeError, ImportError):
        return None
    from pvtol_design.model.blocks import jitable, stack_signals

    for func in kernels.values():
        jitable(func)
    namespace = {"_stack": stack_signals, "np": np, **kernels}
    exec(compile(record["source"], "<fused>", "exec"), namespace)  # noqa: S102 - our own generated code
    return fast.FusedLoop(
        system=None, state_labels=tuple(record["state_labels"]), input_labels=tuple(record["input_labels"]),
        output_labels=tuple(record["output_labels"]), params=np.zeros(len(record["param_labels"])),
        param_labels=tuple(record["param_labels"]), singular_state=record["singular_state"], native=True,
        source=record["source"], rhs=namespace["rhs"], outputs=namespace["outputs"], kernels=kernels,
    )


@dataclass
class LightResponse:
    """A simulated run of the quick path: what `simulate.PVTOLResponse` holds, as plain arrays.

    ``outputs`` are `RESPONSE_OUTPUTS` (states, f, tau, F, gamma) by row; ``params`` is the
    loop's merged parameter dict (plant keys and ``ctrl_`` keys), as python-control's.
    """

    t: np.ndarray
    outputs: np.ndarray
    states: np.ndarray
    status: str
    t_end: float
    message: str | None
    scenario: Scenario
    algorithm: int
    params: dict
    backend: str = "fast"
    accelerator: str = "auto"
    output_labels: list = field(default_factory=lambda: list(RESPONSE_OUTPUTS))
    extra_outputs: dict = field(default_factory=dict)
    actuator: object = None

    @property
    def y_d(self) -> float:
        return self.scenario.y_d

    @property
    def time(self) -> np.ndarray:
        return self.t

    @property
    def y(self) -> np.ndarray:
        return self.outputs

    def signal(self, name: str) -> np.ndarray:
        """The samples of one output (``"x"`` ... ``"gamma"``) or of time (``"t"``)."""
        if name == "t":
            return self.t
        if name not in RESPONSE_OUTPUTS:
            raise ValueError(f"unknown signal {name!r}; choose one of {', '.join(('t',) + RESPONSE_OUTPUTS)}")
        return self.outputs[RESPONSE_OUTPUTS.index(name)]

    def final_state(self) -> dict[str, float]:
        """The last sample of each state, by name."""
        return {name: float(self.outputs[i, -1]) for i, name in enumerate(STATES)}


def simulate_light(
    algorithm: int, *, params: PVTOLParams = PVTOLParams(), controller: dict | None = None,
    x0=None, y_d: float | None = None, t_final: float | None = None, dt: float = 0.01,
    rtol: float = 1e-9, atol: float = 1e-11, accelerator: str = "auto", state_bound: float = 1e4,
    theta_bound: float = math.pi,
) -> LightResponse | None:
    """Algorithm 1, 2 or 3 on its paper scenario (with overrides), without python-control.

    `controller` is the controller's ``params`` dict (`algorithms.controller_params`;
    default: the paper's tuning for `params`). Returns None when the loop's record is not
    in the cache (run `simulate.simulate` once), else what `simulate.simulate` would return
    for the same arguments, as a `LightResponse`. Inputs are assumed checked (the CLI
    checks them first); x0 must keep |theta| < pi/2 under Algorithms 2 and 3. A run stops
    as "diverged" (tumbled) when |theta| exceeds `theta_bound`, as `simulate.simulate`'s.
    """
    from pvtol_design.model.blocks import SINGULAR_MARGIN
    from pvtol_design.model.params import check_positive

    for name, value in (("dt", dt), ("rtol", rtol), ("atol", atol), ("state_bound", state_bound)):
        check_positive(name, value)  # as simulate.simulate checks them
    theta_bound = check_theta_bound(theta_bound)
    loop = load_loop(algorithm)
    if loop is None:
        return None
    if controller is None:
        from pvtol_design.controllers.algorithms import controller_params

        controller = controller_params(algorithm, params=params)
    merged = {**params.as_dict(), **controller}
    names = {PLANT_NAME: params.as_dict(), _controller_name(algorithm): controller}
    try:
        p = np.array([names[block][key] for block, key in (label.split(".", 1) for label in loop.param_labels)], dtype=float)
    except KeyError:
        return None
    base = paper_scenario(algorithm)
    given = {k: v for k, v in {"x0": x0, "y_d": y_d, "t_final": t_final}.items() if v is not None}
    run = replace(base, name=f"{base.name}-custom", **given) if given else base
    if np.max(np.abs(run.x0)) >= state_bound:
        raise ValueError(f"x0 is already beyond state_bound = {state_bound:g}")
    theta0 = abs(run.x0[STATES.index("theta")])
    if algorithm in (2, 3) and theta0 >= np.pi / 2 - SINGULAR_MARGIN:
        raise ValueError(f"|theta(0)| = {theta0:.6g} >= pi/2: Algorithm {algorithm} divides by cos(theta)")
    if theta0 > theta_bound:
        raise ValueError(
            f"|theta(0)| = {theta0:.6g} > theta_bound = {theta_bound_text(theta_bound)}: the run "
            "would count as tumbled from the start (theta_bound=math.inf turns that stop off)"
        )
    times = time_grid(run.t_final, dt)
    ext = np.array([run.y_d], dtype=float)
    x_init = np.asarray(run.x0, dtype=float)
    theta_index = STATES.index("theta")  # a standard loop: the plant's states come first
    ys, n_out, t_end, code = fast.integrate_dense(
        loop, x_init, times, ext, p, rtol=rtol, atol=atol, bound=state_bound, accelerator=accelerator,
        extra_stops=fast.tumble_stops(theta_index, theta_bound, loop.singular_state),
    )
    t = times[:n_out]
    states = ys[:n_out].T
    outputs = loop.outputs(t, states, ext[:, None], p[:, None])
    hits = {"diverged": (t_end, None) if code == integrate.DIVERGED else None,
            "singular": (t_end, None) if code == integrate.SINGULAR else None,
            "tumbled": (t_end, None) if code == fast.TUMBLED else None}
    message = "step size fell below the resolution of t" if code == integrate.FAILED else None
    traj = classify(float(times[-1]), state_bound, algorithm, t, states, outputs, hits, code == integrate.OK, message,
                    theta_bound=theta_bound)
    rows = [traj.outputs[list(loop.output_labels).index(name)] for name in STATES + INPUTS]
    f, tau = rows[-2], rows[-1]
    thrust, gamma = generated.thrust(f, tau, params.arm_length)
    full = np.vstack(rows + [np.broadcast_to(thrust, f.shape), np.broadcast_to(gamma, f.shape)])
    return LightResponse(traj.t, full, traj.states, traj.status, traj.t_end, traj.message, run, algorithm,
                         merged, accelerator=accelerator)
