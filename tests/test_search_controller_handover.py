"""The sweep hand-over in SearchController: a fake clock and synthetic segments (no links, no worker).

The worker's answer for a run with the hand-over is a :class:`planner.handover_rule.Planned`; here
it is played by hand: an MTS segment, or a "sweep" of several segments, each with its memory.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

from test_search_controller import FRAME, SEG_S, Harness, _kinds, _scenario, _step

from gcs.protocol.detection import DetectionReport
from gcs.search import commands as c
from planner.handover_rule import HandoverMemory, Planned
from planner.search import SegmentStep

SWEPT = HandoverMemory(((900.0, 0.4),))  # what the worker's sweep leaves (its end)


def _sweep_step(h: Harness, k: int) -> SegmentStep:
    st = _step(h.sc, k)
    return replace(st, segment=replace(st.segment, origin="sweep"))


class SweepWorker:
    """Answers Plan commands as the worker would: MTS segments, then a sweep of ``n`` segments at ``at``."""

    def __init__(self, h: Harness, at: int, n: int) -> None:
        self.h, self.at, self.n = h, at, n
        self.requests: list[c.Plan] = []

    def answer(self, cmds: list[c.Command]) -> list[c.Command]:
        out: list[c.Command] = []
        for cmd in cmds:
            if not isinstance(cmd, c.Plan):
                out.append(cmd)
                continue
            self.requests.append(cmd)
            k = cmd.index
            assert cmd.handover is not None
            if k == self.at:
                planned = Planned(tuple(_sweep_step(self.h, k + j) for j in range(self.n)), SWEPT)
            else:
                mem = HandoverMemory((*cmd.handover.history, (float((k + 1) * SEG_S), 0.5)))
                planned = Planned((_step(self.h.sc, k),), mem)
            out += self.answer(self.h.ctl.on_plan_ready(k, planned, 0.1, self.h.now))
        return out


def _flying(at: int, n: int, **stop: Any) -> tuple[Harness, SweepWorker]:
    h = Harness(_scenario(**stop))
    w = SweepWorker(h, at, n)
    h.answer_plans = w.answer  # type: ignore[method-assign]
    h.start_flying()
    return h, w


def test_every_plan_request_carries_the_handover_memory_the_previous_answer_left() -> None:
    h, w = _flying(at=99, n=1)
    assert w.requests[0].handover == HandoverMemory()  # not armed at the start
    for prev, nxt in zip(w.requests[:-1], w.requests[1:], strict=True):
        assert len(nxt.handover.history) == len(prev.handover.history) + 1  # type: ignore[union-attr]


def test_a_sweep_answer_is_flown_one_segment_per_upload_cycle_without_asking_the_worker_again() -> None:
    h, w = _flying(at=5, n=3)
    asked = len(w.requests)
    for t in (30.0, 90.0, 150.0, 210.0):
        h.fly_to(t)
        cmds = h.upload_all(h.answer_plans(h.timer()))
        assert "Upload" not in _kinds(cmds)  # each cycle's uploads were answered above
    assert [s.origin for s in h.record.segments[5:8]] == ["sweep"] * 3
    assert [s.index for s in h.record.segments] == list(range(len(h.record.segments)))
    assert [r.index for r in w.requests[asked:]] == [5, 8]  # 6 and 7 came from the queue
    assert w.requests[-1].handover == SWEPT  # the sweep's memory travels with the next request
    assert len([e for e in h.record.events if e.kind == "handover"]) == 1
    missions = h.record.missions["leader"]
    assert len(missions) == len(h.record.segments)  # one mission append per segment, sweep included


def test_a_sweep_answered_at_start_up_fills_the_lookahead_from_the_queue() -> None:
    h = Harness(_scenario())
    w = SweepWorker(h, at=1, n=6)
    cmds = w.answer(h.ctl.start(0.0))
    # 300 s of look-ahead at 60 s per segment: segments 0..4, of which 1..4 from the sweep; 5 and 6 wait
    assert [s.origin for s in h.record.segments] == ["optimizer"] + ["sweep"] * 4
    assert [r.index for r in w.requests] == [0, 1]
    assert h.ctl._handover is not None and [s.segment.index for s in h.ctl._handover.queue] == [5, 6]
    assert all(x.index == 4 for x in cmds if isinstance(x, c.Upload))


def test_the_run_ends_on_detection_with_sweep_segments_still_queued() -> None:
    h, w = _flying(at=5, n=4)
    h.fly_to(30.0)
    h.upload_all(h.answer_plans(h.timer()))
    lat, lon = FRAME.to_wgs84(3000.0, 10000.0)
    cmds = h.ctl.on_detection("leader", DetectionReport(2, 41000, float(lat), float(lon)), h.now, h.now)
    assert "Done" in _kinds(cmds) and h.record.found
    assert [s.origin for s in h.record.segments].count("sweep") == 1  # the queued rest never counts


def test_an_answer_with_no_segment_ends_the_lookahead_with_no_feasible_segment() -> None:
    h, _ = _flying(at=99, n=1)
    h.fly_to(30.0)
    plan = [x for x in h.timer() if isinstance(x, c.Plan)][0]
    h.ctl.on_plan_ready(plan.index, Planned((), HandoverMemory()), 0.1, h.now)
    assert h.ctl.no_more and h.ctl.no_more_reason.startswith("no feasible segment")


def test_a_plan_dropped_at_the_end_of_the_run_leaves_the_memory_as_it_was() -> None:
    h, w = _flying(at=99, n=1)
    h.fly_to(30.0)
    plan = [x for x in h.timer() if isinstance(x, c.Plan)][0]
    before = h.ctl._handover.memory  # type: ignore[union-attr]
    h.ctl.on_abort(h.now)
    assert h.ctl.on_plan_ready(plan.index, Planned((_sweep_step(h, plan.index),), SWEPT), 0.1, h.now) == []
    assert h.ctl._handover.memory == before  # type: ignore[union-attr]


def test_patterns_and_a_switched_off_handover_send_no_memory() -> None:
    for sc, optimizer in ((_scenario(), "sector"), (None, "acor")):
        if sc is None:
            d = _scenario().model_dump()
            d["planning"]["sweep_handover"] = False
            sc = type(_scenario()).model_validate(d)
        h = Harness(sc, optimizer=optimizer)
        plans = [x for x in h.ctl.start(0.0) if isinstance(x, c.Plan)]
        assert plans and plans[0].handover is None
