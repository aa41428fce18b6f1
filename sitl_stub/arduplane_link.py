"""MAVLink side of the ArduPlane profile, used by :class:`sitl_stub.server.VehicleEndpoint` (sans-IO).

:class:`ArduPlaneLink` is consulted by the endpoint when
``SitlOptions.arduplane`` is set.  It owns the vehicle's boot clock (its
offset), the :class:`~sitl_stub.streams.StreamScheduler` and the rules of
:class:`~sitl_stub.arduplane.ArduPlaneBehaviour` that touch messages:

* ``MISSION_COUNT`` above the capacity of its mission type:
  ``MISSION_ACK(NO_SPACE)`` and a WARNING "Only N items are supported",
  before the upload starts (as ``MissionItemProtocol::handle_mission_count``);
  during ``boot_no_space_s`` the capacity is 0 ("Only 0 items are supported",
  measured);
* mission items served on download rewritten to what ArduPlane stores
  (:func:`~sitl_stub.arduplane.stored_item`), item 0 = the vehicle's home
  (all zero before its GPS fix, when ArduPlane has no home yet); a legacy
  ``MISSION_REQUEST`` on download draws the WARNING "got MISSION_REQUEST;
  use MISSION_REQUEST_INT!" once (measured);
* a download request past the end is answered ``MISSION_COUNT`` (the real
  size) then ``MISSION_ACK(INVALID_SEQUENCE)`` (measured);
* "Flight plan received" (INFO) after the ``MISSION_ACK`` of an accepted
  mission upload (measured);
* ``MAV_CMD_SET_MESSAGE_INTERVAL``, ``MAV_CMD_GET_MESSAGE_INTERVAL`` and
  ``REQUEST_DATA_STREAM`` (:mod:`sitl_stub.streams`);
* the periodic telemetry in simulated time: HEARTBEAT 1 Hz, the streams at
  their intervals, ``GLOBAL_POSITION_INT`` with ``lat = lon = 0`` and
  ``GPS_RAW_INT`` without fix before ``fix_delay_s``.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs.protocol.items import MissionType
from gcs.protocol.messages import item_to_legacy_message, item_to_message, mission_ack, mission_count
from sitl_stub import telemetry
from sitl_stub.arduplane import (
    ArduPlaneBehaviour,
    global_position_int_before_fix,
    gps_raw_int,
    home_item,
    stored_item,
)
from sitl_stub.streams import StreamScheduler
from sitl_stub.vehicle import CommandResult, FixedWingSim, VehicleState

__all__ = ["ArduPlaneLink"]

_M = mavlink2
_HEARTBEAT_INTERVAL_S = 1.0
_LEGACY_TEXT = "got MISSION_REQUEST; use MISSION_REQUEST_INT!"


class ArduPlaneLink:
    """ArduPlane message rules of one vehicle.

    Parameters
    ----------
    behaviour : ArduPlaneBehaviour
        The profile.
    sim : FixedWingSim
        The aircraft (home, time, state).
    boot_offset_s : float
        The vehicle's boot clock at simulated time 0.
    """

    def __init__(self, behaviour: ArduPlaneBehaviour, sim: FixedWingSim, boot_offset_s: float = 0.0) -> None:
        if not (math.isfinite(boot_offset_s) and boot_offset_s >= 0.0):
            raise ValueError(f"boot_offset_s: expected a finite number >= 0, got {boot_offset_s!r}")
        self.behaviour = behaviour
        self.sim = sim
        self.boot_offset_s = float(boot_offset_s)
        self.streams = StreamScheduler(behaviour.default_interval_s, behaviour.max_rate_hz,
                                       behaviour.max_wall_rate_hz)  # fmt: skip
        self._next_heartbeat_s = 0.0
        self._legacy_warned = False

    # ------------------------------------------------------------------ clock and fix

    def time_boot_s(self, sim_s: float) -> float:
        """The vehicle's own boot clock at simulated time ``sim_s``."""
        return self.boot_offset_s + sim_s

    def boot_state(self, state: VehicleState) -> VehicleState:
        """``state`` with ``time_s`` on the vehicle's boot clock (what ``time_boot_ms`` carries)."""
        return replace(state, time_s=self.time_boot_s(state.time_s)) if self.boot_offset_s else state

    @property
    def fixed(self) -> bool:
        """Whether the GPS has its fix (simulated time since the fleet started >= ``fix_delay_s``)."""
        return self.sim.time_s + 1e-6 >= self.behaviour.fix_delay_s

    # ------------------------------------------------------------------ commands

    def handle_command(self, command: int, params: list[float], src: tuple[int, int]) -> list[Any] | None:
        """Answer 510/511 (ack included, in ArduPilot's order); ``None`` for other commands."""
        if command == _M.MAV_CMD_SET_MESSAGE_INTERVAL:
            result, text = self.streams.set_interval_us(params[0], params[1])
            out = [telemetry.command_ack(command, result, *src)]
            if text:
                out.append(telemetry.statustext(_M.MAV_SEVERITY_INFO, text))
            return out
        if command == _M.MAV_CMD_GET_MESSAGE_INTERVAL:
            mid = int(params[0]) if math.isfinite(params[0]) and 0 <= params[0] < 2**24 else 0
            known = math.isfinite(params[0]) and self.streams.knows(mid)
            interval = self.streams.interval_us(mid) if known else 0
            result = CommandResult.ACCEPTED if known else CommandResult.FAILED
            return [
                _M.MAVLink_message_interval_message(message_id=mid & 0xFFFF, interval_us=interval),
                telemetry.command_ack(command, result, *src),
            ]
        return None

    def handle_request_data_stream(self, msg: Any) -> None:
        """Apply a ``REQUEST_DATA_STREAM`` (no reply, as ArduPilot)."""
        self.streams.request_data_stream(int(msg.req_stream_id), int(msg.req_message_rate), int(msg.start_stop))

    # ------------------------------------------------------------------ missions

    def refuse_count(self, msg: Any) -> list[Any] | None:
        """``MISSION_ACK(NO_SPACE)`` + text for a ``MISSION_COUNT`` over capacity, else ``None``."""
        capacity = self.behaviour.capacity(int(msg.mission_type))
        if capacity is not None and self.sim.time_s < self.behaviour.boot_no_space_s:
            capacity = 0  # storage not initialised yet
        if capacity is None or int(msg.count) <= capacity:
            return None
        ack = mission_ack(msg.get_srcSystem(), msg.get_srcComponent(), _M.MAV_MISSION_NO_SPACE, int(msg.mission_type))
        return [ack, telemetry.statustext(_M.MAV_SEVERITY_WARNING, f"Only {capacity} items are supported")]

    def home(self) -> Any:
        """Item 0 as downloaded: the home, or zeros before the fix (no home yet)."""
        if not self.fixed:
            return home_item(0.0, 0.0, 0.0)
        lat, lon = self.sim.frame.to_wgs84(*self.sim.home_xy)
        return home_item(lat, lon, self.sim.state().altitude_amsl_m - self.sim.altitude_m)

    def rewrite_replies(self, request: Any, replies: list[Any], stored: tuple[Any, ...]) -> list[Any]:
        """Replace served MISSION items by what ArduPlane would return; add its texts."""
        if not self.behaviour.normalise_download:
            return replies
        out: list[Any] = []
        for reply in replies:
            kind = reply.get_type()
            if (
                kind == "MISSION_ACK"
                and reply.type == _M.MAV_MISSION_INVALID_SEQUENCE
                and reply.mission_type == MissionType.MISSION
                and request.get_type() in ("MISSION_REQUEST_INT", "MISSION_REQUEST")
            ):
                # "educate the GCS on the actual size of the mission" (MissionItemProtocol_Waypoints::get_item)
                out.append(mission_count(reply.target_system, reply.target_component, len(stored), 0))
            if kind in ("MISSION_ITEM_INT", "MISSION_ITEM") and reply.mission_type == MissionType.MISSION:
                seq = int(reply.seq)
                item = self.home() if seq == 0 else stored_item(stored[seq])
                if kind == "MISSION_ITEM":
                    out.append(item_to_legacy_message(item, reply.target_system, reply.target_component))
                    if not self._legacy_warned:
                        self._legacy_warned = True
                        out.append(telemetry.statustext(_M.MAV_SEVERITY_WARNING, _LEGACY_TEXT))
                else:
                    out.append(item_to_message(item, reply.target_system, reply.target_component))
            else:
                out.append(reply)
        return out

    def upload_texts(self, request: Any, replies: list[Any]) -> list[Any]:
        """Send "Flight plan received" after the accepting ``MISSION_ACK`` of a mission upload."""
        if not self.behaviour.flight_plan_text or request.get_type() not in (
            "MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_COUNT"
        ):  # fmt: skip
            return []
        for reply in replies:
            if (
                reply.get_type() == "MISSION_ACK"
                and reply.type == _M.MAV_MISSION_ACCEPTED
                and reply.mission_type == MissionType.MISSION
            ):
                return [telemetry.statustext(_M.MAV_SEVERITY_INFO, "Flight plan received")]
        return []

    # ------------------------------------------------------------------ telemetry

    def periodic(self, sim_s: float, speedup: float, prearm_ok: bool, loss: float) -> list[Any]:
        """Telemetry due at simulated time ``sim_s`` (HEARTBEAT and the streams)."""
        msgs: list[Any] = []
        state: VehicleState | None = None
        if sim_s >= self._next_heartbeat_s:
            state = self.sim.state()
            msgs.append(telemetry.heartbeat(state))
            period = max(_HEARTBEAT_INTERVAL_S, speedup / self.behaviour.max_wall_rate_hz)
            nxt = self._next_heartbeat_s + period
            self._next_heartbeat_s = nxt if nxt > sim_s - period else sim_s + period
        due = self.streams.due(sim_s, speedup)
        if not due:
            return msgs
        state = state or self.sim.state()
        boot = self.boot_state(state)
        for mid in due:
            msgs.append(self._build(mid, boot, prearm_ok, loss))
        return msgs

    def next_due_s(self) -> float:
        """Simulated time of the next periodic message."""
        streams = self.streams.next_due_s()
        return self._next_heartbeat_s if streams is None else min(streams, self._next_heartbeat_s)

    def _build(self, mid: int, boot: VehicleState, prearm_ok: bool, loss: float) -> Any:
        if mid == _M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
            if not self.fixed:
                return global_position_int_before_fix(boot, int(boot.time_s * 1000.0) & 0xFFFFFFFF)
            return telemetry.global_position_int(boot)
        if mid == _M.MAVLINK_MSG_ID_GPS_RAW_INT:
            return gps_raw_int(boot, self.behaviour, self.fixed, boot.time_s)
        if mid == _M.MAVLINK_MSG_ID_ATTITUDE:
            return telemetry.attitude(boot)
        if mid == _M.MAVLINK_MSG_ID_VFR_HUD:
            return telemetry.vfr_hud(boot)
        if mid == _M.MAVLINK_MSG_ID_WIND:
            return telemetry.wind(boot)
        if mid == _M.MAVLINK_MSG_ID_SYS_STATUS:
            return telemetry.sys_status(boot, prearm_ok=prearm_ok, drop_rate_comm_pct=100.0 * loss)
        return telemetry.mission_current(boot)
