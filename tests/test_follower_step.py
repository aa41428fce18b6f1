"""The follower's output step (numba, with its arctan shortcuts) against a plain-Python transcription."""

from __future__ import annotations

import math

import numpy as np

from planner.kernels import follower_output_step


def _reference_step(x, y, chi, v, sx0, sy0, sx1, sy1, sxp, syp, ahead, lx0, ly0, lx1, ly1,
                    dt, substeps, vmin, vmax, amax, rmin, kp, kr, kchi, tau_v, dist):  # noqa: ANN001,ANN202
    """The model as documented in planner.formation, with atan2 of the commanded course."""
    h = dt / substeps
    vsx, vsy = (sx1 - sx0) / dt, (sy1 - sy0) / dt
    fvx, fvy = ((sxp - sx0) / (dt * ahead), (syp - sy0) / (dt * ahead)) if ahead > 1 else (vsx, vsy)
    vlx, vly = (lx1 - lx0) / dt, (ly1 - ly0) / dt
    for k in range(substeps):
        tau = k * h
        ex, ey = sx0 + vsx * tau - x, sy0 + vsy * tau - y
        rx, ry = x - (lx0 + vlx * tau), y - (ly0 + vly * tau)
        rn = math.hypot(rx, ry) + 1e-9
        er = dist - rn
        vdx = 0.5 * (vsx + fvx) + kp * ex + kr * er * rx / rn
        vdy = 0.5 * (vsy + fvy) + kp * ey + kr * er * ry / rn
        vcmd = min(max(math.hypot(vdx, vdy), vmin), vmax)
        err = math.remainder(math.atan2(vdy, vdx) - chi, 2 * math.pi)
        rlim = v / rmin
        rate = min(max(kchi * err, -rlim), rlim)
        acc = min(max((vcmd - v) / tau_v, -amax), amax)
        x += v * math.cos(chi) * h
        y += v * math.sin(chi) * h
        chi += rate * h
        v = min(max(v + acc * h, vmin), vmax)
    return x, y, math.remainder(chi, 2 * math.pi), v


def test_follower_step_matches_the_plain_model_in_and_out_of_rate_saturation() -> None:
    rng = np.random.default_rng(3)
    params = (1.0, 2, 28.5, 91.2, 8.0, 510.0, 0.15, 0.5, 1.5, 1.0, 500.0)
    saturated = unsaturated = 0
    for _ in range(3000):
        x, y = rng.uniform(-600, 600, 2)
        chi = rng.uniform(-math.pi, math.pi)
        v = rng.uniform(30.0, 90.0)
        # slot near the follower, moving roughly along chi (small errors) or anywhere (large ones)
        spread = 0.02 if rng.random() < 0.5 else math.pi
        course = chi + rng.uniform(-spread, spread)
        sx0, sy0 = x + rng.normal(0, 5.0), y + rng.normal(0, 5.0)
        sx1, sy1 = sx0 + 57.0 * math.cos(course), sy0 + 57.0 * math.sin(course)
        sxp, syp = sx0 + 4 * 57.0 * math.cos(course), sy0 + 4 * 57.0 * math.sin(course)
        lx0, ly0 = sx0 - 500.0 * math.sin(course), sy0 + 500.0 * math.cos(course)
        lx1, ly1 = lx0 + 57.0 * math.cos(course), ly0 + 57.0 * math.sin(course)
        args = (x, y, chi, v, sx0, sy0, sx1, sy1, sxp, syp, 4, lx0, ly0, lx1, ly1, *params)
        got = follower_output_step(*args)
        want = _reference_step(*args)
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)
        if spread < 0.1:
            unsaturated += 1
        else:
            saturated += 1
    assert saturated > 1000 and unsaturated > 1000
