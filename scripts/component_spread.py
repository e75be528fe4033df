"""Does EstGMM's component count follow the swarm's spread or its size?

For the C-ROVER runs of Tables II and III (``results/sweep/runs``) this reads each macro
step's starting mixture (``plan.json``'s ``state``, EstGMM's estimate from the robots) and
prints per scenario and swarm size, over the macro steps of the cell's runs: the mixture's
RMS spread ``sqrt(trace(Sigma_total))`` (the mixture's total covariance: within and between
components), the mean component count K, and the share of macro steps with K >= 6.
Nothing is run; only the records are read.

    .venv/bin/python scripts/component_spread.py [results/sweep/runs]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

SIZES = (25, 50, 250, 500, 1000)


def rms_spread(state: dict) -> float:
    """sqrt(trace) of the mixture's total covariance (m)."""
    w = np.asarray(state["weights"], float)
    mu = np.asarray(state["means"], float)
    cov = np.asarray(state["covariances"], float)
    centre = w @ mu
    d = mu - centre
    total = np.einsum("k,kij->ij", w, cov + np.einsum("ki,kj->kij", d, d))
    return float(np.sqrt(np.trace(total)))


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="?", type=Path, default=Path("results/sweep/runs"))
    args = ap.parse_args(argv)
    print("| scenario | N_r | runs | macro steps | RMS spread (m) | components K (mean) | "
          "steps with K >= 6 |")
    print("|---|---|---|---|---|---|---|")
    for scenario in ("scenario1", "scenario2"):
        for n in SIZES:
            folders = sorted(args.runs.glob(f"{scenario}-crover-n{n}")) + sorted(
                args.runs.glob(f"{scenario}-crover-n{n}-s[0-9]*"))
            states = [s["state"] for f in folders
                      for s in json.loads((f / "plan.json").read_text())["macro_steps"]]
            k = np.array([len(s["weights"]) for s in states])
            spread = np.mean([rms_spread(s) for s in states])
            print(f"| {scenario} | {n} | {len(folders)} | {len(states)} | {spread:.1f} | "
                  f"{k.mean():.2f} | {100 * np.mean(k >= 6):.0f} % |")


if __name__ == "__main__":
    main()
