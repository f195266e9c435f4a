"""report.json: numpy values made plain, written with NaN allowed (a missing figure is NaN)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np


def jsonable(obj: Any) -> Any:
    """A copy of ``obj`` with numpy scalars and arrays turned into plain Python values."""
    if isinstance(obj, dict):
        return {k: jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    return obj


def write_json(path: str | Path, obj: Any) -> None:
    """Write ``obj`` as indented JSON (plus a final newline)."""
    with open(path, "w") as fh:
        json.dump(jsonable(obj), fh, indent=2, allow_nan=True)
        fh.write("\n")
