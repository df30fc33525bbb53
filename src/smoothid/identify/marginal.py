"""The smoothing identification of the marginal likelihood (``likelihood="marginal"``).

The paper's smoothing identification minimises J of Eq. (3) jointly over the initial state,
the process noise and the parameters: for Gaussian noises the *joint* posterior mode (MAP) of
``(x_0, w, theta)``. Filter error maximises the likelihood of the parameters with the noise
integrated out, ``p(z | x_0, theta)``. For a linear Gaussian model the two are related
exactly (docs/identify.md, derived there and checked by a dense test):

    -log p(z | x_0, theta) = min_w J(x_0, w, theta) + L(theta) + 1/2 sum_kj m_kj log R_j + const,
    L(theta) = 1/2 log det Lambda_ww = 1/2 sum_k log det(I + Gt_k' S_{k+1|k+1} Gt_k),

with ``Lambda_ww`` the information (Gauss-Newton Hessian of J) of the whitened noise sequence
and ``S`` the backward information filter of Appendix A (measurement downdates A9, A10; time
downdates A11 to A14, ``Gt = G Q^1/2``): its time downdates integrate out one noise sample
each and ``det(I + Gt'SGt)`` is the normalising factor of that Gaussian integral. Where theta
leaves ``L`` unchanged (output biases, the input matrix B, the feed-through D: parameters of
the mean only) the joint and the marginal optima coincide; where theta changes the covariance
of the data (entries of A through which the process noise propagates, the output matrix C,
scale factors) the joint optimum is off the likelihood's by a constant amount (not shrinking
with the record length: ``L`` and its gradient grow with N like the cost itself), i.e. by a
growing number of standard errors.

Here the smoothing identification minimises ``J* + L`` instead, by the same joint sweeps: in
each outer round ``L`` is replaced by its model about the current estimate (its value and
gradient, by autodiff through the recursion above with the Jacobians of the current smoothed
trajectory), entered as the parameter prior of Eq. (3), and the joint strategy converged,
warm-started; the rounds stop when the estimate moves by less than ``TOL`` standard errors.
The prior's curvature is ``RIDGE`` times the data information (which keeps the prior's value
at the scale of J), plus L's Hessian only where the rounds converge slowly (a move above
``SLOW`` of the last): the error of a round shrinks by about the eigenvalues of ``M^-1 H_L``
(below 0.003 on the worked example) and ``RIDGE``, so three or four rounds reach 1e-4
standard errors and the Hessian (forward over reverse mode, about k gradients) is rarely
needed. At that fixed point the gradient of ``J* + L``
vanishes. For a linear model ``L`` is exact and the estimate is filter error's to the solver
tolerance; for a nonlinear model the Jacobians are held at the smoothed trajectory when ``L``
is differentiated (a Laplace approximation, of the order of the extended Kalman filter's own
linearisation). The standard errors are the inverse of the profiled Gauss-Newton information ``M`` at the
marginal optimum (plus the positive part of ``H_L`` where it was taken; never the ridge): on
the worked example within 0.3 % of filter error's Fisher information.
"""

from __future__ import annotations

from dataclasses import replace
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax
from jax.scipy.linalg import cho_solve

from smoothid.engine.cache import KERNELS
from smoothid.engine.discretize import Discretization, discrete_map
from smoothid.engine.options import free_indices
from smoothid.engine.linalg import symmetrize
from smoothid.engine.segments import JointSolution, SharedLayout
from smoothid.engine.uncertainty import parameter_statistics
from smoothid.methods import solve_segments

__all__ = ["noise_log_det", "log_det_model", "identify_marginal", "TOL", "MAX_ROUNDS"]

#: A round that moves no estimate by more than this many standard errors ends the iteration.
TOL = 1e-4
#: Rounds at most.
MAX_ROUNDS = 20


def noise_log_det(model, disc: Discretization, theta_full, xs, w, data, weights):
    """``L = 1/2 log det Lambda_ww`` (module docstring) along the trajectory ``xs (N, n)``,
    ``w (N-1, q)`` at ``theta_full (P,)``; a scalar, differentiable in ``theta_full``."""
    f_d = discrete_map(model, disc)
    theta = model.split(theta_full)[0]
    A, G = jax.vmap(jax.jacfwd(f_d, argnums=(0, 3)), in_axes=(0, 0, 0, 0, None, 0, 0))(
        xs[:-1], data.u[:-1], data.u[1:], w, theta, data.t[:-1], data.dt)
    H = jax.vmap(jax.jacfwd(model.outputs_with_errors), in_axes=(0, 0, None, 0))(xs, data.u, theta_full, data.t)
    H = jnp.where(data.mask[:, :, None], H, 0.0)
    info = jnp.einsum("kmi,m,km,kmj->kij", H, weights.R_inv, data.weight, H)  # A10, per-sample precision R / weight
    Gt = jnp.einsum("kiq,qr->kir", G, weights.Q_sqrt)
    eye = jnp.eye(model.q)

    def downdate(S, inp):  # S = S_{k+1|k+1}
        A_k, Gt_k, info_k = inp
        SG = S @ Gt_k
        P = eye + Gt_k.T @ SG
        L = jnp.linalg.cholesky(P)
        K = cho_solve((L, True), SG.T)  # (I + Gt'S Gt)^-1 Gt'S
        S_prev = A_k.T @ (S - SG @ K) @ A_k + info_k  # A14, then A10
        return symmetrize(S_prev), 2.0 * jnp.sum(jnp.log(jnp.diagonal(L)))

    _, logdets = lax.scan(downdate, info[-1], (A, Gt, info[:-1]), reverse=True)
    return 0.5 * jnp.sum(logdets)


