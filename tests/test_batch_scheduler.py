"""``smoothid batch --scheduler`` on a Dask scheduler and two workers started as separate processes
(``dask scheduler``, ``dask worker`` on 127.0.0.1): every good flight's fleet rows equal a lone
check of it, the corrupt flight is one error row with its message, a rerun runs nothing."""

import json
import math
import time

import pandas as pd
import pytest
from batch_cluster import BIN, ProcessCluster, jax_cache, write_fleet_inputs
from typer.testing import CliRunner

import smoothid
from smoothid.cli import app

runner = CliRunner()
SEEDS = (1, 2)


@pytest.fixture(scope="module")
def fleet(tmp_path_factory):
    assert (BIN / "dask").is_file(), "the dask command must be in the project's environment (dask[distributed])"
    start = time.perf_counter()
    folder = tmp_path_factory.mktemp("fleet")
    config = write_fleet_inputs(folder, SEEDS, corrupt=True)
    out = folder / "out"
    with ProcessCluster(folder, jax_cache(tmp_path_factory)) as cluster:
        args = ["batch", str(folder / "flights"), "--config", str(config), "--out", str(out),
                "--scheduler", cluster.address, "--workers", "2", "-q"]
        t0 = time.perf_counter()
        first = runner.invoke(app, args)
        t1 = time.perf_counter()
        table = pd.read_parquet(out / "fleet.parquet")
        html = (out / "fleet.html").read_text()
        mtimes = {p: p.stat().st_mtime_ns for p in out.rglob("*") if p.is_file()}
        again = runner.invoke(app, args[:-1])  # not quiet: the summary line says what ran
        table_again = pd.read_parquet(out / "fleet.parquet")
        forced = runner.invoke(app, ["batch", str(folder / "flights" / "corrupt.ulg"), "--out", str(out),
                                     "--scheduler", cluster.address, "--force", "-q"])
        logs = cluster.logs()
    print(f"batch {t1 - t0:.1f} s, setup {t0 - start:.1f} s")
    return dict(folder=folder, config=config, out=out, first=first, again=again, forced=forced, mtimes=mtimes,
                logs=logs, table=table, table_again=table_again, html=html)


def test_batch_exit_code_and_per_flight_outputs(fleet):
    res = fleet["first"]
    # one flight failed: the batch still finishes, writes everything, and says so by exit code 3
    assert res.exit_code == 3, (res.exit_code, res.stderr, fleet["logs"])
    assert "Traceback" not in res.stderr
    out = fleet["out"]
    for s in SEEDS:
        for name in ("parameters.json", "smoothed.csv", "report.html"):
            assert (out / f"f{s}" / "flight" / name).is_file(), (s, name)
    for name in ("fleet.parquet", "fleet.csv", "fleet.html"):
        assert (out / name).is_file()
    # each flight's report says which command made it, and which flight of the batch it is
    command = json.loads((out / "f1" / "flight" / "parameters.json").read_text())["command"]
    # (CliRunner names the program "root"; the installed command says "smoothid")
    assert command.split()[1] == "batch" and "--scheduler" in command, command
    assert command.endswith("(flight f1/flight)"), command


def test_each_good_flight_row_equals_a_lone_check(fleet):
    table = fleet["table"]
    for s in SEEDS:
        lone = smoothid.check(fleet["folder"] / "flights" / f"f{s}" / "flight.csv", fleet["config"]).to_json()
        rows = table[table["flight"] == f"f{s}/flight"].set_index("parameter")
        assert list(rows.index) == list(lone["parameters"]), s  # same parameters, in Table 1 order
        assert set(rows["status"]) == {"ok"} and bool(rows["converged"].all()) is lone["converged"] is True
        for name, p in lone["parameters"].items():
            r = rows.loc[name]
            # Same code, same data, other process: equal to rounding, far below a standard error.
            assert math.isclose(r["value"], p["value"], rel_tol=1e-9, abs_tol=1e-9 * p["stderr"]), (s, name)
            assert math.isclose(r["stderr"], p["stderr"], rel_tol=1e-7), (s, name)
            assert r["unit"] == p["unit"] and r["display_unit"] == p["display"]["unit"]
        assert rows["error"].isna().all()
        # the per-channel verdict of the same check, on every row of the flight
        assert lone["consistency"], s  # a simulated flight with radar and attitudes has a verdict
        for ch, v in lone["consistency"].items():
            assert (rows[f"consistent.{ch}"] == v["consistent"]).all(), (s, ch)
        assert (rows["consistent"] == lone["consistent"]).all(), s


def test_the_corrupt_flight_is_one_error_row_with_its_message(fleet):
    table = fleet["table"]
    bad = table[table["flight"] == "corrupt"]
    assert len(bad) == 1
    row = bad.iloc[0]
    assert row["status"] == "error" and not row["converged"] and pd.isna(row["parameter"])
    assert "corrupt.ulg" in row["error"] and "ULog" in row["error"] and "\n" not in row["error"]
    err = json.loads((fleet["out"] / "corrupt" / "error.json").read_text())
    assert err["error"] == row["error"]
    csv = pd.read_csv(fleet["out"] / "fleet.csv")
    assert csv.loc[csv["flight"] == "corrupt", "status"].tolist() == ["error"]
    html = fleet["html"]
    assert "corrupt" in html and 'href="f1/flight/report.html"' in html


def test_a_rerun_runs_nothing(fleet):
    res = fleet["again"]
    assert res.exit_code == 3, res.stderr
    assert "(0 checked, 3 kept)" in res.stdout, res.stdout
    # the fleet files are rebuilt from the kept outputs, the same table
    pd.testing.assert_frame_equal(fleet["table_again"], fleet["table"])
    for p, t in fleet["mtimes"].items():
        if p.parent != fleet["out"] and p.parent.name != "corrupt":  # flights' outputs untouched
            assert p.stat().st_mtime_ns == t, p


def test_force_runs_a_kept_flight_again(fleet):
    # the forced batch had one input: its fleet files describe that flight alone
    assert pd.read_parquet(fleet["out"] / "fleet.parquet")["flight"].tolist() == ["corrupt"]
    assert fleet["forced"].exit_code == 3, fleet["forced"].stderr
    err = fleet["out"] / "corrupt" / "error.json"
    assert err.stat().st_mtime_ns > fleet["mtimes"][err]


def test_unreachable_scheduler_is_a_one_line_error(tmp_path, fleet, monkeypatch):
    monkeypatch.setattr("smoothid.batch.run.CONNECT_TIMEOUT", 2.0)
    res = runner.invoke(app, ["batch", str(fleet["folder"] / "flights"), "--out", str(tmp_path),
                              "--scheduler", "tcp://127.0.0.1:9", "-q"])
    assert res.exit_code == 2, (res.exit_code, res.stderr)
    err = res.stderr.strip()
    assert err.startswith("smoothid: error: --scheduler tcp://127.0.0.1:9") and "\n" not in err
    assert "Traceback" not in res.stderr
