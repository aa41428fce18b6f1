"""REST API through the app (httpx TestClient): every endpoint, good and bad input, no 500."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from webtest_helpers import make_client, plan_small, small_scenario, wait_for

from gcs.files.plan import PlanFile


def _detail_locs(r) -> list[list]:
    return [d["loc"] for d in r.json()["detail"]]


# ---------------------------------------------------------------- config, static


def test_config_reports_the_sitl_fleet_and_no_auth(client: TestClient) -> None:
    r = client.get("/config")
    assert r.status_code == 200
    body = r.json()
    assert body["auth_required"] is False
    assert body["fleet"]["kind"] == "sitl" and body["fleet"]["speedup"] == 50.0
    assert body["vehicles"] == ["leader", "follower_1", "follower_2"]
    assert body["live_hz"] >= 5


def test_panel_and_its_assets_are_served_without_any_cdn(client: TestClient) -> None:
    html = client.get("/").text
    assert "<div id=\"map\"" in html and "/static/app.js" in html
    # Leaflet is vendored (web/static/vendor/leaflet, from npm), never a CDN
    for asset in ("/static/app.js", "/static/map.js", "/static/style.css", "/static/vendor/leaflet/leaflet.js",
                  "/static/vendor/leaflet/leaflet.css"):
        r = client.get(asset)
        assert r.status_code == 200 and len(r.text) > 1000, asset
    assert "Leaflet 1.9.4" in client.get("/static/vendor/leaflet/leaflet.js").text[:200]
    # nothing is fetched from elsewhere (the SVG namespace URI is not a fetch)
    assert not re.search(r"""(src|href)\s*=\s*["']?(https?:)?//""", html)
    for js in ("/static/app.js", "/static/map.js"):
        assert not re.search(r"""(fetch|WebSocket|import)\(\s*["'`]https?://""", client.get(js).text)
    assert client.get("/openapi.json").json()["info"]["title"] == "mts-gcs"


# ---------------------------------------------------------------- scenarios


def test_shipped_scenarios_are_listed_and_fetched_by_id(client: TestClient) -> None:
    ids = {s["id"]: s for s in client.get("/scenarios").json()["scenarios"]}
    assert {"scenario-1", "scenario-2"} <= set(ids)
    assert ids["scenario-2"]["stop_mode"] == "detection" and ids["scenario-2"]["has_target"]
    r = client.get("/scenarios/scenario-2")
    assert r.status_code == 200
    assert r.json()["scenario"]["uav"]["speed_m_s"] == 57
    assert r.json()["source"] == "shipped"


def test_unknown_scenario_is_404_on_get_map_and_belief(client: TestClient) -> None:
    for path in ("/scenarios/nope", "/scenarios/nope/map", "/belief?scenario_id=nope"):
        r = client.get(path)
        assert r.status_code == 404, path
        assert "nope" in r.json()["detail"]


def test_scenario_map_has_geofence_obstacles_grown_areas_start_and_prior(client: TestClient) -> None:
    m = client.get("/scenarios/scenario-2/map").json()
    assert m["width_m"] == 20000 and m["nx"] == 40
    assert [o["name"] for o in m["obstacles"]] == ["ridge-south", "ridge-north"]
    assert len(m["grown_obstacles_m"]) == 2
    xs = [p[0] for p in m["grown_obstacles_m"][0]]
    assert min(xs) < 9000 - 200 and max(xs) > 11000 + 200  # grown by Rs = 250 m
    assert m["geofence_m"][2] == [20000, 20000]
    assert m["start"]["x_m"] == 3000
    prior = m["prior"]
    assert prior["source"] == "prior" and len(prior["cells"]) == 40 and len(prior["cells"][0]) == 40
    assert abs(prior["mass"] - 1.0) < 1e-6


def test_uploaded_scenario_is_registered_and_a_second_with_the_same_name_is_409(client: TestClient) -> None:
    r = client.post("/scenarios", json=small_scenario("My Tiny"))
    assert r.status_code == 201, r.text
    assert r.json()["id"] == "my-tiny" and r.json()["source"] == "uploaded"
    assert "my-tiny" in [s["id"] for s in client.get("/scenarios").json()["scenarios"]]
    assert client.get("/scenarios/my-tiny/map").status_code == 200
    r = client.post("/scenarios", json=small_scenario("My Tiny"))
    assert r.status_code == 409 and "my-tiny" in r.json()["detail"]


