"""jerboa_lab.sim2d (see docs/architecture.md)."""
