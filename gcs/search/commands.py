"""What :class:`gcs.search.controller.SearchController` asks its driver to do (plain data, no I/O).

Each command names one action; the driver (:class:`gcs.search.runner.SearchRun`) performs it and
feeds the outcome back to the controller where one is expected (``Plan`` -> ``on_plan_ready``,
``Upload`` -> ``on_upload_result``, ``SetCurrent`` -> ``on_set_current_result``, ``Start`` ->
``on_started``).
"""

from __future__ import annotations

from dataclasses import dataclass

from gcs.search.records import RunError, RunEvent
from planner.belief import BeliefGrid
from planner.handover_rule import HandoverMemory
from planner.problem import FleetState

__all__ = ["ChangeSpeed", "Command", "Done", "Emit", "Fail", "Plan", "RequestRates", "SetCurrent", "SetMode",
           "Start", "Upload"]


@dataclass(frozen=True)
class Plan:
    """Plan segment ``index`` from ``state`` on ``belief`` (``goal_m``: a stall recovery's goal).

    ``handover``: the sweep hand-over's memory (:mod:`gcs.search.handover`); ``None`` when the run
    has no hand-over (a pattern, or ``planning.sweep_handover = false``).
    """

    index: int
    state: FleetState
    belief: BeliefGrid
    goal_m: tuple[float, float] | None = None
    handover: HandoverMemory | None = None


@dataclass(frozen=True)
class Upload:
    """Put ``vehicle``'s mission on it (within its capacity: appended or as a re-based window)."""

    vehicle: str
    index: int
    label: str
    with_fence: bool = False


@dataclass(frozen=True)
class SetCurrent:
    """``MISSION_SET_CURRENT`` ``seq`` on ``vehicle`` (a vehicle that held rejoins its plan)."""

    vehicle: str
    seq: int


@dataclass(frozen=True)
class SetMode:
    """Every vehicle to ``mode`` (``LOITER``, ``AUTO``, ``RTL``), for ``reason``."""

    mode: str
    reason: str


@dataclass(frozen=True)
class ChangeSpeed:
    """``MAV_CMD_DO_CHANGE_SPEED`` (airspeed) on ``vehicle`` (formation keeping)."""

    vehicle: str
    airspeed_m_s: float


@dataclass(frozen=True)
class RequestRates:
    """Ask ``vehicle`` for the run's telemetry rates again (``why``: reboot, link regained)."""

    vehicle: str
    why: str


@dataclass(frozen=True)
class Start:
    """Arm every vehicle (retrying while it refuses), then all to ``AUTO`` at once."""


@dataclass(frozen=True)
class Emit:
    """Tell the run's listener about ``event`` (already in the record)."""

    event: RunEvent


@dataclass(frozen=True)
class Fail:
    """The run cannot continue: raise ``error``."""

    error: RunError


@dataclass(frozen=True)
class Done:
    """The run is over (after the commands before it)."""


Command = Plan | Upload | SetCurrent | SetMode | ChangeSpeed | RequestRates | Start | Emit | Fail | Done
