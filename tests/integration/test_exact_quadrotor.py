"""uav_lab with the exact DMPC (``crover run uav_lab --controller exact``): no contact, the
flight altitude held, and every bound of the robot file kept.

Contact: the quadrotors touched in the first 3 macro steps (min d_ij -0.121 m) when an
exact answer that could not keep a collision row was replaced by hover thrust, which holds
the quadrotor's tilt and accelerates it past what the braking filter can stop inside the
rebuilt Voronoi rows (docs/design-notes.md, "The exact DMPC's quadrotors touched").

Altitude and speed: the thrust, weighed in newtons (0.27 N hover), was almost free in the
NLP's cost, so the DMPC switched it between 0 and thrust_max to move and to shrink
collision slacks, down to the z >= 0 bound; near the floor the speed read from positions
reached 0.349 m/s (v_max 0.3).  Now the NLP keeps an altitude band, prices thrust changes
in hover thrusts and bounds each step's mean velocity (docs/design-notes.md, "The exact
DMPC's altitude").

Speed: a blend of the plan toward the braking law overshot v_max (0.3005 m/s) until the
braking filter checked the speed of every candidate move and of its continuation
(``micro.safety.filter_by_braking``).  From then on the altitude left its band by 1.6 mm
(a strict xfail until session 20): the braking law's altitude hold, damped at 0.5,
overshot.  Now the hold is critically damped and the filter keeps the band too."""

from __future__ import annotations

import numpy as np
import pytest

from crover_opt.micro import controller as control
from crover_opt.micro.dmpc import DMPCConfig
from crover_opt.runspec import RunSpec, execute
from crover_opt.scenario import load_scenario

from .test_bounds import ROUNDING, _check_bounds

# The altitude band is a soft row of the NLP (priced above the collision rows), and the
# braking filter refuses blends whose move or continuation leaves it: the simulated
# altitude stays inside it up to Ipopt's tolerance (measured at 79693b7+: 0.550 to 0.6476
# m in the first 3 macro steps, largest offset 0.05 - 3e-12 m; before, 0.0616 m).
ALTITUDE_SLACK = 1e-6


@pytest.mark.slow
def test_uav_lab_exact_dmpc_keeps_bounds_and_altitude(tmp_path, monkeypatch):
    states, inputs = [], []
    step = control.SwarmController.step

    def recording(self, x, velocities, references, **kwargs):
        u, report = step(self, x, velocities, references, **kwargs)
        states.append(np.array(x))
        inputs.append(np.array(u))
        return u, report

    monkeypatch.setattr(control.SwarmController, "step", recording)
    spec = RunSpec("uav_lab", controller="exact", max_macro_steps=3, picture=False)
    out = tmp_path / "uav_lab"
    run = execute(spec, out, command=["test"])
    assert run.metrics["min_dij_m"] >= 0 and run.metrics["min_dio_m"] >= 0   # no contact
    _check_bounds(out, "uav_lab")       # horizontal speed from the true positions
    robot = load_scenario("uav_lab").swarm.robot
    prm = robot.params
    x, u = np.array(states), np.array(inputs)
    band = DMPCConfig().altitude_band
    assert np.abs(x[:, :, 2] - prm["altitude"]).max() <= band + ALTITUDE_SLACK
    assert np.linalg.norm(x[:, :, 3:5], axis=2).max() <= robot.v_max + ROUNDING
    assert np.abs(x[:, :, 6:8]).max() <= prm["tilt_max"] + 1e-6    # roll and pitch
    assert u[:, :, 0].min() >= 0 and u[:, :, 0].max() <= prm["thrust_max"] + ROUNDING
    assert np.abs(u[:, :, 1:]).max() <= prm["rate_max"] + ROUNDING  # body rates
