"""The input contract of a check: what a record must satisfy before any identification.

A wrong unit does not make the identification fail: the estimated noise levels absorb it and
the result looks clean. These checks therefore look at the data alone, independent of
``[noise]``, and refuse a record (``InputError``, exit 2, one line with the suggested fix)
when it cannot be what it claims to be (docs/reliability.md lists every check, measured):

* **time base** (:func:`check_time_unit`): a median time step above ``MAX_IMU_INTERVAL`` is
  too slow for rate gyros; 1000, 10^6 or 10^9 times a plausible step is a time in ms, µs or ns
  written without its unit. Only for a time column whose unit the source did not state.
* **gaps** (:func:`find_gaps`, :func:`check_gaps`): a step of the IMU time base above
  ``[segment] max_gap`` times its median interval. The model would integrate the rates
  straight across it (measured: a step of 10 intervals, 0.5 s, in the VSRA roll-in moves the
  estimates by 25 standard errors), so the record is refused, naming the gap and the split
  around it: two ``[[segments]]`` entries (the several-manoeuvre problem of issue 11, one set
  of sensor errors for both sides) or ``--from/--to``. A check of several segments applies
  this to each segment.
* **angles** (:func:`check_angles`): a sample beyond its channel's span (the catalogue: pi
  for roll, pi/2 for pitch and elevation, one turn for a heading) is not in radians; most
  likely degrees (or centidegrees).
* **specific force** (:func:`check_specific_force`): over a flight the median magnitude of
  (ax, ay, az) is about 1 g; a median near 1 is a record in g, near 1000 one in mg, and a
  median az above +g/2 is a z axis pointing up (or gravity added with the wrong sign).
* **rates against attitudes** (:func:`check_rate_units`): where the attitudes turn, the Euler
  rates from the gyros must turn them by as much; 57 times less is gyros in deg/s, 57 times
  more is attitudes in degrees that stayed inside their span.

``[plausibility] enabled = false`` turns off the unit guesses (time unit, angles, specific
force, rates) for a record that really is unusual; the gaps are always checked. Finite
values and magnitudes beyond any measurement are checked by the reader
(:func:`smoothid.io.record.finish`), for every use of a record.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from smoothid import channels
from smoothid.errors import InputError
from smoothid.io.config import DEFAULT_MAX_GAP, Config
from smoothid.io.record import FlightRecord, _fmt_t
from smoothid.io.units import parse_header

__all__ = [
    "Gap",
    "find_gaps",
    "check_gaps",
    "check_time_unit",
    "check_angles",
    "check_specific_force",
    "check_rate_units",
    "check_record",
    "MAX_IMU_INTERVAL",
    "ANGLE_TOLERANCE",
]

#: A median time step above this (s) is too slow for a record of rate gyros (1 Hz).
MAX_IMU_INTERVAL = 1.0
#: The step a time in an unstated unit is compared with: 10 ms (100 Hz), the geometric middle
#: of the rates flight records have (1 Hz to 10 kHz).
TYPICAL_IMU_INTERVAL = 1e-2
_TIME_UNITS = (("ms", 1e-3), ("us", 1e-6), ("ns", 1e-9))
#: Radians beyond a channel's span allowed before it is called degrees: noise, a bias or a
#: scale factor may carry a correct sample a little past it (0.1 rad = 5.7 deg).
ANGLE_TOLERANCE = 0.1
#: Median |specific force| of a flight, m/s^2, outside which the unit is wrong.
SPECIFIC_FORCE_RANGE = (4.0, 40.0)
_DEG = math.pi / 180.0
_G = channels.STANDARD_GRAVITY


@dataclass(frozen=True)
class Gap:
    """A gap in the time base: samples ``index`` and ``index + 1`` are ``ratio`` median
    intervals apart (``t_before`` to ``t_after``, s)."""

    index: int
    t_before: float
    t_after: float
    ratio: float

    @property
    def duration(self) -> float:
        return self.t_after - self.t_before


def find_gaps(time, max_gap: float = DEFAULT_MAX_GAP) -> list[Gap]:
    """The steps of ``time`` above ``max_gap`` times its median step, in time order."""
    t = np.asarray(time, dtype=np.float64)
    if t.size < 3:
        return []
    with np.errstate(over="ignore", invalid="ignore"):
        d = np.diff(t)
    med = float(np.median(d))
    if not (med > 0 and math.isfinite(med)):
        return []
    idx = np.flatnonzero(~(d <= max_gap * med))  # NaN or inf steps count as gaps too
    return [Gap(int(i), float(t[i]), float(t[i + 1]), float(d[i] / med)) for i in idx]


def _median_step(record: FlightRecord) -> float:
    return float(np.median(np.diff(record.time))) if len(record) > 1 else float("nan")


#: Stretches between gaps listed in a refusal at most (the longest; the others are counted).
MAX_ADVISED_SEGMENTS = 8


@dataclass(frozen=True)
class Stretch:
    """Samples ``first`` to ``last`` (inclusive) of a record, between two gaps of its time base
    (or its ends); ``reason`` is why a check cannot use it alone ("" when it can)."""

    first: int
    last: int
    reason: str = ""

    @property
    def samples(self) -> int:
        return self.last - self.first + 1


def stretches(record: FlightRecord, gaps: list[Gap]) -> list[Stretch]:
    """The record cut at every gap, in time order, each stretch with why it cannot be a segment
    of its own: fewer samples than a record needs (:data:`~smoothid.io.record.MIN_SAMPLES`) or
    no output sample to check the inputs against."""
    from smoothid.io.record import MIN_SAMPLES

    cuts = [g.index for g in gaps]
    bounds = zip([0] + [c + 1 for c in cuts], cuts + [len(record) - 1])
    outputs = [c for c in record.outputs if c in record.channels]
    values = record.channels[outputs].to_numpy(dtype=float) if outputs else np.empty((len(record), 0))
    found = []
    for a, b in bounds:
        n = b - a + 1
        if n < MIN_SAMPLES:
            why = f"{n} sample{'s' if n != 1 else ''}, fewer than the {MIN_SAMPLES} a segment needs"
        elif not np.isfinite(values[a:b + 1]).any():
            why = "no output sample to check the inputs against"
        else:
            why = ""
        found.append(Stretch(a, b, why))
    return found


def _decimals(room: float) -> int:
    """Decimals (at least 3) that round a time by less than a quarter of ``room`` s."""
    d = 3
    while d < 9 and 10.0 ** -d > room / 4:
        d += 1
    return d


def _bound(t: float, decimals: int, up: bool) -> str:
    """``t`` rounded outward (up for an end, down for a start) at ``decimals``, so that the
    bound keeps its sample: following the advice must not drop the stretch's edge."""
    text = f"{t:.{decimals}f}"
    v = float(text)  # what the configuration will read
    if (v < t) if up else (v > t):
        text = f"{v + (10.0 ** -decimals if up else -(10.0 ** -decimals)):.{decimals}f}"
    return text.rstrip("0").rstrip(".") if "." in text else text


