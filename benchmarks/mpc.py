"""Benchmark of the MPC controllers (issue 18 item 6): the cost of one step.

Run by hand (not a test)::

    python benchmarks/mpc.py [--quick]

The problem: Algorithm 3's climb (x0 = 0.4, 0.1, 0.3, 0.2, 0.1, 0.5; y_d = 20), thrust
F <= 1.5 N, |gamma| <= 10 deg, N = 20, Ts = 0.05 s, the paper's vehicle. Each controller flies
it in closed loop on the nonlinear plant (RK4, 4 steps per period) for --steps periods; the
medians are over all its steps (the first, cold step apart), repeated and interleaved
(A, B, C, then A, B, C). Baseline in the same run: python-control's own
`create_mpc_iosystem` on the same discrete model, cost, end cost and input polygon: one step
of its block is its output and its update, each a `compute_trajectory` (scipy SLSQP),
warm-started as the block does, timed on the first --pc-steps states of the DAQP flight.
"""

from __future__ import annotations

import argparse
import math
import statistics
import time

import numpy as np


def _plant(params):
    from pvtol_design.model import generated, numeric

    p = numeric.open_air_param_vector(params, 0.0)

    def rhs(s, u):
        return np.asarray(generated.open_air_rhs(0.0, s, (u[0], u[1], 0.0, 0.0, 0.0), p), dtype=float)

    def step(s, u, h, n=4):
        dt = h / n
        for _ in range(n):
            k1 = rhs(s, u)
            k2 = rhs(s + dt / 2 * k1, u)
            k3 = rhs(s + dt / 2 * k2, u)
            k4 = rhs(s + dt * k3, u)
            s = s + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        return s

    return step


def _fly(controller, step, x0, y_d, ts, steps):
    """Per-step solve times [s] (cold first step dropped) and the states at the samples."""
    x, previous, times, states = np.array(x0, dtype=float), None, [], []
    for _ in range(steps):
        states.append(x)
        start = time.perf_counter()
        u = controller.command(x, y_d, previous)
        times.append(time.perf_counter() - start)
        previous = u
        x = step(x, u, ts)
    return times[1:], times[0], np.array(states)


def _python_control_steps(design, states, y_d, count):
    import control as ct
    import control.optimal as obc

    from pvtol_design.controllers.mpc import input_halfplanes

    plant = ct.ss(design.a, design.b, np.eye(6), np.zeros((6, 2)), dt=design.sample_time)
    g, h = input_halfplanes(design)
    ocp = obc.OptimalControlProblem(
        plant, np.arange(design.horizon + 1) * design.sample_time, obc.quadratic_cost(plant, design.q, design.r),
        trajectory_constraints=[obc.input_poly_constraint(plant, g, h)],
        terminal_cost=obc.quadratic_cost(plant, design.p, np.zeros((2, 2))))
    block = ocp.create_mpc_iosystem()
    memory = np.zeros(block.nstates)
    times = []
    for s in states[:count]:
        z = s - np.array([0.0, 0.0, y_d, 0.0, 0.0, 0.0])
        start = time.perf_counter()
        block.output(0.0, memory, z)
        memory = block.dynamics(0.0, memory, z)
        times.append(time.perf_counter() - start)
    return times


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="2 repeats and 3 python-control steps")
    parser.add_argument("--steps", type=int, default=200, help="closed-loop periods per flight")
    parser.add_argument("--pc-steps", type=int, default=5, help="python-control MPC steps timed")
    args = parser.parse_args()

    from pvtol_design.controllers.ltv_mpc import LTVMPC
    from pvtol_design.controllers.mpc import LinearMPC, MPCLimits, mpc_design
    from pvtol_design.controllers.nmpc import NMPC
    from pvtol_design.model.params import PVTOLParams

    params, x0, y_d, ts = PVTOLParams(), [0.4, 0.1, 0.3, 0.2, 0.1, 0.5], 20.0, 0.05
    design = mpc_design(params, sample_time=ts, horizon=20,
                        limits=MPCLimits(thrust_max=1.5, gimbal_max=math.radians(10)))
    step = _plant(params)
    makers = {
        "linear MPC, DAQP": lambda: LinearMPC(design),
        "linear MPC, OSQP": lambda: LinearMPC(design, solver="osqp"),
        "LTV MPC (relinearized), DAQP": lambda: LTVMPC(design),
        "nonlinear MPC, IPOPT": lambda: NMPC(design),
    }
    repeats = 2 if args.quick else 3
    warm: dict[str, list[float]] = {name: [] for name in makers}
    cold: dict[str, list[float]] = {name: [] for name in makers}
    states = None
    for _ in range(repeats):
        for name, make in makers.items():
            times, first, flown = _fly(make(), step, x0, y_d, ts, args.steps)
            warm[name] += times
            cold[name].append(first)
            if states is None:
                states = flown
    pc = _python_control_steps(design, states, y_d, 3 if args.quick else args.pc_steps)
    base = statistics.median(pc)
    print(f"MPC step, N = 20, Ts = 0.05 s, F <= 1.5 N, |gamma| <= 10 deg; {args.steps} closed-loop steps x {repeats}")
    print(f"{'controller':<44} {'median [ms]':>12} {'max [ms]':>10} {'first [ms]':>11} {'speed-up':>10}")
    print(f"{'python-control create_mpc_iosystem (baseline)':<44} {1e3 * base:>12.4g} {1e3 * max(pc):>10.4g} "
          f"{'':>11} {'1x':>10}")
    for name in makers:
        median = statistics.median(warm[name])
        print(f"{name:<44} {1e3 * median:>12.4g} {1e3 * max(warm[name]):>10.4g} "
              f"{1e3 * statistics.median(cold[name]):>11.4g} {base / median:>9.4g}x")


if __name__ == "__main__":
    main()
