"""What the reproduction runs: its profiles (sizes, seeds, bounds) and the grid of runs.

Every run is a :class:`~crover_opt.runspec.RunSpec`; a *cell* of a table is the runs of one
setting over its seeds.  The first seed of every cell is the scenario file's own (``None``,
run id without ``-s``), the others are 1, 2, ...  Parts of the grid (``--only``):

``table2``       scenario1, every size and method (Table II)
``table3``       scenario2, every size and method (Table III)
``fig7``         scenario2 at each of ``alpha_robots``, alpha = 0.05 and 0.3 (Fig. 7)
``table4``       narrow_passages at ``kappa_robots``: ``kappa0`` and ``crover`` at kappa 5, 10
``table5``       the three lab scenarios with the exact DMPC (Table V)
``convergence``  OptiGMM against Ipopt on scenario1, scenario2, narrow_passages (no runs)
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

from ..runspec import RunSpec

__all__ = ["Profile", "QUICK", "FULL", "PARTS", "TABLE_METHODS", "COMPARISON_SCENARIOS",
           "LABS", "KAPPAS", "ALPHAS", "seeds", "Grid"]

TABLE_METHODS = ("crover", "fc", "pc", "tube", "cc-adoc")
COMPARISON_SCENARIOS = {"table2": "scenario1", "table3": "scenario2"}
LABS = ("agv_lab", "uav_lab", "ddr_lab")        # Table V's order: AGVs, UAVs, DDRs
KAPPAS = (0.0, 5.0, 10.0)
ALPHAS = (0.05, 0.3)
PARTS = ("table2", "table3", "fig7", "table4", "table5", "convergence")


@dataclass(frozen=True)
class Profile:
    """Sizes, seeds and bounds of a reproduction.

    ``seeds`` : runs per cell of Tables II and III, by method (C-ROVER at least three in
    the full profile; FC and Tube five, as the paper averages its sampling-based baselines
    over five independent simulations).
    """

    name: str
    sizes: tuple[int, ...]                               # Tables II and III
    seeds: dict = field(default_factory=dict)            # method -> runs per cell
    # Fig. 7: one size or several, the paper's (1000) first; issue 12 also asks for 250
    alpha_robots: int | tuple[int, ...] = 1000
    alpha_seeds: int = 3
    kappa_robots: int = 250                              # Table IV, Fig. 8
    kappa_seeds: int = 3
    lab_robots: dict = field(default_factory=dict)       # Table V ({}: the scenarios' own)
    lab_seeds: int = 3                                   # the paper: three trials
    lab_controller: str = "exact"                        # t_cal: the exact DMPC's solver
    lab_max_time: float | None = None                    # simulated s (None: the file's)
    max_wall_time: float | None = None                   # per run, seconds
    figure_size: int = 250                               # Fig. 6: largest size up to this
    crosscheck_robots: int = 25
    crosscheck_states: int = 2                           # per scenario; 0: no figure
    crosscheck_scenarios: tuple[str, ...] = ("scenario1", "scenario2", "narrow_passages")
    crosscheck_starts: int = 8
    workers: int = 2

    def seeds_of(self, method: str) -> int:
        return int(self.seeds.get(method, 1))

    @property
    def large_sizes(self) -> tuple[int, ...]:
        """The sizes where "C-ROVER's smallest t at large N_r" is checked: the upper half."""
        s = sorted(self.sizes)
        return tuple(s[len(s) // 2:])

    @property
    def alpha_sizes(self) -> tuple[int, ...]:
        """Fig. 7's swarm sizes, the paper's first (``alpha_robots`` as a tuple)."""
        a = self.alpha_robots
        return tuple(int(n) for n in a) if isinstance(a, (tuple, list)) else (int(a),)

    @property
    def fig6_size(self) -> int:
        small = [n for n in self.sizes if n <= self.figure_size]
        return max(small) if small else min(self.sizes)


QUICK = Profile("quick", sizes=(6, 10),
                seeds={"crover": 2, "fc": 2, "tube": 2, "pc": 1, "cc-adoc": 1},
                alpha_robots=10, alpha_seeds=2, kappa_robots=10, kappa_seeds=1,
                lab_robots={"ddr_lab": 4, "agv_lab": 3, "uav_lab": 3}, lab_seeds=1,
                lab_max_time=60.0, max_wall_time=300.0, crosscheck_robots=10, crosscheck_states=1,
                crosscheck_starts=2, crosscheck_scenarios=("scenario1",))
FULL = Profile("full", sizes=(25, 50, 250, 500, 1000),
               seeds={"crover": 3, "fc": 5, "tube": 5, "pc": 1, "cc-adoc": 1},
               alpha_robots=(1000, 250), alpha_seeds=3, kappa_robots=250, kappa_seeds=3,
               lab_seeds=3, max_wall_time=3600.0)


def seeds(count: int) -> tuple[int | None, ...]:
    """The seeds of a cell of ``count`` runs: the scenario's own (None), then 1, 2, ..."""
    return (None,) + tuple(range(1, max(int(count), 1)))


