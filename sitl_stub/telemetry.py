"""MAVLink 2 messages the simulated ArduPlane sends, and the detection report.

Builders return ``pymavlink`` ``MAVLink_*_message`` objects of the
``ardupilotmega`` dialect; the driver packs them with its own ``MAVLink``
instance (which sets the source system/component and sequence number).
Nothing here does I/O or reads a clock: the simulated time comes in a
:class:`~sitl_stub.vehicle.VehicleState`.

Messages
--------
``HEARTBEAT``
    ``type = MAV_TYPE_FIXED_WING``, ``autopilot = MAV_AUTOPILOT_ARDUPILOTMEGA``,
    ``custom_mode`` = ArduPlane mode number (MANUAL 0, CIRCLE 1, AUTO 10,
    RTL 11, LOITER 12, TAKEOFF 13, GUIDED 15), ``base_mode`` =
    ``CUSTOM_MODE_ENABLED`` | ``SAFETY_ARMED`` when armed |
    ``MANUAL_INPUT_ENABLED`` in MANUAL, ``STABILIZE_ENABLED | GUIDED_ENABLED``
    in the other modes (as ArduPlane), ``system_status`` ``STANDBY`` or
    ``ACTIVE`` (armed).
``GLOBAL_POSITION_INT``, ``ATTITUDE``, ``SYS_STATUS``, ``MISSION_CURRENT``
(with ``total``/``mission_state``/``mission_mode``), ``MISSION_ITEM_REACHED``,
``COMMAND_ACK``, ``STATUSTEXT``, ``AUTOPILOT_VERSION``.

Detection report
----------------
When the sensor disk first covers a target the vehicle sends the detection
report (``STATUSTEXT`` ``MTS DETECT ...`` then ``NAMED_VALUE_INT``
``DET_LAT``/``DET_LON``), whose format, encoder and decoder live in
:mod:`gcs.protocol.detection`, shared with the GCS that decodes it.

Examples
--------
>>> from sitl_stub.vehicle import TargetDetected
>>> event = TargetDetected(0, 120.0, -40.5, -35.36, 149.17, 12.3456, 0.0, 0.0)
>>> [m.get_type() for m in detection_messages(event)]
['STATUSTEXT', 'NAMED_VALUE_INT', 'NAMED_VALUE_INT']
>>> from gcs.protocol.detection import decode_detections
>>> [(r.lat_deg, r.lon_deg, r.x_m, r.time_boot_ms) for r in decode_detections(detection_messages(event))]
[(-35.36, 149.17, 120.0, 12345)]
"""

from __future__ import annotations

import math
from typing import Any, TypeAlias

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs.protocol.detection import detection_messages as encode_detection
from sitl_stub.vehicle import (
    CommandResult,
    FlightMode,
    MissionCurrentChanged,
    MissionItemReached,
    ModeChanged,
    SimEvent,
    StatusText,
    TargetDetected,
    VehicleState,
)

__all__ = [
    "MavMessage",
    "attitude",
    "vfr_hud",
    "wind",
    "autopilot_version",
    "command_ack",
    "detection_messages",
    "global_position_int",
    "heartbeat",
    "messages_for_event",
    "mission_current",
    "mission_item_reached",
    "statustext",
    "sys_status",
]

#: A pymavlink message object (pymavlink ships no type information).
MavMessage: TypeAlias = Any

_SENSORS = (
    mavlink2.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | mavlink2.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | mavlink2.MAV_SYS_STATUS_SENSOR_3D_MAG
    | mavlink2.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | mavlink2.MAV_SYS_STATUS_SENSOR_DIFFERENTIAL_PRESSURE
    | mavlink2.MAV_SYS_STATUS_SENSOR_GPS
    | mavlink2.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
    | mavlink2.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    | mavlink2.MAV_SYS_STATUS_SENSOR_YAW_POSITION
    | mavlink2.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
    | mavlink2.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    | mavlink2.MAV_SYS_STATUS_AHRS
    | mavlink2.MAV_SYS_STATUS_SENSOR_BATTERY
)
_PREARM = mavlink2.MAV_SYS_STATUS_PREARM_CHECK

#: ArduPilot 4.5.0 "official" release, encoded as in AUTOPILOT_VERSION.
_FLIGHT_SW_VERSION = (4 << 24) | (5 << 16) | (0 << 8) | 255
_CAPABILITIES = (
    mavlink2.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
    | mavlink2.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | mavlink2.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | mavlink2.MAV_PROTOCOL_CAPABILITY_MAVLINK2
)


