# SPDX-License-Identifier: MIT
"""Helpers shared by the generators of docs/ (tools/eval_*.py): which build
was measured, and the command that produced a document."""

from __future__ import annotations

import datetime as _dt
import hashlib
import os
import shlex
import sys

import facecap_pcl as fc
from facecap_pcl.evaluation.report import command_output

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def core_build() -> str:
    """sha256 prefix and mtime of the installed compiled core, to identify the build measured."""
    path = getattr(fc._core, "__file__", None)
    if not path or not os.path.exists(path):
        return "unknown"
    with open(path, "rb") as fh:
        digest = hashlib.sha256(fh.read()).hexdigest()[:12]
    mtime = _dt.datetime.fromtimestamp(os.path.getmtime(path), _dt.timezone.utc).strftime("%Y-%m-%d %H:%M:%S UTC")
    return f"`{os.path.basename(path)}` sha256 {digest}, modified {mtime}"


def command_line() -> str:
    """This process's command line, with the interpreter relative to the repository when inside it."""
    exe = sys.executable
    rel = os.path.relpath(exe, REPO)
    if not rel.startswith(".."):
        exe = rel
    return shlex.join([exe] + sys.argv)


def git_head() -> str:
    """The repository's short HEAD, "unknown" outside a git checkout."""
    return command_output(["git", "-C", REPO, "rev-parse", "--short", "HEAD"]) or "unknown"


def git_dirty() -> bool:
    """Whether tracked files have uncommitted changes."""
    return bool(command_output(["git", "-C", REPO, "status", "--porcelain", "--untracked-files=no"]))
