"""Planar geometry: simple polygons, convex decomposition, signed distance (eqs. 3-4).

The paper assumes convex obstacles and decomposes non-convex ones (footnote 1).  A
:class:`Polygon` keeps the obstacle as the user drew it (for exact signed distances, metrics
and drawing) and its convex pieces (for the stochastic signed distance of section V-A, whose
Gaussian approximation, Lemma 1, needs a single supporting normal).

All distance functions are vectorised over points: ``points`` is an ``(n, 2)`` array in
metres and the results are ``(n,)`` distances and ``(n, 2)`` unit normals.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numba
import numpy as np
import shapely
from shapely.geometry import LinearRing
from shapely.geometry import Polygon as ShapelyPolygon

from .errors import GeometryError

__all__ = [
    "Polygon",
    "convex_decomposition",
    "signed_distance",
    "signed_distances",
    "union_signed_distance",
    "points_in_polygon",
]

# Relative tolerance for "the same point" and "collinear" in polygon clean-up.
_REL_TOL = 1e-12


def _as_points(points) -> np.ndarray:
    pts = np.asarray(points, dtype=float)
    if pts.ndim == 1:
        pts = pts.reshape(1, -1)
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise ValueError(f"points must have shape (n, 2), got {np.shape(points)}")
    return pts


def _signed_area(vertices: np.ndarray) -> float:
    x, y = vertices[:, 0], vertices[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def _clean_vertices(vertices) -> np.ndarray:
    """Validate a vertex list and return it counter-clockwise without the closing repeat."""
    try:
        verts = np.asarray(vertices, dtype=float)
    except (TypeError, ValueError) as exc:
        raise GeometryError(f"vertices must be numbers, got {vertices!r}") from exc
    if verts.ndim != 2 or verts.shape[1] != 2:
        raise GeometryError(f"vertices must be a list of [x, y] pairs, got shape {verts.shape}")
    if not np.all(np.isfinite(verts)):
        raise GeometryError("vertices must be finite numbers")
    if len(verts) >= 2 and np.allclose(verts[0], verts[-1]):
        verts = verts[:-1]
    if len(verts) < 3:
        raise GeometryError(f"a polygon needs at least 3 vertices, got {len(verts)}")
    scale = max(1.0, float(np.abs(verts).max()))
    step = np.linalg.norm(verts - np.roll(verts, -1, axis=0), axis=1)
    if np.any(step <= _REL_TOL * scale):
        raise GeometryError("the polygon has repeated consecutive vertices")
    if not LinearRing(verts).is_simple:
        raise GeometryError("the polygon is self-intersecting (its edges cross)")
    area = _signed_area(verts)
    if abs(area) <= 1e-9 * scale**2:
        raise GeometryError("the polygon has zero area")
    if area < 0:
        verts = verts[::-1].copy()
    return verts


def _is_convex_ccw(verts: np.ndarray) -> bool:
    edges = np.roll(verts, -1, axis=0) - verts
    nxt = np.roll(edges, -1, axis=0)
    cross = edges[:, 0] * nxt[:, 1] - edges[:, 1] * nxt[:, 0]
    scale = max(1.0, float(np.abs(verts).max())) ** 2
    return bool(np.all(cross >= -1e-12 * scale))


def _drop_collinear(verts: np.ndarray) -> np.ndarray:
    """Remove vertices lying on the segment between their neighbours."""
    keep = []
    n = len(verts)
    scale = max(1.0, float(np.abs(verts).max())) ** 2
    for i in range(n):
        a, b, c = verts[i - 1], verts[i], verts[(i + 1) % n]
        cross = (b[0] - a[0]) * (c[1] - b[1]) - (b[1] - a[1]) * (c[0] - b[0])
        if abs(cross) > 1e-12 * scale:
            keep.append(i)
    return verts[keep]


@dataclass(frozen=True, eq=False)
class Polygon:
    """A simple polygon (convex or not), vertices counter-clockwise, metres.

    Build it with :meth:`from_vertices`, which validates the input (at least three
    vertices, no self-intersection, non-zero area) and accepts either orientation.
    """

    vertices: np.ndarray

    @classmethod
    def from_vertices(cls, vertices) -> Polygon:
        verts = _clean_vertices(vertices)
        verts.setflags(write=False)
        return cls(verts)

    @property
    def n_vertices(self) -> int:
        return len(self.vertices)

    @cached_property
    def area(self) -> float:
        return _signed_area(self.vertices)

    @cached_property
    def is_convex(self) -> bool:
        return _is_convex_ccw(self.vertices)

    @cached_property
    def convex_pieces(self) -> tuple[Polygon, ...]:
        """Convex polygons whose union is this polygon (itself when already convex)."""
        if self.is_convex:
            return (self,)
        return tuple(convex_decomposition(self.vertices))

    @cached_property
    def bounds(self) -> tuple[float, float, float, float]:
        """``(xmin, xmax, ymin, ymax)``."""
        v = self.vertices
        return (float(v[:, 0].min()), float(v[:, 0].max()),
                float(v[:, 1].min()), float(v[:, 1].max()))

    def to_shapely(self) -> ShapelyPolygon:
        return ShapelyPolygon(self.vertices)

    def contains(self, points) -> np.ndarray:
        """Whether each point lies in the closed polygon."""
        return signed_distance(points, self)[0] <= 0.0

    def signed_distance(self, points) -> tuple[np.ndarray, np.ndarray]:
        """See :func:`signed_distance`."""
        return signed_distance(points, self)


def points_in_polygon(points, vertices) -> np.ndarray:
    """Crossing-number test (strict interior up to boundary ties), vectorised over points."""
    pts = _as_points(points)
    v = np.asarray(vertices, dtype=float)
    a = v[None, :, :]
    b = np.roll(v, -1, axis=0)[None, :, :]
    px = pts[:, None, 0]
    py = pts[:, None, 1]
    straddle = (a[..., 1] > py) != (b[..., 1] > py)
    with np.errstate(divide="ignore", invalid="ignore"):
        x_cross = a[..., 0] + (py - a[..., 1]) * (b[..., 0] - a[..., 0]) / (b[..., 1] - a[..., 1])
    crossings = np.count_nonzero(straddle & (px < x_cross), axis=1)
    return (crossings % 2) == 1


def signed_distance(points, polygon: Polygon) -> tuple[np.ndarray, np.ndarray]:
    """Exact signed distance of points to a polygon and its normal, eqs. (3)-(4).

    Parameters
    ----------
    points : (n, 2) array, metres
    polygon : Polygon, convex or not

    Returns
    -------
    sd : (n,) array, metres
        ``-d(p, boundary)`` inside the polygon, ``+d(p, boundary)`` outside (eq. 3).
    normal : (n, 2) array
        ``sgn(sd) (p - o*) / ||p - o*||`` with ``o*`` the closest boundary point (eq. 4): the
        outward direction in which ``sd`` grows.  On the boundary (``sd = 0``) it is the
        outward normal of the closest edge.
    """
    sd, normal = signed_distances(points, (polygon,))
    return sd[0], normal[0]


def signed_distances(points, polygons) -> tuple[np.ndarray, np.ndarray]:
    """Signed distance of every point to every polygon.

    Returns ``sd`` of shape ``(n_polygons, n)`` and ``normal`` of shape ``(n_polygons, n, 2)``.
    """
    pts = np.ascontiguousarray(_as_points(points))
    polys = list(polygons)
    if not polys:
        return np.empty((0, len(pts))), np.empty((0, len(pts), 2))
    vertices = np.concatenate([poly.vertices for poly in polys]).astype(float, copy=False)
    starts = np.cumsum([0] + [len(poly.vertices) for poly in polys]).astype(np.int64)
    # "on the boundary": within 1e-12 of the polygon's coordinates' magnitude
    scales = np.array([max(1.0, float(np.abs(poly.vertices).max())) for poly in polys])
    return _signed_distances(pts, np.ascontiguousarray(vertices), starts, scales)


@numba.njit(cache=True, parallel=True)
def _signed_distances(pts, vertices, starts, scales):
    """Eqs. (3)-(4) for every point (over the cores) and polygon: per edge the closest
    point ``o = a + t e`` (``t`` clipped to [0, 1]), the first nearest edge kept, and the
    crossing-number test for the sign (strict interior up to boundary ties, as
    :func:`points_in_polygon`).  Within ``1e-12 scale`` of the boundary the normal is the
    closest edge's outward normal (right of a counter-clockwise edge) and ``sd = 0``."""
    n_poly, n = len(starts) - 1, len(pts)
    sd = np.empty((n_poly, n))
    normal = np.empty((n_poly, n, 2))
    for i in numba.prange(n):
        px, py = pts[i, 0], pts[i, 1]
        for k in range(n_poly):
            first, last = starts[k], starts[k + 1]
            best, bx, by, best_edge = np.inf, 0.0, 0.0, first
            inside = False
            for a in range(first, last):
                b = a + 1 if a + 1 < last else first
                ax, ay = vertices[a, 0], vertices[a, 1]
                ex, ey = vertices[b, 0] - ax, vertices[b, 1] - ay
                rx, ry = px - ax, py - ay
                t = min(max((rx * ex + ry * ey) / (ex * ex + ey * ey), 0.0), 1.0)
                dx, dy = rx - t * ex, ry - t * ey
                d2 = dx * dx + dy * dy
                if d2 < best:
                    best, bx, by, best_edge = d2, dx, dy, a
                if (ay > py) != (vertices[b, 1] > py):
                    if px < ax + (py - ay) * ex / ey:
                        inside = not inside
            d = math.sqrt(best)
            if d <= 1e-12 * scales[k]:
                a = best_edge
                b = a + 1 if a + 1 < last else first
                ex, ey = vertices[b, 0] - vertices[a, 0], vertices[b, 1] - vertices[a, 1]
                length = math.sqrt(ex * ex + ey * ey)
                sd[k, i] = 0.0
                normal[k, i, 0], normal[k, i, 1] = ey / length, -ex / length
            else:
                sign = -1.0 if inside else 1.0
                sd[k, i] = sign * d
                normal[k, i, 0], normal[k, i, 1] = sign * bx / d, sign * by / d
    return sd, normal


