"""The numba kernels of the planner's hot path, all in this one module.

numba's on-disk cache (``cache=True``) is keyed by the source file of each
compiled function and does not notice when a function it calls changes in
*another* file; a kernel cached before such an edit would silently run the old
callee.  The kernels that call one another therefore live together here: any
edit of this file invalidates all of them.  The public, documented wrappers
are in :mod:`planner.formation` (follower simulation), :mod:`planner.constraints`
(Eqs. 17-18 and the area bound), :mod:`planner.cost` (ET, Eq. 6) and
:mod:`planner.rollout` (the fused evaluation); self-contained kernels stay in
their own modules.
"""

from __future__ import annotations

import math
from typing import Any

import numba
import numpy as np

_DEG = math.pi / 180.0


# -- follower simulation (planner.formation) ------------------------------------------------

@numba.njit(cache=True, fastmath=False)  # type: ignore[untyped-decorator,unused-ignore]
def follower_output_step(
    x: float, y: float, chi: float, v: float,
    sx0: float, sy0: float, sx1: float, sy1: float, sxp: float, syp: float, ahead: int,
    lx0: float, ly0: float, lx1: float, ly1: float,
    dt: float, substeps: int, vmin: float, vmax: float, amax: float, rmin: float,
    kp: float, kr: float, kchi: float, tau_v: float, dist: float,
) -> tuple[float, float, float, float]:
    """One output step ``dt`` of one follower (``substeps`` Euler steps), numba.

    ``(sx0, sy0)``/``(sx1, sy1)``: its slot now and one step later; ``(sxp,
    syp)`` the slot ``ahead`` steps later (preview feed-forward, used when
    ``ahead > 1``); ``(lx0, ly0)``/``(lx1, ly1)``: the leader now and one step
    later.  Returns the new ``x, y, chi, V`` (``chi`` wrapped to ``(-pi, pi]``).
    Shared by :func:`planner.formation.simulate_followers` and the fused evaluation
    (:func:`rollout_kernel`), so both give the same numbers.
    """
    h = dt / substeps
    vsx = (sx1 - sx0) / dt
    vsy = (sy1 - sy0) / dt
    # preview feed-forward: mean slot velocity over the next `ahead` steps
    if ahead > 1:
        fvx = (sxp - sx0) / (dt * ahead)
        fvy = (syp - sy0) / (dt * ahead)
    else:
        fvx = vsx
        fvy = vsy
    vlx = (lx1 - lx0) / dt
    vly = (ly1 - ly0) / dt
    for k in range(substeps):
        tau = k * h
        ex = sx0 + vsx * tau - x
        ey = sy0 + vsy * tau - y
        # radial error w.r.t. the leader: distance d_LF has priority over azimuth
        rx = x - (lx0 + vlx * tau)
        ry = y - (ly0 + vly * tau)
        rn = math.sqrt(rx * rx + ry * ry) + 1e-9
        er = dist - rn
        vdx = 0.5 * (vsx + fvx) + kp * ex + kr * er * rx / rn
        vdy = 0.5 * (vsy + fvy) + kp * ey + kr * er * ry / rn
        vcmd = math.sqrt(vdx * vdx + vdy * vdy)
        if vcmd < vmin:
            vcmd = vmin
        elif vcmd > vmax:
            vcmd = vmax
        ch = math.cos(chi)
        sh = math.sin(chi)
        # heading error to the commanded course: atan2(cross, dot) of (cos chi, sin chi) and v_des.
        # The rate saturates at +-V/Rmin beyond |error| = thr = V / (Rmin k_chi) (~0.07 rad), where
        # only its sign matters; below thr a 13th-order arctan series of cross/dot is exact to double
        # precision; libm's atan2 is only needed in a thin band around thr (or for thr >= 0.2).
        cr = ch * vdy - sh * vdx
        dot = ch * vdx + sh * vdy
        rlim = v / rmin  # Eq. 3 with the follower's own speed
        thr = rlim / kchi
        t2 = thr * thr
        if thr < 0.2 and dot > 0.0 and abs(cr) < dot * (thr * 0.999):
            z = cr / dot
            z2 = z * z
            err = z * (1.0 - z2 * (1.0 / 3.0 - z2 * (1.0 / 5.0 - z2 * (1.0 / 7.0 - z2 * (
                1.0 / 9.0 - z2 * (1.0 / 11.0 - z2 * (1.0 / 13.0)))))))
            rate = kchi * err
        elif thr < 0.2 and (dot <= 0.0 or abs(cr) > dot * (1.001 * thr * (1.0 + t2 * (1.0 / 3.0 + t2 * (
                2.0 / 15.0 + t2 * (17.0 / 315.0)))))):
            rate = rlim if cr > 0.0 or (cr == 0.0 and dot < 0.0) else -rlim  # |error| > thr: saturated
        else:
            rate = kchi * math.atan2(cr, dot)
        if rate > rlim:
            rate = rlim
        elif rate < -rlim:
            rate = -rlim
        acc = (vcmd - v) / tau_v
        if acc > amax:
            acc = amax
        elif acc < -amax:
            acc = -amax
        x += v * ch * h
        y += v * sh * h
        chi += rate * h
        v += acc * h
        if v < vmin:
            v = vmin
        elif v > vmax:
            v = vmax
    while chi > math.pi:
        chi -= 2.0 * math.pi
    while chi <= -math.pi:
        chi += 2.0 * math.pi
    return x, y, chi, v


