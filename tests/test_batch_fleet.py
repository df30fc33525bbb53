"""Fleet batches without a cluster: finding flights and naming them, freshness of outputs, the
fleet table (rows, consistency verdicts, flight order), departures from the fleet, fleet.html."""

import json
import math
import os

import numpy as np
import pandas as pd
import pytest

from smoothid.batch import find_flights, fleet_table, flight_rows, robust_mean
from smoothid.batch.fleet import HUBER_K, write_fleet
from smoothid.batch.store import stored_state, write_flight_error
from smoothid.batch.worker import one_line
from smoothid.errors import InputError
from smoothid.report.fleet import render_fleet_report


def _touch(path, text="x"):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path


# --- finding flights -----------------------------------------------------------------------


def test_folders_are_searched_for_every_format_and_names_are_relative_paths(tmp_path):
    root = tmp_path / "logs"
    for rel in ("a/f1.csv", "a/f2.ulg", "b/deep/f3.BIN", "f4.parquet", "notes.txt", "c/config.toml",
                ".hidden/f5.csv", "a/.f6.csv"):
        _touch(root / rel)
    out = root / "out"  # the output folder inside the inputs is never searched
    _touch(out / "f1" / "smoothed.csv")
    names = {f.name: f.path.relative_to(root).as_posix() for f in find_flights([root], out)}
    assert names == {"a/f1": "a/f1.csv", "a/f2": "a/f2.ulg", "b/deep/f3": "b/deep/f3.BIN", "f4": "f4.parquet",
                     "notes": "notes.txt"}  # .txt is a CSV ending of the registry


def test_inputs_inside_the_output_folder_are_searched(tmp_path):
    _touch(tmp_path / "fleet" / "raw" / "day1" / "f1.ulg")
    assert [f.name for f in find_flights([tmp_path / "fleet" / "raw"], tmp_path / "fleet")] == ["day1/f1"]


def test_clashing_names_keep_their_ending_then_their_folder(tmp_path):
    for rel in ("r1/a/f.csv", "r1/a/f.ulg", "r2/a/f.csv", "r1/fleet.csv", "r1/fleet.ulg"):
        _touch(tmp_path / rel)
    flights = find_flights([tmp_path / "r1", tmp_path / "r2", tmp_path / "r1" / "a" / "f.csv"], tmp_path / "out")
    names = sorted(f.name for f in flights)
    # the same file given twice is one flight; the batch's own fleet.csv is never a flight's folder
    assert names == ["a/f.ulg", "fleet.csv~2", "fleet.ulg", "r1/a/f.csv", "r2/a/f.csv"]
    assert len({f.out_dir(tmp_path / "out") for f in flights}) == len(flights)


def test_a_file_given_directly_is_named_by_its_stem(tmp_path):
    f = _touch(tmp_path / "x" / "flight 7.ulg")
    (flight,) = find_flights([f], tmp_path / "out")
    assert flight.name == "flight 7" and flight.path == f.resolve()


def test_missing_or_empty_inputs_are_one_line_errors(tmp_path):
    with pytest.raises(InputError, match="nope: file or folder not found"):
        find_flights([tmp_path / "nope"], tmp_path / "out")
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match=r"empty: no flight records in this folder \(expected files ending in .csv"):
        find_flights([tmp_path / "empty"], tmp_path / "out")


# --- freshness ------------------------------------------------------------------------------


def _outputs(folder, params=None):
    _touch(folder / "parameters.json", json.dumps(params or {"converged": True, "parameters": {}}))
    _touch(folder / "smoothed.csv")
    _touch(folder / "report.html")


def _age(path, seconds):
    t = path.stat().st_mtime - seconds
    os.utime(path, (t, t))


def test_outputs_newer_than_input_and_config_are_kept(tmp_path):
    src, cfg, folder = _touch(tmp_path / "f.csv"), _touch(tmp_path / "c.toml"), tmp_path / "out"
    _age(src, 10)
    _age(cfg, 10)
    _outputs(folder, {"converged": True, "parameters": {"p.bias": {"value": 1.0}}})
    s = stored_state(folder, src, cfg)
    assert s.state == "done" and s.parameters["parameters"]["p.bias"]["value"] == 1.0
    os.utime(cfg)  # a newer configuration makes every flight stale
    assert stored_state(folder, src, cfg).state == "stale"
    assert stored_state(folder, src, None).state == "done"
    os.utime(src)
    assert stored_state(folder, src, None).state == "stale"


