"""Commands to the vehicle over a link: ``COMMAND_LONG`` with its ``COMMAND_ACK``, modes, arming, rates.

Small command helpers (:meth:`LinkCommands.send_command_long`, :meth:`~LinkCommands.set_mode`,
:meth:`~LinkCommands.arm`, :meth:`~LinkCommands.disarm`) return the vehicle's
``COMMAND_ACK`` as a :class:`CommandAck`, retrying on timeout.

Telemetry rates: :meth:`LinkCommands.request_message_rates` asks for each message
with ``MAV_CMD_SET_MESSAGE_INTERVAL`` (511) and checks its ``COMMAND_ACK``; a
message refused, unsupported or unanswered falls back to the old
``REQUEST_DATA_STREAM`` (66) for the stream that carries it (ArduPilot's
``SRn_*`` groups).  Rates are in the vehicle's time: at a SITL speed-up ``S``
they arrive ``S`` times faster in wall time.

:class:`LinkCommands` is mixed into :class:`gcs.link.connection.MavLink`, which gives it
``send``, ``add_listener`` and the vehicle's address; it keeps the command vocabulary
apart from the transport, the heartbeat tracking and the subscribers of the link.
"""

from __future__ import annotations

import asyncio
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from types import MappingProxyType
from typing import TYPE_CHECKING, Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs.link.heartbeat import ARDUPLANE_MODES

__all__ = ["DATA_STREAM_OF", "CommandAck", "LinkCommands", "RateRequest"]

_MAV_RESULT_IN_PROGRESS = 5
_FORCE_ARM_MAGIC = 2989.0
_FORCE_DISARM_MAGIC = 21196.0


@dataclass(frozen=True)
class CommandAck:
    """Answer to a ``COMMAND_LONG``.

    Attributes
    ----------
    command : int
        ``MAV_CMD`` that was sent.
    result : int or None
        ``MAV_RESULT`` of the final ``COMMAND_ACK``; ``None`` when none came.
    attempts : int
        How many times the command was sent.
    detail : str
        Empty when acknowledged, else why not.
    """

    command: int
    result: int | None
    attempts: int
    detail: str = ""

    @property
    def accepted(self) -> bool:
        """``True`` for ``MAV_RESULT_ACCEPTED``."""
        return self.result is not None and self.result == int(mavlink2.MAV_RESULT_ACCEPTED)

    @property
    def result_name(self) -> str:
        """``MAV_RESULT`` name without prefix (``"ACCEPTED"``), or ``"NO_ACK"``."""
        if self.result is None:
            return "NO_ACK"
        entry = mavlink2.enums["MAV_RESULT"].get(self.result)
        return entry.name.removeprefix("MAV_RESULT_") if entry is not None else str(self.result)


#: ``REQUEST_DATA_STREAM`` stream carrying each message on ArduPilot (fallback of SET_MESSAGE_INTERVAL).
DATA_STREAM_OF: Mapping[str, int] = MappingProxyType(
    {
        "GLOBAL_POSITION_INT": int(mavlink2.MAV_DATA_STREAM_POSITION),
        "GPS_RAW_INT": int(mavlink2.MAV_DATA_STREAM_EXTENDED_STATUS),
        "MISSION_CURRENT": int(mavlink2.MAV_DATA_STREAM_EXTENDED_STATUS),
        "SYS_STATUS": int(mavlink2.MAV_DATA_STREAM_EXTENDED_STATUS),
        "ATTITUDE": int(mavlink2.MAV_DATA_STREAM_EXTRA1),
        "VFR_HUD": int(mavlink2.MAV_DATA_STREAM_EXTRA2),
        "SYSTEM_TIME": int(mavlink2.MAV_DATA_STREAM_EXTRA3),
    }
)


