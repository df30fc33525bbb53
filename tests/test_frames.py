"""Frames and Euler kinematics: Eqs. (10), (11), (21), (23)."""

import numpy as np
import pytest

import smoothid  # noqa: F401  (enables x64)
from smoothid.aircraft.frames import G, body_rates, body_to_earth, earth_to_body, euler_rates

RNG = np.random.default_rng(1)


def _rx(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _ry(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _rz(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def _t_independent(phi, theta, psi):
    # Body to NED is Rz(psi) Ry(theta) Rx(phi); flipping the third row turns down into up.
    return np.diag([1.0, 1.0, -1.0]) @ _rz(psi) @ _ry(theta) @ _rx(phi)


def _random_angles(n):
    return (RNG.uniform(-np.pi, np.pi, n), RNG.uniform(-1.4, 1.4, n), RNG.uniform(0, 2 * np.pi, n))


def test_zero_angles():
    np.testing.assert_allclose(body_to_earth(0.0, 0.0, 0.0), np.diag([1.0, 1.0, -1.0]), atol=0)


def test_orthonormal_and_batched():
    phi, theta, psi = _random_angles(50)
    t = np.asarray(body_to_earth(phi, theta, psi))
    assert t.shape == (50, 3, 3)
    np.testing.assert_allclose(t @ np.swapaxes(t, 1, 2), np.broadcast_to(np.eye(3), t.shape), atol=1e-14)
    # h up makes the earth frame left-handed relative to NED: det = -1.
    np.testing.assert_allclose(np.linalg.det(t), -1.0, atol=1e-14)
    np.testing.assert_allclose(earth_to_body(phi, theta, psi), np.swapaxes(t, 1, 2), atol=0)


def test_matches_independent_rotation_product():
    for phi, theta, psi in zip(*_random_angles(20)):
        np.testing.assert_allclose(body_to_earth(phi, theta, psi), _t_independent(phi, theta, psi), atol=1e-14)


@pytest.mark.parametrize(
    "angles, body_axis, earth_vec",
    [
        ((0.0, 0.0, np.pi / 2), [1, 0, 0], [0, 1, 0]),  # heading east: nose points east
        ((0.0, np.pi / 2, 0.0), [1, 0, 0], [0, 0, 1]),  # pitched up 90 deg: nose points up
        ((np.pi / 2, 0.0, 0.0), [0, 1, 0], [0, 0, -1]),  # right wing down
        ((0.0, 0.0, np.pi / 2), [0, 1, 0], [-1, 0, 0]),  # heading east: right wing points south
        ((0.0, 0.0, 0.0), [0, 0, 1], [0, 0, -1]),  # body z is down
    ],
)
def test_known_rotations(angles, body_axis, earth_vec):
    np.testing.assert_allclose(body_to_earth(*angles) @ np.array(body_axis, float), earth_vec, atol=1e-15)


def test_level_flight_specific_force():
    # Eq. (22) with zero acceleration: a = L [0, 0, g].
    for psi in (0.0, 1.0, 4.0):
        a = earth_to_body(0.0, 0.0, psi) @ np.array([0.0, 0.0, G])
        np.testing.assert_allclose(a, [0.0, 0.0, -9.80665], atol=1e-14)


def test_level_coordinated_turn_load_factor():
    # Level turn at bank phi: horizontal acceleration g tan(phi) toward the turn centre, so the
    # accelerometers read az = -g / cos(phi), ax = ay = 0.
    phi, psi = np.radians(60.0), 0.7
    centre = np.array([-np.sin(psi), np.cos(psi), 0.0])  # to the right of the track
    acc = G * np.tan(phi) * centre
    a = earth_to_body(phi, 0.0, psi) @ (acc + [0.0, 0.0, G])
    np.testing.assert_allclose(a, [0.0, 0.0, -2.0 * G], atol=1e-13)


def test_euler_and_body_rates_are_inverse():
    phi, theta, _ = _random_angles(100)
    pqr = RNG.normal(size=(100, 3))
    eul = euler_rates(phi, theta, *pqr.T)
    assert eul.shape == (100, 3)
    np.testing.assert_allclose(body_rates(phi, theta, *np.asarray(eul).T), pqr, atol=1e-12)
    np.testing.assert_allclose(euler_rates(phi, theta, *np.asarray(body_rates(phi, theta, *pqr.T)).T), pqr, atol=1e-12)


def test_euler_rates_special_cases():
    np.testing.assert_allclose(euler_rates(0.0, 0.0, 0.1, 0.2, 0.3), [0.1, 0.2, 0.3], atol=0)
    # Banked 90 deg right: a pitch rate turns the heading, a yaw rate lowers the nose.
    np.testing.assert_allclose(euler_rates(np.pi / 2, 0.0, 0.0, 0.2, 0.0), [0.0, 0.0, 0.2], atol=1e-15)
    np.testing.assert_allclose(euler_rates(np.pi / 2, 0.0, 0.0, 0.0, 0.3), [0.0, -0.3, 0.0], atol=1e-15)


def test_body_rates_match_finite_difference_of_rotation():
    # Independent check of Eq. (21): Tdot = T [omega x] for body rates omega.
    phi, theta, psi = 0.4, -0.3, 2.0
    rates = np.array([0.05, -0.02, 0.07])
    dt = 1e-6
    t_plus = _t_independent(*(np.array([phi, theta, psi]) + rates * dt))
    t_minus = _t_independent(*(np.array([phi, theta, psi]) - rates * dt))
    skew = _t_independent(phi, theta, psi).T @ (t_plus - t_minus) / (2 * dt)
    omega = np.array([skew[2, 1], skew[0, 2], skew[1, 0]])
    np.testing.assert_allclose(body_rates(phi, theta, *rates), omega, atol=1e-9)
