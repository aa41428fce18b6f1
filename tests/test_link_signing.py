"""MAVLink 2 signing end to end (issue 14): key files, signed links, the stub enforcing it, replays.

Real MAVLink 2 over real UDP on 127.0.0.1 (stub fleet, GCS links, a stranger's socket), except
where a test must forge what an attacker off this machine could (a frame *from the vehicle's
address*): those feed the link's transport directly and say so.
"""

from __future__ import annotations

import asyncio
import os
import stat
from pathlib import Path
from typing import Any

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as mavlink2  # noqa: E402
from test_link import run, stop_fleet  # noqa: E402
from test_link_strangers import Stranger, attacks, flooding  # noqa: E402
from test_upload_e2e import mission  # noqa: E402

from gcs.cli.main import main  # noqa: E402
from gcs.cli.signing import _sign_vehicle  # noqa: E402
from gcs.link.connection import MavLink  # noqa: E402
from gcs.link.signing import (  # noqa: E402
    RADIO_IDS,
    SigningConfig,
    SigningParser,
    TimestampStore,
    keygen,
    load_key,
)
from gcs.mission.fleet_upload import upload_and_verify  # noqa: E402
from sitl_stub.server import SitlFleet, SitlOptions  # noqa: E402
from sitl_stub.vehicle import FlightMode, StartState  # noqa: E402

pytestmark = pytest.mark.timeout(180)


def key_file(tmp_path: Path, name: str = "fleet.key") -> Path:
    return keygen(tmp_path / name)


def signed_packer(config: SigningConfig, system_id: int = 255, component_id: int = 190,
                  link_id: int = 9) -> Any:  # fmt: skip
    mav = mavlink2.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
    mav.signing = config.new_state(link_id)
    return mav


# --------------------------------------------------------------------------- key files


