"""Helpers for the web API tests: the app from ``create_app`` with the in-process simulated fleet."""

from __future__ import annotations

import contextlib
import copy
import json
import select
import socket
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from fastapi.testclient import TestClient

from planner.scenario import minimal_scenario_dict
from web.app import create_app
from web.fleet import SitlFleetProvider
from web.settings import Settings

TEST_HOST = "testserver"
"""The ``Host`` a ``TestClient`` sends: allowed in the settings of :func:`make_client` (``allowed_hosts``)."""


def make_client(tmp_path: Path, **settings: Any) -> TestClient:
    settings.setdefault("allowed_hosts", (TEST_HOST,))
    st = Settings(runs_dir=tmp_path / "runs", run_figures=False, **settings)
    return TestClient(create_app(st, SitlFleetProvider(speedup=50.0)))


def small_scenario(name: str = "tiny") -> dict[str, Any]:
    """A scenario that plans in well under a second (1 segment, a tiny ACO_R)."""
    d = copy.deepcopy(minimal_scenario_dict())
    d["name"] = name
    d["stop"] = {"mode": "segments", "segments": 1}
    d["acor"] = {"archive_size": 10, "new_solutions": 5, "iterations": 2}
    return d


def targetless_scenario2() -> dict[str, Any]:
    """Scenario 2 without its hidden target (50 segments): a run that cannot end before the test aborts it."""
    d = json.loads((Path(__file__).resolve().parents[2] / "scenarios" / "scenario-2.json").read_text())
    d.pop("target")
    d["name"] = "scenario-2 no target"
    d["stop"] = {"mode": "segments", "segments": 50, "time_cap_s": 3600}
    return d


def wait_for(fn: Callable[[], Any], timeout_s: float = 60.0, what: str = "condition") -> Any:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        v = fn()
        if v:
            return v
        time.sleep(0.1)
    raise AssertionError(f"timed out after {timeout_s:g} s waiting for {what}")


def plan_small(c: TestClient, name: str = "tiny") -> dict[str, Any]:
    """Upload the small scenario, plan it and wait until the plan is done; returns the finished job."""
    r = c.post("/scenarios", json=small_scenario(name))
    assert r.status_code == 201, r.text
    r = c.post("/plans", json={"scenario_id": r.json()["id"], "optimizer": "acor", "seed": 3})
    assert r.status_code == 202, r.text
    pid = r.json()["id"]
    return wait_for(lambda: (j := c.get(f"/plans/{pid}").json())["status"] in ("done", "failed") and j,
                    90.0, "the plan")


class LiveServer:
    """``create_app(settings, fleet)`` served by a real uvicorn on 127.0.0.1 (a free port) in a thread.

    ``with LiveServer(settings, fleet) as srv:`` then ``srv.url`` (``http://127.0.0.1:PORT/``) and
    ``srv.ws_url`` (``ws://127.0.0.1:PORT/live``); ``srv.app.state.service`` is the run service.
    """

    def __init__(self, settings: Settings, fleet: Any) -> None:
        import socket

        import uvicorn

        self.app = create_app(settings, fleet)
        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.port = int(self.sock.getsockname()[1])
        self.url = f"http://127.0.0.1:{self.port}/"
        self.ws_url = f"ws://127.0.0.1:{self.port}/live"
        self.server = uvicorn.Server(uvicorn.Config(self.app, log_level="warning", lifespan="on", ws="auto"))
        self.thread: Any = None

    def __enter__(self) -> LiveServer:
        import threading

        self.thread = threading.Thread(target=self.server.run, kwargs={"sockets": [self.sock]}, daemon=True)
        self.thread.start()
        wait_for(lambda: self.server.started or not self.thread.is_alive(), 30.0, "uvicorn to start")
        assert self.server.started, "uvicorn did not start"
        return self

    def __exit__(self, *exc: object) -> None:
        self.server.should_exit = True
        self.thread.join(30.0)
        self.sock.close()
        assert not self.thread.is_alive(), "uvicorn did not stop within 30 s"


