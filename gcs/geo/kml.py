"""GeoJSON features -> KML 2.2 (Google Earth), written with the standard library's XML tools.

One ``Folder`` per role, one ``Placemark`` per feature (its properties as
``ExtendedData``), ``lon,lat[,alt]`` coordinates as KML wants them.  Planned
paths and flown tracks are one ``LineString`` per vehicle; belief cells are
shaded by probability.  No third-party library: ``xml.etree.ElementTree``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any
from xml.etree import ElementTree as ET

__all__ = ["KML_NS", "features_to_kml"]

KML_NS = "http://www.opengis.net/kml/2.2"

#: line / fill colours per role, KML's aabbggrr
_STYLE = {
    "area": ("ff00ffff", "00000000"), "grid": ("80ffffff", "00000000"), "obstacle": ("ff0000ff", "600000ff"),
    "grown_obstacle": ("ff0080ff", "300080ff"), "path": ("ffff8000", "00000000"), "track": ("ff00ff00", "00000000"),
    "belief_cell": ("00000000", "80ff00ff"),
}
_VEHICLE_LINE = {"leader": "ffff8000", "follower_1": "ff00c0ff", "follower_2": "ffff00c0"}


def _coords(points: Sequence[Sequence[float]]) -> str:
    return " ".join(",".join(f"{v:.9f}" if k < 2 else f"{v:.3f}" for k, v in enumerate(p)) for p in points)


def _geometry(parent: ET.Element, g: dict[str, Any]) -> None:
    kind = g["type"]
    if kind == "Point":
        ET.SubElement(ET.SubElement(parent, "Point"), "coordinates").text = _coords([g["coordinates"]])
    elif kind == "LineString":
        ls = ET.SubElement(parent, "LineString")
        ET.SubElement(ls, "tessellate").text = "1"
        ET.SubElement(ls, "coordinates").text = _coords(g["coordinates"])
    elif kind == "Polygon":
        poly = ET.SubElement(parent, "Polygon")
        for r, ring in enumerate(g["coordinates"]):
            b = ET.SubElement(poly, "outerBoundaryIs" if r == 0 else "innerBoundaryIs")
            ET.SubElement(ET.SubElement(b, "LinearRing"), "coordinates").text = _coords(ring)
    else:
        raise ValueError(f"geometry type {kind!r}: not written to KML")


def _belief_colour(p: float, p_max: float) -> str:
    alpha = int(round(220 * min(1.0, p / p_max))) if p_max > 0 else 0
    return f"{alpha:02x}ff00ff"


def features_to_kml(doc: dict[str, Any], name: str = "mts-gcs") -> bytes:
    """A KML document (UTF-8 bytes) of a GeoJSON FeatureCollection."""
    ET.register_namespace("", KML_NS)
    kml = ET.Element("kml", xmlns=KML_NS)
    d = ET.SubElement(kml, "Document")
    ET.SubElement(d, "name").text = name
    for role, (line, fill) in _STYLE.items():
        st = ET.SubElement(d, "Style", id=role)
        ET.SubElement(ET.SubElement(st, "LineStyle"), "color").text = line
        ET.SubElement(ET.SubElement(st, "PolyStyle"), "color").text = fill
    folders: dict[str, ET.Element] = {}
    feats = doc["features"]
    p_max = max((f["properties"].get("probability", 0.0) for f in feats
                 if (f.get("properties") or {}).get("role") == "belief_cell"), default=0.0)
    for f in feats:
        props = f.get("properties") or {}
        role = str(props.get("role", "feature"))
        if role not in folders:
            folders[role] = ET.SubElement(d, "Folder")
            ET.SubElement(folders[role], "name").text = role
        pm = ET.SubElement(folders[role], "Placemark")
        label = props.get("vehicle") or props.get("name") or props.get("kind") or role
        ET.SubElement(pm, "name").text = str(label)
        if role == "belief_cell":
            st = ET.SubElement(pm, "Style")
            ET.SubElement(ET.SubElement(st, "LineStyle"), "width").text = "0"
            ET.SubElement(ET.SubElement(st, "PolyStyle"), "color").text = _belief_colour(props.get("probability", 0.0),
                                                                                         p_max)
        elif role in ("path", "track") and props.get("vehicle") in _VEHICLE_LINE:
            st = ET.SubElement(pm, "Style")
            ls = ET.SubElement(st, "LineStyle")
            ET.SubElement(ls, "color").text = _VEHICLE_LINE[props["vehicle"]]
            ET.SubElement(ls, "width").text = "3" if role == "track" else "2"
        elif role in _STYLE:
            ET.SubElement(pm, "styleUrl").text = f"#{role}"
        ext = ET.SubElement(pm, "ExtendedData")
        for k, v in props.items():
            data = ET.SubElement(ext, "Data", name=str(k))
            ET.SubElement(data, "value").text = "" if v is None else str(v)
        _geometry(pm, f["geometry"])
    body: bytes = ET.tostring(kml, encoding="utf-8", xml_declaration=True)
    return body
