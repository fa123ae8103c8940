"""``hopper simulate`` and ``hopper strobe``: outputs agree with the library, files round-trip,
bad options fail with exit status 2 naming the option, out-of-range starts are warned about."""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path

import numpy as np
import pytest
from matplotlib.image import imread
from PIL import Image

from hopper.cli import main
from hopper.controllers import NetworkSpec, RaibertController, RaibertGains, make_controller
from hopper.controllers.kernel import KIND_RAIBERT_SM
from hopper.initial_conditions import HIP_ANGLE_RANGE, drop_states
from hopper.integrate import CAUSE_NAMES, RewardParams, simulate
from hopper.io import read_json, read_npz
from hopper.params import PRESETS, ModelParams, preset
from hopper.weights import load_network_controller, save_weights

# Short runs keep the file fast: 0.2 s at dt = 2e-4 is 1,000 steps.
SHORT = ["--horizon", "0.2", "--dt", "2e-4"]
START = ["--body-angle", "0.3", "--hip-angle", "-0.6"]


@pytest.fixture(scope="module")
def weights_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    spec = NetworkSpec()
    rng = np.random.default_rng(20020)
    w = 0.3 * rng.standard_normal(spec.n_params)
    return save_weights(tmp_path_factory.mktemp("w") / "net.npz", w, spec)


def _controller_args(name: str, weights: Path) -> list[str]:
    args = ["--controller", name]
    return [*args, "--weights", str(weights)] if name == "network" else args


def _direct(
    name: str,
    weights: Path,
    body: float,
    hip: float,
    *,
    model: ModelParams,
    dt: float,
    horizon: float,
    record_every: int = 0,
):  # type: ignore[no-untyped-def]
    ctrl = load_network_controller(weights) if name == "network" else make_controller(name)
    return simulate(drop_states(body, hip, model), ctrl, model=model, dt=dt, horizon=horizon,
                    record_every=record_every)  # fmt: skip


def _run_json_err(capsys: pytest.CaptureFixture[str], argv: list[str]) -> tuple[dict, str]:  # type: ignore[type-arg]
    """Run, check stdout is exactly one JSON object; return it and stderr."""
    assert main(argv) == 0
    captured = capsys.readouterr()
    assert captured.out.count("\n") == 1
    obj = json.loads(captured.out)
    assert isinstance(obj, dict)
    return obj, captured.err


def _run_json(capsys: pytest.CaptureFixture[str], argv: list[str]) -> dict:  # type: ignore[type-arg]
    return _run_json_err(capsys, argv)[0]


@pytest.mark.parametrize("name", ["none", "raibert", "raibert-sm", "network"])
@pytest.mark.parametrize("preset_name", sorted(PRESETS))
def test_json_agrees_with_simulate(
    capsys: pytest.CaptureFixture[str], weights_file: Path, name: str, preset_name: str
) -> None:
    argv = ["simulate", *_controller_args(name, weights_file), *START, *SHORT,
            "--preset", preset_name, "--json"]  # fmt: skip
    obj = _run_json(capsys, argv)
    ref = _direct(name, weights_file, 0.3, -0.6, model=preset(preset_name), dt=2e-4,
                  horizon=0.2)  # fmt: skip
    assert obj["t_fall"] == float(ref.t_fall)
    assert obj["fell"] is bool(ref.fell)
    assert obj["cause"] == CAUSE_NAMES[int(ref.cause)]
    assert obj["reward_shaped"] == float(ref.reward_shaped)
    assert obj["reward_plain"] == float(ref.reward_plain)
    assert obj["min_body_height"] == float(ref.min_body_height)
    assert obj["controller"] == name
    assert (obj["body_angle"], obj["hip_angle"]) == (0.3, -0.6)
    assert (obj["dt"], obj["horizon"], obj["preset"]) == (2e-4, 0.2, preset_name)
    # Invariants of the definitions (metric.md §2): no fall means t_fall is the horizon,
    # and the plain reward is min(t_fall, T).
    assert obj["fell"] == (obj["t_fall"] < obj["horizon"])
    assert obj["reward_plain"] == pytest.approx(min(obj["t_fall"], obj["horizon"]))
    assert obj["outputs"] == []


def test_json_reports_a_fall(capsys: pytest.CaptureFixture[str]) -> None:
    # With no control the robot dropped from 2 m with the leg tilted 0.9 rad cannot land on
    # its foot: its COM reaches the ground well before 1 s (free fall from 2 m takes 0.64 s).
    obj = _run_json(capsys, ["simulate", "--controller", "none", *START, "--horizon", "1",
                             "--dt", "2e-4", "--json"])  # fmt: skip
    assert obj["fell"] is True
    assert obj["cause"] == "com_below_ground"
    assert 0.3 < obj["t_fall"] < 1.0
    assert obj["reward_plain"] == pytest.approx(obj["t_fall"])
    assert obj["body_clear"] is False


