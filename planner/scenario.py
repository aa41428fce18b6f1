"""Scenario description: search area, prior, obstacles, UAVs, formation and optimiser settings.

A scenario is plain data validated by pydantic.  Reading files is left to the
caller (``gcs.files.scenario``); :func:`Scenario.model_validate` takes a dict.
Every validation error names the offending field (pydantic ``loc``).

Grid convention
---------------
The area spans ``x in [0, width_m]`` (east) and ``y in [0, height_m]`` (north),
split into ``nx`` columns and ``ny`` rows.  Eq. 20 of the paper indexes cells
with 1-based ``(i, j)``; here ``i`` is the column (x) and ``j`` the row (y), so
cell ``(i, j)`` has its centre at ``((i - 0.5) * dx, (j - 0.5) * dy)``.
Explicit prior grids are given row by row, ``values[j][i]``, row 0 in the south.

Examples
--------
>>> s = Scenario.model_validate(minimal_scenario_dict())
>>> round(s.uav.min_turn_radius_m)
510
"""

from __future__ import annotations

import math
from typing import Annotated, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    SerializerFunctionWrapHandler,
    field_validator,
    model_serializer,
    model_validator,
)
from shapely.geometry import Point, Polygon

from planner.wind import design_wind_m_s, ground_speed_range_m_s, ground_turn_radius_m

GRAVITY_M_S2 = 9.80665
POLYGON_TOLERANCE_M = 1.0  # a drawn area's vertices may reach this far past the rectangle (rounding)


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Area(_Model):
    """The searched rectangle ``[0, width_m] x [0, height_m]`` and, optionally, the drawn area inside it.

    ``polygon_m`` (a simple polygon within the rectangle, at most 1000 vertices)
    makes a non-rectangular area the search area: cells outside it carry no
    prior mass and the formation may not fly outside it (see
    :class:`planner.obstacles.ObstacleField`).  Left out of dumps when absent,
    so plans of rectangular scenarios are unchanged.
    """

    width_m: Annotated[float, Field(gt=0)]
    height_m: Annotated[float, Field(gt=0)]
    nx: Annotated[int, Field(ge=2, le=2000)]
    ny: Annotated[int, Field(ge=2, le=2000)]
    polygon_m: Annotated[list[tuple[float, float]], Field(min_length=3, max_length=1000)] | None = None

    @model_validator(mode="after")
    def _polygon_inside(self) -> Area:
        if self.polygon_m is None:
            return self
        if any(not (math.isfinite(x) and math.isfinite(y)) for x, y in self.polygon_m):
            raise ValueError("polygon_m: vertices must be finite numbers")
        poly = Polygon(self.polygon_m)
        if not poly.is_valid or poly.area <= 0:
            raise ValueError("polygon_m: must be a simple polygon with positive area (no self-intersection)")
        x0, y0, x1, y1 = poly.bounds
        tol = POLYGON_TOLERANCE_M
        if x0 < -tol or y0 < -tol or x1 > self.width_m + tol or y1 > self.height_m + tol:
            raise ValueError(
                f"polygon_m: must lie within the area [0, {self.width_m:g}] x [0, {self.height_m:g}] m "
                f"(its bounds are [{x0:.1f}, {x1:.1f}] x [{y0:.1f}, {y1:.1f}])"
            )
        return self

    @model_serializer(mode="wrap")
    def _drop_absent_polygon(self, handler: SerializerFunctionWrapHandler) -> dict[str, object]:
        out: dict[str, object] = handler(self)
        if self.polygon_m is None:
            out.pop("polygon_m", None)
        return out

    def polygon(self) -> Polygon | None:
        """The drawn area as a shapely polygon (None: the whole rectangle is searched)."""
        return None if self.polygon_m is None else Polygon(self.polygon_m)

    def contains(self, x_m: float, y_m: float) -> bool:
        """Whether a point lies in the search area (the polygon when given, else the rectangle)."""
        if not (0 <= x_m <= self.width_m and 0 <= y_m <= self.height_m):
            return False
        poly = self.polygon()
        return poly is None or bool(poly.covers(Point(x_m, y_m)))


