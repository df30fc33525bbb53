"""Dense (batch) least-squares forms of the smoothing problem, for checking the recursions.

The smoothing cost of Eq. (A3) is 1/2 |r(v)|^2 with v = [x_0, w_0, ..., w_{N-2}] and
r = [P0^-1/2 (x_0 - x0); Q^-1/2 w_k ...; R^-1/2 nu_k (present samples) ...]. The Jacobian of r
is taken by autodiff of the whole rollout, so nothing of the recursions is reused.
"""

import jax
import jax.numpy as jnp
import numpy as np

from smoothid.engine.smoother import residuals, rollout


def _sqrt_psd(a):
    vals, vecs = np.linalg.eigh(np.asarray(a))
    return (vecs * np.sqrt(np.clip(vals, 0, None))) @ vecs.T


def residual_vector(model, disc, theta, data, weights):
    n, q = model.n, model.q
    N = data.N
    sP0 = jnp.asarray(_sqrt_psd(weights.P0_inv))
    sQ = jnp.asarray(_sqrt_psd(weights.Q_pinv))
    sR = jnp.sqrt(weights.R_inv)
    mask = np.asarray(data.mask).ravel()

    def r(v):
        x0 = v[:n]
        w = v[n:].reshape(N - 1, q)
        xs = rollout(model, disc, x0, w, theta, data)
        nu = residuals(model, xs, theta, data) * sR[None, :]
        return jnp.concatenate([sP0 @ (x0 - weights.x0), (w @ sQ).ravel(), nu.ravel()[mask]])

    return r


def gauss_newton_step(model, disc, theta, data, weights, x0, w):
    """Dense Gauss-Newton step of the accessory problem (A8) at (x0, w)."""
    r = residual_vector(model, disc, theta, data, weights)
    v = jnp.concatenate([x0, w.ravel()])
    Jr = np.asarray(jax.jacfwd(r)(v))
    rv = np.asarray(r(v))
    step = -np.linalg.solve(Jr.T @ Jr, Jr.T @ rv)
    return step[: model.n], step[model.n :].reshape(w.shape)
