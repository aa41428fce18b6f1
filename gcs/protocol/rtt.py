"""Round-trip-time estimate of one link, for adaptive retransmission timers (sans-IO).

The MAVLink mission protocol's fixed timers (0.25 s for an item, 1.5 s for
``MISSION_COUNT`` / the final ``MISSION_ACK``) are tuned for slow radios; on a
fast link every lost packet costs far more than a round trip, on a slow one
the timer may fire before the answer could arrive.  :class:`RttEstimator`
keeps TCP's estimate (Jacobson/Karels, RFC 6298) from request/answer pairs:

* ``SRTT <- (1 - alpha) SRTT + alpha R`` and
  ``RTTVAR <- (1 - beta) RTTVAR + beta |SRTT - R|`` per sample ``R``;
* ``RTO = SRTT + K RTTVAR`` (``K = 4``), times a backoff factor that doubles
  on each timeout and halves on each new sample ("decay on success"),
  clamped to ``[min_rto_s, ceiling]`` where the ceiling is the spec's fixed
  timer for that kind of request: adapting may shorten a timer, never make
  it longer than the spec's value;
* Karn's rule is the caller's: a sample is taken only from a request that
  was sent once (an answer to a re-sent request is ambiguous).

The object is clock-free (the machines pass durations measured from their
own ``now``) and mutable; one per link is shared by every operation on that
link through :attr:`~gcs.protocol.result.TransferConfig.rtt`.
"""

from __future__ import annotations

import math

__all__ = ["RttEstimator"]


class RttEstimator:
    """Jacobson/Karels round-trip estimate with Karn-safe sampling and exponential backoff.

    Parameters
    ----------
    min_rto_s
        Lower clamp of the timer: scheduling jitter of the driver and the
        vehicle (an asyncio loop, an autopilot's 50 Hz message loop) must not
        cause spurious re-sends.
    max_backoff
        Largest backoff multiplier (the ceiling clamps the timer anyway).
    alpha, beta, k
        RFC 6298 gains (1/8, 1/4) and variance multiplier (4).

    Examples
    --------
    >>> rtt = RttEstimator()
    >>> rtt.rto_s(0.25)          # no sample yet: the spec's fixed timer
    0.25
    >>> rtt.sample(0.010)
    >>> round(rtt.rto_s(0.25), 3)  # SRTT + 4 RTTVAR = 10 ms + 4 * 5 ms
    0.03
    >>> rtt.on_timeout(); round(rtt.rto_s(0.25), 3)
    0.06
    """

    __slots__ = ("_backoff", "alpha", "beta", "k", "max_backoff", "min_rto_s", "rttvar_s", "samples", "srtt_s",
                 "timeouts")  # fmt: skip

    def __init__(
        self,
        *,
        min_rto_s: float = 0.02,
        max_backoff: float = 64.0,
        alpha: float = 0.125,
        beta: float = 0.25,
        k: float = 4.0,
    ) -> None:
        for name, value in (("min_rto_s", min_rto_s), ("max_backoff", max_backoff), ("k", k)):
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
        for name, value in (("alpha", alpha), ("beta", beta)):
            if not (isinstance(value, int | float) and 0.0 < value <= 1.0):
                raise ValueError(f"{name} must be a gain in (0, 1], got {value!r}")
        self.min_rto_s = float(min_rto_s)
        self.max_backoff = max(1.0, float(max_backoff))
        self.alpha, self.beta, self.k = float(alpha), float(beta), float(k)
        self.srtt_s: float | None = None
        self.rttvar_s = 0.0
        self._backoff = 1.0
        self.samples = 0
        self.timeouts = 0

    @property
    def backoff(self) -> float:
        """Current backoff multiplier (1 after enough successes)."""
        return self._backoff

    def sample(self, rtt_s: float) -> None:
        """Feed one round trip (seconds) of a request that was sent exactly once (Karn's rule).

        Negative or non-finite values (a clock the driver reset) are ignored.
        """
        if not math.isfinite(rtt_s) or rtt_s < 0.0:
            return
        if self.srtt_s is None:
            self.srtt_s = rtt_s
            self.rttvar_s = rtt_s / 2.0
        else:
            self.rttvar_s = (1.0 - self.beta) * self.rttvar_s + self.beta * abs(self.srtt_s - rtt_s)
            self.srtt_s = (1.0 - self.alpha) * self.srtt_s + self.alpha * rtt_s
        self.samples += 1
        self._backoff = max(1.0, self._backoff / 2.0)

    def on_timeout(self) -> None:
        """A timer armed from :meth:`rto_s` expired: double the backoff (up to ``max_backoff``)."""
        self.timeouts += 1
        self._backoff = min(self.max_backoff, self._backoff * 2.0)

    def rto_s(self, ceiling_s: float) -> float:
        """Retransmission timeout in seconds, never above ``ceiling_s`` (the spec's fixed timer).

        Without a sample yet it is ``ceiling_s`` itself.
        """
        if self.srtt_s is None:
            return ceiling_s
        base = max(self.min_rto_s, self.srtt_s + self.k * self.rttvar_s)
        return min(ceiling_s, base * self._backoff)

    def duplicate_window_s(self) -> float:
        """How soon after our answer a repeated request is a duplicate rather than a retry.

        Half a smoothed round trip (at least 5 ms): a request arriving sooner
        was sent before our answer can have reached the vehicle.
        """
        return max(0.005, 0.5 * (self.srtt_s or 0.0))

    def summary(self) -> str:
        """One line for progress output and stats, e.g. ``"srtt 3.1 ms, rttvar 0.9 ms, rto 6.7 ms ..."``."""
        if self.srtt_s is None:
            return f"rtt: no sample yet ({self.timeouts} timeouts)"
        return (f"srtt {1e3 * self.srtt_s:.1f} ms, rttvar {1e3 * self.rttvar_s:.1f} ms, "
                f"rto {1e3 * self.rto_s(math.inf):.1f} ms (x{self._backoff:g}), "
                f"{self.samples} samples, {self.timeouts} timeouts")  # fmt: skip

    def as_dict(self) -> dict[str, float | int | None]:
        """Numbers for JSON stats (seconds)."""
        return {
            "srtt_s": self.srtt_s,
            "rttvar_s": self.rttvar_s,
            "rto_s": None if self.srtt_s is None else self.rto_s(math.inf),
            "backoff": self._backoff,
            "samples": self.samples,
            "timeouts": self.timeouts,
        }
