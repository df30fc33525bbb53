"""A flight's outputs on disk, and whether a rerun may keep them.

``DIR/<name>/`` holds what ``smoothid check`` writes (``parameters.json``, ``smoothed.csv``,
``report.html``), or ``error.json`` when the flight failed. Every file is written atomically;
:func:`write_flight` is the one place a batch writes a check's outputs, so that a change of
:func:`smoothid.report.outputs.write_outputs` (e.g. the set swapped in as one folder) needs no
change here.

A flight is *fresh*, and a rerun skips it, when all its outputs (or its ``error.json``) exist
and each is newer than both its input and the configuration file. Anything less (an output
missing, or one older, as after an interrupted write) makes it *stale*, and it is run again.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

from smoothid.files import atomic_write_text

__all__ = ["ERROR_FILE", "OUTPUTS", "Stored", "stored_state", "write_flight", "write_flight_error"]

#: What a finished check leaves in its folder (the names write_outputs uses).
OUTPUTS = ("parameters.json", "smoothed.csv", "report.html")
#: What a failed flight leaves instead: ``{"status": "error", "error": <one line>, "source": ...}``.
ERROR_FILE = "error.json"


def write_flight(result, folder) -> dict[str, Path]:
    """Write a check's outputs into ``folder`` and drop an earlier ``error.json``."""
    from smoothid.report.outputs import write_outputs

    paths = write_outputs(result, folder)
    try:
        os.unlink(Path(folder) / ERROR_FILE)
    except FileNotFoundError:
        pass
    return paths


def write_flight_error(folder, message: str, source: str) -> Path:
    """Record a failed flight (atomically), so that a rerun does not repeat it unchanged."""
    body = {"status": "error", "error": message, "source": str(source)}
    return atomic_write_text(Path(folder) / ERROR_FILE, json.dumps(body, indent=2) + "\n")


@dataclass(frozen=True)
class Stored:
    """What a flight's folder holds: ``state`` is ``"done"`` (``parameters`` is the content of
    parameters.json), ``"failed"`` (``error`` the message) or ``"stale"`` (run it)."""

    state: str
    parameters: dict | None = None
    error: str | None = None


def _mtime(path: Path) -> int | None:
    try:
        return path.stat().st_mtime_ns
    except FileNotFoundError:
        return None


def stored_state(folder, source, config_path=None) -> Stored:
    """Whether the outputs in ``folder`` are fresh for ``source`` and ``config_path``."""
    folder = Path(folder)
    inputs = [_mtime(Path(source))] + ([_mtime(Path(config_path))] if config_path is not None else [])
    newest_input = max((t for t in inputs if t is not None), default=None)
    if newest_input is None:
        return Stored("stale")

    def fresh(names) -> bool:
        times = [_mtime(folder / n) for n in names]
        return all(t is not None and t > newest_input for t in times)

    err = folder / ERROR_FILE
    if err.exists():
        if fresh([ERROR_FILE]):
            try:
                return Stored("failed", error=str(json.loads(err.read_text(encoding="utf-8"))["error"]))
            except (ValueError, KeyError, OSError):
                return Stored("stale")
        return Stored("stale")
    if fresh(OUTPUTS):
        try:
            return Stored("done", parameters=json.loads((folder / OUTPUTS[0]).read_text(encoding="utf-8")))
        except (ValueError, OSError):
            return Stored("stale")
    return Stored("stale")