class ServeProcess:
    """``mts-gcs serve --sitl 3 --port 0 ARGS`` in a subprocess (this checkout first on the path).

    ``with ServeProcess(runs_dir, "--token-file", f) as s:`` then ``s.url``, ``s.port`` and ``s.pid``
    (for its RSS); the first stdout line names the port the server listens on.
    """

    def __init__(self, runs_dir: Path, *args: str, env: dict[str, str] | None = None) -> None:
        import os
        import sys

        root = Path(__file__).resolve().parents[2]
        path = os.environ.get("PYTHONPATH")
        self.env = {**os.environ, "PYTHONPATH": str(root) + (os.pathsep + path if path else ""), **(env or {})}
        self.cmd = [sys.executable, "-m", "gcs.cli.main", "serve", "--sitl", "3", "--port", "0", "--speedup", "50",
                    "--runs-dir", str(runs_dir), *args]
        self.proc: Any = None
        self.url = ""
        self.port = 0

    @property
    def pid(self) -> int:
        return int(self.proc.pid)

    def __enter__(self) -> ServeProcess:
        import re
        import subprocess

        self.proc = subprocess.Popen(self.cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                     env=self.env)
        line = self.proc.stdout.readline()  # printed once the socket listens (the app starts right after)
        m = re.search(r"at (http://127\.0\.0\.1:(\d+)/)", line)
        if m is None:
            rest = self.proc.stdout.read() if self.proc.poll() is not None else ""
            self.__exit__()
            raise AssertionError(f"mts-gcs serve did not start: {line}{rest}")
        self.url, self.port = m.group(1), int(m.group(2))
        import httpx

        wait_for(lambda: self._healthy(httpx), 60.0, "mts-gcs serve to answer /health")
        return self

    def _healthy(self, httpx: Any) -> bool:
        assert self.proc.poll() is None, f"mts-gcs serve exited with {self.proc.returncode}"
        try:
            return bool(httpx.get(self.url + "health", timeout=2.0).status_code == 200)
        except httpx.HTTPError:
            return False

    def __exit__(self, *exc: object) -> None:
        import subprocess

        if self.proc is None:
            return
        self.proc.terminate()
        try:
            self.proc.wait(20)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(5)
        if self.proc.stdout is not None:
            self.proc.stdout.close()


def post_chunked(port: int, total_bytes: int, block_bytes: int = 65_536) -> tuple[int, bytes, int]:
    """POST a chunked JSON-ish body of ``total_bytes`` over a raw socket; stop sending once the server answers.

    Returns the status, the response bytes and how many body bytes were sent before the answer.
    """
    block = b"[" + b"0," * (block_bytes // 2 - 1) + b"0"
    sent = 0
    got = b""
    with socket.create_connection(("127.0.0.1", port), timeout=30) as s:
        s.sendall(f"POST /scenarios HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nContent-Type: application/json\r\n"
                  "Transfer-Encoding: chunked\r\n\r\n".encode())
        try:
            while sent < total_bytes:
                readable, _, _ = select.select([s], [], [], 0)
                if readable:
                    break
                s.sendall(f"{len(block):x}\r\n".encode() + block + b"\r\n")
                sent += len(block)
            else:
                s.sendall(b"0\r\n\r\n")
        except (BrokenPipeError, ConnectionResetError):
            pass  # the server answered and closed: read what it said
        s.settimeout(30)
        with contextlib.suppress(ConnectionResetError):
            while b"\r\n\r\n" not in got or len(got) < got.index(b"\r\n\r\n") + 60:
                part = s.recv(65536)
                if not part:
                    break
                got += part
    status_line = got.split(b"\r\n", 1)[0]
    assert status_line.startswith(b"HTTP/1.1 "), got[:200]
    return int(status_line.split()[1]), got, sent
