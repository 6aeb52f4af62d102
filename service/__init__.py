"""The gRPC planning service, a thin layer over solver/ (DESIGN §5)."""
