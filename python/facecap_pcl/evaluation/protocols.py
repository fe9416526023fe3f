# SPDX-License-Identifier: MIT
"""The protocols: damage a clean take, run the methods, score them (gap filling, labeling, denoising).

Every function takes a clean take (any units; errors are always in mm),
damages a copy the way a protocol says, runs the methods on it and compares
the result with the original. Each returns a result dataclass: its
``to_dict()`` is the JSON data, its array fields (``errors``, ``sample_bin``,
``positions``, ...) the raw numpy data for pooling over takes.

``fill_paper(take, methods, markers=("Chin_L2", "Chin_R2"))``
    Park (2010) Table 1: two markers deleted over frames 200..700 (inclusive).
``fill_random(take, methods, seed)``
    ``events`` random occlusions (default 40 per take), each of 1-4 markers
    chosen at random among all markers (boundary and interior alike) with one
    start frame and one length drawn log-uniformly in 0.1-5 s. No gap touches
    the first or the last frame (every method gets both gap ends). Events may
    overlap in time (that is how several markers go missing at once), but two
    gaps of the same marker stay at least ``separation_s`` (1 s) apart, so
    every gap has the length its event drew; an event that breaks that rule
    is drawn again. On a take with gaps of its own, only the samples it
    captured are deleted, and a cut run that meets one of its gaps is left
    out (it would join it: every scored gap has captured samples at both ends).
``fill_confidence(take, seeds)``
    The random protocol's gaps (one cut per seed), filled by the default
    fill; per gap the expected RMS error and the 90 % bound the fill reports
    (``GapFillReport.gaps``) against the actual RMS error, their Spearman
    rank correlation and the share of gaps whose error is under the bound.
``label_eval(take, seed)``
    Two neighbouring markers (a mesh edge) swapped for 1 s early in the take
    with ``simulate.swap``, then ``simulate.fragment``; ``fc.label`` against a
    naive "last known position" labeler.
``denoise_eval(take, seed)``
    ``simulate.add_noise`` (1 mm, 0.5 % spikes of 10 mm); ours, the paper's
    filter, global low-passes (zero-phase and causal) and a global mean.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, Callable, ClassVar, Dict, List, Optional, Sequence, Tuple, Union

import numpy as np

from .. import _core, simulate
from .metrics import (
    GAP_BINS_S,
    MAX_LAG_S,
    bin_label,
    edge_distortion,
    error_stats,
    gap_bin,
    gap_runs,
    rms_error,
    sample_errors,
    score_labeling,
    velocity_lag,
)
from .peers import causal_butterworth, expand_methods, global_mean_filter, naive_label, run_fill
from .records import ARRAY, OPTIONAL, Record, short_error

PAPER_MARKERS = ("Chin_L2", "Chin_R2")
PAPER_FIRST, PAPER_LAST = 200, 700

RANDOM_EVENTS = 40
RANDOM_LENGTH_S = (0.1, 5.0)
RANDOM_MARKERS = (1, 4)
RANDOM_SEPARATION_S = 1.0

NOISE = dict(sigma_mm=1.0, spike_fraction=0.005, spike_mm=10.0)
LABEL_THRESHOLD_RATIO = 0.5
SWAP_S = 1.0

TASKS = ("fill", "label", "denoise")
PROTOCOLS = ("paper", "random")


# --------------------------------------------------------------------------- results


@dataclass
class MethodScore(Record):
    """One fill method scored by a fill protocol (errors in mm); the score fields are set only when it ran."""

    method: str
    kind: str
    status: str
    message: str
    time_s: float
    stats: Optional[Dict[str, Any]] = field(default=None, metadata=OPTIONAL)
    per_marker: Optional[Dict[str, Dict[str, Any]]] = field(default=None, metadata=OPTIONAL)  # paper
    error_over_frames: Optional[List[Optional[float]]] = field(default=None, metadata=OPTIONAL)  # paper
    bins: Optional[Dict[str, Dict[str, Any]]] = field(default=None, metadata=OPTIONAL)  # random
    boundary: Optional[Dict[str, Any]] = field(default=None, metadata=OPTIONAL)  # random
    interior: Optional[Dict[str, Any]] = field(default=None, metadata=OPTIONAL)  # random
    per_gap_mean: Optional[List[Optional[float]]] = field(default=None, metadata=OPTIONAL)  # random
    errors: Optional[np.ndarray] = field(default=None, metadata=ARRAY)  # per scored sample


@dataclass
class PaperFillEvaluation(Record):
    """The paper protocol on one take: the cut and each method's score."""

    LEADING = ("task", "protocol")
    task: ClassVar[str] = "fill"
    protocol: ClassVar[str] = "paper"
    markers: List[str]
    first: int
    last: int
    clipped: bool
    asked_frames: List[int]
    frames: int
    rate: float
    deleted_samples: int
    take_frames: int
    methods: List[MethodScore]


