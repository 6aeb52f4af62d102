"""The planning core: pure, no I/O and no gRPC (DESIGN §5)."""
