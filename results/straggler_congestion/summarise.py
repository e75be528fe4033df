"""The stragglers' crowd price at 1000 robots: does ``planner.straggler_congestion`` help or
hurt on scenario1 and scenario2?

    crover sweep results/straggler_congestion/sweep.toml --out results/straggler_congestion/sweep
    .venv/bin/python results/straggler_congestion/summarise.py

For each map and setting (0: off, 0.13: the default since session 17, 0.26; the files here)
and seed,
from each finished run's metrics.json: arrival without contact, the simulated time until
the last robot arrived (``sim_time_s``), t_dest (the mean first arrival), D, and the
stragglers per macro step; then per setting the mean over seeds of the paired difference
against "off" (same seed: the same start positions).  Writes table.md and table.csv here.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
SETTINGS = {"-c0": "off", "-c013": "0.13", "-c026": "0.26"}
MAPS = ("scenario1", "scenario2")
QUANTITIES = (("sim_time_s", "last arrival (s)", 1), ("t_dest_s", "t_dest (s)", 1),
              ("D_mean_m", "D (m)", 2), ("t_s", "wall (s)", 0))


def collect(out: Path) -> list[dict]:
    from crover_opt.sweep import load_sweep

    rows = []
    for spec in load_sweep(HERE / "sweep.toml").runs:
        metrics_file = out / "runs" / spec.run_id / "metrics.json"
        if not metrics_file.exists():
            continue
        m = json.loads(metrics_file.read_text())
        stem = Path(str(spec.scenario)).stem
        base = next(name for name in MAPS if stem.startswith(name))
        rows.append({"map": base, "setting": SETTINGS[stem[len(base):]], "seed": spec.seed,
                     "success": bool(m["success"]), "contact": bool(m["contact"]),
                     **{key: m[key] for key, _, _ in QUANTITIES},
                     "stragglers_mean": float(np.mean(m["stragglers_per_macro_step"])),
                     "stragglers_max": int(np.max(m["stragglers_per_macro_step"])),
                     "commit": m["git_commit"][:7], "dirty": bool(m["git_dirty"])})
    return rows


def table(rows: list[dict]) -> str:
    commits = sorted({r["commit"] + ("+dirty" if r["dirty"] else "") for r in rows})
    lines = ["### The stragglers' crowd price at 1000 robots (C-ROVER, defaults otherwise)", "",
             "Made by `results/straggler_congestion/summarise.py` from runs at commit(s) "
             f"{', '.join(commits)}. Difference = the setting minus off, paired by seed; "
             "mean over the seeds where both arrived.", "",
             "| map | setting | seeds | arrived w/o contact | "
             + " | ".join(label for _, label, _ in QUANTITIES)
             + " | difference in last arrival (s) | difference in D (m) | stragglers mean / max |",
             "|---|---|---|---|" + "---|" * (len(QUANTITIES) + 3)]
    for base in MAPS:
        off = {r["seed"]: r for r in rows if r["map"] == base and r["setting"] == "off"}
        for setting in SETTINGS.values():
            group = [r for r in rows if r["map"] == base and r["setting"] == setting]
            if not group:
                continue
            ok = [r for r in group if r["success"] and not r["contact"]]
            means = [np.mean([r[k] for r in ok]) if ok else float("nan")
                     for k, _, _ in QUANTITIES]
            cells = [f"{v:.{d}f}" for v, (_, _, d) in zip(means, QUANTITIES, strict=True)]
            pairs = [(r, off[r["seed"]]) for r in ok if r["seed"] in off
                     and off[r["seed"]]["success"] and not off[r["seed"]]["contact"]]
            diff = {k: [a[k] - b[k] for a, b in pairs] for k in ("sim_time_s", "D_mean_m")}
            shown = {k: (f"{np.mean(v):+.1f} ({', '.join(f'{x:+.1f}' for x in v)})"
                         if v and setting != "off" else "") for k, v in diff.items()}
            lines.append(
                f"| {base} | {setting} | {', '.join(str(r['seed']) for r in group)} | "
                f"{len(ok)} of {len(group)} | {' | '.join(cells)} | {shown['sim_time_s']} | "
                f"{shown['D_mean_m']} | "
                f"{np.mean([r['stragglers_mean'] for r in group]):.0f} / "
                f"{max(r['stragglers_max'] for r in group)} |")
    return "\n".join(lines) + "\n"


def main() -> None:
    rows = collect(HERE / "sweep")
    if not rows:
        raise SystemExit("no finished run in results/straggler_congestion/sweep/runs")
    with open(HERE / "table.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    text = table(rows)
    (HERE / "table.md").write_text(text)
    print(text)


if __name__ == "__main__":
    main()
