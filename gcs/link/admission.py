"""Which received frames count as the vehicle's: the receive filter of :class:`gcs.link.connection.MavLink`.

Apart from the link so its rules read in one place (issue 14, "accept only the vehicle"):

* ``BAD_DATA`` (bad CRC, bad framing) and ``MAVLink_unknown`` (an id pymavlink does not know:
  it returns those *before* any CRC or signature check, so a 13-byte junk frame parses as one)
  are counted as bad and never delivered: they do not stamp the link, refresh its heartbeat or
  teach it an address;
* a frame a signing parser refused is counted as ``unsigned`` or ``bad_signature``;
* a ``udpin`` datagram from an address that is not the adopted peer is heard only if it is the
  vehicle's heartbeat and the link has no live peer (then that address becomes the peer);
* once the vehicle's system id is known (given, or from its first autopilot heartbeat), frames
  from another system id are ``foreign``; before, the address alone decides.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any

from gcs.link.signing import frame_kind

__all__ = ["Admission"]


class Admission:
    """Counters and the filter itself (see the module docstring)."""

    def __init__(self) -> None:
        self.bad = 0
        self.foreign = 0
        self.unsigned = 0
        self.bad_signature = 0

    def admit(
        self,
        msgs: list[Any],
        broken: int,
        sender: Any,
        target_system: int | None,
        adopts: Callable[[Any], bool],
        adopt: Callable[[Any], None],
    ) -> Iterator[Any]:
        """Yield the messages of one chunk that are the vehicle's, counting the others.

        ``sender`` is ``None`` for a chunk from the link's peer, else the datagram's address;
        ``adopts(msg)`` says whether ``msg`` may make ``sender`` the peer, ``adopt(sender)`` does it.
        ``target_system`` is read once: a heartbeat that names the vehicle in this chunk lets the
        rest of the chunk through only after the link learnt it (the caller re-reads it).
        """
        self.bad += broken
        bad = False
        for msg in msgs:
            kind = frame_kind(msg)
            if kind != "ok":
                if kind == "unsigned":
                    self.unsigned += 1
                elif kind == "bad_signature":
                    self.bad_signature += 1
                else:
                    bad = True
                continue
            if sender is not None:
                if not adopts(msg):
                    self.foreign += 1
                    continue
                adopt(sender)
                sender = None
            elif target_system is not None and msg.get_srcSystem() != target_system:
                self.foreign += 1
                continue
            yield msg
        if bad:
            self.bad += 1