@dataclass
class RandomFillEvaluation(Record):
    """The random protocol on one take and seed: the events, the gaps and each method's score."""

    LEADING = ("task", "protocol")
    task: ClassVar[str] = "fill"
    protocol: ClassVar[str] = "random"
    seed: int
    events: List[Dict[str, Any]]
    n_events: int
    rate: float
    take_frames: int
    gaps: List[Dict[str, Any]]
    deleted_samples: int
    max_simultaneous: int
    mean_simultaneous: float
    bins: List[str]
    boundary_markers: List[str]
    rules: Dict[str, Any]
    sample_bin: np.ndarray = field(metadata=ARRAY)  # gap-length bin per scored sample, -1 outside the bins
    sample_boundary: np.ndarray = field(metadata=ARRAY)  # per scored sample: its marker is on the boundary
    methods: List[MethodScore]


@dataclass
class LabelEvaluation(Record):
    """The labeling protocol on one take and seed: the swap, each labeler's score and every fragment."""

    LEADING = ("task",)
    task: ClassVar[str] = "label"
    seed: int
    swap: Optional[Dict[str, Any]]
    threshold_mm: float
    rate: float
    take_frames: int
    labelers: Dict[str, Dict[str, Any]] = field(default_factory=dict)
    fragments: List[Dict[str, Any]] = field(default_factory=list)


@dataclass
class DenoiseVariant(Record):
    """One denoising variant scored against the clean take (mm, frames, ms)."""

    variant: str
    description: str
    status: str = "ok"
    message: str = ""
    rms_mm: float = float("nan")
    edge_distortion_mm: float = float("nan")
    time_s: float = float("nan")
    lag_frames: Optional[int] = None
    lag_frames_fine: float = float("nan")
    lag_ms: float = float("nan")
    peak_corr: float = float("nan")
    positions: Optional[np.ndarray] = field(default=None, metadata=ARRAY)

    def items(self):
        if self.status == "ok":
            yield from super().items()
            return
        # a variant that failed has no scores
        for k in ("variant", "description", "status", "message", "time_s"):
            yield k, getattr(self, k)


@dataclass
class DenoiseEvaluation(Record):
    """The denoising protocol on one take: the noise, our filter's settings and each variant's score."""

    LEADING = ("task",)
    task: ClassVar[str] = "denoise"
    seed: int
    noise: Dict[str, float]
    cutoff_hz: float
    half_width_frames: int
    butterworth_order: int
    rate: float
    take_frames: int
    variants: List[DenoiseVariant]
    lag_curves: Dict[str, Dict[str, List[float]]]
    clean: np.ndarray = field(metadata=ARRAY)
    noisy: np.ndarray = field(metadata=ARRAY)


@dataclass
class FillConfidenceEvaluation(Record):
    """The default fill's reported confidence on held-out random gaps of one
    take (errors in mm): per gap its expected RMS error, its 90 % bound and
    its actual RMS error; their Spearman rank correlation and the share of
    gaps whose actual error is under the bound."""

    LEADING = ("task", "protocol")
    task: ClassVar[str] = "fill"
    protocol: ClassVar[str] = "confidence"
    seeds: List[int]
    rate: float
    gaps: int
    unmatched: int  # cut gaps without a FilledGap, a filled sample or an expected error (not scored)
    spearman: float
    coverage: float  # share of gaps with actual <= bound
    median_ratio: float  # median of actual / expected
    expected: np.ndarray = field(metadata=ARRAY)
    bound: np.ndarray = field(metadata=ARRAY)
    actual: np.ndarray = field(metadata=ARRAY)
    length_s: np.ndarray = field(metadata=ARRAY)


