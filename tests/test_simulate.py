"""Simulator: kinematic exactness, the Sec. IV manoeuvre, Eq. (12) data, files."""

import json
import math
import tomllib

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd
import pytest

import smoothid  # noqa: F401  (enables x64)
from smoothid.aircraft.frames import body_to_earth
from smoothid.aircraft.kinematic import STATE_NAMES, kinematic_model
from smoothid.aircraft.simulate import (
    DEFAULT_NOISE,
    TABLE1_ERRORS,
    north_crossing_case,
    simulate_flight,
    vsra_case,
    vsra_manoeuvre,
)

DEG = math.pi / 180
FT = 0.3048


@pytest.fixture(scope="module")
def clean():
    return vsra_case(errors={}, noise={})


@pytest.fixture(scope="module")
def noisy():
    return vsra_case(seed=3)


@pytest.fixture(scope="module")
def rk4_integrator():
    """RK4 of the model's own dynamics (Eqs. 16-17) with exact inputs at the stage times."""
    model = kinematic_model(["phi"])
    theta = jnp.asarray(model.parameter_defaults)
    h, every = 1e-3, 50  # 1 kHz steps, states kept at 20 Hz

    @jax.jit
    def integrate(x0, u_half):
        f = lambda x, u: model.dynamics(x, u, jnp.zeros(6), theta, 0.0)

        def step(x, us):
            u0, um, u1 = us
            k1 = f(x, u0)
            k2 = f(x + 0.5 * h * k1, um)
            k3 = f(x + 0.5 * h * k2, um)
            k4 = f(x + h * k3, u1)
            x = x + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
            return x, x

        _, xs = jax.lax.scan(step, x0, (u_half[:-2:2], u_half[1:-1:2], u_half[2::2]))
        return jnp.concatenate([x0[None], xs])[::every]

    return h, integrate


def _max_errors(flight, integrate, inputs):
    truth = flight.truth_states[list(STATE_NAMES)].to_numpy()
    xs = np.asarray(integrate(jnp.asarray(truth[0]), jnp.asarray(inputs)))
    assert xs.shape == truth.shape
    err = np.abs(xs - truth)
    return err[:, :3].max(), err[:, 3:6].max(), err[:, 6:].max()


def test_kinematically_exact(clean, rk4_integrator):
    h, integrate = rk4_integrator
    t_half = np.arange(int(round(clean.time[-1] / h)) * 2 + 1) * (h / 2)
    u = clean.true_inputs_at(t_half)
    # Sampled inputs are the same exact functions.
    np.testing.assert_allclose(u[::100], clean.truth_outputs[["p", "q", "r", "ax", "ay", "az"]].to_numpy(), atol=1e-12)

    att, pos, vel = _max_errors(clean, integrate, u)
    assert att < 1e-9 and pos < 1e-4 and vel < 1e-6, (att, pos, vel)

    # The same check sees any sign or frame error in Eq. (21) or Eq. (22).
    flipped_q = u * np.array([1, -1, 1, 1, 1, 1])
    assert _max_errors(clean, integrate, flipped_q)[0] > 1e-2
    flipped_ay = u * np.array([1, 1, 1, 1, -1, 1])
    assert _max_errors(clean, integrate, flipped_ay)[1] > 1.0
    # Specific force rotated by T instead of L (Eq. 23 transposed by mistake).
    phi, th, psi = (np.interp(t_half, clean.time, clean.truth_states[s]) for s in ("phi", "theta", "psi"))
    tmat = np.asarray(body_to_earth(phi, th, psi))
    wrong_frame = u.copy()
    wrong_frame[:, 3:] = np.einsum("kij,kjl,kl->ki", tmat, tmat, u[:, 3:])
    assert _max_errors(clean, integrate, wrong_frame)[1] > 100.0


