"""scripts/fundamental_diagram.py against a closed form: a square lattice of robots moving
at one velocity has density 1 / a^2 in every cell it fills and flow J = |v| / a^2."""

from __future__ import annotations

import json

import numpy as np
import pytest

from scripts.fundamental_diagram import binned, cell_windows


def _lattice_run(folder, spacing: float, velocity, steps: int = 200, dt: float = 0.1):
    """Robots on a square lattice left of scenario1's obstacles, all moving at ``velocity``
    (the target is far to the right: none enters it)."""
    gx, gy = np.meshgrid(np.arange(10.0 + spacing / 2, 40.0, spacing),
                         np.arange(60.0 + spacing / 2, 100.0, spacing), indexing="ij")
    start = np.c_[gx.ravel(), gy.ravel()]
    t = np.arange(steps + 1)[:, None, None] * dt
    positions = start[None] + t * np.asarray(velocity, float)[None, None]
    folder.mkdir()
    np.savez(folder / "trajectories.npz", positions=positions, dt=dt, radius=0.12,
             headings=np.zeros(positions.shape[:2]), stuck=np.zeros(len(start), bool))
    (folder / "metrics.json").write_text(json.dumps(
        {"scenario": "scenario1", "n_robots": len(start), "git_commit": "0" * 40}))
    return len(start)


@pytest.mark.parametrize("spacing, velocity", [(1.0, (0.5, 0.0)), (0.5, (0.3, 0.4))])
def test_lattice_flow_is_density_times_speed(tmp_path, spacing, velocity):
    _lattice_run(tmp_path / "run", spacing, velocity)
    run = cell_windows(tmp_path / "run", cell=5.0, window=2.0)
    rho, speed = 1.0 / spacing**2, float(np.hypot(*velocity))
    full = run["n"] == round(25 / spacing**2)          # cells the lattice fills
    assert full.sum() > 50
    np.testing.assert_allclose(run["rho"][full], rho, rtol=1e-9)
    np.testing.assert_allclose(run["flow"][full], rho * speed, rtol=1e-9)
    np.testing.assert_allclose(run["speed"], speed, rtol=1e-9)
    # Partly filled cells (the lattice's edges) are lighter, never denser.
    assert np.all(run["rho"] <= rho * (1 + 1e-9))
    table = binned(run)
    packing = rho * np.pi * 0.12**2
    row = next(r for r in table if r["packing_lo"] <= packing < r["packing_hi"])
    assert row["flow_median"] == pytest.approx(rho * speed, rel=1e-9)


def test_robots_in_the_target_are_left_out(tmp_path):
    """Robots parked in the target area are not a jam: none of their cell-windows count."""
    folder = tmp_path / "parked"
    folder.mkdir()
    parked = np.array([[175.0 + dx, 40.0 + dy] for dx in range(-3, 3) for dy in range(-3, 3)])
    positions = np.repeat(parked[None], 101, axis=0)
    np.savez(folder / "trajectories.npz", positions=positions, dt=0.1, radius=0.12)
    (folder / "metrics.json").write_text(json.dumps({"scenario": "scenario1",
                                                     "n_robots": len(parked)}))
    assert len(cell_windows(folder, cell=5.0, window=2.0)["rho"]) == 0
