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

The noise is whitened inside the recursion (``Gt = G Q^1/2``): the gain of A11 and the
noise of A12 then need the inverse of ``I + Gt' S Gt`` only, which equals the printed
``(Q^-1 + G'SG)^-1`` up to the factors ``Q^1/2``, stays defined when Q is singular, and is
never ill-conditioned; ``w_B`` takes the matrix-inversion-lemma form of A12 (ERRATA).
The per-sample measurement information ``H' R^-1 H`` and ``H' R^-1 nu`` (A9, A10) is formed
for all samples at once with vmap; only the time downdate runs in the sequential scan.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial

import jax
import jax.numpy as jnp
from jax import lax

from .cache import KERNELS
from .discretize import Discretization, discrete_map
from .model import Model, wrap_angle
from .problem import Data, Weights
from . import compiler, soa, sweep

__all__ = [
    "SmootherOptions",
    "SmootherSolution",
    "discrete_map",
    "rollout",
    "residuals",
    "smoothing_cost",
    "outputs_along",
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


def _step_map(model: Model, disc: Discretization):
    """The discrete map for the body of a sequential scan: small products unrolled (soa.py)."""

    def build():
        S_ = jax.ShapeDtypeStruct
        f64 = jnp.float64
        n, c, q, p = model.n, model.c, model.q, model.p
        return soa.per_sample(
            discrete_map(model, disc),
            (S_((n,), f64), S_((c,), f64), S_((c,), f64), S_((q,), f64), S_((p,), f64), S_((), f64), S_((), f64)),
        )

    return KERNELS.get(("f_d-step", model, disc), build)


def rollout(model: Model, disc: Discretization, x0, w, theta_full, data: Data):
    """Nominal trajectory (A1, A20): ``xs (N, n)`` from ``x0 (n,)`` and ``w (N-1, q)``."""
    f_d = _step_map(model, disc)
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


@partial(compiler.jit, static_argnames=("model", "true_outputs"))
def outputs_along(model: Model, xs, u, theta_full, t, true_outputs: bool = False):
    """Model outputs (N, m) along a trajectory: ``E h_m + b``, or ``h_m`` with ``true_outputs``.

    Compiled once per model, so that results are assembled without op-by-op dispatch.
    """
    if true_outputs:
        theta = model.split(theta_full)[0]
        return jax.vmap(model.measurement, in_axes=(0, 0, None, 0))(xs, u, theta, t)
    return jax.vmap(model.outputs_with_errors, in_axes=(0, 0, None, 0))(xs, u, theta_full, t)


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


def _mm(a, b):
    """Small matrix product as a broadcast and a sum.

    Inside the sequential scan every XLA operation costs a fixed overhead that dwarfs the
    arithmetic of a 9 x 9 product; written this way, the products of one time step fuse into
    a few loop kernels instead of one library call each (docs/benchmarks.md).
    """
    if b.ndim == 1:
        return jnp.sum(a * b[None, :], axis=1)
    return jnp.sum(a[:, :, None] * b[None, :, :], axis=1)


def _spd_solve(P, B):
    """Solve ``P X = B`` for a small symmetric positive definite P (q, q), unrolled Cholesky.

    Used only on ``I + Gt' S Gt``, whose eigenvalues are at least one, so no pivoting is
    needed and the factorisation cannot break down.
    """
    q = P.shape[0]
    L = [[None] * q for _ in range(q)]
    for j in range(q):
        d = P[j, j] - sum(L[j][k] * L[j][k] for k in range(j))
        L[j][j] = jnp.sqrt(d)
        for i in range(j + 1, q):
            L[i][j] = (P[i, j] - sum(L[i][k] * L[j][k] for k in range(j))) / L[j][j]
    Y = [None] * q
    for i in range(q):
        Y[i] = (B[i] - sum(L[i][k] * Y[k] for k in range(i))) / L[i][i]
    X = [None] * q
    for i in reversed(range(q)):
        X[i] = (Y[i] - sum(L[k][i] * X[k] for k in range(i + 1, q))) / L[i][i]
    return jnp.stack(X)


def _backward_information_filter(A, G, H, nu, w, weights: Weights):
    """Measurement downdates (A9, A10) and time downdates (A11 to A14).

    The noise is whitened, ``Gt = G Q^1/2``, so that with ``Mt = (I + Gt' S Gt)^-1``
    the printed quantities are ``(Q^-1 + G'SG)^-1 = Q^1/2 Mt Q^1/2`` (A11),
    ``K_B = Q^1/2 Kt`` with ``Kt = Mt Gt' S`` and ``w_B = Q^1/2 Mt Gt' y`` (A12). This is
    algebraically the paper's recursion, stays defined for a singular Q, and only ever
    inverts a matrix whose eigenvalues are at least one.

    Returns ``S (N, n, n)`` and ``y (N, n)`` (the ``S_{k/k}``, ``y_{k/k}`` of the paper, which
    include the measurement at k), the whitened gains ``Kt (N-1, q, n)`` and ``wt_B (N-1, q)``.
    """
    HR = H * weights.R_inv[None, :, None]  # R^-1 H, R diagonal
    info_S = jnp.einsum("kmi,kmj->kij", HR, H)  # A10 increments, all samples at once
    info_y = jnp.einsum("kmi,km->ki", HR, nu)  # A9 increments
    Gt = jnp.einsum("kiq,qr->kir", G, weights.Q_sqrt)
    Gw = jnp.einsum("kiq,kq->ki", G, w)
    q = G.shape[2]
    n = A.shape[1]
    eye_q = jnp.eye(q)

    def time_downdate(carry, inp):
        S, y = carry  # S_{k+1/k+1}, y_{k+1/k+1}
        A_k, Gt_k, Gw_k, iS_k, iy_k = inp
        SGt = _mm(S, Gt_k)
        P = eye_q + _mm(Gt_k.T, SGt)
        SGw = _mm(S, Gw_k)
        rhs = jnp.concatenate([SGt.T, _mm(Gt_k.T, y)[:, None], _mm(SGt.T, Gw_k)[:, None]], axis=1)
        X = _spd_solve(P, rhs)
        Kt, wt_B, MtGtSGw = X[:, :n], X[:, n], X[:, n + 1]
        v = y + SGw  # the bracket of A13
        y_pred = _mm(A_k.T, v - _mm(SGt, wt_B + MtGtSGw))  # A13
        S_pred = _mm(_mm(A_k.T, S - _mm(SGt, Kt)), A_k)  # A14
        S_new = S_pred + iS_k
        S_new = 0.5 * (S_new + S_new.T)
        y_new = y_pred + iy_k
        return (S_new, y_new), (S_new, y_new, Kt, wt_B)

    last = (info_S[-1], info_y[-1])
    _, (S_head, y_head, Kt, wt_B) = lax.scan(
        time_downdate, last, (A, Gt, Gw, info_S[:-1], info_y[:-1]), reverse=True
    )
    S = jnp.concatenate([S_head, last[0][None]], axis=0)
    y = jnp.concatenate([y_head, last[1][None]], axis=0)
    return S, y, Kt, wt_B


def _forward_smoother(A, G, S, y, Kt, wt_B, x0, w, weights: Weights):
    """Initial condition (A15), noise and state corrections (A16, A17), costates (A18).

    With the whitened gains, A16 and A17 make ``dx_{k+1} = Phi_k dx_k + c_k`` with
    ``Phi_k = (I - Gt_k Kt_k) A_k`` and ``c_k = Gt_k (wt_B + Kt_k G_k w_k) - G_k w_k``; both are
    formed for all samples at once, leaving a matrix-vector product in the scan.
    """
    lhs = S[0] + weights.P0_inv
    rhs = y[0] + weights.P0_inv @ (weights.x0 - x0)
    dx0 = jnp.linalg.solve(lhs, rhs)  # A15
    Gt = jnp.einsum("kiq,qr->kir", G, weights.Q_sqrt)
    Gw = jnp.einsum("kiq,kq->ki", G, w)
    KA = jnp.einsum("kqi,kij->kqj", Kt, A)
    Phi = A - jnp.einsum("kiq,kqj->kij", Gt, KA)
    c = jnp.einsum("kiq,kq->ki", Gt, wt_B + jnp.einsum("kqi,ki->kq", Kt, Gw)) - Gw

    def step(dx, inp):
        Phi_k, c_k = inp
        dx_next = _mm(Phi_k, dx) + c_k  # A17
        return dx_next, dx

    dx_last, dx_head = lax.scan(step, dx0, (Phi, c))
    dxs = jnp.concatenate([dx_head, dx_last[None]], axis=0)
    wt_new = wt_B - jnp.einsum("kqj,kj->kq", KA, dx_head) + jnp.einsum("kqi,ki->kq", Kt, Gw)
    w_new = wt_new @ weights.Q_sqrt  # A16, back from whitened noise (Q^1/2 symmetric)
    lam = jnp.einsum("kij,kj->ki", S, dxs) - y  # A18
    return dx0, w_new, dxs, lam


def accessory_solve(A, G, H, nu, x0, w, weights: Weights):
    """Exact solution of the accessory minimum problem (A8) for given linearisation.

    Returns ``dx0 (n,)``, ``w_new (N-1, q)``, ``dxs (N, n)``, ``lam (N, n)`` and the
    predicted decrease of J, ``1/2 d' H_GN d`` with ``d = (dx0, w_new - w)``.

    The recursion is the one :func:`smooth` runs (:func:`smoothid.engine.sweep.downdate`), here
    on Jacobians given for all samples: the state problem in terms of the new whitened noise,
    with forcing ``-G w`` (docs/derivations.md).
    """
    n, q = A.shape[1], G.shape[2]
    Gt = jnp.einsum("kiq,qr->kir", G, weights.Q_sqrt)
    C = -jnp.einsum("kiq,kq->ki", G, w)[:, :, None]
    HR = H * weights.R_inv[None, :, None]
    iSY = jnp.concatenate([jnp.einsum("kmi,kmj->kij", HR, H), jnp.einsum("kmi,km->ki", HR, nu)[:, :, None]], axis=2)
    Bk = jnp.concatenate([A, Gt, C], axis=2)

    def step(SY, inp):
        SY_new, X, _, _ = sweep.downdate(SY, *inp, n, q)
        return SY_new, (SY_new, X)

    SY0, (SY_head, X) = lax.scan(step, iSY[-1], (Bk, iSY[:-1]), reverse=True)
    SY = jnp.concatenate([SY_head, iSY[-1][None]], axis=0)
    S, Y = SY[:, :, :n], SY[:, :, n]
    S0, Y0 = SY0[:, :n], SY0[:, n:]
    KA, a = X[:, :, :n], X[:, :, n]
    dx0 = jnp.linalg.solve(S0 + weights.P0_inv, Y0[:, 0] + weights.P0_inv @ (weights.x0 - x0))  # A15
    Phi = A - jnp.einsum("kiq,kqj->kij", Gt, KA)
    c = C[:, :, 0] + jnp.einsum("kiq,kq->ki", Gt, a)
    dxs = sweep.forward(Phi, c[:, :, None], dx0[:, None])[:, :, 0]  # A17
    wt_new = a - jnp.einsum("kqj,kj->kq", KA, dxs[:-1])  # A16, whitened
    w_new = wt_new @ weights.Q_sqrt  # back from whitened noise (Q^1/2 symmetric)
    lam = jnp.einsum("kij,kj->ki", S, dxs) - Y  # A18
    dw = w_new - w
    Hdx = jnp.einsum("kmi,ki->km", H, dxs)
    predicted = 0.5 * (
        dx0 @ weights.P0_inv @ dx0
        + jnp.sum((dw @ weights.Q_pinv) * dw)
        + jnp.sum(Hdx * Hdx * weights.R_inv[None, :])
    )
    return dx0, w_new, dxs, lam, predicted


def _sweep_step(model: Model, disc: Discretization, theta_full, data: Data, weights: Weights, x0, xs, w):
    """Linearise along ``xs`` and solve the accessory problem (A8) in one fused sweep.

    The same solution as ``accessory_solve(*linearize(...), ...)``, computed block by block
    (:mod:`smoothid.engine.sweep`) without holding any Jacobian for all samples. Returns
    ``dx0``, ``w_new``, ``lam`` and the predicted decrease.
    """
    N = xs.shape[0]
    blocks = sweep.make_blocks(xs, w, data)
    S0, Y0, _, _, st = sweep.backward(model, disc, (), True, theta_full, xs, w, data, weights, blocks=blocks)
    dX0 = sweep.initial_correction(S0, Y0, weights.P0_inv, (weights.x0 - x0)[:, None])  # A15
    out_jvp = sweep.output_jvp(model)

    def post(blk, stb, dX, acc):
        dx = dX[:, :, 0]
        wt_new = stb["a"][:, :, 0] - jnp.einsum("bqj,bj->bq", stb["KA"], dx)  # A16, whitened
        lam = sweep.symmetric_matvec(stb["S"], dx) - stb["Y"][:, :, 0]  # A18
        (Hdx,) = out_jvp(blk["x"], dx.T, blk["u0"], blk["t"], theta_full)
        Hdx = jnp.where(blk["mask"], Hdx, 0.0)
        return (wt_new, lam), acc + jnp.sum(Hdx * Hdx * weights.R_inv[:, None])

    (wt_new, lam), hdx2 = sweep.forward_blocks(st, blocks, dX0, post, jnp.zeros((), xs.dtype))
    w_new = sweep.unblock(wt_new, N - 1) @ weights.Q_sqrt  # back from whitened noise
    lam = sweep.unblock(lam, N)
    dw = w_new - w
    dx0 = dX0[:, 0]
    predicted = 0.5 * (dx0 @ weights.P0_inv @ dx0 + jnp.sum((dw @ weights.Q_pinv) * dw) + hdx2)
    return dx0, w_new, lam, predicted


@partial(compiler.jit, static_argnames=("model", "disc", "options"))
def smooth(
    model: Model,
    disc: Discretization,
    options: SmootherOptions,
    theta_full,
    data: Data,
    weights: Weights,
    x0_start,
    w_start,
    rtol=-1.0,
) -> SmootherSolution:
    """Iterate neighbouring extremals from ``(x0_start, w_start)`` to the smoothed solution.

    ``rtol`` (traced, so changing it compiles nothing) overrides ``options.rtol`` when it is
    not negative: the identification loosens it while the parameters are still far off.

    Shapes: ``theta_full (P,)``, ``x0_start (n,)``, ``w_start (N-1, q)``.
    """

    def evaluate(x0, w):
        xs = rollout(model, disc, x0, w, theta_full, data)
        J = smoothing_cost(x0, w, residuals(model, xs, theta_full, data), weights)
        J = jnp.where(jnp.isfinite(J), J, jnp.inf)
        return xs, J

    tol_r = jnp.where(rtol < 0, options.rtol, rtol)
    xs0, J0 = evaluate(x0_start, w_start)
    n = x0_start.shape[0]
    init = dict(
        it=jnp.array(0),
        x0=x0_start,
        w=w_start,
        xs=xs0,
        J=J0,
        lam=jnp.zeros((data.N, n)),
        pred=jnp.array(jnp.inf),
        done=jnp.array(False),
        converged=jnp.array(False),
    )

    def cond(c):
        return jnp.logical_and(~c["done"], c["it"] < options.max_iterations)

    def body(c):
        dx0, w_new, lam, pred = _sweep_step(model, disc, theta_full, data, weights, c["x0"], c["xs"], c["w"])
        small = pred <= tol_r * c["J"] + options.atol
        dw = w_new - c["w"]

        def trial(alpha):
            return evaluate(c["x0"] + alpha * dx0, c["w"] + alpha * dw)

        def ls_cond(s):
            alpha, j, _, _, accepted = s
            return jnp.logical_and(~accepted, j < options.max_halvings)

        def ls_body(s):
            alpha, j, _, _, _ = s
            xs_t, J_t = trial(alpha)
            # Armijo on the Gauss-Newton model J - pred (2 alpha - alpha^2)
            ok = J_t <= c["J"] - 1e-4 * pred * (2 * alpha - alpha**2)
            return (jnp.where(ok, alpha, 0.5 * alpha), j + 1, xs_t, J_t, ok)

        def search(_):
            s0 = (jnp.array(1.0), jnp.array(0), c["xs"], c["J"], jnp.array(False))
            alpha, _, xs_t, J_t, accepted = lax.while_loop(ls_cond, ls_body, s0)
            return alpha, xs_t, J_t, accepted

        def skip(_):
            return jnp.array(0.0), c["xs"], c["J"], jnp.array(False)

        alpha, xs_t, J_t, accepted = lax.cond(small, skip, search, None)
        take = jnp.logical_and(~small, accepted)
        # A failed line search means J cannot be lowered any more in double precision.
        done = jnp.logical_or(small, ~accepted)
        return dict(
            it=c["it"] + jnp.where(small, 0, 1),
            x0=jnp.where(take, c["x0"] + alpha * dx0, c["x0"]),
            w=jnp.where(take, c["w"] + alpha * dw, c["w"]),
            xs=jnp.where(take, xs_t, c["xs"]),
            J=jnp.where(take, J_t, c["J"]),
            lam=lam,
            pred=pred,
            done=done,
            converged=jnp.logical_or(small, pred <= 1e3 * (tol_r * c["J"] + options.atol)),
        )

    out = lax.while_loop(cond, body, init)
    return SmootherSolution(
        x0=out["x0"],
        w=out["w"],
        xs=out["xs"],
        nu=residuals(model, out["xs"], theta_full, data),
        lam=out["lam"],
        J=out["J"],
        predicted_decrease=out["pred"],
        iterations=out["it"],
        converged=out["converged"],
    )
