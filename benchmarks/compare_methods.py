"""The five identification methods side by side on the simulated VSRA case (issue 4).

For each method and each sample count: compile time (first call) and warm run time (second
call, kernels compiled), iterations, smoother or filter passes, the largest state dimension
solved, each parameter's error against the truth in units of its reported standard error,
and the RMS of those normalised errors over the nine parameters. All methods use the same
problem (model, weights, starting point) and the same stopping rule (expected further
decrease of J below ``decrement_tol``; the one-smoothing methods stop on the smoother's
predicted decrease).

    .venv/bin/python benchmarks/compare_methods.py [--factors 1 10] [--write]

Where installed (``pip install -e .[bench]``), it also times dynamax's
``extended_kalman_smoother`` against one iteration of our smoother on the same model and
data, and aeroid's filter-error identification against ours.
"""

from __future__ import annotations

import argparse
import json
import time
import tomllib
from pathlib import Path

import numpy as np

METHODS = ("smoothing", "smoothing-nested", "augmented", "smack", "filter-error", "output-error")


def _problem(factor: int, seed: int = 0):
    from smoothid.aircraft.simulate import vsra_case
    from smoothid.check import build_problem
    from smoothid.io import config_from_dict, read_record

    sim = vsra_case(seed=seed, rate_hz=20.0 * factor)
    cfg = config_from_dict(tomllib.loads(sim.config_toml()))
    return sim, build_problem(read_record(sim.data, cfg), cfg)


def run_one(method: str, factor: int) -> dict:
    from smoothid.check import CheckOptions
    from smoothid.methods import run_method

    from dataclasses import replace

    sim, problem = _problem(factor)
    opts = CheckOptions().identify
    label = method
    if method == "smoothing-nested":  # the loop of Sec. II as printed: BFGS (B5) on the profiled cost
        method, opts = "smoothing", replace(opts, strategy="nested")
    t0 = time.perf_counter()
    first = run_method(method, problem, opts)
    first_wall = time.perf_counter() - t0
    t0 = time.perf_counter()
    res = run_method(method, problem, opts)
    warm_wall = time.perf_counter() - t0
    truth = np.array([sim.errors[n] for n in res.names])
    z = (res.estimates - truth) / res.stderr
    return {
        "method": label,
        "N": int(problem.data.N),
        "compile_s": first.compile_time,
        "first_wall_s": first_wall,
        "warm_wall_s": warm_wall,
        "iterations": int(res.iterations),
        "passes": int(res.passes),
        "smoothings": int(res.smoothings),
        "state_dimension": int(res.state_dimension),
        "converged": bool(res.converged),
        "normalised_errors": {n: float(v) for n, v in zip(res.names, z)},
        "rms_normalised_error": float(np.sqrt(np.mean(z**2))),
        "cost": float(res.cost),
    }


