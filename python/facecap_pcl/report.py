# SPDX-License-Identifier: MIT
"""Turning the C++ report structs into plain dicts and JSON."""

from __future__ import annotations

import functools
import json
import math
from typing import Any

import numpy as np


def to_dict(obj: Any) -> Any:
    """Recursively convert a report (pybind11 struct, list, number) to plain data.

    NaN becomes None so that the result is valid JSON.
    """
    if obj is None or isinstance(obj, (bool, int, str)):
        return obj
    if hasattr(type(obj), "__members__") and hasattr(obj, "name"):  # a bound enum: its name
        return obj.name
    if isinstance(obj, float):
        return None if math.isnan(obj) else obj
    if isinstance(obj, np.generic):
        return to_dict(obj.item())
    if isinstance(obj, np.ndarray):
        return [to_dict(v) for v in obj.tolist()]
    if isinstance(obj, dict):
        return {str(k): to_dict(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_dict(v) for v in obj]
    return {name: to_dict(getattr(obj, name)) for name in _property_names(type(obj))}


@functools.lru_cache(maxsize=None)
def _property_names(cls: type) -> tuple:
    """The public properties of a bound struct, found once per type: a long
    take's report holds a hundred thousand spikes of one type."""
    names = []
    for name in dir(cls):
        if name.startswith("_"):
            continue
        attr = getattr(cls, name)
        if isinstance(attr, property) or type(attr).__name__ == "property":
            names.append(name)
    return tuple(names)


def to_json(obj: Any, **kwargs) -> str:
    """JSON text of a report (see to_dict)."""
    kwargs.setdefault("indent", 2)
    return json.dumps(to_dict(obj), **kwargs)


def versions() -> dict:
    """The versions a report or a QA page records: the package and its core."""
    from . import __version__, _core

    return {"facecap_pcl": __version__, "_core": _core.__version__}


def clean_report(result, options, input, output, read_record: dict) -> dict:
    """The JSON report of a clean, as `facecap clean --report` and `facecap
    batch` write it: the stages' report, the takes, how the input was read,
    the options and the versions (what `facecap report` needs)."""
    report = to_dict(result.report)
    report["input"] = str(input)
    report["output"] = str(output)
    report["read"] = read_record
    report["options"] = to_dict(options)
    report["versions"] = versions()
    return report
