"""``mts-gcs scenario from-geojson`` and ``mts-gcs export``: scenarios from a map, plans and runs back onto one.

::

    mts-gcs scenario from-geojson area.geojson --template scenarios/scenario-1.json --out s.json [--name N]
    mts-gcs export plan.json|RUN_DIR --format geojson|kml --out FILE [--altitude-m 120]

Both refuse bad input with one line naming the file or feature (exit 2) and
write their output atomically.  Roles, layers and the local frame:
:mod:`gcs.geo.from_geojson`, :mod:`gcs.geo.export_plan`, :mod:`gcs.geo.export_run`.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from gcs.cli import argtypes
from gcs.cli.argtypes import CliError
from gcs.files.atomic import atomic_write_text

__all__ = ["add_export_parser", "add_scenario_parser"]


def _out_path(text: str) -> Path:
    out = Path(text)
    if out.is_dir():
        raise CliError(f"--out: {out} is a folder, expected a file path")
    if not out.parent.exists():
        raise CliError(f"--out: folder {out.parent} does not exist")
    return out


def cmd_from_geojson(args: argparse.Namespace) -> int:
    from gcs.files.scenario import ScenarioError, parse_scenario
    from gcs.geo.from_geojson import GeoJsonError, load_geojson, scenario_from_geojson

    out = _out_path(args.out)
    tpl_path = Path(args.template)
    try:
        template = json.loads(tpl_path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise CliError(f"--template: {tpl_path}: file not found") from None
    except (OSError, json.JSONDecodeError) as exc:
        raise CliError(f"--template: {tpl_path}: not a readable JSON scenario ({exc})") from None
    if not isinstance(template, dict):
        raise CliError(f"--template: {tpl_path}: expected a JSON object")
    try:
        d = scenario_from_geojson(load_geojson(args.geojson), template, Path(args.geojson).name, args.name)
        sc = parse_scenario(d, tpl_path.parent, str(args.geojson))  # refuses what the planner would refuse
    except (GeoJsonError, ScenarioError) as exc:
        raise CliError(str(exc)) from None
    atomic_write_text(out, json.dumps(d, indent=1) + "\n")
    o = d["geo"]["origin"]
    print(f"wrote {out}: {sc.area.width_m / 1000:g} km x {sc.area.height_m / 1000:g} km ({sc.area.nx} x {sc.area.ny} "
          f"cells), {len(sc.obstacles)} obstacles, origin (south-west corner) {o['lat_deg']:.7f},{o['lon_deg']:.7f},"
          f"{o['alt_m']:g}")
    return 0


def export_doc(source: Path, altitude_m: float) -> tuple[dict[str, Any], str]:
    """The FeatureCollection of a ``plan.json`` or a run directory, and a name for it."""
    from gcs.geo import geojson as gj

    if source.is_dir():
        from gcs.geo.export_run import run_features

        feats = run_features(source)
        kind = "run"
    else:
        from gcs.files.plan import plan_origin, read_plan
        from gcs.geo.export_plan import plan_features
        from gcs.geo.local_frame import LocalFrame
        from gcs.geo.origin import resolve_origin

        plan = read_plan(source)
        frame = LocalFrame(resolve_origin(plan_origin(plan, str(source)), None, str(source)))
        feats = plan_features(plan, frame, altitude_m)
        kind = "plan"
    doc = gj.collection(feats, name=f"mts-gcs {kind} {source.name}", generator="mts-gcs export")
    problems = gj.validate(doc)
    if problems:  # a bug, not bad input: refuse to write an invalid file
        raise RuntimeError(f"export: invalid GeoJSON ({problems[0]})")
    return doc, f"mts-gcs {kind} {source.name}"


def cmd_export(args: argparse.Namespace) -> int:
    source = Path(args.source)
    if not source.exists():
        raise CliError(f"source: {source}: no such plan file or run directory")
    out = _out_path(args.out)
    try:
        doc, name = export_doc(source, args.altitude_m)
    except ValueError as exc:
        raise CliError(str(exc)) from None
    if args.format == "geojson":
        atomic_write_text(out, json.dumps(doc, separators=(",", ":")) + "\n")
    else:
        from gcs.geo.kml import features_to_kml

        atomic_write_text(out, features_to_kml(doc, name).decode("utf-8"))
    counts: dict[str, int] = {}
    for f in doc["features"]:
        r = f["properties"]["role"]
        counts[r] = counts.get(r, 0) + 1
    print(f"wrote {out} ({args.format}): " + ", ".join(f"{n} {r}" for r, n in counts.items()))
    return 0


def add_scenario_parser(subparsers: Any) -> argparse.ArgumentParser:
    """``mts-gcs scenario from-geojson``."""
    sp: argparse.ArgumentParser = subparsers.add_parser("scenario", help="make scenario files")
    sub = sp.add_subparsers(dest="scenario_command", required=True)
    fg = sub.add_parser("from-geojson", help="a scenario from a GeoJSON FeatureCollection (roles area, obstacle, "
                                             "ipp, target, start)")
    fg.add_argument("geojson", help="FeatureCollection (RFC 7946: [lon, lat])")
    fg.add_argument("--template", required=True, help="scenario JSON giving UAVs, formation, optimiser, stop rule")
    fg.add_argument("--out", required=True, help="scenario JSON to write")
    fg.add_argument("--name", help="scenario name (default: the area's name property, else the template's)")
    fg.set_defaults(func=cmd_from_geojson)
    return sp


def add_export_parser(subparsers: Any) -> argparse.ArgumentParser:
    """``mts-gcs export``."""
    ex: argparse.ArgumentParser = subparsers.add_parser(
        "export", help="a plan.json or run directory as GeoJSON or KML (paths, waypoints, area, obstacles, belief, "
                       "target/detection; for a run the flown tracks and events)")
    ex.add_argument("source", help="plan.json or a run directory")
    ex.add_argument("--format", choices=("geojson", "kml"), required=True)
    ex.add_argument("--out", required=True, help="file to write")
    ex.add_argument("--altitude-m", type=argtypes.positive_float, default=120.0,
                    help="cruise altitude of the exported mission waypoints (as 'upload'; default 120)")
    ex.set_defaults(func=cmd_export)
    return ex
