"""Mission-transfer statistics recomputed from a ``.tlog`` alone (both directions are logged).

Why: the round-trip estimate the GCS used (:func:`gcs.mission.transfer.link_rtt`)
lives in memory; the tlog lets anyone check it afterwards.  Each GCS
``MISSION_REQUEST_INT(seq)`` answered by a vehicle ``MISSION_ITEM_INT(seq)``
(download) and each GCS ``MISSION_ITEM_INT(seq)`` answered by a vehicle
request for ``seq + 1`` or the final ``MISSION_ACK`` (upload) is a round trip,
kept only when the request was sent once (Karn's rule) and replayed through an
:class:`~gcs.protocol.rtt.RttEstimator`.  Also counted: mission messages per
direction and re-sent requests/items.

Run ``python -m gcs.mission.transfer_stats FILE.tlog`` for a one-line summary.
"""

from __future__ import annotations

import statistics
import sys
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from gcs.link.tlog import read_tlog
from gcs.protocol.rtt import RttEstimator

__all__ = ["TransferStats", "transfer_stats", "transfer_stats_of"]

_MISSION_TYPES = frozenset({"MISSION_COUNT", "MISSION_REQUEST_LIST", "MISSION_REQUEST_INT", "MISSION_REQUEST",
                            "MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_ACK"})  # fmt: skip
_MAX_PENDING = 65536  # bounded memory whatever the log holds


@dataclass
class TransferStats:
    """Counts and round trips of the mission transfers in one log."""

    sent: dict[str, int] = field(default_factory=dict)  # GCS -> vehicle, per message type
    received: dict[str, int] = field(default_factory=dict)  # vehicle -> GCS
    resent: int = 0  # requests/items the GCS sent again for the same seq
    samples_s: list[float] = field(default_factory=list)  # Karn-clean round trips, in log order
    rtt: RttEstimator = field(default_factory=RttEstimator)

    def summary(self) -> str:
        """One line: messages each way, re-sends, round trips (median, min-max) and the replayed estimate."""
        out, back = sum(self.sent.values()), sum(self.received.values())
        if not self.samples_s:
            return f"{out} mission messages sent, {back} received, {self.resent} re-sent; no round-trip sample"
        med = statistics.median(self.samples_s)
        return (f"{out} mission messages sent, {back} received, {self.resent} re-sent; "
                f"{len(self.samples_s)} round trips: median {1e3 * med:.1f} ms "
                f"({1e3 * min(self.samples_s):.1f}-{1e3 * max(self.samples_s):.1f}); {self.rtt.summary()}")  # fmt: skip


def transfer_stats_of(records: Iterable[tuple[float, Any]], gcs_system: int = 255) -> TransferStats:
    """Stats of ``(timestamp_s, message)`` pairs; messages from ``gcs_system`` are the GCS's."""
    stats = TransferStats()
    requested: dict[int, tuple[float, int]] = {}  # download: seq -> (last send, sends)
    items_sent: dict[int, tuple[float, int]] = {}  # upload: seq -> (last send, sends)
    for t, msg in records:
        kind = msg.get_type()
        if kind not in _MISSION_TYPES:
            continue
        ours = msg.get_srcSystem() == gcs_system
        counts = stats.sent if ours else stats.received
        counts[kind] = counts.get(kind, 0) + 1
        seq = getattr(msg, "seq", None)
        if ours and kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ITEM_INT", "MISSION_ITEM"):
            table = requested if kind.startswith("MISSION_REQUEST") else items_sent
            if len(table) >= _MAX_PENDING:
                table.clear()
            _, n = table.get(seq, (t, 0))
            stats.resent += n > 0
            table[seq] = (t, n + 1)
        elif not ours and kind in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            _sample(stats, requested.pop(seq, None), t)
        elif not ours and kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST") and seq is not None:
            _sample(stats, items_sent.pop(seq - 1, None), t)
        elif not ours and kind == "MISSION_ACK" and items_sent:
            _sample(stats, items_sent.pop(max(items_sent)), t)
            items_sent.clear()
        elif ours and kind == "MISSION_COUNT":
            items_sent.clear()
    return stats


def _sample(stats: TransferStats, sent: tuple[float, int] | None, t: float) -> None:
    if sent is not None and sent[1] == 1 and t >= sent[0]:
        stats.samples_s.append(t - sent[0])
        stats.rtt.sample(t - sent[0])


def transfer_stats(path: str | Path, gcs_system: int = 255) -> TransferStats:
    """:func:`transfer_stats_of` of a ``.tlog`` file."""
    return transfer_stats_of(((r.timestamp_s, r.message) for r in read_tlog(path)), gcs_system)


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 1 or not Path(args[0]).is_file():
        print("usage: python -m gcs.mission.transfer_stats FILE.tlog (expected one existing .tlog file)",
              file=sys.stderr)  # fmt: skip
        return 2
    print(transfer_stats(args[0]).summary())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
