"""Every number of an uploaded scenario is bounded before work starts (422 naming the field and the limit).

The refusals are checked in-process (fast, one per bound), then against a real
``mts-gcs serve`` whose RSS is sampled while it is sent every refused scenario
and one at the budget's edge (uploaded, mapped, planned): it stays under 500 MB.
A planning job past its CPU limit is stopped and ends with "cpu limit".
"""

from __future__ import annotations

import copy
import json
import re
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

import httpx
import psutil
import pytest
from fastapi.testclient import TestClient
from webtest_helpers import ServeProcess, make_client, post_chunked, small_scenario, wait_for

from web import budget

ROOT = Path(__file__).resolve().parents[2]
RSS_LIMIT_B = 500 * 1024 * 1024


def _set(path: str, value: Any) -> Callable[[dict[str, Any]], None]:
    def apply(d: dict[str, Any]) -> None:
        *head, last = path.split(".")
        for k in head:
            d = d.setdefault(k, {})
        d[last] = value
    return apply


def _components(n: int) -> Callable[[dict[str, Any]], None]:
    return _set("prior", {"kind": "gaussian_mixture",
                          "components": [{"a": 1 + i % 40, "b": 1 + i % 37, "c": 1.0, "d": 1.0} for i in range(n)]})


def _obstacles(n: int, vertices: int = 4) -> Callable[[dict[str, Any]], None]:
    import math

    def ring(cx: float, cy: float) -> list[list[float]]:
        return [[cx + 50 * math.cos(2 * math.pi * k / vertices), cy + 50 * math.sin(2 * math.pi * k / vertices)]
                for k in range(vertices)]
    return _set("obstacles", [{"polygon_m": ring(15000.0 + 0.1 * i, 15000.0)} for i in range(n)])


def _all(*fs: Callable[[dict[str, Any]], None]) -> Callable[[dict[str, Any]], None]:
    def apply(d: dict[str, Any]) -> None:
        for f in fs:
            f(d)
    return apply


# (what, change, field location, limit constant)
BOUNDS: list[tuple[str, Callable[[dict[str, Any]], None], str, str]] = [
    ("100 km area with Rs 40 m", _all(_set("area.width_m", 100_000), _set("area.height_m", 100_000),
                                      _set("uav.sensor_radius_m", 40), _set("formation.distance_m", 200),
                                      _set("formation.azimuth_min_deg", 30)),
     "uav.sensor_radius_m", "MAX_BELIEF_SAMPLES"),
    ("area side 200 km", _set("area.width_m", 200_000), "area.width_m", "MAX_SIDE_M"),
    ("2000 x 2000 cells", _all(_set("area.nx", 2000), _set("area.ny", 2000)), "area.nx", "MAX_CELLS"),
    ("acor.iterations 1e9", _set("acor.iterations", 10**9), "acor.iterations", "MAX_ITERATIONS"),
    ("acor.archive_size 1e7", _set("acor.archive_size", 10**7), "acor.archive_size", "MAX_ACOR_ARCHIVE"),
    ("acor.new_solutions 1e6", _set("acor.new_solutions", 10**6), "acor.new_solutions", "MAX_ACOR_NEW"),
    ("archive x iterations", _all(_set("acor.archive_size", 1000), _set("acor.iterations", 1000)),
     "acor.iterations", "MAX_OPTIMISER_WORK"),
    ("acor.max_evaluations 1e9", _set("acor.max_evaluations", 10**9), "acor.max_evaluations", "MAX_OPTIMISER_WORK"),
    ("pso.max_evaluations 1e9", _set("pso.max_evaluations", 10**9), "pso.max_evaluations", "MAX_OPTIMISER_WORK"),
    ("pso.swarm_size 1e7", _set("pso.swarm_size", 10**7), "pso.swarm_size", "MAX_PSO_SWARM"),
    ("pso.iterations 1e9", _set("pso.iterations", 10**9), "pso.iterations", "MAX_ITERATIONS"),
    ("swarm x iterations", _all(_set("pso.swarm_size", 2000), _set("pso.iterations", 2000)),
     "pso.iterations", "MAX_OPTIMISER_WORK"),
    ("segments x evaluations", _all(_set("stop.segments", 1000), _set("acor.new_solutions", 100),
                                    _set("acor.iterations", 100)), "stop.segments", "MAX_PLAN_EVALUATIONS"),
    ("time_cap_s 1e12", _set("stop.time_cap_s", 1e12), "stop.time_cap_s", "MAX_TIME_CAP_S"),
    ("dt_s 1 ms", _set("planning.dt_s", 0.001), "planning.dt_s", "MIN_DT_S"),
    ("time_cap_s / dt_s", _all(_set("stop.time_cap_s", 80_000), _set("planning.dt_s", 0.1)),
     "stop.time_cap_s", "MAX_MISSION_SAMPLES"),
    ("bank 0.01 deg: legs of 10^5 km", _set("uav.max_bank_deg", 0.01), "planning.waypoint_distance_max_rmin",
     "MAX_LEG_SAMPLES"),
    ("cost-to-go 10^6 km", _set("planning.cost_to_go_length_m", 1e9), "planning.cost_to_go_length_m",
     "MAX_COST_TO_GO_LENGTH_M"),
    ("formation 10^6 km", _set("formation.distance_m", 1e9), "formation.distance_m", "MAX_FORMATION_DISTANCE_M"),
    ("5000-component prior", _components(5000), "prior.components", "MAX_PRIOR_COMPONENTS"),
    ("components x cells", _all(_components(600), _set("area.nx", 100), _set("area.ny", 100)),
     "prior.components", "MAX_PRIOR_COMPONENT_CELLS"),
    ("101 obstacles", _obstacles(101), "obstacles", "MAX_OBSTACLES"),
    ("an obstacle of 1001 vertices", _obstacles(1, 1001), "obstacles.0.polygon_m", "MAX_OBSTACLE_VERTICES"),
    ("10 obstacles of 600 vertices", _obstacles(10, 600), "obstacles", "MAX_TOTAL_VERTICES"),
]


