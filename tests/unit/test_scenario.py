"""Scenario loading and every refusal listed in INTERFACE.md section 3."""

from __future__ import annotations

import copy

import numpy as np
import pytest
from scipy.spatial import cKDTree

from crover_opt.cli import main
from crover_opt.errors import ScenarioError
from crover_opt.geometry import union_signed_distance
from crover_opt.scenario import (
    PlannerConfig,
    bundled_scenarios,
    load_robot,
    load_scenario,
)
from tests.conftest import base_scenario


def edited(**changes):
    """A copy of the base scenario with dotted-path edits; value None deletes the key."""
    data = copy.deepcopy(base_scenario())
    for dotted, value in changes.items():
        keys = dotted.split("__")
        node = data
        for k in keys[:-1]:
            node = node[int(k)] if isinstance(node, list) else node[k]
        last = keys[-1]
        if value is None:
            del node[last]
        else:
            node[last] = value
    return data


INVALID = {
    "negative weight": (edited(swarm__initial__weights=[-0.5, 1.5]),
                        "swarm.initial.weights", "non-negative"),
    "weights sum": (edited(swarm__target__weights=[0.9]), "swarm.target.weights", "sum to 1"),
    "asymmetric cov": (edited(swarm__initial__covariances=[[4, 1], [0, 4]]),
                       "swarm.initial.covariances", "symmetric"),
    "indefinite cov": (edited(swarm__target__covariances=[[[1, 2], [2, 1]]]),
                       "swarm.target.covariances[0]", "positive definite"),
    "target in obstacle": (edited(swarm__target__means=[[20, 15]]),
                           "swarm.target.means[0]", "inside an obstacle"),
    "initial in obstacle": (edited(swarm__initial__means=[[5, 10], [19, 12]]),
                            "swarm.initial.means[1]", "inside an obstacle"),
    "target outside": (edited(swarm__target__means=[[45, 15]]),
                       "swarm.target.means[0]", "outside the workspace"),
    "initial outside": (edited(swarm__initial__means=[[-1, 10], [5, 20]]),
                        "swarm.initial.means[0]", "outside the workspace"),
    "self-intersecting": (edited(obstacles=[{"vertices": [[18, 8], [22, 22], [22, 8], [18, 22]]}]),
                          "obstacles[0].vertices", "self-intersecting"),
    "two vertices": (edited(obstacles=[{"vertices": [[18, 8], [22, 22]]}]),
                     "obstacles[0].vertices", "at least 3"),
    "unknown robot": (edited(swarm__robot="hovercraft"), "swarm.robot", "unknown robot"),
    "unknown model": (edited(swarm__robot={"model": "legged", "radius": 0.1, "v_max": 1.0}),
                      "swarm.robot.model", "unknown kinematic model"),
    "cannot place": (edited(swarm__robots=400, swarm__initial__covariances=[[0.05, 0], [0, 0.05]]),
                     "swarm.robots", "cannot place"),
    "overlapping positions": (edited(swarm__initial={"positions": [[5, 5], [5.1, 5], [5, 9]]},
                                     swarm__robots=3),
                              "swarm.initial.positions[1]", "overlaps"),
    "non-numeric robots": (edited(swarm__robots="many"), "swarm.robots", "must be an integer"),
    "non-numeric alpha": (edited(planner__alpha="low"), "planner.alpha", "must be a number"),
    "non-numeric vertex": (edited(obstacles=[{"vertices": [[18, 8], [22, "x"], [22, 22]]}]),
                           "obstacles[0].vertices", "numbers"),
    "bad alpha": (edited(planner__alpha=0.0), "planner.alpha", "in (0, 1]"),
    "bad horizon": (edited(planner__horizon=0), "planner.horizon", ">= 1"),
    "missing workspace": (edited(workspace=None), "workspace", "missing"),
    "missing bounds": (edited(workspace__bounds=None), "workspace.bounds", "missing"),
    "bad bounds": (edited(workspace__bounds=[10, 0, 0, 10]), "workspace.bounds", "xmin < xmax"),
    "missing target": (edited(swarm__target=None), "swarm.target", "missing"),
    "missing robots": (edited(swarm__robots=None), "swarm.robots", "missing"),
    "missing means": (edited(swarm__target__means=None), "swarm.target.means", "missing"),
    "means count": (edited(swarm__target__means=[[35, 15], [35, 5]]), "swarm.target.means",
                    "one [x, y] per weight"),
    "negative radius": (edited(swarm__robot={"model": "differential_drive", "radius": -1,
                                             "v_max": 1.0}), "swarm.robot.radius", "> 0"),
}


