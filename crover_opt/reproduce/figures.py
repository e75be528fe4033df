"""Figs. 6-8 and the convergence figure, from the runs' compact records.

The trajectories come from ``paths.npz`` (thinned, figure runs only) or, while they are
still on disk, ``trajectories.npz``; the clearance histograms from ``summary.json``; the
GMMs from ``plan.json``.  Each figure draws what it has and says "no run" for the rest.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .grid import ALPHAS, COMPARISON_SCENARIOS, KAPPAS, TABLE_METHODS, Grid
from .output import save_figure
from .records import Results, RunRecord

__all__ = ["fig6", "fig7", "fig8", "convergence_figure"]


def _scenario(record: RunRecord):
    return record.spec.load_scenario()


def _draw(ax, record: RunRecord | None, title: str) -> bool:
    from ..viz import draw_run

    positions = record.paths() if record is not None else None
    if positions is None:
        ax.set_axis_off()
        ax.set_title(f"{title}: no run" if record is None else f"{title}: no paths kept",
                     fontsize=9)
        return False
    m = record.metrics
    draw_run(ax, _scenario(record), positions, record.plans(), title=(
        f"{title}\n{m.get('stopped')} at {float(m.get('sim_time_s') or 0):.0f} s, "
        f"{100 * float(m.get('reached_fraction') or 0):.0f} % in the target"
        + (", contact" if m.get("contact") else "")), legend=False)
    return True


def fig6(out: Path, grid: Grid, results: Results) -> Path:
    """Each method's trajectories on both scenarios (rows: methods; columns: scenarios)."""
    from ..viz import new_figure

    n = grid.profile.fig6_size
    fig = new_figure((11, 4.3 * len(TABLE_METHODS)))
    axes = fig.subplots(len(TABLE_METHODS), 2, squeeze=False)
    for i, m in enumerate(TABLE_METHODS):
        for j, scenario in enumerate(COMPARISON_SCENARIOS.values()):
            spec = grid.comparison_cell(scenario, m, n)[0]
            _draw(axes[i, j], results.get(spec), f"{m}: {scenario}, {n} robots")
    fig.tight_layout()
    return save_figure(fig, out / "fig6_trajectories.png", dpi=80)


def _clearances(cell: list[RunRecord]) -> np.ndarray | None:
    arrays = [r.per_robot("min_dio_per_robot_m") for r in cell]
    arrays = [a[np.isfinite(a)] for a in arrays if a is not None]
    return np.concatenate(arrays) if arrays and sum(a.size for a in arrays) else None


def fig7(out: Path, grid: Grid, results: Results) -> Path:
    """Histogram of each robot's minimum obstacle clearance, alpha 0.05 and 0.3, pooled over
    the seeds: one panel per swarm size of Fig. 7 (the paper's first)."""
    from ..viz import new_figure

    sizes = grid.profile.alpha_sizes
    fig = new_figure((6.5 * len(sizes), 4))
    for i, n in enumerate(sizes):
        ax = fig.add_subplot(1, len(sizes), i + 1)
        data = {a: _clearances(results.cell(grid.alpha_cell(a, n))) for a in ALPHAS}
        finite = [c for c in data.values() if c is not None]
        if finite:
            top = max(float(np.max(c)) for c in finite)
            bins = np.linspace(0.0, max(top, 1e-3), 25)
            for a, c in data.items():
                if c is not None:
                    ax.hist(c, bins=bins, alpha=0.5, label=f"alpha = {a} (median "
                            f"{np.median(c):.2f} m, {len(c)} robot-runs)")
            ax.legend(fontsize=8)
        else:
            ax.text(0.5, 0.5, "no runs", ha="center", transform=ax.transAxes)
        ax.set_xlabel("each robot's minimum distance to obstacles over its trajectory (m)")
        ax.set_ylabel("robots (all seeds)")
        ax.set_title(f"scenario2, {n} robots", fontsize=9)
    fig.tight_layout()
    return save_figure(fig, out / "fig7_alpha.png", dpi=100)


