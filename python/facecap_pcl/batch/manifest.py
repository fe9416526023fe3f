# SPDX-License-Identifier: MIT
"""The batch manifest, OUT/manifest.jsonl: one JSON line per take cleaned.

Only the client writes it (one writer). Each line goes out in a single
os.write on an O_APPEND descriptor, then fsync, so a line is on the disk
whole or, after a crash mid-write, torn at the end of the file; reading
skips such a torn line and the next append starts on a new line.
"""

from __future__ import annotations

import enum
import hashlib
import json
import os
from typing import Dict, Iterator, List, Tuple

MANIFEST_NAME = "manifest.jsonl"


class Status(enum.Enum):
    """What became of a take."""

    DONE = "done"
    FAILED = "failed"


def file_sha256(path: str) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _lines(path: str) -> Iterator[Tuple[int, bytes]]:
    with open(path, "rb") as fh:
        for number, line in enumerate(fh, 1):
            yield number, line


def read_records(path: str) -> Tuple[List[dict], int]:
    """(the records of the manifest at `path` in order, how many lines were
    skipped as torn). A missing manifest has none."""
    if not os.path.exists(path):
        return [], 0
    records, torn = [], 0
    for _, line in _lines(path):
        try:
            record = json.loads(line)
        except ValueError:
            torn += 1  # a line cut short by a crash mid-append
            continue
        if isinstance(record, dict) and "take" in record and "status" in record:
            records.append(record)
        else:
            torn += 1
    return records, torn


def latest_by_take(records: List[dict]) -> Dict[str, dict]:
    """The last record of each take (its path in the output tree)."""
    return {r["take"]: r for r in records}


class ManifestWriter:
    """Appends records to the manifest, each whole or not at all."""

    def __init__(self, path: str):
        self.path = path
        self.fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o666)
        self._end_torn_line()

    def _end_torn_line(self) -> None:
        """After a crash mid-append the file ends inside a line; end it, so
        the next record is a line of its own (the torn one is skipped)."""
        size = os.fstat(self.fd).st_size
        if size == 0:
            return
        with open(self.path, "rb") as fh:
            fh.seek(size - 1)
            if fh.read(1) != b"\n":
                os.write(self.fd, b"\n")

    def append(self, record: dict) -> None:
        line = (json.dumps(record, sort_keys=True) + "\n").encode("utf-8")
        written = os.write(self.fd, line)  # one write on O_APPEND: never interleaved
        if written != len(line):
            raise OSError(f"{self.path}: wrote {written} of a record's {len(line)} bytes (disk full?)")
        os.fsync(self.fd)

    def close(self) -> None:
        os.close(self.fd)

    def __enter__(self) -> "ManifestWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
