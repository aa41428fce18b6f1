"""Re-base a flown mission on real ArduPlane SITL with the rolling window (bridge, SET_CURRENT, window).

Usage: ``python benchmarks/arduplane_window_rebase.py [--base-port 7760] [--speedup 8]``; needs the binary
of ``ARDUPLANE_DIR`` (default ``../shared/tools/arduplane``).  Starts one instance, uploads a takeoff
and a 24-waypoint zigzag, flies AUTO, and while the aircraft flies item ~45 replaces the mission by a
window of at most ``--cap`` items (the rest + 10 new waypoints) exactly as the runner does.  Prints
the deviation from the planned polyline (max and p95, m) before, during (60 s after) and after the
re-base, the waypoint the aircraft went to next (by position) and whether it was the right one,
the MISSION_CURRENT sequence, and the download compared with the window.  Kills the instance.
"""

from __future__ import annotations

import argparse
import asyncio
import math
import os
import signal
import subprocess
import time
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")
import numpy as np  # noqa: E402
from pymavlink.dialects.v20 import ardupilotmega as mav  # noqa: E402

from gcs.geo.local_frame import GeoOrigin, LocalFrame  # noqa: E402
from gcs.link.connection import MavLink  # noqa: E402
from gcs.mission.build import build_vehicle_mission  # noqa: E402
from gcs.mission.fleet_upload import upload_vehicle  # noqa: E402
from gcs.mission.mav_codes import MAV_CMD_NAV_WAYPOINT  # noqa: E402
from gcs.mission.options import MissionOptions  # noqa: E402
from gcs.mission.transfer import download, set_current  # noqa: E402
from gcs.mission.upload_report import RetryPolicy  # noqa: E402
from gcs.mission.window import Roll, plan_roll, renumber  # noqa: E402

HOME = GeoOrigin(-35.363261, 149.165230, 584.0)


def _zigzag(n: int, leg_m: float = 450.0) -> np.ndarray:
    """Samples ``[t, x, y, heading, speed]`` of a zigzag north-east (corners every leg)."""
    pts = [(0.0, 0.0)]
    for k in range(n):
        x, y = pts[-1]
        ang = math.radians(60.0 if k % 2 == 0 else 20.0)
        pts.append((x + leg_m * math.cos(ang), y + leg_m * math.sin(ang)))
    rows, t = [], 0.0
    for (x0, y0), (x1, y1) in zip(pts, pts[1:], strict=False):
        h = math.atan2(y1 - y0, x1 - x0)
        rows.append([t, x0, y0, h, 22.0])
        t += math.hypot(x1 - x0, y1 - y0) / 22.0
    rows.append([t, *pts[-1], rows[-1][3], 22.0])
    return np.array(rows)