def gap_advice(record: FlightRecord, gaps: list[Gap]) -> tuple[list[tuple[str, str]], list[Stretch], int]:
    """What a refusal of ``gaps`` advises: ``(from, to)`` of each stretch between them that a
    check can use as a segment (the longest :data:`MAX_ADVISED_SEGMENTS`, in time order; each
    bound rounded outward within the gap beside it), the stretches left out (too short, no
    output), and how many usable stretches were not listed."""
    t = np.asarray(record.time, dtype=float)
    parts = stretches(record, gaps)
    usable = [s for s in parts if not s.reason]
    listed = sorted(sorted(usable, key=lambda s: -s.samples)[:MAX_ADVISED_SEGMENTS], key=lambda s: s.first)
    d = _decimals(min(g.duration for g in gaps))
    advised = [(_bound(t[s.first], d, up=False), _bound(t[s.last], d, up=True)) for s in listed]
    return advised, [s for s in parts if s.reason], len(usable) - len(listed)


def check_gaps(record: FlightRecord, config: Config) -> None:
    """Refuse a record whose time base has a gap (module docstring), advising the segments
    that a check can run: the stretches between the gaps with enough data (a stretch too short
    to identify is left out and said so)."""
    max_gap = config.segment.max_gap
    gaps = find_gaps(record.time, max_gap)
    if not gaps:
        return
    g = max(gaps, key=lambda x: x.ratio)
    med = _median_step(record)
    more = f" (the largest of {len(gaps)} gaps)" if len(gaps) > 1 else ""
    src = str(record.source)
    name = Path(src).name if not src.startswith("<") else "FLIGHT"
    a, b = _fmt_t(g.t_before), _fmt_t(g.t_after)
    advised, left_out, unlisted = gap_advice(record, gaps)
    t = record.time
    entries = "; ".join(f'[[segments]] file = "{name}", from = {lo}, to = {hi}' for lo, hi in advised)
    if len(advised) == 1:
        fix = (f"check the one stretch without a gap with --from {advised[0][0]} --to {advised[0][1]} (or in the "
               f"configuration {entries})")
    elif advised:
        fix = (f"split the record at the gaps with [[segments]] entries in the configuration, one per stretch "
               f"(identified together, one set of sensor errors): {entries}")
        if unlisted:
            fix += f" (the {len(advised)} longest; {unlisted} more stretch{'es' if unlisted != 1 else ''} between the " \
                   "other gaps could be added the same way)"
    else:
        fix = "no stretch between the gaps has enough data to identify alone"
    if left_out:
        fix += "; left out, too short to identify: " + ", ".join(
            f"{_fmt_t(t[s.first])} s" + (f" to {_fmt_t(t[s.last])} s" if s.last > s.first else "") + f" ({s.reason})"
            for s in left_out[:MAX_ADVISED_SEGMENTS])
        if len(left_out) > MAX_ADVISED_SEGMENTS:
            fix += f" and {len(left_out) - MAX_ADVISED_SEGMENTS} more"
    raise InputError(
        f"{src}: gap in the IMU time base of {g.duration:.3g} s at {a} s (t = {a} s to {b} s, "
        f"{g.ratio:.0f} times the median interval of {med * 1e3:.3g} ms){more}; the model would integrate the "
        f"rates across it: {fix} (or raise [segment] max_gap, now {max_gap:g})"
    )


