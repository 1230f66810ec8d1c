"""Training: configuration, the three phases, checkpoints and the loop (docs/method.md, training)."""
