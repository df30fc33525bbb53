"""Where the smoother starts: a guess of the initial state from the first samples.

The initial state is unknown (Eq. 3 with a vanishing ``P0^-1``); a very weak prior about this
guess (``INITIAL_PRIOR_SIGMA``) keeps states that no channel observes defined without biasing
the observed ones (docs/decisions.md).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from smoothid.aircraft.frames import body_to_earth
from smoothid.aircraft.sensors import radar_position
from smoothid.io import FlightRecord

__all__ = ["INITIAL_PRIOR_SIGMA", "initial_state_guess", "positions_from_record"]

#: Standard deviations of the weak initial-state prior: angles (rad), positions (m), velocities (m/s).
INITIAL_PRIOR_SIGMA = (1.0,) * 3 + (1e5,) * 3 + (1e3,) * 3


def _first(values: np.ndarray, count: int = 5) -> float:
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)][:count]
    return float(np.median(v)) if v.size else float("nan")


def positions_from_record(chans: pd.DataFrame, radars: dict) -> np.ndarray:
    """(N, 3) position samples from x, y, h or from the first radar with data (NaN elsewhere);
    barometric height fills in the height when nothing else gives it."""
    N = len(chans)
    pos = np.full((N, 3), np.nan)
    if all(c in chans for c in ("x", "y", "h")):
        pos = chans[["x", "y", "h"]].to_numpy(dtype=float)
    else:
        for site, where in radars.items():
            cols = [f"{site}_range", f"{site}_bearing", f"{site}_elevation"]
            if all(c in chans for c in cols):
                R, B, E = (chans[c].to_numpy(dtype=float) for c in cols)
                pos = radar_position(R, B, E, where)
                break
    if np.all(np.isnan(pos[:, 2])) and "h_baro" in chans:
        pos[:, 2] = chans["h_baro"].to_numpy(dtype=float)
    return pos


def initial_state_guess(record: FlightRecord, radars: dict) -> np.ndarray:
    """A starting value (9,) of the initial state from the first samples of the record."""
    ch = record.channels
    t = record.time
    x0 = np.zeros(9)
    for i, name in enumerate(("phi", "theta", "psi")):
        if name in ch:
            v = _first(ch[name].to_numpy())
            x0[i] = 0.0 if not np.isfinite(v) else v
    pos = positions_from_record(ch, radars)
    for i in range(3):
        v = _first(pos[:, i])
        x0[3 + i] = 0.0 if not np.isfinite(v) else v
    vel = [np.nan] * 3
    for i, name in enumerate(("vn", "ve", "vd")):
        if name in ch:
            vel[i] = _first(ch[name].to_numpy()) * (-1.0 if name == "vd" else 1.0)
    if not (np.isfinite(vel[0]) and np.isfinite(vel[1])) and "gs" in ch and "course" in ch:
        gs, course = _first(ch["gs"].to_numpy()), _first(ch["course"].to_numpy())
        if np.isfinite(gs) and np.isfinite(course):
            vel[0], vel[1] = gs * np.cos(course), gs * np.sin(course)
    window = t <= t[0] + 2.0
    for i in range(3):
        if np.isfinite(vel[i]):
            continue
        ok = window & np.isfinite(pos[:, i])
        if np.count_nonzero(ok) >= 3:
            vel[i] = float(np.polyfit(t[ok] - t[0], pos[ok, i], 1)[0])
    if not all(np.isfinite(vel)) and "V" in ch:
        V = _first(ch["V"].to_numpy())
        if np.isfinite(V):
            along = np.asarray(body_to_earth(x0[0], x0[1], x0[2])) @ np.array([V, 0.0, 0.0])
            vel = [vel[i] if np.isfinite(vel[i]) else along[i] for i in range(3)]
    x0[6:9] = [v if np.isfinite(v) else 0.0 for v in vel]
    return x0
