"""Controllers as ONNX models: the same function of the state, outside the project.

:func:`onnx_model` turns a controller with weights (the paper's 9-H-2 sigmoid network,
:class:`hopper.controllers.NetworkController`, or a ``tanh`` MLP,
:class:`hopper.controllers.MlpController`, e.g. the shipped ``learned`` and ``paper-learned``)
into an ONNX graph built with the ``onnx`` package's helper API (the optional extra
``export``: ``pip install "hopper[export]"``).  The graph is the compiled kernel's forward pass,
operation for operation (``hopper.controllers.network.network_control``,
``hopper.controllers.mlp.mlp_control``):

* input ``state`` ``(B, 12)``, float64 (default) or float32, in the order and units of
  :mod:`hopper.state` (``x_ft`` [m], ``y_ft`` [m], ``theta`` [rad], ``phi`` [rad], ``r`` [m],
  their rates, ``a`` [m], ``x_td`` [m]; the last two and ``x_ft`` are not used);
* the nine inputs ``state[:, 1:10]``, with ``theta`` and ``phi`` wrapped to ``[-pi, pi)`` as
  ``x - 2 pi floor((x + pi) / 2 pi)``, then ``s = (x - shift) / scale``;
* network: sigmoid hidden layer ``1 / (1 + exp(-z))``, sigmoid outputs mapped onto
  ``lo + (hi - lo) sigma``; MLP: ``tanh`` hidden layers, a linear output clipped to
  ``[-1, 1]`` and mapped onto ``c + h a`` (centre and half-width of each range);
* output ``controls`` ``(B, 2)``: hip torque ``u0`` [N m] and leg-actuator velocity ``u1``
  [m/s], of the same dtype as the input.

A float32 model computes in float32 throughout (for runtimes without double precision), so its
controls agree with the kernel's less closely than the float64 model's (the tolerances are in
the README, section "Export and interactive page").

A held controller (``control_period > 0``, the MLPs trained on the Gymnasium environment) is
evaluated at ``t = 0, P, 2P, ...`` and its controls held in between; the model computes one
sample, and the period is written in the JSON sidecar (:func:`sidecar`), with the input and
output names and units, the ranges and the weight file's training record.

Nothing here writes a file unless :func:`export_onnx` is called.
"""

from __future__ import annotations

import hashlib
import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from hopper.controllers import Controller, MlpController, NetworkController
from hopper.controllers.network import (
    INPUT_MIRROR_SIGNS,
    INPUT_NAMES,
    INPUT_STATE_INDEX,
    N_INPUTS,
)
from hopper.controllers.ranges import bounds, centre_half
from hopper.io import atomic_path, provenance, write_json
from hopper.params import ModelParams
from hopper.state import PHI, STATE_NAMES, STATE_UNITS, THETA

ParamsLike = ModelParams | None  # the plant (None: the tedrake preset)

#: ONNX operator set the models are written for (onnxruntime 1.14 and later read it).
OPSET = 17
#: ONNX IR version matching :data:`OPSET`.
IR_VERSION = 8
INPUT_NAME = "state"
OUTPUT_NAME = "controls"
OUTPUT_NAMES = ("u0", "u1")
OUTPUT_UNITS = ("N m", "m/s")
OUTPUT_DESCRIPTIONS = ("hip torque", "leg actuator velocity")
DTYPES = ("float64", "float32")
SIDECAR_FORMAT = "hopper-onnx-1"

_INSTALL_HINT = 'ONNX export needs the export extra: pip install "hopper[export]"'


def _require_onnx() -> Any:
    try:
        import onnx
    except ImportError as exc:  # the optional extra
        raise ImportError(_INSTALL_HINT) from exc
    return onnx


def exportable(controller: Controller) -> bool:
    """True for the controllers with weights that :func:`onnx_model` can write (not those with
    a righting reflex, whose Newton iterations have no ONNX graph here)."""
    if isinstance(controller, MlpController):
        return controller.spec.reflex is None
    return isinstance(controller, NetworkController)