ProtocolResult = Union[PaperFillEvaluation, RandomFillEvaluation, LabelEvaluation, DenoiseEvaluation]


# --------------------------------------------------------------------------- helpers


def _mm(take: "_core.Take") -> "_core.Take":
    return take if take.units == "mm" else take.to_units("mm")


def _mesh_for(take_mm: "_core.Take", mesh: Optional["_core.MarkerMesh"]) -> "_core.MarkerMesh":
    return mesh if mesh is not None else _core.MarkerMesh.from_take(take_mm)


def _unscored(run) -> MethodScore:
    return MethodScore(method=run.method, kind=run.kind, status=run.status, message=run.message, time_s=run.time_s)


def _finite_or_none(values) -> List[Optional[float]]:
    return [None if not np.isfinite(v) else float(v) for v in values]


# --------------------------------------------------------------------------- fill: paper protocol


def _paper_frames(mm: "_core.Take", first: int, last: int) -> int:
    """The gap's last frame: a take shorter than the protocol ends the gap one frame before the take does."""
    clipped_last = min(int(last), mm.num_frames - 2)
    if not (0 < first <= clipped_last):
        raise ValueError(
            f"frames {first}..{last} do not fit in this take ({mm.num_frames} frames): the gap "
            "must start after frame 0 and end before the last frame"
        )
    return clipped_last


def _score_paper(run, est, truth, idx, markers, first, last, present) -> MethodScore:
    rec = _unscored(run)
    if run.status != "ok":
        return rec
    err = sample_errors(est[first : last + 1][:, idx], truth[first : last + 1][:, idx])
    err = np.where(present, err, np.nan)
    scored = err[present]
    rec.stats = error_stats(scored)
    rec.per_marker = {n: error_stats(err[:, k][present[:, k]]) for k, n in enumerate(markers)}
    with np.errstate(invalid="ignore"):
        over = np.nanmean(np.where(np.isfinite(err), err, np.nan), axis=1) if err.size else err
    rec.error_over_frames = _finite_or_none(over)
    rec.errors = scored
    return rec


def fill_paper(
    take: "_core.Take",
    methods: Optional[Sequence[str]] = None,
    markers: Sequence[str] = PAPER_MARKERS,
    first: int = PAPER_FIRST,
    last: int = PAPER_LAST,
    mesh: Optional["_core.MarkerMesh"] = None,
) -> PaperFillEvaluation:
    """Park (2010) Table 1 protocol: ``markers`` deleted over frames
    first..last (inclusive, frame indices from 0) with ``simulate.cut_gaps``,
    filled by each method; error statistics over the deleted samples in mm."""
    mm = _mm(take)
    mesh = _mesh_for(mm, mesh)
    markers = list(markers)
    if len(set(markers)) != len(markers) or not markers:
        raise ValueError(f"markers must be distinct names, got {markers}")
    idx = [mm.marker_index(n) for n in markers]
    asked = (int(first), int(last))
    last = _paper_frames(mm, int(first), int(last))
    cut = simulate.cut_gaps(mm, markers, first, last)
    truth = np.array(mm.positions, dtype=float)
    present = np.isfinite(truth[first : last + 1][:, idx]).all(axis=2)
    rows = []
    for method in expand_methods(methods):
        run = run_fill(method, cut, mesh)
        rows.append(_score_paper(run, run.positions, truth, idx, markers, first, last, present))
    return PaperFillEvaluation(
        markers=markers,
        first=int(first),
        last=int(last),
        clipped=asked != (int(first), int(last)),
        asked_frames=list(asked),
        frames=int(last - first + 1),
        rate=float(mm.rate),
        deleted_samples=int(present.sum()),
        take_frames=int(mm.num_frames),
        methods=rows,
    )


# --------------------------------------------------------------------------- fill: random protocol


