"""Speed of the rollout: JAX vs the numpy reference, side by side in one run.

``rals-jax bench`` (or ``python -m rals_jax.bench.rollout``) reports, at the paper's
defaults: full episodes/s and episode-steps/s of the jitted rollout at each
batch size (median of ``repeats`` timed runs after a warm-up), compile time,
peak resident memory, XLA's flop and byte counts per episode-step, the same
machine's measured elementwise ceiling, and the numpy reference's
episodes/s on the same launches.
"""

from __future__ import annotations

import resource
import time

import jax
import jax.numpy as jnp
import numpy as np

from rals_jax.fileio import write_json


def peak_rss_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _tile(launches, n):
    from rals_jax.world.launches import Launches

    reps = -(-n // len(launches))
    tiled = jax.tree_util.tree_map(lambda a: jnp.concatenate([a] * reps)[:n], launches)
    # Distinct indices, so every episode draws its own noise.
    return Launches(
        p0=tiled.p0, v0=tiled.v0, tof=tiled.tof, t_ground=tiled.t_ground, index=jnp.arange(n, dtype=jnp.int32)
    )


def machine_ceiling(n: int = 1 << 22, repeats: int = 5) -> dict:
    """Measured elementwise ceiling of this machine through XLA.

    Returns:
      dict with ``gflops`` (a fused chain of 64 multiply-adds per element,
      compute bound) and ``gbytes_s`` (a streaming a*x + y, memory bound).
    """
    x = jnp.linspace(0.0, 1.0, n, dtype=jnp.float32)
    y = jnp.ones(n, jnp.float32)

    @jax.jit
    def fma_chain(x):
        acc = x
        for _ in range(64):
            acc = acc * 0.999 + 0.001
        return acc

    @jax.jit
    def axpy(x, y):
        return 1.0001 * x + y

    def med(f, *a):
        jax.block_until_ready(f(*a))
        ts = []
        for _ in range(repeats):
            t = time.perf_counter()
            jax.block_until_ready(f(*a))
            ts.append(time.perf_counter() - t)
        return float(np.median(ts))

    return {"gflops": 128 * n / med(fma_chain, x) / 1e9, "gbytes_s": 12 * n / med(axpy, x, y) / 1e9}


def cost_per_episode_step(config, n: int = 4096, method="oracle") -> dict:
    """XLA's flops and bytes accessed per episode-step, from one compiled batched step.

    (A while loop's body is counted once by XLA's cost analysis, so the
    whole rollout's count says little; one step of the batch is exact.)
    ``method``'s stages in the world ``config`` asks for (drag, latency, drops).
    """
    from rals_jax.sim.episode import init_batch, step, uniform_cells
    from rals_jax.sim.methods import PAPER_WORLD, as_method, resolve_world, world_needs
    from rals_jax.world.launches import sample_launches

    la = _tile(sample_launches(jax.random.key(0), 256, config), n)
    p0, v0, tg = la.p0, la.v0, la.t_ground
    params, static = config.params, config.static
    cells = uniform_cells(n, params, True, p0.dtype)
    world = resolve_world(PAPER_WORLD, *world_needs({k: np.asarray(v) for k, v in cells.values.items()}))
    prog = as_method(method).program(world)
    # A release estimate with a variance: the fused prior is exercised too.
    est = jnp.concatenate([p0, v0, jnp.full((n, 6), 1e-3, p0.dtype)], axis=-1)
    eps, carry = init_batch(prog, p0, v0, tg, est, cells, params, static)
    channels = 3 + world.observer.drops
    zeros = jnp.zeros(n)
    z = (
        tuple(zeros for _ in range(channels))
        if world.observer.delay is None
        else jnp.zeros((n, static.horizon_steps, channels))
    )

    def one(eps, carry, z):
        return jax.vmap(lambda e, c, zz: step(prog, e, c, jnp.int32(30), zz, params, static)[0])(eps, carry, z)

    ca = jax.jit(one).lower(eps, carry, z).compile().cost_analysis()
    ca = ca[0] if isinstance(ca, list) else ca
    return {"flops_per_episode_step": float(ca["flops"]) / n, "bytes_per_episode_step": float(ca["bytes accessed"]) / n}


def _useful_steps(out, launches, config) -> float:
    """Mean control instants an episode needs: to its catch or until the ball is out of reach."""
    from rals_jax.world.flight import parabola_exit_time

    static = config.static
    t_exit = np.asarray(parabola_exit_time(launches.p0, launches.v0, launches.t_ground, config.params))
    last = np.minimum(np.ceil(t_exit / static.dt) - 1, static.horizon_steps - 1)
    last = np.where(np.asarray(out.caught), np.asarray(out.catch_step), last)
    return float(np.mean(last - static.first_step + 1))


def _last_hand_sample(obs):
    """The benchmark's predictor for the methods that need one: the last observed hand state.

    The rollout's cost does not depend on how good the release estimate is,
    only on the stages; the benchmark needs no trained model.
    """
    return obs[-1]


def run_bench(
    sizes=(1000, 10_000, 100_000),
    method: str = "classical",
    repeats: int = 3,
    ref_episodes: int = 10,
    json_out: str | None = None,
    world: dict | None = None,
) -> dict:
    """Run the benchmark and print a table; returns the numbers.

    ``world``: the knobs of docs/model.md §11 (``drag_k`` 1/m, ``latency_s``
    s, ``drop_p``), default the paper's world. Methods that need a
    predictor use the last observed hand state (:func:`_last_hand_sample`).
    """
    from rals_jax.bench.grid import compile_times
    from rals_jax.config import paper
    from rals_jax.sim.methods import as_method
    from rals_jax.world.launches import sample_launches

    world = dict(world or {})
    cfg = paper(**world)
    m = as_method(method)
    pred = _last_hand_sample if m.needs_predictor else None
    steps = cfg.static.n_steps  # the most an episode can take
    base = sample_launches(jax.random.key(0), 1000, cfg)
    key = jax.random.key(1)
    results = {
        "method": method,
        "world": world,
        "device": str(jax.devices()[0]),
        "steps_per_episode": steps,
        "sizes": [],
    }
    knobs = ", ".join(f"{k} {v:g}" for k, v in world.items()) or "paper world"
    print(
        f"rals-jax bench: method {method}, paper defaults ({knobs}), {steps} control instants per episode, "
        f"device {jax.devices()[0]}, {jax.device_count()} device(s)"
    )
    # Every batch size runs the same fixed-shape chunk kernel: one compile, timed once.
    times = compile_times(cfg, method=method, models=pred)
    results["compile_s"] = times["rollout_s"]
    results["compile"] = times
    _print_compile_times(times)
    results["sizes"] = _time_sizes(base, key, cfg, method, pred, sizes, repeats)
    ref_rate = _reference_rate(base, key, cfg, method, m.anticipates, ref_episodes, world)
    results["reference_episodes_per_s"] = ref_rate
    best = max(r["episodes_per_s"] for r in results["sizes"])
    results["speedup_vs_reference"] = best / ref_rate
    print(
        f"numpy reference: {ref_rate:.2f} episodes/s ({ref_episodes} episodes); JAX/reference = {best / ref_rate:,.0f}x"
    )
    results |= _roofline(cfg, method, results["sizes"])
    if json_out:
        write_json(json_out, results)
    return results


def _print_compile_times(times: dict) -> None:
    print(
        f"rollout (the method's loop program) compile, serves every batch size: {times['rollout_s']:.2f} s "
        f"(lower {times['rollout_lower_s']:.2f} s, XLA {times['rollout_xla_s']:.2f} s); shared by every "
        f"method: flight draws {times['draws_s']:.2f} s, episode constants + scoring {times['world_s']:.2f} s; "
        f"whole chunk kernel {times['serial_s']:.2f} s one program after another, {times['chunk_s']:.2f} s "
        "compiled concurrently (a first call)"
    )


def _time_sizes(base, key, cfg, method: str, pred, sizes, repeats: int) -> list[dict]:
    """Per batch size: the first call (s), the median of ``repeats`` runs (s), episodes/s and memory; printed."""
    from rals_jax.engine.simulate import simulate

    print(f"{'batch':>8} {'first s':>9} {'run s':>8} {'episodes/s':>11} {'ep-steps/s':>11} {'peak RSS MiB':>12}")
    rss0 = peak_rss_mib()
    rows = []
    for n in sizes:
        la = _tile(base, n)
        t = time.perf_counter()
        out = jax.block_until_ready(simulate(key, la, cfg, method, pred))  # the first batch size also compiles
        t_first = time.perf_counter() - t
        mean_steps = _useful_steps(out, la, cfg)
        ts = []
        for _ in range(repeats):
            t = time.perf_counter()
            jax.block_until_ready(simulate(key, la, cfg, method, pred))
            ts.append(time.perf_counter() - t)
        run = float(np.median(ts))
        row = {
            "batch": n,
            "first_call_s": t_first,
            "run_s": run,
            "runs_s": ts,
            "episodes_per_s": n / run,
            "mean_steps": mean_steps,
            "episode_steps_per_s": n * mean_steps / run,
            "peak_rss_mib": peak_rss_mib(),
            "rss_growth_mib": peak_rss_mib() - rss0,
        }
        rows.append(row)
        print(
            f"{n:>8} {t_first:>9.2f} {run:>8.3f} {n / run:>11.0f} {n * mean_steps / run:>11.3g} "
            f"{row['peak_rss_mib']:>12.0f}"
        )
    return rows


def _reference_rate(base, key, cfg, method: str, anticipates: bool, ref_episodes: int, world: dict) -> float:
    """Episodes/s of the numpy reference on the first ``ref_episodes`` launches of ``base`` and their noise draws.

    Its release estimate is the truth for every anticipating method (its
    speed does not depend on it); the fused prior gets a nominal variance.
    """
    from rals_jax.testing import reference_world
    from rals_jax.world.sensing import drop_uniforms, unit_noise

    idx = base.index[:ref_episodes]
    z_b = np.asarray(jax.vmap(lambda i: unit_noise(key, i, cfg.static)[1])(idx))
    u = np.asarray(jax.vmap(lambda i: drop_uniforms(key, i, cfg.static))(idx))
    p0, v0 = np.asarray(base.p0, np.float64), np.asarray(base.v0, np.float64)
    t = time.perf_counter()
    for i in range(ref_episodes):
        est = None if not anticipates else np.concatenate([p0[i], v0[i]])
        reference_world.simulate_episode_world(
            p0[i],
            v0[i],
            method,
            z_b[i],
            u[i],
            40.0,
            np.radians(135.0),
            20,
            release_estimate=est,
            release_var=np.full(6, 1e-3),
            **world,
        )
    return ref_episodes / (time.perf_counter() - t)


def _roofline(cfg, method: str, sizes: list[dict]) -> dict:
    """XLA's cost per episode-step, this machine's ceiling and what the fastest batch size achieved; printed."""
    cost = cost_per_episode_step(cfg, method=method)
    ceil = machine_ceiling()
    top = max(sizes, key=lambda r: r["episodes_per_s"])
    achieved_flops = cost["flops_per_episode_step"] * top["episode_steps_per_s"] / 1e9
    achieved_bw = cost["bytes_per_episode_step"] * top["episode_steps_per_s"] / 1e9
    print(
        f"XLA cost: {cost['flops_per_episode_step']:.0f} flops and {cost['bytes_per_episode_step']:.0f} bytes "
        f"per episode-step; an episode needs {top['mean_steps']:.0f} control instants on average"
    )
    print(
        f"machine ceiling (measured): {ceil['gflops']:.1f} GFLOP/s fused FMA, {ceil['gbytes_s']:.1f} GB/s stream; "
        f"achieved {achieved_flops:.2f} GFLOP/s ({achieved_flops / ceil['gflops']:.0%}), "
        f"{achieved_bw:.2f} GB/s ({achieved_bw / ceil['gbytes_s']:.0%})"
    )
    return cost | {"machine": ceil, "achieved_gflops": achieved_flops, "achieved_gbytes_s": achieved_bw}


if __name__ == "__main__":
    run_bench()
