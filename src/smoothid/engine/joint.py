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
from .cache import KERNELS
from .identify import IdentifyOptions, free_indices
from .linalg import jacobi_solve, symmetrize
from .linear import gram, multi_rhs_smooth
from .model import Model
from .problem import Data, Weights
from .quasinewton import precision_status
from .result import IdentificationResult
from .smoother import discrete_map, residuals, rollout, smoothing_cost
from .status import Status
from .uncertainty import parameter_statistics

__all__ = ["identify_joint"]


def _total_cost(model, disc, theta_full, x0, w, data, weights):
    xs = rollout(model, disc, x0, w, theta_full, data)
    nu = residuals(model, xs, theta_full, data)
    J = smoothing_cost(x0, w, nu, weights) + parameter_prior_cost(theta_full, weights)
    return jnp.where(jnp.isfinite(J), J, jnp.inf), xs, nu


def _jacobians(model, disc, theta_full, idx, xs, w, data):
    """A, G, Ft (d f_d by x, w, free theta) and H, Ht (d(E h + b) by x, free theta), each map
    differentiated once with all its tangents together; missing output rows zeroed."""
    f_d = discrete_map(model, disc)

    def step(x, wk, tf, u0, u1, t, dt):
        return f_d(x, u0, u1, wk, model.split(theta_full.at[idx].set(tf))[0], t, dt)

    def out(x, tf, u, t):
        return model.outputs_with_errors(x, u, theta_full.at[idx].set(tf), t)

    tf0 = theta_full[idx]
    A, G, Ft = jax.vmap(jax.jacfwd(step, argnums=(0, 1, 2)), in_axes=(0, 0, None, 0, 0, 0, 0))(
        xs[:-1], w, tf0, data.u[:-1], data.u[1:], data.t[:-1], data.dt
    )
    H, Ht = jax.vmap(jax.jacfwd(out, argnums=(0, 1)), in_axes=(0, None, 0, 0))(xs, tf0, data.u, data.t)
    m = data.mask[:, :, None]
    return A, G, jnp.where(m, H, 0.0), Ft, jnp.where(m, Ht, 0.0)


@partial(jax.jit, static_argnames=("model", "disc", "free", "max_halvings"))
def _iteration(model: Model, disc: Discretization, free: tuple, max_halvings: int, theta_full, x0, w,
               data: Data, weights: Weights):
    """One sweep at (theta, x0, w) and a line search along the joint Gauss-Newton step."""
    idx = jnp.asarray(free)
    J, xs, nu = _total_cost(model, disc, theta_full, x0, w, data, weights)
    A, G, H, Ft, Ht = _jacobians(model, disc, theta_full, idx, xs, w, data)
    Q_sqrt = weights.Q_sqrt
    Gt = jnp.einsum("kiq,qr->kir", G, Q_sqrt)
    Gw = jnp.einsum("kiq,kq->ki", G, w)
    k = len(free)
    n = A.shape[1]
    C = jnp.concatenate([-Gw[:, :, None], Ft], axis=2)
    Rho = jnp.concatenate([nu[:, :, None], -Ht], axis=2)
    E0 = jnp.concatenate([(weights.x0 - x0)[:, None], jnp.zeros((n, k))], axis=1)
    dX, V, S, Y = multi_rhs_smooth(A, Gt, H, weights.R_inv, weights.P0_inv, C, Rho, E0)
    Gm = gram(dX, V, H, weights.R_inv, weights.P0_inv, Rho, E0)
    Th = weights.Theta_inv[jnp.ix_(idx, idx)]
    M = Gm[1:, 1:] + Th
    M = symmetrize(M)
    g = Gm[1:, 0] + (weights.Theta_inv @ (theta_full - weights.theta0))[idx]
    d_theta = -jacobi_solve(M, g)  # an unidentifiable parameter (zero row of M) stays where it is
    # Predicted decrease: the state part (A8 with theta fixed) plus the parameter part.
    Q_pinv_sqrt = jnp.linalg.pinv(Q_sqrt, hermitian=True)
    v_now = w @ Q_pinv_sqrt
    dv0 = V[:, :, 0] - v_now
    Hdx0 = jnp.einsum("kmi,ki->km", H, dX[:, :, 0])
    pred_s = 0.5 * (dX[0, :, 0] @ weights.P0_inv @ dX[0, :, 0] + jnp.sum(dv0 * dv0)
                    + jnp.sum(Hdx0 * Hdx0 * weights.R_inv[None, :]))
    pred = pred_s + 0.5 * g @ (-d_theta)
    dx0 = dX[0, :, 0] + dX[0, :, 1:] @ d_theta
    v_new = V[:, :, 0] + jnp.einsum("kqp,p->kq", V[:, :, 1:], d_theta)
    dw = v_new @ Q_sqrt - w
    lam = jnp.einsum("kij,kj->ki", S, dX[:, :, 0]) - Y[:, :, 0]  # A18 of the state column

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
    shapes = (data.N, data.z.shape[1], tuple(x0.shape), tuple(w.shape))
    t0 = time.perf_counter()
    step = KERNELS.get(("joint", model, disc, free, halvings, shapes),
                       lambda: _iteration.lower(model, disc, free, halvings, theta, x0, w, data, weights).compile())
    compile_time = time.perf_counter() - t0

    history, status = [], Status.MAX_ITERATIONS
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
            status = Status.DECREMENT
            break
        if it == options.bfgs.max_iterations:
            break
        if not bool(out["accepted"]):
            status = precision_status(pred, options.bfgs.decrement_tol)
            break
        a = float(out["alpha"])
        theta = theta.at[jnp.asarray(free)].add(a * out["d_theta"])
        x0 = x0 + a * out["dx0"]
        w = w + a * out["dw"]

    M = np.asarray(out["M"])
    stats = parameter_statistics(M, np.ones(len(free)), list(estimate))
    g = np.asarray(out["g"])
    total = time.perf_counter() - t_start
    gnorm = float(np.max(np.abs(g * np.sqrt(np.clip(np.diag(stats.covariance), 0, None))))) if len(free) else 0.0
    return IdentificationResult.build(
        model=model, data=data, names=estimate, theta_full=np.asarray(theta), initial_theta_full=theta_initial,
        states=out["xs"], noise=w, costates=out["lam"], cost=float(out["J"]), cost_history=history,
        statistics=stats, status=status, gradient=g, gradient_norm=gnorm,
        stats=dict(iterations=it, smoothings=sweeps, smoother_iterations=sweeps, passes=sweeps,
                   state_dimension=model.n, compile_time=compile_time, run_time=total - compile_time),
        method="smoothing-joint",
    )
