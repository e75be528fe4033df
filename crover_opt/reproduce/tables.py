"""Tables II-V (and the data of Fig. 7 and of the convergence figure), ours beside the
paper's.

Each table is a CSV (every number: means, standard deviations over the seeds, worst
cases, the paper's values in columns named ``paper ...``) and a Markdown file (``mean ±
sd`` over the seeds, the paper's values in columns headed ``paper:``).  A cell's t, t_p,
D and E are means over its successful runs (NaN when none succeeded, as the paper's
tables); its distances are over every finished run.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..macro.problem import BINDING_TOLERANCE
from . import paper
from .grid import ALPHAS, COMPARISON_SCENARIOS, KAPPAS, LABS, TABLE_METHODS, Grid
from .output import write_table
from .records import Results, RunRecord, Stat, dmpc_time_per_robot, median_clearance, stat

__all__ = ["comparison_table", "alpha_table", "kappa_table", "lab_table",
           "convergence_table", "CONVENTIONS"]

CONVENTIONS = ("Ours: mean ± standard deviation over the cell's runs (seeds); t, t_p, D "
               "and E over the successful runs only (NaN: none succeeded: not every robot "
               "arrived without contact within the bounds), distances over every finished "
               "run. 'ok / runs / planned': successful, finished and planned runs (a run "
               "stopped at the wall-time bound failed for want of time on this machine, not "
               "necessarily of its planner). Columns "
               "headed 'paper:' are the paper's own numbers (crover_opt/reproduce/paper.py), "
               "not ours; blank where the paper has no such row.")


def _s(values) -> Stat:
    return stat(values)


def _ok(cell: list[RunRecord]) -> list[RunRecord]:
    return [r for r in cell if r.success]


def _count(cell: list[RunRecord], specs, results: Results) -> str:
    """'ok / finished / planned', with the stale runs and those that raised."""
    stale = sum(1 for r in cell if r.stale)
    raised = sum(1 for s in specs if s.run_id in results.errors)
    wall = sum(1 for r in cell if r.metrics.get("stopped") == "max_wall_time")
    if not cell and not raised:
        return "not run"
    return f"{len(_ok(cell))} / {len(cell)} / {len(specs)}" + "".join(
        f" ({k} {what})" for k, what in ((stale, "stale"), (raised, "raised"),
                                         (wall, "at the wall-time bound")) if k)


def _pair(t: Stat, tp: Stat) -> str:
    return f"{t.text()} ({tp.text()})"


def _p(x: float) -> float | None:
    return None if x is None or (isinstance(x, float) and math.isnan(x)) else x


def comparison_table(out: Path, grid: Grid, results: Results, part: str) -> list[Path]:
    """Table II (``part="table2"``, scenario1) or III (``"table3"``, scenario2)."""
    scenario = COMPARISON_SCENARIOS[part]
    ref = paper.comparison(2 if part == "table2" else 3)
    label = "Table II" if part == "table2" else "Table III"
    rows, md = [], []
    for n in grid.profile.sizes:
        for m in TABLE_METHODS:
            specs = grid.comparison_cell(scenario, m, n)
            cell = results.cell(specs)
            ok = _ok(cell)
            t = _s(r.value("t_s") / 60 for r in ok)
            tp = _s(r.value("t_p_s") / 60 for r in ok)
            tpm = _s(r.value("t_p_per_macro_step_s") for r in cell)
            d = _s(r.value("D_mean_m") for r in ok)
            dij = _s(r.value("min_dij_m") for r in cell)
            dio = _s(r.value("min_dio_m") for r in cell)
            e = _s(r.value("E_mean") for r in ok)
            reached = _s(100 * r.value("reached_fraction") for r in cell)
            p = ref.get((n, m), {})
            rows.append([n, m, len(specs), len(cell), len(ok), sum(bool(r.stale) for r in cell),
                         sum(r.metrics.get("stopped") == "max_wall_time" for r in cell),
                         t.mean, t.sd, tp.mean, tp.sd, tpm.mean, d.mean, d.sd, dij.mean,
                         dij.sd, dij.lo, dio.mean, dio.sd, dio.lo, e.mean, e.sd,
                         reached.mean, sum(r.contact for r in cell),
                         sum(int(r.metrics.get("solver_failures") or 0) for r in cell),
                         *(_p(p.get(k)) for k in ("t_min", "t_p_min", "D_m", "min_dij_m",
                                                  "min_dio_m", "E"))])
            md.append([n, m, _count(cell, specs, results),
                       _pair(t, tp), d.text(), dij.text(3), dio.text(3), e.text(0),
                       reached.text(0),
                       _paper_pair(p.get("t_min"), p.get("t_p_min")) if p else "",
                       _paper(p.get("D_m")), _paper(p.get("min_dij_m")),
                       _paper(p.get("min_dio_m")), _paper(p.get("E"))])
    cols = ["N_r", "method", "planned runs", "finished runs", "successful runs", "stale runs",
            "wall-time stops", "t (min)", "t sd", "t_p (min)", "t_p sd",
            "t_p per macro step (s)", "D (m)", "D sd", "min d_ij (m)", "min d_ij sd",
            "min d_ij worst (m)", "min d_io (m)",
            "min d_io sd", "min d_io worst (m)", "E", "E sd", "reached (%)", "contact runs",
            "solver failures", "paper t (min)", "paper t_p (min)", "paper D (m)",
            "paper min d_ij (m)", "paper min d_io (m)", "paper E"]
    md_cols = ["N_r", "method", "ok / runs / planned", "t (t_p) (min)", "D (m)",
               "min d_ij (m)", "min d_io (m)", "E", "reached (%)", "paper: t (t_p) (min)",
               "paper: D (m)", "paper: min d_ij (m)", "paper: min d_io (m)", "paper: E"]
    return write_table(out, f"{part}_{scenario}", f"{label}: {scenario}, C-ROVER and the "
                       "baselines (ours; the paper's in the 'paper:' columns)", cols, rows,
                       CONVENTIONS, md_cols, md)


def _paper(x) -> str:
    if x is None:
        return ""
    return "NaN" if math.isnan(x) else f"{x:g}"


def _paper_pair(t, tp) -> str:
    if t is None:
        return ""
    return _paper(t) + ("" if tp is None or math.isnan(tp) else f" ({tp:g})")


def _quartiles(cell: list[RunRecord]) -> tuple[float, float, float]:
    arrays = [r.per_robot("min_dio_per_robot_m") for r in cell]
    arrays = [a[np.isfinite(a)] for a in arrays if a is not None]
    if not arrays or not sum(a.size for a in arrays):
        return (math.nan,) * 3
    return tuple(float(v) for v in np.percentile(np.concatenate(arrays), [25, 50, 75]))


def binding_steps(cell: list[RunRecord]) -> tuple[int, int]:
    """Macro steps at which a CVaR row (9i) binds, and all macro steps, over the cell's runs
    (plan.json's ``binding_cvar_rows``): where alpha can change a plan at all."""
    binding = total = 0
    for record in cell:
        for step in record.plans():
            rows = step.get("binding_cvar_rows")
            if rows is None:
                continue
            total += 1
            binding += int(rows > 0)
    return binding, total


def alpha_table(out: Path, grid: Grid, results: Results) -> list[Path]:
    """Fig. 7's numbers: per-robot minimum obstacle clearance and D at each alpha, for each
    of Fig. 7's swarm sizes."""
    rows, md = [], []
    sizes = grid.profile.alpha_sizes
    for n in sizes:
        for a in ALPHAS:
            specs = grid.alpha_cell(a, n)
            cell = results.cell(specs)
            q1, q2, q3 = _quartiles(cell)
            per = _s(median_clearance(r) for r in cell)
            d = _s(r.value("D_mean_m") for r in cell)
            ref = paper.FIG7_D.get(a) if n == paper.FIG7_ROBOTS else None
            binding, steps = binding_steps(cell)
            rows.append([n, a, len(specs), len(cell), len(_ok(cell)), q1, q2, q3, per.mean,
                         per.sd, _s(r.value("min_dio_m") for r in cell).lo, d.mean, d.sd,
                         binding, steps, ref])
            md.append([n, a, _count(cell, specs, results),
                       f"{q2:.3f}" if math.isfinite(q2) else "NaN",
                       f"{q1:.3f}-{q3:.3f}" if math.isfinite(q1) else "NaN", per.text(3),
                       d.text(), f"{binding} of {steps}", _paper(ref)])
    return write_table(
        out, "fig7_alpha", f"Fig. 7 data: scenario2, {' and '.join(map(str, sizes))} robots "
        f"(the paper's: {paper.FIG7_ROBOTS})",
        ["robots", "alpha", "planned runs", "finished runs", "successful runs",
         "per-robot min d_io q1 (m)", "median (m)", "q3 (m)", "per-run median mean (m)",
         "per-run median sd (m)", "min d_io (m)", "D (m)", "D sd",
         "macro steps with a binding CVaR row", "macro steps", "paper D (m)"], rows,
        "Per-robot min d_io: each robot's minimum distance to obstacles over its whole "
        "trajectory, pooled over the runs (quartiles) and as each run's median (mean ± sd "
        "over seeds). D over every finished run. Binding: macro steps of the cell's runs "
        f"at which a CVaR row (9i) of the plan binds (within {BINDING_TOLERANCE:g} m of "
        "epsilon), of all "
        "their macro steps; only there can alpha change a plan. 'paper:' the paper's text "
        f"after Fig. 7 (its {paper.FIG7_ROBOTS} robots only).",
        ["robots", "alpha", "ok / runs / planned", "median per-robot min d_io (m)",
         "quartiles (m)", "per-run median (m)", "D (m)", "binding macro steps",
         "paper: D (m)"], md)


def kappa_table(out: Path, grid: Grid, results: Results) -> list[Path]:
    """Table IV: narrow_passages, kappa 0 (``kappa0``), 5 and 10."""
    ref = paper.kappa_table()
    rows, md = [], []
    for k in KAPPAS:
        specs = grid.kappa_cell(k)
        cell = results.cell(specs)
        ok = _ok(cell)
        t = _s(r.value("t_s") / 60 for r in ok)
        tp = _s(r.value("t_p_s") / 60 for r in ok)
        d = _s(r.value("D_mean_m") for r in ok)
        d_all = _s(r.value("D_mean_m") for r in cell)
        reached = _s(100 * r.value("reached_fraction") for r in cell)
        med = _s(median_clearance(r) for r in cell)
        steps = _s(r.value("macro_steps") for r in cell)
        p = ref[k]
        rows.append([k, specs[0].method, len(specs), len(cell), len(ok), t.mean, t.sd,
                     tp.mean, tp.sd, d.mean, d.sd, d_all.mean, steps.mean, reached.mean,
                     med.mean, med.sd, _s(r.value("min_dio_m") for r in cell).lo,
                     _s(r.value("min_dij_m") for r in cell).lo, p["t_min"], p["t_p_min"],
                     p["D_m"]])
        md.append([f"{k:g}", specs[0].method, _count(cell, specs, results),
                   _pair(t, tp), d.text(), d_all.text(), steps.text(1), reached.text(0),
                   med.text(3), _paper_pair(p["t_min"], p["t_p_min"]), _paper(p["D_m"])])
    n = grid.profile.kappa_robots
    return write_table(
        out, "table4_kappa", f"Table IV: narrow_passages, {n} robots (the paper's: 250)",
        ["kappa", "method", "planned runs", "finished runs", "successful runs", "t (min)",
         "t sd", "t_p (min)", "t_p sd", "D (m)", "D sd", "D every run (m)", "macro steps",
         "reached (%)", "median per-robot min d_io (m)", "median sd", "min d_io (m)",
         "min d_ij (m)", "paper t (min)", "paper t_p (min)", "paper D (m)"], rows,
        CONVENTIONS + " kappa 0 is the method kappa0 (round GCs). 'D every run' includes "
        "the failed runs (robots that never arrived count their whole path). The paper's "
        "kappa 0 run fails within its bound, yet its table prints a t.",
        ["kappa", "method", "ok / runs / planned", "t (t_p) (min)", "D (m)", "D every run (m)",
         "macro steps", "reached (%)", "median per-robot min d_io (m)",
         "paper: t (t_p) (min)", "paper: D (m)"], md)


def lab_table(out: Path, grid: Grid, results: Results) -> list[Path]:
    """Table V: the lab scenarios, with the exact DMPC's solver time per robot."""
    ref = paper.lab_table()
    rows, md = [], []
    for lab in LABS:
        specs = grid.lab_cell(lab)
        cell = results.cell(specs)
        arrive = []
        for r in cell:
            f = r.per_robot("first_arrival_s")
            arrive.append(float(np.nanmean(f)) if f is not None and np.isfinite(f).any()
                          else math.nan)
        vals = {
            "t_dest_s": _s(arrive), "t_last_s": _s(r.value("t_dest_s") for r in cell),
            "t_p_s": _s(r.value("t_p_s") for r in cell), "t_s": _s(r.value("t_s") for r in cell),
            "t_cal_s": _s(dmpc_time_per_robot(r.metrics) for r in cell),
            "D_m": _s(r.value("D_mean_m") for r in cell),
            "min_dio_m": _s(r.value("min_dio_m") for r in cell),
            "min_dij_m": _s(r.value("min_dij_m") for r in cell),
        }
        p = ref[lab]
        robot = cell[0].metrics.get("robot_model") if cell else None
        n = cell[0].metrics.get("n_robots") if cell else specs[0].robots
        controller = ",".join(sorted({str(r.metrics.get("controller")) for r in cell}))
        rows.append([lab, robot, n, paper.TABLE5_ROBOTS[lab], controller, len(specs),
                     len(cell), len(_ok(cell)),
                     _s(100 * r.value("reached_fraction") for r in cell).mean,
                     *(x for k in vals for x in (vals[k].mean, vals[k].sd)),
                     *(x for c in paper.TABLE5_COLUMNS for x in p[c])])
        md.append([lab, robot, n, _count(cell, specs, results),
                   vals["t_dest_s"].text(1), vals["t_p_s"].text(1), vals["t_s"].text(1),
                   vals["t_cal_s"].text(4), vals["D_m"].text(2), vals["min_dio_m"].text(3),
                   vals["min_dij_m"].text(3),
                   " / ".join(f"{p[c][0]:g}" for c in paper.TABLE5_COLUMNS)])
    cols = ["scenario", "robot", "N_r", "paper N_r", "controller", "planned runs",
            "finished runs", "successful runs", "reached (%)"]
    for k in ("t_dest (s)", "t_last (s)", "t_p (s)", "t (s)", "t_cal (s)", "D (m)",
              "min d_io (m)", "min d_ij (m)"):
        cols += [k, f"{k} sd"]
    for c in paper.TABLE5_COLUMNS:
        cols += [f"paper {c}", f"paper {c} sd"]
    return write_table(
        out, "table5_labs", "Table V: the lab scenarios in simulation (the paper's: real "
        "robots, three trials)", cols, rows,
        "t_dest: each robot's first entry into the target area, averaged over the robots "
        "that arrived (t_last: the last robot's). t: wall time of planning and control. "
        "t_cal: the exact DMPC's solver time per robot per control step. Every column over "
        "every finished run (mean ± sd over seeds). 'paper:' t_dest / t_p / t / t_cal / D / "
        "min d_io / min d_ij, the means of Table V (its standard deviations are in the CSV).",
        ["scenario", "robot", "N_r", "ok / runs / planned", "t_dest (s)", "t_p (s)", "t (s)",
         "t_cal (s)", "D (m)", "min d_io (m)", "min d_ij (m)",
         "paper: t_dest / t_p / t / t_cal / D / min d_io / min d_ij"], md)


def convergence_table(out: Path, data: dict | None) -> list[Path]:
    """OptiGMM's iterates against Ipopt's best objective."""
    rows = []
    for s in (data or {}).get("states", []):
        rec = s["record"]
        best = rec["ipopt"]["objective"]
        for i, obj in enumerate(s["objective_history"]):
            cvar = s["max_cvar_history"][i] if i < len(s["max_cvar_history"]) else None
            rel = abs(obj - best) / max(1.0, abs(best)) if best is not None else None
            rows.append([s.get("scenario", "scenario1"), rec["macro_step"],
                         rec["binding_cvar_rows"], i, obj, cvar, best, rel,
                         rec["optigmm"]["time_s"], rec["ipopt"]["time_s"]])
    names = ", ".join((data or {}).get("scenarios", ["scenario1"]))
    return write_table(out, "fig_convergence", f"OptiGMM iterations against Ipopt ({names}, "
                       f"{(data or {}).get('robots')} robots; times: the whole solve)",
                       ["scenario", "macro step", "binding CVaR rows", "iteration",
                        "objective", "max exact CVaR (m)", "Ipopt best objective",
                        "relative gap", "OptiGMM time (s)", "Ipopt time (s)"], rows)
