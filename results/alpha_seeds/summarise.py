"""Fig. 7 over many seeds (250 and 1000 robots): does alpha move the per-robot clearance?

    crover sweep results/alpha_seeds/alpha_seeds.toml --out results/alpha_seeds/sweep
    .venv/bin/python results/alpha_seeds/summarise.py
    crover sweep results/alpha_seeds/alpha_seeds_1000.toml --out results/alpha_seeds/sweep1000
    .venv/bin/python results/alpha_seeds/summarise.py --robots 1000

The reproduction's Fig. 7 cell has three seeds per alpha (the scenario file's, 1 and 2),
too few to tell a small effect from the spread the seeds make.  This adds a sweep's seeds
(3-22 at 250 robots; from 3 on at 1000) to the reproduction's three (scenario2, C-ROVER,
alpha 0.05 and 0.3, everything else the defaults) and compares the two alphas seed by
seed (each seed is one set of start positions, run at both alphas):

* each run's median over its robots of the robot's minimum obstacle clearance over the
  whole trajectory (Fig. 7's quantity), its lower quartile, and D;
* the paired differences (alpha 0.05 minus alpha 0.3): mean with a 95 % t interval, the
  seeds where 0.05 is larger, a two-sided sign test and Wilcoxon's signed-rank test;
* the macro steps at which a CVaR row (9i) binds (plan.json);
* the planned mixtures' mass within 1 m of an obstacle, pooled over the run's macro steps
  (``reproduce.records.planned_mass_near``, Monte Carlo): the plan-level side of Fig. 7.

Writes table.md, table.csv and alpha_seeds.png here (table_1000.md, table_1000.csv and
alpha_seeds_1000.png with ``--robots 1000``, the paper's size, from alpha_seeds_1000.toml).
Per-robot clearances come from each run's summary.json, written from trajectories.npz when
missing (the sweep's summaries are committed, the trajectories are not).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
ALPHAS = (0.05, 0.3)
ROBOTS = 250                  # set by --robots
SWEEPS = {250: ("alpha_seeds.toml", "sweep", ""), 1000: ("alpha_seeds_1000.toml", "sweep1000",
                                                          "_1000")}


def _files() -> tuple[str, str, str]:
    """The sweep file, its output folder and the suffix of this size's outputs."""
    return SWEEPS[ROBOTS]


def _sweep_runs() -> dict:
    """(seed, alpha) -> run folder and spec of the sweep's runs."""
    from crover_opt.sweep import load_sweep

    toml, folder, _ = _files()
    sweep = load_sweep(HERE / toml)
    return {(s.seed, s.alpha): (HERE / folder / "runs" / s.run_id, s) for s in sweep.runs}


def _reproduction_runs() -> dict:
    """(seed, alpha) -> run folder and spec of the reproduction's Fig. 7 cell at 250 robots
    (seed None: the scenario file's)."""
    from crover_opt.reproduce.grid import FULL, Grid

    grid = Grid(FULL)
    return {(s.seed, a): (ROOT / "results" / "sweep" / "runs" / s.run_id, s)
            for a in ALPHAS for s in grid.alpha_cell(a, ROBOTS)}


def collect() -> list[dict]:
    from crover_opt.reproduce.provenance import staleness
    from crover_opt.reproduce.records import (
        ensure_summary,
        load_record,
        planned_mass_near,
        summary_matches,
    )
    from crover_opt.reproduce.tables import binding_steps
    from crover_opt.scenario import load_scenario

    obstacles = load_scenario("scenario2", robots=25).convex_obstacles
    runs = {**_reproduction_runs(), **_sweep_runs()}
    out = []
    for seed in sorted({s for s, _ in runs}, key=lambda s: -1 if s is None else s):
        row = {"seed": "file" if seed is None else seed}
        for a in ALPHAS:
            folder, spec = runs[(seed, a)]
            record = load_record(folder, spec, stale_of=staleness)
            if record is None or not summary_matches(ensure_summary(record).summary,
                                                     record.metrics):
                break
            clearance = record.per_robot("min_dio_per_robot_m")
            clearance = clearance[np.isfinite(clearance)]
            binding, steps = binding_steps([record])
            key = f"a{a:g}"
            row.update({f"{key}_median_m": float(np.median(clearance)),
                        f"{key}_q1_m": float(np.percentile(clearance, 25)),
                        f"{key}_D_m": record.metrics["D_mean_m"],
                        f"{key}_planned_near_pct": 100 * planned_mass_near(record,
                                                                           obstacles)[0],
                        f"{key}_success": record.success, f"{key}_contact": record.contact,
                        f"{key}_binding_steps": binding, f"{key}_macro_steps": steps,
                        f"{key}_commit": record.metrics["git_commit"][:7],
                        f"{key}_stale": record.stale or ""})
            row[f"{key}_clearances"] = clearance
        else:
            out.append(row)
    return out


