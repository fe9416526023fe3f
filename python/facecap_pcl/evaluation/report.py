# SPDX-License-Identifier: MIT
"""Reports of the evaluation: Markdown tables, plots and the environment a result was measured in."""

from __future__ import annotations

import datetime as _dt
import math
import os
import platform
import subprocess
import zlib
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np

from .metrics import GAP_BINS_S, UNFILLED_ERROR_MM
from .peers import OURS_FILL, method_kind, peer_versions
from .protocols import LABEL_THRESHOLD_RATIO

# The functions below read results with ``result["key"]``: a result record
# and the plain dict of its JSON (``results.json``) alike.


# --------------------------------------------------------------------------- Markdown


def _cell(c: Any, escape: bool) -> str:
    return str(c).replace("|", "\\|").replace("\n", " ") if escape else str(c)


def md_table(headers: Sequence[Any], rows: Sequence[Sequence[Any]], escape: bool = True) -> str:
    """A Markdown table. With ``escape``, a cell's '|' is escaped and a newline
    becomes a space (a message can hold both); without, cells are written as
    they are, for tables whose cells hold Markdown of their own."""
    out = ["| " + " | ".join(str(h) for h in headers) + " |", "| " + " | ".join("---" for _ in headers) + " |"]
    for r in rows:
        out.append("| " + " | ".join(_cell(c, escape) for c in r) + " |")
    return "\n".join(out)


def fmt(x: Any, digits: int = 2, missing: str = "n/a") -> str:
    """A number with ``digits`` decimals; ``missing`` for None, NaN and inf; anything else as str()."""
    if x is None:
        return missing
    try:
        v = float(x)
    except (TypeError, ValueError):
        return str(x)
    return f"{v:.{digits}f}" if math.isfinite(v) else missing


# How many decimals past the asked ones a percentage may grow by before it is
# written as a bound ("> 99.9999%"): enough for one sample in a million.
_PCT_EXTRA_DIGITS = 3


def _rounds_onto_bound(value: float, shown: str) -> bool:
    """Whether ``shown`` (value rounded) reads as exactly 0 % or 100 % while value is not."""
    return (float(shown) == 100.0 and value != 100.0) or (float(shown) == 0.0 and value != 0.0)


def fpct(x: Any, digits: int = 1) -> str:
    """A fraction as a percentage with ``digits`` decimals, never rounded onto
    0 % or 100 % when it is not: 0.9997 is "99.97%", not "100.0%", and 0.0003
    is "0.03%", not "0.0%" (a reader takes "100.0%" for "every one"). Decimals
    are added until the value shows; past ``_PCT_EXTRA_DIGITS`` more it is a
    bound, "> 99.9999%" or "< 0.0001%". "n/a" for None, NaN and inf."""
    if x is None or not isinstance(x, (int, float, np.floating, np.integer)) or not math.isfinite(float(x)):
        return "n/a"
    value = 100.0 * float(x)
    for d in range(digits, digits + _PCT_EXTRA_DIGITS + 1):
        shown = f"{value:.{d}f}"
        if not _rounds_onto_bound(value, shown):
            return f"{shown}%"
    d = digits + _PCT_EXTRA_DIGITS
    step = 10.0**-d
    return f"> {100.0 - step:.{d}f}%" if value > 50.0 else f"< {step:.{d}f}%"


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
            rows.append(
                [
                    f"`{r['method']}`",
                    r["kind"],
                    fmt(s["mean_all"]),
                    fmt(s["mean"]),
                    fmt(s["std"]),
                    fmt(s["median"]),
                    fmt(s["p95"]),
                    fpct(s["coverage"]),
                    fmt(r["time_s"], 2),
                    "ok",
                ]
            )
        else:
            rows.append(
                [f"`{r['method']}`", r["kind"], "—", "—", "—", "—", "—", "—", fmt(r["time_s"], 2), status_cell(r)]
            )
    return md_table(
        [
            "method",
            "kind",
            f"mean, unfilled = {UNFILLED_ERROR_MM:g} mm (mm)",
            "mean of filled (mm)",
            "std (mm)",
            "median (mm)",
            "p95 (mm)",
            "filled",
            "time (s)",
            "status",
        ],
        rows,
    )


