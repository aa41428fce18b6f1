"""The vehicle's ``HEARTBEAT``: which heartbeats are the vehicle's, and what they say (armed, mode).

A link trusts one vehicle: the first autopilot heartbeat (not from a GCS, autopilot not
``MAV_AUTOPILOT_INVALID``, from the link's target component) fixes its system id unless
one was given, and later heartbeats from any other system are ignored
(:func:`vehicle_heartbeat`).  The GCS's own heartbeat is :func:`gcs_heartbeat`.  Pure
functions of a message and ``now``, apart from the asyncio link that tracks ``UP``/``LOST``
(:mod:`gcs.link.connection`), so the rule is testable without a socket.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

__all__ = ["ARDUPLANE_MODES", "VehicleHeartbeat", "gcs_heartbeat", "vehicle_heartbeat"]

#: ArduPlane ``custom_mode`` numbers by mode name (ArduPlane ``mode.h``).
ARDUPLANE_MODES: Mapping[str, int] = MappingProxyType(
    {
        "MANUAL": 0,
        "CIRCLE": 1,
        "STABILIZE": 2,
        "TRAINING": 3,
        "ACRO": 4,
        "FBWA": 5,
        "FBWB": 6,
        "CRUISE": 7,
        "AUTOTUNE": 8,
        "AUTO": 10,
        "RTL": 11,
        "LOITER": 12,
        "TAKEOFF": 13,
        "AVOID_ADSB": 14,
        "GUIDED": 15,
        "QSTABILIZE": 17,
        "QHOVER": 18,
        "QLOITER": 19,
        "QLAND": 20,
        "QRTL": 21,
        "QAUTOTUNE": 22,
        "QACRO": 23,
        "THERMAL": 24,
        "LOITER_ALT_QLAND": 25,
    }
)
_MODE_NAMES = {number: name for name, number in ARDUPLANE_MODES.items()}


@dataclass(frozen=True)
class VehicleHeartbeat:
    """Last ``HEARTBEAT`` of the vehicle.

    Attributes
    ----------
    system_id, component_id : int
        Sender of the heartbeat.
    type : int
        ``MAV_TYPE`` (1 = fixed wing).
    autopilot : int
        ``MAV_AUTOPILOT`` (3 = ArduPilot).
    base_mode : int
        ``MAV_MODE_FLAG`` bits.
    custom_mode : int
        Autopilot-specific mode number (ArduPlane: :data:`ARDUPLANE_MODES`).
    system_status : int
        ``MAV_STATE``.
    received_s : float
        Link clock time of reception.
    """

    system_id: int
    component_id: int
    type: int
    autopilot: int
    base_mode: int
    custom_mode: int
    system_status: int
    received_s: float

    @property
    def armed(self) -> bool:
        """``True`` when ``MAV_MODE_FLAG_SAFETY_ARMED`` is set."""
        return bool(self.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED)

    @property
    def mode_name(self) -> str:
        """ArduPlane mode name for ArduPilot fixed wings, else the mode number as text."""
        if self.autopilot == mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA and self.type == mavlink2.MAV_TYPE_FIXED_WING:
            return _MODE_NAMES.get(self.custom_mode, str(self.custom_mode))
        return str(self.custom_mode)


def vehicle_heartbeat(
    msg: Any, target_system: int | None, target_component: int, now: float
) -> VehicleHeartbeat | None:
    """``msg`` (a ``HEARTBEAT``) as the vehicle's heartbeat received at ``now``, or ``None`` when it is not one.

    Not the vehicle's: a GCS's, one with ``MAV_AUTOPILOT_INVALID``, one from another component than
    ``target_component``, one from another system than ``target_system`` (any system while ``None``),
    or one with unreadable fields.
    """
    try:
        kind, autopilot = int(msg.type), int(msg.autopilot)
        system, component = int(msg.get_srcSystem()), int(msg.get_srcComponent())
    except (TypeError, ValueError, AttributeError):
        return None
    if kind == mavlink2.MAV_TYPE_GCS or autopilot == mavlink2.MAV_AUTOPILOT_INVALID:
        return None
    if component != target_component:
        return None
    if target_system is not None and system != target_system:
        return None
    return VehicleHeartbeat(
        system_id=system,
        component_id=component,
        type=kind,
        autopilot=autopilot,
        base_mode=int(msg.base_mode),
        custom_mode=int(msg.custom_mode),
        system_status=int(msg.system_status),
        received_s=now,
    )


def gcs_heartbeat() -> Any:
    """The ``HEARTBEAT`` a ground station sends (``MAV_TYPE_GCS``, no autopilot, active)."""
    return mavlink2.MAVLink_heartbeat_message(
        mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, mavlink2.MAV_STATE_ACTIVE, 3
    )
