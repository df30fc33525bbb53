"""DataFlash across ArduPilot firmware generations (issue 10): time bases, GPS time of week,
units by format character; the real ArduPlane 3.8 log of ../shared/data.

The old-format files are written here from the message layouts of ArduPilot 3.1/3.2 (2014):
``IMU`` ``IffffffII`` with ``TimeMS`` (ms since boot), ``GPS`` ``BIHBcLLeeEefI`` whose
``TimeMS`` is the GPS time of week (with ``Week``) and whose ``T`` is the boot time, ``ATT``
``IccC`` (centidegrees through the ``c`` multiplier), ``BARO`` ``Iffcf``.
"""

import math
import os
from pathlib import Path

import numpy as np
import pytest
from test_io_logs import DataFlashWriter

from smoothid.io import config_from_dict, read_record

SHARED = Path(os.environ.get("SMOOTHID_SHARED_DATA", Path(__file__).resolve().parents[1] / ".." / "shared" / "data"))
AP38 = SHARED / "arduplane_3.8_bench_1s_pymavlink.BIN"
NO_AUTO = config_from_dict({"segment": {"auto": False}})
WEEK, TOW0 = 1800, 345_600_000  # GPS week and time of week (ms) at boot + 0


def old_log(path, *, with_t=True, att_format="IccC", n=2000):
    """A 2014-style ArduPlane log: 50 Hz IMU from 2 s after boot, 10 Hz ATT, 5 Hz GPS/BARO.

    Level flight east at 20 m/s, 10 deg bank, heading 90 deg, 100 m above the first fix."""
    w = DataFlashWriter()
    w.define("MSG", "Z", "Message")
    w.define("IMU", "IffffffII", "TimeMS,GyrX,GyrY,GyrZ,AccX,AccY,AccZ,ErrG,ErrA")
    w.define("ATT", att_format, "TimeMS,Roll,Pitch,Yaw")
    if with_t:
        w.define("GPS", "BIHBcLLeeEefI", "Status,TimeMS,Week,NSats,HDop,Lat,Lng,RelAlt,Alt,Spd,GCrs,VZ,T")
    else:
        w.define("GPS", "BIHBcLLeeEef", "Status,TimeMS,Week,NSats,HDop,Lat,Lng,RelAlt,Alt,Spd,GCrs,VZ")
    w.define("BARO", "Iffcf", "TimeMS,Alt,Press,Temp,CRt")
    w.write("MSG", "ArduPlane V3.1.0 (a2b3c4d5)")
    centi = 100.0 if att_format[1] in "hi" else 1.0  # plain integers hold centidegrees
    lat0, lon0 = 52.0, 4.0
    e2 = 6.69437999014e-3  # WGS-84: the prime-vertical radius gives east metres per radian of longitude
    east_radius = 6_378_137.0 / math.sqrt(1.0 - e2 * math.sin(math.radians(lat0)) ** 2) * math.cos(math.radians(lat0))
    for k in range(n):
        ms = 2000 + 20 * k
        w.write("IMU", ms, 0.0, 0.0, 0.0, 0.0, 0.0, -9.80665, 0, 0)
        if k % 5 == 0:
            w.write("ATT", ms + 3, 10.0 * centi, 2.0 * centi, 90.0 * centi)
        if k % 10 == 0:
            s = (ms - 2000) / 1000.0
            lon = lon0 + math.degrees(20.0 * s / east_radius)
            fix = [3, TOW0 + ms + 7, WEEK, 9, 1.2, lat0, lon, 100.0, 110.0, 20.0, 90.0, 0.0]
            w.write("GPS", *(fix + ([ms + 7] if with_t else [])))
            w.write("BARO", ms + 5, 100.0, 101000.0, 20, 0.0)
    return w.save(path)


@pytest.fixture(scope="module")
def old(tmp_path_factory):
    return read_record(old_log(tmp_path_factory.mktemp("df") / "plane2014.bin"), NO_AUTO)


def test_timems_generation_uses_boot_time_and_gps_t(old):
    rec = old
    assert rec.time[0] == pytest.approx(2.0) and np.median(np.diff(rec.time)) == pytest.approx(0.02)
    # every GNSS fix placed, none "outside the IMU time span" (GPS.TimeMS is the time of week)
    assert rec.counts["x"]["used"] == 200 and rec.counts["x"]["dropped"] == 0, rec.counts["x"]
    x = rec.channels["y"].dropna()  # east
    assert x.iloc[-1] - x.iloc[0] == pytest.approx(20.0 * 39.8, rel=1e-3)
    assert any("field T" in n for n in rec.notes) and any("ArduPlane 3.1.0" in n for n in rec.notes)
    # centidegrees through the 'c' multiplier: 10 deg of bank, heading east
    assert rec.channels["phi"].dropna().iloc[0] == pytest.approx(math.radians(10.0), abs=1e-6)
    assert rec.channels["psi"].dropna().iloc[0] == pytest.approx(math.radians(90.0), abs=1e-6)
    from smoothid.io.plausibility import check_record

    check_record(rec, NO_AUTO)  # and the record meets the input contract


def test_gps_time_of_week_without_t_is_aligned_to_boot_time(tmp_path):
    rec = read_record(old_log(tmp_path / "noT.bin", with_t=False), NO_AUTO)
    assert rec.counts["x"]["used"] == 200, rec.counts["x"]
    # each fix lands on the IMU sample it was logged after (7 ms later in the log: nearest)
    idx = np.flatnonzero(rec.channels["x"].notna().to_numpy())
    assert np.allclose(rec.time[idx] - 2.0, np.arange(200) * 0.2, atol=0.011)
    assert any("time of week aligned" in n for n in rec.notes)


def test_attitudes_logged_as_plain_integers_are_centidegrees(tmp_path):
    rec = read_record(old_log(tmp_path / "int.bin", att_format="IhhH"), NO_AUTO)
    assert rec.channels["phi"].dropna().iloc[0] == pytest.approx(math.radians(10.0), abs=1e-6)
    assert rec.channels["theta"].dropna().iloc[0] == pytest.approx(math.radians(2.0), abs=1e-6)
    assert any("plain integer" in n and "cdeg" in n for n in rec.notes)


@pytest.mark.skipif(not AP38.is_file(), reason="shared logs not present")
def test_real_arduplane_38_units():
    """ArduPlane 3.8 (TimeUS, no FMTU): units from the preset, values of a Pixracer at rest."""
    rec = read_record(AP38, allow_truncated=True)
    c = rec.channels
    assert any("ArduPlane 3.8.2" in n for n in rec.notes)
    assert 0.015 < np.median(np.diff(rec.time)) < 0.025  # 50 Hz IMU in µs
    assert -10.5 < c["az"].median() < -9.0
    assert c[["phi", "theta"]].abs().max().max() < math.radians(10)  # on the bench
    assert 0 <= c["psi"].min() and c["psi"].max() < 2 * math.pi
    assert rec.counts["x"]["used"] > 0 and rec.counts["x"]["reason"] == ""  # GPS on the boot clock
    assert rec.onboard_biases is not None and rec.onboard_biases["p.bias"].abs().max() < math.radians(5)
