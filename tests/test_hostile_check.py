"""Hostile input (issue 10) where a check runs: one output set, unidentifiable parameters,
numerical failures and input faults. Short records and module-scoped results."""

import errno
import json
import math
import os
import re
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from smoothid.check import check
from smoothid.cli import app

runner = CliRunner()
G = 9.80665


def _static(n=400, dt=0.05, seed=0):
    """20 s at rest, level, heading 1 rad, attitudes only: nothing measures a velocity or a
    position, so the accelerometer biases change no output and are not identifiable. (Another
    ``seed`` is another record of the same shapes: two segments of one check must not be the
    same samples, tests/test_hostile3.py.)"""
    t = np.arange(n) * dt
    rng = np.random.default_rng(seed)
    e = rng.standard_normal((n, 3)) * 1e-3
    return pd.DataFrame({"time": t, "p": 1e-3 * rng.standard_normal(n), "q": 1e-3 * rng.standard_normal(n),
                         "r": 1e-3 * rng.standard_normal(n), "ax": 0.0, "ay": 0.0, "az": -G,
                         "phi": e[:, 0], "theta": e[:, 1], "psi": 1.0 + e[:, 2]})


ESTIMATE = "p.bias,q.bias,r.bias,ax.bias,az.bias"


@pytest.fixture(scope="module")
def static_result():
    return check(_static(), estimate=ESTIMATE)


# --- identifiability ------------------------------------------------------------------------


def test_parameters_not_identifiable_have_no_standard_error(static_result, tmp_path):
    res = static_result
    p = res.parameters.set_index("name")
    assert res.converged, res.engine.message  # the others are still identified
    for name in ("ax.bias", "az.bias"):
        assert not p.loc[name, "identifiable"], name
        assert math.isnan(p.loc[name, "stderr"]) and math.isnan(p.loc[name, "display_stderr"]), name
    for name in ("p.bias", "q.bias", "r.bias"):  # the attitudes fix the gyro biases
        assert p.loc[name, "identifiable"] and 0 < p.loc[name, "stderr"] < 1e-3, name
    js = res.to_json()["parameters"]
    assert js["az.bias"]["stderr"] is None and js["az.bias"]["identifiable"] is False
    assert js["az.bias"]["display"]["stderr"] is None
    assert js["p.bias"]["identifiable"] is True and js["p.bias"]["stderr"] > 0
    assert any("not identifiable" in w for w in res.warnings)


def test_not_identifiable_is_said_in_the_tables(static_result, tmp_path):
    from smoothid.report.html import _parameters

    html = _parameters(static_result)
    row = next(line for line in html.splitlines() if "az.bias" in line)
    assert "not identifiable" in row and "\u00b1" not in row, row
    assert "\u00b1" in next(line for line in html.splitlines() if "p.bias" in line)
    text = static_result.engine.summary()
    assert "(not identifiable)" in next(x for x in text.splitlines() if "az.bias" in x)


def test_the_singular_direction_is_not_hidden_by_the_pseudo_inverse():
    from smoothid.engine.uncertainty import parameter_statistics

    H = np.array([[1.0, 1.0, 0.0], [1.0, 1.0, 0.0], [0.0, 0.0, 4.0]])  # b1 and b2 enter only as b1 + b2
    st = parameter_statistics(H, np.ones(3), ["b1", "b2", "c"])
    assert list(st.identifiable) == [False, False, True]
    assert np.isnan(st.stderr[:2]).all() and st.stderr[2] == pytest.approx(0.5)
    zero = parameter_statistics(np.diag([0.0, 4.0]), np.ones(2), ["a", "c"])  # no curvature in a
    assert list(zero.identifiable) == [False, True] and np.isnan(zero.stderr[0])


# --- one output set -------------------------------------------------------------------------


def _snapshot(out: Path) -> dict:
    return {p.name: p.read_bytes() for p in sorted(out.iterdir())}


