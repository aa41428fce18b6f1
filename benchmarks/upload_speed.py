"""Mission upload-and-verify speed: mts-gcs vs MAVSDK 4.x on loopback (not a test: prints a table, writes JSON).

What is timed, per repetition: three vehicles at once, each gets its own 200-item mission
(home, takeoff, waypoints, a DO_CHANGE_SPEED every 20 items, final loiter; ``current = 1``
on item 0, which MAVSDK requires), uploaded and then verified by downloading it again and
comparing item by item after float32 rounding (``gcs.mission.compare.compare_items``).

* **ours**: :func:`gcs.mission.fleet_upload.upload_and_verify` over three :class:`gcs.link.connection.MavLink`
  (``udp:`` links), one asyncio loop, the three vehicles concurrently; its default retry
  policy (6 attempts, 0.5 s backoff doubling), a lost final ``MISSION_ACK`` settled by the
  verification download.
* **MAVSDK**: three ``Mavsdk`` instances (ground-station configuration, ``udpout://``), one
  per vehicle, the three ``MissionRawAsync.upload_mission`` + ``download_mission`` pipelines
  **concurrently** (``asyncio.gather``; each blocking MAVSDK call runs in an executor thread).
  The same retry logic as ours is wrapped around it: a failed upload is retried after the
  same backoff, an upload ``TIMEOUT`` is first settled by a download, a failed download is
  retried; the comparison is the same function.

The vehicles are the simulated ArduPlanes of ``sitl_stub`` (3 vehicles, real UDP on
127.0.0.1), run in a **separate process** (a vehicle is not part of the GCS; on this 2-core
machine the stub gets a core of its own), a fresh stub per tool and loss level, same seed
for both tools.  ``--loss`` is the stub's per-packet drop probability, applied in **both
directions** (so a request/item round trip fails with ``1 - (1 - p)^2``).  Connecting
(heartbeat discovery) is not timed; one untimed warm-up repetition per block precedes
the timed ones.  Reported: median (min-max) wall time over the repetitions, the upload and
verify parts (median over vehicles and repetitions), retries, failures; and the CPU seconds
the GCS process and the stub process used per repetition.

``--profile`` also runs ours at 0 % loss under cProfile and prints where the GCS time goes.

Run ``python benchmarks/upload_speed.py`` from the repository root (~20 minutes: 20 % loss
is slow for both tools, see the table); results go to ``benchmarks/results/upload_speed.json``.
``--quick`` runs 0 % and 5 % only, with fewer repetitions.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import cProfile
import io
import json
import math
import multiprocessing as mp
import os
import platform
import pstats
import statistics
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, replace
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import mavsdk  # noqa: E402
from mavsdk import logging as mavsdk_logging  # noqa: E402
from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync  # noqa: E402
from mavsdk.plugins.mission_raw import MissionRawError, MissionRawResult  # noqa: E402
from pymavlink.dialects.v20 import ardupilotmega as mavlink2  # noqa: E402

from gcs.files.atomic import atomic_write_text  # noqa: E402
from gcs.link.connection import MavLink  # noqa: E402
from gcs.mission.compare import compare_items  # noqa: E402
from gcs.mission.fleet_upload import DEFAULT_DOWNLOAD_CONFIG, upload_and_verify  # noqa: E402
from gcs.mission.mavsdk_bridge import from_mavsdk, mavsdk_vehicle, to_mavsdk  # noqa: E402
from gcs.mission.upload_report import RetryPolicy  # noqa: E402
from gcs.protocol import MissionItemInt, TransferConfig  # noqa: E402
from sitl_stub.server import SitlFleet, SitlOptions  # noqa: E402

RESULTS = ROOT / "benchmarks" / "results" / "upload_speed.json"
LAT0_E7 = -353632620
LON0_E7 = 1491652370
FRAME_REL = mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT


# --------------------------------------------------------------------------- missions


def make_mission(n_items: int, vehicle: int, rep: int) -> list[MissionItemInt]:
    """``n_items`` items (>= 4): home, takeoff, waypoints with DO_CHANGE_SPEED every 20, loiter."""
    if n_items < 4:
        raise ValueError(f"n_items: expected >= 4, got {n_items}")
    dy = 3_000 * vehicle
    items = [
        MissionItemInt(seq=0, frame=mavlink2.MAV_FRAME_GLOBAL, command=mavlink2.MAV_CMD_NAV_WAYPOINT, current=1,
                       x=LAT0_E7, y=LON0_E7, z=584.3),
        MissionItemInt(seq=1, frame=FRAME_REL, command=mavlink2.MAV_CMD_NAV_TAKEOFF, param1=15.0,
                       x=LAT0_E7 + 900, y=LON0_E7 + dy, z=60.0 + 0.1 * rep),
    ]  # fmt: skip
    for seq in range(2, n_items - 1):
        if seq % 20 == 0:
            items.append(MissionItemInt(seq=seq, frame=FRAME_REL, command=mavlink2.MAV_CMD_DO_CHANGE_SPEED,
                                        param1=0.0, param2=18.0 + 0.1 * (seq % 7), param3=-1.0))  # fmt: skip
        else:
            items.append(MissionItemInt(seq=seq, frame=FRAME_REL, command=mavlink2.MAV_CMD_NAV_WAYPOINT,
                                        param2=30.1 + 0.01 * seq, x=LAT0_E7 + 4_000 * seq + 7 * rep,
                                        y=LON0_E7 + dy + (1_500 if seq % 2 else -1_500), z=100.0 + 0.1 * seq))  # fmt: skip
    items.append(MissionItemInt(seq=n_items - 1, frame=FRAME_REL, command=mavlink2.MAV_CMD_NAV_LOITER_UNLIM,
                                param3=80.5, x=LAT0_E7 + 4_000 * n_items, y=LON0_E7 + dy, z=120.0))  # fmt: skip
    return items


# --------------------------------------------------------------------------- stub process


def _serve_stub(n: int, loss: float, latency_s: float, seed: int, conn: Connection) -> None:
    """Child process: run a ``SitlFleet`` until the parent writes to ``conn``."""

    async def main() -> None:
        fleet = SitlFleet(n, base_port=0, options=SitlOptions(loss=loss, latency_s=latency_s, seed=seed))
        await fleet.start()
        conn.send(list(fleet.ports))
        stop = asyncio.Event()
        asyncio.get_running_loop().add_reader(conn.fileno(), stop.set)
        await stop.wait()
        os._exit(0)  # no graceful fleet.stop(): nothing to save, and it can hang on 3.11 (tests/test_link.py)

    asyncio.run(main())


def _cpu_s(pid: int) -> float:
    """User + system CPU seconds of process ``pid`` (Linux ``/proc``; NaN elsewhere)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return math.nan