def fill_bins_md(result: Dict[str, Any]) -> str:
    """Mean error (mm) per gap-length bin and boundary/interior, one row per method that ran."""
    labels = result["bins"]
    rows = []
    for r in result["methods"]:
        if r["status"] != "ok":
            continue
        rows.append(
            [f"`{r['method']}`"]
            + [fmt(r["bins"][b]["mean"]) for b in labels]
            + [fmt(r["boundary"]["mean"]), fmt(r["interior"]["mean"])]
        )
    ok = [r for r in result["methods"] if r["status"] == "ok"]
    counts = ["samples"] + [str(ok[0]["bins"][b]["n"]) if ok else "" for b in labels]
    counts += [str(ok[0]["boundary"]["n"]) if ok else "", str(ok[0]["interior"]["n"]) if ok else ""]
    rows.append(counts)
    return md_table(["method"] + [f"{b} (mm)" for b in labels] + ["boundary (mm)", "interior (mm)"], rows)


def label_table_md(result: Dict[str, Any]) -> str:
    rows = []
    for name, s in result["labelers"].items():
        swap = f"{s['swap_samples_right']}/{s['swap_samples_present']}" if "swap_samples_present" in s else "—"
        rows.append(
            [
                name,
                fpct(s["precision_samples"], 2),
                fpct(s["recall_samples"], 2),
                fpct(s["precision_fragments"], 1),
                fpct(s["recall_fragments"], 1),
                f"{s['assigned']}/{s['true_fragments']}",
                s["wrong_merges"],
                s["ghosts_assigned"],
                s["output_samples_wrong"],
                swap,
                fmt(s["time_s"], 3),
            ]
        )
    return md_table(
        [
            "labeler",
            "precision (samples)",
            "recall (samples)",
            "precision (fragments)",
            "recall (fragments)",
            "assigned / true fragments",
            "wrong merges",
            "ghosts assigned",
            "output samples ≠ truth",
            "swap span right",
            "time (s)",
        ],
        rows,
    )


def denoise_table_md(result: Dict[str, Any]) -> str:
    rows = []
    for v in result["variants"]:
        if v["status"] != "ok":
            rows.append([v["variant"], "—", "—", "—", "—", "—", status_cell(v)])
            continue
        rows.append(
            [
                v["variant"],
                fmt(v["rms_mm"], 3),
                fmt(v["edge_distortion_mm"], 3),
                "n/a" if v["lag_frames"] is None else str(v["lag_frames"]),
                fmt(v["lag_frames_fine"], 2),
                fmt(v["lag_ms"], 1),
                fmt(v["peak_corr"], 3),
            ]
        )
    return md_table(
        [
            "variant",
            "RMS error (mm)",
            "edge distortion (mm)",
            "lag (frames)",
            "lag (frames, sub-frame)",
            "lag (ms)",
            "peak velocity correlation",
        ],
        rows,
    )


