"""The exact DMPC's NLP compiled to C (crover_opt/micro/codegen.py): the same answers to the
bit as the interpreted functions, one library per NLP kept on disk, and every way it can
fail leaves the interpreted solver and no broken file."""

from __future__ import annotations

import gc
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from crover_opt.micro import codegen, dmpc
from crover_opt.micro.dmpc import DMPCConfig, ExactDMPC
from crover_opt.micro.models import model_for_robot
from crover_opt.scenario import load_robot

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="needs a C compiler")
ROOT = Path(__file__).resolve().parents[2]   # this checkout, for a child process

# A short horizon keeps each compile to a few seconds; the NLP has every row kind
# (dynamics, input and rate bounds, obstacle and ORCA rows with their slacks).
SHORT = DMPCConfig(horizon=3)


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("CROVER_CACHE_DIR", str(tmp_path))
    monkeypatch.setenv("CROVER_CODEGEN", "1")
    return tmp_path / "dmpc"


def libraries(cache):
    return sorted(p.name for p in cache.glob("*.so")) if cache.is_dir() else []


def model(name="ddr"):
    return model_for_robot(load_robot(name), dt=0.1)   # a new model: a new shared problem


def closed_loop(ctl, steps=12):
    """The robot drives at a wall (x <= 0.15) past a neighbour's ORCA row; every answer."""
    m = ctl.model
    x = m.initial_state([0.0, 0.0], heading=0.0)
    wall = (np.array([[1.0, 0.0]]), np.array([0.15]))
    orca = (np.array([[0.0, 1.0]]), np.array([0.05]))
    answers = []
    for k in range(steps):
        ref = np.c_[0.1 * (k + np.arange(1, ctl.cfg.horizon + 1)), 0.05 * np.ones(ctl.cfg.horizon)]
        sol = ctl.solve(x, ref, orca=orca, obstacles=wall)
        ctl.applied(sol.u)
        answers.append((sol.u, sol.states, sol.inputs, sol.slack, sol.success, sol.fallback))
        x = np.asarray(m.step(x, sol.u)).ravel()
    return answers


@pytest.mark.parametrize("hessian", ["exact", "cost"])
def test_the_compiled_solver_gives_the_interpreted_answers_to_the_bit(cache, monkeypatch,
                                                                      hessian):
    cfg = DMPCConfig(horizon=3, hessian=hessian)
    compiled = ExactDMPC(model(), cfg)
    assert isinstance(compiled._fn, dmpc._OptiCall)
    assert isinstance(compiled._problem._fn_exact, dmpc._OptiCall)   # built at set-up
    monkeypatch.setenv("CROVER_CODEGEN", "0")
    interpreted = ExactDMPC(model(), cfg)
    assert not isinstance(interpreted._fn, dmpc._OptiCall)
    got, want = closed_loop(compiled), closed_loop(interpreted)
    # the wall's row holds the plan (the waypoints run on to x = 1.5)
    assert max(a[1][:, 0].max() for a in want) == pytest.approx(0.15, abs=1e-3)
    for a, b in zip(got, want, strict=True):
        for x, y in zip(a, b, strict=True):
            assert np.array_equal(x, y)