def random_gaps(
    take: "_core.Take",
    rng: np.random.Generator,
    events: int = RANDOM_EVENTS,
    length_s: Tuple[float, float] = RANDOM_LENGTH_S,
    markers_per_event: Tuple[int, int] = RANDOM_MARKERS,
    separation_s: float = RANDOM_SEPARATION_S,
    max_tries: int = 200,
) -> Tuple[np.ndarray, List[Dict[str, Any]]]:
    """The random occlusion mask (frames, markers) and its events; see the
    module docstring for the rules."""
    n, nm = take.num_frames, take.num_markers
    rate = float(take.rate)
    sep = int(round(separation_s * rate))
    lo, hi = math.log(length_s[0]), math.log(length_s[1])
    mask = np.zeros((n, nm), dtype=bool)
    out: List[Dict[str, Any]] = []
    k_lo, k_hi = markers_per_event
    k_hi = min(k_hi, nm)
    for _ in range(events):
        for _try in range(max_tries):
            k = int(rng.integers(k_lo, k_hi + 1))
            length = max(1, int(round(math.exp(rng.uniform(lo, hi)) * rate)))
            if length > n - 2:
                continue
            start = int(rng.integers(1, n - length))  # frames start..start+length-1 within 1..n-2
            ms = rng.choice(nm, size=k, replace=False)
            a, b = max(0, start - sep), min(n, start + length + sep)
            if mask[a:b][:, ms].any():
                continue
            mask[start : start + length, ms] = True
            out.append(
                dict(
                    first=start,
                    last=start + length - 1,
                    length_s=length / rate,
                    markers=[take.names[int(m)] for m in ms],
                )
            )
            break
    return mask, out


def _bounded_by_captured(mask: np.ndarray, captured: np.ndarray) -> np.ndarray:
    """`mask` without the runs that are not bounded by captured samples on both
    sides: on a take with gaps of its own, a cut that meets one would join it
    (an edge gap, or a longer gap than drawn), and the protocol gives every
    method both ends of every gap it scores."""
    out = mask.copy()
    n = mask.shape[0]
    for m in range(mask.shape[1]):
        for a, b in gap_runs(mask[:, m]):
            if a == 0 or b + 1 >= n or not (captured[a - 1, m] and captured[b + 1, m]):
                out[a : b + 1, m] = False
    return out


def _random_mask(mm: "_core.Take", seed: int, events: int, gap_options) -> Tuple[np.ndarray, List[Dict[str, Any]]]:
    """The deletion mask (only captured samples, every run bounded by captured ones) and the events drawn."""
    rng = np.random.default_rng(seed)
    mask, evs = random_gaps(mm, rng, events=events, **gap_options)
    captured = np.isfinite(np.array(mm.positions, dtype=float)).all(axis=2)
    return _bounded_by_captured(mask & captured, captured), evs


def _label_gaps(mm: "_core.Take", mask: np.ndarray, boundary: np.ndarray):
    """The gaps of the mask, and per sample its gap-length bin (-1 outside the bins) and its gap's index."""
    rate = float(mm.rate)
    gaps = []
    sample_bin = np.full(mask.shape, -1, dtype=int)
    sample_gap = np.full(mask.shape, -1, dtype=int)
    for m in range(mm.num_markers):
        for a, b in gap_runs(mask[:, m]):
            ls = (b - a + 1) / rate
            bi = gap_bin(ls)
            sample_bin[a : b + 1, m] = -1 if bi is None else bi
            sample_gap[a : b + 1, m] = len(gaps)
            gaps.append(dict(marker=mm.names[m], first=a, last=b, length_s=ls, bin=bi, boundary=bool(boundary[m])))
    return gaps, sample_bin, sample_gap


