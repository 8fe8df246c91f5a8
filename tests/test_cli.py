"""The command line on tiny batches."""

import numpy as np

from rals_jax.cli.main import main, wilson


def test_demo_writes_a_png(tmp_path, capsys):
    out = tmp_path / "episode.png"
    assert main(["demo", "--launches", "20", "--out", str(out)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    text = capsys.readouterr().out
    assert "classical: success" in text and "oracle: success" in text


def test_bad_arguments_give_a_clear_error(capsys):
    assert main(["demo", "--launches", "0"]) == 2
    assert "argument --launches: must be an integer in [1, 10,000,000], got '0'" in capsys.readouterr().err


def test_wilson_interval_against_closed_form():
    lo, hi = wilson(50, 100)
    # Closed form for p = 0.5, n = 100: 0.5 +- 1.96 sqrt(0.25/100 + 1.96^2/40000) / (1 + 1.96^2/100).
    half = 1.96 * np.sqrt(0.25 / 100 + 1.96**2 / 40000) / (1 + 1.96**2 / 100)
    np.testing.assert_allclose([lo, hi], [0.5 - half, 0.5 + half], rtol=1e-12)
    lo0, hi0 = wilson(0, 50)
    assert lo0 == 0.0 and 0 < hi0 < 0.1


def test_bench_offers_every_method_preset():
    from rals_jax.cli.main import BENCH_METHODS
    from rals_jax.sim.methods import PRESETS

    assert tuple(PRESETS) == BENCH_METHODS
