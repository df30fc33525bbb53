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

from .smoother import _mm, _spd_solve

__all__ = ["multi_rhs_smooth", "gram"]


def multi_rhs_smooth(A, Gt, H, R_inv, P0_inv, C, Rho, E0):
    """Solve the accessory problem for every column.

    Shapes: ``A (N-1, n, n)``, ``Gt (N-1, n, q)``, ``H (N, m, n)`` (missing rows zero),
    ``R_inv (m,)``, ``P0_inv (n, n)``, ``C (N-1, n, r)``, ``Rho (N, m, r)``, ``E0 (n, r)``.

    Returns ``dX (N, n, r)``, ``V (N-1, q, r)``, ``S (N, n, n)`` and ``Y (N, n, r)`` (so that
    the costates of a column are ``S dX - Y``, A18).
    """
    HR = H * R_inv[None, :, None]
    info_S = jnp.einsum("kmi,kmj->kij", HR, H)
    info_Y = jnp.einsum("kmi,kmp->kip", HR, Rho)
    q = Gt.shape[2]
    n = A.shape[1]
    eye_q = jnp.eye(q)

    def backward(carry, inp):
        S, Y = carry  # S_{k+1/k+1} (n, n), Y_{k+1/k+1} (n, r)
        A_k, Gt_k, C_k, iS_k, iY_k = inp
        SGt = _mm(S, Gt_k)
        P = eye_q + _mm(Gt_k.T, SGt)
        X = _spd_solve(P, jnp.concatenate([SGt.T, Gt_k.T], axis=1))
        Kt, MGt = X[:, :n], X[:, n:]  # Mt Gt' S and Mt Gt'
        S_tilde = S - _mm(SGt, Kt)
        Y_tilde = Y - _mm(SGt, _mm(MGt, Y))  # (I - Gt Kt)' Y
        Y_new = _mm(A_k.T, Y_tilde - _mm(S_tilde, C_k)) + iY_k  # A13 with the forcing
        S_new = _mm(_mm(A_k.T, S_tilde), A_k) + iS_k  # A14, A10
        S_new = 0.5 * (S_new + S_new.T)
        return (S_new, Y_new), (S_new, Y_new, Kt, MGt, Y)

    last = (info_S[-1], info_Y[-1])
    (S0, Y0), (S_head, Y_head, Kt, MGt, Y_next) = lax.scan(
        backward, last, (A, Gt, C, info_S[:-1], info_Y[:-1]), reverse=True
    )
    dX0 = jnp.linalg.solve(S0 + P0_inv, Y0 + P0_inv @ E0)  # A15

    def forward(dX, inp):
        A_k, Gt_k, C_k, Kt_k, MGt_k, Yn_k = inp
        AdX = _mm(A_k, dX) + C_k
        V = _mm(MGt_k, Yn_k) - _mm(Kt_k, AdX)  # A16
        return AdX + _mm(Gt_k, V), (dX, V)  # A17

    dX_last, (dX_head, V) = lax.scan(forward, dX0, (A, Gt, C, Kt, MGt, Y_next))
    dX = jnp.concatenate([dX_head, dX_last[None]], axis=0)
    S = jnp.concatenate([S_head, last[0][None]], axis=0)
    Y = jnp.concatenate([Y_head, last[1][None]], axis=0)
    return dX, V, S, Y


def gram(dX, V, H, R_inv, P0_inv, Rho, E0):
    """``r_a' r_b`` (r, r) of the optimal residual vectors of the columns."""
    res = Rho - jnp.einsum("kmi,kip->kmp", H, dX)
    M = jnp.einsum("kmp,m,kmr->pr", res, R_inv, res)
    M = M + jnp.einsum("kqp,kqr->pr", V, V)
    d0 = dX[0] - E0
    return M + d0.T @ P0_inv @ d0
