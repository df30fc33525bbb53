"""Hostile and real-world input (issue 10): never a crash, never a clean-looking wrong answer.

Everything here is refused before any identification: each test builds a record that cannot
be what it claims (a gap, a unit left out, a corrupt cell, an absurd configuration, a bad
output folder, too little memory) and expects exit 2 with one line naming the file, the
column or key, what was expected and the fix. See docs/reliability.md.
"""

import json
import os
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from smoothid.cli import app
from smoothid.errors import InputError
from smoothid.io import config_from_dict, read_record

runner = CliRunner()
G = 9.80665
SHARED = Path(os.environ.get("SMOOTHID_SHARED_DATA", Path(__file__).resolve().parents[1] / ".." / "shared" / "data"))
VTOL = SHARED / "px4_vtol_ground_sample_log_small.ulg"
QUAD = SHARED / "px4_quad_mission_flight_esc_status.ulg"


def _frame(n=1200, dt=0.05):
    """A level, gently rolling flight at 20 Hz: radians, m/s^2, seconds, all consistent."""
    t = np.arange(n) * dt
    phi = 0.3 * np.sin(0.5 * t)
    return pd.DataFrame({"time": t, "p": 0.15 * np.cos(0.5 * t), "q": 0.0, "r": 0.0, "ax": 0.0, "ay": 0.0,
                         "az": -G, "phi": phi, "theta": 0.05, "psi": 1.0})


def _csv(tmp_path, df, name="flight.csv"):
    path = tmp_path / name
    df.to_csv(path, index=False)
    return str(path)


def check_record(rec, cfg):
    from smoothid.io.plausibility import check_record as run  # imported here: each test fails on its own

    return run(rec, cfg)


def find_gaps(t, max_gap):
    from smoothid.io.plausibility import find_gaps as run

    return run(t, max_gap)


def _refused(args, *needles):
    """exit 2, one line, no traceback, every needle in the message."""
    res = runner.invoke(app, ["check", *args, "--quiet"])
    assert res.exit_code == 2, (res.exit_code, res.stdout, res.stderr)
    err = res.stderr.strip()
    assert "Traceback" not in res.stderr and "Traceback" not in res.stdout
    assert err.startswith("smoothid: error:") and "\n" not in err, err
    for n in needles:
        assert n in err, (n, err)
    return err


# --- gaps ------------------------------------------------------------------------------


def test_find_gaps_returns_each_gap_with_its_times():
    t = np.concatenate([np.arange(0, 50, 0.05), np.arange(55.0, 60.0, 0.05), np.arange(90.0, 95.0, 0.05)])
    gaps = find_gaps(t, 10.0)
    assert [(round(g.t_before, 2), round(g.t_after, 2)) for g in gaps] == [(49.95, 55.0), (59.95, 90.0)]
    assert gaps[0].ratio == pytest.approx(5.05 / 0.05)
    assert find_gaps(np.arange(0, 10, 0.01) + 1e-4 * np.sin(np.arange(1000)), 4.5) == []  # jitter is no gap


def test_a_five_second_gap_is_refused_naming_it(tmp_path):
    df = _frame()
    df = df[~((df.time > 49.96) & (df.time < 54.99))]  # 49.95 s, then 55.0 s
    _refused([_csv(tmp_path, df), "--out", str(tmp_path / "o")], "gap", "t = 49.95 s to 55 s",
             "101 times the median interval", "max_gap",
             '[[segments]] file = "flight.csv", from = 0, to = 49.95; [[segments]] file = "flight.csv", from = 55, '
             "to = 59.95")


def test_the_gap_advice_lists_the_stretches_that_can_run():
    """Issue 22: the advice is every stretch between the gaps that a check can take alone (its
    bounds rounded outward, so that no edge sample is lost), and it names those it leaves out:
    too few samples (the lone first sample of the shared VTOL log) or no output sample."""
    df = _frame()  # 20 Hz, 0 to 59.95 s
    t = df["time"].to_numpy()
    keep = (t < 0.01) | ((t > 0.4) & (t < 20.0)) | ((t > 21.0) & (t < 21.3)) | ((t > 22.0) & (t < 30.0)) | (t > 31.0)
    df = df[keep].copy()
    df.loc[(df.time > 22.0) & (df.time < 30.0), ["phi", "theta", "psi"]] = np.nan  # inputs alone
    df.loc[0, "time"] = 0.0004  # an edge that a rounding to the nearest millisecond would cut off
    rec = read_record(df)
    with pytest.raises(InputError) as info:
        check_record(rec, config_from_dict({}))
    msg = str(info.value)
    advised = re.findall(r"from = ([\d.]+), to = ([\d.]+)", msg)
    # 19.95 would drop the last sample of its stretch, at 399 * 0.05 = 19.950000000000003 s
    assert advised == [("0.45", "19.951"), ("31.05", "59.95")], msg
    assert "--from" not in msg  # two stretches: segments, not a window
    assert "left out, too short to identify: 0 s (1 sample, fewer than the 10 a segment needs), 21.05 s to 21.25 s " \
           "(5 samples, fewer than the 10 a segment needs), 22.05 s to 29.95 s (no output sample" in msg
    time = rec.time
    for lo, hi in advised:  # each advised window is one stretch, whole
        window = time[(time >= float(lo)) & (time <= float(hi))]
        assert not find_gaps(window, 4.5) and window.size == np.sum((t >= float(lo) - 1e-9) & (t <= float(hi) + 1e-9) & keep)


