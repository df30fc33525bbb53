"""A batch of simulated VSRA flights against as many separate ``smoothid check`` runs.

    .venv/bin/python benchmarks/batch_speed.py [--flights 5] [--duration 145] [--workers N] [--write]

Both arms are whole commands timed from the outside (interpreter start, imports, compilation,
identification, the three outputs of every flight; for the batch also the local Dask cluster
and the fleet files). Both use the same persistent compilation cache, in a private folder:
"cold" starts each arm with it empty, "warm" runs each arm again with it filled, which is what
a user sees from the second day on. The load average of the machine is printed beside each
figure (the machine may be shared). ``--write`` puts the table into docs/benchmarks.md.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

BIN = Path(sys.executable).parent


def _run(cmd, env) -> float:
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode not in (0, 3):
        raise SystemExit(f"{' '.join(map(str, cmd))} failed ({proc.returncode}):\n{proc.stderr[-2000:]}")
    return wall


def _per_flight(out: Path, names) -> list[dict]:
    rows = []
    for n in names:
        p = json.loads((out / n / "parameters.json").read_text())
        rows.append({"flight": n, "compile_s": p["timing"]["compile_s"], "run_s": p["timing"]["run_s"],
                     "converged": p["converged"]})
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--flights", type=int, default=5)
    ap.add_argument("--duration", type=float, default=145.0)
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--write", action="store_true")
    ap.add_argument("--keep", type=Path, default=None, help="work in this folder and keep it")
    ap.add_argument("--vary-length", action="store_true",
                    help="flight k lasts duration - k s: no two records have the same length")
    args = ap.parse_args(argv)

    from smoothid.aircraft.simulate import vsra_case

    work = args.keep or Path(tempfile.mkdtemp(prefix="smoothid-batch-bench-"))
    flights = work / "flights"
    names = [f"f{k}" for k in range(args.flights)]
    for k, n in enumerate(names):
        vsra_case(seed=k, duration=args.duration - (k if args.vary_length else 0)).write(flights / n)
    config = flights / names[0] / "config.toml"  # the same [noise] and radars for every seed
    env = dict(os.environ, XDG_CACHE_HOME=str(work / "cache"))
    env.pop("SMOOTHID_NO_CACHE", None)
    smoothid = str(BIN / "smoothid")
    workers = ["--workers", str(args.workers)] if args.workers else []

    results = {}
    for temp in ("cold", "warm"):
        for arm in ("separate", "batch"):
            if temp == "cold":
                shutil.rmtree(work / "cache", ignore_errors=True)
            out = work / f"{arm}-{temp}"
            shutil.rmtree(out, ignore_errors=True)
            load = os.getloadavg()[0]
            if arm == "separate":
                wall = sum(_run([smoothid, "check", str(flights / n / "flight.csv"), "--config", str(config),
                                 "--out", str(out / n), "-q"], env) for n in names)
            else:
                wall = _run([smoothid, "batch", str(flights), "--config", str(config), "--out", str(out), "-q",
                             *workers], env)
            results[(temp, arm)] = {"wall": wall, "load": load, "flights": _per_flight(out, [f"{n}/flight" if arm == "batch" else n for n in names])}
            print(f"{temp:4s} {arm:8s} {wall:7.1f} s  (load {load:.2f})", flush=True)

    rows = []
    for temp in ("cold", "warm"):
        sep, bat = results[(temp, "separate")], results[(temp, "batch")]
        comp_sep = [f["compile_s"] for f in sep["flights"]]
        comp_bat = [f["compile_s"] for f in bat["flights"]]
        rows.append(
            f"| {temp} | {sep['wall']:.1f} s ({sep['wall'] / args.flights:.1f} s/flight) | "
            f"{bat['wall']:.1f} s ({bat['wall'] / args.flights:.1f} s/flight) | **{bat['wall'] / sep['wall']:.2f}** | "
            f"{sum(comp_sep):.1f} s | {sum(comp_bat):.1f} s ({sum(c > 0.5 for c in comp_bat)} of {args.flights} flights compiled) | "
            f"{sep['load']:.1f} / {bat['load']:.1f} |"
        )
    n_workers = args.workers or len(os.sched_getaffinity(0))
    lengths = (f"{args.duration - args.flights + 1:g} to {args.duration:g} s (each its own length)" if args.vary_length
               else f"{args.duration:g} s ({int(args.duration * 20) + 1} samples each)")
    body = (
        f"{args.flights} simulated VSRA flights of {lengths}, seeds 0-{args.flights - 1}, the default method; "
        f"batch on the embedded local cluster, {n_workers} worker processes.\n\n"
        "| compilation cache | separate `smoothid check` runs | `smoothid batch` | batch / separate | compile, separate "
        "(sum) | compile, batch (sum) | load avg. (1 min) at start, separate / batch |\n"
        "|---|---|---|---|---|---|---|\n" + "\n".join(rows)
    )
    print(body)
    if args.write:
        from _doc import write_block

        cmd = f".venv/bin/python benchmarks/batch_speed.py --flights {args.flights} --duration {args.duration:g}" + (
            f" --workers {args.workers}" if args.workers else "") + (" --vary-length" if args.vary_length else "") + " --write"
        block = "batch-speed-lengths" if args.vary_length else "batch-speed"
        write_block(block, "A fleet batch against separate checks (issue 14)", cmd, body)
    if args.keep is None:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
