"""Which WGS84 origin a command uses: the one its data carries, checked against a flag.

A mission in local metres means nothing without the point its ``(0, 0)`` stands
for.  Scenarios and plans carry it in their ``geo`` block; ``--origin`` may
repeat it but never silently replace it, and nothing falls back to a default
point on some continent.  Every refusal is one line naming where the origin was
looked for.

Examples
--------
>>> o = GeoOrigin(-35.36, 149.16, 584.0)
>>> resolve_origin(o, None, "plan.json") == o
True
>>> resolve_origin(None, None, "plan.json")
Traceback (most recent call last):
...
gcs.geo.origin.OriginError: origin: plan.json has no geo.origin and no --origin LAT,LON,ALT was given (no default)
"""

from __future__ import annotations

import math
from typing import Any

from pyproj import Geod

from gcs.geo.local_frame import GeoOrigin
from planner.scenario import Geo, GeoOriginSpec, Scenario

__all__ = ["ORIGIN_TOLERANCE_M", "OriginError", "origin_from_dict", "origin_of", "resolve_origin", "with_origin"]

#: ``--origin`` and the data's origin agree if they are this close (horizontally and in altitude)
ORIGIN_TOLERANCE_M = 0.5

_GEOD = Geod(ellps="WGS84")


class OriginError(ValueError):
    """No origin, or two that disagree; the message is one line."""


def origin_of(scenario: Scenario) -> GeoOrigin | None:
    """The scenario's ``geo.origin`` as a :class:`GeoOrigin`, or ``None``."""
    if scenario.geo is None:
        return None
    o = scenario.geo.origin
    return GeoOrigin(o.lat_deg, o.lon_deg, o.alt_m)


def origin_from_dict(scenario: Any, where: str) -> GeoOrigin | None:
    """The origin in a scenario dict (a plan's echo, a run's ``scenario.json``), or ``None``."""
    if not isinstance(scenario, dict) or scenario.get("geo") is None:
        return None
    geo = scenario["geo"]
    try:
        o = geo["origin"]
        return GeoOrigin(o["lat_deg"], o["lon_deg"], o.get("alt_m", 0.0))
    except (TypeError, KeyError, ValueError) as exc:
        raise OriginError(f"{where}: geo.origin: expected lat_deg, lon_deg, alt_m ({exc})") from None


def separation_m(a: GeoOrigin, b: GeoOrigin) -> float:
    """Horizontal geodesic distance between two origins (metres)."""
    return float(_GEOD.inv(a.lon_deg, a.lat_deg, b.lon_deg, b.lat_deg)[2])


def resolve_origin(from_data: GeoOrigin | None, from_flag: GeoOrigin | None, where: str) -> GeoOrigin:
    """The origin to use: the data's, the flag's, or both when they agree.

    Raises
    ------
    OriginError
        When neither gives one, or both do and they differ by more than
        :data:`ORIGIN_TOLERANCE_M` horizontally or in altitude.
    """
    if from_data is None and from_flag is None:
        raise OriginError(f"origin: {where} has no geo.origin and no --origin LAT,LON,ALT was given "
                          "(no default)")
    if from_data is None:
        assert from_flag is not None
        return from_flag
    if from_flag is None:
        return from_data
    d = separation_m(from_data, from_flag)
    dz = abs(from_data.alt_m - from_flag.alt_m)
    if d > ORIGIN_TOLERANCE_M or dz > ORIGIN_TOLERANCE_M or not math.isfinite(d):
        raise OriginError(
            f"--origin: {from_flag.lat_deg:.7f},{from_flag.lon_deg:.7f},{from_flag.alt_m:g} conflicts with "
            f"{where}'s geo.origin {from_data.lat_deg:.7f},{from_data.lon_deg:.7f},{from_data.alt_m:g} "
            f"({d:.1f} m apart, {dz:.1f} m in altitude); drop --origin or fix the file")
    return from_data


def with_origin(scenario: Scenario, origin: GeoOrigin) -> Scenario:
    """``scenario`` carrying ``origin`` (so its run directory records where it flew)."""
    spec = GeoOriginSpec(lat_deg=origin.lat_deg, lon_deg=origin.lon_deg, alt_m=origin.alt_m)
    geo = Geo(origin=spec) if scenario.geo is None else scenario.geo.model_copy(update={"origin": spec})
    return scenario.model_copy(update={"geo": geo})
