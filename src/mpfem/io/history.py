"""HDF5 histories (h5py).

Layout::

    /history/time                     (n,) s
    /history/dt                       (n,) s, the increment used after each row
    /history/energy/ALLKE ... ETOTAL  (n,) mJ
    /history/walls/NAME/position      (n, 3) mm
    /history/walls/NAME/displacement  (n, 3) mm
    /history/walls/NAME/force         (n, 3) N, reaction the material exerts on the wall
    /history/terms/NAME/...           other terms' records (contact)
    /history/macro/...                macroscopic measures (compaction runs)
    attributes of /summary            the run summary (scalars; dicts and lists as JSON text)
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np


def _write_group(group, data: dict) -> None:
    for key, value in data.items():
        if isinstance(value, dict):
            _write_group(group.require_group(key), value)
        else:
            if key in group:
                del group[key]
            group.create_dataset(key, data=np.asarray(value))


def write_history(path: str | Path, history: dict, summary: dict) -> Path:
    """Write ``history`` and ``summary`` to ``path`` (overwriting it)."""
    import h5py

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with h5py.File(path, "w") as f:
        _write_group(f.require_group("history"), history)
        s = f.require_group("summary")
        for key, value in summary.items():
            if value is None:
                s.attrs[key] = "null"
            elif isinstance(value, (dict, list, tuple)):
                s.attrs[key] = json.dumps(value)
            else:
                s.attrs[key] = value
    return path


def _read_group(group) -> dict:
    import h5py

    out = {}
    for key, item in group.items():
        out[key] = _read_group(item) if isinstance(item, h5py.Group) else item[()]
    return out


def read_history(path: str | Path) -> tuple[dict, dict]:
    """Read (history, summary) back from a file written by ``write_history``."""
    import h5py

    with h5py.File(path, "r") as f:
        history = _read_group(f["history"])
        summary = {}
        for key, value in f["summary"].attrs.items():
            if isinstance(value, bytes):
                value = value.decode()
            if isinstance(value, str):
                try:
                    value = json.loads(value)
                except ValueError:
                    pass
            elif isinstance(value, np.generic):
                value = value.item()
            summary[key] = value
    return history, summary