def _restricted(model, disc, free, theta_full, xs, w, data, weights):
    idx = jnp.asarray(free, dtype=int)

    def f(v):
        return noise_log_det(model, disc, theta_full.at[idx].set(v), xs, w, data, weights)

    return f, theta_full[idx]


@partial(jax.jit, static_argnames=("model", "disc", "free"))
def _value_and_grad(model, disc, free, theta_full, xs, w, data, weights):
    f, v = _restricted(model, disc, free, theta_full, xs, w, data, weights)
    return jax.value_and_grad(f)(v)


@partial(jax.jit, static_argnames=("model", "disc", "free"))
def _hessian(model, disc, free, theta_full, xs, w, data, weights):
    f, v = _restricted(model, disc, free, theta_full, xs, w, data, weights)
    return jax.jacfwd(jax.grad(f))(v)


def log_det_model(model, disc, free, theta_full, xs, w, data, weights, hessian: bool = True):
    """``(L, dL/dv (k,), d2L/dv2 (k, k) or None)`` at the free entries ``free`` of ``theta_full``
    (the Hessian, forward over reverse mode, costs about k gradients: ``hessian=False`` skips it)."""
    args = (jnp.asarray(theta_full, dtype=float), jnp.asarray(xs), jnp.asarray(w), data, weights)
    key = (model, disc, tuple(free), data.N, data.z.shape[1])
    vg = KERNELS.get(("noise-log-det",) + key,
                     lambda: _value_and_grad.lower(model, disc, tuple(free), *args).compile())
    value, grad = vg(*args)
    hess = None
    if hessian:
        hs = KERNELS.get(("noise-log-det-hessian",) + key,
                         lambda: _hessian.lower(model, disc, tuple(free), *args).compile())
        hess = np.asarray(hs(*args))
    return float(value), np.asarray(grad), hess


def _positive_part(H):
    vals, vecs = np.linalg.eigh(symmetrize(np.asarray(H, dtype=float)))
    return (vecs * np.clip(vals, 0.0, None)) @ vecs.T


#: The prior's curvature beside L's: this fraction of the data information of the last
#: solution. The prior has L's gradient at the expansion point, so its value there is about
#: ``1/2 dL' (RIDGE M)^-1 dL``: a curvature much smaller would make it dwarf J and swallow the
#: line search's digits. It moves no fixed point (the prior's gradient is exactly dL where the
#: round starts), slows the rounds by a factor of about RIDGE, and is left out of the reported
#: standard errors.
RIDGE = 1e-2


def _with_prior(problems, layout: SharedLayout, models, curvature):
    """Each segment's problem with the model of ``L = sum_i L_i`` as its parameter prior, in the
    layout's ownership: a shared entry's prior lives in the first segment that estimates it,
    and only blocks of entries one segment owns are kept (the layout reads no other), so that
    the prior's gradient at the current estimate is exactly ``dL``.

    ``models``: per segment ``(L_i, dL_i (k_i,), d2L_i (k_i, k_i))``; ``curvature`` (K, K):
    the prior's Hessian in the shared vector (positive definite)."""
    K = layout.K
    g = np.zeros(K)
    for i, (_, gi, _) in enumerate(models):
        g[layout.rows[i]] += gi
    owner = layout.owner
    Hs = np.where(owner[:, None] == owner[None, :], curvature, 0.0)
    out = []
    for i, p in enumerate(problems):
        free = free_indices(p.model, p.estimate)
        theta = np.asarray(p.theta if p.theta is not None else p.weights.theta0, dtype=float)
        rows = layout.rows[i]
        mine = owner[rows] == i
        P = len(p.model.full_parameter_names)
        Th = np.zeros((P, P))
        th0 = theta.copy()
        if mine.any():
            own, fi = rows[mine], free[mine]
            Hb = Hs[np.ix_(own, own)]
            Th[np.ix_(fi, fi)] = Hb
            th0[fi] = theta[fi] - np.linalg.solve(Hb, g[own])  # Hb (theta - theta0) = dL
        out.append(replace(p, weights=replace(p.weights, theta0=jnp.asarray(th0), Theta_inv=jnp.asarray(Th))))
    return out


