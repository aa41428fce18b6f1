"""Geography: the local east/north metre frame and WGS84 latitude/longitude."""