@pytest.mark.parametrize("name", ["none", "raibert", "raibert-sm", "network"])
def test_human_summary(capsys: pytest.CaptureFixture[str], weights_file: Path, name: str) -> None:
    assert main(["simulate", *_controller_args(name, weights_file), *START, *SHORT]) == 0
    out = capsys.readouterr().out
    ref = _direct(name, weights_file, 0.3, -0.6, model=ModelParams(), dt=2e-4, horizon=0.2)
    assert out.startswith(name)
    assert "t_fall" in out and "reward: shaped" in out
    assert f"{float(ref.reward_shaped):.4f}" in out
    with pytest.raises(json.JSONDecodeError):
        json.loads(out)


def test_out_files_and_config_round_trip(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    out_dir = tmp_path / "drop"
    argv = ["simulate", "--controller", "raibert-sm", *START, *SHORT, "--out", str(out_dir),
            "--json"]  # fmt: skip
    obj = _run_json(capsys, argv)
    assert sorted(obj["outputs"]) == sorted(
        [str(out_dir / "trajectory.npz"), str(out_dir / "config.json")]
    )
    data = read_npz(out_dir / "trajectory.npz")
    cfg = read_json(out_dir / "config.json")

    # Rebuild everything from config.json alone and rerun: the same bits as the saved data.
    model = ModelParams(**cfg["model"])
    assert model == preset(cfg["preset"]) == ModelParams()
    gains = RaibertGains(**cfg["controller"]["gains"])
    assert gains == RaibertGains()
    assert cfg["controller"]["name"] == "raibert-sm"
    ctrl = RaibertController(gains=gains, state_machine=True)
    assert ctrl.kind == KIND_RAIBERT_SM
    reward = RewardParams(**cfg["reward"])
    x0 = drop_states(cfg["start"]["body_angle"], cfg["start"]["hip_angle"], model)
    np.testing.assert_array_equal(np.asarray(cfg["start"]["state"]), x0)
    rerun = simulate(x0, ctrl, model=model, dt=cfg["dt"], horizon=cfg["horizon"], reward=reward,
                     record_every=cfg["record_every"])  # fmt: skip
    np.testing.assert_array_equal(data["states"], rerun.trajectory)
    np.testing.assert_array_equal(data["times"], rerun.times)
    assert float(data["t_fall"]) == float(rerun.t_fall) == obj["t_fall"]
    assert float(data["reward_shaped"]) == obj["reward_shaped"]
    assert bool(data["fell"]) == obj["fell"]
    assert str(data["cause_names"][int(data["cause"])]) == obj["cause"]
    assert cfg["result"]["t_fall"] == obj["t_fall"]
    assert cfg["provenance"]["hopper_version"]

    # The documented sampling: about one sample per millisecond, starting at the drop.
    every = int(data["record_every"])
    assert every == round(1e-3 / 2e-4) == cfg["record_every"]
    np.testing.assert_allclose(np.diff(data["times"]), every * 2e-4)
    assert data["states"].shape == (round(0.2 / 2e-4) // every + 1, 12)
    np.testing.assert_array_equal(data["states"][0], x0)


def test_out_after_a_fall_holds_nan_tail(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    argv = ["simulate", "--controller", "none", *START, "--horizon", "1", "--dt", "2e-4",
            "--out", str(tmp_path), "--json"]  # fmt: skip
    obj = _run_json(capsys, argv)
    data = read_npz(tmp_path / "trajectory.npz")
    finite = np.all(np.isfinite(data["states"]), axis=1)
    # Finite up to the fall, NaN after it.
    assert finite[0] and not finite[-1]
    last = np.flatnonzero(finite)[-1]
    assert np.all(finite[: last + 1])
    assert data["times"][last] <= obj["t_fall"] < data["times"][last + 1] + 1e-12


def test_network_config_names_the_weights(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, weights_file: Path
) -> None:
    main(["simulate", "--controller", "network", "--weights", str(weights_file), *START, *SHORT,
          "--out", str(tmp_path)])  # fmt: skip
    capsys.readouterr()
    cfg = read_json(tmp_path / "config.json")
    assert cfg["controller"]["name"] == "network"
    assert (
        cfg["controller"]["weights_sha256"] == hashlib.sha256(weights_file.read_bytes()).hexdigest()
    )
    assert NetworkSpec.from_dict(cfg["controller"]["spec"]) == NetworkSpec()


def _png_ok(path: Path) -> None:
    assert path.stat().st_size > 10_000
    img = imread(path)[..., :3]
    assert img.shape[0] > 200 and img.shape[1] > 200
    non_white = np.mean(np.any(img < 0.95, axis=-1))
    assert 0.02 < non_white < 0.9
    assert img.std() > 0.05


def _gif_frames(path: Path) -> int:
    with Image.open(path) as im:
        return int(im.n_frames)


@pytest.mark.parametrize("name", ["none", "raibert", "network"])
def test_simulate_writes_pictures(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, weights_file: Path, name: str
) -> None:
    png, gif = tmp_path / "s.png", tmp_path / "a.gif"
    argv = ["simulate", *_controller_args(name, weights_file), *START, *SHORT,
            "--strobe", str(png), "--animate", str(gif), "--fps", "20", "--speed", "0.5",
            "--interval", "0.05"]  # fmt: skip
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert f"wrote {png}" in out and f"wrote {gif}" in out
    _png_ok(png)
    # 0.2 s at 0.5x speed and 20 frames/s: one frame per 0.025 s of simulated time.
    assert _gif_frames(gif) == round(0.2 / (0.5 / 20)) + 1


def test_simulate_everything_at_once(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    png, gif = tmp_path / "p" / "s.png", tmp_path / "p" / "a.gif"
    argv = ["simulate", "--controller", "raibert", *START, *SHORT, "--preset", "raibert1984",
            "--out", str(tmp_path / "d"), "--strobe", str(png), "--animate", str(gif),
            "--json"]  # fmt: skip
    obj = _run_json(capsys, argv)
    assert len(obj["outputs"]) == 4
    assert all(Path(p).exists() for p in obj["outputs"])
    assert _gif_frames(gif) == round(0.2 * 30) + 1
    assert read_json(tmp_path / "d" / "config.json")["preset"] == "raibert1984"


def test_strobe_command_draws_the_simulate_picture(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    a, b, gif = tmp_path / "a.png", tmp_path / "b.png", tmp_path / "b.gif"
    common = ["--controller", "raibert", *START, *SHORT, "--interval", "0.04"]
    assert main(["simulate", *common, "--strobe", str(a)]) == 0
    assert main(["strobe", *common, "--out", str(b), "--animate", str(gif)]) == 0
    out = capsys.readouterr().out
    assert f"wrote {b}" in out
    _png_ok(b)
    # One code path: the same run gives the same pixels.
    np.testing.assert_array_equal(imread(a), imread(b))
    assert _gif_frames(gif) > 1


def test_strobe_command_after_a_fall(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    png = tmp_path / "fall.png"
    argv = ["strobe", "--controller", "none", *START, "--horizon", "1", "--dt", "2e-4",
            "--out", str(png)]  # fmt: skip
    assert main(argv) == 0
    assert "fell at" in capsys.readouterr().out
    _png_ok(png)


@pytest.mark.parametrize(
    ("extra", "option"),
    [
        (["--horizon", "0"], "--horizon"),
        (["--horizon", "-1"], "--horizon"),
        (["--horizon", "nan"], "--horizon"),
        (["--horizon", "inf"], "--horizon"),
        (["--dt", "0"], "--dt"),
        (["--dt=-1e-4"], "--dt"),
        (["--horizon", "0.00015", "--dt", "1e-4"], "--horizon"),
        (["--body-angle", "nan"], "--body-angle"),
        (["--hip-angle", "inf"], "--hip-angle"),
        (["--controller", "bogus"], "--controller"),
        (["--controller", "network"], "--controller"),
        (["--controller", "network", "--weights", "/nonexistent/w.npz"], "--weights"),
        (["--preset", "bogus"], "--preset"),
        (["--interval", "0"], "--interval"),
        (["--fps", "-3"], "--fps"),
        (["--speed", "0"], "--speed"),
        (["--animate", "a.gif", "--speed", "1e-4"], "--speed"),
        (["--strobe", "picture.txt"], "--strobe"),
        (["--animate", "movie.mp4"], "--animate"),
        (["--rtol", "1e-6"], "--rtol"),
        (["--integrator", "adaptive", "--max-step", "0"], "--max-step"),
    ],
)
def test_bad_options_exit_2_naming_the_option(
    capsys: pytest.CaptureFixture[str],
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    extra: list[str],
    option: str,
) -> None:
    # Every output is asked for, relative to tmp_path, so that anything written lands there;
    # later options override the defaults given first.
    monkeypatch.chdir(tmp_path)
    argv = [
        "simulate", "--controller", "raibert", *START, *SHORT,
        "--out", "out", "--strobe", "s.png", "--animate", "a.gif", *extra,
    ]  # fmt: skip
    assert main(argv) == 2
    err = capsys.readouterr().err
    line = err.strip().splitlines()[-1]
    assert line.startswith("hopper simulate: error: ")
    assert option in line
    # Nothing was written where the outputs would have gone.
    assert sorted(p.name for p in tmp_path.iterdir()) == []


def test_strobe_bad_picture_names_out(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["strobe", "--controller", "raibert", *START, *SHORT, "--out", "x.gif"]) == 2
    assert "--out x.gif" in capsys.readouterr().err


def test_out_that_is_a_file(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    f = tmp_path / "file"
    f.write_text("")
    assert main(["simulate", "--controller", "raibert", *START, *SHORT, "--out", str(f)]) == 2
    assert "--out" in capsys.readouterr().err


def test_missing_required_option_is_a_usage_error(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["simulate", "--controller", "raibert", "--body-angle", "0.3", *SHORT])
    assert exc.value.code == 2
    assert "--hip-angle" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        main(["strobe", "--controller", "raibert", *START, *SHORT])
    assert exc.value.code == 2


@pytest.mark.parametrize(
    ("body", "hip", "option"),
    [
        (0.3, HIP_ANGLE_RANGE[1] + 0.01, "--hip-angle"),
        (0.3, HIP_ANGLE_RANGE[0] - 0.01, "--hip-angle"),
        (-3.3, -0.6, "--body-angle"),
        (math.pi + 0.01, -0.6, "--body-angle"),
    ],
)
def test_out_of_range_start_is_warned_about(
    capsys: pytest.CaptureFixture[str], body: float, hip: float, option: str
) -> None:
    argv = ["simulate", "--controller", "raibert", "--body-angle", str(body), "--hip-angle",
            str(hip), *SHORT, "--json"]  # fmt: skip
    obj, err = _run_json_err(capsys, argv)
    # The warning goes to stderr (stdout stays one JSON object, parsed above) ...
    assert f"warning: {option}" in err
    assert err.count("warning") == 1
    # ... and the run still happened with the given start.
    assert (obj["body_angle"], obj["hip_angle"]) == (body, hip)


def test_warning_text_names_the_option(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["simulate", "--controller", "raibert", "--body-angle", "4", "--hip-angle",
                 "1.5", *SHORT]) == 0  # fmt: skip
    err = capsys.readouterr().err
    assert "hopper: warning: --hip-angle 1.5" in err
    assert "hopper: warning: --body-angle 4" in err


def test_in_range_start_gives_no_warning(capsys: pytest.CaptureFixture[str]) -> None:
    lo, hi = HIP_ANGLE_RANGE
    for hip in (lo, hi):
        assert main(["simulate", "--controller", "none", "--body-angle", str(-math.pi),
                     "--hip-angle", repr(hip), *SHORT]) == 0  # fmt: skip
        assert "warning" not in capsys.readouterr().err


# --------------------------------------------------------------------------- the integrator


def test_adaptive_run_is_the_adaptive_simulators_and_records_its_settings(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    argv = ["simulate", "--controller", "raibert", *START, "--horizon", "1", "--dt", "2e-4",
            "--json"]  # fmt: skip
    rk4 = _run_json(capsys, argv)
    assert rk4["integrator"] == "rk4" and "adaptive" not in rk4
    out = tmp_path / "out"
    adaptive = ["--integrator", "adaptive", "--rtol", "1e-6", "--out", str(out)]
    obj = _run_json(capsys, [*argv, *adaptive])
    assert obj["integrator"] == "adaptive" and obj["adaptive"] == {"rtol": 1e-6}
    ref = simulate(drop_states(0.3, -0.6), RaibertController(), dt=2e-4, horizon=1.0,
                   integrator="adaptive", rtol=1e-6)  # fmt: skip
    assert obj["reward_shaped"] == float(ref.reward_shaped)
    assert obj["reward_shaped"] != rk4["reward_shaped"]
    numerics = read_json(out / "config.json")["numerics"]
    assert numerics["integrator"] == "adaptive" and numerics["rtol"] == 1e-6
    assert numerics["atol"] == 1e-9  # the default, resolved


def test_strobe_takes_the_adaptive_integrator(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    png = tmp_path / "fall.png"
    argv = ["strobe", "--controller", "none", *START, "--horizon", "1", "--dt", "2e-4",
            "--out", str(png), "--integrator", "adaptive", "--atol", "1e-8"]  # fmt: skip
    assert main(argv) == 0
    ref = simulate(drop_states(0.3, -0.6), make_controller("none"), dt=2e-4, horizon=1.0,
                   integrator="adaptive", atol=1e-8)  # fmt: skip
    assert f"fell at {float(ref.t_fall):.4f} s" in capsys.readouterr().out
    _png_ok(png)
    assert main([*argv[:-4], "--atol", "1e-8"]) == 2
    assert "--atol 1e-08: applies to --integrator adaptive only" in capsys.readouterr().err
