# SPDX-License-Identifier: MIT
"""Evaluate the cleaning stages of facecap_pcl on the four AnimFace takes.

Writes one Markdown document (default ``docs/cleaning.md``) with four sections,
every number in it computed by this script from the installed package:

1. Paper protocol (gap filling): Chin_L2 and Chin_R2 deleted over frames
   200..700, filled with each method; mean and standard deviation of the 3-D
   error at the deleted samples (as Table 1 of Park 2010), against the bars of
   the numpy prototype.
2. Labeling: simulated occlusions and ghost points (``fc.simulate.fragment``),
   "standard" and "heavy" scenarios, several seeds; share of true-fragment
   samples joined to the right marker, wrong merges, ghosts left alone, time.
3. Denoising: Gaussian noise plus spikes (``fc.simulate.add_noise``); RMS error
   to the original, edge-length distortion over the marker mesh, spike
   detection recall/precision, for our filter, the paper-exact filter and
   baselines including a global low-pass at the same cutoff.
4. Fast head motion: the same noisy takes under a rigid, sinusoidal head
   rotation about the vertical axis; ours vs the global low-pass vs the
   paper-exact filter.

All errors are in mm. Usage::

    .venv/bin/python tools/eval_cleaning.py --out docs/cleaning.md [--seeds 5] [--quick]
"""

from __future__ import annotations

import argparse
import datetime as _dt
import os
import platform
import sys
import time
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

import facecap_pcl as fc
from _docgen import command_line, core_build, git_head
from facecap_pcl.evaluation import edge_distortion, fmt, fpct, machine_info, md_table, rms_error

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DATA = os.path.join(REPO, "data", "animface")
TAKES = ["Jaw", "Cheeks", "Eyebrows", "Nose"]

# Section 1: deleted markers and frames (inclusive), and the numpy prototype's bars (mm).
GAP_MARKERS = ["Chin_L2", "Chin_R2"]
GAP_FIRST, GAP_LAST = 200, 700
PROTOTYPE_BAR_MM = {"Jaw": 2.24, "Cheeks": 3.90, "Eyebrows": 0.45, "Nose": 1.82}
FILL_METHODS = ["local", "park2010", "linear", "spline"]

# Section 2: labeling scenarios.
SCENARIOS = {
    "standard": {},
    "heavy": dict(gaps_per_minute=8.0, ghosts_per_minute=20.0, ghost_distance=(0.55, 1.5)),
}
LABEL_BAR_PCT = 99.5

# Section 3/4: noise model.
NOISE = dict(sigma_mm=1.0, spike_fraction=0.005, spike_mm=10.0)
NOISE_SEED = 0
ROT_AMPLITUDE_DEG = 20.0
ROT_FREQS_HZ = [1.5, 3.0]


# --------------------------------------------------------------------------- helpers


def load_take(name: str) -> "fc.Take":
    """A take converted to mm."""
    return fc.read(os.path.join(DATA, f"{name}MoCap.csv")).to_units("mm")


def pct(x: Optional[float], digits: int = 2) -> str:
    """A value already in percent, written as fpct writes a fraction (never rounded onto 0 % or 100 %)."""
    return fpct(None if x is None else x / 100.0, digits)


def error_above(est: np.ndarray, ref: np.ndarray, rate: float, cutoff_hz: float) -> float:
    """Share of the error's energy (over frames, per marker and axis) above cutoff_hz."""
    e = est - ref
    e = np.where(np.isfinite(e), e, 0.0)
    spec = np.abs(np.fft.rfft(e, axis=0)) ** 2
    freq = np.fft.rfftfreq(e.shape[0], 1.0 / rate)
    total = spec.sum()
    return float(spec[freq > cutoff_hz].sum() / total) if total > 0 else float("nan")


def spike_scores(take: "fc.Take", report, mask: np.ndarray) -> Tuple[float, float, int]:
    """(recall, precision, detections) of the reported spikes against the spike mask."""
    det = np.zeros_like(mask, dtype=bool)
    for s in report.spikes:
        m = s.marker if isinstance(s.marker, int) else take.marker_index(s.marker)
        f = int(s.frame) - int(take.first_frame)
        if 0 <= f < det.shape[0]:
            det[f, m] = True
    n_det = int(det.sum())
    tp = int((det & mask).sum())
    recall = tp / mask.sum() if mask.sum() else float("nan")
    precision = tp / n_det if n_det else float("nan")
    return recall, precision, n_det


