"""Joint Gauss-Newton strategy: one smoother sweep per parameter update (Eq. 9).

The nested loop of Sec. II converges the smoothing for every trial parameter vector before
the costate gradient and the rank-two update move the parameters. Eq. (9) itself is a Newton
step, ``theta_new = theta - J_thth^-1 J_th``; the paper approximates ``J_thth`` by rank-two
updates because it is "difficult to compute". Its Gauss-Newton form is not: the parameter
responses of the smoothed solution come out of the same backward information filter and
forward smoother as extra right-hand sides (:mod:`smoothid.engine.linear`). One sweep thus
gives both the accessory step of the states and noise (Appendix A) and the Schur-complement
step of the parameters, ``d_theta = -M^-1 g``, and the three are taken together, with the
states following through their responses: ``d_s = d_s0 + D d_theta``.

At a fixed point the step is zero, which is the stationarity of J in the initial state, the
noise and the parameters: the same optimum as the nested loop and as the augmented-state
smoother (tests compare them), reached with 9-state matrices only. A backtracking line search
on J keeps every iteration a descent. The iteration stops when the predicted decrease
``pred_s + 1/2 g' M^-1 g`` (both parts sums of squares) is below ``decrement_tol``, the rule
of every method. Standard errors are ``M^-1`` at the optimum, from the last sweep.
"""

from __future__ import annotations

import time
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from .discretize import Discretization
from .gradient import parameter_prior_cost
from .identify import IdentificationResult, IdentifyOptions, free_indices
from . import compiler, sweep
from .model import Model
from .problem import Data, Weights
from .smoother import discrete_map, outputs_along, residuals, rollout, smoothing_cost
from .uncertainty import parameter_statistics

__all__ = ["identify_joint"]


def _total_cost(model, disc, theta_full, x0, w, data, weights):
    xs = rollout(model, disc, x0, w, theta_full, data)
    nu = residuals(model, xs, theta_full, data)
    J = smoothing_cost(x0, w, nu, weights) + parameter_prior_cost(theta_full, weights)
    return jnp.where(jnp.isfinite(J), J, jnp.inf), xs, nu


@partial(compiler.jit, static_argnames=("model", "disc", "free", "max_halvings"))
def _iteration(model: Model, disc: Discretization, free: tuple, max_halvings: int, theta_full, x0, w,
               data: Data, weights: Weights):
    """One sweep at (theta, x0, w) and a line search along the joint Gauss-Newton step.

    The backward pass (:func:`smoothid.engine.sweep.backward`) linearises block by block and
    carries the state column and one column per free parameter; the Gram matrix of their
    optimal residuals comes out of the same pass (module docstring of ``sweep``), so the
    parameter step is known before the forward pass, which then carries only two columns:
    the state problem (for the costates and the predicted decrease) and the combined step
    ``d_s0 + D d_theta``.
    """
    idx = jnp.asarray(free)
    N = data.N
    n = model.n
    k = len(free)
    xs = rollout(model, disc, x0, w, theta_full, data)
    blocks = sweep.make_blocks(xs, w, data)
    S0, Y0, Cc, nu, st = sweep.backward(model, disc, free, True, theta_full, xs, w, data, weights,
                                        keep=True, gram=True, keep_y=1, blocks=blocks)
    J = smoothing_cost(x0, w, nu, weights) + parameter_prior_cost(theta_full, weights)
    J = jnp.where(jnp.isfinite(J), J, jnp.inf)
    Q_sqrt = weights.Q_sqrt
    E0 = jnp.concatenate([(weights.x0 - x0)[:, None], jnp.zeros((n, k))], axis=1)
    Gm = sweep.gram_from(Cc, S0, Y0, weights.P0_inv, E0)
    Th = weights.Theta_inv[jnp.ix_(idx, idx)]
    M = Gm[1:, 1:] + Th
    M = 0.5 * (M + M.T)
    g = Gm[1:, 0] + (weights.Theta_inv @ (theta_full - weights.theta0))[idx]
    d_theta = -jnp.linalg.solve(M, g)
    # Forward pass with two columns: the state problem and the combined step d_s0 + D d_theta.
    coef = jnp.concatenate([jnp.ones(1), d_theta])
    two = jnp.stack([jnp.eye(k + 1)[0], coef], axis=1)  # (r, 2)
    st2 = dict(Phi=st["Phi"], c=jnp.einsum("abir,rs->abis", st["c"], two), KA=st["KA"],
               a=jnp.einsum("abqr,rs->abqs", st["a"], two), S=st["S"], Y=st["Y"])
    dX0 = sweep.initial_correction(S0, Y0, weights.P0_inv, E0) @ two
    Q_pinv_sqrt = jnp.linalg.pinv(Q_sqrt, hermitian=True)
    out_jvp = sweep.output_jvp(model)

    def post(blk, stb, dX, acc):
        V = stb["a"] - jnp.einsum("bqj,bjs->bqs", stb["KA"], dX)  # A16, whitened, both columns
        lam = sweep.symmetric_matvec(stb["S"], dX[:, :, 0]) - stb["Y"][:, :, 0]  # A18, state column
        (Hdx,) = out_jvp(blk["x"], dX[:, :, 0].T, blk["u0"], blk["t"], theta_full)
        Hdx = jnp.where(blk["mask"], Hdx, 0.0)
        return (V, lam), acc + jnp.sum(Hdx * Hdx * weights.R_inv[:, None])

    (V, lam), hdx2 = sweep.forward_blocks(st2, blocks, dX0, post, jnp.zeros((), xs.dtype))
    V = sweep.unblock(V, N - 1)
    lam = sweep.unblock(lam, N)
    # Predicted decrease: the state part (A8 with theta fixed) plus the parameter part.
    dv0 = V[:, :, 0] - w @ Q_pinv_sqrt
    pred_s = 0.5 * (dX0[:, 0] @ weights.P0_inv @ dX0[:, 0] + jnp.sum(dv0 * dv0) + hdx2)
    pred = pred_s + 0.5 * g @ (-d_theta)
    dx0 = dX0[:, 1]
    dw = V[:, :, 1] @ Q_sqrt - w

    def trial(alpha):
        th = theta_full.at[idx].add(alpha * d_theta)
        return _total_cost(model, disc, th, x0 + alpha * dx0, w + alpha * dw, data, weights)[0]

    def cond(c):
        alpha, j, ok, _ = c
        return jnp.logical_and(~ok, j < max_halvings)

    def body(c):
        alpha, j, _, _ = c
        J_t = trial(alpha)
        ok = J_t <= J - 1e-4 * pred * (2 * alpha - alpha**2)
        return jnp.where(ok, alpha, 0.5 * alpha), j + 1, ok, J_t

    alpha, _, ok, J_new = jax.lax.while_loop(cond, body, (jnp.array(1.0), jnp.array(0), jnp.array(False), J))
    return dict(J=J, pred=pred, alpha=alpha, accepted=ok, J_new=J_new, d_theta=d_theta, dx0=dx0, dw=dw,
                M=M, g=g, lam=lam, xs=xs, nu=nu)