@pytest.fixture
def written(static_result, tmp_path):
    """An earlier run's set (without the report, which takes long to draw)."""
    from smoothid.report.outputs import write_outputs

    out = tmp_path / "out"
    write_outputs(static_result, out, report=False)
    return out


def test_outputs_are_one_set_with_a_status(static_result, tmp_path):
    from smoothid.report.outputs import write_outputs

    out = tmp_path / "out"
    write_outputs(static_result, out, report=True)
    assert sorted(p.name for p in out.iterdir()) == ["parameters.json", "report.html", "smoothed.csv", "status.json"]
    status = json.loads((out / "status.json").read_text())
    assert status["status"] == "ok" and status["exit_code"] == 0
    json.loads((out / "parameters.json").read_text(), parse_constant=pytest.fail)  # strict JSON: no NaN


@pytest.mark.parametrize("fault", [OSError(errno.ENOSPC, "No space left on device"), KeyboardInterrupt()],
                         ids=["disk-full", "interrupted"])
def test_a_fault_between_two_files_leaves_the_old_set(static_result, written, monkeypatch, fault):
    """The second file to reach the disk fails: the folder must hold the old set, whole."""
    from smoothid.report.outputs import write_outputs

    before = _snapshot(written)
    calls = []
    real = os.fsync

    def failing_fsync(fd):
        calls.append(fd)
        if len(calls) == 2:
            raise fault
        return real(fd)

    monkeypatch.setattr(os, "fsync", failing_fsync)
    newer = replace(static_result, method="a later run")  # its parameters.json differs
    with pytest.raises(type(fault)):
        write_outputs(newer, written, report=False)  # parameters.json reaches the disk, smoothed.csv fails
    monkeypatch.undo()
    assert _snapshot(written) == before
    assert not [p for p in written.parent.iterdir() if p.name.startswith(".out.")]  # no half-written folder left
    write_outputs(newer, written, report=False)  # and the next run replaces the whole set
    assert json.loads((written / "parameters.json").read_text())["method"] == "a later run"


# --- numerical failure ----------------------------------------------------------------------


def test_a_numerical_breakdown_is_exit_3_with_the_report(tmp_path, monkeypatch):
    import smoothid.check.pipeline as pipeline

    def broken(*a, **k):
        raise np.linalg.LinAlgError("Eigenvalues did not converge")

    monkeypatch.setattr(pipeline, "solve_segments", broken)
    path = tmp_path / "flight.csv"
    _static().to_csv(path, index=False)  # the shapes of static_result: its kernels are compiled
    out = tmp_path / "out"
    res = runner.invoke(app, ["check", str(path), "--out", str(out), "--quiet"])
    assert res.exit_code == 3, (res.stdout, res.stderr)
    assert "Traceback" not in res.stderr and "LinAlgError: Eigenvalues did not converge" in res.stderr
    params = json.loads((out / "parameters.json").read_text())
    assert params["status"] == "numerical_failure" and params["converged"] is False
    assert all(v["stderr"] is None for v in params["parameters"].values())
    assert json.loads((out / "status.json").read_text())["status"] == "numerical_failure"
    html = (out / "report.html").read_text()
    assert "NOT converged" in html and "Eigenvalues did not converge" in html


# --- faults in the inputs --------------------------------------------------------------------


@pytest.fixture(scope="module")
def faulty(static_result):
    """The record of ``static_result`` (so its compiled kernels serve) with a 0.5 rad/s
    one-sample spike in q at t = 10 s and the yaw gyro's bias jumping by 0.02 rad/s at 14 s.
    (The simulated VSRA flights, clean and with the same faults, are measured in
    docs/reliability.md.)"""
    d = _static()
    d.loc[d.time == 10.0, "q"] += 0.5
    d.loc[d.time >= 14.0, "r"] += 0.02
    return check(d, estimate=ESTIMATE)


