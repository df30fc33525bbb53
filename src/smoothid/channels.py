"""The channel catalogue: every measurement smoothid knows, in one table (no JAX here).

A channel is a sensor reading of a flight record. Each entry says what the rest of the code
needs to know about it: whether it is an input of the kinematic model (the rate gyros and
accelerometers, Eqs. 13-15) or an output (Eq. 18 and its GNSS, barometric and radar kin),
its physical quantity (hence SI unit, display unit and noise floor), whether it is an angle
(residuals wrapped) or a heading (reported on [0, 2 pi)), a description for tables, the figure
group it is drawn in, and which measurement function of :mod:`smoothid.aircraft.sensors`
computes its true value from the aircraft's state. The readers, the configuration, the model,
the simulator and the report all read this table; adding a measurement type is one entry here
and one measurement function there (``docs/architecture.md``).

Radar channels are per site: ``<site>_range``, ``<site>_bearing``, ``<site>_elevation`` for
each site named in the configuration (:func:`radar_channels`).

Every channel obeys Eq. (12), ``measured = scale * true + bias + noise``. A *datum* channel
(barometric height, height above ground) measures against an arbitrary reference; its bias is a
datum offset, reported apart from the sensor errors.
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Literal

__all__ = [
    "Quantity",
    "Channel",
    "QUANTITIES",
    "CATALOGUE",
    "INPUTS",
    "OUTPUTS",
    "CANONICAL",
    "RADAR_SUFFIXES",
    "FIGURE_GROUPS",
    "STANDARD_GRAVITY",
    "channel",
    "is_channel",
    "radar_channels",
    "radar_site",
    "known_channels",
    "si_unit",
    "quantity",
    "suggest",
    "closest",
]

STANDARD_GRAVITY = 9.80665  # m/s^2, exact by definition
_DEG = math.pi / 180.0


@dataclass(frozen=True)
class Quantity:
    """A physical kind of channel value.

    Attributes:
        name: ``"angle"``, ``"angular_rate"``, ``"acceleration"``, ``"length"`` or ``"speed"``.
        si: the SI unit everything is stored in.
        display: the unit tables and figures use (Table 1 of the paper: deg/s, deg, g).
        display_factor: display value = SI value * display_factor.
        noise_floor: smallest noise standard deviation used (SI), so that noise-free data stay
            solvable; also the smallest a ``[noise]`` entry may give.
        noise_ceiling: largest noise standard deviation a ``[noise]`` entry may give (SI): a
            sensor noisier than this measures nothing (docs/reliability.md).
        limit: largest magnitude a sample may have (SI). Beyond it a value is not a
            measurement but a corrupt cell (1e308, a range of 1e300) and the record is refused
            before any computation; well above anything a flight records (docs/reliability.md).
    """

    name: str
    si: str
    display: str
    display_factor: float
    noise_floor: float
    noise_ceiling: float
    limit: float


QUANTITIES: dict[str, Quantity] = {
    q.name: q
    for q in (
        Quantity("angle", "rad", "deg", 1.0 / _DEG, 1e-7, math.pi, 1e4),
        Quantity("angular_rate", "rad/s", "deg/s", 1.0 / _DEG, 1e-8, 10.0, 1e3),
        Quantity("acceleration", "m/s^2", "g", 1.0 / STANDARD_GRAVITY, 1e-7, 100.0, 1e4),
        Quantity("length", "m", "m", 1.0, 1e-5, 1e4, 1e8),
        Quantity("speed", "m/s", "m/s", 1.0, 1e-6, 1e3, 1e5),
    )
}


@dataclass(frozen=True)
class Channel:
    """One entry of the catalogue.

    Attributes:
        name: canonical name (CSV column, parameter prefix ``<name>.bias``).
        role: ``"input"`` (measured rates and specific forces that drive the model) or
            ``"output"`` (measurements the model predicts).
        quantity: key of :data:`QUANTITIES`.
        description: for tables, in the style of the paper's Table 1.
        group: key of :data:`FIGURE_GROUPS` (the figure it is drawn in).
        measurement: name of the function in :data:`smoothid.aircraft.sensors.MEASUREMENTS`
            giving the true value (outputs only; the simulator uses the same function).
        heading: reported on [0, 2 pi) (compass-type angle); residuals are wrapped.
        datum: the bias is a datum offset (reference height), not a sensor error.
        datum_meaning: what that offset is, for the report's table of datum offsets.
        gated_below_speed: samples are not used when the speed named by ``gate`` is below this
            value (m/s): an angle of the velocity vector is undefined at rest.
        gate: ``"airspeed"`` or ``"ground_speed"``.
        site: radar site for radar channels, else None.
        span: for angles, the largest magnitude the quantity can have in radians (pi for a
            roll angle, pi/2 for pitch and elevation, one turn for a heading); a sample beyond
            it is not in radians, most likely degrees (:mod:`smoothid.io.plausibility`).
    """

    name: str
    role: Literal["input", "output"]
    quantity: str
    description: str
    group: str
    measurement: str | None = None
    heading: bool = False
    datum: bool = False
    datum_meaning: str = ""
    gated_below_speed: float | None = None
    gate: Literal["airspeed", "ground_speed"] | None = None
    site: str | None = None
    span: float | None = None

    @property
    def angle(self) -> bool:
        """Angle-valued: residuals are wrapped to (-pi, pi], units must carry an angle."""
        return self.quantity == "angle"

    @property
    def si_unit(self) -> str:
        return QUANTITIES[self.quantity].si

    @property
    def display_unit(self) -> str:
        return QUANTITIES[self.quantity].display

    @property
    def display_factor(self) -> float:
        return QUANTITIES[self.quantity].display_factor

    @property
    def noise_floor(self) -> float:
        return QUANTITIES[self.quantity].noise_floor

    @property
    def noise_ceiling(self) -> float:
        return QUANTITIES[self.quantity].noise_ceiling

    @property
    def limit(self) -> float:
        return QUANTITIES[self.quantity].limit

    @property
    def label(self) -> str:
        """Description followed by the name, e.g. ``"Roll rate p"``."""
        return f"{self.description} {self.name}" if self.site is None else self.description


#: Air data are not used below this airspeed, ground course below this ground speed (m/s).
AIRDATA_MIN_SPEED = 3.0
COURSE_MIN_SPEED = 3.0

_PI = math.pi
_TURN = 2.0 * math.pi

_ENTRIES = (
    # inputs, Eqs. (13)-(15)
    Channel("p", "input", "angular_rate", "Roll rate", "rates"),
    Channel("q", "input", "angular_rate", "Pitch rate", "rates"),
    Channel("r", "input", "angular_rate", "Yaw rate", "rates"),
    Channel("ax", "input", "acceleration", "Longitudinal accelerometer", "accelerations"),
    Channel("ay", "input", "acceleration", "Lateral accelerometer", "accelerations"),
    Channel("az", "input", "acceleration", "Vertical accelerometer", "accelerations"),
    # outputs, Eq. (18) and the sensors of autopilot logs
    Channel("phi", "output", "angle", "Roll attitude", "attitudes", "phi", span=_PI),
    Channel("theta", "output", "angle", "Pitch attitude", "attitudes", "theta", span=_PI / 2),
    Channel("psi", "output", "angle", "Yaw attitude", "attitudes", "psi", heading=True, span=_TURN),
    Channel("V", "output", "speed", "Airspeed", "velocity", "airspeed",
            gated_below_speed=AIRDATA_MIN_SPEED, gate="airspeed"),
    Channel("alpha", "output", "angle", "Angle of attack", "air_angles", "alpha",
            gated_below_speed=AIRDATA_MIN_SPEED, gate="airspeed", span=_PI),
    Channel("beta", "output", "angle", "Sideslip angle", "air_angles", "beta",
            gated_below_speed=AIRDATA_MIN_SPEED, gate="airspeed", span=_PI),
    Channel("x", "output", "length", "North position", "position", "north"),
    Channel("y", "output", "length", "East position", "position", "east"),
    Channel("h", "output", "length", "Height", "position", "height"),
    Channel("vn", "output", "speed", "North velocity", "velocity", "north_velocity"),
    Channel("ve", "output", "speed", "East velocity", "velocity", "east_velocity"),
    Channel("vd", "output", "speed", "Down velocity", "velocity", "down_velocity"),
    Channel("h_baro", "output", "length", "Barometric height", "position", "height", datum=True,
            datum_meaning="the barometric height at the local datum (h = 0): the barometer's reference"),
    Channel("gs", "output", "speed", "GNSS ground speed", "track", "ground_speed"),
    Channel("course", "output", "angle", "GNSS course over ground", "track", "course", heading=True,
            gated_below_speed=COURSE_MIN_SPEED, gate="ground_speed", span=_TURN),
    Channel("hagl", "output", "length", "Height above ground (laser or radio altimeter)", "position", "height",
            datum=True, datum_meaning="minus the terrain height above the local datum (flat terrain)"),
)

#: Canonical (non-radar) channels by name, inputs first.
CATALOGUE: dict[str, Channel] = {c.name: c for c in _ENTRIES}
INPUTS: tuple[str, ...] = tuple(c.name for c in _ENTRIES if c.role == "input")
OUTPUTS: tuple[str, ...] = tuple(c.name for c in _ENTRIES if c.role == "output")
CANONICAL: tuple[str, ...] = INPUTS + OUTPUTS

#: Radar channel suffix -> (quantity, measurement function, heading, span).
_RADAR = {
    "range": ("length", "radar_range", False, None),
    "bearing": ("angle", "radar_bearing", True, 2.0 * math.pi),
    "elevation": ("angle", "radar_elevation", False, math.pi / 2),
}
RADAR_SUFFIXES: tuple[str, ...] = tuple(_RADAR)

#: Figure groups in display order: key -> title. Radar groups are ``radar:<site>``.
FIGURE_GROUPS: dict[str, str] = {
    "rates": "angular rates",
    "accelerations": "specific forces",
    "attitudes": "attitude angles",
    "radar": "tracking radar",
    "position": "position and height",
    "velocity": "speed and velocity",
    "track": "ground speed and course",
    "air_angles": "angle of attack and sideslip",
}


def radar_channels(sites: Iterable[str]) -> tuple[str, ...]:
    """``S_range, S_bearing, S_elevation`` for each radar site S, in the given order."""
    return tuple(f"{s}_{k}" for s in sites for k in RADAR_SUFFIXES)


def radar_site(name: str) -> tuple[str, str] | None:
    """``(site, suffix)`` if ``name`` has the form of a radar channel, else None."""
    site, _, suffix = str(name).rpartition("_")
    if site and suffix in _RADAR and name not in CATALOGUE:
        return site, suffix
    return None


def channel(name: str) -> Channel:
    """The catalogue entry of a canonical or radar channel.

    Radar channels are recognised by their suffix (``<site>_range`` ...), whether or not the
    site is configured. Raises ValueError naming the channel when it is unknown.
    """
    if name in CATALOGUE:
        return CATALOGUE[name]
    rs = radar_site(name)
    if rs is None:
        raise ValueError(f"unknown channel {name!r}{suggest(name, CANONICAL)}")
    site, suffix = rs
    quantity_name, measurement, heading, span = _RADAR[suffix]
    return Channel(name, "output", quantity_name, f"Radar {site} {suffix}", f"radar:{site}", measurement,
                   heading=heading, site=site, span=span)


def is_channel(name: str, sites: Iterable[str] = ()) -> bool:
    """True for a canonical channel or a radar channel of one of ``sites``."""
    return name in CATALOGUE or name in radar_channels(sites)


def known_channels(sites: Iterable[str] = ()) -> tuple[str, ...]:
    """Canonical channels followed by the radar channels of the configured sites."""
    return CANONICAL + radar_channels(sites)


def si_unit(name: str) -> str | None:
    """SI unit of a canonical or radar channel (or ``time``); None if the name is unknown."""
    if name == "time":
        return "s"
    try:
        return channel(name).si_unit
    except ValueError:
        return None


def quantity(name: str) -> str:
    """Physical quantity of a channel (``"angle"``, ``"length"``, ...); ValueError if unknown."""
    return channel(name).quantity


def closest(word: str, candidates: Iterable[str]) -> str | None:
    """The candidate ``word`` was most likely meant to be: the same but for case, else the
    closest by :func:`difflib.get_close_matches` (ratio at least 0.6), else None."""
    cands = [str(c) for c in candidates]
    w = str(word)
    for c in cands:
        if c.lower() == w.lower() and c != w:
            return c
    close = difflib.get_close_matches(w, cands, n=1, cutoff=0.6)
    return close[0] if close else None


def suggest(word: str, candidates: Iterable[str]) -> str:
    """``" (did you mean 'x'?)"`` for the closest candidate, or ``""`` when none is close."""
    c = closest(word, candidates)
    return f" (did you mean '{c}'?)" if c else ""