@numba.njit(cache=True, fastmath=False)  # type: ignore[untyped-decorator,unused-ignore]
def simulate_kernel(
    slot: Any,  # (n, T, 2, 2) slot positions at output steps
    leader: Any,  # (n, T, 2) leader positions at output steps
    init: Any,  # (n, 2, 4) follower state at t=0: x, y, chi, V
    count: Any,  # (n,) steps to simulate; later steps repeat the last state
    dt: float,
    substeps: int,
    vmin: float,
    vmax: float,
    amax: float,
    rmin: float,
    kp: float,
    kr: float,
    kchi: float,
    tau_v: float,
    preview: int,
    dist: float,
) -> Any:
    n, nt = slot.shape[0], slot.shape[1]
    out = np.empty((n, 2, nt, 4))
    for c in range(n):
        for f in range(2):
            x = init[c, f, 0]
            y = init[c, f, 1]
            chi = init[c, f, 2]
            v = init[c, f, 3]
            out[c, f, 0, 0] = x
            out[c, f, 0, 1] = y
            out[c, f, 0, 2] = chi
            out[c, f, 0, 3] = v
            for t in range(nt - 1):
                if t + 1 < count[c]:
                    tp = min(t + preview, nt - 1)
                    x, y, chi, v = follower_output_step(
                        x, y, chi, v,
                        slot[c, t, f, 0], slot[c, t, f, 1], slot[c, t + 1, f, 0], slot[c, t + 1, f, 1],
                        slot[c, tp, f, 0], slot[c, tp, f, 1], tp - t,
                        leader[c, t, 0], leader[c, t, 1], leader[c, t + 1, 0], leader[c, t + 1, 1],
                        dt, substeps, vmin, vmax, amax, rmin, kp, kr, kchi, tau_v, dist,
                    )
                out[c, f, t + 1, 0] = x
                out[c, f, t + 1, 1] = y
                out[c, f, t + 1, 2] = chi
                out[c, f, t + 1, 3] = v
    return out


# -- constraints (planner.constraints) ---------------------------------------------------------

@numba.njit(cache=True)  # type: ignore[untyped-decorator,unused-ignore]
def blocked(x: float, y: float, raster: Any, res: float, width: float, height: float) -> bool:
    if not (x >= 0.0 and x <= width and y >= 0.0 and y <= height):
        return True
    ny, nx = raster.shape
    col = min(int(x / res), nx - 1)
    row = min(int(y / res), ny - 1)
    return bool(raster[row, col])


@numba.njit(cache=True)  # type: ignore[untyped-decorator,unused-ignore]
def check_step(
    lx: float, ly: float, ch: float, sh: float, f0x: float, f0y: float, f1x: float, f1y: float, checked: bool,
    raster: Any, res: float, width: float, height: float, d: float, dtol: float, azlo: float, azhi: float,
    minsep: float, rs: float,
) -> tuple[bool, float]:
    """One time step of the formation (numba): ``(violated, Bandwidth'_1 + Bandwidth'_2)``.

    ``ch, sh``: cosine and sine of the leader's heading.  The constraints are
    only tested when ``checked``; the swath is always measured.  Shared by
    :func:`planner.constraints.check_candidates` and the fused evaluation (:mod:`planner.rollout`).
    """
    bad = checked and blocked(lx, ly, raster, res, width, height)
    bw = 0.0
    for f in range(2):
        fx = f0x if f == 0 else f1x
        fy = f0y if f == 0 else f1y
        rx = fx - lx
        ry = fy - ly
        yl = -rx * sh + ry * ch
        bw += min(abs(yl), 2.0 * rs)
        if checked and not bad:
            xl = rx * ch + ry * sh
            dist = math.sqrt(rx * rx + ry * ry)
            az = math.degrees(math.atan2(abs(yl), -xl))
            if (
                abs(dist - d) > dtol
                or az < azlo
                or az > azhi
                or (f == 0 and yl <= 0.0)
                or (f == 1 and yl >= 0.0)
                or blocked(fx, fy, raster, res, width, height)
            ):
                bad = True
    if checked and not bad:
        sx = f0x - f1x
        sy = f0y - f1y
        if sx * sx + sy * sy < minsep * minsep:
            bad = True
    return bad, bw