class GaussianComponent(_Model):
    """One term of Eq. 20: ``d * exp(-((i - a)^2 + (j - b)^2) / c)`` in cell units."""

    a: float
    b: float
    c: Annotated[float, Field(gt=0)]
    d: Annotated[float, Field(gt=0)]


class GaussianMixturePrior(_Model):
    kind: Literal["gaussian_mixture"]
    components: Annotated[list[GaussianComponent], Field(min_length=1)]


class GridPrior(_Model):
    """Explicit prior: ``values[j][i]`` (ny rows of nx values) or a ``.npy`` path.

    A relative ``path`` is resolved against the scenario file's folder by the
    loader, which replaces it with ``values``.
    """

    kind: Literal["grid"]
    values: list[list[float]] | None = None
    path: str | None = None

    @model_validator(mode="after")
    def _one_source(self) -> GridPrior:
        if (self.values is None) == (self.path is None):
            raise ValueError("give exactly one of 'values' (array of rows) or 'path' (.npy file)")
        if self.values is not None:
            flat = [v for row in self.values for v in row]
            if any(not math.isfinite(v) for v in flat):
                raise ValueError("values: every prior value must be finite (found NaN or inf)")
            if any(v < 0 for v in flat):
                raise ValueError("values: prior values must be >= 0")
            if sum(flat) <= 0:
                raise ValueError("values: the prior must have a positive sum (it sums to 0)")
        return self


class RingRadii(_Model):
    """ISRID distance rings: 25/50/75/95 % of finds lie within these distances of the IPP."""

    r25_m: Annotated[float, Field(gt=0)]
    r50_m: Annotated[float, Field(gt=0)]
    r75_m: Annotated[float, Field(gt=0)]
    r95_m: Annotated[float, Field(gt=0)]

    @model_validator(mode="after")
    def _increasing(self) -> RingRadii:
        r = (self.r25_m, self.r50_m, self.r75_m, self.r95_m)
        if not all(a < b for a, b in zip(r, r[1:], strict=False)):
            got = ", ".join(f"{v:g}" for v in r)
            raise ValueError(f"rings must increase: r25_m < r50_m < r75_m < r95_m (got {got})")
        return self


class LogNormalDistance(_Model):
    """Distance from the IPP as a lognormal: ``ln(distance / 1 km) ~ N(mu, sigma^2)``."""

    mu_ln_km: float
    sigma_ln_km: Annotated[float, Field(gt=0, le=5)]


class DistanceRingsPrior(_Model):
    """A lost-person prior as SAR crews state it: IPP plus distance rings (or a lognormal distance).

    ``ipp_x_m``/``ipp_y_m`` are in the area's frame.  The distance from the IPP
    follows ``rings`` (area-uniform within each band; the last 5 % spread
    between r95 and ``r95 + (r95 - r50)``) or ``lognormal``.  ``sector_weights``
    (optional, n >= 2) weight n equal sectors of bearing for a direction of
    travel: sector k is centred on ``k * 360 / n`` deg, bearings measured like
    ``start.heading_deg`` (from +x, east, counter-clockwise).  Mass outside
    the area is dropped before normalising (the planner searches the area).
    """

    kind: Literal["distance_rings"]
    ipp_x_m: float
    ipp_y_m: float
    rings: RingRadii | None = None
    lognormal: LogNormalDistance | None = None
    sector_weights: Annotated[list[float], Field(min_length=2, max_length=360)] | None = None

    @model_validator(mode="after")
    def _one_distance(self) -> DistanceRingsPrior:
        if (self.rings is None) == (self.lognormal is None):
            raise ValueError("give exactly one of 'rings' (r25_m..r95_m) or 'lognormal' (mu_ln_km, sigma_ln_km)")
        if not (math.isfinite(self.ipp_x_m) and math.isfinite(self.ipp_y_m)):
            raise ValueError("ipp_x_m, ipp_y_m: must be finite numbers")
        w = self.sector_weights
        if w is not None:
            if any(not math.isfinite(v) or v < 0 for v in w):
                raise ValueError("sector_weights: every weight must be finite and >= 0")
            if sum(w) <= 0:
                raise ValueError("sector_weights: at least one weight must be > 0")
        return self


