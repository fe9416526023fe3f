# SPDX-License-Identifier: MIT
"""Which takes a batch cleans, and where each one's outputs go.

Inputs are files, folders (searched recursively) and globs. The outputs
mirror the inputs: a take found in a folder or by a glob keeps its path
below that folder (or below the glob's fixed leading folders); a file named
directly goes to the top of the output folder.
"""

from __future__ import annotations

import glob
import os
from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from typing import Dict, Iterator, List, Sequence, Tuple

# What a folder or a glob picks up: the suffixes that `facecap_pcl.read`
# reads. A file named directly is read whatever its suffix (--format).
READABLE_SUFFIXES = (".c3d", ".trc", ".csv", ".tsv")


@dataclass(frozen=True)
class TakeInput:
    """One take of a batch: its file and its path in the mirrored tree."""

    path: Path  # absolute
    rel: PurePosixPath  # below the output folder, as found below its input


def _is_take_file(path: Path) -> bool:
    return path.is_file() and not path.name.startswith(".") and path.suffix.lower() in READABLE_SUFFIXES


def _inside(path: Path, folder: Path) -> bool:
    return path == folder or folder in path.parents


def _glob_root(pattern: str) -> Path:
    """The leading folders of `pattern` that hold no wildcard."""
    parts = Path(pattern).parts
    fixed = []
    for part in parts[:-1]:
        if glob.has_magic(part):
            break
        fixed.append(part)
    return Path(*fixed) if fixed else Path(".")


def _takes_below(spec: str, root: Path, files: List[Path], what: str) -> Iterator[Tuple[Path, Path]]:
    """The take files among `files` with `root`, or an error naming the input."""
    takes = [f for f in files if _is_take_file(f)]
    if not takes:
        raise FileNotFoundError(f"batch input '{spec}': {what} no take file ({', '.join(READABLE_SUFFIXES)})")
    for f in takes:
        yield f, root


def _found(spec: str) -> Iterator[Tuple[Path, Path]]:
    """(file, the folder its mirrored path is taken below) for one input."""
    if glob.has_magic(spec):
        root = _glob_root(spec)
        files = [Path(f) for f in sorted(glob.glob(spec, recursive=True))]
        yield from _takes_below(spec, root, files, "the glob matches")
    elif os.path.isdir(spec):
        root = Path(spec)
        yield from _takes_below(spec, root, sorted(root.rglob("*")), "the folder holds")
    elif os.path.isfile(spec):
        yield Path(spec), Path(spec).parent
    else:
        raise FileNotFoundError(f"batch input '{spec}': no such file or folder, and not a glob")


def find_takes(specs: Sequence[str], out: Path) -> List[TakeInput]:
    """The takes of `specs` in the order given (a folder's and a glob's in
    name order), each once; none from inside `out` (a batch's own outputs
    are not inputs of the next run). Raises FileNotFoundError for an input
    that finds nothing, ValueError when two takes would share outputs."""
    out = Path(os.path.realpath(out))
    takes: List[TakeInput] = []
    by_rel: Dict[PurePosixPath, Path] = {}
    seen = set()
    for spec in specs:
        for path, root in _found(os.fspath(spec)):
            real = Path(os.path.realpath(path))
            if _inside(real, out) or real in seen:
                continue
            seen.add(real)
            rel = PurePosixPath(Path(os.path.abspath(path)).relative_to(os.path.abspath(root)).as_posix())
            if rel in by_rel:
                raise ValueError(
                    f"batch inputs '{by_rel[rel]}' and '{path}' would both be written to '{rel}' in the output "
                    "folder; give their folders as inputs instead, or clean them in separate batches"
                )
            by_rel[rel] = Path(path)
            takes.append(TakeInput(Path(os.path.abspath(path)), rel))
    return takes
