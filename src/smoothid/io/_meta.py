"""What an autopilot log says about the flight itself: the airframe and the start time.

These go into :attr:`FlightRecord.meta <smoothid.io.record.FlightRecord>` (and so into
``parameters.json``), where a fleet batch reads them to order flights and to group them by
airframe. Keys, each present only when the log says it:

* ``airframe``: the unit that flew, as the log identifies it: the flight controller's
  hardware name and unique id (ULog ``ver_hw`` and ``sys_uuid``; ArduPilot's board line in
  ``MSG``, e.g. ``"CubeOrange 00260029 31395107 37353239"``). The IMU is on that board, so
  this is the identity whose sensor errors are tracked from flight to flight.
* ``hardware``: the flight controller's type (ULog ``ver_hw``, ArduPilot's board name,
  PX4 sdlog2 ``VER.Arch``).
* ``firmware``: ULog ``sys_name ver_sw``, ArduPilot's version line (``VER.FWS`` or the first
  ``MSG`` starting with ``Ardu``), PX4 sdlog2 ``VER.FwGit``.
* ``start_time``: UTC of the start of the log, ISO 8601 (``2021-04-21T06:30:58.123456Z``),
  from the GNSS time of the first sample that has one, carried back over the time since boot.
  Absent when no GNSS time was logged.
"""

from __future__ import annotations

import re
from datetime import datetime, timedelta, timezone

import numpy as np

__all__ = ["META_KEYS", "ardupilot_board", "gps_week_to_unix_us", "iso_utc", "start_time_iso"]

META_KEYS = ("airframe", "hardware", "firmware", "start_time")

_UNIX = datetime(1970, 1, 1, tzinfo=timezone.utc)
_GPS_EPOCH = datetime(1980, 1, 6, tzinfo=timezone.utc)
#: GPS time minus UTC (leap seconds, IERS Bulletin C), from the UTC day it applies.
_LEAP = (
    (datetime(2017, 1, 1, tzinfo=timezone.utc), 18),
    (datetime(2015, 7, 1, tzinfo=timezone.utc), 17),
    (datetime(2012, 7, 1, tzinfo=timezone.utc), 16),
    (datetime(2009, 1, 1, tzinfo=timezone.utc), 15),
    (datetime(2006, 1, 1, tzinfo=timezone.utc), 14),
    (datetime(1999, 1, 1, tzinfo=timezone.utc), 13),
)
#: A GNSS time before 2001-09-09 (1e15 us after 1970) is a receiver without time, not a date.
MIN_UNIX_US = 1e15

_BOARD = re.compile(r"^(\S+) ([0-9A-Fa-f]{8}(?: [0-9A-Fa-f]{8}){2,})$")


def gps_week_to_unix_us(week: float, ms_of_week: float) -> float:
    """UTC (us since 1970) of a GPS week and millisecond of the week (ArduPilot ``GWk``, ``GMS``)."""
    gps = _GPS_EPOCH + timedelta(weeks=float(week), milliseconds=float(ms_of_week))
    leap = next((s for day, s in _LEAP if gps - timedelta(seconds=s) >= day), 13)
    return (gps - timedelta(seconds=leap) - _UNIX) / timedelta(microseconds=1)


def iso_utc(unix_us: float) -> str:
    """ISO 8601 UTC text of a time in us since 1970, to the microsecond."""
    t = _UNIX + timedelta(microseconds=round(float(unix_us)))
    return t.strftime("%Y-%m-%dT%H:%M:%S.%fZ")


def start_time_iso(utc_us, boot_us, start_boot_us: float) -> str | None:
    """UTC of ``start_boot_us`` (us since boot) from the GNSS samples ``utc_us`` (us since 1970)
    taken at ``boot_us`` (us since boot): the first valid sample fixes the clock offset."""
    utc = np.asarray(utc_us, dtype=np.float64)
    boot = np.asarray(boot_us, dtype=np.float64)
    ok = np.isfinite(utc) & (utc > MIN_UNIX_US) & np.isfinite(boot)
    if not ok.any():
        return None
    i = int(np.flatnonzero(ok)[0])
    return iso_utc(utc[i] - boot[i] + float(start_boot_us))


def ardupilot_board(messages) -> tuple[str, str] | None:
    """``(board name, "name uid uid uid")`` from ArduPilot's start-up ``MSG`` texts, if logged."""
    for text in messages:
        m = _BOARD.match(str(text).strip())
        if m:
            return m.group(1), m.group(0)
    return None