def _score_random(run, truth, sel, s_bin, s_gap, s_bnd, n_gaps: int) -> MethodScore:
    rec = _unscored(run)
    if run.status != "ok":
        return rec
    err = sample_errors(run.positions, truth)[sel]
    rec.stats = error_stats(err)
    rec.bins = {bin_label(b): error_stats(err[s_bin == i]) for i, b in enumerate(GAP_BINS_S)}
    rec.boundary = error_stats(err[s_bnd])
    rec.interior = error_stats(err[~s_bnd])
    per_gap = np.full(n_gaps, np.nan)
    for g in range(n_gaps):
        e = err[s_gap == g]
        e = e[np.isfinite(e)]
        if e.size:
            per_gap[g] = e.mean()
    rec.per_gap_mean = _finite_or_none(per_gap)
    rec.errors = err
    return rec


def _random_rules(events: int, gap_options) -> Dict[str, Any]:
    return dict(
        events=events,
        length_s=list(gap_options.get("length_s", RANDOM_LENGTH_S)),
        length_distribution="log-uniform",
        markers_per_event=list(gap_options.get("markers_per_event", RANDOM_MARKERS)),
        separation_s=gap_options.get("separation_s", RANDOM_SEPARATION_S),
        first_and_last_frame_kept=True,
    )


def fill_random(
    take: "_core.Take",
    methods: Optional[Sequence[str]] = None,
    seed: int = 0,
    events: int = RANDOM_EVENTS,
    mesh: Optional["_core.MarkerMesh"] = None,
    **gap_options,
) -> RandomFillEvaluation:
    """Random-occlusion protocol (see :func:`random_gaps`), seeded with
    ``np.random.default_rng(seed)``; error overall, per gap-length bin and for
    boundary vs interior markers, in mm."""
    mm = _mm(take)
    mesh = _mesh_for(mm, mesh)
    mask, evs = _random_mask(mm, seed, events, gap_options)
    truth = np.array(mm.positions, dtype=float)
    damaged = mm.copy()
    damaged.positions[mask] = np.nan
    in_mesh = {n: i for i, n in enumerate(mesh.names)}
    boundary = np.array([n in in_mesh and bool(mesh.on_boundary(in_mesh[n])) for n in mm.names])
    gaps, sample_bin, sample_gap = _label_gaps(mm, mask, boundary)
    sel = np.nonzero(mask)
    s_bin, s_gap, s_bnd = sample_bin[sel], sample_gap[sel], boundary[sel[1]]
    simultaneous = mask.sum(axis=1)
    rows = [
        _score_random(run_fill(method, damaged, mesh), truth, sel, s_bin, s_gap, s_bnd, len(gaps))
        for method in expand_methods(methods)
    ]
    return RandomFillEvaluation(
        seed=int(seed),
        events=evs,
        n_events=len(evs),
        rate=float(mm.rate),
        take_frames=int(mm.num_frames),
        gaps=gaps,
        deleted_samples=int(mask.sum()),
        max_simultaneous=int(simultaneous.max()) if simultaneous.size else 0,
        mean_simultaneous=float(simultaneous.mean()) if simultaneous.size else 0.0,
        bins=[bin_label(b) for b in GAP_BINS_S],
        boundary_markers=[mm.names[i] for i in np.flatnonzero(boundary)],
        rules=_random_rules(events, gap_options),
        sample_bin=s_bin,
        sample_boundary=s_bnd,
        methods=rows,
    )


def _confidence_rows(mm: "_core.Take", mesh, seed: int, events: int, gap_options) -> np.ndarray:
    """Per cut gap of one seed: expected, bound, actual RMS error (mm) and
    length (s); a gap the report does not list as filled is a row of NaN."""
    mask, _ = _random_mask(mm, seed, events, gap_options)
    truth = np.array(mm.positions, dtype=float)
    damaged = mm.copy()
    damaged.positions[mask] = np.nan
    res = _core.fill_gaps(damaged, mesh, _core.GapFillOptions())
    filled = np.array(res.take.positions, dtype=float)
    reported = {(g.marker, g.first, g.length): g for g in res.report.gaps}
    rows = []
    for m, name in enumerate(mm.names):
        for a, b in gap_runs(mask[:, m]):
            g = reported.get((name, a, b - a + 1))
            err = np.linalg.norm(filled[a : b + 1, m] - truth[a : b + 1, m], axis=1)
            if g is None or not np.isfinite(err).all():
                rows.append((np.nan, np.nan, np.nan, (b - a + 1) / mm.rate))
                continue
            rows.append((g.expected_error, g.error_bound90, float(np.sqrt(np.mean(err**2))), (b - a + 1) / mm.rate))
    return np.array(rows, dtype=float).reshape(-1, 4)