def test_input_faults_are_named_with_their_times(faulty):
    c = faulty.consistency.set_index("channel")
    assert set(c.index[c.role == "input"]) == {"p", "q", "r", "ax", "ay", "az"}
    assert not c.loc["q", "consistent"] and not c.loc["r", "consistent"]
    q = c.loc["q", "faults"]
    assert any(f["kind"] == "spike" and f["source"] == "input" and f["time"] == pytest.approx(10.0) for f in q), q
    r = c.loc["r", "faults"]
    assert any(f["kind"] in ("outlier", "step") and 12.0 <= f["time"] <= 16.0 for f in r), r
    for ch in ("p", "ax", "ay", "az"):  # no false alarm on the healthy sensors
        assert c.loc[ch, "consistent"], (ch, c.loc[ch, "detail"])
    assert any(w.startswith("input q") and "t = 10 s" in w for w in faulty.warnings), faulty.warnings
    js = faulty.to_json()["consistency"]
    assert js["q"]["role"] == "input" and js["q"]["faults"] and js["phi"]["role"] == "output"
    assert faulty.to_json()["consistent"] is False


def test_input_faults_are_marked_in_the_report(faulty):
    from smoothid.report.html import _fault_list, _input_faults

    # page one: how many, in which inputs, the worst; the appendix: every fault (issue 22)
    html = _input_faults(faulty, ("faults", "F"))
    assert html and "input fault" in html and "q (" in html and 'href="#faults"' in html
    table = _fault_list(faulty)
    assert "Pitch rate q" in table and "raw samples" in table and ">10.00<" in table


def test_input_faults_reach_the_verdict_of_the_report_and_summary(faulty):
    """Merged with issue 9's verdict: the banner is not "CONSISTENT" while an input has faults,
    names them, counts output channels only; the faults table follows the verdict."""
    from smoothid.report.html import render_report

    html = render_report(faulty)
    banner = html[html.index('<div class="banner'):]
    banner = banner[: banner.index("</div>")]
    n_out = int((faulty.consistency.role == "output").sum())
    assert "NOT CONSISTENT" in banner and "Inputs with faults: q, r" in banner, banner
    assert f"All {n_out} checked output channels" in banner or f"of {n_out} checked output channels" in banner, banner
    assert "<h3>Input faults</h3>" in html
    head = faulty.summary().splitlines()[0]
    assert head.startswith("NOT CONSISTENT") and f"of {n_out} output channels" in head and "q, r" in head, head


def test_a_gyro_failing_at_the_end_of_the_flight_is_flagged(static_result):
    """The issue's real flight ended in a 49 rad/s roll-gyro spike and passed with no warning:
    nothing comes after it, so neither the smoothing nor a spike test can see it return."""
    d = _static()
    d.loc[d.index[-5:], "p"] = 49.0
    res = check(d, estimate=ESTIMATE)
    p = res.consistency.set_index("channel").loc["p"]
    assert not p["consistent"] and any(f["time"] == pytest.approx(19.75) for f in p["faults"]), p["faults"]
    assert any(w.startswith("input p") and "19.75" in w for w in res.warnings), res.warnings
    assert res.to_json()["consistent"] is False


# --- a check of several segments (issue 11) meets the same contract ------------------------


def _two_csv(tmp_path, second: pd.DataFrame) -> tuple[str, str]:
    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    _static().to_csv(a, index=False)
    second.to_csv(b, index=False)
    return str(a), str(b)


