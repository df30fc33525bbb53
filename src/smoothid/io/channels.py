"""Canonical channel names, their SI units and order.

Kept independent of ``smoothid.aircraft`` so that reading data never imports JAX; the names and
order match ``smoothid.aircraft.kinematic`` (INPUT_CHANNELS, BASE_OUTPUTS, RADAR_SUFFIXES).
"""

from __future__ import annotations

from collections.abc import Iterable

__all__ = [
    "INPUTS",
    "OUTPUTS",
    "CANONICAL",
    "RADAR_SUFFIXES",
    "SI_UNIT",
    "ANGLE_CHANNELS",
    "radar_channels",
    "known_channels",
    "si_unit",
]

INPUTS: tuple[str, ...] = ("p", "q", "r", "ax", "ay", "az")
OUTPUTS: tuple[str, ...] = (
    "phi", "theta", "psi", "V", "alpha", "beta", "x", "y", "h", "vn", "ve", "vd", "h_baro",
)
CANONICAL: tuple[str, ...] = INPUTS + OUTPUTS
RADAR_SUFFIXES: tuple[str, ...] = ("range", "bearing", "elevation")

SI_UNIT: dict[str, str] = {
    "time": "s",
    "p": "rad/s", "q": "rad/s", "r": "rad/s",
    "ax": "m/s^2", "ay": "m/s^2", "az": "m/s^2",
    "phi": "rad", "theta": "rad", "psi": "rad", "alpha": "rad", "beta": "rad",
    "V": "m/s", "vn": "m/s", "ve": "m/s", "vd": "m/s",
    "x": "m", "y": "m", "h": "m", "h_baro": "m",
}
_RADAR_UNIT = {"range": "m", "bearing": "rad", "elevation": "rad"}

#: Channels whose values are angles (a unit must carry an angle, e.g. deg, to convert).
ANGLE_CHANNELS = frozenset({"phi", "theta", "psi", "alpha", "beta"})


def radar_channels(radars: Iterable[str]) -> tuple[str, ...]:
    """``S_range, S_bearing, S_elevation`` for each radar site S, in the given order."""
    return tuple(f"{s}_{k}" for s in radars for k in RADAR_SUFFIXES)


def known_channels(radars: Iterable[str] = ()) -> tuple[str, ...]:
    """Canonical channels followed by the radar channels of the configured sites."""
    return CANONICAL + radar_channels(radars)


def si_unit(channel: str) -> str | None:
    """SI unit of a canonical or radar channel (or ``time``); None if the name is unknown."""
    if channel in SI_UNIT:
        return SI_UNIT[channel]
    site, _, suffix = channel.rpartition("_")
    if site and suffix in _RADAR_UNIT:
        return _RADAR_UNIT[suffix]
    return None
