"""Reading scenario files: JSON -> validated :class:`planner.scenario.Scenario`.

Every problem is reported as one :class:`ScenarioError` whose message names the
file and the field (``uav.speed_m_s: Input should be greater than 0``).  Fields
given in lon/lat (``area.polygon_lonlat``, ``start.lat_deg``, ...) are converted
to local metres first (:mod:`gcs.geo.scenario_lonlat`), so the validated
scenario carries its ``geo.origin``; a ``{"kind": "raster"}`` prior (GeoTIFF, or
CSV/PNG with lon/lat bounds; also as a term of a ``sum``) is resampled onto the
grid (:mod:`gcs.geo.raster_prior`).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import ValidationError

from gcs.geo.scenario_lonlat import LonLatError, lonlat_to_local
from planner.scenario import Scenario


class ScenarioError(ValueError):
    """A scenario file that cannot be used; the message names the field."""


def _format_validation_error(err: ValidationError) -> str:
    lines = []
    for e in err.errors():
        tags = ("gaussian_mixture", "grid", "distance_rings", "sum")
        loc = ".".join(str(p) for p in e["loc"] if not (isinstance(p, str) and p in tags))
        msg = e["msg"].removeprefix("Value error, ")
        inp = e.get("input")
        got = f" (got {inp!r})" if inp is not None and not isinstance(inp, dict | list) else ""
        lines.append(f"{loc}: {msg}{got}" if loc else msg)
    return "; ".join(lines)


def parse_scenario(data: Any, base_dir: Path | None = None, source: str = "scenario") -> Scenario:
    """Validate a scenario dict; a grid prior given by ``path`` is loaded from ``base_dir``."""
    if not isinstance(data, dict):
        raise ScenarioError(f"{source}: expected a JSON object at the top level")
    try:
        data = lonlat_to_local(data)  # lon/lat fields -> metres, with the origin in geo (gcs.geo)
    except LonLatError as exc:
        raise ScenarioError(f"{source}: {exc}") from None
    data = _raster_prior(data, base_dir, source)
    prior = data.get("prior")
    if isinstance(prior, dict) and prior.get("kind") == "grid" and isinstance(prior.get("path"), str):
        p = Path(prior["path"])
        if not p.is_absolute() and base_dir is not None:
            p = base_dir / p
        try:
            arr = np.load(p, allow_pickle=False)
        except FileNotFoundError:
            raise ScenarioError(f"{source}: prior.path: file not found: {p}") from None
        except (ValueError, OSError) as exc:
            raise ScenarioError(f"{source}: prior.path: not a readable .npy array ({exc})") from None
        if arr.ndim != 2:
            raise ScenarioError(f"{source}: prior.path: expected a 2-D array (ny, nx), got shape {arr.shape}")
        data = {**data, "prior": {"kind": "grid", "values": np.asarray(arr, dtype=float).tolist()}}
    try:
        return Scenario.model_validate(data)
    except ValidationError as err:
        raise ScenarioError(f"{source}: {_format_validation_error(err)}") from None


def _raster_prior(data: dict[str, Any], base_dir: Path | None, source: str) -> dict[str, Any]:
    """Every ``{"kind": "raster"}`` prior (top level or a ``sum`` term) resampled onto the grid (gcs.geo)."""
    prior = data.get("prior")
    if not isinstance(prior, dict):
        return data
    terms = prior.get("terms") if prior.get("kind") == "sum" else None
    if isinstance(terms, list):
        found = [(f"prior.terms[{k}].prior", t["prior"]) for k, t in enumerate(terms)
                 if isinstance(t, dict) and isinstance(t.get("prior"), dict) and t["prior"].get("kind") == "raster"]
    else:
        found = [("prior", prior)] if prior.get("kind") == "raster" else []
    if not found:
        return data
    from gcs.geo.local_frame import GeoOrigin
    from gcs.geo.raster_prior import RasterError, raster_prior_values

    geo = data.get("geo")
    o = geo.get("origin") if isinstance(geo, dict) else None
    if not isinstance(o, dict):
        raise ScenarioError(f"{source}: geo.origin: a raster prior needs the scenario's WGS84 origin")
    area = data.get("area")
    if not (isinstance(area, dict) and all(k in area for k in ("width_m", "height_m", "nx", "ny"))):
        raise ScenarioError(f"{source}: area: a raster prior needs width_m, height_m, nx and ny")
    grids: dict[str, dict[str, Any]] = {}
    try:
        origin = GeoOrigin(o["lat_deg"], o["lon_deg"], o.get("alt_m", 0.0))
        for where, raster in found:
            grids[where] = {"kind": "grid", "values": raster_prior_values(raster, area, origin, base_dir, where)}
    except (RasterError, ValueError, TypeError, KeyError) as exc:
        raise ScenarioError(f"{source}: {exc}") from None
    if terms is None:
        return {**data, "prior": grids["prior"]}
    new_terms = [{**t, "prior": grids[f"prior.terms[{k}].prior"]} if f"prior.terms[{k}].prior" in grids else t
                 for k, t in enumerate(terms)]
    return {**data, "prior": {**prior, "terms": new_terms}}


def load_scenario(path: str | Path) -> Scenario:
    """Load and validate a scenario JSON file."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ScenarioError(f"{p}: file not found") from None
    except OSError as exc:
        raise ScenarioError(f"{p}: cannot read ({exc.strerror})") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ScenarioError(f"{p}: invalid JSON at line {exc.lineno} column {exc.colno}: {exc.msg}") from None
    return parse_scenario(data, p.parent, str(p))


def scenario_json_schema() -> dict[str, Any]:
    """JSON Schema of scenario files."""
    return Scenario.model_json_schema()
