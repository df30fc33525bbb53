"""Compiler options of the engine's compiled kernels.

XLA:CPU has two code generators for fused element-wise kernels. The engine's kernels are
many small fusions inside sequential scans and a few wide struct-of-arrays fusions
(``engine/soa.py``); for them the classic element emitters generate code that compiles about
a third faster and runs 10 to 30 % faster than the newer fusion emitters (measured on the
VSRA case, docs/benchmarks.md). The option is passed per compiled function, never set
globally, and only where this XLA knows it: a build without it simply gets the default.
``SMOOTHID_XLA_DEFAULTS=1`` in the environment turns it off (for comparisons).
"""

from __future__ import annotations

import os
from functools import partial

import jax

__all__ = ["options", "jit"]

_CANDIDATE = {"xla_cpu_use_fusion_emitters": False}
_RESOLVED: dict | None = None


def options() -> dict:
    """The compiler options for engine kernels on this installation (probed once)."""
    global _RESOLVED
    if _RESOLVED is None:
        _RESOLVED = {}
        if os.environ.get("SMOOTHID_XLA_DEFAULTS", "") not in ("1", "true", "yes") and jax.default_backend() == "cpu":
            try:
                jax.jit(lambda x: x + 1.0, compiler_options=_CANDIDATE).lower(0.0).compile()
                _RESOLVED = dict(_CANDIDATE)
            except Exception:  # an XLA without the option: keep its defaults
                _RESOLVED = {}
    return _RESOLVED


def jit(fun=None, **kwargs):
    """``jax.jit`` with the engine's compiler options."""
    if fun is None:
        return partial(jit, **kwargs)
    return jax.jit(fun, compiler_options=options(), **kwargs)