def _fix(record: FlightRecord, c: str, unit: str, scale: float | None = None) -> str:
    """How to state ``unit`` for channel (or time) ``c`` in this record's source."""
    key = record.columns.get(c)
    extra = f", scale = {scale:g}" if scale is not None else ""
    if key is None:  # an autopilot log: its preset gave the unit
        return (f"the log's unit does not fit this firmware; map the field with [channels] {c} = "
                f'{{ column = "MESSAGE.Field", unit = "{unit}"{extra} }} and report the log')
    name, _unit = parse_header(key)
    if record.noun == "column" and name == c and scale is None:
        return f"write the header '{c} [{unit}]'"
    return f'give the unit in the configuration: [channels] {c} = {{ column = "{name}", unit = "{unit}"{extra} }}'


def _labels(record: FlightRecord, names) -> str:
    """``columns 'ax', 'ay', 'az'`` (or ``channels ...``) for messages."""
    cols = [record.columns.get(c) for c in names]
    if all(cols):
        return f"{record.noun}s " + ", ".join(f"'{c}'" for c in cols)
    return "channels " + ", ".join(f"'{c}'" for c in names)


def _pi_text(x: float) -> str:
    k = x / math.pi
    return "pi" if k == 1 else f"{k:g} pi"


def _stated(record: FlightRecord, c: str) -> str | None:
    return record.units.get(c)


def check_time_unit(record: FlightRecord) -> None:
    """Refuse a time base too slow for rate gyros, naming the unit it most likely is in."""
    if len(record) < 2:
        return
    dt = _median_step(record)
    if dt <= MAX_IMU_INTERVAL:
        return
    label = record.label("time")
    stated = _stated(record, "time")
    fits = [(u, f) for u, f in _TIME_UNITS if 1e-5 <= dt * f <= MAX_IMU_INTERVAL]
    if stated is None and fits:
        unit, f = min(fits, key=lambda uf: abs(math.log10(dt * uf[1] / TYPICAL_IMU_INTERVAL)))
        raise InputError(
            f"{record.source}: {label}: the median time step is {dt:g} s ({1 / dt:.3g} Hz), too slow for rate "
            f"gyros (at least 1 Hz expected); read as {unit} it is {dt * f * 1e3:.3g} ms ({1 / (dt * f):.4g} Hz): "
            f"{_fix(record, 'time', unit)}"
        )
    raise InputError(
        f"{record.source}: {label}: the median time step is {dt:g} s ({1 / dt:.3g} Hz), too slow for rate gyros "
        f"and accelerometers (at least 1 Hz expected); check the time unit"
        + (f" (stated: {stated})" if stated and stated != "log preset" else "")
    )


