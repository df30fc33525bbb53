"""The command line: outputs, exit codes, one-line errors without tracebacks."""

import json
import re

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from smoothid.aircraft.simulate import vsra_case
from smoothid.cli import app

runner = CliRunner()


@pytest.fixture(scope="module")
def case(tmp_path_factory):
    folder = tmp_path_factory.mktemp("case")
    sim = vsra_case(seed=1, duration=30.0)
    sim.write(folder)
    return sim, folder


def _one_line_error(result, *needles):
    assert result.exit_code == 2, (result.exit_code, result.stdout, result.stderr)
    err = result.stderr.strip()
    assert "Traceback" not in result.stderr and "Traceback" not in result.stdout
    assert err.startswith("smoothid: error:") and "\n" not in err, err
    for n in needles:
        assert n in err, (n, err)
    return err


def test_check_writes_the_documented_outputs(case, tmp_path):
    sim, folder = case
    out = tmp_path / "out"
    res = runner.invoke(app, ["check", str(folder / "flight.csv"), "--config", str(folder / "config.toml"),
                              "--out", str(out), "--quiet"])
    assert res.exit_code == 0, res.stderr
    params = json.loads((out / "parameters.json").read_text())
    assert params["converged"] is True
    assert isinstance(params["cost"], float) and isinstance(params["iterations"], int)
    assert set(params["parameters"]) == set(sim.errors)
    for v in params["parameters"].values():
        assert set(v) >= {"value", "stderr"} and v["stderr"] > 0
    sm = pd.read_csv(out / "smoothed.csv")
    assert len(sm) == len(sim.data)
    assert list(sm.columns[:10]) == ["time", "phi", "theta", "psi", "x", "y", "h", "xdot", "ydot", "hdot"]
    assert {"V", "alpha", "beta", "model.radar1_range", "corrected.phi", "model.p"} <= set(sm.columns)
    html = (out / "report.html").read_text()
    assert html.lstrip().lower().startswith("<!doctype html")
    # Inputs are never modified.
    assert pd.read_csv(folder / "flight.csv").equals(sim.data) or np.allclose(
        pd.read_csv(folder / "flight.csv").to_numpy(dtype=float), sim.data.to_numpy(dtype=float), equal_nan=True)


def test_estimate_option_overrides_the_configuration_and_not_converged_exits_3_with_the_report(case, tmp_path):
    """Which parameters, not their values, is the first point: no iteration is needed for it,
    and none allowed is the second point (exit 3, the outputs written all the same). One check
    for both: each costs a compilation of its own."""
    _, folder = case
    res = runner.invoke(app, ["check", str(folder / "flight.csv"), "--config", str(folder / "config.toml"),
                              "--estimate", "p.bias,q.bias,r.bias", "--out", str(tmp_path), "--quiet",
                              "--max-iterations", "0"])
    assert res.exit_code == 3, res.stderr
    out = json.loads((tmp_path / "parameters.json").read_text())
    assert set(out["parameters"]) == {"p.bias", "q.bias", "r.bias"} and out["converged"] is False
    assert (tmp_path / "report.html").exists()


def _csv(tmp_path, df, name="bad.csv"):
    path = tmp_path / name
    df.to_csv(path, index=False)
    return str(path)


def _good_frame(n=50):
    t = np.arange(n) * 0.05
    return pd.DataFrame({"time": t, "p": 0.0, "q": 0.0, "r": 0.0, "ax": 0.0, "ay": 0.0, "az": -9.80665,
                         "phi": 0.0, "theta": 0.0, "psi": 1.0})


def test_missing_file(tmp_path):
    _one_line_error(runner.invoke(app, ["check", str(tmp_path / "nope.csv")]), "nope.csv", "not found")


def test_missing_required_column(tmp_path):
    path = _csv(tmp_path, _good_frame().drop(columns=["az"]))
    _one_line_error(runner.invoke(app, ["check", path, "--out", str(tmp_path / "o")]), "bad.csv", "az")


def test_time_not_increasing(tmp_path):
    df = _good_frame()
    df.loc[10, "time"] = df.loc[9, "time"]
    _one_line_error(runner.invoke(app, ["check", _csv(tmp_path, df), "--out", str(tmp_path / "o")]), "time")


def test_unknown_channel(tmp_path):
    df = _good_frame()
    df["airspeed_indicated"] = 1.0
    _one_line_error(runner.invoke(app, ["check", _csv(tmp_path, df), "--out", str(tmp_path / "o")]),
                    "airspeed_indicated")


