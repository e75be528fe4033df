"""uav_lab with the exact DMPC (``crover run uav_lab --controller exact``): no contact.

Before the fix the quadrotors touched in the first 3 macro steps (min d_ij -0.121 m): an
exact answer that could not keep a collision row was replaced by hover thrust, which holds
the quadrotor's tilt and accelerates it (up to 3.5 m/s where v_max is 0.3) past what the
braking filter can stop inside the rebuilt Voronoi rows (docs/design-notes.md, "The
quadrotor's first move").  The speed bound is not checked here: with the exact DMPC the
quadrotors still leave their altitude (down to the z >= 0 bound) and then overshoot v_max
within a step (0.35 m/s from positions), which test_bounds.py would flag."""

from __future__ import annotations

import pytest

from crover_opt.runspec import RunSpec, execute


@pytest.mark.slow
def test_uav_lab_exact_dmpc_without_contact(tmp_path):
    spec = RunSpec("uav_lab", controller="exact", max_macro_steps=3, picture=False)
    run = execute(spec, tmp_path / "uav_lab", command=["test"])
    assert run.metrics["min_dij_m"] >= 0 and run.metrics["min_dio_m"] >= 0   # no contact
