"""Compile the controller's numba kernels into their disk cache, once per environment.

``make`` runs this right after installing the package, as pip compiles the ``.py`` files
to bytecode: the kernels are compiled for every bundled robot model
(:func:`crover_opt.micro.warmup.warm_up`) and numba caches them beside their sources
(``crover_opt/micro/__pycache__``), so the first run and the first tests only load them.
On the 2-core machine compiling takes 26.5 s; loading them, 0.6 s.

    python scripts/compile_kernels.py
"""

from __future__ import annotations

import sys
import time

from crover_opt.micro.models import model_for_robot
from crover_opt.micro.warmup import warm_up
from crover_opt.scenario import bundled_robots, load_robot


def main() -> int:
    t0 = time.perf_counter()
    for name in bundled_robots():       # the QP kernels (the first model's call) and each
        warm_up(model_for_robot(load_robot(name)))   # model's own closed-form rollout
    print(f"numba kernels compiled or loaded from the cache in "
          f"{time.perf_counter() - t0:.1f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
