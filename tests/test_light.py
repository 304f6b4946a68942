"""The quick path (no python-control) gives the full path's numbers bit for bit (issue 9).

`simulation.light` rebuilds a standard loop from the record the full path wrote; the CLI
takes it for simulate, table1 and basin when the record exists. Each check here runs both
paths on the same cache folder and compares exactly.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from pvtol_design.cli.app import main
from pvtol_design.controllers.algorithms import controller_params, make_controller
from pvtol_design.model.params import PVTOLParams
from pvtol_design.simulation import light
from pvtol_design.simulation.simulate import simulate


@pytest.fixture()
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("PVTOL_DESIGN_CACHE_DIR", str(tmp_path))
    return tmp_path


def test_no_record_means_no_quick_path(cache):
    assert light.load_loop(1) is None
    assert light.simulate_light(1, t_final=1.0) is None


@pytest.mark.parametrize("algorithm", [1, 2, 3])
@pytest.mark.parametrize("accelerator", ["numpy", "numba"])
def test_quick_path_equals_full_path_bit_for_bit(cache, algorithm, accelerator):
    params = PVTOLParams(mass=1.3, gravity=9.81, inertia=0.4, arm_length=0.6)
    options = {1: {"poles": (-1, -2, -1.5, -3)}, 2: {"a": 0.2}, 3: {"c": 0.05}}[algorithm]
    full = simulate(make_controller(algorithm, params=params, **options), params=params, t_final=20.0,
                    accelerator=accelerator)
    quick = light.simulate_light(algorithm, params=params, controller=controller_params(algorithm, params=params, **options),
                                 t_final=20.0, accelerator=accelerator)
    assert quick is not None
    np.testing.assert_array_equal(quick.t, full.t)
    np.testing.assert_array_equal(quick.outputs, full.outputs)
    assert (quick.status, quick.t_end, quick.params) == (full.status, full.t_end, dict(full.params))


def test_controller_params_are_the_blocks_params():
    for algorithm, options in ((1, {"poles": (-1, -1, -2, -2)}), (2, {"b": 0.5, "kp": 2.0}), (3, {"x_weight": 0.02})):
        block = make_controller(algorithm, **options)
        assert controller_params(algorithm, **options) == dict(block.params)
    with pytest.raises(ValueError, match="does not apply"):
        controller_params(1, c=0.3)


def test_simulate_cli_json_is_the_same_on_both_paths(cache, capsys):
    argv = ["simulate", "--algorithm", "3", "--t-final", "50", "--json", "--accelerator", "numpy"]
    assert main(argv) == 0  # empty cache: the full path, which writes the record
    first = json.loads(capsys.readouterr().out)
    assert list(cache.glob("recipe_alg3_*.json"))
    assert main(argv) == 0  # the quick path
    assert json.loads(capsys.readouterr().out) == first


def test_table1_cli_is_the_same_on_both_paths(cache, capsys):
    assert main(["table1", "--fast", "--json"]) == 0  # full path (records the three loops)
    first = capsys.readouterr().out
    assert len(list(cache.glob("recipe_alg*_*.json"))) == 3
    assert main(["table1", "--fast", "--json"]) == 0
    assert capsys.readouterr().out == first


def test_basin_cli_is_the_same_on_both_paths(cache, capsys):
    argv = ["basin", "--algorithm", "1", "--grid", "4x3", "--t-final", "5", "--json", "--accelerator", "numpy"]
    runs = []
    for _ in range(2):  # the first builds the blocks and records the loop, the second does not
        assert main(argv) == 0
        result = json.loads(capsys.readouterr().out)
        result.pop("timing")
        runs.append(result)
        assert list(cache.glob("recipe_alg1_*.json"))
    assert runs[0] == runs[1]


def test_a_corrupted_record_falls_back_to_the_full_path(cache, capsys):
    simulate(algorithm=1, t_final=1.0, accelerator="numpy")
    (record,) = cache.glob("recipe_alg1_*.json")
    record.write_text("{not json")
    assert light.load_loop(1) is None
    assert main(["simulate", "--algorithm", "1", "--t-final", "1", "--accelerator", "numpy", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["status"] == "ok"


@pytest.mark.parametrize("theta_bound", [np.pi, 1.0, np.inf])
@pytest.mark.parametrize("accelerator", ["numpy", "numba"])
def test_a_tumbling_run_is_the_same_on_both_paths_bit_for_bit(cache, accelerator, theta_bound):
    """Algorithm 1 from x(0) = 10 m turns past |theta| = pi (or 1 rad) and stops there, on both
    paths alike; with the bound off both run on to the state bound."""
    x0 = (10.0, 0.0, 1.0, 0.0, 0.0, 0.0)
    full = simulate(algorithm=1, x0=x0, accelerator=accelerator, theta_bound=theta_bound)
    quick = light.simulate_light(1, x0=x0, accelerator=accelerator, theta_bound=theta_bound)
    assert quick is not None and full.status == "diverged"
    assert ("tumbled" in full.message) == bool(np.isfinite(theta_bound))
    np.testing.assert_array_equal(quick.t, full.t)
    np.testing.assert_array_equal(quick.outputs, full.outputs)
    assert (quick.status, quick.t_end, quick.message) == (full.status, full.t_end, full.message)


def test_simulate_cli_json_of_a_tumble_is_the_same_on_both_paths(cache, capsys):
    argv = ["simulate", "--algorithm", "1", "--x0", "10,0,1,0,0,0", "--json", "--accelerator", "numpy"]
    assert main(argv) == 0  # empty cache: the full path, which writes the record
    first = json.loads(capsys.readouterr().out)
    assert first["status"] == "diverged" and first["message"].startswith("tumbled at t = ")
    assert main(argv) == 0  # the quick path
    assert json.loads(capsys.readouterr().out) == first
