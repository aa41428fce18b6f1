"""Geodesic distances through the free space the narrowest formation can fly (cost-to-go).

The cost-to-go ``tail`` of :mod:`planner.problem` needs the distance from a
candidate's end point to the remaining belief mass.  A straight-line distance
ignores the obstacles and the formation's width: in front of scenario II's
corridor it does not tell an end point on the corridor's centre line from one
300 m off it, and the receding-horizon planner arrives at the mouth unable to
enter.  This module measures the distance *around* the obstacles instead.

Free space
    A raster of nodes (``resolution_m``, default 100 m) whose centres lie
    farther than ``clearance_m`` from every grown obstacle (Eq. 18, already
    grown by ``Rs``) and from the area's border.  With ``clearance_m = d_LF
    sin(psi_min)`` (the followers' lateral offset in the narrowest formation)
    this is where the leader can be while the followers fit on both sides.
    Nodes are joined to their 16 neighbours (king moves and knight moves
    ``(2, 1)``); an edge exists when both ends and the nodes it passes are free.

Per segment
    The belief cells are grouped by a deterministic weighted k-means into at
    most ``k`` representative points (snapped to the nearest free node); one
    multi-source :func:`scipy.sparse.csgraph.dijkstra` gives the lattice
    distance ``D_j`` from each.  The *detour* of node ``p`` for source ``j``
    is ``D_j(p) - L_j(p)``, where ``L_j`` is the lattice distance with no
    obstacle at all (closed form, so the lattice's own anisotropy cancels and
    the detour is exactly 0 wherever the straight route is free).  The mass
    weighted detour field is looked up bilinearly at candidate end points and
    added to the Euclidean mean distance of the tail.

The lattice shortest paths (followed via the Dijkstra predecessors and
shortened by line-of-sight "string pulling" on the free raster) also give the
heuristic ants a waypoint *along* the way around an obstacle and the arrival
heading there (:meth:`GeodesicField.waypoint`).

Examples
--------
>>> import numpy as np
>>> from planner.obstacles import ObstacleField
>>> wall = [[(4000, 0), (6000, 0), (6000, 8000), (4000, 8000)]]
>>> field = ObstacleField.build(wall, grow_m=250, width_m=10000, height_m=10000)
>>> fs = FreeSpace.build(field, clearance_m=250.0, resolution_m=100.0)
>>> g = GeodesicField.build(fs, np.array([[8000.0, 2000.0]]), np.array([1.0]))
>>> bool(g.detour_m(np.array([[2000.0, 2000.0]]))[0] > 8000)    # round the wall's north end
True
>>> float(g.detour_m(np.array([[7000.0, 2000.0]]))[0])           # straight route is free
0.0
"""

from __future__ import annotations

import math
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Any

import numba
import numpy as np
import scipy.sparse as sp
import shapely
from numpy.typing import NDArray
from scipy.ndimage import distance_transform_edt
from scipy.sparse.csgraph import dijkstra
from shapely.geometry.base import BaseGeometry

from planner.obstacles import ObstacleField

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]

# half of the 16-neighbourhood (the other half is the reverse direction): (d_row, d_col)
_MOVES = ((0, 1), (1, 0), (1, 1), (1, -1), (1, 2), (2, 1), (1, -2), (2, -1))
SQRT2 = math.sqrt(2.0)
SQRT5 = math.sqrt(5.0)


def lattice_free_distance(a: FloatArray | IntArray, b: FloatArray | IntArray) -> FloatArray:
    """Shortest 16-neighbour lattice path length (in node steps) for offsets ``(a, b)``, no obstacles.

    The path combines the two lattice moves bounding the direction: ``(1, 0)``
    and ``(2, 1)`` below slope 1/2, ``(2, 1)`` and ``(1, 1)`` above.

    Examples
    --------
    >>> lattice_free_distance(np.array([3, 2, 4]), np.array([0, 1, 4])).round(4).tolist()
    [3.0, 2.2361, 5.6569]
    """
    u = np.abs(np.asarray(a, dtype=np.float64))
    v = np.abs(np.asarray(b, dtype=np.float64))
    hi, lo = np.maximum(u, v), np.minimum(u, v)
    shallow = 2.0 * lo <= hi
    return np.asarray(
        np.where(shallow, lo * SQRT5 + (hi - 2.0 * lo), (hi - lo) * SQRT5 + (2.0 * lo - hi) * SQRT2),
        dtype=np.float64,
    )


