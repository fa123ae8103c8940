"""hopper view: the interactive page (data, command) and a click in headless Chromium."""

from __future__ import annotations

import json
import os
import re
from pathlib import Path

import numpy as np
import pytest

from hopper.analysis.maps import compute_map, load_map
from hopper.analysis.replays import load_replays, record_drops, thinned_cells
from hopper.cli import main
from hopper.controllers import RaibertController
from hopper.initial_conditions import drop_states
from hopper.integrate import simulate
from hopper.params import ModelParams
from hopper.viz.html import decode_frames, encode_frames, page_data
from hopper.weights import load_controller, shipped_weights_path

DT = 5e-4
HORIZON = 2.0


@pytest.fixture(scope="module")
def map_dir(tmp_path_factory) -> Path:
    """A 30x15 map of learned against raibert (T = 2 s) and its page, drops of 1 cell in 3."""
    d = tmp_path_factory.mktemp("view") / "map"
    learned = load_controller(shipped_weights_path("learned"))
    m = compute_map(
        learned, grid=(30, 15), dt=DT, horizon=HORIZON, compare=RaibertController(),
        threads=1, labels=("learned", "raibert"),
    )  # fmt: skip
    m.save(d)
    assert main(["view", str(d), "--every", "3", "--workers", "1"]) == 0
    return d


def _data(page: Path) -> dict:
    text = page.read_text(encoding="utf-8")
    m = re.search(r'<script type="application/json" id="hopper-data">(.*?)</script>', text, re.S)
    assert m, "no embedded data"
    return json.loads(m.group(1).replace("<\\/", "</"))


def test_frames_round_trip():
    rng = np.random.default_rng(0)
    frames = np.cumsum(rng.normal(scale=0.05, size=(40, 5)), axis=0) + [0, 1, 0.3, -2, 1]
    back = decode_frames(encode_frames(frames))
    assert back.shape == frames.shape
    assert np.max(np.abs(back - frames)) <= 0.5e-3 + 1e-12


def test_thinned_cells_cover_the_grid():
    i, j = thinned_cells(180, 90, 6)
    assert i.size == 30 * 15 and i.min() == 3 and j.max() == 87
    with pytest.raises(ValueError, match="every"):
        thinned_cells(10, 10, 0)


def test_recorded_drop_is_the_simulated_one():
    model = ModelParams()
    c = RaibertController()
    rep = record_drops(c, np.array([0.3, -2.2]), np.array([-0.6, 0.0]), dt=DT, horizon=HORIZON,
                       fps=25)  # fmt: skip
    assert rep.frame_interval == pytest.approx(0.04)
    res = simulate(drop_states([0.3, -2.2], [-0.6, 0.0], model), c, dt=DT, horizon=HORIZON)
    np.testing.assert_array_equal(rep.t_fall, res.t_fall)
    np.testing.assert_array_equal(rep.fell, res.fell)
    k = int(np.argmax(res.fell))
    assert res.fell[k]
    # A fallen drop ends on its state just past the fall, at about t_fall.
    n = rep.n_frames[k]
    assert (n - 2) * rep.frame_interval <= res.t_fall[k] <= (n - 1) * rep.frame_interval
    np.testing.assert_allclose(rep.frames[k, n - 1], res.final_state[k, [0, 1, 2, 3, 4]])
    assert np.all(np.isnan(rep.frames[k, n:]))


def test_view_of_a_map_directory(map_dir):
    page = map_dir / "view.html"
    text = page.read_text(encoding="utf-8")
    assert "<script src" not in text and "http" not in text.split("<script")[0]
    d = _data(page)
    m = load_map(map_dir)
    assert d["grid"] == [30, 15]
    assert [c["label"] for c in d["controllers"]] == ["learned", "raibert"]
    assert d["controllers"][0]["success"] == "".join("1" if v else "0" for v in m.success.ravel())
    assert len(d["recorded"]) == 10 * 5
    assert all(len(c["drops"]) == 50 for c in d["controllers"])
    rep = load_replays(map_dir / "view_drops" / "raibert.npz")
    k = 7
    i, j = d["recorded"][k]
    assert (rep.cell_i[k], rep.cell_j[k]) == (i, j)
    assert rep.body_angle[k] == m.body_angle[i] and rep.hip_angle[k] == m.hip_angle[j]
    # A recorded drop's outcome is the map's for that cell.
    assert rep.fell[k] == (not m.success_b[i, j])
    np.testing.assert_allclose(rep.t_fall[k], m.t_fall_b[i, j])
    frames = decode_frames(d["controllers"][1]["drops"][k])
    np.testing.assert_allclose(frames, rep.frames[k, : rep.n_frames[k]], atol=0.5e-3 + 1e-9)
    assert d["survival"] and d["table"]["rows"][0][0] == "learned"


