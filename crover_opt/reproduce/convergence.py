"""OptiGMM against Ipopt on problem (P) over scenario1, scenario2 and narrow_passages:
the data of the convergence figure.

The comparison itself is :mod:`crover_opt.macro.crosscheck`'s (``pick_states`` chooses
the macro steps where (9i) binds, ``crosscheck_step`` solves each with Ipopt from starts
that owe nothing to OptiGMM), the same as ``crover crosscheck``.  The records are kept in
``OUT/convergence.json`` with the commit that made them, so ``--tables-only`` redraws the
figure without solving again unless the code has changed since.
"""

from __future__ import annotations

import json
from pathlib import Path

__all__ = ["compute_convergence", "load_or_compute"]


def compute_convergence(robots: int, n_states: int, starts: int,
                        scenarios: tuple[str, ...] = ("scenario1",), *,
                        progress: bool = False) -> dict:
    """OptiGMM's iterates and Ipopt's best at ``n_states`` macro states of each scenario
    (those where a CVaR row of (9i) binds first, :func:`~crover_opt.macro.crosscheck.
    pick_states`), each state's record naming its scenario."""
    from tqdm import tqdm

    from ..macro.crosscheck import crosscheck_step, pick_states
    from ..macro.planner import macro_rollout
    from ..provenance import source_commit, source_dirty
    from ..scenario import load_scenario

    loaded = {name: load_scenario(name, robots=robots) for name in scenarios}
    epsilon = {name: float(sc.planner.epsilon) for name, sc in loaded.items()}
    if len(set(epsilon.values())) > 1:    # before any solve: the figure draws one epsilon
        raise ValueError(f"the scenarios' epsilons differ ({epsilon}); the figure draws one")
    states = []
    bar = tqdm(total=len(scenarios) * n_states, desc="convergence", unit="state",
               disable=not progress)
    for name, sc in loaded.items():
        steps = macro_rollout(sc)
        for index in pick_states(steps, n_states):
            step = steps[index]
            record, _ = crosscheck_step(step, starts=starts, seed=int(index))
            states.append({"scenario": name, "record": record,
                           "objective_history": [float(v)
                                                 for v in step.result.objective_history],
                           "max_cvar_history": [float(v)
                                                for v in step.result.max_cvar_history]})
            bar.update()
    bar.close()
    return {"scenarios": list(scenarios), "robots": robots, "n_states": n_states,
            "starts": starts, "epsilon": next(iter(epsilon.values()), 0.0),
            "git_commit": source_commit(), "git_dirty": source_dirty(), "states": states}


def load_or_compute(out: Path, robots: int, n_states: int, starts: int,
                    scenarios: tuple[str, ...] = ("scenario1",), *, stale_of,
                    refresh_stale: bool = True, progress: bool = False) -> dict | None:
    """``OUT/convergence.json`` when it matches the settings (robots, states per scenario,
    starts, scenarios) (and, with ``refresh_stale``,
    is not stale by ``stale_of``, :func:`~.provenance.staleness`), else computed afresh and
    written; the returned dict's ``stale`` says why it is stale (None: it is not).  None
    when ``n_states`` is 0."""
    from ..sim.record import atomic_write_json

    if n_states <= 0:
        return None
    path = Path(out) / "convergence.json"
    if path.is_file():
        data = json.loads(path.read_text())
        same = (data.get("robots"), data.get("n_states"), data.get("starts"),
                data.get("scenarios")) == (robots, n_states, starts, list(scenarios))
        if same and (not refresh_stale or stale_of(data) is None):
            data["stale"] = stale_of(data)
            return data
    data = compute_convergence(robots, n_states, starts, scenarios, progress=progress)
    atomic_write_json(path, data)
    data["stale"] = stale_of(data)
    return data
