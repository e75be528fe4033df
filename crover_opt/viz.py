"""Figures: maps, Gaussian-mixture ellipses, robots (the style of the paper's Fig. 6)."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")  # figures are written to files; no display is assumed

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Ellipse  # noqa: E402
from matplotlib.patches import Polygon as PolygonPatch  # noqa: E402

__all__ = ["draw_obstacles", "draw_gmm", "draw_scenario", "plot_scenario",
           "plot_macro_rollout", "plot_run"]


def draw_obstacles(ax, obstacles, *, show_pieces: bool = False) -> None:
    for obstacle in obstacles:
        ax.add_patch(PolygonPatch(obstacle.vertices, closed=True, facecolor="0.6",
                                  edgecolor="0.25", linewidth=0.8, zorder=2))
        if show_pieces and not obstacle.is_convex:
            for piece in obstacle.convex_pieces:
                ax.add_patch(PolygonPatch(piece.vertices, closed=True, fill=False,
                                          edgecolor="0.4", linewidth=0.4, linestyle=":",
                                          zorder=3))


def draw_gmm(ax, gmm, *, color: str = "tab:blue", n_std: float = 2.0, alpha: float = 0.25,
             min_weight: float = 1e-3, fill: bool = True) -> None:
    """Ellipses at ``n_std`` standard deviations, opacity growing with the weight
    (``fill`` False: outlines only, e.g. for a whole GC set)."""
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
                             alpha=alpha * (0.3 + 0.7 * w / wmax), zorder=1))


def draw_scenario(ax, scenario, *, show_start: bool = True) -> None:
    """Workspace, obstacles, initial and target mixtures and start positions."""
    xmin, xmax, ymin, ymax = scenario.workspace.bounds
    draw_obstacles(ax, scenario.obstacles, show_pieces=True)
    if scenario.swarm.initial is not None:
        draw_gmm(ax, scenario.swarm.initial, color="tab:blue")
    draw_gmm(ax, scenario.swarm.target, color="tab:green")
    if show_start:
        p = scenario.start_positions
        ax.scatter(p[:, 0], p[:, 1], s=6, facecolors="none", edgecolors="tab:blue",
                   linewidths=0.6, zorder=4)
    ax.set_xlim(xmin, xmax)
    ax.set_ylim(ymin, ymax)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(f"{scenario.name}: {scenario.n_robots} robots")


def plot_scenario(scenario, path) -> None:
    """Write a picture of ``scenario`` to ``path``."""
    fig, ax = plt.subplots(figsize=(7, 5.6))
    draw_scenario(ax, scenario)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_macro_rollout(scenario, steps, path, *, every: int = 2) -> None:
    """The states of a macro rollout (``macro.planner.macro_rollout``) drawn on the map,
    every ``every``-th one, coloured by time, with the path of the mixture's mean."""
    fig, ax = plt.subplots(figsize=(7, 5.6))
    draw_obstacles(ax, scenario.obstacles)
    cmap = plt.get_cmap("viridis")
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
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _gmm_from_record(record):
    from .gmm import GaussianMixture

    return GaussianMixture(np.asarray(record["weights"]), np.asarray(record["means"]),
                           np.asarray(record["covariances"]))


def draw_run(ax, scenario, positions, plans, *, metrics=None, snapshots: int = 4,
             max_paths: int = 400, title: str | None = None) -> None:
    """A run drawn like the paper's Fig. 6 into ``ax`` (see :func:`plot_run`)."""
    positions = np.asarray(positions)
    draw_obstacles(ax, scenario.obstacles)
    draw_gmm(ax, scenario.swarm.target, color="tab:green", n_std=2.0, alpha=0.15)
    cmap = plt.get_cmap("viridis")
    if plans:
        picks = np.unique(np.linspace(0, len(plans) - 1, min(snapshots, len(plans)))
                          .round().astype(int))
        for i, k in enumerate(picks):
            draw_gmm(ax, _gmm_from_record(plans[k]["state"]),
                     color=cmap(i / max(1, len(picks) - 1)), n_std=1.0, alpha=0.3)
    n = positions.shape[1]
    shown = np.linspace(0, n - 1, min(n, max_paths)).round().astype(int)
    stride = max(1, len(positions) // 400)
    for i in shown:
        ax.plot(positions[::stride, i, 0], positions[::stride, i, 1], color="tab:blue",
                linewidth=0.4, alpha=0.5, zorder=3)
    ax.scatter(positions[0, :, 0], positions[0, :, 1], s=10, facecolors="none",
               edgecolors="tab:blue", linewidths=0.6, zorder=4, label="start")
    ax.scatter(positions[-1, :, 0], positions[-1, :, 1], s=12, marker="D",
               facecolors="none", edgecolors="tab:red", linewidths=0.6, zorder=5,
               label="end")
    xmin, xmax, ymin, ymax = scenario.workspace.bounds
    ax.set_xlim(xmin, xmax)
    ax.set_ylim(ymin, ymax)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    if title is None:
        title = f"{scenario.name}: {n} robots"
    if metrics:
        dij, dio = metrics.get("min_dij_m"), metrics.get("min_dio_m")
        title += "\n" + (
                  f"{metrics['stopped']} at {metrics['sim_time_s']:.0f} s, "
                  f"reached {100 * metrics['reached_fraction']:.0f}%"
                  + (f", min d_ij {dij:.2f} m" if dij is not None else "")
                  + (f", min d_io {dio:.2f} m" if dio is not None else ""))
    ax.set_title(title, fontsize=9)


def plot_run(scenario, positions, plans, path, *, metrics=None, snapshots: int = 4,
             max_paths: int = 400) -> None:
    """A run drawn like the paper's Fig. 6: obstacles, start circles, end diamonds, paths,
    and the swarm GMM at a few macro steps (ellipses at one standard deviation).

    Parameters
    ----------
    positions : (T + 1, N, 2) recorded centres
    plans : the ``plan.json`` records (a dict per macro step with ``state``)
    max_paths : at most this many robots' paths are drawn (every robot's start and end is)
    """
    fig, ax = plt.subplots(figsize=(7.5, 6))
    draw_run(ax, scenario, positions, plans, metrics=metrics, snapshots=snapshots,
             max_paths=max_paths)
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    _save_atomically(fig, path, dpi=110)
    plt.close(fig)


def _save_atomically(fig, path, **kwargs) -> None:
    import io

    from .sim.record import atomic_write_bytes

    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", **kwargs)
    atomic_write_bytes(path, buffer.getvalue())