class StubProcess:
    """A ``SitlFleet`` of ``n`` vehicles in a child process (context manager, ``ports``, ``cpu_s()``)."""

    def __init__(self, n: int, loss: float, seed: int, latency_s: float = 0.0) -> None:
        ctx = mp.get_context("spawn")
        self._conn, child = ctx.Pipe()
        self._proc = ctx.Process(target=_serve_stub, args=(n, loss, latency_s, seed, child), daemon=True)
        self.ports: list[int] = []

    def __enter__(self) -> StubProcess:
        self._proc.start()
        if not self._conn.poll(30.0):
            self._proc.terminate()
            raise RuntimeError("stub process did not report its ports within 30 s")
        self.ports = list(self._conn.recv())
        return self

    def cpu_s(self) -> float:
        return _cpu_s(self._proc.pid) if self._proc.pid is not None else math.nan

    def __exit__(self, *exc: object) -> None:
        try:
            self._conn.send("stop")
        except OSError:
            pass
        self._proc.join(5.0)
        if self._proc.is_alive():
            self._proc.terminate()
            self._proc.join(5.0)


# --------------------------------------------------------------------------- results


@dataclass(frozen=True)
class VehicleTiming:
    """One vehicle of one repetition."""

    ok: bool
    upload_s: float
    verify_s: float
    upload_attempts: int
    download_attempts: int
    final_ack_lost: bool
    detail: str


