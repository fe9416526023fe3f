# SPDX-License-Identifier: MIT
"""`facecap evaluate`: score the cleaning stages against baselines and peers.

Every function takes a clean take (any units; errors are always in mm),
damages a copy the way a protocol says, runs the methods on it and compares
the result with the original. All return plain dicts (JSON-ready with
:func:`to_jsonable`); keys that start with ``_`` hold raw numpy arrays for
pooling over takes and are left out of the JSON.

Tasks and protocols
-------------------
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
``label_eval(take, seed)``
    Two neighbouring markers (a mesh edge) swapped for 1 s early in the take
    with ``simulate.swap``, then ``simulate.fragment``; ``fc.label`` against a
    naive "last known position" labeler.
``denoise_eval(take, seed)``
    ``simulate.add_noise`` (1 mm, 0.5 % spikes of 10 mm); ours, the paper's
    filter, global low-passes (zero-phase and causal) and a global mean.

Fill methods
------------
Library methods are run through ``fill_gaps(take, mesh,
GapFillOptions(method=M))``; a method this build does not know is reported as
"not available in this build". Peers are the PyPI packages ``gapfill`` (0.0.7)
and ``kineticstoolkit`` (0.17), run as they are on the same damaged data; a
peer that is not installed or raises is a row with the error.
"""

from __future__ import annotations

import datetime as _dt
import importlib
import json
import math
import os
import platform
import sys
import time
from pathlib import Path
from typing import Any, Dict, Iterable, List, Optional, Sequence, Tuple

import numpy as np

from . import _core, simulate
from .io import check_output_folder, new_output_folder, read

# --------------------------------------------------------------------------- constants

OURS_FILL = "local"
# The library's fill methods compared by default: every one of FILL_METHODS
# but the ablations of ours (tools/real_data.py adds them).
FILL_ABLATIONS = ("local_neutral", "pca_global")
LIBRARY_FILL_METHODS = [m for m in _core.FILL_METHODS if m not in FILL_ABLATIONS]
PEER_FILL_METHODS = ["gapfill.spline", "gapfill.pattern", "gapfill.rigid", "ktk.linear", "ktk.cubic", "ktk.cluster"]
ALL_FILL_METHODS = LIBRARY_FILL_METHODS + PEER_FILL_METHODS
METHOD_GROUPS = {"all": ALL_FILL_METHODS, "library": LIBRARY_FILL_METHODS, "peers": PEER_FILL_METHODS}

METHOD_DESCRIPTIONS = {
    "local": "ours: per gap, six estimators (neutral-reference local Eq. 3, local PCA, head-frame and plain "
    "global PCA, rigid carry and cubic interpolation from the gap ends) weighted by their error on a "
    "simulated gap next to the real one, local deformation blended across the gap",
    "park2010": "the paper's Eq. 3 as written (library)",
    "linear": "per-marker linear interpolation in time (library)",
    "spline": "per-marker cubic spline in time (library)",
    "pca_ph2006": "PCA on local coordinates, Park & Hodgins 2006 (our reconstruction; library)",
    "pattern": "pattern fill from a donor marker (library)",
    "rigid": "rigid-body fill from a marker cluster (library)",
    "gloersen2016": "PCA over the whole marker set, Gløersen & Federolf 2016 weighted R2 (library)",
    "gapfill.spline": "gapfill 0.0.7 `fill_marker_gap_interp` (cubic InterpolatedUnivariateSpline over the "
                      "gap's neighbourhood), per marker",
    "gapfill.pattern": "gapfill 0.0.7 `fill_marker_gap_pattern`, donor = the nearest marker (reference pose) "
                       "present over the gap",
    "gapfill.rigid": "gapfill 0.0.7 `fill_marker_gap_rbt` (Kabsch fit at both gap ends, blended), cluster = the "
                     "mesh neighbours present over the gap (nearest present markers added to reach 3)",
    "ktk.linear": "kineticstoolkit 0.17 `TimeSeries.fill_missing_samples(0, method='linear')`",
    "ktk.cubic": "kineticstoolkit 0.17 `TimeSeries.fill_missing_samples(0, method='cubic')`",
    "ktk.cluster": "kineticstoolkit 0.17 `kinematics.create_cluster` (over the take's frames where the cluster "
                   "is complete) + `track_cluster` over the gap; cluster as for gapfill.rigid",
}

PAPER_MARKERS = ("Chin_L2", "Chin_R2")
PAPER_FIRST, PAPER_LAST = 200, 700

GAP_BINS_S: Tuple[Tuple[float, float], ...] = ((0.1, 0.5), (0.5, 1.0), (1.0, 2.0), (2.0, 3.0), (3.0, 5.0))
RANDOM_EVENTS = 40
RANDOM_LENGTH_S = (0.1, 5.0)
RANDOM_MARKERS = (1, 4)
RANDOM_SEPARATION_S = 1.0

NOISE = dict(sigma_mm=1.0, spike_fraction=0.005, spike_mm=10.0)
# A deleted sample that a method leaves unfilled counts as this error in
# ``mean_all``: a refusal is a failure, not a sample to drop from the mean.
UNFILLED_ERROR_MM = 50.0
LABEL_THRESHOLD_RATIO = 0.5
SWAP_S = 1.0
MAX_LAG_S = 0.5

TASKS = ("fill", "label", "denoise")
PROTOCOLS = ("paper", "random")


# --------------------------------------------------------------------------- metrics


