"""Choosing where simulations run from the command line (--backend, --scheduler)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from hopper.cli import main
from hopper.evaluate import make_backend


def test_scheduler_without_dask_backend_is_rejected(capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["evaluate", "--controller", "none", "--n", "3", "--scheduler", "tcp://h:1"])
    assert code == 2
    err = capsys.readouterr().err
    assert "--scheduler" in err and "--backend dask" in err


def test_make_backend_rejects_scheduler_for_local_backends() -> None:
    with pytest.raises(ValueError, match="scheduler"):
        make_backend("serial", 0, "tcp://127.0.0.1:8786")


def test_evaluate_through_local_dask_cluster_matches_in_process(
    capsys: pytest.CaptureFixture[str],
) -> None:
    pytest.importorskip("distributed")
    args = ["evaluate", "--controller", "raibert", "--n", "6", "--seed", "1", "--dt", "5e-4"]
    assert main([*args, "--json"]) == 0
    local = json.loads(capsys.readouterr().out)
    assert main([*args, "--json", "--backend", "dask", "--workers", "1"]) == 0
    remote = json.loads(capsys.readouterr().out)
    for key in ("n", "successes", "ros", "rmst"):
        assert local[key] == remote[key]
    assert np.isfinite(local["rmst"])


@pytest.mark.parametrize("name", ["learned", "paper-learned"])
def test_shipped_controllers_are_the_packaged_weights(
    name: str, capsys: pytest.CaptureFixture[str]
) -> None:
    from hopper.commands.common import resolve_controller
    from hopper.controllers import MlpController, NetworkController
    from hopper.weights import load_any_weights, shipped_weights_path

    w, spec, meta = load_any_weights(shipped_weights_path(name))
    c = resolve_controller(name, None)
    assert np.array_equal(c.weights_array()[0], w)
    if name == "paper-learned":  # the paper's 9-25-2 network
        assert isinstance(c, NetworkController)
        assert spec.n_params == 302 and meta["network"]["n_hidden"] == 25
    else:  # the best controller found: an MLP, sampled every 10 ms
        assert isinstance(c, MlpController) and c.control_period == 0.01
    args = ["simulate", "--controller", name, "--body-angle", "0.4", "--hip-angle", "0.2"]
    assert main([*args, "--horizon", "0.5", "--dt", "5e-4", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["controller"] == name
    assert out["weights"].endswith(name.replace("-", "_") + ".npz")
