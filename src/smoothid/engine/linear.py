"""The accessory linear smoothing problem (A8) with several right-hand sides at once.

Columns ``j = 0 .. r-1`` each pose the problem

    min  |P0^1/2 (dx_0 - e0_j)|^2 + sum_k |v_k|^2 + sum_k |R^-1/2 (rho_kj - H_k dx_k)|^2
    s.t. dx_{k+1} = A_k dx_k + Gt_k v_k + c_kj

in whitened noise ``v`` (``Gt = G Q^1/2``). All columns share ``A``, ``Gt``, ``H``, ``R`` and
``P0``, hence the Riccati matrices ``S`` of the backward information filter (A10, A14); only
the information vectors (A9, A13, with the forcing adding ``-S~ c`` to the bracket of A13)
and the forward smoother (A15 to A17) carry the columns. One column with
``c = -G w``, ``rho = nu`` and ``e0 = x0_prior - x_0`` is the smoother step of Appendix A in
terms of the *new* noise; a column with ``c = d f_d / d theta_i``, ``rho = -d(E h + b)/d theta_i``
and ``e0 = 0`` is the response of the smoothed solution to a parameter change.
"""

from __future__ import annotations

import jax.numpy as jnp
from jax import lax

from . import sweep

__all__ = ["multi_rhs_smooth", "gram"]


def multi_rhs_smooth(A, Gt, H, R_inv, P0_inv, C, Rho, E0):
    """Solve the accessory problem for every column.

    Shapes: ``A (N-1, n, n)``, ``Gt (N-1, n, q)``, ``H (N, m, n)`` (missing rows zero),
    ``R_inv (m,)``, ``P0_inv (n, n)``, ``C (N-1, n, r)``, ``Rho (N, m, r)``, ``E0 (n, r)``.

    Returns ``dX (N, n, r)``, ``V (N-1, q, r)``, ``S (N, n, n)`` and ``Y (N, n, r)`` (so that
    the costates of a column are ``S dX - Y``, A18).

    The time downdate is :func:`smoothid.engine.sweep.downdate`, the step the fused sweeps of
    the smoother, the joint strategy and the information run; here it acts on Jacobians
    given for all samples.
    """
    n, q = A.shape[1], Gt.shape[2]
    HR = H * R_inv[None, :, None]
    info = jnp.concatenate([jnp.einsum("kmi,kmj->kij", HR, H), jnp.einsum("kmi,kmp->kip", HR, Rho)], axis=2)
    Bk = jnp.concatenate([A, Gt, C], axis=2)

    def backward(SY, inp):
        SY_new, X, _, _ = sweep.downdate(SY, *inp, n, q)
        return SY_new, (SY_new, X)

    SY0, (SY_head, X) = lax.scan(backward, info[-1], (Bk, info[:-1]), reverse=True)
    S0, Y0 = SY0[:, :n], SY0[:, n:]
    KA, a = X[:, :, :n], X[:, :, n:]
    dX0 = sweep.initial_correction(S0, Y0, P0_inv, E0)  # A15
    Phi = A - jnp.einsum("kiq,kqj->kij", Gt, KA)
    c = C + jnp.einsum("kiq,kqr->kir", Gt, a)
    dX = sweep.forward(Phi, c, dX0)  # A17
    V = a - jnp.einsum("kqj,kjr->kqr", KA, dX[:-1])  # A16
    SY = jnp.concatenate([SY_head, info[-1][None]], axis=0)
    return dX, V, SY[:, :, :n], SY[:, :, n:]


def gram(dX, V, H, R_inv, P0_inv, Rho, E0):
    """``r_a' r_b`` (r, r) of the optimal residual vectors of the columns."""
    res = Rho - jnp.einsum("kmi,kip->kmp", H, dX)
    M = jnp.einsum("kmp,m,kmr->pr", res, R_inv, res)
    M = M + jnp.einsum("kqp,kqr->pr", V, V)
    d0 = dX[0] - E0
    return M + d0.T @ P0_inv @ d0
