"""Command line: ``rals-jax demo | bench | train | sweep | reproduce``.

Bad arguments end in one line ``rals-jax: error: ...`` on stderr and exit
status 2, before any work: argparse's own errors (numbers are parsed by
:func:`int_arg`, :func:`real_arg`, :func:`traced_arg`, :func:`seed_arg`,
which state the allowed range), every ValueError / TypeError the library
raises for bad input, and an OSError (a file system that refuses a file).
Output locations are checked before any work, so a run never ends in an
unwritable ``--out``. Other exceptions are bugs and keep their traceback.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import sys
import time

import numpy as np

#: What ``rals-jax -h`` says about the commands.
DESCRIPTION = (
    "Robot ball catching with anticipation (RALS): Monte-Carlo evaluation of the paper's methods. "
    "Run `rals-jax COMMAND -h` for a command's options."
)


class _HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Every option's help ends with its default, unless the help already says it.

    A flag (``store_true``) is off unless given and an option without a
    default states in its help what happens without it (tests/bad_input/test_bad_input_cli.py
    checks both), so neither gets a "(default: None)" / "(default: False)".
    """

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        if "default" in text or action.required or action.nargs == 0 or action.default in (None, argparse.SUPPRESS):
            return text
        return f"{text} (default: %(default)s)"


class Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line (no usage block), as the library's are; help shows defaults."""

    def __init__(self, *args, **kwargs) -> None:
        # Sub-parsers are made with the parent's class, so every command (reproduce's too) gets the formatter.
        kwargs.setdefault("formatter_class", _HelpFormatter)
        super().__init__(*args, **kwargs)

    def error(self, message: str):
        self.exit(2, f"rals-jax: error: {message} (see {self.prog} -h)\n")


def int_arg(lo: int, hi: int):
    """argparse type: an integer in [lo, hi]."""

    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be an integer in [{lo}, {hi:,}], got {text!r}") from None
        if not lo <= v <= hi:
            raise argparse.ArgumentTypeError(f"must be an integer in [{lo}, {hi:,}], got {text!r}")
        return v

    parse.__name__ = "integer"
    return parse


def int_option(
    parser: argparse.ArgumentParser, flag: str, lo: int, hi: int, default, help: str, metavar="N", **kw
) -> None:
    """Add option ``flag``: integers in [lo, hi] (:func:`int_arg`, so a bad value names the flag and the range)."""
    parser.add_argument(flag, type=int_arg(lo, hi), default=default, metavar=metavar, help=help, **kw)


#: ``rals-jax bench``'s world options (docs/model.md §11): the paper() keyword, an example value, the
#: placeholder and the help; unset means the paper's world.
BENCH_WORLD = (
    ("drag_k", 0.0198, "K", "quadratic drag k, 1/m (tennis ball 0.0198; default 0, no drag)"),
    ("latency_s", 0.05, "S", "sensing latency, s (default 0)"),
    ("drop_p", 0.1, "P", "frame-drop probability in [0, 1) (default 0)"),
)

#: ``rals-jax bench --method`` choices: the presets of :data:`rals_jax.sim.methods.PRESETS`, spelt
#: out because the CLI parses its arguments before it imports JAX (tests/cli/test_cli.py keeps them equal).
BENCH_METHODS = ("classical", "rals", "oracle", "kalman", "fused", "fused_time")


def real_arg(
    lo: float = -math.inf,
    hi: float = math.inf,
    lo_open: bool = False,
    *,
    hi_open: bool = False,
    unit: str = "",
    example: float | None = None,
):
    """argparse type: a finite number in [lo, hi] (ends open as asked), in ``unit``.

    The error states the range, the unit and ``example`` (a typical value),
    and tells text that is no number ("40dB") from a number out of range.
    """
    span = f"{'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}" + (f" {unit}" if unit else "")
    hint = "" if example is None else f" (e.g. {example:g})"

    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number in {span}{hint}, got {text!r}") from None
        inside = (lo < v if lo_open else lo <= v) and (v < hi if hi_open else v <= hi)
        if not (math.isfinite(v) and inside):
            raise argparse.ArgumentTypeError(f"must be a finite number in {span}{hint}, got {text!r}")
        return v

    parse.__name__ = "number"
    return parse