@pytest.mark.parametrize("estimate", ["foo.bias", "p.offset"])
def test_unknown_parameter(tmp_path, estimate):
    path = _csv(tmp_path, _good_frame())
    _one_line_error(runner.invoke(app, ["check", path, "--estimate", estimate, "--out", str(tmp_path / "o")]),
                    estimate.split(".")[0])


@pytest.mark.parametrize(
    "text, needle",
    [("[estimate\nparameters = 1", "cfg.toml"), ("[noise]\npp = 1.0", "pp"), ("[noise]\np = -1.0", "p"),
     ("[radars.r1]\nposition = [1.0, 2.0]", "position"), ("[bogus]\nx = 1", "bogus")],
)
def test_malformed_configuration(tmp_path, text, needle):
    cfg = tmp_path / "cfg.toml"
    cfg.write_text(text)
    path = _csv(tmp_path, _good_frame())
    _one_line_error(runner.invoke(app, ["check", path, "--config", str(cfg), "--out", str(tmp_path / "o")]), needle)


def test_too_little_data(tmp_path):
    path = _csv(tmp_path, _good_frame(5))
    _one_line_error(runner.invoke(app, ["check", path, "--out", str(tmp_path / "o")]), "bad.csv")


def test_simulate_writes_the_case(tmp_path):
    res = runner.invoke(app, ["simulate", "vsra", "--out", str(tmp_path)])
    assert res.exit_code == 0
    for name in ("flight.csv", "config.toml", "truth.json"):
        assert (tmp_path / name).exists()
    df = pd.read_csv(tmp_path / "flight.csv")
    assert len(df) == 2901 and df["time"].iloc[-1] == pytest.approx(145.0)
    assert len(df.columns) == 16  # time and the paper's 15 channels


def test_nested_strategy_from_the_command_line(case, tmp_path):
    _, folder = case
    res = runner.invoke(app, ["check", str(folder / "flight.csv"), "--config", str(folder / "config.toml"),
                              "--strategy", "nested", "--out", str(tmp_path), "--quiet"])
    assert res.exit_code == 0, res.stderr
    assert json.loads((tmp_path / "parameters.json").read_text())["converged"] is True


# ------------------------------------------------------------------------------------------
# Issue 13: piped output, one line per message, help that helps, inspect


import subprocess  # noqa: E402
import sys  # noqa: E402

from smoothid.cli import main  # noqa: E402


def _piped(capfd, *argv):
    """Run the console entry point in-process; capfd makes stdout and stderr pipes (not a tty)."""
    code = main(list(argv))
    out, err = capfd.readouterr()
    return code, out, err


def _bad_inputs(tmp_path):
    good = _good_frame()
    thetta = _csv(tmp_path, good.rename(columns={"theta": "thetta"}), "thetta.csv")
    upper = _csv(tmp_path, good.rename(columns={"time": "Time"}), "upper.csv")
    radar = _csv(tmp_path, good.assign(radar1_range=1000.0), "radar.csv")
    ok = _csv(tmp_path, good, "good.csv")
    cfg = tmp_path / "positon.toml"
    cfg.write_text("[radars.radar1]\npositon = [0.0, 0.0, 0.0]\n")
    long_message_file = _csv(tmp_path, good, "a" * 120 + ".csv")
    return [
        (["check", thetta], ["did you mean 'theta'?"]),
        (["check", upper], ["did you mean 'time'?"]),
        (["check", radar], ["add [radars.radar1] position"]),
        (["check", ok, "--config", str(cfg)], ["unknown key 'positon'", "did you mean 'position'?"]),
        (["check", ok, "--estimate", "thetta.bias"], ["did you mean 'theta.bias'?"]),
        (["check", ok, "--estimate", "p.bias", "--from", "5", "--to", "1"], ["--from"]),
        (["check", str(tmp_path / "missing.csv")], ["not found"]),
        (["check", long_message_file, "--estimate", "radar9_range.bias"], ["[radars.radar9]"]),
        (["inspect", thetta], ["did you mean 'theta'?"]),
        (["check", ok, "--method", "fastest"], ["--method", "smoothid check --help"]),
        (["check", ok, "--bogus"], ["--bogus"]),
        (["check"], ["FLIGHT"]),
        (["check", ok, "--format", "xls"], ["--format"]),
    ]


def test_every_error_is_exactly_one_line_when_piped(tmp_path, capfd):
    for argv, needles in _bad_inputs(tmp_path):
        code, out, err = _piped(capfd, *argv)
        lines = err.splitlines()
        assert code == 2, (argv, code, err)
        assert len(lines) == 1 and lines[0].startswith("smoothid: error: "), (argv, err)
        assert "Traceback" not in err + out
        for n in needles:
            assert n in lines[0], (argv, n, lines[0])


