"""``mts-gcs upload`` / ``download`` (gcs.cli.mission) against simulated vehicles over UDP on 127.0.0.1.

The simulated fleet runs in a background thread with its own event loop, so
the commands run exactly as from a shell (``asyncio.run`` inside).
"""

from __future__ import annotations

import asyncio
import json
import math
import os
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402
from test_link import free_udp_port, stop_fleet  # noqa: E402

from gcs.cli.mission import DEFAULT_ORIGIN, main  # noqa: E402
from gcs.files.qgc_plan_read import read_qgc_plan  # noqa: E402
from gcs.files.wpl import read_wpl  # noqa: E402
from gcs.geo.local_frame import LocalFrame  # noqa: E402
from gcs.mission.from_plan import fence_from_plan, missions_from_plan  # noqa: E402
from gcs.mission.options import MissionOptions  # noqa: E402
from gcs.protocol import MissionType, quantize_item  # noqa: E402
from sitl_stub.server import SitlFleet, SitlOptions  # noqa: E402

pytestmark = pytest.mark.timeout(90)

VEHICLES = ["leader", "follower_1", "follower_2"]
#: the synthetic plan records no origin: ``upload`` needs it on the command line (no default)
ORIGIN = f"{DEFAULT_ORIGIN.lat_deg},{DEFAULT_ORIGIN.lon_deg},{DEFAULT_ORIGIN.alt_m}"


def synthetic_plan() -> dict[str, Any]:
    """A small valid plan.json: three vehicles flying a straight leg then a 90 deg left turn."""
    dt, speed, radius = 1.0, 20.0, 200.0
    rows: dict[str, list[list[float]]] = {v: [] for v in VEHICLES}
    offsets = {"leader": 0.0, "follower_1": 150.0, "follower_2": -150.0}  # left is +y at heading 0
    for k in range(61):
        t = k * dt
        if t <= 30:
            x, y, h = 1000.0 + speed * t, 1000.0, 0.0
        else:
            a = speed * (t - 30) / radius
            x, y, h = 1600.0 + radius * math.sin(a), 1000.0 + radius * (1 - math.cos(a)), a
        for v, off in offsets.items():
            rows[v].append([t, x - off * math.sin(h), y + off * math.cos(h), h, speed + (0.02 * k if off else 0.0)])
    return {
        "format": "mts-gcs-plan", "version": 1,
        "scenario": {"name": "synthetic", "area": {"width_m": 4000.0, "height_m": 3000.0, "nx": 8, "ny": 6}},
        "optimizer": "acor", "seed": 1, "dt_s": dt, "vehicles": VEHICLES,
        "segments": [{"index": 0, "t_start_s": 0.0, "t_end_s": 60.0, "waypoint_m": [1800.0, 1200.0],
                      "final_heading_rad": 1.0, "azimuth_deg": 90.0, "J": 1.0, "ET": 1.0, "CB": 0.0, "tail": 0.0,
                      "best_J_per_iteration": [1.0], "J_quartiles_per_iteration": [[1.0] * 5],
                      "iterations_used": 1, "converged_iteration": 0, "n_evaluations": 10,
                      "remaining_mass_end": 0.5}],
        "trajectories": rows,
        "grown_obstacles_m": [[[2500.0, 2000.0], [3000.0, 2000.0], [2750.0, 2500.0]]],
        "final_belief": {"nx": 1, "ny": 1, "values": [[0.5]], "mass": 0.5},
        "detection": None, "mission_et_s": 10.0, "duration_s": 60.0, "remaining_mass": [1.0, 0.5],
    }  # fmt: skip


class FleetThread:
    """A SitlFleet on its own event loop in a daemon thread."""

    def __init__(self, **options: Any) -> None:
        self.loop = asyncio.new_event_loop()
        self.fleet = SitlFleet(n=3, base_port=0, options=SitlOptions(**options))
        self._thread = threading.Thread(target=self.loop.run_forever, daemon=True)
        self._thread.start()
        asyncio.run_coroutine_threadsafe(self.fleet.start(), self.loop).result(10)

    @property
    def urls(self) -> str:
        return ",".join(f"udp:127.0.0.1:{p}" for p in self.fleet.ports)

    def mission(self, i: int, mission_type: int = MissionType.MISSION) -> tuple[Any, ...]:
        async def read() -> tuple[Any, ...]:
            return self.fleet.endpoints[i].mission_server.mission(mission_type)

        return asyncio.run_coroutine_threadsafe(read(), self.loop).result(5)

    def close(self) -> None:
        asyncio.run_coroutine_threadsafe(stop_fleet(self.fleet), self.loop).result(10)
        self.loop.call_soon_threadsafe(self.loop.stop)
        self._thread.join(5)
        self.loop.close()