@dataclass(frozen=True)
class Trial:
    """One timed repetition: three vehicles uploaded and verified."""

    tool: str
    loss: float
    latency_ms: float
    rep: int
    wall_s: float
    gcs_cpu_s: float
    stub_cpu_s: float
    vehicles: tuple[VehicleTiming, ...]

    @property
    def ok(self) -> bool:
        return all(v.ok for v in self.vehicles)


# --------------------------------------------------------------------------- ours


#: ``ours-fixed``: the spec's fixed timers and one download request in flight (the previous behaviour).
FIXED_UPLOAD = TransferConfig(adaptive_timers=False)
FIXED_DOWNLOAD = replace(DEFAULT_DOWNLOAD_CONFIG, adaptive_timers=False, download_window=1)


async def _ours_block(ports: Sequence[int], stub: StubProcess, cond: Condition, n_items: int, reps: int,
                      profile: cProfile.Profile | None = None, fixed: bool = False) -> list[Trial]:  # fmt: skip
    loss = cond.loss
    links = [MavLink(f"udp:127.0.0.1:{p}", name=f"vehicle-{i + 1}") for i, p in enumerate(ports)]
    trials: list[Trial] = []
    try:
        for link in links:
            await link.open()
        for link in links:
            await link.wait_heartbeat(10.0)
        for rep in range(-1 if loss == 0.0 and cond.latency_ms == 0 else 0, reps):  # rep -1: warm-up, not recorded
            missions = [make_mission(n_items, v, rep + 1) for v in range(len(links))]
            cpu0, stub0, t0 = time.process_time(), stub.cpu_s(), time.perf_counter()
            if profile is not None and rep >= 0:
                profile.enable()
            configs: dict[str, Any] = {"upload_config": FIXED_UPLOAD, "download_config": FIXED_DOWNLOAD} if fixed else {}
            result = await upload_and_verify(links, missions, **configs)
            if profile is not None and rep >= 0:
                profile.disable()
            wall = time.perf_counter() - t0
            if rep < 0:
                continue
            vehicles = tuple(
                VehicleTiming(
                    ok=v.ok,
                    upload_s=v.upload_s,
                    verify_s=v.verify_s,
                    upload_attempts=sum(1 for a in v.attempts if a.phase == "upload"),
                    download_attempts=sum(1 for a in v.attempts if a.phase == "download"),
                    final_ack_lost=any("final MISSION_ACK" in note for note in v.notes),
                    detail=v.summary(),
                )
                for v in result.vehicles
            )
            trials.append(Trial("ours-fixed" if fixed else "ours", loss, cond.latency_ms, rep, wall,
                                time.process_time() - cpu0, stub.cpu_s() - stub0, vehicles))  # fmt: skip
    finally:
        for link in links:
            await link.close()
    return trials


# --------------------------------------------------------------------------- MAVSDK


class _MavsdkLog:
    """Swallows MAVSDK's own console log; keeps warnings and errors (called from MAVSDK threads)."""

    def __init__(self) -> None:
        self.lines: list[str] = []
        self._lock = threading.Lock()

    def __call__(self, level: Any, message: str, file: str | None, line: int) -> bool:
        if level >= mavsdk_logging.LogLevel.WARN:
            with self._lock:
                self.lines.append(f"{level.name}: {message} ({file}:{line})")
        return True


