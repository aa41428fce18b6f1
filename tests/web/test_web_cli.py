"""``mts-gcs serve`` flags and settings: bad input exits 2 naming the flag; a public host needs a token."""

from __future__ import annotations

import pytest
from pydantic import ValidationError

from gcs.cli.main import main
from web.fleet import UrlFleet
from web.settings import Settings


@pytest.mark.parametrize(("argv", "flag"), [
    (["--host", "0.0.0.0"], "--host"),
    (["--host", "192.0.2.7", "--sitl", "3"], "--host"),
    (["--sitl", "2"], "--sitl"),
    (["--vehicles", "udp:127.0.0.1:14550,udp:127.0.0.1:14551"], "--vehicles"),
    (["--vehicles", "udp:127.0.0.1:1,serial:/dev/x,udp:127.0.0.1:3"], "--vehicles"),
    (["--vehicles", "udp:127.0.0.1:1,udp:127.0.0.1:2,udp:127.0.0.1:3", "--origin", "95,0,0"], "--origin"),
    (["--allowed-origin", "example.com"], "--allowed-origin"),
    (["--allowed-origin", "https://ops.example.com", "--allowed-origin", "ftp://x"], "--allowed-origin"),
    (["--allowed-host", "gcs.lan", "--allowed-host", "http://evil.example/"], "--allowed-host"),
    (["--allowed-host", "a b"], "--allowed-host"),
])
def test_serve_refuses_bad_flags_with_exit_2_naming_the_flag(argv: list[str], flag: str,
                                                             capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["serve", *argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith("mts-gcs: error: " + flag), err
    assert len(err.strip().splitlines()) == 1


@pytest.mark.parametrize("argv", [["--port", "70000"], ["--speedup", "0"], ["--sitl", "3", "--vehicles", "a,b,c"],
                                  ["--plan-cpu-s", "0"], ["--plan-cpu-s", "1e9"]])
def test_serve_argument_errors_exit_2(argv: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["serve", *argv])
    assert exc.value.code == 2
    assert "serve" in capsys.readouterr().err


def test_settings_refuse_a_non_loopback_host_without_token_and_short_tokens() -> None:
    with pytest.raises(ValidationError, match="host: '10.1.2.3' is not a loopback address"):
        Settings(host="10.1.2.3")
    assert Settings(host="10.1.2.3", token="long-enough").token == "long-enough"
    assert Settings(host="::1").host == "::1"
    with pytest.raises(ValidationError, match="token: expected at least 4"):
        Settings(token="  ")
    with pytest.raises(ValidationError, match="live_hz"):
        Settings(live_hz=1.0)


def test_url_fleet_needs_three_valid_urls() -> None:
    f = UrlFleet(["udp:127.0.0.1:14550", " udp:127.0.0.1:14551", "tcp:127.0.0.1:5760"])
    assert f.describe()["urls"][1] == "udp:127.0.0.1:14551"
    with pytest.raises(ValueError, match="vehicles: url: expected"):
        UrlFleet(["udp:127.0.0.1:1", "udp:127.0.0.1:2", "bogus"])


def test_demo_without_headless_serves_the_panel_prints_its_url_and_exits_0_when_found(
        tmp_path, capsys: pytest.CaptureFixture[str]) -> None:
    run_dir = tmp_path / "run"
    rc = main(["demo", "--speedup", "50", "--seed", "3", "--run-dir", str(run_dir)])
    out = capsys.readouterr()
    assert "mts-gcs demo: panel at http://127.0.0.1:" in out.err
    assert "FOUND by" in out.out, out.out + out.err
    assert rc == 0
    assert (run_dir / "summary.json").is_file() and (run_dir / "tlogs" / "leader.tlog").is_file()


def test_demo_with_the_panel_cuts_the_link_given_by_cut_vehicle(tmp_path, capsys: pytest.CaptureFixture[str]) -> None:
    import json

    run_dir = tmp_path / "run"
    rc = main(["demo", "--speedup", "20", "--seed", "3", "--run-dir", str(run_dir), "--cut-vehicle", "2",
               "--cut-at-s", "0.5", "--cut-duration-s", "4"])
    out = capsys.readouterr()
    assert "mts-gcs demo: panel at http://127.0.0.1:" in out.err
    summary = json.loads((run_dir / "summary.json").read_text())
    kinds = [(e["kind"], e["vehicle"]) for e in summary["link_events"]]
    assert ("link_lost", "follower_2") in kinds, (rc, out.out, kinds)
    assert not any(v in ("leader", "follower_1") for _, v in kinds)
