"""CMA-ES restarted from the best point whenever it stops, as one ask/tell optimiser.

A thin driver over :class:`hopper.optim.cmaes.CMAES` for searches whose budget outlasts one
CMA-ES run (a plateau, a converged step size; Hansen 2016, arXiv:1604.00772, on restarts):

1. The first batch is the caller's starting candidates, ``x0`` and any ``candidates`` (e.g. a
   zero schedule and a warm start), evaluated as they are.
2. CMA-ES (Hansen & Ostermeier 2001) then starts at the best point told so far, with the
   initial step size ``sigma0``.
3. Whenever that CMA-ES stops (:meth:`CMAES.stop` non-empty), the next :meth:`ask` starts a
   fresh one at the best point told so far, with ``sigma0`` again: a local restart, with the
   same population size (unlike IPOP-CMA-ES, Auger & Hansen 2005, which doubles it).

The budget is the caller's: it stops asking (or sets ``max_evaluations``/``max_restarts``).
Every CMA-ES draws from the one generator passed in, one after the other, so a run depends on
nothing but ``x0``, the candidates, the settings, the generator's state and the told losses.
:meth:`state_dict` holds the current CMA-ES's own state (which replays its run, see
:mod:`hopper.optim.cmaes`) under keys prefixed ``cma.``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any, ClassVar

import numpy as np

from hopper.optim.base import Optimizer, Settings, check_bool, check_float, check_int
from hopper.optim.cmaes import CMAES, CMAESSettings

__all__ = ["RestartCMAES", "RestartCMAESSettings"]

#: Prefix of the current CMA-ES's entries in :meth:`RestartCMAES.state_dict`.
_INNER = "cma."


@dataclasses.dataclass(frozen=True)
class RestartCMAESSettings(Settings):
    """Hyper-parameters of :class:`RestartCMAES`.

    Attributes
    ----------
    sigma0 : float > 0, default 0.1
        Initial step size of every CMA-ES run (coordinate units).
    popsize : int >= 2 or None, default None
        Samples per CMA-ES iteration ``λ``; ``None``: pycma's default ``4 + ⌊3 ln n⌋``.
    diagonal : bool, default True
        Separable CMA-ES (diagonal covariance); ``False``: full covariance.
    max_evaluations : int >= 1 or None, default None
        Stop once this many losses have been told (checked between batches); ``None``: no limit.
    max_restarts : int >= 0 or None, default None
        Stop when a CMA-ES stops after this many restarts; ``None``: restart without limit.

    The CMA-ES runs keep the other defaults of :class:`hopper.optim.cmaes.CMAESSettings`.
    """

    sigma0: float = 0.1
    popsize: int | None = None
    diagonal: bool = True
    max_evaluations: int | None = None
    max_restarts: int | None = None

    def __post_init__(self) -> None:
        check_float(self, "sigma0", positive=True)
        check_int(self, "popsize", minimum=2, allow_none=True)
        check_bool(self, "diagonal")
        check_int(self, "max_evaluations", minimum=1, allow_none=True)
        check_int(self, "max_restarts", minimum=0, allow_none=True)

    def cma_settings(self) -> CMAESSettings:
        """The settings of each CMA-ES run."""
        return CMAESSettings(sigma0=self.sigma0, popsize=self.popsize, diagonal=self.diagonal)


class RestartCMAES(Optimizer):
    """CMA-ES restarted at the best point (see the module docstring).

    Parameters
    ----------
    x0 : (n,) array_like
        The first starting candidate (and the best point before any tell); ``n >= 2``.
    rng : numpy.random.Generator
        The only source of randomness, shared by the successive CMA-ES runs.
    settings : RestartCMAESSettings, optional
    candidates : (k, n) array_like, optional
        More starting candidates, evaluated with ``x0`` in the first batch ``[x0, *candidates]``.

    :attr:`current` is the current CMA-ES's mean (the best point before the first run starts).
    """

    name: ClassVar[str] = "restart-cma-es"
    settings_class: ClassVar[type[Settings]] = RestartCMAESSettings

    def __init__(
        self,
        x0: Any,
        *,
        rng: np.random.Generator,
        settings: RestartCMAESSettings | None = None,
        candidates: Any = None,
    ) -> None:
        super().__init__(x0, rng=rng, settings=settings)
        if self.dimension < 2:
            raise ValueError(f"x0 has dimension n = {self.dimension}; CMA-ES needs n >= 2")
        first = [self._x0[None, :]]
        if candidates is not None:
            c = np.array(candidates, dtype=np.float64)
            if c.ndim != 2 or c.shape[1] != self.dimension or not np.all(np.isfinite(c)):
                raise ValueError(
                    f"candidates has shape {c.shape}; expected finite (k, {self.dimension})"
                )
            first.append(c)
        self._initial: np.ndarray | None = np.concatenate(first)
        self._cma: CMAES | None = None
        self._generations = 0
        self._restarts = 0

    @property
    def restart_settings(self) -> RestartCMAESSettings:
        """The settings, typed."""
        assert isinstance(self._settings, RestartCMAESSettings)
        return self._settings

    @property
    def generations(self) -> int:
        """CMA-ES iterations told, over all runs."""
        return self._generations

    @property
    def restarts(self) -> int:
        """CMA-ES runs started after the first."""
        return self._restarts

    @property
    def current(self) -> np.ndarray:
        if self._cma is None:
            return self._best_x.copy()
        return self._cma.current

    def _new_cma(self) -> CMAES:
        return CMAES(self._best_x, rng=self._rng, settings=self.restart_settings.cma_settings())

    def _ask(self) -> np.ndarray:
        if self._initial is not None:
            return self._initial
        if self._cma is None:
            self._cma = self._new_cma()
        elif self._cma.stop():
            # A plateau or a converged step size: search again around the best point.
            self._cma = self._new_cma()
            self._restarts += 1
        return self._cma.ask()

    def _tell(self, X: np.ndarray, losses: np.ndarray) -> None:
        if self._initial is not None:
            self._initial = None
            return
        assert self._cma is not None
        self._cma.tell(X, losses)
        self._generations += 1

    def _stop(self) -> dict[str, Any]:
        S = self.restart_settings
        reasons: dict[str, Any] = {}
        if S.max_evaluations is not None and self.n_evaluations >= S.max_evaluations:
            reasons["max_evaluations"] = S.max_evaluations
        if (
            S.max_restarts is not None
            and self._restarts >= S.max_restarts
            and self._cma is not None
            and self._cma.stop()
        ):
            reasons["max_restarts"] = S.max_restarts
        return reasons

    def _state_extra(self) -> dict[str, Any]:
        extra: dict[str, Any] = {
            "initial": self._initial,
            "generations": self._generations,
            "restarts": self._restarts,
        }
        if self._cma is not None:
            for k, v in self._cma.state_dict().items():
                extra[_INNER + k] = v
        return extra

    def _load_extra(self, state: Mapping[str, Any]) -> None:
        initial = state["initial"]
        self._initial = None if initial is None else np.array(initial, dtype=np.float64)
        self._generations = int(state["generations"])
        self._restarts = int(state["restarts"])
        inner = {k[len(_INNER) :]: v for k, v in state.items() if k.startswith(_INNER)}
        self._cma = None
        if inner:
            cma = CMAES.from_state_dict(inner)
            assert isinstance(cma, CMAES)
            # One generator for all runs: the replayed CMA-ES continues on this one.
            cma._rng = self._rng
            self._cma = cma