@numba.njit(cache=True)  # type: ignore[untyped-decorator,unused-ignore]
def _bilinear_kernel(grid: Any, resolution_m: float, xy: Any) -> Any:
    ny, nx = grid.shape
    out = np.empty(xy.shape[0])
    for i in range(xy.shape[0]):
        fx = min(max(xy[i, 0] / resolution_m - 0.5, 0.0), nx - 1.0)
        fy = min(max(xy[i, 1] / resolution_m - 0.5, 0.0), ny - 1.0)
        c0 = min(int(math.floor(fx)), max(nx - 2, 0))
        r0 = min(int(math.floor(fy)), max(ny - 2, 0))
        c1 = min(c0 + 1, nx - 1)
        r1 = min(r0 + 1, ny - 1)
        tx = fx - c0
        ty = fy - r0
        top = grid[r1, c0] * (1 - tx) + grid[r1, c1] * tx
        bot = grid[r0, c0] * (1 - tx) + grid[r0, c1] * tx
        out[i] = bot * (1 - ty) + top * ty
    return out


def bilinear(grid: FloatArray, resolution_m: float, xy_m: FloatArray) -> FloatArray:
    """Bilinear interpolation of a node grid (node centres at ``(i + 0.5) resolution``), clamped.

    Examples
    --------
    >>> g = np.array([[0.0, 1.0], [2.0, 3.0]])
    >>> bilinear(g, 10.0, np.array([[5.0, 5.0], [10.0, 10.0], [100.0, -3.0]])).tolist()
    [0.0, 1.5, 1.0]
    """
    xy = np.asarray(xy_m, dtype=np.float64)
    flat = np.ascontiguousarray(xy.reshape(-1, 2))
    out = _bilinear_kernel(np.ascontiguousarray(grid, dtype=np.float64), float(resolution_m), flat)
    return np.asarray(out, dtype=np.float64).reshape(xy.shape[:-1])


