"""A reduced-size reproduce run says, above its summary, that its verdicts are not meaningful."""

from __future__ import annotations

import numpy as np
import xarray as xr

from rals_jax.experiments.reproduce import SLICES, SMALL_BANNER, size_banner, small_grids
from rals_jax.experiments.sweep import paper_grids


def _empty(grid, n_launches):
    dims = {"method": len(grid.method), "snr_db": len(grid.snr_db), "vmax_deg_s": len(grid.vmax_deg_s)}
    dims |= {"switch_samples": len(grid.switch_samples), "launch": n_launches}
    return xr.Dataset({"caught": (tuple(dims), np.zeros(tuple(dims.values()), bool))})


def test_paper_size_has_no_banner():
    full = paper_grids(1000)
    assert size_banner({k: _empty(full[k], 1000) for k in SLICES}) == ""


def test_small_grids_get_the_banner():
    small = small_grids(20)
    assert size_banner({k: _empty(small[k], 20) for k in SLICES}) == SMALL_BANNER
    assert "not meaningful" in SMALL_BANNER


def test_fewer_launches_or_a_missing_slice_get_the_banner():
    full = paper_grids(1000)
    few = {k: _empty(full[k], 1000) for k in SLICES} | {"fig15": _empty(full["fig15"], 999)}
    assert size_banner(few) == SMALL_BANNER
    missing = {k: _empty(full[k], 1000) for k in SLICES[:-1]}
    assert size_banner(missing) == SMALL_BANNER