def identify_joint(
    model: Model,
    data: Data,
    weights: Weights,
    estimate,
    theta_init=None,
    x0_start=None,
    w_start=None,
    options: IdentifyOptions = IdentifyOptions(),
    progress=None,
) -> IdentificationResult:
    """Identify by joint Gauss-Newton sweeps (module docstring); same result object as ``identify``."""
    t_start = time.perf_counter()
    free = tuple(int(i) for i in free_indices(model, estimate))
    theta = jnp.asarray(weights.theta0 if theta_init is None else theta_init, dtype=float)
    theta_initial = np.asarray(theta)
    x0 = jnp.asarray(weights.x0 if x0_start is None else x0_start, dtype=float)
    w = jnp.zeros((data.N - 1, model.q)) if w_start is None else jnp.asarray(w_start, dtype=float)
    disc = options.discretization
    halvings = options.smoother.max_halvings
    key = ("joint-aot", disc, free, halvings, data.N, tuple(x0.shape), tuple(w.shape))
    t0 = time.perf_counter()
    if key not in model._cache:
        model._cache[key] = _iteration.lower(model, disc, free, halvings, theta, x0, w, data, weights).compile()
    step = model._cache[key]
    compile_time = time.perf_counter() - t0

    history, message, converged = [], "maximum number of iterations reached", False
    it = 0
    sweeps = 0
    out = None
    for it in range(options.bfgs.max_iterations + 1):
        out = step(theta, x0, w, data, weights)
        sweeps += 1
        J, pred = float(out["J"]), float(out["pred"])
        history.append(J)
        if progress:
            progress("iteration", it, J)
        if pred <= options.bfgs.decrement_tol:
            converged, message = True, "expected further decrease of the cost below decrement_tol"
            break
        if it == options.bfgs.max_iterations:
            break
        if not bool(out["accepted"]):
            message = "line search could not decrease the cost (at the limit of precision)"
            converged = pred <= 1e3 * options.bfgs.decrement_tol
            break
        a = float(out["alpha"])
        theta = theta.at[jnp.asarray(free)].add(a * out["d_theta"])
        x0 = x0 + a * out["dx0"]
        w = w + a * out["dw"]

    M = np.asarray(out["M"])
    typical = np.ones(len(free))
    stats = parameter_statistics(M, typical, list(estimate))
    theta_np = np.asarray(theta)
    xs = np.asarray(out["xs"])
    y = np.asarray(outputs_along(model, out["xs"], data.u, theta, data.t))
    mask = np.asarray(data.mask)
    g = np.asarray(out["g"])
    total = time.perf_counter() - t_start
    return IdentificationResult(
        model=model, names=tuple(estimate), estimates=theta_np[list(free)], stderr=stats.stderr,
        correlation=stats.correlation, covariance=stats.covariance, theta_full=theta_np,
        initial_theta_full=theta_initial, time=np.asarray(data.t), states=xs, noise=np.asarray(w),
        costates=np.asarray(out["lam"]), outputs=y, residuals=np.where(mask, np.asarray(out["nu"]), np.nan),
        cost=float(out["J"]), cost_history=history, gradient=g,
        gradient_norm=float(np.max(np.abs(g * np.sqrt(np.clip(np.diag(stats.covariance), 0, None))))) if len(free) else 0.0,
        iterations=it, smoothings=sweeps, smoother_iterations=sweeps, converged=converged, message=message,
        warnings=list(stats.warnings), compile_time=compile_time, run_time=total - compile_time,
        condition_number=stats.condition_number, passes=sweeps, state_dimension=model.n, method="smoothing-joint",
    )
