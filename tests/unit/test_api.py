"""The package's top-level entry points, as a notebook uses them."""

from __future__ import annotations

import json
import subprocess
import sys
import tomllib

import numpy as np
import pytest

import crover_opt
from crover_opt.errors import ScenarioError
from crover_opt.scenario import MODELS_DIR


def test_importing_the_package_is_light():
    code = ("import sys, crover_opt; heavy = [m for m in ('numpy', 'matplotlib', 'pydrake', "
            "'casadi', 'numba') if m in sys.modules]; print(heavy)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == "[]"


def test_load_scenario_from_a_dict_is_the_file():
    data = tomllib.loads((MODELS_DIR / "scenarios" / "uav_lab.toml").read_text())
    from_dict = crover_opt.load_scenario(data, robots=6)
    from_name = crover_opt.load_scenario("uav_lab", robots=6)
    assert from_dict.path is None and from_dict.name == from_name.name
    np.testing.assert_array_equal(from_dict.start_positions, from_name.start_positions)
    assert from_dict.planner == from_name.planner
    data["planer"] = {}
    with pytest.raises(ScenarioError, match=r"^<dict>: planer: unknown table; did you mean"):
        crover_opt.load_scenario(data)


def test_lazy_names():
    assert "uav_lab" in crover_opt.bundled_scenarios()
    assert "crover" in crover_opt.METHODS and "fast" in crover_opt.CONTROLLERS
    assert isinstance(crover_opt.load_scenario("uav_lab", robots=3), crover_opt.Scenario)
    with pytest.raises(AttributeError):
        crover_opt.no_such_name  # noqa: B018


def test_run_and_write(tmp_path):
    result = crover_opt.run(crover_opt.load_scenario("uav_lab", robots=4), max_macro_steps=1)
    assert isinstance(result, crover_opt.RunResult)
    assert result.metrics["stopped"] == "max_macro_steps" and result.metrics["n_robots"] == 4
    assert result.positions.shape[1:] == (4, 2)
    files = crover_opt.write_run(result, tmp_path / "run", picture=False)
    metrics = json.loads(files["metrics.json"].read_text())
    assert metrics["macro_steps"] == 1 and metrics["controller"] == "exact"  # auto: the lab's own


@pytest.mark.parametrize("kwargs,match", [
    ({"method": "magic"}, "method must be one of"),
    ({"controller": "best"}, "controller must be one of"),
    ({"stuck_fraction": 1.5}, "stuck_fraction must be in"),
])
def test_run_refuses_bad_settings(kwargs, match):
    with pytest.raises(ValueError, match=match):
        crover_opt.run("uav_lab", **kwargs)
