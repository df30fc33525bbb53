"""The VSRA case written as CSV, Parquet and MATLAB (v5, v7.3) gives the same identification."""

import tomllib

import numpy as np
import pytest
import scipy.io

from smoothid.aircraft.simulate import vsra_case
from smoothid.check import check
from smoothid.io import config_from_dict


@pytest.fixture(scope="module")
def case(tmp_path_factory):
    folder = tmp_path_factory.mktemp("formats")
    sim = vsra_case(seed=2, duration=40.0, missing_fraction=0.1)
    sim.write(folder)
    df = sim.data
    df.to_parquet(folder / "flight.parquet", index=False)
    scipy.io.savemat(folder / "flight.mat", {c: df[c].to_numpy() for c in df.columns})
    return sim, folder, config_from_dict(tomllib.loads(sim.config_toml()))


def test_parquet_and_mat_equal_csv(case):
    sim, folder, cfg = case
    ref = check(folder / "flight.csv", cfg)
    for name in ("flight.parquet", "flight.mat"):
        other = check(folder / name, cfg)
        np.testing.assert_allclose(other.parameters["value"], ref.parameters["value"], rtol=1e-9, atol=1e-15)
        np.testing.assert_allclose(other.parameters["stderr"], ref.parameters["stderr"], rtol=1e-6)
        assert other.record.counts == ref.record.counts
