"""PNG figures of a planned mission, after Figs. 5-8 of the paper.

Only reads a :class:`~planner.search.MissionPlan`; every figure is rendered
with matplotlib's Agg backend (no display needed) into memory and written
atomically (:func:`gcs.files.atomic.atomic_write_bytes`: temporary file in the same
folder, then :func:`os.replace`), so a reader never sees half a PNG.

Figures written by :func:`write_plan_figures`:

``paths.png``
    Trajectories of the leader and both followers over the initial belief
    (left) and the final belief (right), with obstacles (black), their grown
    confidence areas (hatched), numbered segment waypoints, the start, the
    target and the detection point.
``formation.png``
    Formation metrics over the whole mission (Fig. 6 b-d): lateral offsets and
    swath, distance error with the +-10 % band, azimuth with its band,
    elevation, follower speeds.
``cost_boxplot.png``
    ``J`` of every evaluated candidate per segment (Fig. 6e).
``convergence.png``
    Best ``J`` per iteration, one line per segment (Fig. 6f).
``mass.png``
    Remaining probability mass over time.

The two optimiser figures are skipped when the plan has no optimiser history
(a lawnmower plan).

Examples
--------
>>> import tempfile, pathlib, numpy as np
>>> from planner.scenario import Scenario, minimal_scenario_dict
>>> from planner.search import plan_mission
>>> d = minimal_scenario_dict()
>>> d["stop"] = {"mode": "segments", "segments": 1}
>>> d["acor"] = {"archive_size": 10, "new_solutions": 5, "iterations": 2}
>>> plan = plan_mission(Scenario.model_validate(d), "acor", np.random.default_rng(1))
>>> [p.name for p in write_plan_figures(plan, pathlib.Path(tempfile.mkdtemp()))]
['paths.png', 'formation.png', 'cost_boxplot.png', 'convergence.png', 'mass.png']
"""

from __future__ import annotations

import io
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.axes import Axes  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.patches import Polygon as MplPolygon  # noqa: E402
from numpy.typing import NDArray  # noqa: E402

from gcs.files.atomic import atomic_write_bytes  # noqa: E402
from planner.belief import BeliefGrid  # noqa: E402
from planner.formation import formation_metrics  # noqa: E402
from planner.search import VEHICLES, MissionPlan  # noqa: E402

__all__ = [
    "VEHICLE_COLOURS",
    "convergence_figure",
    "cost_boxplot_figure",
    "formation_figure",
    "mass_figure",
    "paths_figure",
    "save_figure",
    "write_plan_figures",
]

FloatArray = NDArray[np.float64]

VEHICLE_COLOURS: dict[str, str] = {"leader": "tab:red", "follower_1": "tab:blue", "follower_2": "tab:green"}
_LABELS = {"leader": "leader", "follower_1": "follower 1 (left)", "follower_2": "follower 2 (right)"}
_DPI = 110