@pytest.fixture
def fleet() -> Iterator[FleetThread]:
    f = FleetThread()
    try:
        yield f
    finally:
        f.close()


@pytest.fixture
def plan_path(tmp_path: Path) -> Path:
    path = tmp_path / "plan.json"
    path.write_text(json.dumps(synthetic_plan()))
    return path


def expected_missions(altitude_m: float = 120.0) -> dict[str, list[Any]]:
    return missions_from_plan(synthetic_plan(), LocalFrame(DEFAULT_ORIGIN), MissionOptions(altitude_m=altitude_m))


# --------------------------------------------------------------------------- upload


def test_upload_puts_each_plan_vehicle_on_its_url_and_exits_0_when_all_verify(
    fleet: FleetThread, plan_path: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    tlogs = tmp_path / "tlogs"
    rc = main(["upload", str(plan_path), "--vehicles", fleet.urls, "--origin", ORIGIN, "--fence", "--altitude-m", "150",
               "--tlog-dir", str(tlogs), "--quiet"])  # fmt: skip
    out = capsys.readouterr().out
    assert rc == 0, out
    lines = out.strip().splitlines()
    assert [ln.split(" ")[0] for ln in lines[:3]] == VEHICLES
    assert all("Success: " in ln and "uploaded and verified" in ln for ln in lines[:3])
    assert lines[3].startswith("3/3 vehicles verified")
    expected = expected_missions(150.0)
    fence = fence_from_plan(synthetic_plan(), LocalFrame(DEFAULT_ORIGIN))
    for i, name in enumerate(VEHICLES):
        assert fleet.mission(i) == tuple(quantize_item(it) for it in expected[name])
        assert fleet.mission(i, MissionType.FENCE) == tuple(quantize_item(it) for it in fence)
        cruise = [it.z for it in fleet.mission(i) if it.command == 16 and it.frame == 6]
        assert cruise and all(z == 150.0 for z in cruise)
        mavutil.set_dialect("ardupilotmega")
        log = mavutil.mavlink_connection(str(tlogs / f"{name}.tlog"))
        kinds = set()
        while (m := log.recv_msg()) is not None:
            kinds.add(m.get_type())
        log.close()
        assert {"MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ACK", "HEARTBEAT"} <= kinds


def test_upload_to_a_silent_vehicle_reports_it_and_exits_1(
    fleet: FleetThread, plan_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    urls = fleet.urls.split(",")
    urls[2] = f"udp:127.0.0.1:{free_udp_port()}"  # nobody there
    rc = main(["upload", str(plan_path), "--vehicles", ",".join(urls), "--origin", ORIGIN, "--heartbeat-timeout-s", "2",
               "--quiet"])
    out = capsys.readouterr().out
    assert rc == 1
    lines = out.strip().splitlines()
    assert "Success" in lines[0] and "Success" in lines[1]
    assert lines[2].startswith("follower_2 (") and "NoLink: vehicle heartbeat never heard" in lines[2]
    assert lines[3].startswith("2/3 vehicles verified")


@pytest.mark.parametrize(
    ("argv", "flag"),
    [
        (["--vehicles", "udp:127.0.0.1:14550"], "--vehicles"),  # 1 URL for 3 vehicles
        (["--vehicles", "udp:127.0.0.1:1,serial:x:2,udp:127.0.0.1:3"], "--vehicles"),
        (["--vehicles", "udp:127.0.0.1:1,udp:127.0.0.1:1,udp:127.0.0.1:3"], "--vehicles"),
        (["--vehicles", "udp:127.0.0.1:1,udp:127.0.0.1:2,udp:127.0.0.1:3", "--origin", "95,0,0"], "--origin"),
        (["--vehicles", "udp:127.0.0.1:1,udp:127.0.0.1:2,udp:127.0.0.1:3", "--altitude-m", "-5"], "--altitude-m"),
        (["--vehicles", "udp:127.0.0.1:1,udp:127.0.0.1:2,udp:127.0.0.1:3", "--retries", "x"], "--retries"),
        ([], "--vehicles"),  # required
    ],
)
def test_bad_upload_flags_exit_2_naming_the_flag(
    plan_path: Path, capsys: pytest.CaptureFixture[str], argv: list[str], flag: str
) -> None:
    with pytest.raises(SystemExit) as exc:  # argparse errors exit by themselves
        rc = main(["upload", str(plan_path), *argv, "--quiet"])
        raise SystemExit(rc)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert flag in err and "error" in err
    assert len(err.strip().splitlines()[-1]) < 300


def test_bad_plan_file_exits_2_naming_the_problem(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    urls = "udp:127.0.0.1:1,udp:127.0.0.1:2,udp:127.0.0.1:3"
    assert main(["upload", str(tmp_path / "missing.json"), "--vehicles", urls, "--origin", ORIGIN, "--quiet"]) == 2
    assert "plan" in capsys.readouterr().err
    broken = synthetic_plan()
    del broken["trajectories"]["follower_2"]
    (tmp_path / "broken.json").write_text(json.dumps(broken))
    assert main(["upload", str(tmp_path / "broken.json"), "--vehicles", urls, "--origin", ORIGIN, "--quiet"]) == 2
    assert "follower_2" in capsys.readouterr().err
    (tmp_path / "file").write_text("x")
    args = ["upload", str(tmp_path / "missing.json"), "--vehicles", urls, "--origin", ORIGIN, "--tlog-dir", str(tmp_path / "file")]
    good = tmp_path / "plan.json"
    good.write_text(json.dumps(synthetic_plan()))
    args[1] = str(good)
    assert main([*args, "--quiet"]) == 2
    assert "--tlog-dir" in capsys.readouterr().err


# --------------------------------------------------------------------------- download


def test_download_writes_plan_with_fence_and_waypoints_files_matching_the_vehicle(
    fleet: FleetThread, plan_path: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["upload", str(plan_path), "--vehicles", fleet.urls, "--origin", ORIGIN, "--fence", "--quiet"]) == 0
    url = fleet.urls.split(",")[1]
    plan_out, wpl_out = tmp_path / "follower_1.plan", tmp_path / "follower_1.waypoints"
    assert main(["download", "--vehicle", url, "--out", str(plan_out), "--fence"]) == 0
    assert main(["download", "--vehicle", url, "--out", str(wpl_out)]) == 0
    out = capsys.readouterr().out
    assert f"wrote {plan_out}" in out and "fence items" in out
    stored = fleet.mission(1)
    qgc = read_qgc_plan(plan_out)
    assert len(qgc.mission_items) == len(stored)
    assert [(it.command, it.x, it.y) for it in qgc.mission_items] == [(it.command, it.x, it.y) for it in stored]
    assert len(qgc.fence_items) == len(fleet.mission(1, MissionType.FENCE)) > 0
    wpl = read_wpl(wpl_out)
    assert [(it.seq, it.command, it.x, it.y) for it in wpl] == [(it.seq, it.command, it.x, it.y) for it in stored]
    assert [it.z for it in wpl] == pytest.approx([it.z for it in stored])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["follower_1.plan", "follower_1.waypoints", "plan.json"]


@pytest.mark.parametrize(
    ("argv", "flag"),
    [
        (["--vehicle", "udp:127.0.0.1:14550", "--out", "x.txt"], "--out"),
        (["--vehicle", "udp:127.0.0.1:14550", "--out", "x.waypoints", "--fence"], "--fence"),
        (["--vehicle", "bogus", "--out", "x.plan"], "--vehicle"),
        (["--vehicle", "udp:127.0.0.1:14550", "--out", "no/such/folder/x.plan"], "--out"),
    ],
)
def test_bad_download_flags_exit_2_naming_the_flag(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch, argv: list[str], flag: str
) -> None:
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as exc:
        raise SystemExit(main(["download", *argv]))
    assert exc.value.code == 2
    assert flag in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_download_from_a_silent_vehicle_exits_1_and_writes_nothing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "x.plan"
    url = f"udp:127.0.0.1:{free_udp_port()}"
    assert main(["download", "--vehicle", url, "--out", str(out), "--heartbeat-timeout-s", "0.3"]) == 1
    assert "no vehicle heartbeat" in capsys.readouterr().err
    assert not out.exists()