@dataclass(frozen=True)
class RateRequest:
    """Outcome of :meth:`LinkCommands.request_message_rates`.

    Attributes
    ----------
    requested_hz : mapping of str to float
        Rate asked per message name (vehicle time).
    results : mapping of str to str
        ``MAV_RESULT`` name of the ``SET_MESSAGE_INTERVAL`` answer per message
        (``"ACCEPTED"``, ``"UNSUPPORTED"``, ``"NO_ACK"``, ...).
    fallback_streams : mapping of int to float
        ``REQUEST_DATA_STREAM`` streams sent (stream id -> Hz) for the messages
        not accepted; empty when every message was accepted.
    """

    requested_hz: Mapping[str, float]
    results: Mapping[str, str]
    fallback_streams: Mapping[int, float]

    @property
    def all_accepted(self) -> bool:
        """Every message accepted by ``SET_MESSAGE_INTERVAL``."""
        return all(r == "ACCEPTED" for r in self.results.values())

    def summary(self) -> str:
        """One line for events and logs."""
        parts = [f"{name} {hz:g} Hz {self.results.get(name, '?')}" for name, hz in self.requested_hz.items()]
        text = "SET_MESSAGE_INTERVAL: " + ", ".join(parts)
        if self.fallback_streams:
            text += "; REQUEST_DATA_STREAM " + ", ".join(f"{k}@{v:g} Hz" for k, v in self.fallback_streams.items())
        return text