def test_piped_error_from_a_real_pipe_and_no_matplotlib(tmp_path):
    # a fresh interpreter with real pipes; it also shows that the check, the report and the
    # command line import no plotting library (only figure_png imports matplotlib)
    code = ("import sys, smoothid.check, smoothid.report.html, smoothid.cli as cli; "
            f"rc = cli.main(['check', {str(tmp_path / 'nope.csv')!r}]); "
            "print(sorted(m for m in sys.modules if m.split('.')[0] in ('matplotlib', 'bokeh'))); sys.exit(rc)")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and proc.stderr.startswith("smoothid: error: ") and "nope.csv" in proc.stderr
    assert proc.stdout.strip() == "[]"


def test_python_dash_m_smoothid_is_the_command_line(tmp_path):
    # `python -m smoothid check ...` (no __main__ module made it a traceback-free exit 1 with
    # "is a package and cannot be directly executed")
    proc = subprocess.run([sys.executable, "-m", "smoothid", "check", str(tmp_path / "nope.csv"), "-o",
                           str(tmp_path / "out")], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.startswith("smoothid: error: ") and proc.stderr.count("\n") == 1 and "nope.csv" in proc.stderr


def _two_pass_config(folder):
    """The case's configuration with the radar ranges' noise left to the check: an identification
    and then a noise estimation (two passes)."""
    path = folder / "two-pass.toml"
    text = (folder / "config.toml").read_text()
    path.write_text("\n".join(ln for ln in text.splitlines() if not ln.startswith(("radar1_range =", "radar2_range ="))))
    return path


_PASS_LINE = re.compile(r"^smoothid: pass (\d+), ([^:]+): (\d+) iterations?, final cost (\S+) \(")


def test_progress_and_warnings_are_plain_lines_when_piped(case, tmp_path, capfd):
    """Issues 20 and 22: piped, one line per pass (what it was and why, its iterations and final
    cost, as the solution's records have them), never one per iteration."""
    _, folder = case
    code, out, err = _piped(capfd, "check", str(folder / "flight.csv"), "--config", str(_two_pass_config(folder)),
                            "--out", str(tmp_path))
    assert code == 0, err
    lines = err.splitlines()
    assert lines and all(line.startswith("smoothid: ") for line in lines)
    assert not any(line.startswith("smoothid: iteration") for line in lines)
    passes = [m.groups() for m in map(_PASS_LINE.match, lines) if m]
    params = json.loads((tmp_path / "parameters.json").read_text())
    assert [p[1] for p in passes] == params["pass_labels"] == ["identification", "noise estimation"]
    assert [int(p[0]) for p in passes] == [1, 2]
    assert len([ln for ln in lines if "pass" in ln and "iteration" in ln]) == len(passes)  # one line each
    assert "maximum-likelihood" in next(ln for ln in lines if "noise estimation" in ln)  # and why it ran
    # what the second pass did: the levels left to the check, and only those, by maximum likelihood
    sources = {c: v["source"] for c, v in params["noise"].items()}
    assert sources["radar1_range"] == sources["radar2_range"] == "likelihood"
    assert sources["radar1_bearing"] == sources["phi"] == "config"
    # each pass's iterations and final cost are its stretch of the cost history (its start first)
    history, start = params["cost_history"], 0
    for _, _, iterations, cost in passes:
        start += int(iterations)
        assert cost == f"{history[start]:.6g}"
        start += 1
    assert start == len(history) and sum(int(p[2]) for p in passes) == params["iterations"]
    assert "\x1b[" not in out + err and "\u2501" not in out  # no colours, no box drawing
    # the tables are plain text, channel names whole (rich cut them to fit 80 columns)
    assert "radar1_elevation" in out and "estimate \u00b1 s.e." in out
    assert "report.html" in out.splitlines()[-1]


def test_verbose_prints_every_iteration(case, tmp_path):
    """``-v``: every iteration of the method as a line besides the pass line (CliRunner's
    streams are not terminals)."""
    _, folder = case
    res = runner.invoke(app, ["check", str(folder / "flight.csv"), "--config", str(folder / "config.toml"),
                              "--out", str(tmp_path), "--max-iterations", "3", "-v"])
    assert res.exit_code == 3, res.stderr
    history = json.loads((tmp_path / "parameters.json").read_text())["cost_history"]
    lines = res.stderr.splitlines()
    assert [ln for ln in lines if ln.startswith("smoothid: iteration ")] == [
        f"smoothid: iteration {k}: cost {c:.6g}" for k, c in enumerate(history)]
    assert [m.groups()[1:] for m in map(_PASS_LINE.match, lines) if m] == [("identification", "3",
                                                                         f"{history[-1]:.6g}")]


def test_version_and_help(capfd):
    import smoothid

    code, out, _ = _piped(capfd, "--version")
    assert code == 0 and out.strip() == f"smoothid {smoothid.__version__}"
    code, out, _ = _piped(capfd, "check", "--help")
    assert code == 0
    assert "<bool>" not in out and "--quiet" in out and "--allow-truncated" in out
    assert "<smoothing|augmented|smack|filter-error|output-error>" in out
    assert "<csv|parquet" in out and "<joint|nested>" in out
    # issue 22: the positional argument by its metavar alone, no Python type, no doubled "..."
    assert "Usage: smoothid check [OPTIONS] [FLIGHT...]\n" in out and "\n  FLIGHT...  Flight record(s)" in out
    assert "list[" not in out and "<str>" not in out and "...]..." not in out
    assert "-v, --verbose" in out
    for command, usage in (("identify", "MODEL [DATA...]"), ("batch", "INPUTS..."), ("inspect", "FLIGHT")):
        code, out, _ = _piped(capfd, command, "--help")
        assert code == 0 and f"Usage: smoothid {command} [OPTIONS] {usage}\n" in out, out
        assert "list[" not in out and "<str>" not in out
    code, out, _ = _piped(capfd, "demo", "--help")
    assert code == 0 and "--quiet" in out


def test_inspect_lists_channels_and_parameters(case, capfd):
    sim, folder = case
    code, out, err = _piped(capfd, "inspect", str(folder / "flight.csv"), "--config", str(folder / "config.toml"),
                            "--json")
    assert code == 0, err
    info = json.loads(out)
    chans = {c["channel"]: c for c in info["channels"]}
    assert set(chans) == set(sim.data.columns) - {"time"}
    assert chans["p"]["rate_hz"] == pytest.approx(20.0) and chans["p"]["unit"] == "rad/s"
    assert chans["radar1_range"]["used"] == len(sim.data) and chans["radar1_range"]["gaps"] == 0
    params = {p["name"]: p for p in info["parameters"]}
    for name in sim.errors:  # the configuration's [estimate] list
        assert params[name]["estimated"], name
    assert not params["theta.scale"]["estimated"] and "theta.bias" in params
    assert info["time_span"] == pytest.approx([0.0, 30.0])
    code, out, _ = _piped(capfd, "inspect", str(folder / "flight.csv"), "--config", str(folder / "config.toml"))
    assert code == 0 and "Parameters one may estimate" in out and "phi.scale" in out


# ------------------------------------------------------------------------------------------
# Issue 22: the gap refusal's advice runs


_ADVISED = re.compile(r'\[\[segments\]\] file = "([^"]+)", from = ([-\d.]+), to = ([-\d.]+)')


def test_following_the_gap_advice_runs(case, tmp_path):
    """The shape of the shared VTOL ground log: one sample, a gap, then the record. The refusal
    advises the stretch after the gap (not the lone first sample: "too little data: 1 samples"),
    says the sample is left out, and the advised [[segments]] entry, followed to the letter,
    checks every sample after the gap."""
    sim, folder = case
    data = pd.read_csv(folder / "flight.csv")
    lone = data.iloc[[0]].assign(time=data["time"].iloc[0] - 0.5)  # 0.5 s before: a gap of many intervals
    gapped = tmp_path / "gapped.csv"
    pd.concat([lone, data]).to_csv(gapped, index=False)
    res = runner.invoke(app, ["check", str(gapped), "--config", str(folder / "config.toml"), "--out",
                              str(tmp_path / "refused")])
    err = _one_line_error(res, "gap in the IMU time base", "left out, too short to identify", "(1 sample, fewer")
    advised = _ADVISED.findall(err)
    assert len(advised) == 1 and advised[0][0] == "gapped.csv", err
    _, lo, hi = advised[0]
    assert f"--from {lo} --to {hi}" in err
    t = pd.read_csv(gapped)["time"].to_numpy()
    assert ((t >= float(lo)) & (t <= float(hi))).sum() == len(data)  # the whole stretch, its edges kept
    config = tmp_path / "advised.toml"
    config.write_text((folder / "config.toml").read_text() + f'\n[[segments]]\nfile = "gapped.csv"\nfrom = {lo}\n'
                      f"to = {hi}\n")
    out = tmp_path / "out"
    res = runner.invoke(app, ["check", "--config", str(config), "--out", str(out), "--quiet"])
    assert res.exit_code == 0, res.stderr
    params = json.loads((out / "parameters.json").read_text())
    assert params["converged"] and len(pd.read_csv(out / "smoothed.csv")) == len(data)
