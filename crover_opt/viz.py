"""Figures: maps, Gaussian-mixture ellipses, robots (the style of the paper's Fig. 6).

Importing this module leaves matplotlib's backend alone (in Jupyter, inline figures keep
showing).  The ``draw_*`` functions draw into any ``Axes``; the ``plot_*`` functions that
write a file make their own :class:`matplotlib.figure.Figure` on an Agg canvas, which works
headless and under any backend, and never open a window.
"""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Ellipse, Patch
from matplotlib.patches import Polygon as PolygonPatch

from .guidance import plan_estimate

__all__ = ["save_figure", "draw_obstacles", "draw_gmm", "draw_scenario", "plot_scenarios",
           "plot_macro_rollout", "draw_run", "plot_run", "new_figure", "stop_phrase",
           "run_summary"]

OBSTACLE_COLOR = "0.6"
START_COLOR = "tab:blue"
END_COLOR = "tab:red"
TARGET_COLOR = "tab:green"
SNAPSHOT_CMAP = "viridis"


def new_figure(figsize=(7.5, 6)) -> Figure:
    """A figure on its own Agg canvas (not registered with pyplot: no window, no leak)."""
    fig = Figure(figsize=figsize)
    FigureCanvasAgg(fig)
    return fig


def map_axes(ax, bounds) -> None:
    """Limits ``(xmin, xmax, ymin, ymax)``, equal aspect and axis labels in metres."""
    xmin, xmax, ymin, ymax = bounds
    ax.set_xlim(xmin, xmax)
    ax.set_ylim(ymin, ymax)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")


def _cmap(name: str = SNAPSHOT_CMAP):
    return matplotlib.colormaps[name]


def draw_obstacles(ax, obstacles, *, show_pieces: bool = False) -> None:
    for obstacle in obstacles:
        ax.add_patch(PolygonPatch(obstacle.vertices, closed=True, facecolor=OBSTACLE_COLOR,
                                  edgecolor="0.25", linewidth=0.8, zorder=2))
        if show_pieces and not obstacle.is_convex:
            for piece in obstacle.convex_pieces:
                ax.add_patch(PolygonPatch(piece.vertices, closed=True, fill=False,
                                          edgecolor="0.4", linewidth=0.4, linestyle=":",
                                          zorder=3))


def draw_gmm(ax, gmm, *, color: str = "tab:blue", n_std: float = 2.0, alpha: float = 0.25,
             min_weight: float = 1e-3, fill: bool = True, zorder: float = 1) -> None:
    """Ellipses at ``n_std`` standard deviations, opacity growing with the weight
    (``fill`` False: outlines only, e.g. for a whole GC set), drawn at ``zorder`` (1:
    under the paths and markers)."""
    wmax = float(np.max(gmm.weights))
    for w, mean, cov in zip(gmm.weights, gmm.means, gmm.covariances, strict=True):
        if w < min_weight:
            continue
        vals, vecs = np.linalg.eigh(cov)
        angle = np.degrees(np.arctan2(vecs[1, 1], vecs[0, 1]))
        width, height = 2 * n_std * np.sqrt(vals[::-1])
        ax.add_patch(Ellipse(mean, width, height, angle=angle,
                             facecolor=color if fill else "none", edgecolor=color,
                             linewidth=1.0 if fill else 0.5,
                             alpha=alpha * (0.3 + 0.7 * w / wmax), zorder=zorder))


def draw_scenario(ax, scenario, *, show_start: bool = True) -> None:
    """Workspace, obstacles, initial and target mixtures and start positions."""
    draw_obstacles(ax, scenario.obstacles, show_pieces=True)
    if scenario.swarm.initial is not None:
        draw_gmm(ax, scenario.swarm.initial, color="tab:blue")
    draw_gmm(ax, scenario.swarm.target, color="tab:green")
    if show_start:
        p = scenario.start_positions
        ax.scatter(p[:, 0], p[:, 1], s=6, facecolors="none", edgecolors="tab:blue",
                   linewidths=0.6, zorder=4)
    map_axes(ax, scenario.workspace.bounds)
    ax.set_title(f"{scenario.name}: {scenario.n_robots} robots")


