"""Compile the controller's numba kernels before a run is timed.

The fast DMPC's kernels (:mod:`crover_opt.micro.active_set`, the row padding of
:mod:`crover_opt.micro.fast_dmpc`, the closed-form rollout of :mod:`crover_opt.micro.models`)
are compiled on their first call, about 18 s on the 2-core machine, and cached on disk
(``cache=True``) so that later runs only load them.  A run that compiled them inside its
control loop would charge that time to t_c; :func:`warm_up` makes the first call on a tiny
problem of the same argument types during set-up instead.
"""

from __future__ import annotations

import sys
import threading
import time

import numpy as np

__all__ = ["WARM_UP_MESSAGE", "warm_up"]

WARM_UP_MESSAGE = "compiling the controller's kernels (first run only)..."

# The message waits this long: a load from the disk cache is done by then.
MESSAGE_AFTER_S = 1.0

_warm: set[str] = set()


def warm_up(model=None, *, progress: bool = False, stream=None) -> float:
    """Compile (or load from numba's disk cache) every kernel a run of ``model`` calls.

    Parameters
    ----------
    model : :class:`~crover_opt.micro.models.RobotModel` or None
        The run's robot model; its closed-form rollout is warmed when it has one.  None:
        only the QP kernels, which every model uses.
    progress : bool
        When the work outlasts a load from the disk cache (``MESSAGE_AFTER_S``), print
        :data:`WARM_UP_MESSAGE` on ``stream`` and then the time it took.
    stream : text stream, default ``sys.stderr``

    Returns
    -------
    float
        Wall seconds spent; 0.0 when this process has warmed these kernels already.
    """
    wanted = {"qp"}
    closed_form = model is not None and model.capabilities.closed_form_rollout
    if closed_form:
        wanted.add("unicycle")
    if wanted <= _warm:
        return 0.0
    stream = sys.stderr if stream is None else stream
    # Loading the kernels from numba's disk cache takes a fraction of a second; compiling
    # them takes many.  The message appears only when the work outlasts the load.
    said = threading.Event()

    def say() -> None:
        said.set()
        print(WARM_UP_MESSAGE, end="", file=stream, flush=True)

    timer = threading.Timer(MESSAGE_AFTER_S, say) if progress else None
    t0 = time.perf_counter()
    if timer is not None:
        timer.daemon = True
        timer.start()
    try:
        _compile(model if closed_form else None)
    finally:
        if timer is not None:
            timer.cancel()
            timer.join()     # a message already on its way is printed before the time
    _warm.update(wanted)
    elapsed = time.perf_counter() - t0
    if said.is_set():
        print(f" {elapsed:.1f} s", file=stream, flush=True)
    return elapsed


def _compile(closed_form_model) -> None:
    """One call of each kernel on a tiny problem."""
    from .active_set import admm_qps, solve_qps

    # The kernels take contiguous float64 arrays (and int64 indices) whatever the caller
    # passes, so one call of any size compiles the specialisation every run uses.
    h = np.eye(2)[None].repeat(2, axis=0)
    g = np.array([[1.0, -1.0], [0.5, 0.5]])
    gmat = np.array([[[1.0, 1.0]], [[1.0, -1.0]]])
    lo = np.full((2, 3), -1.0)
    hi = np.full((2, 3), 1.0)
    solve_qps(h, g, gmat, lo, hi)
    admm_qps(h, g, gmat, lo, hi, np.zeros((2, 3)))
    from .apf import attractive_gradient
    from .fast_dmpc import FastDMPC

    FastDMPC._padded((np.array([1, 0, 1]), np.ones((3, 2)), np.array([0.5, 0.2, 0.1])), 2, 2,
                     at=np.zeros((2, 2)))
    from .orca import orca_half_planes

    orca_half_planes(np.array([[0.0, 0.0], [1.0, 0.0]]), np.zeros((2, 2)), 0.2, tau=2.0,
                     dt=0.1, pairs=(np.array([0, 1]), np.array([1, 0])))
    from .safety import _largest_extended_speed, _padded

    _padded(np.array([1, 0, 1]), np.ones(3), np.ones(3), 2)
    _largest_extended_speed(np.array([0.1, np.inf]), np.array([0.1, 0.1]), 1.0, 0.05, 0.1)
    from ..geometry import Polygon, signed_distances

    signed_distances(np.zeros((2, 2)), [Polygon.from_vertices([[1, 1], [2, 1], [2, 2]])])
    _compile_rows()
    from ..gmm import GaussianMixture

    # The APF's pair kernels (the KDE's pairs within reach).
    attractive_gradient(np.array([[0.0, 0.0], [0.1, 0.0], [0.0, 0.1]]),
                        GaussianMixture(np.ones(1), np.zeros((1, 2)), np.eye(2)[None]), 0.5)
    if closed_form_model is not None:
        model = closed_form_model
        model.step_many(np.zeros((2, 3)), np.zeros((2, 2)))
        from .models import unicycle_rollout

        unicycle_rollout(np.zeros((2, 3)), np.zeros((2, 4, 2)), float(model.dt),
                         int(model.params.get("substeps", 4)), np.array([0, 0, 1, 1]), 2)


def _compile_rows() -> None:
    """The fast DMPC's half-plane row kernels, with the array layouts its solve passes
    (slices of the rollout's sensitivities, of the predicted states, of the row matrix)."""
    from .fast_dmpc import (
        _PLANAR,
        _plane_bounds,
        _plane_rows,
        _predicted_positions,
        _stacked,
        _tracking_terms,
    )

    r, n, nb, m = 2, 3, 4, 2
    sens = np.zeros((r, n, 3, nb))
    psens = sens[:, :, :2]
    p_bar = np.zeros((r, n + 1, 3))[:, 1:, :2]
    _tracking_terms(sens, _PLANAR, np.zeros((r, n, 2)), 1.0, np.eye(nb))
    _predicted_positions(p_bar, sens, np.zeros((r, nb)))
    c, b = np.ones((r, m, 2)), np.zeros((r, m))
    for rows in (m, 1):     # one row per robot and several sum differently (fast_dmpc)
        cc, bb = c[:, :rows].copy(), b[:, :rows].copy()
        blocks = [_plane_rows(cc, psens[:, :1], 0.1, lambda: None),
                  _plane_rows(cc, psens, 1.0, lambda: None)]
        _stacked(blocks, r, nb)
        _plane_bounds(bb, cc, p_bar)