def test_one_library_per_nlp_loaded_by_every_robot_and_process(cache, capfd):
    first = ExactDMPC(model(), SHORT)
    built = libraries(cache)
    assert len(built) == 1 and "compiling the differential_drive DMPC" in capfd.readouterr().err
    m = model()
    a, b = ExactDMPC(m, SHORT), ExactDMPC(m, SHORT)
    assert a._fn is b._fn                           # one problem for the model's robots
    assert a._fn is not first._fn                    # (another model object: its own)
    assert libraries(cache) == built and "compiling" not in capfd.readouterr().err
    # another process loads the library without compiling it
    code = textwrap.dedent("""
        from crover_opt.micro.dmpc import DMPCConfig, ExactDMPC, _OptiCall
        from crover_opt.micro.models import model_for_robot
        from crover_opt.scenario import load_robot
        ctl = ExactDMPC(model_for_robot(load_robot("ddr"), dt=0.1), DMPCConfig(horizon=3))
        assert isinstance(ctl._fn, _OptiCall)
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=300, cwd=ROOT, env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert out.returncode == 0, out.stderr
    assert "compiling" not in out.stderr and libraries(cache) == built
    # a different NLP (another horizon) is another library
    ExactDMPC(model(), DMPCConfig(horizon=2))
    assert len(libraries(cache)) == 2


def test_switched_off_it_compiles_nothing(cache, monkeypatch):
    off = ExactDMPC(model(), DMPCConfig(horizon=3, codegen=False))   # by the config
    assert not isinstance(off._fn, dmpc._OptiCall) and libraries(cache) == []
    monkeypatch.setenv("CROVER_CODEGEN", "off")                     # by the environment
    ctl = ExactDMPC(model(), SHORT)
    assert not isinstance(ctl._fn, dmpc._OptiCall) and libraries(cache) == []


def test_the_controller_says_whether_its_dmpc_is_compiled(cache, monkeypatch):
    from crover_opt.micro.controller import ControlConfig, SwarmController

    def controller(solver):
        return SwarmController(model(), 2, [], config=ControlConfig(solver=solver, dmpc=SHORT))

    assert controller("exact").exact_compiled is True
    assert controller("fast").exact_compiled is None
    monkeypatch.setenv("CROVER_CODEGEN", "0")
    assert controller("exact").exact_compiled is False


def test_without_a_compiler_it_warns_and_stays_interpreted(cache, monkeypatch):
    monkeypatch.setenv("CC", "no-such-compiler-crover")
    with pytest.warns(UserWarning, match="no C compiler"):
        ctl = ExactDMPC(model(), SHORT)
    assert not isinstance(ctl._fn, dmpc._OptiCall) and libraries(cache) == []


def test_a_failed_compile_is_counted_and_leaves_no_file(cache, monkeypatch):
    monkeypatch.setenv("CC", "false")                # a "compiler" that always fails
    before = codegen.FAILURES["compile"]
    with pytest.warns(UserWarning, match="failed"):
        ctl = ExactDMPC(model(), SHORT)
    assert not isinstance(ctl._fn, dmpc._OptiCall)
    assert codegen.FAILURES["compile"] == before + 1
    assert [p.name for p in cache.iterdir() if not p.name.endswith(".lock")] == []  # no .build-


def test_a_damaged_library_is_removed_and_built_again(cache, monkeypatch):
    ExactDMPC(model(), SHORT)
    (library,) = cache.glob("*.so")
    damaged = library.with_name("damaged")
    damaged.write_bytes(b"not a shared library")
    damaged.replace(library)                          # a new file (not the loaded one)
    gc.collect()
    before = codegen.FAILURES["compile"]
    with pytest.warns(UserWarning, match="loading"):
        ctl = ExactDMPC(model(), SHORT)
    assert not isinstance(ctl._fn, dmpc._OptiCall) and not library.exists()
    assert codegen.FAILURES["compile"] == before + 1
    again = ExactDMPC(model(), SHORT)                 # compiled afresh
    assert isinstance(again._fn, dmpc._OptiCall) and library.is_file()


def test_a_sweep_compiles_each_exact_dmpc_once_before_its_workers_start(monkeypatch):
    from crover_opt import sweep
    from crover_opt.runspec import RunSpec
    from crover_opt.sim import loop  # noqa: F401  (imported first: the controller module
    # binds ExactDMPC when it is imported, and must not keep the stand-in below)

    built = []
    monkeypatch.setenv("CROVER_CODEGEN", "1")
    monkeypatch.setattr(dmpc, "ExactDMPC", lambda m, cfg: built.append((m.name, cfg.horizon)))
    specs = [RunSpec("ddr_lab"), RunSpec("ddr_lab", seed=1), RunSpec("uav_lab"),
             RunSpec("scenario1", robots=25),                      # the fast DMPC
             RunSpec("scenario1", robots=25, controller="exact"),  # another robot
             RunSpec("no-such-scenario")]                          # left for its run
    n = sweep.compile_exact_dmpcs(specs)
    assert sorted(built) == [("differential_drive", 16), ("differential_drive", 16),
                             ("quadrotor", 16)] and n == 3
    monkeypatch.setenv("CROVER_CODEGEN", "0")
    assert sweep.compile_exact_dmpcs(specs) == 0 and len(built) == 3


@pytest.mark.slow
def test_the_quadrotors_compiled_gauss_newton_solver_gives_the_same_answers(cache,
                                                                           monkeypatch):
    """uav_lab's own NLP (horizon 16, the cost Hessian compiled with the rest and its
    exact-Hessian fall-back): about 2-4 min of compiling."""
    m = model("quadrotor")
    compiled = ExactDMPC(m)
    assert compiled.hessian == "cost" and isinstance(compiled._fn, dmpc._OptiCall)
    monkeypatch.setenv("CROVER_CODEGEN", "0")
    interpreted = ExactDMPC(model("quadrotor"))
    for a, b in zip(closed_loop(compiled, 8), closed_loop(interpreted, 8), strict=True):
        for x, y in zip(a, b, strict=True):
            assert np.array_equal(x, y)