@pytest.mark.parametrize("case", sorted(INVALID))
def test_invalid_scenario_is_refused_by_crover_run(case, write_scenario, tmp_path, capsys):
    data, field, problem = INVALID[case]
    path = write_scenario(data)
    out = tmp_path / "run-out"
    status = main(["run", str(path), "--out", str(out), "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert status == 2
    assert len(err) == 1, err
    assert err[0].startswith(f"error: {path}: {field}: "), err[0]
    assert problem in err[0]
    assert "Traceback" not in err[0]
    assert not out.exists()


def test_toml_syntax_error(write_scenario, capsys):
    path = write_scenario("name = 'x'\n[workspace\nbounds = [0, 1, 0, 1]\n")
    assert main(["run", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"error: {path}: toml: invalid TOML syntax")
    assert "\n" not in err


def test_missing_file_and_unknown_name(capsys):
    assert main(["run", "/nonexistent/dir/x.toml"]) == 2
    assert "no such file" in capsys.readouterr().err
    assert main(["run", "no_such_scenario"]) == 2
    assert "not a bundled scenario" in capsys.readouterr().err


@pytest.mark.parametrize("flags,field", [
    (["--alpha", "1.5"], "planner.alpha (--alpha)"),
    (["--kappa", "-1"], "planner.kappa (--kappa)"),
])
def test_flag_overrides_are_validated(flags, field, write_scenario, capsys):
    path = write_scenario(base_scenario())
    assert main(["run", str(path), *flags]) == 2
    assert f": {field}: " in capsys.readouterr().err


@pytest.mark.parametrize("flags", [["--robots", "0"], ["--robots", "x"], ["--seed", "-1"],
                                   ["--max-time", "0"], ["--bogus"]])
def test_usage_errors_exit_2(flags, capsys):
    assert main(["run", *flags]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and "\n" not in err


def test_non_empty_out_dir_is_refused(write_scenario, tmp_path, capsys):
    out = tmp_path / "busy"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    assert main(["run", str(write_scenario(base_scenario())), "--out", str(out)]) == 2
    assert "not empty" in capsys.readouterr().err
    assert (out / "keep.txt").read_text() == "mine"


def test_valid_scenario_runs_and_a_partial_run_is_written(write_scenario, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["run", str(write_scenario(base_scenario())), "--out", str(out), "--quiet",
                 "--max-macro-steps", "1"]) == 3   # stopped early: the task failed
    assert "results:" in capsys.readouterr().out
    assert {p.name for p in out.iterdir()} == {"trajectories.npz", "metrics.json",
                                               "plan.json", "trajectories.png"}


# ---------------------------------------------------------------------- valid loading

def test_defaults_are_the_papers(write_scenario):
    data = base_scenario()
    del data["planner"]
    s = load_scenario(write_scenario(data))
    assert s.planner == PlannerConfig()
    assert (s.planner.alpha, s.planner.epsilon, s.planner.horizon) == (0.05, 0.0, 2)
    assert (s.planner.lambda_stage, s.planner.lambda_terminal) == (1.0, 3.0)
    assert (s.controller.dt, s.controller.horizon) == (0.1, 16)
    assert s.swarm.reach_mahalanobis == 3.0


def test_overrides_and_start_positions(write_scenario):
    path = write_scenario(base_scenario())
    s = load_scenario(path, robots=40, seed=9, alpha=0.3, kappa=0.0)
    assert s.n_robots == 40 and s.swarm.seed == 9
    assert s.planner.alpha == 0.3 and s.planner.kappa == 0.0
    p = s.start_positions
    r = s.swarm.robot.radius
    assert p.shape == (40, 2)
    assert cKDTree(p).query_pairs(2 * r) == set()
    assert np.all(union_signed_distance(p, s.obstacles) >= r)
    assert np.all(s.workspace.contains(p, margin=r))
    np.testing.assert_array_equal(p, load_scenario(path, robots=40, seed=9).start_positions)
    assert not np.array_equal(p, load_scenario(path, robots=40, seed=10).start_positions)


def test_explicit_positions(write_scenario):
    data = edited(swarm__initial={"positions": [[5, 5], [6, 5], [5, 9]]}, swarm__robots=None)
    s = load_scenario(write_scenario(data))
    assert s.n_robots == 3 and s.swarm.initial is None
    with pytest.raises(ScenarioError, match="conflicts"):
        load_scenario(write_scenario(data), robots=5)


def test_unknown_keys_warn(write_scenario):
    data = edited(planner__alpah=0.2)
    s = load_scenario(write_scenario(data))
    assert any("planner.alpah: unknown key" in w for w in s.warnings)


def test_non_convex_obstacles_are_decomposed():
    s = load_scenario("scenario2")
    assert len(s.convex_obstacles) > len(s.obstacles)
    assert all(p.is_convex for p in s.convex_obstacles)


@pytest.mark.parametrize("name", ["scenario1", "scenario2", "narrow_passages", "agv_lab",
                                  "uav_lab", "ddr_lab"])
def test_bundled_scenarios_load(name):
    assert name in bundled_scenarios()
    s = load_scenario(name)
    assert s.n_robots == {"scenario1": 50, "scenario2": 50, "narrow_passages": 250,
                          "agv_lab": 10, "uav_lab": 10, "ddr_lab": 20}[name]
    assert s.warnings == ()


def test_scenario1_is_the_papers_setting():
    s = load_scenario("scenario1")
    assert s.workspace.bounds == (0.0, 200.0, 0.0, 160.0)
    np.testing.assert_allclose(s.swarm.initial.weights, [0.1875, 0.1875, 0.375, 0.25])
    np.testing.assert_allclose(s.swarm.initial.means, [[25, 35], [25, 55], [25, 115], [25, 135]])
    np.testing.assert_allclose(s.swarm.target.weights, [0.25, 0.375, 0.375])
    np.testing.assert_allclose(s.swarm.target.covariances, [np.eye(2) * 100] * 3)
    assert all(50 <= v for o in s.obstacles for v in o.vertices[:, 0])
    assert all(v <= 150 for o in s.obstacles for v in o.vertices[:, 0])


def test_scenarios_scale_to_1000_robots():
    for name in ("scenario1", "scenario2"):
        assert load_scenario(name, robots=1000).start_positions.shape == (1000, 2)


@pytest.mark.parametrize("name,model,radius,v_max", [
    ("differential_drive", "differential_drive", 0.12, 1.5),
    ("ddr", "differential_drive", 0.1, 0.15),
    ("ackermann", "ackermann", 0.173, 0.1),
    ("quadrotor", "quadrotor", 0.065, 0.3),
])
def test_bundled_robots(name, model, radius, v_max):
    robot = load_robot(name)
    assert (robot.model, robot.radius, robot.v_max) == (model, radius, v_max)
    if name == "ddr":
        assert robot.params["omega_max"] == pytest.approx(np.pi / 2)
    if name == "ackermann":
        assert robot.params["steering_rate_max"] == pytest.approx(np.radians(45))
    if name == "quadrotor":
        assert robot.params["altitude"] == 0.6


def test_crover_scenarios_lists_every_bundled_one(capsys):
    assert main(["scenarios"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    names = [line.split()[0] for line in lines]
    assert names == bundled_scenarios()
    robots = {line.split()[0]: int(line.split()[1]) for line in lines}
    assert robots["narrow_passages"] == 250


def test_inline_robot_needs_only_model_and_radius(write_scenario):
    data = edited(swarm__robot={"model": "differential_drive", "radius": 0.2})
    robot = load_scenario(write_scenario(data)).swarm.robot
    assert (robot.radius, robot.v_max) == (0.2, 1.5)          # v_max from the bundled model
    assert robot.params["omega_max"] == load_robot("differential_drive").params["omega_max"]
    data = edited(swarm__robot={"model": "ackermann", "radius": 0.2, "wheelbase": 0.3})
    robot = load_scenario(write_scenario(data)).swarm.robot
    assert robot.params["wheelbase"] == 0.3 and robot.params["steering_max"] > 0
