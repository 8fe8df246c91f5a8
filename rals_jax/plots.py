"""Figures a person can read: one episode, drawn from its trace."""

from __future__ import annotations

import numpy as np

from rals_jax.config import Config
from rals_jax.launches import ball_position


def _arm_points(q: np.ndarray, robot) -> np.ndarray:
    """(4, 3) base, shoulder, elbow, end effector of joint angles q (rad)."""
    l1, l2, l3 = (float(x) for x in robot.links)
    base = np.asarray(robot.base, np.float64)
    q1, q2, q3 = q
    shoulder = base - [0, 0, l1]
    u = np.array([np.cos(q1), np.sin(q1), 0.0])
    elbow = shoulder + l2 * np.sin(q2) * u - [0, 0, l2 * np.cos(q2)]
    ee = elbow + l3 * np.sin(q2 + q3) * u - [0, 0, l3 * np.cos(q2 + q3)]
    return np.stack([base, shoulder, elbow, ee])


def plot_episode(path, config: Config, p0, v0, t_ground, traces: dict, outcomes: dict, title: str = "") -> None:
    """Side (x-z) and top (x-y) views of one launch under several methods.

    Args:
      path: PNG file to write.
      p0, v0: (3,) true release state; t_ground: landing time, s.
      traces: method -> :class:`rals_jax.rollout.Trace` of this episode (numpy).
      outcomes: method -> :class:`rals_jax.rollout.Outcome` of this episode (numpy).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    g = float(config.params.g)
    robot = config.params.robot
    ts = np.linspace(0.0, float(t_ground), 300)
    ball = np.asarray(ball_position(np.asarray(p0, np.float64), np.asarray(v0, np.float64), ts, g))
    fig, axes = plt.subplots(1, 3, figsize=(16, 5.0), gridspec_kw={"width_ratios": [1.6, 1, 1]})
    views = [
        (0, 2, "z (m)", None, None),
        (0, 2, "z (m)", (-0.8, 1.0), (0.9, 2.1)),
        (0, 1, "y (m)", (-0.8, 1.0), (-0.9, 0.9)),
    ]
    colours = {"classical": "tab:orange", "oracle": "tab:green", "rals": "tab:blue"}
    for ax, (i, j, lab, xl, yl) in zip(axes, views, strict=True):
        ax.plot(ball[:, i], ball[:, j], "k-", lw=2, label="true ball path")
        for method, tr in traces.items():
            col = colours.get(method, "tab:gray")
            out = outcomes[method]
            # The estimate in use when the arm was last re-targeted.
            has = np.nonzero(tr.has_estimate)[0]
            if has.size:
                # The estimate in use when the last target was chosen (the
                # trace goes on past the episode's end with a frozen state).
                moved_target = np.nonzero(np.any(np.diff(tr.target, axis=0) != 0, axis=1))[0]
                k = moved_target[-1] + 1 if moved_target.size else has[0]
                if out.caught:
                    k = min(k, int(np.searchsorted(tr.t, out.catch_time_s)) - 1)
                k = max(min(k, len(tr.t) - 1), has[0])
                pred = np.asarray(ball_position(tr.p_hat[k], tr.v_hat[k], ts, g))
                ax.plot(
                    pred[:, i],
                    pred[:, j],
                    "--",
                    color=col,
                    lw=1,
                    label=f"{method}: predicted path at t = {tr.t[k]:.2f} s",
                )
            for frac in (0.0, 0.33, 0.66, 1.0):
                kk = int(frac * (len(tr.t) - 1))
                if out.caught:
                    kk = min(kk, int(round(out.catch_time_s / config.static.dt)) - config.static.first_step)
                pts = _arm_points(tr.q[max(kk, 0)], robot)
                ax.plot(pts[:, i], pts[:, j], "-o", color=col, ms=3, alpha=0.25 + 0.6 * frac)
            if tr.has_target.any():
                tgt = tr.target[-1]
                ax.plot(
                    tgt[i],
                    tgt[j],
                    "x",
                    color=col,
                    ms=10,
                    mew=2,
                    label=f"{method}: {'caught' if out.caught else 'missed'} (last target)",
                )
        ax.set_xlabel("x (m), toward the thrower")
        ax.set_ylabel(lab)
        ax.grid(alpha=0.3)
        if xl is not None:
            ax.set_xlim(*xl)
            ax.set_ylim(*yl)
        ax.set_aspect("equal")
    axes[0].set_ylim(0.0, max(2.0, float(ball[:, 2].max()) + 0.2))
    axes[0].legend(fontsize=7, loc="lower left")
    axes[0].set_title("side view (arm at 4 instants, faint = early)")
    axes[1].set_title("side view, near the robot")
    axes[2].set_title("top view, near the robot")
    fig.suptitle(title or "one episode")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
