"""The planning core: pure, no I/O and no gRPC (docs/DESIGN.md §5)."""
