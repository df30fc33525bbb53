"""The consistency verdict: does the model explain each channel, to within its noise?

Noise relaxation fits the output noise levels to the residuals, so the residuals alone cannot
say whether the model is wrong: an unmodelled wind or a late sensor simply inflates R. The
verdict therefore compares each output channel's final residuals with two things the model
never sees:

* its **noise floor**, the white-noise level of the raw channel estimated from its
  high-frequency content alone (the spread of third differences of consecutive samples,
  :func:`smoothid.check.noise.estimate_noise_sigma`): the residual RMS of a correct model is
  about this level, a model error adds to it (``ratio = rms / noise_floor``);
* the **whiteness** of the residual: a correct model leaves white noise, a model error leaves
  structure. The statistic is the Ljung-Box portmanteau ``Q = n (n + 2) sum_k r_k^2 / (n - k)``
  over lags ``k = 1 .. L`` of the residual autocorrelation ``r_k`` (consecutive samples of the
  channel), about chi-square with L degrees of freedom for white noise.

A channel is *consistent* when ``ratio <= RATIO_LIMIT`` and the whiteness test passes at the
stated false-alarm rate; both limits and the measured false-alarm rate on calm simulated
flights are in docs/benchmarks.md (Monte Carlo, ``benchmarks/verdict_false_alarms.py``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd
from scipy import stats

from smoothid import channels

from .noise import estimate_noise_sigma

__all__ = [
    "RATIO_LIMIT",
    "WHITENESS_LAGS",
    "WHITENESS_ALPHA",
    "ChannelVerdict",
    "ljung_box",
    "autocorrelation",
    "channel_verdicts",
    "verdict_table",
    "verdict_json",
]

#: A residual RMS above this multiple of the channel's noise floor is a model error.
RATIO_LIMIT = 1.5
#: Lags of the Ljung-Box statistic (fewer for short channels: at most a fifth of the samples).
WHITENESS_LAGS = 20
#: False-alarm probability of the whiteness test for white residuals.
WHITENESS_ALPHA = 1e-3


@dataclass(frozen=True)
class ChannelVerdict:
    """The verdict of one output channel (SI units)."""

    channel: str
    samples: int
    rms: float
    noise_floor: float
    ratio: float
    whiteness: float  # Ljung-Box Q
    whiteness_p: float  # its p-value for white residuals
    consistent: bool
    cause: str | None = None
    lag: float | None = None  # s, when the cause is a delay
    detail: str = ""


def autocorrelation(r: np.ndarray, lags: int) -> np.ndarray:
    """Sample autocorrelation ``r_1 .. r_lags`` of a series (mean removed)."""
    r = np.asarray(r, dtype=float)
    r = r - r.mean()
    denom = float(r @ r)
    if denom <= 0.0 or r.size < 2:
        return np.zeros(lags)
    return np.array([float(r[:-k] @ r[k:]) / denom if k < r.size else 0.0 for k in range(1, lags + 1)])


def ljung_box(r: np.ndarray, lags: int = WHITENESS_LAGS) -> tuple[float, float, int]:
    """``(Q, p-value, lags used)`` of the Ljung-Box test on the series ``r``."""
    n = int(np.asarray(r).size)
    L = int(min(lags, max(1, n // 5)))
    if n < 10:
        return float("nan"), float("nan"), 0
    rho = autocorrelation(r, L)
    k = np.arange(1, L + 1)
    Q = float(n * (n + 2) * np.sum(rho**2 / (n - k)))
    return Q, float(stats.chi2.sf(Q, L)), L


def channel_verdicts(record_channels: pd.DataFrame, outputs, residuals: np.ndarray) -> list[ChannelVerdict]:
    """The verdict of every output channel from the final residuals (N, m), NaN where missing."""
    out = []
    for j, c in enumerate(outputs):
        r = residuals[:, j]
        r = r[np.isfinite(r)]
        floor = max(estimate_noise_sigma(record_channels[c].to_numpy(dtype=float)), channels.channel(c).noise_floor)
        rms = float(np.sqrt(np.mean(r**2))) if r.size else float("nan")
        ratio = rms / floor if floor > 0 else float("inf")
        Q, p, _ = ljung_box(r)
        white = not (math.isfinite(p) and p < WHITENESS_ALPHA)
        ok = bool(math.isfinite(ratio) and ratio <= RATIO_LIMIT and white)
        detail = ""
        if not ok:
            why = []
            if not (ratio <= RATIO_LIMIT):
                why.append(f"residual RMS {ratio:.1f} times the noise floor")
            if not white:
                why.append(f"residual not white (Ljung-Box p = {p:.1e})")
            detail = "; ".join(why)
        out.append(ChannelVerdict(c, int(r.size), rms, floor, ratio, Q, p, ok, detail=detail))
    return out


def verdict_table(verdicts: list[ChannelVerdict]) -> pd.DataFrame:
    """The verdicts as a table (one row per channel, display units in ``display_*`` columns)."""
    rows = []
    for v in verdicts:
        ch = channels.channel(v.channel)
        f = ch.display_factor
        rows.append(dict(channel=v.channel, samples=v.samples, rms=v.rms, noise_floor=v.noise_floor, ratio=v.ratio,
                         whiteness=v.whiteness, whiteness_p=v.whiteness_p, consistent=v.consistent, cause=v.cause,
                         lag=v.lag, detail=v.detail, unit=ch.si_unit, display_rms=v.rms * f,
                         display_noise_floor=v.noise_floor * f, display_unit=ch.display_unit))
    return pd.DataFrame(rows, columns=["channel", "samples", "rms", "noise_floor", "ratio", "whiteness", "whiteness_p",
                                       "consistent", "cause", "lag", "detail", "unit", "display_rms",
                                       "display_noise_floor", "display_unit"])


def _num(x):
    return float(x) if x is not None and math.isfinite(float(x)) else None


def verdict_json(table: pd.DataFrame) -> dict:
    """The ``"consistency"`` entry of ``parameters.json``: per channel, SI units."""
    return {
        r.channel: {"rms": _num(r.rms), "noise_floor": _num(r.noise_floor), "ratio": _num(r.ratio),
                    "whiteness": _num(r.whiteness), "whiteness_p": _num(r.whiteness_p),
                    "consistent": bool(r.consistent), "cause": r.cause if isinstance(r.cause, str) else None,
                    "lag": _num(r.lag) if r.lag is not None and not pd.isna(r.lag) else None,
                    "detail": r.detail, "unit": r.unit}
        for r in table.itertuples()
    }
