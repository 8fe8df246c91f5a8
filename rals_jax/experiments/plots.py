"""Figures a person can read: one episode, drawn from its trace (``rals-jax demo``)."""

from __future__ import annotations

import os

import jax
import jax.numpy as jnp
import numpy as np

from rals_jax.ballistics import ball_position, distance_to_path
from rals_jax.config import Config
from rals_jax.experiments.figures import METHOD_COLORS, METHOD_LABELS
from rals_jax.robot.kinematics import forward_kinematics

#: Error floor of the log-scale error panel, mm (an exact prediction is drawn there).
ERROR_FLOOR_MM = 0.1


def arm_points(q: np.ndarray, robot) -> np.ndarray:
    """Base, shoulder, elbow and end-effector positions of joint angles q.

    The elbow is the end effector of the same arm with l3 = 0, both from
    :func:`rals_jax.robot.kinematics.forward_kinematics`.

    Args:
      q: (..., 3) joint angles, rad.
      robot: :class:`rals_jax.config.RobotParams`.

    Returns:
      (..., 4, 3) positions, m.
    """
    q = jnp.asarray(q)
    elbow = forward_kinematics(q, robot.replace(links=jnp.asarray(robot.links) * jnp.array([1.0, 1.0, 0.0])))
    ee = forward_kinematics(q, robot)
    fixed = jnp.stack([jnp.asarray(robot.base, q.dtype), jnp.asarray(robot.shoulder, q.dtype)])
    fixed = jnp.broadcast_to(fixed, q.shape[:-1] + (2, 3))
    return np.asarray(jnp.concatenate([fixed, elbow[..., None, :], ee[..., None, :]], axis=-2), np.float64)


def _end_index(tr, out, dt: float, t_ground: float) -> int:
    """Last instant of the episode: the catch, else the last instant the arm moved (its state is frozen after)."""
    if out.caught:
        return int(np.clip(np.searchsorted(tr.t, float(out.catch_time_s) - 1e-6 * dt), 0, len(tr.t) - 1))
    moved = np.nonzero(np.any(np.diff(tr.q, axis=0) != 0, axis=1))[0]
    last = moved[-1] + 1 if moved.size else 0
    return int(min(max(last, np.searchsorted(tr.t, 0.0)), np.searchsorted(tr.t, t_ground), len(tr.t) - 1))


def _instants(tr, out, dt: float, t_ground: float) -> list[int]:
    """Four instants to draw the arm at: when it starts moving, two between, and the episode's end."""
    end = _end_index(tr, out, dt, t_ground)
    start = int(np.searchsorted(tr.t, float(out.start_time_s) - 1e-6 * dt)) if out.start_time_s > -1 else 0
    start = min(start, end)
    return sorted({int(round(start + f * (end - start))) for f in (0.0, 1 / 3, 2 / 3, 1.0)})


