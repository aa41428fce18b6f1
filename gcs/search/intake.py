"""What the vehicles report, taken into the run's state: positions, fix, clocks, mission item, detections. No I/O.

Called by :class:`gcs.search.controller.SearchController` with plain values the driver read from
the links (:class:`PositionMsg`, a fix type, a ``MISSION_CURRENT`` seq, a decoded detection) and
the GCS time ``now``; it updates each :class:`gcs.search.records.VehicleState` and the belief.

Rules
-----
* A position counts only once :class:`gcs.link.telemetry.PositionFilter` accepts it (a 3D fix, or
  a few seconds of non-zero positions without ``GPS_RAW_INT``; not stale; reboots continue the
  vehicle's clock).  Each accepted report queues the densified step it flew (a jump or a long gap:
  its end only), so the belief from reports is O(new points), never a re-scan.
* ``MISSION_CURRENT`` is turned into an index along the plan (window re-bases do not move it); a
  step back is reported; a new item means the mission's DO_CHANGE_SPEED replaced the keeper's
  command (sent again).  Reaching the final loiter while flying and more segments were to come is
  a hold (``loiter`` event, the verdict reads it).
* The first detection only counts; its search time is the detecting vehicle's own flight time
  since AUTO.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from gcs.geo.local_frame import LocalFrame
from gcs.link.telemetry import VehicleTelemetry, step_points
from gcs.protocol.detection import DetectionReport
from gcs.search.lookahead import LookaheadSizer
from gcs.search.records import RunRecord, VehicleState
from planner.belief import BeliefGrid

__all__ = ["PositionMsg", "ReportIntake"]

Emit = Callable[..., None]


@dataclass(frozen=True)
class PositionMsg:
    """The fields of one ``GLOBAL_POSITION_INT`` and its receive stamps (GCS clock, ``.tlog`` wall)."""

    lat_e7: int
    lon_e7: int
    time_boot_ms: int
    vx_cm_s: int  # north
    vy_cm_s: int  # east
    hdg_cdeg: int
    rx_s: float
    rx_unix_s: float

    @classmethod
    def from_mavlink(cls, msg: Any, rx_s: float, rx_unix_s: float) -> PositionMsg:
        return cls(int(msg.lat), int(msg.lon), int(msg.time_boot_ms), int(msg.vx), int(msg.vy), int(msg.hdg),
                   rx_s, rx_unix_s)


def _hz(x: object) -> str:
    return f"{x:.1f}" if isinstance(x, float) else "-"


class ReportIntake:
    """Reports into vehicle state and belief (rules in the module docstring)."""

    def __init__(self, vehicles: list[VehicleState], frame: LocalFrame, record: RunRecord, belief0: BeliefGrid,
                 sensor_radius_m: float, densify_m: float, sizer: LookaheadSizer, emit: Emit) -> None:
        self.vehicles = vehicles
        self.frame = frame
        self.record = record
        self.sensor_radius_m = sensor_radius_m
        self.densify_m = densify_m
        self.sizer = sizer
        self.emit = emit
        self.belief = belief0  # after every coverage point consumed so far
        self.holds_count = False  # set by the controller: reaching the final loiter now is a hold

    @staticmethod
    def telemetry(v: VehicleState) -> VehicleTelemetry:
        assert v.telemetry is not None
        return v.telemetry

    def position(self, v: VehicleState, m: PositionMsg) -> bool:
        """One position; ``True`` when the vehicle rebooted (ask it for its rates again)."""
        tel = self.telemetry(v)
        rep = tel.filter.position(m.lat_e7, m.lon_e7, m.time_boot_ms, m.rx_s, m.rx_unix_s)
        rebooted = tel.filter.reboots > tel.handled_reboots
        if rebooted:
            tel.handled_reboots = tel.filter.reboots
            self.emit("telemetry", f"{v.name}: vehicle rebooted (time_boot_ms went back); asking for rates again",
                      v.name)
        if rep is None:
            return rebooted
        tr = v.track
        if tr.t_s and rep.joined:
            pts = step_points(tr.x_m[-1], tr.y_m[-1], rep.x_m, rep.y_m, self.densify_m)
        else:
            pts = np.array([[rep.x_m, rep.y_m]])
        tel.pending_points.append(pts)
        tel.points_added = int(pts.shape[0])
        # GLOBAL_POSITION_INT: vx is north, vy east (cm/s); local heading is from east, CCW
        heading = (math.atan2(m.vx_cm_s, m.vy_cm_s) if (m.vx_cm_s or m.vy_cm_s)
                   else math.radians(90.0 - m.hdg_cdeg / 100.0))
        tr.append(rep, heading, math.hypot(m.vx_cm_s, m.vy_cm_s) / 100.0)
        tel.meter.add(m.rx_s, rep.vehicle_s)
        if v is self.vehicles[0]:
            self.sizer.leader_report(m.rx_s, rep.vehicle_s)
        v.progress.update(rep.x_m, rep.y_m, t_s=rep.vehicle_s)
        if tel.rate_event_due(m.rx_s):
            d = tel.summary()
            vhz, whz = d["position_rate_vehicle_hz"], d["position_rate_wall_hz"]
            asked = tel.requested_hz.get("GLOBAL_POSITION_INT")
            self.emit("telemetry", f"{v.name}: positions at {_hz(vhz)} Hz vehicle time ({_hz(whz)} Hz wall), "
                      f"asked {asked if asked is not None else '-'} Hz", v.name, vehicle_hz=vhz, wall_hz=whz)
        return rebooted

    def mission_current(self, v: VehicleState, seq: int, wall_s: float) -> None:
        """One ``MISSION_CURRENT`` (``wall_s``: GCS seconds since the run started)."""
        absolute = v.seqmap.absolute(seq)
        if v.current_history and absolute < v.plan_seq and v.uploaded_len > 0:
            v.current_regressions += 1
            self.emit("error", f"{v.name}: MISSION_CURRENT went back from {v.current_seq} to {seq} "
                      f"(plan item {v.plan_seq} -> {absolute})", v.name, previous=v.current_seq, seq=seq)
        if seq != v.current_seq or not v.current_history:
            v.current_history.append((wall_s, seq))
            v.last_speed_cmd = 0.0  # the DO_CHANGE_SPEED items before the new NAV item replaced the keeper's
        v.current_seq = seq
        v.plan_seq = absolute
        if v.uploaded_len > 0 and seq == v.uploaded_len - 1 and self.holds_count and not v.loitered_early:
            v.loitered_early = True
            self.emit("loiter", f"{v.name} reached its final loiter before the next segment arrived", v.name)

    def detection(self, v: VehicleState, report: DetectionReport, rx_s: float, wall_s: float) -> bool:
        """A decoded detection report; ``True`` when it is the run's first (the search ends)."""
        if self.record.detection is not None:
            return False
        x, y = self.frame.to_local(report.lat_deg, report.lon_deg)
        # the report's time is the detecting vehicle's boot clock: its own flight time since AUTO
        # comes from its own clock, at the GCS time AUTO was engaged
        boot_s = report.time_boot_ms / 1000.0
        tr = v.track
        own_s = (boot_s - tr.boot_s[-1] + tr.t_s[-1]) if tr.t_s else None
        start = tr.vehicle_s_at(self.record.search_start_rx_s) if self.record.search_start_rx_s is not None else None
        self.record.detection = {
            "vehicle": v.name,
            "t_s": boot_s,  # the detecting vehicle's time_boot_ms (its own clock)
            "search_time_s": (own_s - start) if own_s is not None and start is not None else None,
            "rx_s": rx_s,
            "position_m": [float(x), float(y)],
            "wall_s": wall_s,
        }
        self.emit("detection", f"target detected by {v.name} at ({x:.0f}, {y:.0f}) m", v.name)
        return True

    def belief_from_reports(self) -> BeliefGrid:
        """Belief after the non-detections along every reported track (Eq. 2 with reports), incrementally."""
        pts = []
        for v in self.vehicles:
            tel = self.telemetry(v)
            pts.extend(tel.pending_points)
            tel.pending_points = []
        if pts:
            self.belief = self.belief.observe(np.concatenate(pts), self.sensor_radius_m)
        return self.belief
