"""What a simulated vehicle accepts from the network: its known GCS, signed frames, SETUP_SIGNING.

Apart from :mod:`sitl_stub.server` so the rules read in one place (issue 14):

* only a frame that passed every check below teaches the vehicle where its GCS is (its telemetry
  target), and while signing never one accepted unsigned;
* a frame pymavlink could not check (``MAVLink_unknown``: an id it does not know, returned before
  any CRC or signature check) or a bad-CRC frame is never traffic: it does not teach the vehicle
  an address to stream telemetry to and is never handled;
* with a known GCS (``SitlOptions.gcs_address``) datagrams from any other address are dropped;
* with a signing key (``SitlOptions.signing``, or after a ``SETUP_SIGNING``) every frame out is
  signed and a frame in must be signed with the key (:class:`gcs.link.signing.SigningParser`:
  replays and stale streams refused), except ``RADIO_STATUS``/``RADIO`` as on ArduPilot;
* ``SETUP_SIGNING`` addressed to the vehicle installs its key and initial timestamp (all-zero
  key and timestamp: signing off), like ArduPilot's ``handle_setup_signing``.  Without signing
  it is obeyed from whoever the vehicle accepts at all: provisioning is only as safe as the link
  it runs over ("an already trusted link"); once signing is on only a signed one is obeyed.
"""

from __future__ import annotations

from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs.link.signing import RADIO_IDS, SigningConfig, SigningParser, SigningState, frame_kind

__all__ = ["LinkGuard"]


class LinkGuard:
    """Parser, signing state and drop counters of one simulated vehicle's link.

    Parameters
    ----------
    sender : pymavlink MAVLink
        The vehicle's packing object; gets the signing state so frames out are signed.
    signing : SigningConfig or None
        The key the vehicle starts with (``None``: unsigned until a ``SETUP_SIGNING``).
    link_id : int
        Signing link id of this vehicle's link.
    """

    def __init__(self, sender: Any, signing: SigningConfig | None, link_id: int) -> None:
        self._sender = sender
        self._config = signing
        self._link_id = link_id
        self._state: SigningState | None = None
        self.bad_datagrams = 0
        self.unknown_frames = 0
        self.unsigned = 0
        self.bad_signature = 0
        self.foreign_datagrams = 0
        if signing is not None:
            self._install(signing.new_state(link_id))
        self.parser = self.new_parser()

    @property
    def signing(self) -> bool:
        """``True`` while frames in must be signed."""
        return self._state is not None

    def new_parser(self) -> Any:
        """A robust parser sharing this link's signing state (fresh after a broken datagram)."""
        return SigningParser(self._state)

    def _install(self, state: SigningState | None) -> None:
        self._state = state
        self._sender.signing = state if state is not None else mavlink2.MAVLinkSigning()
        self.parser = self.new_parser()

    def sort(self, msgs: list[Any]) -> tuple[list[Any], bool]:
        """The messages worth handling, and whether the datagram held anything broken."""
        good: list[Any] = []
        broken = False
        for msg in msgs:
            kind = frame_kind(msg)
            if kind == "ok":
                good.append(msg)
            elif kind == "unsigned":
                self.unsigned += 1
            elif kind == "bad_signature":
                self.bad_signature += 1
            else:
                self.unknown_frames += msg.get_type() != "BAD_DATA"  # an unknown id, not a bad CRC
                broken = True
        return good, broken

    def teaches_address(self, msg: Any) -> bool:
        """Whether ``msg`` may make its sender the vehicle's telemetry target.

        While signing, the frames accepted unsigned (``RADIO_STATUS``/``RADIO``) do not: anyone can
        send those, and the telemetry would follow them.
        """
        return self._state is None or msg.get_msgId() not in RADIO_IDS

    def setup_signing(self, msg: Any) -> None:
        """Obey a ``SETUP_SIGNING`` addressed to this vehicle (all zero: signing off)."""
        key = bytes(bytearray(msg.secret_key))
        timestamp = int(msg.initial_timestamp)
        if timestamp == 0 and not any(key):
            self._install(None)
            return
        config = SigningConfig(key, None, RADIO_IDS)
        state = config.new_state(self._link_id)
        state.timestamp = max(state.timestamp, timestamp)
        self._install(state)

    def note(self) -> None:
        """Persist the timestamp when a key file's store is behind it (throttled by the store)."""
        if self._config is not None and self._state is not None and self._state.secret_key == self._config.key:
            self._config.note(self._state)
