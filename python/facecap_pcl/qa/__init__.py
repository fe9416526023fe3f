# SPDX-License-Identifier: MIT
"""A QA page per take: one self-contained HTML file (plotly.js embedded,
opens offline) with the clean's summary, a per-marker timeline of sample
states, the filled gaps worst first with their trajectories, the labeling
decisions and a 3-D playback of the marker mesh.

``write_qa_page(result, path, before=take)`` writes it from a CleanResult;
``source_from_report(json_path)`` rebuilds what it needs from the JSON report
of ``facecap clean --report`` and the two takes it names."""

from __future__ import annotations

import json
import os
from typing import Any, Dict, Optional, Union

import numpy as np

from .. import _core
from ..io import PathLike, read, refuse_existing, write_text_atomic
from ..report import to_dict, versions
from .data import NOT_AVAILABLE, QaSource, SampleState  # noqa: F401
from .page import PageLimits, render_page


def _read_input(report_file: PathLike, report: Dict[str, Any]) -> "_core.Take":
    """The input take, read as the clean read it (its "read" record: the
    read options and the --frames and --markers kept)."""
    how = report.get("read") or {}
    take = read(
        _report_path(report_file, "input", report.get("input")),
        how.get("format"),
        rate=how.get("rate"),
        units=how.get("units"),
        names=how.get("names"),
    )
    if how.get("frames"):
        take = take[slice(*how["frames"])]
    if how.get("markers"):
        take = take.select(how["markers"])
    return take


def source_from_result(
    result: "_core.CleanResult",
    before: "_core.Take",
    options: Optional["_core.CleanOptions"] = None,
    title: str = "take",
) -> QaSource:
    """What a page needs, from a clean in memory and the take it cleaned."""
    return QaSource(
        before=before,
        after=result.take,
        edges=mesh_edges(result.mesh),
        report=to_dict(result.report),
        options=None if options is None else to_dict(options),
        versions=versions(),
        title=title,
    )


def mesh_edges(mesh: "_core.MarkerMesh") -> np.ndarray:
    return np.asarray(mesh.edges, dtype=np.int64).reshape(-1, 2)


def _report_path(report_file: PathLike, key: str, value: Optional[str]) -> str:
    """The file a report names: as written, else beside the report."""
    if not value:
        raise ValueError(
            f"{os.fspath(report_file)}: the report names no {key} file (written by facecap clean --report?)"
        )
    if os.path.exists(value):
        return value
    beside = os.path.join(os.path.dirname(os.path.abspath(os.fspath(report_file))), os.path.basename(value))
    if os.path.exists(beside):
        return beside
    raise _core.IoError(f"{os.fspath(report_file)}: its {key} file '{value}' does not exist (nor beside the report)")


def load_report(report_file: PathLike) -> Dict[str, Any]:
    try:
        with open(report_file, encoding="utf-8") as fh:
            report = json.load(fh)
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise ValueError(f"{os.fspath(report_file)}: not a JSON report of facecap clean --report ({e})") from None
    if not isinstance(report, dict) or "frames" not in report or "markers" not in report:
        raise ValueError(f"{os.fspath(report_file)}: not a facecap clean report (no frames and markers)")
    return report


def source_from_report(
    report_file: PathLike,
    before: Optional["_core.Take"] = None,
    mesh: Optional["_core.MarkerMesh"] = None,
    mesh_file: Optional[PathLike] = None,
) -> QaSource:
    """What a page needs, from a JSON report: the cleaned take it names is
    read back (its flags give the sample states), the input too unless
    `before` is given, and the marker mesh is rebuilt from the cleaned take
    (or loaded from `mesh_file`)."""
    report = load_report(report_file)
    after = read(_report_path(report_file, "output", report.get("output")))
    if before is None:
        before = _read_input(report_file, report)
    if after.num_frames != report["frames"] or after.num_markers != report["markers"]:
        raise ValueError(
            f"{os.fspath(report_file)}: the report is of {report['frames']} frames x {report['markers']} markers "
            f"but its output '{report.get('output')}' has {after.num_frames} x {after.num_markers}"
        )
    if before.num_frames != after.num_frames:
        raise ValueError(
            f"{os.fspath(report_file)}: the input has {before.num_frames} frames, the output {after.num_frames}; "
            "pass the --frames the clean had"
        )
    report = _with_provenance_warning(report, after)
    if mesh is None:
        mesh = (
            _core.MarkerMesh.load(os.fspath(mesh_file), after, None) if mesh_file else _core.MarkerMesh.from_take(after)
        )
    return QaSource(
        before=before,
        after=after,
        edges=mesh_edges(mesh),
        report=report,
        options=report.get("options"),
        versions=report.get("versions") or {},
        title=os.path.basename(os.fspath(report.get("input") or report_file)),
    )


def _with_provenance_warning(report: Dict[str, Any], after: "_core.Take") -> Dict[str, Any]:
    """The report, with a warning when its output was read back without the
    per-sample flags (a TRC file keeps none): the timeline then cannot tell
    filled samples from captured ones."""
    filled = (report.get("fill") or {}).get("filled") or 0
    if filled and not (np.asarray(after.flags) & _core.FILLED).any():
        warning = (
            f"the output '{report.get('output')}' keeps no per-sample flags (TRC keeps none; C3D and CSV do): "
            f"the timeline and gaps below cannot show the {filled} filled samples the report counts"
        )
        report = dict(report, warnings=list(report.get("warnings") or []) + [warning])
    return report


def qa_page_html(source: QaSource, limits: Optional[PageLimits] = None) -> str:
    """The page's HTML text (see write_qa_page)."""
    return render_page(source, limits)


def write_qa_page(
    result: Union["_core.CleanResult", QaSource],
    path: PathLike,
    before: Optional["_core.Take"] = None,
    options: Optional["_core.CleanOptions"] = None,
    title: Optional[str] = None,
    force: bool = False,
    limits: Optional[PageLimits] = None,
) -> None:
    """Write the QA page of a clean to `path`, atomically.

    Parameters
    ----------
    result : CleanResult or QaSource
        A clean (then `before`, the take it cleaned, is needed for the gaps'
        "before" trajectories) or a source from `source_from_report`.
    options : CleanOptions, optional
        The options of the clean, listed on the page.
    force : bool
        Replace an existing file.
    limits : PageLimits, optional
        How much of a long take the page shows (playback frames, timeline
        bins, gap plots, table rows); what was thinned is said on the page.
    """
    if isinstance(result, QaSource):
        source = result
        if title:
            source.title = title
    else:
        if before is None:
            raise ValueError("write_qa_page needs before=, the take the clean started from")
        source = source_from_result(result, before, options, title or "take")
    refuse_existing(path, force)
    write_text_atomic(path, qa_page_html(source, limits))