def test_a_gap_below_the_configured_multiple_is_accepted(tmp_path):
    df = _frame()
    df = df.drop(index=range(601, 606)).reset_index(drop=True)  # one step of 6 medians
    rec = read_record(df)
    with pytest.raises(InputError, match="6 times the median"):
        check_record(rec, config_from_dict({}))
    check_record(rec, config_from_dict({"segment": {"max_gap": 8.0}}))


@pytest.mark.skipif(not VTOL.is_file(), reason="shared logs not present")
def test_real_log_with_a_logging_gap_is_refused_naming_it(tmp_path):
    """The real VTOL log has a 160 ms hole in sensor_combined (33 medians at 200 Hz)."""
    _refused([str(VTOL), "--out", str(tmp_path / "o")], "gap in the IMU time base", "t = 20.3")


@pytest.mark.skipif(not QUAD.is_file(), reason="shared logs not present")
def test_real_mission_flight_meets_the_contract():
    """The real PX4 mission flight (10 Hz, steps up to 4.0 medians) passes every check."""
    rec = read_record(QUAD)
    check_record(rec, config_from_dict({}))
    assert max(g.ratio for g in find_gaps(rec.time, 2.0)) < 4.5


# --- units left out, no [noise] -----------------------------------------------------------


def test_attitudes_in_degrees_are_refused_with_the_unit(tmp_path):
    df = _frame()
    df["phi"] = np.degrees(df["phi"])  # 17 deg bank written as 17
    _refused([_csv(tmp_path, df), "--out", str(tmp_path / "o")], "column 'phi'", "degrees", "'phi [deg]'")


def test_heading_in_degrees_is_refused(tmp_path):
    df = _frame()
    df["psi"] = 350.0
    _refused([_csv(tmp_path, df), "--out", str(tmp_path / "o")], "'psi [deg]'", "heading")


def test_radar_angles_in_degrees_are_refused(tmp_path):
    df = _frame()
    df["R1_range"] = 5000.0
    df["R1_bearing"] = 45.0
    df["R1_elevation"] = 3.0
    cfg = tmp_path / "cfg.toml"
    cfg.write_text("[radars.R1]\nposition = [0.0, 0.0, 0.0]\n")
    _refused([_csv(tmp_path, df), "--config", str(cfg), "--out", str(tmp_path / "o")], "R1_bearing [deg]")


def test_small_attitudes_in_degrees_are_caught_by_the_rates(tmp_path):
    """A hover within +-3 deg stays inside pi rad; the gyros tell the unit instead."""
    t = np.arange(0, 60, 0.02)
    df = pd.DataFrame({"time": t, "p": 0.05 * np.cos(t), "q": 0.0, "r": 0.0, "ax": 0.0, "ay": 0.0, "az": -G,
                       "phi": np.degrees(0.05 * np.sin(t)), "theta": 0.0})
    _refused([_csv(tmp_path, df), "--out", str(tmp_path / "o")], "faster than the rate gyros", "degrees")


def test_gyros_in_deg_per_s_are_refused(tmp_path):
    df = _frame()
    df["p"] = np.degrees(df["p"])
    _refused([_csv(tmp_path, df), "--out", str(tmp_path / "o")], "slower", "deg/s", "'p [deg/s]'")


def test_accelerations_in_g_are_refused(tmp_path):
    df = _frame()
    df["az"] = -1.0
    _refused([_csv(tmp_path, df), "--out", str(tmp_path / "o")], "look like g", "'ax [g]'")


def test_vertical_accelerometer_of_the_wrong_sign_is_refused(tmp_path):
    df = _frame()
    df["az"] = +G
    _refused([_csv(tmp_path, df), "--out", str(tmp_path / "o")], "median of az is +9.81", "sign = -1")
    check_record(read_record(df), config_from_dict({"plausibility": {"enabled": False}}))  # inverted flight


