"""MATLAB .mat files: v5/v7 through scipy.io.loadmat, v7.3 (HDF5) through h5py.

Variables named like channels (``p``, ``ax``, ...) plus ``time``, one vector each, are read as
they are (SI). Anything else is reached through ``[channels]`` with a ``column`` of

* ``"NAME"``       a vector variable,
* ``"NAME:k"``     column k (1-based, as in MATLAB) of a matrix; samples run along its longer
  dimension, so N x K and K x N both work,
* ``"S.f"``, ``"S.f:k"``  a field of a struct (nested structs: ``"S.a.b"``).

If the file holds no channel-named variable but exactly one struct, that struct's fields are
treated as top-level variables. Scalars, strings and cell arrays are ignored (noted); any other
numeric variable that nothing refers to is an unknown variable (InputError).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from smoothid.errors import InputError
from smoothid.io._tabular import table_to_record
from smoothid.io.config import Config
from smoothid.io.record import FlightRecord

__all__ = ["read_mat"]

_SKIP = ("__header__", "__version__", "__globals__", "#refs#", "#subsystem#")


def _load_v5(path: Path, source: str) -> dict:
    import scipy.io

    try:
        return scipy.io.loadmat(str(path), simplify_cells=True)
    except NotImplementedError:  # v7.3 without an HDF5 signature scipy recognised
        raise InputError(f"{source}: MATLAB v7.3 file that h5py cannot open (corrupt?)") from None
    except Exception as exc:  # scipy raises ValueError, TypeError, OSError... on garbage
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise InputError(f"{source}: not a readable MATLAB .mat file ({msg})") from None


def _h5_tree(obj) -> object:
    """An h5py group/dataset as nested dicts of arrays in MATLAB orientation (or None)."""
    import h5py

    if isinstance(obj, h5py.Group):
        return {k: _h5_tree(obj[k]) for k in obj.keys() if k not in _SKIP}
    cls = obj.attrs.get("MATLAB_class", b"double")
    cls = cls.decode() if isinstance(cls, bytes) else str(cls)
    if cls in ("char", "cell", "function_handle") or "MATLAB_empty" in obj.attrs:
        return None
    arr = np.asarray(obj[()])
    if arr.dtype.kind not in "fiub":
        return None
    return arr.T  # HDF5 stores MATLAB arrays column-major


def _load_v73(path: Path, source: str) -> dict:
    import h5py

    try:
        with h5py.File(path, "r") as f:
            return {k: _h5_tree(f[k]) for k in f.keys() if k not in _SKIP}
    except InputError:
        raise
    except Exception as exc:
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise InputError(f"{source}: not a readable MATLAB v7.3 file ({msg})") from None


def _flatten(tree: dict, prefix: str, owner: str | None, out: dict, owners: dict, ignored: list) -> None:
    for name, val in tree.items():
        if name.startswith("__") or name in _SKIP:
            continue
        key = f"{prefix}{name}"
        own = owner or name
        if isinstance(val, dict):
            _flatten(val, f"{key}.", own, out, owners, ignored)
            continue
        if not isinstance(val, np.ndarray) or val.dtype.kind not in "fiubc" or val.size < 2:
            ignored.append(key)
            continue
        if val.dtype.kind == "c":
            raise InputError(f"complex variable '{key}'")
        arr = np.squeeze(val)
        if arr.ndim == 1:
            out[key] = arr
            owners[key] = own
        elif arr.ndim == 2:
            m = arr if arr.shape[0] >= arr.shape[1] else arr.T
            for k in range(m.shape[1]):
                out[f"{key}:{k + 1}"] = m[:, k]
                owners[f"{key}:{k + 1}"] = own
        else:
            raise InputError(f"variable '{key}' has {arr.ndim} dimensions (expected a vector or a matrix)")


def read_mat(path: str | Path, config: Config, *, t_from=None, t_to=None) -> FlightRecord:
    """Read a .mat file (v5, v7 or v7.3); see the module docstring and docs/formats/mat.md."""
    import h5py

    source = str(path)
    path = Path(path)
    tree = _load_v73(path, source) if h5py.is_hdf5(path) else _load_v5(path, source)
    tree = {k: v for k, v in tree.items() if not k.startswith("__")}
    known = set(config.known_channels) | {"time"}
    structs = [k for k, v in tree.items() if isinstance(v, dict)]
    notes: list[str] = []
    if not (known & set(tree)) and len(structs) == 1 and not config.channels:
        notes.append(f"using the fields of struct '{structs[0]}' as variables")
        tree = tree[structs[0]]
    columns: dict[str, np.ndarray] = {}
    owners: dict[str, str] = {}
    ignored: list[str] = []
    try:
        _flatten(tree, "", None, columns, owners, ignored)
    except InputError as exc:
        raise InputError(f"{source}: {exc}") from None
    if ignored:
        notes.append(f"ignored non-numeric or scalar variables: {', '.join(ignored[:10])}")
    if not columns:
        raise InputError(f"{source}: no numeric vectors or matrices (expected variables time, p, q, r, ax, ay, az)")
    return table_to_record(
        source,
        columns,
        config,
        t_from=t_from,
        t_to=t_to,
        noun="variable",
        owners=owners,
        notes=notes,
        unknown_hint="; matrix columns as 'NAME:k', struct fields as 'S.f'",
    )