def rotate_take(take: "fc.Take", freq_hz: float, amplitude_deg: float, centre: np.ndarray) -> "fc.Take":
    """A copy rotated, frame by frame, about ``centre`` by a(t) = A sin(2 pi f t) about y."""
    out = take.copy()
    p = out.positions
    t = np.arange(p.shape[0]) / take.rate
    a = np.deg2rad(amplitude_deg) * np.sin(2.0 * np.pi * freq_hz * t)
    c, s = np.cos(a), np.sin(a)
    x = p[..., 0] - centre[0]
    z = p[..., 2] - centre[2]
    # R_y(a) = [[c, 0, s], [0, 1, 0], [-s, 0, c]]
    p[..., 0] = c[:, None] * x + s[:, None] * z + centre[0]
    p[..., 2] = -s[:, None] * x + c[:, None] * z + centre[2]
    return out


# --------------------------------------------------------------------------- section 1


def section_gap_filling(takes: Dict[str, "fc.Take"], meshes) -> Tuple[str, dict]:
    rows = []
    summary = {}
    for name, take in takes.items():
        idx = [take.marker_index(m) for m in GAP_MARKERS]
        cut = fc.simulate.cut_gaps(take, GAP_MARKERS, GAP_FIRST, GAP_LAST)
        truth = take.positions[GAP_FIRST : GAP_LAST + 1][:, idx]
        res = {}
        for method in FILL_METHODS:
            out = fc.fill_gaps(cut, meshes[name], fc.GapFillOptions(method=method))
            est = out.take.positions[GAP_FIRST : GAP_LAST + 1][:, idx]
            err = np.linalg.norm(est - truth, axis=2)
            unfilled = int((~np.isfinite(err)).sum())
            e = err[np.isfinite(err)]
            res[method] = (float(e.mean()), float(e.std()), unfilled)
        summary[name] = res
    # table
    headers = ["take"] + [f"{m} mean ± sd" for m in FILL_METHODS] + ["prototype bar (local)", "local beats bar?"]
    for name, res in summary.items():
        bar = PROTOTYPE_BAR_MM[name]
        lm = res["local"][0]
        ok = lm < bar
        verdict = f"pass ({bar - lm:.2f} mm under)" if ok else f"FAIL ({lm - bar:.2f} mm over)"
        cells = []
        for m in FILL_METHODS:
            mean, sd, unfilled = res[m]
            cells.append(f"{mean:.2f} ± {sd:.2f}" + (f" ({unfilled} unfilled)" if unfilled else ""))
        rows.append([name] + cells + [f"{bar:.2f}", verdict])
    mean_row = ["**mean**"] + [f"{np.mean([summary[n][m][0] for n in summary]):.2f}" for m in FILL_METHODS]
    mean_row += [f"{np.mean([PROTOTYPE_BAR_MM[n] for n in summary]):.2f}", ""]
    rows.append(mean_row)

    n_pass = sum(summary[n]["local"][0] < PROTOTYPE_BAR_MM[n] for n in summary)
    best = {n: min(FILL_METHODS, key=lambda m: summary[n][m][0]) for n in summary}
    text = [
        "## 1. Paper protocol: gap filling",
        "",
        f"Each take (in mm) loses {' and '.join(GAP_MARKERS)} over frames {GAP_FIRST}..{GAP_LAST} "
        f"inclusive ({GAP_LAST - GAP_FIRST + 1} frames, {(GAP_LAST - GAP_FIRST + 1) / 60.0:.2f} s at 60 Hz) "
        "with `fc.simulate.cut_gaps`; the gap is filled with each method of `fc.fill_gaps` and the "
        "Euclidean error to the deleted samples is reported as mean ± standard deviation in mm over "
        f"both markers and all {2 * (GAP_LAST - GAP_FIRST + 1)} deleted samples (as Table 1 of Park 2010). "
        "`local` is ours, `park2010` the paper's Eq. 3, `linear` and `spline` are per-marker temporal "
        "interpolation. The bar is the numpy prototype's mean error for `local`; `local` must be lower.",
        "",
        md_table(headers, rows, escape=False),
        "",
        f"Result: `local` beats the prototype bar on {n_pass} of {len(summary)} takes. "
        "Lowest mean error per take: " + ", ".join(f"{n} `{best[n]}`" for n in summary) + ".",
        "",
    ]
    return "\n".join(text), summary