def results_md(result: Dict[str, Any], take_name: str = "", plots: Sequence[str] = ()) -> str:
    """The Markdown report of one run (``results.md``)."""
    lines = [
        f"# facecap evaluate: {result['task']}"
        + (f" ({result['protocol']} protocol)" if "protocol" in result else "")
        + (f" on {take_name}" if take_name else ""),
        "",
    ]
    if "command" in result:
        lines += ["```sh", result["command"], "```", ""]
    lines += ["All errors in mm (the take converted with `take.to_units('mm')`).", ""]
    if result["task"] == "fill" and result["protocol"] == "paper":
        lines += [
            f"Markers {', '.join(result['markers'])} deleted over frames {result['first']}..{result['last']} "
            f"({result['frames']} frames, {result['frames'] / result['rate']:.2f} s; "
            f"{result['deleted_samples']} samples)"
            + (
                f"; the protocol's frames {result['asked_frames'][0]}..{result['asked_frames'][1]} were "
                "clipped to this take"
                if result.get("clipped")
                else ""
            )
            + ".",
            "",
            fill_table_md(result),
            "",
        ]
    elif result["task"] == "fill":
        lines += [
            f"Seed {result['seed']}: {result['n_events']} events, {len(result['gaps'])} gaps, "
            f"{result['deleted_samples']} deleted samples; up to {result['max_simultaneous']} markers missing "
            f"at once (mean {result['mean_simultaneous']:.1f}).",
            "",
            "Overall:",
            "",
            fill_table_md(result),
            "",
            "Mean error by gap length and by marker position:",
            "",
            fill_bins_md(result),
            "",
        ]
    elif result["task"] == "label":
        sw = result["swap"]
        if sw:
            lines += [f"Swap: {sw['a']} <-> {sw['b']} over frames {sw['first']}..{sw['last']}.", ""]
        lines += [
            f"Threshold {result['threshold_mm']:.2f} mm ({LABEL_THRESHOLD_RATIO} x mean edge).",
            "",
            label_table_md(result),
            "",
        ]
        wrong = [(n, w) for n, s in result["labelers"].items() for w in s["wrong"]]
        if wrong:
            lines += ["Wrong merges:", ""]
            lines += [
                f"- {n}: {w['fragment']} ({w['truth'] or 'ghost'}, {w['samples']} samples) -> {w['assigned']}"
                for n, w in wrong
            ]
            lines.append("")
    elif result["task"] == "denoise":
        lines += [
            f"Noise {result['noise']}, seed {result['seed']}; our cutoff {result['cutoff_hz']:.3f} Hz, "
            f"half-width {result['half_width_frames']} frames. Lag: peak of the velocity cross-correlation "
            "with the clean take (positive = behind).",
            "",
            denoise_table_md(result),
            "",
        ]
    for p in plots:
        lines += [f"![{p}]({p})", ""]
    if result.get("plots_skipped"):
        lines += [f"Plots skipped: {result['plots_skipped']}", ""]
    return "\n".join(lines)


def summary_lines(result: Dict[str, Any]) -> List[str]:
    """A few lines for the terminal."""
    lines = []
    if result["task"] == "fill":
        for r in result["methods"]:
            if r["status"] == "ok":
                s = r["stats"]
                lines.append(
                    f"  {r['method']:<16} mean {fmt(s['mean'])} ± {fmt(s['std'])} mm, median "
                    f"{fmt(s['median'])}, p95 {fmt(s['p95'])}, filled {fpct(s['coverage'])}"
                )
            else:
                lines.append(f"  {r['method']:<16} {status_cell(r)}")
    elif result["task"] == "label":
        for n, s in result["labelers"].items():
            lines.append(
                f"  {n:<6} precision {fpct(s['precision_samples'], 2)}, recall {fpct(s['recall_samples'], 2)} "
                f"(samples); {s['wrong_merges']} wrong merges"
            )
    else:
        for v in result["variants"]:
            if v["status"] == "ok":
                lines.append(
                    f"  {v['variant']:<28} RMS {fmt(v['rms_mm'], 3)} mm, "
                    f"edge {fmt(v['edge_distortion_mm'], 3)} mm, lag {fmt(v['lag_ms'], 1)} ms"
                )
            else:
                lines.append(f"  {v['variant']:<28} {status_cell(v)}")
    return lines


# --------------------------------------------------------------------------- plots