def save_figure(fig: Figure, path: Path) -> Path:
    """Render ``fig`` as PNG and write it atomically to ``path``; the figure is closed.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        The figure to save.
    path : pathlib.Path
        Destination; its folder must exist.

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    buf = io.BytesIO()
    try:
        fig.savefig(buf, format="png", dpi=_DPI)
    finally:
        plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())
    return path


def write_plan_figures(plan: MissionPlan, out_dir: Path) -> list[Path]:
    """Write the mission figures of ``plan`` into ``out_dir`` (created if missing).

    Parameters
    ----------
    plan : MissionPlan
        A planned mission (ACO_R, PSO or lawnmower).
    out_dir : pathlib.Path
        Output folder.

    Returns
    -------
    list of pathlib.Path
        The PNG files written, in the order ``paths, formation, cost_boxplot,
        convergence, mass``; the optimiser figures are missing when the plan has
        no per-iteration history, and ``formation`` and ``mass`` when it has no
        trajectory rows at all (no feasible first segment: ``paths.png`` then
        shows the belief, the obstacles and the start only).

    Raises
    ------
    ValueError
        If a trajectory is not a ``(T, 5)`` array or ``out_dir`` is an existing file.
    """
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise ValueError(f"out_dir: expected a folder, got the existing file {out_dir}")
    for name in VEHICLES:
        tr = plan.trajectories.get(name)
        if tr is None or tr.ndim != 2 or tr.shape[1] < 5:
            raise ValueError(f"plan.trajectories[{name!r}]: expected a (T, 5) array")
    flown = plan.trajectories["leader"].shape[0] > 0
    out_dir.mkdir(parents=True, exist_ok=True)
    written = [save_figure(paths_figure(plan), out_dir / "paths.png")]
    if flown:
        written.append(save_figure(formation_figure(plan), out_dir / "formation.png"))
    if _has_candidate_costs(plan):
        written.append(save_figure(cost_boxplot_figure(plan), out_dir / "cost_boxplot.png"))
    if any(len(s.best_J_per_iteration) > 0 for s in plan.segments):
        written.append(save_figure(convergence_figure(plan), out_dir / "convergence.png"))
    if flown:
        written.append(save_figure(mass_figure(plan), out_dir / "mass.png"))
    return written


# -- paths.png ----------------------------------------------------------------------


def _draw_belief(ax: Axes, belief: BeliefGrid, vmax: float, title: str) -> None:
    cells = belief.cells()
    im = ax.imshow(
        cells, origin="lower", extent=(0.0, belief.width_m, 0.0, belief.height_m),
        cmap="viridis", vmin=0.0, vmax=vmax if vmax > 0 else None, interpolation="nearest",
    )
    ax.figure.colorbar(im, ax=ax, fraction=0.046, pad=0.04, label="belief per cell")
    ax.set_title(title)
    ax.set_xlabel("x east [m]")
    ax.set_ylabel("y north [m]")
    ax.set_xlim(0.0, belief.width_m)
    ax.set_ylim(0.0, belief.height_m)
    ax.set_aspect("equal")


def _draw_obstacles(ax: Axes, plan: MissionPlan) -> None:
    for i, ring in enumerate(plan.grown_obstacles_m):
        if len(ring) >= 3:
            ax.add_patch(MplPolygon(
                np.asarray(ring, dtype=np.float64), closed=True, fill=False, edgecolor="black",
                hatch="//", linewidth=0.8, label="confidence area (grown by Rs)" if i == 0 else None,
            ))
    for i, ob in enumerate(plan.scenario.obstacles):
        ax.add_patch(MplPolygon(
            np.asarray(ob.polygon_m, dtype=np.float64), closed=True, facecolor="black", edgecolor="black",
            label="obstacle" if i == 0 else None,
        ))


def _draw_tracks(ax: Axes, plan: MissionPlan, annotate: bool) -> None:
    for name in VEHICLES:
        tr = plan.trajectories[name]
        ax.plot(tr[:, 1], tr[:, 2], color=VEHICLE_COLOURS[name], linewidth=1.4, label=_LABELS[name])
    st = plan.scenario.start
    ax.plot(st.x_m, st.y_m, marker="o", color="white", markeredgecolor="black", markersize=8,
            linestyle="none", label="start")
    if plan.segments:
        wp = np.array([s.waypoint_m for s in plan.segments], dtype=np.float64)
        ax.plot(wp[:, 0], wp[:, 1], marker="s", color="orange", markeredgecolor="black", markersize=6,
                linestyle="none", label="segment waypoints")
        if annotate:
            for s in plan.segments:
                ax.annotate(str(s.index), s.waypoint_m, textcoords="offset points", xytext=(5, 5),
                            color="white", fontsize=9, fontweight="bold")
    if plan.scenario.target is not None:
        tg = plan.scenario.target
        ax.plot(tg.x_m, tg.y_m, marker="*", color="yellow", markeredgecolor="black", markersize=14,
                linestyle="none", label="target")
    if plan.detection is not None:
        px, py = plan.detection.position_m
        ax.plot(px, py, marker="X", color="magenta", markeredgecolor="black", markersize=10,
                linestyle="none", label=f"detection ({plan.detection.vehicle}, t={plan.detection.t_s:.0f} s)")


def paths_figure(plan: MissionPlan) -> Figure:
    """Trajectories over the initial belief (left) and the final belief (right) (Figs. 5, 7)."""
    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(15, 6.8), layout="constrained")
    vmax = float(plan.initial_belief.cells().max())
    _draw_belief(ax0, plan.initial_belief, vmax, f"{plan.scenario.name}: paths over the initial belief")
    _draw_obstacles(ax0, plan)
    _draw_tracks(ax0, plan, annotate=True)
    mass = plan.final_belief.mass
    _draw_belief(ax1, plan.final_belief, vmax, f"final belief (remaining mass {mass:.3f})")
    _draw_obstacles(ax1, plan)
    _draw_tracks(ax1, plan, annotate=False)
    handles, labels = ax0.get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=5, fontsize=8)
    duration = f"{plan.duration_s:.0f} s" if plan.trajectories["leader"].shape[0] else "0 s"
    reason = f" ({plan.stop_reason})" if plan.stop_reason else ""
    fig.suptitle(f"{plan.optimizer} plan, {len(plan.segments)} segments{reason}, "
                 f"ET = {plan.mission_et_s:.1f} s, duration {duration}")
    return fig


# -- formation.png ------------------------------------------------------------------


def _segment_lines(ax: Axes, plan: MissionPlan, legend: bool = False, numbers: bool = False) -> None:
    """Dotted lines at every segment start, numbered from 0 (as in plan.json, the files and the logs)."""
    for k, s in enumerate(plan.segments):
        ax.axvline(s.t_start_s, color="grey", linestyle=":", linewidth=0.8,
                   label="segment starts (numbered from 0)" if legend and k == 0 else None)
        if numbers:
            ax.text(s.t_start_s, 1.0, f" {s.index}", transform=ax.get_xaxis_transform(), fontsize=7,
                    color="0.35", va="bottom", ha="left")


def formation_figure(plan: MissionPlan) -> Figure:
    """Formation metrics over time (Fig. 6 b-d) plus follower speeds."""
    lead = plan.trajectories["leader"]
    fol = np.stack([plan.trajectories["follower_1"], plan.trajectories["follower_2"]])
    t = lead[:, 0]
    d = plan.scenario.formation_distance_m
    rs = plan.scenario.uav.sensor_radius_m
    fm = plan.scenario.formation
    m = formation_metrics(lead[:, 1:4], fol[:, :, 1:4], d)
    rel = fol[:, :, 1:3] - lead[None, :, 1:3]
    lateral = -rel[..., 0] * np.sin(lead[:, 3]) + rel[..., 1] * np.cos(lead[:, 3])  # (2, T), + = left
    swath = np.maximum(lateral[0], 0.0) - np.minimum(lateral[1], 0.0) + 2.0 * rs

    fig, axes = plt.subplots(5, 1, figsize=(10, 13), sharex=True, layout="constrained")
    names = ("follower_1", "follower_2")
    ax = axes[0]
    for k, name in enumerate(names):
        ax.plot(t, lateral[k], color=VEHICLE_COLOURS[name], label=f"{_LABELS[name]} lateral offset")
    ax.plot(t, swath, color="black", linestyle="--", label="swath (offsets + 2 Rs)")
    ax.set_ylabel("lateral offset [m]")
    ax.set_title("(a) lateral offsets in the leader frame and sensor swath", pad=12)

    ax = axes[1]
    ax.axhspan(-0.1 * d, 0.1 * d, color="tab:grey", alpha=0.2, label="+-10 % of d_LF")
    for k, name in enumerate(names):
        ax.plot(t, m.distance_error_m[k], color=VEHICLE_COLOURS[name], label=_LABELS[name])
    ax.set_ylabel("d - d_LF [m]")
    ax.set_title(f"(b) distance error |p_F - p_L| - d_LF (d_LF = {d:.0f} m; the paper's +-10 % bound)")

    ax = axes[2]
    ax.axhspan(fm.azimuth_min_deg, fm.azimuth_max_deg, color="tab:grey", alpha=0.2,
               label=f"[{fm.azimuth_min_deg:g}, {fm.azimuth_max_deg:g}] deg")
    for k, name in enumerate(names):
        ax.plot(t, m.azimuth_deg[k], color=VEHICLE_COLOURS[name], label=_LABELS[name])
    ax.set_ylabel("psi [deg]")
    ax.set_title("(c) azimuth")

    ax = axes[3]
    for k, name in enumerate(names):
        ax.plot(t, m.elevation_deg[k], color=VEHICLE_COLOURS[name], label=_LABELS[name])
    ax.set_ylim(-5.0, 5.0)
    ax.set_ylabel("theta [deg]")
    ax.set_title("(d) elevation (planar model: 0)")

    ax = axes[4]
    vmin, vmax = plan.scenario.uav.speed_range_m_s
    ax.axhspan(vmin, vmax, color="tab:grey", alpha=0.15, label="follower speed range")
    ax.axhline(plan.scenario.uav.speed_m_s, color=VEHICLE_COLOURS["leader"], linestyle="--",
               label="leader speed V")
    for name in names:
        ax.plot(t, plan.trajectories[name][:, 4], color=VEHICLE_COLOURS[name], label=_LABELS[name])
    ax.set_ylabel("speed [m/s]")
    ax.set_xlabel("mission time since AUTO [s] (plan time)")
    ax.set_title("(e) follower speeds")
    for k, ax in enumerate(axes):
        _segment_lines(ax, plan, legend=k == 1, numbers=k == 0)
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper right", fontsize=7)
    fig.suptitle(f"{plan.scenario.name}: {plan.optimizer} plan, formation over {len(plan.segments)} segments")
    return fig


# -- optimiser figures ---------------------------------------------------------------


def _segment_costs(plan: MissionPlan) -> list[FloatArray]:
    out: list[FloatArray] = []
    for s in plan.segments:
        parts = [np.asarray(a, dtype=np.float64).ravel() for a in s.J_per_iteration]
        j = np.concatenate(parts) if parts else np.empty(0)
        out.append(j[np.isfinite(j)])
    return out


def _has_candidate_costs(plan: MissionPlan) -> bool:
    return any(j.size > 0 for j in _segment_costs(plan))


def cost_boxplot_figure(plan: MissionPlan) -> Figure:
    """``J`` of all feasible evaluated candidates per segment (Fig. 6e), as the excess over the chosen ``J``.

    Most candidates of a converged archive sit on the chosen one, so plain ``J`` boxes collapse to
    a line at any scale that also shows the segments' different ``J``; the excess ``J - J_chosen``
    on a symmetric-log axis shows each segment's spread (box: quartiles, whiskers: 5-95 %).
    """
    costs = _segment_costs(plan)
    fig, ax = plt.subplots(figsize=(max(6.0, 1.1 * len(costs) + 3.0), 5), layout="constrained")
    chosen = [s.J for s in plan.segments]
    excess = [c - j if np.isfinite(j) else c for c, j in zip(costs, chosen, strict=True)]
    ax.boxplot(excess, whis=(5, 95), showfliers=True, flierprops={"markersize": 2, "alpha": 0.4},
               medianprops={"color": "tab:orange"})
    ax.set_xticks(range(1, len(costs) + 1), [f"{s.index}\nn={c.size}" for s, c in zip(plan.segments, costs,
                                                                                           strict=True)])
    ax.plot([], [], color="tab:orange", label="median")
    ax.axhline(0.0, color="tab:red", linestyle="--", linewidth=0.9, label="chosen segment (J_chosen)")
    ax.set_yscale("symlog", linthresh=0.1)
    lowest = min((float(e.min()) for e in excess if e.size), default=0.0)
    ax.set_ylim(bottom=min(-0.02, 1.2 * lowest))  # nothing below the chosen one but a relaxed re-plan's
    ax.set_xlabel("segment (numbered from 0), n = feasible candidates evaluated")
    ax.set_ylabel("J - J_chosen [s] (symmetric log)")
    ax.set_title(f"{plan.scenario.name}: {plan.optimizer}, J of every feasible candidate ({sum(c.size for c in costs)} "
                 "in all) above the chosen one")
    ax.grid(True, axis="y", alpha=0.3)
    ax.legend(fontsize=8)
    return fig


def convergence_figure(plan: MissionPlan) -> Figure:
    """Best ``J`` per iteration for every segment (Fig. 6f).

    Left: the gain, best ``J`` minus the segment's final best, in seconds (segments' own ``J`` differ by
    far more than their gains, which a plain ``J`` axis hides); right: the relative excess
    ``J_i / J_final - 1`` on a log scale, down to 1e-6, below which a segment counts as converged.
    """
    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(13, 5), layout="constrained")
    cmap = plt.get_cmap("viridis")
    n = max(len(plan.segments), 1)
    floor = 1e-6
    for s in plan.segments:
        h = np.asarray(s.best_J_per_iteration, dtype=np.float64)
        if h.size == 0:
            continue
        colour = cmap(s.index / max(n - 1, 1))
        it = np.arange(h.size)
        final = h[-1]
        ax0.plot(it, h - final, marker=".", color=colour,
                 label=f"segment {s.index}: J {h[0]:.1f} -> {final:.1f} s (conv. it {s.converged_iteration})")
        if np.isfinite(final) and final != 0:
            excess = np.maximum(h / final - 1.0, floor)
            ax1.plot(it, excess, marker=".", color=colour, label=f"segment {s.index}")
    ax1.axhline(floor, color="grey", linestyle="--", linewidth=0.8, label="converged (excess < 1e-6, drawn at 1e-6)")
    for ax in (ax0, ax1):
        ax.set_xlabel("iteration (0 = initial archive / swarm)")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
    ax0.set_ylabel("best J - final best J [s]")
    ax0.set_title(f"{plan.scenario.name}: {plan.optimizer}, gain per iteration (segments numbered from 0)")
    ax1.set_yscale("log")
    ax1.set_ylabel("best J / final best J - 1")
    ax1.set_title("relative excess over the final best")
    return fig


# -- mass.png -------------------------------------------------------------------------


def mass_figure(plan: MissionPlan) -> Figure:
    """Remaining probability mass (probability of no detection yet) over time."""
    t = plan.trajectories["leader"][:, 0]
    mass = np.asarray(plan.remaining_mass, dtype=np.float64)
    n = min(t.size, mass.size)
    fig, ax = plt.subplots(figsize=(8, 4.5), layout="constrained")
    ax.plot(t[:n], mass[:n], color="tab:purple", label="remaining mass")
    ax.axhline(float(plan.initial_belief.mass), color="grey", linestyle="--", linewidth=0.8,
               label="initial mass")
    _segment_lines(ax, plan, legend=True, numbers=True)
    if plan.detection is not None:
        ax.axvline(plan.detection.t_s, color="magenta", linestyle="--",
                   label=f"detection ({plan.detection.vehicle}, t = {plan.detection.t_s:.0f} s)")
    ax.set_ylim(bottom=0.0)
    ax.set_xlabel("mission time since AUTO [s] (plan time)")
    ax.set_ylabel("P(target not yet detected)")
    ax.set_title(f"{plan.scenario.name}: {plan.optimizer}, remaining probability mass (ET = {plan.mission_et_s:.1f} s)",
                 pad=14)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    return fig
