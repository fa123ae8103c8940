"""The shipped controllers' outcomes are pinned: any change in their behaviour is seen.

``raibert``, ``paper-learned`` and ``learned`` are re-measured on 40 fixed starts of the frozen
set (RK4, dt = 1e-4 s, T = 5 s) and compared with ``tests/data/controller_pins.json``: the exact
number of starts that do not fall and every fall time.  A change that is meant to alter them (a
new shipped ``learned``, a change to the kernel, the MLP, sample-and-hold or the plant) must be
explained and the pins rewritten with ``scripts/pin_controllers.py``.
"""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "scripts" / "pin_controllers.py"
PINS = Path(__file__).resolve().parent / "data" / "controller_pins.json"
RERUN = (
    "if the change is intended, explain it and rewrite the pins with "
    "`.venv/bin/python scripts/pin_controllers.py`"
)


def _script() -> ModuleType:
    spec = importlib.util.spec_from_file_location("pin_controllers", SCRIPT)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def pins() -> dict[str, Any]:
    return json.loads(PINS.read_text())  # type: ignore[no-any-return]


def test_pin_file_describes_the_script_settings(pins: dict[str, Any]) -> None:
    from hopper.evalset import EVAL_SET_SHA256

    s = _script()
    settings = (pins["dt"], pins["horizon"], pins["preset"], tuple(pins["indices"]))
    if settings != (s.DT, s.HORIZON, s.PRESET, s.INDICES):
        pytest.fail(f"{PINS.name} was written with other settings than {SCRIPT.name}; {RERUN}")
    assert pins["eval_set_sha256"] == EVAL_SET_SHA256
    assert (
        set(pins["controllers"])
        == set(s.CONTROLLERS)
        == {"raibert", "paper-learned", "learned", "learned-pair", "learned-com", "robust"}
    )


@pytest.mark.parametrize(
    "name", ["raibert", "paper-learned", "learned", "learned-pair", "learned-com", "robust"]
)
def test_shipped_controller_matches_its_pin(pins: dict[str, Any], name: str) -> None:
    pin = pins["controllers"][name]
    got = _script().measure(name)
    if got["weights_sha256"] != pin["weights_sha256"]:
        pytest.fail(
            f"{name}: the shipped weight file changed (sha256 {got['weights_sha256']}, pinned "
            f"{pin['weights_sha256']}); {RERUN}"
        )
    problems = []
    if got["successes"] != pin["successes"]:
        problems.append(f"{got['successes']} starts without a fall, pinned {pin['successes']}")
    t, t_pin = np.array(got["t_fall"]), np.array(pin["t_fall"])
    # Fall times are located within the step: equal to rounding on any machine.
    changed = np.flatnonzero(~np.isclose(t, t_pin, rtol=0.0, atol=1e-9))
    if changed.size:
        problems.append(
            f"fall times differ at {changed.size} of {t.size} starts (sum {got['t_fall_sum']:.9f}"
            f" s, pinned {pin['t_fall_sum']:.9f} s)"
        )
    # The states at the end pin a controller whose pinned starts all survive (robust).
    if not np.isclose(got["final_state_sum"], pin["final_state_sum"], rtol=1e-9, atol=1e-9):
        problems.append(
            f"the final states differ (sum {got['final_state_sum']!r}, pinned "
            f"{pin['final_state_sum']!r})"
        )
    if problems:
        pytest.fail(f"{name} on the pinned starts: {'; '.join(problems)}; {RERUN}")
    assert got["t_fall_sum"] == pytest.approx(pin["t_fall_sum"], abs=1e-7)
