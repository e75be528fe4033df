"""scripts/compare_records.py --motion: which re-made runs moved as the stale ones did."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "scripts"))   # as the script runs
import compare_records  # noqa: E402


def test_motion_compared_with_the_stale_runs(tmp_path, monkeypatch):
    x = np.random.default_rng(0).normal(size=(20, 3, 2))
    moved = x.copy()
    moved[7:, 1] += 1e-12                                   # parts at row 7
    runs = {"same": (x, x), "moved": (moved, x), "longer": (np.concatenate([x, x[-1:]]), x)}
    for name, (new, old) in runs.items():
        (tmp_path / "runs" / name).mkdir(parents=True)
        np.savez(tmp_path / "runs" / name / "trajectories.npz", positions=new)
        (tmp_path / "runs" / name / "metrics.json").write_text("{}")
        (tmp_path / "stale" / f"{name}@abcdef1").mkdir(parents=True)
        np.savez(tmp_path / "stale" / f"{name}@abcdef1" / "trajectories.npz", positions=old)
    monkeypatch.setattr(compare_records, "_at_revision",
                        lambda rev, path: {"git_commit": "abcdef1234"})
    compared, identical, lines = compare_records.compare_motion(tmp_path, "HEAD")
    assert (compared, identical) == (3, 1)
    assert sorted(lines) == ["longer: parts at row 20 of 20 (now 21 rows)",
                             "moved: parts at row 7 of 20 (now 20 rows)"]


def test_values_old_and_new_with_their_range(tmp_path, monkeypatch):
    import json

    old = {"a": {"success": True, "D_mean_m": 10.0}, "b": {"success": True, "D_mean_m": 12.0}}
    new = {"a": {"success": True, "D_mean_m": 10.5}, "b": {"success": False, "D_mean_m": 11.0}}
    for name, m in new.items():
        (tmp_path / "runs" / name).mkdir(parents=True)
        (tmp_path / "runs" / name / "metrics.json").write_text(json.dumps(m))
    monkeypatch.setattr(compare_records, "_at_revision",
                        lambda rev, path: old[path.parent.name])
    lines = compare_records.compare_values(tmp_path, "HEAD", ["success", "D_mean_m"])
    assert lines == ["| a | True -> True | 10 -> 10.5 |", "| b | True -> False | 12 -> 11 |",
                     "| change over 2 runs | 1 flips | -1 to +0.5 |"]