def plot_scenarios(scenarios, path, *, columns: int = 3) -> None:
    """Write a picture of each of ``scenarios`` side by side to ``path`` (the README's)."""
    rows = -(-len(scenarios) // columns)
    fig = new_figure((4.2 * columns, 3.6 * rows + 0.6))
    for k, scenario in enumerate(scenarios):
        draw_scenario(fig.add_subplot(rows, columns, k + 1), scenario)
    fig.legend(handles=[Patch(facecolor=OBSTACLE_COLOR, edgecolor="0.25", label="obstacle"),
                        Patch(facecolor=START_COLOR, alpha=0.3, label="initial GMM (2 sd)"),
                        Patch(facecolor=TARGET_COLOR, alpha=0.3, label="target GMM (2 sd)"),
                        Line2D([], [], marker="o", linestyle="", markerfacecolor="none",
                               markeredgecolor=START_COLOR, label="start positions")],
               loc="lower center", ncol=4, fontsize=8)
    fig.tight_layout(rect=(0, 0.05, 1, 1))
    save_figure(fig, path, dpi=100)


def plot_macro_rollout(scenario, steps, path, *, every: int = 2) -> None:
    """The states of a macro rollout (``macro.planner.macro_rollout``) drawn on the map,
    every ``every``-th one, coloured by time, with the path of the mixture's mean."""
    fig = new_figure((7, 5.6))
    ax = fig.add_subplot()
    draw_obstacles(ax, scenario.obstacles)
    cmap = _cmap()
    shown = steps[::every]
    for i, step in enumerate(shown):
        draw_gmm(ax, step.state, color=cmap(i / max(1, len(shown) - 1)), n_std=1.0, alpha=0.35)
    draw_gmm(ax, scenario.swarm.target, color="tab:red", n_std=1.0, alpha=0.15)
    centre = np.array([s.state.weights @ s.state.means for s in steps])
    ax.plot(centre[:, 0], centre[:, 1], "k--", linewidth=0.8, label="mixture mean")
    xmin, xmax, ymin, ymax = scenario.workspace.bounds
    ax.set_xlim(xmin, xmax)
    ax.set_ylim(ymin, ymax)
    ax.set_aspect("equal")
    ax.set_title(f"{scenario.name}: planned GMMs, {len(steps)} macro steps "
                 f"(alpha={scenario.planner.alpha}, kappa={scenario.planner.kappa})")
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    save_figure(fig, path, dpi=100)


def _gmm_from_record(record):
    from .gmm import GaussianMixture

    return GaussianMixture.from_dict(record)


_STOPPED = {
    "arrived": "arrived after {k} macro steps at {t:.0f} s",
    "max_macro_steps": "stopped after {k} macro steps at {t:.0f} s",
    "max_time": "reached the time bound ({t:.0f} s) after {k} macro steps",
    "max_wall_time": "stopped at the wall-clock bound after {k} macro steps at {t:.0f} s",
    "interrupted": "interrupted after {k} macro steps at {t:.0f} s",
    "collision": "stopped by a collision after {k} macro steps at {t:.0f} s",
}


def stop_phrase(metrics) -> str:
    """How a run ended, in words: ``"stopped after 40 macro steps at 43 s"``."""
    stopped = metrics.get("stopped", "")
    template = _STOPPED.get(stopped, stopped.replace("_", " ") + " after {k} macro steps at "
                            "{t:.0f} s")
    return template.format(k=metrics.get("macro_steps", 0), t=metrics.get("sim_time_s", 0.0))


def arrived_percent(fraction: float) -> str:
    """The share of robots arrived, in whole per cent, for a title: ``"100%"`` only when
    every robot arrived, otherwise rounded down (99.58 % is ``"99%"``, not ``"100%"``)."""
    if fraction >= 1.0:
        return "100%"
    # (the small term keeps a share such as 0.29, whose 100 x is 28.999..., at 29)
    return f"{min(math.floor(100.0 * fraction + 1e-9), 99):d}%"


def run_summary(metrics) -> str:
    """One line on a run's outcome: how it ended, arrivals and clearances."""
    dij, dio = metrics.get("min_dij_m"), metrics.get("min_dio_m")
    return (f"{stop_phrase(metrics)}, {arrived_percent(metrics['reached_fraction'])} arrived"
            + (f", closest pair {dij:.2f} m" if dij is not None else "")
            + (f", closest to an obstacle {dio:.2f} m" if dio is not None else ""))


def snapshot_picks(plans, snapshots: int) -> np.ndarray:
    """Indices of ``snapshots`` macro steps of ``plans`` evenly spread over the run."""
    if not plans:
        return np.zeros(0, dtype=int)
    return np.unique(np.linspace(0, len(plans) - 1, min(snapshots, len(plans)))
                     .round().astype(int))


def plan_time(plan) -> float | None:
    """The simulated time (s) at which macro step ``k``'s plan starts (plan.json's
    ``sim_time_s``; None for records written before it existed)."""
    t = plan.get("sim_time_s")
    return None if t is None else float(t)


def draw_run(ax, scenario, positions, plans, *, metrics=None, snapshots: int = 4,
             max_paths: int = 400, title: str | None = None,
             legend: bool | str = True) -> None:
    """A run drawn like the paper's Fig. 6 into ``ax`` (see :func:`plot_run`), with a
    legend for every mark: inside the axes (``legend`` True), to their right
    (``"outside"``) or none (False)."""
    positions = np.asarray(positions)
    draw_obstacles(ax, scenario.obstacles)
    draw_gmm(ax, scenario.swarm.target, color=TARGET_COLOR, n_std=2.0, alpha=0.15)
    handles = [Patch(facecolor=OBSTACLE_COLOR, edgecolor="0.25", label="obstacle"),
               Patch(facecolor=TARGET_COLOR, alpha=0.3, label="target GMM (2 sd)")]
    cmap = _cmap()
    picks = snapshot_picks(plans, snapshots)
    for i, k in enumerate(picks):
        color = cmap(i / max(1, len(picks) - 1))
        # Over the paths and markers: a large swarm's markers would hide them.
        draw_gmm(ax, _gmm_from_record(plan_estimate(plans[k])), color=color, n_std=1.0,
                 alpha=0.3, zorder=4)
        t = plan_time(plans[k])
        when = f"{t:.0f} s" if t is not None else f"macro step {plans[k].get('macro_step', k)}"
        handles.append(Patch(facecolor=color, alpha=0.5, label=f"swarm GMM at {when} (1 sd)"))
    n = positions.shape[1]
    shown = np.linspace(0, n - 1, min(n, max_paths)).round().astype(int)
    stride = max(1, len(positions) // 400)
    for i in shown:
        ax.plot(positions[::stride, i, 0], positions[::stride, i, 1], color=START_COLOR,
                linewidth=0.4, alpha=0.5, zorder=3)
    handles.append(Line2D([], [], color=START_COLOR, linewidth=0.8, alpha=0.7,
                          label="paths" if len(shown) == n else f"paths ({len(shown)} of {n})"))
    handles.append(ax.scatter(positions[0, :, 0], positions[0, :, 1], s=10, facecolors="none",
                              edgecolors=START_COLOR, linewidths=0.6, zorder=4,
                              label="start"))
    handles.append(ax.scatter(positions[-1, :, 0], positions[-1, :, 1], s=12, marker="D",
                              facecolors="none", edgecolors=END_COLOR, linewidths=0.6,
                              zorder=5, label="end"))
    map_axes(ax, scenario.workspace.bounds)
    if title is None:
        title = f"{scenario.name}: {n} robots"
    if metrics:
        title += "\n" + run_summary(metrics)
    ax.set_title(title, fontsize=9)
    if legend == "outside":
        ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.02, 1.0),
                  borderaxespad=0.0, fontsize=8)
    elif legend:
        ax.legend(handles=handles, loc="best", fontsize=7, framealpha=0.85)