async def _mavsdk_vehicle(plugin: MissionRawAsync, items: list[MissionItemInt], retry: RetryPolicy) -> VehicleTiming:
    """Upload with retries (a TIMEOUT settled by a download first), then download and compare."""
    sent = to_mavsdk(items)
    t0 = time.perf_counter()
    up_attempts = down_attempts = 0
    got: list[MissionItemInt] | None = None
    failures: list[str] = []

    async def fetch() -> list[MissionItemInt] | None:
        nonlocal down_attempts
        for k in range(retry.max_attempts):
            down_attempts += 1
            try:
                return from_mavsdk(await plugin.download_mission())
            except MissionRawError as exc:
                failures.append(f"download {exc.result.name}")
                if k + 1 < retry.max_attempts:
                    await asyncio.sleep(retry.backoff_s(k))
        return None

    uploaded = ack_lost = False
    for k in range(retry.max_attempts):
        up_attempts += 1
        try:
            await plugin.upload_mission(sent)
            uploaded = True
            break
        except MissionRawError as exc:
            failures.append(f"upload {exc.result.name}")
            if exc.result == MissionRawResult.TIMEOUT:
                got = await fetch()
                if got is not None and not compare_items(items, got):
                    uploaded = ack_lost = True
                    failures.append("final MISSION_ACK lost; the download matches")
                    break
                got = None
            if k + 1 < retry.max_attempts:
                await asyncio.sleep(retry.backoff_s(k))
    t_up = time.perf_counter()
    detail = "; ".join(failures)
    if not uploaded:
        return VehicleTiming(False, t_up - t0, 0.0, up_attempts, down_attempts, ack_lost, detail)
    if got is None:
        got = await fetch()
    t_end = time.perf_counter()
    detail = "; ".join(failures)
    if got is None:
        return VehicleTiming(False, t_up - t0, t_end - t_up, up_attempts, down_attempts, ack_lost, detail)
    mismatches = compare_items(items, got)
    ok = not mismatches
    if not ok:
        detail = f"{len(mismatches)} differences, first: {mismatches[0]}"
    return VehicleTiming(ok, t_up - t0, t_end - t_up, up_attempts, down_attempts, ack_lost, detail)


async def _mavsdk_block(ports: Sequence[int], stub: StubProcess, cond: Condition, n_items: int, reps: int) -> list[Trial]:
    loss = cond.loss
    trials: list[Trial] = []
    retry = RetryPolicy()
    async with contextlib.AsyncExitStack() as stack:
        connected = await asyncio.gather(
            *(stack.enter_async_context(mavsdk_vehicle(f"udpout://127.0.0.1:{port}", timeout_s=10.0)) for port in ports)
        )
        plugins = [v.mission_raw for v in connected]
        for rep in range(-1 if loss == 0.0 and cond.latency_ms == 0 else 0, reps):  # rep -1: warm-up, not recorded
            missions = [make_mission(n_items, v, rep + 1) for v in range(len(ports))]
            cpu0, stub0, t0 = time.process_time(), stub.cpu_s(), time.perf_counter()
            vehicles = await asyncio.gather(
                *(_mavsdk_vehicle(p, m, retry) for p, m in zip(plugins, missions, strict=True))
            )
            wall = time.perf_counter() - t0
            if rep >= 0:
                trials.append(Trial("mavsdk", loss, cond.latency_ms, rep, wall, time.process_time() - cpu0, stub.cpu_s() - stub0,
                                    tuple(vehicles)))  # fmt: skip
    return trials


# --------------------------------------------------------------------------- driver


@dataclass(frozen=True)
class Condition:
    """One link condition: loss probability (both directions) and one-way latency."""

    loss: float
    latency_ms: float = 0.0

    @property
    def key(self) -> str:
        return f"{self.loss:g}" if self.latency_ms == 0 else f"{self.loss:g}/{self.latency_ms:g}ms"

    @property
    def label(self) -> str:
        return f"{100 * self.loss:g} % loss" + (f", {self.latency_ms:g} ms" if self.latency_ms else "")


TOOLS = ("ours", "ours-fixed", "mavsdk")


def run_block(tool: str, cond: Condition | float, n_vehicles: int, n_items: int, reps: int, seed: int,
              profile: cProfile.Profile | None = None) -> list[Trial]:  # fmt: skip
    cond = cond if isinstance(cond, Condition) else Condition(float(cond))
    with StubProcess(n_vehicles, cond.loss, seed, cond.latency_ms / 1000.0) as stub:
        if tool in ("ours", "ours-fixed"):
            return asyncio.run(_ours_block(stub.ports, stub, cond, n_items, reps, profile, tool == "ours-fixed"))
        return asyncio.run(_mavsdk_block(stub.ports, stub, cond, n_items, reps))


