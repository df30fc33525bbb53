"""Simulated GNSS + air-data flights of the VSRA manoeuvre for the wind, delay and verdict tests
(the 145 s of Sec. IV at 20 Hz, GNSS at 5 Hz, as the issue measured them), shared by the tests and benchmarks/wind_delay_monte_carlo.py."""

import math
import tomllib

import jax.numpy as jnp

from smoothid.aircraft.simulate import DEFAULT_NOISE, TABLE1_ERRORS, simulate_flight, smooth_ramp, vsra_manoeuvre

DEG = math.pi / 180.0
GNSS = ("x", "y", "h", "vn", "ve", "vd")
AIRDATA = ("V", "alpha", "beta")
NOISE = DEFAULT_NOISE | {"V": 0.3, "alpha": 0.1 * DEG, "beta": 0.1 * DEG, "x": 1.5, "y": 1.5, "h": 1.5,
                         "vn": 0.1, "ve": 0.1, "vd": 0.1}
ERRORS = TABLE1_ERRORS | {"V.scale": 1.03, "alpha.bias": 0.5 * DEG, "beta.bias": -0.3 * DEG}
WIND = (6.2, 6.2, 0.0)  # 8.8 m/s from the south-west
DELAYS = {"gnss": 0.20, "airdata": 0.08, "attitude": 0.04}
GROUPS = {"gnss": list(GNSS), "airdata": list(AIRDATA), "attitude": ["phi", "theta", "psi"]}


def changing_wind(t):
    """A wind whose north component grows by 3 m/s and east component falls by 1.5 m/s."""
    return jnp.stack([4.0 + 3.0 * smooth_ramp(t, 20.0, 80.0), 2.0 - 1.5 * smooth_ramp(t, 40.0, 50.0), 0.0 * t])


def flight(seed=1, wind=None, delays=None, duration=145.0, rate_hz=20.0):
    """``(simulation, configuration dict)``; ``delays`` per group of ``GROUPS`` (s)."""
    per_channel = {c: tau for g, tau in (delays or {}).items() for c in GROUPS[g]}
    sim = simulate_flight(vsra_manoeuvre(), radars={}, errors=ERRORS, noise=NOISE, extra_outputs=AIRDATA + GNSS,
                          rates={c: 5.0 for c in GNSS}, wind=wind, delays=per_channel, seed=seed,
                          duration=duration, rate_hz=rate_hz)
    return sim, tomllib.loads(sim.config_toml())


def truth(sim, wind=None, delays=None) -> dict:
    t = dict(sim.errors)
    if wind is not None:
        t |= {"wind.north": wind[0], "wind.east": wind[1]}
    t |= {f"{g}.delay": v for g, v in (delays or {}).items()}
    return t


def nominal(name: str) -> float:
    return 1.0 if name.endswith(".scale") else 0.0