BasePrior = Annotated[GaussianMixturePrior | GridPrior | DistanceRingsPrior, Field(discriminator="kind")]


class PriorTerm(_Model):
    """One weighted term of a :class:`SumPrior` (each term is normalised to 1 first)."""

    weight: Annotated[float, Field(gt=0)]
    prior: BasePrior

    @field_validator("weight")
    @classmethod
    def _finite(cls, v: float) -> float:
        if not math.isfinite(v):
            raise ValueError("weight must be a finite number")
        return v


class SumPrior(_Model):
    """Weighted sum of priors: ``sum_k w_k p_k / sum_k w_k`` with each ``p_k`` summing to 1."""

    kind: Literal["sum"]
    terms: Annotated[list[PriorTerm], Field(min_length=1, max_length=32)]


Prior = Annotated[GaussianMixturePrior | GridPrior | DistanceRingsPrior | SumPrior, Field(discriminator="kind")]


def prior_terms(prior: GaussianMixturePrior | GridPrior | DistanceRingsPrior | SumPrior,
                ) -> list[tuple[str, GaussianMixturePrior | GridPrior | DistanceRingsPrior]]:
    """``(field location, base prior)`` of every base prior in ``prior`` (one unless a sum)."""
    if isinstance(prior, SumPrior):
        return [(f"prior.terms[{k}].prior", t.prior) for k, t in enumerate(prior.terms)]
    return [("prior", prior)]


class Obstacle(_Model):
    name: str = "obstacle"
    polygon_m: Annotated[list[tuple[float, float]], Field(min_length=3)]

    @field_validator("polygon_m")
    @classmethod
    def _valid_polygon(cls, v: list[tuple[float, float]]) -> list[tuple[float, float]]:
        if any(not (math.isfinite(x) and math.isfinite(y)) for x, y in v):
            raise ValueError("vertices must be finite numbers")
        poly = Polygon(v)
        if not poly.is_valid or poly.area <= 0:
            raise ValueError("must be a simple polygon with positive area (no self-intersection)")
        return v


class Uav(_Model):
    """Performance of each (identical) UAV, Table 1."""

    speed_m_s: Annotated[float, Field(gt=0)]
    max_bank_deg: Annotated[float, Field(gt=0, lt=80)]
    sensor_radius_m: Annotated[float, Field(gt=0)]
    follower_speed_min_m_s: Annotated[float, Field(gt=0)] | None = None
    follower_speed_max_m_s: Annotated[float, Field(gt=0)] | None = None
    follower_accel_max_m_s2: Annotated[float, Field(gt=0)] = 8.0

    @property
    def min_turn_radius_m(self) -> float:
        """Eq. 15: ``V^2 / (g sqrt(n^2 - 1))`` with load factor ``n = 1 / cos(phi)``."""
        n = 1.0 / math.cos(math.radians(self.max_bank_deg))
        return self.speed_m_s**2 / (GRAVITY_M_S2 * math.sqrt(n * n - 1.0))

    @property
    def speed_range_m_s(self) -> tuple[float, float]:
        """Followers' documented speed range (default 0.5 V .. 1.6 V)."""
        lo = self.follower_speed_min_m_s or 0.5 * self.speed_m_s
        hi = self.follower_speed_max_m_s or 1.6 * self.speed_m_s
        return lo, hi

    @model_validator(mode="after")
    def _range(self) -> Uav:
        lo, hi = self.speed_range_m_s
        if not lo < self.speed_m_s < hi:
            raise ValueError(
                "follower_speed_min_m_s < speed_m_s < follower_speed_max_m_s is required "
                f"(got {lo} < {self.speed_m_s} < {hi})"
            )
        return self


