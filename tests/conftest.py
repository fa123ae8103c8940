"""Shared fixtures of the test suite."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

# The independent reference model lives next to the tests (tests/reference_model.py); make it
# importable whatever pytest's import mode is.
_TESTS = str(Path(__file__).resolve().parent)
if _TESTS not in sys.path:
    sys.path.insert(0, _TESTS)

import hopper.integrate  # noqa: E402
from hopper.params import ModelParams, preset  # noqa: E402


@pytest.fixture(scope="session")
def tedrake() -> ModelParams:
    """The default plant (spec/model.md §4, ``tedrake`` preset)."""
    return ModelParams()


@pytest.fixture(scope="session")
def raibert1984() -> ModelParams:
    """Raibert's anchored 2-D ground with his damping values (``raibert1984`` preset)."""
    return preset("raibert1984")


@pytest.fixture
def no_simulation(monkeypatch: pytest.MonkeyPatch) -> None:
    """Any simulation is a failure: bad input must be reported before anything runs."""

    def refuse(*args: object, **kwargs: object) -> None:
        raise AssertionError("a simulation ran before the bad input was reported")

    monkeypatch.setattr(hopper.integrate, "_simulate_serial", refuse)
    monkeypatch.setattr(hopper.integrate, "_simulate_threaded", refuse)
