"""Polygons, convex decomposition and signed distance against shapely and hand cases."""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from shapely.geometry import Point
from shapely.geometry import Polygon as ShapelyPolygon

from crover_opt.errors import GeometryError
from crover_opt.geometry import (
    Polygon,
    convex_decomposition,
    signed_distance,
    signed_distances,
    union_signed_distance,
)

SQUARE = Polygon.from_vertices([[0, 0], [2, 0], [2, 2], [0, 2]])
L_SHAPE = [[55, 20], [85, 20], [85, 30], [65, 30], [65, 75], [55, 75]]
U_SHAPE = [[80, 95], [120, 95], [120, 105], [90, 105], [90, 130], [120, 130], [120, 140],
           [80, 140]]


def random_convex(rng, n=12, scale=5.0):
    pts = rng.normal(size=(n, 2)) * scale
    hull = shapely.MultiPoint(pts).convex_hull
    return np.asarray(hull.exterior.coords)[:-1]


def random_star(rng, n=14):
    """A star-shaped (generally non-convex) simple polygon."""
    angles = np.sort(rng.uniform(0, 2 * np.pi, n))
    radii = rng.uniform(1.0, 4.0, n)
    return np.c_[radii * np.cos(angles), radii * np.sin(angles)]


# ---------------------------------------------------------------------------- validation

@pytest.mark.parametrize("vertices,match", [
    ([[0, 0], [1, 1]], "at least 3"),
    ([[0, 0], [1, 1], [1, 0], [0, 1]], "self-intersecting"),
    ([[0, 0], [1, 0], [2, 0]], "zero area|self-intersecting"),
    ([[0, 0], [1, 0], [1, 0], [0, 1]], "repeated"),
    ([[0, 0], [1, np.nan], [0, 1]], "finite"),
    ([[0, 0, 0], [1, 0, 0], [0, 1, 0]], "pairs"),
])
def test_invalid_polygons_are_refused(vertices, match):
    with pytest.raises(GeometryError, match=match):
        Polygon.from_vertices(vertices)


def test_orientation_and_closing_vertex():
    cw = Polygon.from_vertices([[0, 0], [0, 2], [2, 2], [2, 0], [0, 0]])
    assert cw.n_vertices == 4
    assert cw.area == pytest.approx(4.0)  # made counter-clockwise


# --------------------------------------------------------------------------- hand cases

@pytest.mark.parametrize("point,sd,normal", [
    ([1, 1], -1.0, None),          # centre: equidistant from all four edges
    ([1, 0.5], -0.5, [0, -1]),     # inside, nearest the bottom edge
    ([1, -3], 3.0, [0, -1]),       # below an edge
    ([3, 3], np.sqrt(2), [np.sqrt(0.5), np.sqrt(0.5)]),  # beyond a vertex
    ([2, 1], 0.0, [1, 0]),         # on an edge
    ([2, 2], 0.0, None),           # on a vertex
    ([0.1, 1.9], -0.1, None),      # inside, near a corner
])
def test_square_hand_cases(point, sd, normal):
    got_sd, got_n = signed_distance([point], SQUARE)
    assert got_sd[0] == pytest.approx(sd, abs=1e-14)
    assert np.linalg.norm(got_n[0]) == pytest.approx(1.0)
    if normal is not None:
        np.testing.assert_allclose(got_n[0], normal, atol=1e-14)


# ------------------------------------------------------------------------ against shapely

