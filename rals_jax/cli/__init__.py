"""The ``rals-jax`` command line."""
