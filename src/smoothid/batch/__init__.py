"""Fleet batches: every flight of every airframe, checked on Dask, with sensor trends across flights.

``smoothid.batch(inputs, config, out)`` (this package is callable, like :mod:`smoothid.check`)
finds the flight records of ``inputs`` (:mod:`.discover`), keeps those whose outputs are fresh
(:mod:`.store`), runs the others as one Dask task each (:mod:`.worker`, :mod:`.run`) on an
embedded ``LocalCluster``, a scheduler's cluster or the caller's ``distributed.Client``, and
writes the fleet table (:mod:`.fleet`) and its page (:mod:`smoothid.report.fleet`).
"""

from __future__ import annotations

import sys
import types

from .discover import Flight, find_flights
from .fleet import fleet_table, flight_rows, robust_mean
from .run import BatchInterrupted, BatchProgress, BatchResult, batch

__all__ = ["BatchInterrupted", "BatchProgress", "BatchResult", "Flight", "batch", "find_flights", "fleet_table",
           "flight_rows", "robust_mean"]


class _CallableModule(types.ModuleType):
    """``smoothid.batch`` is this package and, called, the function :func:`batch`."""

    def __call__(self, *args, **kwargs) -> BatchResult:
        return batch(*args, **kwargs)


sys.modules[__name__].__class__ = _CallableModule