def _time_boot_ms(time_s: float) -> int:
    return int(max(time_s, 0.0) * 1000.0) & 0xFFFFFFFF


def _base_mode(state: VehicleState) -> int:
    if state.mode == FlightMode.MANUAL:
        mode_flags = mavlink2.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
    else:
        mode_flags = mavlink2.MAV_MODE_FLAG_STABILIZE_ENABLED | mavlink2.MAV_MODE_FLAG_GUIDED_ENABLED
    if state.armed:
        mode_flags |= mavlink2.MAV_MODE_FLAG_SAFETY_ARMED
    return int(mode_flags | mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)


def heartbeat(state: VehicleState) -> MavMessage:
    """``HEARTBEAT`` of a fixed-wing ArduPilot vehicle in ``state.mode``.

    Examples
    --------
    >>> from sitl_stub.vehicle import FixedWingSim
    >>> hb = heartbeat(FixedWingSim().state())
    >>> hb.type == mavlink2.MAV_TYPE_FIXED_WING, hb.autopilot == mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA
    (True, True)
    """
    status = mavlink2.MAV_STATE_ACTIVE if state.armed else mavlink2.MAV_STATE_STANDBY
    return mavlink2.MAVLink_heartbeat_message(
        type=mavlink2.MAV_TYPE_FIXED_WING,
        autopilot=mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA,
        base_mode=_base_mode(state),
        custom_mode=int(state.mode),
        system_status=status,
        mavlink_version=3,
    )


def global_position_int(state: VehicleState) -> MavMessage:
    """``GLOBAL_POSITION_INT`` (degE7, millimetres, cm/s north/east/down, cdeg)."""
    if math.isfinite(state.ground_vx_east_m_s):  # ground velocity (air velocity + wind)
        vx_n, vy_e = state.ground_vy_north_m_s, state.ground_vx_east_m_s
    else:
        vx_n = state.speed_m_s * math.sin(state.heading_rad)
        vy_e = state.speed_m_s * math.cos(state.heading_rad)
    hdg_cdeg = round(math.degrees(state.yaw_rad) * 100.0) % 36000
    return mavlink2.MAVLink_global_position_int_message(
        time_boot_ms=_time_boot_ms(state.time_s),
        lat=round(state.lat_deg * 1e7),
        lon=round(state.lon_deg * 1e7),
        alt=round(state.altitude_amsl_m * 1000.0),
        relative_alt=round(state.altitude_m * 1000.0),
        vx=round(vx_n * 100.0),
        vy=round(vy_e * 100.0),
        vz=round(-state.climb_rate_m_s * 100.0),
        hdg=hdg_cdeg,
    )


def _ground_velocity(state: VehicleState) -> tuple[float, float]:
    if math.isfinite(state.ground_vx_east_m_s):
        return state.ground_vx_east_m_s, state.ground_vy_north_m_s
    return state.speed_m_s * math.cos(state.heading_rad), state.speed_m_s * math.sin(state.heading_rad)


def vfr_hud(state: VehicleState) -> MavMessage:
    """``VFR_HUD``: airspeed (the simulated one) and ground speed (air velocity + wind)."""
    gx, gy = _ground_velocity(state)
    return mavlink2.MAVLink_vfr_hud_message(
        airspeed=state.speed_m_s,
        groundspeed=math.hypot(gx, gy),
        heading=round(math.degrees(state.yaw_rad)) % 360,
        throttle=50 if state.airborne else 0,
        alt=state.altitude_amsl_m,
        climb=state.climb_rate_m_s,
    )


def wind(state: VehicleState) -> MavMessage:
    """``WIND`` (ArduPilot): direction the wind blows *from* (deg), speed, as ArduPlane's estimate."""
    gx, gy = _ground_velocity(state)
    wx = gx - state.speed_m_s * math.cos(state.heading_rad) if state.airborne else 0.0
    wy = gy - state.speed_m_s * math.sin(state.heading_rad) if state.airborne else 0.0
    return mavlink2.MAVLink_wind_message(
        direction=math.degrees(math.atan2(-wx, -wy)) % 360.0, speed=math.hypot(wx, wy), speed_z=0.0)


def attitude(state: VehicleState) -> MavMessage:
    """``ATTITUDE``: coordinated-turn roll, flight-path pitch, MAVLink yaw."""
    return mavlink2.MAVLink_attitude_message(
        time_boot_ms=_time_boot_ms(state.time_s),
        roll=state.roll_rad,
        pitch=state.pitch_rad,
        yaw=state.yaw_rad,
        rollspeed=0.0,
        pitchspeed=0.0,
        yawspeed=-state.turn_rate_rad_s,
    )


