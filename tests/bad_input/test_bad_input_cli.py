"""The command line says what it wants: help with defaults, errors that name the flag and its range, before any work.

Everything here runs ``main([...])`` in-process and stops at argument
checking: the work a command would do (drawing launches, training,
sweeping) is replaced by a function that fails the test if it is called.
"""

from __future__ import annotations

import argparse
import os
import re

import pytest

from rals_jax.cli.main import _HelpFormatter, build_parser, main
from rals_jax.experiments.sweep import check_writable_folder, load_sweep

TINY = """
name = "tiny"
[grid]
method = ["oracle"]
snr_db = [40.0]
vmax_deg_s = [135.0]
switch_samples = [20]
n_launches = 8
"""


def _no_work(*args, **kwargs):
    raise AssertionError("the command started its work although its arguments are bad")


@pytest.fixture
def no_work(monkeypatch):
    """Every command's expensive first step fails the test if reached."""
    import rals_jax
    import rals_jax.cli.train

    monkeypatch.setattr(rals_jax, "sample_launches", _no_work)  # demo
    monkeypatch.setattr(rals_jax.cli.train, "make_splits", _no_work)  # train
    monkeypatch.setattr("rals_jax.experiments.sweep.run_sweep", _no_work)  # sweep
    monkeypatch.setattr("rals_jax.bench.rollout.run_bench", _no_work)  # bench
    monkeypatch.setattr("rals_jax.distributed.init_processes", _no_work)  # joining a multi-process sweep


def _one_line_error(capsys) -> str:
    """The error of a refused command: one line on stderr, nothing on stdout, no traceback."""
    got = capsys.readouterr()
    assert got.out == "", got.out
    assert got.err.count("\n") == 1 and "Traceback" not in got.err, got.err
    assert got.err.startswith(("rals-jax: error: ", "rals-jax train: error: ")), got.err
    return got.err


