"""The controllers by name: the paper's three algorithms and the LQR (a light module, no control import)."""

from __future__ import annotations

from numbers import Real


#: The paper's control algorithms (sections 2.1, 2.2, 2.3).
ALGORITHMS: tuple[int, ...] = (1, 2, 3)
#: The LQR controller on the hover linearization (`pvtol_design.controllers.lqr`), not the paper's.
LQR: str = "lqr"
#: The model predictive controllers (`pvtol_design.controllers.mpc`, `.nmpc`), sampled at their Ts.
MPC: str = "mpc"
NMPC: str = "nmpc"
MPC_CONTROLLERS: tuple[str, ...] = (MPC, NMPC)
#: Every controller `controllers.make_controller` builds: the paper's three, the LQR, the MPCs.
CONTROLLERS: tuple[int | str, ...] = ALGORITHMS + (LQR, MPC, NMPC)


def parse_algorithm(algorithm: object) -> int | str:
    """1, 2 or 3 from an int or a string such as ``"2"``, or ``"lqr"``, ``"mpc"``, ``"nmpc"``
    (any case); ValueError otherwise."""
    valid = ", ".join(str(a) for a in CONTROLLERS)
    if isinstance(algorithm, str):
        if algorithm.strip() in {str(a) for a in ALGORITHMS}:
            return int(algorithm.strip())
        if algorithm.strip().lower() in (LQR, MPC, NMPC):
            return algorithm.strip().lower()
    elif not isinstance(algorithm, bool) and isinstance(algorithm, Real) and algorithm in ALGORITHMS:
        return int(algorithm)
    raise ValueError(f"algorithm must be one of {valid}, got {algorithm!r}")


def mpc_info(block: object):
    """The `pvtol_design.controllers.mpc.MPCInfo` of a block made by `make_mpc_controller`
    (kind, design, solver), or None for another block (no import of the MPC machinery)."""
    info = getattr(block, "pvtol_mpc", None)
    return info if getattr(info, "kind", None) in MPC_CONTROLLERS else None
