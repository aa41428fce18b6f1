"""mts-gcs ground-control station: the MAVLink side of the product.

One sub-package per thing the GCS owns:

- ``gcs.protocol``: the sans-IO MAVLink mission protocol (GCS and vehicle roles) and the shared
  MAVLink vocabulary (the detection report) that ``sitl_stub`` imports too;
- ``gcs.link``: asyncio links to vehicles, trusted position reports, ``.tlog`` logs;
- ``gcs.mission``: mission items and fences from plans, fleet upload and verification, windows;
- ``gcs.search``: the closed-loop search (run, formation keeping, holding, verdict, demo/fly);
- ``gcs.files``: scenario, plan.json, QGroundControl ``.plan``, QGC WPL files, atomic writes;
- ``gcs.geo``: the local metre frame and WGS84;
- ``gcs.study``: Monte Carlo studies, figures, run-directory outputs, tlog metrics;
- ``gcs.cli``: the ``mts-gcs`` command, a thin layer over the above.
"""
