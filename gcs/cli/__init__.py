"""The ``mts-gcs`` command line: argument types, sub-commands, one-line errors (a thin layer on top)."""
