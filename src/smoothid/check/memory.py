"""The memory guard: refuse a check that would not fit in memory, before it starts.

A check's peak resident memory grows linearly with the number of samples (the smoother keeps
per-sample Jacobians, information matrices and their parameter columns for the backward and
forward sweeps). Measured with ``/usr/bin/time -v`` on ``smoothid check``
(``benchmarks/memory_per_sample.py``; docs/reliability.md):

* the VSRA case (9 states, 15 outputs, 9 parameters) at 20 to 400 Hz, 2,901 to 58,001
  samples: 770 MB + 20.3 kB per sample;
* an attitude-only record (3 outputs, 6 parameters), 50,000 and 200,000 samples: 810 MB +
  15.9 kB per sample.

:func:`peak_bytes` is the one estimate: ``BASE_BYTES`` plus, per sample, ``PER_SAMPLE_FIXED``
(scaled with n^2 for a larger state) and ``PER_SAMPLE_FLOAT`` bytes per float of the
per-sample matrices (:func:`_per_sample_size`), the two fitted to the two measured problems.
It is the place to update when the engine's memory changes (the speed work aims at 2 KB per
sample for the smoother).

:func:`guard_memory` compares the estimate with the memory available (``MemAvailable`` of
``/proc/meminfo``, a cgroup limit if lower) and raises InputError with the advice to check a
shorter segment (``--from/--to``) or a decimated record.
"""

from __future__ import annotations

import os
from pathlib import Path

from smoothid.errors import InputError

__all__ = ["BASE_BYTES", "PER_SAMPLE_FIXED", "PER_SAMPLE_FLOAT", "MEMORY_MARGIN", "bytes_per_sample", "peak_bytes",
           "available_memory", "guard_memory"]

#: Resident memory of a check before any sample (Python, JAX, compiled kernels), bytes.
BASE_BYTES = 800e6
#: Per-sample bytes that do not depend on the outputs and parameters (9 states).
PER_SAMPLE_FIXED = 11.35e3
#: Bytes per float of the per-sample matrices (about two float64 copies of each).
PER_SAMPLE_FLOAT = 16.7
#: Use at most this fraction of the available memory.
MEMORY_MARGIN = 0.8


def _per_sample_size(n: int, m: int, k: int) -> float:
    """Floats per sample of the smoother's main arrays: the transition and measurement
    Jacobians (n x n, m x n), the information matrix (n x n) and the columns of the parameter
    responses and residuals ((n + m) x (k + 1))."""
    return n * n + n * m + n * n + (n + m) * (k + 1)


def bytes_per_sample(n: int = 9, m: int = 15, k: int = 9) -> float:
    """Peak bytes per sample of a problem with n states, m outputs and k parameters (20.3 kB
    for the VSRA case, 15.9 kB for attitudes alone, as measured)."""
    return PER_SAMPLE_FIXED * (n / 9.0) ** 2 + PER_SAMPLE_FLOAT * _per_sample_size(n, m, k)


def peak_bytes(N: int, n: int = 9, m: int = 15, k: int = 9) -> float:
    """Estimated peak resident memory of a check of ``N`` samples (module docstring)."""
    return BASE_BYTES + float(N) * bytes_per_sample(n, m, k)


def _cgroup_limit() -> float | None:
    for path, used in (("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory.current"),
                       ("/sys/fs/cgroup/memory/memory.limit_in_bytes", "/sys/fs/cgroup/memory/memory.usage_in_bytes")):
        try:
            text = Path(path).read_text().strip()
            if text == "max":
                return None
            limit = float(text)
            if limit > 2**60:  # "no limit" in cgroup v1
                return None
            return max(limit - float(Path(used).read_text().strip()), 0.0)
        except (OSError, ValueError):
            continue
    return None


def available_memory() -> float | None:
    """Bytes this process may still use, or None when it cannot be told (not Linux)."""
    avail = None
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                avail = float(line.split()[1]) * 1024.0
                break
    except OSError:
        pass
    if avail is None:
        try:
            avail = float(os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
        except (ValueError, OSError, AttributeError):
            avail = None
    limit = _cgroup_limit()
    if limit is not None:
        avail = limit if avail is None else min(avail, limit)
    return avail


def guard_memory(source: str, N: int, n: int, m: int, k: int, duration: float, limit: float | None = None) -> float:
    """Raise InputError when a check of this size would not fit; returns the estimate (bytes).

    ``limit`` overrides the available memory (bytes; tests, batch runners)."""
    need = peak_bytes(N, n, m, k)
    avail = available_memory() if limit is None else float(limit)
    if avail is None:
        return need
    budget = MEMORY_MARGIN * avail
    if need > budget:
        fits = max(int((budget - BASE_BYTES) / (need - BASE_BYTES) * N), 0) if need > BASE_BYTES else 0
        span = duration * fits / N if N else 0.0
        advice = (f"check a shorter segment (--from/--to: about {span:.0f} s, {fits} samples, fit) or a decimated "
                  "record" if fits >= 100 else "free memory first: not even a short segment fits")
        raise InputError(
            f"{source}: a check of {N} samples needs about {need / 1e9:.1f} GB of memory, more than the "
            f"{budget / 1e9:.1f} GB it may use ({MEMORY_MARGIN:.0%} of the {avail / 1e9:.1f} GB available); {advice}"
        )
    return need