def test_a_gap_in_one_segment_is_refused_naming_that_file(tmp_path):
    """Every segment's record goes through the input contract: a 5.05 s hole in the second
    record (rows 9.95 s to 15 s, 101 intervals of 50 ms) is exit 2, one line naming that file
    and the split that avoids it; status.json says the run failed."""
    from smoothid.check.problem import build_problem  # noqa: F401 (the split below must build)
    from smoothid.io import config_from_dict, read_record
    from smoothid.io.plausibility import check_record

    d = _static()
    a, b = _two_csv(tmp_path, d[~((d.time > 9.96) & (d.time < 14.99))])
    out = tmp_path / "out"
    res = runner.invoke(app, ["check", a, b, "--estimate", ESTIMATE, "--out", str(out), "--quiet"])
    assert res.exit_code == 2, (res.stdout, res.stderr)
    err = res.stderr.strip()
    assert "Traceback" not in res.stderr and err.startswith("smoothid: error:") and "\n" not in err, err
    assert err.startswith(f"smoothid: error: {b}: gap in the IMU time base") and a not in err, err
    for words in ("of 5.05 s at 9.95 s", "t = 9.95 s to 15 s", '[[segments]] file = "b.csv", from = 0, to = 9.951',
                  '[[segments]] file = "b.csv", from = 15, to = 19.951'):  # 9.95 would drop 199 * 0.05 s
        assert words in err, (words, err)
    status = json.loads((out / "status.json").read_text())
    assert status["status"] == "failed" and status["exit_code"] == 2 and "gap" in status["message"]
    assert a in status["source"] and b in status["source"]
    # the advice works: each advised segment meets the contract, and together they hold every sample
    cfg = config_from_dict({})
    kept = 0
    for lo, hi in re.findall(r'file = "b.csv", from = ([\d.]+), to = ([\d.]+)', err):
        rec = read_record(b, cfg, t_from=float(lo), t_to=float(hi))
        check_record(rec, cfg)
        kept += len(rec)
    assert kept == len(read_record(b, cfg))


def test_a_gap_in_a_configured_segment_is_refused_naming_its_file(tmp_path):
    d = _static()
    _a, b = _two_csv(tmp_path, d[~((d.time > 9.96) & (d.time < 14.99))])
    cfg = tmp_path / "segments.toml"
    cfg.write_text('[[segments]]\nfile = "a.csv"\n\n[[segments]]\nfile = "b.csv"\nfrom = 2.0\n')
    res = runner.invoke(app, ["check", "--config", str(cfg), "--out", str(tmp_path / "out"), "--quiet"])
    assert res.exit_code == 2, (res.stdout, res.stderr)
    assert f"{tmp_path / 'b.csv'}: gap in the IMU time base" in res.stderr and "[[segments]]" in res.stderr


def test_the_memory_guard_counts_every_segment(tmp_path):
    """Two records of 400 samples: the guard judges the 800 together (each segment's sweep is
    kept until the shared step), at a limit where one alone would fit."""
    from smoothid.check import CheckOptions
    from smoothid.check.memory import MEMORY_MARGIN, guard_memory, peak_bytes
    from smoothid.errors import InputError

    a, b = _two_csv(tmp_path, _static(seed=1))
    limit = peak_bytes(600, 9, 3, 5) / MEMORY_MARGIN  # between one record and two
    guard_memory("one", 400, 9, 3, 5, 20.0, limit=limit)  # one alone fits
    with pytest.raises(InputError, match=r"2 segments \(a\.csv, b\.csv\): a check of 800 samples needs"):
        check([a, b], estimate=ESTIMATE, options=CheckOptions(memory_limit=limit))


def test_a_numerical_breakdown_of_segments_is_exit_3_with_status(tmp_path, monkeypatch):
    """The segmented identification breaking down is handled like a single record's: exit 3,
    every segment NUMERICAL_FAILURE, parameters.json, status.json and the report written."""
    import smoothid.check.pipeline as pipeline

    def broken(*a, **k):
        raise np.linalg.LinAlgError("Eigenvalues did not converge")

    monkeypatch.setattr(pipeline, "solve_segments", broken)
    a, b = _two_csv(tmp_path, _static(seed=1))
    out = tmp_path / "out"
    res = runner.invoke(app, ["check", a, b, "--estimate", ESTIMATE, "--out", str(out), "--quiet"])
    assert res.exit_code == 3, (res.stdout, res.stderr)
    assert "Traceback" not in res.stderr and "LinAlgError: Eigenvalues did not converge" in res.stderr
    params = json.loads((out / "parameters.json").read_text(), parse_constant=pytest.fail)
    assert params["status"] == "numerical_failure" and params["converged"] is False
    assert len(params["segments"]) == 2 and all(v["stderr"] is None for v in params["parameters"].values())
    status = json.loads((out / "status.json").read_text())
    assert status["status"] == "numerical_failure" and status["exit_code"] == 3 and status["sources"] == [a, b]
    html = (out / "report.html").read_text()
    assert "NOT converged" in html and "Eigenvalues did not converge" in html


