"""Gauss-Newton information of the profiled cost in one backward-forward sweep.

Near the smoothed solution, write the weighted residuals of Eq. (3) as ``r(s, theta)`` with
``s = (x_0, w)``; J = 1/2 |r|^2. The Gauss-Newton Hessian of the profiled cost
``J*(theta) = min_s J`` is the Schur complement

    M = Jt' Jt - Jt' Js (Js' Js)^-1 Js' Jt + Theta^-1,

i.e. ``M_ij = r_i' r_j`` (plus the prior) where ``r_i`` is the residual left after the best
``ds`` compensates a unit change of parameter ``i``:

    min over dx_0, dv   |P0^1/2 dx_0|^2 + sum_k |dv_k|^2 + sum_k |R^-1/2 (-Ht_k e_i - H_k dx_k)|^2
    subject to          dx_{k+1} = A_k dx_k + Gt_k dv_k + Ft_k e_i,

with ``Ft_k = d f_d / d theta`` and ``Ht_k = d (E h_m + b) / d theta`` at the smoothed
trajectory, ``Gt = G Q^1/2`` (whitened noise). This is the accessory problem (A8) of
Appendix A with the parameter change as a known forcing; it is solved for all free parameters
at once by the backward information filter (A9 to A14, with the forcing adding ``-S~ c`` to
the bracket of A13) and the forward smoother (A15 to A17) carrying ``k`` right-hand sides.
The Riccati matrices are shared, so the cost is one sweep of matrix-times-(n x k) products.

``M`` is the Fisher information of the parameters in the linearised problem: its inverse is
the Cramer-Rao bound, the covariance of :mod:`smoothid.engine.uncertainty`. It omits only the
second-order terms (residuals times second derivatives of f_d and h_m) that a finite
difference of the exact gradient would include; the two are compared in the tests.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
from jax import lax

from .discretize import Discretization
from .model import Model
from .problem import Data, Weights
from .smoother import SmootherSolution, _mm, _spd_solve, discrete_map, linearize

__all__ = ["profiled_information"]


def _parameter_jacobians(model: Model, disc: Discretization, theta_full, free, xs, w, data: Data):
    """``Ft (N-1, n, k)`` and ``Ht (N, m, k)``: d f_d and d(E h + b) by the free parameters."""
    f_d = discrete_map(model, disc)
    free = jnp.asarray(free)

    def with_free(tf):
        return theta_full.at[free].set(tf)

    def step(x, u0, u1, wk, t, dt, tf):
        return f_d(x, u0, u1, wk, model.split(with_free(tf))[0], t, dt)

    def out(x, u, t, tf):
        return model.outputs_with_errors(x, u, with_free(tf), t)

    tf0 = theta_full[free]
    Ft = jax.vmap(jax.jacfwd(step, argnums=6), in_axes=(0, 0, 0, 0, 0, 0, None))(
        xs[:-1], data.u[:-1], data.u[1:], w, data.t[:-1], data.dt, tf0
    )
    Ht = jax.vmap(jax.jacfwd(out, argnums=3), in_axes=(0, 0, 0, None))(xs, data.u, data.t, tf0)
    return Ft, jnp.where(data.mask[:, :, None], Ht, 0.0)


@partial(jax.jit, static_argnames=("model", "disc", "free"))
def profiled_information(
    model: Model, disc: Discretization, free: tuple, theta_full, sol: SmootherSolution, data: Data, weights: Weights
):
    """Gauss-Newton Hessian (k, k) of the profiled cost for the parameters ``free`` (indices).

    Includes the parameter prior ``Theta^-1`` restricted to the free parameters.
    """
    A, G, H = linearize(model, disc, sol.xs, sol.w, theta_full, data)
    Ft, Ht = _parameter_jacobians(model, disc, theta_full, free, sol.xs, sol.w, data)
    Gt = jnp.einsum("kiq,qr->kir", G, weights.Q_sqrt)
    Rinv = weights.R_inv
    HR = H * Rinv[None, :, None]
    info_S = jnp.einsum("kmi,kmj->kij", HR, H)
    rho0 = -Ht  # change of the residuals for a unit change of each parameter, states held
    info_Y = jnp.einsum("kmi,kmp->kip", HR, rho0)
    q = G.shape[2]
    eye_q = jnp.eye(q)

    def backward(carry, inp):
        S, Y = carry  # S_{k+1/k+1} (n, n), Y_{k+1/k+1} (n, k)
        A_k, Gt_k, F_k, iS_k, iY_k = inp
        SGt = _mm(S, Gt_k)
        P = eye_q + _mm(Gt_k.T, SGt)
        X = _spd_solve(P, jnp.concatenate([SGt.T, Gt_k.T], axis=1))
        n = S.shape[0]
        Kt, MGt = X[:, :n], X[:, n:]  # Mt Gt' S and Mt Gt'
        S_tilde = S - _mm(SGt, Kt)
        Y_tilde = Y - _mm(SGt, _mm(MGt, Y))  # (I - Gt Kt)' Y
        Y_new = _mm(A_k.T, Y_tilde - _mm(S_tilde, F_k)) + iY_k
        S_new = _mm(_mm(A_k.T, S_tilde), A_k) + iS_k
        S_new = 0.5 * (S_new + S_new.T)
        return (S_new, Y_new), (Kt, MGt, Y)

    last = (info_S[-1], info_Y[-1])
    (S0, Y0), (Kt, MGt, Y_next) = lax.scan(backward, last, (A, Gt, Ft, info_S[:-1], info_Y[:-1]), reverse=True)
    dX0 = jnp.linalg.solve(S0 + weights.P0_inv, Y0)  # A15 with no prior offset: (n, k)

    def forward(dX, inp):
        A_k, Gt_k, F_k, Kt_k, MGt_k, Yn_k = inp
        AdX = _mm(A_k, dX) + F_k
        dV = _mm(MGt_k, Yn_k) - _mm(Kt_k, AdX)  # A16, whitened, with the forcing
        dX_next = AdX + _mm(Gt_k, dV)  # A17
        return dX_next, (dX, dV)

    dX_last, (dX_head, dV) = lax.scan(forward, dX0, (A, Gt, Ft, Kt, MGt, Y_next))
    dXs = jnp.concatenate([dX_head, dX_last[None]], axis=0)  # (N, n, k)
    res = rho0 - jnp.einsum("kmi,kip->kmp", H, dXs)
    M = jnp.einsum("kmp,km,kmr->pr", res, jnp.broadcast_to(Rinv, res.shape[:2]), res)
    M = M + jnp.einsum("kqp,kqr->pr", dV, dV) + dX0.T @ weights.P0_inv @ dX0
    idx = jnp.asarray(free)
    M = M + weights.Theta_inv[jnp.ix_(idx, idx)]
    return 0.5 * (M + M.T)
