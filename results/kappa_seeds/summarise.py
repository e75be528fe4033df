"""Table IV and Fig. 8 over many seeds: does kappa move the per-robot clearance?

    crover sweep results/kappa_seeds/kappa_seeds.toml --out results/kappa_seeds/sweep
    crover sweep results/kappa_seeds/kappa0_seeds.toml --out results/kappa_seeds/sweep0
    .venv/bin/python results/kappa_seeds/summarise.py

The reproduction's Table IV cell has three seeds per kappa (the scenario file's, 1 and 2),
too few to tell a difference of a few centimetres in Fig. 8's clearance from the spread the
start positions make (kappa 5: 0.164 +- 0.036 m, kappa 10: 0.170 +- 0.028 m).  This adds
the sweeps' seeds 3-22 to the reproduction's three (narrow_passages, 250 robots, C-ROVER
at kappa 5 and 10, and kappa 0 as ``--method kappa0``, round GCs; everything else the
defaults) and compares the settings seed by seed (each seed is one set of start positions,
run at every kappa):

* whether each run arrived without contact (Table IV: kappa 5 and 10 complete, kappa 0
  fails within the bound), the share of robots in the target at the end, and t;
* each run's median over its robots of the robot's minimum obstacle clearance over the
  whole trajectory (Fig. 8's quantity), its lower quartile, and D;
* the paired differences (kappa 10 minus kappa 5): mean with a 95 % t interval, the seeds
  where kappa 10 is larger, a two-sided sign test and Wilcoxon's signed-rank test
  (``crover_opt.reproduce.seeds.paired``).

The paper's "a large kappa causes the robots to cluster more tightly" is not measured here:
each robot's minimum distance to another robot over its run, the only inter-robot quantity
the summaries keep, sits at the controller's margin (0.024 m) for most robots at every
kappa (the median robot of the reproduction's six runs).

kappa 0's clearance is reported but not compared: its swarm stalls in front of the first
wall (Table IV's failure), so its robots' closest approaches are those of a queue that
never enters the passages.

Writes table.md, table.csv and kappa_seeds.png here.  Per-robot clearances come from each
run's summary.json, written from trajectories.npz when missing (the summaries are
committed, the trajectories are not).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
KAPPAS = (0.0, 5.0, 10.0)
SWEEPS = (("kappa_seeds.toml", "sweep"), ("kappa0_seeds.toml", "sweep0"))


def _key(kappa: float) -> str:
    return f"k{kappa:g}"


def _sweep_runs() -> dict:
    """(seed, kappa) -> run folder and spec of the sweeps' runs (kappa0's at kappa 0)."""
    from crover_opt.scenario import load_scenario
    from crover_opt.sweep import load_sweep

    file_kappa = float(load_scenario("narrow_passages", robots=25).planner.kappa)
    out = {}
    for toml, folder in SWEEPS:
        for s in load_sweep(HERE / toml).runs:
            kappa = 0.0 if s.method == "kappa0" else (file_kappa if s.kappa is None
                                                      else float(s.kappa))
            out[(s.seed, kappa)] = (HERE / folder / "runs" / s.run_id, s)
    return out


def _reproduction_runs() -> dict:
    """(seed, kappa) -> run folder and spec of the reproduction's Table IV cells (seed None:
    the scenario file's)."""
    from crover_opt.reproduce.grid import FULL, Grid

    grid = Grid(FULL)
    return {(s.seed, k): (ROOT / "results" / "sweep" / "runs" / s.run_id, s)
            for k in KAPPAS for s in grid.kappa_cell(k)}


def collect() -> list[dict]:
    """One row per seed that has a finished run at every kappa."""
    from crover_opt.reproduce.provenance import staleness
    from crover_opt.reproduce.records import ensure_summary, load_record, summary_matches

    runs = {**_reproduction_runs(), **_sweep_runs()}
    out = []
    for seed in sorted({s for s, _ in runs}, key=lambda s: -1 if s is None else s):
        row = {"seed": "file" if seed is None else seed}
        for k in KAPPAS:
            if (seed, k) not in runs:
                break
            folder, spec = runs[(seed, k)]
            record = load_record(folder, spec, stale_of=staleness)
            if record is None or not summary_matches(ensure_summary(record).summary,
                                                     record.metrics):
                break
            m = record.metrics
            clearance = record.per_robot("min_dio_per_robot_m")
            clearance = clearance[np.isfinite(clearance)]
            key = _key(k)
            row.update({f"{key}_ok": record.success,   # arrived, and without contact
                        f"{key}_reached_pct": 100 * m["reached_fraction"],
                        f"{key}_stopped": m["stopped"],
                        f"{key}_t_min": m["t_s"] / 60,
                        f"{key}_macro_steps": m["macro_steps"],
                        f"{key}_median_m": float(np.median(clearance)),
                        f"{key}_q1_m": float(np.percentile(clearance, 25)),
                        f"{key}_min_dio_m": m["min_dio_m"],
                        f"{key}_D_m": m["D_mean_m"],
                        f"{key}_commit": m["git_commit"][:7],
                        f"{key}_stale": record.stale or ""})
            row[f"{key}_clearances"] = clearance
        else:
            out.append(row)
    return out


def _mean(rows, key: str) -> float:
    return float(np.mean([r[key] for r in rows]))


