"""The scenario store of the run service: shipped and uploaded scenarios, their map view and prior.

A mixin of :class:`web.service.RunService` (it uses the service's lock, events and fleet).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import shapely
from pydantic import ValidationError
from shapely.geometry import Polygon

from planner.belief import prior_cells
from planner.scenario import Scenario
from web import budget
from web.errors import Conflict, Invalid, NotFound
from web.geo_view import display_fit
from web.records import (
    ScenarioEntry,
    json_safe,
    slug,
    validation_errors,
)


class ScenarioStore:
    """Scenarios by id, their validation (422 naming the field) and cached map views."""

    # ------------------------------------------------------------------ scenarios
    def scenario(self, scenario_id: str) -> ScenarioEntry:
        with self.lock:
            entry = self.scenarios.get(scenario_id)
        if entry is None:
            raise NotFound(f"scenario {scenario_id!r} not found (known: {', '.join(sorted(self.scenarios))})")
        return entry

    def list_scenarios(self) -> list[ScenarioEntry]:
        with self.lock:
            return list(self.scenarios.values())

    @staticmethod
    def validate_scenario(data: Any) -> Scenario:
        """Validate an uploaded scenario; :class:`Invalid` names the field."""
        if not isinstance(data, dict):
            raise Invalid([(("body",), "expected a JSON object (a scenario)")])
        prior = data.get("prior")
        if isinstance(prior, dict) and "path" in prior:
            raise Invalid([(("body", "prior", "path"),
                            "not allowed in an uploaded scenario; give the grid as 'values'")])
        budget.check_raw(data)  # list lengths validation itself would spend time on
        try:
            sc = Scenario.model_validate(data)
        except ValidationError as err:
            raise validation_errors(err) from None
        except (ValueError, TypeError, ArithmeticError) as exc:  # e.g. a shapely error on odd polygons
            raise Invalid([(("body",), f"cannot be used: {exc}")]) from None
        budget.check(sc)  # before any work on it: cells x samples, optimiser work, prior cost...
        return sc

    def add_scenario(self, data: Any) -> ScenarioEntry:
        sc = self.validate_scenario(data)
        sid = slug(sc.name)
        with self.lock:
            if sid in self.scenarios:
                raise Conflict(f"scenario id {sid!r} exists; give the scenario another name")
            if sum(e.source == "uploaded" for e in self.scenarios.values()) >= self.settings.max_uploaded_scenarios:
                raise Conflict(f"already {self.settings.max_uploaded_scenarios} uploaded scenarios")
            entry = ScenarioEntry(sid, sc, "uploaded")
            self.scenarios[sid] = entry
        self.emit("scenario", f"scenario {sid!r} uploaded")
        return entry

    def register(self, scenario: Scenario, source: str = "shipped") -> ScenarioEntry:
        """Add an already validated scenario (``mts-gcs demo``'s); an existing id is replaced."""
        sid = slug(scenario.name)
        entry = ScenarioEntry(sid, scenario, source)
        with self.lock:
            self.scenarios[sid] = entry
            self._map_cache.pop(sid, None)
        return entry

    def scenario_map(self, scenario_id: str) -> dict[str, Any]:
        """Area, obstacles, grown confidence areas, start and prior of a scenario (cached)."""
        entry = self.scenario(scenario_id)
        cached = self._map_cache.get(scenario_id)
        if cached is not None:
            return cached
        sc = entry.scenario
        rs = sc.uav.sensor_radius_m
        grown = []
        for ob in sc.obstacles:
            g = Polygon(ob.polygon_m).buffer(rs, quad_segs=8)
            g = shapely.simplify(g, 5.0)
            if isinstance(g, Polygon):
                grown.append([[round(float(x), 1), round(float(y), 1)] for x, y in g.exterior.coords[:-1]])
        cells = prior_cells(sc)
        out = {
            "id": scenario_id, "name": sc.name, "width_m": sc.area.width_m, "height_m": sc.area.height_m,
            "nx": sc.area.nx, "ny": sc.area.ny, "sensor_radius_m": rs,
            "formation_distance_m": sc.formation_distance_m,
            "obstacles": [{"name": ob.name, "polygon_m": [list(p) for p in ob.polygon_m]} for ob in sc.obstacles],
            "grown_obstacles_m": grown,
            "geofence_m": ([list(p) for p in sc.area.polygon_m] if sc.area.polygon_m is not None else
                           [[0.0, 0.0], [sc.area.width_m, 0.0], [sc.area.width_m, sc.area.height_m],
                            [0.0, sc.area.height_m]]),
            "start": sc.start.model_dump(),
            "prior": self._belief_dict(cells, sc, "prior", scenario_id, None, float(cells.max())),
            "geo": self._geo_view(sc),
        }
        safe: dict[str, Any] = json_safe(out)
        self._map_cache[scenario_id] = safe
        return safe

    def _geo_view(self, sc: Scenario) -> dict[str, Any] | None:
        """The map's local -> lat/lon transform, or ``None`` when the fleet cannot place the scenario."""
        try:
            origin = self.fleet.origin_for(sc)
        except ValueError:
            return None  # real vehicles and no origin: the panel shows metres, a run start is refused
        return display_fit(origin, sc.area.width_m, sc.area.height_m)

    @staticmethod
    def _belief_dict(cells: np.ndarray, sc: Scenario, source: str, scenario_id: str, run_id: str | None,
                     scale: float) -> dict[str, Any]:
        return {
            "source": source, "scenario_id": scenario_id, "run_id": run_id, "nx": sc.area.nx, "ny": sc.area.ny,
            "width_m": sc.area.width_m, "height_m": sc.area.height_m,
            "cells": np.round(cells, 7).tolist(), "mass": float(cells.sum()), "scale": scale,
        }

    # ------------------------------------------------------------------ belief
    def belief(self, scenario_id: str | None = None) -> dict[str, Any]:
        if scenario_id is not None:
            prior = dict(self.scenario_map(scenario_id)["prior"])
            prior["mass_history"] = []
            prior["version"] = 0
            return prior
        b = self.belief_public
        if b is None:
            raise NotFound("no run has been started; give ?scenario_id= for a scenario's prior")
        return {**b, "mass_history": list(self.mass_history), "version": self.belief_version}

