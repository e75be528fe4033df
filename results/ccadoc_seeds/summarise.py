"""Table III's CC-ADOC cell at 1000 robots over more seeds: does it fail scenario2?

    crover sweep results/ccadoc_seeds/ccadoc_seeds.toml --out results/ccadoc_seeds/sweep
    .venv/bin/python results/ccadoc_seeds/summarise.py

The paper's CC-ADOC fails scenario2 at 1000 robots (Table III: NaN; section VII-B.2: it
"lacks spatial risk severity distribution modeling, leading to path failures in high-risk
regions, so some robots fail to reach the target area").  The reproduction runs it once
per size (the scenario file's seed), and that run arrives.  This adds seeds 1-10 and lists
every run's outcome from its metrics.json, beside the reproduction's C-ROVER cell at the
same size.  Writes table.md here.
"""

from __future__ import annotations

import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]


def _row(folder: Path, spec) -> dict | None:
    """One finished run's outcome (None when the folder has no metrics.json)."""
    from crover_opt.reproduce.provenance import staleness
    from crover_opt.reproduce.records import load_record

    record = load_record(folder, spec, stale_of=staleness)
    if record is None:
        return None
    m = record.metrics
    return {"run": folder.name, "stopped": m["stopped"], "ok": record.success,
            "reached": 100 * m["reached_fraction"], "stale": record.stale,
            "min_dio": m["min_dio_m"], "min_dij": m["min_dij_m"], "D": m["D_mean_m"],
            "t_min": m["t_s"] / 60, "commit": m["git_commit"][:7]}


def main() -> int:
    from crover_opt.reproduce.grid import FULL, Grid
    from crover_opt.reproduce.seeds import stale_sentence
    from crover_opt.sweep import load_sweep

    grid = Grid(FULL)
    reproduction = ROOT / "results" / "sweep" / "runs"
    ccadoc = [(reproduction / s.run_id, s)
              for s in grid.comparison_cell("scenario2", "cc-adoc", 1000)]
    ccadoc += [(HERE / "sweep" / "runs" / s.run_id, s)
               for s in load_sweep(HERE / "ccadoc_seeds.toml").runs]
    crover = [(reproduction / s.run_id, s)
              for s in grid.comparison_cell("scenario2", "crover", 1000)]
    rows = {name: [r for r in (_row(folder, spec) for folder, spec in runs) if r is not None]
            for name, runs in (("cc-adoc", ccadoc), ("crover", crover))}
    if not rows["cc-adoc"]:
        print("no finished CC-ADOC run on disk", file=sys.stderr)
        return 1
    commits = sorted({r["commit"] for rs in rows.values() for r in rs})
    done = rows["cc-adoc"]
    stale = [f"{r['run']} ({r['stale']})" for rs in rows.values() for r in rs if r["stale"]]
    lines = ["### CC-ADOC on scenario2 at 1000 robots, over seeds", "",
             f"Made by `results/ccadoc_seeds/summarise.py` from runs at commit(s) "
             f"{', '.join(commits)}: the reproduction's run (the scenario file's seed) and "
             "`ccadoc_seeds.toml`'s seeds 1-10; below them the reproduction's C-ROVER cell. "
             "The paper's CC-ADOC fails this cell (Table III: NaN). "
             + stale_sentence(stale),
             "",
             f"CC-ADOC arrived without contact in {sum(r['ok'] for r in done)} of "
             f"{len(done)} runs.", "",
             "| method | run | stopped | arrived without contact | reached (%) | min d_io (m) "
             "| min d_ij (m) | D (m) | t (min) |", "|---|---|---|---|---|---|---|---|---|"]
    for name, rs in rows.items():
        for r in rs:
            lines.append(f"| {name} | {r['run']} | {r['stopped']} | "
                         f"{'yes' if r['ok'] else 'no'} | {r['reached']:.1f} | "
                         f"{r['min_dio']:.3f} | {r['min_dij']:.3f} | {r['D']:.2f} | "
                         f"{r['t_min']:.2f} |")
    (HERE / "table.md").write_text("\n".join(lines) + "\n")
    print((HERE / "table.md").read_text())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
