"""What a log says about the flight: airframe and start time (FlightRecord.meta, parameters.json)."""

from datetime import datetime, timezone

import numpy as np
import pytest
from test_io_logs import NO_AUTO, PX4LOG, SHARED, ULOG, ardupilot_log, need_px4log, need_ulog

from smoothid.io import read_record
from smoothid.io._meta import ardupilot_board, gps_week_to_unix_us, iso_utc, start_time_iso

APLOG = SHARED / "arduplane_3.8_bench_1s_pymavlink.BIN"
need_aplog = pytest.mark.skipif(not APLOG.is_file(), reason=f"{APLOG} not available")


def _utc(text):
    return datetime.fromisoformat(text.replace("Z", "+00:00"))


def test_gps_week_to_utc_against_published_dates():
    # GPS week 2086 began on 2019-12-29 00:00:00 GPS time; GPS - UTC was 18 s then.
    assert iso_utc(gps_week_to_unix_us(2086, 0)) == "2019-12-28T23:59:42.000000Z"
    # GPS week 1356 began 2006-01-01 (Sunday) 00:00:00 GPS, which was 2005-12-31 23:59:47 UTC:
    # the 14th leap second was inserted only after it (at 23:59:60), so GPS - UTC was still 13 s.
    assert iso_utc(gps_week_to_unix_us(1356, 0)) == "2005-12-31T23:59:47.000000Z"
    assert iso_utc(gps_week_to_unix_us(1356, 14_000)) == "2006-01-01T00:00:00.000000Z"
    # 1 January 2017, 00:00:30 GPS: the 18th leap second applies (since 2017-01-01 00:00 UTC).
    w, ms = 1930, (30 + 24 * 3600 * 0) * 1000  # week 1930 began Sunday 2017-01-01
    assert iso_utc(gps_week_to_unix_us(w, ms)) == "2017-01-01T00:00:12.000000Z"


def test_start_time_is_carried_back_from_the_first_valid_gnss_time():
    utc = np.array([0.0, np.nan, 1.6e15 + 5e6, 1.6e15 + 6e6])  # no time, then a time at boot 20 s
    boot = np.array([10e6, 15e6, 20e6, 21e6])
    assert start_time_iso(utc, boot, 2e6) == iso_utc(1.6e15 - 13e6)
    assert start_time_iso([0.0, 0.0], [1.0, 2.0], 0.0) is None


def test_ardupilot_board_line():
    msgs = ["ArduPlane V4.3.0 (9a1c2b3d)", "ChibiOS: 38022f4f", "CubeOrange 00260029 31395107 37353239",
            "RCOut: PWM:1-14"]
    assert ardupilot_board(msgs) == ("CubeOrange", "CubeOrange 00260029 31395107 37353239")
    assert ardupilot_board(["PX4: 0384802e NuttX: 1bcae90b"]) is None


@need_px4log
def test_px4log_start_time_matches_the_file_name():
    # The sdlog2 log is named after its start, 01:07:59 (the shared data's README), on 2015-06-11.
    meta = read_record(PX4LOG, NO_AUTO).meta
    start = _utc(meta["start_time"])
    assert start.date().isoformat() == "2015-06-11"
    assert abs((start - datetime(2015, 6, 11, 1, 7, 59, tzinfo=timezone.utc)).total_seconds()) < 2.0
    assert meta["hardware"] == "PX4FMU_V2" and "airframe" not in meta  # sdlog2 logs no unique id


@need_ulog
def test_ulog_airframe_and_start_time():
    from pyulog import ULog

    rec = read_record(ULOG)
    meta = rec.meta
    assert meta["hardware"] == "CUBEPILOT_CUBEORANGE"
    assert meta["airframe"].startswith("CUBEPILOT_CUBEORANGE ") and len(meta["airframe"].split()[1]) >= 24
    # The log starts before its first GNSS time (2021-04-21 06:30:58.600 UTC, field time_utc_usec)
    # by less than the log's length.
    gps = ULog(str(ULOG), message_name_filter_list=["vehicle_gps_position"]).get_dataset("vehicle_gps_position")
    first_utc = datetime.fromtimestamp(gps.data["time_utc_usec"][0] * 1e-6, timezone.utc)
    start = _utc(meta["start_time"])
    assert 0.0 < (first_utc - start).total_seconds() < rec.time[-1] - rec.time[0] + 1.0


@need_aplog
def test_ardupilot_board_line_and_gps_week_time():
    meta = read_record(APLOG, NO_AUTO, allow_truncated=True).meta
    # MSG at start-up: "PX4v4 00360029 30365103 31323731"; GPS week 1973 began 2017-10-29.
    assert meta["airframe"] == "PX4v4 00360029 30365103 31323731" and meta["hardware"] == "PX4v4"
    assert meta["firmware"].startswith("ArduPlane V3.8.2")
    start = _utc(meta["start_time"])
    assert start.date().isoformat() == "2017-10-29" and (start.hour, start.minute) == (1, 47)


def test_logs_without_identity_or_gnss_time_have_no_meta(tmp_path):
    assert read_record(ardupilot_log(tmp_path / "f.bin"), NO_AUTO).meta == {}


def test_tabular_records_have_no_meta(tmp_path):
    from smoothid.aircraft.simulate import vsra_case

    from smoothid.io import load_config

    vsra_case(seed=3, duration=5.0).write(tmp_path)
    assert read_record(tmp_path / "flight.csv", load_config(tmp_path / "config.toml")).meta == {}
