"""Are the standard errors honest on the VSRA case? Repeat the check over noise draws.

For each seed the VSRA flight of Sec. IV is simulated anew (same manoeuvre and errors, new
noise), identified with the default method, and the normalised errors
``(estimate - truth) / standard error`` are collected. If the standard errors are right these
are standard normal: about 68 / 95 / 99.7 % within 1 / 2 / 3 and an RMS of 1.

    .venv/bin/python benchmarks/vsra_monte_carlo.py [--runs 30]
"""

import argparse
import time
import tomllib

import numpy as np

from smoothid.aircraft.simulate import vsra_case
from smoothid.check import CheckOptions, build_problem
from smoothid.io import config_from_dict, read_record
from smoothid.methods import run_method


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=30)
    ap.add_argument("--method", default="smoothing")
    args = ap.parse_args()
    zs, names = [], None
    t0 = time.perf_counter()
    for seed in range(args.runs):
        sim = vsra_case(seed=1000 + seed)
        cfg = config_from_dict(tomllib.loads(sim.config_toml()))
        problem = build_problem(read_record(sim.data, cfg), cfg)
        res = run_method(args.method, problem, CheckOptions().identify)
        names = res.names
        truth = np.array([sim.errors[n] for n in names])
        zs.append((res.estimates - truth) / res.stderr)
    z = np.array(zs)
    a = np.abs(z)
    print(f"{args.runs} runs of the VSRA case, method {args.method}, {time.perf_counter() - t0:.0f} s")
    print(f"within 1 / 2 / 3 s.e.: {np.mean(a < 1):.1%} / {np.mean(a < 2):.1%} / {np.mean(a < 3):.1%} "
          f"(normal: 68.3 / 95.4 / 99.7 %) of {z.size} normalised errors")
    print(f"RMS of the normalised errors: {np.sqrt(np.mean(z**2)):.3f} (1 if the standard errors are right)")
    print("| parameter | mean | RMS |\n|---|---|---|")
    for j, n in enumerate(names):
        print(f"| {n} | {np.mean(z[:, j]):+.2f} | {np.sqrt(np.mean(z[:, j] ** 2)):.2f} |")


if __name__ == "__main__":
    main()
