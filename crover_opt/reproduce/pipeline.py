"""``reproduce``: the grid through the sweep, then every table, figure and claim from the
run folders, and the README and provenance that say what was made from what."""

from __future__ import annotations

import json
import shutil
import time
from pathlib import Path

from ..sweep import SweepSpec, run_sweep
from .claims import HOLDS, check_claims
from .convergence import load_or_compute
from .figures import convergence_figure, fig6, fig7, fig8
from .grid import COMPARISON_SCENARIOS, PARTS, QUICK, Grid, Profile
from .provenance import reproduction_meta, staleness
from .records import Results, ensure_summary, load_record
from .retime import load_or_retime
from .tables import alpha_table, comparison_table, convergence_table, kappa_table, lab_table

__all__ = ["reproduce", "stale_runs", "set_aside", "FILES"]

# The files of a reproduction, in the order the README lists them.
FILES = ("table2_scenario1.md", "table3_scenario2.md", "fig6_trajectories.png",
         "fig7_alpha.png", "fig7_alpha.md", "table4_kappa.md", "fig8_kappa.png",
         "table5_labs.md", "fig_convergence.png", "fig_convergence.md", "provenance.json")


def stale_runs(out: Path, specs, *, stale_of=staleness) -> dict[str, str]:
    """Run id -> why it is stale, for the finished runs among ``specs`` in ``OUT/sweep``."""
    found = {}
    for spec in specs:
        record = load_record(Path(out) / "sweep" / "runs" / spec.run_id, spec,
                             stale_of=stale_of)
        if record is not None and record.stale:
            found[spec.run_id] = record.stale
    return found


def set_aside(out: Path, run_id: str) -> Path:
    """Move a stale run folder to ``OUT/sweep/stale/<run id>@<its commit>`` (so the sweep
    runs it again)."""
    folder = Path(out) / "sweep" / "runs" / run_id
    commit = json.loads((folder / "metrics.json").read_text()).get("git_commit")
    base = Path(out) / "sweep" / "stale" / f"{run_id}@{(commit or 'none')[:7]}"
    target, i = base, 1
    while target.exists():
        target, i = base.with_name(f"{base.name}.{i}"), i + 1
    target.parent.mkdir(parents=True, exist_ok=True)
    shutil.move(str(folder), str(target))
    return target


def _records(out: Path, grid: Grid, specs, rows: dict, *, stale_of) -> Results:
    """The records of the runs on disk, their summaries written where still missing."""
    figure_runs = grid.figure_runs()
    results = Results()
    for spec in specs:
        folder = out / "sweep" / "runs" / spec.run_id
        record = load_record(folder, spec, stale_of=stale_of)
        if record is None:
            row = rows.get(spec.run_id)
            if row is not None and row.get("status") == "failed":
                results.errors[spec.run_id] = str(row.get("error"))
            elif (folder / "failed.json").is_file():      # raised in an earlier invocation
                try:
                    error = json.loads((folder / "failed.json").read_text()).get("error")
                except (OSError, json.JSONDecodeError):
                    error = "failed.json unreadable"
                results.errors[spec.run_id] = str(error)
            continue
        results.records[spec.run_id] = ensure_summary(record,
                                                      paths=spec.run_id in figure_runs)
    return results


