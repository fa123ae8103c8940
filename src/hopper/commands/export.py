"""``hopper export``: write a controller with weights as an ONNX model with a JSON sidecar.

The model maps a batch of states ``state`` (B, 12), in the order and units of
``hopper.state``, to ``controls`` (B, 2): hip torque [N m] and leg-actuator velocity [m/s],
with the angle wrapping, input scalings, output mapping and clipping of the kernel inside the
graph (``hopper.export``).  ``FILE.json`` beside it names the input and output, their units,
the control period of a held controller and the weight file's training record.  With
onnxruntime installed the written file is checked against the kernel on random states.
Needs the optional extra: ``pip install "hopper[export]"``.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

from hopper.analysis.ros import json_ready
from hopper.commands.common import CLIError, add_controller_options, warn
from hopper.controllers import MlpController, NetworkController
from hopper.io import file_sha256, report_path, to_json

FORMATS = ("onnx",)


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "export",
        help="write a controller with weights as an ONNX model (with a JSON sidecar)",
        description=__doc__.split("\n\n")[0].replace("``", "") if __doc__ else None,
    )
    add_controller_options(p, required=False)
    p.add_argument(
        "--format", default="onnx", help=f"file format: one of {', '.join(FORMATS)} (default onnx)"
    )
    p.add_argument(
        "--dtype", default="float64",
        help="precision of the graph: float64 (default, the kernel's) or float32",
    )  # fmt: skip
    p.add_argument("--out", required=True, metavar="FILE.onnx", help="model file to write")
    p.add_argument(
        "--check", type=int, default=2000, metavar="N",
        help="compare the written model with the kernel on N random states (default 2000; "
        "0: no check; needs onnxruntime)",
    )  # fmt: skip
    p.add_argument("--json", action="store_true", help="print a JSON summary")
    p.set_defaults(func=run)


def check_states(n: int, seed: int = 0) -> np.ndarray:
    """``n`` random states (n, 12) spanning flight and stance, angles up to +-20 rad."""
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(n, 12)) * np.array(
        [1.0, 0.5, 1.5, 1.5, 0.15, 3.0, 3.0, 10.0, 10.0, 3.0, 0.05, 1.0]
    )
    x[:, 4] += 1.0
    wide = rng.random(n) < 0.25
    x[wide, 2:4] = rng.uniform(-20.0, 20.0, size=(int(wide.sum()), 2))
    return x


def run(args: argparse.Namespace) -> int:
    from hopper import export
    from hopper.commands.options import named_controller

    if args.format not in FORMATS:
        raise CLIError("--format", args.format, f"allowed: {', '.join(FORMATS)}")
    if args.dtype not in export.DTYPES:
        raise CLIError("--dtype", args.dtype, f"allowed: {', '.join(export.DTYPES)}")
    if args.check < 0:
        raise CLIError("--check", args.check, "must be 0 (no check) or a number of states")
    out = Path(args.out)
    if out.suffix != ".onnx":
        raise CLIError("--out", args.out, "must be a file name ending in .onnx")
    if args.controller is None and args.weights is None:
        raise CLIError("--controller", "(none)", "name a controller or give --weights FILE")
    nc = named_controller(args.controller, args.weights)
    if isinstance(nc.controller, MlpController) and nc.controller.spec.reflex is not None:
        raise CLIError(
            "--controller", args.controller or args.weights,
            "starts with a righting reflex, which has no ONNX graph; export its networks "
            "alone (learned-pair for learned; --controller network --weights "
            "docs/results/robust_reflex_trained/network.npz for robust)",
        )  # fmt: skip
    if not export.exportable(nc.controller):
        raise CLIError(
            "--controller", args.controller,
            "has no weights to export; allowed: network (with --weights FILE), learned-pair, "
            "learned-com, paper-learned",
        )  # fmt: skip
    assert isinstance(nc.controller, NetworkController | MlpController)
    meta: dict[str, Any] = {}
    if nc.weights is not None:
        from hopper.weights import load_any_weights

        _, _, meta = load_any_weights(nc.weights)
    source = {
        "label": nc.label,
        "weights_file": None if nc.weights is None else report_path(nc.weights),
        "weights_sha256": nc.weights_sha256,
    }
    try:
        model = export.onnx_model(nc.controller, dtype=args.dtype)
    except ImportError as exc:
        raise CLIError("--format", args.format, str(exc)) from None
    check: dict[str, object] | None = None
    abs_err: list[float] = []
    rel_err: list[float] = []
    if args.check:
        try:
            policy = export.OnnxPolicy(model)
        except ImportError:
            warn("onnxruntime is not installed; the written model was not checked")
        else:
            from hopper.controllers import controls
            from hopper.params import ModelParams

            x = check_states(args.check)
            ref = controls(nc.controller, x, ModelParams().to_array())
            err = np.abs(policy(x) - ref)
            rel = err / np.maximum(np.abs(ref), np.finfo(np.float64).tiny)
            abs_err = [float(v) for v in err.max(axis=0)]
            rel_err = [float(v) for v in rel.max(axis=0)]
            check = {
                "states": args.check,
                "against": "hopper.controllers.controls (the compiled kernel), float64",
                "max_abs_error": abs_err,
                "max_rel_error": rel_err,
            }
    model_path, side_path = export.export_onnx(
        nc.controller, out, dtype=args.dtype, meta=meta, source=source,
        extra=None if check is None else {"check": check},
    )  # fmt: skip
    summary = {
        "model": str(model_path),
        "sidecar": str(side_path),
        "bytes": model_path.stat().st_size,
        "sha256": file_sha256(model_path),
        "architecture": export.architecture(nc.controller),
        "dtype": args.dtype,
        "control_period": float(nc.controller.control_period),
        "check": check,
    }
    if args.json:
        print(to_json(json_ready(summary), indent=None))
        return 0
    period = summary["control_period"]
    print(
        f"hopper export: {nc.label} ({summary['architecture']}, {args.dtype}"
        + (f", held {period:g} s" if period else "")
        + f") -> {model_path} ({summary['bytes']:,} bytes), {side_path}"
    )
    if check is not None:
        print(
            f"  check on {args.check} random states: max |error| u0 {abs_err[0]:.3g} N m, "
            f"u1 {abs_err[1]:.3g} m/s; max relative {max(rel_err):.3g}"
        )
    return 0
