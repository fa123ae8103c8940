"""Robot geometry for drawing, strobe sample selection, strobe figures and GIF animations."""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pytest
from matplotlib.colors import to_rgb
from matplotlib.figure import Figure
from matplotlib.image import imread
from matplotlib.patches import Polygon
from PIL import Image

from hopper.controllers import make_controller
from hopper.initial_conditions import drop_states
from hopper.integrate import simulate
from hopper.params import ModelParams
from hopper.state import PHI, THETA, X_FT, Y_FT, R, com_positions
from hopper.viz.robot import (
    RobotGeometry,
    body_ends,
    body_outline,
    draw_robot,
    extent,
    robot_points,
    sleeve_outline,
)
from hopper.viz.strobe import (
    frame_indices,
    plot_strobe,
    save_animation,
    save_figure,
    strobe_indices,
)

MODEL = ModelParams()


@pytest.fixture(scope="module")
def run():  # type: ignore[no-untyped-def]
    """A 1 s Raibert run from the hard start, recorded every 1 ms."""
    return simulate(drop_states(0.3, -0.6, MODEL), make_controller("raibert"), model=MODEL,
                    dt=5e-4, horizon=1.0, record_every=2)  # fmt: skip


@pytest.fixture(scope="module")
def fall():  # type: ignore[no-untyped-def]
    """An uncontrolled fall: NaN rows after t_fall."""
    return simulate(drop_states(0.3, -0.6, MODEL), make_controller("none"), model=MODEL,
                    dt=5e-4, horizon=1.0, record_every=2)  # fmt: skip


def _random_states(n: int, seed: int = 7) -> np.ndarray:
    rng = np.random.default_rng(seed)
    x = np.zeros((n, 12))
    x[:, X_FT] = rng.uniform(-2, 2, n)
    x[:, Y_FT] = rng.uniform(-0.1, 1.5, n)
    x[:, THETA] = rng.uniform(-math.pi, math.pi, n)
    x[:, PHI] = rng.uniform(-math.pi, math.pi, n)
    x[:, R] = rng.uniform(0.45, 1.1, n)
    return x


# --------------------------------------------------------------------------- geometry


def test_points_match_the_model_definitions() -> None:
    x = _random_states(50)
    pts = robot_points(x, MODEL)
    # Whole-robot COM against the compiled kinematics of hopper.state.
    np.testing.assert_allclose(pts.com, com_positions(x, MODEL.to_array()), atol=1e-12)
    # Distances and directions from the definitions of model.md §1.
    np.testing.assert_allclose(np.linalg.norm(pts.hip - pts.foot, axis=1), x[:, R])
    np.testing.assert_allclose(np.linalg.norm(pts.body_com - pts.hip, axis=1), MODEL.r2)
    np.testing.assert_allclose(np.linalg.norm(pts.leg_com - pts.foot, axis=1), MODEL.r1)
    d = pts.hip - pts.foot
    # Angles from vertical, positive towards +x: atan2(dx, dy).
    wrapped = np.arctan2(np.sin(x[:, THETA]), np.cos(x[:, THETA]))
    np.testing.assert_allclose(np.arctan2(d[:, 0], d[:, 1]), wrapped)
    # One state gives the same as a row of a batch.
    one = robot_points(x[3], MODEL)
    np.testing.assert_allclose(one.hip, pts.hip[3])


def test_upright_robot() -> None:
    x = np.zeros(12)
    x[Y_FT], x[R] = 0.1, 1.0
    pts = robot_points(x, MODEL)
    np.testing.assert_allclose(pts.hip, [0.0, 1.1])
    np.testing.assert_allclose(pts.body_com, [0.0, 1.1 + MODEL.r2])
    near, far = body_ends(x, MODEL)
    # Default body: from the hip to 2 r2 beyond it.
    np.testing.assert_allclose(near, pts.hip, atol=1e-15)
    np.testing.assert_allclose(far, [0.0, 1.1 + 2 * MODEL.r2])


def test_body_outline_is_a_rectangle_along_the_body() -> None:
    g = RobotGeometry(body_length=0.7, body_width=0.15)
    x = _random_states(20)
    corners = body_outline(x, MODEL, g)
    pts = robot_points(x, MODEL)
    assert corners.shape == (20, 4, 2)
    np.testing.assert_allclose(corners.mean(axis=1), pts.body_com, atol=1e-12)
    long_side = corners[:, 1] - corners[:, 0]
    short_side = corners[:, 2] - corners[:, 1]
    np.testing.assert_allclose(np.linalg.norm(long_side, axis=1), 0.7)
    np.testing.assert_allclose(np.linalg.norm(short_side, axis=1), 0.15)
    # The long side lies along e(phi), the short one across it.
    e = np.stack([np.sin(x[:, PHI]), np.cos(x[:, PHI])], axis=1)
    np.testing.assert_allclose(np.einsum("ij,ij->i", long_side, e), 0.7, atol=1e-12)
    np.testing.assert_allclose(np.einsum("ij,ij->i", short_side, e), 0.0, atol=1e-12)


