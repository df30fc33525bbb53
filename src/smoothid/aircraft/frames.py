"""Coordinate frames and Euler-angle kinematics (Eqs. 10, 11, 21, 23).

Frames (see ERRATA): earth x north, y east, h up; body x forward, y right, z down; Euler
angles 3-2-1 (psi, theta, phi). All functions are pure ``jax.numpy``, broadcast over any
leading shape of their (equal-shaped) angle arguments and are safe to trace and differentiate.
"""

from __future__ import annotations

import jax.numpy as jnp

__all__ = ["G", "body_to_earth", "earth_to_body", "euler_rates", "body_rates"]

#: Standard gravity, m/s^2 (flat non-rotating earth, Eqs. 11 and 22).
G = 9.80665


def body_to_earth(phi, theta, psi):
    """Direction cosine matrix T of Eq. (11), body (fwd, right, down) to earth (N, E, up).

    Args:
        phi, theta, psi: roll, pitch, yaw in rad, scalars or arrays of one shape ``S``.

    Returns:
        T of shape ``S + (3, 3)``. Its third row is minus the NED "down" row, because h is up.
    """
    phi, theta, psi = jnp.broadcast_arrays(*(jnp.asarray(a, dtype=float) for a in (phi, theta, psi)))
    sph, cph = jnp.sin(phi), jnp.cos(phi)
    sth, cth = jnp.sin(theta), jnp.cos(theta)
    sps, cps = jnp.sin(psi), jnp.cos(psi)
    rows = (
        (cth * cps, sph * sth * cps - cph * sps, cph * sth * cps + sph * sps),
        (cth * sps, sph * sth * sps + cph * cps, cph * sth * sps - sph * cps),
        (sth, -sph * cth, -cph * cth),
    )
    return jnp.stack([jnp.stack(r, axis=-1) for r in rows], axis=-2)


def earth_to_body(phi, theta, psi):
    """Direction cosine matrix L = T^T of Eq. (23), earth (N, E, up) to body; shape ``S + (3, 3)``."""
    return jnp.swapaxes(body_to_earth(phi, theta, psi), -1, -2)


def euler_rates(phi, theta, p, q, r):
    """Euler angle rates from body rates, Eq. (10).

    Args:
        phi, theta: roll and pitch, rad; p, q, r: body rates, rad/s (one broadcast shape ``S``).

    Returns:
        ``S + (3,)`` array of (phidot, thetadot, psidot), rad/s. Singular at theta = +-90 deg.
    """
    sph, cph = jnp.sin(phi), jnp.cos(phi)
    tth, cth = jnp.tan(theta), jnp.cos(theta)
    phidot = p + q * sph * tth + r * cph * tth
    thetadot = q * cph - r * sph
    psidot = (q * sph + r * cph) / cth
    return jnp.stack(jnp.broadcast_arrays(phidot, thetadot, psidot), axis=-1)


def body_rates(phi, theta, phidot, thetadot, psidot):
    """Body rates from Euler angle rates, Eq. (21); the inverse of :func:`euler_rates`.

    Args:
        phi, theta: rad; phidot, thetadot, psidot: rad/s (one broadcast shape ``S``).

    Returns:
        ``S + (3,)`` array of (p, q, r), rad/s.
    """
    sph, cph = jnp.sin(phi), jnp.cos(phi)
    sth, cth = jnp.sin(theta), jnp.cos(theta)
    p = phidot - psidot * sth
    q = thetadot * cph + psidot * sph * cth
    r = -thetadot * sph + psidot * cph * cth
    return jnp.stack(jnp.broadcast_arrays(p, q, r), axis=-1)