def reproduce(out, profile: Profile = QUICK, *, progress: bool = True, client=None,
              command: str = "crover reproduce", run_missing: bool = True,
              only: tuple[str, ...] | None = None, max_robots: int | None = None,
              rerun_stale: bool = False, stale_of=staleness) -> dict:
    """Run what is missing of the grid, then write every table and figure into ``out``.

    only : parts of the grid to run (:data:`~.grid.PARTS`; default all); every table is
        still written, from whatever runs are on disk
    max_robots : run only the runs of at most this many robots
    run_missing : False (``--tables-only``): run nothing, tables from the runs on disk
    rerun_stale : move the stale runs (:func:`~.provenance.staleness`) of the selected
        parts to ``OUT/sweep/stale/`` and run them again; otherwise they are used and
        flagged in the tables, the claims and ``provenance.json``
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    for name in only or ():
        if name not in PARTS:
            raise ValueError(f"unknown part {name!r}; choose from {', '.join(PARTS)}")
    t0 = time.perf_counter()
    grid = Grid(profile)
    planned = grid.runs()
    sweep_out = out / "sweep"
    rows: dict[str, dict] = {}
    if run_missing:
        todo = grid.runs(only, max_robots)
        if rerun_stale:
            for run_id in stale_runs(out, todo, stale_of=stale_of):
                set_aside(out, run_id)
        if todo:
            rows.update({r["run_id"]: r for r in run_sweep(
                SweepSpec(f"reproduce-{profile.name}", tuple(todo), workers=profile.workers),
                sweep_out, progress=progress, client=client)})
    # The sweep's table of every planned run on disk (nothing is run here).
    for r in run_sweep(SweepSpec(f"reproduce-{profile.name}", tuple(planned)), sweep_out,
                       progress=False, run_missing=False):
        rows.setdefault(r["run_id"], r)
    results = _records(out, grid, planned, rows, stale_of=stale_of)
    wanted = only is None or "convergence" in only
    conv = load_or_compute(out, profile.crosscheck_robots, profile.crosscheck_states,
                           profile.crosscheck_starts, profile.crosscheck_scenarios,
                           stale_of=stale_of, refresh_stale=run_missing and wanted,
                           progress=progress) \
        if wanted or (out / "convergence.json").is_file() else None
    written = {
        "table2": comparison_table(out, grid, results, "table2"),
        "table3": comparison_table(out, grid, results, "table3"),
        "fig6": fig6(out, grid, results),
        "fig7": [fig7(out, grid, results), *alpha_table(out, grid, results)],
        "table4": kappa_table(out, grid, results),
        "fig8": fig8(out, grid, results),
        "table5": lab_table(out, grid, results),
        "convergence": [convergence_figure(out, conv), *convergence_table(out, conv)],
    }
    from ..macro.crosscheck import GAP_TOLERANCE

    # After the sweep, alone on the machine: C-ROVER's planning re-timed on its recorded
    # states (cached per run in OUT/tp_retimed.json), for the t_p claim on times taken alone.
    crover_runs = [r for sc in COMPARISON_SCENARIOS.values() for n in profile.sizes
                   for r in results.cell(grid.comparison_cell(sc, "crover", n))]
    retimed = load_or_retime(out, crover_runs, progress=progress)
    claims = check_claims(grid, results, conv, GAP_TOLERANCE, retimed=retimed)
    meta = reproduction_meta(command, profile.name, time.perf_counter() - t0,
                             list(results.records.values()), len(planned),
                             sorted(results.errors))
    meta["convergence_stale"] = conv.get("stale") if conv else None
    meta["errors"] = results.errors
    from ..sim.record import atomic_write_json

    atomic_write_json(out / "provenance.json", meta)
    written["provenance"] = out / "provenance.json"
    written["readme"] = _readme(out, meta, claims)
    written["claims"] = claims
    return written


def _readme(out: Path, meta: dict, claims) -> Path:
    from ..sim.record import atomic_write_text

    held = sum(c.verdict == HOLDS for c in claims)
    dirty = ", uncommitted changes in crover_opt/" if meta["code_dirty"] else ""
    stale = meta["stale_runs"]
    lines = [
        "# Reproduced tables and figures",
        "",
        f"Made by `{meta['command']}` ({meta['profile']} profile) on {meta['date']} at commit "
        f"`{meta['commit']}` (the last commit that changed `crover_opt/`: "
        f"`{meta['code_commit']}`{dirty}),"
        f" {meta['cpus']} CPUs, {meta['seconds']:.0f} s for this invocation "
        f"({meta['run_seconds']:.0f} s of planning and control in the runs' own t). "
        f"{meta['runs']} of the {meta['planned_runs']} planned runs are on disk, "
        f"{len(meta['failed_runs'])} raised, {len(stale)} are stale (made by code that "
        "differs from the code at HEAD: see `provenance.json`). Regenerate with the same "
        "command; finished runs in `sweep/runs/` are reused.",
        "",
        "## The paper's claims on these runs",
        "",
        f"{held} of {len(claims)} hold. Each verdict is computed from the runs by "
        "`crover_opt/reproduce/claims.py` (conventions in its docstring). The sweep's runs "
        "share the machine's cores; the t_p claim is also checked with C-ROVER's "
        "planning re-timed alone on each run's recorded states, after the sweep "
        "(`crover_opt/reproduce/retime.py`, `tp_retimed.json`).",
        "",
        "| section | claim | verdict | evidence |",
        "|---|---|---|---|",
    ]
    lines += [f"| {c.section} | {c.claim} | {c.verdict} | {c.evidence} |" for c in claims]
    lines += ["", "## Files", ""] + [f"- [`{n}`]({n})" for n in FILES]
    lines += ["", "Tables list the paper's own numbers beside ours in columns headed "
              "`paper:` (from `crover_opt/reproduce/paper.py`, copied from the paper's "
              "Tables II-V and the text after Fig. 7).", ""]
    for stem in ("table2_scenario1", "table3_scenario2", "table4_kappa", "fig7_alpha",
                 "table5_labs"):
        lines += [(out / f"{stem}.md").read_text(), ""]
    if stale:
        lines += ["## Stale runs", ""] + [f"- `{r}`: {why}" for r, why in sorted(
            stale.items())] + [""]
    path = out / "README.md"
    atomic_write_text(path, "\n".join(lines))
    return path