def test_sleeve_hangs_from_the_hip_and_never_passes_the_foot() -> None:
    g = RobotGeometry()
    x = _random_states(30)
    x[0, R] = 0.2  # shorter than the sleeve
    corners = sleeve_outline(x, MODEL, g)
    pts = robot_points(x, MODEL)
    top = 0.5 * (corners[:, 1] + corners[:, 2])
    bottom = 0.5 * (corners[:, 0] + corners[:, 3])
    np.testing.assert_allclose(top, pts.hip, atol=1e-12)
    length = np.linalg.norm(top - bottom, axis=1)
    np.testing.assert_allclose(length, np.minimum(g.sleeve_length, x[:, R]))


def test_extent_covers_every_part() -> None:
    x = _random_states(10)
    x0, x1, y0, y1 = extent(x, MODEL)
    cloud = np.concatenate([body_outline(x, MODEL).reshape(-1, 2),
                            robot_points(x, MODEL).foot])  # fmt: skip
    assert np.all(cloud[:, 0] >= x0) and np.all(cloud[:, 0] <= x1)
    assert np.all(cloud[:, 1] >= y0) and np.all(cloud[:, 1] <= y1)
    with pytest.raises(ValueError, match="finite"):
        extent(np.full((3, 12), np.nan), MODEL)


def test_geometry_and_shape_checks() -> None:
    with pytest.raises(ValueError, match="body_width"):
        RobotGeometry(body_width=0.0)
    with pytest.raises(ValueError, match="body_length"):
        RobotGeometry(body_length=-1.0)
    with pytest.raises(ValueError, match="states"):
        robot_points(np.zeros(10), MODEL)


def test_draw_robot_places_the_patches() -> None:
    fig = Figure()
    ax = fig.add_subplot()
    x = _random_states(1)[0]
    robot = draw_robot(ax, x, MODEL, facecolor="0.5")
    np.testing.assert_allclose(robot.body.get_xy()[:4], body_outline(x, MODEL))
    np.testing.assert_allclose(robot.foot.center, robot_points(x, MODEL).foot)
    assert robot.body.zorder > robot.leg.zorder


# --------------------------------------------------------------------------- sampling


def test_strobe_indices_are_regular_and_skip_nan() -> None:
    t = np.arange(0, 1.0005, 0.001)
    finite = t <= 0.7304
    idx = strobe_indices(t, finite, 0.1)
    assert np.all(finite[idx])
    # 0, 0.1, ..., 0.7 and the last finite sample 0.730.
    np.testing.assert_allclose(t[idx], [*np.arange(8) * 0.1, 0.730], atol=1e-9)
    idx = strobe_indices(t, finite, 0.1, include_last=False)
    np.testing.assert_allclose(np.diff(t[idx]), 0.1, atol=1e-9)
    # Samples coarser than the interval: each drawn once.
    idx = strobe_indices(t[::200], np.ones(6, bool), 0.05)
    np.testing.assert_array_equal(idx, np.arange(6))
    with pytest.raises(ValueError, match="interval"):
        strobe_indices(t, finite, 0.0)


def test_frame_indices_follow_fps_and_speed() -> None:
    t = np.arange(0, 2.0005, 0.001)
    ft, idx = frame_indices(t, np.ones(t.size, bool), fps=25, speed=2.0)
    assert ft.size == round(2.0 / (2.0 / 25)) + 1
    np.testing.assert_allclose(t[idx], ft, atol=5e-4)
    with pytest.raises(ValueError, match="fps"):
        frame_indices(t, np.ones(t.size, bool), fps=0, speed=1)


# --------------------------------------------------------------------------- strobe figures


def _png_ok(path: Path) -> np.ndarray:
    img = imread(path)[..., :3]
    assert img.shape[0] > 300 and img.shape[1] > 300
    non_white = np.mean(np.any(img < 0.95, axis=-1))
    assert 0.03 < non_white < 0.9
    assert img.std() > 0.05
    return img


def _bodies(ax):  # type: ignore[no-untyped-def]
    return [p for p in ax.patches if p.get_gid() == "robot-body"]


