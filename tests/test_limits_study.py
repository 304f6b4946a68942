"""Issue 18 item 7: Algorithm 3's climb within F <= 1.5 N and |gamma| <= 10 deg."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pvtol_design.analysis.limits_study import limited_runs


@pytest.mark.slow
def test_the_paper_controllers_fail_within_the_limits_and_the_mpc_converges():
    """The issue's finding: Algorithm 1 and the LQR tumble (theta -> pi), Algorithms 2 and 3
    are still 16 m and 148 m off after 300 s; the MPC, which knows the limits, settles and is
    never clipped by the actuator (it spends time at the limits instead)."""
    rows = {r.controller: r for r in limited_runs(controllers=(1, 2, 3, "lqr", "mpc"))}
    for label in ("Algorithm 1", "LQR"):
        assert rows[label].status == "diverged" and rows[label].theta_peak > math.pi - 0.1
    assert rows["Algorithm 2"].final_position_error == pytest.approx(16.1, abs=0.1)
    assert rows["Algorithm 3"].final_position_error == pytest.approx(148, abs=1)
    mpc = rows["MPC"]
    assert mpc.status == "ok" and mpc.settled_at < 100 and mpc.final_position_error < 1e-6
    assert mpc.clipped_fraction == 0.0 and mpc.at_limit_fraction > 0.01


def test_settling_time_and_limit_shares_are_read_from_the_run():
    """A short MPC climb: the row's figures recomputed from the response by hand."""
    from pvtol_design.analysis import limits_study
    from pvtol_design.model.actuator import ActuatorSpec
    from pvtol_design.simulation.simulate import simulate

    row = limited_runs(controllers=("mpc",), t_final=60.0)[0]
    block = limits_study._block("mpc", limits_study.PVTOLParams(), 1.5, math.radians(10), None)
    r = simulate(block, x0=limits_study.CLIMB[0], y_d=20.0, t_final=60.0, dt=0.05,
                 actuator=ActuatorSpec.from_degrees(thrust_max=1.5, gimbal_max_deg=10))
    error = np.abs(r.states - np.array([[0], [0], [20], [0], [0], [0]])).max(axis=0)
    last_out = np.flatnonzero(error > 1e-3)[-1]
    assert row.settled_at == pytest.approx(r.t[last_out + 1]) and 30 < row.settled_at < 60
    at = np.mean((r.signal("F") >= 1.5 * (1 - 1e-6)) | ((np.abs(r.signal("gamma")) >= math.radians(10) * (1 - 1e-6))
                                                      & (r.signal("F") > 1e-6)))
    assert row.at_limit_fraction == pytest.approx(at) and row.at_limit_fraction > 0.01