def _curvature(layout: SharedLayout, sol: JointSolution, models, use_hessian: bool) -> tuple[np.ndarray, np.ndarray]:
    """``(the prior's curvature, L's own part of it)`` in the shared vector: ``RIDGE`` times
    the data information of ``sol`` (its diagonal where that is singular), plus the positive
    part of L's Hessian when it is taken."""
    K = layout.K
    HL = np.zeros((K, K))
    if use_hessian:
        for i, (_, _, Hi) in enumerate(models):
            HL[np.ix_(layout.rows[i], layout.rows[i])] += Hi
        HL = _positive_part(HL)
    info = symmetrize(np.asarray(sol.information, dtype=float).sum(axis=0))
    d = np.diag(info)
    floor = np.where(d > 0, d, 1.0)
    ridge = RIDGE * (info + 1e-9 * np.diag(floor))  # positive definite even where info is singular
    return ridge + HL, HL


def _layout(problems, sol: JointSolution, per_segment) -> SharedLayout:
    return SharedLayout.of([p.model for p in problems], [p.estimate for p in problems],
                           [np.asarray(r.theta_full) for r in sol.segments], [p.weights.theta0 for p in problems],
                           [p.weights.Theta_inv for p in problems], per_segment)


def _models(problems, sol: JointSolution, disc, hessians=None):
    """Each segment's ``(L_i, dL_i, d2L_i)`` at ``sol``; ``hessians`` given are reused (the
    curvature only sets the speed of the rounds and, last, the standard errors)."""
    out = []
    for i, (p, r) in enumerate(zip(problems, sol.segments)):
        free = tuple(free_indices(p.model, p.estimate))
        L, g, H = log_det_model(p.model, disc, free, r.theta_full, r.states, r.noise, p.data, p.weights,
                                hessian=hessians is None)
        out.append((L, g, H if hessians is None else hessians[i]))
    return out


def _pass_progress(progress, label: str, earlier: JointSolution):
    """``progress`` for a round that continues ``earlier``, by the passes' protocol of
    :func:`smoothid.identify.identify`: told the round's ``label`` once, then its stages
    labelled with it (None stays None)."""
    if progress is None:
        return None
    progress(label, earlier.iterations, earlier.cost)

    def labelled(stage, iteration, cost):
        progress(f"{stage} ({label})", iteration, cost)

    return labelled


#: A round whose move is above this fraction of the last one's turns on L's Hessian.
SLOW = 0.1


def identify_marginal(problems, per_segment, options, progress=None, label: str = "marginal likelihood"
                      ) -> JointSolution:
    """Minimise ``J* + L`` over the parameters the segment ``problems`` share (module
    docstring). Returns the last round's :class:`JointSolution`, every round joined as a pass
    labelled ``label`` (the first, the joint optimum, is the paper's), with ``cost`` the
    marginal objective ``J* + L`` (the prior of the rounds taken out) and standard errors from
    the data information (plus L's Hessian where it was taken), without the rounds' ridge."""
    disc = options.discretization
    base = [replace(p, weights=replace(p.weights, Theta_inv=jnp.zeros_like(p.weights.Theta_inv))) for p in problems]
    sol = solve_segments("smoothing", base, per_segment, options, progress)
    total, priors, use_hessian, last, HL = sol, base, False, np.inf, None
    for _ in range(MAX_ROUNDS):
        if not sol.converged or not len(sol.names):
            break
        current = [b.warm(r) for b, r in zip(base, sol.segments)]
        layout = _layout(current, sol, per_segment)
        models = _models(current, sol, disc, None if use_hessian else
                         [np.zeros((len(p.estimate),) * 2) for p in current])
        curvature, HL = _curvature(layout, sol, models, use_hessian)
        priors = _with_prior(current, layout, models, curvature)
        new = solve_segments("smoothing", priors, per_segment, options, _pass_progress(progress, label, total))
        total = new.after(total, label)
        se = np.asarray(new.stderr, dtype=float)
        moved = float(np.max(np.abs(np.asarray(new.estimates) - np.asarray(sol.estimates)) / np.where(
            np.isfinite(se) & (se > 0), se, 1.0), initial=0.0))
        sol = new
        if moved < TOL:
            break
        if not use_hessian and moved > SLOW * last:  # L's curvature matters: take it from now on
            use_hessian = True
        last = moved
    if total is sol and not len(sol.names):
        return sol
    layout = _layout(priors, sol, per_segment)
    prior = layout.prior(np.asarray(sol.estimates))[0]
    L = sum(m[0] for m in _models(priors, sol, disc, [None] * len(priors)))
    total = replace(total, cost=float(sol.cost - prior + L))
    if HL is None:
        return total
    info = symmetrize(np.asarray(sol.information, dtype=float).sum(axis=0) + HL)
    stats = parameter_statistics(info, np.ones(layout.K), list(sol.names))
    segs = tuple(replace(r, stderr=stats.stderr[layout.rows[i]],
                         covariance=stats.covariance[np.ix_(layout.rows[i], layout.rows[i])],
                         correlation=stats.correlation[np.ix_(layout.rows[i], layout.rows[i])],
                         identifiable=stats.identifiable[layout.rows[i]])
                 for i, r in enumerate(total.segments))
    return replace(total, statistics=stats, segments=segs)
