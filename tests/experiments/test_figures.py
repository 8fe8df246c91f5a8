"""The demo-episode figure draws the arm where the package's kinematics put it.

An independent check, not a snapshot: the arm lines are read back from the
matplotlib Axes of :func:`rals_jax.experiments.figures.plot_episode` (side
view (a) for x and z, top view (d) for y) and compared with
:func:`rals_jax.robot.kinematics.forward_kinematics` of the traced joint
angles at the instants the legend names, with the elbow from the arm's
formula (docs/model.md §2) written out here, and with the base and shoulder.
The episode is a made-up trace (a straight joint-space move), so the test
needs no simulation.
"""

from __future__ import annotations

import re
from types import SimpleNamespace

import numpy as np
import pytest
from matplotlib.colors import to_rgba

from rals_jax.ballistics import ball_position
from rals_jax.config import paper
from rals_jax.experiments.figures import METHOD_COLORS, METHOD_LABELS, plot_episode
from rals_jax.robot.kinematics import forward_kinematics

P0 = np.array([3.0, 0.2, 1.2])
V0 = np.array([-4.5, -0.3, 3.0])


def _episode(cfg, q_end, start_s: float, caught: bool, t_ground: float):
    """A made-up trace: the arm rests until ``start_s``, then moves linearly in joint space to ``q_end``."""
    dt = float(cfg.static.dt)
    g = float(cfg.params.g)
    t = np.arange(-0.05, t_ground + dt / 2, dt)
    q0 = np.asarray(cfg.params.robot.q0, np.float64)
    frac = np.clip((t - start_s) / (t_ground - 0.05 - start_s), 0.0, 1.0)[:, None]
    q = q0 + frac * (np.asarray(q_end) - q0)
    target = np.broadcast_to(np.asarray(ball_position(P0, V0, t_ground - 0.05, g), np.float64), (len(t), 3)).copy()
    on = t >= start_s
    tr = SimpleNamespace(
        t=t,
        q=q,
        target=target,
        has_target=on,
        p_hat=np.broadcast_to(P0 + 0.01, (len(t), 3)).copy(),
        v_hat=np.broadcast_to(V0, (len(t), 3)).copy(),
        has_estimate=on,
    )
    out = SimpleNamespace(
        caught=np.bool_(caught),
        catch_time_s=np.float64(t_ground - 0.05 if caught else -1.0),
        start_time_s=np.float64(start_s),
    )
    return tr, out


def _arm_lines(ax, color) -> list[np.ndarray]:
    """(4, 2) point arrays of the arm lines of one colour in an Axes (solid lines with round markers)."""
    rgba = to_rgba(color)
    return [
        np.asarray(line.get_xydata(), np.float64)
        for line in ax.get_lines()
        if line.get_marker() == "o" and line.get_linestyle() == "-" and to_rgba(line.get_color()) == rgba
    ]


def _panel(fig, tag: str):
    (ax,) = [ax for ax in fig.axes if ax.get_title().startswith(tag)]
    return ax


@pytest.fixture(scope="module")
def drawn():
    cfg = paper()
    t_ground = 0.9
    traces, outcomes = {}, {}
    for method, q_end, start, caught in (
        ("classical", [0.4, 1.1, 0.6], 0.12, False),
        ("oracle", [-0.3, 0.8, 1.2], 0.05, True),
    ):
        traces[method], outcomes[method] = _episode(cfg, q_end, start, caught, t_ground)
    fig = plot_episode(None, cfg, P0, V0, t_ground, traces, outcomes, "test")
    return cfg, traces, fig


