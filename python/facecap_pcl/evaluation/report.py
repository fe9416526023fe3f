# SPDX-License-Identifier: MIT
"""Reports of the evaluation: Markdown tables, plots and the environment a result was measured in."""

from __future__ import annotations

import datetime as _dt
import math
import os
import platform
import subprocess
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np

from .metrics import GAP_BINS_S, UNFILLED_ERROR_MM
from .peers import ALL_FILL_METHODS, OURS_FILL, method_kind, peer_versions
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
    return dict(color=colormaps["tab20"](i % 20), lw=1.0, alpha=0.9, ls="--" if method_kind(method) == "peer" else "-")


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


def plot_fill_random(
    results: Sequence[Dict[str, Any]], path, title: str = "", points: Optional[Sequence[str]] = None
) -> None:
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
            errs = [
                next((r.errors for r in res["methods"] if r["method"] == m and r["status"] == "ok"), None)
                for res in results
            ]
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
            errs.append(rec.errors)
            bins.append(getattr(res, "sample_bin", None))
        style = _style(m)
        if m in points:
            ax.scatter(
                xs,
                ys,
                s=8,
                color=style.get("color"),
                alpha=0.6 if m == OURS_FILL else 0.45,
                label=f"{m}, per gap",
                marker="o" if m == OURS_FILL else "^",
            )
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
        ax.set_title(
            f"{lname}: precision {fpct(s['precision_samples'])}, recall {fpct(s['recall_samples'])}, {nwrong} wrong",
            fontsize=9,
        )
        ax.set_xlabel("frame")
    axes[0].set_yticks(list(range(nm)) + [nm + 1])
    axes[0].set_yticklabels(list(names) + ["ghost"], fontsize=5)
    fig.suptitle(
        title or "labeling: fragments by true marker (row), coloured by assigned marker; orange = swap span",
        fontsize=10,
    )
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
    clean = getattr(result, "clean", None)
    if clean is not None:
        n = clean.shape[0]
        a = max(0, n // 2 - int(rate))
        b = min(n, a + int(2 * rate))
        t = np.arange(a, b) / rate
        ax2.plot(t, result.noisy[a:b, marker, 1], color="lightgrey", lw=0.8, label="noisy input")
        ax2.plot(t, clean[a:b, marker, 1], color="black", lw=1.5, label="clean")
        for v in result["variants"]:
            if v["status"] == "ok" and v["variant"] in ("ours", "causal butterworth (scipy)", "butterworth_global"):
                ax2.plot(t, v.positions[a:b, marker, 1], lw=1, label=v["variant"])
        ax2.set_xlabel("time (s)")
        ax2.set_ylabel("y (mm) of marker %d" % marker)
        ax2.legend(fontsize=7)
    fig.suptitle(title or "denoising: lag and a sample trace", fontsize=10)
    _save(fig, path)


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