@pytest.mark.parametrize("unit, factor", [("ms", 1e3), ("us", 1e6)])
def test_time_in_ms_or_us_without_a_unit_is_refused(tmp_path, unit, factor):
    df = _frame()
    df["time"] = df["time"] * factor
    _refused([_csv(tmp_path, df), "--out", str(tmp_path / "o")], "column 'time'", f"'time [{unit}]'")


def test_a_stated_unit_is_trusted(tmp_path):
    df = _frame().rename(columns={"time": "time [ms]", "phi": "phi [deg]"})
    df["time [ms]"] *= 1e3
    df["phi [deg]"] = np.degrees(df["phi [deg]"])
    check_record(read_record(_csv(tmp_path, df)), config_from_dict({}))


# --- corrupt cells, absurd configuration ------------------------------------------------


def test_a_1e308_cell_is_refused_naming_it(tmp_path):
    df = _frame()
    df.loc[100, "q"] = 1e308
    _refused([_csv(tmp_path, df), "--out", str(tmp_path / "o")], "column 'q'", "row 101", "1e+308",
             "angular rate")


def test_a_radar_range_of_1e300_is_refused(tmp_path):
    df = _frame()
    df["R1_range"] = np.where(np.arange(len(df)) == 7, 1e300, 5000.0)
    cfg = tmp_path / "cfg.toml"
    cfg.write_text("[radars.R1]\nposition = [0.0, 0.0, 0.0]\n")
    _refused([_csv(tmp_path, df), "--config", str(cfg), "--out", str(tmp_path / "o")], "R1_range", "row 8")


def test_an_inf_output_cell_is_counted_as_dropped(tmp_path):
    df = _frame()
    df.loc[10, "phi"] = np.inf
    rec = read_record(_csv(tmp_path, df))
    assert rec.counts["phi"] == {"used": len(df) - 1, "dropped": 1, "reason": "1 not finite (inf) in the source"}
    df.loc[10, "p"] = -np.inf
    with pytest.raises(InputError, match=r"input 'p' is -inf \(not finite\) at row 11"):
        read_record(df)


@pytest.mark.parametrize("text, needle", [
    ("[noise]\np = 1e-200\n", "[noise] key 'p': 1e-200 rad/s is outside 1e-08 to 10 rad/s"),
    ("[noise]\np = 1e200\n", "[noise] key 'p': 1e+200 rad/s is outside"),
    ("[radars.R1]\nposition = [1e300, 0.0, 0.0]\n", "[radars.R1] key 'position': each component must be within"),
    ("[airdata]\nlever_arm = [1000.0, 0.0, 0.0]\n", "[airdata] key 'lever_arm'"),
    ("[segment]\nmax_gap = 1.0\n", "[segment] key 'max_gap'"),
])
def test_absurd_configuration_is_refused(tmp_path, text, needle):
    cfg = tmp_path / "cfg.toml"
    cfg.write_text(text)
    _refused([_csv(tmp_path, _frame()), "--config", str(cfg), "--out", str(tmp_path / "o")], needle)


# --- the output folder, checked first -----------------------------------------------------


def _bad_input(tmp_path):
    """An input that fails only after reading: if --out is checked first, its message wins."""
    df = _frame()
    df["phi"] = np.degrees(df["phi"])
    return _csv(tmp_path, df)


def test_out_that_is_a_file(tmp_path):
    (tmp_path / "out").write_text("x")
    _refused([_bad_input(tmp_path), "--out", str(tmp_path / "out")], "is a file, not a folder")


def test_out_under_a_file(tmp_path):
    (tmp_path / "f").write_text("x")
    _refused([_bad_input(tmp_path), "--out", str(tmp_path / "f" / "out")], "is a file, so no folder")