def test_arm_in_the_first_panel_matches_forward_kinematics(drawn):
    cfg, traces, fig = drawn
    robot = cfg.params.robot
    base = np.asarray(robot.base, np.float64)
    l1, l2, l3 = (float(v) for v in np.asarray(robot.links))
    side, top = _panel(fig, "(a)"), _panel(fig, "(d)")
    assert side is fig.axes[0]
    _, labels = side.get_legend_handles_labels()
    for method, tr in traces.items():
        xz, xy = _arm_lines(side, METHOD_COLORS[method]), _arm_lines(top, METHOD_COLORS[method])
        assert len(xz) == len(xy) >= 2, f"{method}: arm drawn {len(xz)} times in (a), {len(xy)} in (c)"
        # The instants the legend names for this method's arm, in drawing order.
        (label,) = [lab for lab in labels if lab.startswith(f"{METHOD_LABELS[method]}: arm at t = ")]
        named = [float(v) for v in re.findall(r"-?\d+\.\d+", label)]
        assert len(named) == len(xz)
        ee_all = np.asarray(forward_kinematics(np.asarray(tr.q, np.float32), robot), np.float64)
        for n, (a, c) in enumerate(zip(xz, xy, strict=True)):
            assert a.shape == c.shape == (4, 2)
            np.testing.assert_allclose(a[:, 0], c[:, 0], atol=1e-12)  # both views share x
            pts = np.column_stack([a[:, 0], c[:, 1], a[:, 1]])  # (4, 3): base, shoulder, elbow, end effector
            # The instant drawn: the trace sample whose end effector is the drawn one; it is the named one.
            k = int(np.argmin(np.linalg.norm(ee_all - pts[3], axis=1)))
            assert f"{tr.t[k]:.2f}" == f"{named[n]:.2f}", (method, n, tr.t[k], named)
            np.testing.assert_allclose(pts[3], ee_all[k], atol=2e-6)
            q1, q2, _ = tr.q[k]
            r, d = l2 * np.sin(q2), l2 * np.cos(q2)  # the elbow: the arm without its last link
            elbow = base + np.array([r * np.cos(q1), r * np.sin(q1), -(l1 + d)])
            np.testing.assert_allclose(pts[2], elbow, atol=2e-6)
            np.testing.assert_allclose(pts[1], base - [0.0, 0.0, l1], atol=1e-6)
            np.testing.assert_allclose(pts[0], base, atol=1e-6)
            np.testing.assert_allclose(np.linalg.norm(pts[3] - pts[2]), l3, atol=5e-6)


def test_the_arm_moves_between_the_drawn_instants(drawn):
    """Each method's arm is drawn at distinct poses: the first at the start of its move, the last at its end."""
    cfg, traces, fig = drawn
    side = _panel(fig, "(a)")
    for method, tr in traces.items():
        ee = np.array([line[3] for line in _arm_lines(side, METHOD_COLORS[method])])
        assert np.all(np.linalg.norm(np.diff(ee, axis=0), axis=1) > 1e-3), method
        rest = np.asarray(forward_kinematics(np.asarray(tr.q[0], np.float32), cfg.params.robot), np.float64)
        np.testing.assert_allclose(ee[0], rest[[0, 2]], atol=2e-6)