# One look per fill method and denoising variant, in every plot and panel, so
# that a colour learnt in one figure holds in the next. Ours is black, thick
# and drawn on top. The peers are dashed (gapfill) or dash-dotted (ktk) and
# drawn over the library's solid lines, so a peer whose result equals a
# library method's (gapfill.pattern and pattern) shows as a broken line over
# the solid one instead of hiding it; the colours of such twins contrast.
_OURS_LOOK: Dict[str, Any] = dict(color="black", lw=2.2, marker="o", zorder=10)
_LOOKS: Dict[str, Dict[str, Any]] = {
    OURS_FILL: _OURS_LOOK,
    "park2010": dict(color="#1f77b4", marker="s"),
    "pca_ph2006": dict(color="#ff7f0e", marker="D"),
    "pattern": dict(color="#2ca02c", marker="^"),
    "rigid": dict(color="#d62728", marker="v"),
    "gloersen2016": dict(color="#9467bd", marker="P"),
    "linear": dict(color="#8c564b", marker="<"),
    "spline": dict(color="#e377c2", marker=">"),
    "local_neutral": dict(color="#7f7f7f", marker="h"),
    "pca_global": dict(color="#aec7e8", marker="H"),
    "gapfill.spline": dict(color="#bcbd22", marker="X"),
    "gapfill.pattern": dict(color="#393b79", marker="*"),
    "gapfill.rigid": dict(color="#17becf", marker="d"),
    "ktk.linear": dict(color="#7f7f7f", marker="p"),
    "ktk.cubic": dict(color="#8c6d31", marker="x"),
    "ktk.cluster": dict(color="#e6ab02", marker="+"),
    # the denoising variants (protocols.denoise_eval) and the clean reference
    "ours": _OURS_LOOK,
    "noisy input": dict(color="#b0b0b0", lw=0.8, ls=":", marker=None, zorder=2),
    "paper-exact": dict(color="#2ca02c", marker="^"),
    "butterworth_global": dict(color="#d62728", marker="v"),
    "global mean (numpy)": dict(color="#9467bd", marker="P", ls="--"),
    "causal butterworth (scipy)": dict(color="#1f77b4", marker="s", ls="--"),
    "clean": dict(color="#88ccee", lw=5.0, alpha=0.8, marker=None, zorder=1),
}
_PEER_LINESTYLES = {"gapfill": "--", "ktk": "-."}
# for a name not in _LOOKS: a colour and marker picked by a stable hash of it
_FALLBACK_COLORS = ["#4e79a7", "#f28e2b", "#59a14f", "#e15759", "#76b7b2", "#edc948", "#b07aa1"]
_FALLBACK_MARKERS = ["o", "s", "^", "v", "D", "P", "X"]
# markers every this fraction of the axes' diagonal, shifted per line so that
# the markers of lines lying on each other sit side by side
_MARKER_STEP = 0.12


def _style(method: str) -> Dict[str, Any]:
    """The look (colour, line style and width, marker, drawing order) of a fill
    method or denoising variant: the same in every plot and panel."""
    base = dict(lw=1.2, ls="-", alpha=0.9, zorder=3, ms=5)
    if method_kind(method) == "peer":
        base.update(ls=_PEER_LINESTYLES.get(method.split(".")[0], "--"), zorder=4)
    look = _LOOKS.get(method)
    if look is None:
        h = zlib.crc32(method.encode())
        look = dict(color=_FALLBACK_COLORS[h % len(_FALLBACK_COLORS)], marker=_FALLBACK_MARKERS[h % 7])
    return {**base, **look}


def _plot_method(ax, x, y, method: str, label: str, slot: int, slots: int, every: bool = False):
    """One line of a method in its look; markers every _MARKER_STEP, offset by
    its slot of ``slots``, or on every point with ``every``."""
    markevery = None if every else (_MARKER_STEP * (slot % slots) / slots, _MARKER_STEP)
    (line,) = ax.plot(x, y, label=label, markevery=markevery, **_style(method))
    return line


def _plain_number(v: float, _pos: Any = None) -> str:
    """0.01, 0.5, 1, 20: a tick as people write it, not 10⁻² or 2×10⁻¹."""
    return np.format_float_positional(float(v), trim="-")