def _median(values: Sequence[float]) -> float:
    return float(statistics.median(values)) if values else math.nan


def summarize(trials: Sequence[Trial]) -> dict[str, Any]:
    walls = [t.wall_s for t in trials]
    vehicles = [v for t in trials for v in t.vehicles]
    return {
        "reps": len(trials),
        "median_s": _median(walls),
        "min_s": min(walls) if walls else math.nan,
        "max_s": max(walls) if walls else math.nan,
        "all_ok": all(t.ok for t in trials),
        "failed_vehicles": sum(1 for v in vehicles if not v.ok),
        "median_upload_s": _median([v.upload_s for v in vehicles]),
        "median_verify_s": _median([v.verify_s for v in vehicles]),
        "upload_retries": sum(v.upload_attempts - 1 for v in vehicles),
        "download_retries": sum(max(0, v.download_attempts - 1) for v in vehicles),
        "final_acks_lost": sum(1 for v in vehicles if v.final_ack_lost),
        "median_gcs_cpu_s": _median([t.gcs_cpu_s for t in trials]),
        "median_stub_cpu_s": _median([t.stub_cpu_s for t in trials]),
    }


def profile_report(profile: cProfile.Profile, top: int = 25) -> tuple[str, list[dict[str, Any]]]:
    stream = io.StringIO()
    stats = pstats.Stats(profile, stream=stream)
    stats.sort_stats("tottime").print_stats(top)
    rows = []
    raw: dict[Any, Any] = stats.stats  # type: ignore[attr-defined]
    total = sum(v[2] for v in raw.values())
    for (file, line, func), (_cc, ncalls, tottime, cumtime, _callers) in sorted(
        raw.items(), key=lambda kv: kv[1][2], reverse=True
    )[:top]:
        rows.append({"function": f"{Path(file).name}:{line}({func})", "ncalls": ncalls,
                     "tottime_s": round(tottime, 4), "cumtime_s": round(cumtime, 4)})  # fmt: skip
    return f"profiled total own time {total:.3f} s\n" + stream.getvalue(), rows


def _parse_conditions(ap: argparse.ArgumentParser, losses: str, latencies: str) -> list[Condition]:
    try:
        conds = [Condition(float(x)) for x in losses.split(",") if x.strip()]
        conds += [Condition(0.0, float(x)) for x in latencies.split(",") if x.strip()]
    except ValueError:
        ap.error(f"--loss / --latency-ms: expected comma-separated numbers, got {losses!r} / {latencies!r}")
    for c in conds:
        if not (0.0 <= c.loss < 1.0 and 0.0 <= c.latency_ms <= 5000.0):
            ap.error(f"--loss / --latency-ms: expected loss in [0, 1) and latency in [0, 5000] ms, got {c}")
    if not conds:
        ap.error("--loss / --latency-ms: expected at least one condition")
    return conds


def _counts(ap: argparse.ArgumentParser, name: str, text: str, n: int) -> list[int]:
    try:
        values = [int(x) for x in text.split(",")]
    except ValueError:
        ap.error(f"{name}: expected comma-separated counts, got {text!r}")
    if len(values) not in (1, n) or min(values) < 1:
        ap.error(f"{name}: expected 1 or {n} counts >= 1 (one per condition), got {values}")
    return values * n if len(values) == 1 else values


