"""The command line: outputs, exit codes, one-line errors without tracebacks."""

import json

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


def test_estimate_option_overrides_the_configuration(case, tmp_path):
    _, folder = case
    res = runner.invoke(app, ["check", str(folder / "flight.csv"), "--config", str(folder / "config.toml"),
                              "--estimate", "p.bias,q.bias,r.bias", "--out", str(tmp_path), "--quiet"])
    assert res.exit_code == 0, res.stderr
    assert set(json.loads((tmp_path / "parameters.json").read_text())["parameters"]) == {"p.bias", "q.bias", "r.bias"}


def test_not_converged_exits_3_and_still_writes_the_report(case, tmp_path):
    _, folder = case
    res = runner.invoke(app, ["check", str(folder / "flight.csv"), "--config", str(folder / "config.toml"),
                              "--out", str(tmp_path), "--max-iterations", "0", "--quiet"])
    assert res.exit_code == 3, res.stderr
    assert (tmp_path / "report.html").exists()
    assert json.loads((tmp_path / "parameters.json").read_text())["converged"] is False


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