def traced_arg(name: str, example: float):
    """argparse type of a :func:`rals_jax.paper` number: its range and unit from :data:`rals_jax.config.TRACED_RANGES`.

    So ``--snr nan`` is refused by the parser with the range ``paper(snr_db=...)`` enforces.
    """
    from rals_jax.config import HI_OPEN, TRACED_RANGES

    unit, lo, hi, lo_open = TRACED_RANGES[name]
    return real_arg(lo, hi, lo_open, hi_open=name in HI_OPEN, unit=unit, example=example)


#: argparse type of a PRNG seed: jax.random.key keeps 32 bits, so 2**32 would be seed 0 again.
seed_arg = int_arg(0, 2**32 - 1)
#: Upper bounds of the commands' sizes (what one call may ask to allocate or loop over).
MAX_LAUNCHES = 10_000_000
MAX_REPEATS = 1000


def _out_path(out: str, default_name: str) -> str:
    """The image file ``--out`` names: inside it if it is a directory, ``.png`` added if it has no extension."""
    from rals_jax.experiments.figures import image_formats

    if os.path.isdir(out):
        out = os.path.join(out, default_name)
    root, ext = os.path.splitext(out)
    if not ext:
        out, ext = out + ".png", ".png"
    formats = image_formats()
    if ext[1:].lower() not in formats:
        raise ValueError(f"--out {out!r}: unknown image format {ext!r}; use one of {sorted(formats)}")
    check_out_file("--out", out)
    return out


def check_out_file(flag: str, path: str) -> None:
    """Refuse, before any work, an output file ``path`` that could not be written at the end of the run.

    Refused: a directory, a folder that does not exist, is not a directory
    or is not writable (checked by creating and removing a test file there).
    """
    from rals_jax.experiments.sweep import check_writable_folder

    if os.path.isdir(path):
        raise ValueError(f"{flag} {path!r} is a directory; give a file name")
    check_writable_folder(os.path.dirname(os.path.abspath(path)), f"{flag} {path!r}")


def _check_json_out(path: str | None) -> None:
    if path is not None:
        check_out_file("--json", path)


def _demo(args: argparse.Namespace) -> int:
    import jax

    import rals_jax
    from rals_jax.engine.simulate import trace_episodes
    from rals_jax.engine.stats import wilson_interval
    from rals_jax.experiments.figures import plot_episode
    from rals_jax.fileio import atomic_write
    from rals_jax.sim.outcome import CAUSES

    out_path = _out_path(args.out, "demo_episode.png")
    cfg = rals_jax.paper(snr_db=args.snr, vmax_deg_s=args.vmax, switch_samples=args.switch)
    t0 = time.perf_counter()
    launches = rals_jax.sample_launches(jax.random.key(args.seed), args.launches, cfg)
    print(
        f"{args.launches} valid launches drawn in {time.perf_counter() - t0:.1f} s "
        f"(SNR {args.snr} dB, vmax {args.vmax} deg/s, S = {args.switch})"
    )
    key = jax.random.key(args.seed + 1)
    outs = {}
    for method in ("classical", "oracle"):
        t0 = time.perf_counter()
        out = jax.tree_util.tree_map(np.asarray, rals_jax.simulate(key, launches, cfg, method))
        outs[method] = out
        n, k = len(out.caught), int(out.caught.sum())
        lo, hi = wilson_interval(k, n)
        causes = ", ".join(f"{c} {np.mean(out.cause == i):6.1%}" for i, c in enumerate(CAUSES) if i)
        print(
            f"{method:>9}: success {k / n:6.1%} [95% CI {lo:.1%}-{hi:.1%}]  failures: {causes}  "
            f"({time.perf_counter() - t0:.1f} s incl. compile)"
        )
    both = outs["oracle"].caught & ~outs["classical"].caught
    i = int(np.argmax(both)) if both.any() else 0
    traces, ep = {}, {}
    one = launches.take(slice(i, i + 1))
    for method in ("classical", "oracle"):
        o, tr = trace_episodes(key, one, cfg, method)
        traces[method] = jax.tree_util.tree_map(lambda a: np.asarray(a)[0], tr)
        ep[method] = jax.tree_util.tree_map(lambda a: np.asarray(a)[0], o)
    title = (
        f"launch #{i}: classical {'caught' if ep['classical'].caught else 'missed'}, "
        f"oracle {'caught' if ep['oracle'].caught else 'missed'} ({args.snr} dB, {args.vmax} deg/s, S={args.switch})"
    )
    p0, v0, tg = np.asarray(one.p0[0]), np.asarray(one.v0[0]), float(one.t_ground[0])
    # matplotlib picks the format from the name: the temporary file keeps the extension.
    ext = os.path.splitext(out_path)[1]
    atomic_write(out_path, lambda tmp: plot_episode(tmp, cfg, p0, v0, tg, traces, ep, title), ext)
    print(f"wrote {out_path} (episode #{i})")
    return 0


