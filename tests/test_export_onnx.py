"""ONNX export (hopper.export, hopper export): parity with the compiled kernel's controllers."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest

onnx = pytest.importorskip(
    "onnx", reason='ONNX export needs the export extra: pip install -e ".[export]"'
)
pytest.importorskip(
    "onnxruntime", reason='the parity test needs onnxruntime: pip install -e ".[export]"'
)

from hopper import export  # noqa: E402
from hopper.cli import main  # noqa: E402
from hopper.controllers import (  # noqa: E402
    MlpController,
    MlpSpec,
    NetworkController,
    NetworkSpec,
    RaibertController,
    controls,
)
from hopper.controllers.reflex import RightingReflex  # noqa: E402
from hopper.evalset import load_eval_set  # noqa: E402
from hopper.initial_conditions import drop_states  # noqa: E402
from hopper.integrate import simulate  # noqa: E402
from hopper.params import ModelParams  # noqa: E402
from hopper.weights import (  # noqa: E402
    load_controller,
    save_controller,
    save_weights,
    shipped_weights_path,
)

PARAMS = ModelParams().to_array()
RTOL = 1e-6  # float64 models: relative agreement with the kernel
RANGE_TOL_F32 = 1e-5  # float32 models: agreement as a fraction of each actuator's range


def random_states(n: int, seed: int = 0, wide_angle: float = 500.0) -> np.ndarray:
    """``n`` states (n, 12); a third with angles up to +-``wide_angle`` rad."""
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(n, 12)) * np.array(
        [1.0, 0.5, 1.5, 1.5, 0.15, 3.0, 3.0, 10.0, 10.0, 3.0, 0.05, 1.0]
    )
    x[:, 4] += 1.0
    wide = np.arange(n) % 3 == 0
    x[wide, 2:4] = rng.uniform(-wide_angle, wide_angle, size=(int(wide.sum()), 2))
    return x


def recorded_states(controller, n_starts: int = 4) -> np.ndarray:
    """States along simulated drops (flight, touchdown, stance, falls): (K, 12)."""
    phi = np.linspace(-2.5, 2.5, n_starts)
    x0 = drop_states(phi, np.linspace(-0.9, 0.9, n_starts))
    res = simulate(x0, controller, dt=5e-4, horizon=2.0, record_every=8)
    traj = res.trajectory.reshape(-1, 12)
    return traj[np.all(np.isfinite(traj), axis=1)]


def _controllers() -> dict[str, NetworkController | MlpController]:
    rng = np.random.default_rng(3)
    net_spec = NetworkSpec(
        n_hidden=7,
        input_shift=(0.9, 0.1, -0.2, 0.75, 0.0, 0.1, 0.0, 0.0, 0.0),
        input_scale=(1.2, 2.0, 3.0, 0.25, 2.0, 5.0, 10.0, 12.0, 4.0),
        u0_range=(-120.0, 200.0),
        u1_range=(-0.3, 0.6),
    )
    mlp_spec = MlpSpec(hidden=(16, 8, 12), u0_range=(-50.0, 80.0), control_period=0.0)
    pair_spec = MlpSpec(hidden=(16, 8), gate=1.2)
    return {
        "learned-pair": load_controller(shipped_weights_path("learned-pair")),
        "paper-learned": load_controller(shipped_weights_path("paper-learned")),
        "network-9-7-2": NetworkController(rng.normal(size=net_spec.n_params), spec=net_spec),
        "mlp-9-16-8-12-2": MlpController(
            rng.normal(scale=0.8, size=mlp_spec.n_params), spec=mlp_spec
        ),
        # A gated pair: both sides of the gate occur among the random and recorded states.
        "pair-9-16-8-2": MlpController(
            rng.normal(scale=0.8, size=pair_spec.n_params), spec=pair_spec
        ),
        "mirrored-pair-9-16-8-2": MlpController(
            rng.normal(scale=0.8, size=pair_spec.n_params), spec=replace(pair_spec, mirror=True)
        ),
    }


CONTROLLERS = _controllers()


def _ranges(c) -> np.ndarray:
    return np.array([np.ptp(c.spec.u0_range), np.ptp(c.spec.u1_range)])


@pytest.mark.parametrize("name", sorted(CONTROLLERS))
def test_float64_model_matches_the_kernel(name, tmp_path):
    c = CONTROLLERS[name]
    path, _ = export.export_onnx(c, tmp_path / f"{name}.onnx")
    x = np.concatenate([random_states(4000), recorded_states(c)])
    assert x.shape[0] > 4000
    ref = controls(c, x, PARAMS)
    got = export.OnnxPolicy(path)(x)
    assert got.shape == (x.shape[0], 2)
    np.testing.assert_allclose(got, ref, rtol=RTOL, atol=1e-12)
    # The outputs really span the ranges (the clip and the sigmoid tails are exercised).
    assert np.ptp(ref[:, 0]) > 0.3 * _ranges(c)[0]


@pytest.mark.parametrize("name", ["learned-pair", "paper-learned"])
def test_float32_model_is_looser(name, tmp_path):
    c = CONTROLLERS[name]
    path, side = export.export_onnx(c, tmp_path / "m32.onnx", dtype="float32")
    policy = export.OnnxPolicy(path)
    assert policy.dtype == np.float32
    assert json.loads(side.read_text())["dtype"] == "float32"
    # float32 holds an angle of 20 rad to 1e-6 rad, and its 2 pi to 2e-7: angles within a
    # few turns keep the controls within 1e-5 of the range; larger ones drift further.
    x = np.concatenate([random_states(3000, seed=1, wide_angle=20.0), recorded_states(c)])
    ref = controls(c, x, PARAMS)
    err = np.abs(policy(x) - ref)
    assert np.all(err <= RANGE_TOL_F32 * _ranges(c)), err.max(axis=0)


def test_angles_are_wrapped_inside_the_graph():
    c = CONTROLLERS["learned-pair"]
    policy = export.OnnxPolicy(export.onnx_model(c))
    x = random_states(500, seed=2)
    x[:, 2:4] = np.random.default_rng(2).uniform(-math.pi, math.pi, size=(500, 2))
    turned = x.copy()
    turned[:, 2] += 2 * math.pi * 7
    turned[:, 3] -= 2 * math.pi * 3
    np.testing.assert_allclose(policy(turned), controls(c, x, PARAMS), rtol=1e-9, atol=1e-9)
    # ... and the angles matter: a shift that is not a whole turn changes the controls.
    shifted = x.copy()
    shifted[:, 3] += 1.0
    assert np.max(np.abs(policy(shifted) - policy(x))) > 1.0


def test_model_interface_and_sidecar(tmp_path):
    c = CONTROLLERS["learned-pair"]
    path, side = export.export_onnx(
        c, tmp_path / "learned.onnx", meta={"training": {"algorithm": "PPO"}, "note": 1}
    )
    model = onnx.load(str(path))
    onnx.checker.check_model(model)
    (inp,) = model.graph.input
    (out,) = model.graph.output
    assert inp.name == "state" and out.name == "controls"
    dims = [d.dim_param or d.dim_value for d in inp.type.tensor_type.shape.dim]
    assert dims == ["B", 12]
    assert inp.type.tensor_type.elem_type == onnx.TensorProto.DOUBLE
    d = json.loads(side.read_text())
    assert side == tmp_path / "learned.json"
    assert d["input"]["name"] == "state" and d["input"]["components"][3] == "phi"
    assert d["input"]["units"][:5] == ["m", "m", "rad", "rad", "m"]
    assert d["output"]["units"] == ["N m", "m/s"]
    assert d["output"]["ranges"] == [[-300.0, 300.0], [-0.5, 0.5]]
    assert d["control_period"] == 0.01
    assert d["training_provenance"]["training"] == {"algorithm": "PPO"}
    assert d["onnx_sha256"] and d["architecture"] == export.architecture(c)
    assert d["architecture"].startswith("two 9-64-64-2 tanh MLPs gated at |phi| = 2 rad")
    assert export.sidecar(CONTROLLERS["paper-learned"])["control_period"] == 0.0


def test_held_policy_through_onnx_gives_the_kernels_outcomes():
    """learned-pair (held every 10 ms) driven by its ONNX outputs through HeldControls."""
    c = CONTROLLERS["learned-pair"]
    model = ModelParams()
    x0 = load_eval_set(model).states[:24]
    ref = simulate(x0, c, model=model, dt=5e-4, horizon=5.0)
    policy = export.OnnxPolicy(export.onnx_model(c))
    t_fall, fell = export.simulate_held(
        policy, x0, control_period=c.control_period, model=model, dt=5e-4, horizon=5.0
    )
    assert 0 < ref.fell.sum() < x0.shape[0]  # both outcomes occur on this subset
    np.testing.assert_array_equal(fell, ref.fell)
    np.testing.assert_allclose(t_fall, ref.t_fall, atol=1e-9)
    # The check can fail: a policy that is slightly off changes outcomes.
    t_bad, fell_bad = export.simulate_held(
        lambda s: policy(s) * np.array([0.0, 1.0]), x0, control_period=c.control_period,
        model=model, dt=5e-4, horizon=5.0,
    )  # fmt: skip
    assert np.any(fell_bad != ref.fell) or np.max(np.abs(t_bad - ref.t_fall)) > 0.01


def test_cli_export(tmp_path, capsys):
    out = tmp_path / "paper.onnx"
    assert main(["export", "--controller", "paper-learned", "--out", str(out), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["architecture"] == "9-25-2 sigmoid network"
    assert max(summary["check"]["max_rel_error"]) < RTOL
    side = json.loads((tmp_path / "paper.json").read_text())
    assert side["source"]["label"] == "paper-learned"
    assert "training" in side["training_provenance"]
    assert side["check"]["states"] == 2000
    # a weights file given with --weights
    wfile = save_controller(tmp_path / "mine.npz", CONTROLLERS["mlp-9-16-8-12-2"])
    assert main(["export", "--weights", str(wfile), "--out", str(tmp_path / "m.onnx")]) == 0
    got = export.OnnxPolicy(tmp_path / "m.onnx")(random_states(100))
    ref = controls(CONTROLLERS["mlp-9-16-8-12-2"], random_states(100), PARAMS)
    np.testing.assert_allclose(got, ref, rtol=RTOL, atol=1e-12)


@pytest.mark.parametrize(
    "argv, option",
    [
        (["--controller", "raibert"], "--controller"),
        (["--controller", "learned-pair", "--format", "tflite"], "--format"),
        (["--controller", "learned-pair", "--dtype", "float16"], "--dtype"),
        (["--controller", "network"], "--controller"),
    ],
)
def test_cli_export_errors(argv, option, tmp_path, capsys):
    assert main(["export", *argv, "--out", str(tmp_path / "x.onnx")]) == 2
    err = capsys.readouterr().err
    assert option in err and err.count("\n") == 1
    assert not (tmp_path / "x.onnx").exists()


def test_a_righting_reflex_is_refused_by_name(tmp_path, capsys):
    """The reflex's Newton iterations have no graph: refuse, and say what can be exported."""
    reflexed = load_controller(shipped_weights_path("learned-pair"))
    spec = replace(reflexed.spec, reflex=RightingReflex())
    with pytest.raises(ValueError, match=r"righting reflex.*learned-pair"):
        export.onnx_model(MlpController(reflexed.weights[0], spec=spec))
    weights = tmp_path / "reflexed.npz"
    save_weights(weights, reflexed.weights[0], spec)
    assert main(["export", "--weights", str(weights), "--out", str(tmp_path / "x.onnx")]) == 2
    err = capsys.readouterr().err
    assert "righting reflex" in err and err.count("\n") == 1
    assert not (tmp_path / "x.onnx").exists()


def test_controller_without_weights_is_refused():
    with pytest.raises(ValueError, match="no weights"):
        export.onnx_model(RaibertController())


def test_the_gated_pair_switches_inside_the_graph():
    c = CONTROLLERS["pair-9-16-8-2"]
    policy = export.OnnxPolicy(export.onnx_model(c))
    x = random_states(2000, seed=4)
    wrapped = np.abs((x[:, 3] + math.pi) % (2 * math.pi) - math.pi)
    near = wrapped <= c.spec.gate
    assert 200 < near.sum() < 1800  # both sides
    inner, outer = (MlpController(w, spec=c.spec.single()) for w in c.spec.networks(c.weights[0]))
    got = policy(x)
    np.testing.assert_allclose(got[near], controls(inner, x[near], PARAMS), rtol=RTOL, atol=1e-12)
    np.testing.assert_allclose(got[~near], controls(outer, x[~near], PARAMS), rtol=RTOL, atol=1e-12)