def test_segments_judge_each_ones_inputs_and_flag_the_unidentifiable(static_result):
    """Two records at rest, a 0.5 rad/s one-sample q spike at 10 s in the second: its q is
    inconsistent, the first segment's inputs are not, and the segmented result is not
    consistent. Nothing measures a velocity: ax.bias and az.bias stay unidentifiable in the
    shared estimates (no standard error), the gyro biases do not."""
    from smoothid.report.html import render_report

    d = _static(seed=1)
    d.loc[d.time == 10.0, "q"] += 0.5
    res = check([_static(), d], estimate=ESTIMATE)
    assert len(res.segments) == 2 and res.converged, res.engine.message
    first, second = (s.consistency.set_index("channel") for s in res.segments)
    assert first.loc[first.role == "input", "consistent"].all(), first.loc[first.role == "input", "detail"]
    assert not second.loc["q", "consistent"]
    assert any(f["kind"] == "spike" and f["time"] == pytest.approx(10.0) for f in second.loc["q", "faults"])
    assert res.consistent is False and res.to_json()["consistent"] is False
    p = res.parameters
    assert not p.loc["ax.bias", "identifiable"] and not p.loc["az.bias", "identifiable"]
    assert p.loc["p.bias", "identifiable"] and 0 < p.loc["p.bias", "stderr"] < 1e-3
    js = res.to_json()["parameters"]
    assert js["az.bias"]["stderr"] is None and js["az.bias"]["identifiable"] is False
    html = render_report(res)
    banner = html[html.index('<div class="banner'):]
    assert "Inputs with faults: q (segment 2)" in banner[: banner.index("</div>")]
    assert "<h3>Input faults</h3>" in html


def test_a_batch_flight_that_failed_before_gets_its_new_set(static_result, tmp_path):
    """A fleet batch flight's folder holds the error.json of an earlier failure: the new set is
    swapped in over it (error.json goes with the old set), and a user's file is still refused."""
    from smoothid.batch.store import stored_state, write_flight, write_flight_error
    from smoothid.report.outputs import OutputDirError, check_output_dir

    folder = tmp_path / "fleet" / "f1"
    folder.mkdir(parents=True)
    write_flight_error(folder, "f1.csv: empty file", "f1.csv")
    write_flight(static_result, folder)
    assert sorted(p.name for p in folder.iterdir()) == ["parameters.json", "report.html", "smoothed.csv",
                                                         "status.json"]
    src = tmp_path / "f1.csv"
    src.write_text("older than the outputs\n")
    os.utime(src, ns=(1, 1))
    assert stored_state(folder, src).state == "done"
    (folder / "notes.txt").write_text("mine")
    with pytest.raises(OutputDirError, match="notes.txt"):
        check_output_dir(folder)