def _table(conds: Sequence[Condition], summary: dict[str, dict[str, Any]]) -> list[list[str]]:
    rows = [["condition", "ours median [s] (min-max)", "fixed timers [s]", "MAVSDK [s]", "ours/MAVSDK",
             "ours/fixed", "up / verify ours | fixed | MAVSDK [s]", "retries up/down ours|fixed|MAVSDK",
             "failed vehicles ours|fixed|MAVSDK"]]  # fmt: skip
    for c in conds:
        o, f, m = (summary.get(f"{t}@{c.key}") for t in TOOLS)

        def cell(s: dict[str, Any] | None, minmax: bool = False) -> str:
            if not s:
                return "-"
            return f"{s['median_s']:.3f}" + (f" ({s['min_s']:.2f}-{s['max_s']:.2f})" if minmax else "")

        def ratio(a: dict[str, Any] | None, b: dict[str, Any] | None) -> str:
            return f"{a['median_s'] / b['median_s']:.2f}" if a and b and b["median_s"] > 0 else "-"

        def split(s: dict[str, Any] | None) -> str:
            return f"{s['median_upload_s']:.2f}/{s['median_verify_s']:.2f}" if s else "-"

        def retries(s: dict[str, Any] | None) -> str:
            return f"{s['upload_retries']}/{s['download_retries']}" if s else "-"

        def failed(s: dict[str, Any] | None) -> str:
            return str(s["failed_vehicles"]) if s else "-"

        rows.append([c.label, cell(o, True), cell(f), cell(m), ratio(o, m), ratio(o, f),
                     " | ".join(split(x) for x in (o, f, m)), " | ".join(retries(x) for x in (o, f, m)),
                     " | ".join(failed(x) for x in (o, f, m))])  # fmt: skip
    return rows


def _targets(summary: dict[str, dict[str, Any]]) -> dict[str, bool]:
    """The issue-16 targets that the run measured."""
    checks: dict[str, bool] = {}

    def med(tool: str, key: str) -> float | None:
        s = summary.get(f"{tool}@{key}")
        return None if s is None or not s["all_ok"] else float(s["median_s"])

    for key, limit in (("0.2", 20.0), ("0.05", 5.0)):
        if (v := med("ours", key)) is not None or f"ours@{key}" in summary:
            checks[f"ours {100 * float(key):g} % loss <= {limit:g} s"] = v is not None and v <= limit
    o, m = med("ours", "0"), med("mavsdk", "0")
    if "ours@0" in summary and "mavsdk@0" in summary:
        checks["ours 0 % <= MAVSDK"] = o is not None and m is not None and o <= m
    for key in ("0/20ms", "0/200ms"):
        o, f = med("ours", key), med("ours-fixed", key)
        if f"ours@{key}" in summary and f"ours-fixed@{key}" in summary:
            checks[f"ours {key} <= fixed timers"] = o is not None and f is not None and o <= f
    return checks


