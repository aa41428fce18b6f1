"""Obstacles, confidence areas (Eq. 18) and the search-area bound (rectangle or drawn polygon).

Each obstacle polygon is grown by the sensor radius ``Rs`` (the paper's
*confidence area*) with shapely, once per mission.  For the optimiser's hot
path the grown obstacles are also rasterised once into a boolean grid at
``resolution_m``: a raster cell is blocked when its centre lies within the
grown obstacle buffered by half a raster diagonal, so the raster test is
conservative (a point the raster calls free is never inside a grown obstacle).
Exact shapely checks (prepared geometry) are used to verify final plans.

Examples
--------
>>> import numpy as np
>>> f = ObstacleField.build([[(4000, 4000), (6000, 4000), (6000, 6000), (4000, 6000)]],
...                         grow_m=250, width_m=10000, height_m=10000)
>>> f.blocked(np.array([[3800.0, 5000.0], [3000.0, 5000.0], [-1.0, 5.0]])).tolist()
[True, False, True]
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import shapely
from numpy.typing import NDArray
from shapely.geometry import Polygon
from shapely.geometry.base import BaseGeometry

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class ObstacleField:
    """Grown obstacles of one mission, prepared once."""

    obstacles: tuple[Polygon, ...]
    grown: tuple[Polygon, ...]
    union: BaseGeometry | None
    raster: NDArray[np.bool_]
    resolution_m: float
    width_m: float
    height_m: float
    area: Polygon | None = None  # the drawn search area (None: the whole rectangle)

    @classmethod
    def build(
        cls,
        polygons_m: Sequence[Sequence[tuple[float, float]]],
        grow_m: float,
        width_m: float,
        height_m: float,
        resolution_m: float = 25.0,
        area_polygon_m: Sequence[tuple[float, float]] | None = None,
        area_margin_m: float = 0.0,
    ) -> ObstacleField:
        """Grow and rasterise the obstacles; with ``area_polygon_m`` the rectangle outside it is a keep-out zone.

        The outside of a drawn area is not grown by ``grow_m`` (the formation may
        fly up to the area's edge, as up to the rectangle's) but by
        ``area_margin_m`` (the sweep's guard margin).  It joins ``union``, so the
        raster (Eqs. 17-18 check), the exact test and the geodesic free space
        (:class:`planner.geodesic.FreeSpace`) all see it; ``grown`` keeps only
        the obstacles (their exclusion fences).
        """
        obstacles = tuple(Polygon(p) for p in polygons_m)
        grown = tuple(p.buffer(grow_m, quad_segs=16) for p in obstacles)
        area = None
        keep_out: list[BaseGeometry] = list(grown)
        if area_polygon_m is not None:
            area = Polygon(area_polygon_m)
            inner = area.buffer(-area_margin_m, quad_segs=16) if area_margin_m > 0 else area
            keep_out.append(shapely.box(0.0, 0.0, width_m, height_m).difference(inner))
        union = shapely.union_all(keep_out) if keep_out else None
        nx = max(1, math.ceil(width_m / resolution_m))
        ny = max(1, math.ceil(height_m / resolution_m))
        raster = np.zeros((ny, nx), dtype=bool)
        if union is not None:
            pad = union.buffer(resolution_m * math.sqrt(0.5))
            shapely.prepare(pad)
            xs = (np.arange(nx) + 0.5) * resolution_m
            ys = (np.arange(ny) + 0.5) * resolution_m
            gx, gy = np.meshgrid(xs, ys)
            raster = np.asarray(shapely.contains_xy(pad, gx, gy) | shapely.intersects_xy(pad, gx, gy))
            shapely.prepare(union)
        return cls(obstacles, grown, union, raster, float(resolution_m), float(width_m), float(height_m), area)

    def outside_area(self, xy_m: FloatArray) -> NDArray[np.bool_]:
        """True where a point lies outside ``[0, W] x [0, H]``."""
        x, y = xy_m[..., 0], xy_m[..., 1]
        return ~((x >= 0) & (x <= self.width_m) & (y >= 0) & (y <= self.height_m))

    def blocked(self, xy_m: FloatArray) -> NDArray[np.bool_]:
        """Fast conservative test: outside the area or in a grown obstacle (raster)."""
        out = self.outside_area(xy_m)
        if self.union is None:
            return out
        ny, nx = self.raster.shape
        col = np.clip((xy_m[..., 0] / self.resolution_m).astype(np.int64), 0, nx - 1)
        row = np.clip((xy_m[..., 1] / self.resolution_m).astype(np.int64), 0, ny - 1)
        return out | self.raster[row, col]

    def outside_polygon(self, xy_m: FloatArray) -> NDArray[np.bool_]:
        """Exact: True where a point lies outside the drawn area (never, without one)."""
        if self.area is None:
            return np.zeros(xy_m.shape[:-1], dtype=bool)
        return ~np.asarray(shapely.intersects_xy(self.area, xy_m[..., 0], xy_m[..., 1]))

    def in_grown_exact(self, xy_m: FloatArray) -> NDArray[np.bool_]:
        """Exact shapely test against the grown obstacles and the outside of a drawn area (for verification)."""
        if self.union is None:
            return np.zeros(xy_m.shape[:-1], dtype=bool)
        return np.asarray(shapely.intersects_xy(self.union, xy_m[..., 0], xy_m[..., 1]))

    def grown_rings_m(self) -> list[list[list[float]]]:
        """Exterior rings of the grown obstacles, for plan files and geofences."""
        return [[[float(x), float(y)] for x, y in g.exterior.coords[:-1]] for g in self.grown]