def fill_confidence(
    take: "_core.Take",
    seeds: Sequence[int] = (0, 1, 2),
    events: int = RANDOM_EVENTS,
    mesh: Optional["_core.MarkerMesh"] = None,
    **gap_options,
) -> FillConfidenceEvaluation:
    """The random protocol's gaps (:func:`random_gaps`, one cut per seed),
    filled by the default fill, each matched to the ``FilledGap`` the fill
    reports for it: how well its expected error ranks the actual ones
    (Spearman) and how often the actual error is under its 90 % bound."""
    from scipy.stats import spearmanr

    mm = _mm(take)
    mesh = _mesh_for(mm, mesh)
    rows = np.concatenate([_confidence_rows(mm, mesh, s, events, gap_options) for s in seeds])
    ok = np.isfinite(rows[:, :3]).all(axis=1)
    exp, bnd, act, ls = (rows[ok, k] for k in range(4))
    rho = float(spearmanr(exp, act).statistic) if ok.sum() >= 3 else float("nan")
    return FillConfidenceEvaluation(
        seeds=[int(s) for s in seeds],
        rate=float(mm.rate),
        gaps=int(ok.sum()),
        unmatched=int((~ok).sum()),
        spearman=rho,
        coverage=float(np.mean(act <= bnd)) if ok.any() else float("nan"),
        median_ratio=float(np.median(act / exp)) if ok.any() else float("nan"),
        expected=exp,
        bound=bnd,
        actual=act,
        length_s=ls,
    )


# --------------------------------------------------------------------------- labeling


def _fragment_identity(take: "_core.Take", clean_pos: np.ndarray, tol: float = 1e-6) -> Dict[str, np.ndarray]:
    """Per fragment, per frame: the index of the clean marker it is a copy of,
    -1 for a ghost sample, -2 where the fragment is absent."""
    unl = np.array(take.unlabeled, dtype=float)
    out = {}
    for k, fname in enumerate(take.unlabeled_names):
        ident = np.full(unl.shape[0], -2, dtype=int)
        fr = np.flatnonzero(np.isfinite(unl[:, k]).all(axis=1))
        if fr.size:
            d = np.linalg.norm(clean_pos[fr] - unl[fr, k][:, None, :], axis=2)
            j = np.nanargmin(np.where(np.isfinite(d), d, np.inf), axis=1)
            ok = d[np.arange(fr.size), j] <= tol
            ident[fr] = np.where(ok, j, -1)
        out[fname] = ident
    return out


def _swap_two_neighbours(mm: "_core.Take", mesh, rng, swap_s: float):
    """The take with a random mesh edge's two markers swapped over ``swap_s`` seconds starting in 0.5-5 s."""
    rate = float(mm.rate)
    edges = np.asarray(mesh.edges, dtype=int).reshape(-1, 2)
    a, b = (int(x) for x in edges[int(rng.integers(len(edges)))])
    length = max(1, int(round(swap_s * rate)))
    lo = int(round(0.5 * rate))
    hi = max(lo + 1, min(mm.num_frames - length - 1, int(round(5.0 * rate))))
    first = int(rng.integers(lo, hi))
    last = min(first + length - 1, mm.num_frames - 1)
    return simulate.swap(mm, a, b, first, last), dict(a=mm.names[a], b=mm.names[b], first=first, last=last)


def _fragment_spans(take: "_core.Take") -> Dict[str, Tuple[int, int]]:
    """(first, last) present frame of each fragment; (0, -1) for an empty one."""
    spans = {}
    unl = np.array(take.unlabeled)
    for k, f in enumerate(take.unlabeled_names):
        fr = np.flatnonzero(np.isfinite(unl[:, k]).all(axis=1))
        spans[f] = (int(fr[0]), int(fr[-1])) if fr.size else (0, -1)
    return spans