def test_out_empty_name(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # "" must not mean the current folder
    _refused([_bad_input(tmp_path), "--out", ""], "--out: empty folder name")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["flight.csv"]


def test_out_containing_the_input(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    df = _frame()
    df["phi"] = np.degrees(df["phi"])
    path = _csv(out, df, name="smoothed.csv")  # an input named like an output, inside --out
    before = Path(path).read_bytes()
    _refused([path, "--out", str(out)], "contains the input")
    assert Path(path).read_bytes() == before


def test_out_holding_other_files_is_not_replaced(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    _refused([_bad_input(tmp_path), "--out", str(out)], "holds entries smoothid did not write (notes.txt)")
    assert (out / "notes.txt").read_text() == "mine"


@pytest.mark.skipif(os.name != "posix" or os.geteuid() == 0, reason="root writes into read-only folders")
def test_out_read_only(tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        _refused([_bad_input(tmp_path), "--out", str(ro / "out")], "cannot write")
    finally:
        ro.chmod(0o755)


def test_out_without_the_space_for_the_outputs(tmp_path, monkeypatch):
    import shutil

    from collections import namedtuple

    usage = namedtuple("usage", "total used free")
    monkeypatch.setattr(shutil, "disk_usage", lambda p: usage(10**9, 10**9 - 10**5, 10**5))
    _refused([_bad_input(tmp_path), "--out", str(tmp_path / "o")], "MB free", "need about")


def test_a_failed_run_marks_the_earlier_outputs_stale(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "parameters.json").write_text('{"converged": true}\n')  # an earlier run's set
    (out / "report.html").write_text("<!DOCTYPE html>")
    (out / "status.json").write_text(json.dumps({"status": "ok", "time": "2026-01-01T00:00:00Z"}))
    _refused([_bad_input(tmp_path), "--out", str(out)], "degrees")
    status = json.loads((out / "status.json").read_text())
    assert status["status"] == "failed" and status["exit_code"] == 2 and "degrees" in status["message"]
    assert status["stale"] == ["parameters.json", "report.html"]
    assert status["earlier_run"]["time"] == "2026-01-01T00:00:00Z"
    assert (out / "parameters.json").read_text() == '{"converged": true}\n'  # left, but marked


def test_interruption_before_the_outputs_is_recorded(tmp_path, monkeypatch, capfd):
    """Through the entry point, which handles signals (the real signals: tests/test_signals.py)."""
    import smoothid.check as chk
    from smoothid._signals import Terminated
    from smoothid.cli import main

    def terminated(*a, **k):
        raise Terminated()

    monkeypatch.setattr(chk, "check", terminated)
    code = main(["check", _csv(tmp_path, _frame()), "--out", str(tmp_path / "o"), "--quiet"])
    err = capfd.readouterr().err
    assert code == 143, err
    assert err.count("\n") == 1 and err.startswith("smoothid: interrupted (SIGTERM)") and "Traceback" not in err
    status = json.loads((tmp_path / "o" / "status.json").read_text())
    assert status["status"] == "interrupted" and status["exit_code"] == 143


# --- memory ---------------------------------------------------------------------------------


def test_memory_guard_refuses_the_million_rows_of_the_issue():
    """1 million samples peaked at 19 GB on a 24 GB machine: refused before the run."""
    from smoothid.check.memory import guard_memory, peak_bytes

    assert 17e9 < peak_bytes(1_000_000) < 23e9  # the measured figure, not a guess
    with pytest.raises(InputError, match=r"1000000 samples needs about .* GB.*--from/--to"):
        guard_memory("big.csv", 1_000_000, 9, 15, 9, 5000.0, limit=24e9)
    guard_memory("vsra.csv", 2901, 9, 15, 9, 145.0, limit=24e9)


def test_memory_guard_runs_before_the_identification(tmp_path, monkeypatch):
    import smoothid.check.memory as mem

    df = _frame()  # 1200 samples, 3 outputs, 6 biases: memory for about half of them
    half = mem.BASE_BYTES + 0.5 * (mem.peak_bytes(len(df), 9, 3, 6) - mem.BASE_BYTES)
    monkeypatch.setattr(mem, "available_memory", lambda: half / mem.MEMORY_MARGIN)
    err = _refused([_csv(tmp_path, df), "--out", str(tmp_path / "o")], "1200 samples needs about", "of memory",
                   "--from/--to")
    assert "600 samples" in err or "599 samples" in err, err
    monkeypatch.setattr(mem, "available_memory", lambda: 1e8)
    _refused([_csv(tmp_path, df), "--out", str(tmp_path / "o")], "free memory first")


def test_a_radar_without_its_position_is_named_first(tmp_path):
    """Issue 22: the refusal opens with the radar site and the missing [radars.<site>] position,
    not with "unknown column"."""
    from smoothid.errors import InputError
    from smoothid.io import read_record

    d = _frame(n=200)
    d["radar1_range"] = 1000.0
    path = tmp_path / "radar.csv"
    d.to_csv(path, index=False)
    with pytest.raises(InputError) as err:
        read_record(str(path))
    msg = str(err.value)
    assert msg.startswith(f"{path}: radar site 'radar1' has no position") and "unknown" not in msg
    assert "add [radars.radar1] position = [north, east, up]" in msg and "\n" not in msg