def _subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    (sub,) = (a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(sub.choices)


# --------------------------------------------------------------------------- help


def test_every_option_has_help_that_shows_its_default():
    """Item: each option of each command says what it is and its default (or that it is required / a flag)."""
    commands = _subparsers(build_parser())
    assert set(commands) == {"demo", "bench", "sweep", "train", "reproduce"}
    for name, p in commands.items():
        assert p.description, f"rals-jax {name} -h has no description"
        formatter = _HelpFormatter(p.prog)
        for action in p._actions:
            if isinstance(action, argparse._HelpAction):
                continue
            what = f"rals-jax {name} {'/'.join(action.option_strings) or action.dest}"
            assert action.help, f"{what} has no help text"
            text = formatter._get_help_string(action)
            if action.option_strings and not action.required and action.nargs != 0:
                assert "default" in text, f"{what}: the help does not show the default: {text!r}"
            if "%(default)" in text:
                assert str(action.default) in text % {"default": action.default}
        p.format_help()  # renders (no stray % in a help text)


def test_help_of_every_command_exits_0(capsys):
    for name in ("demo", "bench", "sweep", "train", "reproduce"):
        assert main([name, "-h"]) == 0
        assert "(default: " in capsys.readouterr().out


# --------------------------------------------------------------------------- numbers


@pytest.mark.parametrize(
    ("argv", "match"),
    [
        # Text that is no number: what is expected, with the range paper() enforces and an example.
        (["demo", "--snr", "40dB"], r"argument --snr: expected a number in \[-100, 300\] dB \(e\.g\. 40\), got '40dB'"),
        (["demo", "--snr", "nan"], r"argument --snr: must be a finite number in \[-100, 300\] dB \(e\.g\. 40\)"),
        (["demo", "--snr", "inf"], r"argument --snr: must be a finite number in \[-100, 300\] dB.*got 'inf'"),
        (["demo", "--snr", "301"], r"argument --snr: must be a finite number in \[-100, 300\] dB"),
        (["train", "--snr", "nan"], r"argument --snr: must be a finite number in \[-100, 300\] dB"),
        (["train", "--throw-var", "nan"], r"argument --throw-var: must be a finite number in \[0, 2\] \(e\.g\. 1\)"),
        (["train", "--throw-var", "3"], r"argument --throw-var: must be a finite number in \[0, 2\]"),
        (["demo", "--vmax", "fast"], r"argument --vmax: expected a number in \(0, inf\] deg/s \(e\.g\. 135\)"),
        (["demo", "--launches", "0"], r"argument --launches: must be an integer in \[1, 10,000,000\], got '0'"),
        (["demo", "--launches", "1e3"], r"argument --launches: must be an integer"),
        (["demo", "--switch", "0"], r"argument --switch: must be an integer in \[1, 150\], got '0'"),
        (["train", "--memory", "36"], r"argument --memory: must be an integer in \[1, 35\], got '36'"),
        (["bench", "--drop-p", "1"], r"argument --drop-p: must be a finite number in \[0, 1\)"),
        (["bench", "--drag-k", "nan"], r"argument --drag-k: must be a finite number in \[0, 10\] 1/m"),
        (["bench", "--latency-s", "-1"], r"argument --latency-s: must be a finite number in \[0, 1\] s"),
    ],
)
def test_bad_numbers_name_the_flag_and_the_accepted_range(capsys, no_work, argv, match):
    assert main(argv) == 2
    assert re.search(match, _one_line_error(capsys))


def test_the_snr_range_is_paper_s(capsys):
    """The parser's range is the one paper(snr_db=...) enforces, not a copy that could drift."""
    from rals_jax.config import TRACED_RANGES

    unit, lo, hi, _ = TRACED_RANGES["snr_db"]
    assert main(["demo", "--snr", "nan"]) == 2
    assert f"[{lo:g}, {hi:g}] {unit}" in capsys.readouterr().err


def test_repeated_training_values_are_refused_before_training(tmp_path, capsys, no_work):
    out = str(tmp_path / "m.msgpack")
    assert main(["train", "--snr", "40", "--snr", "30", "--snr", "40.0", "--out", out]) == 2
    assert "--snr 40 is given twice; give each value once" in _one_line_error(capsys)
    assert main(["train", "--hidden", "5", "--hidden", "5", "--out", out]) == 2
    assert "--hidden 5 is given twice" in _one_line_error(capsys)
    assert not os.listdir(tmp_path)


# --------------------------------------------------------------------------- output locations


def _refuse_files(monkeypatch):
    """The file system refuses every new file (as a read-only mount or a folder without write permission does)."""

    def refuse(*args, **kwargs):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr("tempfile.mkstemp", refuse)


@pytest.mark.parametrize(
    ("argv", "flag"),
    [
        (["demo", "--out", "{d}/ep.png"], "--out"),
        (["train", "--out", "{d}/m.msgpack"], "--out"),
        (["bench", "--json", "{d}/b.json"], "--json"),
        (["sweep", "{sweep}", "--out", "{d}/results"], "--out"),
        (["sweep", "{sweep}", "--out", "{d}/new/deeper/results"], "--out"),
    ],
)
def test_an_unwritable_output_is_refused_before_any_work(tmp_path, monkeypatch, capsys, no_work, argv, flag):
    sweep = tmp_path / "tiny.toml"
    sweep.write_text(TINY)
    argv = [a.format(d=tmp_path, sweep=sweep) for a in argv]
    _refuse_files(monkeypatch)
    assert main(argv) == 2
    err = _one_line_error(capsys)
    assert f"{flag} '{tmp_path}" in err and f"the folder '{tmp_path}' is not writable (Permission denied)" in err


@pytest.mark.skipif(not os.path.isdir("/proc"), reason="no /proc")
def test_a_folder_that_takes_no_files_is_refused(capsys, no_work):
    """/proc refuses new files even to root, for whom permission bits do not count."""
    assert main(["demo", "--out", "/proc/ep.png"]) == 2
    assert "--out '/proc/ep.png': the folder '/proc' is not writable" in _one_line_error(capsys)


def test_output_folders_that_are_files_or_missing(tmp_path):
    f = tmp_path / "file"
    f.write_text("")
    with pytest.raises(ValueError, match="is not a directory"):
        check_writable_folder(f / "sub", "--out x", create=True)
    with pytest.raises(ValueError, match="the folder .* does not exist"):
        check_writable_folder(tmp_path / "missing", "--out x")
    check_writable_folder(tmp_path / "missing" / "deeper", "--out x", create=True)
    assert sorted(os.listdir(tmp_path)) == ["file"]  # the check leaves nothing behind


# --------------------------------------------------------------------------- sweep files


@pytest.mark.parametrize(
    ("data", "why"),
    [
        (TINY.encode("utf-16"), r"UTF-16 text"),
        (b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR", r"byte 0x89 at offset 0"),
    ],
)
def test_a_sweep_file_that_is_not_utf8_is_named(tmp_path, capsys, no_work, data, why):
    path = tmp_path / "sweep.toml"
    path.write_bytes(data)
    with pytest.raises(ValueError, match=f"{re.escape(str(path))}: not a UTF-8 TOML sweep file \\({why}\\)"):
        load_sweep(path)
    assert main(["sweep", str(path), "--out", str(tmp_path / "o")]) == 2
    assert f"{path}: not a UTF-8 TOML sweep file" in _one_line_error(capsys)


def test_a_utf8_sweep_file_with_a_byte_order_mark_is_read(tmp_path):
    path = tmp_path / "bom.toml"
    path.write_bytes(TINY.encode("utf-8-sig"))
    assert load_sweep(path).name == "tiny"


# --------------------------------------------------------------------------- several processes


@pytest.mark.parametrize(
    ("env", "argv", "match"),
    [
        ({"JAX_PROCESS_ID": "0"}, [], "JAX_PROCESS_ID needs a coordinator: --coordinator HOST:PORT"),
        ({"JAX_NUM_PROCESSES": "2"}, [], "JAX_NUM_PROCESSES needs a coordinator"),
        ({"JAX_NUM_PROCESSES": "2", "JAX_PROCESS_ID": "1"}, [], "JAX_NUM_PROCESSES and JAX_PROCESS_ID need a"),
        ({}, ["--process-id", "0"], "--process-id needs a coordinator: --coordinator HOST:PORT"),
        ({"JAX_PROCESS_ID": "0"}, ["--num-processes", "2"], "--num-processes and JAX_PROCESS_ID need a coordinator"),
        # With a coordinator, the variables are held to the flags' ranges, by their own names.
        (
            {"JAX_COORDINATOR_ADDRESS": "127.0.0.1:1", "JAX_NUM_PROCESSES": "2", "JAX_PROCESS_ID": "5"},
            [],
            r"JAX_PROCESS_ID must be an integer in \[0, 1\], got 5",
        ),
        (
            {"JAX_COORDINATOR_ADDRESS": "127.0.0.1:1", "JAX_NUM_PROCESSES": "0", "JAX_PROCESS_ID": "0"},
            [],
            r"JAX_NUM_PROCESSES must be an integer in \[1, 65536\], got 0",
        ),
        ({"JAX_COORDINATOR_ADDRESS": "127.0.0.1:1", "JAX_PROCESS_ID": "x"}, [], "JAX_PROCESS_ID must be an integer"),
    ],
)
def test_process_environment_follows_the_flags_rule(tmp_path, monkeypatch, capsys, no_work, env, argv, match):
    for var in ("JAX_COORDINATOR_ADDRESS", "JAX_NUM_PROCESSES", "JAX_PROCESS_ID"):
        monkeypatch.delenv(var, raising=False)
    for var, value in env.items():
        monkeypatch.setenv(var, value)
    sweep = tmp_path / "tiny.toml"
    sweep.write_text(TINY)
    assert main(["sweep", str(sweep), "--out", str(tmp_path / "o"), *argv]) == 2
    assert re.search(match, _one_line_error(capsys))


# --------------------------------------------------------------------------- how errors end


@pytest.mark.parametrize(
    "argv",
    [
        [],
        ["fly"],
        ["demo", "--bogus"],
        ["demo", "--launches"],
        ["sweep", "s.toml"],  # --out is required
        ["train", "--model", "model3"],
        ["bench", "--method", "psychic"],
        ["reproduce"],  # --out is required
    ],
)
def test_usage_errors_are_one_line_on_stderr_with_status_2(capsys, argv):
    assert main(argv) == 2
    _one_line_error(capsys)


def test_a_file_system_refusal_during_the_run_is_one_line(tmp_path, monkeypatch, capsys):
    def full(*args, **kwargs):
        raise OSError(28, "No space left on device", str(tmp_path / "o" / "results.nc"))

    monkeypatch.setattr("rals_jax.experiments.sweep.run_sweep", full)
    sweep = tmp_path / "tiny.toml"
    sweep.write_text(TINY)
    assert main(["sweep", str(sweep), "--out", str(tmp_path / "o"), "--quiet"]) == 2
    err = capsys.readouterr().err  # (the run's banner is on stdout: it had started)
    assert err.count("\n") == 1 and err.startswith("rals-jax: error: ") and "No space left on device" in err, err