def test_invalid_json_body_is_422_naming_the_body(client: TestClient) -> None:
    for path in ("/scenarios", "/scenarios/validate", "/plans", "/missions", "/run"):
        r = client.post(path, content=b'{"name": "x", ', headers={"content-type": "application/json"})
        assert r.status_code == 422, path
        assert r.json()["detail"][0]["loc"][0] == "body", path


def test_invalid_scenario_is_422_naming_the_field(client: TestClient) -> None:
    d = small_scenario()
    d["uav"]["speed_m_s"] = -3
    r = client.post("/scenarios", json=d)
    assert r.status_code == 422
    assert ["body", "uav", "speed_m_s"] in _detail_locs(r)
    assert "greater than 0" in r.json()["detail"][0]["msg"]
    d = small_scenario()
    del d["start"]
    r = client.post("/scenarios/validate", json=d)
    assert r.status_code == 422 and ["body", "start"] in _detail_locs(r)
    d = small_scenario()
    d["prior"] = {"kind": "grid", "values": [[0.0] * 40] * 40}
    r = client.post("/scenarios", json=d)
    assert r.status_code == 422 and r.json()["detail"][0]["loc"][:2] == ["body", "prior"]
    r = client.post("/scenarios", json=[1, 2, 3])
    assert r.status_code == 422 and _detail_locs(r) == [["body"]]


def test_uploaded_scenario_may_not_read_server_files_or_be_huge(client: TestClient) -> None:
    d = small_scenario()
    d["prior"] = {"kind": "grid", "path": "/etc/passwd"}
    r = client.post("/scenarios", json=d)
    assert r.status_code == 422 and ["body", "prior", "path"] in _detail_locs(r)
    d = small_scenario()
    d["area"] = {"width_m": 20000, "height_m": 20000, "nx": 2000, "ny": 2000}
    r = client.post("/scenarios", json=d)
    assert r.status_code == 422 and ["body", "area", "nx"] in _detail_locs(r)


def test_validate_answers_the_id_without_registering(client: TestClient) -> None:
    r = client.post("/scenarios/validate", json=small_scenario("Check Me"))
    assert r.status_code == 200 and r.json() == {"valid": True, "id": "check-me", "name": "Check Me"}
    assert client.get("/scenarios/check-me").status_code == 404


def test_too_large_body_is_413(tmp_path: Path) -> None:
    with make_client(tmp_path, max_body_bytes=2048) as c:
        r = c.post("/scenarios", content=b"[" + b"1," * 3000 + b"1]", headers={"content-type": "application/json"})
        assert r.status_code == 413 and "at most 2048 bytes" in r.json()["detail"]


# ---------------------------------------------------------------- plans


def test_plan_job_is_202_with_progress_then_the_plan_json(client: TestClient) -> None:
    job = plan_small(client)
    assert job["status"] == "done", job
    assert job["progress"]["segments_done"] == 1 and job["progress"]["segment"] == 0
    assert job["progress"]["iteration"] >= 1 and job["progress"]["best_J"] is not None
    assert len(job["segments"][0]["best_J_per_iteration"]) >= 2
    assert job["result_url"] == f"/plans/{job['id']}/result"
    plan = client.get(job["result_url"]).json()
    PlanFile.model_validate({k: v for k, v in plan.items() if k != "stop_reason"})
    assert plan["format"] == "mts-gcs-plan" and plan["seed"] == 3
    assert len(plan["segments"]) == 1 and set(plan["trajectories"]) == {"leader", "follower_1", "follower_2"}
    listed = client.get("/plans").json()["plans"]
    assert [p["id"] for p in listed] == [job["id"]]
    # a finished job cannot be cancelled
    r = client.delete(f"/plans/{job['id']}")
    assert r.status_code == 409 and "done" in r.json()["detail"]