def _swap_score(pos: np.ndarray, clean_pos: np.ndarray, names: List[str], swap_info: Dict[str, Any]) -> Dict[str, int]:
    """The swapped markers' samples over the swap span: present, and equal to the clean take."""
    ia, ib = names.index(swap_info["a"]), names.index(swap_info["b"])
    span = slice(swap_info["first"], swap_info["last"] + 1)
    sub = pos[span][:, [ia, ib]]
    okp = np.isfinite(sub).all(axis=2)
    right = (np.abs(sub - clean_pos[span][:, [ia, ib]]) <= 1e-6).all(axis=2) & okp
    return dict(swap_samples_present=int(okp.sum()), swap_samples_right=int(right.sum()))


def _timed(fn: Callable[[], Any]) -> Tuple[Any, float]:
    t0 = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t0


def label_eval(
    take: "_core.Take",
    seed: int = 0,
    mesh: Optional["_core.MarkerMesh"] = None,
    swap: bool = True,
    swap_s: float = SWAP_S,
    **fragment_options,
) -> LabelEvaluation:
    """Labeling: with ``np.random.default_rng(seed)``, two neighbouring markers
    (a random mesh edge) are swapped over ``swap_s`` seconds starting in
    0.5-5 s, then ``simulate.fragment`` cuts occlusions and adds ghosts;
    ``fc.label`` (ours) and :func:`naive_label` are scored."""
    mm = _mm(take)
    mesh = _mesh_for(mm, mesh)
    rng = np.random.default_rng(seed)
    clean_pos = np.array(mm.positions, dtype=float)
    src, swap_info = _swap_two_neighbours(mm, mesh, rng, swap_s) if swap else (mm, None)
    frag = simulate.fragment(src, rng, mesh=mesh, **fragment_options)
    ident = _fragment_identity(frag.take, clean_pos)
    names = list(mm.names)
    threshold = LABEL_THRESHOLD_RATIO * mesh.mean_edge_length
    spans = _fragment_spans(frag.take)
    options = _core.LabelOptions(threshold_ratio=LABEL_THRESHOLD_RATIO)
    res, t_ours = _timed(lambda: _core.label(frag.take, mesh, options))
    ours_assign = {a.fragment: a.marker for a in res.report.assignments}
    (naive_assign, naive_pos), t_naive = _timed(lambda: naive_label(frag.take, threshold))
    labelers = {}
    for lname, assign, pos, dt in (
        ("ours", ours_assign, np.array(res.take.positions, dtype=float), t_ours),
        ("naive", naive_assign, naive_pos, t_naive),
    ):
        sc = score_labeling(assign, ident, names, pos, clean_pos)
        sc["time_s"] = dt
        if swap_info is not None:
            sc.update(_swap_score(pos, clean_pos, names, swap_info))
        labelers[lname] = sc
    labelers["ours"]["swaps_reported"] = [
        dict(a=s.marker_a, b=s.marker_b, first=int(s.first), last=int(s.last)) for s in res.report.swaps
    ]
    truth_frag = {}
    for f, v in ident.items():
        t = v[v >= 0]
        truth_frag[f] = names[int(np.bincount(t).argmax())] if t.size else None
    fragments = [
        dict(
            name=f,
            first=spans[f][0],
            last=spans[f][1],
            truth=truth_frag[f],
            ours=ours_assign.get(f),
            naive=naive_assign.get(f),
        )
        for f in frag.take.unlabeled_names
    ]
    return LabelEvaluation(
        seed=int(seed),
        swap=swap_info,
        threshold_mm=threshold,
        rate=float(mm.rate),
        take_frames=int(mm.num_frames),
        labelers=labelers,
        fragments=fragments,
    )


# --------------------------------------------------------------------------- denoising


def _library_variant(noisy, mesh, opts) -> Callable[[], np.ndarray]:
    return lambda: np.array(_core.denoise(noisy, mesh, opts).take.positions, dtype=float)