def _bench(args: argparse.Namespace) -> int:
    _check_json_out(args.json)
    if not args.grid:
        extra = [
            f for f, given in (("--full", args.full), ("--launches", args.launches), ("--models", args.models)) if given
        ]
        if extra:
            raise ValueError(f"{', '.join(extra)}: only with --grid (the grid benchmark)")
    if args.grid:
        if args.models is not None and not os.path.isfile(args.models):
            raise ValueError(f"--models: no model file {args.models!r}")
        args.launches = 1000 if args.launches is None else args.launches
        from rals_jax.bench.grid import run_grid_bench

        run_grid_bench(
            launches=args.launches, repeats=args.repeats, full=args.full, models=args.models, json_out=args.json
        )
        return 0
    from rals_jax.bench.rollout import run_bench

    world = {k: getattr(args, k) for k, *_ in BENCH_WORLD if getattr(args, k) is not None}
    if world:
        from rals_jax.config import paper

        paper(**world)  # refuses a bad value before anything runs
    run_bench(
        sizes=args.sizes,
        method=args.method,
        repeats=args.repeats,
        ref_episodes=args.ref_episodes,
        json_out=args.json,
        world=world,
    )
    return 0


def _join_run(args: argparse.Namespace) -> bool:
    """Join a multi-process run if --coordinator (or JAX_COORDINATOR_ADDRESS) says so; False if there is none."""
    from rals_jax.distributed import env_defaults, init_processes

    env = env_defaults()
    coordinator = args.coordinator or env.get("coordinator")
    # Each of the run's numbers by where it came from: a flag wins over its environment variable.
    given = {}
    for name, flag, var in (
        ("num_processes", "--num-processes", "JAX_NUM_PROCESSES"),
        ("process_id", "--process-id", "JAX_PROCESS_ID"),
    ):
        if getattr(args, name) is not None:
            given[name] = (getattr(args, name), flag)
        elif name in env:
            given[name] = (env[name], var)
    if coordinator is None:
        if given:
            # The same rule for the flags and the variables: a process count or id alone is a mistake (a
            # job script that lost its coordinator), not a request for a one-process run.
            sources = " and ".join(src for _, src in given.values())
            raise ValueError(
                f"{sources} need{'s' if len(given) == 1 else ''} a coordinator: --coordinator HOST:PORT "
                "(or JAX_COORDINATOR_ADDRESS)"
            )
        return False
    n = given["num_processes"][0] if "num_processes" in given else None
    pid = given["process_id"][0] if "process_id" in given else None
    if n is None or pid is None:
        raise ValueError(
            "a multi-process sweep needs --num-processes and --process-id (or JAX_NUM_PROCESSES, JAX_PROCESS_ID)"
        )
    from rals_jax.config import check_int

    # The flags' ranges for the variables too, named as the user set them.
    n = check_int(given["num_processes"][1], n, 1, 65_536)
    pid = check_int(given["process_id"][1], pid, 0, n - 1)
    import hashlib

    # Every process must run the same sweep: the file and the options that change the work.
    with open(args.sweep_file, "rb") as f:
        job = hashlib.sha256(f.read() + repr((args.launches, args.models, os.path.abspath(args.out))).encode())
    init_processes(coordinator, n, pid, timeout_s=args.join_timeout, job=job.hexdigest()[:16])
    return True


