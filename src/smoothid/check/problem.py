"""Building the problem of a check from a record and a configuration.

This is the only place where a flight record meets a model: it chooses the outputs and the
parameters, gates samples the model cannot explain (air data at rest, course at rest), builds
the kinematic model of Eqs. (13) to (18) through its specification (so that equal records share
one model and its compiled kernels), the weights of Eq. (3) and the starting point.

Choices (docs/decisions.md): noise levels not configured are estimated
(:mod:`smoothid.check.noise`); the initial state gets a very weak prior about a guess from the
first samples (:mod:`smoothid.check.start`); the bias of a *datum* channel (barometric height,
height above ground) is estimated whenever another channel fixes the height, and otherwise for
every datum channel but the first, because a datum is arbitrary and would else be blamed on
the accelerometers.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace
from types import MappingProxyType

import jax.numpy as jnp
import numpy as np

from smoothid import channels
from smoothid.aircraft.kinematic import INPUT_CHANNELS, KinematicSpec, model_for
from smoothid.engine.problem import Problem, make_data, make_weights
from smoothid.errors import InputError
from smoothid.io import Config, FlightRecord
from smoothid.io.record import Caveat

from .noise import NoiseLevel, noise_table
from .start import INITIAL_PRIOR_SIGMA, initial_state_guess

__all__ = ["CheckProblem", "build_problem", "gate_record"]


@dataclass(frozen=True, eq=False, kw_only=True)
class CheckProblem(Problem):
    """An engine :class:`~smoothid.engine.problem.Problem` with the check's context.

    Attributes (besides the engine's model, data, weights, estimate and start):
        record: the record the data come from (after gating).
        config: the configuration.
        levels: channel -> :class:`~smoothid.check.noise.NoiseLevel`, inputs and outputs.
        x0_guess: (9,) the initial-state guess the prior is centred on.
    """

    record: FlightRecord
    config: Config
    levels: Mapping[str, NoiseLevel]
    x0_guess: np.ndarray

    @property
    def outputs(self) -> tuple[str, ...]:
        return self.model.outputs

    @property
    def spec(self) -> KinematicSpec:
        return self.model.spec

    @property
    def noise(self) -> Mapping[str, float]:
        """channel -> 1-sigma noise per sample (SI)."""
        return MappingProxyType({c: v.sigma for c, v in self.levels.items()})

    @property
    def noise_source(self) -> Mapping[str, str]:
        """channel -> ``"config"``, ``"estimated"`` or ``"residuals"``."""
        return MappingProxyType({c: v.source for c, v in self.levels.items()})

    def with_noise(self, levels: Mapping[str, NoiseLevel]) -> "CheckProblem":
        """The same problem weighted with other output noise levels (inputs keep theirs)."""
        R_inv = jnp.asarray([1.0 / levels[c].sigma ** 2 for c in self.outputs])
        return replace(self, levels=MappingProxyType(dict(levels)), weights=replace(self.weights, R_inv=R_inv))


def _gate_speed(record: FlightRecord, gate: str) -> np.ndarray | None:
    """The measured speed a gate compares with, (N,) with NaN where unknown; None if absent."""
    ch = record.channels
    if gate == "airspeed":
        return ch["V"].to_numpy(dtype=float) if "V" in ch else None
    if "gs" in ch:
        return ch["gs"].to_numpy(dtype=float)
    if "vn" in ch and "ve" in ch:
        return np.hypot(ch["vn"].to_numpy(dtype=float), ch["ve"].to_numpy(dtype=float))
    return None


def gate_record(record: FlightRecord) -> FlightRecord:
    """Drop samples of channels whose catalogue entry gates them below a speed (air data below
    ``AIRDATA_MIN_SPEED``, where alpha and beta are undefined; ground course below
    ``COURSE_MIN_SPEED``).

    Returns a new record (the reader's is left as it was) whose counts say what was dropped.
    """
    present = [channels.channel(c) for c in record.outputs]
    gated = [c for c in present if c.gated_below_speed is not None]
    if not gated:
        return record
    chans = record.channels.copy()
    counts = {k: dict(v) for k, v in record.counts.items()}
    notes = list(record.notes)
    for gate in dict.fromkeys(c.gate for c in gated):
        members = [c for c in gated if c.gate == gate]
        limit = members[0].gated_below_speed
        speed = _gate_speed(record, gate)
        if speed is None:
            notes.append(Caveat(f"{', '.join(c.name for c in members)} not gated at low speed: no "
                                f"{gate.replace('_', ' ')} channel in the record"))
            continue
        slow = np.isfinite(speed) & (speed < limit)
        if not np.any(slow):
            continue
        noun = "air data" if gate == "airspeed" else "course"
        for c in members:
            hit = slow & np.isfinite(chans[c.name].to_numpy(dtype=float))
            chans.loc[hit, c.name] = np.nan
            n = int(np.count_nonzero(hit))
            counts[c.name]["used"] -= n
            counts[c.name]["dropped"] += n
            why = f"{n} at {gate.replace('_', ' ')} below {limit:g} m/s"
            counts[c.name]["reason"] = f"{counts[c.name]['reason']}; {why}" if counts[c.name].get("reason") else why
        notes.append(f"{noun} below {limit:g} m/s not used ({int(slow.sum())} samples)")
    return replace(record, channels=chans, counts=counts, notes=notes)


def _datum_biases(outputs) -> tuple[str, ...]:
    """Datum offsets to estimate (module docstring)."""
    datums = [c for c in outputs if channels.channel(c).datum]
    fixed = "h" in outputs or any(c.endswith("_elevation") for c in outputs)
    return tuple(f"{c}.bias" for c in (datums if fixed else datums[1:]))


def build_problem(record: FlightRecord, config: Config) -> CheckProblem:
    """Model, weights, noise levels and starting point for a record (no computation)."""
    record = gate_record(record)
    outputs = tuple(c for c in record.outputs if np.any(np.isfinite(record.channels[c].to_numpy(dtype=float))))
    if not outputs:
        raise InputError(f"{record.source}: no output channel has data; nothing to check the inputs against (add "
                         "attitudes, GNSS, air data, barometric height or radar channels)")
    estimate = tuple(config.estimate.parameters)
    estimate += tuple(p for p in _datum_biases(outputs) if p not in estimate)
    present = set(INPUT_CHANNELS) | set(outputs)
    for name in estimate:
        channel = name.rsplit(".", 1)[0]
        if channel not in present:
            raise InputError(
                f"parameter '{name}': channel '{channel}' has no data in {record.source} "
                f"(remove it from --estimate or [estimate]; channels present: {', '.join(INPUT_CHANNELS + outputs)})"
            )
    radars = {name: tuple(site.position) for name, site in config.radars.items()}
    model = model_for(KinematicSpec.make(outputs, radars, config.airdata.lever_arm))
    levels = noise_table(record.channels, INPUT_CHANNELS + outputs, config.noise)
    x0_guess = initial_state_guess(record, radars)
    z = record.channels[list(outputs)].to_numpy(dtype=float)
    data = make_data(record.time, record.inputs_array(), z)
    weights = make_weights(
        model,
        R=np.array([levels[c].sigma ** 2 for c in outputs]),
        Q=np.array([levels[c].sigma ** 2 for c in INPUT_CHANNELS]),
        x0=x0_guess,
        P0_inv=1.0 / np.square(INITIAL_PRIOR_SIGMA),
    )
    return CheckProblem(model=model, data=data, weights=weights, estimate=estimate, x0=x0_guess,
                        record=record, config=config, levels=MappingProxyType(levels), x0_guess=x0_guess)