def _deviation_m(xy: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Distance of each point to the polyline ``poly`` (the planned path)."""
    a, b = poly[:-1], poly[1:]
    ab = b - a
    out = np.full(len(xy), np.inf)
    for i in range(len(a)):
        L2 = float(ab[i] @ ab[i]) or 1.0
        u = np.clip(((xy - a[i]) @ ab[i]) / L2, 0.0, 1.0)
        out = np.minimum(out, np.hypot(*(xy - (a[i] + u[:, None] * ab[i])).T))
    return out


async def main(args: argparse.Namespace) -> None:
    tools = Path(os.environ.get("ARDUPLANE_DIR", "/work/shared/tools/arduplane"))
    proc = subprocess.Popen([str(tools / "run-fleet.sh"), "-n", "1", "-b", str(args.base_port), "-s",
                             str(args.speedup)], stdout=subprocess.PIPE, text=True)
    line = proc.stdout.readline() if proc.stdout else ""
    pid = int(line.split()[3])
    print(line.strip())
    frame = LocalFrame(HOME)
    try:
        link = MavLink(f"tcp:127.0.0.1:{args.base_port}", name="plane")
        for _ in range(100):  # the instance opens its port after a moment
            try:
                await link.open()
                break
            except OSError:
                await asyncio.sleep(0.2)
        await link.wait_heartbeat(60.0)
        track: list[tuple[float, float, float]] = []
        currents: list[tuple[float, int]] = []

        def on_msg(m) -> None:
            if m.get_type() == "GLOBAL_POSITION_INT" and (m.lat or m.lon):
                x, y = frame.to_local(m.lat / 1e7, m.lon / 1e7)
                track.append((m.time_boot_ms / 1000.0, float(x), float(y)))
            elif m.get_type() == "MISSION_CURRENT":
                if not currents or currents[-1][1] != m.seq:
                    currents.append((time.perf_counter(), int(m.seq)))

        link.add_listener(on_msg)
        for msg_id in (33, 42):  # GLOBAL_POSITION_INT 5 Hz, MISSION_CURRENT 2 Hz
            link.send(mav.MAVLink_command_long_message(link.target_system, link.target_component, 511, 0,
                                                       msg_id, 200000.0 if msg_id == 33 else 500000.0,
                                                       0, 0, 0, 0, 0))
        samples = _zigzag(24)
        opts = MissionOptions(altitude_m=100.0, command_initial_speed=False)
        onboard = build_vehicle_mission(samples, frame, opts)
        res = await upload_vehicle(link, onboard, retry=RetryPolicy(max_attempts=12, initial_backoff_s=1.0),
                                   verify=False)  # read-back normalisation is another change
        print("first upload:", res.summary())
        for _ in range(60):
            if (await link.arm()).accepted:
                break
            await asyncio.sleep(1.0)
        print("AUTO:", (await link.set_mode("AUTO", retries=10)).result_name)
        while not currents or currents[-1][1] < args.roll_at:
            await asyncio.sleep(0.05)
        t_roll_vehicle = track[-1][0]
        cur = currents[-1][1]
        extra = _zigzag(34)[24:]  # 10 more legs continuing the zigzag
        extra_items = build_vehicle_mission(extra, frame, opts, include_takeoff=False)
        wanted = renumber([*onboard[:-1], *extra_items[2:]])  # old loiter's seq gets the first new waypoint
        roll = plan_roll(onboard, wanted, cur, args.cap)
        assert isinstance(roll, Roll), roll
        t0 = time.perf_counter()
        r1 = await upload_vehicle(link, roll.bridge, verify=False)
        # as the runner: not while the aircraft is about to reach its target waypoint
        while True:
            s = currents[-1][1]
            it = onboard[s]
            x, y = frame.to_local(it.x / 1e7, it.y / 1e7)
            if math.hypot(float(x) - track[-1][1], float(y) - track[-1][2]) > 2 * it.param2:
                break
            await asyncio.sleep(0.05)
        target = roll.new_seq(s)
        sc = await set_current(link, target)
        r2 = await upload_vehicle(link, roll.window, verify=False)
        wall = time.perf_counter() - t0
        print(f"roll at item {s} (of {len(onboard)}): bridge {r1.status.value}, SET_CURRENT {target} "
              f"{sc.result.name}, window {r2.status.value} ({len(roll.window)} items <= cap {args.cap}), "
              f"{wall:.2f} s wall")
        # fly on until 4 waypoints past the re-based one
        while currents[-1][1] < target + 5:
            await asyncio.sleep(0.05)
        got = await download(link)
        same = [(a.command, a.x, a.y) for a in got.items[1:]] == [(b.command, b.x, b.y) for b in roll.window[1:]]
        print("download equals the window (items 1..):", same, f"({len(got.items)} items)")
        print("MISSION_CURRENT sequence:", [q for _, q in currents])
        arr = np.array(track)
        wp = [(frame.to_local(it.x / 1e7, it.y / 1e7)) for it in wanted if it.command == MAV_CMD_NAV_WAYPOINT
              and it.seq >= 2]
        poly = np.array(wp, dtype=float)
        dev = _deviation_m(arr[:, 1:3], poly)
        t = arr[:, 0]
        airborne = t > t_roll_vehicle - 120.0
        for label, m in (("before (120 s)", airborne & (t < t_roll_vehicle)),
                         ("60 s after the roll", (t >= t_roll_vehicle) & (t < t_roll_vehicle + 60.0)),
                         ("later", t >= t_roll_vehicle + 60.0)):
            if m.any():
                print(f"deviation from the planned path {label}: p95 {np.percentile(dev[m], 95):.1f} m, "
                      f"max {dev[m].max():.1f} m ({m.sum()} reports)")
        # the waypoint it went to next after the roll, by position (nearest approach of each)
        after = arr[t >= t_roll_vehicle]
        nxt_old = onboard[s]
        tx, ty = frame.to_local(nxt_old.x / 1e7, nxt_old.y / 1e7)
        closest = float(np.min(np.hypot(after[:, 1] - float(tx), after[:, 2] - float(ty))))
        print(f"closest approach to item {s} (the one it flew to before the roll) after the roll: {closest:.1f} m")
        await link.close()
    finally:
        os.kill(pid, signal.SIGTERM)
        proc.wait(timeout=10)


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--base-port", type=int, default=7760)
    ap.add_argument("--speedup", type=float, default=8.0)
    ap.add_argument("--cap", type=int, default=60)
    ap.add_argument("--roll-at", type=int, default=45, help="re-base once MISSION_CURRENT reaches this")
    asyncio.run(main(ap.parse_args()))
