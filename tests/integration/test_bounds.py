"""Every robot file's bounds hold in the simulated motion (issue 16), checked from the
run's trajectories.npz: the planar speed (the quadrotor's horizontal speed) at most
v_max, a differential-drive robot's turn rate at most omega_max, the change of the speed
along the path at most a_max dt, and no contact."""

from __future__ import annotations

import json

import numpy as np
import pytest

from crover_opt.runspec import RunSpec, execute
from crover_opt.scenario import load_scenario
from crover_opt.sim.record import read_trajectories

# Rounding of positions through RK4 and float64 sums: far below any bound's scale.
ROUNDING = 1e-9


def _check_bounds(out, scenario_name):
    robot = load_scenario(scenario_name).swarm.robot
    traj = read_trajectories(out / "trajectories.npz")
    x, dt = np.asarray(traj["positions"]), float(traj["dt"])
    moving = ~np.asarray(traj["stuck"], dtype=bool)
    step = np.linalg.norm(np.diff(x, axis=0), axis=2)[:, moving]
    speed = step / dt
    assert speed.max() > 0.5 * robot.v_max                 # the robots did move
    assert speed.max() <= robot.v_max + ROUNDING
    turn = np.diff(np.unwrap(np.asarray(traj["headings"]), axis=0), axis=0)[:, moving]
    if "omega_max" in robot.params:
        assert np.abs(turn).max() / dt <= robot.params["omega_max"] + ROUNDING
    if "a_max" in robot.params:
        # The speed along the path changes by at most a_max dt (||v_k| - |v_k-1|| bounds
        # the change of the signed speed from below: a necessary condition).  A step's
        # chord is shorter than its arc by the factor sinc(dtheta / 2) >= 1 - dtheta^2/24,
        # so the speed read from positions may differ from the robot's by that much.
        chord = robot.v_max * np.abs(turn).max() ** 2 / 24
        assert np.abs(np.diff(speed, axis=0)).max() <= robot.params["a_max"] * dt + \
            chord + ROUNDING
        # and the controller counted no break of it (its own applied speeds)
        assert json.loads((out / "metrics.json").read_text())["accel_breaks"] == 0


def _run(tmp_path, scenario, macro_steps, controller="auto"):
    spec = RunSpec(scenario, max_macro_steps=macro_steps, picture=False,
                   controller=controller)
    run = execute(spec, tmp_path / scenario, command=["test"])
    assert run.metrics["min_dij_m"] >= 0 and run.metrics["min_dio_m"] >= 0   # no contact
    return tmp_path / scenario


def test_quadrotor_horizontal_speed_within_v_max(tmp_path):
    """uav_lab: without the speed rows the quadrotors reached 0.66 m/s (v_max 0.3).  The
    linearised DMPC here (seconds); the lab's default exact one in test_lab_bounds_hold."""
    _check_bounds(_run(tmp_path, "uav_lab", 3, "fast"), "uav_lab")


@pytest.mark.slow
@pytest.mark.parametrize("scenario", [
    "ddr_lab",
    "agv_lab",
    "uav_lab"])
def test_lab_bounds_hold(tmp_path, scenario):
    _check_bounds(_run(tmp_path, scenario, 8), scenario)
