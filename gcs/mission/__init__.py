"""Missions on vehicles: MAVLink items and fences from plans, fleet upload and verification, windows."""
