"""Speed and memory of the engine at n = 9 states, q = 6 noises, m = 15 outputs.

For each sample count N the measurement runs in a fresh process (so that peak memory is that
of one problem) and reports: compile time of one smoother iteration and of the gradient, the
warm time of one smoother iteration (linearise, backward information filter, forward smoother,
line-search simulation), its parts, and one costate gradient (Eqs. 6-8), per sample, and the
peak resident memory. Timings are the best of several warm runs with block_until_ready.

    .venv/bin/python benchmarks/engine_speed.py [--sizes 2900 36000 360000] [--write]

``--write`` replaces the engine section of docs/benchmarks.md with the table.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time

OUTPUTS = ("phi", "theta", "psi", "V", "alpha", "beta", "vn", "ve", "vd",
           "radar1_range", "radar1_bearing", "radar1_elevation",
           "radar2_range", "radar2_bearing", "radar2_elevation")


def _best(fn, *args, repeats=5):
    import jax

    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        times.append(time.perf_counter() - t0)
    return min(times)


def measure(N: int) -> dict:
    import jax
    import jax.numpy as jnp
    import numpy as np

    import smoothid  # noqa: F401  (x64)
    from smoothid.aircraft.kinematic import kinematic_model
    from smoothid.aircraft.simulate import DEFAULT_RADARS, vsra_case
    from smoothid.engine.discretize import Discretization
    from smoothid.engine.gradient import profiled_gradient
    from smoothid.engine.problem import make_data, make_weights
    from smoothid.engine.smoother import (
        SmootherOptions, _backward_information_filter, _forward_smoother, linearize, residuals, rollout, smooth,
    )

    duration = 145.0
    sim = vsra_case(seed=0, rate_hz=(N - 1) / duration, duration=duration, extra_outputs=("V", "alpha", "beta", "vn", "ve", "vd"))
    model = kinematic_model(OUTPUTS, radars=DEFAULT_RADARS)
    disc = Discretization()
    data = make_data(sim.time, sim.data[list(model.inputs)].to_numpy(), sim.data[list(OUTPUTS)].to_numpy())
    sig_in = [sim.noise.get(c, 1e-3) or 1e-3 for c in model.inputs]
    sig_out = [sim.noise.get(c, 0.0) or 0.05 for c in OUTPUTS]
    x0 = jnp.asarray(sim.truth_states.iloc[0][list(model.states)].to_numpy(dtype=float))
    weights = make_weights(model, R=np.square(sig_out), Q=np.square(sig_in), x0=x0, P0_inv=np.full(9, 1e-6))
    theta = model.default_full_parameters()
    w = jnp.zeros((N - 1, 6))

    one = SmootherOptions(max_iterations=1)
    t0 = time.perf_counter()
    smooth_c = smooth.lower(model, disc, one, theta, data, weights, x0, w).compile()
    compile_smooth = time.perf_counter() - t0
    sol = smooth_c(theta, data, weights, x0, w)
    t0 = time.perf_counter()
    grad_c = profiled_gradient.lower(model, disc, theta, sol, data, weights).compile()
    compile_grad = time.perf_counter() - t0

    t_iter = _best(smooth_c, theta, data, weights, x0, w)
    t_grad = _best(grad_c, theta, sol, data, weights)

    roll = jax.jit(lambda x0, w: rollout(model, disc, x0, w, theta, data))
    xs = roll(x0, w)
    lin = jax.jit(lambda xs, w: linearize(model, disc, xs, w, theta, data))
    A, G, H = lin(xs, w)
    nu = jax.jit(lambda xs: residuals(model, xs, theta, data))(xs)
    back = jax.jit(lambda A, G, H, nu, w: _backward_information_filter(A, G, H, nu, w, weights))
    S, y, K, wB = back(A, G, H, nu, w)
    fwd = jax.jit(lambda A, G, S, y, K, wB, w: _forward_smoother(A, G, S, y, K, wB, x0, w, weights))
    fwd(A, G, S, y, K, wB, w)
    parts = {
        "rollout": _best(roll, x0, w),
        "linearize": _best(lin, xs, w),
        "backward": _best(back, A, G, H, nu, w),
        "forward": _best(fwd, A, G, S, y, K, wB, w),
    }
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # MiB on Linux
    return {
        "N": N,
        "compile_smoother_s": compile_smooth,
        "compile_gradient_s": compile_grad,
        "iteration_us_per_sample": t_iter / N * 1e6,
        "gradient_us_per_sample": t_grad / N * 1e6,
        "parts_us_per_sample": {k: v / N * 1e6 for k, v in parts.items()},
        "peak_memory_MiB": peak,
    }


def table(rows: list[dict]) -> str:
    head = ("| N | compile smoother + gradient (s) | one smoother iteration (us/sample) | rollout | linearise |"
            " backward | forward | one gradient (us/sample) | peak memory (MiB) |\n|---|---|---|---|---|---|---|---|---|")
    lines = [head]
    for r in rows:
        p = r["parts_us_per_sample"]
        lines.append(
            f"| {r['N']:,} | {r['compile_smoother_s']:.1f} + {r['compile_gradient_s']:.1f} | "
            f"{r['iteration_us_per_sample']:.2f} | {p['rollout']:.2f} | {p['linearize']:.2f} | {p['backward']:.2f} | "
            f"{p['forward']:.2f} | {r['gradient_us_per_sample']:.2f} | {r['peak_memory_MiB']:.0f} |"
        )
    return "\n".join(lines)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", type=int, nargs="*", default=[2900, 36000, 360000])
    ap.add_argument("--one", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--write", action="store_true")
    args = ap.parse_args()
    if args.one:
        print(json.dumps(measure(args.one)))
        return
    rows = []
    for N in args.sizes:
        out = subprocess.run([sys.executable, __file__, "--one", str(N)], capture_output=True, text=True, check=True)
        rows.append(json.loads(out.stdout.strip().splitlines()[-1]))
        print(json.dumps(rows[-1]), flush=True)
    md = table(rows)
    print(md)
    if args.write:
        from _doc import write_block

        write_block("engine-speed", "Engine speed", ".venv/bin/python benchmarks/engine_speed.py --write", md)

if __name__ == "__main__":
    main()