def test_view_reuses_recorded_drops(map_dir, capsys):
    before = (map_dir / "view_drops" / "learned.npz").stat().st_mtime_ns
    assert main(["view", str(map_dir), "--every", "3", "--out", str(map_dir / "again.html")]) == 0
    assert (map_dir / "again_drops" / "learned.npz").is_file()
    assert main(["view", str(map_dir), "--every", "3"]) == 0
    assert (map_dir / "view_drops" / "learned.npz").stat().st_mtime_ns == before
    assert main(["view", str(map_dir), "--no-drops", "--out", str(map_dir / "plain.html")]) == 0
    assert "drops" not in _data(map_dir / "plain.html")["controllers"][0]


def test_rk4_drops_keep_the_cache_key_of_earlier_versions(map_dir):
    """The default (RK4) drops are keyed as before the integrator was an option, so drops
    recorded then are reused; their configuration names the integrator."""
    rep = load_replays(map_dir / "view_drops" / "learned.npz")
    m = load_map(map_dir)
    assert rep.config["key"] == {
        "label": "learned",
        "weights_sha256": m.config["controller"].get("weights_sha256"),
        "every": 3,
        "fps": 25.0,
        "dt": DT,
        "horizon": HORIZON,
        "grid": [30, 15],
    }
    assert rep.config["integrator"] == "rk4" and "adaptive" not in rep.config


def test_view_replays_drops_with_the_adaptive_integrator(map_dir, capsys):
    out = map_dir / "adaptive.html"
    argv = ["view", str(map_dir), "--every", "3", "--workers", "1", "--out", str(out)]
    assert main([*argv, "--integrator", "adaptive", "--rtol", "1e-6"]) == 0
    # The map is RK4's: the user is told the drops may end otherwise than their cells.
    assert "rk4 integrator" in capsys.readouterr().err
    rep = load_replays(map_dir / "adaptive_drops" / "raibert.npz")
    assert rep.config["integrator"] == "adaptive" and rep.config["adaptive"] == {"rtol": 1e-6}
    assert rep.config["key"]["integrator"] == "adaptive"
    m = load_map(map_dir)
    x0 = drop_states(m.body_angle[rep.cell_i], m.hip_angle[rep.cell_j])
    ref = simulate(x0, RaibertController(), dt=DT, horizon=HORIZON, integrator="adaptive",
                   rtol=1e-6)  # fmt: skip
    np.testing.assert_array_equal(rep.t_fall, ref.t_fall)
    rk4 = simulate(x0, RaibertController(), dt=DT, horizon=HORIZON)
    assert not np.array_equal(rep.t_fall, rk4.t_fall)
    # The recorded drops are not RK4's: the default run records its own.
    before = (map_dir / "adaptive_drops" / "raibert.npz").stat().st_mtime_ns
    assert main(argv) == 0
    assert load_replays(map_dir / "adaptive_drops" / "raibert.npz").config["integrator"] == "rk4"
    assert (map_dir / "adaptive_drops" / "raibert.npz").stat().st_mtime_ns != before


@pytest.mark.parametrize(
    "argv, option",
    [
        (["--every", "0"], "--every"),
        (["--fps", "-1"], "--fps"),
        (["--out", "x.png"], "--out"),
        (["--weights", "learned"], "--weights"),
        (["--rtol", "1e-6"], "--rtol"),
        (["--no-drops", "--integrator", "adaptive"], "--integrator"),
    ],
)
def test_view_errors(map_dir, argv, option, capsys):
    assert main(["view", str(map_dir), *argv]) == 2
    err = capsys.readouterr().err
    assert option in err and err.count("\n") == 1