def _log_ticks(lo: float, hi: float) -> List[float]:
    """Ticks 1, 2, 5 per decade within [lo, hi] when it spans at most two
    decades, else 1 per decade (more would crowd the labels)."""
    lo, hi = max(lo, 1e-12), max(hi, 1e-12)
    mantissas = (1.0, 2.0, 5.0) if math.log10(hi / lo) <= 2.0 else (1.0,)
    decades = range(math.floor(math.log10(lo)), math.ceil(math.log10(hi)) + 1)
    return [float(f"{m}e{k}") for k in decades for m in mantissas if lo <= float(f"{m}e{k}") <= hi]


def _plain_log_axis(axis, ticks: Optional[Sequence[float]] = None, unit: str = "") -> None:
    """A log axis labelled at ``ticks`` (default: _log_ticks of its limits) in
    plain numbers, with ``unit`` after each ("0.5 s"); no labels on minor ticks."""
    from matplotlib.ticker import FixedLocator, FuncFormatter, NullFormatter

    if ticks is None:
        ticks = _log_ticks(*sorted(axis.get_view_interval()))
    suffix = f" {unit}" if unit else ""
    axis.set_major_locator(FixedLocator(list(ticks)))
    axis.set_major_formatter(FuncFormatter(lambda v, pos: _plain_number(v) + suffix))
    axis.set_minor_formatter(NullFormatter())


def _legend_outside(fig, axes: Sequence[Any], title: str = "") -> None:
    """One legend for the figure, right of the plots (never over data), an entry per label once."""
    handles: Dict[str, Any] = {}
    for ax in axes:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            handles.setdefault(lab, h)
    fig.legend(list(handles.values()), list(handles), loc="outside right upper", fontsize=7, title=title or None)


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


def _ok_methods(result: Dict[str, Any]) -> List[Dict[str, Any]]:
    return [r for r in result["methods"] if r["status"] == "ok"]


def plot_fill_paper(result: Dict[str, Any], path, title: str = ""):
    """Error over the gap's frames per method (mean over the deleted markers),
    as Park (2010) Fig. 10. Returns the Figure."""
    fig = _figure(11, 4.8)
    ax = fig.subplots()
    frames = np.arange(result["first"], result["last"] + 1)
    ok = _ok_methods(result)
    for slot, r in enumerate(ok):
        y = np.array([np.nan if v is None else v for v in r["error_over_frames"]])
        _plot_method(ax, frames, y, r["method"], f"{r['method']} ({fmt(r['stats']['mean'])} mm)", slot, len(ok))
    ax.set_xlabel("frame")
    ax.set_ylabel("error (mm), mean over " + ", ".join(result["markers"]))
    ax.set_title(title or f"gap filling, paper protocol: frames {result['first']}..{result['last']}")
    ax.set_yscale("log")
    _plain_log_axis(ax.yaxis)
    ax.grid(True, alpha=0.3)
    _legend_outside(fig, [ax], "method (mean error)")
    _save(fig, path)
    return fig


def _best_other_pooled(results: Sequence[Dict[str, Any]], methods: Sequence[str]) -> List[str]:
    """Ours and the other method with the lowest mean error pooled over results."""
    pooled_mean = {}
    for m in methods:
        errs = [
            next((r.errors for r in res["methods"] if r["method"] == m and r["status"] == "ok"), None)
            for res in results
        ]
        if all(e is not None for e in errs):
            e = np.concatenate(errs)
            pooled_mean[m] = float(np.nanmean(e)) if np.isfinite(e).any() else np.inf
    others = [m for m in pooled_mean if m != OURS_FILL]
    return [OURS_FILL] + ([min(others, key=pooled_mean.get)] if others else [])