# --------------------------------------------------------------------------- section 2


def label_once(take, mesh, scenario: dict, seed: int) -> dict:
    rng = np.random.default_rng(seed)
    fr = fc.simulate.fragment(take, rng, mesh=mesh, **scenario)
    t0 = time.perf_counter()
    res = fc.label(fr.take, mesh, fc.LabelOptions())
    dt = time.perf_counter() - t0
    truth, samples = fr.truth, fr.samples
    true_frags = [f for f, m in truth.items() if m is not None]
    ghosts = [f for f, m in truth.items() if m is None]
    total_true = sum(samples[f] for f in true_frags)
    right = 0
    wrong = 0
    ghost_assigned = set()
    assigned_true = set()
    notes = []
    for a in res.report.assignments:
        t = truth.get(a.fragment)
        if t is not None and a.marker == t:
            right += a.samples
            assigned_true.add(a.fragment)
        else:
            wrong += 1
            if t is None:
                ghost_assigned.add(a.fragment)
            notes.append(
                f"wrong merge: {a.fragment} ({'ghost' if t is None else 'true ' + t}, {a.samples} samples, "
                f"frames {a.first}..{a.last}) joined to {a.marker} at mean distance {a.mean_distance:.1f} mm "
                f"(threshold {res.report.threshold:.1f} mm)"
            )
    for r in res.report.rejections:
        t = truth.get(r.fragment)
        if t is not None:
            notes.append(
                f"unassigned: {r.fragment} (true {t}, {r.samples} samples = "
                f"{fpct(r.samples / total_true, 2)} of the true samples, frames {r.first}..{r.last}): "
                f"\"{r.reason}\""
            )
    # independent check: every labeled sample of the output must equal the original
    out = res.take.positions
    present = np.isfinite(out).all(axis=2)
    bad = present & ~(np.abs(out - take.positions) <= 1e-9 * (1.0 + np.abs(take.positions))).all(axis=2)
    return dict(
        n_true=len(true_frags),
        n_ghost=len(ghosts),
        pct_right=100.0 * right / total_true if total_true else float("nan"),
        wrong=wrong,
        ghosts_left=len(ghosts) - len(ghost_assigned),
        true_unassigned=len(true_frags) - len(assigned_true),
        swaps=len(res.report.swaps),
        bad_samples=int(bad.sum()),
        time=dt,
        notes=notes,
    )


