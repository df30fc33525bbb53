"""One sweep of the accessory problem (A8), fused with the linearisation that feeds it.

This is the engine room behind :func:`smoothid.engine.smoother.smooth`, the joint strategy
(:mod:`smoothid.engine.joint`) and the profiled information (:mod:`smoothid.engine.information`).
It solves the same problems as :func:`smoothid.engine.smoother.accessory_solve` and
:func:`smoothid.engine.linear.multi_rhs_smooth` (docs/derivations.md), organised for speed
and memory:

* **Blocks.** The samples are cut into blocks of ``BLOCK``. The backward information filter
  runs over the blocks in reverse; for each block the discrete map and the outputs are
  linearised (exact forward-mode Jacobians, :func:`smoothid.engine.soa.jacobian`) and the
  measurement information ``H' R^-1 H``, ``H' R^-1 rho`` formed, vectorised over the block's
  samples, then the block's time downdates run in a sequential scan. No Jacobian is ever
  held for all N samples: what the sweep keeps per sample is only what the forward smoother
  needs (the closed-loop transition ``Phi``, the forcing ``c``, the gains ``K A``, ``a``, and
  ``S``, ``Y`` for the costates).
* **A short sequential step.** Inside the scan a time downdate is ``M1 = S [A | Gt | C]``,
  ``M2 = [A | Gt]' [S A | Y - S C | S Gt]``, one solve with ``P = I + Gt' S Gt`` (eigenvalues
  at least one, fraction-free Gauss-Jordan elimination, no pivoting needed) and one
  correction: about ten XLA kernels per sample. Everything that does not depend on ``S`` is
  computed outside the scan, vectorised over the block.
* **Columns.** Column 0 may be the state problem of the smoother step (forcing ``-G w``,
  residual ``nu``, prior offset ``x0 - x_0``; the solution is the *new* whitened noise); the
  other columns are the responses to unit changes of free parameters (forcing
  ``d f_d / d theta_i``, residual ``-d(E h + b)/d theta_i``, no prior offset). They share the
  Riccati matrices ``S``.
* **Gram matrix without a forward pass.** The optimal cost of a combination ``alpha`` of the
  columns is ``1/2 alpha' M alpha`` with ``M = r' r`` the Gram matrix of the optimal residual
  vectors (``engine/linear.py::gram``). The cost-to-go is quadratic in ``(dx, alpha)``,
  ``V_k = 1/2 dx' S dx - dx' Y alpha + 1/2 alpha' Cc alpha``; ``Cc`` obeys the recursion

      Cc_k = Cc_{k+1} + rho_k' R^-1 rho_k - (C' Yc + Yc' C + C' S C) - (Gt' Yc)' P^-1 (Gt' Yc)

  (``Yc = Y - S C``, all at ``k+1`` except the data of sample ``k``), and the initial-state
  prior closes it: ``M = Cc_0 + E0' P0 E0 - (P0 E0 + Y_0)' (S_0 + P0)^-1 (P0 E0 + Y_0)``.
  The information of the parameters therefore costs one backward pass and nothing per
  sample is stored.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from . import soa
from .discretize import Discretization
from .model import Model, wrap_angle
from .problem import Data, Weights

__all__ = ["BLOCK", "blocking", "backward", "forward", "output_jvp"]

#: samples per block: the block's linearisation (Jacobians, products, tangents) stays in cache
BLOCK = 512


def blocking(N: int) -> tuple[int, int]:
    """Block size and number of blocks for N samples (one block when N <= BLOCK)."""
    if N <= BLOCK:
        return N, 1
    return BLOCK, -(-N // BLOCK)


def _spd_solve_ff(P, R):
    """``P^-1 R`` for a small SPD ``P`` (eigenvalues >= 1) by fraction-free Gauss-Jordan.

    Every elimination step is a single element-wise update of the augmented matrix (no
    division), so XLA fuses several steps into one kernel; the pivots are divided out once at
    the end. For an SPD matrix no pivoting is needed (the pivots are the positive ratios of
    leading principal minors); with eigenvalues of at least one the products stay far from
    overflow.
    """
    q = P.shape[0]
    if q == 0:
        return jnp.zeros_like(R)
    M = jnp.concatenate([P, R], axis=1)
    rows = jnp.arange(q)[:, None]
    for k in range(q):
        update = M[k, k] * M - M[:, k : k + 1] * M[k : k + 1, :]
        M = jnp.where(rows == k, M, update)
    return M[:, q:] / jnp.diagonal(M[:, :q])[:, None]


def _mm(a, b):
    """Small matrix product inside the scan as one broadcast-and-sum (docs/decisions.md)."""
    return jnp.sum(a[:, :, None] * b[None, :, :], axis=1)


def _mtm(a, b):
    """``a' b`` inside the scan."""
    return jnp.sum(a[:, :, None] * b[:, None, :], axis=0)


