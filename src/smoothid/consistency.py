"""Flight-test data consistency check (Secs. III and IV): record in, identified errors out.

The application layer: it turns a :class:`~smoothid.io.FlightRecord` and a
:class:`~smoothid.io.Config` into the 9-state kinematic model (Eqs. 13 to 18), weights
(Eq. 3) and a starting point, runs the identification (Sec. II) and lays the result out as
tables in the units a flight-test engineer reads. Nothing here is numerical beyond
bookkeeping; the algorithm lives in :mod:`smoothid.engine`.

Choices made here (docs/decisions.md):

* Noise levels not given in ``[noise]`` are estimated from the data by the spread of third
  differences of consecutive samples (robust, MAD-based), which removes any smooth signal.
  Once the identification has converged, output channels whose noise was estimated get the
  RMS of their residuals instead, and the identification is repeated from where it stopped.
* The initial state is unknown (Eq. 3 with a vanishing ``P0^-1``): a very weak prior about a
  guess from the first samples keeps states that no channel observes defined.
* ``h_baro.bias`` is estimated whenever barometric height is present together with another
  height source (GNSS ``h`` or a radar elevation): a barometric datum is arbitrary.
* Columns of ``smoothed.csv``: ``model.<ch>`` is the model's value of the *true* quantity
  (for inputs: the smoothed rate or specific force, noise removed), ``corrected.<ch>`` is the
  measurement corrected by the identified scale factor and bias, ``(measured - b) / s``.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd

from smoothid.aircraft.frames import G, body_to_earth
from smoothid.aircraft.kinematic import (
    INPUT_CHANNELS,
    STATE_NAMES,
    corrected_inputs,
    kinematic_model,
    output_unit_kind,
)
from smoothid.engine.discretize import Discretization
from smoothid.engine.identify import IdentificationResult, IdentifyOptions
from smoothid.engine.model import Model
from smoothid.engine.problem import make_data, make_weights
from smoothid.engine.smoother import outputs_along, rollout
from smoothid.errors import InputError
from smoothid.io import Config, FlightRecord, load_config, read_record
from smoothid.methods import METHODS, run_method

__all__ = ["CheckOptions", "CheckResult", "check", "prepare", "estimate_noise_sigma", "DISPLAY_UNITS"]

DEG = math.pi / 180.0

#: unit kind -> (display unit, factor from SI to display).
DISPLAY_UNITS = {
    "angle": ("deg", 1.0 / DEG),
    "angular_rate": ("deg/s", 1.0 / DEG),
    "acceleration": ("g", 1.0 / G),
    "length": ("m", 1.0),
    "speed": ("m/s", 1.0),
}
SI_UNITS = {"angle": "rad", "angular_rate": "rad/s", "acceleration": "m/s^2", "length": "m", "speed": "m/s"}
#: Smallest noise standard deviation used, per unit kind (noise-free data stay solvable).
NOISE_FLOOR = {"angle": 1e-7, "angular_rate": 1e-8, "acceleration": 1e-7, "length": 1e-5, "speed": 1e-6}
#: Air data below this airspeed are not used: alpha and beta are undefined at rest (m/s).
AIRDATA_MIN_SPEED = 3.0
#: Standard deviations of the weak initial-state prior: angles, positions, velocities.
INITIAL_PRIOR_SIGMA = (1.0,) * 3 + (1e5,) * 3 + (1e3,) * 3


@dataclass(frozen=True)
class CheckOptions:
    """Options of :func:`check`.

    Attributes:
        identify: engine options (discretisation, stopping rules, uncertainty).
        relax_noise: replace estimated output noise levels by residual RMS and re-identify once.
    """

    identify: IdentifyOptions = IdentifyOptions(discretization=Discretization(substeps=1, input_hold="linear"))
    relax_noise: bool = True


@dataclass
class Problem:
    """Everything :func:`check` hands to the engine (see :func:`prepare`)."""

    record: FlightRecord
    config: Config
    model: Model
    outputs: tuple[str, ...]
    estimate: tuple[str, ...]
    noise: dict[str, float]
    noise_source: dict[str, str]
    x0_guess: np.ndarray
    data: object
    weights: object


@dataclass
class CheckResult:
    """Result of a consistency check, with tables as pandas DataFrames.

    Attributes:
        parameters: one row per estimated error: ``name, channel, kind, value, stderr, unit``
            (SI) and ``display_value, display_stderr, display_unit`` (deg, deg/s, g, m);
            scale factors are dimensionless and reported as they are (Eq. 12).
        smoothed: one row per record row (see module docstring for the columns).
        residual_stats: per output channel: samples used, mean, standard deviation and RMS of
            the residual, the noise level assumed, and RMS / assumed.
        correlation: correlation matrix of the estimates.
        initial_check: the record integrated with nominal parameters (Figs. 2 and 3):
            ``time``, states, and ``integrated.<ch>`` for every output channel.
    """

    problem: Problem
    engine: IdentificationResult
    parameters: pd.DataFrame
    smoothed: pd.DataFrame
    residual_stats: pd.DataFrame
    correlation: pd.DataFrame
    initial_check: pd.DataFrame
    warnings: list[str] = field(default_factory=list)
    method: str = "smoothing"
    relaxations: int = 0

    @property
    def converged(self) -> bool:
        return self.engine.converged

    @property
    def record(self) -> FlightRecord:
        return self.problem.record

    def summary(self) -> str:
        return self.engine.summary()

    def to_json(self) -> dict:
        """The content of ``parameters.json``."""
        e = self.engine
        params = {}
        for row in self.parameters.itertuples():
            params[row.name] = {
                "value": float(row.value),
                "stderr": float(row.stderr),
                "unit": row.unit,
                "display": {"value": float(row.display_value), "stderr": float(row.display_stderr),
                            "unit": row.display_unit},
            }
        return {
            "converged": bool(e.converged),
            "cost": float(e.cost),
            "iterations": int(e.iterations),
            "parameters": params,
            "method": self.method,
            "solver": e.method,
            "message": e.message,
            "passes": int(e.passes),
            "state_dimension": int(e.state_dimension),
            "smoothings": int(e.smoothings),
            "smoother_iterations": int(e.smoother_iterations),
            "gradient_norm": float(e.gradient_norm),
            "cost_history": [float(c) for c in e.cost_history],
            "noise_relaxations": self.relaxations,
            "correlation": {
                "names": list(self.correlation.index),
                "matrix": self.correlation.to_numpy().tolist(),
            },
            "noise": {k: {"sigma": v, "source": self.problem.noise_source[k]} for k, v in self.problem.noise.items()},
            "samples": {k: dict(v) for k, v in self.record.counts.items()},
            "warnings": list(self.warnings),
            "timing": {"compile_s": float(e.compile_time), "run_s": float(e.run_time)},
            "source": str(self.record.source),
            "notes": list(self.record.notes),
        }


# ------------------------------------------------------------------------------------------
# Preparing the problem


def estimate_noise_sigma(values: np.ndarray) -> float:
    """Robust white-noise standard deviation of a sampled channel (NaN = missing).

    Third differences of consecutive present samples remove a signal that is smooth over four
    samples and multiply white noise variance by 20; the median absolute deviation makes the
    estimate immune to manoeuvre transients. Returns 0 when there are fewer than 8 samples.
    """
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if v.size < 8:
        return 0.0
    d3 = v[3:] - 3.0 * v[2:-1] + 3.0 * v[1:-2] - v[:-3]
    mad = np.median(np.abs(d3 - np.median(d3)))
    return float(1.4826 * mad / math.sqrt(20.0))


def _first(values: np.ndarray, count: int = 5) -> float:
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)][:count]
    return float(np.median(v)) if v.size else float("nan")


def _positions_from_record(channels: pd.DataFrame, radars: dict) -> np.ndarray:
    """(N, 3) position samples from x, y, h or from the first radar with data (NaN elsewhere)."""
    N = len(channels)
    pos = np.full((N, 3), np.nan)
    if all(c in channels for c in ("x", "y", "h")):
        pos = channels[["x", "y", "h"]].to_numpy(dtype=float)
    else:
        for site, where in radars.items():
            cols = [f"{site}_range", f"{site}_bearing", f"{site}_elevation"]
            if all(c in channels for c in cols):
                R, B, E = (channels[c].to_numpy(dtype=float) for c in cols)
                pos = np.stack([R * np.cos(E) * np.cos(B), R * np.cos(E) * np.sin(B), R * np.sin(E)], axis=1)
                pos = pos + np.asarray(where, dtype=float)
                break
    if np.all(np.isnan(pos[:, 2])) and "h_baro" in channels:
        pos[:, 2] = channels["h_baro"].to_numpy(dtype=float)
    return pos


def initial_state_guess(record: FlightRecord, radars: dict) -> np.ndarray:
    """A starting value (9,) of the initial state from the first samples of the record."""
    ch = record.channels
    t = record.time
    x0 = np.zeros(9)
    for i, name in enumerate(("phi", "theta", "psi")):
        if name in ch:
            v = _first(ch[name].to_numpy())
            x0[i] = 0.0 if not np.isfinite(v) else v
    pos = _positions_from_record(ch, radars)
    for i in range(3):
        v = _first(pos[:, i])
        x0[3 + i] = 0.0 if not np.isfinite(v) else v
    vel = [np.nan] * 3
    for i, name in enumerate(("vn", "ve", "vd")):
        if name in ch:
            vel[i] = _first(ch[name].to_numpy()) * (-1.0 if name == "vd" else 1.0)
    window = t <= t[0] + 2.0
    for i in range(3):
        if np.isfinite(vel[i]):
            continue
        ok = window & np.isfinite(pos[:, i])
        if np.count_nonzero(ok) >= 3:
            vel[i] = float(np.polyfit(t[ok] - t[0], pos[ok, i], 1)[0])
    if not all(np.isfinite(vel)) and "V" in ch:
        V = _first(ch["V"].to_numpy())
        if np.isfinite(V):
            along = np.asarray(body_to_earth(x0[0], x0[1], x0[2])) @ np.array([V, 0.0, 0.0])
            vel = [vel[i] if np.isfinite(vel[i]) else along[i] for i in range(3)]
    x0[6:9] = [v if np.isfinite(v) else 0.0 for v in vel]
    return x0


def _noise_floor(channel: str) -> float:
    return NOISE_FLOOR[output_unit_kind(channel)]


@functools.lru_cache(maxsize=32)
def _cached_model(outputs, radars, lever_arm) -> Model:
    """One model object per configuration, so that its compiled kernels are reused."""
    return kinematic_model(outputs, radars=dict(radars), airdata_lever_arm=lever_arm)


def _gate_air_data(record: FlightRecord) -> FlightRecord:
    """Drop air-data samples taken below AIRDATA_MIN_SPEED, where alpha and beta are undefined.

    Returns a new record (the reader's is left as it was) whose counts say what was dropped.
    """
    if "V" not in record.channels:
        return record
    V = record.channels["V"].to_numpy(dtype=float)
    slow = np.isfinite(V) & (V < AIRDATA_MIN_SPEED)
    if not np.any(slow):
        return record
    channels = record.channels.copy()
    counts = {k: dict(v) for k, v in record.counts.items()}
    for c in ("V", "alpha", "beta"):
        if c not in channels:
            continue
        hit = slow & np.isfinite(channels[c].to_numpy(dtype=float))
        channels.loc[hit, c] = np.nan
        n = int(np.count_nonzero(hit))
        counts[c]["used"] -= n
        counts[c]["dropped"] += n
        why = f"{n} at airspeed below {AIRDATA_MIN_SPEED:g} m/s"
        counts[c]["reason"] = f"{counts[c]['reason']}; {why}" if counts[c].get("reason") else why
    notes = record.notes + [f"air data below {AIRDATA_MIN_SPEED:g} m/s not used ({int(slow.sum())} samples)"]
    return replace(record, channels=channels, counts=counts, notes=notes)


def prepare(record: FlightRecord, config: Config) -> Problem:
    """Model, weights, noise levels and starting point for a record (no computation)."""
    record = _gate_air_data(record)
    radars = {name: tuple(site.position) for name, site in config.radars.items()}
    outputs = tuple(c for c in record.outputs if np.any(np.isfinite(record.channels[c].to_numpy(dtype=float))))
    if not outputs:
        raise InputError(f"{record.source}: no output channel has data; nothing to check the inputs against")
    estimate = tuple(config.estimate.parameters)
    # A barometric altimeter reads height above an arbitrary datum (QNH, field elevation).
    # When another channel fixes the height, its offset is a nuisance parameter that must be
    # estimated, or it would be blamed on the accelerometers.
    height_fixed = any(c in outputs for c in ("h",)) or any(c.endswith("_elevation") for c in outputs)
    if "h_baro" in outputs and height_fixed and "h_baro.bias" not in estimate:
        estimate = estimate + ("h_baro.bias",)
    present = set(INPUT_CHANNELS) | set(outputs)
    for name in estimate:
        channel = name.rsplit(".", 1)[0]
        if channel not in present:
            raise InputError(
                f"parameter '{name}': channel '{channel}' has no data in {record.source} "
                f"(channels present: {', '.join(INPUT_CHANNELS + outputs)})"
            )
    model = _cached_model(outputs, tuple(radars.items()), tuple(config.airdata.lever_arm))
    noise, source = {}, {}
    for c in INPUT_CHANNELS + outputs:
        if c in config.noise:
            noise[c], source[c] = float(config.noise[c]), "config"
        else:
            sigma = estimate_noise_sigma(record.channels[c].to_numpy(dtype=float))
            noise[c], source[c] = max(sigma, _noise_floor(c)), "estimated"
    x0_guess = initial_state_guess(record, radars)
    z = record.channels[list(outputs)].to_numpy(dtype=float)
    data = make_data(record.time, record.inputs_array(), z)
    weights = make_weights(
        model,
        R=np.array([noise[c] ** 2 for c in outputs]),
        Q=np.array([noise[c] ** 2 for c in INPUT_CHANNELS]),
        x0=x0_guess,
        P0_inv=1.0 / np.square(INITIAL_PRIOR_SIGMA),
    )
    return Problem(record, config, model, outputs, estimate, noise, source, x0_guess, data, weights)


# ------------------------------------------------------------------------------------------
# Tables


def _display(channel: str, kind: str):
    """(SI unit, display unit, factor) for a parameter of ``channel`` of kind bias or scale."""
    if kind == "scale":
        return "1", "1", 1.0
    unit_kind = output_unit_kind(channel)
    du, factor = DISPLAY_UNITS[unit_kind]
    return SI_UNITS[unit_kind], du, factor


def _parameter_table(res: IdentificationResult) -> pd.DataFrame:
    rows = []
    for name, value, err in zip(res.names, res.estimates, res.stderr):
        channel, kind = name.rsplit(".", 1)
        si, du, f = _display(channel, kind)
        rows.append(dict(name=name, channel=channel, kind=kind, value=float(value), stderr=float(err), unit=si,
                         display_value=float(value) * f, display_stderr=float(err) * f, display_unit=du,
                         initial=float(res.initial_theta_full[res.full_names.index(name)])))
    return pd.DataFrame(rows, columns=["name", "channel", "kind", "value", "stderr", "unit", "display_value",
                                       "display_stderr", "display_unit", "initial"])


def _scale_bias(res: IdentificationResult, channel: str) -> tuple[float, float]:
    return res.value(f"{channel}.scale"), res.value(f"{channel}.bias")


_rollout = jax.jit(rollout, static_argnames=("model", "disc"))
_corrected_inputs_along = jax.jit(jax.vmap(corrected_inputs, in_axes=(0, None, 0)))


def _smoothed_table(problem: Problem, res: IdentificationResult) -> pd.DataFrame:
    model, rec = problem.model, problem.record
    cols: dict[str, np.ndarray] = {"time": rec.time}
    for i, s in enumerate(STATE_NAMES):
        cols[s] = res.states[:, i]
    theta_full = jnp.asarray(res.theta_full)
    theta = model.split(theta_full)[0]
    u = jnp.asarray(rec.inputs_array())
    t = jnp.asarray(rec.time)
    states = jnp.asarray(res.states)
    air = _cached_model(("V", "alpha", "beta"), (), tuple(problem.config.airdata.lever_arm))
    vab = np.asarray(outputs_along(air, states, u, theta_full[: model.p], t, true_outputs=True))
    for i, s in enumerate(("V", "alpha", "beta")):
        cols[s] = vab[:, i]
    w_rows = np.concatenate([res.noise, res.noise[-1:]], axis=0)  # w_k is held over [t_k, t_k+1]
    true_inputs = np.asarray(_corrected_inputs_along(u, theta, jnp.asarray(w_rows)))
    h_true = np.asarray(outputs_along(model, states, u, theta_full, t, true_outputs=True))
    for i, c in enumerate(INPUT_CHANNELS):
        s, b = _scale_bias(res, c)
        cols[f"model.{c}"] = true_inputs[:, i]
        cols[f"corrected.{c}"] = (rec.channels[c].to_numpy(dtype=float) - b) / s
    for j, c in enumerate(problem.outputs):
        s, b = _scale_bias(res, c)
        cols[f"model.{c}"] = h_true[:, j]
        cols[f"corrected.{c}"] = (rec.channels[c].to_numpy(dtype=float) - b) / s
    return pd.DataFrame(cols)


def _residual_table(problem: Problem, res: IdentificationResult) -> pd.DataFrame:
    rows = []
    for j, c in enumerate(problem.outputs):
        r = res.residuals[:, j]
        r = r[np.isfinite(r)]
        du, f = DISPLAY_UNITS[output_unit_kind(c)]
        rms = float(np.sqrt(np.mean(r**2))) if r.size else float("nan")
        rows.append(dict(channel=c, samples=int(r.size), mean=float(np.mean(r)) * f if r.size else np.nan,
                         std=float(np.std(r)) * f if r.size else np.nan, rms=rms * f,
                         assumed_sigma=problem.noise[c] * f, ratio=rms / problem.noise[c],
                         noise_source=problem.noise_source[c], unit=du))
    return pd.DataFrame(rows)


def _initial_check_table(problem: Problem, disc: Discretization) -> pd.DataFrame:
    """Figs. 2 and 3: integrate the measured rates and accelerations, nominal parameters."""
    model, data = problem.model, problem.data
    theta = model.default_full_parameters()
    xs = _rollout(model, disc, jnp.asarray(problem.x0_guess), jnp.zeros((data.N - 1, model.q)), theta, data)
    y = outputs_along(model, xs, data.u, theta, data.t, true_outputs=True)
    cols = {"time": problem.record.time}
    for i, s in enumerate(STATE_NAMES):
        cols[s] = np.asarray(xs[:, i])
    for j, c in enumerate(problem.outputs):
        cols[f"integrated.{c}"] = np.asarray(y[:, j])
    return pd.DataFrame(cols)


# ------------------------------------------------------------------------------------------


def check(
    source,
    config: Config | str | Path | None = None,
    *,
    estimate=None,
    format: str | None = None,  # noqa: A002
    t_from: float | None = None,
    t_to: float | None = None,
    method: str = "smoothing",
    allow_truncated: bool = False,
    options: CheckOptions = CheckOptions(),
    progress=None,
) -> CheckResult:
    """Check a flight record for kinematic consistency and identify its sensor errors.

    Args:
        source: a file path (CSV, Parquet, MAT, ULog, DataFlash) or a pandas DataFrame laid
            out like the CSV (column ``time`` and canonical channels, SI).
        config: a :class:`~smoothid.io.Config`, a path to a TOML file, or None (defaults).
        estimate: override of ``[estimate] parameters``: ``"p.bias,phi.scale"`` or a list.
        format, t_from, t_to: passed to :func:`smoothid.io.read_record`.
        method: ``"smoothing"`` (the paper's algorithm) or a comparison, see
            :mod:`smoothid.methods`.
        allow_truncated: read a damaged autopilot log up to the damage instead of failing.
        options: see :class:`CheckOptions`.
        progress: ``progress(stage, iteration, cost)`` callback.

    Raises:
        InputError: bad input (the message names the file, column or key).
    """
    if method not in METHODS:
        raise InputError(f"--method: unknown method '{method}' (expected one of {', '.join(METHODS)})")
    if not isinstance(config, Config):
        config = load_config(config)
    config = config.merge_estimate(estimate)
    record = read_record(source, config, format=format, t_from=t_from, t_to=t_to, allow_truncated=allow_truncated)
    problem = prepare(record, config)
    opts = options.identify
    res = run_method(method, problem, opts, progress)
    relaxations = 0
    estimated_outputs = [c for c in problem.outputs if problem.noise_source[c] == "estimated"]
    if options.relax_noise and estimated_outputs:
        for j, c in enumerate(problem.outputs):
            if c in estimated_outputs:
                r = res.residuals[:, j]
                r = r[np.isfinite(r)]
                if r.size:
                    problem.noise[c] = max(float(np.sqrt(np.mean(r**2))), _noise_floor(c))
                    problem.noise_source[c] = "residuals"
        problem.weights = replace(
            problem.weights, R_inv=jnp.asarray([1.0 / problem.noise[c] ** 2 for c in problem.outputs])
        )
        first = res
        res = run_method(method, problem, opts, progress, warm=first)
        # Counts and times cover both identifications, so the cost of the check is honest.
        for name in ("compile_time", "run_time", "iterations", "smoothings", "smoother_iterations", "passes"):
            setattr(res, name, getattr(res, name) + getattr(first, name))
        res.cost_history = list(first.cost_history) + list(res.cost_history)
        relaxations = 1
    warnings = list(res.warnings)
    if not res.converged:
        warnings.insert(0, f"the identification did not converge: {res.message}")
    residual_stats = _residual_table(problem, res)
    for row in residual_stats.itertuples():
        if row.noise_source == "config" and not (0.5 < row.ratio < 2.0):
            warnings.append(
                f"residual RMS of {row.channel} is {row.ratio:.2f} times the configured noise level: "
                "the [noise] entry or the model may be wrong, and standard errors scale with it"
            )
    return CheckResult(
        problem=problem,
        engine=res,
        parameters=_parameter_table(res),
        smoothed=_smoothed_table(problem, res),
        residual_stats=residual_stats,
        correlation=pd.DataFrame(res.correlation, index=list(res.names), columns=list(res.names)),
        initial_check=_initial_check_table(problem, opts.discretization),
        warnings=warnings,
        method=method,
        relaxations=relaxations,
    )