def section_labeling(takes, meshes, seeds: Sequence[int]) -> Tuple[str, dict]:
    summary = {}
    for scen_name, scen in SCENARIOS.items():
        for name, take in takes.items():
            summary[(scen_name, name)] = [label_once(take, meshes[name], scen, s) for s in seeds]

    headers = [
        "scenario",
        "take",
        "true frags",
        "ghosts",
        "% right (min)",
        "% right (mean)",
        "wrong merges",
        "ghosts left unlabeled",
        "true frags unassigned",
        "swap fixes",
        "output samples ≠ truth",
        "time/run (s)",
        "bar met?",
    ]
    rows = []
    verdicts = []
    for scen_name in SCENARIOS:
        agg = []
        for name in takes:
            runs = summary[(scen_name, name)]
            p = [r["pct_right"] for r in runs]
            w = sum(r["wrong"] for r in runs)
            g = sum(r["n_ghost"] for r in runs)
            gl = sum(r["ghosts_left"] for r in runs)
            if scen_name == "standard":
                ok = min(p) >= LABEL_BAR_PCT and w == 0
                why = []
                if min(p) < LABEL_BAR_PCT:
                    why.append(f"min {pct(min(p))} < {LABEL_BAR_PCT}%")
                if w:
                    why.append(f"{w} wrong merges")
                bar = "yes" if ok else "NO (" + "; ".join(why) + ")"
                verdicts.append((name, ok, "; ".join(why)))
            else:
                bar = "(no bar)"
            rows.append(
                [
                    scen_name,
                    name,
                    sum(r["n_true"] for r in runs),
                    g,
                    pct(min(p)),
                    pct(float(np.mean(p))),
                    w,
                    f"{gl}/{g}",
                    sum(r["true_unassigned"] for r in runs),
                    sum(r["swaps"] for r in runs),
                    sum(r["bad_samples"] for r in runs),
                    f"{np.mean([r['time'] for r in runs]):.2f}",
                    bar,
                ]
            )
            agg.extend(runs)
        rows.append(
            [
                scen_name,
                "**all**",
                sum(r["n_true"] for r in agg),
                sum(r["n_ghost"] for r in agg),
                pct(min(r["pct_right"] for r in agg)),
                pct(float(np.mean([r["pct_right"] for r in agg]))),
                sum(r["wrong"] for r in agg),
                f"{sum(r['ghosts_left'] for r in agg)}/{sum(r['n_ghost'] for r in agg)}",
                sum(r["true_unassigned"] for r in agg),
                sum(r["swaps"] for r in agg),
                sum(r["bad_samples"] for r in agg),
                f"{np.mean([r['time'] for r in agg]):.2f}",
                "",
            ]
        )

    n_ok = sum(v[1] for v in verdicts)
    details = []
    for (scen_name, name), runs in summary.items():
        for seed, r in zip(seeds, runs):
            for note in r["notes"]:
                details.append(f"- {scen_name}, {name}, seed {seed}: {note}")
    text = [
        "## 2. Labeling",
        "",
        f"For each take and each seed in {list(seeds)} (`np.random.default_rng(seed)`), "
        "`fc.simulate.fragment` cuts random occlusions into the labeled trajectories (each reappearance "
        "becomes an unlabeled fragment) and adds ghost points that follow a marker at a distance of "
        "`ghost_distance` × the mesh's mean edge length. Scenario *standard* uses the simulator's defaults "
        "(4 gaps/min per marker, gaps 0.1–3 s, 6 ghosts/min, ghost distance 0.7–1.5); *heavy* uses "
        "8 gaps/min, 20 ghosts/min and ghost distance 0.55–1.5. `fc.label` with default options then "
        "joins fragments to markers.",
        "",
        "Metrics, summed or aggregated over seeds: fragment counts; % right = samples of correctly "
        "assigned fragments / samples of all non-ghost fragments (min and mean over seeds); wrong merges = "
        "assignments whose marker differs from the truth, ghosts assigned to any marker included; ghosts "
        "left unlabeled; true fragments left unassigned; swap fixes reported (the simulator adds no swaps, "
        "so any is a false fix); as an independent check, labeled output samples that differ from the "
        "original take; mean `fc.label` time per run. "
        f"Bar (standard scenario): ≥ {LABEL_BAR_PCT}% right on every seed and 0 wrong merges.",
        "",
        md_table(headers, rows, escape=False),
        "",
        f"Result: the standard-scenario bar is met on {n_ok} of {len(verdicts)} takes"
        + (
            "."
            if n_ok == len(verdicts)
            else ": missed on " + ", ".join(f"{v[0]} ({v[2]})" for v in verdicts if not v[1]) + "."
        ),
        "",
        "Every true fragment left unassigned and every wrong merge, with the labeler's reason:",
        "",
        *(details or ["- none"]),
        "",
    ]
    return "\n".join(text), summary


# --------------------------------------------------------------------------- section 3


def denoise_variants(cutoff_hz: float) -> List[Tuple[str, Optional["fc.DenoiseOptions"]]]:
    return [
        ("noisy input", None),
        ("ours (butterworth on d, 5 it.)", fc.DenoiseOptions()),
        ("frames that leave the marker out", fc.DenoiseOptions(target_in_frames=False)),
        ("paper-exact (mean, 1 it., uniform)", fc.DenoiseOptions(kernel="mean", iterations=1, weighting="uniform")),
        ("mean, 5 it.", fc.DenoiseOptions(kernel="mean", iterations=5)),
        ("gaussian", fc.DenoiseOptions(kernel="gaussian")),
        ("butterworth_global (same cutoff)", fc.DenoiseOptions(kernel="butterworth_global", cutoff_hz=cutoff_hz)),
    ]


