"""``hopper plot TARGET ...``: redraw pictures from saved data, without simulating.

Targets:

* ``hopper plot map DIR``: ``map.png`` and ``map_tf.png`` from ``DIR/map.npz`` (``hopper map``);
* ``hopper plot survival DIR``: ``survival.png`` from ``DIR/results.npz`` (``hopper evaluate
  --out``).

Further targets register themselves: a module ``hopper.commands.plot_<name>`` (``-`` in the name
becomes ``_``) listed in :data:`EXTRA_TARGETS` that defines ``register(plot_subparsers)`` is
added when it exists, so e.g. ``hopper plot learning-curve RUN`` can live in its own module.
"""

from __future__ import annotations

import argparse
import importlib
import json
from pathlib import Path

from hopper.commands.common import CLIError, check_output_dir, check_output_file

#: Resolution limits of redrawn pictures [dots per inch].
DPI_RANGE = (10, 1200)
#: Picture formats a redrawn picture may have.
PICTURE_FORMATS = (".png", ".pdf", ".svg")

#: Targets provided by their own modules (``hopper.commands.plot_<name>``), added if present.
EXTRA_TARGETS = ("learning-curve",)


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "plot",
        help="redraw pictures from saved data",
        description="Redraw pictures from saved data, without simulating.",
    )
    targets = p.add_subparsers(dest="plot_target", metavar="TARGET", required=True)
    _register_map(targets)
    _register_survival(targets)
    for name in EXTRA_TARGETS:
        module_name = f"hopper.commands.plot_{name.replace('-', '_')}"
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            if exc.name != module_name:
                raise
            continue
        module.register(targets)


# --------------------------------------------------------------------------- map


def _register_map(targets: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = targets.add_parser(
        "map",
        help="the region-of-stability map and t_f heat map from DIR/map.npz",
        description="Redraw map.png (Figure 3, the paper's colours) and map_tf.png from the "
        "data that `hopper map` saved.",
    )
    p.add_argument("dir", metavar="DIR", help="directory written by `hopper map` (or its map.npz)")
    p.add_argument("--out", default=None, metavar="DIR", help="where to write (default: DIR)")
    p.add_argument("--dpi", type=int, default=150, help="resolution (default: 150)")
    p.set_defaults(func=run_map)


def run_map(args: argparse.Namespace) -> int:
    from hopper.analysis.maps import load_map
    from hopper.viz.maps import save_map_figures

    src = Path(args.dir)
    if not DPI_RANGE[0] <= args.dpi <= DPI_RANGE[1]:
        raise CLIError("--dpi", args.dpi, f"must lie in [{DPI_RANGE[0]}, {DPI_RANGE[1]}]")
    try:
        data = load_map(src)
    except ValueError as exc:
        raise CLIError("DIR", args.dir, str(exc)) from None
    out = Path(args.out) if args.out else (src if src.is_dir() else src.parent)
    check_output_dir("--out" if args.out else "DIR", out)
    pictures = save_map_figures(data, out, dpi=args.dpi)
    print(f"wrote {pictures['map']}, {pictures['tf_map']}")
    return 0


# --------------------------------------------------------------------------- survival


def _register_survival(targets: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = targets.add_parser(
        "survival",
        help="survival curves S(t) from DIR/results.npz",
        description="Draw survival.png from the per-start data that `hopper evaluate --out` saved.",
    )
    p.add_argument("dir", metavar="DIR", help="directory written by `hopper evaluate --out`")
    p.add_argument(
        "--out", default=None, metavar="FILE", help="picture (default: DIR/survival.png)"
    )
    p.add_argument("--log", action="store_true", help="logarithmic S axis")
    p.set_defaults(func=run_survival)


def run_survival(args: argparse.Namespace) -> int:
    from hopper.io import read_npz
    from hopper.viz.maps import save_figure
    from hopper.viz.survival import plot_survival

    src = Path(args.dir)
    path = src / "results.npz" if src.is_dir() else src
    try:
        z = read_npz(path)
        config = json.loads(str(z["config"][()]))
        times = z["survival_times"]
        labels = [c.get("label", c.get("name", "?")) for c in config["controllers"]]
        keys = ["survival", "survival_b"] + [f"survival_{k}" for k in range(2, len(labels))]
        curves = [(lab, times, z[k]) for lab, k in zip(labels, keys, strict=False)]
        horizons = [float(h) for h in z["horizons"]]
        for lab, t, surv in curves:
            if t.ndim != 1 or surv.shape != t.shape or t.dtype.kind != "f":
                raise ValueError(
                    f"{path}: survival curve of {lab!r} has shape {surv.shape}, its times "
                    f"{t.shape} ({t.dtype}); expected equal 1-D float arrays"
                )
    except ValueError as exc:
        raise CLIError("DIR", args.dir, str(exc)) from None
    except (KeyError, json.JSONDecodeError) as exc:
        raise CLIError("DIR", args.dir, f"not a results.npz of `hopper evaluate` ({exc})") from None
    out = Path(args.out) if args.out else path.parent / "survival.png"
    if out.suffix.lower() not in PICTURE_FORMATS:
        raise CLIError("--out", out, f"the file must end in one of {PICTURE_FORMATS}")
    check_output_file("--out" if args.out else "DIR", out)
    fig = plot_survival(curves, horizons=horizons, log_scale=args.log)
    save_figure(fig, out)
    print(f"wrote {out}")
    return 0
