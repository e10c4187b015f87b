"""jerboa_lab.analysis (see docs/architecture.md)."""
