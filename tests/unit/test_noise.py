"""Noise-aware safety (issue 17): the margins against Monte Carlo of the localisation error,
the filter's rows on true positions, and metrics that tell the truth under untold noise."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from crover_opt.micro.controller import (
    NOISE_ROW_PROBABILITY,
    ControlConfig,
    SwarmController,
    noise_margins,
)
from crover_opt.micro.models import model_for_robot
from crover_opt.micro.safety import filter_first_move
from crover_opt.scenario import load_robot


def _binomial_band(p_fail: float, n: int, k: float = 5.0) -> float:
    """k standard deviations of a binomial share (the Monte Carlo's sampling error)."""
    return k * np.sqrt(p_fail * (1 - p_fail) / n)


@pytest.mark.parametrize("probability", [0.9, 0.99, NOISE_ROW_PROBABILITY])
def test_margins_are_the_quantiles_of_the_relative_error(probability):
    """n . e_i and n . (e_i - e_j) for random unit n exceed the margins with probability
    1 - probability (2e6 samples; the band is 5 binomial standard deviations)."""
    rng = np.random.default_rng(7)
    sigma, n = 0.03, 2_000_000
    pair, obstacle = noise_margins(sigma, probability)
    angle = rng.uniform(-np.pi, np.pi, n)
    normal = np.c_[np.cos(angle), np.sin(angle)]
    e_i, e_j = sigma * rng.standard_normal((2, n, 2))
    along_pair = np.einsum("ki,ki->k", normal, e_i - e_j)
    along_wall = np.einsum("ki,ki->k", normal, e_i)
    band = _binomial_band(1 - probability, n)
    assert abs(np.mean(along_pair > pair) - (1 - probability)) <= band
    assert abs(np.mean(along_wall > obstacle) - (1 - probability)) <= band
    # the pair's margin is not the obstacle's: with it, a pair breaks far more often
    assert np.mean(along_pair > obstacle) > (1 - probability) + 10 * band


def test_margins_zero_without_noise_and_refuse_nonsense():
    assert noise_margins(0.0) == (0.0, 0.0)
    with pytest.raises(ValueError):
        noise_margins(-0.01)
    with pytest.raises(ValueError):
        noise_margins(0.01, 1.0)


@pytest.fixture(scope="module")
def model():
    return model_for_robot(load_robot("differential_drive"), dt=0.1)


def _head_on_trials(model, sigma, margin_probability, trials, seed=3):
    """Pairs of robots driving full speed at each other, 0..30 cm beyond the safe
    distance, each filtering its move on measured positions: the true clearance after
    the exact moves, (trials,)."""
    rng = np.random.default_rng(seed)
    radius = model.radius
    gap = rng.uniform(0.0, 0.3, trials)
    margin = 0.0 if margin_probability is None else noise_margins(sigma, margin_probability)[0]
    p_a = np.zeros((trials, 2))
    p_b = np.c_[2 * radius + margin + gap, np.zeros(trials)]
    x = np.r_[np.c_[p_a, np.zeros(trials)], np.c_[p_b, np.full(trials, np.pi)]]
    seen = x.copy()
    seen[:, :2] += sigma * rng.standard_normal((2 * trials, 2))
    u = np.c_[np.full(2 * trials, model.v_max), np.zeros(2 * trials)]
    i = np.arange(trials)
    pairs = (np.r_[i, i + trials], np.r_[i + trials, i])
    out, _, infeasible = filter_first_move(seen, u, model, radius=radius, pairs=pairs,
                                           pair_margin=margin)
    assert not infeasible.any()
    step = model.step.map(2 * trials)
    true_next = np.asarray(step(x.T, out.T)).T[:, :2]
    return np.linalg.norm(true_next[:trials] - true_next[trials:], axis=1) - 2 * radius


def test_filter_keeps_true_distance_with_the_stated_probability(model):
    """With the pair margin of probability 0.99, the TRUE clearance after both robots
    take their filtered moves is negative in at most 1 % of trials (+ sampling error);
    without the margin about half the binding trials break it."""
    sigma, trials, prob = 0.05, 40_000, 0.99
    with_margin = _head_on_trials(model, sigma, prob, trials)
    assert np.mean(with_margin < 0) <= (1 - prob) + _binomial_band(1 - prob, trials)
    without = _head_on_trials(model, sigma, None, trials)
    assert np.mean(without < 0) > 0.2


def test_controller_keeps_the_margins(model):
    """SwarmController(position_noise) hands the margins to its rows: a robot beside a
    wall stays z sigma farther from it than the safe radius, a pair z sqrt(2) sigma."""
    from crover_opt.geometry import Polygon

    sigma = 0.02
    pair, obstacle = noise_margins(sigma)
    ctl = SwarmController(model, 1, [Polygon.from_vertices([[1, -5], [2, -5], [2, 5],
                                                            [1, 5]])],
                          config=ControlConfig(position_noise=sigma))
    x = np.array([[0.0, 0.0, 0.0]])
    ref = np.tile([[3.0, 0.0]], (1, ctl.horizon, 1))
    for _ in range(60):
        u, _ = ctl.step(x, np.zeros((1, 2)), ref)
        x = np.asarray(model.step(x[0], u[0])).T
    assert ctl.safe_radius + obstacle - 1e-6 <= 1.0 - x[0, 0] <= ctl.safe_radius + \
        obstacle + 0.02   # it drove up to the tightened wall
    assert ctl.pair_margin == pytest.approx(pair) and ctl.obstacle_margin == \
        pytest.approx(obstacle)


def test_untold_noise_metrics_from_true_positions():
    """Faults(position_noise) that the controller is not told about: the recorded
    positions are the true ones (steps no longer than v_max dt, where noise of 5 cm would
    jump 7 cm) and the metrics are computed from them."""
    from crover_opt.scenario import load_scenario
    from crover_opt.sim.loop import Faults, LoopConfig, run_closed_loop
    from crover_opt.sim.metrics import min_pair_clearance

    sc = load_scenario("ddr_lab", robots=6)
    cfg = LoopConfig(max_macro_steps=1, faults=Faults(position_noise=0.05, seed=1),
                     control=ControlConfig(position_noise=0.0))
    run = run_closed_loop(sc, cfg)
    step = np.linalg.norm(np.diff(run.positions, axis=0), axis=2)
    v_max = sc.swarm.robot.v_max
    assert step.max() <= v_max * run.dt + 1e-9
    assert step.max() > 0.5 * v_max * run.dt                # the robots did move
    assert run.metrics["min_dij_m"] == pytest.approx(min_pair_clearance(run.positions,
                                                                        run.radius))
    assert run.metrics["faults"]["position_noise_m"] == 0.05


def test_runspec_tells_the_controller_the_larger_noise():
    """--position-noise injects the noise and tells the controller; a scenario's
    [controller] position_noise tells it without injecting; the larger one is told."""
    import tomllib
    from dataclasses import replace

    import crover_opt
    from crover_opt.runspec import RunSpec
    from crover_opt.scenario import load_scenario

    path = Path(crover_opt.__file__).parent / "models" / "scenarios" / "ddr_lab.toml"
    data = tomllib.loads(path.read_text())
    data.setdefault("controller", {})["position_noise"] = 0.02
    told = load_scenario(data)
    plain = load_scenario("ddr_lab")
    assert told.controller.position_noise == 0.02 and plain.controller.position_noise == 0
    for scenario, flag, expected in ((plain, 0.01, 0.01), (told, 0.0, 0.02),
                                     (told, 0.01, 0.02), (told, 0.05, 0.05)):
        cfg = RunSpec("ddr_lab", position_noise=flag).loop_config(scenario)
        assert cfg.control.position_noise == expected
        assert cfg.faults.position_noise == flag          # only the flag injects noise
    assert replace(told.controller, position_noise=0.0) == plain.controller


def test_the_loop_tells_its_default_controller_the_injected_noise(monkeypatch):
    """run_closed_loop with injected noise and no ControlConfig of its own: the controller
    it builds is told the noise (before 2026-12-17 only RunSpec did this, and a Python
    caller's controller kept zero margins; a tiny map touched an obstacle by 9 mm)."""
    import crover_opt.sim.loop as loop
    from crover_opt.scenario import load_scenario

    class Built(Exception):
        pass

    def spy(model, n_robots, obstacles, config, workspace):
        assert workspace == (0.0, 200.0, 0.0, 160.0)     # the map's edges bound the robots
        raise Built(config)

    monkeypatch.setattr(loop, "SwarmController", spy)
    sc = load_scenario("scenario1", robots=4)
    for noise, told in ((0.02, 0.02), (0.0, 0.0)):
        with pytest.raises(Built) as built:
            loop.run_closed_loop(sc, loop.LoopConfig(faults=loop.Faults(position_noise=noise)))
        config = built.value.args[0]
        assert config.position_noise == told and config.solver == sc.controller.dmpc
    assert loop.default_control(sc, loop.Faults(), "exact").solver == "exact"