def _denoise_variants(noisy, noisy_pos, mesh, rate: float, cutoff: float, k: int, order: int):
    """(name, description, positions function) of each variant; ours (None) is run once, before."""
    return [
        ("noisy input", "input", lambda: noisy_pos),
        ("ours", "fc.denoise() defaults: butterworth on the local deformation d, 5 rounds", None),
        (
            "paper-exact",
            "fc.DenoiseOptions(kernel='mean', iterations=1, weighting='uniform')",
            _library_variant(noisy, mesh, _core.DenoiseOptions(kernel="mean", iterations=1, weighting="uniform")),
        ),
        (
            "butterworth_global",
            f"fc.DenoiseOptions(kernel='butterworth_global', cutoff_hz={cutoff:.3f}): zero-phase global low-pass",
            _library_variant(noisy, mesh, _core.DenoiseOptions(kernel="butterworth_global", cutoff_hz=cutoff)),
        ),
        (
            "global mean (numpy)",
            f"moving average of the global positions over {2 * k + 1} frames",
            lambda: global_mean_filter(noisy_pos, k),
        ),
        (
            "causal butterworth (scipy)",
            f"scipy.signal.sosfilt, order {order}, {cutoff:.3f} Hz, one forward pass",
            lambda: causal_butterworth(noisy_pos, rate, cutoff, order),
        ),
    ]


def _score_variant(rec: DenoiseVariant, p: np.ndarray, dt: float, clean_pos, edges, rate, max_lag_s, curves) -> None:
    lag = velocity_lag(clean_pos, p, rate, max_lag_s)
    curves[rec.variant] = dict(lags=lag.pop("lags"), corr=lag.pop("corr"))
    rec.rms_mm = rms_error(p, clean_pos)
    rec.edge_distortion_mm = edge_distortion(p, clean_pos, edges)
    rec.time_s = dt
    rec.lag_frames, rec.lag_frames_fine = lag["lag_frames"], lag["lag_frames_fine"]
    rec.lag_ms, rec.peak_corr = lag["lag_ms"], lag["peak_corr"]
    rec.positions = p


def denoise_eval(
    take: "_core.Take",
    seed: int = 0,
    mesh: Optional["_core.MarkerMesh"] = None,
    noise: Optional[Dict[str, float]] = None,
    max_lag_s: float = MAX_LAG_S,
) -> DenoiseEvaluation:
    """Denoising: ``simulate.add_noise`` with ``np.random.default_rng(seed)``;
    RMS error, edge-length distortion and velocity lag of each variant against
    the clean take."""
    mm = _mm(take)
    mesh = _mesh_for(mm, mesh)
    noise = dict(NOISE if noise is None else noise)
    rng = np.random.default_rng(seed)
    noisy, _spikes = simulate.add_noise(mm, rng, **noise)
    clean_pos = np.array(mm.positions, dtype=float)
    edges = np.asarray(mesh.edges, dtype=int).reshape(-1, 2)
    rate = float(mm.rate)
    ours, t_ours = _timed(lambda: _core.denoise(noisy, mesh))
    cutoff = float(ours.report.cutoff_hz)
    k = int(ours.report.half_width_frames)
    order = int(_core.DenoiseOptions().butterworth_order)
    noisy_pos = np.array(noisy.positions, dtype=float)
    rows, curves = [], {}
    for name, desc, fn in _denoise_variants(noisy, noisy_pos, mesh, rate, cutoff, k, order):
        rec = DenoiseVariant(variant=name, description=desc)
        t0 = time.perf_counter()
        try:
            if fn is None:
                p, dt = np.array(ours.take.positions, dtype=float), t_ours
            else:
                p = fn()
                dt = time.perf_counter() - t0
        except Exception as e:  # noqa: BLE001
            rec.status, rec.message, rec.time_s = "error", short_error(e), time.perf_counter() - t0
            rows.append(rec)
            continue
        _score_variant(rec, p, dt, clean_pos, edges, rate, max_lag_s, curves)
        rows.append(rec)
    return DenoiseEvaluation(
        seed=int(seed),
        noise=noise,
        cutoff_hz=cutoff,
        half_width_frames=k,
        butterworth_order=order,
        rate=rate,
        take_frames=int(mm.num_frames),
        variants=rows,
        lag_curves=curves,
        clean=clean_pos,
        noisy=noisy_pos,
    )
