"""Figures of simulated responses, like Figs 3-8 of the paper; nothing is shown.

Every function returns a `matplotlib.figure.Figure` built without pyplot (no global figure
registry, so nothing leaks and no GUI backend is needed); `save_figure` writes one to PNG or
PDF atomically.

- `plot_states`: x, y, theta against time (Figs 3, 5, 7 for Algorithms 1, 2, 3).
- `plot_inputs`: tau, f against time (Figs 4, 6, 8).
- `plot_response`: both side by side, optionally with the thrust magnitude F and the gimbal
  angle gamma (eqs 4-6).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Sequence

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure, SubFigure

from pvtol_design.outputs.files import atomic_open
from pvtol_design.analysis.metrics import response_set_point, response_signal

__all__ = ["plot_states", "plot_inputs", "plot_response", "save_figure", "paper_figures"]

#: Axis labels: the paper's symbols, units-free as in its figures.
SIGNAL_LABELS: dict[str, str] = {
    "x": "$x$",
    "xdot": r"$\dot{x}$",
    "y": "$y$",
    "ydot": r"$\dot{y}$",
    "theta": r"$\theta$",
    "thetadot": r"$\dot{\theta}$",
    "f": "$f$",
    "tau": r"$\tau$",
    "F": "$F$",
    "gamma": r"$\gamma$",
}

#: Paper section of each algorithm's simulation.
_PAPER_SECTIONS = {1: "2.1.1", 2: "2.2.1", 3: "2.3.1"}
_SAVE_FORMATS = {".png": "png", ".pdf": "pdf"}


def paper_figures(response: Any) -> tuple[int, int] | None:
    """Figure numbers (states, inputs) of the paper that `response` reproduces, if any.

    A response reproduces a paper figure when its ``scenario`` attribute is one of the
    paper's scenarios (same algorithm, initial state and set-point as
    `pvtol_design.simulation.scenarios.paper_scenario`): Algorithm k gives Figs 2k + 1 and 2k + 2.
    The final time may be shorter than the paper's (a fast run shows the start of the
    figure). Returns None for anything else.
    """
    scenario = getattr(response, "scenario", None)
    algorithm = getattr(scenario, "algorithm", None)
    if algorithm not in _PAPER_SECTIONS:
        return None
    try:
        from pvtol_design.simulation.scenarios import paper_scenario

        paper = paper_scenario(algorithm)
    except (ImportError, ValueError, TypeError):
        return None
    try:
        same = np.array_equal(
            np.asarray(scenario.x0, dtype=float), np.asarray(paper.x0, dtype=float)
        ) and float(scenario.y_d) == float(paper.y_d)
    except (AttributeError, TypeError, ValueError):
        return None
    return (2 * algorithm + 1, 2 * algorithm + 2) if same else None


def _caption(response: Any, what: str, which: int) -> str:
    """Figure title: the signals shown, the paper figure it corresponds to, the run status."""
    figures = paper_figures(response)
    if figures is None:
        title = what
    else:
        algorithm = response.scenario.algorithm
        title = (
            f"Algorithm {algorithm}, paper scenario (sec {_PAPER_SECTIONS[algorithm]}):\n"
            f"{what} (cf. Fig. {figures[which]})"
        )
    status = getattr(response, "status", "ok")
    if status not in (None, "ok"):
        t_end = getattr(response, "t_end", None)
        when = f" at t = {t_end:.4g} s" if isinstance(t_end, (int, float)) else ""
        title += f"\n[run {status}{when}]"
    return title


def _axes_for(ax: Any, n: int, parent: Figure | SubFigure | None) -> list[Axes]:
    """Axes to draw n signals on: new stacked axes, one given Axes (shared), or n given Axes."""
    if ax is None:
        axes = parent.subplots(n, 1, sharex=True, squeeze=False)[:, 0]
        return list(axes)
    if isinstance(ax, Axes):
        return [ax] * n
    axes = list(np.ravel(np.asarray(ax, dtype=object)))
    if len(axes) != n or not all(isinstance(a, Axes) for a in axes):
        raise ValueError(
            f"ax must be one Axes or a sequence of {n} Axes, got {len(axes)} object(s)"
        )
    return axes


def _check_signals(signals: Any, response: Any) -> tuple[str, ...]:
    if isinstance(signals, str):
        raise TypeError(f"signals must be a sequence of names, not the string {signals!r}")
    signals = tuple(signals)
    if not signals:
        raise ValueError("signals must name at least one signal")
    labels = list(getattr(response, "output_labels", None) or [])
    missing = [s for s in signals if s not in labels]
    if missing:
        raise ValueError(f"response has no output named {missing[0]!r} (outputs: {labels})")
    return signals


def _draw(response: Any, signals: tuple[str, ...], axes: list[Axes], *, reference: bool) -> None:
    """One line per signal, labelled by name; y also gets its set-point y_d dashed."""
    t = np.asarray(response.time, dtype=float)
    shared = len(set(map(id, axes))) == 1
    for name, ax in zip(signals, axes):
        ax.plot(t, response_signal(response, name), label=name)
        if reference and name == "y":
            y_d = response_set_point(response)
            if y_d is not None:
                ax.axhline(y_d, linestyle="--", color="0.5", linewidth=1.0, label="y_d")
        if not shared:
            ax.set_ylabel(SIGNAL_LABELS.get(name, name))
        ax.grid(True, alpha=0.3)
    if shared:
        handles, names = axes[0].get_legend_handles_labels()
        axes[0].legend(handles, [SIGNAL_LABELS.get(n, n) for n in names])
    axes[-1].set_xlabel("time [s]")


def _figure_of(axes: list[Axes]) -> Figure:
    """The top-level Figure holding the axes (not a SubFigure)."""
    fig = axes[0].figure
    return fig.figure if isinstance(fig, SubFigure) else fig


def _plot(
    response: Any,
    signals: Any,
    ax: Any,
    *,
    what: str,
    which: int,
    reference: bool,
    parent: Figure | SubFigure | None = None,
) -> Figure:
    signals = _check_signals(signals, response)
    if ax is None and parent is None:
        parent = Figure(figsize=(7.0, 1.0 + 2.0 * len(signals)), layout="constrained")
    axes = _axes_for(ax, len(signals), parent)
    _draw(response, signals, axes, reference=reference)
    title = _caption(response, f"{what} {', '.join(signals)}", which)
    if ax is None:
        parent.suptitle(title)
    else:
        axes[0].set_title(title)
    return _figure_of(axes)


def plot_states(
    response: Any, *, signals: Sequence[str] = ("x", "y", "theta"), ax: Any = None
) -> Figure:
    """Plot states against time, like Figs 3, 5 and 7 ("Evolution of states x, y, theta").

    Parameters
    ----------
    response : PVTOLResponse or control.TimeResponseData
        A simulation with named outputs (``response.time``, ``response.outputs``,
        ``response.output_labels``).
    signals : sequence of str
        Output names to plot, one stacked axes each (default x, y, theta).
    ax : matplotlib Axes or sequence of Axes, optional
        Draw on these instead of a new figure: one Axes (all signals on it, with a legend)
        or one Axes per signal.

    Returns
    -------
    matplotlib.figure.Figure
        The new figure, or the figure that holds `ax`. One line per signal with its name
        as label; y also gets the set-point y_d as a dashed line labelled ``y_d`` when the
        response records it. Time in s on the x axis.

    Notes
    -----
    When the response comes from one of the paper's scenarios (its ``scenario``, see
    `paper_figures`) the title cites the figure (Fig. 3, 5 or 7). A run that stopped
    early (``status`` not "ok") says so in the title.
    """
    return _plot(response, signals, ax, what="evolution of", which=0, reference=True)


def plot_inputs(
    response: Any, *, signals: Sequence[str] = ("tau", "f"), ax: Any = None
) -> Figure:
    """Plot the control inputs against time, like Figs 4, 6 and 8 ("Control inputs tau, f").

    Parameters
    ----------
    response : PVTOLResponse or control.TimeResponseData
        A simulation with named outputs.
    signals : sequence of str
        Output names to plot (default tau, f; F and gamma, eqs 4-6, are also outputs).
    ax : matplotlib Axes or sequence of Axes, optional
        As in `plot_states`.

    Returns
    -------
    matplotlib.figure.Figure
        As in `plot_states`; the title cites Fig. 4, 6 or 8 for a paper scenario.
    """
    return _plot(response, signals, ax, what="control inputs", which=1, reference=False)


def plot_response(response: Any, *, thrust: bool = False) -> Figure:
    """States x, y, theta (left) and inputs tau, f (right) of one run in one figure.

    Parameters
    ----------
    response : PVTOLResponse or control.TimeResponseData
        A simulation with named outputs.
    thrust : bool
        Also plot the thrust magnitude F and gimbal angle gamma (eqs 4-6) on the right.

    Returns
    -------
    matplotlib.figure.Figure
        Two subfigures (``fig.subfigs``): the states as `plot_states` and the inputs as
        `plot_inputs`, each titled as those are (Figs 3/4, 5/6 or 7/8 for a paper
        scenario).
    """
    if not isinstance(thrust, bool):
        raise TypeError(f"thrust must be a bool, got {thrust!r}")
    inputs = ("tau", "f", "F", "gamma") if thrust else ("tau", "f")
    fig = Figure(figsize=(12.0, 7.0), layout="constrained")
    left, right = fig.subfigures(1, 2)
    _plot(response, ("x", "y", "theta"), None, what="evolution of", which=0,
          reference=True, parent=left)
    _plot(response, inputs, None, what="control inputs", which=1, reference=False, parent=right)
    return fig


def save_figure(fig: Figure, path: str | os.PathLike) -> Path:
    """Write `fig` to `path` as PNG or PDF (by extension), atomically.

    The figure is rendered into a temporary file in the destination directory, which is
    then renamed over `path` (``os.replace``): a failed save leaves no file behind and never
    replaces an existing file with a partial one.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        The figure.
    path : str or os.PathLike
        Destination; its extension (``.png`` or ``.pdf``, any case) picks the format.

    Returns
    -------
    pathlib.Path
        `path`.

    Raises
    ------
    ValueError
        For another extension.
    TypeError
        If `fig` is not a matplotlib Figure.
    FileNotFoundError
        If the destination directory does not exist.
    """
    if not isinstance(fig, Figure):
        raise TypeError(f"fig must be a matplotlib Figure, got {type(fig).__name__}")
    path = Path(path)
    fmt = _SAVE_FORMATS.get(path.suffix.lower())
    if fmt is None:
        raise ValueError(
            f"cannot save a figure as {path.suffix or 'a file without extension'!r}: "
            "use .png or .pdf"
        )
    directory = path.parent
    if not directory.is_dir():
        raise FileNotFoundError(f"directory {str(directory)!r} does not exist")
    with atomic_open(path, "wb") as handle:
        fig.savefig(handle, format=fmt)
    return path
