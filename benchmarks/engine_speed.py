"""Speed, memory and compile time of the engine at n = 9 states, q = 6 noises, m = 15 outputs.

For each sample count N the measurement runs in a fresh process (so that peak memory is that
of one problem) and reports, per sample:

* one smoother iteration (``smooth`` limited to one neighbouring-extremal iteration: simulate
  and evaluate J, the fused sweep -- linearise, backward information filter, forward
  smoother -- and one line-search simulation) and its parts: the rollout, the linearisation
  of the blocks alone, the backward pass (linearisation included) and the forward pass;
* one joint Gauss-Newton iteration with k = 9 free parameters (the nine VSRA errors), as
  ``engine/joint.py::identify_segments`` runs it for one segment: ``joint_sweep`` (rollout,
  backward pass with the Gram matrix), the parameter step solved on the host, ``joint_step``
  (forward pass) and one line-search trial ``data_cost``;
* one information sweep for the same nine parameters (``profiled_information``);
* one costate gradient (Eqs. 6-8);
* compile times of the four kernels, the engine memory of the three sweeps as XLA's buffer
  assignment reports it (arguments + outputs + temporaries, per sample) and the peak
  resident memory of the process.

Timings are the best of several warm runs with block_until_ready; the machine's load
average is recorded with them.

    .venv/bin/python benchmarks/engine_speed.py [--sizes 2900 36000 360000] [--write]

``--write`` replaces the engine section of docs/benchmarks.md with the tables.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time

OUTPUTS = ("phi", "theta", "psi", "V", "alpha", "beta", "vn", "ve", "vd",
           "radar1_range", "radar1_bearing", "radar1_elevation",
           "radar2_range", "radar2_bearing", "radar2_elevation")
FREE = ("p.bias", "q.bias", "r.bias", "ax.bias", "ay.bias", "az.bias", "phi.bias", "psi.bias", "phi.scale")


def _best(fn, *args, repeats=7):
    import jax

    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        times.append(time.perf_counter() - t0)
    return min(times)


def _compile(lowered):
    t0 = time.perf_counter()
    c = lowered.compile()
    return c, time.perf_counter() - t0


def _memory(compiled, N):
    ma = compiled.memory_analysis()
    return (ma.argument_size_in_bytes + ma.output_size_in_bytes + ma.temp_size_in_bytes) / N


def _step_memory(compiled, N):
    # The step's arguments are the sweep's outputs (counted there): its outputs and temporaries.
    ma = compiled.memory_analysis()
    return (ma.output_size_in_bytes + ma.temp_size_in_bytes) / N


def measure(N: int, repeats: int) -> dict:
    import jax
    import jax.numpy as jnp
    import numpy as np

    import smoothid  # noqa: F401  (x64)
    from smoothid.aircraft.kinematic import kinematic_model
    from smoothid.aircraft.simulate import DEFAULT_RADARS, vsra_case
    from smoothid.engine import compiler, sweep
    from smoothid.engine.discretize import Discretization
    from smoothid.engine.gradient import profiled_gradient
    from smoothid.engine.information import profiled_information
    from smoothid.engine.joint import data_cost, joint_step, joint_sweep
    from smoothid.engine.problem import make_data, make_weights
    from smoothid.engine.smoother import SmootherOptions, rollout, smooth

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
    free = tuple(model.full_parameter_names.index(f) for f in FREE)
    del sim

    one = SmootherOptions(max_iterations=1)
    smooth_c, t_smooth = _compile(smooth.lower(model, disc, one, theta, data, weights, x0, w))
    sol = smooth_c(theta, data, weights, x0, w)
    grad_c, t_grad = _compile(profiled_gradient.lower(model, disc, theta, sol, data, weights))
    jsweep_c, t_jsweep = _compile(joint_sweep.lower(model, disc, free, theta, x0, w, data, weights))
    _, carry = jsweep_c(theta, x0, w, data, weights)
    jstep_c, t_jstep = _compile(joint_step.lower(carry, jnp.zeros(len(free))))
    cost_c, t_cost = _compile(data_cost.lower(model, disc, theta, x0, w, data, weights))
    t_joint = t_jsweep + t_jstep + t_cost
    idx = np.asarray(free)

    def joint_iteration():
        # The loop body of identify_segments for one segment (prior of the benchmark: none).
        out, carry = jsweep_c(theta, x0, w, data, weights)
        M, g = np.asarray(out["M"]), np.asarray(out["g"])
        d_theta = -np.linalg.lstsq(M, g, rcond=None)[0]
        st = jstep_c(carry, jnp.asarray(d_theta))
        return cost_c(jnp.asarray(theta).at[idx].add(d_theta), x0 + st["dx0"], w + st["dw"], data, weights)
    info_c, t_info = _compile(profiled_information.lower(model, disc, free, theta, sol, data, weights))

    # The parts of the smoother iteration, each compiled on its own with the same code.
    jit = compiler.jit
    roll = jit(lambda x0, w: rollout(model, disc, x0, w, theta, data))
    xs = roll(x0, w)
    B, nb = sweep.blocking(N)

    def linearise_only(xs, w):
        index, src = sweep.make_blocks(xs, w, data)

        def one_block(b):
            pre = sweep._prepare(model, disc, (), True, theta, weights, sweep._block_rows(b, src))
            return sum(jnp.sum(v) for v in pre.values())

        return jnp.sum(jax.lax.map(one_block, index["block"]))

    lin = jit(linearise_only)
    back = jit(lambda xs, w: sweep.backward(model, disc, (), True, theta, xs, w, data, weights,
                                            blocks=sweep.make_blocks(xs, w, data)))
    S0, Y0, _, _, stored = back(xs, w)
    out_jvp = sweep.output_jvp(model)

    def forward_only(S0, Y0, stored, xs, w):
        blocks = sweep.make_blocks(xs, w, data)
        dX0 = sweep.initial_correction(S0, Y0, weights.P0_inv, (weights.x0 - x0)[:, None])

        def post(blk, stb, dX, acc):
            dx = dX[:, :, 0]
            wt = stb["a"][:, :, 0] - jnp.einsum("bqj,bj->bq", stb["KA"], dx)
            lam = sweep.symmetric_matvec(stb["S"], dx) - stb["Y"][:, :, 0]
            (Hdx,) = out_jvp(blk["x"], dx.T, blk["u0"], blk["t"], theta)
            return (wt, lam), acc + jnp.sum(jnp.where(blk["mask"], Hdx, 0.0) ** 2)

        return sweep.forward_blocks(stored, blocks, dX0, post, jnp.zeros(()))

    fwd = jit(forward_only)
    parts = {
        "rollout": _best(roll, x0, w, repeats=repeats),
        "linearise": _best(lin, xs, w, repeats=repeats),
        "backward": _best(back, xs, w, repeats=repeats),
        "forward": _best(fwd, S0, Y0, stored, xs, w, repeats=repeats),
    }
    times = {
        "iteration": _best(smooth_c, theta, data, weights, x0, w, repeats=repeats),
        "joint": _best(joint_iteration, repeats=repeats),
        "information": _best(info_c, theta, sol, data, weights, repeats=repeats),
        "gradient": _best(grad_c, theta, sol, data, weights, repeats=repeats),
    }
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # MiB on Linux
    us = 1e6 / N
    return {
        "N": N,
        "compile_s": {"smoother": t_smooth, "gradient": t_grad, "joint": t_joint, "information": t_info},
        "us_per_sample": {k: v * us for k, v in times.items()},
        "parts_us_per_sample": {k: v * us for k, v in parts.items()},
        "engine_bytes_per_sample": {"smoother": _memory(smooth_c, N), "joint": _memory(jsweep_c, N) + _step_memory(jstep_c, N),
                                    "information": _memory(info_c, N)},
        "peak_memory_MiB": peak,
        "compiler_options": compiler.options(),
        "load": os.getloadavg(),
    }


def table(rows: list[dict]) -> str:
    head = ("| N | one smoother iteration | rollout | linearise | backward (incl. linearise) | forward |"
            " joint iteration, k = 9 | information sweep, k = 9 | gradient | load (1 min) |\n"
            "|---|---|---|---|---|---|---|---|---|---|")
    lines = ["Warm time per sample (us):", "", head]
    for r in rows:
        t, p = r["us_per_sample"], r["parts_us_per_sample"]
        lines.append(
            f"| {r['N']:,} | {t['iteration']:.2f} | {p['rollout']:.2f} | {p['linearise']:.2f} | {p['backward']:.2f} | "
            f"{p['forward']:.2f} | {t['joint']:.2f} | {t['information']:.2f} | {t['gradient']:.2f} | {r['load'][0]:.1f} |"
        )
    lines += ["", "Compile time (s) and memory:", "",
              "| N | compile: smoother / gradient / joint / information (s) | engine memory: smoother / joint /"
              " information (B per sample) | peak resident memory (MiB) |", "|---|---|---|---|"]
    for r in rows:
        c, m = r["compile_s"], r["engine_bytes_per_sample"]
        lines.append(
            f"| {r['N']:,} | {c['smoother']:.1f} / {c['gradient']:.1f} / {c['joint']:.1f} / {c['information']:.1f} | "
            f"{m['smoother']:,.0f} / {m['joint']:,.0f} / {m['information']:,.0f} | {r['peak_memory_MiB']:.0f} |"
        )
    return "\n".join(lines)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", type=int, nargs="*", default=[2900, 36000, 360000])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--one", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--write", action="store_true")
    args = ap.parse_args()
    if args.one:
        print(json.dumps(measure(args.one, args.repeats)))
        return
    rows = []
    for N in args.sizes:
        out = subprocess.run([sys.executable, __file__, "--one", str(N), "--repeats", str(args.repeats)],
                             capture_output=True, text=True, check=True)
        rows.append(json.loads(out.stdout.strip().splitlines()[-1]))
        print(json.dumps(rows[-1]), flush=True)
    md = table(rows)
    print(md)
    if args.write:
        from _doc import write_block

        write_block("engine-speed", "Engine speed",
                    "PYTHONPATH=src .venv/bin/python benchmarks/engine_speed.py --sizes 2900 36000 360000 --write", md)


if __name__ == "__main__":
    main()
