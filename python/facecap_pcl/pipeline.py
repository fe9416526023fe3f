# SPDX-License-Identifier: MIT
"""The cleaning pipeline as Python sees it."""

from __future__ import annotations

from typing import Callable, Optional

from . import _core


def clean(
    take: "_core.Take",
    mesh: Optional["_core.MarkerMesh"] = None,
    options: Optional["_core.CleanOptions"] = None,
    progress: Optional[Callable[[str, float], None]] = None,
    neutral: Optional["_core.Take"] = None,
) -> "_core.CleanResult":
    """Label fragments, fill gaps and denoise, in that order.

    Parameters
    ----------
    take : Take
    mesh : MarkerMesh, optional
        Default: ``MarkerMesh.from_take(take, options.reference_frame)``: the
        first frame with every marker that can be placed, or the robust pose
        of many frames; markers that cannot be placed are left out
        (``result.report.left_out``).
    options : CleanOptions, optional
        Which stages run (``label``, ``fill``, ``denoise``) and their options.
    progress : callable(stage: str, fraction: float), optional
        Called about every 1% of each stage (from the worker thread, with the
        GIL held); exceptions it raises are reported and ignored.
    neutral : Take, optional
        Another take of the same actor (its neutral or range-of-motion take):
        the reference pose comes from it (``neutral_pose``) instead of from
        ``take``. Not with ``mesh``.

    Returns
    -------
    CleanResult
        ``result.take``: the cleaned take, with LABELED / FILLED / FILTERED
        flags; ``result.mesh``: the marker mesh used; ``result.report``: one
        report for all stages (``result.report.to_json()``).
    """
    options = options if options is not None else _core.CleanOptions()
    if neutral is not None:
        if mesh is not None:
            raise ValueError("pass mesh or neutral, not both: the mesh already holds a reference pose")
        mesh = _core.MarkerMesh.from_pose(_core.neutral_pose(neutral, take, options.mesh_options), options.mesh_options)
    return _core._clean(take, mesh, options, progress)
