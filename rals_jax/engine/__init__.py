"""Running many episodes: the fixed-shape chunk runner, the grid, the resumable store, results."""