def test_out_may_not_hold_a_segments_record(tmp_path):
    """--out is checked against every record of a check in segments, [[segments]] files too
    (relative to the configuration), before anything is read."""
    out = tmp_path / "out"
    out.mkdir()
    _static().to_csv(out / "smoothed.csv", index=False)  # an input named like an output
    a = tmp_path / "a.csv"
    _static().to_csv(a, index=False)
    cfg = tmp_path / "segments.toml"
    cfg.write_text('[[segments]]\nfile = "a.csv"\n\n[[segments]]\nfile = "out/smoothed.csv"\n')
    for args in ([str(a), str(out / "smoothed.csv")], ["--config", str(cfg)]):
        res = runner.invoke(app, ["check", *args, "--out", str(out), "--quiet"])
        assert res.exit_code == 2, (res.stdout, res.stderr)
        assert "contains the input" in res.stderr and "smoothed.csv" in res.stderr, res.stderr
    assert sorted(p.name for p in out.iterdir()) == ["smoothed.csv"]  # not even a status.json


def _cli_with(result, monkeypatch, tmp_path, *args):
    """``smoothid check flight.csv ARGS`` whose identification is ``result`` (compiled once by
    the fixtures): the command line's own handling of what the check returns."""
    import sys

    monkeypatch.setattr(sys.modules["smoothid.check"], "check", lambda *a, **k: result)
    path = tmp_path / "flight.csv"
    _static().to_csv(path, index=False)
    return runner.invoke(app, ["check", str(path), "--out", str(tmp_path / "out"), "--quiet", *args])


def test_fail_on_inconsistent_exits_4_and_names_the_channels(faulty, static_result, monkeypatch, tmp_path):
    """Issue 22: a script can tell an inconsistent verdict from a consistent one."""
    assert faulty.converged and faulty.consistent is False and static_result.consistent is not False
    plain = _cli_with(faulty, monkeypatch, tmp_path)
    assert plain.exit_code == 0, plain.stderr  # without the option: the outputs are the answer
    res = _cli_with(faulty, monkeypatch, tmp_path, "--fail-on-inconsistent")
    assert res.exit_code == 4, (res.stdout, res.stderr)
    assert "not consistent: " in res.stderr and "q" in res.stderr and "Traceback" not in res.stderr
    assert (tmp_path / "out" / "parameters.json").is_file()
    ok = _cli_with(static_result, monkeypatch, tmp_path, "--fail-on-inconsistent")
    assert ok.exit_code == 0, ok.stderr


def test_a_truth_file_nobody_named_never_stops_a_check(static_result, monkeypatch, tmp_path):
    """Issue 22: a truth.json beside the CSV that smoothid simulate did not write is ignored with
    a warning; named with --truth, it is refused in one line (exit 2)."""
    (tmp_path / "truth.json").write_text('{"something": "else"}')
    res = _cli_with(static_result, monkeypatch, tmp_path)
    assert res.exit_code == 0, res.stderr
    named = _cli_with(static_result, monkeypatch, tmp_path, "--truth", str(tmp_path / "truth.json"))
    assert named.exit_code == 2 and "not a truth.json of smoothid simulate" in named.stderr
    assert "Traceback" not in named.stderr


def test_a_bias_beyond_any_sensor_s_is_not_an_estimate(static_result):
    """A bias past 20 deg/s or 2 g is marked not identifiable with a warning naming it (a static
    ground log without GNSS gave ay.bias = -108 m/s^2 at 20 'standard errors'); one inside
    the range is left alone."""
    import math

    from smoothid.check.assemble import with_plausible_biases

    t = static_result.parameters.copy()
    t.loc["p.bias", ["value", "display_value"]] = [math.radians(30.0), 30.0]
    out, warnings = with_plausible_biases(t)
    assert not out.loc["p.bias", "identifiable"] and math.isnan(out.loc["p.bias", "stderr"])
    assert len(warnings) == 1 and warnings[0].startswith("p.bias = 30 deg/s is beyond any sensor's bias (20 deg/s)")
    assert out.loc["q.bias", "identifiable"] == t.loc["q.bias", "identifiable"]
    assert out.loc["q.bias", "stderr"] == t.loc["q.bias", "stderr"]


