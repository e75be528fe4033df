"""Why robots leave the target area after arriving: the target's rim under eq. (11)'s APF.

A run ends when every robot is inside the target area (Mahalanobis distance at most
``reach_mahalanobis`` of some target component) at one control step.  The APF of eq. (11)
(``micro/apf.py``) pulls the robots' kernel density estimate toward the planned mixture,
which in the final approach is the target mixture itself; a Gaussian puts
``exp(-reach^2 / 2)`` of its mass beyond ``reach`` (1.1 % at 3), so the potential's
minimum has robots outside the area.  Three measurements tell that part from the crowd's::

    .venv/bin/python scripts/target_rim.py push [--robots 1000 2000 10000] [--seeds 10]
    .venv/bin/python scripts/target_rim.py settle --robots 10000 [--iterations 300]
        [--no-repulsion] [--area]
    .venv/bin/python scripts/target_rim.py run RUN [--at 560 600 650 700]
        [--exits-after 600] [--follow 650]

* ``push``: robots sampled from the target mixture inside Mahalanobis 2.9 (the area as a
  swarm that has just filled it); per swarm size the mean outward move (metres) of one APF
  step of robots between Mahalanobis 2.6 and 2.9, split into the kernel self-term and the
  pull of the mixture (the cross term), with its standard error over robots.
* ``settle``: the APF alone (no transport, no DMPC), toward the target mixture from the
  same start, for ``--iterations`` steps (a macro step of scenario1 has about 29); robots
  outside the area every 10 steps.  ``--no-repulsion`` drops the robot-robot term of
  ``U_rep``; ``--area`` replaces the mixture by the target *area's* distribution (each
  component restricted to its reach ellipse, renormalised: :func:`area_cross_terms`), a
  variant that is not the package's.
* ``run``: a finished run's robots by Mahalanobis shell against the target mixture's own
  shares (Monte Carlo), and the robots outside at each ``--at`` time with their neighbour
  counts within 1 m; ``--exits-after T`` counts the exits from ``T`` on by region
  (:data:`TARGET_REGIONS`), ``--follow T`` lists the robots outside at ``T`` with their
  Mahalanobis distance every 10 s from 50 s before to 30 s after.

The scenario is the run's own for ``run`` and ``--scenario`` (default scenario1) for the
others; the APF settings are the run loop's (``macro.guidance.apf_config_for``).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree
from scipy.special import ndtr

from crover_opt.gmm import GaussianMixture
from crover_opt.macro.guidance import apf_config_for
from crover_opt.micro import apf
from crover_opt.scenario import load_scenario

SHELLS = (0.0, 1.0, 2.0, 2.5, 2.8, 2.9, 3.0, 3.2, np.inf)


def area_cross_terms(x: np.ndarray, gmm: GaussianMixture, h: float, reach: float
                     ) -> tuple[np.ndarray, np.ndarray]:
    """``sum_j w_j c_j(x_i)`` and its gradient in ``x_i``: the ISE's cross term with the
    mixture restricted to each component's area ``(y - mu)^T Sigma^-1 (y - mu) <= reach^2``.

    ``c_j(x) = (1 / Z) int_D N(y; x, h^2 I) N(y; mu, Sigma) dy`` with ``Z = 1 - exp(-reach^2
    / 2)`` (the component's mass inside, in 2-D).  The product of the two normals is
    ``N(x; mu, Sigma + h^2 I) N(y; m, S)`` with ``m - mu = B (x - mu)``, ``B = Sigma (Sigma +
    h^2 I)^-1``; whitened by ``Sigma``, ``y`` has mean length ``rho = |Sigma^-1/2 B (x -
    mu)|`` and covariance ``(I + Sigma / h^2)^-1`` (eigenvalues ``h^2 / (lambda + h^2)``).
    Its probability of lying in the reach disc is taken on the tangent line,
    ``Phi((reach - rho) / s)`` with ``s^2`` that covariance along ``ybar``: exact for a
    half-plane, and for a disc of reach ``r`` off by the curvature, at most about
    ``phi(0) s / r`` (0.013 at the bundled targets' ``h = 1 m``, ``sigma = 10 m``, where
    the exact error is at most 0.0065, at the rim; tested against the exact noncentral
    chi-square and against Monte Carlo).
    ``reach = inf`` gives the package's (untruncated) cross term.
    """
    x = np.atleast_2d(np.asarray(x, dtype=float))
    value = np.zeros(len(x))
    grad = np.zeros_like(x)
    finite = np.isfinite(reach)
    z = 1.0 - np.exp(-0.5 * reach**2) if finite else 1.0
    for w, mu, cov in zip(gmm.weights, gmm.means, gmm.covariances, strict=True):
        s1_inv = np.linalg.inv(cov + h * h * np.eye(2))
        d = x - mu
        dens = np.exp(-0.5 * np.einsum("ni,ij,nj->n", d, s1_inv, d)) \
            / (2 * np.pi * np.sqrt(np.linalg.det(cov + h * h * np.eye(2))))
        if not finite:
            value += w * dens
            grad -= (w * dens)[:, None] * (d @ s1_inv.T)
            continue
        # with Sigma^-1/2 as the whitening every matrix is a function of Sigma:
        # ybar = Sigma^1/2 (Sigma + h^2 I)^-1 d, its covariance h^2 (Sigma + h^2 I)^-1
        q = cov @ s1_inv @ s1_inv                  # rho^2 = d q d
        p = h * h * cov @ s1_inv @ s1_inv @ s1_inv  # ybar^T cov ybar = d p d
        rho2 = np.einsum("ni,ij,nj->n", d, q, d)
        tiny = rho2 < 1e-24                        # at the mean: no radial direction
        rho = np.sqrt(np.where(tiny, 1.0, rho2))
        s2 = np.where(tiny, np.mean(h * h / (np.linalg.eigvalsh(cov) + h * h)),
                      np.einsum("ni,ij,nj->n", d, p, d) / np.where(tiny, 1.0, rho2))
        s = np.sqrt(s2)
        a = np.where(tiny, np.inf, (reach - rho) / s)
        inside = ndtr(a)
        edge = np.where(tiny, 0.0, np.exp(-0.5 * np.minimum(a * a, 1e4)) / np.sqrt(2 * np.pi))
        qd, pd = d @ q.T, d @ p.T
        # grad a = -grad rho / s - (reach - rho) grad s / s^2, grad rho = q d / rho,
        # grad s = (p d - s^2 q d) / (s rho^2)
        grad_a = -qd / (rho * s)[:, None] \
            - ((reach - rho) / (s**3 * rho2 + tiny))[:, None] * (pd - s2[:, None] * qd)
        value += w / z * dens * inside
        grad += (w / z) * (-(dens * inside)[:, None] * (d @ s1_inv.T)
                           + (dens * edge)[:, None] * grad_a)
    return value, grad


def area_gradient(x, gmm, h, cutoff=5.0, *, tree=None, reach=3.0,
                  base=apf.attractive_gradient):
    """``base`` (:func:`crover_opt.micro.apf.attractive_gradient`) with its cross term
    replaced by the area's (:func:`area_cross_terms`)."""
    full = base(x, gmm, h, cutoff, tree=tree)
    return full + 2 * area_cross_terms(x, gmm, h, np.inf)[1] \
        - 2 * area_cross_terms(x, gmm, h, reach)[1]


def start_inside(target: GaussianMixture, n: int, seed: int, reach: float = 2.9):
    """``n`` draws of ``target`` within Mahalanobis ``reach`` of some component."""
    rng = np.random.default_rng(seed)
    out = np.zeros((0, 2))
    while len(out) < n:
        draw = target.sample(4 * n, seed=rng)
        out = np.vstack([out, draw[target.mahalanobis(draw).min(axis=1) <= reach]])
    return out[:n]


def rim_push(target, h, n, seeds, band=(2.6, 2.9)):
    """Mean outward move of one APF step (the step size of ``apf_waypoints``, no clip) of
    the robots in the Mahalanobis ``band``: total, self-term and cross term, and the
    total's standard error over those robots."""
    mean_var = float(target.weights @ np.trace(target.covariances, axis1=1, axis2=2)) / 2
    psi = apf.APFConfig().step * np.pi * (h * h + mean_var) ** 2
    total, cross = [], []
    for seed in range(seeds):
        x = start_inside(target, n, seed)
        g = apf.attractive_gradient(x, target, h)
        g_cross = -2 * area_cross_terms(x, target, h, np.inf)[1]
        maha = target.mahalanobis(x)
        nearest = maha.min(axis=1)
        u = x - target.means[maha.argmin(axis=1)]
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        rim = (nearest > band[0]) & (nearest < band[1])
        total += list(-psi * np.einsum("ni,ni->n", g[rim], u[rim]))
        cross += list(-psi * np.einsum("ni,ni->n", g_cross[rim], u[rim]))
    total, cross = np.array(total), np.array(cross)
    return {"robots": n, "rim_robots": len(total), "outward_m": float(total.mean()),
            "outward_se_m": float(total.std(ddof=1) / np.sqrt(len(total))),
            "self_m": float((total - cross).mean()), "cross_m": float(cross.mean())}


def settle(scenario, n, iterations, *, repulsion=True, area=False, seed=1, every=10):
    """Robots outside the area every ``every`` APF steps toward the target mixture."""
    target, reach = scenario.swarm.target, scenario.swarm.reach_mahalanobis
    radius = scenario.swarm.robot.radius
    cfg = apf_config_for(scenario.planner.grid_spacing, radius)
    if not repulsion:
        cfg = dataclasses.replace(cfg, repulsion=0.0)
    x = start_inside(target, n, seed)
    rows = []
    original = apf.attractive_gradient
    try:
        if area:
            apf.attractive_gradient = (lambda p, g, h, cutoff=5.0, *, tree=None:
                                       area_gradient(p, g, h, cutoff, tree=tree, reach=reach,
                                                     base=original))
        for it in range(1, iterations + 1):
            x = apf.apf_waypoints(x, [target], radius, scenario.obstacles, cfg)[-1]
            if it % every == 0 or it == iterations:
                maha = target.mahalanobis(x).min(axis=1)
                rows.append({"iteration": it, "outside": int((maha > reach).sum()),
                             "max_mahalanobis": float(maha.max())})
    finally:
        apf.attractive_gradient = original
    return rows


def shell_shares(maha: np.ndarray) -> list[float]:
    """Per cent of the distances in each of :data:`SHELLS`."""
    return (np.histogram(maha, SHELLS)[0] / len(maha) * 100).tolist()


def mixture_shells(target: GaussianMixture, samples: int = 400_000, seed: int = 0):
    """The target mixture's own shares per shell (Monte Carlo; standard error at most
    ``50 / sqrt(samples)`` per cent)."""
    return shell_shares(target.mahalanobis(start_inside(target, samples, seed, np.inf))
                        .min(axis=1))


def exits_after(maha: np.ndarray, positions: np.ndarray, reach: float, regions: dict,
                after_row: int = 0) -> dict:
    """Exits (a robot inside at row ``r``, outside at ``r + 1``, ``r >= after_row``) counted
    by where the robot is at ``r + 1``: ``regions`` maps a name to ``(x0, x1, y0, y1)``
    (first match wins; the rest is ``"elsewhere"``).  ``maha`` is ``(T + 1, N)``, each
    robot's least Mahalanobis distance to the target's components."""
    inside = maha <= reach
    rows, robots = np.nonzero(inside[after_row:-1] & ~inside[after_row + 1:])
    where = positions[after_row + 1 + rows, robots]
    counts = dict.fromkeys([*regions, "elsewhere"], 0)
    taken = np.zeros(len(where), dtype=bool)
    for name, (x0, x1, y0, y1) in regions.items():
        hit = ~taken & (where[:, 0] >= x0) & (where[:, 0] < x1) \
            & (where[:, 1] >= y0) & (where[:, 1] < y1)
        counts[name] = int(hit.sum())
        taken |= hit
    counts["elsewhere"] = int((~taken).sum())
    return counts


# Where scenario1's and scenario2's target area is left (x0, x1, y0, y1), metres: the left
# rim of the components at (175, 40) and (175, 60), and the waist where the areas of
# (175, 120) and (175, 60) touch at (175, 90).
TARGET_REGIONS = {"left rim (x 140-150)": (140.0, 150.0, -np.inf, np.inf),
                  "waist (x 160-190, y 85-95)": (160.0, 190.0, 85.0, 95.0)}


def _table(header, rows):
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="what", required=True)
    p = sub.add_parser("push")
    p.add_argument("--robots", type=int, nargs="+", default=[1000, 2000, 5000, 10000])
    p.add_argument("--seeds", type=int, default=10)
    p.add_argument("--scenario", default="scenario1")
    s = sub.add_parser("settle")
    s.add_argument("--robots", type=int, default=10000)
    s.add_argument("--iterations", type=int, default=300)
    s.add_argument("--no-repulsion", action="store_true")
    s.add_argument("--area", action="store_true")
    s.add_argument("--scenario", default="scenario1")
    r = sub.add_parser("run")
    r.add_argument("run", type=Path)
    r.add_argument("--at", type=float, nargs="+", default=[560.0, 600.0, 650.0, 700.0])
    r.add_argument("--exits-after", type=float, default=None,
                   help="count the exits from this time on by region (TARGET_REGIONS)")
    r.add_argument("--follow", type=float, default=None,
                   help="the robots outside at this time: their Mahalanobis distance from "
                        "50 s before to 30 s after, every 10 s")
    args = ap.parse_args()
    if args.what == "push":
        sc = load_scenario(args.scenario)
        h = apf_config_for(sc.planner.grid_spacing, sc.swarm.robot.radius).bandwidth
        rows = [rim_push(sc.swarm.target, h, n, args.seeds if n < 5000 else 3)
                for n in args.robots]
        print(_table(["N_r", "rim robots (2.6-2.9)", "outward per APF step (m)", "s.e.",
                      "self-term", "cross term"],
                     [[q["robots"], q["rim_robots"], f"{q['outward_m']:+.4f}",
                       f"{q['outward_se_m']:.4f}", f"{q['self_m']:+.4f}",
                       f"{q['cross_m']:+.4f}"] for q in rows]))
    elif args.what == "settle":
        sc = load_scenario(args.scenario, robots=args.robots)
        rows = settle(sc, args.robots, args.iterations, repulsion=not args.no_repulsion,
                      area=args.area)
        print(_table(["APF step", "outside", "max Mahalanobis"],
                     [[q["iteration"], q["outside"], f"{q['max_mahalanobis']:.3f}"]
                      for q in rows]))
    else:
        metrics = json.loads((args.run / "metrics.json").read_text())
        sc = load_scenario(metrics["scenario"], robots=metrics["n_robots"])
        target = sc.swarm.target
        z = np.load(args.run / "trajectories.npz")
        dt, positions = float(z["dt"]), z["positions"]
        names = [f"{a:g}-{b:g}" for a, b in zip(SHELLS[:-1], SHELLS[1:], strict=True)]
        rows = [["target mixture"] + [f"{v:.2f}" for v in mixture_shells(target)]]
        outside = []
        for t in args.at:
            row = min(int(round(t / dt)), len(positions) - 1)
            x = positions[row]
            maha = target.mahalanobis(x).min(axis=1)
            rows.append([f"robots at {row * dt:g} s"] + [f"{v:.2f}" for v in shell_shares(maha)])
            out = np.nonzero(maha > sc.swarm.reach_mahalanobis)[0]
            tree = cKDTree(x)
            near = [len(tree.query_ball_point(x[i], 1.0)) - 1 for i in out]
            outside.append([f"{row * dt:g}", len(out),
                            f"{np.median(near):.0f}" if near else "-"])
        print(_table(["Mahalanobis shell (%)"] + names, rows))
        print()
        print(_table(["t (s)", "robots outside", "median neighbours within 1 m"], outside))
        reach = sc.swarm.reach_mahalanobis
        if args.exits_after is not None:
            first = int(round(args.exits_after / dt))
            maha = np.stack([target.mahalanobis(q).min(axis=1) for q in positions[first:]])
            counts = exits_after(maha, positions[first:], reach, TARGET_REGIONS)
            print()
            print(f"exits from {first * dt:g} s on: "
                  + ", ".join(f"{k} {v}" for k, v in counts.items()))
        if args.follow is not None:
            at = int(round(args.follow / dt))
            step = int(round(10.0 / dt))
            rows = [at + k * step for k in range(-5, 4) if 0 <= at + k * step < len(positions)]
            maha = {k: target.mahalanobis(positions[k]).min(axis=1) for k in rows}
            who = np.nonzero(maha[at] > reach)[0]
            print()
            print(_table(["robot", f"position at {at * dt:g} s (m)"]
                         + [f"{k * dt:g} s" for k in rows],
                         [[i, np.round(positions[at, i], 1).tolist()]
                          + [f"{maha[k][i]:.2f}" for k in rows] for i in who]))

if __name__ == "__main__":
    main()
