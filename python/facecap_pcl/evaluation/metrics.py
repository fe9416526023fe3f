# SPDX-License-Identifier: MIT
"""Error metrics of the evaluation: errors and their statistics, RMS, edge distortion, velocity lag, labeling scores."""

from __future__ import annotations

import math
from typing import Any, Dict, Iterable, List, Optional, Sequence, Tuple

import numpy as np

GAP_BINS_S: Tuple[Tuple[float, float], ...] = ((0.1, 0.5), (0.5, 1.0), (1.0, 2.0), (2.0, 3.0), (3.0, 5.0))
# A deleted sample that a method leaves unfilled counts as this error in
# ``mean_all``: a refusal is a failure, not a sample to drop from the mean.
UNFILLED_ERROR_MM = 50.0
MAX_LAG_S = 0.5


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
    out = {
        "n": n,
        "filled": int(e.size),
        "unfilled": int(n - e.size),
        "coverage": float(e.size / n) if n else float("nan"),
        "mean_all": float(np.where(ok, err, UNFILLED_ERROR_MM).mean()) if n else float("nan"),
    }
    if e.size:
        out.update(
            mean=float(e.mean()),
            std=float(e.std()),
            median=float(np.median(e)),
            p95=float(np.percentile(e, 95)),
            max=float(e.max()),
        )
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
    x = vr[max_lag : n - max_lag]
    for i, lag in enumerate(lags):
        y = ve[max_lag + lag : n - max_lag + lag]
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
        return dict(
            lag_frames=None,
            lag_frames_fine=float("nan"),
            lag_ms=float("nan"),
            peak_corr=float("nan"),
            lags=lags.tolist(),
            corr=corr.tolist(),
        )
    i = int(np.nanargmax(corr))
    fine = float(lags[i])
    if 0 < i < len(lags) - 1 and np.isfinite(corr[i - 1]) and np.isfinite(corr[i + 1]):
        a, b, c = corr[i - 1], corr[i], corr[i + 1]
        den = a - 2.0 * b + c
        if den < 0:
            fine += float(0.5 * (a - c) / den)
    return dict(
        lag_frames=int(lags[i]),
        lag_frames_fine=fine,
        lag_ms=1000.0 * fine / rate,
        peak_corr=float(corr[i]),
        lags=lags.tolist(),
        corr=corr.tolist(),
    )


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


def score_labeling(
    assign: Dict[str, str],
    ident: Dict[str, np.ndarray],
    names: Sequence[str],
    out_pos: np.ndarray,
    clean_pos: np.ndarray,
) -> Dict[str, Any]:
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
            wrong.append(
                dict(fragment=f, assigned=mname, truth=None if t is None else names[t], samples=int((v >= -1).sum()))
            )
    ghosts = [f for f, t in truth_frag.items() if t is None]
    present = np.isfinite(out_pos).all(axis=2)
    with np.errstate(invalid="ignore"):
        bad = present & ~(np.abs(out_pos - clean_pos) <= 1e-6).all(axis=2)
    return dict(
        fragments=len(ident),
        true_fragments=n_true,
        ghosts=len(ghosts),
        assigned=len(assign),
        precision_samples=right_samples / assigned_samples if assigned_samples else float("nan"),
        recall_samples=right_samples / true_samples if true_samples else float("nan"),
        precision_fragments=right_frags / len(assign) if assign else float("nan"),
        recall_fragments=right_frags / n_true if n_true else float("nan"),
        assigned_samples=assigned_samples,
        right_samples=right_samples,
        true_samples=true_samples,
        right_fragments=right_frags,
        wrong_merges=len(wrong),
        ghosts_assigned=sum(1 for f in assign if truth_frag[f] is None),
        wrong=wrong,
        output_samples_wrong=int(bad.sum()),
    )