def union_signed_distance(points, polygons) -> np.ndarray:
    """Signed distance to the union of pairwise disjoint polygons, ``(n,)``.

    Outside every polygon it is the distance to the nearest one; inside one it is minus the
    depth.  With no polygons it is ``+inf``.
    """
    pts = _as_points(points)
    polys = list(polygons)
    if not polys:
        return np.full(len(pts), np.inf)
    return signed_distances(pts, polys)[0].min(axis=0)


def convex_decomposition(vertices) -> list[Polygon]:
    """Split a simple polygon into convex pieces (the paper's footnote 1).

    A constrained Delaunay triangulation (shapely/GEOS) is merged greedily, Hertel-Mehlhorn
    style: two pieces that share an edge are joined whenever their union is still convex.
    The result has at most four times the optimal number of pieces and covers the polygon
    exactly (tested by area and by point membership).
    """
    verts = _clean_vertices(vertices)
    if _is_convex_ccw(verts):
        return [Polygon.from_vertices(verts)]
    shape = ShapelyPolygon(verts)
    triangles = shapely.constrained_delaunay_triangles(shape)
    pieces = [g for g in getattr(triangles, "geoms", [triangles]) if g.area > 0]

    def convex(p: ShapelyPolygon) -> bool:
        return abs(p.convex_hull.area - p.area) <= 1e-9 * max(p.area, 1e-300)

    merged = True
    while merged:
        merged = False
        for i in range(len(pieces)):
            for j in range(i + 1, len(pieces)):
                shared = pieces[i].intersection(pieces[j])
                if shared.length <= 0:
                    continue
                union = pieces[i].union(pieces[j])
                if union.geom_type == "Polygon" and not union.interiors and convex(union):
                    pieces[i] = union
                    del pieces[j]
                    merged = True
                    break
            if merged:
                break
    result = []
    for p in pieces:
        ring = np.asarray(p.exterior.coords)[:-1]
        result.append(Polygon.from_vertices(_drop_collinear(ring)))
    return result