def write(rows: list[dict]) -> None:
    from crover_opt.reproduce.seeds import paired_row, stale_sentence, write_seed_table

    suffix = _files()[2]
    write_seed_table(HERE / f"table{suffix}.csv", rows)
    commits = sorted({r[f"a{a:g}_commit"] for r in rows for a in ALPHAS})
    stale = sorted({f"{r['seed']} at alpha {a:g} ({r[f'a{a:g}_stale']})" for r in rows
                    for a in ALPHAS if r[f"a{a:g}_stale"]})
    quantities = (("median per-robot min d_io (m)", "median_m", 3),
                  ("lower quartile of per-robot min d_io (m)", "q1_m", 3),
                  ("D (m)", "D_m", 2),
                  ("planned mass within 1 m of obstacles, over the macro steps (%)",
                   "planned_near_pct", 2))
    lines = [f"### Fig. 7 at {ROBOTS} robots over {len(rows)} seeds (scenario2, C-ROVER)", "",
             f"Made by `results/alpha_seeds/summarise.py` from runs at commit(s) "
             f"{', '.join(commits)}: the reproduction's three seeds (file, 1, 2) and "
             f"`{_files()[0]}`'s seeds from 3 on. Paired by seed (the same start positions at "
             "both alphas); difference = alpha 0.05 minus alpha 0.3. "
             + stale_sentence(stale),
             "",
             "| quantity | alpha 0.05 (mean over seeds) | alpha 0.3 | mean difference "
             "[95 % t interval] | seeds larger at 0.05 | sign test p | Wilcoxon p |",
             "|---|---|---|---|---|---|---|"]
    for label, key, digits in quantities:
        lines.append(paired_row(label, [r[f"a0.05_{key}"] for r in rows],
                                [r[f"a0.3_{key}"] for r in rows], digits))
    ok = {a: sum(r[f"a{a:g}_success"] and not r[f"a{a:g}_contact"] for r in rows)
          for a in ALPHAS}
    bind = {a: (sum(r[f"a{a:g}_binding_steps"] for r in rows),
                sum(r[f"a{a:g}_macro_steps"] for r in rows)) for a in ALPHAS}
    near = {a: np.concatenate([r[f"a{a:g}_clearances"] for r in rows]) for a in ALPHAS}
    lines += ["", "Robot-runs whose minimum clearance is below 0.1 / 0.25 / 0.5 m (pooled): "
              + "; ".join(f"alpha {a:g}: " + " / ".join(str(int((near[a] < d).sum()))
                                                      for d in (0.1, 0.25, 0.5))
                          + f" of {near[a].size}" for a in ALPHAS) + "."]
    lines += ["", f"Runs arrived without contact: {ok[0.05]} of {len(rows)} at alpha 0.05, "
              f"{ok[0.3]} of {len(rows)} at 0.3. Macro steps with a binding CVaR row (9i): "
              f"{bind[0.05][0]} of {bind[0.05][1]} at alpha 0.05, {bind[0.3][0]} of "
              f"{bind[0.3][1]} at 0.3.", "",
              "| seed | median min d_io 0.05 / 0.3 (m) | D 0.05 / 0.3 (m) | binding steps "
              "0.05 / 0.3 |", "|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['seed']} | {r['a0.05_median_m']:.3f} / {r['a0.3_median_m']:.3f} "
                     f"| {r['a0.05_D_m']:.2f} / {r['a0.3_D_m']:.2f} | "
                     f"{r['a0.05_binding_steps']} of {r['a0.05_macro_steps']} / "
                     f"{r['a0.3_binding_steps']} of {r['a0.3_macro_steps']} |")
    (HERE / f"table{suffix}.md").write_text("\n".join(lines) + "\n")


def figure(rows: list[dict]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (left, right) = plt.subplots(1, 2, figsize=(11, 4.2))
    top = max(float(np.concatenate([r[f"a{a:g}_clearances"] for r in rows]).max())
              for a in ALPHAS)
    bins = np.linspace(0.0, top, 61)
    for a, colour in zip(ALPHAS, ("tab:blue", "tab:orange"), strict=True):
        pooled = np.concatenate([r[f"a{a:g}_clearances"] for r in rows])
        left.hist(pooled, bins=bins, histtype="step", lw=1.6, color=colour,
                  label=f"alpha {a:g} ({pooled.size} robot-runs)")
    left.set(xlabel="robot's minimum obstacle clearance over its trajectory (m)",
             ylabel="robots (pooled over seeds)",
             title=f"scenario2, {ROBOTS} robots, {len(rows)} seeds")
    left.legend()
    lo = np.array([r["a0.05_median_m"] for r in rows])
    hi = np.array([r["a0.3_median_m"] for r in rows])
    right.scatter(hi, lo, s=18, color="tab:green", label="one seed (same start positions)")
    span = [min(lo.min(), hi.min()) - 0.05, max(lo.max(), hi.max()) + 0.05]
    right.plot(span, span, "k--", lw=1, label="equal")
    right.set(xlabel="median clearance at alpha 0.3 (m)",
              ylabel="median clearance at alpha 0.05 (m)", title="paired by seed")
    right.legend(loc="best")
    fig.tight_layout()
    fig.savefig(HERE / f"alpha_seeds{_files()[2]}.png", dpi=120)
    plt.close(fig)


def main(argv=None) -> int:
    import argparse

    global ROBOTS
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robots", type=int, default=250, choices=sorted(SWEEPS))
    ROBOTS = parser.parse_args(argv).robots
    rows = collect()
    if len(rows) < 2:
        print(f"only {len(rows)} complete seed pairs on disk", file=sys.stderr)
        return 1
    write(rows)
    figure(rows)
    print((HERE / f"table{_files()[2]}.md").read_text())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
