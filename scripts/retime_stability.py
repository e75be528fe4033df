"""How steady is the re-timed t_p claim from one sitting to the next?

    .venv/bin/python scripts/retime_stability.py [--rounds 9] [--group 3] [--json OUT]

``crover reproduce`` re-times C-ROVER's planning alone on the 30 runs of Tables II and III
(``crover_opt/reproduce/retime.py``: ``ROUNDS`` rounds over all runs, the per-step minimum
kept since session 28, the median before) and checks "t_p per macro step is flat in N_r"
(max / min over the sizes <= 1.3).  This re-times the same runs ``--rounds`` times, one
round over all runs at a time, keeps every round, and evaluates the claim's ratio per
scenario on consecutive groups of ``--group`` rounds (each group is one re-timing as the
reproduction makes it) with the per-step median and the per-step minimum, and on all
rounds together.  The spread of the ratio over the groups is the noise of one re-timing.
Run it alone on the machine: its times are the point.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from crover_opt.reproduce.grid import COMPARISON_SCENARIOS, FULL, Grid
from crover_opt.reproduce.records import load_record
from crover_opt.reproduce.retime import retime_records, retimed_tp

ROOT = Path(__file__).resolve().parents[1]


def crover_records(out: Path):
    grid = Grid(FULL)
    records = []
    for scenario in COMPARISON_SCENARIOS.values():
        for n in FULL.sizes:
            for spec in grid.comparison_cell(scenario, "crover", n):
                record = load_record(out / "sweep" / "runs" / spec.run_id, spec)
                if record is not None:
                    records.append(record)
    return records


def ratios(records, rounds: dict, pick) -> dict:
    """Per scenario: the claim's max / min over sizes of the mean re-timed t_p per macro
    step, each run's steps reduced over ``rounds[run_id]`` (rounds x steps) by ``pick``."""
    out = {}
    for scenario in COMPARISON_SCENARIOS.values():
        per = {}
        for n in FULL.sizes:
            vals = []
            for r in records:
                if r.spec.scenario != scenario or r.spec.robots != n:
                    continue
                reduced = pick(np.asarray(rounds[r.run_id]), axis=0)
                vals.append(retimed_tp(r, {r.run_id: {"planning_s": reduced}}))
            per[n] = float(np.mean(vals))
        out[scenario] = {"per_size": per, "ratio": max(per.values()) / min(per.values())}
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=9)
    ap.add_argument("--group", type=int, default=3)
    ap.add_argument("--out", type=Path, default=ROOT / "results")
    ap.add_argument("--json", type=Path)
    args = ap.parse_args(argv)
    records = crover_records(args.out)
    rounds: dict[str, list] = {r.run_id: [] for r in records}
    for k in range(args.rounds):
        one = retime_records(records, 1, progress=False)
        for run_id, entry in one.items():
            rounds[run_id].append(entry["planning_s"])
        print(f"round {k + 1} of {args.rounds} done", flush=True)
    groups = [range(g, g + args.group) for g in range(0, args.rounds - args.group + 1,
                                                       args.group)]
    rows = []
    for name, pick in (("median", np.median), ("minimum", np.min)):
        for g in groups:
            sub = {rid: [v[i] for i in g] for rid, v in rounds.items()}
            rows.append((name, f"rounds {g.start + 1}-{g.stop}", ratios(records, sub, pick)))
        rows.append((name, f"all {args.rounds} rounds", ratios(records, rounds, pick)))
    scen = list(COMPARISON_SCENARIOS.values())
    print("| per-step statistic | rounds | " + " | ".join(f"{s}: max / min (t_p per macro "
                                                        f"step, s, by N_r)" for s in scen)
          + " |")
    print("|---|---|" + "---|" * len(scen))
    for name, label, res in rows:
        cells = []
        for s in scen:
            per = res[s]["per_size"]
            cells.append(f"**{res[s]['ratio']:.2f}** ("
                         + ", ".join(f"{n}: {v:.3f}" for n, v in per.items()) + ")")
        print(f"| {name} | {label} | " + " | ".join(cells) + " |")
    if args.json:
        args.json.write_text(json.dumps({"rounds": rounds, "rows": [
            {"statistic": n, "rounds": lab, "result": res} for n, lab, res in rows]}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
