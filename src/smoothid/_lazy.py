"""Objects named ``"module:attribute"``, imported on first use.

The registries of readers (:data:`smoothid.io.read.READERS`) and methods
(:data:`smoothid.methods.METHODS`) name their functions this way, so that listing them (for
``--help``, for ``--format``) imports none of the heavy modules behind them.
"""

from __future__ import annotations

import importlib

__all__ = ["load"]


def load(target: str):
    """The attribute named by ``"package.module:attribute"``."""
    module, _, attribute = target.partition(":")
    return getattr(importlib.import_module(module), attribute)