class Formation(_Model):
    """Symmetric leader-follower formation (Eq. 5, Eq. 17).

    ``distance_m`` defaults to ``2 Rs``.  Followers must stay ``>= 2 Rs`` apart,
    i.e. ``2 d sin(psi) >= 2 Rs``: with ``d = 2 Rs`` this is ``psi >= 30 deg``.
    """

    distance_m: Annotated[float, Field(gt=0)] | None = None
    azimuth_min_deg: Annotated[float, Field(gt=0, le=90)] = 30.0
    azimuth_max_deg: Annotated[float, Field(gt=0, le=90)] = 90.0
    initial_azimuth_deg: Annotated[float, Field(gt=0, le=90)] = 90.0
    azimuth_rate_deg_s: Annotated[float, Field(gt=0)] = 2.0


class Pose(_Model):
    x_m: float
    y_m: float
    heading_deg: float = 0.0


class Target(_Model):
    x_m: float
    y_m: float


class AcorSettings(_Model):
    """ACO_R parameters (Tables 3 and 4)."""

    archive_size: Annotated[int, Field(ge=2)] = 50  # K
    new_solutions: Annotated[int, Field(ge=1)] = 20  # H
    xi: Annotated[float, Field(gt=0)] = 0.1
    q: Annotated[float, Field(gt=0)] = 0.1
    heuristic_percent: Annotated[float, Field(ge=0, le=100)] = 10.0  # p
    iterations: Annotated[int, Field(ge=1)] = 30
    # "paper": today's counting (iteration 0 is the archive, an iteration redraws ants until H are
    # feasible, so a run spends 2-2.5x K + H x iterations); "budget": one batch of H per iteration,
    # the run spends exactly max_evaluations (default K + H x iterations).  planner.optim.acor.
    counting: Literal["paper", "budget"] = "paper"
    max_evaluations: Annotated[int, Field(ge=1)] | None = None  # per segment; never exceeded


class PsoSettings(_Model):
    """PSO parameters (Table 5)."""

    swarm_size: Annotated[int, Field(ge=2)] = 80
    iterations: Annotated[int, Field(ge=1)] = 40
    inertia: float = 1.0
    inertia_damping: Annotated[float, Field(gt=0, le=1)] = 0.99
    personal_coeff: float = 1.9
    global_coeff: float = 2.0
    max_evaluations: Annotated[int, Field(ge=1)] | None = None  # per segment (default swarm x iterations)


class Planning(_Model):
    """Segment geometry and cost options (documented in the README)."""

    dt_s: Annotated[float, Field(gt=0, le=1.0)] = 1.0
    waypoint_distance_min_rmin: Annotated[float, Field(gt=0)] = 4.0
    waypoint_distance_max_rmin: Annotated[float, Field(gt=0)] = 6.0
    cost_to_go_weight: Annotated[float, Field(ge=0)] = 1.0
    # L of the tail's soft-min distance (planner.potential); null: the belief-weighted mean distance
    cost_to_go_length_m: Annotated[float, Field(gt=0)] | None = 5000.0
    # open areas: the tail's distance is the mean arrival distance of the best route over this many
    # clusters of the remaining belief (planner.route); 0 (default): the soft-min distance above
    cost_to_go_route_clusters: Annotated[int, Field(ge=0, le=5)] = 0
    # stall detector (planner.stall): recover when the mass fell <= this fraction over this many segments; 0: off
    stall_window_segments: Annotated[int, Field(ge=0, le=100)] = 3
    stall_min_drop_fraction: Annotated[float, Field(ge=0, lt=1)] = 0.02
    # hand over to a sweep of the remaining belief once MTS segments stop beating it (planner.handover)
    sweep_handover: bool = True
    # the first segment also evaluates a deterministic grid over the decision box (planner.candidates.start_grid)
    start_grid: bool = True
    sensor_samples_per_cell: Annotated[int, Field(ge=1, le=16)] | None = None

    @model_validator(mode="after")
    def _order(self) -> Planning:
        if self.waypoint_distance_max_rmin < self.waypoint_distance_min_rmin:
            raise ValueError("waypoint_distance_max_rmin must be >= waypoint_distance_min_rmin")
        return self


