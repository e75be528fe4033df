"""Figures and animations: no backend change on import, a legend for every mark, words in
the titles, and `crover animate` on a run folder."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from crover_opt.animate import frame_rows, plan_index
from crover_opt.cli import main
from crover_opt.scenario import load_scenario
from crover_opt.viz import arrived_percent, draw_run, new_figure, plot_run, stop_phrase

GMM = {"weights": [1.0], "means": [[2.0, 2.5]], "covariances": [[[0.1, 0.0], [0.0, 0.1]]]}


def test_importing_viz_leaves_the_backend_alone():
    code = ("import matplotlib; matplotlib.use('svg'); import crover_opt.viz, crover_opt.animate;"
            " print(matplotlib.get_backend())")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == "svg"


@pytest.mark.parametrize("stopped,words", [
    ("max_macro_steps", "stopped after 40 macro steps at 43 s"),
    ("arrived", "arrived after 40 macro steps at 43 s"),
    ("max_time", "reached the time bound (43 s) after 40 macro steps"),
])
def test_stop_phrase(stopped, words):
    assert stop_phrase({"stopped": stopped, "macro_steps": 40, "sim_time_s": 43.2}) == words


@pytest.mark.parametrize("fraction,words", [
    (1.0, "100%"), (0.9958, "99%"), (0.999999, "99%"), (0.5, "50%"), (0.0, "0%"),
    (0.0049, "0%"), (0.724, "72%"), (0.729, "72%"), (0.29, "29%"), (0.57, "57%"),
])
def test_arrived_percent_says_100_only_when_every_robot_arrived(fraction, words):
    assert arrived_percent(fraction) == words


def _fake_run(steps=4, rows=41, n=5):
    """Positions moving right over ``rows`` rows, a plan every ``(rows - 1) / steps`` rows."""
    sc = load_scenario("uav_lab", robots=n)
    t = np.linspace(0.0, 1.0, rows)[:, None, None]
    positions = sc.start_positions[None] + t * np.array([2.5, 0.0])
    every = (rows - 1) // steps
    plans = [{"macro_step": k, "state": GMM, "planned": GMM, "sim_time_s": 0.1 * every * k,
              "control_step": every * k} for k in range(steps)]
    return sc, positions, plans


def test_run_figure_has_a_legend_for_every_mark_and_a_human_title():
    sc, positions, plans = _fake_run()
    fig = new_figure()
    ax = fig.add_subplot()
    metrics = {"stopped": "max_macro_steps", "macro_steps": 40, "sim_time_s": 43.0,
               "reached_fraction": 0.5, "min_dij_m": 0.1, "min_dio_m": 0.2}
    draw_run(ax, sc, positions, plans, metrics=metrics, snapshots=4)
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert {"obstacle", "target GMM (2 sd)", "paths", "start", "end"} <= set(labels)
    # one entry per snapshot, with the simulated time of its plan (rows 0, 10, 20, 30)
    assert [x for x in labels if x.startswith("swarm GMM")] == [
        "swarm GMM at 0 s (1 sd)", "swarm GMM at 1 s (1 sd)", "swarm GMM at 2 s (1 sd)",
        "swarm GMM at 3 s (1 sd)"]
    title = ax.get_title()
    assert "stopped after 40 macro steps at 43 s" in title and "max_macro_steps" not in title


def test_plot_run_writes_a_png_without_pyplot(tmp_path):
    import matplotlib.pyplot as plt

    sc, positions, plans = _fake_run()
    before = plt.get_fignums()
    plot_run(sc, positions, plans, tmp_path / "t.png")
    assert (tmp_path / "t.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert plt.get_fignums() == before          # no pyplot figure was made (or leaked)


def test_frames_and_plans_line_up():
    rows = frame_rows(3001, 150)
    assert len(rows) == 150 and rows[0] == 0 and rows[-1] == 3000
    assert list(frame_rows(5, 150)) == [0, 1, 2, 3, 4]
    plans = [{"control_step": 0}, {"control_step": 36}, {"control_step": 72}]
    assert [plan_index(plans, r) for r in (0, 35, 36, 71, 72, 500)] == [0, 0, 1, 1, 2, 2]
    assert plan_index([{"state": GMM}], 3) is None        # records without control_step


def _write_run_folder(path, positions, plans, scenario="uav_lab"):
    path.mkdir()
    np.savez(path / "trajectories.npz", positions=positions, dt=0.1, radius=0.065)
    (path / "plan.json").write_text(json.dumps({"scenario": scenario, "macro_steps": plans}))
    (path / "metrics.json").write_text(json.dumps({"scenario": scenario, "command": ["crover"],
                                                   "stopped": "arrived"}))


def test_crover_animate_writes_a_gif(tmp_path, capsys):
    from PIL import Image

    _, positions, plans = _fake_run()
    run = tmp_path / "run"
    _write_run_folder(run, positions, plans)
    assert main(["animate", str(run), "--quiet", "--max-frames", "12"]) == 0
    assert "animation:" in capsys.readouterr().out
    with Image.open(run / "animation.gif") as gif:
        assert gif.n_frames == 12
        first = np.asarray(gif.convert("RGB"))
        gif.seek(11)
        last = np.asarray(gif.convert("RGB"))
    assert np.any(first != last)                 # the robots moved
    assert not list(run.glob(".*"))              # no temporary file left


def test_crover_animate_refuses_what_is_not_a_run(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    assert main(["animate", str(tmp_path / "empty")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "not a run folder" in err and err.count("\n") == 1
    assert list((tmp_path / "empty").iterdir()) == []
    _, positions, plans = _fake_run()
    _write_run_folder(tmp_path / "run", positions, plans)
    assert main(["animate", str(tmp_path / "run"), "--out", str(tmp_path / "a.avi")]) == 2
    assert ".gif or an .mp4" in capsys.readouterr().err
