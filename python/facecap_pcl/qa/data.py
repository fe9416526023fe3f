# SPDX-License-Identifier: MIT
"""What a QA page shows, as plain arrays and rows: the per-sample states of
the timeline, the filled gaps with their errors, the labeling decisions and
the thinned playback. Built the same way from a CleanResult in memory and
from a JSON report with the takes it names, so both pages are one page."""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field
from typing import Any, Dict, List, Optional, Sequence

import numpy as np

from .. import _core


class SampleState(enum.IntEnum):
    """A sample's state on the timeline, in the order a bin of several frames
    shows them: the largest value in the bin wins, so a bin shows the worst."""

    CAPTURED = 0
    FILTERED = 1
    LABELED = 2
    FILLED = 3
    SPIKE = 4
    MISSING = 5


STATE_LABELS = {
    SampleState.CAPTURED: "captured",
    SampleState.FILTERED: "captured, filtered",
    SampleState.LABELED: "labeled (joined fragment)",
    SampleState.FILLED: "filled",
    SampleState.SPIKE: "spike (refilled)",
    SampleState.MISSING: "still missing",
}

NOT_AVAILABLE = "n/a"


@dataclass
class QaSource:
    """Everything a page is made from: the take before and after the clean,
    the marker mesh's edges, the report as plain data (`report.to_dict`, or
    the JSON file), and the options and versions when known."""

    before: "_core.Take"
    after: "_core.Take"
    edges: np.ndarray  # (edges, 2) marker indices of `after`
    report: Dict[str, Any]
    options: Optional[Dict[str, Any]] = None
    versions: Dict[str, str] = field(default_factory=dict)
    title: str = "take"


@dataclass
class GapRow:
    """One filled gap: where it is and how far off its fill is expected to be."""

    marker: str
    marker_index: int
    first: int
    length: int
    expected_error: Optional[float]  # None: the report does not say
    error_bound90: Optional[float]
    estimators: str


def sample_states(source: QaSource) -> np.ndarray:
    """(frames, markers) SampleState of every sample of the cleaned take."""
    after = source.after
    flags = np.asarray(after.flags)
    present = np.isfinite(np.asarray(after.positions)).all(axis=2)
    states = np.full(flags.shape, int(SampleState.CAPTURED), dtype=np.uint8)
    states[(flags & _core.FILTERED) != 0] = SampleState.FILTERED
    states[(flags & _core.LABELED) != 0] = SampleState.LABELED
    states[(flags & _core.FILLED) != 0] = SampleState.FILLED
    for frame, marker in spike_samples(source):
        states[frame, marker] = SampleState.SPIKE
    states[~present] = SampleState.MISSING
    return states


def marker_index(take: "_core.Take", marker: Any) -> int:
    """A report names a marker, or gives its index; either way its column."""
    if isinstance(marker, (int, np.integer)):
        return int(marker)
    try:
        return take.names.index(marker)
    except ValueError:
        raise ValueError(f"the report names marker {marker!r}, which the cleaned take does not have") from None


def spike_samples(source: QaSource) -> List[tuple]:
    """(frame, marker column) of each refilled spike."""
    spikes = (source.report.get("denoise") or {}).get("spikes") or []
    return [(int(s["frame"]), marker_index(source.after, s["marker"])) for s in spikes if s.get("refilled", True)]


# A column of the timeline shows the worst state that holds at least this
# share of its frames: on an hour of take a column spans hundreds of frames,
# and the odd refilled spike in nearly every one would paint them all.
# A still-missing sample is shown however few.
BIN_MIN_SHARE = 0.01


def binned_states(states: np.ndarray, max_bins: int, min_share: float = BIN_MIN_SHARE) -> tuple:
    """The worst state of each bin of frames that holds at least `min_share`
    of the bin's frames (still missing: any), as (markers, bins) codes, and
    the bins' edges (first frames, then the end), so that an hour of take
    fits a screen."""
    frames = states.shape[0]
    bins = max(1, min(frames, max_bins))
    edges = np.linspace(0, frames, bins + 1).astype(np.int64)
    starts = edges[:-1]
    need = np.maximum(1, np.ceil(min_share * np.diff(edges))).astype(np.int64)[:, None]
    worst = np.full((bins, states.shape[1]), int(SampleState.CAPTURED), dtype=np.uint8)
    for s in SampleState:
        count = np.add.reduceat((states == s).astype(np.int32), starts, axis=0)
        enough = count >= (1 if s == SampleState.MISSING else need)
        worst[enough] = s  # later states are worse and overwrite
    return worst.T, edges


def filled_runs(states: np.ndarray) -> List[tuple]:
    """(marker, first, length) of every run of filled samples (gaps whose
    report lists none: an older report, or a fill without them)."""
    runs = []
    filled = states == SampleState.FILLED
    for m in range(filled.shape[1]):
        column = np.concatenate([[False], filled[:, m], [False]]).astype(np.int8)
        change = np.flatnonzero(np.diff(column))
        for first, end in zip(change[::2], change[1::2]):
            runs.append((m, int(first), int(end - first)))
    return runs


def _optional_float(value: Any) -> Optional[float]:
    if value is None:
        return None
    value = float(value)
    return None if math.isnan(value) else value