def mean_window_cutoff(rate: float, half_width_frames: int) -> float:
    """The -3 dB cutoff of the mean window of half-width k (CutoffChoice.MEAN_WINDOW)."""
    return 0.443 * rate / (2 * half_width_frames + 1)


def run_denoise(noisy, mesh, opts):
    t0 = time.perf_counter()
    res = fc.denoise(noisy, mesh, opts)
    return res, time.perf_counter() - t0


def section_denoising(takes, meshes) -> Tuple[str, dict]:
    summary = {}
    cutoffs = {}
    for name, take in takes.items():
        mesh = meshes[name]
        edges = np.asarray(mesh.edges, dtype=int)
        noisy, mask = fc.simulate.add_noise(take, np.random.default_rng(NOISE_SEED), **NOISE)
        ours, dt_ours = run_denoise(noisy, mesh, fc.DenoiseOptions())
        cutoff = ours.report.cutoff_hz
        cutoffs[name] = cutoff
        # The error spectrum is split at one cutoff for every variant and
        # every version of our filter, whose own cutoff follows the noise:
        # the mean window's, which the window kernels share.
        split = mean_window_cutoff(take.rate, ours.report.half_width_frames)
        res = {}

        def scores(p, **rest):
            """A variant's errors against the take, with its spike scores and its run's facts in `rest`."""
            return dict(
                rms=rms_error(p, take.positions),
                edge=edge_distortion(p, take.positions, edges),
                **rest,
                hf=error_above(p, take.positions, take.rate, split),
            )

        for label, opts in denoise_variants(cutoff):
            if opts is None:
                res[label] = scores(noisy.positions, recall=None, precision=None, n_det=None, time=0.0, cutoff=None)
                continue
            if label.startswith("ours"):
                r, dt = ours, dt_ours
            else:
                r, dt = run_denoise(noisy, mesh, opts)
            rec, prec, n_det = spike_scores(take, r.report, mask)
            res[label] = scores(
                r.take.positions,
                recall=rec,
                precision=prec,
                n_det=n_det,
                time=dt,
                cutoff=r.report.cutoff_hz,
                n_spikes=int(mask.sum()),
            )
        summary[name] = res

    labels = [v[0] for v in denoise_variants(0.0)]
    headers = [
        "take",
        "variant",
        "RMS error (mm)",
        "edge distortion (mm)",
        "error energy above cutoff",
        "spike recall",
        "spike precision",
        "spikes flagged / injected",
        "cutoff (Hz)",
        "time (s)",
    ]
    rows = []
    for name, res in summary.items():
        for lab in labels:
            r = res[lab]
            rows.append(
                [
                    name,
                    lab,
                    fmt(r["rms"], 3),
                    fmt(r["edge"], 3),
                    pct(100 * r["hf"], 0),
                    "—" if r["recall"] is None else pct(100 * r["recall"], 1),
                    "—" if r["precision"] is None else pct(100 * r["precision"], 1),
                    "—" if r["n_det"] is None else f"{r['n_det']} / {r['n_spikes']}",
                    "—" if r["cutoff"] is None else f"{r['cutoff']:.3f}",
                    "—" if r["cutoff"] is None else f"{r['time']:.2f}",
                ]
            )
    for lab in labels:
        rows.append(
            [
                "**mean**",
                lab,
                fmt(np.mean([summary[n][lab]["rms"] for n in summary]), 3),
                fmt(np.mean([summary[n][lab]["edge"] for n in summary]), 3),
                pct(100 * np.mean([summary[n][lab]["hf"] for n in summary]), 0),
                "",
                "",
                "",
                "",
                "",
            ]
        )

    # By name: a variant added to the list must not shift what the bars compare.
    def label_of(prefix: str) -> str:
        (found,) = [lab for lab in labels if lab.startswith(prefix)]
        return found

    ours_l, glob_l, noisy_l = label_of("ours"), label_of("butterworth_global"), label_of("noisy input")
    bar_rows = []
    for name, res in summary.items():
        rn, ro = res[noisy_l]["rms"], res[ours_l]["rms"]
        eo, eg = res[ours_l]["edge"], res[glob_l]["edge"]
        ratio = ro / rn
        b1 = ratio <= 0.5
        b2 = eo < eg
        bar_rows.append(
            [
                name,
                f"{rn:.3f} → {ro:.3f} (×{ratio:.3f})",
                ("met" if b1 else "MISSED") + f" ({'under' if b1 else 'over'} the half by {abs(0.5 * rn - ro):.3f} mm)",
                f"{eo:.3f} vs {eg:.3f}",
                ("met" if b2 else "MISSED") + f" ({'lower' if b2 else 'higher'} by {abs(eg - eo):.3f} mm)",
            ]
        )
    n1 = sum(r[2].startswith("met") for r in bar_rows)
    n2 = sum(r[4].startswith("met") for r in bar_rows)
    m_rms_o = np.mean([summary[n][ours_l]["rms"] for n in summary])
    m_rms_g = np.mean([summary[n][glob_l]["rms"] for n in summary])
    m_hf_o = np.mean([summary[n][ours_l]["hf"] for n in summary])
    m_hf_g = np.mean([summary[n][glob_l]["hf"] for n in summary])
    cut_txt = ", ".join(f"{n} {c:.3f} Hz" for n, c in cutoffs.items())
    text = [
        "## 3. Denoising",
        "",
        f"Each take gets `fc.simulate.add_noise(sigma_mm={NOISE['sigma_mm']}, "
        f"spike_fraction={NOISE['spike_fraction']}, "
        f"spike_mm={NOISE['spike_mm']})` with `np.random.default_rng({NOISE_SEED})`: Gaussian noise of 1 mm per "
        "coordinate plus 10 mm spikes in random directions on 0.5% of the samples. Each variant of "
        "`fc.denoise` (default options unless named) is scored against the original take: RMS error = "
        "sqrt(mean over samples of the squared 3-D error); edge distortion = RMS over frames and mesh edges "
        "of (edge length − the original's edge length); spike recall/precision = flagged (marker, frame) "
        "samples in `report.spikes` against the injected spike mask; error energy above cutoff = share of the "
        "error's temporal spectrum (per marker and axis) above the mean window's cutoff (the one the window kernels "
        "share; ours chooses its own from the take's noise), i.e. noise a filter let through. The global low-pass "
        f"`butterworth_global` runs at the cutoff our filter reported (`report.cutoff_hz`: {cut_txt}). "
        "The marker mesh of every section is `MarkerMesh.from_take` of the clean take (its first frame).",
        "",
        md_table(headers, rows, escape=False),
        "",
        "Bars: (a) our RMS error at most half the noisy input's; (b) our edge distortion lower than "
        "`butterworth_global`'s.",
        "",
        md_table(
            ["take", "RMS noisy → ours", "bar (a)", "edge distortion ours vs global", "bar (b)"], bar_rows, escape=False
        ),
        "",
        f"Result: bar (a) met on {n1} of {len(bar_rows)} takes, bar (b) met on {n2} of {len(bar_rows)} takes. "
        f"Without head motion the global low-pass has the lower RMS error (mean {m_rms_g:.3f} vs ours "
        f"{m_rms_o:.3f} mm); {fpct(m_hf_o, 0)} of our error energy lies above the cutoff against "
        f"{fpct(m_hf_g, 0)} for the global filter, so part of the broadband noise passes through our filter.",
        "",
    ]
    return "\n".join(text), summary