class Stop(_Model):
    """Stop condition: N segments, or until detection (needs a target) with a time cap."""

    mode: Literal["segments", "detection"] = "segments"
    segments: Annotated[int, Field(ge=1, le=1000)] = 5
    time_cap_s: Annotated[float, Field(gt=0)] = 7200.0


class Wind(_Model):
    """The air mass the simulated fleet flies in (``mts-gcs demo``'s stub; real vehicles meet their own).

    Pure data, meteorological convention: ``speed_m_s`` blowing *from* ``from_deg`` (0 = from the
    north, 90 = from the east), plus gusts of RMS ``gust_m_s`` per axis
    (:class:`sitl_stub.dynamics.WindField`).  The planner does not use it yet (issue 12: planning
    in wind is open); the demo's stub flies in it unless the demo is given a wind of its own (``--wind-m-s``).
    """

    speed_m_s: Annotated[float, Field(ge=0, le=40)] = 0.0
    from_deg: Annotated[float, Field(ge=-360, le=360)] = 0.0
    gust_m_s: Annotated[float, Field(ge=0, le=20)] = 0.0

    def velocity_m_s(self) -> tuple[float, float]:
        """The mean wind's velocity (east, north), m/s: where the air moves *to*.

        >>> [round(c, 6) + 0.0 for c in Wind(speed_m_s=5.0, from_deg=270.0).velocity_m_s()]
        [5.0, 0.0]
        """
        a = math.radians(self.from_deg)
        return -self.speed_m_s * math.sin(a), -self.speed_m_s * math.cos(a)


class GeoOriginSpec(_Model):
    """WGS84 point of the local frame's ``(0, 0)`` (the area's south-west corner); converted by ``gcs.geo``."""

    lat_deg: Annotated[float, Field(ge=-90, le=90)]
    lon_deg: Annotated[float, Field(ge=-180, le=180)]
    alt_m: float = 0.0


class Geo(_Model):
    """Where the scenario is on Earth: pure data, so plans and runs carry their origin (no I/O here)."""

    origin: GeoOriginSpec
    projection: Literal["aeqd"] = "aeqd"  # azimuthal equidistant on WGS84 centred on the origin
    area_polygon_lonlat: list[tuple[float, float]] | None = None  # the drawn area, when given in lon/lat


