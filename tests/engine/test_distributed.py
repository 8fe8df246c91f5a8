"""A grid over two processes (jax.distributed on localhost, gloo, one CPU device each) equals one process.

Two interpreters join a run and evaluate the same grid into one results
directory that a single-process run has already half filled (so the
resume path runs with several processes too); both must return the full
result, equal to this process's own single-process run. Then the bad
inputs: wrong arguments are refused before anything starts, and a missing
process or a wrong address fails within the timeout instead of hanging.
"""

import json
import os
import socket
import subprocess
import sys
import time

import jax
import numpy as np
import pytest

import rals_jax
from rals_jax.distributed import check_coordinator, init_processes
from rals_jax.engine.axes import Grid
from rals_jax.engine.grid import evaluate_grid
from rals_jax.engine.results import load_results

DISCRETE = ("caught", "cause", "catch_step", "has_target")
CONTINUOUS = ("catch_time_s", "min_distance_m", "start_time_s", "target_error_m")
GRID = Grid(axes={"method": ["classical", "oracle"], "vmax_deg_s": [90.0, 180.0]}, n_launches=60)
CFG_KW = {"chunk": 16}

WORKER = """
import json, sys, numpy as np
import jax, rals_jax
pid, port, out_dir, dump = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3], sys.argv[4]
rals_jax.init_processes(f"127.0.0.1:{port}", 2, pid, timeout_s=120)
assert jax.process_count() == 2 and jax.local_device_count() == 1, (jax.process_count(), jax.local_devices())
from rals_jax.engine.axes import Grid
from rals_jax.engine.grid import evaluate_grid
grid = Grid(axes={"method": ["classical", "oracle"], "vmax_deg_s": [90.0, 180.0]}, n_launches=60)
ran = []
ds = evaluate_grid(grid, rals_jax.paper(chunk=16), 5, out_dir=out_dir, on_chunk=lambda d, n: ran.append(d))
np.savez(dump, ran=np.asarray(ran), **{v: ds[v].values for v in ds.data_vars if ds[v].dims[-1] == "launch"})
jax.distributed.shutdown()
"""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _env() -> dict:
    env = dict(os.environ)
    env["XLA_FLAGS"] = "--xla_force_host_platform_device_count=1"
    env["JAX_PLATFORMS"] = "cpu"
    return env


def _run_together(argvs: list[list[str]], timeout: float = 600) -> list[tuple[int, str]]:
    """Start every command at once (one CPU device each); (return code, output) of each."""
    runs = [subprocess.Popen(a, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True) for a in argvs]
    outs = [r.communicate(timeout=timeout)[0] for r in runs]
    return [(r.returncode, out) for r, out in zip(runs, outs, strict=True)]


@pytest.mark.slow  # two interpreters that each compile the grid (20 s); a missing process is refused by default
def test_two_processes_equal_one(tmp_path):
    out_dir = tmp_path / "sweep"
    # One process starts the sweep and is interrupted after two chunks.
    calls = []

    def stop(done, total):
        calls.append(done)
        if len(calls) == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        evaluate_grid(GRID, rals_jax.paper(**CFG_KW), 5, out_dir=out_dir, on_chunk=stop)
    half = len(os.listdir(out_dir / "chunks"))
    assert half == 2
    script = tmp_path / "worker.py"
    script.write_text(WORKER)
    port = _free_port()
    argvs = [
        [sys.executable, str(script), str(i), str(port), str(out_dir), str(tmp_path / f"p{i}.npz")] for i in range(2)
    ]
    for rc, log in _run_together(argvs):
        assert rc == 0, log[-3000:]
    ref = evaluate_grid(GRID, rals_jax.paper(**CFG_KW), 5)  # one process, from scratch
    for i in range(2):
        got = np.load(tmp_path / f"p{i}.npz")
        for v in DISCRETE:
            np.testing.assert_array_equal(got[v], ref[v].values, err_msg=f"process {i}: {v}")
        for v in CONTINUOUS:
            np.testing.assert_allclose(got[v], ref[v].values, rtol=1e-6, atol=1e-7, err_msg=f"process {i}: {v}")
        # Each ran only part of what was left (blocks of 16 episodes, round robin).
        left = GRID.n_episodes - 2 * 16
        assert 0 < got["ran"][-1] - (GRID.n_episodes - left) < left, got["ran"]
    res = load_results(out_dir / "results.nc")
    for v in DISCRETE:
        np.testing.assert_array_equal(res[v].values, ref[v].values)
    assert not os.listdir(out_dir / "chunks")  # process 0 cleaned up after writing results.nc
    manifest = json.loads((out_dir / "manifest.json").read_text())
    assert manifest["n_episodes"] == GRID.n_episodes