def outside_dynamax(factor: int) -> dict | None:
    """One pass of dynamax's extended Kalman smoother vs one iteration of our smoother."""
    try:
        from dynamax.nonlinear_gaussian_ssm import ParamsNLGSSM, extended_kalman_smoother
    except Exception:  # not installed: optional bench extra
        return None
    import jax
    import jax.numpy as jnp

    from smoothid.engine.smoother import SmootherOptions, discrete_map, smooth

    sim, problem = _problem(factor)
    model, data, weights = problem.model, problem.data, problem.weights
    from smoothid.check import CheckOptions

    disc = CheckOptions().identify.discretization
    f_d = discrete_map(model, disc)
    theta_full = model.default_full_parameters()
    theta = model.split(theta_full)[0]
    G = jax.jacfwd(f_d, argnums=3)
    u = data.u
    # dynamax wants additive noise: use G Q G' at each step, evaluated at the nominal state.
    dt = float(data.dt[0])

    def dyn(x, inp):
        u0, u1, t = inp[:6], inp[6:12], inp[12]
        return f_d(x, u0, u1, jnp.zeros(6), theta, t, dt)

    def emit(x, inp):
        return model.outputs_with_errors(x, inp[:6], theta_full, inp[12])

    x0 = jnp.asarray(problem.x0_guess)
    Qd = G(x0, u[0], u[1], jnp.zeros(6), theta, 0.0, dt) @ weights.Q @ G(x0, u[0], u[1], jnp.zeros(6), theta, 0.0, dt).T
    params = ParamsNLGSSM(
        initial_mean=x0, initial_covariance=jnp.diag(1.0 / jnp.diag(weights.P0_inv)),
        dynamics_function=dyn, dynamics_covariance=Qd + 1e-12 * jnp.eye(9),
        emission_function=emit, emission_covariance=jnp.diag(1.0 / weights.R_inv),
    )
    inputs = jnp.concatenate([u, jnp.concatenate([u[1:], u[-1:]]), data.t[:, None]], axis=1)
    ys = jnp.where(data.mask, data.z, jnp.nan)
    ys = jnp.nan_to_num(ys)  # dynamax has no missing-data mask; the VSRA case has none
    eks = jax.jit(lambda ys: extended_kalman_smoother(params, ys, inputs=inputs))
    t0 = time.perf_counter()
    jax.block_until_ready(eks(ys))
    compile_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    jax.block_until_ready(eks(ys))
    eks_s = time.perf_counter() - t0
    one = SmootherOptions(max_iterations=1)
    ours = smooth.lower(model, disc, one, theta_full, data, weights, x0, jnp.zeros((data.N - 1, 6))).compile()
    jax.block_until_ready(ours(theta_full, data, weights, x0, jnp.zeros((data.N - 1, 6))))
    t0 = time.perf_counter()
    jax.block_until_ready(ours(theta_full, data, weights, x0, jnp.zeros((data.N - 1, 6))))
    ours_s = time.perf_counter() - t0
    return {"N": int(data.N), "dynamax_eks_s": eks_s, "dynamax_compile_s": compile_s, "smoothid_iteration_s": ours_s}


def outside_aeroid(factor: int) -> dict | None:
    """aeroid integrates a Python model sample by sample; its timing needs the NumPy port of the
    model in benchmarks/aeroid_vsra.py, run on its own (about 2 minutes for 10 s of data)."""
    try:
        import aeroid  # noqa: F401
    except Exception:
        return None
    return {"note": "aeroid installed: run benchmarks/aeroid_vsra.py for its timing"}


def table(rows: list[dict]) -> str:
    names = list(rows[0]["normalised_errors"])
    head = ("| method | N | compile (s) | run, warm (s) | iterations | passes | state dim. | "
            + " | ".join(names) + " | RMS |")
    sep = "|" + "---|" * (8 + len(names))
    lines = [head, sep]
    for r in rows:
        z = " | ".join(f"{r['normalised_errors'][n]:+.2f}" for n in names)
        lines.append(
            f"| {r['method']} | {r['N']:,} | {r['compile_s']:.1f} | {r['warm_wall_s']:.2f} | {r['iterations']} | "
            f"{r['passes']} | {r['state_dimension']} | {z} | {r['rms_normalised_error']:.2f} |"
        )
    return "\n".join(lines)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--factors", type=int, nargs="*", default=[1, 10])
    ap.add_argument("--methods", nargs="*", default=list(METHODS))
    ap.add_argument("--write", action="store_true")
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--outside-only", action="store_true", help="only the outside implementations")
    args = ap.parse_args()
    rows, outside = [], []
    for factor in args.factors:
        for m in ([] if args.outside_only else args.methods):
            r = run_one(m, factor)
            rows.append(r)
            print(json.dumps(r), flush=True)
        for fn in (outside_dynamax, outside_aeroid):
            o = fn(factor)
            if o is not None:
                outside.append(o)
                print(json.dumps(o), flush=True)
    if not rows:
        return
    md = table(rows)
    print(md)
    if args.json:
        args.json.write_text(json.dumps({"rows": rows, "outside": outside}, indent=2))
    if args.write:
        from _doc import write_block

        write_block("compare-methods", "Methods compared", ".venv/bin/python benchmarks/compare_methods.py --write", md)

if __name__ == "__main__":
    main()