def plot_fill_random(results: Sequence[Dict[str, Any]], path, title: str = "", points: Optional[Sequence[str]] = None):
    """The per-bin mean error against gap length (lines) per method, and the
    per-gap mean error (points) of ``points`` (default: ours and the other
    method with the lowest pooled mean); ``results`` may pool several
    takes/seeds. A method's bin means sit a little left or right of the bin's
    centre, the same shift in every bin, so equal means do not cover each
    other. Returns the Figure."""
    fig = _figure(12, 5.5)
    ax = fig.subplots()
    methods = [r["method"] for r in _ok_methods(results[0])]
    centers = np.array([math.sqrt(lo * hi) for lo, hi in GAP_BINS_S])
    if points is None:
        points = _best_other_pooled(results, methods)
    for slot, m in enumerate(methods):
        xs, ys, errs, bins = [], [], [], []
        for res in results:
            rec = next((r for r in res["methods"] if r["method"] == m and r["status"] == "ok"), None)
            if rec is None:
                continue
            for g, v in zip(res["gaps"], rec["per_gap_mean"]):
                if v is not None:
                    xs.append(g["length_s"])
                    ys.append(v)
            errs.append(rec.errors)
            bins.append(getattr(res, "sample_bin", None))
        style = _style(m)
        if m in points:
            ax.scatter(
                xs,
                ys,
                s=8,
                color=style["color"],
                alpha=0.5 if m == OURS_FILL else 0.4,
                label=f"{m}, per gap",
                marker=style["marker"],
                zorder=1,
                linewidths=0,
            )
        if all(e is not None for e in errs) and all(b is not None for b in bins) and errs:
            e = np.concatenate(errs)
            b = np.concatenate(bins)
            means = [np.nanmean(e[b == k]) if np.isfinite(e[b == k]).any() else np.nan for k in range(len(GAP_BINS_S))]
        else:
            means = [np.nan for _ in GAP_BINS_S]
        dodge = math.exp(0.02 * (slot - (len(methods) - 1) / 2))
        _plot_method(ax, centers * dodge, means, m, f"{m}, bin mean", slot, len(methods), every=True)
    for lo, _hi in GAP_BINS_S[1:]:
        ax.axvline(lo, color="grey", lw=0.5, ls=":")
    ax.set_xscale("log")
    ax.set_yscale("log")
    # the protocol's whole range of gap lengths, whatever lengths this run drew
    ax.set_xlim(0.9 * GAP_BINS_S[0][0], 1.1 * GAP_BINS_S[-1][1])
    _plain_log_axis(ax.xaxis, sorted({t for b in GAP_BINS_S for t in b}), "s")
    _plain_log_axis(ax.yaxis)
    ax.set_xlabel("gap length (s); dotted lines = bin edges")
    ax.set_ylabel("error (mm): points = mean per gap, lines = mean per bin")
    ax.set_title(title or "gap filling, random protocol")
    ax.grid(True, alpha=0.3)
    _legend_outside(fig, [ax])
    _save(fig, path)
    return fig


def plot_label(result: Dict[str, Any], path, names: Sequence[str], title: str = ""):
    """Timeline of fragments per labeler: one row per true marker (ghosts on
    top), each fragment a bar coloured by the marker it was assigned to
    (grey outline: left unassigned; red x: wrong). Returns the Figure."""
    from matplotlib import colormaps

    cmap = colormaps["hsv"]
    nm = len(names)
    index = {n: i for i, n in enumerate(names)}
    labelers = list(result["labelers"])
    fig = _figure(11, 8.5)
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
        ax.set_title(
            f"{lname}: precision {fpct(s['precision_samples'])}, recall {fpct(s['recall_samples'])}, {nwrong} wrong",
            fontsize=9,
        )
        ax.set_xlabel("frame")
    axes[0].set_yticks(list(range(nm)) + [nm + 1])
    axes[0].set_yticklabels(list(names) + ["ghost"], fontsize=6.5)
    fig.suptitle(
        title or "labeling: fragments by true marker (row), coloured by assigned marker; orange = swap span",
        fontsize=10,
    )
    _save(fig, path)
    return fig


# the variants drawn over the sample trace besides the noisy input and the clean take
TRACE_VARIANTS = ("ours", "causal butterworth (scipy)", "butterworth_global")


