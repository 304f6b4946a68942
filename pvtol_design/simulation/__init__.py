"""Stage 3, simulation: the closed loop, the fused right-hand side, integrators, runs.

Holds closed_loop (interconnect by names), fast (fused rhs), integrate (RK45), compile_cache
(numba modules on disk), light (runs without python-control), outcome, scenarios, simulate,
and open_air (flights: the sampled flight computer with sensors, an estimator and gusts).
May import: pvtol_design.model, pvtol_design.controllers.
"""
