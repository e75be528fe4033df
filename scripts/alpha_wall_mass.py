"""Which components the smaller alpha adds where (9i) binds: thin GCs beside the walls?

``scripts/alpha_spread.py`` found that where a CVaR row (9i) binds at alpha 0.05, the plan
divides the swarm among more components than the alpha-0.3 plan at the same macro step
(5.71 against 4.98 on Fig. 7's 250-robot seed study).  Whether the extra components are the
thin GCs beside the walls was left unmeasured.  This measures it from ``plan.json`` alone
(no trajectories needed), seed by seed, at the macro steps where the alpha-0.05 run binds:

* for every planned component (weight above ``--min-weight``): the signed distance ``d``
  of its mean to the nearest convex obstacle piece, its standard deviation ``sigma_n``
  along that piece's normal (Lemma 1) and its own ``CVaR_0.05 = -d + A sigma_n`` (eq. 7);
* per plan: the weight-averaged ``d`` and ``sigma_n``, the mass in components within one
  grid spacing of an obstacle (``near``), and the mixture's largest CVaR_0.05 over the
  obstacles, i.e. (9i)'s left-hand side at the smaller alpha for both plans, with the
  piece it belongs to (the riskiest);
* the components of the alpha-0.05 plan that the alpha-0.3 plan does not use at that step
  (matched by mean, the GC grid is the same): how many, their mean ``d`` and ``sigma_n``
  and their distance to the alpha-0.05 plan's riskiest piece, against the components both
  plans use.

    .venv/bin/python scripts/alpha_wall_mass.py results/alpha_seeds/sweep/runs \\
        [--robots 250] [--min-weight 1e-3] [--markdown OUT.md]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from crover_opt.gmm import GaussianMixture
from crover_opt.provenance import source_commit
from crover_opt.reproduce.seeds import paired
from crover_opt.risk import gaussian_cvar, gmm_cvar, risk_components
from crover_opt.scenario import load_scenario

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))   # scripts/ as a package
from scripts.alpha_spread import seed_pairs  # noqa: E402

SMALL_ALPHA, LARGE_ALPHA = "0.05", "0.3"
RISK_ALPHA = 0.05


def _nearest(risk_means: np.ndarray, risk_stds: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``d`` and ``sigma_n`` of every component against its nearest piece, from
    :func:`~crover_opt.risk.risk_components`'s ``(N_o, K)`` rows."""
    nearest = np.argmax(risk_means, axis=0)          # largest -sd: the nearest piece
    k = np.arange(risk_means.shape[1])
    return -risk_means[nearest, k], risk_stds[nearest, k]


def component_risk(means, covariances, pieces) -> tuple[np.ndarray, np.ndarray]:
    """For each component: ``d``, the signed distance of its mean to the nearest convex
    piece, and ``sigma_n``, its standard deviation along that piece's normal."""
    return _nearest(*risk_components(means, covariances, pieces))


def piece_cvars(weights, risk_means: np.ndarray, risk_stds: np.ndarray,
                alpha: float) -> np.ndarray:
    """CVaR_alpha of -sd(X, O_l) for every piece l, (9i)'s left-hand sides, from
    :func:`~crover_opt.risk.risk_components`'s rows of the mixture's components."""
    return np.array([gmm_cvar(weights, m, s, alpha)
                     for m, s in zip(risk_means, risk_stds, strict=True)])


def plan_terms(planned: GaussianMixture, pieces, spacing: float, min_weight: float) -> dict:
    """The per-plan quantities of the module's docstring, and its components by mean."""
    keep = planned.weights > min_weight
    w, mu, cov = planned.weights[keep], planned.means[keep], planned.covariances[keep]
    risk_means, risk_stds = risk_components(mu, cov, pieces)
    d, sigma = _nearest(risk_means, risk_stds)
    share = w / w.sum()
    cvars = piece_cvars(share, risk_means, risk_stds, RISK_ALPHA)
    riskiest = int(np.argmax(cvars))
    # each component's distance to the piece whose row is nearest to binding
    d_riskiest = -risk_means[riskiest]
    return {"d": float(share @ d), "sigma_n": float(share @ sigma),
            "near_mass": float(share[d <= spacing].sum()),
            "cvar": float(cvars[riskiest]), "riskiest_piece": riskiest,
            "own_cvar_max": float(gaussian_cvar(-d, sigma, RISK_ALPHA).max()),
            "components": {tuple(np.round(m, 6)): (float(dd), float(ss), float(dr),
                                                   float(dd < dr - 1e-9))
                           for m, dd, ss, dr in zip(mu, d, sigma, d_riskiest, strict=True)}}