def check_angles(record: FlightRecord) -> None:
    """Refuse an angle channel with a sample beyond its span (not radians: degrees?)."""
    for c in record.outputs:
        try:
            ch = channels.channel(c)
        except ValueError:
            continue
        if ch.span is None:
            continue
        v = record.channels[c].to_numpy(dtype=float)
        ok = np.isfinite(v)
        if not ok.any():
            continue
        a = np.where(ok, np.abs(v), -1.0)
        i = int(np.argmax(a))
        vmax = float(a[i])
        limit = ch.span + ANGLE_TOLERANCE
        if vmax <= limit:
            continue
        what = "heading" if ch.heading else ch.description.lower()
        span = f"{_pi_text(ch.span)} rad ({ch.span / _DEG:g} deg, the largest {what})"
        stated = _stated(record, c)
        head = (f"{record.source}: {record.label(c)}: {c} reaches {v[i]:.4g} at t = {_fmt_t(record.time[i])} s, "
                f"beyond {span}")
        if stated is not None:
            raise InputError(f"{head} rad after conversion from {stated}; check the unit (and the scale)")
        if vmax * _DEG <= limit:
            raise InputError(f"{head}: the values look like degrees; {_fix(record, c, 'deg')}")
        if vmax * _DEG / 100.0 <= limit:
            raise InputError(f"{head}: the values look like centidegrees; {_fix(record, c, 'cdeg')}")
        raise InputError(f"{head}, even read as degrees; check the unit of the column")


#: What the accelerometer columns may hold, as the inertial vertical acceleration they imply:
#: ``a_down = k * f_down + c * g`` (``f_down`` the given values turned to the vertical by the
#: attitudes): (name, k, c).
_HYPOTHESES = (
    ("as given", 1.0, 1.0),  # specific force in m/s^2: a real low-g flight if it is small
    ("g", _G, 1.0),          # in g, without the unit
    ("mg", _G * 1e-3, 1.0),  # in mg
    ("gravity removed", 1.0, 0.0),  # the kinematic acceleration, gravity taken out
)
#: The best hypothesis must explain the vertical history this many times better than the next.
HYPOTHESIS_MARGIN = 4.0
#: Near-level attitudes (rad) where an accelerometer in g reads about 1 in unaccelerated flight.
LEVEL_ATTITUDE = 0.26


def _filled(record: FlightRecord, c: str) -> np.ndarray | None:
    """Channel ``c`` held between its samples (NaN-free), or None if it has too few."""
    if c not in record.channels.columns:
        return None
    col = record.channels[c]
    if int(np.isfinite(col.to_numpy(dtype=float)).sum()) < 10:
        return None
    return col.ffill().bfill().to_numpy(dtype=float)


def _cumulative(t: np.ndarray, y: np.ndarray) -> np.ndarray:
    out = np.zeros_like(y)
    out[1:] = np.cumsum(0.5 * (y[1:] + y[:-1]) * np.diff(t))
    return out


#: What a vertical history may be off by without telling anything (SI): GNSS vertical speed
#: error and the drift of a height over a record. Fits closer than this are equally good.
VERTICAL_FLOOR = {"vd": 0.5, "h": 5.0, "h_baro": 5.0}
#: The largest vertical acceleration (m/s^2) that accelerometer biases and attitude errors
#: may add: each hypothesis may absorb a constant of at most this much, gravity may not.
BIAS_ALLOWANCE = 1.0


def _bounded_fit(A: np.ndarray, r: np.ndarray) -> float:
    """RMS of ``r`` after the least-squares fit of ``A``'s columns, the last (the constant
    vertical acceleration) held within +-:data:`BIAS_ALLOWANCE`."""
    coef = np.linalg.lstsq(A, r, rcond=None)[0]
    if abs(coef[-1]) > BIAS_ALLOWANCE:
        held = np.copysign(BIAS_ALLOWANCE, coef[-1])
        r = r - held * A[:, -1]
        A = A[:, :-1]
        coef = np.linalg.lstsq(A, r, rcond=None)[0]
    else:
        coef = coef[:-1]
        r = r - np.linalg.lstsq(A, r, rcond=None)[0][-1] * A[:, -1]
        A = A[:, :-1]
        coef = np.linalg.lstsq(A, r, rcond=None)[0]
    res = r - A @ coef
    return float(np.sqrt(np.mean(res ** 2)))


