"""Belief grid (Eqs. 1, 2, 7, 20) and the binary disk sensor (Eq. 4).

The scenario grid has ``nx x ny`` cells.  To apply the binary disk sensor of
radius ``Rs`` (Eq. 4) faithfully when a cell is larger than the disk (the
paper's 500 m cells vs. Rs = 250 m), each cell is split into ``sub x sub``
sample points that each carry ``1 / sub^2`` of the cell's belief.  A sample
point is *observed* when it lies within ``Rs`` of a UAV position; observing it
without detection multiplies its belief by ``P(z = not D) = 0`` (Eq. 4, 7).
The cell belief reported to users is the sum over its sample points, so a cell
half swept by a sensor disk keeps half its belief.

``sub`` defaults to the smallest integer with a sample spacing ``<= Rs / 2``.

Arrays are indexed ``[row, col] = [y, x]``.

Examples
--------
>>> import numpy as np
>>> g = BeliefGrid.from_cells(np.ones((4, 4)) / 16, width_m=400, height_m=400, sub=2)
>>> g.values.shape, round(g.mass, 6)
((8, 8), 1.0)
>>> h = g.observe(np.array([[50.0, 50.0]]), sensor_radius_m=60)
>>> round(h.mass, 4)  # the 4 sample points of cell (0, 0) are within 60 m of (50, 50)
0.9375
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from planner.priors import any_prior_cells, gaussian_mixture_cells
from planner.scenario import GaussianMixturePrior, Scenario

FloatArray = NDArray[np.float64]


def gaussian_mixture_prior(prior: GaussianMixturePrior, nx: int, ny: int) -> FloatArray:
    """Eq. 20 evaluated on the 1-based cell indices, normalised to sum 1.

    Returns an array ``(ny, nx)`` indexed ``[j - 1, i - 1]``.

    Examples
    --------
    >>> from planner.scenario import GaussianComponent
    >>> p = gaussian_mixture_prior(GaussianMixturePrior(kind="gaussian_mixture",
    ...     components=[GaussianComponent(a=2, b=1, c=1, d=1)]), nx=3, ny=2)
    >>> int(np.argmax(p[0])), round(float(p.sum()), 12)
    (1, 1.0)
    """
    return gaussian_mixture_cells(prior, nx, ny)


def prior_cells(scenario: Scenario) -> FloatArray:
    """The scenario's prior as an ``(ny, nx)`` array that sums to 1 (Eq. 1); see :mod:`planner.priors`."""
    a = scenario.area
    return any_prior_cells(scenario.prior, a.width_m, a.height_m, a.nx, a.ny, a.polygon_m)


def default_subsamples(cell_size_m: float, sensor_radius_m: float) -> int:
    """Smallest ``sub`` such that the sample spacing is ``<= Rs / 2``."""
    return max(1, math.ceil(cell_size_m / (0.5 * sensor_radius_m) - 1e-9))


@dataclass(frozen=True)
class BeliefGrid:
    """Unnormalised belief on sample points (``values`` is ``(ny*sub, nx*sub)``)."""

    values: FloatArray
    width_m: float
    height_m: float
    nx: int
    ny: int
    sub: int

    @classmethod
    def from_cells(cls, cells: FloatArray, width_m: float, height_m: float, sub: int) -> BeliefGrid:
        ny, nx = cells.shape
        fine = np.repeat(np.repeat(np.asarray(cells, dtype=np.float64), sub, axis=0), sub, axis=1)
        return cls(fine / (sub * sub), float(width_m), float(height_m), nx, ny, sub)

    @classmethod
    def from_scenario(cls, scenario: Scenario) -> BeliefGrid:
        a = scenario.area
        sub = scenario.planning.sensor_samples_per_cell or default_subsamples(
            max(a.width_m / a.nx, a.height_m / a.ny), scenario.uav.sensor_radius_m
        )
        return cls.from_cells(prior_cells(scenario), a.width_m, a.height_m, sub)

    @property
    def spacing_m(self) -> tuple[float, float]:
        """Sample spacing ``(dx, dy)`` in metres."""
        return self.width_m / (self.nx * self.sub), self.height_m / (self.ny * self.sub)

    @property
    def mass(self) -> float:
        """Remaining (unnormalised) probability mass: P(target not yet detected)."""
        return float(self.values.sum())

    def cells(self) -> FloatArray:
        """Belief per scenario cell, ``(ny, nx)``."""
        s = self.sub
        return np.asarray(self.values.reshape(self.ny, s, self.nx, s).sum(axis=(1, 3)), dtype=np.float64)

    def sample_xy(self) -> tuple[FloatArray, FloatArray]:
        """Coordinates of the sample points, two ``(ny*sub, nx*sub)`` arrays."""
        dx, dy = self.spacing_m
        xs = (np.arange(self.nx * self.sub) + 0.5) * dx
        ys = (np.arange(self.ny * self.sub) + 0.5) * dy
        gx, gy = np.meshgrid(xs, ys)
        return gx, gy

    def observed_mask(self, positions_m: FloatArray, sensor_radius_m: float) -> NDArray[np.bool_]:
        """Sample points within ``sensor_radius_m`` of any of ``positions_m`` (``(p, 2)``)."""
        flat, _ = disk_points(self, np.asarray(positions_m, dtype=np.float64).reshape(-1, 2), sensor_radius_m)
        mask = np.zeros(self.values.size, dtype=bool)
        mask[flat[flat >= 0]] = True
        return mask.reshape(self.values.shape)

    def observe(self, positions_m: FloatArray, sensor_radius_m: float) -> BeliefGrid:
        """Bayesian update after non-detection at every position (Eqs. 4, 7)."""
        mask = self.observed_mask(positions_m, sensor_radius_m)
        new = np.where(mask, 0.0, self.values)
        return BeliefGrid(new, self.width_m, self.height_m, self.nx, self.ny, self.sub)


def disk_points(
    grid: BeliefGrid, positions_m: FloatArray, sensor_radius_m: float
) -> tuple[NDArray[np.int64], NDArray[np.bool_]]:
    """Flat indices of the sample points inside a sensor disk around each position.

    Parameters
    ----------
    positions_m : (..., 2) array
        UAV positions.

    Returns
    -------
    flat : (..., W) int64
        Flat index into ``grid.values`` of each stencil point, ``-1`` where the
        point is outside the disk or outside the grid.
    inside : (..., W) bool
        ``flat >= 0``.
    """
    dx, dy = grid.spacing_m
    ncols, nrows = grid.nx * grid.sub, grid.ny * grid.sub
    rx = math.ceil(sensor_radius_m / dx)  # centres beyond +-rx columns are always > Rs away
    ry = math.ceil(sensor_radius_m / dy)
    ocg, orowg = np.meshgrid(np.arange(-rx, rx + 1), np.arange(-ry, ry + 1))
    oc, orow = ocg.ravel(), orowg.ravel()
    pos = np.asarray(positions_m, dtype=np.float64)
    col0 = np.floor(pos[..., 0] / dx).astype(np.int64)[..., None]
    row0 = np.floor(pos[..., 1] / dy).astype(np.int64)[..., None]
    col = col0 + oc
    row = row0 + orow
    px = (col + 0.5) * dx - pos[..., 0:1]
    py = (row + 0.5) * dy - pos[..., 1:2]
    inside = (px * px + py * py <= sensor_radius_m * sensor_radius_m) & (
        (col >= 0) & (col < ncols) & (row >= 0) & (row < nrows)
    )
    flat = np.where(inside, row * ncols + col, -1)
    return flat, inside