def write(rows: list[dict]) -> None:
    from crover_opt.reproduce.seeds import paired_row, stale_sentence, write_seed_table

    write_seed_table(HERE / "table.csv", rows)
    commits = sorted({r[f"{_key(k)}_commit"] for r in rows for k in KAPPAS})
    stale = sorted({f"{r['seed']} at kappa {k:g} ({r[f'{_key(k)}_stale']})" for r in rows
                    for k in KAPPAS if r[f"{_key(k)}_stale"]})
    n = len(rows)
    lines = [f"### Table IV and Fig. 8 over {n} seeds (narrow_passages, 250 robots)", "",
             "Made by `results/kappa_seeds/summarise.py` from runs at commit(s) "
             f"{', '.join(commits)}: the reproduction's three seeds (file, 1, 2) and the "
             "seeds 3-22 of `kappa_seeds.toml` (C-ROVER at kappa 5 and 10) and "
             "`kappa0_seeds.toml` (kappa 0: `--method kappa0`, round GCs). Each seed is one "
             "set of start positions, run at every kappa. D is the mean path until each "
             "robot first enters the target (a robot that never does counts its whole path). "
             + stale_sentence(stale),
             "",
             "| kappa | arrived without contact | robots in the target at the end (%, mean) "
             "| t (min, mean) | median per-robot min d_io (m, mean over seeds) | D (m) |",
             "|---|---|---|---|---|---|"]
    for k in KAPPAS:
        key = _key(k)
        ok = sum(r[f"{key}_ok"] for r in rows)
        lines.append(f"| {k:g} | {ok} of {n} | {_mean(rows, f'{key}_reached_pct'):.1f} | "
                     f"{_mean(rows, f'{key}_t_min'):.2f} | {_mean(rows, f'{key}_median_m'):.3f}"
                     f" | {_mean(rows, f'{key}_D_m'):.2f} |")
    lines += ["", "Paired by seed, kappa 10 minus kappa 5:", "",
              "| quantity | kappa 10 (mean over seeds) | kappa 5 | mean difference "
              "[95 % t interval] | seeds larger at kappa 10 | sign test p | Wilcoxon p |",
              "|---|---|---|---|---|---|---|"]
    for label, name, digits in (("median per-robot min d_io (m)", "median_m", 3),
                                ("lower quartile of per-robot min d_io (m)", "q1_m", 3),
                                ("D (m)", "D_m", 2), ("t (min)", "t_min", 3)):
        lines.append(paired_row(label, [r[f"k10_{name}"] for r in rows],
                                [r[f"k5_{name}"] for r in rows], digits))
    pooled = {k: np.concatenate([r[f"{_key(k)}_clearances"] for r in rows]) for k in KAPPAS}
    lines += ["", "Robot-runs whose minimum clearance is below 0.05 / 0.1 / 0.2 m (pooled): "
              + "; ".join(f"kappa {k:g}: " + " / ".join(str(int((pooled[k] < d).sum()))
                                                      for d in (0.05, 0.1, 0.2))
                          + f" of {pooled[k].size}" for k in KAPPAS) + ".", "",
              "| seed | arrived 0 / 5 / 10 | reached at the end, kappa 0 (%) | median min d_io "
              "5 / 10 (m) | D 5 / 10 (m) |", "|---|---|---|---|---|"]
    for r in rows:
        arrived = " / ".join("yes" if r[f"{_key(k)}_ok"] else "no" for k in KAPPAS)
        lines.append(f"| {r['seed']} | {arrived} | {r['k0_reached_pct']:.1f} | "
                     f"{r['k5_median_m']:.3f} / {r['k10_median_m']:.3f} | "
                     f"{r['k5_D_m']:.2f} / {r['k10_D_m']:.2f} |")
    (HERE / "table.md").write_text("\n".join(lines) + "\n")


def figure(rows: list[dict]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (left, right) = plt.subplots(1, 2, figsize=(11, 4.2))
    pooled = {k: np.concatenate([r[f"{_key(k)}_clearances"] for r in rows]) for k in KAPPAS}
    top = float(np.percentile(np.concatenate([pooled[5.0], pooled[10.0]]), 99))
    bins = np.linspace(0.0, top, 61)
    for k, colour in zip(KAPPAS, ("tab:grey", "tab:blue", "tab:orange"), strict=True):
        ok = sum(r[f"{_key(k)}_ok"] for r in rows)
        left.hist(pooled[k], bins=bins, histtype="step", lw=1.6, color=colour,
                  label=f"kappa {k:g} ({ok} of {len(rows)} runs arrived)")
    left.set(xlabel="robot's minimum obstacle clearance over its trajectory (m)",
             ylabel="robots (pooled over seeds)",
             title=f"narrow_passages, 250 robots, {len(rows)} seeds")
    left.legend(title="clearances beyond the 99th percentile of kappa 5/10 not drawn",
                title_fontsize="small", fontsize="small")
    five = np.array([r["k5_median_m"] for r in rows])
    ten = np.array([r["k10_median_m"] for r in rows])
    right.scatter(five, ten, s=18, color="tab:green", label="one seed (same start positions)")
    span = [min(five.min(), ten.min()) - 0.01, max(five.max(), ten.max()) + 0.01]
    right.plot(span, span, "k--", lw=1, label="equal")
    right.set(xlabel="median clearance at kappa 5 (m)", ylabel="median clearance at kappa 10 (m)",
              title="paired by seed")
    right.legend(loc="best")
    fig.tight_layout()
    fig.savefig(HERE / "kappa_seeds.png", dpi=120)
    plt.close(fig)


def main(argv=None) -> int:
    import argparse

    argparse.ArgumentParser(description=__doc__.splitlines()[0]).parse_args(argv)
    rows = collect()
    if len(rows) < 2:
        print(f"only {len(rows)} seeds with a finished run at every kappa on disk",
              file=sys.stderr)
        return 1
    write(rows)
    figure(rows)
    print((HERE / "table.md").read_text())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
