"""Stage 1 — objects: source meshes found, read, validated and normalised (``ingest``), and the
embedded set of procedural large objects (``procedural``)."""