# --------------------------------------------------------------------------- section 4


def section_rotation(takes, meshes, freqs: Sequence[float], static: dict) -> Tuple[str, dict]:
    summary = {}
    for name, take in takes.items():
        mesh = meshes[name]
        edges = np.asarray(mesh.edges, dtype=int)
        noisy, _mask = fc.simulate.add_noise(take, np.random.default_rng(NOISE_SEED), **NOISE)
        centre = np.nanmean(take.positions, axis=(0, 1))
        for f in freqs:
            ref = rotate_take(take, f, ROT_AMPLITUDE_DEG, centre)
            nz = rotate_take(noisy, f, ROT_AMPLITUDE_DEG, centre)
            ours = fc.denoise(nz, mesh, fc.DenoiseOptions())
            cutoff = ours.report.cutoff_hz
            variants = {
                "noisy input": nz,
                "ours": ours.take,
                "butterworth_global": fc.denoise(
                    nz, mesh, fc.DenoiseOptions(kernel="butterworth_global", cutoff_hz=cutoff)
                ).take,
                "paper-exact": fc.denoise(
                    nz, mesh, fc.DenoiseOptions(kernel="mean", iterations=1, weighting="uniform")
                ).take,
            }
            summary[(name, f)] = {
                k: (rms_error(v.positions, ref.positions), edge_distortion(v.positions, ref.positions, edges))
                for k, v in variants.items()
            }
            summary[(name, f)]["cutoff"] = cutoff
    # static references from section 3
    static_map = {
        "noisy input": "noisy input",
        "ours": "ours (butterworth on d, 5 it.)",
        "butterworth_global": "butterworth_global (same cutoff)",
        "paper-exact": "paper-exact (mean, 1 it., uniform)",
    }
    keys = ["noisy input", "ours", "butterworth_global", "paper-exact"]
    headers = ["take", "head rotation"] + [f"{k} RMS / edge" for k in keys]
    rows = []
    for name in takes:
        if name in static:
            rows.append(
                [name, "none (Section 3)"]
                + [
                    f"{static[name][static_map[k]]['rms']:.3f} / {static[name][static_map[k]]['edge']:.3f}"
                    for k in keys
                ]
            )
        for f in freqs:
            r = summary[(name, f)]
            rows.append(
                [name, f"±{ROT_AMPLITUDE_DEG:.0f}° at {f:g} Hz"] + [f"{r[k][0]:.3f} / {r[k][1]:.3f}" for k in keys]
            )
    for f in freqs:
        rows.append(
            ["**mean**", f"±{ROT_AMPLITUDE_DEG:.0f}° at {f:g} Hz"]
            + [
                f"{np.mean([summary[(n, f)][k][0] for n in takes]):.3f} / "
                f"{np.mean([summary[(n, f)][k][1] for n in takes]):.3f}"
                for k in keys
            ]
        )

    lines = []
    for f in freqs:
        o_r = np.mean([summary[(n, f)]["ours"][0] for n in takes])
        g_r = np.mean([summary[(n, f)]["butterworth_global"][0] for n in takes])
        o_e = np.mean([summary[(n, f)]["ours"][1] for n in takes])
        g_e = np.mean([summary[(n, f)]["butterworth_global"][1] for n in takes])
        n_rms = sum(summary[(n, f)]["ours"][0] < summary[(n, f)]["butterworth_global"][0] for n in takes)
        n_edge = sum(summary[(n, f)]["ours"][1] < summary[(n, f)]["butterworth_global"][1] for n in takes)
        lines.append(
            f"- At {f:g} Hz: ours has lower RMS error than `butterworth_global` on {n_rms} of {len(takes)} takes "
            f"(mean {o_r:.3f} vs {g_r:.3f} mm) and lower edge distortion on {n_edge} of {len(takes)} "
            f"(mean {o_e:.3f} vs {g_e:.3f} mm)."
        )
    if static:
        drift = max(
            abs(summary[(n, f)]["ours"][0] - static[n][static_map["ours"]]["rms"])
            for n in takes
            if n in static
            for f in freqs
        )
        lines.append(
            f"- Largest change of our RMS error between no rotation and any rotation: {drift:.4f} mm "
            "(a filter on local coordinates should be close to rotation-invariant)."
        )
    peak_speed = {f: np.deg2rad(ROT_AMPLITUDE_DEG) * 2 * np.pi * f for f in freqs}
    text = [
        "## 4. Fast head motion",
        "",
        "The noisy takes of Section 3 and their clean originals are both rotated rigidly, frame by frame, "
        "about the take's mean centroid (over all frames and markers) by "
        f"a(t) = {ROT_AMPLITUDE_DEG:.0f}° · sin(2π f t) about the vertical y axis, for f in "
        f"{', '.join(f'{f:g}' for f in freqs)} Hz (peak angular speed "
        + ", ".join(f"{np.rad2deg(peak_speed[f]):.0f}°/s" for f in freqs)
        + "). The rotated noisy take is denoised and scored against the rotated clean take with the same "
        "metrics as Section 3 (cells: RMS error / edge distortion, mm). `butterworth_global` again runs at "
        "our reported cutoff. This is the paper's argument: a global low-pass lags and flattens fast rigid "
        "motion, a filter on local coordinates does not.",
        "",
        md_table(headers, rows, escape=False),
        "",
        "Result:",
        "",
        *lines,
        "",
    ]
    return "\n".join(text), summary