def main(argv: list[str] | None = None) -> int:
    doc = __doc__ or ""
    ap = argparse.ArgumentParser(description=doc.splitlines()[0])
    ap.add_argument("--loss", default="0,0.05,0.2", help="comma-separated loss probabilities at 0 latency")
    ap.add_argument("--latency-ms", default="20,200", help="comma-separated one-way latencies at 0 %% loss")
    ap.add_argument("--reps", default="5,3,3,2,1", help="timed repetitions per round and condition")
    ap.add_argument("--rounds", default="3,2,1,1,1",
                    help="rounds per condition, each a fresh stub per tool, tool order rotating")  # fmt: skip
    ap.add_argument("--vehicles", type=int, default=3)
    ap.add_argument("--items", type=int, default=200)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--tools", default=",".join(TOOLS), help=f"comma-separated subset of {', '.join(TOOLS)}")
    ap.add_argument("--quick", action="store_true", help="0 %% and 5 %% loss only, fewer repetitions")
    ap.add_argument("--profile", action="store_true", help="also cProfile ours at 0 %% loss (CPU time)")
    ap.add_argument("--out", type=Path, default=RESULTS)
    args = ap.parse_args(argv)
    if args.quick:
        args.loss, args.latency_ms, args.reps, args.rounds = "0,0.05", "", "3,3", "2,1"
    conds = _parse_conditions(ap, args.loss, args.latency_ms)
    reps_list = _counts(ap, "--reps", args.reps, len(conds))
    rounds_list = _counts(ap, "--rounds", args.rounds, len(conds))
    tools = [t.strip() for t in args.tools.split(",") if t.strip()]
    for t in tools:
        if t not in TOOLS:
            ap.error(f"--tools: expected a subset of {', '.join(TOOLS)}, got {t!r}")

    log = _MavsdkLog()
    mavsdk_logging.log_subscribe(log)
    print(f"{args.vehicles} vehicles x {args.items} items, upload + verify, stub in its own process, "
          f"loss both directions; MAVSDK {mavsdk.__version__}: {args.vehicles} instances concurrently", flush=True)  # fmt: skip
    trials: list[Trial] = []
    summary: dict[str, dict[str, Any]] = {}
    for cond, reps, rounds in zip(conds, reps_list, rounds_list, strict=True):
        blocks: dict[str, list[Trial]] = {tool: [] for tool in tools}
        for r in range(rounds):
            order = tools[r % len(tools):] + tools[: r % len(tools)]
            for tool in order:
                t0 = time.perf_counter()
                block = run_block(tool, cond, args.vehicles, args.items, reps, args.seed + r)
                blocks[tool].extend(block)
                s = summarize(block)
                print(f"  round {r + 1}/{rounds} {tool:10s} {cond.label:16s}: median {s['median_s']:.3f} s "
                      f"({s['min_s']:.3f}-{s['max_s']:.3f}), ok={s['all_ok']}  [{time.perf_counter() - t0:.0f} s]",
                      flush=True)  # fmt: skip
        for tool in tools:
            trials.extend(blocks[tool])
            summary[f"{tool}@{cond.key}"] = summarize(blocks[tool])

    profile_rows: list[dict[str, Any]] = []
    if args.profile:
        prof = cProfile.Profile(time.process_time)  # CPU, not wall: waiting on the stub is not GCS cost
        run_block("ours", 0.0, args.vehicles, args.items, 3, args.seed, prof)
        text, profile_rows = profile_report(prof)
        print("\ncProfile of ours at 0 % loss (GCS process CPU, 3 repetitions), by own time:")
        print(text)

    rows = _table(conds, summary)
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    print()
    for k, r in enumerate(rows):
        print(" | ".join(c.rjust(w) for c, w in zip(r, widths, strict=True)))
        if k == 0:
            print("-+-".join("-" * w for w in widths))
    print("\nCPU per repetition (median): " + ", ".join(
        f"{k}: GCS {v['median_gcs_cpu_s']:.2f} s, stub {v['median_stub_cpu_s']:.2f} s" for k, v in summary.items()))  # fmt: skip
    checks = _targets(summary)
    print("targets: " + ", ".join(f"{k}: {'met' if v else 'NOT met'}" for k, v in checks.items()))
    if log.lines:
        print(f"MAVSDK warnings/errors logged: {len(log.lines)}, e.g. {sorted(set(log.lines))[:3]}")

    out = {
        "what": f"{args.vehicles} vehicles x {args.items} items upload + verify (download + compare), loopback UDP",
        "machine": {
            "platform": platform.platform(),
            "python": platform.python_version(),
            "cpus": os.cpu_count(),
            "loadavg": os.getloadavg(),
        },
        "mavsdk_version": mavsdk.__version__,
        "setup": {
            "stub": "sitl_stub.SitlFleet in a separate process, loss both directions, latency each way",
            "ours": "gcs.mission.fleet_upload.upload_and_verify, 3 MavLink, concurrently; RTT-adaptive timers, "
                    "upload push (ArduPilot heartbeat), download window 5",
            "ours-fixed": "the same with TransferConfig(adaptive_timers=False) and download_window=1 (spec timers)",
            "mavsdk": "3 Mavsdk instances (udpout), MissionRaw upload+download, concurrently, same retry logic",
            "warmup_reps": "1 per round at 0 % loss and 0 latency, none otherwise",
            "seed": f"{args.seed} + round index (same for every tool)",
            "reps_per_round": dict(zip([c.key for c in conds], reps_list, strict=True)),
            "rounds": dict(zip([c.key for c in conds], rounds_list, strict=True)),
        },
        "summary": summary,
        "targets": checks,
        "trials": [asdict(t) | {"ok": t.ok} for t in trials],
        "mavsdk_log": sorted(set(log.lines))[:50],
        "profile_ours_0_loss_top": profile_rows,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(args.out, json.dumps(out, indent=1) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
