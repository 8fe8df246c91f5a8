"""Benchmarks (``rals-jax bench``): the rollout, the grid, training."""