def architecture(controller: NetworkController | MlpController) -> str:
    """``"9-25-2 sigmoid network"`` or ``"9-64-64-2 tanh MLP"``."""
    if isinstance(controller, MlpController):
        return controller.spec.architecture.replace("MLP", "tanh MLP")
    return f"{N_INPUTS}-{controller.spec.n_hidden}-2 sigmoid network"


def onnx_model(
    controller: Controller,
    *,
    row: int = 0,
    dtype: str = "float64",
    name: str | None = None,
    doc: str = "",
) -> Any:
    """The ONNX ``ModelProto`` of weight row ``row`` of a network or MLP controller.

    Parameters
    ----------
    controller : a :class:`NetworkController` or :class:`MlpController`.
    row : the population row to export (weight files hold one, row 0).
    dtype : ``"float64"`` (the kernel's precision) or ``"float32"`` (the whole graph in float32).
    name : the graph's name (default: the controller's name).
    doc : the model's doc string.

    Raises ``ValueError`` for a controller without weights, a bad row or dtype, and
    ``ImportError`` (naming the extra) without the ``onnx`` package.
    """
    if isinstance(controller, MlpController) and controller.spec.reflex is not None:
        raise ValueError(
            f"controller {controller.name!r} starts with a righting reflex, which has no ONNX "
            "graph here; export its networks alone (learned-pair for learned)"
        )
    if not exportable(controller):
        raise ValueError(
            f"controller {controller.name!r} has no weights to export; allowed: a network or "
            "MLP controller (network, learned-pair, paper-learned or a weights file)"
        )
    assert isinstance(controller, NetworkController | MlpController)
    if dtype not in DTYPES:
        raise ValueError(f"dtype={dtype!r} is not allowed; choose one of {list(DTYPES)}")
    if not (0 <= row < controller.population_size):
        raise ValueError(f"row={row!r} must lie in [0, {controller.population_size})")
    onnx = _require_onnx()
    from onnx import TensorProto, helper, numpy_helper

    np_dtype = np.float64 if dtype == "float64" else np.float32
    elem = TensorProto.DOUBLE if dtype == "float64" else TensorProto.FLOAT
    nodes: list[Any] = []
    inits: list[Any] = []

    def const(cname: str, value: Any, dt: Any = np_dtype) -> str:
        inits.append(numpy_helper.from_array(np.asarray(value, dtype=dt), name=cname))
        return cname

    def node(op: str, inputs: list[str], out: str, **attrs: Any) -> str:
        nodes.append(helper.make_node(op, inputs, [out], name=out, **attrs))
        return out

    spec = controller.spec
    shift = np.asarray(spec.input_shift, dtype=np.float64)
    scale = np.asarray(spec.input_scale, dtype=np.float64)
    # ---- inputs: state[:, 1:10], angles wrapped (hopper.state.wrap_angle), shifted and scaled
    first, last = INPUT_STATE_INDEX[0], INPUT_STATE_INDEX[-1] + 1
    assert INPUT_STATE_INDEX == tuple(range(first, last))
    x9 = node(
        "Slice",
        [
            INPUT_NAME,
            const("slice_start", [first], np.int64),
            const("slice_end", [last], np.int64),
            const("slice_axis", [1], np.int64),
        ],
        "inputs_raw",
    )
    pi = const("pi", math.pi)
    two_pi = const("two_pi", 2.0 * math.pi)
    shifted = node("Add", [x9, pi], "wrap_shifted")
    turns = node("Floor", [node("Div", [shifted, two_pi], "wrap_ratio")], "wrap_turns")
    wrapped = node("Sub", [x9, node("Mul", [two_pi, turns], "wrap_offset")], "inputs_wrapped")
    mask = np.zeros((1, N_INPUTS), dtype=np.bool_)
    mask[0, INPUT_STATE_INDEX.index(THETA)] = True
    mask[0, INPUT_STATE_INDEX.index(PHI)] = True
    x9w = node("Where", [const("angle_mask", mask, np.bool_), wrapped, x9], "inputs_angles")
    s = node(
        "Div",
        [
            node("Sub", [x9w, const("input_shift", shift[None, :])], "inputs_centred"),
            const("input_scale", scale[None, :]),
        ],
        "inputs_scaled",
    )
    # The two maps of hopper.controllers.ranges, as graph constants.
    lo, hi = bounds(spec.u0_range, spec.u1_range)
    weights = controller.weights[row]
    one = const("one", 1.0)

    def sigmoid(z: str, tag: str) -> str:
        # 1 / (1 + exp(-z)), the kernel's _sigmoid, rather than the Sigmoid operator.
        e = node("Exp", [node("Neg", [z], f"{tag}_neg")], f"{tag}_exp")
        return node("Div", [one, node("Add", [one, e], f"{tag}_den")], f"{tag}_sigmoid")

    if isinstance(controller, NetworkController):
        v = controller.spec.unflatten(weights)
        z1 = node("Gemm", [s, const("W1", v["W1"]), const("b1", v["b1"])], "hidden_pre", transB=1)
        h = sigmoid(z1, "hidden")
        z2 = node("Gemm", [h, const("W2", v["W2"]), const("b2", v["b2"])], "output_pre", transB=1)
        y = sigmoid(z2, "output")
        span = node("Mul", [const("output_span", (hi - lo)[None, :]), y], "output_scaled")
        node("Add", [const("output_low", lo[None, :]), span], OUTPUT_NAME)
    else:

        def mlp(flat: np.ndarray, tag: str, inputs: str | None = None) -> str:
            layers = controller.spec.unflatten(flat)
            a = s if inputs is None else inputs
            for k, (W, b) in enumerate(layers[:-1], start=1):
                W_, b_ = const(f"{tag}W{k}", W), const(f"{tag}b{k}", b)
                a = node("Tanh", [node("Gemm", [a, W_, b_], f"{tag}hidden{k}_pre", transB=1)],
                         f"{tag}hidden{k}")  # fmt: skip
            W, b = layers[-1]
            k = len(layers)
            W_, b_ = const(f"{tag}W{k}", W), const(f"{tag}b{k}", b)
            z = node("Gemm", [a, W_, b_], f"{tag}output_pre", transB=1)
            return node("Clip", [z, const(f"{tag}minus_one", -1.0), one], f"{tag}action")

        nets = controller.spec.networks(weights)
        if len(nets) == 1:
            act = mlp(nets[0], "")
        else:
            # The gated pair (hopper.controllers.mlp): the inner network's action while the
            # wrapped body angle is within the gate, the outer one's beyond.
            col = INPUT_STATE_INDEX.index(PHI)
            phi = node(
                "Slice",
                [wrapped, const("phi_start", [col], np.int64),
                 const("phi_end", [col + 1], np.int64), const("phi_axis", [1], np.int64)],
                "phi_wrapped",
            )  # fmt: skip
            near = node(
                "LessOrEqual",
                [node("Abs", [phi], "phi_abs"), const("gate", controller.spec.gate)],
                "inside_gate",
            )
            outer = mlp(nets[1], "outer_")
            if controller.spec.mirror:
                # The outer network on the reflected inputs, its hip torque reflected back,
                # where the body leans to negative angles (hopper.controllers.mlp, "Mirror").
                signs = INPUT_MIRROR_SIGNS[None, :]
                reflected_in = node(
                    "Div",
                    [node("Sub", [node("Mul", [x9w, const("mirror_signs", signs)],
                                       "inputs_reflected"), "input_shift"], "reflected_centred"),
                     "input_scale"],
                    "reflected_scaled",
                )  # fmt: skip
                mirrored = mlp(nets[1], "mirrored_", reflected_in)
                back = node("Mul", [mirrored, const("torque_sign", [[-1.0, 1.0]])], "mirrored_back")
                negative = node("Less", [phi, const("zero", 0.0)], "phi_negative")
                outer = node("Where", [negative, back, outer], "outer_chosen")
            act = node("Where", [near, mlp(nets[0], "inner_"), outer], "action")
        # c + h a with c = 0.5 (lo + hi), h = 0.5 (hi - lo): mlp_control's operations.
        centre, half = centre_half(spec.u0_range, spec.u1_range)
        scaled = node("Mul", [const("output_half_width", half[None, :]), act], "output_scaled")
        node("Add", [const("output_centre", centre[None, :]), scaled], OUTPUT_NAME)

    graph = helper.make_graph(
        nodes,
        name or controller.name,
        [helper.make_tensor_value_info(INPUT_NAME, elem, ["B", len(STATE_NAMES)])],
        [helper.make_tensor_value_info(OUTPUT_NAME, elem, ["B", 2])],
        initializer=inits,
    )
    model = helper.make_model(
        graph,
        opset_imports=[helper.make_opsetid("", OPSET)],
        producer_name="hopper",
        producer_version=provenance()["hopper_version"],
        doc_string=doc or f"{architecture(controller)}: state (B, 12) -> controls (B, 2)",
    )
    model.ir_version = IR_VERSION
    helper.set_model_props(
        model,
        {
            "input": f"{INPUT_NAME} (B, 12): " + ", ".join(STATE_NAMES),
            "output": f"{OUTPUT_NAME} (B, 2): u0 hip torque [N m], u1 leg actuator velocity [m/s]",
            "control_period_s": repr(float(controller.control_period)),
        },
    )
    onnx.checker.check_model(model)
    return model


