"""Checkpoints: a versioned HDF5 group of arrays from which a run continues with the same bits.

Layout (format version ``FORMAT_VERSION``)::

    /mpfem_checkpoint                 attributes: format = "mpfem-checkpoint", version,
                                      spec (JSON text: how to build the run again)
    /mpfem_checkpoint/state/...       the run's state: a nested dict written as groups
                                      (dicts; lists as groups "0", "1", ... with the attribute
                                      list = 1) and datasets (arrays); the scalars of a group
                                      (float, int, bool, str, None and lists of them) as JSON
                                      text in its attribute "scalars"
    /mpfem_checkpoint/spec_arrays/N   arrays the spec refers to as {"$array": N}; a mesh of the
                                      spec (``TetMesh``) is {"$tetmesh": [N_points, N_tets]}

Nothing is pickled: reading a checkpoint runs no code from the file, and a class that changes
its private attributes does not break the saved runs, only a change of the state it lists does
(then ``FORMAT_VERSION`` goes up and old checkpoints are refused with a clear error).
Floats go through JSON as their shortest repr, which reads back to the same bits.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from mpfem.errors import InputError

#: Version of the layout above; a checkpoint of another version is refused. 2: the state's node
#: and element arrays are in the model's renumbered order (``solver.renumber``, on by default
#: since 2), which a version-1 state of the same shape would silently scramble; the moduli
#: probe's stages and the compaction's per-particle rows joined the state.
FORMAT_VERSION = 2
#: The ``format`` attribute that marks an mpfem checkpoint.
FORMAT_NAME = "mpfem-checkpoint"
#: File name of a run's checkpoint in its output folder.
CHECKPOINT_FILE = "checkpoint.h5"
_ROOT = "mpfem_checkpoint"
_SCALARS = (bool, int, float, str, type(None))


def checkpoint_file(path: str | Path) -> Path:
    """The checkpoint file of ``path``: the file itself, or ``CHECKPOINT_FILE`` in a folder."""
    path = Path(path)
    return path / CHECKPOINT_FILE if path.is_dir() else path


def write_checkpoint(path: str | Path, state: dict, spec) -> Path:
    """Write ``state`` (nested dict of arrays and scalars) and ``spec`` (JSON-able, with arrays
    and meshes) to ``path``, atomically: a killed write leaves the previous checkpoint."""
    import h5py

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    arrays: list[np.ndarray] = []
    try:
        spec_text = json.dumps(_encode_spec(spec, arrays), sort_keys=True)
    except TypeError as exc:
        raise InputError("checkpoint_every", f"the run's description cannot be saved: {exc}",
                         "build the run from a scene or a compaction spec") from None
    tmp = path.with_name(path.name + ".tmp")
    with h5py.File(tmp, "w") as f:
        root = f.create_group(_ROOT)
        root.attrs["format"] = FORMAT_NAME
        root.attrs["version"] = FORMAT_VERSION
        root.attrs["spec"] = spec_text
        _write_tree(root.create_group("state"), state)
        side = root.create_group("spec_arrays")
        for i, a in enumerate(arrays):
            side.create_dataset(str(i), data=a)
    os.replace(tmp, path)
    return path


def read_checkpoint(path: str | Path) -> tuple[dict, object, str]:
    """(state, spec, spec JSON text) of the checkpoint at ``path`` (a file or a run's folder).

    Raises ``InputError`` when there is no file, when it is not an mpfem checkpoint, or when
    its format version is not ``FORMAT_VERSION``."""
    with _open(path) as (root, _):
        state = _read_tree(root["state"])
        text = str(root.attrs["spec"])
        spec = _decode_spec(json.loads(text), root["spec_arrays"])
    return state, spec, text


def read_checkpoint_spec(path: str | Path):
    """Only the spec of a checkpoint (how to build the run again); errors as ``read_checkpoint``."""
    with _open(path) as (root, _):
        return _decode_spec(json.loads(str(root.attrs["spec"])), root["spec_arrays"])


def spec_json(spec) -> str:
    """The JSON text a spec is stored as (arrays replaced by their references), for comparing
    a rebuilt run's spec with a checkpoint's."""
    return json.dumps(_encode_spec(spec, []), sort_keys=True)


#: Spec fields that do not change a run's bits: the solver gives the same bits on any thread
#: count (docs/performance.md "Threads"; tests/solver/test_thread_invariance.py), so a checkpoint resumes under a spec that differs from its own only
#: in these (``mpfem compact --resume DIR --threads N``).
BIT_NEUTRAL_FIELDS = ("threads",)


def _without_bit_neutral(tree):
    if isinstance(tree, dict):
        return {k: _without_bit_neutral(v) for k, v in tree.items() if k not in BIT_NEUTRAL_FIELDS}
    if isinstance(tree, list):
        return [_without_bit_neutral(v) for v in tree]
    return tree


def same_run(text: str, spec) -> bool:
    """Whether ``spec`` builds the run that wrote a checkpoint whose spec JSON is ``text``: the
    same spec up to BIT_NEUTRAL_FIELDS."""
    return _without_bit_neutral(json.loads(text)) == _without_bit_neutral(json.loads(spec_json(spec)))


class _open:
    def __init__(self, path):
        self.path = checkpoint_file(path)

    def __enter__(self):
        import h5py

        path = self.path
        if not path.is_file():
            raise InputError("--resume", f"no checkpoint at {path}", "run with checkpoints enabled first")
        try:
            self.f = h5py.File(path, "r")
        except OSError:
            raise InputError("--resume", f"{path} is not an mpfem checkpoint (not an HDF5 file)",
                             f"give the {CHECKPOINT_FILE} a run with checkpoints wrote") from None
        root = self.f.get(_ROOT)
        if root is None or root.attrs.get("format") != FORMAT_NAME:
            self.f.close()
            raise InputError("--resume", f"{path} is not an mpfem checkpoint",
                             f"give the {CHECKPOINT_FILE} a run with checkpoints wrote")
        version = int(root.attrs.get("version", -1))
        if version != FORMAT_VERSION:
            self.f.close()
            raise InputError("--resume", f"{path} is checkpoint format {version}, this mpfem reads format "
                             f"{FORMAT_VERSION}", "rerun from the start, or resume with the mpfem that wrote it")
        return root, path

    def __exit__(self, *exc):
        self.f.close()
        return False


# -- the state tree ----------------------------------------------------------------------------
def _is_scalar(v) -> bool:
    if isinstance(v, _SCALARS) or isinstance(v, np.generic):
        return True
    return isinstance(v, (list, tuple)) and all(_is_scalar(x) for x in v)


def _plain(v):
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    return v


def _write_tree(group, tree) -> None:
    items = enumerate(tree) if isinstance(tree, (list, tuple)) else tree.items()
    if isinstance(tree, (list, tuple)):
        group.attrs["list"] = 1
        group.attrs["length"] = len(tree)
    scalars = {}
    for key, value in items:
        key = str(key)
        if isinstance(value, np.ndarray):
            group.create_dataset(key, data=value)
        elif _is_scalar(value):
            scalars[key] = _plain(value)
        elif isinstance(value, (dict, list, tuple)):
            _write_tree(group.create_group(key), value)
        else:
            raise TypeError(f"cannot checkpoint {key!r} of type {type(value).__name__}")
    group.attrs["scalars"] = json.dumps(scalars)


def _read_tree(group):
    out = json.loads(str(group.attrs.get("scalars", "{}")))
    for key, item in group.items():
        out[key] = _read_tree(item) if hasattr(item, "keys") else item[()]
    if int(group.attrs.get("list", 0)):
        return [out[str(i)] for i in range(int(group.attrs["length"]))]
    return out


# -- the spec: JSON with arrays and meshes on the side -----------------------------------------
def _encode_spec(value, arrays: list):
    from mpfem.mesh.core import TetMesh

    if isinstance(value, np.ndarray):
        arrays.append(value)
        return {"$array": len(arrays) - 1}
    if isinstance(value, TetMesh):
        return {"$tetmesh": [_encode_spec(value.points, arrays)["$array"],
                             _encode_spec(value.tets, arrays)["$array"]]}
    if isinstance(value, dict):
        return {str(k): _encode_spec(v, arrays) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_encode_spec(v, arrays) for v in value]
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, _SCALARS):
        return value
    raise TypeError(f"{type(value).__name__} is not JSON, an array or a mesh")


def _decode_spec(value, side):
    from mpfem.mesh.core import TetMesh

    if isinstance(value, dict):
        if set(value) == {"$array"}:
            return side[str(value["$array"])][()]
        if set(value) == {"$tetmesh"}:
            i, j = value["$tetmesh"]
            return TetMesh(side[str(i)][()], side[str(j)][()])
        return {k: _decode_spec(v, side) for k, v in value.items()}
    if isinstance(value, list):
        return [_decode_spec(v, side) for v in value]
    return value
