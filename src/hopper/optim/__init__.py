"""Derivative-free optimisers with one ask/tell interface (Tedrake & Seung 2002 §5).

Pure numerics: nothing here knows about the hopper. An optimiser proposes ``(k, n)`` batches,
the caller evaluates them anywhere and tells the losses (minimised; tell ``-R`` to maximise a
reward). See :mod:`hopper.optim.base` for the contract.

* :class:`LineSearch` (``"line-search"``): the heuristic linear search of §5.2;
* :class:`NelderMead` (``"nelder-mead"``): the downhill simplex of §5, batched;
* :class:`CMAES` (``"cma-es"``): CMA-ES through pycma, separable (diagonal) by default;
* :class:`OpenAIES` (``"openai-es"``): the evolution strategy of Salimans et al. 2017;
* :class:`ARS` (``"ars"``): Augmented Random Search V1-t of Mania et al. 2018;
* :class:`RestartCMAES` (``"restart-cma-es"``): CMA-ES restarted at the best point whenever it
  stops, after a first batch of given starting candidates (the ceiling study's search).

Example
-------
>>> import numpy as np
>>> from hopper.optim import make_optimizer, run
>>> opt = make_optimizer("nelder-mead", np.zeros(3), rng=np.random.default_rng(0), xtol=1e-6)
>>> x, loss = run(opt, lambda X: ((X - 1.0) ** 2).sum(axis=1))
"""

from __future__ import annotations

from typing import Any

import numpy as np

from hopper.optim.ars import ARS, ARSSettings
from hopper.optim.base import Optimizer, Settings, load_state, run, save_state
from hopper.optim.cmaes import CMAES, CMAESSettings
from hopper.optim.es import AntitheticSearch, OpenAIES, OpenAIESSettings, centered_ranks
from hopper.optim.line_search import LineSearch, LineSearchSettings, filter_line, select_on_line
from hopper.optim.restart import RestartCMAES, RestartCMAESSettings
from hopper.optim.simplex import Coefficients, NelderMead, SimplexSettings, coefficients

#: Every training optimiser by name; ``make_optimizer`` and the contract tests go through it.
#: :class:`RestartCMAES` is a driver over CMA-ES for searches with a budget (it never stops on
#: its own) and is built directly.
OPTIMIZERS: dict[str, type[Optimizer]] = {
    cls.name: cls for cls in (LineSearch, NelderMead, CMAES, OpenAIES, ARS)
}


def make_optimizer(name: str, x0: Any, *, rng: np.random.Generator, **settings: Any) -> Optimizer:
    """Build the optimiser ``name`` at ``x0`` with settings given as keywords.

    Parameters
    ----------
    name : str
        A key of :data:`OPTIMIZERS`.
    x0 : (n,) array_like
        Starting point.
    rng : numpy.random.Generator
        Its only source of randomness.
    **settings
        Fields of its settings class (e.g. :class:`SimplexSettings`); unknown ones are an error.
    """
    try:
        cls = OPTIMIZERS[name]
    except (KeyError, TypeError):
        raise ValueError(
            f"optimizer = {name!r}: must be one of {', '.join(sorted(OPTIMIZERS))}"
        ) from None
    return cls(x0, rng=rng, settings=cls.settings_class.from_dict(settings))


__all__ = [
    "ARS",
    "CMAES",
    "OPTIMIZERS",
    "ARSSettings",
    "AntitheticSearch",
    "CMAESSettings",
    "Coefficients",
    "LineSearch",
    "LineSearchSettings",
    "NelderMead",
    "OpenAIES",
    "OpenAIESSettings",
    "Optimizer",
    "RestartCMAES",
    "RestartCMAESSettings",
    "Settings",
    "SimplexSettings",
    "centered_ranks",
    "coefficients",
    "filter_line",
    "load_state",
    "make_optimizer",
    "run",
    "save_state",
    "select_on_line",
]
