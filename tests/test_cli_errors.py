"""Every bad-input case of the ``mts-gcs`` command: one stderr line, exit status 2, no traceback.

Each case runs the real command in a subprocess (``python -m gcs.cli.main``) as a user would, so
what is checked is exactly what a terminal shows: argparse's usage dump, a pydantic dump or a
traceback would all make more than one line.
"""

from __future__ import annotations

import json
import os
import re
import socket
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCENARIO_1 = ROOT / "scenarios" / "scenario-1.json"


def mts_gcs(*args: str, cwd: Path = ROOT, timeout_s: float = 120.0) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "MAVLINK20": "1", "PYTHONPATH": str(ROOT)}
    return subprocess.run([sys.executable, "-m", "gcs.cli.main", *args], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=timeout_s)


def one_line_error(r: subprocess.CompletedProcess[str]) -> str:
    """The single stderr line of a refused command (asserting exit 2, one line, no traceback)."""
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2, (r.returncode, r.stderr)
    assert len(lines) == 1, r.stderr
    assert "Traceback" not in r.stderr and "usage:" not in r.stderr
    return lines[0]


@pytest.fixture(scope="module")
def good_plan(tmp_path_factory: pytest.TempPathFactory) -> dict:
    out = tmp_path_factory.mktemp("plan") / "plan.json"
    r = mts_gcs("plan", str(SCENARIO_1), "--optimizer", "expanding-square", "--out", str(out), "--quiet")
    assert r.returncode == 0, r.stderr
    return json.loads(out.read_text())


def _free_port(kind: int) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_a_bad_flag_value_is_one_line_naming_the_command_and_flag() -> None:
    line = one_line_error(mts_gcs("demo", "--speedup", "0"))
    assert line == "mts-gcs demo: error: argument --speedup: expected a number in (0, 1000], got '0'"


def test_an_unknown_flag_is_refused_by_its_sub_command() -> None:
    line = one_line_error(mts_gcs("plan", str(SCENARIO_1), "--bogus"))
    assert line == "mts-gcs plan: error: unrecognized arguments: --bogus"


def test_a_missing_required_flag_is_one_line() -> None:
    line = one_line_error(mts_gcs("fly", str(SCENARIO_1)))
    assert line == "mts-gcs fly: error: the following arguments are required: --vehicles"


def test_a_plan_without_trajectories_names_the_file_and_the_field(tmp_path: Path, good_plan: dict) -> None:
    bad = dict(good_plan)
    del bad["trajectories"]
    path = tmp_path / "plan.json"
    path.write_text(json.dumps(bad))
    line = one_line_error(mts_gcs("upload", str(path), "--vehicles", "udp:127.0.0.1:1,udp:127.0.0.1:2,udp:127.0.0.1:3"))
    assert line == f"mts-gcs: error: plan: {path}: trajectories: missing"
    assert "pydantic" not in line


def test_a_plan_of_another_version_names_the_file(tmp_path: Path, good_plan: dict) -> None:
    path = tmp_path / "plan.json"
    path.write_text(json.dumps({**good_plan, "version": 2}))
    line = one_line_error(mts_gcs("export", str(path), "--format", "geojson", "--out", str(tmp_path / "x.geojson")))
    assert f"{path}: version: expected 1, got 2" in line
    assert not (tmp_path / "x.geojson").exists()


def test_sitl_on_a_busy_port_names_the_port() -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as busy:
        busy.bind(("127.0.0.1", 0))
        port = busy.getsockname()[1]
        line = one_line_error(mts_gcs("sitl", "--vehicles", "1", "--base-port", str(port), "--duration-s", "1"))
    assert line == (f"mts-gcs sitl: error: --base-port: cannot listen on udp 127.0.0.1:{port}: address already in "
                    "use (another program has that port)")


def test_a_refused_tcp_connection_is_one_plain_line() -> None:
    port = _free_port(socket.SOCK_STREAM)  # closed again: nothing listens there
    r = mts_gcs("download", "--vehicle", f"tcp:127.0.0.1:{port}", "--out", "never.plan")
    line = one_line_error(r)
    assert line == f"mts-gcs: error: --vehicle: cannot connect to tcp:127.0.0.1:{port}: connection refused"
    assert "Errno" not in line and not (ROOT / "never.plan").exists()