def plot_episode(
    path: str | os.PathLike | None,
    config: Config,
    p0,
    v0,
    t_ground: float,
    traces: dict,
    outcomes: dict,
    title: str = "",
):
    """One launch under several methods: the paths, the arm, and the prediction error over time.

    Panels: (a) side view (x-z) of the whole flight; (b) side view and (c)
    top view (x-y) near the robot, with the arm at four instants labelled
    t = ... s (faint = early); (d) the catch-point error, the distance from
    the target in use at each instant to the true ball path (solid, mm, log
    scale; the episode's outcome compares its last value with the catch radius
    to tell a bad prediction from no time), and the end-effector-to-ball
    distance (dotted), against time since release. The predicted paths are
    drawn dashed in (a)-(c), but they lie within millimetres of the true path
    there; (d) is where they differ.

    Args:
      path: PNG file to write, or None.
      config: the configuration of the episode (robot, g, dt, catch radius).
      p0, v0: (3,) true release state, m and m/s; t_ground: landing time, s.
      traces: method -> :class:`rals_jax.sim.rollout.Trace` of this episode (numpy, (K, ...) per field).
      outcomes: method -> :class:`rals_jax.sim.rollout.Outcome` of this episode (numpy scalars).
      title: figure title.

    Returns:
      the :class:`matplotlib.figure.Figure`.
    """
    from matplotlib.figure import Figure
    from matplotlib.patches import Rectangle

    g = float(config.params.g)
    dt = float(config.static.dt)
    radius_mm = 1000 * float(config.params.catch_radius)
    robot = config.params.robot
    base = np.asarray(robot.base, np.float64)
    p0, v0, t_ground = np.asarray(p0, np.float64), np.asarray(v0, np.float64), float(t_ground)
    ts = np.linspace(0.0, t_ground, 400)
    ball = np.asarray(ball_position(p0, v0, ts, g), np.float64)
    to_path = jax.jit(jax.vmap(lambda pt: distance_to_path(pt, jnp.asarray(p0), jnp.asarray(v0), t_ground, g)))

    # The arm at its instants, per method (drawn below), and the zoom box around the arm and the targets.
    instants = {m: _instants(tr, outcomes[m], dt, t_ground) for m, tr in traces.items()}
    poses = {m: arm_points(np.asarray(tr.q)[instants[m]], robot) for m, tr in traces.items()}
    ends = {m: _end_index(tr, outcomes[m], dt, t_ground) for m, tr in traces.items()}
    near = [base[None]] + [p.reshape(-1, 3) for p in poses.values()]
    near += [np.asarray(tr.target)[ends[m]][None] for m, tr in traces.items() if np.asarray(tr.has_target).any()]
    near = np.concatenate(near)
    lo, hi = near.min(axis=0) - 0.15, near.max(axis=0) + 0.15
    mid, half = 0.5 * (lo + hi), np.maximum(0.5 * (hi - lo), 0.35)
    box = {i: (mid[i] - half[i], mid[i] + half[i]) for i in range(3)}
    box[2] = (box[2][0], box[2][1] + 0.1 + 0.06 * len(traces))  # headroom for the time labels of (b)

    fig = Figure(figsize=(16, 9.6), layout="constrained")
    grid = fig.add_gridspec(2, 3, height_ratios=[1.0, 1.25])
    ax_a, ax_e = fig.add_subplot(grid[0, :2]), fig.add_subplot(grid[0, 2])
    ax_b, ax_c, ax_d = (fig.add_subplot(grid[1, j]) for j in range(3))
    views = {ax_a: (0, 2), ax_b: (0, 2), ax_c: (0, 1)}
    for ax, (i, j) in views.items():
        ax.plot(ball[:, i], ball[:, j], "k-", lw=2.2, label="true ball path", zorder=1)
        ax.plot(base[i], base[j], "ks", ms=6, label="robot base", zorder=4)

    for n_method, (method, tr) in enumerate(traces.items()):
        col = METHOD_COLORS.get(method, "tab:gray")
        name = METHOD_LABELS.get(method, method)
        out = outcomes[method]
        t = np.asarray(tr.t, np.float64)
        end = ends[method]
        # Later methods thinner, so a line drawn exactly over another one stays visible.
        lw = max(3.4 - 1.6 * n_method, 1.2)
        has = np.nonzero(np.asarray(tr.has_estimate))[0]
        if has.size:
            # The estimate in use when the last target was chosen (the trace
            # goes on past the episode's end with a frozen state).
            moved_target = np.nonzero(np.any(np.diff(tr.target, axis=0) != 0, axis=1))[0]
            k = moved_target[-1] + 1 if moved_target.size else has[0]
            k = max(min(k, end), has[0])
            pred = np.asarray(ball_position(tr.p_hat[k], tr.v_hat[k], ts, g), np.float64)
            for ax, (i, j) in views.items():
                ax.plot(
                    pred[:, i], pred[:, j], "--", color=col, lw=1.3, label=f"{name}: predicted path (t = {t[k]:.2f} s)"
                )
        kk = instants[method]
        # Time labels in one row per method along the top of (b), in the order of the end effector's x,
        # each with a leader line to its end effector (the poses crowd together near the rest pose).
        row = 0.96 - 0.075 * n_method
        order = np.argsort(poses[method][:, -1, 0], kind="stable")
        centre = float(np.clip((poses[method][:, -1, 0].mean() - box[0][0]) / (box[0][1] - box[0][0]), 0.3, 0.7))
        for slot, n in enumerate(order):
            alpha = 0.25 + 0.75 * n / max(len(kk) - 1, 1)
            ax_b.annotate(
                f"t = {t[kk[n]]:.2f} s",
                (poses[method][n, -1, 0], poses[method][n, -1, 2]),
                xytext=(centre + 0.14 * (slot - 0.5 * (len(kk) - 1)), row),
                textcoords="axes fraction",
                fontsize=7.5,
                color=col,
                ha="center",
                va="top",
                arrowprops={"arrowstyle": "-", "color": col, "lw": 0.6, "alpha": max(alpha, 0.5)},
                zorder=6,
            )
        for n, arm in enumerate(poses[method]):
            alpha = 0.25 + 0.75 * n / max(len(kk) - 1, 1)
            label = f"{name}: arm at t = " + ", ".join(f"{t[m]:.2f}" for m in kk) + " s" if n == len(kk) - 1 else None
            for ax, (i, j) in views.items():
                ax.plot(arm[:, i], arm[:, j], "-o", color=col, ms=3, lw=2, alpha=alpha, label=label, zorder=3)
        if np.asarray(tr.has_target).any():
            tgt = np.asarray(tr.target)[end]
            verdict = "caught" if out.caught else "missed"
            for ax, (i, j) in views.items():
                ax.plot(
                    tgt[i], tgt[j], "x", color=col, ms=10, mew=2, label=f"{name}: {verdict} (last target)", zorder=5
                )

        # (d) the catch-point error, (e) the end effector's distance to the ball, over the episode.
        on = np.asarray(tr.has_target, bool) & (np.arange(len(t)) <= end)
        if on.any():
            err_mm = 1000 * np.asarray(to_path(jnp.asarray(np.asarray(tr.target)[on])), np.float64)
            ax_d.plot(
                t[on], np.maximum(err_mm, ERROR_FLOOR_MM), "-", color=col, lw=lw, alpha=0.85, drawstyle="steps-post"
            )
        flying = (t >= 0) & (np.arange(len(t)) <= end)
        ee = np.asarray(forward_kinematics(jnp.asarray(np.asarray(tr.q)[flying]), robot), np.float64)
        b = np.asarray(ball_position(p0, v0, t[flying], g), np.float64)
        ax_e.plot(t[flying], 1000 * np.linalg.norm(ee - b, axis=1), "-", color=col, lw=lw, alpha=0.85)
        for ax in (ax_d, ax_e):
            if out.caught:
                ax.axvline(float(out.catch_time_s), color=col, lw=0.9, ls=":")

    ax_a.add_patch(
        Rectangle(
            (box[0][0], box[2][0]),
            box[0][1] - box[0][0],
            box[2][1] - box[2][0],
            fill=False,
            ls="--",
            lw=0.8,
            color="0.4",
            label="area of (b)",
        )
    )
    ax_a.set_xlim(min(ball[:, 0].min(), box[0][0]) - 0.2, max(ball[:, 0].max(), box[0][1]) + 0.2)
    ax_a.set_ylim(0.0, max(ball[:, 2].max(), box[2][1]) + 0.15)
    ax_b.set_xlim(*box[0])
    ax_b.set_ylim(*box[2])
    ax_c.set_xlim(*box[0])
    ax_c.set_ylim(*box[1])
    titles = {
        ax_a: "(a) side view, the whole flight (the dashed predicted paths lie within millimetres of it: see (d))",
        ax_b: "(b) side view near the robot; arm at 4 instants (faint = early)",
        ax_c: "(c) top view near the robot",
    }
    for ax, (_, j) in views.items():
        ax.set_xlabel("x (m), toward the thrower")
        ax.set_ylabel("z (m)" if j == 2 else "y (m)")
        ax.grid(alpha=0.3)
        ax.set_aspect("equal")
        ax.set_title(titles[ax], fontsize=10)

    for ax in (ax_d, ax_e):
        ax.axhline(radius_mm, color="0.3", lw=1, ls="-.")
        ax.annotate(
            f"catch radius {radius_mm:g} mm",
            (0.01, radius_mm),
            xycoords=("axes fraction", "data"),
            xytext=(0, 3),
            textcoords="offset points",
            fontsize=8,
            color="0.3",
        )
        ax.axvline(0.0, color="0.5", lw=0.8)
        ax.set_yscale("log")
        ax.set_xlabel("time since release t (s); dotted: catch")
        ax.grid(alpha=0.3, which="both")
    ax_d.set_ylim(bottom=ERROR_FLOOR_MM * 0.8)
    ax_d.set_ylabel("catch-point error (mm, log scale)")
    ax_d.set_title(
        "(d) prediction error: target in use to the true ball path\n"
        f"(a thin line on a thick one: the same target; {ERROR_FLOOR_MM:g} mm = exact)",
        fontsize=10,
    )
    ax_e.set_ylabel("end effector to ball (mm, log scale)")
    ax_e.set_title("(e) distance from the end effector to the ball", fontsize=10)

    handles, labels = ax_a.get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=3, fontsize=8.5, frameon=False)
    fig.suptitle(title or "one episode")
    if path is not None:
        fig.savefig(os.fspath(path), dpi=110)
    return fig
