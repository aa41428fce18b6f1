"""Priors the way SAR crews state them: distance rings around an IPP, and weighted sums.

Lost-person statistics (ISRID) give, per subject category and terrain, the
distances r25..r95 from the initial planning point (IPP) within which 25, 50,
75 and 95 % of the finds lie.  :func:`distance_rings_cells` turns such rings
(or a lognormal of the distance in ln km) into a cell prior on the scenario
grid; a direction of travel weights equal sectors of bearing.  Each cell gets
the mean areal density over ``SAMPLES x SAMPLES`` points inside it, so rings
smaller than a cell are not lost.  Mass that falls outside the area (the rectangle, and the drawn
polygon when the scenario has one) is dropped and the rest normalised: the
planner only searches the area.

Examples
--------
>>> from planner.scenario import DistanceRingsPrior, RingRadii
>>> p = DistanceRingsPrior(kind="distance_rings", ipp_x_m=5000, ipp_y_m=5000,
...     rings=RingRadii(r25_m=500, r50_m=1000, r75_m=2000, r95_m=3000))
>>> c = distance_rings_cells(p, 10000, 10000, 20, 20)
>>> round(float(c.sum()), 9), c.shape
(1.0, (20, 20))
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import shapely
from numpy.typing import NDArray
from shapely.geometry import Polygon

from planner.scenario import DistanceRingsPrior, GaussianMixturePrior, GridPrior, SumPrior

FloatArray = NDArray[np.float64]
SAMPLES = 8  # density samples per cell and axis
SLIVER = 1e-6  # cell fractions closer than this to 0 or 1 inside a drawn area are snapped to 0 or 1
RING_FRACTIONS = (0.25, 0.25, 0.25, 0.20, 0.05)  # mass of the bands 0-r25, r25-r50, r50-r75, r75-r95, r95-end


def ring_band_edges_m(p: DistanceRingsPrior) -> tuple[float, ...]:
    """Band edges ``0, r25, r50, r75, r95, r95 + (r95 - r50)`` (the last band holds the last 5 %)."""
    assert p.rings is not None
    r = p.rings
    return (0.0, r.r25_m, r.r50_m, r.r75_m, r.r95_m, r.r95_m + (r.r95_m - r.r50_m))


def radial_areal_density(p: DistanceRingsPrior, r_m: FloatArray) -> FloatArray:
    """Probability per square metre at distance ``r_m`` from the IPP (before sectors and truncation)."""
    r = np.asarray(r_m, dtype=np.float64)
    if p.rings is not None:
        edges = np.asarray(ring_band_edges_m(p))
        dens = np.asarray(RING_FRACTIONS) / (math.pi * (edges[1:] ** 2 - edges[:-1] ** 2))
        band = np.searchsorted(edges, r, side="right") - 1
        inside = band < dens.size
        return np.where(inside, dens[np.minimum(band, dens.size - 1)], 0.0)
    assert p.lognormal is not None
    mu, sigma = p.lognormal.mu_ln_km, p.lognormal.sigma_ln_km
    rr = np.maximum(r, 1.0)
    z = (np.log(rr / 1000.0) - mu) / sigma
    pdf_r = np.exp(-0.5 * z * z) / (rr * sigma * math.sqrt(2.0 * math.pi))  # per metre of distance
    return np.asarray(pdf_r / (2.0 * math.pi * rr), dtype=np.float64)


def sector_factor(p: DistanceRingsPrior, bearing_rad: FloatArray) -> FloatArray:
    """Weight of the sector each bearing falls in (sector k centred on ``k * 360 / n`` deg); 1 without sectors."""
    if p.sector_weights is None:
        return np.ones_like(bearing_rad)
    w = np.asarray(p.sector_weights, dtype=np.float64)
    n = w.size
    k = np.round(np.asarray(bearing_rad) / (2.0 * math.pi / n)).astype(np.int64) % n
    return np.asarray(w[k] / w.mean(), dtype=np.float64)


def distance_rings_cells(p: DistanceRingsPrior, width_m: float, height_m: float, nx: int, ny: int) -> FloatArray:
    """The ring prior on the ``(ny, nx)`` grid, normalised to sum 1."""
    dx, dy = width_m / nx, height_m / ny
    off = (np.arange(SAMPLES) + 0.5) / SAMPLES
    xs = (np.arange(nx)[:, None] + off[None, :]).ravel() * dx
    ys = (np.arange(ny)[:, None] + off[None, :]).ravel() * dy
    gx, gy = np.meshgrid(xs - p.ipp_x_m, ys - p.ipp_y_m)
    dens = radial_areal_density(p, np.hypot(gx, gy)) * sector_factor(p, np.arctan2(gy, gx))
    cells = dens.reshape(ny, SAMPLES, nx, SAMPLES).mean(axis=(1, 3))
    s = float(cells.sum())
    if not s > 0 or not math.isfinite(s):
        raise ValueError("prior: the distance rings put no mass inside the search area")
    return np.asarray(cells / s, dtype=np.float64)


def gaussian_mixture_cells(prior: GaussianMixturePrior, nx: int, ny: int) -> FloatArray:
    """Eq. 20 evaluated on the 1-based cell indices, normalised to sum 1 (``(ny, nx)``, ``[j - 1, i - 1]``)."""
    i = np.arange(1, nx + 1, dtype=np.float64)[None, :]
    j = np.arange(1, ny + 1, dtype=np.float64)[:, None]
    total = np.zeros((ny, nx))
    for comp in prior.components:
        total += comp.d * np.exp(-((i - comp.a) ** 2 + (j - comp.b) ** 2) / comp.c)
    s = float(total.sum())
    if not s > 0 or not math.isfinite(s):
        raise ValueError("prior.components: the Gaussian mixture has no mass on the grid")
    return np.asarray(total / s, dtype=np.float64)


def base_prior_cells(
    prior: GaussianMixturePrior | GridPrior | DistanceRingsPrior, width_m: float, height_m: float, nx: int, ny: int
) -> FloatArray:
    """One non-sum prior as an ``(ny, nx)`` array summing to 1."""
    if isinstance(prior, GaussianMixturePrior):
        return gaussian_mixture_cells(prior, nx, ny)
    if isinstance(prior, DistanceRingsPrior):
        return distance_rings_cells(prior, width_m, height_m, nx, ny)
    if prior.values is None:
        raise ValueError("prior.path: the grid file must be loaded (values) before planning")
    cells = np.asarray(prior.values, dtype=np.float64)
    return np.asarray(cells / cells.sum(), dtype=np.float64)


def any_prior_cells(
    prior: GaussianMixturePrior | GridPrior | DistanceRingsPrior | SumPrior,
    width_m: float, height_m: float, nx: int, ny: int,
    area_polygon_m: Sequence[tuple[float, float]] | None = None,
) -> FloatArray:
    """Any scenario prior (a sum included: ``sum_k w_k p_k / sum_k w_k``) as ``(ny, nx)`` summing to 1.

    With ``area_polygon_m`` (the drawn search area) every cell is weighted by
    the fraction of it that lies inside the polygon and the result is
    renormalised: the target is in the area, so mass outside it is dropped.
    """
    if not isinstance(prior, SumPrior):
        cells = base_prior_cells(prior, width_m, height_m, nx, ny)
    else:
        total = np.zeros((ny, nx))
        for t in prior.terms:
            total += t.weight * base_prior_cells(t.prior, width_m, height_m, nx, ny)
        cells = np.asarray(total / total.sum(), dtype=np.float64)
    if area_polygon_m is None:
        return cells
    masked = cells * inside_fraction_cells(area_polygon_m, width_m, height_m, nx, ny)
    s = float(masked.sum())
    if not s > 0:
        raise ValueError("prior: no prior mass lies inside area.polygon_m (the drawn search area)")
    return np.asarray(masked / s, dtype=np.float64)


def inside_fraction_cells(
    polygon_m: Sequence[tuple[float, float]], width_m: float, height_m: float, nx: int, ny: int,
) -> FloatArray:
    """Fraction ``(ny, nx)`` of each cell's area inside the polygon (exact; 0 outside, 1 inside).

    Only the cells near the boundary are intersected with shapely; the rest are
    whole cells inside or outside (centre test), so a 2000 x 2000 grid stays cheap.
    """
    poly = Polygon(polygon_m)
    dx, dy = width_m / nx, height_m / ny
    gx, gy = np.meshgrid((np.arange(nx) + 0.5) * dx, (np.arange(ny) + 0.5) * dy)
    shapely.prepare(poly)
    frac = np.asarray(shapely.contains_xy(poly, gx, gy), dtype=np.float64)
    # cells the boundary may cross: those holding a boundary sample (spacing <= half a cell) and their 8 neighbours
    ring = poly.exterior
    step = 0.5 * min(dx, dy)
    pts = shapely.get_coordinates(shapely.line_interpolate_point(ring, np.arange(0.0, ring.length + step, step)))
    col = np.clip((pts[:, 0] / dx).astype(np.int64), 0, nx - 1)
    row = np.clip((pts[:, 1] / dy).astype(np.int64), 0, ny - 1)
    hit = np.zeros((ny + 2, nx + 2), dtype=bool)
    hit[row + 1, col + 1] = True
    near = np.zeros_like(hit)
    for dr in (-1, 0, 1):
        for dc in (-1, 0, 1):
            near |= np.roll(np.roll(hit, dr, axis=0), dc, axis=1)
    edge = near[1:-1, 1:-1]
    if edge.any():
        cx, cy = gx[edge], gy[edge]
        boxes = shapely.box(cx - 0.5 * dx, cy - 0.5 * dy, cx + 0.5 * dx, cy + 0.5 * dy)
        f = shapely.area(shapely.intersection(boxes, poly)) / (dx * dy)
        # a sliver below SLIVER of a cell is a rounding artefact (lon/lat round trips move vertices < 1 mm)
        frac[edge] = np.where(f < SLIVER, 0.0, np.where(f > 1.0 - SLIVER, 1.0, f))
    return frac