def test_keygen_writes_32_random_bytes_mode_0600_and_refuses_to_overwrite(tmp_path: Path, capsys: Any) -> None:
    path = tmp_path / "k"
    assert main(["keygen", str(path)]) == 0
    assert stat.S_IMODE(path.stat().st_mode) == 0o600 and len(path.read_bytes()) == 32
    first = path.read_bytes()
    assert main(["keygen", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "refusing to overwrite" in err[0]
    assert path.read_bytes() == first
    assert keygen(tmp_path / "k2").read_bytes() != first


@pytest.mark.parametrize("command", [
    ["download", "--vehicle", "udp:127.0.0.1:9", "--out", "x.plan"],
    ["upload", "plan.json", "--vehicles", "udp:127.0.0.1:9"],
    ["sitl", "--duration-s", "1"],
    ["sign-vehicle", "--vehicle", "udp:127.0.0.1:9"],
    ["fly", "scenario.json", "--vehicles", "udp:127.0.0.1:9"],
    ["demo", "--headless"],
    ["serve"],
])
def test_a_key_group_or_others_can_read_is_refused_in_one_line_with_exit_2(
        tmp_path: Path, capsys: Any, command: list[str]) -> None:  # fmt: skip
    path = key_file(tmp_path)
    path.chmod(0o640)
    with pytest.raises(SystemExit) as exc:
        main([*command, "--signing-key", str(path)])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert "--signing-key" in err[-1] and "0640" in err[-1] and "chmod 600" in err[-1]
    assert "Traceback" not in "\n".join(err)


def test_a_key_of_the_wrong_size_or_a_missing_one_is_refused_naming_the_file(tmp_path: Path) -> None:
    short = tmp_path / "short"
    short.write_bytes(b"x" * 31)
    short.chmod(0o600)
    with pytest.raises(ValueError, match="expected a 32-byte key, got 31 bytes"):
        load_key(short)
    with pytest.raises(ValueError, match="no such key file"):
        load_key(tmp_path / "missing")


# --------------------------------------------------------------------------- the parser itself


def test_a_replayed_frame_is_dropped_and_a_restart_does_not_accept_frames_recorded_before_it(tmp_path: Path) -> None:
    path = key_file(tmp_path)
    sender = signed_packer(SigningConfig.from_file(path))
    frame = mavlink2.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(sender)
    receiver_config = SigningConfig.from_file(path, RADIO_IDS)
    receiver_state = receiver_config.new_state()
    receiver = SigningParser(receiver_state)
    assert receiver.parse_buffer(frame)[0].get_type() == "HEARTBEAT"
    assert receiver.parse_buffer(frame)[0].get_type() == "BAD_DATA"  # the same frame again: a replay
    receiver_config.note(receiver_state, force=True)  # what a receiver persists (at close, every few s)
    assert TimestampStore.next_to(path).value >= receiver_state.timestamp
    # the receiver restarts: stream memory gone, the persisted floor is not
    restarted = SigningParser(SigningConfig.from_file(path, RADIO_IDS).new_state())
    assert restarted.parse_buffer(frame)[0].get_type() == "BAD_DATA"
    fresh_sender = signed_packer(SigningConfig.from_file(path))  # starts past the floor
    fresh = mavlink2.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(fresh_sender)
    assert restarted.parse_buffer(fresh)[0].get_type() == "HEARTBEAT"


def test_a_forged_frame_with_a_huge_timestamp_cannot_lock_the_genuine_sender_out(tmp_path: Path) -> None:
    """pymavlink stores a stream's timestamp before it checks the signature; ours checks first."""
    config = SigningConfig.from_file(key_file(tmp_path))
    sender = signed_packer(config)
    forger = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
    forger.signing = SigningConfig(b"\x01" * 32).new_state(9)  # same stream id, wrong key
    forger.signing.timestamp = (1 << 48) - 10
    forged = mavlink2.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(forger)
    for parser, genuine_heard in ((SigningParser(config.new_state()), True), (_stock_parser(config), False)):
        assert parser.parse_buffer(forged)[0].get_type() == "BAD_DATA"
        genuine = mavlink2.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(sender)
        assert (parser.parse_buffer(genuine)[0].get_type() == "HEARTBEAT") is genuine_heard


def _stock_parser(config: SigningConfig) -> Any:
    parser = mavlink2.MAVLink(None)
    parser.robust_parsing = True
    parser.signing = config.new_state()
    return parser


# --------------------------------------------------------------------------- stub + GCS, both signing


async def _signed_fleet(path: Path, **options: Any) -> SitlFleet:
    opts = SitlOptions(signing=SigningConfig.from_file(path, RADIO_IDS), **options)
    fleet = SitlFleet(n=1, base_port=0, options=opts)
    await fleet.start()
    return fleet


def test_with_a_key_on_both_sides_an_upload_works_and_forged_unsigned_or_wrong_key_acks_are_dropped(
        tmp_path: Path) -> None:  # fmt: skip
    path = key_file(tmp_path)

    async def scenario() -> None:
        fleet = await _signed_fleet(path)
        link = MavLink(f"udp:127.0.0.1:{fleet.ports[0]}", signing=SigningConfig.from_file(path))
        await link.open()
        try:
            await link.wait_heartbeat(5.0)
            peer = link._transport.peer
            unsigned = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
            wrong = signed_packer(SigningConfig(bytes(range(32))), system_id=1, component_id=1)

            def forge() -> None:  # what a radio attacker could do: frames *from the vehicle's address*
                for packer in (unsigned, wrong):
                    msg = mavlink2.MAVLink_mission_ack_message(255, 190, mavlink2.MAV_MISSION_DENIED, 0)
                    link._transport._on_datagram(msg.pack(packer), peer)

            async with flooding(0.005, forge):
                result = await upload_and_verify([link], [mission(60)], names=["leader"])
            assert result.ok, [v.summary() for v in result.vehicles]
            assert link.signed and link.stats.unsigned >= 1 and link.stats.bad_signature >= 1
            assert fleet.endpoints[0].guard.unsigned == 0  # every GCS frame arrived signed
        finally:
            await link.close()
            await stop_fleet(fleet)
        assert TimestampStore.next_to(path).value > 0  # persisted at close

    run(scenario)


def test_unsigned_wrong_key_and_replayed_commands_change_nothing_on_a_signing_stub(tmp_path: Path) -> None:
    path = key_file(tmp_path)

    async def scenario() -> None:
        fleet = await _signed_fleet(path, start=StartState(airborne=True, altitude_m=120.0))
        ep = fleet.endpoints[0]
        link = MavLink(f"udp:127.0.0.1:{fleet.ports[0]}", signing=SigningConfig.from_file(path))
        await link.open()
        stranger = Stranger()
        try:
            await link.wait_heartbeat(5.0)
            assert (await upload_and_verify([link], [mission(30)], names=["leader"])).ok
            assert (await link.set_mode("AUTO")).accepted and ep.sim.mode == FlightMode.AUTO
            # 1. unsigned, from another process with sysid 66
            for _ in range(10):
                attacks(stranger, fleet.ports[0])
            # 2. signed with another key
            stranger.mav.signing = SigningConfig(b"\x07" * 32).new_state(3)
            for _ in range(10):
                attacks(stranger, fleet.ports[0])
            stranger.mav.signing = mavlink2.MAVLinkSigning()  # unsigned again: RADIO_STATUS passes unsigned
            stranger.send(mavlink2.MAVLink_radio_status_message(200, 180, 100, 50, 40, 0, 0), fleet.ports[0])
            await asyncio.sleep(0.3)
            assert ep.sim.armed and ep.sim.mode == FlightMode.AUTO and len(ep.mission_server.mission()) == 30
            assert ep.guard.unsigned >= 40 and ep.guard.bad_signature >= 40
            assert ep.last_address == link.local_address[:2]  # the radio frame did not steal the telemetry
            # 3. a replay: a correctly signed RTL the vehicle obeyed once, sent again by the stranger
            insider = signed_packer(SigningConfig.from_file(path), system_id=255, link_id=42)
            rtl = mavlink2.MAVLink_set_mode_message(1, 1, int(FlightMode.RTL)).pack(insider)
            stranger.raw(rtl, fleet.ports[0])
            await asyncio.sleep(0.3)
            assert ep.sim.mode == FlightMode.RTL  # signed with the key: obeyed
            assert (await link.set_mode("AUTO")).accepted and ep.sim.mode == FlightMode.AUTO
            before = ep.guard.bad_signature
            for _ in range(5):
                stranger.raw(rtl, fleet.ports[0])
            await asyncio.sleep(0.3)
            assert ep.sim.mode == FlightMode.AUTO and ep.guard.bad_signature == before + 5
        finally:
            stranger.close()
            await link.close()
            await stop_fleet(fleet)

    run(scenario)


def test_sign_vehicle_provisions_an_unsigned_stub_which_then_obeys_only_signed_frames(tmp_path: Path) -> None:
    path = key_file(tmp_path)

    async def scenario() -> None:
        fleet = SitlFleet(n=1, base_port=0, options=SitlOptions(start=StartState(airborne=True, altitude_m=120.0)))
        await fleet.start()
        ep = fleet.endpoints[0]
        stranger = Stranger()
        try:
            url = f"udp:127.0.0.1:{fleet.ports[0]}"
            assert not ep.guard.signing
            assert await _sign_vehicle(url, SigningConfig.from_file(path), 5.0) is None
            assert ep.guard.signing
            for _ in range(10):
                attacks(stranger, fleet.ports[0])
            await asyncio.sleep(0.3)
            assert ep.sim.armed and ep.sim.mode != FlightMode.RTL and ep.guard.unsigned >= 40
        finally:
            stranger.close()
            await stop_fleet(fleet)

    run(scenario)


# --------------------------------------------------------------------------- the command line, processes apart


def test_the_cli_signs_a_stub_fleet_process_after_which_only_a_signed_download_succeeds(
        tmp_path: Path, capsys: Any) -> None:  # fmt: skip
    """``mts-gcs sitl`` in its own process; ``sign-vehicle`` and ``download`` from this one."""
    import subprocess
    import sys

    from test_link import free_udp_port

    path = key_file(tmp_path)
    port = free_udp_port()
    repo = Path(__file__).resolve().parents[1]
    env = dict(os.environ, MAVLINK20="1", PYTHONPATH=str(repo))
    stub = subprocess.Popen([sys.executable, "-m", "sitl_stub.cli", "sitl", "--vehicles", "1", "--base-port",
                             str(port), "--duration-s", "60"], cwd=repo, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT)  # fmt: skip
    try:
        assert stub.stdout is not None and b"sysid 1" in stub.stdout.readline()
        url = f"udp:127.0.0.1:{port}"
        assert main(["sign-vehicle", "--vehicle", url, "--signing-key", str(path)]) == 0
        assert "signing set up; signed frames answered" in capsys.readouterr().out
        out = tmp_path / "held.waypoints"
        # without the key the stub drops every request: no download
        assert main(["download", "--vehicle", url, "--out", str(out), "--retries", "0"]) == 1
        capsys.readouterr()
        assert main(["download", "--vehicle", url, "--out", str(out), "--signing-key", str(path)]) == 0
        lines = capsys.readouterr().out.splitlines()
        assert "unsigned link" not in lines[-1] and "signed; dropped 0 unsigned, 0 badly signed" in lines[-1]
    finally:
        stub.terminate()
        stub.wait(10)