def downdate(S, Y, Bk, iS, iY, n: int, q: int):
    """One time downdate (A11 to A14, with forcing) and measurement downdate (A9, A10).

    ``S`` (n, n), ``Y`` (n, r) at ``k+1``; ``Bk = [A | Gt | C]`` (n, n + q + r) of transition
    ``k``; ``iS``, ``iY`` the measurement information of sample ``k``. Returns ``S_k``, ``Y_k``
    and ``X = P^-1 [Gt' S A | Gt' Yc]`` (q, n + r), plus ``Yc = Y - S C`` and ``S C``.
    """
    r = Y.shape[1]
    M1 = _mm(S, Bk)
    SA, SG, SC = M1[:, :n], M1[:, n : n + q], M1[:, n + q :]
    Yc = Y - SC
    M2 = _mtm(Bk[:, : n + q], jnp.concatenate([SA, Yc, SG], axis=1))
    GtSA, GtYc = M2[n:, :n], M2[n:, n : n + r]
    P = jnp.eye(q, dtype=S.dtype) + M2[n:, n + r :]
    X = _spd_solve_ff(P, jnp.concatenate([GtSA, GtYc], axis=1))
    corr = _mtm(GtSA, X)
    T = M2[:n, :n] - corr[:, :n]
    S_new = 0.5 * (T + T.T) + iS
    Y_new = M2[:n, n : n + r] - corr[:, n:] + iY
    return S_new, Y_new, X, Yc, SC


# ------------------------------------------------------------------------------------------
# Linearisation of a block, struct-of-arrays (samples last)


def _linearisers(model: Model, disc: Discretization, free: tuple):
    """Compiled-once (per model) Jacobian evaluators of the discrete map and of the outputs.

    ``fd(v, u0, u1, t, dt, theta_full)`` with ``v = [x, w, theta_free_model]`` and
    ``out(v, u, t, theta_full)`` with ``v = [x, theta_free]``.
    """
    key = ("soa-linearisers", disc, free)
    if key in model._cache:
        return model._cache[key]
    from .smoother import discrete_map

    f_d = discrete_map(model, disc)
    n, q, c = model.n, model.q, model.c
    p = model.p
    free_model = tuple(i for i in free if i < p)
    fm = np.asarray(free_model, dtype=int)
    fr = np.asarray(free, dtype=int)

    def fd(v, u0, u1, t, dt, theta_full):
        th = theta_full.at[fm].set(v[n + q :]) if len(fm) else theta_full
        return f_d(v[:n], u0, u1, v[n : n + q], model.split(th)[0], t, dt)

    def out(v, u, t, theta_full):
        th = theta_full.at[fr].set(v[n:]) if len(fr) else theta_full
        return model.outputs_with_errors(v[:n], u, th, t)

    P_full = len(model.full_parameter_names)
    S_ = jax.ShapeDtypeStruct
    f64 = jnp.float64
    fd_j = soa.jacobian(
        fd,
        (S_((n + q + len(fm),), f64), S_((c,), f64), S_((c,), f64), S_((), f64), S_((), f64), S_((P_full,), f64)),
        (True, True, True, True, True, False),
    )
    out_j = soa.jacobian(
        out, (S_((n + len(fr),), f64), S_((c,), f64), S_((), f64), S_((P_full,), f64)), (True, True, True, False)
    )
    model._cache[key] = (fd_j, out_j, free_model)
    return model._cache[key]


