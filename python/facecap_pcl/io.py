# SPDX-License-Identifier: MIT
"""Reading and writing takes: C3D (through ezc3d's C++ library), TRC, the
project's CSV layout (or a headerless numeric CSV), and, read only, Vicon
Nexus "Trajectories" CSV, OptiTrack Motive CSV and Qualisys QTM TSV exports.
Text files may be UTF-8 (with or without a BOM), UTF-16 or Windows-1252."""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from pathlib import Path
from typing import Dict, Optional, Sequence, Union

from . import _core

PathLike = Union[str, "os.PathLike[str]"]


def read(
    path: PathLike,
    format: Optional[str] = None,
    *,
    rate: Optional[float] = None,
    units: Optional[str] = None,
    names: Optional[Sequence[str]] = None,
    computed_points: bool = False,
) -> "_core.Take":
    """Read a take.

    Parameters
    ----------
    path : str or os.PathLike
    format : {"c3d", "trc", "csv", "vicon_csv", "optitrack_csv", "qtm_tsv"}, optional
        Default: from the suffix (.tsv is QTM) and, for .csv, the first line
        ("Trajectories": Vicon, "Format Version,...": Motive).
    rate : float, optional
        Frame rate in Hz; replaces (or supplies) the file's.
    units : {"mm", "cm", "m"}, optional
        Replaces (or supplies) the file's units; values are not scaled.
    names : sequence of str, optional
        The marker names of a headerless CSV's columns (x, y, z each), in
        order; default M1..Mn. A file that names its markers refuses them.
    computed_points : bool, default False
        C3D: also keep the points that are model outputs, not markers (the
        angles, forces, moments and powers of Vicon's models, listed by
        POINT:ANGLES, FORCES, MOMENTS and POWERS), as markers under their
        labels. Other formats have none.

    What the C3D reader read past (a duplicated label renamed ``RANK#2``,
    labels beyond POINT:USED, a last frame cut short, analog parameters that
    do not fit, units cut short such as ``mete``, the computed points left
    out) is listed in ``take.warnings``.

    Raises
    ------
    FormatError
        (a ValueError) for a truncated, malformed or inconsistent file; the
        message names the file and where it failed. When read options would
        cure it (a headerless file without rate and units), the error's
        ``options`` lists them ("rate", "units"), ``advice`` says "pass" (or
        "leave out") and ``problem`` is the message without the hint.
    OSError
        When the file cannot be opened or read.
    """
    if rate is not None and not rate > 0:
        raise ValueError(f"rate must be positive, got {rate!r}")
    if isinstance(names, str):
        raise TypeError("names must be a sequence of marker names, not one string")
    return _core._read(
        os.fspath(path), format or "", float(rate or 0.0), units or "", list(names or []), bool(computed_points)
    )


def write(take: "_core.Take", path: PathLike, format: Optional[str] = None) -> None:
    """Write a take atomically (format from the suffix: .c3d, .trc, .csv).

    The file appears complete or not at all. Writing onto the file the take
    was read from is refused with an OSError.
    """
    if not isinstance(take, _core.Take):
        raise TypeError(f"write() needs a facecap_pcl.Take, got {type(take).__name__}")
    _core._write(take, os.fspath(path), format or "")


def _sync_folder(folder: str) -> None:
    """fsync a folder, so that a rename in it survives a power cut (best effort)."""
    try:
        fd = os.open(folder, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


@contextlib.contextmanager
def atomic_output(path: PathLike, mode: str = "wb", make_parents: bool = False):
    """Open a temporary file beside `path` for writing and rename it onto
    `path` when the block ends without an error (deleted otherwise), so the
    file appears complete or not at all.

    The new file gets the usual permissions (0666 less the umask).
    """
    path = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(path))
    if make_parents:
        os.makedirs(folder, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{os.path.basename(path)}.tmp-", dir=folder)
    try:
        with os.fdopen(fd, mode, **({} if "b" in mode else {"encoding": "utf-8"})) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())  # on the disk before the rename: a power cut leaves old or new
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
        _sync_folder(folder)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def write_text_atomic(path: PathLike, text: str, make_parents: bool = False) -> None:
    """Write a text file atomically (see `atomic_output`)."""
    with atomic_output(path, "w", make_parents) as fh:
        fh.write(text)


def _same_file(a: str, b: str) -> bool:
    """True when `a` and `b` are one file: the same path, a hard link or a
    symbolic link to it. A path that does not exist yet is the same as
    another only when both resolve to the same name."""
    try:
        return os.path.samefile(a, b)
    except OSError:
        return os.path.realpath(a) == os.path.realpath(b)