def test_a_missing_or_older_output_makes_the_flight_stale(tmp_path):
    src, folder = _touch(tmp_path / "f.csv"), tmp_path / "out"
    _age(src, 10)
    _outputs(folder)
    _age(folder / "report.html", 20)  # e.g. a rewrite interrupted before the report
    assert stored_state(folder, src).state == "stale"
    (folder / "report.html").unlink()
    assert stored_state(folder, src).state == "stale"
    assert stored_state(tmp_path / "never", src).state == "stale"


def test_a_recorded_failure_is_kept_until_the_input_changes(tmp_path):
    src, folder = _touch(tmp_path / "f.csv"), tmp_path / "out"
    _age(src, 10)
    write_flight_error(folder, "f.csv: empty file", src)
    s = stored_state(folder, src)
    assert s.state == "failed" and s.error == "f.csv: empty file"
    os.utime(src)
    assert stored_state(folder, src).state == "stale"


def test_failure_messages_are_one_line_and_name_the_file():
    assert one_line(InputError("f.csv: missing\n column p"), "f.csv") == "f.csv: missing column p"
    assert one_line(InputError("bad value"), "g.ulg") == "g.ulg: bad value"
    assert one_line(ZeroDivisionError("division by zero"), "h.bin") == "h.bin: ZeroDivisionError: division by zero"


# --- the fleet's reference and departures ---------------------------------------------------


def test_robust_mean_resists_an_outlier():
    # Four flights at 0, one at 10, all s = 1: the standardised residuals' median is |mu| < 1/1.4826,
    # so tau = 0. The outlier's Huber weight is k / (10 - mu), and sum w (x - mu) = 0 reads
    # -4 mu + k = 0 (by hand): mu = k / 4.
    mu, s_mu, tau = robust_mean([0, 0, 0, 0, 10], [1, 1, 1, 1, 1])
    assert tau == 0.0
    assert mu == pytest.approx(HUBER_K / 4, rel=1e-9)
    w5 = HUBER_K / (10 - mu)
    assert s_mu == pytest.approx(math.sqrt(4 + w5**2) / (4 + w5), rel=1e-9)


def test_flight_to_flight_spread_widens_the_band():
    # Values -2..2 with s = 0.1 about mu = 0: the median |x| is 1, so unit robust scale needs
    # 1.4826 / sqrt(0.01 + tau^2) = 1. A plain 3-s.e. test would mark four of five flights.
    mu, s_mu, tau = robust_mean([-2, -1, 0, 1, 2], [0.1] * 5)
    assert mu == pytest.approx(0.0, abs=1e-12)
    assert tau == pytest.approx(math.sqrt(1.4826**2 - 0.01), rel=1e-9)
    t = fleet_table([r for i, x in enumerate([-2, -1, 0, 1, 2])
                     for r in flight_rows(f"f{i}", "f", _params({"p.bias": (x, 0.1)}))])
    assert not t["departs"].any()
    # Flights whose large scatter their own standard errors explain add no spread.
    assert robust_mean([0.0, 2.0, -2.0, 0.0, 0.0], [0.1, 2.0, 2.0, 0.1, 0.1])[2] == 0.0
    assert robust_mean([1.0, 2.0], [0.1, 0.1]) is None  # too few flights
    assert robust_mean([1.0, 2.0, np.nan, 3.0], [0.1, 0.1, 0.1, 0.0]) is None  # NaN and s = 0 do not count


def _params(values, unit="rad/s", converged=True, meta=None, consistency=None, scale=1.0):
    d = {"converged": converged, "source": "x", "meta": meta or {},
         "parameters": {k: {"value": v, "stderr": s, "unit": unit,
                            "display": {"value": v * scale, "stderr": s * scale, "unit": "deg/s"}}
                        for k, (v, s) in values.items()}}
    if consistency is not None:
        d["consistency"] = consistency
    return d


