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

from hopper.params import ModelParams, preset  # noqa: E402


@pytest.fixture(scope="session")
def tedrake() -> ModelParams:
    """The default plant (spec/model.md §4, ``tedrake`` preset)."""
    return ModelParams()


@pytest.fixture(scope="session")
def raibert1984() -> ModelParams:
    """Raibert's anchored 2-D ground with his damping values (``raibert1984`` preset)."""
    return preset("raibert1984")
