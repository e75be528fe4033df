"""Measure crover_opt.risk against the independent references of tests/unit/test_risk.py.

Usage: .venv/bin/python -m scripts.risk_accuracy [--trials N]
Prints the worst error, relative to the mixture's scale max|mu| + max(s), over random
mixtures of 1-6 components and the six alphas of issue 2, and the worst gradient error
against central differences.
"""

from __future__ import annotations

import argparse
import warnings

import numpy as np

from crover_opt import risk
from tests.unit.test_risk import (
    ALPHAS,
    random_mixture,
    reference_cvar_quad,
    reference_cvar_ru,
    reference_var,
    scale_of,
    weight_derivative_fd,
)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--trials", type=int, default=20)
    args = parser.parse_args()
    warnings.simplefilter("ignore")
    rng = np.random.default_rng(2026)
    worst = {"var": 0.0, "cvar_ru": 0.0, "cvar_quad": 0.0, "grad_fd": 0.0}
    count = 0
    for alpha in ALPHAS:
        for k in range(1, 7):
            for _ in range(args.trials):
                w, mu, s = random_mixture(rng, k)
                sc = scale_of(mu, s)
                worst["var"] = max(worst["var"], abs(risk.gmm_var(w, mu, s, alpha)
                                                     - reference_var(w, mu, s, alpha)) / sc)
                cvar = risk.gmm_cvar(w, mu, s, alpha)
                worst["cvar_ru"] = max(worst["cvar_ru"],
                                       abs(cvar - reference_cvar_ru(w, mu, s, alpha)) / sc)
                worst["cvar_quad"] = max(worst["cvar_quad"],
                                         abs(cvar - reference_cvar_quad(w, mu, s, alpha)) / sc)
                grad = risk.gmm_cvar_grad(w, mu, s, alpha)
                for j in range(k):
                    fd = weight_derivative_fd(w, mu, s, alpha, j)
                    worst["grad_fd"] = max(worst["grad_fd"], abs(grad[j] - fd))
                count += 1
    print(f"{count} random mixtures (K = 1..6, alpha in {ALPHAS})")
    for key, value in worst.items():
        print(f"  worst {key:<10} {value:.2e}")


if __name__ == "__main__":
    main()
