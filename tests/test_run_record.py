"""A run directory is a record: plan.json, the uploads as sent, provenance, README.txt, and ``replay``.

One simulated-time demo (scenario II, seed 1: the same run at any machine speed) is flown once;
then ``mts-gcs replay`` recomputes the figures' arrays from the tlogs alone and they must equal
the ones the run drew (``figure_data.npz``), up to the tlog's microsecond time stamps; and
``replay --upload`` puts the last missions on a fresh simulated fleet, verified item by item.
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from gcs.files.plan import read_plan
from gcs.files.qgc_plan_read import read_qgc_plan
from gcs.files.scenario import load_scenario
from gcs.search.demo import DemoOptions, run_demo
from gcs.search.runner import RunOptions
from gcs.study.run_figures import load_figure_data

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "scenarios" / "scenario-2.json"
#: tlog stamps are whole microseconds: resampled positions move by < 1 mm, times by < 1 ms
TOLERANCE = {"formation.t_s": 1e-3, "mass.flown_t_s": 1e-3, "formation.distance_error_m": 5e-3,
             "formation.separation_m": 5e-3, "formation.azimuth_deg": 1e-3}


def mts_gcs(*args: str, timeout_s: float = 300.0) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "MAVLINK20": "1", "PYTHONPATH": str(ROOT)}
    return subprocess.run([sys.executable, "-m", "gcs.cli.main", *args], cwd=ROOT, env=env, capture_output=True,
                          text=True, timeout=timeout_s)


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("rec") / "run"
    run_demo(load_scenario(SCENARIO), d, RunOptions(seed=1), DemoOptions(speedup=50.0, seed=1), sim_time=True,
             sim_limit_s=1500.0)
    return d


def test_run_directory_holds_plan_uploads_as_sent_provenance_and_readme(run_dir: Path) -> None:
    summary = json.loads((run_dir / "summary.json").read_text())
    plan = read_plan(run_dir / "plan.json")  # the mts-gcs plan format: upload/export take it
    assert [s["index"] for s in plan["segments"]] == list(range(summary["segments"]))
    assert plan["origin"]["lat_deg"] == summary["provenance"]["origin"]["lat_deg"]
    events = json.loads((run_dir / "events.json").read_text())
    for name in ("leader", "follower_1", "follower_2"):
        sent = [e for e in events if e["kind"] == "uploaded" and e["vehicle"] == name]
        files = sorted((run_dir / "missions").glob(f"{name}_upload_*.plan"))
        assert sorted(int(p.stem.rsplit("_", 1)[1]) for p in files) == list(range(1, len(sent) + 1))
        for k, e in enumerate(sent, start=1):  # the k-th file holds exactly the k-th accepted list
            n_items = len(read_qgc_plan(run_dir / "missions" / f"{name}_upload_{k}.plan").mission_items)
            assert f"({n_items} items;" in e["message"], (k, e["message"])
    prov = summary["provenance"]
    assert set(prov) >= {"version", "git_commit", "command_line", "seed", "optimizer", "origin", "speedup",
                         "started_utc", "ended_utc"}
    assert prov["seed"] == 1 and prov["optimizer"] == "acor" and prov["speedup"] == 50.0
    readme = (run_dir / "README.txt").read_text()
    assert f"verdict: {summary['verdict']}" in readme and "mts-gcs replay" in readme


def test_replay_from_the_tlogs_gives_the_figure_data_the_run_drew(run_dir: Path) -> None:
    r = mts_gcs("replay", str(run_dir))
    assert r.returncode == 0, r.stderr
    original = load_figure_data(run_dir / "figure_data.npz")
    replayed = load_figure_data(run_dir / "replay" / "figure_data.npz")
    assert set(original) == set(replayed)
    assert {"formation.t_s", "mass.flown", "tracks.leader.flown", "detection.t_s"} <= set(original)
    for key, a in original.items():
        b = replayed[key]
        assert a.shape == b.shape, key
        np.testing.assert_allclose(b, a, rtol=0, atol=TOLERANCE.get(key, 0.0), equal_nan=True, err_msg=key)
    assert original["tracks.leader.flown"].shape[0] > 100  # a real flight, not two empty arrays
    for png in ("tracks.png", "formation_telemetry.png", "mass.png"):
        assert (run_dir / "replay" / png).stat().st_size > 10_000
    assert "segments planned" in (run_dir / "replay" / "report.txt").read_text()
    again = mts_gcs("replay", str(run_dir))  # never over an earlier replay
    assert again.returncode == 0 and (run_dir / "replay-2" / "figure_data.npz").exists()


def _free_udp_base(n: int = 3) -> int:
    for _ in range(50):
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(("127.0.0.1", 0))
            base = s.getsockname()[1]
        if base + n > 65535:
            continue
        socks = []
        try:
            for k in range(n):
                t = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(t)
                t.bind(("127.0.0.1", base + k))
            return base
        except OSError:
            continue
        finally:
            for t in socks:
                t.close()
    raise RuntimeError("no 3 consecutive free UDP ports")


def test_replay_upload_puts_the_last_missions_on_the_vehicles(run_dir: Path) -> None:
    base = _free_udp_base()
    env = {**os.environ, "MAVLINK20": "1", "PYTHONPATH": str(ROOT)}
    fleet = subprocess.Popen([sys.executable, "-m", "gcs.cli.main", "sitl", "--vehicles", "3", "--base-port",
                              str(base), "--duration-s", "120"], cwd=ROOT, env=env, stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True)
    try:
        assert fleet.stdout is not None
        for _ in range(3):  # listening once it printed its three ports
            assert "sitl: vehicle sysid" in fleet.stdout.readline()
        urls = ",".join(f"udp:127.0.0.1:{base + k}" for k in range(3))
        r = mts_gcs("replay", str(run_dir), "--out", str(run_dir.parent / "rp"), "--upload", urls, "--quiet")
    finally:
        fleet.terminate()
        fleet.wait(timeout=10)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "3/3 vehicles hold the run's last missions" in r.stdout
    last = max(int(p.stem.rsplit("_", 1)[1]) for p in (run_dir / "missions").glob("leader_upload_*.plan"))
    assert f"leader_upload_{last}.plan): Success" in r.stdout