def test_a_delay_the_record_cannot_time_is_not_an_estimate(static_result):
    """Issue 20: a delay beyond max_delay (the shared 6.3 s ground record gave 6,315 ms) or with
    a standard error above a tenth of it (the same record, re-centred: -42 +- 265 ms) is not
    identifiable, with a warning naming it; a well-timed one (the octorotor's GNSS, 233 +- 5 ms)
    is left alone."""
    import math

    from smoothid.check.assemble import with_bounded_delays

    base = static_result.parameters.iloc[:1].copy()
    rows = {"far.delay": (6.315, 0.429), "loose.delay": (-0.042, 0.265), "timed.delay": (0.233, 0.005)}
    t = pd.concat([base.rename(index={base.index[0]: n}).assign(value=v, stderr=s, identifiable=True)
                   for n, (v, s) in rows.items()])
    out, warnings = with_bounded_delays(t, max_delay=1.0)
    assert list(out["identifiable"]) == [False, False, True]
    assert math.isnan(out.loc["far.delay", "stderr"]) and out.loc["timed.delay", "stderr"] == 0.005
    assert len(warnings) == 2 and "beyond the 1000 ms" in warnings[0] and "far.delay" in warnings[0]
    assert "standard error (265 ms) above 10% of max_delay" in warnings[1]
    # Both rules follow the configured bound: 10 s allows all three.
    wide, none = with_bounded_delays(t, max_delay=10.0)
    assert list(wide["identifiable"]) == [True, True, True] and not none


def test_a_delay_driven_by_a_noisy_input_is_not_an_estimate(static_result):
    """Issue 20: a velocity's delay term is driven by the measured specific force; where that
    is mostly noise (a vibrating or point-sampled IMU: the PX4 crash log's reliability 0-0.19,
    its delay 1.5 +- 0.9 ms against a cross-correlation of 182 ms) the delay is not identifiable
    with the reason; a clean input (reliability near 1) leaves it alone. The reliability ratio
    is 1 - noise variance / variance, pooled over the inputs: unit sines under white noise of
    0.1 and of 3."""
    import math
    from types import SimpleNamespace

    from smoothid.check.assemble import delay_regressors, input_reliability, with_bounded_delays

    t = np.arange(4000) * 0.01
    rng = np.random.default_rng(5)
    sine = np.sin(2 * np.pi * 0.3 * t)
    record = SimpleNamespace(channels=pd.DataFrame({"ax": sine + 0.1 * rng.normal(size=t.size),
                                                    "ay": sine + 3.0 * rng.normal(size=t.size)}))
    clean = input_reliability([record], ("ax",))
    pooled = input_reliability([record], ("ax", "ay", "az"))  # az absent: left out
    assert clean == pytest.approx(1 - 0.01 / 0.51, abs=0.02)
    assert pooled == pytest.approx(max(0.0, 1 - 9.01 / (1.0 + 9.01)), abs=0.05)
    assert input_reliability([record], ("p",)) is None
    spec = SimpleNamespace(delays=(("gnss", ("x", "vn")), ("baro", ("h_baro",)), ("attitude", ("phi",))))
    assert delay_regressors(spec) == {"gnss.delay": ("ax", "ay", "az"), "attitude.delay": ("p", "q", "r")}

    base = static_result.parameters.iloc[:1].copy()
    t2 = base.rename(index={base.index[0]: "gnss.delay"}).assign(value=0.0015, stderr=0.0009, identifiable=True)
    out, warnings = with_bounded_delays(t2, max_delay=1.0, attenuated={"gnss.delay": (0.12, ("ax", "ay", "az"))})
    assert not out.loc["gnss.delay", "identifiable"] and math.isnan(out.loc["gnss.delay", "stderr"])
    assert len(warnings) == 1 and "driven by the measured ax, ay, az" in warnings[0]
    assert "only 12% is signal" in warnings[0]
    kept, none = with_bounded_delays(t2, max_delay=1.0)
    assert kept.loc["gnss.delay", "identifiable"] and not none