def _decide(rms: dict[str, float]) -> str | None:
    """The hypothesis the fits single out (:func:`vertical_evidence`), or None. With gravity
    included, accelerations too small to change the vertical speed (a real zero-g phase) do not
    tell one unit from another: then they are taken as given."""
    with_gravity = [n for n, _k, c in _HYPOTHESES if c]
    best = min(with_gravity, key=rms.get)
    if rms["gravity removed"] > HYPOTHESIS_MARGIN * rms[best]:
        others = sorted(rms[n] for n in with_gravity if n != best)
        return best if others[0] > HYPOTHESIS_MARGIN * rms[best] else "as given"
    if rms[best] > HYPOTHESIS_MARGIN * rms["gravity removed"]:
        return "gravity removed"
    return None


def vertical_evidence(record: FlightRecord) -> tuple[str, str, dict[str, float]] | None:
    """Which of :data:`_HYPOTHESES` the record's own vertical history confirms:
    ``(name, channel, rms by hypothesis)`` (name None when none is clearly best, :func:`_decide`),
    or None without attitudes (phi, theta) and a vertical speed (vd) or height (h, h_baro).

    In a real parabola the vertical speed changes at about g, with the specific force near
    zero; with a unit left out or gravity taken out it changes as the measured values say only
    once they are scaled (or gravity is added back). So the predicted vertical speed (the
    accelerometers turned to the vertical by the attitudes and integrated) is compared with
    the measured one (or, twice integrated, with the height) under each hypothesis, each with
    its own best initial value (and initial vertical speed for a height) and a constant vertical
    acceleration of at most :data:`BIAS_ALLOWANCE` (the accelerometer biases)."""
    phi, theta = _filled(record, "phi"), _filled(record, "theta")
    if phi is None or theta is None:
        return None
    ch = record.channels
    ax, ay, az = (ch[c].to_numpy(dtype=float) for c in ("ax", "ay", "az"))
    f_down = -np.sin(theta) * ax + np.sin(phi) * np.cos(theta) * ay + np.cos(phi) * np.cos(theta) * az
    t = np.asarray(record.time, dtype=float)
    T = t - t[0]
    F = _cumulative(t, f_down)
    for c in ("vd", "h", "h_baro"):
        if c not in ch.columns:
            continue
        y = ch[c].to_numpy(dtype=float)
        ok = np.isfinite(y)
        if ok.sum() < 10 or T[ok][-1] - T[ok][0] < 2.0:
            continue
        rms = {}
        for name, k, g in _HYPOTHESES:
            if c == "vd":  # vd = v0 + k F + (g + b) T
                r = y[ok] - k * F[ok] - g * _G * T[ok]
                A = np.column_stack([np.ones(int(ok.sum())), T[ok]])
            else:  # h = h0 - v0 T - k FF - (g + b) T^2 / 2
                r = y[ok] + k * _cumulative(t, F)[ok] + 0.5 * g * _G * T[ok] ** 2
                A = np.column_stack([np.ones(int(ok.sum())), T[ok], -0.5 * T[ok] ** 2])
            rms[name] = math.hypot(_bounded_fit(A, r), VERTICAL_FLOOR[c])
        return _decide(rms), c, rms
    return None


