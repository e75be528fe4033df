"""scripts/estgmm_subsample.py re-estimates each macro step's state from the recorded
positions and the plan it followed; on a real run that must give the recorded states'
component counts at every step (the script compares EstGMM as the loop calls it)."""

from __future__ import annotations

import pytest

from scripts.estgmm_subsample import study


@pytest.mark.slow
def test_the_re_estimate_on_all_robots_is_the_recorded_state(tmp_path):
    from crover_opt.cli import main

    out = tmp_path / "run"
    assert main(["run", "scenario1", "--robots", "60", "--max-macro-steps", "5",
                 "--out", str(out), "--quiet"]) == 3        # stopped early (INTERFACE.md)
    r = study(out, robots=30, draws=2)
    assert r["steps"] == 4 and r["mismatch"] == 0
    assert r["k_full"] == r["k_recorded"] >= 1
    assert r["k_sub"] >= 1 and r["gap"] >= 0 and 0 <= r["agree"] <= 1
