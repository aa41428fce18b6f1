"""Round-trip estimate (Jacobson/Karels) and the machines' use of it, on a fake clock."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from test_protocol_link import GCS, VEHICLE, make_items, types, wire

from gcs.protocol import MissionDownload, MissionUpload, Result, TransferConfig
from gcs.protocol.messages import item_to_message
from gcs.protocol.rtt import RttEstimator


def test_first_sample_sets_srtt_and_half_of_it_as_variance() -> None:
    rtt = RttEstimator()
    assert rtt.rto_s(0.25) == 0.25  # no sample: the spec's timer
    rtt.sample(0.04)
    assert rtt.srtt_s == pytest.approx(0.04) and rtt.rttvar_s == pytest.approx(0.02)
    assert rtt.rto_s(1.5) == pytest.approx(0.04 + 4 * 0.02)


def test_steady_samples_shrink_the_variance_and_the_rto_towards_srtt() -> None:
    rtt = RttEstimator(min_rto_s=0.001)
    for _ in range(60):
        rtt.sample(0.010)
    assert rtt.srtt_s == pytest.approx(0.010)
    assert rtt.rttvar_s < 1e-6
    assert rtt.rto_s(0.25) == pytest.approx(0.010, rel=1e-3)


def test_rto_grows_with_jitter_and_follows_a_slower_link() -> None:
    rtt = RttEstimator()
    for _ in range(20):
        rtt.sample(0.010)
    steady = rtt.rto_s(10.0)
    for k in range(20):
        rtt.sample(0.010 if k % 2 else 0.090)
    assert rtt.rto_s(10.0) > 2 * steady
    for _ in range(80):
        rtt.sample(0.400)
    assert rtt.srtt_s == pytest.approx(0.400, rel=1e-3)
    assert rtt.rto_s(1.5) == pytest.approx(0.400, rel=0.01)


def test_timeouts_double_the_rto_and_successes_halve_the_backoff_again() -> None:
    rtt = RttEstimator(min_rto_s=0.001)
    for _ in range(60):
        rtt.sample(0.010)
    base = rtt.rto_s(math.inf)
    rtt.on_timeout()
    rtt.on_timeout()
    rtt.on_timeout()
    assert rtt.backoff == 8 and rtt.rto_s(math.inf) == pytest.approx(8 * base, rel=1e-3)
    rtt.sample(0.010)
    assert rtt.backoff == 4
    rtt.sample(0.010)
    rtt.sample(0.010)
    rtt.sample(0.010)
    assert rtt.backoff == 1 and rtt.rto_s(math.inf) == pytest.approx(base, rel=1e-2)


def test_rto_is_clamped_between_the_minimum_and_the_spec_ceiling() -> None:
    rtt = RttEstimator(min_rto_s=0.02, max_backoff=8)
    for _ in range(60):
        rtt.sample(0.001)
    assert rtt.rto_s(0.25) == 0.02  # floor
    for _ in range(10):
        rtt.on_timeout()
    assert rtt.backoff == 8  # max_backoff
    rtt.sample(0.2)
    for _ in range(5):
        rtt.on_timeout()
    assert rtt.rto_s(0.25) == 0.25 and rtt.rto_s(1.5) <= 1.5  # the ceiling is the spec's timer


def test_bad_samples_are_ignored_and_bad_parameters_are_refused() -> None:
    rtt = RttEstimator()
    rtt.sample(-1.0)
    rtt.sample(math.nan)
    assert rtt.samples == 0 and rtt.srtt_s is None
    with pytest.raises(ValueError, match="min_rto_s"):
        RttEstimator(min_rto_s=0.0)
    with pytest.raises(ValueError, match="alpha"):
        RttEstimator(alpha=1.5)
    with pytest.raises(ValueError, match="rtt must be an RttEstimator"):
        TransferConfig(rtt=0.1)  # type: ignore[arg-type]


# ---------------------------------------------------------------- in the machines


def count(n: int) -> object:
    return wire(mavlink2.MAVLink_mission_count_message(GCS[0], GCS[1], n, 0))


def request(seq: int) -> object:
    return wire(mavlink2.MAVLink_mission_request_int_message(GCS[0], GCS[1], seq, 0))


def test_download_samples_only_requests_sent_once_karns_rule() -> None:
    rtt = RttEstimator()
    cfg = TransferConfig(rtt=rtt, download_window=1)
    items = make_items(3)
    down = MissionDownload(target_system=VEHICLE[0], target_component=VEHICLE[1], config=cfg)
    down.start(0.0)
    down.on_message(count(3), 0.030)  # REQUEST_LIST sent once -> 30 ms
    assert rtt.samples == 1 and rtt.srtt_s == pytest.approx(0.030)
    # The request for item 0 times out (timer = RTO) and is sent again: its answer is no sample.
    deadline = down.next_deadline()
    assert deadline is not None and deadline == pytest.approx(0.030 + rtt.rto_s(0.25))
    assert types(down.on_timer(deadline)) == ["MISSION_REQUEST_INT"]
    assert rtt.timeouts == 1 and rtt.backoff == 2
    down.on_message(wire(item_to_message(items[0], *GCS)), deadline + 0.030)
    assert rtt.samples == 1  # ambiguous: not sampled
    down.on_message(wire(item_to_message(items[1], *GCS)), deadline + 0.050)  # sent once: 20 ms
    assert rtt.samples == 2 and rtt.backoff == 1


def test_upload_samples_count_item_and_final_ack_round_trips() -> None:
    rtt = RttEstimator()
    up = MissionUpload(make_items(2), target_system=VEHICLE[0], target_component=VEHICLE[1],
                       config=TransferConfig(rtt=rtt))  # fmt: skip
    up.start(0.0)
    up.on_message(request(0), 0.010)  # COUNT -> request 0
    up.on_message(request(1), 0.030)  # item 0 -> request 1
    assert rtt.samples == 2
    # While the final ACK is awaited the timer is the RTO, not the 1.5 s spec timer.
    deadline = up.next_deadline()
    assert deadline is not None and deadline - 0.030 == pytest.approx(rtt.rto_s(1.5)) and deadline - 0.030 < 0.2
    up.on_message(wire(mavlink2.MAVLink_mission_ack_message(GCS[0], GCS[1], 0, 0)), 0.045)
    assert up.result is Result.SUCCESS and rtt.samples == 3


def test_adaptive_timers_resend_sooner_but_never_give_up_sooner_than_the_spec() -> None:
    rtt = RttEstimator()
    for _ in range(30):
        rtt.sample(0.005)
    cfg = TransferConfig(rtt=rtt)
    up = MissionUpload(make_items(2), target_system=VEHICLE[0], target_component=VEHICLE[1], config=cfg)
    sends = types(up.start(0.0))
    deadline = up.next_deadline()
    assert deadline is not None and deadline < 0.1  # first re-send after an RTO, not 1.5 s
    while not up.done:
        deadline = up.next_deadline()
        assert deadline is not None
        sends += types(up.on_timer(deadline))
    assert up.result is Result.TIMEOUT
    assert deadline >= (cfg.retries + 1) * cfg.timeout_s - 1e-9  # gave up no sooner than fixed timers
    assert len(sends) > cfg.retries + 1 and rtt.backoff > 1  # more, backed-off re-sends
    assert len(sends) < cfg.retries + 1 + 20  # but bounded: backoff reaches the ceiling