def _level_reading(record: FlightRecord) -> float | None:
    """Median magnitude of the accelerometers where the attitudes are near level and the
    accelerometers point along the attitudes' vertical (unaccelerated flight: 1 g there), or
    None without enough such samples. A record in g reads about 1 there; a zero-g record does
    not point along the vertical at all."""
    phi, theta = _filled(record, "phi"), _filled(record, "theta")
    if phi is None or theta is None:
        return None
    acc = record.channels[["ax", "ay", "az"]].to_numpy(dtype=float)
    up = np.column_stack([np.sin(theta), -np.sin(phi) * np.cos(theta), -np.cos(phi) * np.cos(theta)])
    mag = np.linalg.norm(acc, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        along = np.einsum("ij,ij->i", acc, up) / mag
    level = (np.abs(phi) < LEVEL_ATTITUDE) & (np.abs(theta) < LEVEL_ATTITUDE)
    if level.sum() < max(20, 0.1 * len(mag)):
        return None
    if not np.median(along[level]) > 0.9:
        return None
    return float(np.median(mag[level]))


#: Specific force (in g) below which a sample is low-g, and the pitch-plane rate (rad/s) a
#: ballistic arc needs at the least: g cos(gamma) / V is 0.02 rad/s even at 500 m/s.
LOW_G = 0.5
BALLISTIC_RATE = 0.005


def pitch_over(record: FlightRecord) -> float | None:
    """Median rate (rad/s) at which the flight path bends in its vertical plane,
    ``q cos(phi) - r sin(phi)``, over the low-g samples (specific force below
    :data:`LOW_G` g), or None without attitudes or with fewer than 20 such samples over 2 s.

    A real low-g (ballistic) flight bends nose-down at ``(1 - n) g cos(gamma) / V``; level
    flight recorded with gravity taken out reads low-g too but does not bend (about 0)."""
    phi = _filled(record, "phi")
    if phi is None:
        return None
    ch = record.channels
    acc = ch[["ax", "ay", "az"]].to_numpy(dtype=float)
    low = np.linalg.norm(acc, axis=1) < LOW_G * _G
    t = np.asarray(record.time, dtype=float)
    if low.sum() < 20 or t[low][-1] - t[low][0] < 2.0:
        return None
    q, r = ch["q"].to_numpy(dtype=float), ch["r"].to_numpy(dtype=float)
    return float(np.median((q * np.cos(phi) - r * np.sin(phi))[low]))


def check_specific_force(record: FlightRecord, config: Config | None = None) -> None:
    """Refuse accelerations that cannot be a specific force in m/s^2 (a unit left out, gravity
    taken out) or a z axis pointing up; accept a real low-g flight. The record's own evidence
    decides (:func:`vertical_evidence`, the attitudes' vertical), so that the advice given
    leads to the right record; a low-g manoeuvre may be declared (``[plausibility] manoeuvre =
    "low-g"``) where the record cannot tell."""
    acc = record.channels[["ax", "ay", "az"]].to_numpy(dtype=float)
    mag = float(np.median(np.linalg.norm(acc, axis=1)))
    stated = {c: _stated(record, c) for c in ("ax", "ay", "az")}
    given = sorted({u for u in stated.values() if u is not None})
    label = _labels(record, ("ax", "ay", "az"))
    declared = config is not None and config.plausibility.manoeuvre == "low-g"
    lo, hi = SPECIFIC_FORCE_RANGE
    in_range = lo <= mag <= hi
    head = (f"{record.source}: {label}: the median magnitude of the specific force is {mag:.4g} m/s^2, "
            "not about 9.81 m/s^2 (1 g) as over a flight")
    if not in_range or declared:
        evidence = vertical_evidence(record)
        if evidence is not None and evidence[0] is not None:
            kind, c, _rms = evidence
            if kind == "as given":
                if in_range:
                    _check_z_axis(record, acc)
                return  # the vertical history confirms the values: a real low-g (or ordinary) flight
            against = f' (it contradicts [plausibility] manoeuvre = "low-g")' if declared else ""
            if kind == "gravity removed":
                raise InputError(
                    f"{head if not in_range else record.source + ': ' + label}: {record.label(c)} changes as these "
                    f"accelerations say only with gravity left out{against}: they are the kinematic acceleration, "
                    "gravity taken out, not the specific force an accelerometer measures; give the accelerometers' "
                    "output (gravity included: about -9.81 m/s^2 along body z in level flight)")
            unit_fix = (f"{_fix(record, 'ax', kind)} (and ay, az)" if not given else
                        f"the stated unit ({', '.join(given)}) is wrong: it is {kind}")
            raise InputError(f"{head}{' after conversion from ' + ', '.join(given) if given else ''}: "
                             f"{record.label(c)} changes as these accelerations say only if they are in {kind}"
                             f"{against}; {unit_fix}")
        bend = pitch_over(record)
        if declared and bend is not None and bend > -BALLISTIC_RATE:
            raise InputError(
                f"{head}: [plausibility] manoeuvre = \"low-g\" is declared, but where the specific force is low the "
                f"flight path does not bend nose-down (q cos(phi) - r sin(phi) = {bend:.3g} rad/s; a ballistic arc "
                f"needs below -{BALLISTIC_RATE:g}): these look like accelerations with gravity taken out; give the "
                "accelerometers' output (gravity included)")
        if declared:
            return  # declared, and nothing in the record says otherwise
    if in_range:
        _check_z_axis(record, acc)
        return
    level = _level_reading(record)
    if given:
        raise InputError(f"{head} after conversion from {', '.join(given)}; check the unit, or if this is a low-g "
                         'manoeuvre declare it with [plausibility] manoeuvre = "low-g"')
    for unit, scale in (("g", 1.0), ("mg", 1e3)):
        if level is not None and 0.7 * scale <= level <= 1.4 * scale:
            raise InputError(f"{head}: where the attitudes are level the accelerometers read {level:.4g} along "
                             f"the vertical, as an accelerometer in {unit} does: the values look like {unit}; "
                             f"{_fix(record, 'ax', unit)} (and ay, az)")
    if mag > hi:
        raise InputError(f"{head}; check the unit of the accelerometers")
    bend = pitch_over(record)
    if bend is not None and bend > -BALLISTIC_RATE:
        raise InputError(
            f"{head}: where it is low the flight path does not bend nose-down (q cos(phi) - r sin(phi) = {bend:.3g} "
            f"rad/s), as a low-g (ballistic) flight must: these look like accelerations with gravity taken out, not "
            "the specific force an accelerometer measures; give the accelerometers' output (gravity included: "
            "about -9.81 m/s^2 along body z in level flight)")
    if bend is not None:
        raise InputError(
            f"{head}: where it is low the flight path bends nose-down at {-bend:.3g} rad/s, as in a low-g (ballistic) "
            'manoeuvre; if it is one, declare it with [plausibility] manoeuvre = "low-g" (the record has no vertical '
            "speed or height to confirm it)")
    reason = ("the record has neither attitudes nor a vertical speed or height to tell which" if level is None
              and _filled(record, "phi") is None else "neither the attitudes nor a vertical speed or height settle "
              "which")
    raise InputError(
        f"{head}: a low-g (ballistic) manoeuvre, or accelerations in g or with gravity taken out, and {reason}: "
        f"if the accelerometers are in g, {_fix(record, 'ax', 'g')} (and ay, az); if this is a low-g manoeuvre, "
        'declare it with [plausibility] manoeuvre = "low-g"')


def _check_z_axis(record: FlightRecord, acc: np.ndarray) -> None:
    """Refuse a z axis pointing up (median az above +g/2) unless the attitudes say the flight
    was inverted, where az is positive."""
    az = float(np.median(acc[:, 2]))
    if az <= 0.5 * _G:
        return
    phi, theta = _filled(record, "phi"), _filled(record, "theta")
    if phi is not None and theta is not None:
        expected = -np.cos(phi) * np.cos(theta)  # az / (n g) in unaccelerated flight
        if float(np.median(np.sign(expected) * np.sign(acc[:, 2]))) > 0:
            return  # inverted flight, as the attitudes say
    raise InputError(
        f"{record.source}: {record.label('az')}: the median of az is {az:+.3g} m/s^2; the specific force along "
        "body z (down) is about -9.81 m/s^2 in level flight"
        + (", and the attitudes are not inverted" if phi is not None and theta is not None else "")
        + ", so this z axis points up or gravity was added with the wrong sign: flip it with "
        f'[channels] az = {{ column = "{_source_name(record, "az")}", sign = -1 }} (a z-up frame also flips y)'
        + ("" if phi is not None and theta is not None else
           ", or add the attitudes (phi, theta), which tell inverted flight")
    )


def _source_name(record: FlightRecord, c: str) -> str:
    key = record.columns.get(c)
    return parse_header(key)[0] if key else "MESSAGE.Field"


def _euler_rates(phi, theta, p, q, r):
    """Euler angle rates (Eq. 13) from body rates, at the given attitudes."""
    sp, cp = np.sin(phi), np.cos(phi)
    ct = np.cos(theta)
    ct = np.where(np.abs(ct) < 1e-3, np.copysign(1e-3, ct), ct)
    phid = p + (q * sp + r * cp) * np.sin(theta) / ct
    thetad = q * cp - r * sp
    psid = (q * sp + r * cp) / ct
    return phid, thetad, psid


#: The rate check is made only when the gyros predict at least this much rotation of the
#: attitudes (rad, summed over the record) and it correlates with what they do.
RATE_CHECK_MIN_ROTATION = 1.0
RATE_CHECK_MIN_CORRELATION = 0.8


def rate_ratio(record: FlightRecord) -> tuple[float, float, float]:
    """``(slope, correlation, predicted rotation)``: the attitude increments between
    consecutive attitude samples regressed on the increments the gyros predict (Euler rates
    integrated over the same interval). About 1 for a consistent record; NaN without
    attitudes."""
    ch = record.channels
    if not {"phi", "theta"} <= set(ch.columns):
        return float("nan"), float("nan"), 0.0
    names = ["phi", "theta"] + (["psi"] if "psi" in ch.columns else [])
    att = ch[names].to_numpy(dtype=float)
    have = np.all(np.isfinite(att), axis=1)
    if have.sum() < 10:
        return float("nan"), float("nan"), 0.0
    filled = ch[names].ffill().bfill().to_numpy(dtype=float)  # the last attitude held between samples
    p, q, r = (ch[c].to_numpy(dtype=float) for c in ("p", "q", "r"))
    rates = np.column_stack(_euler_rates(filled[:, 0], filled[:, 1], p, q, r))[:, : len(names)]
    dt = np.diff(record.time)
    cum = np.vstack([np.zeros((1, len(names))), np.cumsum(rates[:-1] * dt[:, None], axis=0)])
    idx = np.flatnonzero(have)
    pred = cum[idx[1:]] - cum[idx[:-1]]
    obs = att[idx[1:]] - att[idx[:-1]]
    obs = (obs + math.pi) % (2.0 * math.pi) - math.pi  # wrapped increments
    x, y = pred.ravel(), obs.ravel()
    ok = np.isfinite(x) & np.isfinite(y)
    x, y = x[ok], y[ok]
    sxx = float(x @ x)
    rotation = float(np.abs(x).sum())
    if sxx <= 0 or not len(x):
        return float("nan"), float("nan"), rotation
    slope = float(x @ y) / sxx
    syy = float(y @ y)
    corr = float(x @ y) / math.sqrt(sxx * syy) if syy > 0 else float("nan")
    return slope, corr, rotation


def check_rate_units(record: FlightRecord) -> None:
    """Refuse gyros in deg/s (or attitudes in degrees) that the range checks let through."""
    slope, corr, rotation = rate_ratio(record)
    if not (rotation >= RATE_CHECK_MIN_ROTATION and math.isfinite(corr)):
        return
    if abs(corr) < RATE_CHECK_MIN_CORRELATION:
        return
    k = 1.0 / _DEG
    gyros = _labels(record, ("p", "q", "r"))
    if k / 2.0 <= slope <= 2.0 * k and all(_stated(record, c) is None for c in ("phi", "theta")):
        raise InputError(
            f"{record.source}: {_labels(record, ('phi', 'theta'))}: the attitudes change {slope:.3g} "
            "times faster than the rate gyros turn them (1 expected): they look like degrees; "
            f"{_fix(record, 'phi', 'deg')} (and the other attitudes)"
        )
    if 1.0 / (2.0 * k) <= slope <= 2.0 / k and all(_stated(record, c) is None for c in ("p", "q", "r")):
        raise InputError(
            f"{record.source}: {gyros}: the attitudes change {1.0 / slope:.3g} times slower than these rates "
            f"turn them (1 expected): the gyros look like deg/s; {_fix(record, 'p', 'deg/s')} (and q, r)"
        )


def check_record(record: FlightRecord, config: Config) -> None:
    """All checks of the module docstring, in order; the first failure raises InputError."""
    plausible = config.plausibility.enabled
    if plausible:
        check_time_unit(record)
    check_gaps(record, config)
    if plausible:
        check_angles(record)
        check_specific_force(record, config)
        check_rate_units(record)
