"""The closed-loop search: the run that plans, uploads and flies segments, formation keeping, verdict, demo."""