@pytest.mark.parametrize(
    "kw, err, match",
    [
        ({"coordinator": "localhost"}, ValueError, "host:port"),
        ({"coordinator": "localhost:70000"}, ValueError, "port in \\[1, 65535\\]"),
        ({"coordinator": 1234}, TypeError, "host:port"),
        ({"num_processes": 0}, ValueError, "num_processes"),
        ({"num_processes": 2.0}, TypeError, "num_processes"),
        ({"process_id": 2}, ValueError, "process_id must be an integer in \\[0, 1\\]"),
        ({"process_id": -1}, ValueError, "process_id"),
        ({"timeout_s": 0}, ValueError, "timeout_s"),
    ],
)
def test_bad_arguments_are_refused_before_anything_starts(kw, err, match):
    args = {"coordinator": "127.0.0.1:1234", "num_processes": 2, "process_id": 0} | kw
    with pytest.raises(err, match=match):
        init_processes(args.pop("coordinator"), args.pop("num_processes"), args.pop("process_id"), **args)
    assert check_coordinator("[::1]:80") == "[::1]:80"


JOIN = """
import sys, rals_jax
coordinator, n, pid, timeout = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4])
job = sys.argv[5] if len(sys.argv) > 5 else ""
try:
    rals_jax.init_processes(coordinator, n, pid, timeout_s=timeout, job=job)
except RuntimeError as e:
    print("REFUSED", e)
    sys.exit(3)
"""


@pytest.mark.parametrize("who", ["missing process (process 0 alone of 2)", "wrong address (process 1, nobody listens)"])
def test_a_missing_process_or_wrong_address_fails_within_the_timeout(tmp_path, who):
    script = tmp_path / "join.py"
    script.write_text(JOIN)
    port = _free_port()
    pid = "0" if who.startswith("missing") else "1"
    t = time.monotonic()
    res = subprocess.run(
        # 1 s: nobody will ever answer, so the timeout itself is what is waited for.
        [sys.executable, str(script), f"127.0.0.1:{port}", "2", pid, "1"],
        env=_env(),
        capture_output=True,
        text=True,
        timeout=240,
    )
    took = time.monotonic() - t
    assert res.returncode == 3, (res.returncode, res.stdout[-2000:], res.stderr[-2000:])
    assert "could not join the run" in res.stdout and "--num-processes" in res.stdout
    assert took < 120, took  # the 1 s timeout, plus starting Python and JAX; never a hang


def test_one_process_run_keeps_its_chunk_names(tmp_path):
    """Without a distributed run nothing changes: the single-process chunk names and results."""
    g = Grid(axes={"method": ["oracle"]}, n_launches=20)
    la = rals_jax.sample_launches(jax.random.key(0), 20, rals_jax.paper(**CFG_KW))
    seen = []

    def stop(done, total):
        seen.append(sorted(os.listdir(tmp_path / "d" / "chunks")))

    evaluate_grid(g, rals_jax.paper(**CFG_KW), 0, launches=la, out_dir=tmp_path / "d", on_chunk=stop)
    assert seen and all(all(n.startswith("c") and "-p" not in n for n in s) for s in seen)


@pytest.mark.parametrize(
    "args, says",
    [
        # 4 s: the two processes must meet (their imports may end a second apart) before they refuse.
        ((("2", "0", "4"), ("3", "1", "4")), "--num-processes 3, process 0 with 2"),
        ((("2", "0", "4", "sweepA"), ("2", "1", "4", "sweepB")), "other work (job sweepB, process 0: sweepA)"),
    ],
    ids=["different counts", "different jobs"],
)
@pytest.mark.slow  # two interpreters that must meet before they refuse (8 s); one alone is refused by default above
def test_processes_started_for_different_runs_both_fail_clearly(tmp_path, args, says):
    script = tmp_path / "join.py"
    script.write_text(JOIN)
    port = _free_port()
    for rc, out in _run_together([[sys.executable, str(script), f"127.0.0.1:{port}", *a] for a in args], 240):
        assert rc == 3, out[-2000:]
        assert says in out, out[-2000:]


