"""Where (9i) binds at alpha 0.05, what would alpha 0.3 have planned from the same state?

Fig. 7's runs at the two alphas part from macro step 0 on, so their plans are never
compared at one state.  This takes every macro step of scenario2's alpha-0.05 C-ROVER runs
(the reproduction's Fig. 7 cell and the seed studies in ``results/alpha_seeds``) at which
a CVaR row binds, and solves (P) from that recorded state twice, cold (no warm start), at
alpha 0.05 and at alpha 0.3, all else the scenario's.  Per state it compares the planned
next mixtures: their mass within 1 m of an obstacle (Monte Carlo, the same draws for both)
and how many CVaR rows (9i) bind; and which components the alpha-0.05 plan uses that the
alpha-0.3 plan does not, with each component's distance to the nearest obstacle and its
standard deviation along that obstacle's normal (``scripts/alpha_wall_mass.py``).
Prints one line per state and the paired summary, and writes it with ``--markdown``.

    .venv/bin/python scripts/alpha_counterfactual.py [--robots 1000 250] [--json OUT] \\
        [--markdown OUT.md]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from crover_opt.gmm import GaussianMixture
from crover_opt.guidance import plan_estimate
from crover_opt.macro.guidance import first_transport
from crover_opt.macro.planner import MacroPlanner
from crover_opt.provenance import source_commit
from crover_opt.reproduce.grid import FULL, Grid
from crover_opt.reproduce.records import NEAR_OBSTACLE_M, near_obstacle_hits, plan_steps
from crover_opt.scenario import load_scenario
from crover_opt.sweep import load_sweep

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))   # scripts/ as a package
from scripts.alpha_wall_mass import component_split, plan_terms, weight_shift  # noqa: E402

STUDIES = {1000: ("alpha_seeds_1000.toml", "sweep1000"), 250: ("alpha_seeds.toml", "sweep")}


def alpha_runs(robots: int) -> list[Path]:
    """scenario2's C-ROVER runs at alpha 0.05 and ``robots`` robots: the reproduction's
    Fig. 7 cell (file seed, 1, 2) and the seed study's (``results/alpha_seeds``)."""
    runs = [ROOT / "results" / "sweep" / "runs" / s.run_id
            for s in Grid(FULL).alpha_cell(0.05, robots)]
    if robots in STUDIES:
        toml, folder = STUDIES[robots]
        study = ROOT / "results" / "alpha_seeds"
        runs += [study / folder / "runs" / s.run_id
                 for s in load_sweep(study / toml).runs if s.alpha == 0.05]
    return [r for r in runs if (r / "plan.json").is_file()]


MIN_WEIGHT = 1e-3   # a planned component counts above this weight (as alpha_spread.py)


def solve_state(planners, step, obstacles, spacing) -> dict:
    """Both alphas' plans from one recorded state: the row of ``--json``."""
    state = GaussianMixture.from_dict(plan_estimate(step))
    row, terms, plans = {"macro_step": step["macro_step"]}, {}, {}
    for a, planner in planners.items():
        problem, result = planner.plan(state, warm=False)
        planned = first_transport(problem, result)[1]   # as the run draws it
        rng = np.random.default_rng(step["macro_step"])  # the same draws for both
        tag = "005" if a == 0.05 else "03"
        row[f"near_{tag}"] = float(near_obstacle_hits(planned, obstacles, rng).mean())
        row[f"binding_{tag}"] = int(result.binding_rows)
        plans[a] = planned
        terms[a] = plan_terms(planned, obstacles, spacing, MIN_WEIGHT)
        row[f"components_{tag}"] = len(terms[a]["components"])
        row[f"d_{tag}"], row[f"sigma_n_{tag}"] = terms[a]["d"], terms[a]["sigma_n"]
    extra, shared = component_split(terms[0.05], terms[0.3])
    row["shift"] = weight_shift(plans[0.05], plans[0.3], obstacles)
    row["extra"] = [list(v) for v in extra]
    row["shared"] = [list(v) for v in shared]
    return row


