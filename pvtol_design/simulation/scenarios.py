"""The paper's simulation scenarios (initial state, reference, duration), by name.

Values typed from sections 2.1.1, 2.2.1 and 2.3.1 of the paper.
"""

from __future__ import annotations

from dataclasses import dataclass

from pvtol_design.controllers.names import ALGORITHMS, CONTROLLERS, LQR, MPC, NMPC, parse_algorithm  # noqa: F401 (re-exported)
from pvtol_design.model.params import STATES, check_finite, check_positive


@dataclass(frozen=True)
class Scenario:
    """One simulation set-up: initial state, altitude reference and duration.

    Parameters
    ----------
    name : str
        Identifier, e.g. ``"paper-alg1"``.
    algorithm : int, str or None
        The algorithm the scenario was written for (1, 2, 3, or ``"lqr"``), or None.
    x0 : tuple of 6 floats
        Initial state in `params.STATES` order: x [m], xdot [m/s], y [m], ydot [m/s],
        theta [rad], thetadot [rad/s].
    y_d : float
        Desired altitude [m].
    t_final : float
        Duration [s], > 0.

    Examples
    --------
    >>> paper_scenario(1).x0
    (0.1, 0.2, 0.1, 0.2, 0.1, 0.12)
    >>> dict(zip(STATES, paper_scenario(3).x0))["y"]
    0.3
    """

    name: str
    algorithm: int | str | None
    x0: tuple[float, ...]
    y_d: float
    t_final: float

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise TypeError(f"scenario name must be a non-empty string, got {self.name!r}")
        if self.algorithm is not None:
            object.__setattr__(self, "algorithm", parse_algorithm(self.algorithm))
        try:
            x0 = tuple(self.x0)
        except TypeError:
            raise TypeError(f"x0 must be a sequence of {len(STATES)} numbers, got {self.x0!r}") from None
        if len(x0) != len(STATES):
            raise ValueError(
                f"x0 must have {len(STATES)} entries ({', '.join(STATES)}), got {len(x0)}"
            )
        object.__setattr__(self, "x0", tuple(check_finite(f"x0[{s}]", v) for s, v in zip(STATES, x0, strict=False)))
        object.__setattr__(self, "y_d", check_finite("y_d", self.y_d))
        object.__setattr__(self, "t_final", check_positive("t_final", self.t_final))

    def initial_state(self) -> dict[str, float]:
        """x0 by state name."""
        return dict(zip(STATES, self.x0, strict=False))


def _state(x, xdot, y, ydot, theta, thetadot) -> tuple[float, ...]:
    return (x, xdot, y, ydot, theta, thetadot)


#: The scenarios of sections 2.1.1, 2.2.1 and 2.3.1 (Figs 3-8), by name.
PAPER_SCENARIOS: dict[str, Scenario] = {
    "paper-alg1": Scenario(
        "paper-alg1", 1, _state(x=0.1, xdot=0.2, y=0.1, ydot=0.2, theta=0.1, thetadot=0.12),
        y_d=1.0, t_final=30.0,
    ),
    "paper-alg2": Scenario(
        "paper-alg2", 2, _state(x=0.4, xdot=0.1, y=0.03, ydot=0.02, theta=0.1, thetadot=0.5),
        y_d=20.0, t_final=1000.0,
    ),
    "paper-alg3": Scenario(
        "paper-alg3", 3, _state(x=0.4, xdot=0.1, y=0.3, ydot=0.2, theta=0.1, thetadot=0.5),
        y_d=20.0, t_final=1500.0,
    ),
}


#: Scenarios beyond the paper's, by name. ``"lqr-paper-alg1"``, ``"mpc-paper-alg1"``,
#: ``"nmpc-paper-alg1"``: the LQR and the MPCs (not in the paper) from Algorithm 1's initial
#: state, reference and duration (sec 2.1.1).
OTHER_SCENARIOS: dict[str, Scenario] = {
    f"{name}-paper-alg1": Scenario(
        f"{name}-paper-alg1", name, PAPER_SCENARIOS["paper-alg1"].x0,
        y_d=PAPER_SCENARIOS["paper-alg1"].y_d, t_final=PAPER_SCENARIOS["paper-alg1"].t_final,
    )
    for name in (LQR, MPC, NMPC)
}


def paper_scenario(algorithm: int | str) -> Scenario:
    """The paper's scenario for Algorithm 1, 2 or 3 (``"paper-alg<N>"``).

    For ``"lqr"``, ``"mpc"`` and ``"nmpc"`` (not in the paper): ``"<name>-paper-alg1"``,
    Algorithm 1's initial state, y_d and duration.

    Examples
    --------
    >>> from pvtol_design import paper_scenario
    >>> scenario = paper_scenario(1)                 # sec 2.1.1
    >>> scenario.name, scenario.x0, scenario.y_d, scenario.t_final
    ('paper-alg1', (0.1, 0.2, 0.1, 0.2, 0.1, 0.12), 1.0, 30.0)
    >>> paper_scenario(3).t_final                    # sec 2.3.1
    1500.0
    """
    algorithm = parse_algorithm(algorithm)
    if isinstance(algorithm, str):
        return OTHER_SCENARIOS[f"{algorithm}-paper-alg1"]
    return PAPER_SCENARIOS[f"paper-alg{algorithm}"]


def get_scenario(name: str) -> Scenario:
    """A scenario of `PAPER_SCENARIOS` (or `OTHER_SCENARIOS`) by name; ValueError listing the names otherwise."""
    for table in (PAPER_SCENARIOS, OTHER_SCENARIOS):
        try:
            return table[name]
        except (KeyError, TypeError):
            continue
    names = ", ".join(list(PAPER_SCENARIOS) + list(OTHER_SCENARIOS))
    raise ValueError(f"unknown scenario {name!r}; choose one of {names}")
