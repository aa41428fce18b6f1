"""The figures of a flown run: the arrays behind them (:func:`figure_data`) and the PNGs (:func:`draw_run_figures`).

Split in two so that what a figure shows can be checked without reading pixels: the run writes
``figure_data.npz`` next to its PNGs, and ``mts-gcs replay RUN_DIR`` recomputes the same arrays
from the ``.tlog`` files alone (:mod:`gcs.study.replay`) and draws them again.  Both call
:func:`figure_data` with tracks gated by the same :class:`~gcs.link.telemetry.PositionFilter`.

One time base: **mission time since AUTO** (the leader's own seconds after the search window's
start, which is when ``AUTO`` was engaged), in both the flown and the planned curves (a plan's
time 0 is the formation's state at AUTO).  Vehicles are paired on the ``.tlog`` wall stamp of each
report (``rx_unix_s``), which the run and its replay both have.  Segments are numbered from 0 in
every figure, as in ``plan.json``, ``segments/segment_K.json`` and the logs (one convention).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gcs.search.tracks import VehicleTrack
from planner.belief import BeliefGrid
from planner.cost import remaining_mass_curve
from planner.formation import formation_metrics
from planner.scenario import Scenario
from planner.search import VEHICLES

__all__ = ["DISTANCE_BAND", "draw_run_figures", "figure_data", "load_figure_data", "save_figure_data"]

FloatArray = NDArray[np.float64]
#: The paper's formation-keeping bound: distance error within +-10 % of d_LF (as in the plan figures).
DISTANCE_BAND = 0.10
_STAMP_RESOLUTION_S = 1e-6  # .tlog records carry whole microseconds
_LABELS = {"leader": "leader", "follower_1": "follower 1 (left)", "follower_2": "follower 2 (right)"}


def _resample(track: VehicleTrack, grid: FloatArray, rate: float, max_gap_s: float) -> FloatArray:
    """``(T, 3)`` x, y, heading of ``track`` at the unix instants ``grid`` (NaN across gaps and jumps)."""
    rx = np.asarray(track.rx_unix_s, dtype=np.float64)
    if rx.size < 2:
        return np.full((grid.size, 3), np.nan)
    x, y = np.asarray(track.x_m), np.asarray(track.y_m)
    h = np.unwrap(np.asarray(track.heading_rad))
    res = np.stack([np.interp(grid, rx, x), np.interp(grid, rx, y), np.interp(grid, rx, h)], axis=1)
    k = np.clip(np.searchsorted(rx, grid), 1, len(rx) - 1)
    gap = np.minimum(np.abs(grid - rx[k - 1]), np.abs(rx[k] - grid)) * rate
    broken = ~np.asarray(track.joined, dtype=bool)[k] & (grid > rx[k - 1]) & (grid < rx[k])
    # outside the track: unknown; within the tlog's 1 us stamp resolution of its ends it is the end itself
    # (a replay from the tlogs must give what the run drew, whose stamps were not yet rounded)
    outside = (grid < rx[0] - _STAMP_RESOLUTION_S) | (grid > rx[-1] + _STAMP_RESOLUTION_S)
    res[(gap > max_gap_s) | broken | outside] = np.nan
    return res


def figure_data(
    scenario: Scenario,
    planned: Sequence[Mapping[str, FloatArray]],
    tracks: Mapping[str, VehicleTrack],
    window_unix_s: Sequence[float] | None,
    detection: Mapping[str, Any] | None,
    segment_starts_s: Sequence[float] = (),
    max_gap_s: float = 3.0,
) -> dict[str, FloatArray]:
    """Every array the run figures draw, keyed ``figure.what`` (``formation.t_s``, ``tracks.leader.flown``...).

    Parameters
    ----------
    planned
        Per planned segment, the trajectories ``(T, 5)`` per vehicle; rounded here to the millimetre
        of ``segments/segment_K.json`` so that a replay from those files gets the same arrays.
    tracks
        Accepted position reports per vehicle (the run's, or rebuilt from the tlogs).
    window_unix_s
        The search window (AUTO to the end) on the tlog's wall clock (``summary.json``'s
        ``time_base.window_unix_s``); ``None``: no formation or flown-mass curves.
    """
    out: dict[str, FloatArray] = {}
    for name in VEHICLES:
        tr = tracks[name]
        out[f"tracks.{name}.flown"] = np.column_stack([tr.x_m, tr.y_m]).reshape(-1, 2).astype(np.float64)
        parts = [np.round(np.asarray(seg[name], dtype=np.float64), 3)[:, 1:3] for seg in planned]
        out[f"tracks.{name}.planned"] = (np.concatenate([np.vstack([p, [[np.nan, np.nan]]]) for p in parts])
                                         if parts else np.empty((0, 2)))
    out["formation.segment_starts_s"] = np.asarray(segment_starts_s, dtype=np.float64)
    belief0 = BeliefGrid.from_scenario(scenario)
    rs = scenario.uav.sensor_radius_m
    if planned:
        trajs = {n: np.concatenate([np.round(np.asarray(seg[n], dtype=np.float64), 3) if i == 0
                                    else np.round(np.asarray(seg[n], dtype=np.float64), 3)[1:]
                                    for i, seg in enumerate(planned)]) for n in VEHICLES}
        pos = np.stack([trajs[n][:, 1:3] for n in VEHICLES])
        pred = remaining_mass_curve(belief0.values, belief0.spacing_m, pos, rs)
        out["mass.predicted"] = pred
        out["mass.predicted_t_s"] = trajs["leader"][:, 0] - trajs["leader"][0, 0]
    lead = tracks["leader"]
    rx = np.asarray(lead.rx_unix_s, dtype=np.float64)
    if window_unix_s is not None and rx.size >= 2:
        lo, hi = float(window_unix_s[0]), float(window_unix_s[1])
        ts = np.asarray(lead.t_s, dtype=np.float64)
        dv = float(np.interp(hi, rx, ts) - np.interp(lo, rx, ts))
        rate = dv / (hi - lo) if hi > lo and dv > 0 else 1.0
        grid = np.arange(lo, hi + 0.5 / rate, 1.0 / rate)  # one leader second apart, AUTO first
        res = {n: _resample(tracks[n], grid, rate, max_gap_s) for n in VEHICLES}
        t = np.interp(grid, rx, ts) - float(np.interp(lo, rx, ts))
        m = formation_metrics(res["leader"], np.stack([res["follower_1"], res["follower_2"]]),
                              scenario.formation_distance_m)
        out["formation.t_s"] = t
        out["formation.distance_error_m"] = np.asarray(m.distance_error_m, dtype=np.float64)
        out["formation.azimuth_deg"] = np.asarray(m.azimuth_deg, dtype=np.float64)
        out["formation.separation_m"] = np.asarray(m.follower_separation_m, dtype=np.float64)
        pos = np.stack([res[n][:, :2] for n in VEHICLES])
        out["mass.flown"] = remaining_mass_curve(belief0.values, belief0.spacing_m,
                                                 np.where(np.isfinite(pos), pos, -1e9), rs)
        out["mass.flown_t_s"] = t
    if detection:
        out["detection.position_m"] = np.asarray(detection["position_m"], dtype=np.float64)
        after = detection.get("search_time_s")
        out["detection.t_s"] = np.asarray([np.nan if after is None else after], dtype=np.float64)
    return out


def save_figure_data(data: Mapping[str, FloatArray], path: Path) -> Path:
    """``figure_data.npz``: the arrays behind the PNGs (``np.load`` gives them back by key)."""
    import io

    from gcs.files.atomic import atomic_write_bytes

    buf = io.BytesIO()
    np.savez_compressed(buf, **{k: np.asarray(v) for k, v in data.items()})
    atomic_write_bytes(path, buf.getvalue())
    return path


def load_figure_data(path: Path) -> dict[str, FloatArray]:
    with np.load(path) as z:
        return {k: np.asarray(z[k]) for k in z.files}


def draw_run_figures(scenario: Scenario, data: Mapping[str, FloatArray], out_dir: Path,
                     found: bool) -> list[Path]:
    """``tracks.png``, ``formation_telemetry.png`` (when flown) and ``mass.png`` from :func:`figure_data`."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Polygon as MplPolygon

    from gcs.study.figures import VEHICLE_COLOURS as colours
    from gcs.study.figures import save_figure
    from planner.obstacles import ObstacleField

    sc = scenario
    paths: list[Path] = []
    belief0 = BeliefGrid.from_scenario(sc)
    fig, ax = plt.subplots(figsize=(8.5, 7))
    im = ax.imshow(belief0.cells(), origin="lower", extent=(0, sc.area.width_m, 0, sc.area.height_m),
                   cmap="viridis")
    fig.colorbar(im, ax=ax, fraction=0.046, pad=0.04, label="prior probability per cell")
    rs = sc.uav.sensor_radius_m
    field = ObstacleField.build([ob.polygon_m for ob in sc.obstacles], rs, sc.area.width_m, sc.area.height_m)
    for i, g in enumerate(field.grown):
        ax.add_patch(MplPolygon(np.asarray(g.exterior.coords), closed=True, fill=False, hatch="//",
                                edgecolor="white", lw=0.8,
                                label=f"confidence area (obstacle + Rs = {rs:g} m)" if i == 0 else None))
    for i, ob in enumerate(sc.obstacles):
        ax.add_patch(MplPolygon(np.asarray(ob.polygon_m), closed=True, color="black",
                                label="obstacle" if i == 0 else None))
    for name in VEHICLES:
        pl = data[f"tracks.{name}.planned"]
        if len(pl):
            ax.plot(pl[:, 0], pl[:, 1], "--", color=colours[name], lw=1.2, alpha=0.95,
                    label=f"{_LABELS[name]} planned")
    for name in VEHICLES:
        fl = data[f"tracks.{name}.flown"]
        if len(fl):
            ax.plot(fl[:, 0], fl[:, 1], "-", color=colours[name], lw=1.8, label=f"{_LABELS[name]} flown")
    ax.plot(sc.start.x_m, sc.start.y_m, "o", color="white", mec="k", ms=8, label="leader start")
    if sc.target is not None:
        ax.plot(sc.target.x_m, sc.target.y_m, "*", color="yellow", ms=16, mec="k", label="hidden target")
    if "detection.position_m" in data:
        px, py = data["detection.position_m"]
        ax.plot(px, py, "X", color="magenta", ms=12, mec="k", label="detection")
    ax.set_xlim(0, sc.area.width_m)
    ax.set_ylim(0, sc.area.height_m)
    ax.set_xlabel("x east [m]")
    ax.set_ylabel("y north [m]")
    ax.set_title(f"{sc.name}: flown and planned tracks ({'target found' if found else 'target not found'})")
    ax.legend(loc="upper left", fontsize=7, framealpha=0.85)
    paths.append(save_figure(fig, out_dir / "tracks.png"))

    starts = data.get("formation.segment_starts_s", np.empty(0))
    det_t = float(data["detection.t_s"][0]) if "detection.t_s" in data else float("nan")

    t_end = float(data["formation.t_s"][-1]) if data.get("formation.t_s", np.empty(0)).size else None

    def marks(a: Any, legend: bool, numbers: bool = False, until: float | None = None) -> None:
        for k, s in enumerate(starts):
            if until is not None and s > until:
                break
            a.axvline(s, color="0.55", lw=0.6, ls=":",
                      label="segment starts (numbered from 0)" if legend and k == 0 else None)
            if numbers:
                a.text(s, 1.0, f" {k}", transform=a.get_xaxis_transform(), fontsize=7, color="0.35",
                       va="bottom", ha="left")
        if np.isfinite(det_t):
            a.axvline(det_t, color="magenta", lw=1.2, label="detection" if legend else None)

    if "formation.t_s" in data:
        t = data["formation.t_s"]
        d = sc.formation_distance_m
        fig, axs = plt.subplots(3, 1, figsize=(9, 8.5), sharex=True)
        axs[0].axhspan(-DISTANCE_BAND * d, DISTANCE_BAND * d, color="0.88",
                       label=f"+-{100 * DISTANCE_BAND:.0f} % of d_LF (paper's bound)")
        axs[1].axhspan(sc.formation.azimuth_min_deg, sc.formation.azimuth_max_deg, color="0.88",
                       label=f"azimuth bounds {sc.formation.azimuth_min_deg:g}-{sc.formation.azimuth_max_deg:g} deg")
        for i, name in enumerate(("follower_1", "follower_2")):
            axs[0].plot(t, data["formation.distance_error_m"][i], color=colours[name], lw=1, label=_LABELS[name])
            axs[1].plot(t, data["formation.azimuth_deg"][i], color=colours[name], lw=1, label=_LABELS[name])
        axs[2].plot(t, data["formation.separation_m"], color="k", lw=1, label="follower separation")
        axs[2].axhline(2 * rs, color="r", ls="--", label=f"2 Rs = {2 * rs:g} m (Eq. 17)")
        axs[0].set_ylabel("distance error\n|p_F - p_L| - d_LF [m]")
        axs[1].set_ylabel("azimuth [deg]")
        axs[2].set_ylabel("follower separation [m]")
        axs[2].set_xlabel("mission time since AUTO [s] (leader's clock)")
        for k, a in enumerate(axs):
            marks(a, k == 0, numbers=k == 0, until=t_end)
            right = max(float(t[-1]) if t.size else 1.0, det_t if np.isfinite(det_t) else 0.0, 1.0)
            a.set_xlim(0, 1.02 * right)
            a.legend(fontsize=7, loc="best", framealpha=0.85)
            a.grid(alpha=0.3)
        axs[0].set_title(f"{sc.name}: formation from telemetry (GLOBAL_POSITION_INT), d_LF = {d:g} m", pad=14)
        paths.append(save_figure(fig, out_dir / "formation_telemetry.png"))

    fig, ax = plt.subplots(figsize=(8.5, 4.2))
    if "mass.predicted" in data:
        ax.plot(data["mass.predicted_t_s"], data["mass.predicted"], "--", label="predicted by the plans")
    if "mass.flown" in data:
        ax.plot(data["mass.flown_t_s"], data["mass.flown"], "-", label="flown (telemetry)")
    marks(ax, True, numbers=True)
    ax.set_xlabel("mission time since AUTO [s]")
    ax.set_ylabel("remaining probability mass")
    ax.set_ylim(bottom=0)
    ax.set_title(f"{sc.name}: remaining probability mass, predicted vs flown", pad=14)
    ax.grid(alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=8)
    else:
        ax.text(0.5, 0.5, "no plan and no telemetry: nothing to draw", transform=ax.transAxes, ha="center")
    paths.append(save_figure(fig, out_dir / "mass.png"))
    return paths
