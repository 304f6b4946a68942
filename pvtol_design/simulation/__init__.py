"""Stage 3, simulation: the closed loop, the fused right-hand side, integrators, runs.

Holds closed_loop (interconnect by names), fast (fused rhs), integrate (RK45), compile_cache
(numba modules on disk), scenarios, simulate.
May import: pvtol_design.model, pvtol_design.controllers.
"""