@dataclass(frozen=True, eq=False)
class FreeSpace:
    """Free-space raster and its 16-neighbour graph (built once per mission)."""

    free: BoolArray  # (ny, nx) node is usable
    nearest: IntArray  # (ny*nx,) flat index of the nearest free node (itself when free)
    graph: sp.csr_matrix  # upper half of the symmetric edge list, lengths in metres
    resolution_m: float
    width_m: float
    height_m: float
    clearance_m: float
    obstacle_zone: BaseGeometry | None  # grown obstacles buffered by the clearance plus two nodes
    outside_grid_m: FloatArray  # (ny, nx) distance from each node to the nearest free node (0 if free)
    _trees: OrderedDict[int, tuple[FloatArray, IntArray]] = field(
        default_factory=OrderedDict, init=False, repr=False, compare=False
    )  # Dijkstra results by source node (LRU, see shortest_from)
    tree_cache_size: int = field(default=32, init=False, repr=False, compare=False)

    @classmethod
    def build(cls, obstacles: ObstacleField, clearance_m: float, resolution_m: float = 100.0) -> FreeSpace:
        """Free nodes: farther than ``clearance_m`` from the grown obstacles and the area's border."""
        if not resolution_m > 0:
            raise ValueError(f"resolution_m: expected > 0, got {resolution_m}")
        if not clearance_m >= 0:
            raise ValueError(f"clearance_m: expected >= 0, got {clearance_m}")
        w, h = obstacles.width_m, obstacles.height_m
        nx = max(1, math.ceil(w / resolution_m))
        ny = max(1, math.ceil(h / resolution_m))
        gx, gy = np.meshgrid((np.arange(nx) + 0.5) * resolution_m, (np.arange(ny) + 0.5) * resolution_m)
        free = (gx >= clearance_m) & (gx <= w - clearance_m) & (gy >= clearance_m) & (gy <= h - clearance_m)
        if obstacles.union is not None:
            near = obstacles.union.buffer(clearance_m, quad_segs=16) if clearance_m > 0 else obstacles.union
            shapely.prepare(near)
            free &= ~np.asarray(shapely.intersects_xy(near, gx, gy))
        if not free.any():
            raise ValueError(f"clearance_m: {clearance_m} m leaves no free node in the area")
        outside, ind = distance_transform_edt(~free, return_indices=True)
        nearest = (ind[0] * nx + ind[1]).ravel().astype(np.int64)
        rows: list[IntArray] = []
        cols: list[IntArray] = []
        lens: list[FloatArray] = []
        for dr, dc in _MOVES:
            rr, cc = np.meshgrid(np.arange(max(0, -dr), ny - max(0, dr)),
                                 np.arange(max(0, -dc), nx - max(0, dc)), indexing="ij")
            ok = free[rr, cc] & free[rr + dr, cc + dc]
            step_c = int(np.sign(dc))
            if abs(dr) == 1 and abs(dc) == 1:  # diagonal: no corner cutting
                ok &= free[rr, cc + dc] & free[rr + dr, cc]
            elif abs(dc) == 2:  # (1, +-2) passes (r, c +- 1) and (r + 1, c +- 1)
                ok &= free[rr, cc + step_c] & free[rr + 1, cc + step_c]
            elif dr == 2:  # (2, +-1) passes (r + 1, c) and (r + 1, c +- 1)
                ok &= free[rr + 1, cc] & free[rr + 1, cc + dc]
            rows.append((rr * nx + cc)[ok].astype(np.int64))
            cols.append(((rr + dr) * nx + cc + dc)[ok].astype(np.int64))
            lens.append(np.full(int(ok.sum()), math.hypot(dr, dc) * resolution_m))
        n = ny * nx
        graph = sp.csr_matrix(
            (np.concatenate(lens), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n)
        )
        zone = None
        if obstacles.union is not None:
            zone = obstacles.union.buffer(clearance_m + 2.0 * resolution_m, quad_segs=4)
            shapely.prepare(zone)
        return cls(free, nearest, graph, float(resolution_m), float(w), float(h), float(clearance_m), zone,
                   np.asarray(outside, dtype=np.float64) * resolution_m)

    def outside_m(self, xy_m: FloatArray) -> FloatArray:
        """Distance from points ``(..., 2)`` to the free space (bilinear on the nodes; 0 inside)."""
        return bilinear(self.outside_grid_m, self.resolution_m, np.asarray(xy_m, dtype=np.float64))

    def blocks_hull(self, centre_m: FloatArray, radius_m: float, point_m: FloatArray) -> bool:
        """Whether the convex hull of a disk and a point comes near an obstacle (then detours exist)."""
        if self.obstacle_zone is None:
            return False
        disk = shapely.Point(float(centre_m[0]), float(centre_m[1])).buffer(radius_m, quad_segs=8)
        hull = shapely.union(disk, shapely.Point(float(point_m[0]), float(point_m[1]))).convex_hull
        return bool(self.obstacle_zone.intersects(hull))

    @property
    def shape(self) -> tuple[int, int]:
        return self.free.shape[0], self.free.shape[1]

    def __getstate__(self) -> dict[str, object]:
        state = dict(self.__dict__)
        state["_trees"] = OrderedDict()  # a cache: not worth pickling to a worker process
        return state

    def __setstate__(self, state: dict[str, object]) -> None:
        for key, value in state.items():
            object.__setattr__(self, key, value)

    def shortest_from(self, nodes: IntArray) -> tuple[FloatArray, IntArray]:
        """Lattice distances ``(k, ny*nx)`` (m, ``inf`` if unreachable) and predecessors from ``nodes``.

        The free space does not change during a mission and successive
        segments usually share their belief's representative points, so each
        source's Dijkstra tree is kept (the last :attr:`tree_cache_size` of them).
        """
        missing = [int(j) for j in dict.fromkeys(np.asarray(nodes, dtype=np.int64).tolist()) if j not in self._trees]
        if missing:
            dist, pred = dijkstra(self.graph, directed=False, indices=missing, return_predecessors=True)
            for j, d_row, p_row in zip(missing, dist, pred, strict=True):
                self._trees[j] = (d_row, np.asarray(p_row, dtype=np.int64))
        out_d = np.empty((len(nodes), self.free.size))
        out_p = np.empty((len(nodes), self.free.size), dtype=np.int64)
        for i, j in enumerate(np.asarray(nodes, dtype=np.int64).tolist()):
            self._trees.move_to_end(j)
            out_d[i], out_p[i] = self._trees[j]
        while len(self._trees) > self.tree_cache_size:
            self._trees.popitem(last=False)
        return out_d, out_p

    def node_of(self, xy_m: FloatArray) -> IntArray:
        """Flat index of the nearest *free* node to each point ``(..., 2)``."""
        ny, nx = self.shape
        col = np.clip(np.floor(xy_m[..., 0] / self.resolution_m).astype(np.int64), 0, nx - 1)
        row = np.clip(np.floor(xy_m[..., 1] / self.resolution_m).astype(np.int64), 0, ny - 1)
        return np.asarray(self.nearest[row * nx + col], dtype=np.int64)

    def node_xy(self, flat: IntArray) -> FloatArray:
        """Centres of nodes ``flat`` as ``(..., 2)`` metres."""
        nx = self.shape[1]
        r, c = np.divmod(np.asarray(flat, dtype=np.int64), nx)
        return np.stack([(c + 0.5) * self.resolution_m, (r + 0.5) * self.resolution_m], axis=-1)

    def is_free(self, xy_m: FloatArray) -> BoolArray:
        """Whether the raster node containing each point is free (outside the area: not free)."""
        ny, nx = self.shape
        x, y = xy_m[..., 0], xy_m[..., 1]
        inside = (x >= 0) & (x < nx * self.resolution_m) & (y >= 0) & (y < ny * self.resolution_m)
        col = np.clip(np.floor(x / self.resolution_m).astype(np.int64), 0, nx - 1)
        row = np.clip(np.floor(y / self.resolution_m).astype(np.int64), 0, ny - 1)
        return np.asarray(inside & self.free[row, col], dtype=bool)

    def line_of_sight(self, a_m: FloatArray, b_m: FloatArray) -> BoolArray:
        """Whether the straight segments ``a -> b`` (``(m, 2)`` each) stay on free nodes."""
        a = np.atleast_2d(a_m)
        b = np.atleast_2d(b_m)
        length = np.hypot(*(b - a).T)
        steps = max(2, int(math.ceil(float(length.max(initial=0.0)) / (0.5 * self.resolution_m))) + 1)
        f = np.linspace(0.0, 1.0, steps)[None, :, None]
        pts = a[:, None, :] + (b - a)[:, None, :] * f
        return np.asarray(self.is_free(pts).all(axis=1), dtype=bool)


