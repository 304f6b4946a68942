"""A checkpoint is resumed only by the run that wrote it (issue 17, item 1, checkpoints).

Every argument of `basin`, `montecarlo` and `noise_montecarlo` is enumerated from the
function's signature: each one that changes the answer must have an entry in the CHANGES
table below, and a resume with it changed must be refused with a ValueError naming it; the
arguments that do not change the answer (where and how the chunks run, the progress bar)
are listed in NO_EFFECT and must resume. A new argument that is in neither list fails
`test_every_argument_is_covered`.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import inspect
import json
import re

import numpy as np
import pytest

from pvtol_design.analysis import open_air as air
from pvtol_design.analysis import sweeps
from pvtol_design.controllers.estimators import Measurements
from pvtol_design.model.actuator import ActuatorSpec
from pvtol_design.model.environment import Gust, Wind
from pvtol_design.model.params import PVTOLParams
from pvtol_design.simulation.open_air import Conditions
from pvtol_design.simulation.scenarios import Scenario

# --- the runs and their changes -------------------------------------------------------------------

BASIN = dict(grid=(3, 2), t_final=1.0, chunk_size=3, accelerator="numpy", progress=False)
#: argument -> (changed value, the name the refusal must give). Each value is valid and changes
#: the runs (another controller, grid, tolerance, ...).
BASIN_CHANGES = {
    "controller": (2, "controller"),
    "vary": ({"x": (-1.0, 1.0), "theta": (-0.5, 0.5)}, "vary"),
    "grid": ((3, 3), "grid"),
    "t_final": (2.0, "t_final"),
    "x0": ((0.1, 0.0, 1.0, 0.0, 0.0, 0.0), "x0"),
    "y_d": (2.0, "y_d"),
    "params": (PVTOLParams(mass=1.1), "params.mass"),
    "controller_options": ({"gains": (8.0, 8.0, 1.0, 4.5)}, "controller_options"),
    "converge_tol": (1e-2, "converge_tol"),
    "state_bound": (1e3, "state_bound"),
    "theta_bound": (2.0, "theta_bound"),
    "rtol": (1e-7, "rtol"),
    "atol": (1e-10, "atol"),
    "accelerator": ("numba", "accelerator"),
    "chunk_size": (2, "chunk_size"),  # another chunk layout: the stored chunks are other runs
    "actuator": (ActuatorSpec(thrust_max=5.0), "actuator"),
    "sample_time": (0.05, "sample_time"),
    "delay": (0.02, "delay"),  # with the sampled-data base below
}

MONTECARLO = dict(n=3, t_final=1.0, chunk_size=2, accelerator="numpy", dt=0.1, progress=False)
MONTECARLO_CHANGES = {
    "controller": (2, "controller"),
    "n": (4, "n"),
    "spread": ({"mass": 0.2}, "spread.mass"),
    "distribution": ("uniform", "distribution"),
    "seed": (1, "seed"),
    # a scenario is resolved into x0, y_d and t_final: the refusal names the one that differs
    "scenario": (Scenario("other", 1, (0.3, 0.2, 0.1, 0.2, 0.1, 0.12), 1.0, 30.0), "x0"),
    "x0": ((0.0, 0.0, 0.0, 0.0, 0.0, 0.0), "x0"),
    "y_d": (2.0, "y_d"),
    "t_final": (2.0, "t_final"),
    "params": (PVTOLParams(inertia=1.2), "params.inertia"),
    "controller_options": ({"gains": (8.0, 8.0, 1.0, 4.5)}, "controller_options"),
    "metrics": (False, "metrics"),
    "dt": (0.2, "dt"),
    "converge_tol": (1e-2, "converge_tol"),
    "state_bound": (1e3, "state_bound"),
    "theta_bound": (2.0, "theta_bound"),
    "rtol": (1e-7, "rtol"),
    "atol": (1e-10, "atol"),
    "accelerator": ("numba", "accelerator"),
    "chunk_size": (1, "chunk_size"),
}

_MEASURED = Measurements.from_sigmas((0.01, 0.01, 0.005), sample_time=0.02)
_PSD = np.diag([0.05**2 * 2.0 + 1e-6, 0.05**2 * 2.0 + 1e-6, 1e-6])  # the gust's low-frequency PSD, floored
CONDITIONS = Conditions(gust=Gust(0.05, 1.0), measurements=_MEASURED, estimator="kf", process_psd=_PSD,
                        sample_time=0.02)
NOISE = dict(conditions=CONDITIONS, n=2, chunk_size=1, t_final=0.3)
NOISE_CHANGES = {
    "controller": ("2", "controller"),
    "conditions": (dataclasses.replace(CONDITIONS, drag=0.1), "conditions.drag"),
    "n": (3, "n"),
    "seed": (1, "seed"),
    "params": (PVTOLParams(arm_length=0.9), "params.arm_length"),
    "t_final": (0.2, "t_final"),
    "x0": ((0.0, 0.0, 1.0, 0.0, 0.0, 0.0), "x0"),
    "y_d": (1.5, "y_d"),
    "controller_options": ({"gains": (8.0, 8.0, 1.0, 4.5)}, "controller_options"),
    "chunk_size": (2, "chunk_size"),
}
#: Every field of `Conditions` changes the flights: each, changed, names itself. The process
#: PSD and the measurement noise differ in their 10th digit only: numpy's repr (8 digits), which
#: the checkpoint stored, hid both, and the resume was accepted (the bug this found).
CONDITION_CHANGES = {
    "drag": 0.1,
    "wind": Wind(constant=(0.01, 0.0, 0.0)),
    "gust": Gust(0.05, 2.0),
    "measurements": Measurements.from_sigmas((0.01, 0.01, 0.005 * (1 + 1e-10)), sample_time=0.02),
    "estimator": "ekf",
    "process_psd": _PSD * (1 + 1e-10),
    "model_drag": 0.2,
    "sample_time": 0.04,
}

#: Arguments that only say where and how the chunks run: a resume with them changed is accepted.
NO_EFFECT = {"executor", "progress", "checkpoint"}

FUNCTIONS = {"basin": (sweeps.basin, BASIN_CHANGES), "montecarlo": (sweeps.montecarlo, MONTECARLO_CHANGES),
             "noise_montecarlo": (air.noise_montecarlo, NOISE_CHANGES)}


@pytest.mark.parametrize("name", sorted(FUNCTIONS))
def test_every_argument_is_covered(name):
    """The signature's arguments are exactly the changes below plus NO_EFFECT (a new argument
    must be added to one of them)."""
    function, changes = FUNCTIONS[name]
    arguments = set(inspect.signature(function).parameters)
    assert arguments == set(changes) | (NO_EFFECT & arguments), (arguments - set(changes) - NO_EFFECT,
                                                                 set(changes) - arguments)


def test_every_condition_field_is_covered():
    assert {f.name for f in dataclasses.fields(Conditions)} == set(CONDITION_CHANGES)


def _refused(call, path, name):
    before = path.read_bytes()
    with pytest.raises(ValueError, match=rf"written for a different run: {re.escape(name)}[ .]"):
        call()
    assert path.read_bytes() == before  # a refused resume leaves the file alone


def _base(name, argument):
    """The baseline keyword arguments (delay needs a sampled-data run to differ from)."""
    if name == "basin":
        return {**BASIN, "sample_time": 0.05} if argument == "delay" else dict(BASIN)
    return dict(MONTECARLO)


@pytest.mark.parametrize("argument", sorted(BASIN_CHANGES))
def test_a_basin_resume_with_an_argument_changed_is_refused(tmp_path, argument):
    path = tmp_path / "basin.ckpt"
    base = _base("basin", argument)
    sweeps.basin(1, **base, checkpoint=path)
    value, named = BASIN_CHANGES[argument]
    kwargs = {**base, argument: value}
    controller = kwargs.pop("controller", 1)
    _refused(lambda: sweeps.basin(controller, **kwargs, checkpoint=path), path, named)


@pytest.mark.parametrize("argument", sorted(MONTECARLO_CHANGES))
def test_a_montecarlo_resume_with_an_argument_changed_is_refused(tmp_path, argument):
    path = tmp_path / "mc.ckpt"
    sweeps.montecarlo(1, **MONTECARLO, checkpoint=path)
    value, named = MONTECARLO_CHANGES[argument]
    kwargs = {**MONTECARLO, argument: value}
    controller = kwargs.pop("controller", 1)
    if argument == "scenario":
        kwargs.pop("t_final")
    _refused(lambda: sweeps.montecarlo(controller, **kwargs, checkpoint=path), path, named)


@pytest.fixture(scope="module")
def noise_checkpoint(tmp_path_factory):
    path = tmp_path_factory.mktemp("noise") / "noise.ckpt"
    result = air.noise_montecarlo("1", **NOISE, checkpoint=path)
    return path, result


@pytest.mark.parametrize("argument", sorted(NOISE_CHANGES))
def test_a_noise_montecarlo_resume_with_an_argument_changed_is_refused(noise_checkpoint, argument):
    path, _ = noise_checkpoint
    value, named = NOISE_CHANGES[argument]
    kwargs = {**NOISE, argument: value}
    controller = kwargs.pop("controller", "1")
    _refused(lambda: air.noise_montecarlo(controller, **kwargs, checkpoint=path), path, named)


@pytest.mark.parametrize("field", sorted(CONDITION_CHANGES))
def test_a_noise_montecarlo_resume_with_a_condition_changed_is_refused(noise_checkpoint, field):
    path, _ = noise_checkpoint
    changed = dataclasses.replace(CONDITIONS, **{field: CONDITION_CHANGES[field]})
    assert dataclasses.asdict(changed) is not None and getattr(changed, field) is not getattr(CONDITIONS, field)
    kwargs = {**NOISE, "conditions": changed}
    _refused(lambda: air.noise_montecarlo("1", **kwargs, checkpoint=path), path, f"conditions.{field}")


@pytest.mark.parametrize("field", ["process_psd", "measurements"])
def test_the_tenth_digit_changes_are_invisible_to_repr(field):
    """Why conditions are compared field by field: the repr the checkpoint used to store."""
    changed = dataclasses.replace(CONDITIONS, **{field: CONDITION_CHANGES[field]})
    assert repr(changed) == repr(CONDITIONS)  # numpy prints 8 digits


# --- what may change: the executor and the progress bar ---------------------------------------------


def test_a_resume_on_an_executor_with_progress_is_accepted_and_runs_nothing(tmp_path, monkeypatch):
    path = tmp_path / "basin.ckpt"
    whole = sweeps.basin(1, **BASIN, checkpoint=path)
    before = path.read_bytes()

    def forbidden(*args, **kwargs):
        raise AssertionError("a complete checkpoint needs no chunk run")

    monkeypatch.setattr(sweeps, "run_chunk", forbidden)
    monkeypatch.setattr(sweeps, "_execute", forbidden)
    with concurrent.futures.ThreadPoolExecutor(2) as pool:
        resumed = sweeps.basin(1, **{**BASIN, "progress": True}, executor=pool, checkpoint=path)
    np.testing.assert_array_equal(resumed.outcome, whole.outcome)
    np.testing.assert_array_equal(resumed.final_state, whole.final_state)
    assert path.read_bytes() == before


def test_without_metrics_dt_does_not_matter_and_a_resume_with_another_is_accepted(tmp_path, monkeypatch):
    """dt spaces the metric runs only: without metrics it changes no answer."""
    path = tmp_path / "mc.ckpt"
    kwargs = {**MONTECARLO, "metrics": False}
    whole = sweeps.montecarlo(1, **kwargs, checkpoint=path)
    monkeypatch.setattr(sweeps, "_execute", lambda *a: pytest.fail("a complete checkpoint needs no chunk run"))
    resumed = sweeps.montecarlo(1, **{**kwargs, "dt": 0.2}, checkpoint=path)
    np.testing.assert_array_equal(resumed.final_state, whole.final_state)


def test_a_noise_resume_on_an_executor_is_accepted_and_runs_nothing(noise_checkpoint, monkeypatch):
    path, whole = noise_checkpoint
    monkeypatch.setattr(air, "_chunk", lambda task: pytest.fail("a complete checkpoint needs no chunk run"))
    with concurrent.futures.ThreadPoolExecutor(2) as pool:
        resumed = air.noise_montecarlo("1", **NOISE, executor=pool, checkpoint=path)
    for key in whole.rms:
        np.testing.assert_array_equal(resumed.rms[key], whole.rms[key])
        np.testing.assert_array_equal(resumed.estimation_rms[key], whole.estimation_rms[key])
    np.testing.assert_array_equal(resumed.outcome, whole.outcome)


def test_the_stored_fingerprint_is_plain_json_with_full_precision_arrays(noise_checkpoint):
    path, _ = noise_checkpoint
    header = json.loads(path.read_text().splitlines()[0])
    conditions = header["fingerprint"]["conditions"]
    assert conditions["type"] == "Conditions" and conditions["estimator"] == "kf"
    covariance = np.array(conditions["measurements"]["covariance"])
    np.testing.assert_array_equal(covariance, np.diag([0.01**2, 0.01**2, 0.005**2]))  # bit for bit