@numba.njit(cache=True)  # type: ignore[untyped-decorator,unused-ignore]
def check_kernel(
    leader: Any, followers: Any, check_count: Any, cost_count: Any, raster: Any, res: float,
    width: float, height: float, d: float, dtol: float, azlo: float, azhi: float, minsep: float,
    rs: float,
) -> Any:
    n, nt = leader.shape[0], leader.shape[1]
    bad = np.zeros(n, dtype=np.bool_)
    bw = np.zeros(n)
    for c in range(n):
        steps = max(min(check_count[c], nt), min(cost_count[c], nt))
        for t in range(steps):
            step_bad, step_bw = check_step(
                leader[c, t, 0], leader[c, t, 1], math.cos(leader[c, t, 2]), math.sin(leader[c, t, 2]),
                followers[c, 0, t, 0], followers[c, 0, t, 1],
                followers[c, 1, t, 0], followers[c, 1, t, 1], t < check_count[c] and not bad[c],
                raster, res, width, height, d, dtol, azlo, azhi, minsep, rs,
            )
            if step_bad:
                bad[c] = True
            if t < cost_count[c]:
                bw[c] += step_bw
    return bad, bw


# -- expected detection time (planner.cost) ----------------------------------------------------

@numba.njit(cache=True)  # type: ignore[untyped-decorator,unused-ignore]
def observe_disk(
    values: Any, seen: Any, touched: Any, nt: int, px: float, py: float, radius: float, dx: float, dy: float,
) -> tuple[int, float]:
    """Mark the not yet ``seen`` sample points within ``radius`` of ``(px, py)`` (numba).

    ``seen`` is the flat ``(rows * cols,)`` mask, ``touched[:nt]`` the indices
    marked so far (so the caller can clear them).  Returns the new ``nt`` and
    the belief mass newly seen.  Shared by the ET kernel and the fused
    evaluation (:mod:`planner.rollout`).
    """
    rows, cols = values.shape
    rx = int(math.ceil(radius / dx))
    ry = int(math.ceil(radius / dy))
    r2 = radius * radius
    c0 = int(math.floor(px / dx))
    r0 = int(math.floor(py / dy))
    mass = 0.0
    for rr in range(max(r0 - ry, 0), min(r0 + ry, rows - 1) + 1):
        oy = (rr + 0.5) * dy - py
        oy2 = oy * oy
        if oy2 > r2:
            continue
        base = rr * cols
        for cc in range(max(c0 - rx, 0), min(c0 + rx, cols - 1) + 1):
            k = base + cc
            if seen[k]:
                continue
            ox = (cc + 0.5) * dx - px
            if ox * ox + oy2 <= r2:
                seen[k] = True
                touched[nt] = k
                nt += 1
                mass += values[rr, cc]
    return nt, mass


@numba.njit(cache=True)  # type: ignore[untyped-decorator,unused-ignore]
def et_kernel(
    values: Any,  # (rows, cols) belief of sample points
    xy: Any,  # (n, U, T, 2) positions
    count: Any,  # (n,) valid steps per candidate
    horizon: int,
    radius: float,
    dx: float,
    dy: float,
) -> Any:
    n, nu = xy.shape[0], xy.shape[1]
    rows, cols = values.shape
    seen = np.zeros(rows * cols, dtype=np.bool_)
    touched = np.empty(rows * cols, dtype=np.int64)  # each point is marked once per candidate
    out = np.zeros((n, 2))
    for c in range(n):
        nt = 0
        gain = 0.0
        observed = 0.0
        steps = min(count[c], horizon)
        for t in range(steps):
            w = float(horizon - t)
            for u in range(nu):
                nt, mass = observe_disk(values, seen, touched, nt, xy[c, u, t, 0], xy[c, u, t, 1], radius, dx, dy)
                gain += w * mass
                observed += mass
        for i in range(nt):
            seen[touched[i]] = False
        out[c, 0] = gain
        out[c, 1] = observed
    return out