def weighted_kmeans(
    xy_m: FloatArray, weight: FloatArray, k: int, iterations: int = 12
) -> tuple[FloatArray, FloatArray, IntArray]:
    """Deterministic weighted k-means: ``centres (k', 2)``, ``mass (k',)`` and ``labels (n,)``.

    Seeded with the heaviest point, then greedily the point maximising
    ``weight * distance^2`` to the chosen centres; empty clusters are dropped.

    Examples
    --------
    >>> xy = np.array([[0.0, 0.0], [1.0, 0.0], [10.0, 0.0], [11.0, 0.0]])
    >>> c, m, lab = weighted_kmeans(xy, np.array([1.0, 1.0, 1.0, 3.0]), 2)
    >>> c.round(2).tolist(), m.tolist(), lab.tolist()
    ([[10.75, 0.0], [0.5, 0.0]], [4.0, 2.0], [1, 1, 0, 0])
    """
    n = xy_m.shape[0]
    if n == 0:
        raise ValueError("xy_m: expected at least one point")
    if k < 1:
        raise ValueError(f"k: expected >= 1, got {k}")
    k = min(k, n)
    centres = [xy_m[int(np.argmax(weight))]]
    d2 = ((xy_m - centres[0]) ** 2).sum(axis=1)
    for _ in range(1, k):
        score = weight * d2
        i = int(np.argmax(score))
        if score[i] <= 0:
            break
        centres.append(xy_m[i])
        d2 = np.minimum(d2, ((xy_m - xy_m[i]) ** 2).sum(axis=1))
    c = np.array(centres, dtype=np.float64)
    labels = np.zeros(n, dtype=np.int64)
    for _ in range(iterations):
        dist = ((xy_m[:, None, :] - c[None, :, :]) ** 2).sum(axis=2)
        new = np.argmin(dist, axis=1).astype(np.int64)
        mass = np.bincount(new, weights=weight, minlength=c.shape[0])
        keep = mass > 0
        sums = np.stack(
            [np.bincount(new, weights=weight * xy_m[:, j], minlength=c.shape[0]) for j in (0, 1)], axis=1
        )
        c_new = sums[keep] / mass[keep, None]
        remap = np.cumsum(keep) - 1
        new = remap[new]
        converged = c_new.shape == c.shape and np.array_equal(new, labels) and np.allclose(c_new, c)
        c, labels = c_new, new
        if converged:
            break
    mass = np.bincount(labels, weights=weight, minlength=c.shape[0])
    return c, np.asarray(mass, dtype=np.float64), labels


