"""Monte Carlo of issue 9: are the standard errors of winds and delays honest, and how often
does the verdict call a correct model inconsistent?

Four sets of simulated flights, ``--runs`` noise draws each (seeds 2000 +):

* ``wind``: the GNSS + air-data VSRA flight in a steady 8.8 m/s wind, wind estimated;
* ``delay``: the same flight in calm air, GNSS 0.20 s, air data 0.08 s, attitudes 0.04 s late,
  one delay per group estimated;
* ``calm-gnss``: the same flight, calm and on time (false alarms of the verdict);
* ``calm-radar``: the paper's VSRA case with two radars (Table 1), calm and on time.

For the first two it reports the RMS of ``(estimate - truth) / standard error`` over all
parameters and draws (1 if the standard errors are right; the chi-square band of 30 draws of
~12 parameters is about 0.9 to 1.1, the issue asks 0.75 to 1.25) and per parameter; for the
calm ones the rate at which each channel is declared inconsistent (the test's nominal rate is
0.1 % per channel for the whiteness part; the ratio part adds little on white residuals).

    .venv/bin/python benchmarks/wind_delay_monte_carlo.py [--runs 30] [--sets wind delay ...] [--write]

``--write`` replaces the section between the ``wind-delay-mc`` markers of docs/benchmarks.md.
"""

from __future__ import annotations

import argparse
import copy
import json
import platform
import sys
import time
import tomllib
from datetime import date
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))


def run_set(name: str, runs: int) -> dict:
    from flights import DELAYS, GROUPS, WIND, flight, nominal, truth

    from smoothid.aircraft.simulate import vsra_case
    from smoothid.check import check
    from smoothid.io import config_from_dict

    z_all, per, flags, times, converged = [], {}, {}, [], 0
    for i in range(runs):
        seed = 2000 + i
        if name == "calm-radar":
            sim = vsra_case(seed=seed)
            cfg, t = tomllib.loads(sim.config_toml()), dict(sim.errors)
        elif name == "wind":
            sim, cfg = flight(seed=seed, wind=WIND)
            cfg = cfg | {"wind": {"model": "constant"}}
            t = truth(sim, wind=WIND)
        elif name == "delay":
            sim, cfg = flight(seed=seed, delays=DELAYS)
            cfg = copy.deepcopy(cfg) | {"delays": GROUPS}
            cfg["estimate"]["parameters"] += [f"{g}.delay" for g in GROUPS]
            t = truth(sim, delays=DELAYS)
        else:
            sim, cfg = flight(seed=seed)
            t = dict(sim.errors)
        t0 = time.perf_counter()
        res = check(sim.data, config_from_dict(cfg))
        times.append(time.perf_counter() - t0)
        converged += bool(res.converged)
        p = res.parameters.set_index("name")
        for n in p.index:
            z = (p.loc[n, "value"] - t.get(n, nominal(n))) / p.loc[n, "stderr"]
            per.setdefault(n, []).append(float(z))
            z_all.append(float(z))
        for r in res.consistency.itertuples():
            flags.setdefault(r.channel, []).append(not r.consistent)
        print(f"{name} {i + 1}/{runs}: {times[-1]:.1f} s", file=sys.stderr)
    z = np.asarray(z_all)
    return {
        "set": name, "runs": runs, "converged": converged,
        "rms": float(np.sqrt(np.mean(z**2))), "within2": float(np.mean(np.abs(z) < 2)),
        "per_parameter": {n: {"mean": float(np.mean(v)), "rms": float(np.sqrt(np.mean(np.square(v))))}
                          for n, v in per.items()},
        "false_alarm": {c: float(np.mean(v)) for c, v in flags.items()},
        "median_s": float(np.median(times)),
    }


def table(results: list[dict], command: str) -> str:
    lines = [f"Machine: {platform.machine()}, {platform.system()} {platform.release()}. Command: `{command}` "
             f"({date.today().isoformat()}).", ""]
    for r in results:
        if r["set"] in ("wind", "delay"):
            lines += [f"**{r['set']}** ({r['runs']} draws, {r['converged']} converged, median {r['median_s']:.1f} s "
                      f"per check): RMS of the normalised errors {r['rms']:.3f}; "
                      f"{100 * r['within2']:.1f} % within 2 s.e.", "",
                      "| parameter | mean | RMS |", "|---|---|---|"]
            lines += [f"| {n} | {v['mean']:+.2f} | {v['rms']:.2f} |" for n, v in r["per_parameter"].items()]
            lines.append("")
        fa = r["false_alarm"]
        lines += [f"**{r['set']}**, channels declared inconsistent: " + ", ".join(
            f"{c} {100 * v:.1f} %" for c, v in fa.items()) + f" (mean {100 * np.mean(list(fa.values())):.2f} %).", ""]
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=30)
    ap.add_argument("--sets", nargs="*", default=["wind", "delay", "calm-gnss", "calm-radar"])
    ap.add_argument("--write", action="store_true")
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    results = [run_set(s, args.runs) for s in args.sets]
    if args.json:
        args.json.write_text(json.dumps(results, indent=2))
    command = "python benchmarks/wind_delay_monte_carlo.py " + " ".join(sys.argv[1:])
    text = table(results, command.strip())
    print(text)
    if args.write:
        doc = ROOT / "docs" / "benchmarks.md"
        s = doc.read_text()
        a, b = "<!-- wind-delay-mc:start -->", "<!-- wind-delay-mc:end -->"
        block = f"{a}\n{text}\n{b}"
        s = s[: s.index(a)] + block + s[s.index(b) + len(b):] if a in s else s + "\n" + block + "\n"
        doc.write_text(s)


if __name__ == "__main__":
    main()