def _contours(ax, means, covariances, probability: float = 0.5) -> None:
    """The ``probability`` contours of Gaussians (Fig. 8's hollow circles), as one
    collection (hundreds of GCs: one patch each would take seconds)."""
    from matplotlib.collections import EllipseCollection

    values, vectors = np.linalg.eigh(np.asarray(covariances, float))    # ascending
    scale = 2.0 * np.sqrt(-2.0 * np.log(1.0 - probability))             # diameter / sd
    angles = np.degrees(np.arctan2(vectors[:, 1, 1], vectors[:, 0, 1]))
    ax.add_collection(EllipseCollection(
        scale * np.sqrt(values[:, 1]), scale * np.sqrt(values[:, 0]), angles, units="xy",
        offsets=np.asarray(means, float), offset_transform=ax.transData,
        facecolors="none", edgecolors="tab:blue", linewidths=0.6, alpha=0.9))


def fig8(out: Path, grid: Grid, results: Results) -> Path:
    """Per kappa: the GC set, the first seed's trajectories, the clearance histogram."""
    from ..macro.discretization import gc_set_for_scenario
    from ..scenario import load_scenario
    from ..viz import draw_obstacles, map_axes, new_figure

    n = grid.profile.kappa_robots
    fig = new_figure((4.2 * len(KAPPAS), 11))
    axes = fig.subplots(3, len(KAPPAS), squeeze=False)
    for j, k in enumerate(KAPPAS):
        sc = load_scenario("narrow_passages", robots=n, kappa=k)
        gcs = gc_set_for_scenario(sc, kappa=k)
        ax = axes[0, j]
        draw_obstacles(ax, sc.obstacles)
        _contours(ax, gcs.means, gcs.covariances)
        ax.scatter(gcs.means[:, 0], gcs.means[:, 1], s=6, color="tab:orange", zorder=4)
        map_axes(ax, sc.workspace.bounds)
        ax.set_title(f"GCs, kappa = {k:g}", fontsize=9)
        cell = results.cell(grid.kappa_cell(k))
        _draw(axes[1, j], cell[0] if cell else None, f"kappa = {k:g}")
        c = _clearances(cell)
        if c is None:
            axes[2, j].set_axis_off()
            continue
        axes[2, j].hist(c, bins=20, color="tab:blue", alpha=0.7)
        axes[2, j].set_xlabel("each robot's minimum distance to obstacles (m)")
        axes[2, j].set_ylabel(f"robots ({len(cell)} runs)")
    fig.tight_layout()
    return save_figure(fig, out / "fig8_kappa.png", dpi=80)


def convergence_figure(out: Path, data: dict | None) -> Path:
    """OptiGMM's objective and exact CVaR per iteration, against Ipopt's best."""
    from ..viz import new_figure

    fig = new_figure((14, 4))
    axes = fig.subplots(1, 3)
    for s in (data or {}).get("states", []):
        rec = s["record"]
        index = f"{s.get('scenario', 'scenario1')} {rec['macro_step']}"
        obj = np.array(s["objective_history"], float)
        cvar = np.array(s["max_cvar_history"], float)
        best = rec["ipopt"]["objective"]
        it = np.arange(len(obj))
        line, = axes[0].plot(it, obj, marker="o", label=f"OptiGMM, {index}")
        if best is not None:
            axes[0].axhline(best, linestyle="--", color=line.get_color(), linewidth=0.8)
            rel = np.abs(obj - best) / max(1.0, abs(best))
            axes[2].semilogy(it, np.maximum(rel, 1e-12), marker="o", label=index)
        axes[1].plot(np.arange(len(cvar)), cvar, marker="o", label=index)
    axes[0].set_ylabel("objective (9a) (dashed: Ipopt's best)")
    axes[1].axhline((data or {}).get("epsilon", 0.0), color="k", linewidth=0.8)
    axes[1].set_ylabel("max exact CVaR over obstacles (m); line: epsilon")
    axes[2].set_ylabel("|J - J_ipopt| / max(1, |J_ipopt|)")
    for ax in axes:
        ax.set_xlabel("OptiGMM iteration")
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7)
    names = ", ".join((data or {}).get("scenarios", ["scenario1"]))
    fig.suptitle(f"OptiGMM vs Ipopt on (P) at macro steps where (9i) binds ({names}; "
                 f"{(data or {}).get('robots')} robots); legend: scenario, macro step",
                 fontsize=10)
    fig.tight_layout()
    return save_figure(fig, out / "fig_convergence.png", dpi=100)
