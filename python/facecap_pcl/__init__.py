# SPDX-License-Identifier: MIT
"""facecap_pcl: noise-robust facial motion-capture cleaning in local coordinates.

The C++ core (``facecap_pcl._core``) holds the take model, the readers and
writers and the cleaning stages; this package re-exports it and adds the
pure-Python parts (CLI, statistics).
"""

from ._core import (  # noqa: F401
    CAPTURED,
    FILLED,
    FILTERED,
    LABELED,
    DenoiseOptions,
    DenoiseReport,
    DenoiseResult,
    FormatError,
    Gap,
    GapFillOptions,
    GapFillReport,
    GapFillResult,
    LocalPredictor,
    MarkerMesh,
    MarkerMeshOptions,
    UnfilledGap,
    fill_gaps,
    local_coordinates,
    IoError,
    Spike,
    butterworth_filtfilt,
    denoise,
    smooth_series,
    Take,
    detect_format,
)
from ._core import (  # noqa: F401
    CleanOptions,
    CleanReport,
    CleanResult,
    LabelAssignment,
    LabelOptions,
    LabelRejection,
    LabelReport,
    LabelResult,
    SwapFix,
    label,
)
from .io import read, write, write_text_atomic  # noqa: F401
from .pipeline import clean  # noqa: F401
from . import simulate  # noqa: F401
from .stats import take_stats  # noqa: F401

__version__ = "0.1.0"

__all__ = [
    "CAPTURED",
    "FILLED",
    "FILTERED",
    "LABELED",
    "DenoiseOptions",
    "DenoiseReport",
    "DenoiseResult",
    "FormatError",
    "Gap",
    "GapFillOptions",
    "GapFillReport",
    "GapFillResult",
    "LocalPredictor",
    "MarkerMesh",
    "MarkerMeshOptions",
    "UnfilledGap",
    "fill_gaps",
    "local_coordinates",
    "IoError",
    "Spike",
    "butterworth_filtfilt",
    "denoise",
    "smooth_series",
    "Take",
    "detect_format",
    "read",
    "CleanOptions",
    "CleanReport",
    "CleanResult",
    "LabelAssignment",
    "LabelOptions",
    "LabelRejection",
    "LabelReport",
    "LabelResult",
    "SwapFix",
    "clean",
    "label",
    "simulate",
    "write",
    "write_text_atomic",
    "take_stats",
]
