"""``gcs.cli.argtypes``: the argparse types shared by every ``mts-gcs`` sub-command, and the exit status 2 they give."""

from __future__ import annotations

import argparse
from collections.abc import Callable

import pytest

from gcs.cli import argtypes
from gcs.cli.main import main
from gcs.geo.local_frame import GeoOrigin
from gcs.link.url import LinkUrl

_POSITIVE_1000 = argtypes.number(positive=True, maximum=1000.0)
_XY = argtypes.numbers(("X_M", "Y_M"))

#: (type, text it accepts, the value, text it refuses, the start of the message)
CASES = [
    (argtypes.positive_float, "0.5", 0.5, "0", "expected a finite number > 0, got '0'"),
    (argtypes.positive_float, "1e3", 1000.0, "inf", "expected a finite number > 0, got 'inf'"),
    (argtypes.positive_float, "3", 3.0, "fast", "expected a finite number > 0, got 'fast'"),
    (argtypes.non_negative_float, "0", 0.0, "-0.1", "expected a finite number >= 0, got '-0.1'"),
    (argtypes.probability, "1", 1.0, "nan", "expected a number in [0, 1], got 'nan'"),
    (argtypes.positive_int, "1", 1, "0", "expected an integer >= 1, got '0'"),
    (argtypes.positive_int, "7", 7, "1.5", "expected an integer >= 1, got '1.5'"),
    (argtypes.seed, "0", 0, "-1", "expected an integer >= 0, got '-1'"),
    (argtypes.port, "65535", 65535, "0", "expected a port number in [1, 65535], got '0'"),
    (argtypes.listen_port, "0", 0, "70000", "expected a port number in [0, 65535], got '70000'"),
    (argtypes.integer(0, 20), "20", 20, "21", "expected an integer in [0, 20], got '21'"),
    (_POSITIVE_1000, "1000", 1000.0, "0", "expected a number in (0, 1000], got '0'"),
    (_XY, " 1.5 , -2", (1.5, -2.0), "1", "expected X_M,Y_M (2 comma-separated numbers), got '1'"),
    (_XY, "0,0", (0.0, 0.0), "1,inf", "Y_M: expected a finite number, got 'inf'"),
    (argtypes.host_port, "10.0.0.2:14550", ("10.0.0.2", 14550), "14550", "expected HOST:PORT, got '14550'"),
    (argtypes.host_port, "h:1", ("h", 1), "h:99999", "port: expected a port number in [1, 65535], got '99999'"),
    (argtypes.origin, "0,0,0", GeoOrigin(0.0, 0.0, 0.0), "95,0,0",
     "lat_deg: expected a latitude in [-90, 90] degrees, got 95.0"),
    (argtypes.link_url, "udpin:0.0.0.0:0", LinkUrl.parse("udpin:0.0.0.0:0"), "serial:/dev/ttyUSB0",
     "url: expected udp:HOST:PORT"),
    (argtypes.link_urls, "udp:h:1", [LinkUrl.parse("udp:h:1")], "udp:h:1,,udp:h:2",
     "expected a comma-separated list of URLs"),
    (argtypes.link_urls, "udp:h:1,udp:h:2", [LinkUrl.parse("udp:h:1"), LinkUrl.parse("udp:h:2")],
     "udp:h:1,udp:h:1", "expected distinct URLs, got 'udp:h:1,udp:h:1'"),
]


@pytest.mark.parametrize(("parse", "good", "value", "bad", "message"), CASES)
def test_argument_types_accept_good_text_and_refuse_bad_text_saying_what_was_expected_and_given(
    parse: Callable[[str], object], good: str, value: object, bad: str, message: str
) -> None:
    assert parse(good) == value
    with pytest.raises(argparse.ArgumentTypeError) as info:
        parse(bad)
    assert str(info.value).startswith(message), str(info.value)


def test_origin_and_url_types_return_the_parsed_objects() -> None:
    assert argtypes.origin("47.4,8.5,500") == GeoOrigin(47.4, 8.5, 500.0)
    urls = argtypes.link_urls("udp:127.0.0.1:14550, tcp:10.0.0.5:5760")
    assert urls == [LinkUrl.parse("udp:127.0.0.1:14550"), LinkUrl.parse("tcp:10.0.0.5:5760")]
    assert [str(u) for u in urls] == ["udp:127.0.0.1:14550", "tcp:10.0.0.5:5760"]


@pytest.mark.parametrize(
    ("argv", "flag", "expected"),
    [
        (["demo", "--speedup", "0"], "--speedup", "a number in (0, 1000]"),
        (["demo", "--loss", "1.5"], "--loss", "a number in [0, 1]"),
        (["plan", "s.json", "--seed", "-3"], "--seed", "an integer >= 0"),
        (["montecarlo", "s.json", "--runs", "0"], "--runs", "an integer >= 1"),
        (["fly", "s.json", "--vehicles", "bogus", "--origin", "0,0,0"], "--vehicles", "url: expected"),
        (["fly", "s.json", "--vehicles", "udp:h:1", "--origin", "0,200,0"], "--origin", "lon_deg: expected"),
        (["upload", "p.json", "--vehicles", "udp:h:1", "--retries", "21"], "--retries", "an integer in [0, 20]"),
        (["download", "--vehicle", "udp:h:1", "--out", "x.plan", "--heartbeat-timeout-s", "-1"],
         "--heartbeat-timeout-s", "a finite number > 0"),
        (["serve", "--speedup", "5000"], "--speedup", "a number in (0, 1000]"),
        (["serve", "--port", "-1"], "--port", "a port number in [0, 65535]"),
        (["sitl", "--base-port", "0"], "--base-port", "a port number in [1, 65535]"),
        (["sitl", "--gcs-address", "localhost"], "--gcs-address", "expected HOST:PORT"),
        (["sitl", "--start", "1,2"], "--start", "expected X_M,Y_M,HEADING_DEG"),
    ],
)
def test_every_sub_command_exits_2_on_a_bad_value_naming_the_flag_and_the_expectation(
    argv: list[str], flag: str, expected: str, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as info:
        main(argv)
    assert info.value.code == 2
    last = capsys.readouterr().err.strip().splitlines()[-1]
    assert f"argument {flag}: " in last and expected in last, last


@pytest.mark.parametrize(
    "argv",
    [
        ["upload", "plan.json", "--vehicles", "udp:h:1,udp:h:2,udp:h:3", "--origin", "-35.363261,149.165230,584"],
        ["fly", "s.json", "--vehicles", "udp:h:1,udp:h:2,udp:h:3", "--origin", "-35.363261,-149.165230,584"],
        ["sitl", "--origin", "-35.363261,149.165230,584", "--target", "-500,200"],
        ["serve", "--vehicles", "udp:h:1,udp:h:2,udp:h:3", "--origin", "-0.5,-0.5,0"],
    ],
)
def test_negative_coordinates_after_a_flag_are_values_not_flags(argv: list[str]) -> None:
    from gcs.cli.main import build_parser

    args = build_parser().parse_args(argv)
    origin = args.origin
    lat = origin.lat_deg if isinstance(origin, GeoOrigin) else float(str(origin).split(",")[0])
    assert lat < 0.0


def test_a_real_unknown_flag_is_still_refused(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as info:
        main(["fly", "s.json", "--vehicles", "udp:h:1,udp:h:2,udp:h:3", "--origin", "-x"])
    assert info.value.code == 2
    assert "--origin" in capsys.readouterr().err