def test_plot_strobe_figure(run, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    figs_before = plt.get_fignums()
    fig = plot_strobe(run.times, run.trajectory, MODEL, interval=0.1, title="hard start")
    assert isinstance(fig, Figure)
    # No pyplot figure was opened (no window, no global state).
    assert plt.get_fignums() == figs_before
    ax = fig.axes[0]
    assert len(fig.axes) == 2  # the axes and the colour bar of time
    assert ax.get_aspect() == 1.0
    assert "[m]" in ax.get_xlabel() and "[m]" in ax.get_ylabel()
    # One body per robot: 11 at 0.1 s over 1 s (the last sample is at 1 s).
    bodies = sorted(_bodies(ax), key=lambda p: p.zorder)
    assert all(isinstance(p, Polygon) for p in bodies)
    assert len(bodies) == len(strobe_indices(run.times, np.ones(run.times.size, bool), 0.1))
    assert len(bodies) == 11
    # White at the start, then darker with every robot, later ones drawn on top.
    shades = [np.mean(to_rgb(p.get_facecolor())) for p in bodies]
    assert shades[0] == pytest.approx(1.0, abs=0.02)
    assert np.all(np.diff(shades) < 0)
    assert shades[-1] > 0.1  # not black: edges stay visible
    # The ground line at y = 0 is inside the view.
    assert ax.get_ylim()[0] < 0 < ax.get_ylim()[1]
    assert any(np.allclose(line.get_ydata(), 0.0) for line in ax.lines)
    path = save_figure(fig, tmp_path / "strobe.png")
    assert path.stat().st_size > 20_000
    _png_ok(path)


def test_plot_strobe_into_given_axes_and_after_a_fall(fall, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    fig = Figure(figsize=(6, 4))
    ax = fig.add_subplot()
    assert np.isnan(fall.trajectory[-1]).all()
    out = plot_strobe(fall.times, fall.trajectory, MODEL, ax=ax, colorbar=False)
    assert out is fig
    assert len(fig.axes) == 1
    n = len(_bodies(ax))
    finite = np.all(np.isfinite(fall.trajectory), axis=1)
    assert n == len(strobe_indices(fall.times, finite, 0.1))
    assert n >= 2
    save_figure(fig, tmp_path / "fall.png")
    _png_ok(tmp_path / "fall.png")


def test_plot_strobe_rejects_bad_input(run) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(ValueError, match="states"):
        plot_strobe(run.times, run.trajectory[:, :10], MODEL)
    with pytest.raises(ValueError, match="times"):
        plot_strobe(run.times[:-1], run.trajectory, MODEL)
    with pytest.raises(ValueError, match="finite"):
        plot_strobe(run.times, np.full_like(run.trajectory, np.nan), MODEL)


# --------------------------------------------------------------------------- animations


def test_save_animation_writes_a_gif(run, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    path = save_animation(run.times, run.trajectory, MODEL, tmp_path / "run.gif", fps=10,
                          speed=1.0, title="hard start")  # fmt: skip
    with Image.open(path) as im:
        assert im.n_frames == 11
        frames = []
        for k in (0, 5, 10):
            im.seek(k)
            frames.append(np.asarray(im.convert("L"), dtype=float))
    # Frames are pictures (not blank) and the robot moves between them.
    assert all(f.std() > 5 for f in frames)
    assert np.abs(frames[0] - frames[2]).mean() > 0.5


def test_save_animation_limits_frames(run, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(ValueError, match="max_frames"):
        save_animation(run.times, run.trajectory, MODEL, tmp_path / "x.gif", fps=30,
                       speed=0.01, max_frames=100)  # fmt: skip
    assert not (tmp_path / "x.gif").exists()


def test_plot_strobe_draws_the_terrain_and_the_pushes(run) -> None:  # type: ignore[no-untyped-def]
    from hopper.world import Push, StepTerrain, World, ground_heights, pack

    world = World(terrain=StepTerrain(height=0.08, width=0.5, seed=3), pushes=(Push(0.5, 1.0),))
    fig = plot_strobe(run.times, run.trajectory, MODEL, interval=0.1, world=world)
    ax = fig.axes[0]
    profiles = [ln for ln in ax.lines if len(ln.get_xdata()) == 4000]
    assert len(profiles) == 1
    x = np.asarray(profiles[0].get_xdata())
    np.testing.assert_array_equal(profiles[0].get_ydata(), ground_heights(x, pack(MODEL, world)))
    assert np.ptp(profiles[0].get_ydata()) > 0.01  # not flat within the view
    assert any("push +1 m/s" in t.get_text() for t in ax.texts)