def test_plan_bad_input_unknown_ids_and_results_before_done(client: TestClient) -> None:
    r = client.post("/plans", json={"scenario_id": "scenario-1", "optimizer": "simplex"})
    assert r.status_code == 422 and ["body", "optimizer"] in _detail_locs(r)
    r = client.post("/plans", json={"scenario_id": "scenario-1", "seed": -1})
    assert r.status_code == 422 and ["body", "seed"] in _detail_locs(r)
    r = client.post("/plans", json={"scenario_id": "scenario-1", "colour": "red"})
    assert r.status_code == 422 and ["body", "colour"] in _detail_locs(r)
    assert client.post("/plans", json={"scenario_id": "nope"}).status_code == 404
    for path in ("/plans/nope", "/plans/nope/result"):
        assert client.get(path).status_code == 404
    assert client.delete("/plans/nope").status_code == 404
    # queue a long job behind another and cancel both: results are refused with 409
    a = client.post("/plans", json={"scenario_id": "scenario-2", "seed": 1}).json()
    b = client.post("/plans", json={"scenario_id": "scenario-2", "seed": 2}).json()
    assert b["status"] == "queued"
    r = client.delete(f"/plans/{b['id']}")
    assert r.status_code == 200 and r.json()["status"] == "cancelled"
    assert client.delete(f"/plans/{a['id']}").status_code in (200, 409)
    wait_for(lambda: client.get(f"/plans/{a['id']}").json()["status"] in ("cancelled", "done"), 30, "cancel")
    r = client.get(f"/plans/{b['id']}/result")
    assert r.status_code == 409 and "cancelled" in r.json()["detail"]


# ---------------------------------------------------------------- vehicles, belief, events


def test_vehicles_are_listed_before_any_fleet_exists_and_unknown_is_404(client: TestClient) -> None:
    vs = client.get("/vehicles").json()
    assert [v["name"] for v in vs] == ["leader", "follower_1", "follower_2"]
    assert all(v["link"] == "none" and v["x_m"] is None for v in vs)
    assert client.get("/vehicles/follower_2").json()["name"] == "follower_2"
    assert client.get("/vehicles/follower_9").status_code == 404
    assert client.get("/missions/onboard/leader").status_code == 409  # nothing connected yet
    assert client.get("/missions/onboard/nobody").status_code == 404
    assert client.get("/missions/onboard/leader?kind=weird").status_code == 422


def test_belief_before_a_run_is_404_unless_a_prior_is_asked_for(client: TestClient) -> None:
    r = client.get("/belief")
    assert r.status_code == 404 and "scenario_id" in r.json()["detail"]
    b = client.get("/belief?scenario_id=scenario-1").json()
    assert b["source"] == "prior" and b["nx"] == len(b["cells"][0])


def test_events_are_paged_by_id_and_query_values_are_checked(client: TestClient) -> None:
    client.post("/scenarios", json=small_scenario("ev one"))
    client.post("/scenarios", json=small_scenario("ev two"))
    allev = client.get("/events").json()
    assert allev["last_id"] >= 3 and [e["id"] for e in allev["events"]] == sorted(e["id"] for e in allev["events"])
    first = allev["events"][0]["id"]
    page = client.get(f"/events?since={first}&limit=1").json()["events"]
    assert len(page) == 1 and page[0]["id"] > first
    only = client.get("/events?kind=scenario").json()["events"]
    assert len(only) == 2 and all(e["kind"] == "scenario" for e in only)
    for bad in ("since=-1", "limit=0", "limit=x"):
        assert client.get(f"/events?{bad}").status_code == 422, bad


# ---------------------------------------------------------------- run control (closed loop on the stub fleet)


