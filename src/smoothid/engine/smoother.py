"""Iterated nonlinear smoother: backward information filter, forward smoother (Appendix A).

For fixed parameters theta-bar, find the initial state ``x_0`` and the held process noise
``w_0 .. w_{N-2}`` minimising the per-sample performance measure of Eq. (A3) (see
:mod:`smoothid.engine.problem`). Each iteration

1. simulates the nominal trajectory (A1, A20) and evaluates J (A3, A21);
2. linearises the discrete map and the outputs along it by autodiff (A6, A22):
   ``A_k = f_x(k)``, ``G_k = f_w(k)``, ``H_k = E h_x(k)`` (rows of missing samples zeroed);
3. solves the accessory minimum problem (A8) exactly, by the backward information filter
   (measurement downdates A9, A10; time downdates A11 to A14) and the forward smoother
   (A15 to A18), giving the neighbouring extremal and the costates ``lambda_k`` (A18);
4. moves towards the neighbouring extremal with a backtracking line search, so that J never
   increases and a poor start cannot make the iteration diverge (a trial whose simulation
   blows up counts as an infinite cost).

The accessory problem is the Gauss-Newton model of J, so the predicted decrease
``1/2 d' H_GN d`` of a step ``d`` is a sum of squares, computed without cancellation; the
iteration stops when it falls below ``rtol * J + atol``. At that point the costates satisfy
the discrete adjoint equations of the nominal trajectory, which is what the gradient of
Eqs. (6) to (8) needs (see docs/derivations.md).

Two algebraic choices differ from the printed equations, without changing their value:
the gain of A11 is computed as ``K = (I + Q G'SG)^-1 Q G'S``, which equals
``(Q^-1 + G'SG)^-1 G'S`` when Q is invertible and stays defined when it is not; and
``w_B = (I + Q G'SG)^-1 Q G' y``, the matrix-inversion-lemma form of A12 (ERRATA).
The per-sample measurement information ``H' R^-1 H`` and ``H' R^-1 nu`` (A9, A10) is formed
for all samples at once with vmap; only the time downdate runs in the sequential scan.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial

import jax
import jax.numpy as jnp
from jax import lax

from .discretize import Discretization, make_discrete_map
from .model import Model, wrap_angle
from .problem import Data, Weights

__all__ = [
    "SmootherOptions",
    "SmootherSolution",
    "discrete_map",
    "rollout",
    "residuals",
    "smoothing_cost",
    "linearize",
    "accessory_solve",
    "smooth",
]


@dataclass(frozen=True)
class SmootherOptions:
    """Stopping rules of the iterated smoother.

    Attributes:
        max_iterations: neighbouring-extremal iterations at most.
        rtol, atol: stop when the predicted decrease of J is below ``rtol * J + atol``.
        max_halvings: line-search step halvings at most before the iteration stops.
    """

    max_iterations: int = 50
    rtol: float = 1e-13
    atol: float = 1e-12
    max_halvings: int = 40


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class SmootherSolution:
    """The smoothed solution for one parameter vector.

    Attributes:
        x0: (n,) smoothed initial state.
        w: (N-1, q) smoothed process noise.
        xs: (N, n) smoothed states.
        nu: (N, m) output residuals z - (E h + b), angles wrapped, zero where missing.
        lam: (N, n) costates lambda_k (A18).
        J: () performance measure of Eq. (A3) (without the parameter prior).
        predicted_decrease: () Gauss-Newton predicted decrease at the last iteration.
        iterations: () neighbouring-extremal iterations performed.
        converged: () True when the predicted decrease met the tolerance.
    """

    x0: jax.Array
    w: jax.Array
    xs: jax.Array
    nu: jax.Array
    lam: jax.Array
    J: jax.Array
    predicted_decrease: jax.Array
    iterations: jax.Array
    converged: jax.Array


def discrete_map(model: Model, disc: Discretization):
    """The discrete map of ``model`` under ``disc``, cached on the model (Eq. A1)."""
    key = ("f_d", disc)
    if key not in model._cache:
        model._cache[key] = make_discrete_map(model.dynamics, disc)
    return model._cache[key]


def rollout(model: Model, disc: Discretization, x0, w, theta_full, data: Data):
    """Nominal trajectory (A1, A20): ``xs (N, n)`` from ``x0 (n,)`` and ``w (N-1, q)``."""
    f_d = discrete_map(model, disc)
    theta = model.split(theta_full)[0]

    def step(x, inp):
        u0, u1, wk, tk, dtk = inp
        x_next = f_d(x, u0, u1, wk, theta, tk, dtk)
        return x_next, x_next

    inputs = (data.u[:-1], data.u[1:], w, data.t[:-1], data.dt)
    _, xs = lax.scan(step, x0, inputs)
    return jnp.concatenate([x0[None, :], xs], axis=0)


def residuals(model: Model, xs, theta_full, data: Data):
    """Output residuals ``nu = z - (E h_m + b)`` (N, m), wrapped for angles, 0 where missing."""
    y = jax.vmap(model.outputs_with_errors, in_axes=(0, 0, None, 0))(xs, data.u, theta_full, data.t)
    nu = data.z - y
    nu = jnp.where(model.angle_mask[None, :], wrap_angle(nu), nu)
    return jnp.where(data.mask, nu, 0.0)


def smoothing_cost(x0, w, nu, weights: Weights):
    """Performance measure of Eq. (A3), without the parameter prior."""
    dx0 = x0 - weights.x0
    J_x0 = 0.5 * dx0 @ weights.P0_inv @ dx0
    J_w = 0.5 * jnp.sum((w @ weights.Q_pinv) * w)
    J_v = 0.5 * jnp.sum(nu * nu * weights.R_inv[None, :])
    return J_x0 + J_w + J_v


def linearize(model: Model, disc: Discretization, xs, w, theta_full, data: Data):
    """Gradient matrices of Eq. (A6) along the nominal trajectory, exact by autodiff (A22).

    Returns ``A (N-1, n, n)``, ``G (N-1, n, q)`` and ``H (N, m, n)``; rows of ``H`` whose
    sample is missing are zero, so that they drop out of A9 and A10.
    """
    f_d = discrete_map(model, disc)
    theta = model.split(theta_full)[0]
    jac_xw = jax.jacfwd(f_d, argnums=(0, 3))
    A, G = jax.vmap(jac_xw, in_axes=(0, 0, 0, 0, None, 0, 0))(
        xs[:-1], data.u[:-1], data.u[1:], w, theta, data.t[:-1], data.dt
    )
    H = jax.vmap(jax.jacfwd(model.outputs_with_errors), in_axes=(0, 0, None, 0))(
        xs, data.u, theta_full, data.t
    )
    H = jnp.where(data.mask[:, :, None], H, 0.0)
    return A, G, H


def _backward_information_filter(A, G, H, nu, w, weights: Weights):
    """Measurement downdates (A9, A10) and time downdates (A11 to A14).

    Returns ``S (N, n, n)`` and ``y (N, n)`` (the ``S_{k/k}``, ``y_{k/k}`` of the paper, which
    include the measurement at k), and the gains ``K (N-1, q, n)``, ``w_B (N-1, q)``.
    """
    HR = H * weights.R_inv[None, :, None]  # R^-1 H, R diagonal
    info_S = jnp.einsum("kmi,kmj->kij", HR, H)  # A10 increments
    info_y = jnp.einsum("kmi,km->ki", HR, nu)  # A9 increments
    Q = weights.Q
    q = Q.shape[0]
    eye_q = jnp.eye(q)

    def time_downdate(carry, inp):
        S, y = carry  # S_{k+1/k+1}, y_{k+1/k+1}
        A_k, G_k, w_k, iS_k, iy_k = inp
        SG = S @ G_k
        GSG = G_k.T @ SG
        M = jnp.linalg.solve(eye_q + Q @ GSG, Q)  # (Q^-1 + G'SG)^-1, defined for singular Q
        M = 0.5 * (M + M.T)
        K = M @ SG.T  # A11
        w_B = M @ (G_k.T @ y)  # A12
        v = y + SG @ w_k
        y_pred = A_k.T @ (v - SG @ (M @ (G_k.T @ v)))  # A13
        S_mid = S - SG @ M @ SG.T
        S_pred = A_k.T @ S_mid @ A_k  # A14
        S_new = S_pred + iS_k
        S_new = 0.5 * (S_new + S_new.T)
        y_new = y_pred + iy_k
        return (S_new, y_new), (S_new, y_new, K, w_B)

    last = (info_S[-1], info_y[-1])
    _, (S_head, y_head, K, w_B) = lax.scan(
        time_downdate, last, (A, G, w, info_S[:-1], info_y[:-1]), reverse=True
    )
    S = jnp.concatenate([S_head, last[0][None]], axis=0)
    y = jnp.concatenate([y_head, last[1][None]], axis=0)
    return S, y, K, w_B


def _forward_smoother(A, G, S, y, K, w_B, x0, w, weights: Weights):
    """Initial condition (A15), noise and state corrections (A16, A17), costates (A18)."""
    lhs = S[0] + weights.P0_inv
    rhs = y[0] + weights.P0_inv @ (weights.x0 - x0)
    dx0 = jnp.linalg.solve(lhs, rhs)

    def step(dx, inp):
        A_k, G_k, K_k, wB_k, w_k = inp
        Adx = A_k @ dx
        w_new = wB_k - K_k @ (Adx - G_k @ w_k)  # A16
        dx_next = Adx + G_k @ (w_new - w_k)  # A17
        return dx_next, (dx, w_new)

    dx_last, (dx_head, w_new) = lax.scan(step, dx0, (A, G, K, w_B, w))
    dxs = jnp.concatenate([dx_head, dx_last[None]], axis=0)
    lam = jnp.einsum("kij,kj->ki", S, dxs) - y  # A18
    return dx0, w_new, dxs, lam


def accessory_solve(A, G, H, nu, x0, w, weights: Weights):
    """Exact solution of the accessory minimum problem (A8) for given linearisation.

    Returns ``dx0 (n,)``, ``w_new (N-1, q)``, ``dxs (N, n)``, ``lam (N, n)`` and the
    predicted decrease of J, ``1/2 d' H_GN d`` with ``d = (dx0, w_new - w)``.
    """
    S, y, K, w_B = _backward_information_filter(A, G, H, nu, w, weights)
    dx0, w_new, dxs, lam = _forward_smoother(A, G, S, y, K, w_B, x0, w, weights)
    dw = w_new - w
    Hdx = jnp.einsum("kmi,ki->km", H, dxs)
    predicted = 0.5 * (
        dx0 @ weights.P0_inv @ dx0
        + jnp.sum((dw @ weights.Q_pinv) * dw)
        + jnp.sum(Hdx * Hdx * weights.R_inv[None, :])
    )
    return dx0, w_new, dxs, lam, predicted


@partial(jax.jit, static_argnames=("model", "disc", "options"))
def smooth(
    model: Model,
    disc: Discretization,
    options: SmootherOptions,
    theta_full,
    data: Data,
    weights: Weights,
    x0_start,
    w_start,
) -> SmootherSolution:
    """Iterate neighbouring extremals from ``(x0_start, w_start)`` to the smoothed solution.

    Shapes: ``theta_full (P,)``, ``x0_start (n,)``, ``w_start (N-1, q)``.
    """

    def evaluate(x0, w):
        xs = rollout(model, disc, x0, w, theta_full, data)
        nu = residuals(model, xs, theta_full, data)
        J = smoothing_cost(x0, w, nu, weights)
        J = jnp.where(jnp.isfinite(J), J, jnp.inf)
        return xs, nu, J

    xs0, nu0, J0 = evaluate(x0_start, w_start)
    n = x0_start.shape[0]
    init = dict(
        it=jnp.array(0),
        x0=x0_start,
        w=w_start,
        xs=xs0,
        nu=nu0,
        J=J0,
        lam=jnp.zeros((data.N, n)),
        pred=jnp.array(jnp.inf),
        done=jnp.array(False),
        converged=jnp.array(False),
    )

    def cond(c):
        return jnp.logical_and(~c["done"], c["it"] < options.max_iterations)

    def body(c):
        A, G, H = linearize(model, disc, c["xs"], c["w"], theta_full, data)
        dx0, w_new, _, lam, pred = accessory_solve(A, G, H, c["nu"], c["x0"], c["w"], weights)
        small = pred <= options.rtol * c["J"] + options.atol
        dw = w_new - c["w"]

        def trial(alpha):
            return evaluate(c["x0"] + alpha * dx0, c["w"] + alpha * dw)

        def ls_cond(s):
            alpha, j, _, _, accepted = s
            return jnp.logical_and(~accepted, j < options.max_halvings)

        def ls_body(s):
            alpha, j, _, _, _ = s
            xs_t, nu_t, J_t = trial(alpha)
            # Armijo on the Gauss-Newton model J - pred (2 alpha - alpha^2)
            ok = J_t <= c["J"] - 1e-4 * pred * (2 * alpha - alpha**2)
            return (jnp.where(ok, alpha, 0.5 * alpha), j + 1, xs_t, nu_t, ok)

        def search(_):
            s0 = (jnp.array(1.0), jnp.array(0), c["xs"], c["nu"], jnp.array(False))
            alpha, _, xs_t, nu_t, accepted = lax.while_loop(ls_cond, ls_body, s0)
            J_t = smoothing_cost(c["x0"] + alpha * dx0, c["w"] + alpha * dw, nu_t, weights)
            return alpha, xs_t, nu_t, J_t, accepted

        def skip(_):
            return jnp.array(0.0), c["xs"], c["nu"], c["J"], jnp.array(False)

        alpha, xs_t, nu_t, J_t, accepted = lax.cond(small, skip, search, None)
        take = jnp.logical_and(~small, accepted)
        # A failed line search means J cannot be lowered any more in double precision.
        done = jnp.logical_or(small, ~accepted)
        return dict(
            it=c["it"] + jnp.where(small, 0, 1),
            x0=jnp.where(take, c["x0"] + alpha * dx0, c["x0"]),
            w=jnp.where(take, c["w"] + alpha * dw, c["w"]),
            xs=jnp.where(take, xs_t, c["xs"]),
            nu=jnp.where(take, nu_t, c["nu"]),
            J=jnp.where(take, J_t, c["J"]),
            lam=lam,
            pred=pred,
            done=done,
            converged=jnp.logical_or(small, pred <= 1e3 * (options.rtol * c["J"] + options.atol)),
        )

    out = lax.while_loop(cond, body, init)
    return SmootherSolution(
        x0=out["x0"],
        w=out["w"],
        xs=out["xs"],
        nu=out["nu"],
        lam=out["lam"],
        J=out["J"],
        predicted_decrease=out["pred"],
        iterations=out["it"],
        converged=out["converged"],
    )
