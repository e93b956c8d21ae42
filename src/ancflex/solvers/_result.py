"""Saving solver results: JSON (summary) or HDF5 (arrays), chosen by the file suffix."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np


def save_result(path: str | Path, summary: dict, arrays: dict[str, np.ndarray],
                attrs: dict | None = None) -> Path:
    """Write ``summary`` as ``.json``, or ``arrays`` (+ ``attrs``) as HDF5 for any other suffix."""
    path = Path(path)
    if path.suffix == ".json":
        path.write_text(json.dumps(summary, indent=1))
        return path
    import h5py
    with h5py.File(path, "w") as f:
        for k, v in arrays.items():
            f[k] = np.asarray(v)
        for k, v in (attrs or {}).items():
            f.attrs[k] = v
    return path