def test_rows_of_a_flight_with_and_without_a_consistency_verdict():
    verdict = {"phi": {"rms": 1e-3, "noise_floor": 1e-3, "ratio": 1.0, "whiteness": 0.5, "consistent": True,
                       "cause": None},
               "radar1_range": {"rms": 9.0, "noise_floor": 3.0, "ratio": 3.0, "whiteness": 1e-6,
                                "consistent": False, "cause": "range scale error"}}
    a = flight_rows("a", "a.csv", _params({"p.bias": (1e-3, 1e-4)}, consistency=verdict))
    b = flight_rows("b", "b.csv", _params({"p.bias": (2e-3, 1e-4)}))
    c = flight_rows("c", "c.csv", error="c.csv: not a ULog file")
    t = fleet_table(a + b + c)
    assert list(t["flight"]) == ["a", "b", "c"]
    ra, rb, rc = (t[t["flight"] == n].iloc[0] for n in "abc")
    assert ra["consistent.phi"] is True or ra["consistent.phi"] == True  # noqa: E712 (pandas boolean)
    assert ra["consistent.radar1_range"] == False  # noqa: E712
    assert ra["inconsistent_channels"] == "radar1_range (range scale error)"
    assert ra["consistent"] == False  # noqa: E712 (one channel is not, so the flight is not)
    assert pd.isna(rb["consistent.phi"]) and pd.isna(rb["inconsistent_channels"]) and pd.isna(rb["consistent"])
    assert rc["status"] == "error" and rc["error"] == "c.csv: not a ULog file" and pd.isna(rc["value"])
    assert ra["value"] == 1e-3 and ra["stderr"] == 1e-4 and ra["unit"] == "rad/s" and ra["status"] == "ok"
    for col in ("flight", "start_time", "parameter", "value", "stderr", "unit", "converged", "status", "error"):
        assert col in t.columns


def test_rows_of_a_flight_checked_in_segments_carry_every_segment_verdict():
    ok = {"consistent": True, "cause": None}
    seg = [{"segment": 1, "label": "climb", "consistent": True, "consistency": {"phi": ok, "theta": ok}},
           {"segment": 2, "label": "turn", "consistent": False,
            "consistency": {"phi": {"consistent": False, "cause": "phi scale error"}, "theta": ok}}]
    d = _params({"p.bias": (1e-3, 1e-4)}, meta={"airframe": "A"})
    d.update(segments=seg, consistent=False)
    r = fleet_table(flight_rows("s", "s.csv", d)).iloc[0]
    # phi is inconsistent in one of the two segments, so for the flight; theta in neither
    assert r["consistent.phi"] == False and r["consistent.theta"] == True  # noqa: E712
    assert r["consistent"] == False and r["airframe"] == "A"  # noqa: E712
    assert r["inconsistent_channels"] == "phi (phi scale error, turn)"


def test_flight_order_is_by_start_time_then_name():
    rows = []
    for name, start in (("z", "2024-05-02T10:00:00.000000Z"), ("a", "2024-05-03T09:00:00.000000Z"),
                        ("m", None), ("b", None)):
        meta = {"start_time": start, "airframe": "AF 1"} if start else {}
        rows += flight_rows(name, name, _params({"p.bias": (0.0, 1.0)}, meta=meta))
    t = fleet_table(rows)
    assert t.drop_duplicates("flight")[["flight", "order"]].values.tolist() == [["z", 1], ["a", 2], ["b", 3],
                                                                                 ["m", 4]]
    assert str(t["start_time"].dtype).startswith("datetime64") and t["start_time"].iloc[0].year == 2024


def _fleet(values, stderr=1e-4, statuses=None):
    rows = []
    for i, v in enumerate(values):
        conv = (statuses or {}).get(i, True)
        rows += flight_rows(f"f{i:02d}", f"f{i:02d}.ulg",
                            _params({"p.bias": (v, stderr), "q.bias": (0.0, stderr)}, converged=conv,
                                    meta={"airframe": "AF A" if i % 2 else "AF B"}, scale=180 / math.pi))
    return fleet_table(rows)


def test_a_departing_flight_is_marked_against_the_fleet():
    values = [1.0e-3, 1.05e-3, 0.95e-3, 1.02e-3, 0.98e-3, 3.0e-3]
    t = _fleet(values)
    p = t[t["parameter"] == "p.bias"].set_index("flight")
    assert p["departs"].tolist() == [False] * 5 + [True]
    # By hand from the fleet columns: deviation = (x - mu) / sqrt(s^2 + tau^2 + s_mu^2).
    r = p.loc["f05"]
    assert r["deviation"] == pytest.approx((3e-3 - r["fleet_mean"])
                                           / math.sqrt(1e-8 + r["fleet_spread"] ** 2 + r["fleet_mean_stderr"] ** 2))
    assert abs(r["fleet_mean"] - 1.0e-3) < 0.3e-4  # the outlier hardly moves the robust mean
    assert not t.loc[t["parameter"] == "q.bias", "departs"].any()


