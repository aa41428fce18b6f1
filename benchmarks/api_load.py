"""API latency under load while a closed-loop demo flies (loopback only, bounded).

Starts ``mts-gcs serve --sitl 3`` on a free 127.0.0.1 port, starts scenario 2
through ``POST /run`` and, once the vehicles fly, sends ``GET /vehicles`` at a
fixed rate (open loop: request ``i`` is due at ``t0 + i / rate``, on one of 16 keep-alive
connections of a minimal asyncio HTTP client so the client's own CPU does not limit the rate) for a fixed
duration while one WebSocket client reads ``/live``.  Prints p50/p90/p99/max
latency, the achieved rate, errors, and the WebSocket frames received versus
expected and the gaps in their ``seq`` (dropped frames).  Targets: p99 < 50 ms,
no dropped frames.

Everything goes to 127.0.0.1; at most ``rate * duration`` requests are sent and
the script stops by itself (the server is terminated at the end).

    python benchmarks/api_load.py [--rate 200] [--duration 10] [--speedup 20] [--out benchmarks/results/api_load.json]
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import platform
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import websockets

HOST = "127.0.0.1"


def free_port() -> int:
    with socket.socket() as s:
        s.bind((HOST, 0))
        return int(s.getsockname()[1])


def start_server(port: int, speedup: float, runs_dir: str) -> subprocess.Popen[bytes]:
    exe = shutil.which("mts-gcs")
    cmd = [exe] if exe else [sys.executable, "-m", "gcs.cli.main"]
    return subprocess.Popen([*cmd, "serve", "--sitl", "3", "--host", HOST, "--port", str(port), "--speedup",
                             str(speedup), "--runs-dir", runs_dir], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)


async def wait_until(client: httpx.AsyncClient, path: str, pred: Any, timeout_s: float) -> Any:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        try:
            r = await client.get(path)
            if r.status_code == 200 and pred(r.json()):
                return r.json()
        except httpx.HTTPError:
            pass
        await asyncio.sleep(0.2)
    raise SystemExit(f"timed out waiting for {path}")


async def ws_reader(url: str, stop: asyncio.Event, out: dict[str, Any]) -> None:
    seqs: list[int] = []
    t_first = t_last = None
    async with websockets.connect(url, max_size=2**24) as ws:
        while not stop.is_set():
            try:
                msg = await asyncio.wait_for(ws.recv(), timeout=0.5)
            except TimeoutError:
                continue
            now = time.monotonic()
            t_first = t_first or now
            t_last = now
            seqs.append(json.loads(msg)["seq"])
    gaps = sum(b - a - 1 for a, b in zip(seqs, seqs[1:], strict=False) if b != a + 1)
    span = (t_last - t_first) if t_first and t_last else 0.0
    out.update(frames=len(seqs), dropped=gaps, span_s=span, rate_hz=(len(seqs) - 1) / span if span > 0 else 0.0)


class RawHttp:
    """A minimal keep-alive HTTP/1.1 GET client on asyncio streams (cheap, so the client does not limit the rate)."""

    def __init__(self, host: str, port: int) -> None:
        self.host, self.port = host, port
        self.reader: asyncio.StreamReader | None = None
        self.writer: asyncio.StreamWriter | None = None

    async def open(self) -> RawHttp:
        self.reader, self.writer = await asyncio.open_connection(self.host, self.port)
        return self

    async def get(self, path: str) -> tuple[int, bytes]:
        assert self.reader is not None and self.writer is not None
        self.writer.write(f"GET {path} HTTP/1.1\r\nHost: {self.host}\r\n\r\n".encode())
        status = int((await self.reader.readline()).split()[1])
        length = 0
        while True:
            line = await self.reader.readline()
            if line in (b"\r\n", b""):
                break
            k, _, v = line.decode("latin-1").partition(":")
            if k.strip().lower() == "content-length":
                length = int(v)
        return status, await self.reader.readexactly(length)

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()


async def load(base: str, rate: float, duration_s: float, ws_url: str, connections: int) -> dict[str, Any]:
    host, port = base.removeprefix("http://").split(":")
    async with httpx.AsyncClient(base_url=base, timeout=5.0) as client:
        r = await client.post("/run", json={"scenario_id": "scenario-2", "seed": 3})
        if r.status_code != 202:
            raise SystemExit(f"POST /run: {r.status_code} {r.text}")
        await wait_until(client, "/run", lambda s: s["phase"] == "flying", 90.0)
        pool: asyncio.Queue[RawHttp] = asyncio.Queue()
        conns = [await RawHttp(host, int(port)).open() for _ in range(connections)]
        for c in conns:
            await c.get("/vehicles")  # warm
            pool.put_nowait(c)
        stop = asyncio.Event()
        ws_out: dict[str, Any] = {}
        ws_task = asyncio.ensure_future(ws_reader(ws_url, stop, ws_out))
        await asyncio.sleep(0.5)
        n = int(rate * duration_s)
        lat: list[float] = []
        wait: list[float] = []
        errors: list[str] = []
        phases: set[str] = set()

        async def one(t_send: float) -> None:
            conn = await pool.get()
            t = time.perf_counter()
            wait.append(t - t_send)
            try:
                status, body = await asyncio.wait_for(conn.get("/vehicles"), 5.0)
                if status != 200 or not body.startswith(b"["):
                    errors.append(str(status))
                else:
                    lat.append(time.perf_counter() - t)
                pool.put_nowait(conn)
            except (OSError, TimeoutError, asyncio.IncompleteReadError, ValueError, IndexError) as exc:
                errors.append(type(exc).__name__)
                conn.close()
                pool.put_nowait(await RawHttp(host, int(port)).open())

        t0 = time.perf_counter() + 0.05
        tasks = []
        for i in range(n):
            t_send = t0 + i / rate
            delay = t_send - time.perf_counter()
            if delay > 0:
                await asyncio.sleep(delay)
            tasks.append(asyncio.ensure_future(one(t_send)))
            if i % int(rate) == 0:
                tasks.append(asyncio.ensure_future(_phase(client, phases)))
        await asyncio.gather(*tasks)
        wall = time.perf_counter() - t0
        await asyncio.sleep(0.3)
        stop.set()
        await ws_task
        for c in conns:
            c.close()
        await client.post("/run/abort")
    a = np.array(lat) * 1000.0
    w = np.array(wait) * 1000.0
    return {
        "requests": n, "ok": len(lat), "errors": len(errors), "error_kinds": sorted(set(errors)),
        "achieved_rate_per_s": n / wall, "wall_s": wall, "connections": connections,
        "latency_ms": {"p50": float(np.percentile(a, 50)), "p90": float(np.percentile(a, 90)),
                       "p99": float(np.percentile(a, 99)), "max": float(a.max()), "mean": float(a.mean())},
        "client_queue_wait_ms": {"p50": float(np.percentile(w, 50)), "p99": float(np.percentile(w, 99))},
        "run_phases_seen": sorted(phases), "websocket": ws_out,
    }


async def _phase(client: httpx.AsyncClient, phases: set[str]) -> None:
    try:
        phases.add((await client.get("/run")).json()["phase"])
    except (httpx.HTTPError, KeyError, ValueError):
        pass


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rate", type=float, default=200.0)
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--speedup", type=float, default=20.0)
    ap.add_argument("--connections", type=int, default=16, help="keep-alive connections of the load client")
    ap.add_argument("--out", default=str(Path(__file__).resolve().parent / "results" / "api_load.json"))
    args = ap.parse_args()
    if not (0 < args.rate <= 1000 and 0 < args.duration <= 60):
        raise SystemExit("--rate must be in (0, 1000] and --duration in (0, 60] (bounded load)")
    port = free_port()
    base = f"http://{HOST}:{port}"
    with tempfile.TemporaryDirectory() as runs:
        proc = start_server(port, args.speedup, runs)
        try:
            t0 = time.monotonic()
            while True:
                try:
                    if httpx.get(base + "/health", timeout=1.0).status_code == 200:
                        break
                except httpx.HTTPError:
                    pass
                if proc.poll() is not None or time.monotonic() - t0 > 40:
                    raise SystemExit("server did not start: " + (proc.stderr.read().decode() if proc.stderr else ""))
                time.sleep(0.2)
            res = asyncio.run(load(base, args.rate, args.duration, f"ws://{HOST}:{port}/live",
                                   max(1, min(args.connections, 64))))
        finally:
            proc.terminate()
            try:
                proc.wait(20)
            except subprocess.TimeoutExpired:
                proc.kill()
    live_hz = 10.0
    ws = res["websocket"]
    res.update(rate_target_per_s=args.rate, duration_s=args.duration, speedup=args.speedup,
               machine={"python": platform.python_version(), "cpus": os.cpu_count(),
                        "loadavg": list(os.getloadavg())})
    lm = res["latency_ms"]
    print(f"GET /vehicles at {args.rate:g}/s for {args.duration:g} s while scenario 2 flies (speed-up {args.speedup:g}):")
    print(f"  {res['ok']}/{res['requests']} ok, {res['errors']} errors, achieved {res['achieved_rate_per_s']:.1f}/s")
    print(f"  latency p50 {lm['p50']:.2f} ms  p90 {lm['p90']:.2f} ms  p99 {lm['p99']:.2f} ms  max {lm['max']:.2f} ms"
          f"  (target p99 < 50 ms: {'met' if lm['p99'] < 50 else 'MISSED'})")
    cw = res["client_queue_wait_ms"]
    print(f"  (latency = request written to response read on a free keep-alive connection; waiting for one: "
          f"p50 {cw['p50']:.2f} ms, p99 {cw['p99']:.2f} ms)")
    print(f"  run phases seen during the load: {', '.join(res['run_phases_seen'])}")
    print(f"  WebSocket /live: {ws['frames']} frames in {ws['span_s']:.1f} s = {ws['rate_hz']:.1f} Hz "
          f"(server rate {live_hz:g} Hz), dropped (seq gaps) {ws['dropped']}")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=2) + "\n")
    print(f"wrote {out}")
    return 0 if lm["p99"] < 50 and ws["dropped"] == 0 and res["errors"] == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
