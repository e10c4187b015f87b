"""jerboa_lab.webui (see docs/architecture.md)."""