def refuse_existing(path: PathLike, force: bool) -> None:
    """The one refusal of everything that writes a named output: an existing
    file or folder is replaced only with `force`. Raises IoError."""
    if os.path.lexists(path) and not force:
        raise _core.IoError(f"'{os.fspath(path)}' exists; pass force=True to replace it")


def check_folder_writable(key: str, path: PathLike) -> None:
    """The folder that `path` goes into is writable, or can be made (its
    nearest existing ancestor is a writable folder). Raises IoError naming
    `key` (the option that gave the path) and the folder."""
    path = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(path))
    while not os.path.lexists(folder):
        folder = os.path.dirname(folder)
    if not os.path.isdir(folder):
        raise _core.IoError(f"cannot write {key} '{path}': '{folder}' is a file, not a folder")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise _core.IoError(f"cannot write {key} '{path}': the folder '{folder}' is not writable")


def prepare_outputs(
    outputs: Dict[str, Optional[PathLike]], inputs: Dict[str, Optional[PathLike]], force: bool = False
) -> None:
    """Before any work, the files a run will write: none may be one of its
    `inputs` (including through a hard or symbolic link), no two may be one
    file, each goes into a writable folder, and an existing one is replaced
    only with `force`. Both map an option name ("-o", "--report", "input")
    to a path or None (not given). Raises IoError naming the option; when
    all is well, makes the folders the outputs go into, so that the end of
    the work cannot fail on a missing one."""
    outs = [(k, os.fspath(v)) for k, v in outputs.items() if v is not None]
    ins = [(k, os.fspath(v)) for k, v in inputs.items() if v is not None]
    for i, (key, out) in enumerate(outs):
        for what, path in ins:
            if os.path.exists(path) and _same_file(out, path):
                raise _core.IoError(
                    f"refusing to write {key} '{out}': it is the {what} '{path}'; write to a new path instead"
                )
        for key2, out2 in outs[:i]:
            if _same_file(out, out2):
                raise _core.IoError(f"{key2} '{out2}' and {key} '{out}' are the same file; give each its own path")
    for key, out in outs:
        check_folder_writable(key, out)
        if os.path.isdir(out):
            raise _core.IoError(f"cannot write {key} '{out}': it is a folder; give a file name")
        refuse_existing(out, force)
    for _, out in outs:
        os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)


def check_output_folder(out: PathLike, force: bool, command: str, inputs: Sequence[Optional[PathLike]] = ()) -> None:
    """An output folder of `facecap <command>` may be made: it is new, or
    `force` is given and an earlier `facecap <command>` made it (a stamp
    file inside says so), it holds none of the run's `inputs` (replacing
    the folder would delete them), and its parent is writable or can be
    made. Raises IoError otherwise."""
    out = os.fspath(out)
    real = os.path.realpath(out)
    for path in inputs:
        if path is None:
            continue
        inside = os.path.realpath(os.fspath(path))
        if inside == real or inside.startswith(real.rstrip(os.sep) + os.sep):
            raise _core.IoError(
                f"refusing to write the folder '{out}': it holds the input '{os.fspath(path)}', "
                "which replacing it would delete; write to another folder"
            )
    check_folder_writable("the output folder", out)
    refuse_existing(out, force)
    if os.path.exists(out) and not os.path.exists(os.path.join(out, f".facecap-{command}")):
        raise _core.IoError(f"'{out}' exists and was not made by 'facecap {command}'; refusing to replace it")


@contextlib.contextmanager
def atomic_folder(out: PathLike):
    """Yield a temporary folder beside `out` to write into; when the block
    ends without an error it replaces `out` (any earlier one is removed),
    else it is deleted. `out` thus appears complete or not at all."""
    out = os.path.abspath(os.fspath(out))
    parent = os.path.dirname(out)
    os.makedirs(parent, exist_ok=True)
    tmp = tempfile.mkdtemp(prefix=f".{os.path.basename(out)}-", dir=parent)
    try:
        os.chmod(tmp, 0o777 & ~_umask())  # mkdtemp makes it private; the output is an ordinary folder
        yield Path(tmp)
        if os.path.exists(out):
            old = tempfile.mkdtemp(prefix=f".{os.path.basename(out)}-old-", dir=parent)
            os.replace(out, os.path.join(old, "previous"))
            os.replace(tmp, out)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


@contextlib.contextmanager
def new_output_folder(out: PathLike, force: bool, command: str, inputs: Sequence[Optional[PathLike]] = ()):
    """An `atomic_folder` for `facecap <command>`'s output, stamped as its
    own, after `check_output_folder`."""
    check_output_folder(out, force, command, inputs)
    with atomic_folder(out) as tmp:
        (tmp / f".facecap-{command}").write_text(f"made by facecap {command}\n")
        yield tmp


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask
