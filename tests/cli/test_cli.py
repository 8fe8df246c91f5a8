"""The command line on tiny batches."""

from rals_jax.cli.main import main


def test_demo_writes_a_png(tmp_path, capsys):
    out = tmp_path / "episode.png"
    assert main(["demo", "--launches", "20", "--out", str(out)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    text = capsys.readouterr().out
    assert "classical: success" in text and "oracle: success" in text


def test_bad_arguments_give_a_clear_error(capsys):
    assert main(["demo", "--launches", "0"]) == 2
    assert "argument --launches: must be an integer in [1, 10,000,000], got '0'" in capsys.readouterr().err


def test_bench_offers_every_method_preset():
    from rals_jax.cli.main import BENCH_METHODS
    from rals_jax.sim.methods import PRESETS

    assert tuple(PRESETS) == BENCH_METHODS
