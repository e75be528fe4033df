"""The controller's kernels are compiled during set-up, in the specialisation a run uses."""

from __future__ import annotations

import io
import time

import numpy as np

from crover_opt import geometry
from crover_opt.gmm import GaussianMixture
from crover_opt.micro import active_set, apf, fast_dmpc, orca, safety, warmup
from crover_opt.micro import models as model_module
from crover_opt.micro.fast_dmpc import FastDMPC
from crover_opt.micro.models import differential_drive


def test_warm_up_compiles_what_a_control_step_calls(monkeypatch):
    monkeypatch.setattr(warmup, "_warm", set())
    model = differential_drive(radius=0.12, v_max=1.5, omega_max=3.0)
    assert warmup.warm_up(model) >= 0.0
    kernels = (active_set._solve_batch, active_set._admm_batch, model_module._unicycle_rollout,
               model_module._unicycle_step, fast_dmpc._tracking_terms,
               fast_dmpc._predicted_positions, orca._orca_lines, geometry._signed_distances,
               safety._padded_rows, safety._largest_extended_speeds,
               fast_dmpc._plane_rows_into, fast_dmpc._plane_bounds_into,
               apf._pair_offsets, apf._add_pair_gradient)
    before = [len(k.signatures) for k in kernels]
    assert all(n >= 1 for n in before)
    # A control step of the fast DMPC (whose rows may take the ADMM fall-back) compiles
    # nothing more: the warm-up's argument types are the run's.
    states = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.5]])
    refs = np.tile(np.array([[0.5, 0.5]]), (2, 16, 1))
    FastDMPC(model, 2).solve(states, refs)
    model.step_many(states, np.ones((2, 2)))      # the simulator's motion and the filter's
    # ... with ORCA rows and obstacle rows, one per robot and several
    for owner in (np.array([0, 1]), np.array([0, 0, 1, 1])):
        k = len(owner)
        rows = (owner, np.tile([[1.0, 0.0]], (k, 1)), np.full(k, 2.0))
        FastDMPC(model, 2).solve(states, refs, orca=rows, obstacles=rows)
    orca.orca_half_planes(states[:, :2], np.ones((2, 2)), 0.2, tau=2.0, dt=0.1,
                          pairs=(np.array([0, 1]), np.array([1, 0])))
    safety.filter_first_move(states, np.ones((2, 2)), model, radius=0.12,
                             orca=(np.array([0]), np.array([[1.0, 0.0]]), np.array([0.5])),
                             obstacles=(np.array([1]), np.array([[0.0, 1.0]]),
                                        np.array([2.0])),
                             pairs=(np.array([0, 1]), np.array([1, 0])),
                             previous=np.zeros(2), speed_step=0.05,
                             braking_pairs=(np.array([0, 1]), np.array([1, 0])))
    geometry.signed_distances(states[:, :2], [geometry.Polygon.from_vertices(
        [[3, 3], [4, 3], [4, 4], [3, 4]])])
    apf.attractive_gradient(np.random.default_rng(0).uniform(0, 1, (20, 2)),
                            GaussianMixture(np.ones(1), np.zeros((1, 2)), np.eye(2)[None]), 0.3)
    # the fall-back as fast_dmpc calls it (bounds as full arrays)
    active_set.admm_qps(np.eye(3)[None], np.ones((1, 3)), np.ones((1, 1, 3)),
                        np.full((1, 4), -1.0), np.full((1, 4), 1.0), np.zeros((1, 4)))
    assert [len(k.signatures) for k in kernels] == before


def test_message_when_the_work_is_long_and_only_once(monkeypatch):
    """Work that outlasts MESSAGE_AFTER_S: the message, then the time.  The work here lasts
    until the timer has spoken (bounded), so the outcome does not hang on which thread the
    scheduler runs first (with kernels already compiled the real work takes ~1 ms, and the
    timer could lose that race on a loaded machine)."""
    monkeypatch.setattr(warmup, "_warm", set())
    monkeypatch.setattr(warmup, "MESSAGE_AFTER_S", 0.0)   # any work counts as long here
    stream = io.StringIO()

    def long_work(model) -> None:
        deadline = time.monotonic() + 30.0
        while warmup.WARM_UP_MESSAGE not in stream.getvalue() and time.monotonic() < deadline:
            time.sleep(0.001)

    monkeypatch.setattr(warmup, "_compile", long_work)
    warmup.warm_up(None, progress=True, stream=stream)
    assert stream.getvalue().startswith(warmup.WARM_UP_MESSAGE)
    assert stream.getvalue().rstrip().endswith(" s")
    again = io.StringIO()
    assert warmup.warm_up(None, progress=True, stream=again) == 0.0
    assert again.getvalue() == ""


def test_no_message_without_progress(monkeypatch):
    monkeypatch.setattr(warmup, "_warm", set())
    monkeypatch.setattr(warmup, "MESSAGE_AFTER_S", 0.0)
    stream = io.StringIO()
    warmup.warm_up(None, progress=False, stream=stream)
    assert stream.getvalue() == ""
