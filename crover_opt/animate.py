"""``crover animate RUN_DIR``: an animation of a finished run (INTERFACE.md section 2).

Each frame shows the map, the target GMM, every robot's footprint at one row of
``trajectories.npz`` (arrived robots in the target's colour), and the GMM planned for the
macro step under way (``plan.json``'s ``planned``, lined up with the rows by its
``control_step``), with the simulated time, the macro step and the share of robots
arrived.  The rows are subsampled to at most ``max_frames`` frames (a 1000-robot,
3000-step run animates in well under a minute).  GIF through Pillow (which matplotlib
brings); MP4 when the file ends in ``.mp4`` and ffmpeg is installed.
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import InputError
from .sim.record import plan_steps

__all__ = ["RunFolder", "read_run_folder", "frame_rows", "plan_index", "animate_run"]

RUN_FILES = ("trajectories.npz", "plan.json", "metrics.json")
PLAN_COLOR = "tab:purple"


@dataclass(frozen=True)
class RunFolder:
    """What an animation needs from a run folder.

    positions : (T + 1, N, 2) array, metres
    dt : seconds between rows
    radius : robot radius, metres
    plans : the ``plan.json`` records, one per macro step
    metrics : ``metrics.json``
    scenario : the run's :class:`~crover_opt.scenario.Scenario`, or None when its file
        cannot be found (the map is then drawn without obstacles and target)
    """

    path: Path
    positions: np.ndarray
    dt: float
    radius: float
    plans: list
    metrics: dict
    scenario: object | None


def read_run_folder(run_dir) -> RunFolder:
    """Read a folder written by ``crover run``; :class:`InputError` if it is not one."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise InputError(f"{run_dir}: RUN_DIR: not a folder")
    missing = [name for name in RUN_FILES if not (run_dir / name).is_file()]
    if missing:
        raise InputError(f"{run_dir}: RUN_DIR: not a run folder of `crover run` (no "
                         f"{', '.join(missing)})")
    try:
        with np.load(run_dir / "trajectories.npz") as data:
            positions = np.asarray(data["positions"], dtype=float)
            dt = float(data["dt"])
            radius = float(data["radius"])
        plans = list(plan_steps(run_dir))
        metrics = json.loads((run_dir / "metrics.json").read_text())
    except (OSError, KeyError, ValueError, TypeError) as exc:
        raise InputError(f"{run_dir}: RUN_DIR: unreadable run files "
                         f"({type(exc).__name__}: {exc})") from None
    if positions.ndim != 3 or positions.shape[2] != 2 or len(positions) == 0:
        raise InputError(f"{run_dir}: trajectories.npz: positions must be (T + 1, N, 2), got "
                         f"{positions.shape}")
    return RunFolder(run_dir, positions, dt, radius, plans, metrics,
                     _find_scenario(metrics))


def _find_scenario(metrics: dict):
    """The run's scenario: a ``.toml`` of its recorded command line that still exists, else
    the bundled scenario of its name; None when neither loads."""
    from .errors import ScenarioError
    from .scenario import bundled_scenarios, load_scenario

    candidates = [a for a in metrics.get("command") or [] if str(a).endswith(".toml")]
    candidates = [a for a in candidates if Path(a).is_file()]
    if metrics.get("scenario") in bundled_scenarios():
        candidates.append(metrics["scenario"])
    for candidate in candidates:
        try:
            return load_scenario(candidate)
        except ScenarioError:
            continue
    return None


def frame_rows(n_rows: int, max_frames: int) -> np.ndarray:
    """At most ``max_frames`` row indices evenly spread over ``n_rows``, first and last
    included."""
    return np.unique(np.linspace(0, n_rows - 1, max(1, min(max_frames, n_rows)))
                     .round().astype(int))


def plan_index(plans: list, row: int) -> int | None:
    """The macro step under way at ``row``: the last plan whose ``control_step`` is at most
    ``row`` (None if there is none, or the records carry no ``control_step``)."""
    steps = [p.get("control_step") for p in plans]
    if not steps or any(s is None for s in steps):
        return None
    k = int(np.searchsorted(np.asarray(steps), row, side="right")) - 1
    return k if k >= 0 else None


