"""Nested sweeps for the hand-over: the dense core's lanes first, then the lanes of the rest (issue 10).

A single lane sweep of the remaining belief (:meth:`planner.handover.SweepHandover.option`)
clips its lanes to the samples that hold all but ``LEFT_OUT_FRACTION``
(0.3 %) of the remaining mass: on a ring prior that is a disk several times
r50 wide, and every lane runs through the empty-ish outskirts at both ends
before the next lane returns to the dense middle.  Targets near the IPP,
which most of the mass is, then wait for the lane that happens to pass over
them.  IAMSAR's answer is successive search areas: search the most probable
area first, expand afterwards.

Here that is one more kind of candidate under the hand-over's unchanged rule
(``COVER_GOAL`` by the cap first, then the least truncated expected time
``C``): for each share ``f`` in ``CORE_LEFT_OUT`` the lanes clipped to the
samples holding ``1 - f`` of the remaining mass (the core), flown nearest
first, then a full sweep (``LEFT_OUT_FRACTION``) of the belief they leave,
nearest first in the same lane direction (one share and one direction only:
every candidate costs two lane plans per MTS segment once armed).  Where the core's detour is not worth it (a
diffuse or uniform rest, or too little time left for the outer sweep to
reach ``COVER_GOAL``) a single sweep stays the choice.  The outer sweep is
planned from the core's end with the followers assumed in their slots (as
the expanding-square prefixes, :mod:`planner.handover_square`); the flown
option is simulated in full by ``SweepHandover.fly``.

Pure: no I/O; deterministic.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from planner.belief import BeliefGrid
from planner.problem import FleetState

if TYPE_CHECKING:
    from planner.handover import SweepHandover, SweepOption

CORE_LEFT_OUT = (0.2,)
"""Shares of the remaining mass (its lightest samples) the core's lanes leave for the outer sweep."""


def nested_options(h: SweepHandover, state: FleetState, belief: BeliefGrid) -> list[SweepOption]:
    """Core-first sweeps of ``belief`` from ``state`` (module docstring); empty when none can be planned."""
    from planner.handover import ORIGIN, _sample

    left_s = h.time_cap_s - state.t_s
    if left_s <= 0:
        return []
    n_max = int(math.floor(left_s / h.ctx.dt_s + 1e-9)) + 1
    out: list[SweepOption] = []
    for f in CORE_LEFT_OUT:
        for k in range(len(h.layouts)):
            core = h._option(k, state, belief, False, f)
            if core is None or core.full_duration_s >= left_s:
                continue
            st = h.layouts[k][0]
            leader, psi, _, _ = _sample(st, core.legs, state.leader, state.azimuth_deg, n_max)
            rest = belief.observe(st.footprint_m(leader, psi).reshape(-1, 2), h.ctx.sensor_radius_m)
            mid = FleetState(state.t_s + core.full_duration_s, core.legs[-1].goal.copy(), state.followers,
                             float(psi[-1]))
            outer = h._option(k, mid, rest, False)  # the same lane direction (one planner run, not two)
            if outer is not None:
                out.append(h._score(k, core.legs + outer.legs, state, belief,
                                    core.full_duration_s + outer.full_duration_s, ORIGIN))
    return out
