"""Sweep files and ``rals-jax sweep``: parsing, bad input, and an end-to-end run whose summary matches its data."""

import csv

import numpy as np
import pytest

from rals_jax.cli.main import main
from rals_jax.engine.results import load_results
from rals_jax.experiments.sweep import parse_sweep

TINY = """
name = "tiny"
seed = 3
[grid]
method = ["classical", "oracle"]
snr_db = [40.0, 30.0]
vmax_deg_s = [135.0]
switch_samples = { start = 10, stop = 20, step = 10 }
n_launches = 50
"""


def test_ranges_expand_inclusively():
    s = parse_sweep(TINY.replace("[135.0]", "{ start = 45.0, stop = 225.0, step = 22.5 }"))
    assert s.grid.vmax_deg_s == tuple(45.0 + 22.5 * i for i in range(9))
    assert s.grid.switch_samples == (10, 20)
    assert s.grid.n_launches == 50 and s.seed == 3 and s.name == "tiny"
    assert s.with_launches(7).grid.n_launches == 7


@pytest.mark.parametrize(
    ("old", "new", "match"),
    [
        ("seed = 3", "seed = 3\nbogus = 1", "unknown top-level"),
        ("n_launches = 50", "n_launches = 50\nspeed = [1]", "unknown \\[grid\\]"),
        ('method = ["classical", "oracle"]', 'method = ["classical", "psychic"]', "unknown method"),
        ("snr_db = [40.0, 30.0]", 'snr_db = ["loud"]', "finite numbers"),
        ("vmax_deg_s = [135.0]", "vmax_deg_s = [0.0]", "vmax_deg_s must be > 0"),
        ("stop = 20, step = 10", "stop = 400, step = 10", "beyond the horizon"),
        ("stop = 20, step = 10", "stop = 5, step = 10", "stop >= start"),
        ("snr_db = [40.0, 30.0]", "snr_db = []", "is empty"),
        ("snr_db = [40.0, 30.0]", "", "needs \\['snr_db'\\]"),
        ("seed = 3", "seed = 3\n[config]\nmemory = 99", "config"),
        ("seed = 3", "seed = [", "not valid TOML"),
        # The world of docs/model.md §11 in [config]: paper()'s ranges, before anything runs.
        ("seed = 3", "seed = 3\n[config]\ndrag_k = -0.1", "drag_k"),
        ("seed = 3", "seed = 3\n[config]\ndrop_p = 1.0", "drop_p"),
        ("seed = 3", "seed = 3\n[config]\nlatency_s = nan", "latency_s must be a finite number"),
        ("seed = 3", 'seed = 3\n[config]\nthrow_var = "high"', "throw_var must be a finite number"),
    ],
)
def test_bad_sweep_files_are_refused(old, new, match):
    with pytest.raises(ValueError, match=match):
        parse_sweep(TINY.replace(old, new))


def test_config_sets_the_world_beyond_the_paper():
    s = parse_sweep(TINY.replace("seed = 3", "seed = 3\n[config]\ndrag_k = 0.0198\nthrow_var = 1.5\nlatency_s = 0.05"))
    p = s.config().params
    assert (float(p.drag_k), float(p.throw_var), float(p.latency_s)) == (0.0198, 1.5, 0.05)


def test_cli_sweep_end_to_end(tmp_path, capsys):
    f = tmp_path / "tiny.toml"
    f.write_text(TINY)
    out = tmp_path / "res"
    assert main(["sweep", str(f), "--out", str(out), "--launches", "40", "--quiet"]) == 0
    text = capsys.readouterr().out
    assert "40 launches per cell" in text
    ds = load_results(out / "results.nc")
    assert ds.sizes["launch"] == 40
    # summary.csv is recomputed here from the per-episode data.
    caught = ds["caught"].values
    rows = list(csv.DictReader(open(out / "summary.csv")))
    assert len(rows) == 8
    for r in rows:
        sel = ds["caught"].sel(
            {
                "method_name": r["method_name"],
                "snr_db": float(r["snr_db"]),
                "vmax_deg_s": float(r["vmax_deg_s"]),
                "switch_samples": int(r["switch_samples"]),
            }
        )
        assert int(r["successes"]) == int(sel.values.sum())
        np.testing.assert_allclose(float(r["success_rate"]), sel.values.mean())
    assert caught.shape == (2, 2, 1, 2, 40)
    # The same sweep into the same directory is read back; a different one is refused before any work.
    assert main(["sweep", str(f), "--out", str(out), "--launches", "40", "--quiet"]) == 0
    capsys.readouterr()
    assert main(["sweep", str(f), "--out", str(out), "--launches", "41", "--quiet"]) == 2
    assert "holds another sweep" in capsys.readouterr().err


def test_cli_sweep_bad_file(tmp_path, capsys):
    assert main(["sweep", str(tmp_path / "missing.toml"), "--out", str(tmp_path / "o")]) == 2
    assert "no sweep file" in capsys.readouterr().err
    rals = tmp_path / "rals.toml"
    rals.write_text(TINY.replace('"oracle"', '"rals"') + '\n[model]\nfile = "nope.msgpack"\n')
    assert main(["sweep", str(rals), "--out", str(tmp_path / "o2"), "--quiet"]) != 0
    assert not (tmp_path / "o2").exists()
