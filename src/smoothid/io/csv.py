"""CSV files (and DataFrames laid out the same way).

One header row; headers are channel names with an optional unit, ``p [deg/s]``; a ``time``
column in seconds (or any time unit); empty cells and NaN mean "no sample". The delimiter is a
comma, or ``;`` / tab when the header row has no comma. Rows in messages are data rows,
counted from 1 after the header.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from smoothid.errors import InputError
from smoothid.io._tabular import table_to_record
from smoothid.io.config import Config
from smoothid.io.record import FlightRecord

__all__ = ["read_csv", "read_dataframe"]


def _delimiter(first_line: str) -> str:
    if "," in first_line:
        return ","
    for d in (";", "\t"):
        if d in first_line:
            return d
    return ","


def read_csv(path: str | Path, config: Config, *, t_from=None, t_to=None) -> FlightRecord:
    """Read a CSV file; see the module docstring and docs/formats/csv.md."""
    source = str(path)
    try:
        with open(path, encoding="utf-8-sig") as fh:
            first = ""
            for line in fh:
                if line.strip():
                    first = line
                    break
    except UnicodeDecodeError:
        raise InputError(f"{source}: not a UTF-8 text file (expected CSV)") from None
    if not first:
        raise InputError(f"{source}: empty file (expected a header row and data rows)")
    sep = _delimiter(first)
    try:
        header = pd.read_csv(
            path, sep=sep, header=None, nrows=1, dtype=str, keep_default_na=False, encoding="utf-8-sig"
        ).iloc[0].tolist()
        body = pd.read_csv(
            path,
            sep=sep,
            header=None,
            skiprows=1,
            names=list(range(len(header))),
            skipinitialspace=True,
            encoding="utf-8-sig",
            low_memory=False,
        )
    except pd.errors.EmptyDataError:
        raise InputError(f"{source}: no data rows (expected a header row and at least 10 samples)") from None
    except (pd.errors.ParserError, ValueError) as exc:
        msg = str(exc).strip().splitlines()[-1]
        raise InputError(f"{source}: malformed CSV ({msg})") from None
    if len(body) == 0:
        raise InputError(f"{source}: no data rows (expected a header row and at least 10 samples)")
    columns: dict[str, pd.Series] = {}
    notes: list[str] = []
    for i, h in enumerate(header):
        name = str(h).strip()
        col = body[i]
        if not name:
            if col.isna().all():
                notes.append(f"ignored unnamed empty column {i + 1}")
                continue
            raise InputError(f"{source}: column {i + 1} has data but no name in the header row")
        columns[name] = col
    return table_to_record(source, columns, config, t_from=t_from, t_to=t_to, notes=notes)


def read_dataframe(df: pd.DataFrame, config: Config, *, t_from=None, t_to=None) -> FlightRecord:
    """Read a DataFrame with CSV-style column names; a ``time`` index is used if no column is."""
    source = "<DataFrame>"
    if df.shape[1] == 0 and df.index.name != "time":
        raise InputError(f"{source}: no columns")
    columns: dict[str, object] = {str(c).strip(): df[c] for c in df.columns}
    if len(columns) != df.shape[1]:
        raise InputError(f"{source}: column names are not unique")
    names = {k.split("[")[0].strip() for k in columns}
    if "time" not in names and "time" not in config.channels and df.index.name is not None:
        if str(df.index.name).split("[")[0].strip() == "time":
            columns = {str(df.index.name): np.asarray(df.index), **columns}
    return table_to_record(source, columns, config, t_from=t_from, t_to=t_to)