@functools.lru_cache(maxsize=None)
def _file_value(scenario: str, name: str) -> float:
    from ..scenario import load_scenario

    return float(getattr(load_scenario(scenario).planner, name))


def _override(scenario: str, name: str, value: float | None) -> float | None:
    """``value`` as a run's override: None when it is the scenario file's own (the run is
    then the same as the cell that does not set it)."""
    return None if value is None or value == _file_value(scenario, name) else float(value)


class Grid:
    """The runs of ``profile``, by part and by cell."""

    def __init__(self, profile: Profile) -> None:
        self.profile = profile

    def spec(self, scenario: str, method: str = "crover", robots: int | None = None, *,
             alpha: float | None = None, kappa: float | None = None,
             seed: int | None = None, controller: str = "auto",
             max_time: float | None = None) -> RunSpec:
        return RunSpec(scenario=scenario, method=method, robots=robots,
                       alpha=_override(scenario, "alpha", alpha),
                       kappa=_override(scenario, "kappa", kappa), seed=seed,
                       controller=controller, max_time=max_time,
                       max_wall_time=self.profile.max_wall_time, picture=False)

    # -- cells: the runs of one setting over its seeds -----------------------------------
    def comparison_cell(self, scenario: str, method: str, n: int) -> list[RunSpec]:
        return [self.spec(scenario, method, n, seed=s)
                for s in seeds(self.profile.seeds_of(method))]

    def alpha_cell(self, alpha: float, robots: int | None = None) -> list[RunSpec]:
        """Fig. 7's runs at ``alpha`` with ``robots`` (default: the first of
        :attr:`Profile.alpha_sizes`, the paper's)."""
        n = self.profile.alpha_sizes[0] if robots is None else int(robots)
        return [self.spec("scenario2", "crover", n, alpha=alpha, seed=s)
                for s in seeds(self.profile.alpha_seeds)]

    def kappa_cell(self, kappa: float) -> list[RunSpec]:
        n = self.profile.kappa_robots
        if kappa == 0:   # Table IV's ablation: round GCs (crover_opt.baselines' kappa0)
            return [self.spec("narrow_passages", "kappa0", n, seed=s)
                    for s in seeds(self.profile.kappa_seeds)]
        return [self.spec("narrow_passages", "crover", n, kappa=kappa, seed=s)
                for s in seeds(self.profile.kappa_seeds)]

    def lab_cell(self, lab: str) -> list[RunSpec]:
        return [self.spec(lab, "crover", self.profile.lab_robots.get(lab), seed=s,
                          controller=self.profile.lab_controller,
                          max_time=self.profile.lab_max_time)
                for s in seeds(self.profile.lab_seeds)]

    # -- parts ---------------------------------------------------------------------------
    def part(self, name: str) -> list[RunSpec]:
        """The runs of one part (:data:`PARTS`)."""
        if name in COMPARISON_SCENARIOS:
            sc = COMPARISON_SCENARIOS[name]
            return [r for n in self.profile.sizes for m in TABLE_METHODS
                    for r in self.comparison_cell(sc, m, n)]
        if name == "fig7":
            return [r for n in self.profile.alpha_sizes for a in ALPHAS
                    for r in self.alpha_cell(a, n)]
        if name == "table4":
            return [r for k in KAPPAS for r in self.kappa_cell(k)]
        if name == "table5":
            return [r for lab in LABS for r in self.lab_cell(lab)]
        if name == "convergence":
            return []
        raise ValueError(f"unknown part {name!r}; choose from {', '.join(PARTS)}")

    def figure_runs(self) -> set[str]:
        """Run ids whose thinned paths are kept for the figures (Fig. 6: the first seed of
        every method at :attr:`Profile.fig6_size`; Fig. 8: the first seed per kappa)."""
        n = self.profile.fig6_size
        ids = {self.comparison_cell(sc, m, n)[0].run_id
               for sc in COMPARISON_SCENARIOS.values() for m in TABLE_METHODS}
        ids |= {self.kappa_cell(k)[0].run_id for k in KAPPAS}
        return ids

    def runs(self, only: tuple[str, ...] | None = None,
             max_robots: int | None = None) -> list[RunSpec]:
        """Every run of the parts ``only`` (default: all), duplicates removed, at most
        ``max_robots`` robots (None: any; a lab at its own size counts as its file's),
        small runs first so that an interrupted reproduction has filled the small rows."""
        unique: dict[str, RunSpec] = {}
        for name in only or PARTS:
            for r in self.part(name):
                unique.setdefault(r.run_id, r)
        runs = list(unique.values())
        if max_robots is not None:
            runs = [r for r in runs if _robots(r) <= max_robots]
        return sorted(runs, key=lambda r: (_robots(r), r.run_id))


@functools.lru_cache(maxsize=None)
def _file_robots(scenario: str) -> int:
    from ..scenario import load_scenario

    return int(load_scenario(scenario).n_robots)


def _robots(spec: RunSpec) -> int:
    return spec.robots if spec.robots is not None else _file_robots(spec.scenario)
