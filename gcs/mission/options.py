"""How trajectories become mission items: :class:`MissionOptions` and the follower profile.

The knobs of the placement rule (:mod:`gcs.mission.placement`) and of the items built
around it (:mod:`gcs.mission.build`: altitudes, take-off, acceptance and loiter radii),
validated once when the options are made so every builder can trust them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from gcs.mission.takeoff import DEFAULT_TAKEOFF_ALTITUDE_M, estimated_takeoff_run_m

__all__ = ["MissionOptions", "follower_mission_options"]


@dataclass(frozen=True)
class MissionOptions:
    """How trajectories become mission items.

    Parameters
    ----------
    altitude_m : float
        Cruise altitude relative to home, metres (> 0).
    max_heading_step_deg : float
        Largest heading change between consecutive waypoints, in (0, 180].
    acceptance_radius_m : float
        Waypoint acceptance radius (NAV_WAYPOINT param2), metres (> 0).
    speed_tolerance_m_s : float
        A speed command is issued when the planned speed differs from the last
        commanded one by more than this (> 0).
    loiter_radius_m : float or None
        Final loiter radius, positive clockwise, negative counter-clockwise;
        ``None`` lets the autopilot use its default (param3 = 0).
    takeoff_altitude_m : float or None
        Takeoff altitude relative to home; ``None`` means 40 m
        (:data:`gcs.mission.takeoff.DEFAULT_TAKEOFF_ALTITUDE_M`), or ``altitude_m`` when lower.
        NAV_TAKEOFF ends at this height; the aircraft climbs on to ``altitude_m`` on the first legs.
    takeoff_pitch_deg : float
        Minimum climb pitch for NAV_TAKEOFF (param1), degrees in [0, 45].
    takeoff_clearance_m : float or None
        Waypoints of a mission with NAV_TAKEOFF closer than this to home along the take-off heading
        (the first sample's) are left out, so the first one flown lies beyond the take-off run;
        ``None`` estimates the run from the take-off altitude
        (:func:`gcs.mission.takeoff.estimated_takeoff_run_m`, measured on ArduPlane SITL); 0 keeps all.
    straight_rate_threshold_deg_s : float
        Turn rates below this count as straight flight (>= 0).
    turn_rate_tolerance_deg_s : float
        Turn-rate jumps larger than this between consecutive intervals mark an
        arc-to-arc junction (> 0).
    command_initial_speed : bool
        Put a DO_CHANGE_SPEED to the first planned speed before the first
        waypoint.
    speed_waypoints : bool
        ``True``: a speed change gets its own waypoint where it starts (rule 4).
        ``False``: no extra waypoint; the change goes before the waypoint that ends
        the leg where it starts, at most one per waypoint (the last change wins) -
        the sparse profile of :func:`follower_mission_options`.
    """

    altitude_m: float = 120.0
    max_heading_step_deg: float = 15.0
    acceptance_radius_m: float = 60.0
    speed_tolerance_m_s: float = 0.5
    loiter_radius_m: float | None = None
    takeoff_altitude_m: float | None = None
    takeoff_pitch_deg: float = 15.0
    takeoff_clearance_m: float | None = None
    straight_rate_threshold_deg_s: float = 0.5
    turn_rate_tolerance_deg_s: float = 0.5
    command_initial_speed: bool = True
    speed_waypoints: bool = True

    def __post_init__(self) -> None:
        def finite(name: str, value: object) -> float:
            if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
                raise ValueError(f"{name}: expected a finite number, got {value!r}")
            return float(value)

        if finite("altitude_m", self.altitude_m) <= 0:
            raise ValueError(f"altitude_m: expected > 0 m, got {self.altitude_m!r}")
        if not 0 < finite("max_heading_step_deg", self.max_heading_step_deg) <= 180:
            raise ValueError(f"max_heading_step_deg: expected in (0, 180], got {self.max_heading_step_deg!r}")
        if finite("acceptance_radius_m", self.acceptance_radius_m) <= 0:
            raise ValueError(f"acceptance_radius_m: expected > 0 m, got {self.acceptance_radius_m!r}")
        if finite("speed_tolerance_m_s", self.speed_tolerance_m_s) <= 0:
            raise ValueError(f"speed_tolerance_m_s: expected > 0 m/s, got {self.speed_tolerance_m_s!r}")
        if self.loiter_radius_m is not None:
            finite("loiter_radius_m", self.loiter_radius_m)
        if self.takeoff_altitude_m is not None and finite("takeoff_altitude_m", self.takeoff_altitude_m) <= 0:
            raise ValueError(f"takeoff_altitude_m: expected > 0 m, got {self.takeoff_altitude_m!r}")
        if self.takeoff_clearance_m is not None and finite("takeoff_clearance_m", self.takeoff_clearance_m) < 0:
            raise ValueError(f"takeoff_clearance_m: expected >= 0 m, got {self.takeoff_clearance_m!r}")
        if not 0 <= finite("takeoff_pitch_deg", self.takeoff_pitch_deg) <= 45:
            raise ValueError(f"takeoff_pitch_deg: expected in [0, 45] deg, got {self.takeoff_pitch_deg!r}")
        if finite("straight_rate_threshold_deg_s", self.straight_rate_threshold_deg_s) < 0:
            raise ValueError(
                f"straight_rate_threshold_deg_s: expected >= 0, got {self.straight_rate_threshold_deg_s!r}"
            )
        if finite("turn_rate_tolerance_deg_s", self.turn_rate_tolerance_deg_s) <= 0:
            raise ValueError(
                f"turn_rate_tolerance_deg_s: expected > 0, got {self.turn_rate_tolerance_deg_s!r}"
            )

    @property
    def effective_takeoff_altitude_m(self) -> float:
        """Takeoff altitude actually used (40 m, or ``altitude_m`` when lower, when not set)."""
        if self.takeoff_altitude_m is None:
            return min(self.altitude_m, DEFAULT_TAKEOFF_ALTITUDE_M)
        return self.takeoff_altitude_m

    @property
    def effective_takeoff_clearance_m(self) -> float:
        """Take-off clearance actually used (the estimated run when not set)."""
        if self.takeoff_clearance_m is None:
            return estimated_takeoff_run_m(self.effective_takeoff_altitude_m)
        return self.takeoff_clearance_m


def follower_mission_options(
    opts: MissionOptions, speed_tolerance_m_s: float = 3.0, turn_rate_tolerance_deg_s: float = 2.0
) -> MissionOptions:
    """``opts`` for a follower: a sparse speed profile (no waypoint of its own per speed change, a change
    only beyond ``speed_tolerance_m_s``) and arcs merged across turn-rate jumps up to
    ``turn_rate_tolerance_deg_s`` (still a waypoint every ``max_heading_step_deg``, on the planned path).

    The GCS commands each follower's speed from the position reports anyway (formation keeping by
    ``DO_CHANGE_SPEED`` commands), so the mission only needs the profile's large steps as a
    feed-forward that survives a lost link; every item saved keeps the rolling window on the vehicle
    short.

    Examples
    --------
    >>> o = follower_mission_options(MissionOptions(speed_tolerance_m_s=2.0))
    >>> o.speed_tolerance_m_s, o.turn_rate_tolerance_deg_s, o.speed_waypoints
    (3.0, 2.0, False)
    """
    from dataclasses import replace

    return replace(opts, speed_tolerance_m_s=max(opts.speed_tolerance_m_s, speed_tolerance_m_s),
                   turn_rate_tolerance_deg_s=max(opts.turn_rate_tolerance_deg_s, turn_rate_tolerance_deg_s),
                   speed_waypoints=False)
