"""The whole control step of the swarm (micro/controller.py) on the classic ORCA tests."""

from __future__ import annotations

import numpy as np
import pytest

from crover_opt.micro.controller import SwarmController
from crover_opt.micro.models import model_for_robot
from crover_opt.scenario import load_robot


def exchange(n_robots, circle_radius, steps, bias=0.3):
    """Differential-drive robots on a circle drive to their antipodes through the centre.

    The waypoints head for the goal turned ``bias`` radians to the right while the goal is
    more than 2 m away (the right-hand rule that breaks the perfect symmetry, the role of
    the random perturbation in RVO2's examples): without it every robot reaches the centre
    at once and all of them stop there, safely and for ever.
    """
    model = model_for_robot(load_robot("differential_drive"), dt=0.1)
    angle = 2 * np.pi * np.arange(n_robots) / n_robots
    start = circle_radius * np.c_[np.cos(angle), np.sin(angle)]
    goal = -start
    x = np.c_[start, angle + np.pi]                     # facing the centre
    ctl = SwarmController(model, n_robots, [])
    v = np.zeros((n_robots, 2))
    worst, failures = np.inf, 0
    step_all = model.step.map(n_robots)
    for _ in range(steps):
        to_goal = goal - x[:, :2]
        dist = np.linalg.norm(to_goal, axis=1, keepdims=True)
        turn = np.where(dist[:, 0] > 2.0, -bias, 0.0)
        c, s = np.cos(turn), np.sin(turn)
        to_goal = np.c_[c * to_goal[:, 0] - s * to_goal[:, 1],
                        s * to_goal[:, 0] + c * to_goal[:, 1]]
        reach = np.minimum(dist, model.v_max * model.dt * np.arange(1, 17)[None, :])
        refs = x[:, None, :2] + (to_goal / np.maximum(dist, 1e-9))[:, None] * reach[..., None]
        u, report = ctl.step(x, v, refs)
        failures += report.failures
        new = np.asarray(step_all(x.T, u.T)).T
        v = (new[:, :2] - x[:, :2]) / model.dt
        x = new
        d = np.linalg.norm(x[:, None, :2] - x[None, :, :2], axis=2)
        d[np.diag_indices(n_robots)] = np.inf
        worst = min(worst, d.min() - 2 * model.radius)
    arrived = np.linalg.norm(x[:, :2] - goal, axis=1) < 0.5
    return worst, arrived.mean(), failures


@pytest.mark.parametrize("n_robots,circle_radius,steps", [
    (2, 3.0, 80),       # head-on
    (4, 3.0, 80),       # four robots crossing
    (100, 12.0, 600),   # the ORCA papers' 100-robot circle
])
def test_antipodal_exchange_without_contact(n_robots, circle_radius, steps):
    worst, arrived, failures = exchange(n_robots, circle_radius, steps)
    assert worst >= 0.0                    # zero contact
    assert failures == 0
    # Measured: all of 2 and 4 arrive; of 100, 49 % within 60 s (a jam remains at the
    # centre: the controller keeps robots apart but does not untangle a dense crossing).
    assert arrived >= (0.45 if n_robots == 100 else 1.0)
