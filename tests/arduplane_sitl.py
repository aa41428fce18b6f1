"""Real ArduPlane SITL fleets for tests and benchmarks, and an independent tlog re-computation.

The binary comes from ``MTS_ARDUPLANE`` (path to ``arduplane``), else from
``<repo>/../shared/tools/arduplane/arduplane`` when that exists.  Without one the
tests skip with a single line naming the variable; with
``MTS_REQUIRE_ARDUPLANE=1`` (set by ``.ci/run``) a missing binary is a failure,
never a skip, so CI cannot go green without having flown ArduPlane.

:class:`ArduPlaneFleet` starts N instances directly (as ``run-fleet.sh`` does,
but with one home per instance so the followers start at their formation
slots), on free TCP ports, in a temporary folder, each with
``PR_SET_PDEATHSIG`` so none outlives the test process even on SIGKILL; stop()
kills them (also on failure and Ctrl-C through the fixtures' ``finally``).
An instance does not boot until a client connects to its SERIAL0: the fleet
connects there once (and lets go), then watches boot progress on SERIAL1 so the
GCS under test has SERIAL0 to itself and its own stream rates.

:func:`tlog_figures` recomputes flown distance, incursions, minimum follower
separation and the formation distance error from ``tlogs/*.tlog`` alone, pairing
vehicles by the tlog's wall timestamps (the GCS receive time), with nothing
imported from ``gcs`` or ``planner``: the test compares it with ``summary.json``.
"""

from __future__ import annotations

import contextlib
import ctypes
import json
import math
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from pyproj import Geod

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
ENV_BINARY = "MTS_ARDUPLANE"
ENV_REQUIRE = "MTS_REQUIRE_ARDUPLANE"
#: optional base port (SERIAL0 of instance 0) for fleets started without one: lets several
#: sessions on one machine keep to their own port (and SITL -I) ranges
ENV_BASE_PORT = "MTS_ARDUPLANE_BASE_PORT"
#: ArduPilot's default SITL home (CMAC): lat, lon, alt AMSL, yaw (compass deg)
CMAC = (-35.363261, 149.165230, 584.0, 353.0)
#: SYS_STATUS bit ArduPilot sets (health) once every pre-arm check passes
PREARM_BIT = 0x10000000


def find_binary() -> Path | None:
    """The ``arduplane`` binary: ``$MTS_ARDUPLANE``, else the shared default beside the repo."""
    env = os.environ.get(ENV_BINARY)
    if env:
        p = Path(env).expanduser()
        return p if p.is_file() and os.access(p, os.X_OK) else None
    default = REPO.parent / "shared" / "tools" / "arduplane" / "arduplane"
    return default if default.is_file() else None


def require_binary() -> Path:
    """The binary, or a skip naming the variable (a failure under ``MTS_REQUIRE_ARDUPLANE=1``)."""
    import pytest

    b = find_binary()
    if b is not None:
        return b
    env = os.environ.get(ENV_BINARY)
    msg = (f"ArduPlane SITL not found: set {ENV_BINARY}=/path/to/arduplane"
           + (f" ({ENV_BINARY}={env} is not an executable file)" if env else ""))
    if os.environ.get(ENV_REQUIRE) == "1":
        pytest.fail(msg + f" ({ENV_REQUIRE}=1: required)", pytrace=False)
    pytest.skip(msg)


def _port_free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def free_base_port(n: int, preferred: Sequence[int] = (5760, 8760)) -> int:
    """A base port B with B+10i, B+2+10i, B+3+10i (i < n) all free on 127.0.0.1."""
    def ok(b: int) -> bool:
        return 1024 < b and b + 10 * n < 65000 and all(
            _port_free(b + 10 * i + k) for i in range(n) for k in (0, 2, 3))

    for b in preferred:
        if ok(b):
            return b
    rng = np.random.default_rng()
    for _ in range(200):
        b = int(rng.integers(20000, 60000)) // 10 * 10
        if ok(b):
            return b
    raise RuntimeError(f"no free base port for {n} ArduPlane instances")


_GEOD = Geod(ellps="WGS84")


