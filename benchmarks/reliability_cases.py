"""Hostile and real-world inputs, run through ``smoothid check`` as a user would (issue 10).

Each case is built in a folder, checked in a fresh process (``python -m smoothid.cli check``)
and reported with its exit code, wall time (CPU seconds) and the first line of its error output (or, for a
check that ran, its status and the number of warnings). docs/reliability.md quotes the table.

    .venv/bin/python benchmarks/reliability_cases.py [--folder reliability-cases] [--only NAME ...]

The disk-full case mounts a 40 MB tmpfs (needs root; skipped otherwise) and fills it while the
check computes; the interruption case sends SIGTERM to a running check.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import numpy as np
import pandas as pd

G = 9.80665
SHARED = Path(os.environ.get("SMOOTHID_SHARED_DATA", Path(__file__).resolve().parents[1] / ".." / "shared" / "data"))


def _cli(args, timeout=3600, wait_then=None):
    """(exit code, CPU seconds of the child, stdout, stderr): CPU, not wall time, so that the
    figures do not depend on what else the machine runs."""
    env = dict(os.environ, SMOOTHID_NO_CACHE="1")
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    p = subprocess.Popen([sys.executable, "-m", "smoothid.cli", "check", *map(str, args), "--quiet"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    if wait_then is not None:
        wait_then(p)
    out, err = p.communicate(timeout=timeout)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return p.returncode, cpu, out, err


def _first(err: str) -> str:
    lines = [x for x in err.strip().splitlines() if x.strip()]
    if not lines:
        return ""
    line = next((x for x in lines if x.startswith("smoothid:")), lines[-1])
    return line if len(line) <= 400 else line[:397] + "..."


def _ran(out_dir: Path) -> str:
    try:
        p = json.loads((out_dir / "parameters.json").read_text())
    except (OSError, ValueError):
        return "(no parameters.json)"
    return (f"status {p['status']}, consistent {p['consistent']}, {len(p['warnings'])} warnings"
            + (f": {p['warnings'][0][:160]}" if p["warnings"] else ""))


def frame(n=1200, dt=0.05):
    t = np.arange(n) * dt
    return pd.DataFrame({"time": t, "p": 0.15 * np.cos(0.5 * t), "q": 0.0, "r": 0.0, "ax": 0.0, "ay": 0.0,
                         "az": -G, "phi": 0.3 * np.sin(0.5 * t), "theta": 0.05, "psi": 1.0})


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--folder", default="reliability-cases")
    ap.add_argument("--only", nargs="*")
    args = ap.parse_args()
    from smoothid.aircraft.simulate import vsra_case

    root = Path(args.folder).resolve()
    root.mkdir(parents=True, exist_ok=True)
    sim = vsra_case(seed=1, duration=60.0)
    base = root / "vsra60"
    sim.write(base)
    d = sim.data
    cfg = base / "config.toml"
    text = sim.config_toml()
    nonoise = root / "nonoise.toml"  # the configuration without [noise], as for every autopilot log
    data = tomllib.loads(text)
    lines = ["[estimate]", "parameters = " + json.dumps(data["estimate"]["parameters"])]
    for site, v in data["radars"].items():
        lines += [f"[radars.{site}]", f"position = {json.dumps(v['position'])}"]
    nonoise.write_text("\n".join(lines) + "\n")
    moved = root / "site_1km.toml"
    moved.write_text(nonoise.read_text().replace("position = [0.0, 0.0, 0.0]", "position = [1000.0, 0.0, 0.0]", 1))

    def csv(name, df):
        path = root / name
        df.to_csv(path, index=False)
        return path

    def gap(a, b):
        return d[~((d.time > a + 1e-6) & (d.time < b - 1e-6))]

    cases = []

    def case(name, what, build):
        if args.only and name not in args.only:
            return
        cases.append((name, what, build))

    case("gap-5s", "5 s of rows missing (49.95 to 55 s)", lambda o: [csv("gap5.csv", gap(49.95, 55.0)), "--config", cfg])
    case("gap-60s", "60 s gap", lambda o: [csv("gap60.csv", pd.concat([d[d.time <= 30], d[d.time > 30].assign(
        time=lambda x: x.time + 60)])), "--config", cfg])
    case("gap-5min", "5 minute gap", lambda o: [csv("gap300.csv", pd.concat([d[d.time <= 30], d[d.time > 30].assign(
        time=lambda x: x.time + 300)])), "--config", cfg])
    deg = d.copy()
    deg[["phi", "theta", "psi"]] = np.degrees(deg[["phi", "theta", "psi"]])
    case("attitudes-deg", "attitudes in degrees, no unit, no [noise]", lambda o: [csv("deg.csv", deg), "--config", nonoise])
    rad = d.copy()
    for c in [c for c in d.columns if c.endswith(("_bearing", "_elevation"))]:
        rad[c] = np.degrees(rad[c])
    case("radar-deg", "radar bearing and elevation in degrees, no [noise]",
         lambda o: [csv("radar_deg.csv", rad), "--config", nonoise])
    case("site-1km", "radar site 1 km off, no [noise] (runs)", lambda o: [base / "flight.csv", "--config", moved])
    t = np.arange(0, 60, 0.02)
    hover = pd.DataFrame({"time": t, "p": 0.05 * np.cos(t), "q": 0.0, "r": 0.0, "ax": 0.0, "ay": 0.0, "az": -G,
                          "phi": np.degrees(0.05 * np.sin(t)), "theta": 0.0})
    case("hover-deg", "hover within 3 deg, attitudes in degrees", lambda o: [csv("hover_deg.csv", hover)])
    gyro = d.copy()
    gyro[["p", "q", "r"]] = np.degrees(gyro[["p", "q", "r"]])
    case("gyros-deg-s", "gyros in deg/s, no unit", lambda o: [csv("gyro_deg.csv", gyro), "--config", nonoise])
    case("time-ms", "time in ms, no unit", lambda o: [csv("ms.csv", d.assign(time=d.time * 1e3)), "--config", cfg])
    case("time-us", "time in us, no unit", lambda o: [csv("us.csv", d.assign(time=d.time * 1e6)), "--config", cfg])
    case("acc-g", "accelerations in g, no unit",
         lambda o: [csv("g.csv", d.assign(ax=d.ax / G, ay=d.ay / G, az=d.az / G)), "--config", cfg])
    case("az-up", "az of the wrong sign", lambda o: [csv("azup.csv", d.assign(az=-d.az)), "--config", cfg])
    huge = d.copy()
    huge.loc[100, "q"] = 1e308
    case("cell-1e308", "one input cell 1e308", lambda o: [csv("huge.csv", huge), "--config", cfg])
    far = d.copy()
    far.loc[50, "radar1_range"] = 1e300
    case("range-1e300", "a radar range of 1e300", lambda o: [csv("far.csv", far), "--config", cfg])
    inf = d.copy()
    inf.loc[100, "phi"] = np.inf
    case("inf-output", "+inf in an output cell (runs; counted as dropped)", lambda o: [csv("inf.csv", inf), "--config", cfg])
    ninf = d.copy()
    ninf.loc[100, "p"] = -np.inf
    case("inf-input", "-inf in an input cell", lambda o: [csv("ninf.csv", ninf), "--config", cfg])
    for name, body in (("noise-1e-200", "[noise]\nphi = 1e-200\n"), ("noise-1e200", "[noise]\nphi = 1e200\n")):
        f = root / f"{name}.toml"
        f.write_text(nonoise.read_text() + body)
        case(name, f"[noise] {body.splitlines()[-1]}", lambda o, f=f: [base / "flight.csv", "--config", f])
    f1 = root / "site-1e300.toml"
    f1.write_text(nonoise.read_text().replace("position = [0.0, 0.0, 0.0]", "position = [1e300, 0.0, 0.0]", 1))
    case("site-1e300", "radar position 1e300", lambda o: [base / "flight.csv", "--config", f1])
    (root / "a_file").write_text("x")
    case("out-file", "--out is a file", lambda o: [base / "flight.csv", "--config", cfg, "--out", root / "a_file"])
    case("out-under-file", "--out under a file",
         lambda o: [base / "flight.csv", "--config", cfg, "--out", root / "a_file" / "out"])
    case("out-empty", '-o ""', lambda o: [base / "flight.csv", "--config", cfg, "--out", ""])
    inside = root / "inside"
    inside.mkdir(exist_ok=True)
    case("out-holds-input", "input smoothed.csv inside --out",
         lambda o: [csv("inside/smoothed.csv", d), "--config", cfg, "--out", inside])
    mine = root / "mine"
    mine.mkdir(exist_ok=True)
    (mine / "notes.txt").write_text("mine")
    case("out-foreign", "--out holds a user's file", lambda o: [base / "flight.csv", "--config", cfg, "--out", mine])
    def million():
        """1 million samples with the 15 outputs of the measured case (constant, plausible)."""
        m = frame(n=1_000_000, dt=0.01)
        m = m.assign(V=60.0, alpha=0.05, beta=0.0, x=0.0, y=0.0, h=1000.0, vn=60.0, ve=0.0, vd=0.0,
                     R1_range=5000.0, R1_bearing=1.0, R1_elevation=0.2)
        f = root / "million.toml"
        f.write_text("[radars.R1]\nposition = [0.0, 0.0, 0.0]\n")
        return [csv("million.csv", m), "--config", f]

    case("rows-1e6", "1 million rows, 15 outputs (memory guard)", lambda o: million())
    for log, extra in (("px4_vtol_ground_sample_log_small.ulg", []), ("px4_vtol_ground_sample_log_small.ulg", ["--from", "20.4"]),
                       ("px4_quad_mission_flight_esc_status.ulg", []), ("px4_octo_flight_01_07_59.px4log", []),
                       ("arduplane_3.8_bench_1s_pymavlink.BIN", ["--allow-truncated"])):
        if (SHARED / log).is_file():
            case(f"real:{log}{' ' + ' '.join(extra) if extra else ''}", "real log",
                 lambda o, log=log, extra=extra: [SHARED / log, *extra])

    rows = []
    for name, what, build in cases:
        out = root / f"out-{name.replace(':', '_').replace(' ', '_')}"
        a = build(out)
        if "--out" not in map(str, a):
            a = [*a, "--out", out]
        rc, dt, _o, err = _cli(a)
        line = _first(err) if rc == 2 or rc == 1 else _ran(out) + (f"; {_first(err)}" if rc == 3 else "")
        rows.append((name, what, rc, dt, line))
        print(f"{name}: exit {rc} ({dt:.1f} s CPU): {line}", flush=True)

    if not args.only or "sigterm" in args.only:
        rows.append(_sigterm(root, base, cfg))
        print(rows[-1], flush=True)
    if (not args.only or "disk-full" in args.only) and os.geteuid() == 0:
        rows.append(_disk_full(root, base, cfg))
        print(rows[-1], flush=True)

    print("\n| case | input | exit | CPU s | message or result |\n|---|---|---|---|---|")
    for name, what, rc, dt, line in rows:
        print(f"| {name} | {what} | {rc} | {dt:.1f} | {line.replace('|', '/')} |")


def _after_cpu(p, seconds: float) -> None:
    """Wait until the child has used ``seconds`` of CPU (past the imports and the reading,
    inside the computation), whatever the load of the machine."""
    tick = os.sysconf("SC_CLK_TCK")
    while p.poll() is None:
        try:
            fields = Path(f"/proc/{p.pid}/stat").read_text().rsplit(")", 1)[1].split()
            if (int(fields[11]) + int(fields[12])) / tick >= seconds:
                return
        except (OSError, IndexError, ValueError):
            return
        time.sleep(0.2)


def _snapshot(out: Path) -> dict:
    return {p.name: p.read_bytes() for p in sorted(out.iterdir())} if out.is_dir() else {}


def _sigterm(root: Path, base: Path, cfg: Path):
    out = root / "out-sigterm"
    rc0, *_ = _cli([base / "flight.csv", "--config", cfg, "--out", out])  # an earlier complete set
    before = _snapshot(out)

    def term(p):
        _after_cpu(p, 8.0)
        p.send_signal(signal.SIGTERM)

    rc, dt, _o, err = _cli([base / "flight.csv", "--config", cfg, "--out", out], wait_then=term)
    after = _snapshot(out)
    status = json.loads(after.get("status.json", b"{}"))
    same = {k: v for k, v in after.items() if k != "status.json"} == {k: v for k, v in before.items() if k != "status.json"}
    return ("sigterm", "SIGTERM after 8 s of CPU (inside the identification), an earlier set in --out", rc, dt,
            f"{_first(err)}; status.json: {status.get('status')}; earlier files unchanged: {same}")


def _disk_full(root: Path, base: Path, cfg: Path):
    mnt = root / "tiny"
    mnt.mkdir(exist_ok=True)
    subprocess.run(["mount", "-t", "tmpfs", "-o", "size=40m", "tmpfs", str(mnt)], check=True)
    try:
        out = mnt / "out"
        _cli([base / "flight.csv", "--config", cfg, "--out", out])  # an earlier complete set
        before = _snapshot(out)

        def fill(p):
            _after_cpu(p, 8.0)
            subprocess.run(["dd", "if=/dev/zero", f"of={mnt / 'filler'}", "bs=1M"], capture_output=True)

        rc, dt, _o, err = _cli([base / "flight.csv", "--config", cfg, "--out", out], wait_then=fill)
        after = _snapshot(out)
        stale = {k: v for k, v in after.items() if k != "status.json"} == {k: v for k, v in before.items()
                                                                             if k != "status.json"}
        left = sorted(p.name for p in mnt.iterdir() if p.name.startswith(".out."))
        return ("disk-full", "disk filled after 8 s of CPU (while the check computes), an earlier set in --out", rc, dt,
                f"{_first(err)}; earlier files unchanged: {stale}; temporary folders left: {left or 'none'}")
    finally:
        subprocess.run(["umount", str(mnt)])


if __name__ == "__main__":
    main()