# --------------------------------------------------------------------------- main


def main(argv: Optional[Sequence[str]] = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=os.path.join("docs", "cleaning.md"), help="Markdown file to write")
    ap.add_argument("--seeds", type=int, default=5, help="labeling seeds 1..N (default 5)")
    ap.add_argument("--quick", action="store_true", help="small subset: Jaw and Eyebrows, 1 seed, 1.5 Hz rotation only")
    args = ap.parse_args(argv)

    t_start = time.perf_counter()
    build_at_start = core_build()
    names = ["Jaw", "Eyebrows"] if args.quick else TAKES
    seeds = list(range(1, (1 if args.quick else max(1, args.seeds)) + 1))
    freqs = ROT_FREQS_HZ[:1] if args.quick else ROT_FREQS_HZ

    takes = {n: load_take(n) for n in names}
    meshes = {n: fc.MarkerMesh.from_take(t) for n, t in takes.items()}

    timings = {}
    t0 = time.perf_counter()
    s1, _ = section_gap_filling(takes, meshes)
    timings["1. gap filling"] = time.perf_counter() - t0
    print(f"section 1 done ({timings['1. gap filling']:.1f} s)", file=sys.stderr)
    t0 = time.perf_counter()
    s2, _ = section_labeling(takes, meshes, seeds)
    timings["2. labeling"] = time.perf_counter() - t0
    print(f"section 2 done ({timings['2. labeling']:.1f} s)", file=sys.stderr)
    t0 = time.perf_counter()
    s3, den = section_denoising(takes, meshes)
    timings["3. denoising"] = time.perf_counter() - t0
    print(f"section 3 done ({timings['3. denoising']:.1f} s)", file=sys.stderr)
    t0 = time.perf_counter()
    s4, _ = section_rotation(takes, meshes, freqs, den)
    timings["4. fast head motion"] = time.perf_counter() - t0
    print(f"section 4 done ({timings['4. fast head motion']:.1f} s)", file=sys.stderr)
    total = time.perf_counter() - t_start
    build_at_end = core_build()

    uname, nproc = machine_info()
    take_desc = ", ".join(
        f"{n} ({t.num_frames} frames, {t.num_markers} markers, {t.rate:g} Hz, {len(meshes[n].edges)} mesh edges, "
        f"mean edge {meshes[n].mean_edge_length:.1f} mm)"
        for n, t in takes.items()
    )
    header = [
        "# Cleaning evaluation on the AnimFace takes" + (" (quick subset)" if args.quick else ""),
        "",
        "Generated by `tools/eval_cleaning.py`; every number below is computed by that script. Command:",
        "",
        "```sh",
        command_line(),
        "```",
        "",
        f"- Date: {_dt.datetime.now().astimezone().strftime('%Y-%m-%d %H:%M:%S %Z')}",
        f"- Machine: `{uname}`, nproc = {nproc}",
        f"- Package: facecap_pcl {getattr(fc, '__version__', '?')} as installed in "
        f"`{os.path.relpath(os.path.dirname(fc.__file__), REPO)}` (repository HEAD {git_head()}; "
        "the installed build is what was measured), Python "
        f"{platform.python_version()}, numpy {np.__version__}",
        f"- Compiled core loaded: {build_at_start}"
        + (
            ""
            if build_at_end == build_at_start
            else f". WARNING: the installed core changed on disk during the run (now {build_at_end}); "
            "the numbers are from the build loaded at start"
        ),
        f"- Data: {take_desc}; read from `data/animface/*MoCap.csv` (cm) and converted to mm. All errors are in mm.",
        f"- Run time: {total:.1f} s in total (" + ", ".join(f"{k} {v:.1f} s" for k, v in timings.items()) + ")",
        "",
    ]
    doc = "\n".join(header) + "\n" + "\n".join([s1, s2, s3, s4])
    fc.write_text_atomic(args.out, doc.rstrip() + "\n", make_parents=True)
    print(f"wrote {args.out} in {total:.1f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