def test_manoeuvre_matches_section_iv(clean):
    ts, deg = clean.truth_states, np.degrees
    assert len(clean.time) == 2901 and clean.time[1] == 0.05 and clean.time[-1] == 145.0
    assert np.array_equal(clean.data["time"], clean.time)
    assert ts.h.iloc[0] == pytest.approx(10500 * FT)
    level = clean.time <= 45.0
    assert np.ptp(ts.h[level]) < 1e-6 and np.abs(ts.phi[level]).max() < 1e-12
    assert deg(ts.psi.iloc[0]) % 360 == pytest.approx(300.0, abs=2.0)
    assert deg(ts.psi.iloc[-1]) % 360 == pytest.approx(120.0, abs=3.0)
    assert deg(ts.phi.min()) == pytest.approx(-60.0, abs=3.0)
    assert deg(ts.phi.max()) < 1.0  # a left turn only
    assert (ts.h.iloc[0] - ts.h.min()) / FT == pytest.approx(2000.0, rel=0.3)
    assert ts.h.iloc[-1] > ts.h.min() + 200.0  # climbing at the end
    speed = np.sqrt(ts.xdot**2 + ts.ydot**2 + ts.hdot**2)
    assert speed.min() > 115.0 and speed.max() < 145.0
    for site in clean.radars:
        rng = clean.truth_outputs[f"{site}_range"]
        assert rng.min() > 2000.0 and rng.max() < 25000.0
    assert list(clean.data.columns) == ["time", "p", "q", "r", "ax", "ay", "az", "phi", "theta", "psi"] + [
        f"{s}_{k}" for s in ("radar1", "radar2") for k in ("range", "bearing", "elevation")]
    assert ((clean.data.psi >= 0) & (clean.data.psi < 2 * np.pi)).all()


def test_radar_truth_from_positions(clean):
    ts, to = clean.truth_states, clean.truth_outputs
    for site, (n, e, u) in clean.radars.items():
        dx, dy, dh = ts.x - n, ts.y - e, ts.h - u
        rng = np.sqrt(dx**2 + dy**2 + dh**2)
        np.testing.assert_allclose(to[f"{site}_range"], rng, rtol=1e-13)
        np.testing.assert_allclose(to[f"{site}_bearing"], np.mod(np.arctan2(dy, dx), 2 * np.pi), atol=1e-13)
        np.testing.assert_allclose(to[f"{site}_elevation"], np.arcsin(dh / rng), atol=1e-13)


def test_clean_case_has_no_errors(clean):
    assert clean.errors == {} and set(clean.noise.values()) == {0.0}
    cols = [c for c in clean.data.columns if c != "time"]
    np.testing.assert_array_equal(clean.data[cols].to_numpy(), clean.truth_outputs[cols].to_numpy())


def test_measurements_obey_eq12(noisy):
    assert noisy.errors == TABLE1_ERRORS
    assert noisy.errors["ay.bias"] == pytest.approx(0.039 * 9.80665)
    assert noisy.errors["psi.bias"] == pytest.approx(-2.45 * DEG)
    n = len(noisy.time)
    for c in noisy.channels:
        s = noisy.errors.get(f"{c}.scale", 1.0)
        b = noisy.errors.get(f"{c}.bias", 0.0)
        res = noisy.data[c].to_numpy() - (s * noisy.truth_outputs[c].to_numpy() + b)
        if c == "psi" or c.endswith("_bearing"):
            res = np.mod(res + np.pi, 2 * np.pi) - np.pi
        sigma = noisy.noise[c]
        expected_sigma = DEFAULT_NOISE.get(c, DEFAULT_NOISE.get(c.rpartition("_")[2]))
        assert sigma == expected_sigma, c
        assert abs(res.mean()) < 4 * sigma / math.sqrt(n), c
        assert res.std() == pytest.approx(sigma, rel=0.08), c


