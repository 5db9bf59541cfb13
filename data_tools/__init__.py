"""`lad-data`: the LAD-Drive dataset tools (ingest, label, anchors, verify, stats, embedded-world collection)."""
