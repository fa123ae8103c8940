"""Maps of the region of stability (metric.md §4): grid, agreement with Monte Carlo, symmetry,
saved data, pictures and ``hopper map`` / ``hopper plot map``."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from matplotlib.image import imread

from hopper.analysis.maps import (
    MapData,
    boundary_cells,
    compute_map,
    load_map,
    parse_grid,
)
from hopper.analysis.ros import evaluate_controller
from hopper.analysis.stats import wilson_interval
from hopper.cli import main
from hopper.controllers import make_controller
from hopper.initial_conditions import drop_states, grid_angles, sample_starts
from hopper.integrate import simulate
from hopper.params import ModelParams
from hopper.viz.maps import (
    COLOR_A,
    COLOR_B,
    map_categories,
    plot_map,
    plot_tf_map,
    save_figure,
    save_map_figures,
)

DT = 5e-4
MODEL = ModelParams()
RAIBERT = make_controller("raibert")


@pytest.fixture(scope="module")
def small_map() -> MapData:
    return compute_map(RAIBERT, grid=(24, 12), dt=DT, compare=make_controller("none"), threads=1)


def test_grid_layout_and_cells_replay(small_map: MapData) -> None:
    m = small_map
    phi, alpha = grid_angles(24, 12)
    np.testing.assert_array_equal(m.body_angle, phi)
    np.testing.assert_array_equal(m.hip_angle, alpha)
    assert m.shape == (24, 12) and m.success.dtype == np.bool_
    # Replaying single cells gives the map's numbers: rows are phi, columns phi - theta.
    rng = np.random.default_rng(0)
    for i, j in zip(rng.integers(0, 24, 6), rng.integers(0, 12, 6), strict=True):
        r = simulate(drop_states(*m.cell_angles(i, j)), RAIBERT, dt=DT, horizon=5.0)
        assert r.t_fall == m.t_fall[i, j]
        assert (not r.fell) == m.success[i, j]
    # Upright starts balance (model.md §10); an upside-down body does not.
    centre = np.argmin(np.abs(phi))
    assert m.success[centre].any()
    assert not m.success[0].any() and not m.success[-1].any()
    assert m.success_b is not None and not m.success_b.any()
    assert m.fraction == pytest.approx(np.mean(m.success))


def test_save_and_load_round_trip(small_map: MapData, tmp_path: Path) -> None:
    path = small_map.save(tmp_path / "m")
    back = load_map(tmp_path / "m")
    for name in ("body_angle", "hip_angle", "success", "t_fall", "cause", "success_b", "t_fall_b"):
        np.testing.assert_array_equal(getattr(back, name), getattr(small_map, name))
    assert back.config["grid"] == [24, 12] and back.config["dt"] == DT
    assert back.config["controller"]["name"] == "raibert"
    assert json.loads((tmp_path / "m" / "map.json").read_text())["horizon"] == 5.0
    assert load_map(path).label("b") == "none"
    with pytest.raises(ValueError, match="not a map file"):
        np.savez(tmp_path / "x.npz", body_angle=np.zeros(2))
        load_map(tmp_path / "x.npz")


def test_with_comparison_combines_two_maps(small_map: MapData) -> None:
    a = MapData(
        small_map.body_angle, small_map.hip_angle, small_map.success, small_map.t_fall,
        small_map.cause, config={"horizon": 5.0, "dt": DT, "controller": {"name": "raibert"}},
    )  # fmt: skip
    assert small_map.success_b is not None and small_map.t_fall_b is not None
    assert small_map.cause_b is not None
    b = MapData(
        a.body_angle, a.hip_angle, small_map.success_b, small_map.t_fall_b, small_map.cause_b,
        config={"horizon": 5.0, "dt": DT, "controller": {"name": "none"}},
    )  # fmt: skip
    both = a.with_comparison(b)
    codes = map_categories(both)
    assert set(np.unique(codes)) <= {0, 1}  # none never balances: only A or neither
    assert np.array_equal(codes == 1, a.success)
    other = MapData(a.body_angle, a.hip_angle, a.success, a.t_fall, a.cause, {"horizon": 10.0})
    with pytest.raises(ValueError, match="horizon"):
        a.with_comparison(other)


def test_parse_grid() -> None:
    assert parse_grid("180x90") == (180, 90)
    assert parse_grid(" 24 X 12 ") == (24, 12)
    for bad in ("180", "180x", "0x5", "ax3", "3x-1"):
        with pytest.raises(ValueError):
            parse_grid(bad)


def test_boundary_cells_hand_case() -> None:
    s = np.zeros((6, 5), dtype=bool)
    s[2:4, 1:3] = True
    b = boundary_cells(s)
    # Every cell within one step (8-neighbourhood) of the other outcome, nothing farther away.
    expected = np.zeros_like(s)
    expected[1:5, 0:4] = True
    np.testing.assert_array_equal(b, expected)
    # phi is periodic: a region at the first row touches the last one.
    s2 = np.zeros((6, 5), dtype=bool)
    s2[0, 2] = True
    assert boundary_cells(s2)[-1, 2] and not boundary_cells(s2)[3, 2]


# --------------------------------------------------------------------------- invariants


def _grid_vs_monte_carlo(grid: tuple[int, int], n: int, dt: float) -> None:
    m = compute_map(RAIBERT, grid=grid, dt=dt, threads=1)
    _, _, states = sample_starts(n, np.random.default_rng(2024), MODEL)
    ev = evaluate_controller(RAIBERT, states, dt=dt, threads=1)
    lo, hi = wilson_interval(ev.successes(), n)
    # metric.md §4: the grid's success fraction estimates the same ROS, within two half-widths.
    assert abs(m.fraction - ev.summary()["ros"]) <= 2 * 0.5 * (hi - lo)
    assert 0.05 < m.fraction < 0.2  # metric.md §6: about 10% of random starts


def test_grid_fraction_agrees_with_monte_carlo() -> None:
    _grid_vs_monte_carlo((60, 30), 2000, DT)


@pytest.mark.slow
def test_grid_fraction_agrees_with_monte_carlo_large() -> None:
    _grid_vs_monte_carlo((180, 90), 10_000, 2e-4)


def _point_symmetry(grid: tuple[int, int]) -> None:
    m = compute_map(RAIBERT, grid=grid, dt=DT, threads=1)
    s = m.success
    # Cell centres are symmetric: cell (i, j) sits at (-phi, -(phi - theta)) of (n-1-i, m-1-j).
    np.testing.assert_allclose(m.body_angle, -m.body_angle[::-1], atol=1e-15)
    np.testing.assert_allclose(m.hip_angle, -m.hip_angle[::-1], atol=1e-15)
    mirrored = s[::-1, ::-1]
    mismatch = s != mirrored
    # Mirroring the plant and Raibert's controller maps a start onto its mirror image, so only
    # cells at the edge of the region (where rounding decides) may differ.
    allowed = boundary_cells(s) | boundary_cells(mirrored)
    assert not np.any(mismatch & ~allowed)
    assert mismatch.sum() <= 0.1 * allowed.sum()
    assert s.any()


def test_raibert_map_is_point_symmetric() -> None:
    _point_symmetry((36, 18))


@pytest.mark.slow
def test_raibert_map_is_point_symmetric_large() -> None:
    _point_symmetry((90, 45))


# --------------------------------------------------------------------------- pictures


def _check_picture(path: Path, min_bytes: int = 10_000) -> np.ndarray:
    assert path.exists() and path.stat().st_size > min_bytes
    img = imread(path)
    assert img.ndim == 3 and img.shape[0] > 200 and img.shape[1] > 300
    rgb = img[..., :3]
    assert rgb.std() > 0.05  # not blank
    assert len(np.unique(rgb.reshape(-1, 3), axis=0)) > 8
    return rgb


def _has_colour(rgb: np.ndarray, grey: str, min_pixels: int = 200) -> bool:
    level = float(grey)
    close = np.all(np.abs(rgb - level) < 0.02, axis=-1)
    return int(close.sum()) >= min_pixels


def test_map_pictures(small_map: MapData, tmp_path: Path) -> None:
    paths = save_map_figures(small_map, tmp_path)
    rgb = _check_picture(paths["map"])
    # A (raibert) succeeds alone: its cells are gray; there are no only-B (black) cells, but
    # black text and frame exist, so only check gray here.
    assert _has_colour(rgb, COLOR_A, 10_000)
    _check_picture(paths["tf_map"])


def test_single_controller_map_uses_the_paper_colour(small_map: MapData, tmp_path: Path) -> None:
    single = MapData(
        small_map.body_angle, small_map.hip_angle, small_map.success, small_map.t_fall,
        small_map.cause, config={"horizon": 5.0, "controller": {"name": "raibert"}},
    )  # fmt: skip
    rgb = _check_picture(save_figure(plot_map(single), tmp_path / "single.png"))
    assert _has_colour(rgb, COLOR_B, 10_000)  # Raibert's region black, as in Figure 3
    assert not _has_colour(rgb, COLOR_A, 2000)
    fig = plot_tf_map(single)
    assert len(fig.axes) == 2  # one panel and its colour bar


# --------------------------------------------------------------------------- command line


def test_cli_map_and_redraw(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "map"
    argv = ["map", "--controller", "raibert", "--compare", "none", "--grid", "12x6",
            "--dt", str(DT), "--workers", "1", "--out", str(out), "--json"]  # fmt: skip
    assert main(argv) == 0
    summary = json.loads(capsys.readouterr().out)
    data = load_map(out)
    assert summary["fraction"] == data.fraction and summary["cells"] == 72
    assert summary["paired_cells"]["only_a"] == int(data.success.sum())
    assert data.config["compare"]["name"] == "none" and data.config["grid"] == [12, 6]
    for name in ("map.npz", "map.json", "map.png", "map_tf.png"):
        assert (out / name).exists()
    _check_picture(out / "map.png")
    # Redrawing from the saved data gives the same picture, without simulating.
    assert main(["plot", "map", str(out), "--out", str(tmp_path / "redraw")]) == 0
    assert (tmp_path / "redraw" / "map.png").read_bytes() == (out / "map.png").read_bytes()


def test_cli_map_at_full_resolution_over_a_short_horizon(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # The default grid, 180 x 90 cells, at dt = 2e-4 s (what the slow tests above run for
    # 5 s), over 1 ms (5 steps): the whole pipeline at full resolution in seconds.
    out = tmp_path / "full"
    argv = ["map", "--controller", "raibert", "--dt", "2e-4", "--horizon", "0.001",
            "--workers", "1", "--out", str(out), "--json"]  # fmt: skip
    assert main(argv) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["grid"] == [180, 90] and summary["cells"] == 16_200
    m = load_map(out)
    phi, alpha = grid_angles(180, 90)
    np.testing.assert_array_equal(m.body_angle, phi)
    np.testing.assert_array_equal(m.hip_angle, alpha)
    assert np.diff(phi) == pytest.approx(2 * np.pi / 180) and phi[0] == pytest.approx(
        -np.pi + np.pi / 180
    )
    assert m.shape == (180, 90) and m.t_fall.shape == (180, 90) and m.config["dt"] == 2e-4
    rng = np.random.default_rng(1)
    for i, j in zip(rng.integers(0, 180, 4), rng.integers(0, 90, 4), strict=True):
        r = simulate(drop_states(*m.cell_angles(i, j)), RAIBERT, dt=2e-4, horizon=0.001)
        assert r.t_fall == m.t_fall[i, j] and (not r.fell) == m.success[i, j]
    for name in ("map.png", "map_tf.png"):
        _check_picture(out / name)


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["map", "--controller", "raibert", "--grid", "12by6"], "--grid 12by6"),
        (["map", "--controller", "raibert", "--grid", "4x4", "--dt", "3e-4"], "--dt"),
        (["map", "--controller", "bogus"], "--controller bogus"),
        (["plot", "map", "/no/such/dir"], "DIR /no/such/dir"),
    ],
)
def test_cli_map_errors(capsys: pytest.CaptureFixture[str], argv: list[str], message: str) -> None:
    assert main(argv) == 2
    assert message in capsys.readouterr().err