def sys_status(state: VehicleState, *, prearm_ok: bool = True, drop_rate_comm_pct: float = 0.0) -> MavMessage:
    """``SYS_STATUS``: all sensors healthy, a full 3S battery.

    ``prearm_ok`` sets ``MAV_SYS_STATUS_PREARM_CHECK`` in the health mask
    (ArduPilot reports pre-arm state this way); ``drop_rate_comm_pct`` is
    reported in centi-percent.
    """
    present = _SENSORS | _PREARM
    health = _SENSORS | (_PREARM if prearm_ok else 0)
    drop = min(max(round(drop_rate_comm_pct * 100.0), 0), 10000)
    return mavlink2.MAVLink_sys_status_message(
        onboard_control_sensors_present=present,
        onboard_control_sensors_enabled=present,
        onboard_control_sensors_health=health,
        load=150,
        voltage_battery=12600,
        current_battery=1500 if state.armed else 50,
        battery_remaining=100,
        drop_rate_comm=drop,
        errors_comm=0,
        errors_count1=0,
        errors_count2=0,
        errors_count3=0,
        errors_count4=0,
    )


def mission_current(state: VehicleState) -> MavMessage:
    """``MISSION_CURRENT`` with the MAVLink 2 extension fields."""
    mission_mode = 1 if state.mode == FlightMode.AUTO else 2
    return mavlink2.MAVLink_mission_current_message(
        seq=state.mission_seq,
        total=state.mission_count,
        mission_state=state.mission_state,
        mission_mode=mission_mode,
    )


def mission_item_reached(seq: int) -> MavMessage:
    """``MISSION_ITEM_REACHED``."""
    return mavlink2.MAVLink_mission_item_reached_message(seq=seq)


def command_ack(
    command: int, result: CommandResult | int, target_system: int = 0, target_component: int = 0
) -> MavMessage:
    """``COMMAND_ACK`` for ``command`` (for ``SET_MODE`` ArduPilot acks command 11)."""
    return mavlink2.MAVLink_command_ack_message(
        command=command,
        result=int(result),
        progress=0,
        result_param2=0,
        target_system=target_system,
        target_component=target_component,
    )


def statustext(severity: int, text: str) -> MavMessage:
    """``STATUSTEXT``; ``text`` is ASCII-encoded and cut to 50 characters."""
    data = text.encode("ascii", errors="replace")[:50]
    return mavlink2.MAVLink_statustext_message(severity=int(severity), text=data)


def autopilot_version(system_id: int) -> MavMessage:
    """``AUTOPILOT_VERSION`` (mission int, command int, MAVLink 2)."""
    return mavlink2.MAVLink_autopilot_version_message(
        capabilities=_CAPABILITIES,
        flight_sw_version=_FLIGHT_SW_VERSION,
        middleware_sw_version=0,
        os_sw_version=0,
        board_version=0,
        flight_custom_version=[0] * 8,
        middleware_custom_version=[0] * 8,
        os_custom_version=[0] * 8,
        vendor_id=0,
        product_id=0,
        uid=system_id,
    )


# --------------------------------------------------------------------------- detection


def detection_messages(event: TargetDetected) -> list[MavMessage]:
    """The three messages that report ``event`` (format: :mod:`gcs.protocol.detection`)."""
    return encode_detection(event.target_x_m, event.target_y_m, event.target_lat_deg, event.target_lon_deg,
                            _time_boot_ms(event.time_s))


# --------------------------------------------------------------------------- events


def messages_for_event(event: SimEvent, state: VehicleState) -> list[MavMessage]:
    """Messages that announce a simulator event right away.

    ``MissionItemReached`` -> ``MISSION_ITEM_REACHED``,
    ``MissionCurrentChanged`` -> ``MISSION_CURRENT`` (from ``state``),
    ``StatusText`` -> ``STATUSTEXT``, ``TargetDetected`` -> the detection
    report, ``ModeChanged`` -> ``HEARTBEAT``.
    """
    if isinstance(event, MissionItemReached):
        return [mission_item_reached(event.seq)]
    if isinstance(event, MissionCurrentChanged):
        return [mission_current(state)]
    if isinstance(event, StatusText):
        return [statustext(event.severity, event.text)]
    if isinstance(event, TargetDetected):
        return detection_messages(event)
    if isinstance(event, ModeChanged):
        return [heartbeat(state)]
    return []