@dataclass(frozen=True, eq=False)
class GeodesicField:
    """Detours around the obstacles to a few representative points of the belief (one segment)."""

    space: FreeSpace
    sources: IntArray  # (k,) free node of each representative point
    weight: FloatArray  # (k,) share of the mass, sums to 1
    detour_grid_m: FloatArray  # (ny, nx) mass-weighted detour, filled into blocked nodes
    detour_each_m: FloatArray  # (k, ny*nx) detour per source at free nodes (unreachable: a penalty)
    predecessors: IntArray  # (k, ny*nx) next node towards source j (-9999 at the source / unreachable)

    @classmethod
    def build(
        cls, space: FreeSpace, points_m: FloatArray, weight: FloatArray,
        reach: tuple[FloatArray, float] | None = None,
    ) -> GeodesicField:
        """Dijkstra from the free nodes nearest to ``points_m`` (``(k, 2)``) with mass ``weight``.

        With ``reach = (centre_m, radius_m)`` (where the queried points can
        be), a source whose convex hull with that disk keeps clear of the
        obstacles (by the clearance plus two nodes) has no detour there and is
        skipped (its row is 0): straight lines to it are free, and so is a
        shortest lattice path.
        """
        pts = np.atleast_2d(np.asarray(points_m, dtype=np.float64))
        w = np.asarray(weight, dtype=np.float64)
        if pts.shape[0] != w.shape[0] or pts.shape[0] == 0:
            raise ValueError("points_m, weight: expected k >= 1 points and k weights")
        if not (w >= 0).all() or not w.sum() > 0:
            raise ValueError("weight: expected non-negative weights with a positive sum")
        src = space.node_of(pts)
        k = src.size
        ny, nx = space.shape
        need = np.ones(k, dtype=bool)
        if reach is not None:
            need = np.array([space.blocks_hull(reach[0], reach[1], pts[j]) for j in range(k)], dtype=bool)
        det = np.zeros((k, ny * nx))
        pred = np.full((k, ny * nx), -9999, dtype=np.int64)
        wn = w / w.sum()
        combined = np.zeros(ny * nx)
        if need.any():
            dist, pr = space.shortest_from(src[need])
            r, c = np.divmod(np.arange(ny * nx), nx)
            sr, sc = np.divmod(src[need], nx)
            free_lattice = lattice_free_distance(r[None, :] - sr[:, None], c[None, :] - sc[:, None])
            penalty = 2.0 * (space.width_m + space.height_m)
            d = np.where(np.isfinite(dist), np.maximum(dist - free_lattice * space.resolution_m, 0.0),
                         penalty)
            det[need] = d
            pred[need] = pr
            combined = (wn[need, None] * d).sum(axis=0)[space.nearest]  # blocked: nearest free node's
        return cls(space, np.asarray(src, np.int64), wn, combined.reshape(ny, nx), det, pred)

    def detour_m(self, xy_m: FloatArray) -> FloatArray:
        """Mass-weighted detour (geodesic minus straight, >= 0) at points ``(..., 2)``, bilinear."""
        return bilinear(self.detour_grid_m, self.space.resolution_m, np.asarray(xy_m, dtype=np.float64))

    def detour_to_m(self, j: int, xy_m: FloatArray) -> FloatArray:
        """Detour to representative point ``j`` at points ``(..., 2)`` (nearest node)."""
        flat = self.space.node_of(np.asarray(xy_m, dtype=np.float64))
        return np.asarray(self.detour_each_m[j, flat], dtype=np.float64)

    def path_m(self, j: int, start_m: FloatArray, length_m: float) -> FloatArray:
        """Taut polyline ``(m, 2)`` from ``start_m`` towards representative point ``j``.

        The lattice shortest path (Dijkstra predecessors) is followed for about
        ``length_m`` plus a margin and shortened greedily: from each vertex the
        next one is the farthest path node in line of sight on the free raster.
        It starts at ``start_m`` itself.
        """
        sp_ = self.space
        start = np.asarray(start_m, dtype=np.float64)[:2]
        node = int(sp_.node_of(start))
        pred = self.predecessors[j]
        nodes = [node]
        budget = length_m + 4.0 * sp_.resolution_m
        walked = 0.0
        while walked < budget:
            nxt = int(pred[nodes[-1]])
            if nxt < 0:
                break
            nodes.append(nxt)
            walked += float(np.hypot(*(sp_.node_xy(np.array(nxt)) - sp_.node_xy(np.array(nodes[-2])))))
        pts = sp_.node_xy(np.array(nodes, dtype=np.int64))
        out = [start]
        if not bool(sp_.line_of_sight(start[None, :], pts[:1])[0]):
            out.append(pts[0])
        a, i = out[-1], 0
        while i < len(pts) - 1:
            vis = sp_.line_of_sight(np.broadcast_to(a, (len(pts) - i - 1, 2)), pts[i + 1:])
            far = int(np.flatnonzero(vis)[-1]) + i + 1 if vis.any() else i + 1
            a = pts[far]
            out.append(a)
            i = far
        return np.asarray(np.array(out), dtype=np.float64)


