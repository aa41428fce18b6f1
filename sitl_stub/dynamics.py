"""ArduPlane-like dynamics for the stub: wind field and roll response (issue 12).

Why: a formation keeper tuned on an aircraft that banks instantly, changes
speed in 3 s and never meets wind is tuned for nothing real.  This module is
pure (functions of simulated time and state, no clock, no randomness at run
time) so a run is reproducible and tests can assert in simulated time.

* :class:`WindField` - a constant wind (``speed_m_s`` blowing *from*
  ``from_deg``, meteorological convention: 0 = from the north, 90 = from the
  east) plus optional gusts: a sum of three sinusoids per axis with periods of
  a few tens of seconds and seeded phases, scaled so the gust's RMS per axis
  is ``gust_m_s``.  The aircraft flies in the air mass: its ground velocity is
  its air velocity plus :meth:`WindField.velocity_m_s`.
* :class:`RollParams` / :func:`roll_step` - the bank angle follows the bank a
  coordinated turn at the commanded turn rate needs, with a first-order lag
  (``roll_time_constant_s``, ArduPlane ``RLL2SRV_TCONST`` 0.5 s) and a roll
  rate limit (``roll_rate_max_deg_s``); the turn rate is then
  ``g tan(bank) / V``.  With ``roll_time_constant_s = 0`` the bank is the
  commanded one at once (the stub's old kinematic behaviour).

Measured on ArduPlane SITL (``benchmarks/arduplane_dynamics.py`` on four
follower tlogs of ``mts-gcs fly``, 1 Hz telemetry): the airspeed answers a
``DO_CHANGE_SPEED`` like a first-order lag of 5-8 s (6 s in three of four
logs, rms 1.3 m/s); the roll rate's 99th percentile is 19-39 deg/s, its
maximum 80-97 deg/s.  The roll time constant cannot be resolved from 1 Hz
logs; 0.5 s is ArduPlane's default ``RLL2SRV_TCONST``.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass, field

__all__ = ["ARDUPLANE_ROLL", "ARDUPLANE_SPEED_TIME_CONSTANT_S", "RollParams", "WindField", "roll_step"]

G_M_S2 = 9.80665

#: First-order airspeed lag fitted on ArduPlane SITL tlogs (see the module docstring).
ARDUPLANE_SPEED_TIME_CONSTANT_S = 6.0

_GUST_PERIODS_S = (47.0, 19.0, 7.3)  # incommensurate: no repeating pattern within a run


@dataclass(frozen=True, slots=True)
class WindField:
    """Wind in the local frame (x east, y north), a pure function of simulated time.

    Examples
    --------
    >>> w = WindField(speed_m_s=5.0, from_deg=270.0)  # a westerly: blows towards the east
    >>> [round(c, 6) for c in w.velocity_m_s(0.0)]
    [5.0, 0.0]
    """

    speed_m_s: float = 0.0
    from_deg: float = 0.0
    gust_m_s: float = 0.0
    seed: int = 0
    _phases: tuple[float, ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        for name in ("speed_m_s", "gust_m_s"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name}: expected a finite number >= 0, got {value!r}")
        if not (isinstance(self.from_deg, int | float) and math.isfinite(self.from_deg)):
            raise ValueError(f"from_deg: expected a finite number, got {self.from_deg!r}")
        rng = random.Random(self.seed)
        object.__setattr__(self, "_phases", tuple(rng.uniform(0.0, 2.0 * math.pi) for _ in range(6)))

    @property
    def calm(self) -> bool:
        """No wind at all (the aircraft's ground velocity is its air velocity)."""
        return self.speed_m_s == 0.0 and self.gust_m_s == 0.0

    def mean_m_s(self) -> tuple[float, float]:
        """The constant part (east, north), m/s."""
        a = math.radians(self.from_deg)
        return -self.speed_m_s * math.sin(a), -self.speed_m_s * math.cos(a)

    def velocity_m_s(self, t_s: float) -> tuple[float, float]:
        """Wind velocity (east, north) at simulated time ``t_s``."""
        wx, wy = self.mean_m_s()
        if self.gust_m_s > 0.0:
            # three unit sinusoids have RMS sqrt(3/2); scale so each axis has RMS gust_m_s
            k = self.gust_m_s / math.sqrt(1.5)
            ph = self._phases
            wx += k * sum(math.sin(2.0 * math.pi * t_s / p + ph[i]) for i, p in enumerate(_GUST_PERIODS_S))
            wy += k * sum(math.sin(2.0 * math.pi * t_s / p + ph[3 + i]) for i, p in enumerate(_GUST_PERIODS_S))
        return wx, wy


@dataclass(frozen=True, slots=True)
class RollParams:
    """Roll response: first-order lag (0 = instant) and rate limit of the bank angle."""

    roll_time_constant_s: float = 0.0
    roll_rate_max_deg_s: float = 90.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.roll_time_constant_s) and self.roll_time_constant_s >= 0.0):
            raise ValueError(f"roll_time_constant_s: expected a finite number >= 0, got {self.roll_time_constant_s!r}")
        if not (math.isfinite(self.roll_rate_max_deg_s) and self.roll_rate_max_deg_s > 0.0):
            raise ValueError(f"roll_rate_max_deg_s: expected a finite number > 0, got {self.roll_rate_max_deg_s!r}")


#: ArduPlane's roll response (see the module docstring).
ARDUPLANE_ROLL = RollParams(roll_time_constant_s=0.5, roll_rate_max_deg_s=60.0)


def roll_step(bank_rad: float, turn_rate_cmd_rad_s: float, airspeed_m_s: float, max_bank_rad: float,
              params: RollParams, h_s: float) -> tuple[float, float]:
    """Advance the bank angle by ``h_s``; returns ``(bank_rad, turn_rate_rad_s)``.

    ``bank_rad`` is positive for a left (counter-clockwise) turn, like the
    stub's turn rate.  The commanded bank is the coordinated-turn bank of the
    commanded turn rate, clipped to ``max_bank_rad``.
    """
    v = max(airspeed_m_s, 1.0)
    cmd = math.atan(turn_rate_cmd_rad_s * v / G_M_S2)
    cmd = min(max(cmd, -max_bank_rad), max_bank_rad)
    if params.roll_time_constant_s <= 0.0:
        bank = cmd
    else:
        rate = (cmd - bank_rad) / params.roll_time_constant_s
        lim = math.radians(params.roll_rate_max_deg_s)
        rate = min(max(rate, -lim), lim)
        bank = bank_rad + rate * h_s
        if (cmd - bank_rad) * (cmd - bank) < 0.0:  # never step past the command
            bank = cmd
    return bank, G_M_S2 * math.tan(bank) / v
