"""rals_jax: robot ball catching with anticipation (RALS), as vectorised JAX."""