def offset_deg(lat_deg: float, lon_deg: float, east_m: float, north_m: float) -> tuple[float, float]:
    """The point ``east_m``/``north_m`` from (lat, lon) on the WGS84 ellipsoid.

    Exactly the azimuthal-equidistant frame centred on (lat, lon): the geodesic of
    length hypot(east, north) at azimuth atan2(east, north).
    """
    lon, lat, _ = _GEOD.fwd(lon_deg, lat_deg, math.degrees(math.atan2(east_m, north_m)), math.hypot(east_m, north_m))
    return float(lat), float(lon)


def _die_with_parent() -> None:  # runs in the child between fork and exec
    with contextlib.suppress(Exception):
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG


@dataclass
class ArduPlaneFleet:
    """N ArduPlane SITL instances on loopback TCP; ``urls`` are the SERIAL0 links for the GCS.

    Parameters
    ----------
    binary : Path
        The ``arduplane`` executable (``plane.parm`` is taken from its folder).
    homes : sequence of (lat, lon, alt, yaw)
        One home per instance (sysid i + 1).
    speedup : float
        ``--speedup``: simulated seconds per wall second.
    params : dict
        Extra parameters applied after ``plane.parm``.
    """

    binary: Path
    homes: Sequence[tuple[float, float, float, float]]
    speedup: float = 8.0
    params: dict[str, float] = field(default_factory=dict)
    base_port: int = 0
    #: wall seconds between releasing one instance's boot and the next: real fleets never share a boot clock
    boot_stagger_s: float = 2.0
    workdir: Path | None = None
    procs: list[subprocess.Popen[bytes]] = field(default_factory=list)
    _tmp: Any = None
    _boot_socks: list[socket.socket] = field(default_factory=list)

    @property
    def n(self) -> int:
        return len(self.homes)

    @property
    def instance_base(self) -> int:
        """SITL ``-I`` of instance 0.  The simulator's own UDP ports follow ``-I`` (not ``--base-port``):
        two SITLs with the same ``-I`` on one machine disturb each other, so it follows the base port."""
        return max(0, (self.base_port - 5760) // 10)

    def port(self, i: int, serial: int = 0) -> int:
        return self.base_port + 10 * i + (0 if serial == 0 else serial + 1)

    @property
    def urls(self) -> list[str]:
        return [f"tcp:127.0.0.1:{self.port(i)}" for i in range(self.n)]

    def start(self) -> None:
        if not self.base_port:
            self.base_port = free_base_port(self.n)
        if self.workdir is None:
            self._tmp = tempfile.TemporaryDirectory(prefix="arduplane-")
            self.workdir = Path(self._tmp.name)
        defaults = [str(self.binary.parent / "plane.parm")]
        if self.params:
            extra = self.workdir / "extra.parm"
            extra.write_text("".join(f"{k} {v}\n" for k, v in self.params.items()))
            defaults.append(str(extra))
        for i, (lat, lon, alt, yaw) in enumerate(self.homes):
            d = self.workdir / f"instance-{i}"
            d.mkdir(parents=True, exist_ok=True)
            log = open(d / "sitl.log", "wb")  # noqa: SIM115 - closed with the process
            cmd = [str(self.binary), "--model", "plane", "--speedup", f"{self.speedup:g}",
                   "--defaults", ",".join(defaults), "--base-port", str(self.base_port + 10 * i),
                   "-I", str(self.instance_base + i), "--sysid", str(i + 1), "--home", f"{lat:.8f},{lon:.8f},{alt:g},{yaw:g}", "-w"]
            self.procs.append(subprocess.Popen(cmd, cwd=d, stdout=log, stderr=subprocess.STDOUT,
                                               stdin=subprocess.DEVNULL, preexec_fn=_die_with_parent))
            log.close()
        # release the boot: each instance waits for a client on SERIAL0
        for i in range(self.n):
            if i:
                time.sleep(self.boot_stagger_s)
            self._boot_socks.append(self._connect(self.port(i), 20.0))
        time.sleep(0.5)
        for s in self._boot_socks:
            s.close()
        self._boot_socks.clear()

    def _connect(self, port: int, timeout_s: float) -> socket.socket:
        deadline = time.monotonic() + timeout_s
        while True:
            self._check_alive()
            try:
                return socket.create_connection(("127.0.0.1", port), timeout=1.0)
            except OSError:
                if time.monotonic() > deadline:
                    raise RuntimeError(f"ArduPlane did not listen on 127.0.0.1:{port} within {timeout_s:g} s") from None
                time.sleep(0.1)

    def _check_alive(self) -> None:
        for i, p in enumerate(self.procs):
            if p.poll() is not None:
                log = self.workdir / f"instance-{i}" / "sitl.log" if self.workdir else None
                tail = log.read_text(errors="replace")[-400:] if log and log.exists() else ""
                raise RuntimeError(f"ArduPlane instance {i} exited with {p.returncode}: {tail!r}")

    def wait_ready(self, timeout_s: float = 120.0, prearm: bool = True) -> dict[str, float]:
        """Block until every instance reports a non-zero position with a 3-D fix (and pre-arm passes).

        Watches on SERIAL1 (its own stream rates), so SERIAL0 stays untouched for the GCS.
        Returns the wall seconds each condition took (longest instance).
        """
        t0 = time.monotonic()
        took = {"position_s": 0.0, "prearm_s": 0.0}
        for i in range(self.n):
            m = mavutil.mavlink_connection(f"tcp:127.0.0.1:{self.port(i, 1)}", source_system=250,
                                           autoreconnect=True)
            try:
                pos = pre = False
                next_req = 0.0
                while not (pos and (pre or not prearm)):
                    self._check_alive()
                    now = time.monotonic()
                    if now - t0 > timeout_s:
                        raise RuntimeError(f"ArduPlane instance {i} not ready within {timeout_s:g} s "
                                           f"(position {pos}, prearm {pre})")
                    if now > next_req:
                        next_req = now + 2.0
                        for msg_id in (33, 24, 1):  # GLOBAL_POSITION_INT, GPS_RAW_INT, SYS_STATUS
                            m.mav.command_long_send(i + 1, 1, 511, 0, msg_id, 200000, 0, 0, 0, 0, 0)
                    msg = m.recv_match(type=["GLOBAL_POSITION_INT", "GPS_RAW_INT", "SYS_STATUS"],
                                       blocking=True, timeout=0.5)
                    if msg is None:
                        continue
                    t = msg.get_type()
                    if t == "GLOBAL_POSITION_INT" and (msg.lat != 0 or msg.lon != 0):
                        if abs(msg.lat / 1e7 - self.homes[i][0]) < 0.01:
                            if not pos:
                                took["position_s"] = max(took["position_s"], time.monotonic() - t0)
                            pos = True
                    elif t == "SYS_STATUS" and pos:
                        if (msg.onboard_control_sensors_present & PREARM_BIT
                                and msg.onboard_control_sensors_health & PREARM_BIT):
                            if not pre:
                                took["prearm_s"] = max(took["prearm_s"], time.monotonic() - t0)
                            pre = True
            finally:
                m.close()
        return took

    def stop(self) -> None:
        for p in self.procs:
            if p.poll() is None:
                p.terminate()
        for p in self.procs:
            try:
                p.wait(5)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(5)
        self.procs.clear()
        if self._tmp is not None:
            self._tmp.cleanup()
            self._tmp = None

    def cpu_s(self) -> float:
        """User + system CPU seconds all instances have used so far (from /proc)."""
        total = 0.0
        tick = os.sysconf("SC_CLK_TCK")
        for p in self.procs:
            with contextlib.suppress(OSError):
                f = Path(f"/proc/{p.pid}/stat").read_text().rsplit(")", 1)[1].split()
                total += (int(f[11]) + int(f[12])) / tick
        return total


@contextlib.contextmanager
def arduplane_fleet(homes: Sequence[tuple[float, float, float, float]], speedup: float = 8.0,
                    params: dict[str, float] | None = None, binary: Path | None = None,
                    ready: bool = True, base_port: int = 0) -> Iterator[ArduPlaneFleet]:
    """Start a fleet, wait until it can fly (``ready``), yield it, always kill it.

    ``base_port`` 0 takes ``$MTS_ARDUPLANE_BASE_PORT`` when set, else a free base port.
    """
    if not base_port and os.environ.get(ENV_BASE_PORT):
        base_port = int(os.environ[ENV_BASE_PORT])
    fleet = ArduPlaneFleet(binary or require_binary(), homes, speedup, dict(params or {}), base_port)
    try:
        fleet.start()
        if ready:
            fleet.wait_ready()
        yield fleet
    finally:
        fleet.stop()


# --------------------------------------------------------------------------- scenario geometry


def formation_homes(scenario: dict[str, Any], origin: tuple[float, float, float],
                    behind_m: float = 0.0) -> list[tuple[float, float, float, float]]:
    """Homes (lat, lon, alt, yaw) of leader, follower_1 (left), follower_2 (right) at the scenario start.

    The followers stand at the initial azimuth (from the leader's tail, left/right) and
    formation distance; all face the start heading; ``behind_m`` moves all of them back
    along it (room for the take-off run).
    """
    st = scenario["start"]
    h = math.radians(st["heading_deg"])  # from east, counter-clockwise
    rs = scenario["uav"]["sensor_radius_m"]
    d = scenario.get("formation", {}).get("distance_m", 2 * rs)
    az = math.radians(scenario.get("formation", {}).get("initial_azimuth_deg", 90.0))
    x0, y0 = st["x_m"] - behind_m * math.cos(h), st["y_m"] - behind_m * math.sin(h)
    out = []
    for side in (0, 1, -1):
        # azimuth measured from the leader's tail (-x in its frame); side +1 = left
        xl, yl = (0.0, 0.0) if side == 0 else (-d * math.cos(az), side * d * math.sin(az))
        x = x0 + xl * math.cos(h) - yl * math.sin(h)
        y = y0 + xl * math.sin(h) + yl * math.cos(h)
        lat, lon = offset_deg(origin[0], origin[1], x, y)
        yaw = (90.0 - math.degrees(h)) % 360.0
        out.append((lat, lon, origin[2], yaw))
    return out


# --------------------------------------------------------------------------- independent tlog figures


AUTO_MODE = 10  # ArduPlane custom_mode of AUTO


@dataclass
class TlogTrack:
    """What :func:`read_tlog` takes from one vehicle's tlog (the reports a GCS accepts, see there)."""

    positions: np.ndarray  # (n, 4): wall_s, lat_deg, lon_deg, relative_alt_m
    auto_from_wall_s: float | None  # first heartbeat in AUTO
    auto_until_wall_s: float | None  # first heartbeat after that in another mode
    vehicle_s: np.ndarray = field(default_factory=lambda: np.empty(0))  # (n,): boot clock, continued over reboots


# the GCS's report rules (gcs.link.telemetry, restated here so this stays independent of gcs)
ZERO_E7 = 10  # |lat|, |lon| below this (1e-7 deg): "no EKF origin yet"
REBOOT_BACK_S = 1.0  # time_boot_ms back by more than this: a reboot; by less: stale, dropped
NO_GPS_GRACE_S = 3.0  # without GPS_RAW_INT: vehicle seconds of non-zero reports before they count
MAX_JOIN_GAP_S = 30.0  # vehicle seconds beyond which two reports are not one piece of track


def read_tlog(tlog: Path) -> TlogTrack:
    """The GLOBAL_POSITION_INT a GCS accepts (wall-stamped by the tlog) and when the vehicle was in AUTO.

    The same rules as ``gcs.link.telemetry.PositionFilter`` (restated, not imported): vehicle
    messages only (system < 200); ``time_boot_ms`` must increase (a repeat or a packet less than
    ``REBOOT_BACK_S`` older is dropped, more is a reboot and vehicle time continues); reports at
    lat = lon = 0 (ArduPlane before its EKF origin) are dropped; once the vehicle sent
    ``GPS_RAW_INT``, only while its last ``fix_type`` >= 3, else after ``NO_GPS_GRACE_S``
    vehicle seconds of non-zero reports. Only heartbeats from the vehicle itself (component 1)
    count for the mode.
    """
    m = mavutil.mavlink_connection(str(tlog), dialect="ardupilotmega")
    rows = []
    vs: list[float] = []
    auto_from = auto_until = None
    last_boot: float | None = None
    offset = 0.0
    fix: int | None = None
    gps_seen = False
    nonzero_since: float | None = None
    try:
        while True:
            msg = m.recv_match(type=["GLOBAL_POSITION_INT", "HEARTBEAT", "GPS_RAW_INT"])
            if msg is None:
                break
            if msg.get_srcSystem() >= 200:
                continue
            kind = msg.get_type()
            if kind == "HEARTBEAT":
                if msg.get_srcComponent() != 1:
                    continue
                if msg.custom_mode == AUTO_MODE and auto_from is None:
                    auto_from = msg._timestamp
                elif msg.custom_mode != AUTO_MODE and auto_from is not None and auto_until is None:
                    auto_until = msg._timestamp
                continue
            if kind == "GPS_RAW_INT":
                gps_seen, fix = True, int(msg.fix_type)
                continue
            boot = msg.time_boot_ms / 1000.0
            if last_boot is not None and boot <= last_boot:
                if boot >= last_boot - REBOOT_BACK_S:
                    continue
                offset += last_boot
                fix, nonzero_since = None, None
            last_boot = boot
            t_v = boot + offset
            if abs(msg.lat) < ZERO_E7 and abs(msg.lon) < ZERO_E7:
                nonzero_since = None
                continue
            if gps_seen:
                if fix is None or fix < 3:
                    continue
            else:
                if nonzero_since is None:
                    nonzero_since = t_v
                if t_v - nonzero_since < NO_GPS_GRACE_S:
                    continue
            rows.append((msg._timestamp, msg.lat / 1e7, msg.lon / 1e7, msg.relative_alt / 1e3))
            vs.append(t_v)
    finally:
        m.close()
    return TlogTrack(np.array(rows, dtype=float).reshape(-1, 4), auto_from, auto_until, np.array(vs, dtype=float))


def joined_steps(vehicle_s: np.ndarray, xy_m: np.ndarray, max_speed_m_s: float,
                 max_join_gap_s: float = MAX_JOIN_GAP_S) -> np.ndarray:
    """``joined[i]``: report ``i`` continues report ``i - 1`` (the GCS's rule: flown, densified, interpolated).

    Not after more than ``max_join_gap_s`` vehicle seconds, nor faster than ``max_speed_m_s``.
    """
    joined = np.zeros(len(vehicle_s), dtype=bool)
    if len(vehicle_s) > 1:
        dt = np.diff(vehicle_s)
        d = np.hypot(*np.diff(xy_m, axis=0).T)
        joined[1:] = (dt > 0) & (dt <= max_join_gap_s) & (d <= max_speed_m_s * dt)
    return joined


def read_positions(tlog: Path) -> np.ndarray:
    """``(n, 4)`` rows ``wall_s, lat_deg, lon_deg, relative_alt_m`` (see :func:`read_tlog`)."""
    return read_tlog(tlog).positions


def to_local(lat: np.ndarray, lon: np.ndarray, origin: tuple[float, float, float]) -> np.ndarray:
    """East/north metres of the azimuthal-equidistant frame about ``origin`` (WGS84 geodesics)."""
    az, _, dist = _GEOD.inv(np.full_like(lon, origin[1]), np.full_like(lat, origin[0]), lon, lat)
    a = np.radians(np.asarray(az))
    return np.stack([dist * np.sin(a), dist * np.cos(a)], axis=1)


def origin_for(scenario: dict[str, Any], leader_home: tuple[float, float, float, float] = CMAC
               ) -> tuple[float, float, float]:
    """The local frame's origin (the area's south-west corner) that puts the scenario start at ``leader_home``."""
    x, y = scenario["start"]["x_m"], scenario["start"]["y_m"]
    lon, lat, _ = _GEOD.fwd(leader_home[1], leader_home[0], math.degrees(math.atan2(-x, -y)), math.hypot(x, y))
    return float(lat), float(lon), leader_home[2]


def _inside(poly: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Even-odd point-in-polygon for ``(n, 2)`` points."""
    inside = np.zeros(len(pts), dtype=bool)
    x, y = pts[:, 0], pts[:, 1]
    for (x1, y1), (x2, y2) in zip(poly, np.roll(poly, -1, axis=0), strict=True):
        cond = (y1 > y) != (y2 > y)
        with np.errstate(divide="ignore", invalid="ignore"):
            xc = x1 + (y - y1) * (x2 - x1) / (y2 - y1)
        inside ^= cond & (x < xc)
    return inside


def tlog_figures(run_dir: Path, origin: tuple[float, float, float], area_m: tuple[float, float],
                 distance_m: float, grown_obstacles_m: Sequence[Sequence[Sequence[float]]] = (),
                 window_wall_s: tuple[float, float] | None = None, dt_s: float = 1.0,
                 max_gap_s: float = 3.0, max_speed_m_s: float = 100.0,
                 max_join_gap_s: float = MAX_JOIN_GAP_S) -> dict[str, Any]:
    """Flown distance, incursions, min follower separation and formation error from the tlogs alone.

    The rules are summary.json's (``gcs.study.run_outputs``), restated so that both must agree
    at any load; only the inputs differ (the tlog's packets, its wall stamps, a geodesic frame):

    - reports: those :func:`read_tlog` keeps (the GCS's acceptance rules), up to where the first
      tlog ends (the links close one after the other); report ``i`` is joined to ``i - 1`` by :func:`joined_steps` (``max_speed_m_s``:
      the run's ``PositionFilter`` limit, ``max(60, 3 * uav.speed_range_m_s[1])``);
    - flown distance: the sum of the joined steps only (a gap over ``max_join_gap_s`` vehicle
      seconds or a jump is not flight); incursions: points outside the area or inside a grown
      obstacle polygon on the joined track densified to 20 m;
    - pairing: a grid of ``dt_s`` leader-seconds on the tlog's wall stamps (the GCS receive time)
      inside ``window_wall_s`` (default: from the last vehicle's first heartbeat in AUTO to the
      first vehicle's first heartbeat in another mode after it); each vehicle interpolated
      linearly, NaN where its nearest report is more than ``max_gap_s`` vehicle seconds away (at
      the leader's vehicle-per-wall rate over the window), inside a step that is not joined,
      or outside its reports.

    Under load the stub went 25-30 simulated seconds without a report (under 2 wall seconds at
    speed-up 16): a wall-second gap rule and unjoined steps counted as flown made the tlog's
    figures differ from the summary's by 4 % (flown) and 6.7 m (distance error p95).
    """
    names = ("leader", "follower_1", "follower_2")
    tracks, joined = {}, {}
    logs = {n: read_tlog(run_dir / "tlogs" / f"{n}.tlog") for n in names}
    # the GCS closes the links one after the other and its figures end with the run: cut every
    # tlog where the first one ends (on ArduPlane the leader's tlog ran ~2 wall s, ~400 m, longer)
    end = min(float(log.positions[-1, 0]) for log in logs.values())
    vehicle_s = {}
    for n, log in logs.items():
        p = log.positions
        keep = p[:, 0] <= end
        tracks[n] = np.column_stack([p[keep, 0], to_local(p[keep, 1], p[keep, 2], origin)])
        vehicle_s[n] = np.asarray(log.vehicle_s)[keep]
        joined[n] = joined_steps(vehicle_s[n], tracks[n][:, 1:3], max_speed_m_s, max_join_gap_s)
    out: dict[str, Any] = {"flown_distance_m": {}, "incursions": {}, "reports": {}}
    polys = [np.asarray(g, dtype=float) for g in grown_obstacles_m]
    for n, tr in tracks.items():
        seg = np.hypot(*np.diff(tr[:, 1:3], axis=0).T)
        out["flown_distance_m"][n] = float(seg[joined[n][1:]].sum())
        out["reports"][n] = int(len(tr))
        pts = [tr[:1, 1:3]]
        for a, b, L, j in zip(tr[:-1, 1:3], tr[1:, 1:3], seg, joined[n][1:], strict=True):
            k = max(1, int(math.ceil(L / 20.0))) if j else 1
            pts.append(a + (b - a) * (np.arange(1, k + 1)[:, None] / k))
        P = np.concatenate(pts)
        bad = (P[:, 0] < 0) | (P[:, 1] < 0) | (P[:, 0] > area_m[0]) | (P[:, 1] > area_m[1])
        for poly in polys:
            bad |= _inside(poly, P)
        out["incursions"][n] = int(bad.sum())
    lead, lead_v = tracks["leader"], vehicle_s["leader"]
    lo, hi = float(lead[0, 0]), float(lead[-1, 0])
    if window_wall_s is None:
        starts = [g.auto_from_wall_s for g in logs.values()]
        ends = [g.auto_until_wall_s for g in logs.values() if g.auto_until_wall_s is not None]
        window_wall_s = (max(x for x in starts if x is not None) if all(starts) else lo, min(ends, default=hi))
    lo, hi = max(lo, window_wall_s[0]), min(hi, window_wall_s[1])
    dv = float(np.interp(hi, lead[:, 0], lead_v) - np.interp(lo, lead[:, 0], lead_v))
    rate = dv / (hi - lo) if hi > lo and dv > 0 else 1.0
    t = np.arange(lo, hi, dt_s / rate)
    res = {}
    for n, tr in tracks.items():
        xy = np.stack([np.interp(t, tr[:, 0], tr[:, 1]), np.interp(t, tr[:, 0], tr[:, 2])], axis=1)
        k = np.clip(np.searchsorted(tr[:, 0], t), 1, len(tr) - 1)
        near = np.minimum(np.abs(t - tr[k - 1, 0]), np.abs(tr[k, 0] - t)) * rate
        broken = ~joined[n][k] & (t > tr[k - 1, 0]) & (t < tr[k, 0])
        xy[(near > max_gap_s) | broken | (t < tr[0, 0]) | (t > tr[-1, 0])] = np.nan
        res[n] = xy
    err = np.concatenate([np.hypot(*(res[f] - res["leader"]).T) - distance_m for f in names[1:]])
    err = np.abs(err[np.isfinite(err)])
    sep = np.hypot(*(res["follower_1"] - res["follower_2"]).T)
    out["formation_distance_error_m"] = {
        "mean": float(err.mean()) if err.size else None,
        "p95": float(np.percentile(err, 95)) if err.size else None,
        "max": float(err.max()) if err.size else None,
    }
    out["min_follower_separation_m"] = float(np.nanmin(sep)) if np.isfinite(sep).any() else None
    out["window_wall_s"] = (float(lo), float(hi))
    out["vehicle_s_per_wall_s"] = rate
    return out


def takeoff_figures(tlog: Path, home_xy: np.ndarray, heading_rad: float, origin: tuple[float, float, float],
                    after_s: float = 60.0) -> dict[str, Any]:
    """Along-heading distance from home where NAV_TAKEOFF ended, and the largest flight back after it.

    NAV_TAKEOFF is item 1 of an mts-gcs mission: it ended at the vehicle's first ``MISSION_CURRENT``
    with a higher seq.  ``flew_back_after_takeoff_m`` is how far, along ``heading_rad``, the vehicle
    then came back towards home within ``after_s`` of vehicle time (``time_boot_ms``): a loop to a
    waypoint behind the climb-out point shows as hundreds of metres.
    """
    m = mavutil.mavlink_connection(str(tlog), dialect="ardupilotmega")
    u = np.array([math.cos(heading_rad), math.sin(heading_rad)])
    rows: list[tuple[float, float, float]] = []  # boot_s, lat, lon
    end_boot: float | None = None
    last_boot = 0.0
    try:
        while True:
            msg = m.recv_match(type=["GLOBAL_POSITION_INT", "MISSION_CURRENT"])
            if msg is None:
                break
            if msg.get_srcSystem() >= 200:
                continue
            if msg.get_type() == "GLOBAL_POSITION_INT":
                last_boot = msg.time_boot_ms / 1000.0
                if msg.lat or msg.lon:
                    rows.append((last_boot, msg.lat / 1e7, msg.lon / 1e7))
            elif end_boot is None and msg.seq >= 2 and rows:
                end_boot = last_boot
    finally:
        m.close()
    if end_boot is None or not rows:
        return {"takeoff_end_along_m": None, "flew_back_after_takeoff_m": None}
    r = np.array(rows)
    along = (to_local(r[:, 1], r[:, 2], origin) - home_xy) @ u
    at = float(np.interp(end_boot, r[:, 0], along))
    win = (r[:, 0] >= end_boot) & (r[:, 0] <= end_boot + after_s)
    back = float(max(0.0, np.max(at - along[win]))) if win.any() else 0.0
    return {"takeoff_end_along_m": at, "flew_back_after_takeoff_m": back}


# --------------------------------------------------------------------------- the CLI under test


@dataclass
class CliRun:
    """What :func:`run_cli` saw: exit status, output, and whether the hang guard fired."""

    returncode: int
    stdout: str
    stderr: str
    timed_out: bool

    @property
    def tail(self) -> str:
        return self.stdout[-2000:] + self.stderr[-2000:]


def run_cli(args: Sequence[str], timeout_s: float, cwd: Path = REPO) -> CliRun:
    """``python -m gcs.cli.main ARGS`` as a user runs ``mts-gcs``; Ctrl-C (SIGINT) after ``timeout_s``.

    The timeout is a hang guard far above any machine's need; on expiry the
    command gets SIGINT as from a terminal, so it tells the vehicles to loiter
    and still writes its run directory for the assertions that follow.
    """
    env = dict(os.environ, MAVLINK20="1")
    p = subprocess.Popen([sys.executable, "-m", "gcs.cli.main", *args], cwd=cwd, env=env, text=True,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        out, err = p.communicate(timeout=timeout_s)
        return CliRun(p.returncode, out, err, False)
    except subprocess.TimeoutExpired:
        p.send_signal(signal.SIGINT)
        try:
            out, err = p.communicate(timeout=120)
        except subprocess.TimeoutExpired:
            p.kill()
            out, err = p.communicate()
        return CliRun(p.returncode, out, err, True)


# --------------------------------------------------------------------------- CLI and tlog helpers


def mts_gcs(*args: str, timeout_s: float = 600.0) -> subprocess.CompletedProcess[str]:
    """``python -m gcs.cli.main ARGS`` as a user would run ``mts-gcs`` (this checkout's code)."""
    env = dict(os.environ, MAVLINK20="1")
    return subprocess.run([sys.executable, "-m", "gcs.cli.main", *args], capture_output=True, text=True,
                          timeout=timeout_s, cwd=REPO, env=env)


def origin_flag(origin: tuple[float, float, float]) -> list[str]:
    """``--origin LAT,LON,ALT`` as a separate southern-hemisphere value, as a user types it
    (argparse once took it for a flag)."""
    return ["--origin", f"{origin[0]:.9f},{origin[1]:.9f},{origin[2]:g}"]


MAV_MISSION_NO_SPACE = 4
ARDUPLANE_AUTO = 10


def mission_answers(tlog: Path) -> tuple[int, int, list[int]]:
    """NO_SPACE answers after the first AUTO heartbeat, largest MISSION_COUNT the GCS sent, modes in flight."""
    m = mavutil.mavlink_connection(str(tlog), dialect="ardupilotmega")
    flying, no_space, largest, modes = False, 0, 0, []
    try:
        while True:
            msg = m.recv_match(type=["HEARTBEAT", "MISSION_ACK", "MISSION_COUNT"])
            if msg is None:
                break
            t = msg.get_type()
            if t == "HEARTBEAT" and msg.get_srcSystem() < 200 and msg.get_srcComponent() == 1:
                flying = flying or msg.custom_mode == ARDUPLANE_AUTO
                if flying and (not modes or modes[-1] != msg.custom_mode):
                    modes.append(msg.custom_mode)
            elif t == "MISSION_ACK" and flying and msg.get_srcSystem() < 200 and msg.type == MAV_MISSION_NO_SPACE:
                no_space += 1
            elif t == "MISSION_COUNT" and msg.get_srcSystem() >= 200 and getattr(msg, "mission_type", 0) == 0:
                largest = max(largest, msg.count)
    finally:
        m.close()
    return no_space, largest, modes


def fly_to_completion(scenario_path: Path, scenario: dict[str, Any], urls: Sequence[str],
                      origin: tuple[float, float, float], run_dir: Path, timeout_s: float) -> dict[str, Any]:
    """``mts-gcs fly`` of a segments-mode scenario; asserts what every fleet must show and returns summary.json.

    The run ends by itself (the guard only catches a hang), flies the scenario's N >= 20 segments to the
    verdict ``completed`` with exit 0, and enters no obstacle or geofence.
    """
    r = run_cli(["fly", str(scenario_path), "--vehicles", ",".join(urls), *origin_flag(origin),
                 "--run-dir", str(run_dir)], timeout_s=timeout_s)
    summary: dict[str, Any] = json.loads((run_dir / "summary.json").read_text())
    assert not r.timed_out, f"no end after {timeout_s:g} s wall ({summary['flight_time_s']:.0f} s of flight): {r.tail}"
    n = scenario["stop"]["segments"]
    assert summary["end_reason"] == f"{n} segments flown", r.tail
    assert summary["segments"] >= 20
    assert summary.get("verdict", "completed") == "completed", summary.get("verdict_reasons")
    assert r.returncode == 0, r.tail
    assert all(v == 0 for v in summary["obstacle_or_geofence_incursions"].values())
    return summary