def _sweep(args: argparse.Namespace) -> int:
    import jax

    from rals_jax.engine.results import format_summary
    from rals_jax.experiments.sweep import check_writable_folder, load_sweep, model_snrs, run_sweep

    sweep = load_sweep(args.sweep_file)  # checked before joining: a bad file fails alone, at once
    if not os.path.isfile(args.out):  # (a file is refused by run_sweep, which says what it is)
        check_writable_folder(args.out, f"--out {args.out!r}", create=True)
    try:
        _join_run(args)
    except RuntimeError as e:
        print(f"rals-jax: error: {e}", file=sys.stderr)
        return 2
    if args.launches is not None:
        sweep = sweep.with_launches(args.launches)
    if args.models is not None:
        if not model_snrs(sweep):
            raise ValueError(
                f"--models: sweep {sweep.name!r} has no rals cells (methods {list(sweep.grid.method)}), "
                "so it uses no models; drop --models"
            )
        sweep = dataclasses.replace(sweep, model=sweep.model | {"file": args.models})
    g = sweep.grid
    procs = "" if jax.process_count() == 1 else f" of process {jax.process_index()} of {jax.process_count()}"
    print(
        f"sweep {sweep.name!r}: {' x '.join(map(str, g.shape))} cells ({' x '.join(g.names)}) x {g.n_launches} "
        f"launches = {g.n_episodes:,} episodes on {jax.local_device_count()} device(s){procs} -> {args.out}",
        flush=True,
    )
    t = time.perf_counter()
    ds = run_sweep(sweep, args.out, progress=not args.quiet)
    if jax.process_index() == 0:  # every process has the whole result; one prints it
        print(format_summary(ds))
        print(f"wrote {args.out}/results.nc and {args.out}/summary.csv ({time.perf_counter() - t:.1f} s)")
    return 0


def _use_every_core() -> None:
    """One XLA host device per core (:func:`rals_jax.use_all_cores`), so independent chunks run concurrently.

    Called in-process after JAX has started (tests, notebooks), the command
    keeps the devices it finds: the count is fixed once the backend runs,
    and outcomes do not depend on it. An explicit XLA_FLAGS setting wins.
    """
    from rals_jax.devices import backend_started, use_all_cores

    if not backend_started():
        use_all_cores()


def _command(sub, name: str, summary: str) -> argparse.ArgumentParser:
    """A sub-command whose ``-h`` starts with the line ``rals-jax -h`` lists for it."""
    return sub.add_parser(name, help=summary, description=summary[0].upper() + summary[1:] + ".")


def build_parser() -> argparse.ArgumentParser:
    """The ``rals-jax`` argument parser, every sub-command included (nothing runs)."""
    from rals_jax.config import StaticConfig

    parser = Parser(prog="rals-jax", description=DESCRIPTION)
    sub = parser.add_subparsers(dest="cmd", required=True, metavar="COMMAND")
    _add_demo(sub, StaticConfig().horizon_steps)
    _add_bench(sub)
    _add_sweep(sub)
    from rals_jax.cli.reproduce import add_reproduce_parser
    from rals_jax.cli.train import add_train_parser

    for p in (add_train_parser(sub), add_reproduce_parser(sub)):
        if p.description is None:  # made by other modules: the summary line they gave, as _command does
            summary = next(a.help for a in sub._choices_actions if a.dest == p.prog.split()[-1])
            p.description = summary[0].upper() + summary[1:] + "."
    return parser


def _add_demo(sub, horizon: int) -> None:
    """``rals-jax demo``; ``horizon``: the largest switching time S, samples."""
    d = _command(sub, "demo", "classical vs oracle on the paper's defaults, plus one episode as a PNG")
    d.add_argument(
        "--launches", type=int_arg(1, MAX_LAUNCHES), default=1000, metavar="N", help="valid launches to simulate"
    )
    d.add_argument("--snr", type=traced_arg("snr_db", 40), default=40.0, metavar="DB", help="signal-to-noise ratio, dB")
    d.add_argument(
        "--vmax",
        type=real_arg(0.0, lo_open=True, unit="deg/s", example=135),
        default=135.0,
        metavar="DEG_S",
        help="joint-velocity limit, deg/s",
    )
    int_option(d, "--switch", 1, horizon, 20, f"switching time S, flight samples (1 .. {horizon})", metavar="S")
    d.add_argument("--seed", type=seed_arg, default=0, help="PRNG seed, 0 .. 2**32 - 1")
    d.add_argument(
        "--out",
        default="demo_episode.png",
        metavar="FILE",
        help="image file (.png added if there is no extension; a directory: demo_episode.png in it)",
    )
    d.set_defaults(func=_demo)


