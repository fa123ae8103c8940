"""Controllers by name: a built-in controller, a shipped weight file or a weights file.

What the command line's ``--controller NAME`` / ``--weights FILE`` / ``--compare NAME_OR_FILE``
mean, as a library (the commands add only their option names to the errors):

* :func:`controller_by_name`: the :class:`~hopper.controllers.Controller` itself;
* :func:`named_controller` and :func:`controller_from_spec`: the same as a
  :class:`NamedController`, the controller with the label a report shows and the weight file
  (path and SHA-256) that identifies it.

Bad names and unreadable weight files raise :class:`ValueError` (subclasses below say which
input was wrong); nothing prints.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hopper.controllers import CONTROLLER_NAMES, Controller, make_controller
from hopper.io import file_sha256, report_path
from hopper.weights import SHIPPED_WEIGHTS, load_controller, shipped_weights_path

#: Controllers that need no weights file: the built-in ones and those shipped as package data.
NAMED_CONTROLLERS = (*CONTROLLER_NAMES, *SHIPPED_WEIGHTS)
#: Every name :func:`controller_by_name` takes (``network`` needs a weights file).
CONTROLLER_CHOICES = (*NAMED_CONTROLLERS, "network")


class UnknownControllerError(ValueError):
    """The name is none of :data:`CONTROLLER_CHOICES`."""


class MissingWeightsError(ValueError):
    """The ``network`` controller was named without a weights file."""


@dataclass(frozen=True, eq=False)
class NamedController:
    """A controller with the label a report shows and what identifies it."""

    controller: Controller
    label: str
    weights: str | None = None
    weights_sha256: str | None = None

    def describe(self) -> dict[str, Any]:
        d = self.controller.to_dict()
        d["label"] = self.label
        if self.weights is not None:
            d["weights_file"] = report_path(self.weights)
            d["weights_sha256"] = self.weights_sha256
        return d


def ignores_weights(name: str | None) -> bool:
    """Whether a weights file given with ``name`` is ignored (the controller needs none)."""
    return name in NAMED_CONTROLLERS


def _weights_spec(spec: str) -> str | None:
    """The weights file ``spec`` names (``FILE.npz``, ``network:FILE``, an existing file), or
    None if it names none."""
    path = spec.split(":", 1)[1] if spec.startswith("network:") else spec
    if spec.startswith("network:") or path.endswith(".npz") or Path(path).is_file():
        return path
    return None


def _names_a_file(name: str | None, weights: object) -> bool:
    """Whether ``name`` is itself a weights file, given without ``weights``: what
    ``--compare`` and ``hopper robustness`` accept."""
    if name is None or weights is not None or name in CONTROLLER_NAMES or name in SHIPPED_WEIGHTS:
        return False
    return _weights_spec(name) is not None


def controller_by_name(name: str | None, weights: str | os.PathLike[str] | None) -> Controller:
    """The controller ``name`` (a weights file alone implies ``network``; so does a ``name``
    that is a weights file, ``FILE.npz`` or ``network:FILE``).

    A weights file given with a name of :data:`NAMED_CONTROLLERS` is ignored (see
    :func:`ignores_weights`).  Raises :class:`MissingWeightsError`, :class:`UnknownControllerError`,
    or :class:`ValueError` naming the weights file if it cannot be read.
    """
    if _names_a_file(name, weights):
        return controller_from_spec(str(name)).controller
    if name is None and weights is not None:
        name = "network"
    if name in SHIPPED_WEIGHTS:
        return load_controller(shipped_weights_path(name))
    if name == "network" or (weights is not None and name not in NAMED_CONTROLLERS):
        if weights is None:
            raise MissingWeightsError("the network controller needs a weights file")
        return load_controller(weights)
    if name not in CONTROLLER_NAMES:
        raise UnknownControllerError(f"allowed: {', '.join(CONTROLLER_CHOICES)}")
    return make_controller(name)


def named_controller(name: str | None, weights: str | None) -> NamedController:
    """:func:`controller_by_name` with its label: the name, or ``KIND:STEM`` of a weights file."""
    if _names_a_file(name, weights):
        return controller_from_spec(str(name))
    controller = controller_by_name(name, weights)
    if name in SHIPPED_WEIGHTS:
        path = str(shipped_weights_path(name))
        return NamedController(controller, name, path, file_sha256(path))
    if controller.name in ("network", "mlp") and weights is not None:
        return NamedController(
            controller, f"{controller.name}:{Path(weights).stem}", weights, file_sha256(weights)
        )
    return NamedController(controller, controller.name)


def controller_from_spec(text: str) -> NamedController:
    """A controller named by ``NAME`` or given by a weights file (``FILE.npz``, ``network:FILE``).

    What ``--compare NAME_OR_FILE`` and ``hopper report --controllers`` take.  :class:`ValueError`
    saying what is allowed if ``text`` is neither.
    """
    spec = text.strip()
    if spec in SHIPPED_WEIGHTS:
        return named_controller(spec, None)
    if spec in CONTROLLER_NAMES:
        return NamedController(make_controller(spec), spec)
    path = _weights_spec(spec)
    if path is not None:
        controller = load_controller(path)
        return NamedController(controller, f"network:{Path(path).stem}", path, file_sha256(path))
    raise UnknownControllerError(
        f"allowed: a controller name ({', '.join((*CONTROLLER_NAMES, *SHIPPED_WEIGHTS))}) "
        "or a weights file FILE.npz (also written network:FILE.npz)"
    )