def sidecar(
    controller: NetworkController | MlpController,
    *,
    dtype: str = "float64",
    meta: dict[str, Any] | None = None,
    source: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """The JSON description written beside an exported model.

    ``meta`` is the weight file's JSON (:func:`hopper.weights.load_any_weights`): its training
    record, scores and provenance are kept under ``training_provenance``; ``source`` says where
    the weights came from (name, file, SHA-256).
    """
    spec = controller.spec
    period = float(controller.control_period)
    meta = dict(meta or {})
    return {
        "format": SIDECAR_FORMAT,
        "architecture": architecture(controller),
        "controller": controller.to_dict(),
        "source": source or {},
        "opset": OPSET,
        "dtype": dtype,
        "input": {
            "name": INPUT_NAME,
            "shape": ["B", len(STATE_NAMES)],
            "dtype": dtype,
            "components": list(STATE_NAMES),
            "units": list(STATE_UNITS),
            "used": [STATE_NAMES[i] for i in INPUT_STATE_INDEX],
            "network_inputs": list(INPUT_NAMES),
            "angle_wrapping": "theta, phi -> x - 2 pi floor((x + pi) / (2 pi)), in [-pi, pi)",
            "input_shift": list(spec.input_shift),
            "input_scale": list(spec.input_scale),
        },
        "output": {
            "name": OUTPUT_NAME,
            "shape": ["B", 2],
            "dtype": dtype,
            "components": list(OUTPUT_NAMES),
            "descriptions": list(OUTPUT_DESCRIPTIONS),
            "units": list(OUTPUT_UNITS),
            "ranges": [list(spec.u0_range), list(spec.u1_range)],
        },
        "control_period": period,
        "control": (
            f"sample-and-hold: evaluate at t = 0, {period:g} s, ... and hold the controls"
            if period > 0
            else "continuous: evaluate at every integrator stage"
        ),
        "training_provenance": {
            k: meta[k] for k in ("training", "provenance", "model", "scores") if k in meta
        }
        | {k: v for k, v in meta.items() if k not in ("format", "network", "training",
                                                      "provenance", "model", "scores")},
        "export_provenance": provenance(),
    }  # fmt: skip


def export_onnx(
    controller: Controller,
    path: str | os.PathLike[str],
    *,
    row: int = 0,
    dtype: str = "float64",
    meta: dict[str, Any] | None = None,
    source: dict[str, Any] | None = None,
    extra: dict[str, Any] | None = None,
) -> tuple[Path, Path]:
    """Write ``path`` (``.onnx``) and its sidecar (same stem, ``.json``) atomically.

    ``extra`` is added to the sidecar.  Returns ``(model path, sidecar path)``; the sidecar
    records the model's SHA-256.
    """
    model = onnx_model(controller, row=row, dtype=dtype)
    assert isinstance(controller, NetworkController | MlpController)
    target = Path(path)
    data = model.SerializeToString()
    with atomic_path(target) as tmp:
        tmp.write_bytes(data)
    desc = sidecar(controller, dtype=dtype, meta=meta, source=source)
    desc["onnx_file"] = target.name
    desc["onnx_sha256"] = hashlib.sha256(data).hexdigest()
    desc.update(extra or {})
    side = write_json(target.with_suffix(".json"), desc)
    return target, side


class OnnxPolicy:
    """An exported model run by onnxruntime: ``policy(states (B, 12)) -> controls (B, 2)``.

    ``source`` is a path to an ``.onnx`` file or a ``ModelProto``.  The session runs on one
    thread; states are cast to the model's input dtype and the controls returned as float64.
    """

    def __init__(self, source: Any) -> None:
        try:
            import onnxruntime as ort
        except ImportError as exc:
            raise ImportError(_INSTALL_HINT) from exc
        src = str(source) if isinstance(source, str | os.PathLike) else source.SerializeToString()
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = 1
        opts.inter_op_num_threads = 1
        self.session = ort.InferenceSession(
            src, sess_options=opts, providers=["CPUExecutionProvider"]
        )
        elem = self.session.get_inputs()[0].type
        self.dtype = np.float32 if elem == "tensor(float)" else np.float64

    def __call__(self, states: np.ndarray) -> np.ndarray:
        x = np.ascontiguousarray(np.asarray(states).reshape(-1, len(STATE_NAMES)), self.dtype)
        (out,) = self.session.run([OUTPUT_NAME], {INPUT_NAME: x})
        return np.asarray(out, dtype=np.float64)


def simulate_held(
    policy: Any,
    x0: np.ndarray,
    *,
    control_period: float,
    model: ParamsLike = None,
    dt: float = 1e-4,
    horizon: float = 5.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Simulate drops under controls computed outside the kernel and held for a period.

    At ``t = 0, P, 2P, ...`` (``P = control_period`` [s], a whole number of steps of ``dt``)
    ``policy`` maps the states ``(B, 12)`` of the trajectories still up to controls ``(B, 2)``;
    the project's kernel steps them with :class:`hopper.controllers.HeldControls` for ``P``.

    Returns ``(t_fall (B,) [s], fell (B,) bool)``: the fall time (``horizon`` if none) as
    :func:`hopper.integrate.simulate` reports it.
    """
    from hopper.controllers import HeldControls
    from hopper.integrate import horizon_steps, simulate

    X = np.array(np.atleast_2d(np.asarray(x0, dtype=np.float64)), copy=True)
    n_periods = horizon_steps(horizon, control_period)
    horizon_steps(control_period, dt)  # ValueError unless whole steps
    B = X.shape[0]
    t_fall = np.full(B, float(n_periods * control_period))
    fell = np.zeros(B, dtype=np.bool_)
    for k in range(n_periods):
        alive = np.flatnonzero(~fell)
        if alive.size == 0:
            break
        u = np.asarray(policy(X[alive]), dtype=np.float64).reshape(alive.size, 2)
        res = simulate(
            X[alive], HeldControls(u), model=model, dt=dt, horizon=control_period,
            weight_index=np.arange(alive.size),
        )  # fmt: skip
        X[alive] = res.final_state
        down = alive[res.fell]
        fell[down] = True
        t_fall[down] = k * control_period + res.t_fall[res.fell]
    return t_fall, fell
