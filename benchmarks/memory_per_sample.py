"""Peak resident memory of a whole check against its number of samples (the memory guard).

The VSRA case of Sec. IV (145 s, 15 outputs, 9 parameters) is simulated at several sample
rates, written as flight.csv + config.toml and checked by ``smoothid check`` in a fresh
process under ``/usr/bin/time -v``; the maximum resident set size is read from its report and
a straight line fitted: the intercept and slope are ``BASE_BYTES`` and ``BYTES_PER_SAMPLE``
of ``smoothid/check/memory.py``.

    .venv/bin/python benchmarks/memory_per_sample.py [--rates 20 100 200 400] [--folder /tmp/mem]
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--rates", type=float, nargs="+", default=[20, 100, 200, 400])
    ap.add_argument("--folder", default="memory-cases")
    args = ap.parse_args()
    from smoothid.aircraft.simulate import vsra_case

    folder = Path(args.folder)
    env = dict(os.environ, SMOOTHID_NO_CACHE="1")
    rows = []
    for hz in args.rates:
        case = folder / f"case{hz:g}"
        sim = vsra_case(seed=0, rate_hz=hz)
        sim.write(case)
        cmd = ["/usr/bin/time", "-v", sys.executable, "-m", "smoothid.cli", "check", str(case / "flight.csv"),
               "--config", str(case / "config.toml"), "--out", str(folder / f"out{hz:g}"), "--quiet"]
        p = subprocess.run(cmd, capture_output=True, text=True, env=env)
        kib = int(re.search(r"Maximum resident set size \(kbytes\): (\d+)", p.stderr).group(1))
        rows.append((len(sim.data), kib * 1024.0, p.returncode))
        print(f"{hz:g} Hz: {len(sim.data)} samples, peak {kib * 1024 / 1e6:.0f} MB, exit {p.returncode}", flush=True)
    N = np.array([r[0] for r in rows], dtype=float)
    B = np.array([r[1] for r in rows])
    slope, base = np.polyfit(N, B, 1)
    print(f"fit: {base / 1e6:.0f} MB + {slope / 1e3:.1f} kB per sample")
    print("| samples | peak RSS (MB) | exit |\n|---|---|---|")
    for n, b, rc in rows:
        print(f"| {n} | {b / 1e6:.0f} | {rc} |")


if __name__ == "__main__":
    main()
