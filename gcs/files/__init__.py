"""Files the GCS reads and writes: scenarios, plan.json, QGroundControl .plan, QGC WPL .waypoints, atomic writes."""
