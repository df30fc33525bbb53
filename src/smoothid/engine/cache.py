"""The one cache of built models and compiled kernels, with explicit keys.

Compiling a smoother for a given model, discretisation, stopping rule and record length takes
seconds; running it, a fraction of that. Every compiled kernel is therefore kept here under a
key that names everything that shapes it (the kernel's name, the model object, the static
options, the array shapes), so that a second identification of the same kind of problem
compiles nothing. Models are kept the same way, keyed by their specification, so that a second
check of a record with the same channels gets the same model object and hence its kernels.

Keys are plain tuples; model objects compare by identity. Both caches are bounded (least
recently used entries are dropped); a dropped entry is simply rebuilt when next needed.
"""

from __future__ import annotations

import os
from collections import OrderedDict
from collections.abc import Callable, Hashable
from threading import Lock
from typing import TypeVar

__all__ = ["KernelCache", "MODELS", "KERNELS", "enable_compilation_cache", "compilation_cache_dir"]

T = TypeVar("T")


class KernelCache:
    """A bounded least-recently-used mapping ``key -> object`` filled by ``build()`` on a miss."""

    def __init__(self, name: str, maxsize: int):
        self.name = name
        self.maxsize = int(maxsize)
        self._items: OrderedDict[Hashable, object] = OrderedDict()
        self._lock = Lock()
        self.hits = 0
        self.misses = 0

    def get(self, key: Hashable, build: Callable[[], T]) -> T:
        """The object under ``key``, built (once) by ``build()`` if absent."""
        with self._lock:
            if key in self._items:
                self._items.move_to_end(key)
                self.hits += 1
                return self._items[key]  # type: ignore[return-value]
        value = build()  # outside the lock: compiling may take seconds
        with self._lock:
            self.misses += 1
            self._items[key] = value
            self._items.move_to_end(key)
            while len(self._items) > self.maxsize:
                self._items.popitem(last=False)
        return value

    def __contains__(self, key: Hashable) -> bool:
        return key in self._items

    def __len__(self) -> int:
        return len(self._items)

    def clear(self) -> None:
        with self._lock:
            self._items.clear()


#: Models built from a specification (``(kind, spec) -> Model``).
MODELS = KernelCache("models", 64)
#: Ahead-of-time compiled kernels (``(kernel, model, static options, shapes) -> compiled``).
KERNELS = KernelCache("kernels", 512)


def compilation_cache_dir() -> str | None:
    """Where JAX's persistent compilation cache lives: ``$XDG_CACHE_HOME/smoothid/jax``
    (``~/.cache/smoothid/jax``), or None when ``SMOOTHID_NO_CACHE`` is set."""
    if os.environ.get("SMOOTHID_NO_CACHE"):
        return None
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "smoothid", "jax")


def enable_compilation_cache() -> str | None:
    """Keep compiled kernels between processes (:func:`compilation_cache_dir`); a second check of
    the same kind of record then skips most of the compilation. ``SMOOTHID_NO_CACHE=1`` opts out.

    Called by the command line at start and by every batch worker before its first flight
    (processes of one machine, or of a cluster with a shared home, share the cache). The
    library itself never calls it: importing smoothid leaves JAX's configuration alone.
    Returns the folder used, or None.
    """
    folder = compilation_cache_dir()
    if folder is None:
        return None
    import jax

    try:
        jax.config.update("jax_compilation_cache_dir", folder)
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    except Exception:  # pragma: no cover - an old JAX without the option: run uncached
        return None
    return folder