def component_split(small: dict, large: dict) -> tuple[list, list]:
    """``(d, sigma_n, d to small's riskiest piece, 1 if another piece is nearer)`` of the
    components of plan ``small`` (:func:`plan_terms`) that plan ``large`` does not use, and
    of those both use (matched by mean: one GC grid)."""
    a, b = small["components"], large["components"]
    return [v for m, v in a.items() if m not in b], [v for m, v in a.items() if m in b]


def weight_shift(small: GaussianMixture, large: GaussianMixture, pieces,
                 alpha: float = RISK_ALPHA) -> dict:
    """Where plan ``small`` puts weight that plan ``large`` does not, and where it takes it
    from (two planned mixtures of one state).

    The risk is measured against the piece whose CVaR_alpha row ``large`` comes nearest
    to violating (its riskiest piece at ``alpha``): the row ``small`` must hold.  Returns
    the weight moved (half the L1 distance of the weights over the union of the GCs, as
    matched by mean) and, weighted by the weight gained and by the weight lost, the GCs'
    mean distance to that piece, their standard deviation along its normal, and their own
    CVaR_alpha against it (eq. 7)."""
    column: dict[tuple, int] = {}       # a GC's mean -> its column in the two plans' union
    mu, cov = [], []
    for plan in (small, large):
        for m, c in zip(plan.means, plan.covariances, strict=True):
            key = tuple(np.round(m, 6))
            if key not in column:
                column[key] = len(mu)
                mu.append(m)
                cov.append(c)
    mu, cov = np.array(mu), np.array(cov)
    weights = {}
    for name, plan in (("small", small), ("large", large)):
        weights[name] = np.zeros(len(mu))
        cols = [column[tuple(np.round(m, 6))] for m in plan.means]
        weights[name][cols] = plan.weights / plan.weights.sum()
    risk_means, risk_stds = risk_components(mu, cov, pieces)
    piece = int(np.argmax(piece_cvars(weights["large"], risk_means, risk_stds, alpha)))
    risk_mean, risk_std = risk_means[piece], risk_stds[piece]
    own = gaussian_cvar(risk_mean, risk_std, alpha)
    delta = weights["small"] - weights["large"]
    gain, loss = np.clip(delta, 0, None), np.clip(-delta, 0, None)
    out = {"moved": float(gain.sum()), "piece": piece}
    for name, v in (("gain", gain), ("loss", loss)):
        total = v.sum()
        for key, x in (("d", -risk_mean), ("sigma_n", risk_std), ("own_cvar", own)):
            out[f"{name}_{key}"] = float(v @ x / total) if total > 0 else float("nan")
    return out


def compare_seed(plans: dict[str, list[dict]], pieces, spacing: float,
                 min_weight: float) -> dict | None:
    """One seed's row: the quantities averaged over the alpha-0.05 run's binding steps that
    both runs planned; None if the alpha-0.05 run never binds."""
    by_step = {a: {s["macro_step"]: s for s in plans[a] if "planned" in s} for a in plans}
    bound = [s["macro_step"] for s in plans[SMALL_ALPHA] if s.get("binding_cvar_rows")]
    steps = [k for k in bound if k in by_step[LARGE_ALPHA] and k in by_step[SMALL_ALPHA]]
    if not steps:
        return None
    acc: dict[str, list[float]] = {}
    extra, shared, extra_n = [], [], []
    for k in steps:
        terms = {a: plan_terms(GaussianMixture.from_dict(by_step[a][k]["planned"]), pieces,
                               spacing, min_weight)
                 for a in (SMALL_ALPHA, LARGE_ALPHA)}
        for a, t in terms.items():
            for key in ("d", "sigma_n", "near_mass", "cvar", "own_cvar_max"):
                acc.setdefault(f"{key}_{a}", []).append(t[key])
        more, both = component_split(terms[SMALL_ALPHA], terms[LARGE_ALPHA])
        extra_n.append(len(more))
        extra += more
        shared += both
    row = {key: float(np.mean(v)) for key, v in acc.items()}
    row.update(steps=len(steps), extra_per_step=float(np.mean(extra_n)))
    for name, values in (("extra", extra), ("shared", shared)):
        v = np.array(values, dtype=float).reshape(-1, len(SPLIT))
        for i, (key, _) in enumerate(SPLIT):
            row[f"{name}_{key}"] = float(v[:, i].mean()) if len(v) else float("nan")
    return row