def _add_bench(sub) -> None:
    """``rals-jax bench``: the rollout benchmark, or with ``--grid`` the grid engine's."""
    b = _command(sub, "bench", "episodes/s of the JAX rollout vs the numpy reference")
    int_option(b, "--sizes", 1, MAX_LAUNCHES, [1000, 10_000, 100_000], "batch sizes to time, episodes", nargs="+")
    b.add_argument("--method", default="classical", choices=BENCH_METHODS, help="the method to time")
    for name, example, metavar, text in BENCH_WORLD:
        flag = "--" + name.replace("_", "-")
        b.add_argument(flag, type=traced_arg(name, example), default=None, metavar=metavar, help=text)
    b.add_argument(
        "--repeats", type=int_arg(1, MAX_REPEATS), default=3, metavar="N", help="timed runs per size (the best is kept)"
    )
    # The reference runs on the benchmark's 1000 sampled launches.
    int_option(b, "--ref-episodes", 1, 1000, 10, "episodes of the numpy reference to time, 1 .. 1000")
    b.add_argument("--json", default=None, metavar="FILE", help="also write the results as JSON (default: do not)")
    b.add_argument("--grid", action="store_true", help="time the paper's figure slices through the grid engine")
    b.add_argument("--full", action="store_true", help="with --grid: also run the full Cartesian grid once")
    int_option(b, "--launches", 1, 1_000_000, None, "with --grid: launches per cell (default 1000)")
    b.add_argument("--models", default=None, metavar="FILE", help="with --grid: model file (default: train them first)")
    b.set_defaults(func=_bench)


def _add_sweep(sub) -> None:
    """``rals-jax sweep``: a sweep file into a resumable results directory, over one or several processes."""
    w = _command(sub, "sweep", "evaluate a sweep file's grid into a (resumable) results directory")
    w.add_argument("sweep_file", help="TOML sweep definition (see sweeps/README.md)")
    w.add_argument("--out", required=True, metavar="DIR", help="results directory (rerun to resume)")
    int_option(w, "--launches", 1, 10**9, None, "launches per cell (default: the file's n_launches)")
    w.add_argument(
        "--models",
        default=None,
        metavar="FILE",
        help="model file to load instead of training (default: the file's [model] file, else train them, "
        "cached in --out)",
    )
    w.add_argument("--quiet", action="store_true", help="no progress bar")
    w.add_argument(
        "--coordinator",
        default=None,
        metavar="HOST:PORT",
        help="HOST:PORT of process 0, to split the sweep over several processes (default $JAX_COORDINATOR_ADDRESS)",
    )
    int_option(
        w, "--num-processes", 1, 65_536, None, "processes in the run, with --coordinator (default $JAX_NUM_PROCESSES)"
    )
    int_option(
        w,
        "--process-id",
        0,
        65_535,
        None,
        "this process, 0 .. N - 1, with --coordinator (default $JAX_PROCESS_ID)",
        metavar="I",
    )
    int_option(w, "--join-timeout", 1, 3600, 60, "seconds to wait for every process", metavar="S")
    w.set_defaults(func=_sweep)


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``rals-jax`` console script; returns the exit status (2: bad input, said on stderr)."""
    _use_every_core()
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as e:  # -h, or a bad argument (already reported in one line): an exit status, in-process too
        return 0 if e.code is None else e.code if isinstance(e.code, int) else 2
    try:
        return int(args.func(args) or 0)
    except (ValueError, TypeError) as err:
        # Bad input, refused by the library before any work; other exceptions are bugs and keep their traceback.
        msg = " ".join(str(err).split())
        print(f"rals-jax: error: {msg}", file=sys.stderr)
        return 2
    except OSError as err:
        # The file system refused a file (permissions, a full disk): the user's to fix, not a bug.
        print(f"rals-jax: error: {' '.join(str(err).split())}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