def output_jvp(model: Model):
    """``(E h + b)`` and its derivative along ``dx`` per sample, struct-of-arrays."""
    key = ("soa-output-jvp",)
    if key in model._cache:
        return model._cache[key]
    n, c = model.n, model.c
    P_full = len(model.full_parameter_names)

    def f(x, dx, u, t, theta_full):
        return jax.jvp(lambda x_: model.outputs_with_errors(x_, u, theta_full, t), (x,), (dx,))[1]

    S_ = jax.ShapeDtypeStruct
    f64 = jnp.float64
    run = soa.batched(
        f, (S_((n,), f64), S_((n,), f64), S_((c,), f64), S_((), f64), S_((P_full,), f64)), (True, True, True, True, False)
    )
    model._cache[key] = run
    return run


def _blocks(xs, w, data: Data, B: int, nb: int):
    """Padded struct-of-arrays block inputs, each with a leading block axis.

    Sample ``k`` carries transition ``k -> k+1``; the transitions from ``N-1`` on are padding
    (``dt = 0``, treated as the identity) and samples from ``N`` on have no measurement.
    """
    N = xs.shape[0]
    Np = B * nb
    pad = Np - N

    def rows(a, fill=None):
        if pad == 0:
            return a
        tail = jnp.repeat(a[-1:], pad, axis=0) if fill is None else jnp.full((pad,) + a.shape[1:], fill, a.dtype)
        return jnp.concatenate([a, tail], axis=0)

    def soa_blocks(a):  # (Np, ...) -> (nb, ..., B)
        a = a.reshape((nb, B) + a.shape[1:])
        return jnp.moveaxis(a, 1, -1)

    u1 = jnp.concatenate([data.u[1:], data.u[-1:]], axis=0)
    w_full = jnp.concatenate([w, jnp.zeros((1, w.shape[1]), w.dtype)], axis=0)
    dt_full = jnp.concatenate([data.dt, jnp.zeros((1,), data.dt.dtype)], axis=0)
    k = jnp.arange(Np)
    return dict(
        x=soa_blocks(rows(xs)),
        w=soa_blocks(rows(w_full, 0.0)),
        u0=soa_blocks(rows(data.u)),
        u1=soa_blocks(rows(u1)),
        t=soa_blocks(rows(data.t)),
        dt=soa_blocks(rows(dt_full, 0.0)),
        z=soa_blocks(rows(data.z, 0.0)),
        mask=soa_blocks(rows(data.mask, False)),
        moving=soa_blocks(k < N - 1),
        block=jnp.arange(nb, dtype=jnp.int32),
    )


