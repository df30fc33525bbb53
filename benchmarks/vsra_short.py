"""Our smoothing and filter-error identifications on the first 10 s of the VSRA case (second
call, kernels compiled): the counterpart of benchmarks/aeroid_vsra.py.

    .venv/bin/python benchmarks/vsra_short.py
"""
import time, tomllib
from smoothid.aircraft.simulate import vsra_case
from smoothid.check import build_problem, CheckOptions
from smoothid.io import config_from_dict, read_record
from smoothid.methods import run_method
sim = vsra_case(seed=0, duration=10.0)
cfg = config_from_dict(tomllib.loads(sim.config_toml()))
pb = build_problem(read_record(sim.data, cfg), cfg)
for m in ("smoothing", "filter-error"):
    run_method(m, pb, CheckOptions().identify)
    t0 = time.perf_counter()
    r = run_method(m, pb, CheckOptions().identify)
    w = time.perf_counter() - t0
    print(m, "N=%d warm %.3f s" % (pb.data.N, w), r.converged)
