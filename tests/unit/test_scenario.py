"""Scenario loading and every refusal listed in INTERFACE.md section 3."""

from __future__ import annotations

import copy
import dataclasses

import numpy as np
import pytest
from scipy.spatial import cKDTree

from crover_opt.cli import main
from crover_opt.errors import ScenarioError
from crover_opt.geometry import union_signed_distance
from crover_opt.scenario import (
    PlannerConfig,
    bundled_scenarios,
    default_grid_spacing,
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
    "bad crowd price": (edited(planner__straggler_congestion=-0.1),
                        "planner.straggler_congestion", "in [0, 1]"),
    "no components": (edited(planner__max_components=0), "planner.max_components", ">= 1"),
    "fractional components": (edited(planner__max_components=2.5), "planner.max_components",
                              "integer"),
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
    "unknown planner key": (edited(planner__alpah=0.2), "planner.alpah",
                            "unknown key; did you mean 'alpha'?"),
    "unknown top-level table": (edited(planer={"alpha": 0.2}), "planer",
                                "unknown table; did you mean 'planner'?"),
    "misspelt obstacles": (edited(obstacle=[{"vertices": [[1, 1], [2, 1], [2, 2]]}]), "obstacle",
                           "unknown table; did you mean 'obstacles'?"),
    "unknown robot parameter": (edited(swarm__robot={"model": "differential_drive",
                                                     "radius": 0.2, "omega_mx": 2.0}),
                                "swarm.robot.omega_mx", "did you mean 'omega_max'?"),
    "obstacle outside": (edited(obstacles=[{"vertices": [[50, 8], [52, 8], [52, 22]]}]),
                         "obstacles[0].vertices", "outside the workspace"),
    "grid wider than the map": (edited(planner__grid_spacing=50.0), "planner.grid_spacing",
                                "the planning grid has no cell"),
    "grid of too many cells": (edited(planner__grid_spacing=0.01), "planner.grid_spacing",
                               "more than 20000"),
    "no free grid point": (edited(planner__grid_spacing=30.0), "planner.grid_spacing",
                           "no grid point"),
    # A 4 m thick wall across the map with a 0.5 m gap between the rows of a 2 m grid.
    "target cut off": (edited(obstacles=[{"vertices": [[18, 0], [22, 0], [22, 13.75],
                                                       [18, 13.75]]},
                                         {"vertices": [[18, 14.25], [22, 14.25], [22, 30],
                                                       [18, 30]]}]),
                       "planner.grid_spacing", "not connected to the target"),
    "macro step below dt": (edited(planner__macro_step=0.05), "planner.macro_step",
                            "shorter than one controller step"),
    "more robots than space": (edited(swarm__robots=200_000), "swarm.robots",
                               "of free space"),
    # numpy's and scikit-learn's generators take seeds below 2^32
    "seed beyond 2^32": (edited(swarm__seed=2**32), "swarm.seed", "<= 4294967295"),
    "negative turn rate": (edited(swarm__robot={"model": "differential_drive", "radius": 0.2,
                                                "omega_max": -3.0}),
                           "swarm.robot.omega_max", "> 0"),
    "zero acceleration": (edited(swarm__robot={"model": "differential_drive", "radius": 0.2,
                                               "a_max": 0.0}), "swarm.robot.a_max", "> 0"),
    "zero wheelbase": (edited(swarm__robot={"model": "ackermann", "radius": 0.2,
                                            "wheelbase": 0.0}), "swarm.robot.wheelbase", "> 0"),
    "fractional substeps": (edited(swarm__robot={"model": "differential_drive", "radius": 0.2,
                                                 "substeps": 0.5}),
                            "swarm.robot.substeps", "integer"),
    "control period too short": (edited(controller={"dt": 1e-9}), "controller.dt", ">= 0.001"),
    "control horizon too long": (edited(controller={"horizon": 10**6}), "controller.horizon",
                                 "<= 500"),
    "alpha below rounding": (edited(planner__alpha=1e-17), "planner.alpha", "1 - alpha < 1"),
    "name with a path": (edited(name="../../escaped"), "name", "without path separators"),
    "start already in the target": (edited(swarm__target__reach_mahalanobis=1e6),
                                    "swarm.target.reach_mahalanobis",
                                    "already in the target area"),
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


def test_non_utf8_file(write_scenario, tmp_path, capsys):
    path = tmp_path / "latin1.toml"
    path.write_bytes('name = "caf\u00e9"\n'.encode("latin-1"))
    assert main(["run", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"error: {path}: toml: not UTF-8 text") and "\n" not in err


def test_folder_given_as_scenario(tmp_path, capsys):
    assert main(["run", str(tmp_path)]) == 2
    assert "is a folder, not a scenario file" in capsys.readouterr().err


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


def test_seed_flag_beyond_2_32(capsys):
    assert main(["run", "--seed", str(2**32)]) == 2
    assert ": swarm.seed (--seed): must be <= 4294967295" in capsys.readouterr().err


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
    # The scale of the grid comes from the map: 40 x 30 m / 320 cells -> 1.94 m, rounded
    # down to 1 m (the paper's 10 m is for its 200 x 160 m map).
    assert s.planner.grid_spacing == 1.0
    assert s.planner == dataclasses.replace(PlannerConfig(), grid_spacing=1.0)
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


def test_unknown_key_without_a_close_name_lists_the_known_ones(write_scenario):
    with pytest.raises(ScenarioError, match=r"workspace\.zzz: unknown key \(known: bounds\)"):
        load_scenario(write_scenario(edited(workspace__zzz=1)))


@pytest.mark.parametrize("width,height,radius,spacing", [
    (200, 160, 0.12, 10.0),     # the paper's map: its 10 m grid, 320 cells
    (12, 10, 0.12, 0.5),        # sqrt(120 / 320) = 0.61 -> 0.5
    (30, 20, 0.12, 1.0),        # 1.37 -> 1
    (2000, 1600, 0.12, 100.0),
    (4.5, 5, 0.1, 0.4),         # 0.27 -> 0.2, below four radii: 0.4
])
def test_default_grid_spacing_follows_the_map(width, height, radius, spacing):
    from crover_opt.scenario import Workspace

    assert default_grid_spacing(Workspace(0, width, 0, height), radius) == pytest.approx(spacing)


def test_bundled_scenarios_set_their_scale():
    """The bundled maps keep the grid spacing they were tuned and measured with."""
    spacing = {"scenario1": 10.0, "scenario2": 10.0, "narrow_passages": 1.0, "agv_lab": 1.0,
               "uav_lab": 0.5, "ddr_lab": 0.5}
    for name in bundled_scenarios():
        assert load_scenario(name).planner.grid_spacing == spacing[name], name


def test_overlapping_obstacles_become_their_union(write_scenario):
    square = [[14, 8], [20, 8], [20, 14], [14, 14]]
    other = [[18, 12], [24, 12], [24, 18], [18, 18]]          # overlaps square in 2 x 2 m
    far = [[30, 24], [32, 24], [32, 26], [30, 26]]
    s = load_scenario(write_scenario(edited(obstacles=[{"vertices": square},
                                                       {"vertices": other},
                                                       {"vertices": far}])))
    assert len(s.obstacles) == 2
    assert sorted(o.area for o in s.obstacles) == pytest.approx([4.0, 36 + 36 - 4])
    # Signed distance is that of the union: a point in the overlap is sqrt(2) deep (to the
    # union's reflex corners (20, 12) and (18, 14)), where either square alone says 1 m.
    sd = union_signed_distance(np.array([[19.0, 13.0], [21.0, 10.0]]), s.obstacles)
    assert sd[0] == pytest.approx(-np.sqrt(2.0))
    assert sd[1] == pytest.approx(1.0)


def test_obstacle_across_the_edge_is_clipped_with_a_warning(write_scenario):
    s = load_scenario(write_scenario(edited(obstacles=[{"vertices": [[18, 20], [22, 20],
                                                                     [22, 35], [18, 35]]}])))
    (obstacle,) = s.obstacles
    assert obstacle.bounds == (18.0, 22.0, 20.0, 30.0)
    assert any("obstacles[0]: crosses the workspace edge; clipped" in w for w in s.warnings)


def test_union_enclosing_a_hole_fills_it(write_scenario):
    ring = [{"vertices": v} for v in ([[10, 5], [20, 5], [20, 7], [10, 7]],
                                      [[10, 13], [20, 13], [20, 15], [10, 15]],
                                      [[10, 5], [12, 5], [12, 15], [10, 15]],
                                      [[18, 5], [20, 5], [20, 15], [18, 15]])]
    s = load_scenario(write_scenario(edited(obstacles=ring)))
    assert len(s.obstacles) == 1 and s.obstacles[0].area == pytest.approx(100.0)
    assert any("encloses a hole; filled" in w for w in s.warnings)


def test_a_swarm_larger_than_the_map_is_refused_at_once(monkeypatch):
    """An area bound refuses it before any placement starts (the placement is not tried:
    checked by what runs, not by a clock, which a loaded machine moves)."""
    import crover_opt.scenario as scenario_module

    def placement(*args, **kwargs):
        raise AssertionError("the placement ran for a swarm the map cannot hold")

    monkeypatch.setattr(scenario_module, "sample_start_positions", placement)
    with pytest.raises(ScenarioError, match=r"swarm\.robots \(--robots\): 100000 robots .* "
                       "of free space"):
        load_scenario("ddr_lab", robots=100_000)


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