def test_view_of_a_missing_or_empty_directory(tmp_path, capsys):
    assert main(["view", str(tmp_path / "nothing")]) == 2
    assert main(["view", str(tmp_path)]) == 2
    assert "holds no map" in capsys.readouterr().err


def test_view_of_a_report_directory(tmp_path):
    out = tmp_path / "report"
    argv = ["report", "--controllers", "raibert,none", "--n", "30", "--horizons", "1,2",
            "--grid", "12x6", "--no-dt-check", "--dt", str(DT), "--workers", "1",
            "--out", str(out)]  # fmt: skip
    assert main(argv) == 0
    assert main(["view", str(out), "--every", "3", "--workers", "1"]) == 0
    d = _data(out / "view.html")
    labels = [c["label"] for c in d["controllers"]]
    assert sorted(labels) == ["none", "raibert"]
    # Survival from the evaluation on the 30 starts (not the map), table from report.json.
    assert [s["label"] for s in d["survival"]] == ["raibert", "none"]
    assert d["survival"][0]["t"][-1] == pytest.approx(2.0)
    assert "ROS@1s [95% CI]" in d["table"]["header"]
    assert page_data  # the page builder is importable on its own


# --------------------------------------------------------------------------- in a browser

CHROMIUM = "/usr/bin/chromium"


def test_click_plays_the_drop_in_chromium(map_dir, tmp_path):
    if not os.path.exists(CHROMIUM):
        pytest.skip(
            "headless Chromium is not installed: apt-get install -y chromium (Debian, as root;"
            " .ci/run does this in CI)"
        )
    pytest.importorskip(
        "websocket", reason='the browser test needs websocket-client: pip install -e ".[dev]"'
    )
    from cdp_browser import Browser

    d = _data(map_dir / "view.html")
    m = load_map(map_dir)
    # A recorded cell that learned balances and raibert does not (the interesting kind).
    cells = [(i, j) for i, j in d["recorded"] if m.success[i, j] and not m.success_b[i, j]]
    assert cells
    i, j = cells[len(cells) // 2]
    with Browser(CHROMIUM) as b:
        b.navigate((map_dir / "view.html").resolve().as_uri())
        b.wait_for("document.body.dataset.ready === '1'")
        assert b.evaluate("document.getElementById('player').dataset.frame") == "-1"
        p = b.evaluate(f"JSON.stringify(hopperView.cellCenter({i}, {j}))")
        xy = json.loads(p)
        b.mouse("moved", xy["x"], xy["y"])
        info = b.evaluate("document.getElementById('info').textContent")
        assert f"(cell {i}, {j})" in info and "learned: balanced" in info
        assert f"raibert: fell, t_f = {m.t_fall_b[i, j]:.3f} s" in info
        b.click(xy["x"], xy["y"])
        # The animation of that start appears and runs.
        b.wait_for("+document.getElementById('player').dataset.frame >= 12", timeout=30)
        player = b.evaluate(
            "JSON.stringify(Object.assign({}, document.getElementById('player').dataset))"
        )
        player = json.loads(player)
        assert player["cell"] == f"{i},{j}"
        assert player["playing"] == f"{m.body_angle[i]:.4f},{m.hip_angle[j]:.4f}"
        text = b.evaluate("document.getElementById('playing').textContent")
        assert f"cell {i}, {j})" in text
        # The canvas is drawn: not blank.
        ink = b.evaluate(
            "(() => { const c = document.getElementById('anim');"
            " const a = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;"
            " let n = 0; for (let k = 0; k < a.length; k += 4) if (a[k] < 100) n++; return n; })()"
        )
        assert ink > 500
        shot = b.screenshot(tmp_path / "view.png")
    data = shot.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20_000
    target = os.environ.get("HOPPER_VIEW_SCREENSHOT")
    if target:
        Path(target).write_bytes(data)
