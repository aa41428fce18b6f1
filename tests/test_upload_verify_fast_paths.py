"""The verification's fast paths (issue 16) decide exactly as the field-by-field rules they shortcut.

* :func:`gcs.mission.compare.compare_items` first tries "the whole item as sent" and "the whole item
  in ArduPilot's stored form" as one tuple compare; the field-by-field rules must agree on every case;
* :func:`gcs.mission.compare.stored_form` computes ArduPilot's centimetre altitude in pure Python
  (float32 steps via ``struct``): it must equal the numpy float32 arithmetic it replaced;
* :func:`gcs.protocol.messages.quantize_item` packs the five floats at once: same as one at a time.
"""

from __future__ import annotations

import math
from dataclasses import fields, replace

import numpy as np

from gcs.mission import compare
from gcs.protocol import MissionItemInt, quantize_item
from gcs.protocol.messages import float32


def _reference(expected: list[MissionItemInt], got: list[MissionItemInt]) -> list[tuple[int, str]]:
    """(seq, field) of every mismatch by the field-by-field rules alone (``compare._field_ok``)."""
    out = []
    for want_raw, have in zip(expected, got, strict=True):
        want, stored = quantize_item(want_raw), compare.stored_form(want_raw)
        for f in fields(MissionItemInt):
            if f.name != "current" and not compare._field_ok(f.name, want, stored, have):  # noqa: SLF001
                out.append((want.seq, f.name))
    return out


def _random_item(rng: np.random.Generator, seq: int) -> MissionItemInt:
    command = int(rng.choice([16, 17, 22, 178, 21, 183, 201]))
    return MissionItemInt(seq=seq, frame=int(rng.choice([0, 3, 6, 2, 11])), command=command,
                          param1=float(rng.uniform(-5, 40)), param2=float(rng.uniform(0, 300)),
                          param3=float(rng.uniform(-90, 90)), param4=float(rng.choice([0.0, math.nan, 1.5])),
                          x=int(rng.integers(-900_000_000, 900_000_000)), y=int(rng.integers(-1_800_000_000, 1_800_000_000)),
                          z=float(rng.uniform(-50, 3000)))  # fmt: skip


def test_fast_compare_finds_exactly_the_mismatches_of_the_field_rules() -> None:
    rng = np.random.default_rng(7)
    expected = [_random_item(rng, seq) for seq in range(400)]
    got = []
    for item in expected:
        form = rng.integers(0, 5)
        base = quantize_item(item) if form in (0, 3) else compare.stored_form(item)
        if form == 2:  # mixed: stored form with one field as sent
            name = str(rng.choice(["frame", "z", "param1", "param2", "x"]))
            base = replace(base, **{name: getattr(quantize_item(item), name)})
        elif form >= 3:  # a real difference (or a harmless one) in one field
            name = str(rng.choice(["z", "param2", "x", "command", "frame", "autocontinue"]))
            value = getattr(base, name)
            base = replace(base, **{name: value + (1 if isinstance(value, int) else 0.5)})
        got.append(base)
    found = [(m.seq, m.field) for m in compare.compare_items(expected, got, limit=10_000)]
    assert found == _reference(expected, got)
    assert 0 < len(found) < len(expected)  # both outcomes exercised


def test_stored_altitude_equals_numpy_float32_arithmetic() -> None:
    rng = np.random.default_rng(3)
    zs = np.concatenate([rng.uniform(-500, 12_000, 20_000), rng.integers(-500, 12_000, 2_000) / 100.0,
                         rng.integers(-500, 12_000, 2_000) / 100.0 + 1e-6])  # fmt: skip
    for z in zs:
        ours = compare.stored_form(MissionItemInt(seq=1, frame=6, command=16, z=float(z))).z
        zq = np.float32(z)
        theirs = float(np.float32(np.trunc(np.float32(zq) * np.float32(100.0))) / np.float32(100.0))
        assert ours == theirs, z


def test_quantize_packs_five_floats_as_one_at_a_time() -> None:
    rng = np.random.default_rng(5)
    specials = [0.0, -0.0, 1e-45, 3.4e38, 3.5e38, -1e39, math.inf, math.nan, 0.1]
    for _ in range(2000):
        values = [float(rng.choice(specials)) if rng.random() < 0.3 else float(rng.normal(0, 1e4)) for _ in range(5)]
        item = MissionItemInt(seq=0, frame=6, command=16, param1=values[0], param2=values[1], param3=values[2],
                              param4=values[3], z=values[4])  # fmt: skip
        q = quantize_item(item)
        for got, want in zip((q.param1, q.param2, q.param3, q.param4, q.z), values, strict=True):
            ref = float32(want)
            assert got == ref or (math.isnan(got) and math.isnan(ref))
