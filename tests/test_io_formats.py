"""One synthetic record written as CSV, Parquet, MATLAB v5 and v7.3 reads back identically."""

import numpy as np
import pandas as pd
import pytest

from smoothid.errors import InputError
from smoothid.io import config_from_dict, read_record

N = 60
ORDER = ["time", "p", "q", "r", "ax", "ay", "az", "phi", "theta", "psi", "V", "h", "vn"]


@pytest.fixture(scope="module")
def data():
    rng = np.random.default_rng(7)
    t = np.arange(N) * 0.02 + 100.0
    d = {"time": t}
    for c in ORDER[1:]:
        d[c] = rng.normal(size=N)
    d["az"] -= 9.81
    d["psi"] = np.mod(d["psi"], 2 * np.pi)
    d["h"][1::3] = np.nan  # a slower sensor
    d["vn"][::2] = np.nan
    return d


def write_csv(path, d):
    pd.DataFrame(d).to_csv(path, index=False, na_rep="")
    return path


def write_parquet(path, d):
    pd.DataFrame(d).to_parquet(path, index=False)
    return path


def write_mat5(path, d):
    import scipy.io

    scipy.io.savemat(path, {k: np.asarray(v).reshape(-1, 1) for k, v in d.items()})
    return path


def _h5_matlab(path):
    import h5py

    f = h5py.File(path, "w", userblock_size=512)
    return f


def _finish_matlab_header(path):
    head = b"MATLAB 7.3 MAT-file, Platform: GLNXA64, Created on: Mon Jan  1 00:00:00 2024 HDF5 schema 1.00 ."
    with open(path, "r+b") as fh:
        fh.write(head.ljust(116) + b"\x00" * 8 + b"\x00\x02IM")


def write_mat73(path, d, *, matrix=None, struct=None):
    """Like MATLAB -v7.3: HDF5 with a 512-byte header, arrays stored transposed."""
    f = _h5_matlab(path)
    with f:
        for k, v in d.items():
            ds = f.create_dataset(k, data=np.asarray(v, dtype=np.float64).reshape(1, -1))  # MATLAB N x 1
            ds.attrs["MATLAB_class"] = np.bytes_("double")
        if matrix is not None:
            name, m = matrix
            ds = f.create_dataset(name, data=np.asarray(m).T)
            ds.attrs["MATLAB_class"] = np.bytes_("double")
        if struct is not None:
            name, fields = struct
            g = f.create_group(name)
            g.attrs["MATLAB_class"] = np.bytes_("struct")
            for k, v in fields.items():
                ds = g.create_dataset(k, data=np.asarray(v, dtype=np.float64).reshape(1, -1))
                ds.attrs["MATLAB_class"] = np.bytes_("double")
        txt = f.create_dataset("note", data=np.frombuffer("hello".encode("utf-16-le"), dtype=np.uint16).reshape(-1, 1))
        txt.attrs["MATLAB_class"] = np.bytes_("char")
    _finish_matlab_header(path)
    return path


def test_all_formats_identical(tmp_path, data):
    ref = read_record(pd.DataFrame(data))
    files = [
        write_csv(tmp_path / "f.csv", data),
        write_parquet(tmp_path / "f.parquet", data),
        write_mat5(tmp_path / "f5.mat", data),
        write_mat73(tmp_path / "f73.mat", data),
    ]
    assert list(ref.channels.columns) == ORDER[1:]
    for f in files:
        rec = read_record(f)
        np.testing.assert_array_equal(rec.time, ref.time, err_msg=str(f))
        pd.testing.assert_frame_equal(rec.channels, ref.channels, check_exact=True, obj=str(f))
        assert rec.counts == ref.counts, f
    assert ref.counts["h"]["used"] == N - N // 3


def test_units_in_headers_match_si(tmp_path, data):
    d = dict(data)
    conv = {"p [deg/s]": np.degrees(d.pop("p")), "V [kt]": d.pop("V") * 3600 / 1852, "h [ft]": d.pop("h") / 0.3048}
    d.update(conv)
    ref = read_record(pd.DataFrame(data))
    for f in (write_csv(tmp_path / "u.csv", d), write_parquet(tmp_path / "u.parquet", d)):
        rec = read_record(f)
        pd.testing.assert_frame_equal(rec.channels, ref.channels, rtol=1e-12)


def test_mat_matrix_columns(tmp_path, data):
    import scipy.io

    names = ORDER[:7]
    m = np.column_stack([data[c] for c in names])
    cfg = config_from_dict({"channels": {c: {"column": f"DATA:{i + 1}"} for i, c in enumerate(names)}})
    ref = read_record(pd.DataFrame({c: data[c] for c in names}))
    scipy.io.savemat(tmp_path / "m5.mat", {"DATA": m})
    scipy.io.savemat(tmp_path / "m5t.mat", {"DATA": m.T})  # channels as rows also works
    write_mat73(tmp_path / "m73.mat", {}, matrix=("DATA", m))
    for f in ("m5.mat", "m5t.mat", "m73.mat"):
        rec = read_record(tmp_path / f, cfg)
        pd.testing.assert_frame_equal(rec.channels, ref.channels, check_exact=True, obj=f)


