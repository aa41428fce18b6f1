"""The simulated-clock event loop (:mod:`gcs.search.simtime`): its rules, one test each."""

from __future__ import annotations

import asyncio
import threading
import time

import pytest

from gcs.search import simtime
from gcs.search.clock import loop_time


def test_an_hour_of_sleep_takes_no_wall_time_and_timers_fire_in_order() -> None:
    fired: list[tuple[str, float]] = []

    async def main() -> None:
        loop = asyncio.get_running_loop()
        loop.call_later(2.5, lambda: fired.append(("b", loop.time())))
        loop.call_later(1.0, lambda: fired.append(("a", loop.time())))
        await asyncio.sleep(3600.0)

    t0 = time.perf_counter()
    simtime.run(main())
    assert time.perf_counter() - t0 < 5.0  # a hang guard: the hour is virtual
    assert fired == [("a", 1.0), ("b", 2.5)]


def test_the_closed_loops_clock_is_the_simulated_one() -> None:
    async def main() -> tuple[float, float, bool]:
        t0 = loop_time()
        await asyncio.sleep(12.0)
        return t0, loop_time(), simtime.is_sim_time()

    assert simtime.run(main(), start_s=100.0) == (100.0, 112.0, True)
    assert not simtime.is_sim_time()


def test_time_stands_still_while_an_executor_future_runs() -> None:
    """Rule 4: the planner's worker (here a thread busy 0.3 s wall) costs zero simulated time."""

    async def main() -> tuple[float, float, list[float]]:
        loop = asyncio.get_running_loop()
        ticks: list[float] = []

        async def ticker() -> None:
            while True:
                await asyncio.sleep(0.01)
                ticks.append(loop.time())

        task = asyncio.ensure_future(ticker())
        await asyncio.sleep(0)
        t0 = loop.time()
        await loop.run_in_executor(None, time.sleep, 0.3)
        t1 = loop.time()
        task.cancel()
        return t0, t1, ticks

    t0, t1, ticks = simtime.run(main())
    assert t1 == t0
    assert len(ticks) <= 1  # at most the tick already due when the work started


def test_a_datagram_sent_on_loopback_arrives_before_time_moves() -> None:
    """Rule 2: what one party sends over 127.0.0.1 is read at the same simulated instant."""

    class Rx(asyncio.DatagramProtocol):
        def __init__(self) -> None:
            self.at: list[float] = []

        def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
            self.at.append(asyncio.get_running_loop().time())

    async def main() -> tuple[list[float], list[float]]:
        loop = asyncio.get_running_loop()
        rx_t, rx = await loop.create_datagram_endpoint(Rx, local_addr=("127.0.0.1", 0))
        tx_t, _ = await loop.create_datagram_endpoint(asyncio.DatagramProtocol, local_addr=("127.0.0.1", 0))
        port = rx_t.get_extra_info("sockname")[1]
        sent = []
        for _ in range(5):
            await asyncio.sleep(7.0)
            sent.append(loop.time())
            tx_t.sendto(b"x" * 200, ("127.0.0.1", port))
        await asyncio.sleep(1.0)
        rx_t.close()
        tx_t.close()
        return sent, rx.at

    sent, received = simtime.run(main())
    assert received == sent == [7.0, 14.0, 21.0, 28.0, 35.0]


def test_a_thread_outside_the_loop_still_wakes_it_when_nothing_is_scheduled() -> None:
    """Rule 5: nothing scheduled, nothing pending: the loop waits on real I/O (here call_soon_threadsafe)."""

    async def main() -> float:
        loop = asyncio.get_running_loop()
        fut: asyncio.Future[float] = loop.create_future()
        threading.Timer(0.1, lambda: loop.call_soon_threadsafe(fut.set_result, loop.time())).start()
        return await fut

    assert simtime.run(main()) == 0.0


def test_simulated_time_past_its_limit_raises_instead_of_running_on_for_ever() -> None:
    async def poll_for_ever() -> None:
        while True:
            await asyncio.sleep(1.0)

    with pytest.raises(simtime.SimTimeLimit, match="limit of 50 s"):
        simtime.run(poll_for_ever(), limit_s=50.0)


def test_the_stub_fleet_flies_exactly_the_simulated_seconds_the_loop_ran() -> None:
    """The stub takes its clock from the loop: 120 s of loop time at speed-up 2 are 240 s of physics."""
    from sitl_stub.server import SitlFleet

    async def main() -> list[float]:
        async with SitlFleet(2, base_port=0, speedup=2.0, seed=1) as fleet:
            await asyncio.sleep(120.0)
            return [e.sim.time_s for e in fleet.endpoints]

    t0 = time.perf_counter()
    times = simtime.run(main())
    assert times == pytest.approx([240.0, 240.0], abs=0.051)  # whole 0.05 s physics steps
    assert time.perf_counter() - t0 < 60.0  # hang guard only


def test_a_stub_wake_up_from_a_simulated_due_time_is_never_short_of_it() -> None:
    """Rounded down by one ulp, a wake-up fires nothing; a simulated clock would then never move."""
    import numpy as np

    from sitl_stub.arduplane import ArduPlaneBehaviour
    from sitl_stub.server import SitlOptions, VehicleEndpoint
    from sitl_stub.vehicle import FixedWingSim

    ep = VehicleEndpoint(FixedWingSim(), 1, SitlOptions(arduplane=ArduPlaneBehaviour(), slow_until_auto=True),
                         np.random.default_rng(1), np.random.default_rng(2))
    ep.set_rate(3.7, 50.0)
    for sim_s in np.linspace(3.7, 400.0, 5001):
        assert ep._sim_now(ep._wall_of_sim(float(sim_s))) >= sim_s


def test_demo_sim_time_without_headless_is_refused_in_one_line_with_exit_2(capsys: pytest.CaptureFixture[str]) -> None:
    from gcs.cli.main import main

    assert main(["demo", "--sim-time"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "--sim-time" in err and "--headless" in err, err