def test_run_start_409_on_second_start_pause_resume_abort_and_commands_refused_after(client: TestClient) -> None:
    assert client.get("/run").json()["phase"] == "idle"
    for cmd in ("pause", "resume", "abort"):
        r = client.post(f"/run/{cmd}")
        assert r.status_code == 409, cmd
    assert client.post("/run", json={"scenario_id": "nope"}).status_code == 404
    r = client.post("/run", json={"scenario_id": "scenario-2", "optimizer": "simplex"})
    assert r.status_code == 422 and ["body", "optimizer"] in _detail_locs(r)
    assert "expanding-square" in r.text and "sector" in r.text  # the refusal lists the baselines too

    r = client.post("/run", json={"scenario_id": "scenario-2", "seed": 3})
    assert r.status_code == 202, r.text
    assert r.json()["phase"] in ("starting", "connecting", "planning")
    r = client.post("/run", json={"scenario_id": "scenario-1"})
    assert r.status_code == 409 and "run is" in r.json()["detail"]
    assert client.post("/run/resume").status_code == 409  # not paused

    st = wait_for(lambda: (s := client.get("/run").json())["phase"] in ("flying", "done", "failed") and s, 60, "flying")
    assert st["phase"] == "flying", (st, client.get("/events?limit=5000").json()["events"][-10:])
    vs = client.get("/vehicles").json()
    assert all(v["link"] == "up" and v["x_m"] is not None and v["mission_total"] for v in vs)
    # one time base: mission seconds since AUTO (and the UTC of AUTO); progress as a plan-time percentage
    assert st["mission_time_s"] is not None and st["mission_time_s"] >= 0.0 and st["auto_utc"].endswith("Z"), st
    assert all(v["mission_pct"] is not None and 0.0 <= v["mission_pct"] <= 100.0 for v in vs), vs
    job = client.post("/scenarios", json=small_scenario())
    assert job.status_code == 201
    # missions cannot be uploaded while the run flies
    r = client.post("/missions", json={"plan_id": "nope"})
    assert r.status_code == 404
    items = client.get("/missions/onboard/leader").json()
    assert items["count"] >= 3 and items["items"][0]["seq"] == 0

    r = client.post("/run/pause")
    assert r.status_code == 200, r.text
    assert r.json()["run"]["phase"] == "paused"
    wait_for(lambda: all(v["mode"] == "LOITER" for v in client.get("/vehicles").json()), 10, "LOITER")
    assert client.post("/run/pause").status_code == 409
    r = client.post("/run/resume")
    assert r.status_code == 200 and r.json()["run"]["phase"] == "flying"
    wait_for(lambda: all(v["mode"] == "AUTO" for v in client.get("/vehicles").json()), 10, "AUTO")

    b = client.get("/belief").json()
    assert b["source"] == "run" and b["run_id"] == r.json()["run"]["id"] and 0 < b["mass"] <= 1.0 + 1e-9
    assert b["mass_history"] and b["mass_history"][0][0] == 0.0

    r = client.post("/run/abort")
    assert r.status_code == 200 and "RTL" in r.json()["message"]
    done = wait_for(lambda: (s := client.get("/run").json())["phase"] in ("done", "failed") and s, 60, "done")
    assert done["phase"] == "done" and done["end_reason"] == "aborted by the operator"
    summary = json.loads(Path(done["run_dir"], "summary.json").read_text())
    prov = summary["provenance"]  # a panel run's directory is a record like demo's
    assert prov["optimizer"] == "acor" and prov["seed"] == 3 and prov["started_by"] == "panel (POST /run)"
    assert prov["version"] and prov["started_utc"] <= prov["ended_utc"] and prov["origin"]["lat_deg"] < 0
    wait_for(lambda: all(v["mode"] == "RTL" for v in client.get("/vehicles").json()), 10, "RTL")
    for cmd in ("pause", "resume", "abort"):
        assert client.post(f"/run/{cmd}").status_code == 409, cmd
    evs = client.get("/events?limit=5000").json()["events"]
    kinds = {e["kind"] for e in evs}
    assert {"run", "planned", "uploaded", "state", "run_end"} <= kinds
    auto = next(i for i, e in enumerate(evs) if e["message"] == "all vehicles armed and in AUTO")
    assert all(e["mission_s"] is None for e in evs[:auto] if e["kind"] == "run")  # before AUTO: no mission time
    after = [e["mission_s"] for e in evs[auto + 1:] if e["kind"] != "run_end"]
    assert after and all(t is not None for t in after) and after == sorted(after), after
    assert evs[-1]["kind"] == "run_end" and evs[-1]["mission_s"] >= after[-1]
    assert all(re.fullmatch(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d\.\d\dZ", e["utc"]) for e in evs)


@pytest.mark.parametrize("baseline", ["expanding-square", "sector"])
def test_run_flies_a_baseline_pattern_closed_loop_and_plans_offer_it(client: TestClient, baseline: str) -> None:
    r = client.post("/run", json={"scenario_id": "scenario-2", "optimizer": baseline, "seed": 2})
    assert r.status_code == 202, r.text
    assert r.json()["optimizer"] == baseline
    st = wait_for(lambda: (s := client.get("/run").json())["phase"] in ("flying", "done", "failed") and s, 60, "flying")
    assert st["phase"] in ("flying", "done") and st["segment"] is not None, st
    r = client.post("/run/abort")
    done = wait_for(lambda: (s := client.get("/run").json())["phase"] in ("done", "failed") and s, 60, "done")
    assert done["phase"] == "done", done
    assert json.loads(Path(done["run_dir"], "summary.json").read_text())["provenance"]["optimizer"] == baseline
    job = client.post("/plans", json={"scenario_id": "scenario-2", "optimizer": baseline, "seed": 2})
    assert job.status_code == 202, job.text
    res = wait_for(lambda: (j := client.get(f"/plans/{job.json()['id']}").json())["status"] != "running"
                   and j["status"] != "queued" and j, 60, "plan")
    assert res["status"] == "done" and res["progress"]["segments_done"] >= 1, res


# ---------------------------------------------------------------- missions


def test_mission_upload_reports_per_vehicle_progress_second_upload_409_then_download(client: TestClient) -> None:
    job = plan_small(client)
    r = client.post("/missions", json={"plan_id": job["id"], "fence": True})
    assert r.status_code == 202, r.text
    up = r.json()
    assert [v["vehicle"] for v in up["vehicles"]] == ["leader", "follower_1", "follower_2"]
    r2 = client.post("/missions", json={"plan_id": job["id"]})
    assert r2.status_code == 409 and up["id"] in r2.json()["detail"]
    assert client.post("/run", json={"scenario_id": "scenario-2"}).status_code == 409
    up = wait_for(lambda: (u := client.get(f"/missions/{up['id']}").json())["status"] != "running" and u, 60, "upload")
    assert up["status"] == "done", up
    assert all(v["status"] == "done" and v["progress"] == 1.0 and v["items"] > 3 and v["fence_items"] >= 4
               for v in up["vehicles"])
    assert client.get("/missions").json()["uploads"][0]["id"] == up["id"]
    for v in up["vehicles"]:
        got = client.get(f"/missions/onboard/{v['vehicle']}").json()
        assert got["count"] == v["items"] and got["items"][1]["command_name"] in ("NAV_TAKEOFF", "NAV_WAYPOINT")
        fence = client.get(f"/missions/onboard/{v['vehicle']}?kind=fence").json()
        assert fence["count"] == v["fence_items"]
    assert client.get("/missions/nope").status_code == 404
    r = client.post("/missions", json={"plan_id": job["id"], "fence": "maybe"})
    assert r.status_code == 422 and ["body", "fence"] in _detail_locs(r)


def test_upload_of_an_unfinished_plan_is_409(client: TestClient) -> None:
    a = client.post("/plans", json={"scenario_id": "scenario-2"}).json()
    r = client.post("/missions", json={"plan_id": a["id"]})
    assert r.status_code == 409 and "finished plan" in r.json()["detail"]
    client.delete(f"/plans/{a['id']}")


# ---------------------------------------------------------------- auth


def test_bearer_token_is_required_on_commands_and_on_reads_that_reveal_target_paths_or_run(tmp_path: Path) -> None:
    with make_client(tmp_path, token="s3cret-token") as c:
        assert c.get("/config").json()["auth_required"] is True
        for public in ("/config", "/health", "/scenarios", "/openapi.json", "/"):
            assert c.get(public).status_code == 200, public
        secret = ["/scenarios/scenario-2", "/scenarios/scenario-2/map", "/plans", "/plans/nope", "/plans/nope/result",
                  "/missions", "/missions/nope", "/run", "/vehicles", "/vehicles/leader", "/belief",
                  "/belief?scenario_id=scenario-2", "/events"]
        for path in secret:
            for headers in ({}, {"Authorization": "Bearer wrong"}):
                r = c.get(path, headers=headers)
                assert r.status_code == 401, (path, headers, r.status_code)
            r = c.get(path, headers={"Authorization": "Bearer s3cret-token"})
            assert r.status_code in (200, 404, 409), (path, r.status_code, r.text)
        cmds = [("post", "/scenarios", small_scenario()), ("post", "/scenarios/validate", small_scenario()),
                ("post", "/plans", {"scenario_id": "nope"}), ("delete", "/plans/nope", None),
                ("post", "/missions", {"plan_id": "nope"}), ("post", "/run", {"scenario_id": "nope"}),
                ("post", "/run/pause", None), ("post", "/run/resume", None), ("post", "/run/abort", None)]
        for method, path, body in cmds:
            kw = {"json": body} if body is not None else {}
            for headers in ({}, {"Authorization": "Bearer wrong"}, {"Authorization": "Basic s3cret-token"}):
                r = c.request(method, path, headers=headers, **kw)
                assert r.status_code == 401, (path, headers)
                assert r.headers["www-authenticate"] == "Bearer"
            r = c.request(method, path, headers={"Authorization": "Bearer s3cret-token"}, **kw)
            assert r.status_code in (200, 201, 404, 409), (path, r.status_code, r.text)


def test_commands_sent_by_another_sites_page_are_refused_403_reads_and_same_origin_pass(tmp_path: Path) -> None:
    with make_client(tmp_path, allowed_origins=("https://Panel.example:8443/",)) as c:
        evil = {"Origin": "http://evil.example"}
        for method, path in (("post", "/run/abort"), ("post", "/run/pause"), ("post", "/plans"),
                             ("delete", "/plans/nope"), ("post", "/scenarios")):
            for origin in ("http://evil.example", "null", "http://testserver:8080", "https://testserver"):
                r = c.request(method, path, headers={"Origin": origin})
                assert r.status_code == 403, (method, path, origin, r.status_code)
                assert "cross-origin request refused" in r.json()["detail"]
        assert c.get("/config", headers=evil).status_code == 200  # reads are not commands
        # the panel's own page (Origin = this server), an allowed origin and no Origin reach the handler
        for headers in ({"Origin": "http://testserver"}, {"Origin": "http://TESTSERVER:80"},
                        {"Origin": "https://panel.example:8443"}, {}):
            r = c.post("/run/abort", headers=headers)
            assert r.status_code == 409 and "no active run" in r.json()["detail"], (headers, r.text)


def test_allowed_origins_must_be_scheme_host_port(tmp_path: Path) -> None:
    from pydantic import ValidationError

    from web.settings import Settings

    with pytest.raises(ValidationError, match=r"allowed_origins\[1\]: expected scheme://host\[:port\]"):
        Settings(allowed_origins=("http://ok.example", "ftp://x"))
    with pytest.raises(ValidationError, match=r"allowed_origins\[0\]"):
        Settings(allowed_origins=("http://x.example/path",))
    assert Settings(allowed_origins=("HTTP://A.example:81/",)).allowed_origins == ("http://a.example:81",)


# ---------------------------------------------------------------- live


def test_websocket_frames_are_numbered_and_the_first_has_everything(client: TestClient) -> None:
    client.post("/scenarios", json=small_scenario("live one"))
    with client.websocket_connect("/live") as ws:
        frames = [json.loads(ws.receive_text()) for _ in range(6)]
    assert [f["seq"] for f in frames] == [1, 2, 3, 4, 5, 6]
    first = frames[0]
    assert first["type"] == "frame" and first["run"]["phase"] == "idle"
    assert [v["name"] for v in first["vehicles"]] == ["leader", "follower_1", "follower_2"]
    assert first["tracks"]["reset"] is True and "planned" in first
    assert any(e["kind"] == "scenario" for e in first["events"])
    assert all(f["events"] == [] for f in frames[1:])  # events are sent once
    assert all("planned" not in f for f in frames[1:])


def test_abort_right_after_start_cancels_the_run_before_it_flies(client: TestClient) -> None:
    r = client.post("/run", json={"scenario_id": "scenario-2"})
    assert r.status_code == 202
    r = client.post("/run/abort")
    assert r.status_code == 200 and "cancelled" in r.json()["message"]
    done = wait_for(lambda: (s := client.get("/run").json())["phase"] in ("done", "failed") and s, 60, "end")
    assert done["phase"] == "done" and done["error"] is None
    assert client.get("/run").json()["found"] is False
    # the service is free again: a new run can start
    assert client.post("/run", json={"scenario_id": "scenario-2"}).status_code == 202
    client.post("/run/abort")
