"""The Dask study runner: same tables on 1 and 2 workers, failures reported, a real scheduler + worker."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from gcs.cli.main import main
from gcs.study.montecarlo import MonteCarloResult, montecarlo_rows, run_montecarlo
from gcs.study.runner import StudySettings, StudyTask, run_study
from planner.scenario import Scenario, minimal_scenario_dict

pytestmark = pytest.mark.timeout(600)


def small_scenario() -> Scenario:
    d = minimal_scenario_dict()
    d["stop"] = {"mode": "segments", "segments": 2}
    d["acor"] = {"archive_size": 10, "new_solutions": 5, "iterations": 3}
    d["pso"] = {"swarm_size": 20, "iterations": 3}
    return Scenario.model_validate(d)


def table(res: MonteCarloResult) -> list[dict[str, object]]:
    """The tidy rows without the wall-clock column (the only one allowed to differ between runs)."""
    return [{k: v for k, v in row.items() if k != "wall_s"} for row in montecarlo_rows(res)]


def runs_without_wall(res: MonteCarloResult) -> list[object]:
    return [dataclasses.replace(r, wall_s=0.0) for r in res.runs]


@pytest.fixture(scope="module")
def in_process() -> MonteCarloResult:
    return run_montecarlo(small_scenario(), 3, ["acor", "pso"], base_seed=5, progress=False)


@pytest.mark.parametrize("workers", [1, 2])
def test_monte_carlo_on_local_workers_equals_the_sequential_run(workers: int, in_process: MonteCarloResult) -> None:
    res = run_montecarlo(small_scenario(), 3, ["acor", "pso"], base_seed=5, progress=False,
                         settings=StudySettings(workers=workers, progress=False))
    assert table(res) == table(in_process)
    assert runs_without_wall(res) == runs_without_wall(in_process)  # convergence histories too, bit for bit
    assert res.reach == in_process.reach
    assert res.same_start == in_process.same_start  # the shared-problem curves of Fig. 10 too
    assert all(r.ok for r in res.runs) and len(res.runs) == 6


def test_a_task_that_raises_is_reported_with_its_case_and_seed_and_the_rest_complete() -> None:
    tasks = [StudyTask(f"sqrt-{i}", math.sqrt, (float(v),), case={"family": "toy", "value": v}, seed=i)
             for i, v in enumerate([4, -1, 9, 16])]
    out = run_study(tasks, StudySettings(workers=2, progress=False))
    assert out.results == {"sqrt-0": 2.0, "sqrt-2": 3.0, "sqrt-3": 4.0}
    assert list(out.results) == ["sqrt-0", "sqrt-2", "sqrt-3"]  # the tasks' order, not completion order
    (f,) = out.failures
    assert (f.key, f.seed, dict(f.case)) == ("sqrt-1", 1, {"family": "toy", "value": -1})
    assert f.error == "ValueError: math domain error"
    assert "Traceback" in f.detail
    assert f.line() == "task sqrt-1 seed 1 (family=toy, value=-1) failed: ValueError: math domain error"
    assert out.workers == 2


def test_duplicate_task_keys_are_refused_before_anything_runs() -> None:
    with pytest.raises(ValueError, match="key 'a' given twice"):
        run_study([StudyTask("a", abs, (1,)), StudyTask("a", abs, (2,))], StudySettings(workers=0, progress=False))


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture()
def dask_cluster(tmp_path: Path) -> Iterator[str]:
    """``dask scheduler`` + one ``dask worker`` process on loopback; yields the scheduler address."""
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in sys.path if p)}
    log = (tmp_path / "dask.log").open("w")
    procs = [subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1",
                               "--port", str(port), "--no-dashboard"], stdout=log, stderr=log, env=env)]
    try:
        deadline = time.monotonic() + 60
        while True:  # the scheduler is up once it accepts a connection
            try:
                socket.create_connection(("127.0.0.1", port), timeout=1).close()
                break
            except OSError:
                if time.monotonic() > deadline or procs[0].poll() is not None:
                    pytest.fail(f"dask scheduler did not start: {(tmp_path / 'dask.log').read_text()[-2000:]}")
                time.sleep(0.2)
        procs.append(subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker", address,
                                       "--nworkers", "1", "--nthreads", "1", "--no-dashboard",
                                       "--host", "127.0.0.1"], stdout=log, stderr=log, env=env))
        yield address
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in reversed(procs):
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
        log.close()


def test_montecarlo_command_runs_on_an_existing_dask_scheduler(
    dask_cluster: str, tmp_path: Path, in_process: MonteCarloResult
) -> None:
    sc = tmp_path / "s.json"
    sc.write_text(small_scenario().model_dump_json())
    out = tmp_path / "mc"
    rc = main(["montecarlo", str(sc), "--runs", "3", "--seed", "5", "--out", str(out), "--quiet",
               "--scheduler", dask_cluster])
    assert rc == 0
    rows = pq.read_table(out / "montecarlo.parquet").to_pylist()
    assert [{k: v for k, v in r.items() if k != "wall_s"} for r in rows] == table(in_process)
    doc = json.loads((out / "montecarlo.json").read_text())
    assert doc["summary"]["optimizers"]["acor"]["runs"] == 3


def test_unreachable_scheduler_is_one_line_naming_the_address(tmp_path: Path,
                                                              capsys: pytest.CaptureFixture[str]) -> None:
    address = f"tcp://127.0.0.1:{_free_port()}"  # nothing listens there
    with pytest.raises(OSError, match=f"scheduler: cannot reach {address}"):
        run_study([StudyTask("a", abs, (1,))],
                  StudySettings(scheduler=address, progress=False, connect_timeout_s=2.0))


def test_workers_flag_rejects_a_negative_count(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["montecarlo", "s.json", "--workers", "-1"])
    assert exc.value.code == 2
    assert "--workers" in capsys.readouterr().err