def test_writes_the_format_its_name_asks_for(drawn, tmp_path):
    cfg, traces, _ = drawn
    outcomes = {m: SimpleNamespace(caught=np.bool_(False), catch_time_s=-1.0, start_time_s=0.05) for m in traces}
    plot_episode(tmp_path / "e.png", cfg, P0, V0, 0.9, traces, outcomes)
    plot_episode(tmp_path / "e.svg", cfg, P0, V0, 0.9, traces, outcomes)
    assert (tmp_path / "e.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert b"<svg" in (tmp_path / "e.svg").read_bytes()[:1000]


def test_panels_in_reading_order(drawn):
    """(a), (b), ... run left to right, then top to bottom."""
    _, _, fig = drawn
    titled = [ax for ax in fig.axes if re.match(r"\([a-z]\)", ax.get_title())]
    # By the grid cell each panel starts in: row, then column.
    spec = {ax: ax.get_subplotspec() for ax in titled}
    order = sorted(titled, key=lambda ax: (spec[ax].rowspan.start, spec[ax].colspan.start))
    assert [ax.get_title()[:3] for ax in order] == ["(a)", "(b)", "(c)", "(d)", "(e)"]


def _text_boxes(fig):
    """Window extents of the figure's titles, axis labels, free texts and legend entries (not tick labels)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(fig).draw()
    renderer = fig.canvas.get_renderer()
    texts = [fig._suptitle] if fig.get_suptitle() else []
    for ax in fig.axes:
        texts += [ax.title, ax.xaxis.label, ax.yaxis.label, *ax.texts]
    for legend in fig.legends + [ax.get_legend() for ax in fig.axes if ax.get_legend()]:
        texts += legend.get_texts()
    return [(t.get_text(), t.get_window_extent(renderer)) for t in texts if t.get_visible() and t.get_text()]


def test_labels_do_not_overlap(drawn):
    _, _, fig = drawn
    boxes = _text_boxes(fig)
    assert len(boxes) > 15
    clash = [(a, b) for i, (a, ba) in enumerate(boxes) for b, bb in boxes[i + 1 :] if ba.overlaps(bb)]
    assert not clash, clash


def _tiny_result():
    import xarray as xr

    dims = ("method_name", "snr_db", "vmax_deg_s", "switch_samples", "launch")
    caught = np.zeros((2, 1, 2, 3, 16), bool)
    caught[1, ..., :12] = True
    cause = np.where(caught, 0, 2).astype("int8")
    coords = {"method_name": ["classical", "rals"], "snr_db": [40.0], "vmax_deg_s": [90.0, 135.0]}
    coords["switch_samples"] = [1, 20, 40]
    return xr.Dataset({"caught": (dims, caught), "cause": (dims, cause)}, coords=coords)


def test_a_small_run_says_so_on_the_figure():
    from rals_jax.experiments.figures import plot_switching_time, small_run_note

    note = small_run_note(16)
    assert note.startswith("small run: 16 launches per cell") and "not the paper's size" in note
    plain = plot_switching_time(_tiny_result())
    noted = plot_switching_time(_tiny_result(), note=note)
    assert noted.get_suptitle().endswith(f"\n{plain.get_suptitle()}")
    assert " ".join(noted.get_suptitle().splitlines()).startswith(f"[{note}]")
    assert noted._suptitle.get_fontsize() == plain._suptitle.get_fontsize()
    boxes = _text_boxes(noted)
    (title,) = [box for text, box in boxes if text.startswith("[small run")]
    assert not [text for text, box in boxes if not text.startswith("[small run") and box.overlaps(title)]


@pytest.mark.parametrize(
    "bad, error, match",
    [
        (0, ValueError, "n_launches must be a positive whole number"),
        (2.5, ValueError, "n_launches must be a positive whole number"),
        (True, ValueError, "n_launches must be a positive whole number"),
    ],
)
def test_small_run_note_refuses_bad_sizes(bad, error, match):
    from rals_jax.experiments.figures import small_run_note

    with pytest.raises(error, match=match):
        small_run_note(bad)


def test_a_note_must_be_text():
    from matplotlib.figure import Figure

    from rals_jax.experiments.figures import add_note

    with pytest.raises(TypeError, match="note must be a str"):
        add_note(Figure(), 3)


def test_a_note_fits_a_narrow_figure(tmp_path):
    """Wrapped to the figure's width: every line of the title lies inside the figure."""
    from rals_jax.experiments.figures import plot_joint_velocity, small_run_note

    fig = plot_joint_velocity(_tiny_result().isel(switch_samples=[1]), note=small_run_note(16))
    (title,) = [box for text, box in _text_boxes(fig) if text.startswith("[small run")]
    assert title.x0 >= 0 and title.x1 <= fig.bbox.width


def test_every_rate_line_has_its_interval():
    """The oracle is drawn without a band, but with error bars (its 95 % interval), and the title says so."""
    from rals_jax.experiments.figures import plot_joint_velocity

    ds = _tiny_result()
    oracle = ds.isel(method_name=[1]).assign_coords(method_name=["oracle"])
    import xarray as xr

    fig = plot_joint_velocity(xr.concat([ds, oracle], dim="method_name").isel(switch_samples=[1]))
    (ax,) = fig.axes
    assert len(ax.collections) == 3  # two bands and the oracle's bars
    assert "bands and bars: 95 % Wilson intervals" in fig.get_suptitle()
