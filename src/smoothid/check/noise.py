"""Noise levels of a check: estimated from the data, and re-estimated from the residuals.

Noise levels not given in ``[noise]`` are estimated from the data by the spread of third
differences of consecutive samples (robust, MAD-based), which removes any smooth signal.
Once the identification has converged, output channels whose noise was estimated get the RMS
of their residuals instead and the identification is repeated from where it stopped
(docs/decisions.md). Input noise is not re-estimated: the smoothed process noise
underestimates it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from smoothid import channels

__all__ = ["NoiseLevel", "estimate_noise_sigma", "noise_table", "relaxed_noise"]


@dataclass(frozen=True)
class NoiseLevel:
    """One channel's 1-sigma noise per sample (SI) and where it came from:
    ``"config"``, ``"estimated"`` (third differences) or ``"residuals"`` (residual RMS)."""

    sigma: float
    source: str


def estimate_noise_sigma(values: np.ndarray) -> float:
    """Robust white-noise standard deviation of a sampled channel (NaN = missing).

    Third differences of consecutive present samples remove a signal that is smooth over four
    samples and multiply white noise variance by 20; the median absolute deviation makes the
    estimate immune to manoeuvre transients. Returns 0 when there are fewer than 8 samples.
    """
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if v.size < 8:
        return 0.0
    d3 = v[3:] - 3.0 * v[2:-1] + 3.0 * v[1:-2] - v[:-3]
    mad = np.median(np.abs(d3 - np.median(d3)))
    return float(1.4826 * mad / math.sqrt(20.0))


def noise_table(record_channels, names, configured: Mapping[str, float]) -> dict[str, NoiseLevel]:
    """The noise level of every channel in ``names``: from ``[noise]`` where given, else
    estimated from the data, never below the catalogue's noise floor."""
    out = {}
    for c in names:
        if c in configured:
            out[c] = NoiseLevel(float(configured[c]), "config")
        else:
            sigma = estimate_noise_sigma(record_channels[c].to_numpy(dtype=float))
            out[c] = NoiseLevel(max(sigma, channels.channel(c).noise_floor), "estimated")
    return out


def relaxed_noise(noise: Mapping[str, NoiseLevel], outputs, residuals: np.ndarray) -> dict[str, NoiseLevel]:
    """Noise levels with every *estimated* output level replaced by its residual RMS.

    ``residuals`` (N, m) in the order of ``outputs``, NaN where missing. Levels from the
    configuration are kept; a channel without residuals keeps its estimate.
    """
    out = dict(noise)
    for j, c in enumerate(outputs):
        if noise[c].source != "estimated":
            continue
        r = residuals[:, j]
        r = r[np.isfinite(r)]
        if r.size:
            out[c] = NoiseLevel(max(float(np.sqrt(np.mean(r**2))), channels.channel(c).noise_floor), "residuals")
    return out