@pytest.mark.slow  # the same property through the CLI (test_two_processes_equal_one: the Python API)
def test_cli_sweep_over_two_processes(tmp_path):
    """``rals-jax sweep --coordinator ... --num-processes 2 --process-id I``: the README's commands, run."""
    sweep = tmp_path / "s.toml"
    sweep.write_text(
        'name = "two"\nseed = 2\n[grid]\nn_launches = 40\n[grid.axes]\nmethod = ["oracle"]\n'
        "catch_radius = [0.01, 0.03]\n[config]\nchunk = 16\n"
    )
    port = _free_port()
    cmd = [sys.executable, "-m", "rals_jax.cli.main", "sweep", str(sweep), "--out", str(tmp_path / "out"), "--quiet"]
    got = _run_together(
        [[*cmd, "--coordinator", f"127.0.0.1:{port}", "--num-processes", "2", "--process-id", str(i)] for i in range(2)]
    )
    outs = [out for _, out in got]
    for rc, out in got:
        assert rc == 0, out[-3000:]
    assert "process 0 of 2" in outs[0] and "wrote" in outs[0] and "wrote" not in outs[1]
    single = subprocess.run(
        [sys.executable, "-m", "rals_jax.cli.main", "sweep", str(sweep), "--out", str(tmp_path / "one"), "--quiet"],
        env=_env(),
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert single.returncode == 0, single.stderr[-3000:]
    a, b = load_results(tmp_path / "out" / "results.nc"), load_results(tmp_path / "one" / "results.nc")
    for v in DISCRETE:
        np.testing.assert_array_equal(a[v].values, b[v].values, err_msg=v)
    bad = subprocess.run([*cmd, "--num-processes", "2"], env=_env(), capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and "--num-processes needs a coordinator" in bad.stderr


DYING = """
import os, sys
import jax, rals_jax
pid, port, out_dir = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3]
rals_jax.init_processes(f"127.0.0.1:{port}", 2, pid, timeout_s=10)
from rals_jax.engine.axes import Grid
from rals_jax.engine.grid import evaluate_grid
grid = Grid(axes={"method": ["classical", "oracle"], "vmax_deg_s": [90.0, 180.0]}, n_launches=60)

def die(done, total):
    if pid == 1:
        os._exit(17)  # killed after writing its first chunk

evaluate_grid(grid, rals_jax.paper(chunk=16), 5, out_dir=out_dir, on_chunk=die)
"""


@pytest.mark.slow  # about 30 s of two interpreters; resuming from chunk files is also tested by default above
def test_a_process_that_dies_stops_the_run_and_a_rerun_resumes(tmp_path):
    """Process 1 dies after its first chunk: process 0 stops (JAX's heartbeat) instead of waiting for ever,
    nothing half-written is left, and one process resumes from the chunk files to the uninterrupted result."""
    script = tmp_path / "dying.py"
    script.write_text(DYING)
    out_dir = tmp_path / "sweep"
    port = _free_port()
    t = time.monotonic()
    got = _run_together([[sys.executable, str(script), str(i), str(port), str(out_dir)] for i in range(2)], 300)
    assert got[1][0] == 17, got[1][1][-2000:]
    assert got[0][0] != 0, "process 0 finished although process 1 died"
    assert time.monotonic() - t < 240
    files = os.listdir(out_dir / "chunks")
    assert files and not (out_dir / "results.nc").exists()
    assert all(not f.startswith(".tmp") for f in files)
    assert any(f.endswith("-p001.npz") for f in files) and any(f.endswith("-p000.npz") for f in files)
    runs = []
    ds = evaluate_grid(GRID, rals_jax.paper(**CFG_KW), 5, out_dir=out_dir, on_chunk=lambda d, n: runs.append(d))
    ref = evaluate_grid(GRID, rals_jax.paper(**CFG_KW), 5)
    for v in DISCRETE:
        np.testing.assert_array_equal(ds[v].values, ref[v].values, err_msg=v)
    assert not runs or runs[0] > 16  # it started from the episodes the dead run had saved