class LinkCommands:
    """The command helpers of a link (mixed into :class:`gcs.link.connection.MavLink`)."""

    if TYPE_CHECKING:  # given by the link
        name: str
        system_id: int
        target_component: int

        def send(self, msg: Any) -> bool: ...

        def add_listener(self, callback: Callable[[Any], None]) -> Callable[[], None]: ...

        def _require_target(self) -> int: ...

    async def send_command_long(
        self,
        command: int,
        params: Sequence[float] = (),
        *,
        timeout_s: float = 1.0,
        retries: int = 3,
    ) -> CommandAck:
        """Send ``COMMAND_LONG`` until its ``COMMAND_ACK`` arrives.

        ``MAV_RESULT_IN_PROGRESS`` answers extend the wait without re-sending.

        Parameters
        ----------
        command : int
            ``MAV_CMD`` id.
        params : sequence of float
            ``param1..param7`` (missing ones are 0).
        timeout_s : float
            Wait per attempt.
        retries : int
            Re-sends after the first attempt (``confirmation`` counts them).

        Raises
        ------
        LinkError
            If the vehicle's system id is not known yet.
        ValueError
            If more than 7 params are given.
        """
        target = self._require_target()
        if len(params) > 7:
            raise ValueError(f"params: expected at most 7 values (param1..param7), got {len(params)}")
        values = [float(p) for p in params] + [0.0] * (7 - len(params))
        loop = asyncio.get_running_loop()
        acks: asyncio.Queue[int] = asyncio.Queue()

        def on_msg(msg: Any) -> None:
            if msg.get_type() != "COMMAND_ACK" or msg.get_srcSystem() != target:
                return
            if int(msg.command) != command or getattr(msg, "target_system", 0) not in (0, self.system_id):
                return
            acks.put_nowait(int(msg.result))

        remove = self.add_listener(on_msg)
        try:
            for attempt in range(retries + 1):
                self.send(
                    mavlink2.MAVLink_command_long_message(
                        target, self.target_component, command, min(attempt, 255), *values
                    )
                )
                deadline = loop.time() + timeout_s
                while True:
                    remaining = deadline - loop.time()
                    if remaining <= 0:
                        break
                    try:
                        result = await asyncio.wait_for(acks.get(), timeout=remaining)
                    except TimeoutError:
                        break
                    if result == _MAV_RESULT_IN_PROGRESS:
                        deadline = loop.time() + timeout_s
                        continue
                    return CommandAck(command, result, attempt + 1)
            return CommandAck(
                command, None, retries + 1, f"no COMMAND_ACK after {retries + 1} attempts of {timeout_s} s"
            )
        finally:
            remove()

    async def set_message_interval(
        self, message: str, rate_hz: float, *, timeout_s: float = 1.0, retries: int = 2
    ) -> CommandAck:
        """Ask for ``message`` (a pymavlink name, ``"GLOBAL_POSITION_INT"``) at ``rate_hz`` (vehicle time).

        ``rate_hz`` 0 restores the autopilot's default, < 0 stops the message.

        Raises
        ------
        ValueError
            If ``message`` is not a MAVLink message name or ``rate_hz`` is not finite.
        """
        msg_id = _message_id(message)
        if isinstance(rate_hz, bool) or not isinstance(rate_hz, int | float) or not math.isfinite(rate_hz):
            raise ValueError(f"rate_hz: expected a finite number of Hz, got {rate_hz!r}")
        interval_us = 0.0 if rate_hz == 0 else (-1.0 if rate_hz < 0 else 1e6 / float(rate_hz))
        return await self.send_command_long(
            mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, (float(msg_id), interval_us), timeout_s=timeout_s, retries=retries
        )

    def request_data_stream(self, stream_id: int, rate_hz: float) -> bool:
        """Send ``REQUEST_DATA_STREAM`` (deprecated but what older autopilots understand); no answer exists.

        Raises
        ------
        LinkError
            If the vehicle's system id is not known yet.
        """
        target = self._require_target()
        rate = int(min(max(round(rate_hz), 0), 65535))
        return self.send(mavlink2.MAVLink_request_data_stream_message(
            target, self.target_component, int(stream_id), rate, 1 if rate > 0 else 0))

    async def request_message_rates(
        self, rates_hz: Mapping[str, float], *, timeout_s: float = 1.0, retries: int = 2
    ) -> RateRequest:
        """Ask for every message of ``rates_hz`` (see the module docstring), one after the other.

        One at a time: a ``COMMAND_ACK`` names the command (511), not the message, so two
        requests in flight could not tell their answers apart.  Messages not accepted fall
        back to ``REQUEST_DATA_STREAM`` of their :data:`DATA_STREAM_OF` stream at the
        highest rate asked for in it.
        """
        names = list(rates_hz)
        acks = [await self.set_message_interval(n, rates_hz[n], timeout_s=timeout_s, retries=retries)
                for n in names]
        results = {n: a.result_name for n, a in zip(names, acks, strict=True)}
        streams: dict[int, float] = {}
        for n, ack in zip(names, acks, strict=True):
            stream = DATA_STREAM_OF.get(n)
            if not ack.accepted and stream is not None:
                streams[stream] = max(streams.get(stream, 0.0), float(rates_hz[n]))
        for stream, hz in streams.items():
            self.request_data_stream(stream, hz)
        return RateRequest(MappingProxyType(dict(rates_hz)), MappingProxyType(results), MappingProxyType(streams))

    async def set_mode(self, name: str, *, timeout_s: float = 1.0, retries: int = 3) -> CommandAck:
        """Switch to the ArduPlane mode ``name`` (``"AUTO"``, ``"GUIDED"``, ...) with ``MAV_CMD_DO_SET_MODE``.

        Raises
        ------
        ValueError
            If ``name`` is not an ArduPlane mode.
        """
        key = name.strip().upper() if isinstance(name, str) else ""
        if key not in ARDUPLANE_MODES:
            raise ValueError(f"mode: expected one of {', '.join(ARDUPLANE_MODES)}, got {name!r}")
        return await self.send_command_long(
            mavlink2.MAV_CMD_DO_SET_MODE,
            (mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, ARDUPLANE_MODES[key]),
            timeout_s=timeout_s,
            retries=retries,
        )

    async def arm(self, *, force: bool = False, timeout_s: float = 1.0, retries: int = 3) -> CommandAck:
        """Arm (``MAV_CMD_COMPONENT_ARM_DISARM``; ``force`` skips the pre-arm checks)."""
        return await self.send_command_long(
            mavlink2.MAV_CMD_COMPONENT_ARM_DISARM,
            (1.0, _FORCE_ARM_MAGIC if force else 0.0),
            timeout_s=timeout_s,
            retries=retries,
        )

    async def disarm(self, *, force: bool = False, timeout_s: float = 1.0, retries: int = 3) -> CommandAck:
        """Disarm (``force`` also in the air)."""
        return await self.send_command_long(
            mavlink2.MAV_CMD_COMPONENT_ARM_DISARM,
            (0.0, _FORCE_DISARM_MAGIC if force else 0.0),
            timeout_s=timeout_s,
            retries=retries,
        )


def _message_id(name: str) -> int:
    key = name.strip().upper() if isinstance(name, str) else ""
    msg_id = getattr(mavlink2, f"MAVLINK_MSG_ID_{key}", None) if key else None
    if not isinstance(msg_id, int):
        raise ValueError(f"message: expected a MAVLink message name such as GLOBAL_POSITION_INT, got {name!r}")
    return msg_id