def compare(runs: Path, robots: int, min_weight: float) -> list[dict]:
    scenario = load_scenario("scenario2")
    pieces, spacing = scenario.convex_obstacles, float(scenario.planner.grid_spacing)
    rows = []
    for seed, pair in seed_pairs(runs, robots, "plan.json").items():
        plans = {a: json.loads((pair[a] / "plan.json").read_text())["macro_steps"]
                 for a in (SMALL_ALPHA, LARGE_ALPHA)}
        row = compare_seed(plans, pieces, spacing, min_weight)
        if row is not None:
            rows.append({"seed": seed, **row})
    return rows


PAIRED = [("d", "planned mass's distance to the nearest obstacle, weight mean (m)"),
          ("sigma_n", "planned components' std along that obstacle's normal, weight mean (m)"),
          ("near_mass", "planned mass within one grid spacing of an obstacle"),
          ("cvar", "(9i)'s left-hand side at alpha 0.05, largest over obstacles (m)"),
          ("own_cvar_max", "largest own CVaR_0.05 of a planned component (m)")]
SPLIT = [("d", "distance of the mean to the nearest obstacle (m)"),
         ("sigma_n", "std along that obstacle's normal (m)"),
         ("d_riskiest", "distance of the mean to the alpha-0.05 plan's riskiest piece (m)"),
         ("other_piece", "share whose nearest obstacle piece is not the riskiest")]


def _mean_ci(x: np.ndarray) -> str:
    """The finite entries' mean with its 95 % t interval (:func:`paired`)."""
    x = x[np.isfinite(x)]
    if len(x) < 2:
        return f"{x.mean():+.3f}" if len(x) else "-"
    p = paired(x)
    return f"{p['mean']:+.3f} [{p['lo']:+.3f}, {p['hi']:+.3f}]"


def markdown(rows: list[dict], command: str) -> str:
    commit = (source_commit() or "unknown")[:8]
    col = lambda key: np.array([r[key] for r in rows], dtype=float)   # noqa: E731
    steps = int(sum(r["steps"] for r in rows))
    lines = [f"Made by `{command}` at commit {commit}: {len(rows)} seeds whose alpha-0.05 run "
             f"binds (9i), {steps} binding macro steps in all; each seed's figure is its mean "
             f"over those steps; difference = alpha {SMALL_ALPHA} minus {LARGE_ALPHA}, "
             "mean over seeds with its 95 % t interval.", "",
             f"| quantity, at the binding steps | alpha {SMALL_ALPHA} | alpha {LARGE_ALPHA} "
             "| difference | seeds larger at 0.05 |", "|---|---|---|---|---|"]
    for key, label in PAIRED:
        a, b = col(f"{key}_{SMALL_ALPHA}"), col(f"{key}_{LARGE_ALPHA}")
        lines.append(f"| {label} | {a.mean():.3f} | {b.mean():.3f} | {_mean_ci(a - b)} "
                     f"| {int(np.sum(a - b > 0))} of {len(a)} |")
    lines += ["", f"The alpha-{SMALL_ALPHA} plan's components: those the alpha-{LARGE_ALPHA} "
              f"plan does not use at the same step ({col('extra_per_step').mean():.2f} per "
              "binding step), against those both use (means over seeds):", "",
              "| per component | not in the alpha-0.3 plan | in both plans | difference |",
              "|---|---|---|---|"]
    for key, label in SPLIT:
        a, b = col(f"extra_{key}"), col(f"shared_{key}")
        lines.append(f"| {label} | {np.nanmean(a):.3f} | {np.nanmean(b):.3f} "
                     f"| {_mean_ci(a - b)} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", type=Path, help="a sweep's runs/ folder")
    ap.add_argument("--robots", type=int, default=250)
    ap.add_argument("--min-weight", type=float, default=1e-3,
                    help="a planned component counts above this weight")
    ap.add_argument("--markdown", type=Path, help="write the summary table here")
    args = ap.parse_args(argv)
    rows = compare(args.runs, args.robots, args.min_weight)
    if not rows:
        raise SystemExit(f"{args.runs}: no seed with both alphas' plans and a binding step")
    text = markdown(rows, " ".join(["scripts/alpha_wall_mass.py", *sys.argv[1:]]))
    print(text)
    if args.markdown:
        args.markdown.write_text(text)


if __name__ == "__main__":
    main()
