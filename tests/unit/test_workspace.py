"""The workspace's edges bound the robots: the controller's rows keep every model inside
the box, and the metrics measure how far a disc came to (or beyond) the edges."""

from __future__ import annotations

import numpy as np
import pytest
from shapely.geometry import Point, box

from crover_opt.gmm import GaussianMixture
from crover_opt.micro.controller import ControlConfig, SwarmController
from crover_opt.micro.models import model_for_robot
from crover_opt.scenario import load_robot
from crover_opt.sim.metrics import trajectory_metrics, workspace_clearance_per_robot


def test_workspace_clearance_is_the_signed_distance_to_the_box():
    bounds, radius = (0.0, 8.0, 1.0, 5.0), 0.25
    rng = np.random.default_rng(2)
    x = rng.uniform([-3, -2], [11, 8], (7, 300, 2))       # 7 rows, 300 robots
    area = box(0, 1, 8, 5)

    def sd(p):
        d = area.exterior.distance(Point(p))
        return d if area.contains(Point(p)) else -d

    brute = np.array([[sd(x[t, i]) for t in range(7)] for i in range(300)]).min(axis=1)
    np.testing.assert_allclose(workspace_clearance_per_robot(x, radius, bounds),
                               brute - radius, atol=1e-12)


def test_metrics_count_the_robots_that_left():
    target = GaussianMixture(np.ones(1), np.array([[5.0, 5.0]]), np.eye(2)[None])
    x = np.zeros((3, 3, 2))
    x[:, 0] = [5, 5]                                   # stays in the middle
    x[:, 1] = [[5, 9.5], [5, 9.8], [5, 9.95]]          # its disc crosses y = 10 at 9.8
    x[:, 2] = [[0.5, 5], [0.2, 5], [0.3, 5]]           # touches x = 0 (clearance 0): in
    m = trajectory_metrics(x, 0.1, 0.2, [], target, 3.0, workspace=(0, 10, 0, 10))
    assert m["workspace_exits"] == 1
    assert m["min_diw_m"] == pytest.approx(10 - 9.95 - 0.2)
    assert "min_diw_m" not in trajectory_metrics(x, 0.1, 0.2, [], target, 3.0)


@pytest.mark.parametrize("robot, solver", [("differential_drive", "fast"),
                                           ("differential_drive", "exact"),
                                           ("ackermann", "fast"), ("quadrotor", "fast")])
def test_controller_keeps_a_robot_inside_the_workspace(robot, solver):
    """A robot sent to a reference 5 m beyond the workspace's left edge drives up to the
    edge and stops at its safe radius from it, as at an obstacle's face."""
    model = model_for_robot(load_robot(robot), dt=0.1)
    ctl = SwarmController(model, 1, [], config=ControlConfig(solver=solver),
                          workspace=(0.0, 20.0, 0.0, 20.0))
    x = np.zeros((1, model.n_x))
    x[0, :2] = [2.0, 10.0]
    if robot != "quadrotor":
        x[0, 2] = np.pi                                # facing the edge
    else:
        x[0, model.capabilities.altitude_index] = 0.6
    ref = np.tile([[-3.0, 10.0]], (1, ctl.horizon, 1))
    closest = np.inf
    for _ in range(int(2.0 / (model.v_max * model.dt)) + 50):   # 2 m at v_max, and more
        u, _ = ctl.step(x, np.zeros((1, 2)), ref)
        x = np.asarray(model.step(x[0], u[0])).reshape(1, -1)
        closest = min(closest, x[0, 0])
    assert closest >= ctl.safe_radius - 1e-6           # never beyond the rows
    assert x[0, 0] <= ctl.safe_radius + 0.05           # it did drive up to the edge


def test_workspace_exits_script_on_a_run_folder(tmp_path):
    """scripts/workspace_exits.py on a fabricated scenario1 run: one robot's disc reaches
    2 m beyond x = 200 m for one of its four rows, the other stays inside."""
    import json

    from scripts.workspace_exits import exits

    x = np.zeros((4, 2, 2))
    x[:, 0] = [100.0, 80.0]
    x[:, 1] = [[190.0, 80.0], [198.0, 80.0], [201.88, 80.0], [195.0, 80.0]]
    np.savez(tmp_path / "trajectories.npz", positions=x, dt=0.1, radius=0.12)
    (tmp_path / "metrics.json").write_text(json.dumps({"scenario": "scenario1",
                                                       "method": "crover"}))
    r = exits(tmp_path)
    assert (r["robots"], r["exits"]) == (2, 1)
    assert r["farthest_m"] == pytest.approx(2.0)
    assert r["rows_outside"] == pytest.approx(1 / 8)