# -- fused rollout (planner.rollout) -----------------------------------------------------------

@numba.njit(cache=True)  # type: ignore[untyped-decorator,unused-ignore]
def advance(x: float, y: float, h: float, k: float, ds: float) -> tuple[float, float, float]:
    """Constant curvature ``k`` for arclength ``ds`` (chord form, as ``planner.dubins``)."""
    half = 0.5 * k * ds
    ratio = math.sin(half) / half if half != 0.0 else 1.0
    chord = ds * ratio
    mid = h + half
    return x + chord * math.cos(mid), y + chord * math.sin(mid), mid + half


@numba.njit(cache=True)  # type: ignore[untyped-decorator,unused-ignore]
def wrap_rad(a: float) -> float:
    """``(-pi, pi]``, the formula of ``planner.dubins.wrap_angle_rad``."""
    two_pi = 2.0 * math.pi
    m = (math.pi - a) % two_pi
    w = math.pi - m
    return w + two_pi if w <= -math.pi else w


@numba.njit(cache=True)  # type: ignore[untyped-decorator,unused-ignore]
def fill_steps(
    lead: Any, trig: Any, slot: Any, az: Any, lo: int, hi: int, px: Any, py: Any, ph: Any, ps: Any, pk: Any,
    last: int, total_len: float, cnt: int, step: float, psi_from: float, psi_to: float, rate: float,
    dt: float, d: float,
) -> None:
    """Leader pose (and the cosine and sine of its heading), azimuth and both slots of steps ``lo .. hi - 1``."""
    a_prev = math.nan
    lx = 0.0
    ly = 0.0
    for k in range(lo, hi):
        s = min(k, cnt - 1) * step
        s = min(max(s, 0.0), total_len)
        piece = (1 if s >= ps[1] else 0) + (1 if s >= ps[2] else 0)
        piece = min(piece, last)
        x, y, h = advance(px[piece], py[piece], ph[piece], pk[piece], s - ps[piece])
        h = wrap_rad(h)
        beyond = max(k - (cnt - 1), 0) * step
        x += beyond * math.cos(h)
        y += beyond * math.sin(h)
        lead[k, 0] = x
        lead[k, 1] = y
        lead[k, 2] = h
        lim = rate * (k * dt)
        a = (psi_from + min(max(psi_to - psi_from, -lim), lim)) * _DEG
        az[k] = a
        c = math.cos(h)
        sn = math.sin(h)
        trig[k, 0] = c
        trig[k, 1] = sn
        if a != a_prev:  # constant once the ramp is done
            lx = -d * math.cos(a)
            ly = d * math.sin(a)
            a_prev = a
        slot[k, 0, 0] = x + c * lx - sn * 1.0 * ly
        slot[k, 0, 1] = y + sn * lx + c * 1.0 * ly
        slot[k, 1, 0] = x + c * lx - sn * -1.0 * ly
        slot[k, 1, 1] = y + sn * lx + c * -1.0 * ly