def test_north_crossing_case():
    f = north_crossing_case(duration=40.0, errors={}, noise={"psi": 1e-3})
    psi_true = f.truth_states.psi.to_numpy()
    assert psi_true.min() < 2 * np.pi < psi_true.max()
    assert np.abs(np.diff(psi_true)).max() < 0.01  # continuous (unwrapped) through north
    psi_data = f.data.psi.to_numpy()
    assert psi_data.min() < 0.3 and psi_data.max() > 2 * np.pi - 0.3
    assert np.all((psi_data >= 0) & (psi_data < 2 * np.pi))
    wrapped = np.mod(psi_data - psi_true + np.pi, 2 * np.pi) - np.pi
    assert np.abs(wrapped).max() < 6e-3


def test_missing_fraction():
    f = vsra_case(duration=20.0, missing_fraction=0.25, seed=5)
    n = len(f.time)
    for site in f.radars:
        block = f.data[[f"{site}_range", f"{site}_bearing", f"{site}_elevation"]].isna().to_numpy()
        assert block.sum(axis=0).tolist() == [round(0.25 * n)] * 3
        assert np.array_equal(block[:, 0], block[:, 1]) and np.array_equal(block[:, 0], block[:, 2])
    others = [c for c in f.data.columns if not c.startswith("radar")]
    assert not f.data[others].isna().any().any()


def test_generic_simulator_options():
    f = simulate_flight(vsra_manoeuvre(), radars={"tracker": (100.0, 200.0, 0.0)}, rate_hz=10.0, duration=5.0,
                        errors={"theta.bias": 0.01}, noise={"range": 1.0}, extra_outputs=("V", "h_baro"))
    assert len(f.time) == 51 and f.time[-1] == 5.0
    assert f.channels[-5:] == ("tracker_range", "tracker_bearing", "tracker_elevation", "V", "h_baro")
    assert f.noise["tracker_range"] == 1.0 and f.noise["p"] == 0.0
    np.testing.assert_allclose(f.data.theta - f.truth_outputs.theta, 0.01, atol=1e-15)
    np.testing.assert_allclose(f.truth_outputs.V, 130.0, rtol=1e-12)
    with pytest.raises(ValueError, match="'beta.bias'"):
        simulate_flight(vsra_manoeuvre(), duration=1.0, errors={"beta.bias": 0.1})
    with pytest.raises(ValueError, match="unknown channels"):
        simulate_flight(vsra_manoeuvre(), duration=1.0, noise={"airspeed": 1.0})


def test_write_files(tmp_path):
    f = vsra_case(duration=2.0, missing_fraction=0.1)
    out = tmp_path / "case"
    f.write(out)
    assert sorted(p.name for p in out.iterdir()) == ["config.toml", "flight.csv", "truth.json"]

    cfg = tomllib.loads((out / "config.toml").read_text())
    assert cfg["estimate"]["parameters"] == [
        "p.bias", "q.bias", "r.bias", "ax.bias", "ay.bias", "az.bias", "phi.bias", "psi.bias", "phi.scale"]
    assert cfg["noise"]["p"] == 3.5e-4 and cfg["noise"]["radar2_range"] == 3.0
    assert set(cfg["noise"]) == set(f.channels)
    assert cfg["radars"]["radar2"]["position"] == [8000.0, -6000.0, 50.0]

    truth = json.loads((out / "truth.json").read_text())
    assert truth["parameters"] == pytest.approx(TABLE1_ERRORS)
    assert truth["noise"] == f.noise and truth["radars"]["radar1"] == [0.0, 0.0, 0.0]
    assert truth["description"] and set(truth["initial_state"]) == set(STATE_NAMES)

    vsra_case(duration=1.0, errors={}, noise={"p": 1e-3}).write(out)  # overwrites in place
    cfg = tomllib.loads((out / "config.toml").read_text())
    assert cfg["estimate"]["parameters"] == [] and cfg["noise"] == {"p": 1e-3}
    assert not [p for p in out.iterdir() if p.name.startswith(".")]  # no temp files left
    f.write(out)

    csv = pd.read_csv(out / "flight.csv")
    assert list(csv.columns) == list(f.data.columns)
    pd.testing.assert_frame_equal(csv, f.data, check_exact=True)