def _sem(x) -> float:
    x = np.asarray(x, dtype=float)
    return float(x.std(ddof=1) / np.sqrt(len(x))) if len(x) > 1 else float("nan")


def summary(robots: int, rows: list[dict], runs: int) -> list[str]:
    """The paired summary of one swarm size's states, as markdown bullet lines."""
    if not rows:
        return [f"- {robots} robots: no binding state"]
    diff = np.array([r["near_005"] - r["near_03"] for r in rows])
    comp = np.array([r["components_005"] - r["components_03"] for r in rows], dtype=float)
    dd = np.array([r["d_005"] - r["d_03"] for r in rows])
    extra = [v for r in rows for v in r["extra"]]
    shared = [v for r in rows for v in r["shared"]]
    ex = np.array(extra, dtype=float).reshape(-1, 4)
    sh = np.array(shared, dtype=float).reshape(-1, 4)
    lines = [
        f"- **{robots} robots**: {len(rows)} binding states from {runs} runs; re-solved, a "
        f"CVaR row binds at alpha 0.05 in {sum(r['binding_005'] > 0 for r in rows)} and at "
        f"alpha 0.3 in {sum(r['binding_03'] > 0 for r in rows)} of {len(rows)}.",
        f"  - planned mass within {NEAR_OBSTACLE_M:g} m of an obstacle, alpha 0.05 minus 0.3: "
        f"mean {100 * diff.mean():+.3f} % (standard error {100 * _sem(diff):.3f} %, median "
        f"{100 * np.median(diff):+.3f} %); smaller at 0.05 at {int((diff < 0).sum())}, equal "
        f"at {int((diff == 0).sum())}, larger at {int((diff > 0).sum())}; mean "
        f"{100 * np.mean([r['near_005'] for r in rows]):.2f} % against "
        f"{100 * np.mean([r['near_03'] for r in rows]):.2f} %",
        f"  - planned components (weight above {MIN_WEIGHT:g}): "
        f"{np.mean([r['components_005'] for r in rows]):.2f} against "
        f"{np.mean([r['components_03'] for r in rows]):.2f} (more at 0.05 in "
        f"{int((comp > 0).sum())}, fewer in {int((comp < 0).sum())}); the planned mass's "
        f"weight-mean distance to the nearest obstacle {np.mean([r['d_005'] for r in rows]):.3f}"
        f" against {np.mean([r['d_03'] for r in rows]):.3f} m (difference {dd.mean():+.3f} m, "
        f"standard error {_sem(dd):.3f})",
    ]
    if len(ex) and len(sh):
        lines.append(
            f"  - the {len(ex)} components of the alpha-0.05 plans that the alpha-0.3 plans do "
            f"not use lie {ex[:, 0].mean():.2f} m from the nearest obstacle (standard error "
            f"{_sem(ex[:, 0]):.2f}) with a standard deviation of {ex[:, 1].mean():.2f} m "
            f"along its normal ({_sem(ex[:, 1]):.2f}), and {ex[:, 2].mean():.2f} m "
            f"({_sem(ex[:, 2]):.2f}) from the obstacle piece of the alpha-0.05 plan's "
            f"largest CVaR, and {100 * ex[:, 3].mean():.0f} % of them lie nearer another "
            f"piece; the {len(sh)} both plans use, {sh[:, 0].mean():.2f} m "
            f"({_sem(sh[:, 0]):.2f}), {sh[:, 1].mean():.2f} m ({_sem(sh[:, 1]):.2f}), "
            f"{sh[:, 2].mean():.2f} m ({_sem(sh[:, 2]):.2f}) and "
            f"{100 * sh[:, 3].mean():.0f} %")
    else:
        lines.append(f"  - the alpha-0.05 plans use {len(ex)} components the alpha-0.3 plans "
                     "do not")
    shift = [r["shift"] for r in rows]
    moved = np.array([t["moved"] for t in shift])
    col = lambda key: np.array([t[key] for t in shift])   # noqa: E731
    paired = {key: col(f"gain_{key}") - col(f"loss_{key}") for key in ("d", "sigma_n", "own_cvar")}
    se = {key: _sem(v[np.isfinite(v)]) for key, v in paired.items()}
    mean = {key: np.nanmean(v) for key, v in paired.items()}
    lines.append(
        f"  - weight moved by the smaller alpha (half the L1 distance of the planned "
        f"weights): mean {100 * moved.mean():.2f} % of the swarm (median "
        f"{100 * np.median(moved):.2f} %). Against the obstacle piece whose alpha-0.05 row the "
        f"alpha-0.3 plan comes nearest to violating, the GCs that gain weight lie "
        f"{np.nanmean(col('gain_d')):.2f} m from it with a standard deviation of "
        f"{np.nanmean(col('gain_sigma_n')):.2f} m along its normal and an own CVaR_0.05 of "
        f"{np.nanmean(col('gain_own_cvar')):+.2f} m; those that lose it, "
        f"{np.nanmean(col('loss_d')):.2f} m, {np.nanmean(col('loss_sigma_n')):.2f} m and "
        f"{np.nanmean(col('loss_own_cvar')):+.2f} m (gain minus loss, per state: distance "
        f"{mean['d']:+.2f} m, standard error {se['d']:.2f}; standard deviation "
        f"{mean['sigma_n']:+.2f} m ({se['sigma_n']:.2f}); own CVaR {mean['own_cvar']:+.2f} m "
        f"({se['own_cvar']:.2f}))")
    return lines


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robots", type=int, nargs="+", default=[1000, 250])
    ap.add_argument("--json", type=Path)
    ap.add_argument("--markdown", type=Path, help="write the summary here")
    args = ap.parse_args(argv)
    out, text, made_at = [], [], set()
    for robots in args.robots:
        scenario = {a: load_scenario("scenario2", robots=robots, alpha=a) for a in (0.05, 0.3)}
        obstacles = scenario[0.05].convex_obstacles
        spacing = float(scenario[0.05].planner.grid_spacing)
        # Solved cold (warm=False), so one planner per alpha serves every state.
        planners = {a: MacroPlanner(sc) for a, sc in scenario.items()}
        rows, runs = [], alpha_runs(robots)
        for run in runs:
            metrics = json.loads((run / "metrics.json").read_text())
            assert metrics["alpha"] == 0.05, run
            made_at.add(metrics.get("git_commit", "?")[:7])
            for step in plan_steps(run):
                if not step.get("binding_cvar_rows"):
                    continue
                r = {"robots": robots, "run": run.name,
                     **solve_state(planners, step, obstacles, spacing)}
                rows.append(r)
                print(f"{run.name} step {r['macro_step']}: planned mass within "
                      f"{NEAR_OBSTACLE_M:g} m {100 * r['near_005']:.2f} % (alpha 0.05, "
                      f"{r['binding_005']} binding, {r['components_005']} components) vs "
                      f"{100 * r['near_03']:.2f} % (alpha 0.3, {r['binding_03']} binding, "
                      f"{r['components_03']} components)", flush=True)
        text += summary(robots, rows, len(runs))
        out += rows
    print("\n".join(text))
    if args.json:
        args.json.write_text(json.dumps(out, indent=1))
    if args.markdown:
        commit = (source_commit() or "unknown")[:8]
        command = " ".join(["scripts/alpha_counterfactual.py", *sys.argv[1:]])
        head = ("### Alpha 0.05 against 0.3 from the same state, where (9i) binds\n\n"
                f"Made by `.venv/bin/python {command}` "
                f"at commit {commit}, from the committed records of scenario2's alpha-0.05 "
                "C-ROVER runs (the reproduction's three seeds and the seed studies of this "
                f"folder, made at {', '.join(sorted(made_at))}). Every macro step at which a CVaR "
                "row bound in the run is solved again from its recorded state, cold, at both "
                f"alphas; the planned next mixtures' mass within {NEAR_OBSTACLE_M:g} m of an "
                "obstacle is estimated from 4000 draws each (the same generator seed for "
                "both). Per-state rows are in counterfactual.json.\n\n")
        args.markdown.write_text(head + "\n".join(text) + "\n")


if __name__ == "__main__":
    main()