def test_mat_matrix_with_unit_sign(tmp_path, data):
    import scipy.io

    names = ORDER[:7]
    m = np.column_stack([data[c] for c in names])
    m[:, 1] = -np.degrees(m[:, 1])
    chans = {c: {"column": f"DATA:{i + 1}"} for i, c in enumerate(names)}
    chans["p"] = {"column": "DATA:2", "unit": "deg/s", "sign": -1}
    scipy.io.savemat(tmp_path / "m.mat", {"DATA": m})
    rec = read_record(tmp_path / "m.mat", config_from_dict({"channels": chans}))
    np.testing.assert_allclose(rec.channels["p"], data["p"], rtol=1e-12)


def test_mat_struct(tmp_path, data):
    import scipy.io

    d = {c: data[c] for c in ORDER[:7]}
    ref = read_record(pd.DataFrame(d))
    scipy.io.savemat(tmp_path / "s.mat", {"flight": d, "label": "run 3"})
    rec = read_record(tmp_path / "s.mat")
    pd.testing.assert_frame_equal(rec.channels, ref.channels, check_exact=True)
    assert any("struct 'flight'" in n for n in rec.notes)
    cfg = config_from_dict({"channels": {c: {"column": f"flight.{c}"} for c in ORDER[:7]}})
    write_mat73(tmp_path / "s73.mat", {}, struct=("flight", d))
    for f in ("s.mat", "s73.mat"):
        rec = read_record(tmp_path / f, cfg)
        pd.testing.assert_frame_equal(rec.channels, ref.channels, check_exact=True, obj=f)


def test_mat_without_mapped_variables(tmp_path, data):
    import scipy.io

    scipy.io.savemat(tmp_path / "m.mat", {"DATA": np.column_stack([data[c] for c in ORDER[:7]])})
    with pytest.raises(InputError, match=r"m\.mat: unknown variable 'DATA'.*'NAME:k'"):
        read_record(tmp_path / "m.mat")
    cfg = config_from_dict({"channels": {"p": {"column": "DATA:9"}}})
    with pytest.raises(InputError, match=r"m\.mat: variable 'DATA:9' \(mapped to p in \[channels\]"):
        read_record(tmp_path / "m.mat", cfg)
    scipy.io.savemat(tmp_path / "v.mat", {c: data[c] for c in ORDER[:6]})  # no az
    with pytest.raises(InputError, match=r"v\.mat: missing required input variable az"):
        read_record(tmp_path / "v.mat")
    scipy.io.savemat(tmp_path / "w.mat", {c: data[c] for c in ORDER[1:7]})  # no time
    with pytest.raises(InputError, match=r"w\.mat: no 'time' variable"):
        read_record(tmp_path / "w.mat")


def test_mat_vector_length_mismatch(tmp_path, data):
    import scipy.io

    d = {c: data[c] for c in ORDER[:7]}
    d["q"] = d["q"][:-1]
    scipy.io.savemat(tmp_path / "m.mat", d)
    with pytest.raises(InputError, match=r"variable 'q' has 59 values \(expected 60"):
        read_record(tmp_path / "m.mat")


@pytest.mark.parametrize("name", ["bad.mat", "bad.parquet"])
def test_corrupt_files(tmp_path, name):
    p = tmp_path / name
    p.write_bytes(b"\x00garbage" * 100)
    with pytest.raises(InputError, match=name.replace(".", r"\.")):
        read_record(p)


def test_parquet_validations(tmp_path, data):
    d = {c: data[c] for c in ORDER[:7]}
    d["time"] = d["time"][::-1].copy()
    with pytest.raises(InputError, match="time is not strictly increasing at row 2"):
        read_record(write_parquet(tmp_path / "a.parquet", d))
    d = {c: data[c] for c in ORDER[:7]}
    d["ax [deg]"] = d.pop("ax")
    with pytest.raises(InputError, match=r"column 'ax \[deg\]': unit 'deg' is not an acceleration"):
        read_record(write_parquet(tmp_path / "b.parquet", d))


def test_parquet_timestamp_time(tmp_path, data):
    d = {c: data[c] for c in ORDER[:7]}
    d["time"] = pd.Timestamp("2024-05-01T10:00:00") + pd.to_timedelta(np.arange(N) * 20, unit="ms")
    rec = read_record(write_parquet(tmp_path / "t.parquet", d))
    np.testing.assert_allclose(rec.time, np.arange(N) * 0.02)
    assert any("2024-05-01T10:00:00" in n for n in rec.notes)
