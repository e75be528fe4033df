"""A last check of the move a robot is about to make, against its collision rows.

The DMPC imposes ORCA and the obstacle polytopes on the *linearised* first move, and the
batched ADMM answers to a tolerance; the robot moves with the exact model.  For a
differential-drive robot the exact first move is linear in the forward speed: with the
turn rate ``omega`` fixed, ``theta(t) = theta_0 + omega t`` does not depend on ``v``, and the
RK4 step of ``x' = v cos(theta), y' = v sin(theta)`` is ``p_1 = p_0 + v d(theta_0, omega)``
exactly.  So every collision row of the first move becomes a bound on one number,

    ORCA       n . (v d) / dt <= b            ->   (n . d) v <= b
    polytope   n . (p_0 + v d) <= b           ->   (n . d) v <= b - n . p_0,

and the speed closest to the DMPC's that satisfies all of them (and ``|v| <= v_max``) is an
interval clip.  ORCA assumes robots that can take any velocity; a differential-drive robot
can only move along its heading, so ORCA's rows may admit no speed at all.  The guarantee
therefore rests on rows that standing still always keeps (see :func:`filter_first_move`).
"""

from __future__ import annotations

import math
from functools import lru_cache

import numba
import numpy as np

__all__ = ["filter_first_move"]


@lru_cache(maxsize=16)
def _mapped_step(model, r: int):
    """``model.step`` mapped over ``r`` states, built once per model and size (building the
    map costs about as much as calling it on a thousand robots)."""
    return model.step.map(r)


def _moved(model, states, inputs) -> np.ndarray:
    """The exact next states ``(R, n_x)`` of ``states`` under ``inputs``, both ``(R, .)``."""
    if model.capabilities.closed_form_rollout:
        return model.step_many(states, inputs)
    return model.step_many(states, inputs, _mapped_step(model, len(states)))


def _padded(owner, rows_a, rows_c, r: int):
    """(R, m) arrays of per-robot rows ``a v <= c`` (unused entries: ``0 v <= 1``), each
    robot's rows in the order given."""
    owner = np.ascontiguousarray(owner, dtype=np.int64)
    if len(owner) == 0:
        return np.zeros((r, 0)), np.ones((r, 0))
    return _padded_rows(owner, np.ascontiguousarray(rows_a, dtype=float),
                        np.ascontiguousarray(rows_c, dtype=float), int(r))


@numba.njit(cache=True)
def _padded_rows(owner, rows_a, rows_c, r):
    count = np.zeros(r, dtype=np.int64)
    for k in range(len(owner)):
        count[owner[k]] += 1
    a = np.zeros((r, count.max()))
    c = np.ones((r, count.max()))
    count[:] = 0
    for k in range(len(owner)):
        i = owner[k]
        a[i, count[i]] = rows_a[k]
        c[i, count[i]] = rows_c[k]
        count[i] += 1
    return a, c


def _interval(a, c, v_max):
    """Per robot the speeds ``v`` in ``[-v_max, v_max]`` with ``a v <= c`` for every row."""
    tiny = 1e-12
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = c / a
    upper = np.minimum(v_max, np.where(a > tiny, ratio, np.inf).min(axis=1, initial=np.inf))
    lower = np.maximum(-v_max, np.where(a < -tiny, ratio, -np.inf).max(axis=1,
                                                                       initial=-np.inf))
    flat_ok = np.all((np.abs(a) > tiny) | (c >= 0), axis=1)
    return lower, upper, (lower <= upper) & flat_ok


def voronoi_rows(p0, pairs, radius: float, margin: float = 0.0):
    """Buffered-Voronoi rows of ordered pairs ``(i, j)``: ``normal . (p_1 - p_0) <= room``
    for robot ``i``, ``normal = -n_ij`` (``n_ij`` the unit vector from ``j`` to ``i``) and
    ``room = max(0, d_ij - 2 radius - margin) / 2``.  ``margin`` is the pair's share of the
    localisation error (``micro.controller.noise_margins``: the two robots of a pair each
    give up half of it).  Returns ``(owner, normal, room)``."""
    i, j = (np.asarray(v) for v in pairs)
    rel = p0[i] - p0[j]
    dist = np.maximum(np.linalg.norm(rel, axis=1), 1e-12)
    return i, -rel / dist[:, None], np.maximum(dist - 2 * radius - margin, 0.0) / 2