@numba.njit(cache=True)  # type: ignore[untyped-decorator,unused-ignore]
def rollout_kernel(
    start: Any, kap: Any, lengths: Any, count: Any, n_total: int, n_esc: int, step: float,
    psi_from: float, psi_to: Any, rate: float, dt: float,
    init: Any, fp: Any, substeps: int, preview: int,
    raster: Any, cp: Any,
    values: Any, dx: float, dy: float, horizon: int, radius: float,
    do_et: bool, early_exit: bool, store: bool,
    out_leader: Any, out_followers: Any, out_az: Any,
) -> Any:
    n = count.shape[0]
    vmin, vmax, amax, rmin, kp, kr, kchi, tau_v, dist = fp[0], fp[1], fp[2], fp[3], fp[4], fp[5], fp[6], fp[7], fp[8]
    res, width, height, d, dtol, azlo, azhi, minsep, rs = cp[0], cp[1], cp[2], cp[3], cp[4], cp[5], cp[6], cp[7], cp[8]
    rows, cols = values.shape
    seen = np.zeros(rows * cols, dtype=np.bool_)
    touched = np.empty(rows * cols, dtype=np.int64)  # each point is marked once per candidate
    lead = np.empty((n_total, 3))
    trig = np.empty((n_total, 2))
    slot = np.empty((n_total, 2, 2))
    az = np.empty(n_total)
    px = np.empty(3)
    py = np.empty(3)
    ph = np.empty(3)
    ps = np.empty(3)
    fs = np.empty((2, 4))
    bad = np.zeros(n, dtype=np.bool_)
    bw = np.zeros(n)
    gain = np.zeros(n)
    observed = np.zeros(n)
    end = np.empty((n, 3))
    for c in range(n):
        # piece starts of the Dubins path (as planner.dubins._piece_starts)
        px[0] = start[0]
        py[0] = start[1]
        ph[0] = start[2]
        ps[0] = 0.0
        for j in range(1, 3):
            px[j], py[j], ph[j] = advance(px[j - 1], py[j - 1], ph[j - 1], kap[c, j - 1], lengths[c, j - 1])
            ps[j] = ps[j - 1] + lengths[c, j - 1]
        last = 2 if lengths[c, 2] > 0.0 else (1 if lengths[c, 1] > 0.0 else 0)
        total_len = lengths[c, 0] + lengths[c, 1] + lengths[c, 2]
        pk = kap[c]
        cnt = count[c]
        sim_count = min(cnt + n_esc, n_total)
        cost_count = min(cnt, horizon)
        filled = n_total if store else min(preview + 2, n_total)
        fill_steps(lead, trig, slot, az, 0, filled, px, py, ph, ps, pk, last, total_len, cnt, step, psi_from,
                   psi_to[c], rate, dt, d)
        for f in range(2):
            for q in range(4):
                fs[f, q] = init[f, q]
        nt = 0
        g = 0.0
        obs = 0.0
        b = 0.0
        for t in range(sim_count):
            step_bad, step_bw = check_step(
                lead[t, 0], lead[t, 1], trig[t, 0], trig[t, 1], fs[0, 0], fs[0, 1], fs[1, 0], fs[1, 1], not bad[c],
                raster, res, width, height, d, dtol, azlo, azhi, minsep, rs,
            )
            if step_bad:
                bad[c] = True
                if early_exit:
                    break
            if t < cost_count:
                b += step_bw
                if do_et:
                    w = float(horizon - t)
                    nt, m = observe_disk(values, seen, touched, nt, lead[t, 0], lead[t, 1], radius, dx, dy)
                    g += w * m
                    obs += m
                    for f in range(2):
                        nt, m = observe_disk(values, seen, touched, nt, fs[f, 0], fs[f, 1], radius, dx, dy)
                        g += w * m
                        obs += m
            if store:
                for f in range(2):
                    for q in range(4):
                        out_followers[c, f, t, q] = fs[f, q]
            if t + 1 < sim_count:
                tp = min(t + preview, n_total - 1)
                need = max(tp, t + 1) + 1  # steps that must be filled
                if need > filled:
                    hi = min(need + 16, n_total)
                    fill_steps(lead, trig, slot, az, filled, hi, px, py, ph, ps, pk, last, total_len, cnt, step,
                               psi_from, psi_to[c], rate, dt, d)
                    filled = hi
                for f in range(2):
                    fs[f, 0], fs[f, 1], fs[f, 2], fs[f, 3] = follower_output_step(
                        fs[f, 0], fs[f, 1], fs[f, 2], fs[f, 3],
                        slot[t, f, 0], slot[t, f, 1], slot[t + 1, f, 0], slot[t + 1, f, 1],
                        slot[tp, f, 0], slot[tp, f, 1], tp - t,
                        lead[t, 0], lead[t, 1], lead[t + 1, 0], lead[t + 1, 1],
                        dt, substeps, vmin, vmax, amax, rmin, kp, kr, kchi, tau_v, dist,
                    )
        for i in range(nt):
            seen[touched[i]] = False
        bw[c] = b
        gain[c] = g
        observed[c] = obs
        e = max(cnt - 1, 0)
        for q in range(3):
            end[c, q] = math.nan if (early_exit and bad[c]) else lead[e, q]
        if store:
            for t in range(n_total):
                for q in range(3):
                    out_leader[c, t, q] = lead[t, q]
                out_az[c, t] = az[t]
            for t in range(sim_count, n_total):  # followers hold their last state
                for f in range(2):
                    for q in range(4):
                        out_followers[c, f, t, q] = fs[f, q]
    return bad, bw, gain, observed, end
