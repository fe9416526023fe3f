# SPDX-License-Identifier: MIT
"""The result records' base: a dataclass's JSON fields as a dict, and plain JSON data."""

from __future__ import annotations

import dataclasses
import math
from typing import Any, ClassVar, Dict, Iterator, List, Tuple

import numpy as np

# Field metadata: ``ARRAY`` marks raw numpy data kept for pooling over takes,
# never written to JSON; ``OPTIONAL`` a field that one protocol fills and the
# others leave None, written only when set.
ARRAY = {"array": True}
OPTIONAL = {"optional": True}


class Record:
    """Base of the result dataclasses: :meth:`to_dict` gives the JSON fields in
    their order, and ``rec["key"]`` / ``rec.get("key")`` / ``"key" in rec``
    read them, so scripts written against the plain dicts keep working."""

    # Class constants written before the fields (a result's task and protocol).
    LEADING: ClassVar[Tuple[str, ...]] = ()

    def items(self) -> Iterator[Tuple[str, Any]]:
        """(name, value) of the JSON fields, in order, values as they are."""
        for k in self.LEADING:
            yield k, getattr(self, k)
        for f in dataclasses.fields(self):
            if f.metadata.get("array"):
                continue
            value = getattr(self, f.name)
            if value is None and f.metadata.get("optional"):
                continue
            yield f.name, value

    def keys(self) -> List[str]:
        return [k for k, _ in self.items()]

    def to_dict(self) -> Dict[str, Any]:
        """The JSON fields as a dict; nested records become dicts too (the raw arrays are left out)."""
        return {k: _plain(v) for k, v in self.items()}

    def __getitem__(self, key: str) -> Any:
        for k, v in self.items():
            if k == key:
                return v
        raise KeyError(key)

    def __contains__(self, key: object) -> bool:
        return any(k == key for k, _ in self.items())

    def get(self, key: str, default: Any = None) -> Any:
        try:
            return self[key]
        except KeyError:
            return default


def _plain(value: Any) -> Any:
    if isinstance(value, Record):
        return value.to_dict()
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_plain(v) for v in value]
    return value


def to_jsonable(obj: Any) -> Any:
    """Plain JSON data: NaN/inf -> None, numpy -> Python, records -> their
    :meth:`Record.to_dict`, dict keys starting with '_' dropped."""
    if obj is None or isinstance(obj, (bool, str)):
        return obj
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        v = float(obj)
        return v if math.isfinite(v) else None
    if isinstance(obj, np.ndarray):
        return [to_jsonable(v) for v in obj.tolist()]
    if isinstance(obj, Record):
        return to_jsonable(obj.to_dict())
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items() if not str(k).startswith("_")}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    return str(obj)


def short_error(e: BaseException) -> str:
    """An exception as one line of at most 300 characters, for a table cell."""
    text = f"{type(e).__name__}: {e}".strip()
    return text if len(text) <= 300 else text[:297] + "..."