@pytest.mark.parametrize("seed", range(5))
@pytest.mark.parametrize("kind", ["convex", "star", "L", "U"])
def test_signed_distance_against_shapely(seed, kind):
    rng = np.random.default_rng(seed)
    verts = {"convex": lambda: random_convex(rng), "star": lambda: random_star(rng),
             "L": lambda: np.array(L_SHAPE, float), "U": lambda: np.array(U_SHAPE, float)}[kind]()
    poly = Polygon.from_vertices(verts)
    shp = ShapelyPolygon(verts)
    lo, hi = verts.min(axis=0), verts.max(axis=0)
    span = hi - lo
    pts = rng.uniform(lo - 0.3 * span, hi + 0.3 * span, size=(400, 2))
    sd, normal = signed_distance(pts, poly)
    dist = np.array([shp.exterior.distance(Point(p)) for p in pts])
    inside = np.array([shp.contains(Point(p)) for p in pts])
    scale = float(np.abs(verts).max())
    np.testing.assert_allclose(np.abs(sd), dist, atol=1e-12 * scale)
    np.testing.assert_array_equal(sd < 0, inside)
    # Eq. (4): the closest boundary point o* = p - sd * n lies on the boundary.
    closest = pts - sd[:, None] * normal
    on_boundary = np.array([shp.exterior.distance(Point(p)) for p in closest])
    assert on_boundary.max() < 1e-9 * scale
    np.testing.assert_allclose(np.linalg.norm(normal, axis=1), 1.0, rtol=1e-12)


@pytest.mark.parametrize("seed", range(3))
def test_normal_is_the_gradient_outside(seed):
    """Outside a convex polygon sd is C^1 and its gradient is the normal of eq. (4)."""
    rng = np.random.default_rng(seed)
    poly = Polygon.from_vertices(random_convex(rng))
    pts = rng.uniform(-15, 15, size=(300, 2))
    sd, normal = signed_distance(pts, poly)
    pts, normal = pts[sd > 0.1], normal[sd > 0.1]
    h = 1e-6
    grad = np.stack([
        (signed_distance(pts + [h, 0], poly)[0] - signed_distance(pts - [h, 0], poly)[0]) / (2 * h),
        (signed_distance(pts + [0, h], poly)[0] - signed_distance(pts - [0, h], poly)[0]) / (2 * h),
    ], axis=1)
    np.testing.assert_allclose(grad, normal, atol=1e-6)


def test_vectorised_forms_agree():
    rng = np.random.default_rng(0)
    polys = [Polygon.from_vertices(random_convex(rng) + off) for off in ([0, 0], [20, 0])]
    pts = rng.uniform(-10, 30, size=(50, 2))
    sd, normal = signed_distances(pts, polys)
    assert sd.shape == (2, 50) and normal.shape == (2, 50, 2)
    for i, poly in enumerate(polys):
        np.testing.assert_array_equal(sd[i], signed_distance(pts, poly)[0])
    np.testing.assert_array_equal(union_signed_distance(pts, polys), sd.min(axis=0))
    assert np.all(union_signed_distance(pts, []) == np.inf)


# ------------------------------------------------------------------ convex decomposition

@pytest.mark.parametrize("verts", [L_SHAPE, U_SHAPE] + [random_star(np.random.default_rng(s))
                                                        for s in range(6)])
def test_convex_decomposition_covers_the_polygon(verts):
    verts = np.asarray(verts, dtype=float)
    pieces = convex_decomposition(verts)
    shp = ShapelyPolygon(verts)
    assert all(p.is_convex for p in pieces)
    assert sum(p.area for p in pieces) == pytest.approx(shp.area, rel=1e-10)
    union = shapely.union_all([p.to_shapely() for p in pieces])
    assert union.symmetric_difference(shp).area < 1e-9 * shp.area
    # A reflex vertex needs at least one cut: a non-convex polygon has >= 2 pieces.
    assert len(pieces) >= (1 if Polygon.from_vertices(verts).is_convex else 2)


def test_l_and_u_decompose_into_few_pieces():
    assert len(Polygon.from_vertices(L_SHAPE).convex_pieces) == 2
    assert len(Polygon.from_vertices(U_SHAPE).convex_pieces) <= 4


def test_convex_polygon_is_its_own_piece():
    assert SQUARE.convex_pieces == (SQUARE,)
