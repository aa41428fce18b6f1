"""Telemetry rates and fix progression of real ArduPlane SITL (issue 9, "telemetry you can trust").

Connects to N ArduPlane instances (``tcp:127.0.0.1:BASE+10*i``, each boots when we connect),
records every GLOBAL_POSITION_INT and GPS_RAW_INT for ``--before`` wall seconds without asking
for a rate, then requests the rates of :data:`gcs.link.telemetry.DEFAULT_RATES_HZ` with
``MAV_CMD_SET_MESSAGE_INTERVAL`` and measures for ``--after`` wall seconds: received rate per
vehicle (vehicle Hz from time_boot_ms deltas, wall Hz from the GCS receive stamp), the ACK
results, the GCS process CPU time per wall second, and when the fix / non-zero positions started.

Usage: ``MAVLINK20=1 python benchmarks/arduplane_telemetry.py --base 6760 -n 3``
(start the fleet first: ``run-fleet.sh -n 3 -b 6760 -s 8``).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import time
from typing import Any

from gcs.link.connection import MavLink
from gcs.link.telemetry import DEFAULT_RATES_HZ


async def main(base: int, n: int, before_s: float, after_s: float, stagger_s: float = 0.0) -> dict[str, Any]:
    links = [MavLink(f"tcp:127.0.0.1:{base + 10 * i}", name=f"v{i}") for i in range(n)]
    logs: list[dict[str, list[Any]]] = [{"gpi": [], "gps": []} for _ in links]

    def listener(i: int, link: MavLink) -> Any:
        def on(msg: Any) -> None:
            t = msg.get_type()
            if t == "GLOBAL_POSITION_INT":
                logs[i]["gpi"].append((link.last_rx_s, msg.time_boot_ms, msg.lat, msg.lon))
            elif t == "GPS_RAW_INT":
                logs[i]["gps"].append((link.last_rx_s, msg.fix_type, msg.lat, msg.lon, msg.satellites_visible))
        return on

    for i, link in enumerate(links):
        link.add_listener(listener(i, link))
        await link.open()
        if i + 1 < len(links):
            await asyncio.sleep(stagger_s)  # each instance boots when we connect: independent boot clocks
    t0 = links[0].now()
    await asyncio.gather(*(link.wait_heartbeat(60.0) for link in links))
    await asyncio.sleep(before_s)
    t_req = links[0].now()
    reqs = await asyncio.gather(*(link.request_message_rates(DEFAULT_RATES_HZ) for link in links))
    await asyncio.sleep(2.0)  # let the new rates settle
    c0, w0 = time.process_time(), links[0].now()
    await asyncio.sleep(after_s)
    c1, w1 = time.process_time(), links[0].now()
    out: dict[str, Any] = {"cpu_s_per_wall_s": (c1 - c0) / (w1 - w0), "vehicles": []}
    for i, link in enumerate(links):
        gpi, gps = logs[i]["gpi"], logs[i]["gps"]
        pre = [r for r in gpi if r[0] < t_req]
        win = [r for r in gpi if w0 <= r[0] <= w1]

        def rates(rows: list[Any]) -> tuple[float | None, float | None]:
            if len(rows) < 2:
                return None, None
            return ((len(rows) - 1) / ((rows[-1][1] - rows[0][1]) / 1000.0),
                    (len(rows) - 1) / (rows[-1][0] - rows[0][0]))

        first_nonzero = next((r for r in gpi if r[2] != 0 or r[3] != 0), None)
        fix_changes = []
        last = None
        for r in gps:
            if r[1] != last:
                fix_changes.append({"rx_s": round(r[0] - t0, 2), "fix_type": r[1], "sats": r[4],
                                    "lat_zero": r[2] == 0})
                last = r[1]
        gpi_vs_fix = []
        for r in gpi[:400]:
            fix = max((g for g in gps if g[0] <= r[0]), key=lambda g: g[0], default=None)
            gpi_vs_fix.append((r[2] == 0 and r[3] == 0, None if fix is None else fix[1]))
        zero_with_fix3 = sum(1 for z, f in gpi_vs_fix if z and f is not None and f >= 3)
        nonzero_without_fix = sum(1 for z, f in gpi_vs_fix if not z and (f is None or f < 3))
        vhz_pre, whz_pre = rates(pre)
        vhz, whz = rates(win)
        gps_win = [g for g in gps if w0 <= g[0] <= w1]
        out["vehicles"].append({
            "link": str(link.url), "request": reqs[i].summary(),
            "boot_ms_at_first_report": gpi[0][1] if gpi else None,
            "gpi_default_rate_vehicle_hz": vhz_pre, "gpi_default_rate_wall_hz": whz_pre,
            "gpi_rate_vehicle_hz": vhz, "gpi_rate_wall_hz": whz,
            "gps_raw_rate_wall_hz": (len(gps_win) - 1) / (w1 - w0) if len(gps_win) > 1 else None,
            "first_nonzero_position_rx_s": round(first_nonzero[0] - t0, 2) if first_nonzero else None,
            "first_nonzero_position_boot_s": first_nonzero[1] / 1000.0 if first_nonzero else None,
            "zero_positions": sum(1 for r in gpi if r[2] == 0 and r[3] == 0),
            "zero_positions_while_fix3": zero_with_fix3,
            "nonzero_positions_before_fix3": nonzero_without_fix,
            "fix_type_changes": fix_changes[:8],
        })
    for link in links:
        await link.close()
    return out


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--base", type=int, default=5760)
    ap.add_argument("-n", type=int, default=3)
    ap.add_argument("--before", type=float, default=6.0, help="wall s at default rates")
    ap.add_argument("--after", type=float, default=20.0, help="wall s measured after the request")
    ap.add_argument("--stagger", type=float, default=0.0, help="wall s between connecting (booting) instances")
    a = ap.parse_args()
    print(json.dumps(asyncio.run(main(a.base, a.n, a.before, a.after, a.stagger)), indent=1))
