"""The claims of the paper's section VII (and Table V's), each checked on the runs.

Every verdict is computed here from the records (:mod:`.records`); nothing is written by
hand.  A verdict is one of :data:`HOLDS`, :data:`PARTLY` (the claim holds in some of the
cells it is checked in, and the evidence says which), :data:`FAILS` or :data:`NO_DATA`
(the runs it needs are not on disk).  Conventions:

* a cell's t, t_p, D and E are means over its *successful* runs (every robot arrived, no
  contact), as the paper's tables give NaN for a failed task; a method whose cell has no
  successful run has an infinite t (the paper: "time t set to be infinite when the swarm
  transport task fails");
* minimum distances are means over every finished run of the cell; contact is counted in
  any run;
* per-robot clearances (Figs. 7 and 8) are each robot's minimum distance to obstacles over
  its whole trajectory (summary.json); a cell's median is the mean over its seeds of the
  per-run medians.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .grid import ALPHAS, COMPARISON_SCENARIOS, KAPPAS, LABS, TABLE_METHODS, Grid
from .records import (
    NEAR_OBSTACLE_M,
    Results,
    RunRecord,
    dmpc_time_per_robot,
    median_clearance,
    planned_mass_near,
    stat,
)

__all__ = ["Claim", "HOLDS", "PARTLY", "FAILS", "NO_DATA", "check_claims", "TP_FLAT_RATIO",
           "CLEARLY_WORSE", "cell_time", "convergence_claim"]

HOLDS, PARTLY, FAILS, NO_DATA = "holds", "partly", "does not hold", "not run"
# "t_p remains stable across various swarm sizes": max / min of the mean t_p per macro step
# over the sizes at most this.
TP_FLAT_RATIO = 1.3
# kappa = 0 "clearly worse" when it arrives: its t or D this many times the worse of
# kappa = 5 and 10.
CLEARLY_WORSE = 1.2


@dataclass
class Claim:
    section: str
    claim: str
    verdict: str
    evidence: str
    runs: list = field(default_factory=list)     # the run ids the verdict was computed from


def _tally(checks: list[bool]) -> str:
    if not checks:
        return NO_DATA
    if all(checks):
        return HOLDS
    return PARTLY if any(checks) else FAILS


def _f(x: float, digits: int = 2) -> str:
    if x is None or math.isnan(x):
        return "NaN"
    return "failed" if math.isinf(x) else f"{x:.{digits}f}"


def cell_time(records: list[RunRecord]) -> float:
    """A cell's t (s): the mean over its successful runs, ``inf`` when none succeeded,
    NaN when it has no finished run."""
    if not records:
        return math.nan
    ok = [r.value("t_s") for r in records if r.success]
    return float(np.mean(ok)) if ok else math.inf


def _sittings(cells: dict[str, list[RunRecord]]) -> dict[str, list[str]]:
    """The sittings the runs of ``cells`` (method -> records) were made in, each with its
    methods, in the order first met.  A sitting is a checkout (``git_commit``, 7 digits)
    and the day the run started (``started_utc``, recorded since 79decec;
    older records give the checkout alone): the machine's speed changes from day to day
    (docs/scaling.md), so a t comparison across days also compares those days."""
    out: dict[str, list[str]] = {}
    for method, records in cells.items():
        for r in records:
            sitting = str(r.metrics.get("git_commit") or "unknown")[:7]
            day = str(r.metrics.get("started_utc") or "")[:10]
            if day:
                sitting += f" on {day}"
            methods = out.setdefault(sitting, [])
            if method not in methods:
                methods.append(method)
    return out


def _mean(records: list[RunRecord], key: str, *, successful: bool = False) -> float:
    use = [r for r in records if r.success] if successful else records
    return stat(r.value(key) for r in use).mean


class _Checker:
    def __init__(self, grid: Grid, results: Results) -> None:
        self.grid, self.results, self.p = grid, results, grid.profile
        self._obstacle_cache: dict = {}

    def comp(self, scenario, method, n) -> list[RunRecord]:
        return self.results.cell(self.grid.comparison_cell(scenario, method, n))

    # -- Tables II and III ----------------------------------------------------------------
    def tp_flat(self, retimed: dict | None = None) -> list[Claim]:
        """t_p per macro step flat in N_r, per scenario: as the runs timed it (two runs
        sharing the two cores) and, with ``retimed`` (:func:`~.retime.load_or_retime`),
        with OptiGMM's share re-timed alone on the runs' recorded states."""
        from .retime import retimed_tp

        ways = [("", lambda r: r.value("t_p_per_macro_step_s"))]
        if retimed is not None:
            ways.append(("; planning re-timed alone on the recorded states, EstGMM as run",
                         lambda r: retimed_tp(r, retimed)))
        out = []
        for how, value_of in ways:
            for scenario in COMPARISON_SCENARIOS.values():
                per, spread, used, counted, total = {}, {}, [], 0, 0
                for n in self.p.sizes:
                    cell = self.comp(scenario, "crover", n)
                    runs = [v for v in (value_of(r) for r in cell) if math.isfinite(v)]
                    counted, total = counted + len(runs), total + len(cell)
                    if runs:
                        per[n] = float(np.mean(runs))
                        spread[n] = (f" (runs {min(runs):.3f}-{max(runs):.3f})"
                                     if len(runs) > 1 else "")
                        used += cell
                finite = {n: v for n, v in per.items() if v > 0}
                if len(finite) < 2:
                    verdict, ratio = NO_DATA, math.nan
                else:
                    ratio = max(finite.values()) / min(finite.values())
                    verdict = HOLDS if ratio <= TP_FLAT_RATIO else FAILS
                out.append(Claim(
                    "VII-B.1", f"C-ROVER's t_p per macro step is flat in N_r ({scenario}{how}; "
                    f"max / min over sizes <= {TP_FLAT_RATIO})", verdict,
                    "; ".join([", ".join(f"N={n}: {v:.3f} s{spread[n]}"
                                         for n, v in per.items()) or "no runs",
                               f"max / min {_f(ratio)}"]
                              + ([f"{counted} of {total} runs re-timed"] if how else [])),
                    [r.run_id for r in used]))
        return out

    def smallest_t(self) -> list[Claim]:
        """t is wall time, so it also measures the machine on the day a run was made: a
        comparison whose runs come from more than one sitting (:func:`_sittings`: the
        checkout, and the start day where the record has it) says so, with each sitting's
        methods."""
        checks, notes, used, mixed = [], [], [], 0
        for scenario in COMPARISON_SCENARIOS.values():
            for n in self.p.large_sizes:
                cells = {m: self.comp(scenario, m, n) for m in TABLE_METHODS}
                used += [r for c in cells.values() for r in c]
                times = {m: cell_time(c) for m, c in cells.items() if c}
                if "crover" not in times or len(times) < 2:
                    continue
                mine = times.pop("crover")
                ok = math.isfinite(mine) and all(mine < t for t in times.values())
                checks.append(ok)
                sittings = _sittings(cells)
                mixed += len(sittings) > 1
                notes.append(f"{scenario} N={n}: t (min) C-ROVER {_f(mine / 60)} vs "
                             + ", ".join(f"{m} {_f(t / 60)}" for m, t in times.items())
                             + (" (runs of sittings " + ", ".join(
                                 f"{c} ({', '.join(ms)})" for c, ms in sittings.items())
                                + ")" if len(sittings) > 1 else ""))
        if mixed:
            notes.append(f"{mixed} of {len(checks)} comparisons hold runs made from different "
                         "sittings (checkout, and the day where the record has it): t also "
                         "compares the machine's speed in those sittings")
        return [Claim("VII-B.1", "C-ROVER has the smallest t at large N_r (sizes "
                      f"{', '.join(map(str, self.p.large_sizes))}; a failed cell's t is "
                      "infinite)", _tally(checks), "; ".join(notes) or "no runs",
                      [r.run_id for r in used])]

    def safety(self) -> list[Claim]:
        crover, pc = [], []
        for scenario in COMPARISON_SCENARIOS.values():
            for n in self.p.sizes:
                crover += self.comp(scenario, "crover", n)
                pc += self.comp(scenario, "pc", n)
        if not crover or not pc:
            verdict = NO_DATA
        else:
            verdict = HOLDS if not any(r.contact for r in crover) and any(
                r.contact for r in pc) else FAILS
        touched = [r.run_id for r in pc if r.contact]
        worst = min((r.value("min_dij_m") for r in pc), default=math.nan)
        worst_o = min((r.value("min_dio_m") for r in pc), default=math.nan)
        out = [Claim("VII-B.1", "C-ROVER is safe where PC is not (no C-ROVER contact; PC, "
                     "with soft collision rows, touches in some cell)", verdict,
                     f"C-ROVER: contact in {sum(r.contact for r in crover)} of {len(crover)} "
                     f"runs; PC: contact in {len(touched)} of {len(pc)} runs"
                     + (f" ({', '.join(touched)})" if touched else "")
                     + f", worst min d_ij {_f(worst, 3)} m, min d_io {_f(worst_o, 3)} m",
                     [r.run_id for r in crover + pc])]
        pc2 = [r for n in self.p.sizes for r in self.comp("scenario2", "pc", n)]
        out.append(Claim("VII-B.2", "PC does not complete scenario2 (blocked at passage "
                         "corners)", NO_DATA if not pc2 else
                         (HOLDS if not any(r.success for r in pc2) else FAILS),
                         ", ".join(f"{r.run_id}: reached {100 * r.value('reached_fraction'):.0f}"
                                   f" %, {r.metrics.get('stopped')}" for r in pc2) or "no runs",
                         [r.run_id for r in pc2]))
        return out

    def formation(self) -> list[Claim]:
        out = []
        for method in ("fc", "tube"):
            checks, notes, used = [], [], []
            for scenario in COMPARISON_SCENARIOS.values():
                for n in self.p.sizes:
                    mine, theirs = self.comp(scenario, "crover", n), self.comp(
                        scenario, method, n)
                    if not mine or not theirs:
                        continue
                    used += mine + theirs
                    dio = (_mean(theirs, "min_dio_m"), _mean(mine, "min_dio_m"))
                    dij = (_mean(theirs, "min_dij_m"), _mean(mine, "min_dij_m"))
                    d = (_mean(theirs, "D_mean_m", successful=True),
                         _mean(mine, "D_mean_m", successful=True))
                    part = []
                    for label, (a, b), larger in (("d_io", dio, True), ("d_ij", dij, False),
                                                  ("D", d, True)):
                        if math.isfinite(a) and math.isfinite(b):
                            checks.append(a > b if larger else a < b)
                            part.append(f"{label} {_f(a)} vs {_f(b)}")
                    notes.append(f"{scenario} N={n}: " + ", ".join(part))
            held = sum(checks)
            out.append(Claim(
                "VII-B.1", f"{method.upper()} keeps a larger min d_io but a smaller min d_ij "
                "and a longer D than C-ROVER", _tally(checks),
                f"{held} of {len(checks)} comparisons hold ({method} vs C-ROVER, m): "
                + "; ".join(notes), [r.run_id for r in used]))
        return out

    def cc_adoc(self) -> list[Claim]:
        checks, notes, used = [], [], []
        for scenario in COMPARISON_SCENARIOS.values():
            for n in self.p.sizes:
                mine, theirs = self.comp(scenario, "crover", n), self.comp(
                    scenario, "cc-adoc", n)
                used += mine + theirs
                a = _mean(theirs, "D_mean_m", successful=True)
                b = _mean(mine, "D_mean_m", successful=True)
                if math.isfinite(a) and math.isfinite(b):
                    checks.append(a > b)
                    notes.append(f"{scenario} N={n}: {_f(a, 1)} vs {_f(b, 1)} m")
        out = [Claim("VII-B.1", "CC-ADOC's paths are longer than C-ROVER's (D, where both "
                     "succeed)", _tally(checks), "; ".join(notes) or "no cell where both "
                     "succeed", [r.run_id for r in used])]
        runs = [r for n in self.p.sizes for r in self.comp("scenario2", "cc-adoc", n)]
        failed = [r for r in runs if not r.success]
        out.append(Claim(
            "VII-B.2", "CC-ADOC fails scenario2 in some cell (some robots do not reach the "
            "target)", NO_DATA if not runs else (HOLDS if failed else FAILS),
            f"{len(failed)} of {len(runs)} runs failed"
            + (": " + ", ".join(f"{r.run_id} reached {100 * r.value('reached_fraction'):.0f} %"
                                for r in failed) if failed else ""),
            [r.run_id for r in runs]))
        return out

    def zero_contacts(self) -> list[Claim]:
        runs = [r for r in self.results.records.values() if r.spec.method == "crover"]
        touching = [r.run_id for r in runs if r.contact]
        return [Claim("VII-B.1", "C-ROVER: zero contacts (every C-ROVER run)",
                      NO_DATA if not runs else (FAILS if touching else HOLDS),
                      f"{len(runs)} runs, contact in {len(touching)}"
                      + (f": {', '.join(touching)}" if touching else ""),
                      [r.run_id for r in runs])]

    # -- Fig. 7 ----------------------------------------------------------------------------
    def alpha(self) -> list[Claim]:
        """Fig. 7's claims at each of its swarm sizes (the paper's first)."""
        return [c for n in self.grid.profile.alpha_sizes for c in self._alpha_at(n)]

    def _alpha_at(self, n: int) -> list[Claim]:
        lo_cell, hi_cell = (self.results.cell(self.grid.alpha_cell(a, n)) for a in ALPHAS)
        used = [r.run_id for r in lo_cell + hi_cell]
        pairs = [(a, b) for a in lo_cell for b in hi_cell if a.spec.seed == b.spec.seed]
        clear = [(median_clearance(a), median_clearance(b)) for a, b in pairs]
        clear = [(a, b) for a, b in clear if math.isfinite(a) and math.isfinite(b)]
        lo_all, hi_all = (_pooled(c) for c in (lo_cell, hi_cell))
        if not clear or lo_all is None or hi_all is None:
            v1 = NO_DATA
        else:
            pooled = np.median(lo_all) > np.median(hi_all)
            paired = [a > b for a, b in clear]
            v1 = HOLDS if pooled and all(paired) else PARTLY if pooled or any(paired) \
                else FAILS
        ev = []
        for a, cell, pool in ((ALPHAS[0], lo_cell, lo_all), (ALPHAS[1], hi_cell, hi_all)):
            if pool is None:
                ev.append(f"alpha {a}: no summary")
                continue
            q1, q2, q3 = np.percentile(pool, [25, 50, 75])
            per = stat(median_clearance(r) for r in cell)
            ev.append(f"alpha {a}: median {q2:.3f} m (quartiles {q1:.3f}-{q3:.3f}) over "
                      f"{len(cell)} runs, per-run medians {per.text(3)} m")
        claims = [Claim("VII-C.1", "Fig. 7: at alpha 0.05 each robot's minimum obstacle "
                        f"clearance shifts outward against alpha 0.3 (scenario2, {n} robots)", v1,
                        "; ".join(ev) + f"; larger in {sum(a > b for a, b in clear)} of "
                        f"{len(clear)} seeds", used)]
        claims.append(self._alpha_plans(pairs, used, n))
        d_pairs = [(a.value("D_mean_m"), b.value("D_mean_m")) for a, b in pairs]
        d_pairs = [(a, b) for a, b in d_pairs if math.isfinite(a) and math.isfinite(b)]
        if not d_pairs:
            v2 = NO_DATA
        else:
            mean_grows = np.mean([a for a, _ in d_pairs]) > np.mean([b for _, b in d_pairs])
            paired = [a > b for a, b in d_pairs]
            v2 = HOLDS if mean_grows and all(paired) else PARTLY if mean_grows or any(
                paired) else FAILS
        d_lo, d_hi = stat(r.value("D_mean_m") for r in lo_cell), stat(
            r.value("D_mean_m") for r in hi_cell)
        claims.append(Claim("VII-C.1", "Fig. 7: D grows at the smaller alpha (0.05 vs 0.3, "
                            f"scenario2, {n} robots)", v2,
                            f"D {d_lo.text()} m vs {d_hi.text()} m; longer "
                            f"in {sum(a > b for a, b in d_pairs)} of {len(d_pairs)} seeds",
                            used))
        return claims

    def _alpha_plans(self, pairs: list, used: list, n: int) -> Claim:
        """Fig. 7's mechanism one level up: the macroscopic plans at the smaller alpha keep
        less mass near obstacles (the CVaR rows (9i) act on the plans, not on each robot)."""
        mass = {}
        for record in {r.run_id: r for pair in pairs for r in pair}.values():
            mass[record.run_id] = planned_mass_near(record, self._obstacles(record))
        paired = [(mass[a.run_id][0], mass[b.run_id][0]) for a, b in pairs
                  if math.isfinite(mass[a.run_id][0]) and math.isfinite(mass[b.run_id][0])]
        if not paired:
            verdict = NO_DATA
        else:
            less = [a < b for a, b in paired]
            mean_less = np.mean([a for a, _ in paired]) < np.mean([b for _, b in paired])
            verdict = HOLDS if mean_less and all(less) else PARTLY if mean_less or any(
                less) else FAILS
        evidence = "; ".join(
            f"seed {a.spec.seed if a.spec.seed is not None else 'file'}: "
            f"{100 * mass[a.run_id][0]:.2f} % (se {100 * mass[a.run_id][1]:.2f}) vs "
            f"{100 * mass[b.run_id][0]:.2f} % (se {100 * mass[b.run_id][1]:.2f})"
            for a, b in pairs if math.isfinite(mass[a.run_id][0])) or "no plans"
        return Claim("VII-C.1", f"Fig. 7, the plans: at alpha 0.05 the planned mixtures keep "
                     f"less mass within {NEAR_OBSTACLE_M:g} m of obstacles than at 0.3 (ours: "
                     f"where (9i) acts; scenario2, {n} robots)", verdict, evidence, used)

    def _obstacles(self, record: RunRecord):
        name = record.spec.scenario
        if name not in self._obstacle_cache:
            self._obstacle_cache[name] = record.spec.load_scenario().convex_obstacles
        return self._obstacle_cache[name]

    # -- Table IV / Fig. 8 -------------------------------------------------------------------
    def kappa(self) -> list[Claim]:
        cells = {k: self.results.cell(self.grid.kappa_cell(k)) for k in KAPPAS}
        used = [r.run_id for c in cells.values() for r in c]
        positive = [k for k in KAPPAS if k > 0]
        pos_runs = [r for k in positive for r in cells[k]]
        out = [Claim("VII-C.2", "Table IV: kappa 5 and 10 both complete without contact",
                     NO_DATA if not all(cells[k] for k in positive)
                     else _tally([r.success for r in pos_runs]),
                     "; ".join(f"kappa {k:g}: {sum(r.success for r in cells[k])} of "
                               f"{len(cells[k])} succeeded" for k in positive), used)]
        zero = cells[0.0]
        if not zero or not all(cells[k] for k in positive):
            v = NO_DATA
        elif not any(r.success for r in zero):
            v = HOLDS
        else:
            t0, d0 = cell_time(zero), _mean(zero, "D_mean_m", successful=True)
            t_pos = max(cell_time(cells[k]) for k in positive)
            d_pos = max(_mean(cells[k], "D_mean_m", successful=True) for k in positive)
            worse = t0 >= CLEARLY_WORSE * t_pos or d0 >= CLEARLY_WORSE * d_pos
            v = HOLDS if worse else PARTLY if any(not r.success for r in zero) else FAILS
        out.append(Claim(
            "VII-C.2", f"Table IV: kappa 0 fails within the time bound or is clearly worse "
            f"(t or D >= {CLEARLY_WORSE}x the worse of kappa 5, 10)", v,
            "; ".join(f"kappa {k:g}: {sum(r.success for r in cells[k])} of {len(cells[k])} "
                      f"succeeded, t (min) {_f(cell_time(cells[k]) / 60)}, reached "
                      f"{stat(100 * r.value('reached_fraction') for r in cells[k]).text(0)} %"
                      for k in KAPPAS), used))
        med = {k: stat(median_clearance(r) for r in cells[k]).mean for k in KAPPAS}
        if not all(math.isfinite(m) for m in med.values()):
            v = NO_DATA
        else:
            order = [med[a] < med[b] for a, b in zip(KAPPAS, KAPPAS[1:], strict=False)]
            v = _tally(order)
        out.append(Claim("VII-C.2", "Fig. 8: larger kappa keeps larger obstacle clearance "
                         "(median per-robot minimum, kappa 0 < 5 < 10)", v,
                         ", ".join(f"kappa {k:g}: {_f(m, 3)} m" for k, m in med.items()), used))
        return out

    # -- Table V -------------------------------------------------------------------------------
    def labs(self) -> list[Claim]:
        runs = [r for lab in LABS for r in self.results.cell(self.grid.lab_cell(lab))]
        out = [Claim("VIII", "Table V: every lab run arrives without contact",
                     NO_DATA if not runs else _tally([r.success for r in runs]),
                     ", ".join(f"{r.run_id}: reached {100 * r.value('reached_fraction'):.0f} %"
                               f", min d_ij {_f(r.value('min_dij_m'), 3)} m" for r in runs),
                     [r.run_id for r in runs])]
        checks, notes = [], []
        for r in runs:
            t_cal, dt = dmpc_time_per_robot(r.metrics), r.value("dt")
            exact = r.metrics.get("controller") == "exact"
            if math.isfinite(t_cal) and math.isfinite(dt):
                checks.append(t_cal < dt and exact)
                notes.append(f"{r.run_id}: {1e3 * t_cal:.1f} ms per robot per step vs "
                             f"control period {1e3 * dt:.0f} ms"
                             + ("" if exact else f" (controller {r.metrics.get('controller')}"
                                ", not the exact DMPC)"))
        out.append(Claim("VIII", "Table V: the exact DMPC runs in real time (solver time "
                         "per robot per step below the control period)", _tally(checks),
                         "; ".join(notes) or "no runs", [r.run_id for r in runs]))
        return out


def _pooled(cell: list[RunRecord]) -> np.ndarray | None:
    arrays = [r.per_robot("min_dio_per_robot_m") for r in cell]
    arrays = [a[np.isfinite(a)] for a in arrays if a is not None]
    return np.concatenate(arrays) if arrays and sum(a.size for a in arrays) else None


def convergence_claim(data: dict | None, tolerance: float) -> Claim:
    """OptiGMM against Ipopt (section VI-C) from the convergence records."""
    if not data or not data.get("states"):
        return Claim("VI-C", "OptiGMM reaches Ipopt's best answer with every iterate "
                     "feasible", NO_DATA, "not computed")
    states = data["states"]
    gaps = [s["record"]["relative_gap"] for s in states]
    epsilon = float(data.get("epsilon", 0.0))
    feasible = [max(s["max_cvar_history"], default=epsilon) <= epsilon and
                s["record"]["optigmm"]["max_cvar_violation"] == 0 for s in states]
    ok = [g is not None and g <= tolerance for g in gaps]
    binding = sum(s["record"]["binding_cvar_rows"] > 0 for s in states)
    return Claim(
        "VI-C", f"OptiGMM reaches Ipopt's best answer (relative gap <= {tolerance:g}) with "
        "every iterate feasible", _tally([a and b for a, b in zip(ok, feasible, strict=True)]),
        f"{binding} of {len(states)} states with a binding CVaR row; "
        + "; ".join(f"{s.get('scenario', 'scenario1')} macro step "
                  f"{s['record']['macro_step']}: "
                  f"{s['record']['binding_cvar_rows']} binding CVaR rows, gap "
                  + ("none (no feasible Ipopt start)" if g is None else f"{g:+.2e}")
                  + f", OptiGMM {s['record']['optigmm']['time_s']:.2f} s vs Ipopt "
                  f"{s['record']['ipopt']['time_s']:.2f} s" for s, g in zip(states, gaps,
                                                                               strict=True)))


def check_claims(grid: Grid, results: Results, convergence: dict | None = None,
                 tolerance: float = 1e-2, retimed: dict | None = None) -> list[Claim]:
    """Every claim, in the order of the paper; stale runs are counted in the evidence.
    ``retimed``: the re-timed planning of C-ROVER's runs (:mod:`.retime`), which adds the
    t_p claim on times taken alone."""
    c = _Checker(grid, results)
    claims = (c.tp_flat(retimed) + c.smallest_t() + c.safety() + c.formation() + c.cc_adoc()
              + c.zero_contacts() + c.alpha() + c.kappa() + c.labs()
              + [convergence_claim(convergence, tolerance)])
    for claim in claims:
        stale = sorted({r for r in claim.runs if r in results.records
                        and results.records[r].stale})
        if stale:
            claim.evidence += f" [{len(stale)} of these runs are stale]"
    return claims