def _scenario(change: Callable[[dict[str, Any]], None], name: str = "bound") -> dict[str, Any]:
    d = copy.deepcopy(small_scenario(name))
    change(d)
    return d


@pytest.fixture(scope="module")
def client(tmp_path_factory: pytest.TempPathFactory) -> Any:
    with make_client(tmp_path_factory.mktemp("b")) as c:
        yield c


@pytest.mark.parametrize(("what", "change", "loc", "limit"), BOUNDS, ids=[b[0] for b in BOUNDS])
def test_each_resource_bound_is_refused_with_422_naming_the_field_and_the_limit(
        client: TestClient, what: str, change: Callable[[dict[str, Any]], None], loc: str, limit: str) -> None:
    r = client.post("/scenarios/validate", json=_scenario(change))
    assert r.status_code == 422, (what, r.status_code, r.text[:300])
    (err,) = r.json()["detail"]
    assert ".".join(str(p) for p in err["loc"]) == "body." + loc, (what, err)
    value = getattr(budget, limit)
    assert f"limit {value:g}" in err["msg"] if isinstance(value, float) else f"limit {value}" in err["msg"], err
    assert f"({limit})" in err["msg"], err


def test_shipped_scenarios_are_within_every_budget(client: TestClient) -> None:
    for p in sorted((ROOT / "scenarios").glob("*.json")):
        d = json.loads(p.read_text())
        r = client.post("/scenarios/validate", json=d)
        assert r.status_code == 200, (p.name, r.text[:300])


def _edge_scenario() -> dict[str, Any]:
    """At the budget's edge: 250 000 cells, 20 components (5 M component-cells), 1 M belief samples."""
    d = _scenario(_all(_set("area.nx", 500), _set("area.ny", 500), _components(20)), "edge")
    d["prior"]["components"] = [{"a": 100 + 15 * i, "b": 250, "c": 400.0, "d": 1.0} for i in range(20)]
    d["planning"] = {"sensor_samples_per_cell": 2}
    return d


def test_server_rss_stays_under_500_mb_while_refusing_every_bound_and_serving_the_edge(tmp_path: Path) -> None:
    with ServeProcess(tmp_path / "runs") as s:
        proc = psutil.Process(s.pid)
        peak = [proc.memory_info().rss]
        done = threading.Event()

        def sample() -> None:
            while not done.wait(0.02):
                try:
                    peak[0] = max(peak[0], proc.memory_info().rss)
                except psutil.Error:
                    return

        t = threading.Thread(target=sample, daemon=True)
        t.start()
        try:
            with httpx.Client(base_url=s.url, timeout=120.0) as c:
                for what, change, loc, _ in BOUNDS:
                    r = c.post("/scenarios", json=_scenario(change, "bound " + what))
                    assert r.status_code == 422, (what, r.text[:300])
                    assert r.json()["detail"][0]["loc"] == ["body", *(int(p) if p.isdigit() else p
                                                                      for p in loc.split("."))]
                r = c.post("/scenarios", json=_edge_scenario())
                assert r.status_code == 201, r.text[:300]
                sid = r.json()["id"]
                m = c.get(f"/scenarios/{sid}/map")
                assert m.status_code == 200 and m.json()["nx"] == 500
                assert c.get("/belief", params={"scenario_id": sid}).status_code == 200
            st, got, sent = post_chunked(s.port, 50_000_000)  # the default limit: 8 MB
            assert st == 413 and b"expected at most 8000000 bytes" in got, (st, got[-300:])
            cut = re.search(rb"cut off at (\d+)", got)
            # the server stops reading within one receive block past 8 MB (how much one block holds depends on
            # how fast the client filled the socket: bounded by 1 MiB here, whatever the machine's load)
            assert cut is not None and int(cut.group(1)) < 8_000_000 + 1_048_576, got[-300:]
            assert sent < 50_000_000  # (what the client had sent includes socket buffers)
        finally:
            done.set()
            t.join(5)
    print(f"mts-gcs serve RSS peak: {peak[0] / 2**20:.0f} MB")
    assert peak[0] < RSS_LIMIT_B, f"server RSS peaked at {peak[0] / 2**20:.0f} MB"


def test_a_plan_past_its_cpu_limit_is_stopped_and_ends_with_cpu_limit(tmp_path: Path) -> None:
    d = json.loads((ROOT / "scenarios" / "scenario-2.json").read_text())
    d["name"] = "cpu hog"
    d["stop"] = {"mode": "segments", "segments": 200, "time_cap_s": 36_000}
    d["acor"] = {"archive_size": 200, "new_solutions": 100, "iterations": 200}  # ~ 20 000 evaluations a segment
    with make_client(tmp_path, plan_cpu_limit_s=1.0) as c:
        r = c.post("/scenarios", json=d)
        assert r.status_code == 201, r.text[:300]
        r = c.post("/plans", json={"scenario_id": r.json()["id"], "optimizer": "acor", "seed": 1})
        assert r.status_code == 202
        pid = r.json()["id"]
        job = wait_for(lambda: (j := c.get(f"/plans/{pid}").json())["status"] in ("done", "failed") and j, 240.0,
                       "the plan to stop")
    assert job["status"] == "failed" and job["error"].startswith("cpu limit"), job["error"]
