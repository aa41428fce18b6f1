"""MAVLink 2 signing against real ArduPlane SITL (issue 14, "What must be shown").

One ArduPlane instance.  ``mts-gcs sign-vehicle``'s provisioning (``SETUP_SIGNING``) runs over
SERIAL0 (``tcp:BASE``), the channel ArduPilot trusts: its ``accept_unsigned_callback``
(``libraries/GCS_MAVLink/GCS_Signing.cpp``) accepts *every* unsigned frame on channel 0
("assumed to be secure channel ... USB") and, on the other channels, only ``RADIO_STATUS`` and
``RADIO`` unsigned.  So the signed upload runs on SERIAL1 and the stranger, another TCP client,
on SERIAL2: there an unsigned ``COMMAND_LONG`` (a mode change, a ``REQUEST_MESSAGE``) and an
unsigned ``MISSION_CLEAR_ALL`` get no answer and change nothing, where before the key was set
the same ``REQUEST_MESSAGE`` on SERIAL2 was answered.  The same unsigned
``REQUEST_MESSAGE`` on SERIAL0 is answered: the control, and what the README's threat model
says about SERIAL0.

Skipped with one line naming ``MTS_ARDUPLANE`` when no binary is found (a failure under
``MTS_REQUIRE_ARDUPLANE=1``).  Timeouts are hang guards only.
"""

from __future__ import annotations

import asyncio
import os
from pathlib import Path
from typing import Any

import pytest

os.environ.setdefault("MAVLINK20", "1")
from arduplane_sitl import CMAC, arduplane_fleet, require_binary  # noqa: E402
from pymavlink.dialects.v20 import ardupilotmega as mavlink2  # noqa: E402
from test_upload_e2e import mission  # noqa: E402

from gcs.cli.signing import _sign_vehicle  # noqa: E402
from gcs.link.connection import MavLink  # noqa: E402
from gcs.link.signing import SigningConfig, keygen  # noqa: E402
from gcs.mission.fleet_upload import upload_and_verify  # noqa: E402
from gcs.mission.transfer import download  # noqa: E402
from gcs.mission.upload_report import RetryPolicy  # noqa: E402

pytestmark = pytest.mark.timeout(600)

CIRCLE = 1  # ArduPlane custom mode


class TcpStranger:
    """Another process: a plain TCP client with its own unsigned pymavlink packer (sysid 66)."""

    def __init__(self, port: int) -> None:
        self.port = port
        self.mav = mavlink2.MAVLink(None, srcSystem=66, srcComponent=190)
        self.parser = mavlink2.MAVLink(None)
        self.parser.robust_parsing = True
        self.reader: asyncio.StreamReader | None = None
        self.writer: asyncio.StreamWriter | None = None

    async def open(self) -> None:
        self.reader, self.writer = await asyncio.open_connection("127.0.0.1", self.port)

    def send(self, msg: Any) -> None:
        assert self.writer is not None
        self.writer.write(msg.pack(self.mav))

    async def acks(self, command: int, wait_s: float) -> list[Any]:
        """``COMMAND_ACK``s for ``command`` addressed to sysid 66 within ``wait_s`` (wall)."""
        assert self.reader is not None
        got: list[Any] = []
        loop = asyncio.get_running_loop()
        end = loop.time() + wait_s
        while (left := end - loop.time()) > 0:
            try:
                data = await asyncio.wait_for(self.reader.read(4096), left)
            except TimeoutError:
                break
            for m in self.parser.parse_buffer(data) or []:
                if m.get_type() == "COMMAND_ACK" and m.command == command and m.target_system == 66:
                    got.append(m)
        return got

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()


def _request_version() -> Any:
    return mavlink2.MAVLink_command_long_message(1, 1, mavlink2.MAV_CMD_REQUEST_MESSAGE, 0,
                                                 float(mavlink2.MAVLINK_MSG_ID_AUTOPILOT_VERSION), 0, 0, 0, 0, 0, 0)


def test_arduplane_with_signing_set_up_takes_a_signed_upload_and_refuses_an_unsigned_stranger(
        tmp_path: Path) -> None:  # fmt: skip
    binary = require_binary()
    key = keygen(tmp_path / "plane.key")

    async def answered_on(port: int) -> list[Any]:
        client = TcpStranger(port)
        await client.open()
        try:
            got: list[Any] = []
            for _ in range(10):
                client.send(_request_version())
                got += await client.acks(mavlink2.MAV_CMD_REQUEST_MESSAGE, 1.0)
                if got:
                    break
            return got
        finally:
            client.close()

    async def scenario(fleet: Any) -> None:
        serial0 = f"tcp:127.0.0.1:{fleet.port(0, 0)}"
        before = await answered_on(fleet.port(0, 2))  # SERIAL2 speaks MAVLink: unsigned is obeyed before signing
        assert before and before[0].result == mavlink2.MAV_RESULT_ACCEPTED
        assert await _sign_vehicle(serial0, SigningConfig.from_file(key), 60.0) is None
        async with MavLink(f"tcp:127.0.0.1:{fleet.port(0, 1)}", name="leader",
                           signing=SigningConfig.from_file(key)) as link:  # fmt: skip
            hb = await link.wait_heartbeat(30.0)
            result = await upload_and_verify([link], [mission(40)], names=["leader"],
                                             retry=RetryPolicy(max_attempts=20), heartbeat_timeout_s=30.0)
            assert result.ok, [v.summary() for v in result.vehicles]
            mode_before = hb.custom_mode
            assert mode_before != CIRCLE
            stranger = TcpStranger(fleet.port(0, 2))
            await stranger.open()
            try:
                stranger.send(_request_version())
                stranger.send(mavlink2.MAVLink_command_long_message(1, 1, mavlink2.MAV_CMD_DO_SET_MODE, 0, 1.0,
                                                                    float(CIRCLE), 0, 0, 0, 0, 0))  # fmt: skip
                stranger.send(mavlink2.MAVLink_mission_clear_all_message(1, 1, 0))
                refused = await stranger.acks(mavlink2.MAV_CMD_REQUEST_MESSAGE, 3.0)
            finally:
                stranger.close()
            assert refused == []  # dropped before any handler: no COMMAND_ACK at all
            await asyncio.sleep(1.5)
            assert link.heartbeat is not None and link.heartbeat.custom_mode == mode_before
            held = await download(link, mission_type=0)
            assert held.ok and len(held.items) == 40  # MISSION_CLEAR_ALL refused too
        # the control: channel 0 accepts the same unsigned request (ArduPilot's trusted channel)
        answered = await answered_on(fleet.port(0, 0))
        assert answered and answered[0].result == mavlink2.MAV_RESULT_ACCEPTED

    with arduplane_fleet([CMAC], speedup=4.0, binary=binary, ready=False) as fleet:
        asyncio.run(scenario(fleet))
