"""Small geometry helpers for log readers: GNSS to a local tangent plane, quaternion to Euler."""

from __future__ import annotations

import numpy as np

WGS84_A = 6378137.0
WGS84_F = 1.0 / 298.257223563
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)


def geodetic_to_local(lat_deg, lon_deg, alt_m, ref: tuple[float, float, float]):
    """Flat-earth x (north), y (east), h (up) in m about ``ref = (lat deg, lon deg, alt m)``.

    Uses the WGS-84 meridian and prime-vertical radii at the reference latitude; adequate
    within a few tens of km of the reference, which is the scale of a test flight.
    """
    lat0, lon0, alt0 = (float(v) for v in ref)
    phi0 = np.radians(lat0)
    s2 = np.sin(phi0) ** 2
    r_meridian = WGS84_A * (1.0 - WGS84_E2) / (1.0 - WGS84_E2 * s2) ** 1.5
    r_normal = WGS84_A / np.sqrt(1.0 - WGS84_E2 * s2)
    dlat = np.radians(np.asarray(lat_deg, dtype=np.float64) - lat0)
    dlon = np.radians((np.asarray(lon_deg, dtype=np.float64) - lon0 + 180.0) % 360.0 - 180.0)
    x = dlat * (r_meridian + alt0)
    y = dlon * (r_normal + alt0) * np.cos(phi0)
    h = np.asarray(alt_m, dtype=np.float64) - alt0
    return x, y, h


def quat_to_euler(qw, qx, qy, qz):
    """Euler 3-2-1 angles (phi, theta, psi) in rad of body-to-NED quaternions; psi in [0, 2pi)."""
    qw, qx, qy, qz = (np.asarray(a, dtype=np.float64) for a in (qw, qx, qy, qz))
    n = np.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
    with np.errstate(invalid="ignore", divide="ignore"):
        qw, qx, qy, qz = qw / n, qx / n, qy / n, qz / n
    phi = np.arctan2(2.0 * (qw * qx + qy * qz), 1.0 - 2.0 * (qx * qx + qy * qy))
    theta = np.arcsin(np.clip(2.0 * (qw * qy - qz * qx), -1.0, 1.0))
    psi = np.arctan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
    return phi, theta, wrap_2pi(psi)


def wrap_2pi(a):
    """Angles mapped to [0, 2pi)."""
    out = np.mod(np.asarray(a, dtype=np.float64), 2.0 * np.pi)
    return np.where(out >= 2.0 * np.pi, 0.0, out)