def test_fly_to_refused_vehicles_leaves_no_run_directory(tmp_path: Path) -> None:
    port = _free_port(socket.SOCK_STREAM)
    urls = f"tcp:127.0.0.1:{port},udp:127.0.0.1:{port},udpin:127.0.0.1:0"
    run_dir = tmp_path / "run"
    line = one_line_error(mts_gcs("fly", str(SCENARIO_1), "--vehicles", urls, "--run-dir", str(run_dir)))
    assert line == f"mts-gcs: error: --vehicles: cannot connect to tcp:127.0.0.1:{port}: connection refused"
    assert not run_dir.exists()


def test_a_grid_prior_of_the_wrong_shape_says_rows_and_values(tmp_path: Path) -> None:
    d = json.loads(SCENARIO_1.read_text())
    nx, ny = d["area"]["nx"], d["area"]["ny"]
    d["prior"] = {"kind": "grid", "values": [[1.0] * (nx - 1)] * ny}
    path = tmp_path / "s.json"
    path.write_text(json.dumps(d))
    line = one_line_error(mts_gcs("plan", str(path), "--out", str(tmp_path / "p.json"), "--quiet"))
    assert f"prior.values: grid of {ny} rows of {nx - 1} values does not match area" in line
    assert "{" not in line


@pytest.mark.parametrize("command", [["demo", "--headless"], ["serve", "--sitl", "3"]])
@pytest.mark.parametrize("value", ["0", "1001", "nan"])
def test_serve_and_demo_refuse_the_same_speedups(command: list[str], value: str) -> None:
    line = one_line_error(mts_gcs(*command, "--speedup", value))
    assert line.endswith(f"argument --speedup: expected a number in (0, 1000], got '{value}'")


def test_version_prints_package_version_and_commit() -> None:
    r = mts_gcs("--version")
    assert r.returncode == 0 and r.stderr == ""
    assert re.fullmatch(r"mts-gcs \d+\.\d+\.\d+\S* \((git [0-9a-f]{7}(\+dirty)?|no git commit)\)\n", r.stdout)


def test_plan_without_out_writes_under_runs_not_the_working_tree(tmp_path: Path) -> None:
    r = mts_gcs("plan", str(SCENARIO_1), "--optimizer", "expanding-square", "--quiet", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    written = tmp_path / "runs" / "plans" / "scenario-1-expanding-square-seed1.json"
    assert written.exists() and not (tmp_path / "plan.json").exists()
    assert json.loads(written.read_text())["format"] == "mts-gcs-plan"


def test_schema_does_not_overwrite_without_force(tmp_path: Path) -> None:
    out = tmp_path / "schemas"
    assert mts_gcs("schema", "--out", str(out)).returncode == 0
    (out / "plan.schema.json").write_text("{}")
    line = one_line_error(mts_gcs("schema", "--out", str(out)))
    assert line == (f"mts-gcs: error: --out: {out / 'scenario.schema.json'} exists; pass --force to overwrite "
                    "(the shipped schemas/ are the reference files)")
    assert (out / "plan.schema.json").read_text() == "{}"
    assert mts_gcs("schema", "--out", str(out), "--force").returncode == 0
    assert json.loads((out / "plan.schema.json").read_text())["title"] == "PlanFile"


def test_an_existing_run_directory_is_refused(tmp_path: Path) -> None:
    run_dir = tmp_path / "old-run"
    run_dir.mkdir()
    (run_dir / "summary.json").write_text("{}")
    line = one_line_error(mts_gcs("demo", "--headless", "--run-dir", str(run_dir)))
    assert line.startswith(f"mts-gcs: error: --run-dir: {run_dir} already exists; a run directory is never")
    assert (run_dir / "summary.json").read_text() == "{}"


def test_fly_to_silent_vehicles_leaves_no_run_directory(tmp_path: Path) -> None:
    socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(3)]
    for s in socks:
        s.bind(("127.0.0.1", 0))
    ports = [s.getsockname()[1] for s in socks]  # three distinct ports; closed: nothing answers there
    for s in socks:
        s.close()
    run_dir = tmp_path / "run"
    urls = ",".join(f"udp:127.0.0.1:{p}" for p in ports)
    line = one_line_error(mts_gcs("fly", str(SCENARIO_1), "--vehicles", urls, "--run-dir", str(run_dir)))
    assert line == f"mts-gcs: error: leader (udp:127.0.0.1:{ports[0]}): no heartbeat within 15 s"
    assert not run_dir.exists()  # no half directory of a run that never started