def _hard_rows(p0, obstacles, pairs, radius, margin=0.0):
    """Hard rows on the first move ``m = p_1 - p_0``: ``(owner, normal, room)`` with
    ``normal . m <= room``: the polytopes (relaxed to "no closer" when already violated)
    and the buffered-Voronoi rows (:func:`voronoi_rows`)."""
    owners, normals, rooms = [np.zeros(0, dtype=int)], [np.zeros((0, 2))], [np.zeros(0)]
    if obstacles is not None and len(obstacles[0]):
        owner, normal, offset = (np.asarray(v) for v in obstacles)
        now = np.einsum("ki,ki->k", normal, p0[owner])
        owners.append(owner)
        normals.append(normal)
        rooms.append(np.maximum(offset, now) - now)
    if pairs is not None and len(pairs[0]):
        owner, normal, room = voronoi_rows(p0, pairs, radius, margin)
        owners.append(owner)
        normals.append(normal)
        rooms.append(room)
    return np.concatenate(owners), np.concatenate(normals), np.concatenate(rooms)


def filter_first_move(states, inputs, model, *, radius: float, orca=None, obstacles=None,
                      pairs=None, pair_margin: float = 0.0, previous=None,
                      speed_step: float = np.inf, braking_pairs=None, candidates: int = 41
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Differential drive: the forward speeds nearest the planned ones that keep the rows.

    Two kinds of rows:

    * hard, kept whenever possible: the obstacle polytopes and, for every pair closer than
      ``2 radius + 2 v_max dt``, the buffered-Voronoi row (Zhou et al. 2017) ``n_ij . (p_1 -
      p_0) >= -max(0, d_ij - 2 radius) / 2`` with ``n_ij`` the unit vector from ``j`` to
      ``i``: when both robots keep it, their distance after the move is at least
      ``min(d_ij, 2 radius)``.  A polytope row the robot already violates is relaxed to "no
      closer".  So standing still keeps every hard row, and the hard set is never empty;
    * soft: ORCA, kept when some speed in the hard interval allows it, otherwise the speed
      in the hard interval that violates ORCA least.

    Parameters
    ----------
    states : (R, 3) current states
    inputs : (R, 2) planned ``(v, omega)``
    model : the differential-drive :class:`~crover_opt.micro.models.RobotModel`
    radius : the (inflated) radius the rows keep
    orca : ``(owner, normal, offset)`` velocity half-planes ``n . v <= b``
    obstacles : ``(owner, normal, offset)`` position half-planes ``n . p <= b``
    pairs : ``(i, j)`` ordered neighbour pairs for the buffered-Voronoi rows (both orders)
    pair_margin : the localisation margin of a pair's distance (:func:`voronoi_rows`); the
        obstacle rows come already tightened (their offsets)
    previous, speed_step : the speeds applied last step (R,) and the largest change per
        step (``a_max dt``): the speed stays within it wherever that still leaves a speed
        that keeps the hard rows (safety first: otherwise the hard interval alone).  With
        them, the speed also keeps room to stop within ``a_max`` before an obstacle row:
        the move plus the braking distance after it (:func:`stopping_distance`, on along
        the move's direction) keeps the row, where some speed within ``a_max dt`` of the
        last one allows it (:func:`_stopping_interval`).  Without that room a robot that
        reversed toward a wall with 0.17 mm left had to jump from -0.066 to -0.002 m/s
        (ddr_lab, exact DMPC, 8 macro steps: a_max dt 0.05 m/s).
    braking_pairs : ``(i, j)`` ordered pairs whose buffered-Voronoi rows also get the room
        to stop (with ``previous``): the move plus the braking path keeps robot ``i`` in
        its half of the gap to ``j``, so that if both brake from here neither leaves its
        half.  The rows move with the robots, so this is a contingency kept where the
        a_max window allows it, not a guarantee; the hard rows above stay the guarantee.
        Wider than ``pairs``: a robot at full speed needs ``v_max dt`` plus its stopping
        distance on its side of the gap.

    Returns
    -------
    inputs : (R, 2) with the speeds replaced
    changed : (R,) bool, robots whose speed the filter changed (by more than 1e-9 m/s)
    infeasible : (R,) bool, robots whose hard rows admit no speed (least violation taken;
        only possible when a robot starts inside a margin)
    """
    if model.capabilities.first_move_filter != "exact":
        raise NotImplementedError("the first-move filter is exact for differential drive only")
    x = np.asarray(states, dtype=float)
    u = np.array(inputs, dtype=float)
    r, dt = len(x), model.dt
    p0 = x[:, :2]
    unit = np.c_[np.ones(r), u[:, 1]]
    d = _moved(model, x, unit)[:, :2] - p0                              # (R, 2)
    v_max = model.input_upper[0]

    owner, normal, room = _hard_rows(p0, obstacles, pairs, radius, pair_margin)
    rows_a = np.einsum("ki,ki->k", normal, d[owner])
    a_h, c_h = _padded(owner, rows_a, room, r)
    lo_h, hi_h, ok_h = _interval(a_h, c_h, v_max)
    if previous is not None and np.isfinite(speed_step):
        previous = np.asarray(previous, float)
        n_walls = 0 if obstacles is None else len(obstacles[0])   # _hard_rows' first rows
        unit_length = np.linalg.norm(d, axis=1)
        # The speeds within a_max dt of the last one, in this order where the window
        # allows: with room to stop before the walls and the neighbours, before the walls
        # only (walls stay put: that room can always be kept again), keeping the hard rows
        # only, else (safety first) the hard interval alone.
        lo_n, hi_n = _within_step(lo_h, hi_h, ok_h, previous, speed_step)
        stop_rows = [(owner[:n_walls], rows_a[:n_walls], room[:n_walls])]
        if braking_pairs is not None and len(braking_pairs[0]):
            b_owner, b_normal, b_room = voronoi_rows(p0, braking_pairs, radius, pair_margin)
            stop_rows.append((np.r_[owner[:n_walls], b_owner],
                              np.r_[rows_a[:n_walls], np.einsum("ki,ki->k", b_normal,
                                                                 d[b_owner])],
                              np.r_[room[:n_walls], b_room]))
        for stop_owner, stop_a, stop_room in stop_rows:     # the later one first
            a_w, c_w = _padded(stop_owner, stop_a, stop_room, r)
            lo_m, hi_m = _stopping_interval(a_w, c_w, unit_length, v_max, speed_step, dt)
            lo_g, hi_g, room_ok = _room_window(lo_m, hi_m, lo_h, hi_h, ok_h, previous,
                                               speed_step)
            lo_n, hi_n = np.where(room_ok, lo_g, lo_n), np.where(room_ok, hi_g, hi_n)
        lo_h, hi_h = lo_n, hi_n

    planned = u[:, 0].copy()
    speed = np.clip(planned, lo_h, hi_h)
    if orca is not None and len(orca[0]):
        owner, normal, offset = (np.asarray(v) for v in orca)
        # scaled by dt: metres of the first move
        a_s, c_s = _padded(owner, np.einsum("ki,ki->k", normal, d[owner]), offset * dt, r)
        lo_s, hi_s, ok_s = _interval(a_s, c_s, v_max)
        lo, hi = np.maximum(lo_h, lo_s), np.minimum(hi_h, hi_s)
        both = ok_h & ok_s & (lo <= hi)
        speed[both] = np.clip(planned[both], lo[both], hi[both])
        soft_only = ok_h & ~both
        if np.any(soft_only):   # ORCA conflicts with the hard rows: violate it least
            k = np.nonzero(soft_only)[0]
            t = np.linspace(0.0, 1.0, candidates)[None]
            trial = lo_h[k, None] + t * (hi_h[k] - lo_h[k])[:, None]            # (B, K)
            viol = (a_s[k, None, :] * trial[:, :, None] - c_s[k, None, :]).max(axis=2)
            best = np.argmin(viol + 1e-9 * np.abs(trial - planned[k, None]), axis=1)
            speed[k] = trial[np.arange(len(k)), best]
    if not np.all(ok_h):
        k = np.nonzero(~ok_h)[0]
        trial = np.linspace(-v_max, v_max, 2 * candidates + 1)[None].repeat(len(k), 0)
        viol = (a_h[k, None, :] * trial[:, :, None] - c_h[k, None, :]).max(axis=2)
        best = np.argmin(viol + 1e-9 * np.abs(trial), axis=1)
        speed[k] = trial[np.arange(len(k)), best]
    u[:, 0] = speed
    return u, np.abs(speed - planned) > 1e-9, ~ok_h


def _candidates_setup(states, inputs, obstacles, pairs, radius, pair_margin):
    """States and a copy of the inputs as float arrays, the hard rows at the states, and
    the filter's answer when there are no rows (the inputs unchanged), else None."""
    x = np.asarray(states, dtype=float)
    u = np.array(inputs, dtype=float)
    rows = _hard_rows(x[:, :2], obstacles, pairs, radius, pair_margin)
    none = np.zeros(len(x), dtype=bool)
    return x, u, rows, ((u, none, none.copy()) if len(rows[0]) == 0 else None)


def stopping_distance(speed, speed_step: float, dt: float):
    """Distance covered after a step at ``speed`` while braking by ``speed_step`` per step
    of ``dt`` to rest: ``dt sum_k max(|v| - k speed_step, 0)``, ``k >= 1`` (closed form)."""
    v = np.abs(np.asarray(speed, dtype=float))
    n = np.floor(v / speed_step)                       # braking steps with a positive speed
    return dt * (n * v - speed_step * n * (n + 1) / 2)


def _stopping_interval(a, c, unit_length, v_max: float, speed_step: float, dt: float):
    """Per robot the speeds ``v`` whose move and braking afterwards keep the rows
    ``a v <= c`` (``(R, m)``; ``a`` per unit of speed, a move of ``unit_length`` m per
    unit): ``a (v + sign(v) stopping_distance(v) / unit_length) <= c``, the braking path
    taken on along the move's direction.  The left side is monotone in ``v`` for each row,
    so the set is an interval ``[lo, hi]`` (containing 0 where every ``c >= 0``); its ends
    come from :func:`_largest_extended_speed`.  Returns ``(lo, hi)`` in
    ``[-v_max, v_max]``."""
    tiny = 1e-12
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = c / a
    reach_up = np.where(a > tiny, ratio, np.inf).min(axis=1, initial=np.inf)
    reach_down = -np.where(a < -tiny, ratio, -np.inf).max(axis=1, initial=-np.inf)
    length = np.maximum(np.asarray(unit_length, float), tiny)
    return (-_largest_extended_speed(reach_down, length, v_max, speed_step, dt),
            _largest_extended_speed(reach_up, length, v_max, speed_step, dt))


def _largest_extended_speed(reach, length, v_max: float, speed_step: float, dt: float):
    """The largest ``v`` in ``[0, v_max]`` whose move plus braking path, per unit length,
    ``e(v) = v + stopping_distance(v) / length``, is at most ``reach`` widened by ``1e-12``
    relative (so that a speed exactly at the limit, e.g. the last speed less
    ``speed_step``, fits despite the rounding of the sums); 0 where even that is negative
    or ``reach`` is NaN.

    Closed form: with ``q = dt speed_step / (2 length)``, ``e`` is continuous, increasing
    and linear between multiples of ``speed_step``, ``e(v) = v (1 + 2 q k / speed_step) -
    q k (k + 1)`` on ``[k speed_step, (k + 1) speed_step]``, and its value at the ``k``-th
    break is ``e_k = k speed_step + q k (k - 1)``.  So ``k`` is the largest integer with
    ``e_k <= reach`` (a quadratic's root in its cancellation-free form, corrected for
    rounding) and ``v`` the inverse of that linear piece, stepped down where rounding left
    ``e(v)`` above the reach (steep pieces: a short ``length``)."""
    reach = np.asarray(reach, float)
    length = np.broadcast_to(np.asarray(length, float), reach.shape)
    v = _largest_extended_speeds(np.ascontiguousarray(reach).ravel(),
                                 np.ascontiguousarray(length).ravel(), float(v_max),
                                 float(speed_step), float(dt))
    return v.reshape(reach.shape)


@numba.njit(cache=True)
def _stopping_distance(v, s, dt):
    """:func:`stopping_distance` of one speed."""
    v = abs(v)
    n = math.floor(v / s)
    return dt * (n * v - s * n * (n + 1) / 2)


@numba.njit(cache=True)
def _largest_extended_speeds(reaches, lengths, v_max, s, dt):
    """:func:`_largest_extended_speed`, compiled, element by element."""
    out = np.empty_like(reaches)
    for e in range(len(reaches)):
        reach = reaches[e]
        reach = reach + 1e-12 * (1.0 + abs(reach if np.isfinite(reach) else 0.0))
        length = lengths[e]
        if np.isinf(reach) and reach > 0:
            out[e] = v_max
            continue
        if not (np.isfinite(reach) and reach >= 0):
            out[e] = 0.0
            continue
        r = reach
        q = dt * s / (2.0 * length)
        b = s - q
        root = math.sqrt(b * b + 4.0 * q * r)
        k = 2.0 * r / (b + root) if b > 0 else (root - b) / (2.0 * q)
        if np.isnan(k):
            k = 0.0
        elif np.isinf(k):
            k = 1.7976931348623157e308 if k > 0 else -1.7976931348623157e308
        k = max(math.floor(k), 0.0)
        for _ in range(2):   # the root's rounding: at most one off either way
            if (k + 1.0) * s + q * (k + 1.0) * k <= r:
                k = k + 1.0
            if k > 0 and k * s + q * k * (k - 1.0) > r:
                k = k - 1.0
        slope = 1.0 + 2.0 * q * k / s
        v = min(max((r + q * k * (k + 1.0)) / slope, k * s), (k + 1.0) * s)
        v = min(v, v_max)
        for _ in range(3):   # one ulp of v is slope ulps of e
            excess = v + _stopping_distance(v, s, dt) / length - r
            if not excess > 0:
                break
            v = max(np.nextafter(v - excess / slope, -np.inf), 0.0)
        out[e] = v
    return out


def _room_window(lo_m, hi_m, lo_h, hi_h, ok_h, previous, step):
    """The speeds of the stopping interval ``[lo_m, hi_m]`` inside the hard interval and
    within ``step`` of ``previous``: ``(lo, hi, nonempty)``.

    A robot braking by exactly a_max dt meets the room only at the window's edge, and the
    rounding of its positions and of the last speeds moves that edge by ~1e-12 m/s a step
    (a speed at the limit lets the next limit fall short by as much): such a window,
    within 1e-9 m/s, is kept, at its lower end."""
    lo_m, hi_m = np.maximum(lo_m, lo_h), np.minimum(hi_m, hi_h)
    lo_g, hi_g = np.maximum(lo_m, previous - step), np.minimum(hi_m, previous + step)
    hi_g = np.where(lo_g <= hi_g + 1e-9, np.maximum(hi_g, np.minimum(lo_g, hi_h)), hi_g)
    return lo_g, hi_g, ok_h & (lo_g <= hi_g)


def _within_step(lo, hi, ok, previous, step):
    """The interval ``[lo, hi]`` narrowed to ``[previous - step, previous + step]`` where the
    two meet (and ``ok``), unchanged elsewhere."""
    lo2, hi2 = np.maximum(lo, previous - step), np.minimum(hi, previous + step)
    meet = ok & (lo2 <= hi2)
    return np.where(meet, lo2, lo), np.where(meet, hi2, hi)


def filter_by_speed_scaling(states, inputs, model, *, radius: float, obstacles=None,
                            pairs=None, pair_margin: float = 0.0, previous=None,
                            speed_step: float = np.inf, factors=None):
    """Any model that stands still at zero forward speed (Ackermann): the largest share of
    the planned speed whose exact first move keeps every hard row.

    The same hard rows as :func:`filter_first_move` (polytopes, buffered Voronoi); the move
    is not linear in ``v`` here (``theta' = v tan(delta) / L``), so the exact RK4 step is
    evaluated at ``factors * v`` (other inputs unchanged) for all robots in one mapped call
    and the largest factor whose move keeps the rows is taken.  ``v = 0`` leaves the
    position where it is, so the last factor (0) always keeps them.

    ``previous`` and ``speed_step`` as in :func:`filter_first_move`: the largest factor
    whose speed also changes by at most ``speed_step`` when some factor keeps both.

    Returns ``(inputs, changed, infeasible)`` like :func:`filter_first_move`
    (``infeasible`` only when even standing still breaks a row, i.e. never for rows that
    are relaxed to "no closer").
    """
    factors = np.linspace(1.0, 0.0, 11) if factors is None else np.asarray(factors)
    x, u, (owner, normal, room), untouched = _candidates_setup(states, inputs, obstacles,
                                                               pairs, radius, pair_margin)
    if untouched is not None:
        return untouched
    r, nf = len(x), len(factors)
    trial_u = np.repeat(u, nf, axis=0)
    trial_u[:, 0] *= np.tile(factors, r)
    trial_x = np.repeat(x, nf, axis=0)
    moved = _moved(model, trial_x, trial_u)[:, :2]
    move = (moved - trial_x[:, :2]).reshape(r, nf, 2)
    slack = room[:, None] - np.einsum("ki,kfi->kf", normal, move[owner])     # (rows, nf)
    if previous is not None and np.isfinite(speed_step):
        # Keep room for stopping afterwards within a_max: the distance braked at a_max dt
        # per step from the speed of the move (so that the next step can keep both).
        slack = slack - stopping_distance(trial_u[:, 0].reshape(r, nf), speed_step,
                                          model.dt)[owner]
    ok = np.ones((r, nf), dtype=bool)
    np.logical_and.at(ok, owner, slack >= -1e-12)
    if previous is not None and np.isfinite(speed_step):
        trial_v = trial_u[:, 0].reshape(r, nf)
        gentle = ok & (np.abs(trial_v - np.asarray(previous, float)[:, None])
                       <= speed_step + 1e-12)
        ok = np.where(gentle.any(axis=1)[:, None], gentle, ok)
    first = np.argmax(ok, axis=1)
    feasible = ok.any(axis=1)
    first[~feasible] = nf - 1
    scale = np.asarray(factors)[first]
    changed = scale < 1.0
    u[:, 0] *= scale
    return u, changed, ~feasible


def filter_by_braking(states, inputs, model, *, radius: float, obstacles=None, pairs=None,
                      pair_margin: float = 0.0, steps: int = 10, blends=None,
                      altitude_band: float | None = None):
    """A robot that cannot stop in one step (the quadrotor): the planned input, or the
    least blend of it toward :meth:`~crover_opt.micro.models.RobotModel.braking_input`,
    whose exact first move AND the braking continuation after it (``steps`` steps of the
    braking law in all) keep every hard row of :func:`filter_first_move` (polytopes
    relaxed to "no closer", buffered Voronoi) and the speed bound: each step's horizontal
    move at most ``v_max dt`` and the horizontal velocity state at most ``v_max``.  (A
    blend of two inputs that each keep ``v_max`` need not: thrust and body rates act on
    the velocity through the attitude, so the blend's tilt can overshoot both; measured on
    uav_lab with the exact DMPC, 0.3005 m/s against v_max 0.3.)  With ``altitude_band``
    (the DMPC's, for a model with a tracked altitude) every step of the first move and
    the continuation also keeps the altitude within the band of the flight altitude, or,
    for a robot outside it or climbing too fast to stop inside it, no farther from the
    flight altitude than the robot is now or than the full brake takes it (as the
    polytopes are relaxed to "no closer"), so the full brake always passes this check.
    Before session 20 the braking law's altitude hold was damped at 0.5 and overshot, and
    the filter did not look at the altitude: a blend left the band by 1.6 mm (uav_lab,
    exact DMPC).

    Recursive: when this step's candidate passes, the next step's full brake repeats the
    continuation already checked (one step longer, at rest by then: the law stops the
    quadrotor from v_max within about a second), so a robot that passed can always pass
    again while its rows stay (obstacles).  The same holds for the altitude band for a
    robot inside it: the law's critically damped hold has one extremum and then decays,
    so the step added at the end stays inside.  (Both assume the realised step is the
    model's, as it is in the simulation.)  All candidates of all robots are simulated in
    one mapped call per step.

    Returns ``(inputs, changed, infeasible)`` like :func:`filter_first_move`
    (``infeasible``: no blend passes; the full brake is taken).
    """
    blends = np.linspace(0.0, 1.0, 5) if blends is None else np.asarray(blends)
    x, u, (owner, normal, room), untouched = _candidates_setup(states, inputs, obstacles,
                                                               pairs, radius, pair_margin)
    alt = model.capabilities.altitude_index
    keeps_band = altitude_band is not None and alt is not None
    if untouched is not None and not np.isfinite(model.v_max) and not keeps_band:
        return untouched                # no rows and no bound: nothing to keep
    r, nb = len(x), len(blends)
    brake = model.braking_input(x)
    lam = np.tile(blends, r)[:, None]
    trial_u = (1 - lam) * np.repeat(u, nb, axis=0) + lam * np.repeat(brake, nb, axis=0)
    cur = np.repeat(x, nb, axis=0)
    start = cur[:, :2].copy()
    vi = model.capabilities.velocity_index
    if keeps_band:   # the farthest from the flight altitude each candidate goes
        height_peak = np.abs(cur[:, alt] - model.altitude)
    ok = np.ones((r, nb), dtype=bool)
    for k in range(steps):
        before = cur[:, :2]
        cur = _moved(model, cur, trial_u if k == 0 else model.braking_input(cur))
        move = (cur[:, :2] - start).reshape(r, nb, 2)
        slack = room[:, None] - np.einsum("ki,kfi->kf", normal, move[owner])
        np.logical_and.at(ok, owner, slack >= -1e-12)
        if np.isfinite(model.v_max):
            fast = np.linalg.norm(cur[:, :2] - before, axis=1) > model.v_max * model.dt
            if vi is not None:
                fast |= np.linalg.norm(cur[:, vi:vi + 2], axis=1) > model.v_max
            ok &= ~fast.reshape(r, nb)
        if keeps_band:
            height_peak = np.maximum(height_peak, np.abs(cur[:, alt] - model.altitude))
    if keeps_band:
        peak = height_peak.reshape(r, nb)
        # the band, or what the robot now is / the full brake (the last blend) reaches
        height_room = np.maximum(altitude_band, peak[:, -1])
        ok &= peak <= height_room[:, None] + 1e-12
    first = np.argmax(ok, axis=1)
    feasible = ok.any(axis=1)
    first[~feasible] = nb - 1
    chosen = trial_u.reshape(r, nb, -1)[np.arange(r), first]
    return chosen, first > 0, ~feasible
