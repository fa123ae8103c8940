"""Controllers by name (hopper.named) and one drop (hopper.analysis.drop) as a library: the
command line only adds its option names to the errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hopper.analysis import pages
from hopper.analysis.drop import DropSettings, Pictures, draw_drop, simulate_drop, write_drop
from hopper.controllers import make_controller
from hopper.named import (
    MissingWeightsError,
    NamedController,
    UnknownControllerError,
    controller_by_name,
    controller_from_spec,
    ignores_weights,
    named_controller,
)
from hopper.params import ModelParams
from hopper.weights import shipped_weights_path


def test_names_resolve_without_the_command_line() -> None:
    assert controller_by_name("raibert", None).name == "raibert"
    assert controller_by_name("raibert", "ignored.npz").name == "raibert"
    assert ignores_weights("raibert") and ignores_weights("learned")
    assert not ignores_weights("network") and not ignores_weights(None)
    shipped = shipped_weights_path("learned")
    assert controller_by_name(None, str(shipped)).name in ("network", "mlp")
    with pytest.raises(MissingWeightsError):
        controller_by_name("network", None)
    with pytest.raises(UnknownControllerError, match="allowed: none, raibert"):
        controller_by_name("bogus", None)
    with pytest.raises(ValueError):
        controller_by_name("network", "/no/such/file.npz")


def test_labels_and_weight_files() -> None:
    nc = named_controller("learned", None)
    assert nc.label == "learned" and nc.weights == str(shipped_weights_path("learned"))
    assert nc.describe()["weights_sha256"] == nc.weights_sha256
    assert named_controller("raibert", None).label == "raibert"
    assert controller_from_spec(" raibert ").label == "raibert"
    spec = controller_from_spec(f"network:{shipped_weights_path('learned')}")
    assert spec.label == "network:learned" and spec.weights_sha256 == nc.weights_sha256
    with pytest.raises(UnknownControllerError, match=r"or a weights file FILE\.npz"):
        controller_from_spec("nope")
    # Reports built on hopper.analysis.pages keep using the same class.
    assert pages.NamedController is NamedController


def test_one_drop_is_simulated_and_written(tmp_path: Path) -> None:
    settings = DropSettings(
        controller_name="raibert", weights=None, body_angle=0.3, hip_angle=-0.6,
        horizon=0.5, dt=1e-3, preset="tedrake",
    )  # fmt: skip
    drop = simulate_drop(settings, ModelParams(), make_controller("raibert"))
    assert drop.states.shape == (drop.times.size, 12)
    assert drop.summary()["controller"] == "raibert"
    npz, cfg = write_drop(drop, tmp_path)
    assert npz.name == "trajectory.npz" and cfg.name == "config.json"
    z = np.load(npz)
    np.testing.assert_array_equal(z["states"], drop.states)
    assert draw_drop(drop, Pictures()) == []  # nothing asked, nothing drawn
