"""Whole `smoothid check` commands, as a user waits for them (issue 12).

Each case runs as a separate process of the installed console script, timed from start to
exit (imports, reading, compilation, identification, outputs and report), with the peak
resident memory of the child (``ru_maxrss``):

* ``vsra``: the paper's case (2,901 samples) cold (an empty persistent compilation cache)
  and warm (the cache filled by the cold run), report included;
* ``methods``: the same case by every method of the registry, warm, one command each, so that
  the default's advantage is measured as a user sees it;
* ``long``: the VSRA manoeuvre followed by steady flight, 30 min at 100 Hz (180,001 samples,
  two radars), warm; ``--hour`` adds 1 h (360,001 samples).

    .venv/bin/python benchmarks/whole_check.py [--cases vsra methods long] [--hour] [--write]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SMOOTHID = str(Path(sys.executable).parent / "smoothid")
TARGETS = {"vsra warm": 3.0, "vsra cold": 6.0, "long 1800 s": 60.0, "long 3600 s": 120.0}


#: A small parent per command, so that the peak memory of its children is that command's alone.
_WRAP = ("import resource, subprocess, sys, time; t = time.perf_counter(); r = subprocess.run(sys.argv[1:]); "
         "w = time.perf_counter() - t; print('WRAP', w, resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss, "
         "file=sys.stderr); sys.exit(r.returncode)")


def run(args, cache: Path) -> dict:
    env = dict(os.environ, XDG_CACHE_HOME=str(cache))
    p = subprocess.run([sys.executable, "-c", _WRAP, SMOOTHID, *args, "-q"], env=env, capture_output=True, text=True)
    tail = [ln for ln in p.stderr.splitlines() if ln.startswith("WRAP ")][-1].split()
    wall, peak = float(tail[1]), int(tail[2])
    out = Path(args[args.index("-o") + 1])
    info = {}
    if (out / "parameters.json").is_file():
        doc = json.loads((out / "parameters.json").read_text())
        info = {"iterations": doc.get("iterations"), "converged": doc.get("converged"),
                "compile_s": doc["timing"]["compile_s"], "run_s": doc["timing"]["run_s"]}
    return {"wall_s": wall, "exit": p.returncode, "peak_MiB": peak / 1024.0, "stderr": p.stderr.strip()[-300:], **info}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", nargs="+", default=["vsra", "methods", "long"])
    ap.add_argument("--hour", action="store_true")
    ap.add_argument("--write", action="store_true")
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp())
    cache = tmp / "cache"
    subprocess.run([SMOOTHID, "simulate", "vsra", "-o", str(tmp / "vsra")], check=True, capture_output=True)
    flight, cfg = str(tmp / "vsra" / "flight.csv"), str(tmp / "vsra" / "config.toml")
    rows = []
    if "vsra" in args.cases or "methods" in args.cases:
        shutil.rmtree(cache, ignore_errors=True)
        cold = run(["check", flight, "-c", cfg, "-o", str(tmp / "o-cold")], cache)
        rows.append(("vsra cold", cold))
        warm = min((run(["check", flight, "-c", cfg, "-o", str(tmp / f"o-warm{i}")], cache) for i in range(3)),
                   key=lambda r: r["wall_s"])
        rows.append(("vsra warm", warm))
    if "methods" in args.cases:
        for m in ("filter-error", "augmented", "smack", "output-error"):
            run(["check", flight, "-c", cfg, "--method", m, "-o", str(tmp / f"m-{m}-0")], cache)  # fills the cache
            best = min((run(["check", flight, "-c", cfg, "--method", m, "-o", str(tmp / f"m-{m}-{i}")], cache)
                        for i in (1, 2)), key=lambda r: r["wall_s"])
            rows.append((f"method {m}", best))
    if "long" in args.cases:
        durations = [1800.0] + ([3600.0] if args.hour else [])
        for d in durations:
            code = ("import sys; from smoothid.aircraft.simulate import vsra_case; "
                    f"vsra_case(rate_hz=100.0, duration={d}).write(sys.argv[1])")
            subprocess.run([sys.executable, "-c", code, str(tmp / f"long{int(d)}")], check=True)
            lf, lc = str(tmp / f"long{int(d)}" / "flight.csv"), str(tmp / f"long{int(d)}" / "config.toml")
            first = run(["check", lf, "-c", lc, "-o", str(tmp / f"ol{int(d)}a")], cache)
            second = run(["check", lf, "-c", lc, "-o", str(tmp / f"ol{int(d)}b")], cache)
            rows.append((f"long {int(d)} s", second if second["wall_s"] < first["wall_s"] else first))
    load = os.getloadavg()
    base = dict(rows).get("vsra warm")
    lines = ["| case | wall clock, whole command (s) | target (s) | engine compile / run (s) | iterations | "
             "peak memory (MiB) | exit |", "|---|---|---|---|---|---|---|"]
    for name, r in rows:
        target = TARGETS.get(name)
        rel = f" ({r['wall_s'] / base['wall_s']:.1f} x default)" if base and name.startswith("method") else ""
        lines.append(f"| {name} | {r['wall_s']:.2f}{rel} | {target if target else ''} | "
                     f"{r.get('compile_s', float('nan')):.2f} / {r.get('run_s', float('nan')):.2f} | "
                     f"{r.get('iterations', '')} | {r['peak_MiB']:.0f} | "
                     f"{r['exit']} |")
    body = "\n".join(lines) + f"\n\nLoad average (1, 5, 15 min) at the end: {load[0]:.1f}, {load[1]:.1f}, {load[2]:.1f}."
    print(body)
    for name, r in rows:
        if r["exit"] not in (0, 3):
            print(f"{name}: exit {r['exit']}: {r['stderr']}", file=sys.stderr)
    if args.write:
        sys.path.insert(0, str(Path(__file__).parent))
        from _doc import write_block

        write_block("whole-check", "Whole commands (issue 12)",
                    ".venv/bin/python benchmarks/whole_check.py " + " ".join(sys.argv[1:]), body)


if __name__ == "__main__":
    main()
