"""How far a gap in the IMU time base moves the identified errors (the default of max_gap).

The first 60 s of the VSRA case at 20 Hz; samples are removed so that one step of the time
base is k intervals long, at several places (row 200: level flight; rows 990 to 1010: the
roll-in at 50 s, the most dynamic moment), with the gap check raised out of the way. Reported:
the largest |estimate - truth| / standard error over the nine errors (2.6 without any gap)
and whether the consistency verdict still calls every channel consistent.

    .venv/bin/python benchmarks/gap_effect.py [--rows 200 990 1000 1010] [--steps 2 3 4 5 6 8 10 50]
"""

import argparse
import tomllib

import numpy as np

from smoothid.aircraft.simulate import vsra_case
from smoothid.check import check
from smoothid.io import config_from_dict


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--rows", type=int, nargs="+", default=[200, 990, 1000, 1010])
    ap.add_argument("--steps", type=int, nargs="+", default=[2, 3, 4, 5, 6, 8, 10, 50])
    args = ap.parse_args()
    sim = vsra_case(seed=1, duration=60.0)
    data = tomllib.loads(sim.config_toml())
    data["segment"] = {"max_gap": 1e6}  # measure what the check would otherwise refuse
    cfg = config_from_dict(data)
    print("| row | step (intervals) | max abs normalised error | verdict consistent |\n|---|---|---|---|")
    for i0 in args.rows:
        for k in args.steps:
            d = sim.data.drop(index=range(i0 + 1, i0 + k)).reset_index(drop=True)
            r = check(d, cfg)
            p = r.parameters
            truth = np.array([sim.errors.get(n, 1.0 if n.endswith(".scale") else 0.0) for n in p.name])
            z = (p.value.to_numpy() - truth) / p.stderr.to_numpy()
            ok = bool(r.consistency[r.consistency.role == "output"].consistent.all())
            print(f"| {i0} | {k} | {np.abs(z).max():.1f} | {ok} |", flush=True)


if __name__ == "__main__":
    main()
