# SPDX-License-Identifier: MIT
"""Shared fixtures: the repository's data/, the workplace's ../shared data, and the command line."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

import facecap_pcl as fc

ROOT = Path(__file__).resolve().parents[2]
DATA = ROOT / "data"
SHARED = ROOT.parent / "shared" / "data" / "real"


@pytest.fixture(scope="session")
def data_dir() -> Path:
    return DATA


@pytest.fixture(scope="session")
def shared_real() -> Path:
    """../shared/data/real. In CI it must be there (a missing folder fails);
    a user with only the repository gets a skip for these few tests."""
    if not SHARED.is_dir():
        if os.environ.get("CI"):
            pytest.fail(f"CI run without the shared data folder {SHARED}")
        pytest.skip(f"{SHARED} not present (unlicensed files are not shipped in data/)")
    return SHARED


@pytest.fixture(scope="session")
def nose(data_dir):
    """The real AnimFace Nose take (41 markers, 60 Hz, gap-free), in mm."""
    return fc.read(data_dir / "animface" / "NoseMoCap.csv").to_units("mm")


def _run_cli(*args, cwd=None):
    return subprocess.run(
        [sys.executable, "-m", "facecap_pcl.cli", *map(str, args)], capture_output=True, text=True, cwd=cwd
    )


@pytest.fixture(scope="session")
def run_cli():
    """run_cli(*args, cwd=None): `facecap ARGS` in a fresh interpreter, as a CompletedProcess with its text output."""
    return _run_cli
