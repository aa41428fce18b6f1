"""Links to vehicles: the asyncio MAVLink 2 connection, trusted position reports, and .tlog telemetry logs."""