def captured_trajectory(source: QaSource, name: str) -> Optional[np.ndarray]:
    """(frames, 3) of marker `name` as captured: its column of the input and
    the fragments the labeling joined to it (before any fill or filtering);
    None when the input has no such marker."""
    before = source.before
    if name not in before.names:
        return None
    track = np.array(np.asarray(before.positions)[:, before.names.index(name)], dtype=np.float64)
    fragments = {f: k for k, f in enumerate(before.unlabeled_names)}
    for a in (source.report.get("label") or {}).get("assignments") or []:
        k = fragments.get(a["fragment"])
        if a["marker"] == name and k is not None:
            first, xyz = before.fragment(k)
            present = np.isfinite(xyz).all(axis=1)
            rows = first + np.flatnonzero(present)
            track[rows] = xyz[present]
    return track


def gap_rows(source: QaSource, states: np.ndarray) -> List[GapRow]:
    """The filled gaps, worst first: by expected error when the report has
    it (report.fill.gaps), else by length."""
    names = source.after.names
    listed = (source.report.get("fill") or {}).get("gaps")
    if listed is not None:
        rows = []
        for g in listed:
            m = marker_index(source.after, g["marker"])
            rows.append(
                GapRow(
                    names[m],
                    m,
                    int(g["first"]),
                    int(g["length"]),
                    _optional_float(g.get("expected_error")),
                    _optional_float(g.get("error_bound90")),
                    _estimators_text(g.get("estimators"), g.get("weights")),
                )
            )
        return sorted(rows, key=lambda r: (-(r.expected_error or 0.0), -r.length))
    rows = [GapRow(names[m], m, first, length, None, None, "") for m, first, length in filled_runs(states)]
    return sorted(rows, key=lambda r: -r.length)


def _estimators_text(estimators: Any, weights: Any) -> str:
    if not estimators:
        return ""
    if weights and len(weights) == len(estimators):
        return ", ".join(f"{e} {w:.2f}" for e, w in zip(estimators, weights))
    return ", ".join(str(e) for e in estimators)


def expected_error_summary(rows: Sequence[GapRow]) -> Optional[Dict[str, float]]:
    """The RMS expected error over all filled samples (each gap weighted by
    its length) and the largest 90% bound; None when the report has none."""
    known = [r for r in rows if r.expected_error is not None]
    if not known or len(known) < len(rows):
        return None
    samples = sum(r.length for r in known)
    rms = math.sqrt(sum(r.length * r.expected_error**2 for r in known) / max(samples, 1))
    bounds = [r.error_bound90 for r in known if r.error_bound90 is not None]
    return {"rms": rms, "worst_bound90": max(bounds) if bounds else float("nan")}


def state_counts(states: np.ndarray) -> Dict[str, int]:
    counts = np.bincount(states.ravel(), minlength=len(SampleState))
    return {STATE_LABELS[s]: int(counts[s]) for s in SampleState}


def worst_markers(source: QaSource, states: np.ndarray, rows: Sequence[GapRow], count: int = 8) -> List[dict]:
    """The markers with the most samples not as captured (filled, spikes,
    still missing), with their largest gap error when known."""
    names = source.after.names
    per_state = np.stack([(states == s).sum(axis=0) for s in SampleState], axis=1)
    touched = per_state[:, SampleState.FILLED] + per_state[:, SampleState.SPIKE] + per_state[:, SampleState.MISSING]
    largest = (source.report.get("denoise") or {}).get("largest_correction")
    worst_gap: Dict[int, float] = {}
    for r in rows:
        if r.expected_error is not None:
            worst_gap[r.marker_index] = max(worst_gap.get(r.marker_index, 0.0), r.expected_error)
    out = []
    for m in np.argsort(-touched, kind="stable")[:count]:
        if touched[m] == 0:
            break
        out.append(
            {
                "name": names[m],
                "filled": int(per_state[m, SampleState.FILLED]),
                "spikes": int(per_state[m, SampleState.SPIKE]),
                "missing": int(per_state[m, SampleState.MISSING]),
                "worst_gap_error": worst_gap.get(int(m)),
                "largest_correction": _optional_float(largest[m]) if largest and m < len(largest) else None,
                "has_largest_correction": largest is not None,
            }
        )
    return out


@dataclass
class Playback:
    """The frames the 3-D playback shows: every `step`-th frame of the take,
    positions rounded to what the eye can tell apart."""

    frames: np.ndarray  # frame indices shown
    positions: np.ndarray  # (shown, markers, 3) float32
    filled: np.ndarray  # (shown, markers) bool: filled or refilled spike
    step: int
    total_frames: int


def playback_frames(source: QaSource, states: np.ndarray, max_frames: int) -> Playback:
    """Every k-th frame, k the smallest that keeps at most `max_frames`."""
    total = source.after.num_frames
    step = max(1, math.ceil(total / max(max_frames, 1)))
    frames = np.arange(0, total, step)
    positions = np.asarray(source.after.positions)[frames].astype(np.float32)
    filled = np.isin(states[frames], (SampleState.FILLED, SampleState.SPIKE))
    return Playback(frames, positions, filled, step, total)
