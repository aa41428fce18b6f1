"""Fit the stub's ArduPlane-like dynamics from a real ArduPlane SITL ``.tlog`` (issue 12).

Why: the stub's speed and roll response must be as slow as ArduPlane's or a
formation keeper tuned on it is too aggressive on the real thing.  From one
follower tlog of ``mts-gcs fly`` against ArduPlane SITL (the GCS's
``DO_CHANGE_SPEED`` commands and the vehicle's ``VFR_HUD``/``ATTITUDE``/
``NAV_CONTROLLER_OUTPUT``) this prints:

* ``speed_time_constant_s``: the first-order lag from the commanded airspeed
  (piecewise constant, clipped to the limits) to ``VFR_HUD.airspeed`` that
  fits best (least squares over a grid of time constants);
* ``roll_time_constant_s``: the same from ``NAV_CONTROLLER_OUTPUT.nav_roll``
  to ``ATTITUDE.roll``;
* ``roll_rate_max_deg_s``: the 99th percentile of ``|ATTITUDE.rollspeed|``.

Times are the vehicle's ``time_boot_ms`` (speed-up does not matter).  Usage:
``python benchmarks/arduplane_dynamics.py RUN/tlogs/follower_1.tlog [...]``.
"""

from __future__ import annotations

import math
import os
import sys

import numpy as np

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

DO_CHANGE_SPEED = 178


def read(path: str) -> dict[str, list[tuple[float, ...]]]:
    m = mavutil.mavlink_connection(path)
    out: dict[str, list[tuple[float, ...]]] = {"cmd": [], "air": [], "roll": [], "nav_roll": [], "rate": []}
    boot_s = math.nan  # vehicle time of the last vehicle message (commands carry none)
    while True:
        x = m.recv_match()
        if x is None:
            break
        t = x.get_type()
        tb = getattr(x, "time_boot_ms", None)
        if tb is not None and x.get_srcSystem() != 255:
            boot_s = tb / 1000.0
        if t == "COMMAND_LONG" and x.command == DO_CHANGE_SPEED and math.isfinite(boot_s) and x.param2 > 0:
            out["cmd"].append((boot_s, float(x.param2)))
        elif t == "VFR_HUD" and math.isfinite(boot_s):
            out["air"].append((boot_s, float(x.airspeed)))
        elif t == "ATTITUDE":
            out["roll"].append((boot_s, float(x.roll)))
            out["rate"].append((boot_s, float(x.rollspeed)))
        elif t == "NAV_CONTROLLER_OUTPUT" and math.isfinite(boot_s):
            out["nav_roll"].append((boot_s, math.radians(float(x.nav_roll))))
    return out


def fit_lag(t_in: np.ndarray, u_in: np.ndarray, t_out: np.ndarray, y_out: np.ndarray,
            taus: np.ndarray) -> tuple[float, float]:
    """Best first-order lag (tau, rms) from a zero-order-hold input to sampled output."""
    best = (math.nan, math.inf)
    if t_in.size < 2 or t_out.size < 10:
        return best
    grid = np.arange(t_out[0], t_out[-1], 0.05)
    idx = np.searchsorted(t_in, grid, side="right") - 1
    ok = idx >= 0
    grid, u = grid[ok], u_in[idx[ok]]
    if grid.size < 10:
        return best
    for tau in taus:
        a = 1.0 - math.exp(-0.05 / tau)
        y = np.empty_like(u)
        y[0] = float(np.interp(grid[0], t_out, y_out))
        for k in range(1, u.size):
            y[k] = y[k - 1] + a * (u[k - 1] - y[k - 1])
        rms = float(np.sqrt(np.mean((np.interp(t_out, grid, y) - y_out)[t_out >= grid[0]] ** 2)))
        if rms < best[1]:
            best = (float(tau), rms)
    return best


def main(paths: list[str]) -> int:
    for path in paths:
        d = {k: np.array(v).reshape(-1, 2) for k, v in read(path).items()}
        air, cmd = d["air"], d["cmd"]
        airborne = air[air[:, 1] > 8.0]
        if airborne.size:
            air = air[air[:, 0] >= airborne[0, 0] + 30.0]
        cmd = cmd[np.argsort(cmd[:, 0], kind="stable")]
        tau_v, rms_v = fit_lag(cmd[:, 0], np.clip(cmd[:, 1], 10.0, 30.0), air[:, 0], air[:, 1],
                               np.array([0.5, 1, 1.5, 2, 2.5, 3, 4, 5, 6, 8, 10, 12]))
        nav, roll = d["nav_roll"], d["roll"]
        tau_r, rms_r = fit_lag(nav[:, 0], nav[:, 1], roll[:, 0], roll[:, 1],
                               np.array([0.1, 0.2, 0.3, 0.4, 0.5, 0.7, 1.0, 1.5]))
        rate = np.abs(d["rate"][:, 1]) if d["rate"].size else np.array([math.nan])
        span = air[-1, 0] - air[0, 0] if air.shape[0] > 1 else math.nan
        print(f"{path}: VFR_HUD {air.shape[0]} in {span:.0f} s, {cmd.shape[0]} speed commands; "
              f"speed_time_constant_s {tau_v} (rms {rms_v:.2f} m/s); roll_time_constant_s {tau_r} "
              f"(rms {math.degrees(rms_r):.1f} deg); roll_rate_max_deg_s p99 "
              f"{math.degrees(float(np.percentile(rate, 99))):.0f}, max {math.degrees(float(rate.max())):.0f}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
