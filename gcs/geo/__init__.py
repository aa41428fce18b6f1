"""Geography: the local east/north metre frame, WGS84 origins, lon/lat scenarios, GeoJSON/KML in and out."""
