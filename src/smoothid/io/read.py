"""``read_record``: a file or a DataFrame to a :class:`~smoothid.io.record.FlightRecord`.

The registry :data:`READERS` names every format, the file name endings that select it and the
module and function that read it. Readers are imported only when a file of their format is
read, so that reading a CSV never loads pyulog or pymavlink, and no reader imports this module
(the import graph of ``smoothid.io`` has no cycle).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from smoothid._lazy import load
from smoothid.errors import InputError
from smoothid.io.config import Config
from smoothid.io.record import FlightRecord

__all__ = ["Reader", "READERS", "FORMATS", "detect_format", "read_record"]


@dataclass(frozen=True)
class Reader:
    """One input format.

    Attributes:
        name: the format's name (``--format``).
        endings: file name endings that select it (lower case).
        function: ``"module:function"``; the function is called as
            ``f(path, config, t_from=..., t_to=...)`` (plus ``allow_truncated`` for logs).
        log: an autopilot log (multi-rate, may be truncated; gets ``allow_truncated``).
        aliases: other names accepted by ``--format``.
    """

    name: str
    endings: tuple[str, ...]
    function: str
    log: bool = False
    aliases: tuple[str, ...] = ()

    def load(self):
        return load(self.function)


READERS: dict[str, Reader] = {
    r.name: r
    for r in (
        Reader("csv", (".csv", ".txt"), "smoothid.io.csv:read_csv"),
        Reader("parquet", (".parquet", ".pq"), "smoothid.io.parquet:read_parquet", aliases=("pq",)),
        Reader("mat", (".mat",), "smoothid.io.mat:read_mat"),
        Reader("ulog", (".ulg",), "smoothid.io.ulog:read_ulog", log=True, aliases=("ulg",)),
        Reader("dataflash", (".bin", ".px4log"), "smoothid.io.dataflash:read_dataflash", log=True,
               aliases=("bin", "px4log")),
    )
}
#: format name -> file name endings that select it.
FORMATS: dict[str, tuple[str, ...]] = {name: r.endings for name, r in READERS.items()}


def detect_format(path: Path, fmt: str | None = None) -> Reader:
    """The reader for ``path``: the one named by ``fmt``, else the one its ending selects."""
    if fmt is not None:
        key = fmt.lower()
        for r in READERS.values():
            if key == r.name or key in r.aliases:
                return r
        raise InputError(f"{path}: unknown format '{fmt}' (expected one of {', '.join(READERS)})")
    name = path.name.lower()
    for r in READERS.values():
        if name.endswith(r.endings):
            return r
    allowed = ", ".join(e for r in READERS.values() for e in r.endings)
    raise InputError(f"{path}: cannot tell the format from the file name (expected one of {allowed}, or pass a format)")


def read_record(
    source: str | Path | pd.DataFrame,
    config: Config | None = None,
    format: str | None = None,  # noqa: A002 - the public name the CLI uses
    t_from: float | None = None,
    t_to: float | None = None,
    *,
    allow_truncated: bool = False,
) -> FlightRecord:
    """Read flight data into a :class:`FlightRecord`.

    Args:
        source: a file (csv, parquet, mat, ulg, bin, px4log) or a DataFrame laid out like a CSV.
        config: the configuration (``[channels]``, ``[radars]``, ``[segment]``, ``[gnss]``).
        format: overrides the choice by file name: csv, parquet, mat, ulog, dataflash.
        t_from, t_to: segment bounds in s; override ``[segment]``. With neither, autopilot
            logs get the automatic airborne segment unless ``[segment] auto = false``.
        allow_truncated: read a truncated or partly corrupt log up to the damage (with a note)
            instead of raising InputError.

    Raises:
        InputError: naming the file and the column, variable or message at fault.
    """
    config = config if config is not None else Config()
    if isinstance(source, pd.DataFrame):
        from smoothid.io.csv import read_dataframe

        return read_dataframe(source, config, t_from=t_from, t_to=t_to)
    path = Path(source)
    if not path.exists():
        raise InputError(f"{source}: file not found")
    if not path.is_file():
        raise InputError(f"{source}: not a file")
    reader = detect_format(path, format)
    if path.stat().st_size == 0:
        raise InputError(f"{source}: empty file")
    kw = dict(t_from=t_from, t_to=t_to)
    if reader.log:
        kw["allow_truncated"] = allow_truncated
    return reader.load()(path, config, **kw)
