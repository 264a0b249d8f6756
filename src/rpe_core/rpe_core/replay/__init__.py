"""Replay: storage (ring buffer), sampler (sum trees + strategies), and the buffer facade."""
