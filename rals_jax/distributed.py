"""Several processes (hosts) on one grid: JAX's own distributed runtime, checked arguments, bounded waits.

:func:`init_processes` joins this process to a run of ``num_processes``
processes coordinated at ``coordinator`` (``host:port``, where process 0
listens), through ``jax.distributed.initialize``; on CPU the collectives
are gloo's. Then :func:`rals_jax.evaluate_grid` splits the episodes among
the processes (each runs its share on its own local devices) and every
process returns the whole result; see :mod:`rals_jax.engine.grid`.

A wrong address, port or process count never hangs: the arguments are
checked before anything starts, then the processes meet in a small
rendezvous of our own on the coordinator's port (each says its id and the
process count; process 0 checks them) before JAX's runtime starts. A
process that cannot reach the coordinator, a process missing, a repeated
id or a different process count gives up within ``timeout_s`` seconds with
an error that says what to check. (JAX's own runtime, given a missing
process, terminates the interpreter with a fatal log instead of raising.)
"""

from __future__ import annotations

import os
import re
import socket
import time

__all__ = ["init_processes", "process_count", "process_index", "sync"]

#: Seconds :func:`init_processes` waits for every process to join, by default.
DEFAULT_TIMEOUT_S = 60


def check_coordinator(coordinator) -> str:
    """``coordinator`` if it is ``host:port`` with a port in [1, 65535], else a ValueError."""
    if not isinstance(coordinator, str):
        raise TypeError(f"coordinator must be 'host:port' (text), got {type(coordinator).__name__} {coordinator!r}")
    m = re.fullmatch(r"(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_.\-]+):(\d{1,5})", coordinator.strip())
    if m is None or not 1 <= int(m.group(2)) <= 65535:
        raise ValueError(
            f"coordinator must be 'host:port' with a port in [1, 65535] (process 0 listens there), got {coordinator!r}"
        )
    return coordinator.strip()


def init_processes(
    coordinator: str,
    num_processes: int,
    process_id: int,
    *,
    timeout_s: int = DEFAULT_TIMEOUT_S,
    local_device_ids=None,
    job: str = "",
) -> None:
    """Join a run of ``num_processes`` processes (call once, before any JAX computation).

    Args:
      coordinator: ``host:port`` of process 0 (every process passes the same).
      num_processes, process_id: processes in the run (>= 1); this one, in [0, num_processes).
      timeout_s: seconds to wait for every process to join, in [1, 3600].
      local_device_ids: accelerator devices this process uses (default all).
      job: a name of the work (the CLI's: a hash of the sweep file and options); others refused.

    Raises:
      TypeError, ValueError: a bad argument, before anything starts.
      RuntimeError: JAX's backend already started (call this first), or the processes did
        not all join within ``timeout_s`` (a wrong address, port or count, a missing process).
    """
    import jax

    from rals_jax.config import check_int

    coordinator = check_coordinator(coordinator)
    n = check_int("num_processes", num_processes, 1, 65_536)
    pid = check_int("process_id", process_id, 0, n - 1)
    timeout_s = check_int("timeout_s", timeout_s, 1, 3600)
    from rals_jax.devices import backend_started

    if backend_started():
        raise RuntimeError(
            "init_processes: JAX's backend is already running; call it right after `import jax` "
            "(and rals_jax.use_all_cores()), before any JAX computation"
        )
    host, port = coordinator.rsplit(":", 1)
    if not isinstance(job, str) or any(c.isspace() for c in job):
        raise ValueError(f"job must be text without spaces, got {job!r}")
    _rendezvous(host.strip("[]"), int(port), n, pid, timeout_s, job or "-")
    # CPU collectives (the result gather, barriers) go through gloo; it only affects the CPU platform.
    jax.config.update("jax_cpu_collectives_implementation", "gloo")
    try:
        jax.distributed.initialize(
            coordinator,
            n,
            pid,
            local_device_ids=local_device_ids,
            initialization_timeout=timeout_s,
            heartbeat_timeout_seconds=max(timeout_s, 10),
        )
    except Exception as e:  # jax raises XlaRuntimeError / RuntimeError / ValueError, depending on the failure
        raise RuntimeError(
            f"process {pid} of {n} could not join the run at {coordinator} within {timeout_s} s "
            f"({type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}); check that process 0 runs "
            f"on that host and port, that all {n} processes were started with the same "
            "--coordinator and --num-processes, and that the port is reachable"
        ) from None


def _fail(pid: int, n: int, coordinator: str, why: str) -> RuntimeError:
    return RuntimeError(
        f"process {pid} of {n} could not join the run at {coordinator}: {why}; check that process 0 runs "
        f"on that host and port, that all {n} processes were started with the same "
        "--coordinator and --num-processes and distinct --process-id, and that the port is reachable"
    )


def _read_line(conn: socket.socket, deadline: float) -> str:
    buf = b""
    while not buf.endswith(b"\n"):
        conn.settimeout(max(deadline - time.monotonic(), 0.01))
        part = conn.recv(256)
        if not part:
            break
        buf += part
        if len(buf) > 4096:
            break
    return buf.decode(errors="replace").strip()