def plot_denoise(result: Dict[str, Any], path, marker: int = 0, title: str = ""):
    """Left: velocity cross-correlation against lag per variant; right: 2 s of
    one coordinate. A variant has one look in both panels and one legend
    entry. Returns the Figure."""
    fig = _figure(12, 4.8)
    ax1, ax2 = fig.subplots(1, 2)
    rate = result["rate"]
    curves = result["lag_curves"]
    for slot, (name, c) in enumerate(curves.items()):
        _plot_method(ax1, 1000.0 * np.asarray(c["lags"]) / rate, c["corr"], name, name, slot, len(curves))
    ax1.axvline(0, color="grey", lw=0.5)
    ax1.set_xlabel("lag (ms), positive = behind the clean take")
    ax1.set_ylabel("velocity correlation (mean over markers, axes)")
    ax1.grid(True, alpha=0.3)
    clean = getattr(result, "clean", None)
    if clean is not None:
        n = clean.shape[0]
        a = max(0, n // 2 - int(rate))
        b = min(n, a + int(2 * rate))
        t = np.arange(a, b) / rate
        ax2.plot(t, result.noisy[a:b, marker, 1], label="noisy input", **_style("noisy input"))
        ax2.plot(t, clean[a:b, marker, 1], label="clean", **_style("clean"))
        slots = list(curves) or list(TRACE_VARIANTS)
        shown = [clean[a:b, marker, 1]]
        for v in result["variants"]:
            if v["status"] == "ok" and v["variant"] in TRACE_VARIANTS:
                slot = slots.index(v["variant"]) if v["variant"] in slots else 0
                shown.append(v.positions[a:b, marker, 1])
                _plot_method(ax2, t, shown[-1], v["variant"], v["variant"], slot, len(slots))
        # the range of the clean and filtered traces: a spike of the noisy
        # input runs off the panel instead of squashing what is compared
        lo, hi = np.nanmin(np.concatenate(shown)), np.nanmax(np.concatenate(shown))
        if np.isfinite(lo) and np.isfinite(hi) and hi > lo:
            pad = 0.15 * (hi - lo)
            ax2.set_ylim(lo - pad, hi + pad)
        ax2.set_xlabel("time (s)")
        ax2.set_ylabel(f"y (mm) of marker {marker}")
        ax2.grid(True, alpha=0.3)
    _legend_outside(fig, [ax1, ax2], "variant")
    fig.suptitle(title or "denoising: lag and a sample trace", fontsize=10)
    _save(fig, path)
    return fig


def plots_unavailable() -> Optional[str]:
    """Why plots cannot be made here (matplotlib missing), or None."""
    try:
        import matplotlib  # noqa: F401
    except ImportError as e:
        return f"matplotlib not installed ({e})"
    return None


def make_plots(result: Dict[str, Any], out_dir, names: Sequence[str], prefix: str = "", title: str = "") -> List[str]:
    """The plots of one result, as PNG files in out_dir; returns their file names.
    Without matplotlib (see :func:`plots_unavailable`), returns []."""
    if plots_unavailable() is not None:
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


# --------------------------------------------------------------------------- environment


def environment() -> Dict[str, Any]:
    """Date, machine, versions: what a result was measured with."""
    from .. import __version__

    return dict(
        date=_dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M:%S UTC"),
        machine=" ".join(platform.uname()),
        cpus=os.cpu_count(),
        python=platform.python_version(),
        numpy=np.__version__,
        facecap_pcl=__version__,
        peers=peer_versions(),
    )


def command_output(args: Sequence[str]) -> str:
    """A command's stripped output, "" if it cannot run or fails."""
    try:
        return subprocess.run(list(args), capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return ""


def machine_info() -> Tuple[str, str]:
    """(``uname -a``, ``nproc``) of this machine, from Python where the commands are missing."""
    return (
        command_output(["uname", "-a"]) or " ".join(platform.uname()),
        command_output(["nproc"]) or str(os.cpu_count()),
    )