class Scenario(_Model):
    name: str
    description: str = ""
    geo: Geo | None = None
    area: Area
    prior: Prior
    obstacles: list[Obstacle] = []
    uav: Uav
    formation: Formation = Formation()
    start: Pose
    target: Target | None = None
    acor: AcorSettings = AcorSettings()
    pso: PsoSettings = PsoSettings()
    planning: Planning = Planning()
    stop: Stop = Stop()
    wind: Wind | None = None

    @property
    def formation_distance_m(self) -> float:
        return self.formation.distance_m or 2.0 * self.uav.sensor_radius_m

    @model_validator(mode="after")
    def _cross_checks(self) -> Scenario:
        if self.wind is not None and (self.wind.speed_m_s or self.wind.gust_m_s):
            w = design_wind_m_s(self.wind.speed_m_s, self.wind.gust_m_s)
            lo, hi = self.uav.speed_range_m_s
            try:  # the planner's ground-frame limits in that wind (planner/wind.py) must exist
                ground_turn_radius_m(self.uav.min_turn_radius_m, self.uav.speed_m_s, w)
                ground_speed_range_m_s(lo, hi, w, self.uav.speed_m_s)
            except ValueError as exc:
                raise ValueError(f"wind.speed_m_s + wind.gust_m_s = {w:g} m/s: too strong for uav.speed_m_s "
                                 f"{self.uav.speed_m_s:g} ({exc})") from None
        f, rs = self.formation, self.uav.sensor_radius_m
        d = self.formation_distance_m
        if f.azimuth_min_deg > f.azimuth_max_deg:
            raise ValueError("formation.azimuth_min_deg must be <= formation.azimuth_max_deg")
        # Eq. 17: followers at least 2 Rs apart -> 2 d sin(psi_min) >= 2 Rs.
        if 2.0 * d * math.sin(math.radians(f.azimuth_min_deg)) < 2.0 * rs - 1e-6:
            need = math.degrees(math.asin(min(1.0, rs / d)))
            raise ValueError(
                f"formation.azimuth_min_deg: {f.azimuth_min_deg} deg puts the followers closer than "
                f"2 Rs = {2 * rs:g} m (Eq. 17); it must be >= {need:.1f} deg"
            )
        if not f.azimuth_min_deg <= f.initial_azimuth_deg <= f.azimuth_max_deg:
            raise ValueError(
                "formation.initial_azimuth_deg must lie within [azimuth_min_deg, azimuth_max_deg]"
            )
        a = self.area
        for loc, pr in prior_terms(self.prior):
            if isinstance(pr, GridPrior) and pr.values is not None:
                rows = pr.values
                if len(rows) != self.area.ny or any(len(r) != self.area.nx for r in rows):
                    widths = sorted({len(r) for r in rows})
                    cols = f"{widths[0]}" if len(widths) == 1 else f"{widths[0]}-{widths[-1]}" if widths else "0"
                    raise ValueError(
                        f"{loc}.values: grid of {len(rows)} rows of {cols} values does not match area "
                        f"(ny={self.area.ny} rows of nx={self.area.nx} values)"
                    )
            if isinstance(pr, GridPrior) and pr.values is None and loc != "prior":
                raise ValueError(f"{loc}.path: a grid inside a sum must give 'values' (paths are not loaded there)")
            if isinstance(pr, DistanceRingsPrior) and not (
                0 <= pr.ipp_x_m <= a.width_m and 0 <= pr.ipp_y_m <= a.height_m
            ):
                raise ValueError(
                    f"{loc}.ipp_x_m/ipp_y_m: the IPP ({pr.ipp_x_m:g}, {pr.ipp_y_m:g}) must lie inside the "
                    f"search area [0, {a.width_m:g}] x [0, {a.height_m:g}] m"
                )
        if not a.contains(self.start.x_m, self.start.y_m):
            raise ValueError("start: the leader's start must lie inside the search area"
                             + (" (area.polygon_m)" if a.polygon_m is not None else ""))
        p = Point(self.start.x_m, self.start.y_m)
        for i, ob in enumerate(self.obstacles):
            if Polygon(ob.polygon_m).buffer(rs).covers(p):
                raise ValueError(
                    f"start: lies inside obstacles[{i}] ('{ob.name}') or its confidence area (grown by Rs)"
                )
        if self.stop.mode == "detection" and self.target is None:
            raise ValueError("stop.mode: 'detection' needs a target")
        if self.target is not None and not a.contains(self.target.x_m, self.target.y_m):
            raise ValueError("target: must lie inside the search area"
                             + (" (area.polygon_m)" if a.polygon_m is not None else ""))
        return self


def minimal_scenario_dict() -> dict[str, object]:
    """A small valid scenario as a dict (used in docs and tests)."""
    return {
        "name": "minimal",
        "area": {"width_m": 20000, "height_m": 20000, "nx": 40, "ny": 40},
        "prior": {"kind": "gaussian_mixture", "components": [{"a": 15, "b": 15, "c": 1, "d": 0.7}]},
        "uav": {"speed_m_s": 57, "max_bank_deg": 33, "sensor_radius_m": 250},
        "start": {"x_m": 2000, "y_m": 2000, "heading_deg": 45},
    }
