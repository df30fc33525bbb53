"""The paper's 9-state aircraft kinematic model, Eqs. (12)-(18).

States x (9,): ``STATE_NAMES`` = phi, theta, psi (rad), x, y, h (m; north, east, up) and
xdot, ydot, hdot (m/s). Inputs u (6,): the MEASURED rates p, q, r (rad/s) and specific forces
ax, ay, az (m/s^2). Process noises w (6,): the measurement noise of those same sensors, in
channel units, so ``Q = diag(sigma^2)`` of the sensor noise per sample.

Every sensor obeys Eq. (12), ``xi_m = s xi + b + n``. The input sensors' s and b are the model
parameters ``"<input>.scale"`` and ``"<input>.bias"``; the model inverts Eq. (12) (Eqs. 13-15).
The output sensors' s and b are added by the engine (``Model.outputs_with_errors``), so
``measurement`` returns the true outputs h_m.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import jax.numpy as jnp

from smoothid.aircraft.frames import G, body_to_earth, euler_rates
from smoothid.engine.model import Model

__all__ = [
    "INPUT_CHANNELS",
    "STATE_NAMES",
    "BASE_OUTPUTS",
    "RADAR_SUFFIXES",
    "kinematic_model",
    "channel_names_for_radars",
    "output_unit_kind",
    "input_parameter_names",
    "corrected_inputs",
]

STATE_NAMES = ("phi", "theta", "psi", "x", "y", "h", "xdot", "ydot", "hdot")
INPUT_CHANNELS = ("p", "q", "r", "ax", "ay", "az")
#: Outputs that do not depend on radar sites, in canonical order.
BASE_OUTPUTS = ("phi", "theta", "psi", "V", "alpha", "beta", "x", "y", "h", "vn", "ve", "vd", "h_baro")
RADAR_SUFFIXES = ("range", "bearing", "elevation")

_TWO_PI = 2.0 * jnp.pi
#: Added under square roots (m^2, m^2/s^2) so that derivatives stay finite at rest or at a site.
_TINY = 1e-12
_UNIT_KIND = {
    "phi": "angle", "theta": "angle", "psi": "angle", "alpha": "angle", "beta": "angle",
    "V": "speed", "vn": "speed", "ve": "speed", "vd": "speed",
    "x": "length", "y": "length", "h": "length", "h_baro": "length",
    "p": "angular_rate", "q": "angular_rate", "r": "angular_rate",
    "ax": "acceleration", "ay": "acceleration", "az": "acceleration",
}
_RADAR_KIND = {"range": "length", "bearing": "angle", "elevation": "angle"}
_GYRO_BIAS_TYPICAL = 1e-3  # rad/s
_ACCEL_BIAS_TYPICAL = 1e-2  # m/s^2
_SCALE_TYPICAL = 1e-2


def input_parameter_names() -> tuple[str, ...]:
    """Model parameter names, ``("p.scale", "p.bias", ..., "az.scale", "az.bias")`` (12,)."""
    return tuple(f"{c}.{k}" for c in INPUT_CHANNELS for k in ("scale", "bias"))


def channel_names_for_radars(radars: Mapping[str, Sequence[float]] | Sequence[str]) -> tuple[str, ...]:
    """Radar output channel names ``S_range, S_bearing, S_elevation`` for each site S, in order."""
    return tuple(f"{s}_{k}" for s in radars for k in RADAR_SUFFIXES)


def output_unit_kind(name: str) -> str:
    """Physical kind of a channel, for unit conversion in reports.

    Returns ``"angle"``, ``"length"`` or ``"speed"`` for the model outputs (radar channels are
    recognised by their ``_range``/``_bearing``/``_elevation`` suffix), and ``"angular_rate"`` or
    ``"acceleration"`` for the input channels p, q, r and ax, ay, az.
    """
    if name in _UNIT_KIND:
        return _UNIT_KIND[name]
    site, _, suffix = name.rpartition("_")
    if site and suffix in _RADAR_KIND:
        return _RADAR_KIND[suffix]
    raise ValueError(f"unknown channel {name!r}")


def _check_radars(radars) -> dict[str, tuple[float, float, float]]:
    out = {}
    for site, pos in radars.items():
        if not isinstance(site, str) or not site or "." in site or site in _UNIT_KIND:
            raise ValueError(f"bad radar site name {site!r}")
        pos = tuple(float(v) for v in pos)
        if len(pos) != 3:
            raise ValueError(f"radar {site!r}: position must be (north, east, up), got {pos}")
        out[site] = pos
    return out


def corrected_inputs(u, theta, w=None):
    """True rates and specific forces from measured ones, Eqs. (13)-(15): ``(u_m - b - w) / s``.

    Args:
        u: measured inputs (6,); theta: model parameters (12,) ordered as
            :func:`input_parameter_names`; w: sensor noise (6,) or None for none.
    Returns:
        (6,) corrected p, q, r (rad/s), ax, ay, az (m/s^2).
    """
    scale, bias = theta[0::2], theta[1::2]
    num = u - bias if w is None else u - bias - w
    return num / scale


def kinematic_model(
    outputs: Sequence[str],
    radars: Mapping[str, Sequence[float]] | None = None,
    airdata_lever_arm: Sequence[float] = (0.0, 0.0, 0.0),
) -> Model:
    """Build the 9-state kinematic model of Eqs. (13)-(18).

    Args:
        outputs: output names, any of ``BASE_OUTPUTS`` and, for each radar site S,
            ``S_range``, ``S_bearing``, ``S_elevation``.
        radars: site name -> (north, east, up) position in m, local earth frame.
        airdata_lever_arm: (lx, ly, lz), m, air data sensor position from the c.g. in body axes.

    Returns:
        A :class:`Model` with ``states=STATE_NAMES``, ``inputs=noises=INPUT_CHANNELS`` and
        ``parameters=input_parameter_names()``. Heading outputs ``psi`` and ``S_bearing`` are
        returned in [0, 2 pi) so that Eq. (12) with a scale factor acts on the same branch as
        a compass-type sensor; residual wrapping is the engine's job (``angle_outputs``).

    Raises:
        ValueError: an output name is unknown (the message names it) or a radar is malformed.
    """
    radars = _check_radars(radars or {})
    outputs = tuple(outputs)
    lever = jnp.asarray(airdata_lever_arm, dtype=float)
    if lever.shape != (3,):
        raise ValueError(f"airdata_lever_arm must have 3 components, got {airdata_lever_arm!r}")

    # Each output is resolved once, at build time, to a small function of precomputed terms.
    radar_outputs = {f"{s}_{k}": (s, k) for s in radars for k in RADAR_SUFFIXES}
    for o in outputs:
        if o not in BASE_OUTPUTS and o not in radar_outputs:
            raise ValueError(
                f"unknown output {o!r}; expected one of {BASE_OUTPUTS} or a radar channel "
                f"{tuple(radar_outputs) or '(no radars given)'}"
            )
    need_air = any(o in ("V", "alpha", "beta") for o in outputs)
    sites = {s: jnp.asarray(p) for s, p in radars.items()}

    def dynamics(x, u, w, theta, t):
        # Eqs. (14)-(15): the sensors' noise enters as process noise.
        a = corrected_inputs(u, theta, w)
        att_dot = euler_rates(x[0], x[1], a[0], a[1], a[2])  # Eq. (16)
        acc = body_to_earth(x[0], x[1], x[2]) @ a[3:] - jnp.array([0.0, 0.0, G])  # Eq. (17)
        return jnp.concatenate([att_dot, x[6:9], acc])

    def measurement(x, u, theta, t):
        phi, th, psi = x[0], x[1], x[2]
        pos, vel = x[3:6], x[6:9]
        vals = {
            "phi": phi,
            "theta": th,
            "psi": jnp.mod(psi, _TWO_PI),
            "x": pos[0],
            "y": pos[1],
            "h": pos[2],
            "h_baro": pos[2],
            "vn": vel[0],
            "ve": vel[1],
            "vd": -vel[2],
        }
        if need_air:
            # Eq. (18): velocity at the sensor = L v_earth + omega x l, omega noise-free.
            omega = corrected_inputs(u, theta)[:3]
            uvw = body_to_earth(phi, th, psi).T @ vel + jnp.cross(omega, lever)
            speed = jnp.sqrt(jnp.sum(uvw**2) + _TINY)
            vals["V"] = speed
            vals["alpha"] = jnp.arctan2(uvw[2], uvw[0])
            vals["beta"] = jnp.arcsin(uvw[1] / speed)
        for s, site in sites.items():
            d = pos - site
            rng = jnp.sqrt(jnp.sum(d**2) + _TINY)
            vals[f"{s}_range"] = rng
            vals[f"{s}_bearing"] = jnp.mod(jnp.arctan2(d[1], d[0]), _TWO_PI)
            vals[f"{s}_elevation"] = jnp.arcsin(d[2] / rng)
        return jnp.stack([vals[o] for o in outputs])

    angle_outputs = tuple(o for o in outputs if output_unit_kind(o) == "angle")
    params = input_parameter_names()
    defaults = tuple(1.0 if p.endswith(".scale") else 0.0 for p in params)
    typical = tuple(
        _SCALE_TYPICAL
        if p.endswith(".scale")
        else (_GYRO_BIAS_TYPICAL if p[0] in "pqr" else _ACCEL_BIAS_TYPICAL)
        for p in params
    )
    return Model(
        states=STATE_NAMES,
        inputs=INPUT_CHANNELS,
        noises=INPUT_CHANNELS,
        outputs=outputs,
        parameters=params,
        dynamics=dynamics,
        measurement=measurement,
        angle_outputs=angle_outputs,
        parameter_defaults=defaults,
        parameter_typical=typical,
        name="kinematic9",
    )