def test_not_converged_flights_are_shown_but_not_in_the_reference():
    values = [1.0e-3, 1.0e-3, 1.0e-3, 50e-3]
    t = _fleet(values, statuses={3: False})
    p = t[t["parameter"] == "p.bias"].set_index("flight")
    assert p.loc["f03", "status"] == "not-converged"
    assert p["fleet_mean"].iloc[0] == pytest.approx(1.0e-3)  # three converged flights at 1e-3


def test_too_few_converged_flights_give_no_reference():
    t = _fleet([1e-3, 2e-3])
    assert t["fleet_mean"].isna().all() and not t["departs"].any()


# --- files and page -------------------------------------------------------------------------


def test_fleet_files_round_trip(tmp_path):
    t = _fleet([1.0e-3, 1.05e-3, 0.95e-3, 3.0e-3])
    paths = write_fleet(t, tmp_path, "<html></html>")
    pd.testing.assert_frame_equal(pd.read_parquet(paths["parquet"]), t)
    csv = pd.read_csv(paths["csv"])
    assert list(csv.columns) == list(t.columns)
    assert np.array_equal(csv["value"].to_numpy(), t["value"].to_numpy())  # no digits lost
    assert not list(tmp_path.glob(".*.tmp"))


def test_fleet_page_lists_failed_and_departing_flights_with_links():
    t = _fleet([1.0e-3, 1.05e-3, 0.95e-3, 1.02e-3, 3.0e-3], statuses={1: False})
    t = pd.concat([t, fleet_table(flight_rows("bad<1>", "bad.ulg", error="bad.ulg: not a ULog file"))],
                  ignore_index=True)
    html = render_fleet_report(t, reports={"f00", "f04"})
    assert html.lstrip().lower().startswith("<!doctype html")
    att = html[html.index('id="attention"'):html.index('id="p-p.bias"')]
    assert 'href="f04/report.html"' in att and "departs from the fleet mean by +" in att
    assert "f01" in att and "did not converge" in att
    assert "bad&lt;1&gt;" in att and "bad.ulg: not a ULog file" in att and "<1>" not in html
    assert 'href="f02/report.html"' not in html  # no report, no link
    assert html.count("<img ") == 2  # one figure per parameter
    # drawn by the report's SVG plotter (no matplotlib, no PNG), the departing flight in red
    assert html.count('src="data:image/svg+xml;base64,') == 2 and "image/png" not in html
    import base64
    import re

    first = base64.b64decode(re.search(r'svg\+xml;base64,([A-Za-z0-9+/=]+)"', html).group(1)).decode()
    assert first.startswith("<svg") and "#d62728" in first and "departs &gt; 3 combined s.e." in first
    assert "AF A" in html and "AF B" in html


# --- the command line, before any cluster ----------------------------------------------------


def test_bad_batch_input_is_a_one_line_error_without_a_cluster(tmp_path):
    from typer.testing import CliRunner

    from smoothid.cli import app

    runner = CliRunner()
    _touch(tmp_path / "logs" / "f.csv", "time,p\n0,0\n")
    bad_cfg = _touch(tmp_path / "bad.toml", "[estimate]\nparameters = 3\n")
    seg_cfg = _touch(tmp_path / "seg.toml", "[[segments]]\nfile = \"logs/f.csv\"\n")
    for args, needle in ((["batch", str(tmp_path / "nope")], "nope: file or folder not found"),
                         (["batch", str(tmp_path / "logs"), "--config", str(bad_cfg)], "bad.toml"),
                         (["batch", str(tmp_path / "logs"), "--config", str(seg_cfg)], "remove [[segments]]")):
        res = runner.invoke(app, args + ["--out", str(tmp_path / "out"), "-q"])
        assert res.exit_code == 2, (args, res.exit_code, res.stderr)
        err = res.stderr.strip()
        assert "Traceback" not in res.stderr and "\n" not in err and needle in err, (args, err)
    assert not (tmp_path / "out" / "fleet.parquet").exists()
