"""Shared helpers of the benchmark scripts: print figures, write ``results/<name>.json``."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "results"


def report(name: str, data: dict, as_json: bool = False) -> Path:
    """Print ``data`` (aligned text, or JSON with ``as_json``) and write it to results/name.json."""
    data = dict(data)
    data.setdefault("loadavg", list(os.getloadavg()))
    RESULTS.mkdir(exist_ok=True)
    path = RESULTS / f"{name}.json"
    path.write_text(json.dumps(data, indent=1, default=float))
    if as_json:
        print(json.dumps(data, indent=1, default=float))
    else:
        _print(data)
        print(f"written {path}", file=sys.stderr)
    return path


def _print(d, indent=""):
    for k, v in d.items():
        if isinstance(v, dict):
            print(f"{indent}{k}:")
            _print(v, indent + "  ")
        elif isinstance(v, float):
            print(f"{indent}{k:44s} {v:.4g}")
        elif isinstance(v, list) and v and isinstance(v[0], float):
            print(f"{indent}{k:44s} " + " ".join(f"{x:.4g}" for x in v))
        else:
            print(f"{indent}{k:44s} {v}")
