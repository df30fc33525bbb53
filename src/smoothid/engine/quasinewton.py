"""Quasi-Newton minimisation with the rank-two inverse update (Appendix B).

The outer loop of Sec. II: ``theta_{i+1} = theta_i - alpha_i H_i grad J_i`` (Eq. B1) with a
line search for ``alpha_i`` and the BFGS update of the inverse Hessian ``H`` (Eq. B5). The
objective is a plain Python callable returning ``(f, g)``: here each call is one
(warm-started) smoothing and one costate gradient, so evaluations are counted and kept few.

The line search brackets a step satisfying the strong Wolfe conditions and shrinks the
bracket by safeguarded cubic interpolation (Nocedal and Wright, Algorithms 3.5 and 3.6).
The curvature condition guarantees ``p'q > 0``, so B5 keeps ``H`` positive definite.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from .linalg import symmetrize
from .status import Status

__all__ = ["BFGSOptions", "QuasiNewtonResult", "bfgs_inverse_update", "minimize_bfgs", "precision_status"]


@dataclass(frozen=True)
class BFGSOptions:
    """Stopping rules and line-search constants.

    The tests are on the scaled variables the caller passes in. Convergence is declared when
    any of: the Newton decrement ``1/2 g' H g`` (the expected further decrease of J) is below
    ``decrement_tol``; the gradient inf-norm is below ``gtol``; or the last step changed no
    variable by more than ``xtol`` and the cost by no more than ``ftol * max(1, |f|)``.
    """

    max_iterations: int = 100
    gtol: float = 1e-7
    xtol: float = 1e-9
    ftol: float = 1e-13
    decrement_tol: float = 1e-6
    c1: float = 1e-4
    c2: float = 0.9
    max_line_search: int = 20


@dataclass
class QuasiNewtonResult:
    """Outcome of :func:`minimize_bfgs`."""

    x: np.ndarray
    f: float
    g: np.ndarray
    H: np.ndarray
    iterations: int
    evaluations: int
    status: Status
    message: str
    f_history: list = field(default_factory=list)
    gnorm_history: list = field(default_factory=list)

    @property
    def converged(self) -> bool:
        return self.status.converged


def bfgs_inverse_update(H, p, q):
    """Rank-two BFGS update of the inverse Hessian, Eq. (B5).

    ``H+ = H + (1 + q'Hq / p'q) pp'/p'q - (p q'H + H q p') / p'q``, with
    ``p = x_{i+1} - x_i`` and ``q = g_{i+1} - g_i`` (Eq. B2). Returns ``H`` unchanged when
    ``p'q`` is not positive (the update would lose positive definiteness).
    """
    H = np.asarray(H, dtype=float)
    p = np.asarray(p, dtype=float)
    q = np.asarray(q, dtype=float)
    pq = float(p @ q)
    if not pq > 1e-300:
        return H
    Hq = H @ q
    H_new = H + (1.0 + float(q @ Hq) / pq) * np.outer(p, p) / pq - (np.outer(p, Hq) + np.outer(Hq, p)) / pq
    return symmetrize(H_new)


def _cubic_min(a, fa, ga, b, fb, gb):
    """Minimiser of the cubic interpolating (a, fa, ga), (b, fb, gb), or None."""
    d1 = ga + gb - 3.0 * (fa - fb) / (a - b)
    disc = d1 * d1 - ga * gb
    if disc < 0:
        return None
    d2 = math.copysign(math.sqrt(disc), b - a)
    denom = gb - ga + 2.0 * d2
    if denom == 0:
        return None
    x = b - (b - a) * (gb + d2 - d1) / denom
    return x if np.isfinite(x) else None


def _line_search(fun, x, f0, g0, d, opts, alpha0=1.0):
    """Strong-Wolfe line search along ``d``. Returns (alpha, f, g, evaluations, ok)."""
    dg0 = float(g0 @ d)
    evals = 0

    def phi(a):
        nonlocal evals
        evals += 1
        f, g = fun(x + a * d)
        return float(f), np.asarray(g, dtype=float)

    def zoom(lo, f_lo, g_lo, hi, f_hi, g_hi):
        for _ in range(opts.max_line_search):
            dlo, dhi = float(g_lo @ d), float(g_hi @ d)
            a = _cubic_min(lo, f_lo, dlo, hi, f_hi, dhi) if np.isfinite(f_hi) else None
            lo_b, hi_b = min(lo, hi), max(lo, hi)
            margin = 0.1 * (hi_b - lo_b)
            if a is None or not (lo_b + margin <= a <= hi_b - margin):
                a = 0.5 * (lo + hi)
            f_a, g_a = phi(a)
            if not np.isfinite(f_a) or f_a > f0 + opts.c1 * a * dg0 or f_a >= f_lo:
                hi, f_hi, g_hi = a, f_a, g_a
            else:
                dga = float(g_a @ d)
                if abs(dga) <= -opts.c2 * dg0:
                    return a, f_a, g_a, True
                if dga * (hi - lo) >= 0:
                    hi, f_hi, g_hi = lo, f_lo, g_lo
                lo, f_lo, g_lo = a, f_a, g_a
            if abs(hi - lo) < 1e-14 * max(1.0, abs(lo)):
                break
        ok = f_lo < f0
        return lo, f_lo, g_lo, ok

    a_prev, f_prev, g_prev = 0.0, f0, g0
    a = alpha0
    for i in range(opts.max_line_search):
        f_a, g_a = phi(a)
        if not np.isfinite(f_a) or f_a > f0 + opts.c1 * a * dg0 or (i > 0 and f_a >= f_prev):
            a, f_a, g_a, ok = zoom(a_prev, f_prev, g_prev, a, f_a, g_a)
            return a, f_a, g_a, evals, ok
        dga = float(g_a @ d)
        if abs(dga) <= -opts.c2 * dg0:
            return a, f_a, g_a, evals, True
        if dga >= 0:
            a, f_a, g_a, ok = zoom(a, f_a, g_a, a_prev, f_prev, g_prev)
            return a, f_a, g_a, evals, ok
        a_prev, f_prev, g_prev = a, f_a, g_a
        a = 2.0 * a
    return a_prev, f_prev, g_prev, evals, f_prev < f0


def minimize_bfgs(
    fun: Callable,
    x0,
    H0=None,
    options: BFGSOptions = BFGSOptions(),
    callback: Callable | None = None,
    f0_g0=None,
) -> QuasiNewtonResult:
    """Minimise ``fun`` (returning ``(f, g)``) from ``x0`` by Eqs. (B1), (B2) and (B5).

    Args:
        fun: objective and gradient at a point (k,).
        x0: (k,) starting point.
        H0: (k, k) initial inverse Hessian (symmetric positive definite); identity if None,
            in which case it is rescaled by ``p'q / q'q`` after the first step.
        options: stopping rules.
        callback: called as ``callback(iteration, f, gnorm)`` after every iteration.
        f0_g0: ``(f, g)`` at ``x0`` if already known.
    """
    x = np.asarray(x0, dtype=float).copy()
    k = x.size
    identity_start = H0 is None
    H = np.eye(k) if H0 is None else np.asarray(H0, dtype=float).copy()
    if f0_g0 is None:
        f, g = fun(x)
        evals = 1
    else:
        f, g = f0_g0
        evals = 0
    f = float(f)
    g = np.asarray(g, dtype=float)
    f_hist, gn_hist = [f], [float(np.max(np.abs(g))) if k else 0.0]
    status = Status.MAX_ITERATIONS
    it = 0

    def decrement(Hm, gv):
        return 0.5 * float(gv @ Hm @ gv)

    if k == 0:
        return QuasiNewtonResult(x, f, g, H, 0, evals, Status.GRADIENT, "no free parameters", f_hist, gn_hist)
    if gn_hist[-1] <= options.gtol:
        return QuasiNewtonResult(x, f, g, H, 0, evals, Status.GRADIENT, Status.GRADIENT.value, f_hist, gn_hist)

    for it in range(1, options.max_iterations + 1):
        d = -H @ g
        if float(g @ d) >= 0:  # lost descent: restart from the steepest descent
            H = np.eye(k)
            d = -g
        alpha, f_new, g_new, ne, ok = _line_search(fun, x, f, g, d, options)
        evals += ne
        if not ok:
            it -= 1
            status = precision_status(decrement(H, g), options.decrement_tol)
            break
        p = alpha * d
        q = g_new - g
        if identity_start and it == 1 and float(q @ q) > 0 and float(p @ q) > 0:
            H = np.eye(k) * float(p @ q) / float(q @ q)
        H = bfgs_inverse_update(H, p, q)
        df = f - f_new
        x, f, g = x + p, f_new, g_new
        f_hist.append(f)
        gn_hist.append(float(np.max(np.abs(g))))
        if callback is not None:
            callback(it, f, gn_hist[-1])
        if decrement(H, g) <= options.decrement_tol:
            status = Status.DECREMENT
            break
        if gn_hist[-1] <= options.gtol:
            status = Status.GRADIENT
            break
        if np.max(np.abs(p)) <= options.xtol and abs(df) <= options.ftol * max(1.0, abs(f)):
            status = Status.STEP
            break
    return QuasiNewtonResult(x, f, g, H, it, evals, status, status.value, f_hist, gn_hist)


def precision_status(decrement: float, decrement_tol: float) -> Status:
    """Status when no step lowers the cost any more: converged if the expected further decrease
    is within a thousand times the tolerance (the cost is then flat to rounding)."""
    return Status.PRECISION if decrement <= 1e3 * decrement_tol else Status.LINE_SEARCH