def plot_run(scenario, positions, plans, path, *, metrics=None, snapshots: int = 4,
             max_paths: int = 400) -> None:
    """A run drawn like the paper's Fig. 6, written to ``path`` (PNG, atomically).

    Obstacles, start circles, end diamonds, paths, the target GMM and the swarm GMM at a
    few macro steps (ellipses at one standard deviation, labelled with their simulated
    times), all in the legend; the title says how the run ended.

    Parameters
    ----------
    scenario : :class:`~crover_opt.scenario.Scenario`
    positions : (T + 1, N, 2) array, metres
        The recorded centres (``trajectories.npz``'s ``positions``).
    plans : list of dict
        The ``plan.json`` records (a dict per macro step with ``state``, ``sim_time_s``).
    path : path of the PNG file
    metrics : dict, optional
        ``metrics.json``; adds how the run ended to the title.
    snapshots : int
        Macro steps whose GMM is drawn.
    max_paths : int
        At most this many robots' paths are drawn (every robot's start and end is).
    """
    fig = new_figure((9.5, 6))
    ax = fig.add_subplot()
    draw_run(ax, scenario, positions, plans, metrics=metrics, snapshots=snapshots,
             max_paths=max_paths, legend="outside")
    fig.tight_layout()
    save_figure(fig, path, dpi=110)


def save_figure(fig, path, **kwargs) -> None:
    """``fig`` as a PNG at ``path``, written atomically (the format from the suffix)."""
    import io

    from .atomic import atomic_write_bytes

    buffer = io.BytesIO()
    fmt = Path(path).suffix.lstrip(".").lower() or "png"
    fig.savefig(buffer, format=fmt, **kwargs)
    atomic_write_bytes(path, buffer.getvalue())
