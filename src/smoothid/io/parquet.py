"""Parquet files: the same column names and rules as CSV (``p [deg/s]``, ``time``, NaN/null).

A ``time`` column of timestamps becomes seconds after its first value (noted); durations
become seconds.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from smoothid.errors import InputError
from smoothid.io._tabular import table_to_record
from smoothid.io.config import Config
from smoothid.io.record import FlightRecord
from smoothid.io.units import parse_header

__all__ = ["read_parquet"]


def read_parquet(path: str | Path, config: Config, *, t_from=None, t_to=None) -> FlightRecord:
    """Read a Parquet file; see docs/formats/parquet.md."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    source = str(path)
    try:
        table = pq.read_table(path)
    except (pa.ArrowException, OSError) as exc:
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise InputError(f"{source}: not a readable Parquet file ({msg})") from None
    if table.num_columns == 0:
        raise InputError(f"{source}: no columns")
    if table.num_rows == 0:
        raise InputError(f"{source}: no rows (expected at least 10 samples)")
    df = table.to_pandas()
    columns: dict[str, object] = {str(c).strip(): df[c] for c in df.columns}
    if len(columns) != df.shape[1]:
        raise InputError(f"{source}: column names are not unique")
    notes: list[str] = []
    time_col = config.channels["time"].column if "time" in config.channels else "time"
    for key in columns:
        if parse_header(key)[0] != time_col and key != time_col:
            continue
        col = columns[key]
        kind = col.dtype.kind
        if kind == "M":
            t = col.to_numpy()
            secs = (t - t[0]) / np.timedelta64(1, "ns") * 1e-9
            columns[key] = pd.Series(secs.astype(np.float64))
            notes.append(f"time from timestamps, seconds after {pd.Timestamp(t[0]).isoformat()}")
        elif kind == "m":
            columns[key] = pd.Series(col.to_numpy() / np.timedelta64(1, "ns") * 1e-9)
        if kind in "mM" and parse_header(key)[1] is not None:
            raise InputError(f"{source}: column '{key}' holds timestamps/durations; give it no unit")
    return table_to_record(source, columns, config, t_from=t_from, t_to=t_to, notes=notes)
