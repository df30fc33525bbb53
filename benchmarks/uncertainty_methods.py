"""Gauss-Newton (one sweep) against finite-difference standard errors on the VSRA case.

    .venv/bin/python benchmarks/uncertainty_methods.py
"""

import tomllib
from dataclasses import replace

import numpy as np

from smoothid.aircraft.simulate import vsra_case
from smoothid.check import CheckOptions, check
from smoothid.io import config_from_dict


def main():
    sim = vsra_case(seed=0)
    cfg = config_from_dict(tomllib.loads(sim.config_toml()))
    base = CheckOptions()
    runs = {}
    for how in ("gauss-newton", "finite-difference"):
        opts = replace(base, identify=replace(base.identify, uncertainty=how))
        runs[how] = check(sim.data, cfg, options=opts)
    for how, r in runs.items():
        e = r.engine
        print(f"{how:18s} smoothings {e.smoothings:3d}  smoother iterations {e.smoother_iterations:3d}  "
              f"run {e.run_time:.2f} s  compile {e.compile_time:.2f} s")
    ratio = runs["gauss-newton"].parameters["stderr"].to_numpy() / runs["finite-difference"].parameters["stderr"].to_numpy()
    print("stderr ratio GN / FD per parameter:", np.array2string(ratio, precision=5))


if __name__ == "__main__":
    main()