def point_along(polyline_m: FloatArray, s_m: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Points ``(n, 2)`` at arc lengths ``s_m`` along a polyline and the heading of its piece there.

    Past the end the last piece is extended straight.

    Examples
    --------
    >>> p, h = point_along(np.array([[0.0, 0.0], [100.0, 0.0], [100.0, 100.0]]), np.array([50.0, 150.0]))
    >>> p.tolist(), np.round(h, 4).tolist()
    ([[50.0, 0.0], [100.0, 50.0]], [0.0, 1.5708])
    """
    pl = np.asarray(polyline_m, dtype=np.float64)
    s = np.asarray(s_m, dtype=np.float64)
    if pl.shape[0] < 2:
        return np.broadcast_to(pl[:1], (s.size, 2)).copy(), np.zeros(s.size)
    seg = np.diff(pl, axis=0)
    seg_len = np.hypot(seg[:, 0], seg[:, 1])
    cum = np.concatenate([[0.0], np.cumsum(seg_len)])
    k = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, seg.shape[0] - 1)
    frac = (s - cum[k]) / np.maximum(seg_len[k], 1e-12)
    pts = pl[k] + seg[k] * frac[:, None]
    heading = np.arctan2(seg[k, 1], seg[k, 0])
    return np.asarray(pts, dtype=np.float64), np.asarray(heading, dtype=np.float64)
