"""``/scenarios``: list, get, map, upload (create) and validate scenario files."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Body, status

from web.deps import CommandAuth, ReadAuth, ServiceDep
from web.records import ScenarioEntry, slug
from web.schemas import ScenarioDetail, ScenarioMap, ScenarioPublic, ScenariosPublic, ScenarioValid

router = APIRouter(prefix="/scenarios", tags=["scenarios"])

ScenarioBody = Annotated[dict[str, Any], Body(description="a scenario JSON object (schemas/scenario.schema.json); "
                                                        "its cross-field rules and the resource budget (web.budget) "
                                                        "are checked after the schema: 422 names the field")]


def _public(e: ScenarioEntry) -> ScenarioPublic:
    sc = e.scenario
    a = sc.area
    return ScenarioPublic(id=e.id, name=sc.name, description=sc.description, source=e.source,  # type: ignore[arg-type]
                          stop_mode=sc.stop.mode, has_target=sc.target is not None,
                          area={"width_m": a.width_m, "height_m": a.height_m, "nx": a.nx, "ny": a.ny})  # type: ignore[arg-type]


def _detail(e: ScenarioEntry) -> ScenarioDetail:
    return ScenarioDetail(**_public(e).model_dump(), scenario=e.scenario.model_dump(mode="json"))


@router.get("", response_model=ScenariosPublic)
def list_scenarios(service: ServiceDep) -> ScenariosPublic:
    return ScenariosPublic(scenarios=[_public(e) for e in service.list_scenarios()])


@router.post("", status_code=status.HTTP_201_CREATED, response_model=ScenarioDetail, dependencies=[CommandAuth])
def create_scenario(service: ServiceDep, data: ScenarioBody) -> ScenarioDetail:
    """Validate and register an uploaded scenario (422 names the bad field, 409 if the id exists)."""
    return _detail(service.add_scenario(data))


@router.post("/validate", response_model=ScenarioValid, dependencies=[CommandAuth])
def validate_scenario(service: ServiceDep, data: ScenarioBody) -> ScenarioValid:
    """Validate a scenario without registering it."""
    sc = service.validate_scenario(data)
    return ScenarioValid(valid=True, id=slug(sc.name), name=sc.name)


@router.get("/{scenario_id}", response_model=ScenarioDetail, dependencies=[ReadAuth])
def get_scenario(service: ServiceDep, scenario_id: str) -> ScenarioDetail:
    return _detail(service.scenario(scenario_id))


@router.get("/{scenario_id}/map", response_model=ScenarioMap, dependencies=[ReadAuth])
def get_scenario_map(service: ServiceDep, scenario_id: str) -> dict[str, Any]:
    """Area, geofence, obstacles and their grown confidence areas, start pose and prior belief."""
    return service.scenario_map(scenario_id)