def _prepare(model, disc, free, state: bool, theta_full, weights: Weights, blk):
    """Linearise one block and form everything the scan needs that does not depend on S.

    Returns struct-of-arrays ``A (n, n, B)``, ``Gt (n, q, B)``, ``C (n, r, B)``,
    ``iS (n, n, B)``, ``iY (n, r, B)``, the residuals ``nu (m, B)`` and ``RR (r, r)`` summed.
    """
    fd_j, out_j, free_model = _linearisers(model, disc, free)
    n, q, m = model.n, model.q, model.m
    B = blk["x"].shape[-1]
    # A gather with an index the compiler cannot prove constant: it stops XLA from fusing the
    # primal residuals (sin, cos, ...) into every tangent that uses them (docs/benchmarks.md).
    zero = lax.shift_right_logical(blk["block"], jnp.int32(31))
    idx = jnp.arange(B, dtype=jnp.int32) + zero

    def materialize(v):
        return jnp.take(v, idx, axis=-1, mode="clip")

    theta_free_model = theta_full[np.asarray(free_model, dtype=int)]
    v = jnp.concatenate([blk["x"], blk["w"], jnp.broadcast_to(theta_free_model[:, None], (len(free_model), B))], axis=0)
    _, J = fd_j(v, blk["u0"], blk["u1"], blk["t"], blk["dt"], theta_full, materialize=materialize)
    moving = blk["moving"][None, None, :]
    A = jnp.where(moving, J[:, :n], jnp.eye(n, dtype=J.dtype)[:, :, None])
    G = jnp.where(moving, J[:, n : n + q], 0.0)
    Ft = jnp.where(moving, J[:, n + q :], 0.0)

    theta_free = theta_full[np.asarray(free, dtype=int)]
    vo = jnp.concatenate([blk["x"], jnp.broadcast_to(theta_free[:, None], (len(free), B))], axis=0)
    y, Jo = out_j(vo, blk["u0"], blk["t"], theta_full, materialize=materialize)
    mask = blk["mask"]
    nu = blk["z"] - y
    nu = jnp.where(model.angle_mask[:, None], wrap_angle(nu), nu)
    nu = jnp.where(mask, nu, 0.0)
    H = jnp.where(mask[:, None, :], Jo[:, :n], 0.0)
    Ht = jnp.where(mask[:, None, :], Jo[:, n:], 0.0)

    Gt = soa.mm(G, weights.Q_sqrt[:, :, None]) if q else G
    cols_C, cols_R = [], []
    if state:
        Gw = jnp.sum(G * blk["w"][None, :, :], axis=1) if q else jnp.zeros((n, B), G.dtype)
        cols_C.append(-Gw[:, None, :])
        cols_R.append(nu[:, None, :])
    if free:
        pos = {i: j for j, i in enumerate(free_model)}
        Ft_cols = [Ft[:, pos[i] : pos[i] + 1] if i in pos else jnp.zeros((n, 1, B), Ft.dtype) for i in free]
        cols_C.append(jnp.concatenate(Ft_cols, axis=1))
        cols_R.append(-Ht)
    C = jnp.concatenate(cols_C, axis=1)
    Rho = jnp.concatenate(cols_R, axis=1)
    HR = H * weights.R_inv[:, None, None]
    iS = soa.mtm(H, HR)
    iY = soa.mtm(HR, Rho)
    RR = jnp.sum(soa.mtm(Rho, Rho * weights.R_inv[:, None, None]), axis=-1)
    return dict(A=A, Gt=Gt, C=C, iS=iS, iY=iY, nu=nu, RR=RR)


def _batch_major(a):
    return jnp.moveaxis(a, -1, 0)


def _soa(a):
    return jnp.moveaxis(a, 0, -1)


def _triu(n):
    return np.triu_indices(n)


def pack_symmetric(S):
    """Upper triangle (..., n(n+1)/2) of symmetric (..., n, n) matrices."""
    i, j = _triu(S.shape[-1])
    return S[..., i, j]


def unpack_symmetric(s, n):
    i, j = _triu(n)
    full = jnp.zeros(s.shape[:-1] + (n, n), s.dtype)
    full = full.at[..., i, j].set(s)
    return full.at[..., j, i].set(s)


