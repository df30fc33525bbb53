"""Peak resident memory of a whole check against its number of samples (the memory guard).

Two problems, each checked by ``smoothid check`` in a fresh process under
``/usr/bin/time -v`` (maximum resident set size), a straight line fitted per problem:

* the VSRA case of Sec. IV (145 s, 9 states, 15 outputs, 9 parameters) simulated at several
  sample rates;
* an attitude-only record (a gently rolling level flight, 3 outputs, the 6 default biases)
  of several lengths at 100 Hz.

The two slopes give ``PER_SAMPLE_FIXED`` and ``PER_SAMPLE_FLOAT`` of
``smoothid/check/memory.py`` (per sample: fixed + per-float x the floats of the per-sample
matrices), the intercepts ``BASE_BYTES``.

    .venv/bin/python benchmarks/memory_per_sample.py [--rates 20 100 200 400] [--lengths 50000 200000]
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd


def _peak(args, env) -> tuple[int, float]:
    cmd = ["/usr/bin/time", "-v", sys.executable, "-m", "smoothid.cli", "check", *map(str, args), "--quiet"]
    p = subprocess.run(cmd, capture_output=True, text=True, env=env)
    kib = int(re.search(r"Maximum resident set size \(kbytes\): (\d+)", p.stderr).group(1))
    return p.returncode, kib * 1024.0


def _attitudes(n: int, dt: float = 0.01) -> pd.DataFrame:
    t = np.arange(n) * dt
    return pd.DataFrame({"time": t, "p": 0.15 * np.cos(0.5 * t), "q": 0.0, "r": 0.0, "ax": 0.0, "ay": 0.0,
                         "az": -9.80665, "phi": 0.3 * np.sin(0.5 * t), "theta": 0.05, "psi": 1.0})


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--rates", type=float, nargs="+", default=[20, 100, 200, 400])
    ap.add_argument("--lengths", type=int, nargs="+", default=[50_000, 200_000])
    ap.add_argument("--folder", default="memory-cases")
    args = ap.parse_args()
    from smoothid.aircraft.simulate import vsra_case
    from smoothid.check.memory import _per_sample_size

    folder = Path(args.folder)
    folder.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ, SMOOTHID_NO_CACHE="1")
    fits = {}
    for label, runs in (("vsra", args.rates), ("attitudes", args.lengths)):
        rows = []
        for x in runs:
            if label == "vsra":
                case = folder / f"vsra{x:g}"
                sim = vsra_case(seed=0, rate_hz=x)
                sim.write(case)
                n, a = len(sim.data), [case / "flight.csv", "--config", case / "config.toml"]
            else:
                path = folder / f"attitudes{x}.csv"
                _attitudes(x).to_csv(path, index=False)
                n, a = x, [path]
            rc, peak = _peak([*a, "--out", folder / f"out-{label}{x:g}"], env)
            rows.append((n, peak))
            print(f"{label}: {n} samples, peak {peak / 1e6:.0f} MB, exit {rc}", flush=True)
        N = np.array([r[0] for r in rows], dtype=float)
        slope, base = np.polyfit(N, np.array([r[1] for r in rows]), 1)
        fits[label] = slope
        print(f"{label}: {base / 1e6:.0f} MB + {slope / 1e3:.2f} kB per sample")
    s1, s2 = _per_sample_size(9, 15, 9), _per_sample_size(9, 3, 6)
    per_float = (fits["vsra"] - fits["attitudes"]) / (s1 - s2)
    print(f"PER_SAMPLE_FLOAT = {per_float:.1f} B, PER_SAMPLE_FIXED = {fits['vsra'] - per_float * s1:.0f} B")


if __name__ == "__main__":
    main()
