"""jerboa_lab.ingest (see docs/architecture.md)."""