def backward(model: Model, disc: Discretization, free: tuple, state: bool, theta_full, xs, w, data: Data,
             weights: Weights, keep: bool = True, gram: bool = False, keep_y: int | None = None):
    """The backward information filter over all samples, linearising block by block.

    Returns ``(S0, Y0, Cc, nu, stored)``: the information at sample 0, the summed ``Cc``
    (r, r) when ``gram`` (else None), the residuals ``nu (N, m)`` of the nominal trajectory,
    and, when ``keep``, per sample (padded to whole blocks) ``Phi (Np, n, n)``,
    ``c (Np, n, r)``, ``KA (Np, q, n)``, ``a (Np, q, r)``, ``S`` packed ``(Np, n(n+1)/2)``
    and the first ``keep_y`` (default all) columns of ``Y (Np, n, r)``.
    """
    n, q = model.n, model.q
    r = int(state) + len(free)
    N = xs.shape[0]
    B, nb = blocking(N)
    blocks = _blocks(xs, w, data, B, nb)

    def block_step(carry, blk):
        S, Y, Cc = carry
        pre = _prepare(model, disc, free, state, theta_full, weights, blk)
        Bk = _batch_major(jnp.concatenate([pre["A"], pre["Gt"], pre["C"]], axis=1))
        iS, iY = _batch_major(pre["iS"]), _batch_major(pre["iY"])

        def step(c, inp):
            S, Y = c
            Bk_k, iS_k, iY_k = inp
            S_new, Y_new, X, Yc, SC = downdate(S, Y, Bk_k, iS_k, iY_k, n, q)
            out = dict(X=X)
            if keep:
                out.update(S=S_new, Y=Y_new)
            if gram:
                out.update(Yc=Yc, SC=SC)
            return (S_new, Y_new), out

        (S, Y), o = lax.scan(step, (S, Y), (Bk, iS, iY), reverse=True)
        X = _soa(o["X"])  # (q, n + r, B)
        KA, a = X[:, :n], X[:, n:]
        res = dict(nu=pre["nu"])
        if keep:
            Phi = pre["A"] - soa.mm(pre["Gt"], KA)
            c = pre["C"] + soa.mm(pre["Gt"], a)
            res.update(Phi=_batch_major(Phi), c=_batch_major(c), KA=o["X"][:, :, :n], a=o["X"][:, :, n:],
                       S=pack_symmetric(o["S"]), Y=o["Y"][:, :, :keep_y])
        if gram:
            C = pre["C"]
            Yc, SC = _soa(o["Yc"]), _soa(o["SC"])
            GtYc = soa.mtm(pre["Gt"], Yc)
            stuff = soa.mtm(C, Yc) + soa.mtm(Yc, C) + soa.mtm(C, SC) + soa.mtm(GtYc, a)
            Cc = Cc + pre["RR"] - jnp.sum(stuff, axis=-1)
        return (S, Y, Cc), res

    init = (jnp.zeros((n, n), xs.dtype), jnp.zeros((n, r), xs.dtype), jnp.zeros((r, r), xs.dtype))
    (S0, Y0, Cc), res = lax.scan(block_step, init, blocks, reverse=True)
    nu = jnp.moveaxis(res["nu"], -1, 1).reshape((B * nb, -1))[:N]
    stored = None
    if keep:
        stored = {k: v.reshape((B * nb,) + v.shape[2:]) for k, v in res.items() if k != "nu"}
    return S0, Y0, (Cc if gram else None), nu, stored


def forward(Phi, c, dX0):
    """``dX_{k+1} = Phi_k dX_k + c_k`` (A16, A17 in closed-loop form) from ``dX0 (n, r)``.

    ``Phi (N-1, n, n)``, ``c (N-1, n, r)``; returns ``dX (N, n, r)``.
    """

    def step(dX, inp):
        Phi_k, c_k = inp
        return _mm(Phi_k, dX) + c_k, dX

    last, head = lax.scan(step, dX0, (Phi, c))
    return jnp.concatenate([head, last[None]], axis=0)


def initial_correction(S0, Y0, P0_inv, E0):
    """``dX0 = (S0 + P0^-1)^-1 (Y0 + P0^-1 E0)`` (A15) for all columns."""
    return jnp.linalg.solve(S0 + P0_inv, Y0 + P0_inv @ E0)


def gram_from(Cc, S0, Y0, P0_inv, E0):
    """The Gram matrix ``M = r' r`` of the optimal residuals from the backward pass."""
    b = P0_inv @ E0 + Y0
    M = Cc + E0.T @ P0_inv @ E0 - b.T @ jnp.linalg.solve(S0 + P0_inv, b)
    return 0.5 * (M + M.T)