def _bounds(run: RunFolder) -> tuple[float, float, float, float]:
    if run.scenario is not None:
        return run.scenario.workspace.bounds
    p = run.positions.reshape(-1, 2)
    pad = 2.0 * run.radius
    return (float(p[:, 0].min() - pad), float(p[:, 0].max() + pad),
            float(p[:, 1].min() - pad), float(p[:, 1].max() + pad))


def animate_run(run_dir, out=None, *, fps: int = 10, max_frames: int = 150,
                speed: float | None = None, progress: bool = False, dpi: int = 80) -> Path:
    """Write an animation of the run in ``run_dir``; returns its path.

    Parameters
    ----------
    run_dir : folder written by ``crover run``
    out : the file, ``.gif`` (default ``run_dir/animation.gif``) or ``.mp4`` (needs ffmpeg)
    fps : frames per second
    max_frames : at most this many frames (the rows are subsampled evenly)
    speed : simulated seconds per second of animation; None: the whole run in
        ``max_frames / fps`` seconds
    progress : a progress bar on stderr
    dpi : resolution of the frames

    Raises
    ------
    InputError
        ``run_dir`` is not a run folder, or ``out`` has a format that cannot be written.
    """
    run = read_run_folder(run_dir)
    out = Path(out) if out is not None else run.path / "animation.gif"
    suffix = out.suffix.lower()
    if suffix not in (".gif", ".mp4"):
        raise InputError(f"{out}: --out: the animation must be a .gif or an .mp4 file")
    from matplotlib import animation

    if suffix == ".mp4" and not animation.writers.is_available("ffmpeg"):
        raise InputError(f"{out}: --out: an MP4 needs ffmpeg, which is not installed; "
                         "write a .gif")
    if out.parent.exists() and not out.parent.is_dir():
        raise InputError(f"{out}: --out: {out.parent} is not a folder")

    n_rows = len(run.positions)
    if speed is not None:       # frames at this many simulated seconds per second
        wanted = int(np.ceil((n_rows - 1) * run.dt / speed * fps)) + 1
        rows = frame_rows(n_rows, min(max_frames, wanted))
    else:
        rows = frame_rows(n_rows, max_frames)
    from tqdm import tqdm

    movie = _Movie(run, rows, dpi)
    bar = tqdm(total=len(rows), desc="animate", unit="frame", file=sys.stderr,
               disable=not progress)
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=out.parent, prefix=f".{out.stem}.", suffix=suffix)
    os.close(fd)
    try:
        if suffix == ".gif":
            movie.write_gif(tmp, fps, lambda: bar.update(1))
        else:
            anim = animation.FuncAnimation(movie.fig, movie.update, frames=len(rows))
            anim.save(tmp, writer=animation.FFMpegWriter(fps=fps), dpi=dpi,
                      progress_callback=lambda i, n: bar.update(1))
        from .sim.record import atomic_write_bytes

        atomic_write_bytes(out, Path(tmp).read_bytes())   # the umask's mode, atomically
    finally:
        bar.close()
        Path(tmp).unlink(missing_ok=True)
    return out


