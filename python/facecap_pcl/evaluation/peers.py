# SPDX-License-Identifier: MIT
"""The methods ours is compared with: the library's fill methods, the peers' adapters and the baselines."""

from __future__ import annotations

import importlib
import sys
import time
from dataclasses import dataclass, field
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from .. import _core
from .metrics import gap_runs
from .records import ARRAY, Record, short_error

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
            out[name] = f"not available ({short_error(e)})"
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
    return np.isfinite(pos[lo : hi + 1]).all(axis=(0, 2))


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


def _gapfill_spline(gf, pos, est, missing, m, mesh) -> None:
    col = pos[:, m].copy()
    gf.fill_marker_gap_interp(col)
    est[:, m] = col


def _gapfill_windowed(kind: str):
    """gapfill's pattern or rigid fill, gap by gap over the window up to the neighbouring gaps."""

    def fill(gf, pos, est, missing, m, mesh) -> None:
        for a, b, lo, hi in _gap_windows(missing[:, m]):
            tgt = pos[lo : hi + 1, m].copy()
            if kind == "pattern":
                j = _donor(mesh, pos, m, a, b)
                if j is None:
                    continue
                gf.fill_marker_gap_pattern(tgt, pos[lo : hi + 1, j].copy())
            else:
                cl = _cluster(mesh, pos, m, a, b)
                if len(cl) < 3:
                    continue
                gf.fill_marker_gap_rbt(tgt, np.stack([pos[lo : hi + 1, j] for j in cl]).copy())
            est[a : b + 1, m] = tgt[a - lo : b - lo + 1]

    return fill


_GAPFILL = {"spline": _gapfill_spline, "pattern": _gapfill_windowed("pattern"), "rigid": _gapfill_windowed("rigid")}
_KTK_KINDS = ("linear", "cubic", "cluster")


def _import_peer(lib: str):
    """The peer's module; one that cannot be imported is a peer unavailable, not an error."""
    try:
        return import_gapfill() if lib == "gapfill" else import_ktk()
    except Exception as e:  # noqa: BLE001
        name = "gapfill" if lib == "gapfill" else "kineticstoolkit"
        raise _PeerUnavailable(f"{name} not available ({short_error(e)})") from e


def _ktk_interpolate(ktk, kind, pos, est, markers, names, t) -> None:
    ts = ktk.TimeSeries(time=t)
    for m in markers:
        ts.data[names[m]] = pos[:, m].copy()
    out = ts.fill_missing_samples(0, method=kind)
    for m in markers:
        est[:, m] = out.data[names[m]]


def _ktk_cluster(ktk, pos, est, missing, markers, names, t, mesh) -> None:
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
            gap = ktk.TimeSeries(time=t[a : b + 1])
            for j in members:
                gap.data[names[j]] = homo[a : b + 1, j].copy()
            rec = ktk.kinematics.track_cluster(gap, cluster)
            est[a : b + 1, m] = np.asarray(rec.data[names[m]])[:, :3]


def _peer_fill(method: str, damaged: "_core.Take", mesh) -> np.ndarray:
    lib, kind = method.split(".", 1)
    if kind not in {"gapfill": _GAPFILL, "ktk": _KTK_KINDS}.get(lib, ()):
        raise ValueError(f"unknown peer method '{method}'")
    pos = np.array(damaged.positions, dtype=float)
    est = pos.copy()
    missing = ~np.isfinite(pos).all(axis=2)
    markers = [m for m in range(pos.shape[1]) if missing[:, m].any()]
    module = _import_peer(lib)
    if lib == "gapfill":
        for m in markers:
            _GAPFILL[kind](module, pos, est, missing, m, mesh)
        return est
    names = list(damaged.names)
    t = np.arange(pos.shape[0]) / float(damaged.rate)
    if kind == "cluster":
        _ktk_cluster(module, pos, est, missing, markers, names, t, mesh)
    else:
        _ktk_interpolate(module, kind, pos, est, markers, names, t)
    return est


def _peer_fill_over_mesh(method: str, damaged: "_core.Take", mesh) -> np.ndarray:
    """A peer's fill of the mesh's markers (the peers' adapters index markers
    as the mesh does); the take's markers the mesh leaves out stay as they are."""
    if list(mesh.names) == list(damaged.names):
        return _peer_fill(method, damaged, mesh)
    out = np.array(damaged.positions, dtype=float)
    cols = [damaged.marker_index(n) for n in mesh.names]
    out[:, cols] = _peer_fill(method, damaged.select(list(mesh.names)), mesh)
    return out


@dataclass
class FillRun(Record):
    """One method's fill of a damaged take: how it went, and the filled positions."""

    method: str
    kind: str
    status: str = "ok"  # 'ok', 'unavailable' or 'error'
    message: str = ""
    time_s: float = float("nan")
    positions: Optional[np.ndarray] = field(default=None, metadata=ARRAY)  # None unless ok


def _unavailable(method: str, kind: str) -> Optional[str]:
    """Why ``method`` cannot run here (imported outside the timing: kineticstoolkit alone takes seconds), or None."""
    if kind == "peer":
        try:
            _import_peer(method.split(".", 1)[0])
        except _PeerUnavailable as e:
            return str(e)
        return None
    if method not in _core.FILL_METHODS:
        return f"not a fill method of this build (it has {', '.join(_core.FILL_METHODS)})"
    return None


def _fill_positions(method: str, kind: str, damaged: "_core.Take", mesh) -> np.ndarray:
    if kind == "peer":
        return _peer_fill_over_mesh(method, damaged, mesh)
    res = _core.fill_gaps(damaged, mesh, _core.GapFillOptions(method=method))
    return np.array(res.take.positions, dtype=float)


def run_fill(method: str, damaged: "_core.Take", mesh) -> FillRun:
    """Fill ``damaged`` with one method; a method that is not available or
    fails is a :class:`FillRun` with its status and message, never a crash."""
    rec = FillRun(method=method, kind=method_kind(method))
    why = _unavailable(method, rec.kind)
    if why is not None:
        rec.status, rec.message, rec.time_s = "unavailable", why, 0.0
        return rec
    t0 = time.perf_counter()
    try:
        rec.positions = _fill_positions(method, rec.kind, damaged, mesh)
    except _PeerUnavailable as e:
        rec.status, rec.message = "unavailable", str(e)
    except Exception as e:  # noqa: BLE001 - a peer that cannot run is a row, not a crash
        rec.status, rec.message = "error", short_error(e)
    rec.time_s = time.perf_counter() - t0
    return rec


# --------------------------------------------------------------------------- baselines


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
        here = present_u[s : e + 1, k]
        present = np.isfinite(pos).all(axis=2)
        free = ~(present[s : e + 1][here]).any(axis=0)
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
            seg = s[a : b + 1]
            y[a : b + 1, c], _ = signal.sosfilt(sos, seg, zi=zi * seg[0])
    return y.reshape(x.shape)