def sample_errors(est: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """Euclidean 3-D error per (frame, marker); NaN where ``est`` is missing."""
    return np.linalg.norm(np.asarray(est, float) - np.asarray(ref, float), axis=-1)


def error_stats(errors: Iterable[float]) -> Dict[str, Any]:
    """Mean, standard deviation (population, as Table 1), median, p95 and max of
    the finite errors; ``n`` counts every sample asked for, ``unfilled`` the NaN
    ones (a method that left them missing), ``coverage`` the filled share, and
    ``mean_all`` the mean over every sample asked for, an unfilled one counted
    as ``UNFILLED_ERROR_MM``."""
    err = np.asarray(list(errors) if not isinstance(errors, np.ndarray) else errors, float).ravel()
    ok = np.isfinite(err)
    e = err[ok]
    n = int(err.size)
    out = {"n": n, "filled": int(e.size), "unfilled": int(n - e.size),
           "coverage": float(e.size / n) if n else float("nan"),
           "mean_all": float(np.where(ok, err, UNFILLED_ERROR_MM).mean()) if n else float("nan")}
    if e.size:
        out.update(mean=float(e.mean()), std=float(e.std()), median=float(np.median(e)),
                   p95=float(np.percentile(e, 95)), max=float(e.max()))
    else:
        out.update(mean=float("nan"), std=float("nan"), median=float("nan"), p95=float("nan"), max=float("nan"))
    return out


def rms_error(est: np.ndarray, ref: np.ndarray) -> float:
    """sqrt(mean over samples of the squared 3-D error); samples missing in either are skipped."""
    d2 = np.sum((np.asarray(est, float) - np.asarray(ref, float)) ** 2, axis=-1)
    ok = np.isfinite(d2)
    return float(np.sqrt(d2[ok].mean())) if ok.any() else float("nan")


def edge_lengths(pos: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """(frames, edges) lengths."""
    edges = np.asarray(edges, dtype=int).reshape(-1, 2)
    return np.linalg.norm(pos[:, edges[:, 0]] - pos[:, edges[:, 1]], axis=-1)


def edge_distortion(est: np.ndarray, ref: np.ndarray, edges) -> float:
    """RMS over frames and mesh edges of (edge length - reference edge length)."""
    d = edge_lengths(est, edges) - edge_lengths(ref, edges)
    ok = np.isfinite(d)
    return float(np.sqrt(np.mean(d[ok] ** 2))) if ok.any() else float("nan")


def lag_curve(ref: np.ndarray, est: np.ndarray, max_lag: int) -> Tuple[np.ndarray, np.ndarray]:
    """Normalised cross-correlation of the velocities (first differences over
    axis 0) of ``ref`` and ``est``, per channel (the trailing axes flattened)
    and averaged over channels, for lags -max_lag..max_lag frames. A positive
    lag means ``est`` trails ``ref``: est[t + lag] ~ ref[t]. The reference
    window is the same at every lag (all but max_lag frames at either end),
    only ``est``'s window slides; NaN samples are skipped."""
    r = np.asarray(ref, float).reshape(len(ref), -1)
    e = np.asarray(est, float).reshape(len(est), -1)
    vr, ve = np.diff(r, axis=0), np.diff(e, axis=0)
    n = vr.shape[0]
    max_lag = int(max(0, min(max_lag, (n - 3) // 2)))
    lags = np.arange(-max_lag, max_lag + 1)
    corr = np.full(lags.shape, np.nan)
    x = vr[max_lag: n - max_lag]
    for i, lag in enumerate(lags):
        y = ve[max_lag + lag: n - max_lag + lag]
        ok = np.isfinite(x) & np.isfinite(y)
        cnt = ok.sum(axis=0)
        xs, ys = np.where(ok, x, 0.0), np.where(ok, y, 0.0)
        with np.errstate(invalid="ignore", divide="ignore"):
            mx, my = xs.sum(0) / cnt, ys.sum(0) / cnt
            xc, yc = np.where(ok, x - mx, 0.0), np.where(ok, y - my, 0.0)
            c = (xc * yc).sum(0) / np.sqrt((xc * xc).sum(0) * (yc * yc).sum(0))
        c = c[np.isfinite(c) & (cnt > 2)]
        if c.size:
            corr[i] = c.mean()
    return lags, corr


def velocity_lag(ref: np.ndarray, est: np.ndarray, rate: float, max_lag_s: float = MAX_LAG_S) -> Dict[str, Any]:
    """The lag of the peak of :func:`lag_curve`: integer frames, a sub-frame
    estimate (parabola through the peak and its neighbours), milliseconds and
    the peak correlation."""
    lags, corr = lag_curve(ref, est, int(round(max_lag_s * rate)))
    if not np.isfinite(corr).any():
        return dict(lag_frames=None, lag_frames_fine=float("nan"), lag_ms=float("nan"), peak_corr=float("nan"),
                    lags=lags.tolist(), corr=corr.tolist())
    i = int(np.nanargmax(corr))
    fine = float(lags[i])
    if 0 < i < len(lags) - 1 and np.isfinite(corr[i - 1]) and np.isfinite(corr[i + 1]):
        a, b, c = corr[i - 1], corr[i], corr[i + 1]
        den = a - 2.0 * b + c
        if den < 0:
            fine += float(0.5 * (a - c) / den)
    return dict(lag_frames=int(lags[i]), lag_frames_fine=fine, lag_ms=1000.0 * fine / rate,
                peak_corr=float(corr[i]), lags=lags.tolist(), corr=corr.tolist())


def gap_runs(mask: np.ndarray) -> List[Tuple[int, int]]:
    """Runs of True in a 1-D mask as (first, last) inclusive."""
    m = np.asarray(mask, bool).astype(np.int8)
    d = np.diff(np.concatenate([[0], m, [0]]))
    starts = np.flatnonzero(d == 1)
    ends = np.flatnonzero(d == -1) - 1
    return list(zip(starts.tolist(), ends.tolist()))


def gap_bin(length_s: float, bins: Sequence[Tuple[float, float]] = GAP_BINS_S) -> Optional[int]:
    """Index of the bin [lo, hi) holding length_s (the last bin is closed); None outside."""
    for i, (lo, hi) in enumerate(bins):
        if lo <= length_s < hi or (i == len(bins) - 1 and math.isclose(length_s, hi)):
            return i
    return None


def bin_label(b: Tuple[float, float]) -> str:
    return f"{b[0]:g}-{b[1]:g} s"


# --------------------------------------------------------------------------- helpers


def _mm(take: "_core.Take") -> "_core.Take":
    return take if take.units == "mm" else take.to_units("mm")


def _mesh_for(take_mm: "_core.Take", mesh: Optional["_core.MarkerMesh"]) -> "_core.MarkerMesh":
    return mesh if mesh is not None else _core.MarkerMesh.from_take(take_mm)


def expand_methods(methods: Optional[Sequence[str]]) -> List[str]:
    """Method names with the groups 'all', 'library' and 'peers' expanded, in order, without repeats."""
    if not methods:
        methods = ["all"]
    out: List[str] = []
    for m in methods:
        for x in METHOD_GROUPS.get(m, [m]):
            if x not in out:
                out.append(x)
    return out


def method_kind(method: str) -> str:
    if method == OURS_FILL:
        return "ours"
    return "peer" if method.split(".")[0] in ("gapfill", "ktk") else "library"


def _short_error(e: BaseException) -> str:
    text = f"{type(e).__name__}: {e}".strip()
    return text if len(text) <= 300 else text[:297] + "..."


_MISSING = object()


def import_gapfill():
    """gapfill 0.0.7 calls ``np.int``, removed in numpy 1.24: restore the alias first."""
    if "int" not in np.__dict__:
        np.int = int  # type: ignore[attr-defined]
    return importlib.import_module("gapfill")


def import_ktk():
    """kineticstoolkit, imported without its import-time version check over the
    network (it does that through requests_cache inside a try/except; hiding
    requests_cache for the import skips the request)."""
    if "kineticstoolkit" in sys.modules and sys.modules["kineticstoolkit"] is not None:
        return sys.modules["kineticstoolkit"]
    saved = sys.modules.get("requests_cache", _MISSING)
    sys.modules["requests_cache"] = None  # type: ignore[assignment]
    try:
        return importlib.import_module("kineticstoolkit")
    finally:
        if saved is _MISSING:
            sys.modules.pop("requests_cache", None)
        else:
            sys.modules["requests_cache"] = saved  # type: ignore[assignment]


def peer_versions() -> Dict[str, str]:
    """Installed version of each peer package, or why it is not available
    (without importing it: kineticstoolkit takes seconds to import; an import
    that fails later shows in the method's row)."""
    import importlib.metadata as md
    import importlib.util

    out = {}
    for name in ("gapfill", "kineticstoolkit"):
        try:
            if name in sys.modules and sys.modules[name] is None:
                raise ImportError(f"import of {name} halted; None in sys.modules")
            if sys.modules.get(name) is None and importlib.util.find_spec(name) is None:
                raise ImportError(f"No module named '{name}'")
            try:
                out[name] = md.version(name)
            except md.PackageNotFoundError:
                out[name] = "(version unknown)"
        except Exception as e:  # noqa: BLE001 - reported, not raised
            out[name] = f"not available ({_short_error(e)})"
    return out


class _PeerUnavailable(Exception):
    pass


def _ranked(mesh, m: int) -> np.ndarray:
    ref = np.asarray(mesh.reference, float)
    d = np.linalg.norm(ref - ref[m], axis=1)
    order = np.argsort(d, kind="stable")
    return order[order != m]


def _present_over(pos: np.ndarray, a: int, b: int) -> np.ndarray:
    lo, hi = max(a - 1, 0), min(b + 1, pos.shape[0] - 1)
    return np.isfinite(pos[lo: hi + 1]).all(axis=(0, 2))


def _cluster(mesh, pos: np.ndarray, m: int, a: int, b: int, k: int = 3) -> List[int]:
    """Mesh neighbours of m present over the gap (and one frame either side),
    then the nearest present markers until there are at least k."""
    ok = _present_over(pos, a, b)
    ranked = _ranked(mesh, m)
    order = {int(j): r for r, j in enumerate(ranked)}
    nb = sorted((int(j) for j in mesh.neighbors(m) if ok[j]), key=lambda j: order[j])
    for j in ranked:
        if len(nb) >= k:
            break
        if ok[j] and int(j) not in nb:
            nb.append(int(j))
    return nb


def _donor(mesh, pos: np.ndarray, m: int, a: int, b: int) -> Optional[int]:
    ok = _present_over(pos, a, b)
    for j in _ranked(mesh, m):
        if ok[j]:
            return int(j)
    return None


def _gap_windows(col_missing: np.ndarray) -> List[Tuple[int, int, int, int]]:
    """(first, last, lo, hi) per gap: the window lo..hi holds this gap and the
    present frames up to the neighbouring gaps of the same marker."""
    runs = gap_runs(col_missing)
    n = len(col_missing)
    out = []
    for i, (a, b) in enumerate(runs):
        lo = runs[i - 1][1] + 1 if i > 0 else 0
        hi = runs[i + 1][0] - 1 if i + 1 < len(runs) else n - 1
        out.append((a, b, lo, hi))
    return out


def _peer_fill(method: str, damaged: "_core.Take", mesh) -> np.ndarray:
    pos = np.array(damaged.positions, dtype=float)
    est = pos.copy()
    missing = ~np.isfinite(pos).all(axis=2)
    markers = [m for m in range(pos.shape[1]) if missing[:, m].any()]
    names = list(damaged.names)
    lib, kind = method.split(".", 1)
    if lib == "gapfill":
        try:
            gf = import_gapfill()
        except Exception as e:  # noqa: BLE001
            raise _PeerUnavailable(f"gapfill not available ({_short_error(e)})") from e
        for m in markers:
            if kind == "spline":
                col = pos[:, m].copy()
                gf.fill_marker_gap_interp(col)
                est[:, m] = col
                continue
            for a, b, lo, hi in _gap_windows(missing[:, m]):
                tgt = pos[lo: hi + 1, m].copy()
                if kind == "pattern":
                    j = _donor(mesh, pos, m, a, b)
                    if j is None:
                        continue
                    gf.fill_marker_gap_pattern(tgt, pos[lo: hi + 1, j].copy())
                elif kind == "rigid":
                    cl = _cluster(mesh, pos, m, a, b)
                    if len(cl) < 3:
                        continue
                    gf.fill_marker_gap_rbt(tgt, np.stack([pos[lo: hi + 1, j] for j in cl]).copy())
                else:
                    raise ValueError(f"unknown peer method '{method}'")
                est[a: b + 1, m] = tgt[a - lo: b - lo + 1]
        return est
    if lib == "ktk":
        try:
            ktk = import_ktk()
        except Exception as e:  # noqa: BLE001
            raise _PeerUnavailable(f"kineticstoolkit not available ({_short_error(e)})") from e
        n = pos.shape[0]
        t = np.arange(n) / float(damaged.rate)
        if kind in ("linear", "cubic"):
            ts = ktk.TimeSeries(time=t)
            for m in markers:
                ts.data[names[m]] = pos[:, m].copy()
            out = ts.fill_missing_samples(0, method=kind)
            for m in markers:
                est[:, m] = out.data[names[m]]
            return est
        if kind == "cluster":
            homo = np.concatenate([pos, np.ones(pos.shape[:2] + (1,))], axis=2)
            homo[missing] = np.nan
            for m in markers:
                for a, b, _lo, _hi in _gap_windows(missing[:, m]):
                    cl = _cluster(mesh, pos, m, a, b)
                    if len(cl) < 3:
                        continue
                    members = [m] + cl
                    ts = ktk.TimeSeries(time=t)
                    for j in members:
                        ts.data[names[j]] = homo[:, j].copy()
                    cluster = ktk.kinematics.create_cluster(ts, names=[names[j] for j in members])
                    gap = ktk.TimeSeries(time=t[a: b + 1])
                    for j in members:
                        gap.data[names[j]] = homo[a: b + 1, j].copy()
                    rec = ktk.kinematics.track_cluster(gap, cluster)
                    est[a: b + 1, m] = np.asarray(rec.data[names[m]])[:, :3]
            return est
    raise ValueError(f"unknown peer method '{method}'")


def _peer_fill_over_mesh(method: str, damaged: "_core.Take", mesh) -> np.ndarray:
    """A peer's fill of the mesh's markers (the peers' adapters index markers
    as the mesh does); the take's markers the mesh leaves out stay as they are."""
    if list(mesh.names) == list(damaged.names):
        return _peer_fill(method, damaged, mesh)
    out = np.array(damaged.positions, dtype=float)
    cols = [damaged.marker_index(n) for n in mesh.names]
    out[:, cols] = _peer_fill(method, damaged.select(list(mesh.names)), mesh)
    return out


def run_fill(method: str, damaged: "_core.Take", mesh) -> Dict[str, Any]:
    """Fill ``damaged`` with one method. Returns {method, kind, status ('ok',
    'unavailable' or 'error'), message, time_s, _positions (None unless ok)}."""
    rec: Dict[str, Any] = dict(method=method, kind=method_kind(method), status="ok", message="",
                               time_s=float("nan"), _positions=None)
    if rec["kind"] == "peer":
        # import outside the timing (kineticstoolkit alone takes seconds to import)
        try:
            (import_gapfill if method.startswith("gapfill.") else import_ktk)()
        except Exception as e:  # noqa: BLE001
            lib = "gapfill" if method.startswith("gapfill.") else "kineticstoolkit"
            rec.update(status="unavailable", message=f"{lib} not available ({_short_error(e)})", time_s=0.0)
            return rec
    elif method not in _core.FILL_METHODS:
        rec.update(status="unavailable", time_s=0.0,
                   message=f"not a fill method of this build (it has {', '.join(_core.FILL_METHODS)})")
        return rec
    t0 = time.perf_counter()
    try:
        if rec["kind"] == "peer":
            rec["_positions"] = _peer_fill_over_mesh(method, damaged, mesh)
        else:
            res = _core.fill_gaps(damaged, mesh, _core.GapFillOptions(method=method))
            rec["_positions"] = np.array(res.take.positions, dtype=float)
    except _PeerUnavailable as e:
        rec.update(status="unavailable", message=str(e))
    except ValueError as e:
        rec.update(status="error", message=_short_error(e))
    except Exception as e:  # noqa: BLE001 - a peer that cannot run is a row, not a crash
        rec.update(status="error", message=_short_error(e))
    rec["time_s"] = time.perf_counter() - t0
    return rec


# --------------------------------------------------------------------------- fill: paper protocol


def fill_paper(
    take: "_core.Take",
    methods: Optional[Sequence[str]] = None,
    markers: Sequence[str] = PAPER_MARKERS,
    first: int = PAPER_FIRST,
    last: int = PAPER_LAST,
    mesh: Optional["_core.MarkerMesh"] = None,
) -> Dict[str, Any]:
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
    # A take shorter than the protocol: the gap ends one frame before the take does.
    last = min(int(last), mm.num_frames - 2)
    if not (0 < first <= last):
        raise ValueError(f"frames {asked[0]}..{asked[1]} do not fit in this take ({mm.num_frames} frames): the gap "
                         "must start after frame 0 and end before the last frame")
    cut = simulate.cut_gaps(mm, markers, first, last)
    truth = np.array(mm.positions, dtype=float)
    present = np.isfinite(truth[first: last + 1][:, idx]).all(axis=2)
    rows = []
    for method in expand_methods(methods):
        rec = run_fill(method, cut, mesh)
        est = rec.pop("_positions")
        if rec["status"] == "ok":
            err = sample_errors(est[first: last + 1][:, idx], truth[first: last + 1][:, idx])
            err = np.where(present, err, np.nan)
            scored = err[present]
            rec["stats"] = error_stats(scored)
            rec["per_marker"] = {n: error_stats(err[:, k][present[:, k]]) for k, n in enumerate(markers)}
            with np.errstate(invalid="ignore"):
                over = np.nanmean(np.where(np.isfinite(err), err, np.nan), axis=1) if err.size else err
            rec["error_over_frames"] = [None if not np.isfinite(v) else float(v) for v in over]
            rec["_errors"] = scored
        rows.append(rec)
    return dict(task="fill", protocol="paper", markers=markers, first=int(first), last=int(last),
                clipped=asked != (int(first), int(last)), asked_frames=list(asked),
                frames=int(last - first + 1), rate=float(mm.rate), deleted_samples=int(present.sum()),
                take_frames=int(mm.num_frames), methods=rows)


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
            mask[start: start + length, ms] = True
            out.append(dict(first=start, last=start + length - 1, length_s=length / rate,
                            markers=[take.names[int(m)] for m in ms]))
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
                out[a: b + 1, m] = False
    return out


def fill_random(
    take: "_core.Take",
    methods: Optional[Sequence[str]] = None,
    seed: int = 0,
    events: int = RANDOM_EVENTS,
    mesh: Optional["_core.MarkerMesh"] = None,
    **gap_options,
) -> Dict[str, Any]:
    """Random-occlusion protocol (see :func:`random_gaps`), seeded with
    ``np.random.default_rng(seed)``; error overall, per gap-length bin and for
    boundary vs interior markers, in mm."""
    mm = _mm(take)
    mesh = _mesh_for(mm, mesh)
    rng = np.random.default_rng(seed)
    mask, evs = random_gaps(mm, rng, events=events, **gap_options)
    truth = np.array(mm.positions, dtype=float)
    mask = _bounded_by_captured(mask & np.isfinite(truth).all(axis=2), np.isfinite(truth).all(axis=2))
    damaged = mm.copy()
    damaged.positions[mask] = np.nan
    rate = float(mm.rate)
    in_mesh = {n: i for i, n in enumerate(mesh.names)}
    boundary = np.array([n in in_mesh and bool(mesh.on_boundary(in_mesh[n])) for n in mm.names])
    # per-sample labels: gap-length bin, boundary, gap id
    gaps = []
    sample_bin = np.full(mask.shape, -1, dtype=int)
    sample_gap = np.full(mask.shape, -1, dtype=int)
    for m in range(mm.num_markers):
        for a, b in gap_runs(mask[:, m]):
            ls = (b - a + 1) / rate
            bi = gap_bin(ls)
            sample_bin[a: b + 1, m] = -1 if bi is None else bi
            sample_gap[a: b + 1, m] = len(gaps)
            gaps.append(dict(marker=mm.names[m], first=a, last=b, length_s=ls, bin=bi, boundary=bool(boundary[m])))
    sel = np.nonzero(mask)
    s_bin, s_gap = sample_bin[sel], sample_gap[sel]
    s_bnd = boundary[sel[1]]
    simultaneous = mask.sum(axis=1)
    rows = []
    for method in expand_methods(methods):
        rec = run_fill(method, damaged, mesh)
        est = rec.pop("_positions")
        if rec["status"] == "ok":
            err = sample_errors(est, truth)[sel]
            rec["stats"] = error_stats(err)
            rec["bins"] = {bin_label(b): error_stats(err[s_bin == i]) for i, b in enumerate(GAP_BINS_S)}
            rec["boundary"] = error_stats(err[s_bnd])
            rec["interior"] = error_stats(err[~s_bnd])
            per_gap = np.full(len(gaps), np.nan)
            for g in range(len(gaps)):
                e = err[s_gap == g]
                e = e[np.isfinite(e)]
                if e.size:
                    per_gap[g] = e.mean()
            rec["per_gap_mean"] = [None if not np.isfinite(v) else float(v) for v in per_gap]
            rec["_errors"] = err
        rows.append(rec)
    return dict(task="fill", protocol="random", seed=int(seed), events=evs, n_events=len(evs),
                rate=rate, take_frames=int(mm.num_frames), gaps=gaps, deleted_samples=int(mask.sum()),
                max_simultaneous=int(simultaneous.max()) if simultaneous.size else 0,
                mean_simultaneous=float(simultaneous.mean()) if simultaneous.size else 0.0,
                bins=[bin_label(b) for b in GAP_BINS_S], boundary_markers=[mm.names[i] for i in np.flatnonzero(boundary)],
                rules=dict(events=events, length_s=list(gap_options.get("length_s", RANDOM_LENGTH_S)),
                           length_distribution="log-uniform",
                           markers_per_event=list(gap_options.get("markers_per_event", RANDOM_MARKERS)),
                           separation_s=gap_options.get("separation_s", RANDOM_SEPARATION_S),
                           first_and_last_frame_kept=True),
                _sample_bin=s_bin, _sample_boundary=s_bnd, methods=rows)


# --------------------------------------------------------------------------- labeling


def naive_label(take: "_core.Take", threshold: float) -> Tuple[Dict[str, str], np.ndarray]:
    """The "simple tools" baseline: fragments in time order (by first frame);
    each goes to the marker, among those with no sample over the fragment's
    span, whose last known position (its last present sample before the
    fragment starts, earlier assignments included) is nearest to the
    fragment's first sample, if within ``threshold``. Returns ({fragment:
    marker}, the labeled positions)."""
    pos = np.array(take.positions, dtype=float)
    unl = np.array(take.unlabeled, dtype=float)
    names = list(take.names)
    present_u = np.isfinite(unl).all(axis=2)
    frags = []
    for k, fname in enumerate(take.unlabeled_names):
        fr = np.flatnonzero(present_u[:, k])
        if fr.size:
            frags.append((int(fr[0]), int(fr[-1]), k, fname))
    frags.sort()
    assign: Dict[str, str] = {}
    for s, e, k, fname in frags:
        here = present_u[s: e + 1, k]
        present = np.isfinite(pos).all(axis=2)
        free = ~(present[s: e + 1][here]).any(axis=0)
        best, best_d = None, threshold
        for m in np.flatnonzero(free):
            before = np.flatnonzero(present[:s, m])
            if not before.size:
                continue
            d = float(np.linalg.norm(pos[before[-1], m] - unl[s, k]))
            if d <= best_d:
                best, best_d = int(m), d
        if best is not None:
            rows = s + np.flatnonzero(here)
            pos[rows, best] = unl[rows, k]
            assign[fname] = names[best]
    return assign, pos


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


def score_labeling(assign: Dict[str, str], ident: Dict[str, np.ndarray], names: Sequence[str],
                   out_pos: np.ndarray, clean_pos: np.ndarray) -> Dict[str, Any]:
    """Precision/recall of fragment assignments by samples and by fragments,
    wrong merges, and labeled output samples that differ from the clean take."""
    index = {n: i for i, n in enumerate(names)}
    true_samples = sum(int((v >= 0).sum()) for v in ident.values())
    truth_frag = {}
    for f, v in ident.items():
        t = v[v >= 0]
        truth_frag[f] = int(np.bincount(t).argmax()) if t.size else None
    n_true = sum(1 for v in truth_frag.values() if v is not None)
    assigned_samples = right_samples = right_frags = 0
    wrong = []
    for f, mname in assign.items():
        v = ident[f]
        m = index[mname]
        assigned_samples += int((v >= -1).sum())
        right_samples += int((v == m).sum())
        if truth_frag[f] == m:
            right_frags += 1
        else:
            t = truth_frag[f]
            wrong.append(dict(fragment=f, assigned=mname, truth=None if t is None else names[t],
                              samples=int((v >= -1).sum())))
    ghosts = [f for f, t in truth_frag.items() if t is None]
    present = np.isfinite(out_pos).all(axis=2)
    with np.errstate(invalid="ignore"):
        bad = present & ~(np.abs(out_pos - clean_pos) <= 1e-6).all(axis=2)
    return dict(
        fragments=len(ident), true_fragments=n_true, ghosts=len(ghosts), assigned=len(assign),
        precision_samples=right_samples / assigned_samples if assigned_samples else float("nan"),
        recall_samples=right_samples / true_samples if true_samples else float("nan"),
        precision_fragments=right_frags / len(assign) if assign else float("nan"),
        recall_fragments=right_frags / n_true if n_true else float("nan"),
        assigned_samples=assigned_samples, right_samples=right_samples, true_samples=true_samples,
        right_fragments=right_frags,
        wrong_merges=len(wrong), ghosts_assigned=sum(1 for f in assign if truth_frag[f] is None),
        wrong=wrong, output_samples_wrong=int(bad.sum()),
    )


def label_eval(
    take: "_core.Take",
    seed: int = 0,
    mesh: Optional["_core.MarkerMesh"] = None,
    swap: bool = True,
    swap_s: float = SWAP_S,
    **fragment_options,
) -> Dict[str, Any]:
    """Labeling: with ``np.random.default_rng(seed)``, two neighbouring markers
    (a random mesh edge) are swapped over ``swap_s`` seconds starting in
    0.5-5 s, then ``simulate.fragment`` cuts occlusions and adds ghosts;
    ``fc.label`` (ours) and :func:`naive_label` are scored."""
    mm = _mm(take)
    mesh = _mesh_for(mm, mesh)
    rng = np.random.default_rng(seed)
    clean_pos = np.array(mm.positions, dtype=float)
    rate = float(mm.rate)
    src = mm
    swap_info = None
    if swap:
        edges = np.asarray(mesh.edges, dtype=int).reshape(-1, 2)
        a, b = (int(x) for x in edges[int(rng.integers(len(edges)))])
        length = max(1, int(round(swap_s * rate)))
        lo = int(round(0.5 * rate))
        hi = max(lo + 1, min(mm.num_frames - length - 1, int(round(5.0 * rate))))
        first = int(rng.integers(lo, hi))
        last = min(first + length - 1, mm.num_frames - 1)
        src = simulate.swap(mm, a, b, first, last)
        swap_info = dict(a=mm.names[a], b=mm.names[b], first=first, last=last)
    frag = simulate.fragment(src, rng, mesh=mesh, **fragment_options)
    ident = _fragment_identity(frag.take, clean_pos)
    names = list(mm.names)
    threshold = LABEL_THRESHOLD_RATIO * mesh.mean_edge_length
    out: Dict[str, Any] = dict(task="label", seed=int(seed), swap=swap_info, threshold_mm=threshold,
                               rate=rate, take_frames=int(mm.num_frames))
    spans = {}
    unl = np.array(frag.take.unlabeled)
    for k, f in enumerate(frag.take.unlabeled_names):
        fr = np.flatnonzero(np.isfinite(unl[:, k]).all(axis=1))
        spans[f] = (int(fr[0]), int(fr[-1])) if fr.size else (0, -1)
    t0 = time.perf_counter()
    res = _core.label(frag.take, mesh, _core.LabelOptions(threshold_ratio=LABEL_THRESHOLD_RATIO))
    t_ours = time.perf_counter() - t0
    ours_assign = {a.fragment: a.marker for a in res.report.assignments}
    t0 = time.perf_counter()
    naive_assign, naive_pos = naive_label(frag.take, threshold)
    t_naive = time.perf_counter() - t0
    labelers = {}
    for lname, assign, pos, dt in (("ours", ours_assign, np.array(res.take.positions, dtype=float), t_ours),
                                   ("naive", naive_assign, naive_pos, t_naive)):
        sc = score_labeling(assign, ident, names, pos, clean_pos)
        sc["time_s"] = dt
        if swap_info is not None:
            ia, ib = names.index(swap_info["a"]), names.index(swap_info["b"])
            span = slice(swap_info["first"], swap_info["last"] + 1)
            sub = pos[span][:, [ia, ib]]
            okp = np.isfinite(sub).all(axis=2)
            right = (np.abs(sub - clean_pos[span][:, [ia, ib]]) <= 1e-6).all(axis=2) & okp
            sc["swap_samples_present"] = int(okp.sum())
            sc["swap_samples_right"] = int(right.sum())
        labelers[lname] = sc
    labelers["ours"]["swaps_reported"] = [dict(a=s.marker_a, b=s.marker_b, first=int(s.first), last=int(s.last))
                                          for s in res.report.swaps]
    out["labelers"] = labelers
    truth_frag = {}
    for f, v in ident.items():
        t = v[v >= 0]
        truth_frag[f] = names[int(np.bincount(t).argmax())] if t.size else None
    out["fragments"] = [dict(name=f, first=spans[f][0], last=spans[f][1], truth=truth_frag[f],
                             ours=ours_assign.get(f), naive=naive_assign.get(f)) for f in frag.take.unlabeled_names]
    return out


# --------------------------------------------------------------------------- denoising


def global_mean_filter(pos: np.ndarray, half_width: int) -> np.ndarray:
    """Moving average of the global positions over 2*half_width+1 frames
    (shorter at the ends; NaN samples skipped), per marker and axis."""
    x = np.asarray(pos, float)
    ok = np.isfinite(x)
    xs = np.where(ok, x, 0.0)
    n = x.shape[0]
    cs = np.concatenate([np.zeros((1,) + x.shape[1:]), np.cumsum(xs, axis=0)])
    cc = np.concatenate([np.zeros((1,) + x.shape[1:]), np.cumsum(ok, axis=0)])
    i = np.arange(n)
    a = np.maximum(0, i - half_width)
    b = np.minimum(n, i + half_width + 1)
    with np.errstate(invalid="ignore", divide="ignore"):
        y = (cs[b] - cs[a]) / (cc[b] - cc[a])
    return np.where(ok, y, np.nan)


def causal_butterworth(pos: np.ndarray, rate: float, cutoff_hz: float, order: int = 2) -> np.ndarray:
    """One forward pass (not zero-phase) of a Butterworth low-pass over each
    marker/axis with scipy.signal.sosfilt, started in its steady state for the
    first sample (sosfilt_zi x x[0]) so that only the lag, not a start-up
    transient, shows."""
    from scipy import signal

    x = np.asarray(pos, float)
    sos = signal.butter(order, cutoff_hz, btype="low", fs=rate, output="sos")
    zi = signal.sosfilt_zi(sos)
    flat = x.reshape(x.shape[0], -1)
    y = np.full_like(flat, np.nan)
    for c in range(flat.shape[1]):
        s = flat[:, c]
        ok = np.isfinite(s)
        # each run of present samples on its own
        for a, b in gap_runs(ok):
            seg = s[a: b + 1]
            y[a: b + 1, c], _ = signal.sosfilt(sos, seg, zi=zi * seg[0])
    return y.reshape(x.shape)


def denoise_eval(
    take: "_core.Take",
    seed: int = 0,
    mesh: Optional["_core.MarkerMesh"] = None,
    noise: Optional[Dict[str, float]] = None,
    max_lag_s: float = MAX_LAG_S,
) -> Dict[str, Any]:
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
    t0 = time.perf_counter()
    ours = _core.denoise(noisy, mesh)
    t_ours = time.perf_counter() - t0
    cutoff = float(ours.report.cutoff_hz)
    k = int(ours.report.half_width_frames)
    order = int(_core.DenoiseOptions().butterworth_order)

    def lib(opts):
        def f():
            return np.array(_core.denoise(noisy, mesh, opts).take.positions, dtype=float)
        return f

    noisy_pos = np.array(noisy.positions, dtype=float)
    variants = [
        ("noisy input", "input", lambda: noisy_pos),
        ("ours", "fc.denoise() defaults: butterworth on the local deformation d, 5 rounds", None),
        ("paper-exact", "fc.DenoiseOptions(kernel='mean', iterations=1, weighting='uniform')",
         lib(_core.DenoiseOptions(kernel="mean", iterations=1, weighting="uniform"))),
        ("butterworth_global", f"fc.DenoiseOptions(kernel='butterworth_global', cutoff_hz={cutoff:.3f}): "
                               "zero-phase global low-pass",
         lib(_core.DenoiseOptions(kernel="butterworth_global", cutoff_hz=cutoff))),
        ("global mean (numpy)", f"moving average of the global positions over {2 * k + 1} frames",
         lambda: global_mean_filter(noisy_pos, k)),
        ("causal butterworth (scipy)", f"scipy.signal.sosfilt, order {order}, {cutoff:.3f} Hz, one forward pass",
         lambda: causal_butterworth(noisy_pos, rate, cutoff, order)),
    ]
    rows = []
    curves = {}
    for name, desc, fn in variants:
        rec: Dict[str, Any] = dict(variant=name, description=desc, status="ok", message="")
        t0 = time.perf_counter()
        try:
            if fn is None:
                p, dt = np.array(ours.take.positions, dtype=float), t_ours
            else:
                p = fn()
                dt = time.perf_counter() - t0
        except Exception as e:  # noqa: BLE001
            rec.update(status="error", message=_short_error(e), time_s=time.perf_counter() - t0)
            rows.append(rec)
            continue
        lag = velocity_lag(clean_pos, p, rate, max_lag_s)
        curves[name] = dict(lags=lag.pop("lags"), corr=lag.pop("corr"))
        rec.update(rms_mm=rms_error(p, clean_pos), edge_distortion_mm=edge_distortion(p, clean_pos, edges),
                   time_s=dt, **lag)
        rec["_positions"] = p
        rows.append(rec)
    return dict(task="denoise", seed=int(seed), noise=noise, cutoff_hz=cutoff, half_width_frames=k,
                butterworth_order=order, rate=rate, take_frames=int(mm.num_frames), variants=rows,
                lag_curves=curves, _clean=clean_pos, _noisy=noisy_pos)


# --------------------------------------------------------------------------- JSON


def to_jsonable(obj: Any) -> Any:
    """Plain JSON data: NaN/inf -> None, numpy -> Python, keys starting with '_' dropped."""
    if obj is None or isinstance(obj, (bool, str)):
        return obj
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        v = float(obj)
        return v if math.isfinite(v) else None
    if isinstance(obj, np.ndarray):
        return [to_jsonable(v) for v in obj.tolist()]
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items() if not str(k).startswith("_")}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    return str(obj)


# --------------------------------------------------------------------------- Markdown


def md_table(headers: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    out = ["| " + " | ".join(str(h) for h in headers) + " |", "| " + " | ".join("---" for _ in headers) + " |"]
    for r in rows:
        out.append("| " + " | ".join(str(c).replace("|", "\\|").replace("\n", " ") for c in r) + " |")
    return "\n".join(out)


def fmt(x: Any, digits: int = 2) -> str:
    if x is None:
        return "n/a"
    try:
        v = float(x)
    except (TypeError, ValueError):
        return str(x)
    return f"{v:.{digits}f}" if math.isfinite(v) else "n/a"


def fpct(x: Any, digits: int = 1) -> str:
    if x is None or not isinstance(x, (int, float, np.floating)) or not math.isfinite(float(x)):
        return "n/a"
    return f"{100.0 * float(x):.{digits}f}%"


def status_cell(rec: Dict[str, Any]) -> str:
    if rec["status"] == "ok":
        return "ok"
    return rec["message"] if rec["status"] == "unavailable" else f"ERROR: {rec['message']}"


def fill_table_md(result: Dict[str, Any]) -> str:
    """One row per method: mean, std, median, p95 (mm), coverage, time, status."""
    rows = []
    for r in result["methods"]:
        if r["status"] == "ok":
            s = r["stats"]
            rows.append([f"`{r['method']}`", r["kind"], fmt(s["mean_all"]), fmt(s["mean"]), fmt(s["std"]),
                         fmt(s["median"]), fmt(s["p95"]), fpct(s["coverage"]), fmt(r["time_s"], 2), "ok"])
        else:
            rows.append([f"`{r['method']}`", r["kind"], "—", "—", "—", "—", "—", "—", fmt(r["time_s"], 2),
                         status_cell(r)])
    return md_table(["method", "kind", f"mean, unfilled = {UNFILLED_ERROR_MM:g} mm (mm)", "mean of filled (mm)",
                     "std (mm)", "median (mm)", "p95 (mm)", "filled", "time (s)", "status"], rows)


def fill_bins_md(result: Dict[str, Any]) -> str:
    """Mean error (mm) per gap-length bin and boundary/interior, one row per method that ran."""
    labels = result["bins"]
    rows = []
    for r in result["methods"]:
        if r["status"] != "ok":
            continue
        rows.append([f"`{r['method']}`"] + [fmt(r["bins"][b]["mean"]) for b in labels]
                    + [fmt(r["boundary"]["mean"]), fmt(r["interior"]["mean"])])
    ok = [r for r in result["methods"] if r["status"] == "ok"]
    counts = ["samples"] + [str(ok[0]["bins"][b]["n"]) if ok else "" for b in labels]
    counts += [str(ok[0]["boundary"]["n"]) if ok else "", str(ok[0]["interior"]["n"]) if ok else ""]
    rows.append(counts)
    return md_table(["method"] + [f"{b} (mm)" for b in labels] + ["boundary (mm)", "interior (mm)"], rows)


def label_table_md(result: Dict[str, Any]) -> str:
    rows = []
    for name, s in result["labelers"].items():
        swap = (f"{s['swap_samples_right']}/{s['swap_samples_present']}" if "swap_samples_present" in s else "—")
        rows.append([name, fpct(s["precision_samples"], 2), fpct(s["recall_samples"], 2),
                     fpct(s["precision_fragments"], 1), fpct(s["recall_fragments"], 1),
                     f"{s['assigned']}/{s['true_fragments']}", s["wrong_merges"], s["ghosts_assigned"],
                     s["output_samples_wrong"], swap, fmt(s["time_s"], 3)])
    return md_table(["labeler", "precision (samples)", "recall (samples)", "precision (fragments)",
                     "recall (fragments)", "assigned / true fragments", "wrong merges", "ghosts assigned",
                     "output samples ≠ truth", "swap span right", "time (s)"], rows)


def denoise_table_md(result: Dict[str, Any]) -> str:
    rows = []
    for v in result["variants"]:
        if v["status"] != "ok":
            rows.append([v["variant"], "—", "—", "—", "—", "—", status_cell(v)])
            continue
        rows.append([v["variant"], fmt(v["rms_mm"], 3), fmt(v["edge_distortion_mm"], 3),
                     "n/a" if v["lag_frames"] is None else str(v["lag_frames"]), fmt(v["lag_frames_fine"], 2),
                     fmt(v["lag_ms"], 1), fmt(v["peak_corr"], 3)])
    return md_table(["variant", "RMS error (mm)", "edge distortion (mm)", "lag (frames)", "lag (frames, sub-frame)",
                     "lag (ms)", "peak velocity correlation"], rows)


def results_md(result: Dict[str, Any], take_name: str = "", plots: Sequence[str] = ()) -> str:
    """The Markdown report of one run (``results.md``)."""
    lines = [f"# facecap evaluate: {result['task']}" + (f" ({result['protocol']} protocol)" if "protocol" in result
                                                        else "") + (f" on {take_name}" if take_name else ""), ""]
    if "command" in result:
        lines += ["```sh", result["command"], "```", ""]
    lines += ["All errors in mm (the take converted with `take.to_units('mm')`).", ""]
    if result["task"] == "fill" and result["protocol"] == "paper":
        lines += [f"Markers {', '.join(result['markers'])} deleted over frames {result['first']}..{result['last']} "
                  f"({result['frames']} frames, {result['frames'] / result['rate']:.2f} s; "
                  f"{result['deleted_samples']} samples)"
                  + (f"; the protocol's frames {result['asked_frames'][0]}..{result['asked_frames'][1]} were "
                     "clipped to this take" if result.get("clipped") else "") + ".", "", fill_table_md(result), ""]
    elif result["task"] == "fill":
        lines += [f"Seed {result['seed']}: {result['n_events']} events, {len(result['gaps'])} gaps, "
                  f"{result['deleted_samples']} deleted samples; up to {result['max_simultaneous']} markers missing "
                  f"at once (mean {result['mean_simultaneous']:.1f}).", "", "Overall:", "",
                  fill_table_md(result), "", "Mean error by gap length and by marker position:", "",
                  fill_bins_md(result), ""]
    elif result["task"] == "label":
        sw = result["swap"]
        if sw:
            lines += [f"Swap: {sw['a']} <-> {sw['b']} over frames {sw['first']}..{sw['last']}.", ""]
        lines += [f"Threshold {result['threshold_mm']:.2f} mm ({LABEL_THRESHOLD_RATIO} x mean edge).", "",
                  label_table_md(result), ""]
        wrong = [(n, w) for n, s in result["labelers"].items() for w in s["wrong"]]
        if wrong:
            lines += ["Wrong merges:", ""]
            lines += [f"- {n}: {w['fragment']} ({w['truth'] or 'ghost'}, {w['samples']} samples) -> {w['assigned']}"
                      for n, w in wrong]
            lines.append("")
    elif result["task"] == "denoise":
        lines += [f"Noise {result['noise']}, seed {result['seed']}; our cutoff {result['cutoff_hz']:.3f} Hz, "
                  f"half-width {result['half_width_frames']} frames. Lag: peak of the velocity cross-correlation "
                  "with the clean take (positive = behind).", "", denoise_table_md(result), ""]
    for p in plots:
        lines += [f"![{p}]({p})", ""]
    if result.get("plots_skipped"):
        lines += [f"Plots skipped: {result['plots_skipped']}", ""]
    return "\n".join(lines)


# --------------------------------------------------------------------------- plots


def _figure(w: float = 9.0, h: float = 4.5):
    from matplotlib.figure import Figure

    return Figure(figsize=(w, h), dpi=100, layout="constrained")


def _save(fig, path) -> None:
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}.png")
    try:
        fig.savefig(tmp, format="png")
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def _style(method: str) -> Dict[str, Any]:
    """The same colour for a method in every plot; peers dashed, ours thick black."""
    if method == OURS_FILL:
        return dict(color="black", lw=2.0, zorder=5)
    from matplotlib import colormaps

    names = [m for m in ALL_FILL_METHODS if m != OURS_FILL]
    i = names.index(method) if method in names else len(names) + sum(map(ord, method)) % 7
    return dict(color=colormaps["tab20"](i % 20), lw=1.0, alpha=0.9,
                ls="--" if method_kind(method) == "peer" else "-")


def plot_fill_paper(result: Dict[str, Any], path, title: str = "") -> None:
    """Error over the gap's frames per method (mean over the deleted markers), as Park (2010) Fig. 10."""
    fig = _figure()
    ax = fig.subplots()
    frames = np.arange(result["first"], result["last"] + 1)
    for r in result["methods"]:
        if r["status"] != "ok":
            continue
        y = np.array([np.nan if v is None else v for v in r["error_over_frames"]])
        ax.plot(frames, y, label=f"{r['method']} ({fmt(r['stats']['mean'])} mm)", **_style(r["method"]))
    ax.set_xlabel("frame")
    ax.set_ylabel("error (mm), mean over " + ", ".join(result["markers"]))
    ax.set_title(title or f"gap filling, paper protocol: frames {result['first']}..{result['last']}")
    ax.set_yscale("log")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    _save(fig, path)


def plot_fill_random(results: Sequence[Dict[str, Any]], path, title: str = "",
                     points: Optional[Sequence[str]] = None) -> None:
    """The per-bin mean error against gap length (lines) per method, and the
    per-gap mean error (points) of ``points`` (default: ours and the other
    method with the lowest pooled mean); ``results`` may pool several takes/seeds."""
    fig = _figure(10, 5)
    ax = fig.subplots()
    methods = [r["method"] for r in results[0]["methods"] if r["status"] == "ok"]
    centers = [math.sqrt(lo * hi) for lo, hi in GAP_BINS_S]
    if points is None:
        pooled_mean = {}
        for m in methods:
            errs = [next((r.get("_errors") for r in res["methods"] if r["method"] == m and r["status"] == "ok"), None)
                    for res in results]
            if all(e is not None for e in errs):
                e = np.concatenate(errs)
                pooled_mean[m] = float(np.nanmean(e)) if np.isfinite(e).any() else np.inf
        others = [m for m in pooled_mean if m != OURS_FILL]
        points = [OURS_FILL] + ([min(others, key=pooled_mean.get)] if others else [])
    for m in methods:
        xs, ys, errs, bins = [], [], [], []
        for res in results:
            rec = next((r for r in res["methods"] if r["method"] == m and r["status"] == "ok"), None)
            if rec is None:
                continue
            for g, v in zip(res["gaps"], rec["per_gap_mean"]):
                if v is not None:
                    xs.append(g["length_s"])
                    ys.append(v)
            errs.append(rec.get("_errors"))
            bins.append(res.get("_sample_bin"))
        style = _style(m)
        if m in points:
            ax.scatter(xs, ys, s=8, color=style.get("color"), alpha=0.6 if m == OURS_FILL else 0.45,
                       label=f"{m}, per gap", marker="o" if m == OURS_FILL else "^")
        if all(e is not None for e in errs) and all(b is not None for b in bins) and errs:
            e = np.concatenate(errs)
            b = np.concatenate(bins)
            means = [np.nanmean(e[b == k]) if np.isfinite(e[b == k]).any() else np.nan for k in range(len(GAP_BINS_S))]
        else:
            means = [np.nan for _ in GAP_BINS_S]
        ax.plot(centers, means, marker="o", label=f"{m}, bin mean", **style)
    for lo, _hi in GAP_BINS_S[1:]:
        ax.axvline(lo, color="grey", lw=0.5, ls=":")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("gap length (s)")
    ax.set_ylabel("error (mm): points = mean per gap, lines = mean per bin")
    ax.set_title(title or "gap filling, random protocol")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    _save(fig, path)


def plot_label(result: Dict[str, Any], path, names: Sequence[str], title: str = "") -> None:
    """Timeline of fragments per labeler: one row per true marker (ghosts on
    top), each fragment a bar coloured by the marker it was assigned to
    (grey outline: left unassigned; red x: wrong)."""
    from matplotlib import colormaps

    cmap = colormaps["hsv"]
    nm = len(names)
    index = {n: i for i, n in enumerate(names)}
    labelers = list(result["labelers"])
    fig = _figure(11, 7)
    axes = fig.subplots(1, len(labelers), sharey=True, squeeze=False)[0]
    for ax, lname in zip(axes, labelers):
        for i in range(nm):
            ax.axhline(i, color=cmap(i / nm), lw=0.4, alpha=0.5)
        nwrong = 0
        for f in result["fragments"]:
            if f["last"] < f["first"]:
                continue
            y = index[f["truth"]] if f["truth"] is not None else nm + 1
            got = f[lname]
            x0, w = f["first"], f["last"] - f["first"] + 1
            if got is None:
                ax.barh(y, w, left=x0, height=0.7, color="none", edgecolor="grey", lw=0.6)
            else:
                ax.barh(y, w, left=x0, height=0.7, color=cmap(index[got] / nm), lw=0)
                if got != f["truth"]:
                    nwrong += 1
                    ax.plot([x0 + w / 2], [y], marker="x", color="red", ms=7, mew=2)
        if result.get("swap"):
            sw = result["swap"]
            ax.axvspan(sw["first"], sw["last"], color="orange", alpha=0.2)
        s = result["labelers"][lname]
        ax.set_title(f"{lname}: precision {fpct(s['precision_samples'])}, recall {fpct(s['recall_samples'])}, "
                     f"{nwrong} wrong", fontsize=9)
        ax.set_xlabel("frame")
    axes[0].set_yticks(list(range(nm)) + [nm + 1])
    axes[0].set_yticklabels(list(names) + ["ghost"], fontsize=5)
    fig.suptitle(title or "labeling: fragments by true marker (row), coloured by assigned marker; "
                          "orange = swap span", fontsize=10)
    _save(fig, path)


def plot_denoise(result: Dict[str, Any], path, marker: int = 0, title: str = "") -> None:
    """Left: velocity cross-correlation against lag per variant; right: 2 s of one coordinate."""
    fig = _figure(11, 4.5)
    ax1, ax2 = fig.subplots(1, 2)
    rate = result["rate"]
    for name, c in result["lag_curves"].items():
        ax1.plot(1000.0 * np.asarray(c["lags"]) / rate, c["corr"], label=name, lw=2 if name == "ours" else 1)
    ax1.axvline(0, color="grey", lw=0.5)
    ax1.set_xlabel("lag (ms), positive = behind the clean take")
    ax1.set_ylabel("velocity correlation (mean over markers, axes)")
    ax1.legend(fontsize=7)
    ax1.grid(True, alpha=0.3)
    clean = result.get("_clean")
    if clean is not None:
        n = clean.shape[0]
        a = max(0, n // 2 - int(rate))
        b = min(n, a + int(2 * rate))
        t = np.arange(a, b) / rate
        ax2.plot(t, result["_noisy"][a:b, marker, 1], color="lightgrey", lw=0.8, label="noisy input")
        ax2.plot(t, clean[a:b, marker, 1], color="black", lw=1.5, label="clean")
        for v in result["variants"]:
            if v["status"] == "ok" and v["variant"] in ("ours", "causal butterworth (scipy)", "butterworth_global"):
                ax2.plot(t, v["_positions"][a:b, marker, 1], lw=1, label=v["variant"])
        ax2.set_xlabel("time (s)")
        ax2.set_ylabel("y (mm) of marker %d" % marker)
        ax2.legend(fontsize=7)
    fig.suptitle(title or "denoising: lag and a sample trace", fontsize=10)
    _save(fig, path)


def make_plots(result: Dict[str, Any], out_dir, names: Sequence[str], prefix: str = "", title: str = "") -> List[str]:
    """The plots of one result, as PNG files in out_dir; returns their file names.
    Without matplotlib, records why in result['plots_skipped'] and returns []."""
    try:
        import matplotlib  # noqa: F401
    except ImportError as e:
        result["plots_skipped"] = f"matplotlib not installed ({e})"
        return []
    out_dir = Path(out_dir)
    files = []
    if result["task"] == "fill" and result["protocol"] == "paper":
        f = f"{prefix}fill_paper_error_over_frames.png"
        plot_fill_paper(result, out_dir / f, title)
    elif result["task"] == "fill":
        f = f"{prefix}fill_random_error_vs_gap_length.png"
        plot_fill_random([result], out_dir / f, title)
    elif result["task"] == "label":
        f = f"{prefix}label_timeline.png"
        plot_label(result, out_dir / f, names, title)
    else:
        f = f"{prefix}denoise_lag.png"
        plot_denoise(result, out_dir / f, title=title)
    files.append(f)
    return files


# --------------------------------------------------------------------------- run (the CLI's job)


def environment() -> Dict[str, Any]:
    """Date, machine, versions: what a result was measured with."""
    from . import __version__

    return dict(date=_dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M:%S UTC"),
                machine=" ".join(platform.uname()), cpus=os.cpu_count(), python=platform.python_version(),
                numpy=np.__version__, facecap_pcl=__version__, peers=peer_versions())


def run(
    take_path,
    task: str = "fill",
    protocol: str = "paper",
    methods: Optional[Sequence[str]] = None,
    seed: int = 0,
    out_dir="facecap-eval-out",
    *,
    markers: Optional[Sequence[str]] = None,
    events: int = RANDOM_EVENTS,
    force: bool = False,
    read_options: Optional[Dict[str, Any]] = None,
    command: Optional[str] = None,
) -> Dict[str, Any]:
    """Evaluate one take and write ``results.md``, ``results.json`` and the
    plots into a new folder ``out_dir`` (made in a temporary folder beside it
    and renamed; an existing folder is replaced only with ``force`` and only
    if an earlier run made it). Returns the result dict."""
    if task not in TASKS:
        raise ValueError(f"unknown task '{task}' (expected {', '.join(TASKS)})")
    if protocol not in PROTOCOLS:
        raise ValueError(f"unknown protocol '{protocol}' (expected {', '.join(PROTOCOLS)})")
    if task != "fill" and methods:
        raise ValueError('methods=... applies to task="fill" only')
    if markers and not (task == "fill" and protocol == "paper"):
        raise ValueError('markers=... applies to task="fill" with protocol="paper" only')
    out = Path(out_dir)
    check_output_folder(out, force, "evaluate", inputs=[take_path])  # before the work, not after it
    take = read(take_path, **(read_options or {}))
    mm = _mm(take)
    mesh = _core.MarkerMesh.from_take(mm)
    t0 = time.perf_counter()
    if task == "fill" and protocol == "paper":
        result = fill_paper(mm, methods, markers=markers or PAPER_MARKERS, mesh=mesh)
    elif task == "fill":
        result = fill_random(mm, methods, seed=seed, events=events, mesh=mesh)
    elif task == "label":
        result = label_eval(mm, seed=seed, mesh=mesh)
    else:
        result = denoise_eval(mm, seed=seed, mesh=mesh)
    result["run_time_s"] = time.perf_counter() - t0
    result["take"] = dict(path=str(take_path), frames=int(mm.num_frames), markers=int(mm.num_markers),
                          rate=float(mm.rate), units_read=take.units, mean_edge_mm=float(mesh.mean_edge_length))
    if command:
        result["command"] = command
    result["environment"] = environment()
    with new_output_folder(out, force, "evaluate", inputs=[take_path]) as tmp:
        plots = make_plots(result, tmp, list(mm.names), title=f"{Path(str(take_path)).name}: {task}"
                           + (f" ({protocol})" if task == "fill" else ""))
        result["plots"] = plots
        (tmp / "results.json").write_text(json.dumps(to_jsonable(result), indent=2) + "\n")
        (tmp / "results.md").write_text(results_md(result, Path(str(take_path)).name, plots))
    return result


def summary_lines(result: Dict[str, Any]) -> List[str]:
    """A few lines for the terminal."""
    lines = []
    if result["task"] == "fill":
        for r in result["methods"]:
            if r["status"] == "ok":
                s = r["stats"]
                lines.append(f"  {r['method']:<16} mean {fmt(s['mean'])} ± {fmt(s['std'])} mm, median "
                             f"{fmt(s['median'])}, p95 {fmt(s['p95'])}, filled {fpct(s['coverage'])}")
            else:
                lines.append(f"  {r['method']:<16} {status_cell(r)}")
    elif result["task"] == "label":
        for n, s in result["labelers"].items():
            lines.append(f"  {n:<6} precision {fpct(s['precision_samples'], 2)}, recall {fpct(s['recall_samples'], 2)} "
                         f"(samples); {s['wrong_merges']} wrong merges")
    else:
        for v in result["variants"]:
            if v["status"] == "ok":
                lines.append(f"  {v['variant']:<28} RMS {fmt(v['rms_mm'], 3)} mm, edge {fmt(v['edge_distortion_mm'], 3)} "
                             f"mm, lag {fmt(v['lag_ms'], 1)} ms")
            else:
                lines.append(f"  {v['variant']:<28} {status_cell(v)}")
    return lines
