"""Shared test helpers."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from hypothesis import settings

# Property tests: deterministic, enough examples to matter, no deadline on a shared machine.
settings.register_profile("crover", max_examples=60, deadline=None, derandomize=True,
                          database=None)  # no saved examples: every run is the same run
settings.load_profile("crover")

# The exact DMPC compiles its NLP to C once per machine (crover_opt/micro/codegen.py: 5 s
# for a short differential-drive horizon, about 2 min for the quadrotor's two Hessians);
# the tests use the interpreted functions, which give the same answers to the bit
# (tests/unit/test_codegen.py compiles and compares).  Subprocesses inherit it.
os.environ.setdefault("CROVER_CODEGEN", "0")

_BENCHMARKS = Path(__file__).parent / "benchmarks"


def pool_threads() -> dict:
    """Every loaded BLAS and OpenMP pool's thread count, keyed by (user_api, library file)."""
    import threadpoolctl

    return {(i["user_api"], i["filepath"]): i["num_threads"]
            for i in threadpoolctl.threadpool_info()}


def pytest_ignore_collect(collection_path, config):
    """Plain ``pytest`` skips the benchmarks (slow, and meaningless on a busy machine);
    they run when named (``pytest tests/benchmarks``, ``make bench``)."""
    if collection_path == _BENCHMARKS:
        named = any(Path(arg.split("::")[0]).resolve().is_relative_to(_BENCHMARKS)
                    for arg in config.args)
        return None if named else True
    return None


def dump_toml(data: dict) -> str:
    """A minimal TOML writer for the test scenarios (tables, arrays of tables, scalars)."""

    def value(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, (int, float, np.integer, np.floating)):
            return repr(float(v)) if isinstance(v, (float, np.floating)) else str(int(v))
        if isinstance(v, str):
            return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
        if isinstance(v, (list, tuple, np.ndarray)):
            return "[" + ", ".join(value(x) for x in v) + "]"
        if isinstance(v, dict):
            return "{" + ", ".join(f"{k} = {value(x)}" for k, x in v.items()) + "}"
        raise TypeError(type(v))

    lines: list[str] = []

    def table(prefix: str, d: dict) -> None:
        scalars = {k: v for k, v in d.items()
                   if not isinstance(v, dict) and not (isinstance(v, list) and v
                                                       and all(isinstance(x, dict) for x in v))}
        for k, v in scalars.items():
            lines.append(f"{k} = {value(v)}")
        for k, v in d.items():
            if k in scalars:
                continue
            name = f"{prefix}.{k}" if prefix else k
            if isinstance(v, dict):
                lines.append(f"\n[{name}]")
                table(name, v)
            else:
                for item in v:
                    lines.append(f"\n[[{name}]]")
                    table(name, item)

    table("", data)
    return "\n".join(lines) + "\n"


def base_scenario() -> dict:
    """A small valid scenario as a dict (edit a copy, dump it, load it)."""
    return {
        "name": "tiny",
        "description": "a test map",
        "workspace": {"bounds": [0.0, 40.0, 0.0, 30.0]},
        "obstacles": [{"vertices": [[18, 8], [22, 8], [22, 22], [18, 22]]}],
        "swarm": {
            "robots": 12,
            "robot": "differential_drive",
            "seed": 3,
            "max_time": 120.0,
            "initial": {"weights": [0.5, 0.5], "means": [[5, 10], [5, 20]],
                        "covariances": [[4, 0], [0, 4]]},
            "target": {"weights": [1.0], "means": [[35, 15]],
                       "covariances": [[[4, 0], [0, 4]]]},
        },
        "planner": {"alpha": 0.1, "grid_spacing": 2.0},
    }


@pytest.fixture
def write_scenario(tmp_path):
    """Write a scenario dict (or raw text) to a file and return its path."""
    counter = iter(range(10_000))

    def write(data, name: str | None = None):
        path = tmp_path / (name or f"scenario_{next(counter)}.toml")
        path.write_text(data if isinstance(data, str) else dump_toml(data))
        return path

    return write
