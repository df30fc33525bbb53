"""The fleet table: one row per flight and parameter, and the flights that depart from the fleet.

Rows come from a flight's ``parameters.json`` content (the same dict whether the flight ran
now or was kept from an earlier run), so a row says exactly what a lone ``smoothid check`` of
that flight says. A failed flight has one row, ``status = "error"``, with its message.

**Departures.** For each parameter, the fleet's reference is a robust random-effects mean of
the flights that converged: flight ``i`` reports ``x_i`` with standard error ``s_i``; the model
is ``x_i = mu + b_i + e_i`` with ``e_i ~ N(0, s_i^2)`` (the flight's own estimation error) and
``b_i ~ N(0, tau^2)`` (the flight-to-flight spread a healthy sensor still has: turn-on bias
repeatability, temperature). ``mu`` is the Huber M-estimate (``k = 1.345``) with weights
``1 / (s_i^2 + tau^2)``, ``s_mu`` its standard error, and ``tau^2`` the smallest value at
which the standardised residuals ``(x_i - mu) / sqrt(s_i^2 + tau^2)`` have a robust scale
(``1.4826`` times their median absolute value) of 1: 0 when the flights scatter no more than
their standard errors say (a robust counterpart of the Paule-Mandel estimator, which an
outlier cannot inflate); the two are iterated together. A flight *departs* when

    |x_i - mu| > 3 sqrt(s_i^2 + tau^2 + s_mu^2),

the combined standard error of the difference. With a homogeneous fleet (``tau = 0``) this is
3 standard errors of the flight and the mean combined; a fleet whose flights scatter more than
their standard errors do widens the band by that scatter instead of marking every flight.
At least :data:`MIN_FLIGHTS` converged flights are needed for a reference.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

__all__ = [
    "BASE_COLUMNS",
    "DEPARTURE",
    "MIN_FLIGHTS",
    "fleet_table",
    "flight_rows",
    "robust_mean",
    "write_fleet",
]

#: Departure threshold, in combined standard errors.
DEPARTURE = 3.0
#: Converged flights needed before a fleet mean is formed.
MIN_FLIGHTS = 3
HUBER_K = 1.345

BASE_COLUMNS = [
    "flight", "order", "airframe", "start_time", "source", "parameter", "value", "stderr", "unit",
    "display_value", "display_stderr", "display_unit", "converged", "status", "error",
    "fleet_mean", "fleet_mean_stderr", "fleet_spread", "deviation", "departs", "consistent",
    "inconsistent_channels",
]


def _status(params: dict) -> str:
    return "ok" if params.get("converged") else "not-converged"


def _consistency(params: dict) -> tuple[dict[str, bool], str | None]:
    """``consistent.<channel>`` values and the text of the inconsistent channels (None: no verdict).

    A check of several segments (``"segments"`` in ``parameters.json``) has a verdict per
    segment: a channel is consistent when it is in every segment that has it, and an
    inconsistent one is named with the segment's label.
    """
    parts = [(None, params["consistency"])] if params.get("consistency") else [
        (seg.get("label") or f"segment {seg.get('segment')}", seg["consistency"])
        for seg in params.get("segments") or () if isinstance(seg, dict) and seg.get("consistency")]
    if not parts:
        return {}, None
    flags, bad = {}, []
    for label, verdict in parts:
        for ch, v in verdict.items():
            if not isinstance(v, dict) or v.get("consistent") is None:
                continue
            ok = bool(v["consistent"])
            flags[f"consistent.{ch}"] = flags.get(f"consistent.{ch}", True) and ok
            if not ok:
                why = ", ".join(w for w in (v.get("cause"), label) if w)
                bad.append(f"{ch} ({why})" if why else ch)
    return flags, "; ".join(bad)


def flight_rows(name: str, source: str, parameters: dict | None = None, error: str | None = None) -> list[dict]:
    """Rows of one flight from its ``parameters.json`` content, or its error row."""
    if parameters is None:
        return [{"flight": name, "source": str(source), "parameter": None, "converged": False,
                 "status": "error", "error": error or "failed"}]
    meta = parameters.get("meta") or {}
    flags, inconsistent = _consistency(parameters)
    consistent = parameters.get("consistent")
    if consistent is None and flags:
        consistent = all(flags.values())
    common = {
        "flight": name,
        "airframe": meta.get("airframe"),
        "start_time": meta.get("start_time"),
        "source": str(parameters.get("source", source)),
        "converged": bool(parameters.get("converged")),
        "status": _status(parameters),
        "error": None,
        "consistent": consistent,
        "inconsistent_channels": inconsistent,
        **flags,
    }
    rows = []
    for pname, p in parameters.get("parameters", {}).items():
        d = p.get("display", {})
        rows.append({**common, "parameter": pname, "value": p.get("value"), "stderr": p.get("stderr"),
                     "unit": p.get("unit"), "display_value": d.get("value"), "display_stderr": d.get("stderr"),
                     "display_unit": d.get("unit")})
    if not rows:  # a check that estimated nothing still says how it ended
        rows.append({**common, "parameter": None})
    return rows


def _huber(x: np.ndarray, v: np.ndarray, mu: float) -> tuple[float, np.ndarray]:
    """Huber M-estimate of the location of ``x`` (variances ``v``), from ``mu``; and its weights."""
    w = 1.0 / v
    for _ in range(200):
        r = (x - mu) / np.sqrt(v)
        w = (1.0 / v) * np.minimum(1.0, HUBER_K / np.maximum(np.abs(r), 1e-300))
        new = float(np.sum(w * x) / np.sum(w))
        done = abs(new - mu) <= 1e-12 * math.sqrt(float(np.min(v)))
        mu = new
        if done:
            break
    return mu, w


def _spread2(x: np.ndarray, s2: np.ndarray, mu: float) -> float:
    """The smallest ``tau^2`` that gives the standardised residuals a robust scale of 1."""
    def scale(t2):
        return 1.4826 * float(np.median(np.abs(x - mu) / np.sqrt(s2 + t2)))

    if scale(0.0) <= 1.0:
        return 0.0
    lo, hi = 0.0, 4.0 * (1.4826 * float(np.median(np.abs(x - mu)))) ** 2  # scale(hi) <= 1/2
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if scale(mid) > 1.0 else (lo, mid)
        if hi - lo <= 1e-12 * hi:
            break
    return 0.5 * (lo + hi)


def robust_mean(values, stderrs) -> tuple[float, float, float] | None:
    """``(mu, s_mu, tau)`` of the module docstring, or None with fewer than MIN_FLIGHTS values."""
    x = np.asarray(values, dtype=np.float64)
    s = np.asarray(stderrs, dtype=np.float64)
    keep = np.isfinite(x) & np.isfinite(s) & (s > 0)
    x, s = x[keep], s[keep]
    if x.size < MIN_FLIGHTS:
        return None
    s2 = s * s
    mu, tau2 = float(np.median(x)), 0.0
    for _ in range(100):
        tau2 = _spread2(x, s2, mu)
        new, w = _huber(x, s2 + tau2, mu)
        done = abs(new - mu) <= 1e-12 * math.sqrt(float(np.min(s2 + tau2)))
        mu = new
        if done:
            break
    v = s2 + tau2
    _, w = _huber(x, v, mu)
    s_mu = float(math.sqrt(np.sum(w * w * v)) / np.sum(w))
    return mu, s_mu, math.sqrt(tau2)


def _order(table: pd.DataFrame) -> pd.Series:
    """Flight order: by start time where known (those first), else by name."""
    flights = table.drop_duplicates("flight")[["flight", "start_time"]].copy()
    flights["_known"] = flights["start_time"].isna()
    flights = flights.sort_values(["_known", "start_time", "flight"], kind="stable")
    return pd.Series(np.arange(1, len(flights) + 1), index=flights["flight"].to_numpy())


def fleet_table(rows: list[dict]) -> pd.DataFrame:
    """The fleet table of all flights' rows: ordered, with the fleet means and the departures."""
    table = pd.DataFrame(rows)
    for c in BASE_COLUMNS:
        if c not in table:
            table[c] = None
    table["start_time"] = pd.to_datetime(table["start_time"], utc=True, errors="coerce").astype("datetime64[us, UTC]")
    for c in ("value", "stderr", "display_value", "display_stderr"):
        table[c] = pd.to_numeric(table[c], errors="coerce").astype("float64")
    table["converged"] = table["converged"].fillna(False).astype(bool)
    table["order"] = table["flight"].map(_order(table)).astype("int64")
    for c in ("fleet_mean", "fleet_mean_stderr", "fleet_spread", "deviation"):
        table[c] = np.nan
    table["departs"] = False
    for pname, group in table[table["parameter"].notna()].groupby("parameter", sort=False):
        ok = group[group["status"] == "ok"]
        ref = robust_mean(ok["value"], ok["stderr"])
        if ref is None:
            continue
        mu, s_mu, tau = ref
        combined = np.sqrt(group["stderr"] ** 2 + tau * tau + s_mu * s_mu)
        dev = (group["value"] - mu) / combined
        table.loc[group.index, ["fleet_mean", "fleet_mean_stderr", "fleet_spread"]] = (mu, s_mu, tau)
        table.loc[group.index, "deviation"] = dev
        table.loc[group.index, "departs"] = (dev.abs() > DEPARTURE).fillna(False).to_numpy()
    flags = sorted(c for c in table.columns if c.startswith("consistent."))
    for c in ["consistent", *flags]:
        table[c] = table[c].astype("boolean")
    for c in ("flight", "airframe", "source", "parameter", "unit", "display_unit", "status", "error",
              "inconsistent_channels"):
        table[c] = table[c].astype("string")
    table = table[BASE_COLUMNS + flags]
    return table.sort_values("order", kind="stable").reset_index(drop=True)


def write_fleet(table: pd.DataFrame, out, html: str | None = None) -> dict:
    """Write ``fleet.parquet``, ``fleet.csv`` (and ``fleet.html`` if given) atomically into ``out``."""
    import io
    from pathlib import Path

    from smoothid.files import atomic_write_bytes, atomic_write_text

    out = Path(out)
    buf = io.BytesIO()
    table.to_parquet(buf, index=False)
    paths = {
        "parquet": atomic_write_bytes(out / "fleet.parquet", buf.getvalue()),
        "csv": atomic_write_text(out / "fleet.csv", table.to_csv(index=False,
                                                                 date_format="%Y-%m-%dT%H:%M:%S.%fZ")),
    }
    if html is not None:
        paths["html"] = atomic_write_text(out / "fleet.html", html)
    return paths