def _rendezvous(host: str, port: int, n: int, pid: int, timeout_s: int, job: str = "-") -> None:
    """Every process says (id, count) to process 0 on the coordinator port; all or none go on."""
    if n == 1:
        return
    where = f"{host}:{port}"
    deadline = time.monotonic() + timeout_s
    if pid == 0:
        error = _gather(port, n, job, deadline, timeout_s, where)
        if error is not None:
            raise _fail(pid, n, where, error)
        return
    _join(host, port, n, pid, job, deadline, timeout_s, where)


def _gather(port: int, n: int, job: str, deadline: float, timeout_s: int, where: str) -> str | None:
    """Process 0's side: accept the n - 1 others, check their (count, id, job), tell all; the error, if any."""
    try:
        srv = socket.create_server(("", port))
    except OSError as e:
        raise _fail(0, n, where, f"cannot listen on port {port} ({e})") from None
    peers: dict[int, socket.socket] = {}
    error = None
    with srv:
        while len(peers) < n - 1 and error is None:
            srv.settimeout(max(deadline - time.monotonic(), 0.01))
            try:
                conn, _ = srv.accept()
            except TimeoutError:
                missing = sorted(set(range(1, n)) - set(peers))
                error = f"process(es) {missing} did not join within {timeout_s} s"
                break
            try:
                hello = _read_line(conn, deadline).split()
            except OSError:
                conn.close()
                continue
            if len(hello) != 4 or hello[0] != "rals_jax":
                conn.close()  # not one of ours
                continue
            their_id = int(hello[2])
            error = _hello_error(hello, n, job, peers)
            peers.setdefault(their_id, conn)
            if error is not None and peers.get(their_id) is not conn:
                conn.sendall(f"error {error}\n".encode())
                conn.close()
        reply = "ok\n" if error is None else f"error {error}\n"
        for conn in peers.values():
            try:
                conn.sendall(reply.encode())
                _read_line(conn, time.monotonic() + 5)  # the peer closes first (no TIME_WAIT on this port)
            except OSError:
                pass
            conn.close()
    return error


def _hello_error(hello: list[str], n: int, job: str, peers: dict) -> str | None:
    """Why a joining process's hello (``rals_jax N ID JOB``) does not fit this run; None if it does."""
    their_n, their_id, their_job = int(hello[1]), int(hello[2]), hello[3]
    if their_job != job:
        return f"process {their_id} was started for other work (job {their_job}, process 0: {job})"
    if their_n != n:
        return f"process {their_id} was started with --num-processes {their_n}, process 0 with {n}"
    if their_id in peers or not 0 < their_id < n:
        return f"process id {their_id} repeated or out of range [1, {n})"
    return None


def _join(host: str, port: int, n: int, pid: int, job: str, deadline: float, timeout_s: int, where: str) -> None:
    """A process other than 0: say hello to process 0 and wait for its verdict."""
    while True:
        try:
            conn = socket.create_connection((host, port), timeout=max(min(deadline - time.monotonic(), 2.0), 0.01))
            break
        except OSError as e:
            if time.monotonic() >= deadline:
                raise _fail(pid, n, where, f"nothing answered there within {timeout_s} s ({e})") from None
            time.sleep(0.2)
    with conn:
        try:
            conn.sendall(f"rals_jax {n} {pid} {job}\n".encode())
            reply = _read_line(conn, deadline)
        except OSError as e:
            raise _fail(pid, n, where, f"the coordinator stopped answering ({e})") from None
    if reply != "ok":
        why = reply[len("error ") :] if reply.startswith("error ") else f"no answer within {timeout_s} s"
        raise _fail(pid, n, where, why)


def process_index() -> int:
    """This process's index (0 without a distributed run)."""
    import jax

    return jax.process_index()


def process_count() -> int:
    """Processes in the run (1 without a distributed run)."""
    import jax

    return jax.process_count()


def sync(name: str) -> None:
    """A barrier: returns once every process has reached ``sync(name)`` (no-op for one process)."""
    import jax

    if jax.process_count() > 1:
        from jax.experimental import multihost_utils

        multihost_utils.sync_global_devices(name)


def env_defaults() -> dict:
    """The run's arguments from the environment, where set.

    ``coordinator`` from JAX_COORDINATOR_ADDRESS (the variable JAX reads),
    ``num_processes`` from JAX_NUM_PROCESSES, ``process_id`` from JAX_PROCESS_ID.
    """
    out: dict = {}
    if os.environ.get("JAX_COORDINATOR_ADDRESS"):
        out["coordinator"] = os.environ["JAX_COORDINATOR_ADDRESS"]
    for key, name in (("JAX_NUM_PROCESSES", "num_processes"), ("JAX_PROCESS_ID", "process_id")):
        if os.environ.get(key):
            try:
                out[name] = int(os.environ[key])
            except ValueError:
                raise ValueError(f"{key} must be an integer, got {os.environ[key]!r}") from None
    return out
