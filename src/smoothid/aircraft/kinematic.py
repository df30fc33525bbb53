"""The paper's 9-state aircraft kinematic model, Eqs. (12)-(18).

States x (9,): ``STATE_NAMES`` = phi, theta, psi (rad), x, y, h (m; north, east, up) and
xdot, ydot, hdot (m/s). Inputs u (6,): the MEASURED rates p, q, r (rad/s) and specific forces
ax, ay, az (m/s^2). Process noises w (6,): the measurement noise of those same sensors, in
channel units, so ``Q = diag(sigma^2)`` of the sensor noise per sample.

Every sensor obeys Eq. (12), ``xi_m = s xi + b + n``. The input sensors' s and b are the model
parameters ``"<input>.scale"`` and ``"<input>.bias"``; the model inverts Eq. (12) (Eqs. 13-15).
The output sensors' s and b are added by the engine (``Model.outputs_with_errors``), so
``measurement`` returns the true outputs h_m, each from the catalogue's measurement function
(:mod:`smoothid.aircraft.sensors`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import jax
import jax.numpy as jnp

from smoothid import channels
from smoothid.aircraft.frames import G, body_to_earth, euler_rates
from smoothid.aircraft.sensors import MEASUREMENTS, Situation
from smoothid.engine.cache import MODELS
from smoothid.engine.model import Model

__all__ = [
    "INPUT_CHANNELS",
    "STATE_NAMES",
    "BASE_OUTPUTS",
    "RADAR_SUFFIXES",
    "KinematicSpec",
    "KinematicModel",
    "kinematic_model",
    "model_for",
    "channel_names_for_radars",
    "output_unit_kind",
    "input_parameter_names",
    "corrected_inputs",
    "situation",
    "air_data_along",
]

STATE_NAMES = ("phi", "theta", "psi", "x", "y", "h", "xdot", "ydot", "hdot")
INPUT_CHANNELS = channels.INPUTS
#: Outputs that do not depend on radar sites, in catalogue order.
BASE_OUTPUTS = channels.OUTPUTS
RADAR_SUFFIXES = channels.RADAR_SUFFIXES

_GYRO_BIAS_TYPICAL = 1e-3  # rad/s
_ACCEL_BIAS_TYPICAL = 1e-2  # m/s^2
_SCALE_TYPICAL = 1e-2


def input_parameter_names() -> tuple[str, ...]:
    """Model parameter names, ``("p.scale", "p.bias", ..., "az.scale", "az.bias")`` (12,)."""
    return tuple(f"{c}.{k}" for c in INPUT_CHANNELS for k in ("scale", "bias"))


_N_INPUT_PARAMETERS = 2 * len(INPUT_CHANNELS)


def channel_names_for_radars(radars: Mapping[str, Sequence[float]] | Sequence[str]) -> tuple[str, ...]:
    """Radar output channel names ``S_range, S_bearing, S_elevation`` for each site S, in order."""
    return channels.radar_channels(radars)


def output_unit_kind(name: str) -> str:
    """Physical quantity of a channel (``"angle"``, ``"length"``, ``"speed"``,
    ``"angular_rate"``, ``"acceleration"``), from the catalogue; ValueError if unknown."""
    return channels.quantity(name)


@dataclass(frozen=True)
class KinematicSpec:
    """Everything that shapes the kinematic model of a record (hashable: it keys the cache).

    Attributes:
        outputs: output channel names, catalogue outputs and radar channels of ``radars``.
        radars: ``((site, (north, east, up)), ...)`` in m, local earth frame.
        lever_arm: (lx, ly, lz), m, air-data sensor position from the c.g. in body axes.
    """

    outputs: tuple[str, ...]
    radars: tuple[tuple[str, tuple[float, float, float]], ...] = ()
    lever_arm: tuple[float, float, float] = (0.0, 0.0, 0.0)

    @classmethod
    def make(cls, outputs, radars=None, lever_arm=(0.0, 0.0, 0.0)) -> "KinematicSpec":
        """Normalise user input (mappings, lists) and validate it (ValueError naming the fault)."""
        sites = _check_radars(radars or {})
        lever = tuple(float(v) for v in lever_arm)
        if len(lever) != 3:
            raise ValueError(f"airdata_lever_arm must have 3 components, got {lever_arm!r}")
        outputs = tuple(outputs)
        radar_outputs = channels.radar_channels(sites)
        for o in outputs:
            if o not in channels.OUTPUTS and o not in radar_outputs:
                raise ValueError(
                    f"unknown output {o!r}; expected one of {channels.OUTPUTS} or a radar channel "
                    f"{radar_outputs or '(no radars given)'}"
                )
        return cls(outputs, tuple(sites.items()), lever)


@dataclass(frozen=True, eq=False)
class KinematicModel(Model):
    """The engine's :class:`~smoothid.engine.model.Model` of a :class:`KinematicSpec`.

    The specification travels with the model so that the comparison methods (SMACK) can build
    their own model of the same record.
    """

    spec: KinematicSpec | None = None


def _check_radars(radars) -> dict[str, tuple[float, float, float]]:
    out = {}
    for site, pos in dict(radars).items():
        if not isinstance(site, str) or not site or "." in site or site in channels.CATALOGUE:
            raise ValueError(f"bad radar site name {site!r}")
        pos = tuple(float(v) for v in pos)
        if len(pos) != 3:
            raise ValueError(f"radar {site!r}: position must be (north, east, up), got {pos}")
        out[site] = pos
    return out


def corrected_inputs(u, theta, w=None):
    """True rates and specific forces from measured ones, Eqs. (13)-(15): ``(u_m - b - w) / s``.

    Args:
        u: measured inputs (6,); theta: model parameters, the first 12 ordered as
            :func:`input_parameter_names`; w: sensor noise (6,) or None for none.
    Returns:
        (6,) corrected p, q, r (rad/s), ax, ay, az (m/s^2).
    """
    theta = theta[:_N_INPUT_PARAMETERS]
    scale, bias = theta[0::2], theta[1::2]
    num = u - bias if w is None else u - bias - w
    return num / scale


def situation(x, u, theta, lever) -> Situation:
    """The sensors' view of state ``x`` (9,) with measured inputs ``u`` (6,): Eq. (18)'s
    velocity at the air-data sensor, ``L v_earth + omega x l``, omega noise-free."""
    phi, th, psi = x[0], x[1], x[2]
    vel = x[6:9]
    omega = corrected_inputs(u, theta)[:3]
    air = body_to_earth(phi, th, psi).T @ vel + jnp.cross(omega, lever)
    return Situation(attitude=x[0:3], position=x[3:6], velocity=vel, air_velocity=air)


@jax.jit
def air_data_along(xs, u, theta, lever):
    """Airspeed, angle of attack and sideslip (N, 3) along states ``xs`` (N, 9) with measured
    inputs ``u`` (N, 6), model parameters ``theta`` and lever arm ``lever`` (3,) (Eq. 18)."""

    def one(x, uk):
        s = situation(x, uk, theta, lever)
        return jnp.stack([MEASUREMENTS[k](s) for k in ("airspeed", "alpha", "beta")])

    return jax.vmap(one)(xs, u)


def _build(spec: KinematicSpec) -> KinematicModel:
    lever = jnp.asarray(spec.lever_arm, dtype=float)
    sites = {s: jnp.asarray(p) for s, p in spec.radars}
    # Each output is resolved once, at build time, to its catalogue measurement function.
    readers = []
    for o in spec.outputs:
        ch = channels.channel(o)
        readers.append((MEASUREMENTS[ch.measurement], sites.get(ch.site)))

    def dynamics(x, u, w, theta, t):
        # Eqs. (14)-(15): the sensors' noise enters as process noise.
        a = corrected_inputs(u, theta, w)
        att_dot = euler_rates(x[0], x[1], a[0], a[1], a[2])  # Eq. (16)
        acc = body_to_earth(x[0], x[1], x[2]) @ a[3:] - jnp.array([0.0, 0.0, G])  # Eq. (17)
        return jnp.concatenate([att_dot, x[6:9], acc])

    def measurement(x, u, theta, t):
        s = situation(x, u, theta, lever)
        return jnp.stack([read(s, site) for read, site in readers])

    angle_outputs = tuple(o for o in spec.outputs if channels.channel(o).angle)
    params = input_parameter_names()
    defaults = tuple(1.0 if p.endswith(".scale") else 0.0 for p in params)
    typical = tuple(
        _SCALE_TYPICAL
        if p.endswith(".scale")
        else (_GYRO_BIAS_TYPICAL if p[0] in "pqr" else _ACCEL_BIAS_TYPICAL)
        for p in params
    )
    return KinematicModel(
        states=STATE_NAMES,
        inputs=INPUT_CHANNELS,
        noises=INPUT_CHANNELS,
        outputs=spec.outputs,
        parameters=params,
        dynamics=dynamics,
        measurement=measurement,
        angle_outputs=angle_outputs,
        parameter_defaults=defaults,
        parameter_typical=typical,
        name="kinematic9",
        spec=spec,
    )


def model_for(spec: KinematicSpec) -> KinematicModel:
    """The kinematic model of ``spec``, one object per specification, so that its compiled
    kernels are reused by every check of the same kind of record."""
    return MODELS.get(("kinematic9", spec), lambda: _build(spec))


def kinematic_model(
    outputs: Sequence[str],
    radars: Mapping[str, Sequence[float]] | None = None,
    airdata_lever_arm: Sequence[float] = (0.0, 0.0, 0.0),
) -> KinematicModel:
    """Build the 9-state kinematic model of Eqs. (13)-(18).

    Args:
        outputs: output names, any catalogue output (:data:`smoothid.channels.OUTPUTS`) and,
            for each radar site S, ``S_range``, ``S_bearing``, ``S_elevation``.
        radars: site name -> (north, east, up) position in m, local earth frame.
        airdata_lever_arm: (lx, ly, lz), m, air data sensor position from the c.g. in body axes.

    Returns:
        A :class:`Model` with ``states=STATE_NAMES``, ``inputs=noises=INPUT_CHANNELS`` and
        ``parameters=input_parameter_names()``. Heading outputs (``psi``, ``S_bearing``,
        ``course``) are returned in [0, 2 pi) so that Eq. (12) with a scale factor acts on the
        same branch as a compass-type sensor; residual wrapping is the engine's job
        (``angle_outputs``). A new object each call; :func:`model_for` caches.

    Raises:
        ValueError: an output name is unknown (the message names it) or a radar is malformed.
    """
    return _build(KinematicSpec.make(outputs, radars, airdata_lever_arm))
