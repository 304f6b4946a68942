"""Does the LTV MPC win? (issue 18 item 2: "an LTV variant ... if measurement shows it wins").

`controllers.ltv_mpc.LTVMPC` relinearizes about its predicted trajectory each sample (one QP).
This flies Algorithm 3's climb (x0 = 0.4, 0.1, 0.3, 0.2, 0.1, 0.5, y_d = 20) within F <= 1.5 N,
|gamma| <= 10 deg beside the package's linear MPC and NMPC (same Ts, N, Q, R, soft tilt), the
plant integrated by DOP853 between samples, and prints per controller: the closed-loop cost
sum z'Qz + v'Rv Ts, when every state settled within 1e-3 of hover, peak |theta|, and the
median time per step.

    python benchmarks/ltv_mpc.py [--t-final 80]
"""

from __future__ import annotations

import argparse
import math
import statistics
import time

import numpy as np
from scipy.integrate import solve_ivp

from pvtol_design.controllers.ltv_mpc import LTVMPC
from pvtol_design.controllers.mpc import LinearMPC, MPCLimits, mpc_design
from pvtol_design.model import generated, numeric
from pvtol_design.model.params import PVTOLParams

X0, Y_D = np.array([0.4, 0.1, 0.3, 0.2, 0.1, 0.5]), 20.0


def fly(controller, design, t_final):
    p = numeric.open_air_param_vector(design.params, 0.0)
    x, previous, cost, times, states = X0.copy(), None, 0.0, [], []
    ref = np.array([0, 0, Y_D, 0, 0, 0.0])
    mg = design.params.mass * design.params.gravity
    for _ in range(int(round(t_final / design.sample_time))):
        start = time.perf_counter()
        u = controller.command(x, Y_D, previous)
        times.append(time.perf_counter() - start)
        z, v = x - ref, u - [mg, 0.0]
        cost += (z @ design.q @ z + v @ design.r @ v) * design.sample_time
        states.append(x)
        previous = u
        x = solve_ivp(lambda t, s, u=u: np.asarray(generated.open_air_rhs(t, s, (u[0], u[1], 0.0, 0.0, 0.0), p), dtype=float),
                      (0.0, design.sample_time), x, method="DOP853", rtol=1e-10, atol=1e-12).y[:, -1]
    err = np.abs(np.array(states) - ref).max(axis=1)
    outside = np.flatnonzero(err > 1e-3)
    settled = (
        math.nan
        if outside.size and outside[-1] == err.size - 1
        else design.sample_time * (outside[-1] + 1 if outside.size else 0)
    )
    return cost, settled, float(np.abs(np.array(states)[:, 4]).max()), statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--t-final", type=float, default=80.0)
    args = parser.parse_args()
    limits = MPCLimits(thrust_max=1.5, gimbal_max=math.radians(10), theta_max=0.3)
    design = mpc_design(PVTOLParams(), sample_time=0.05, horizon=20, limits=limits)
    controllers = {"linear MPC (DAQP)": LinearMPC(design), "LTV MPC (relinearized)": LTVMPC(design)}
    try:
        from pvtol_design.controllers.nmpc import NMPC

        controllers["NMPC (IPOPT)"] = NMPC(design)
    except ImportError:
        pass
    print(f"climb x0 = {X0.tolist()}, y_d = {Y_D:g}, F <= 1.5 N, |gamma| <= 10 deg, Ts 0.05 s, N 20, "
          f"{args.t_final:g} s")
    print(f"{'controller':22s} {'cost':>10s} {'settled [s]':>12s} {'peak |theta|':>13s} {'ms/step':>9s}")
    for name, controller in controllers.items():
        cost, settled, peak, per_step = fly(controller, design, args.t_final)
        print(f"{name:22s} {cost:10.4g} {settled:12.4g} {peak:13.3g} {per_step * 1e3:9.3g}")


if __name__ == "__main__":
    main()