class _Movie:
    """The figure of an animation and its frames.

    The map, the axes and the legend are drawn once; each frame restores that background
    and draws only what moves (the robots, the planned GMM, the title): one Agg render of
    a few artists per frame.
    """

    def __init__(self, run: RunFolder, rows: np.ndarray, dpi: int) -> None:
        from matplotlib.collections import EllipseCollection
        from matplotlib.lines import Line2D
        from matplotlib.patches import Patch

        from .viz import (
            END_COLOR,
            OBSTACLE_COLOR,
            START_COLOR,
            TARGET_COLOR,
            draw_gmm,
            draw_obstacles,
            map_axes,
            new_figure,
        )

        self.run, self.rows = run, rows
        self.fig = fig = new_figure((8, 6.4))
        fig.set_dpi(dpi)
        self.ax = ax = fig.add_subplot()
        sc = run.scenario
        handles = []
        if sc is not None:
            draw_obstacles(ax, sc.obstacles)
            draw_gmm(ax, sc.swarm.target, color=TARGET_COLOR, n_std=2.0, alpha=0.15)
            handles += [Patch(facecolor=OBSTACLE_COLOR, edgecolor="0.25", label="obstacle"),
                        Patch(facecolor=TARGET_COLOR, alpha=0.3, label="target GMM (2 sd)")]
        handles += [Line2D([], [], marker="o", linestyle="", color=START_COLOR, label="robot")]
        if sc is not None:
            handles.append(Line2D([], [], marker="o", linestyle="", color=END_COLOR,
                                  label="robot arrived"))
        handles.append(Patch(facecolor=PLAN_COLOR, alpha=0.4,
                             label="planned GMM (1 sd)"))
        ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.02, 1.0),
                  borderaxespad=0.0, fontsize=8)
        map_axes(ax, _bounds(run))
        n = run.positions.shape[1]
        size = np.full(n, 2.0 * run.radius)
        self.robots = EllipseCollection(size, size, np.zeros(n), units="xy",
                                        offsets=run.positions[0],
                                        offset_transform=ax.transData,
                                        facecolors=START_COLOR, edgecolors="none", alpha=0.8,
                                        zorder=5, animated=True)
        ax.add_collection(self.robots)
        self.colors = (_rgba(START_COLOR), _rgba(END_COLOR))
        self.title = ax.set_title("\n", fontsize=9)
        self.title.set_animated(True)
        self.name = run.metrics.get("scenario", run.path.name)
        self.plan: int | None = None
        self.patches: list = []
        fig.subplots_adjust(left=0.09, right=0.72, bottom=0.09, top=0.9)  # legend: right
        self._background = None

    def update(self, i: int) -> list:
        """Set the moving artists to frame ``i``; returns them."""
        from .sim.metrics import arrived
        from .viz import _gmm_from_record, arrived_percent, draw_gmm

        run, ax = self.run, self.ax
        row = int(self.rows[i])
        p = run.positions[row]
        self.robots.set_offsets(p)
        done = None
        if run.scenario is not None:
            done = arrived(p, run.scenario.swarm.target, run.scenario.swarm.reach_mahalanobis)
            self.robots.set_facecolors(np.where(done[:, None], self.colors[1], self.colors[0]))
        k = plan_index(run.plans, row)
        if k != self.plan:
            for patch in self.patches:
                patch.remove()
            before = len(ax.patches)
            if k is not None and run.plans[k].get("planned"):
                draw_gmm(ax, _gmm_from_record(run.plans[k]["planned"]), color=PLAN_COLOR,
                         n_std=1.0, alpha=0.35)
            self.plan, self.patches = k, list(ax.patches[before:])
            for patch in self.patches:
                patch.set_animated(True)
        text = f"{self.name}: t = {row * run.dt:.1f} s"
        if k is not None:
            text += f", macro step {k + 1} of {len(run.plans)}"
        if done is not None:
            text += f", {arrived_percent(float(done.mean()))} arrived"
        self.title.set_text(f"{text}\n{run.positions.shape[1]} robots")
        return [*self.patches, self.robots, self.title]

    def frame(self, i: int):
        """Frame ``i`` as a Pillow image."""
        from PIL import Image

        canvas = self.fig.canvas
        if self._background is None:
            canvas.draw()                   # everything not animated
            self._background = canvas.copy_from_bbox(self.fig.bbox)
        canvas.restore_region(self._background)
        for artist in self.update(i):       # all of them belong to the axes
            self.ax.draw_artist(artist)
        return Image.frombuffer("RGBA", canvas.get_width_height(), canvas.buffer_rgba(),
                                "raw", "RGBA", 0, 1).convert("RGB")

    def write_gif(self, path, fps: int, tick) -> None:
        frames = []
        for i in range(len(self.rows)):
            # An adaptive palette per frame, as Pillow's GIF writer would make.
            frames.append(self.frame(i).quantize(colors=255, method=2))
            tick()
        frames[0].save(path, format="GIF", save_all=True, append_images=frames[1:],
                       duration=max(20, round(1000 / fps)), loop=0, optimize=False)


def _rgba(color: str) -> np.ndarray:
    from matplotlib.colors import to_rgba

    return np.array(to_rgba(color, 0.8))
