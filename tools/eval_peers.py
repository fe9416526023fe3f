# SPDX-License-Identifier: MIT
"""Compare facecap_pcl with its baselines and with peer packages on the four AnimFace takes.

Runs every task and protocol of ``facecap_pcl.evaluate`` (gap filling on the
paper protocol and on the random protocol, labeling, denoising) on
``data/animface/{Jaw,Cheeks,Eyebrows,Nose}MoCap.csv`` and writes one Markdown
document (default ``docs/evaluation.md``) with the plots in
``docs/evaluation/``. Every number in it is computed by this script from the
installed package; the document and every plot are written atomically.

Usage::

    .venv/bin/python tools/eval_peers.py --out docs/evaluation.md [--seeds 1 2 3] [--events 40] [--quick]
    .venv/bin/python tools/eval_peers.py --only-confidence   # section 5 alone, the rest of the page kept

The peers (``gapfill``, ``kineticstoolkit``) and matplotlib are evaluation
extras: ``.venv/bin/pip install gapfill kineticstoolkit matplotlib``. A peer
that is missing or fails is a row with its error, never a silent gap.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path
from typing import Any, Dict, List, Sequence, Tuple

import numpy as np

import facecap_pcl as fc
from _docgen import command_line, core_build, git_dirty, git_head
from facecap_pcl import evaluation as ev

REPO = Path(__file__).resolve().parents[1]
DATA = REPO / "data" / "animface"
TAKES = ["Jaw", "Cheeks", "Eyebrows", "Nose"]
GOAL_RATIO = 0.5


# --------------------------------------------------------------------------- helpers


f2 = ev.fmt
pct = ev.fpct


def ok_rec(result: Dict[str, Any], method: str):
    for r in result["methods"]:
        if r["method"] == method:
            return r if r["status"] == "ok" else None
    return None


def first_failure(results: Sequence[Dict[str, Any]], method: str) -> str:
    for res in results:
        for r in res["methods"]:
            if r["method"] == method and r["status"] != "ok":
                return ev.status_cell(r)
    return ""


def pooled(results: Sequence[Dict[str, Any]], method: str):
    """Pooled errors, bins and boundary flags of one method over results; None if it failed in any."""
    errs, bins, bnd = [], [], []
    for res in results:
        r = ok_rec(res, method)
        if r is None:
            return None
        errs.append(r.errors)
        if res.protocol == "random":
            bins.append(res.sample_bin)
            bnd.append(res.sample_boundary)
    e = np.concatenate(errs)
    return dict(errors=e, bins=np.concatenate(bins) if bins else None, boundary=np.concatenate(bnd) if bnd else None)


# --------------------------------------------------------------------------- section 1: paper protocol


def section_paper(paper: Dict[str, Dict[str, Any]], methods: List[str], plots: Dict[str, str]) -> Tuple[str, dict]:
    headers = (
        ["method", "kind"]
        + [f"{t} mean ± sd" for t in paper]
        + ["mean over takes", "median (mean over takes)", "p95 (mean over takes)", "status"]
    )
    rows, summary = [], {}
    for m in methods:
        cells, means, meds, p95s = [], [], [], []
        for t, res in paper.items():
            r = ok_rec(res, m)
            if r is None:
                cells.append("—")
                continue
            s = r["stats"]
            cells.append(
                f"{s['mean']:.2f} ± {s['std']:.2f}" + ("" if s["unfilled"] == 0 else f" ({s['unfilled']} unfilled)")
            )
            means.append(s["mean"])
            meds.append(s["median"])
            p95s.append(s["p95"])
        complete = len(means) == len(paper)
        fail = first_failure(paper.values(), m)
        summary[m] = dict(
            mean=float(np.mean(means)) if complete else float("nan"),
            per_take={t: (ok_rec(res, m) or {}).get("stats", {}).get("mean") for t, res in paper.items()},
        )
        rows.append(
            [f"**`{m}`**" if m == ev.OURS_FILL else f"`{m}`", ev.method_kind(m)]
            + cells
            + [
                f2(np.mean(means)) if complete else "—",
                f2(np.mean(meds)) if complete else "—",
                f2(np.mean(p95s)) if complete else "—",
                "ok" if not fail else fail,
            ]
        )
    any_res = next(iter(paper.values()))
    ran = [m for m in methods if np.isfinite(summary[m]["mean"])]
    others = [m for m in ran if m != ev.OURS_FILL]
    best_other = min(others, key=lambda m: summary[m]["mean"]) if others else None
    wins = [
        t
        for t in paper
        if ok_rec(paper[t], ev.OURS_FILL) is not None
        and all(
            ok_rec(paper[t], m) is None
            or ok_rec(paper[t], m)["stats"]["mean"] >= ok_rec(paper[t], ev.OURS_FILL)["stats"]["mean"]
            for m in others
        )
    ]
    best_per_take = {}
    for t, res in paper.items():
        cand = [(r["stats"]["mean"], r["method"]) for r in res["methods"] if r["status"] == "ok"]
        best_per_take[t] = min(cand)[1] if cand else "n/a"
    text = [
        "## 1. Gap filling, paper protocol",
        "",
        f"Each take (in mm) loses {' and '.join(any_res['markers'])} over frames {any_res['first']}..{any_res['last']} "
        f"inclusive ({any_res['frames']} frames, {any_res['frames'] / any_res['rate']:.2f} s at {any_res['rate']:g} "
        "Hz; "
        f"{any_res['deleted_samples']} deleted samples) with `fc.simulate.cut_gaps`, as in Park (2010) Table 1, and "
        "each method fills the damaged take. Cells: mean ± standard deviation of the 3-D error (mm) over the "
        "deleted samples; the last columns average the per-take mean, median and 95th percentile over the takes.",
        "",
        ev.md_table(headers, rows),
        "",
    ]
    if best_other:
        o = summary[ev.OURS_FILL]["mean"]
        b = summary[best_other]["mean"]
        text.append(
            f"Result: `{ev.OURS_FILL}` (ours) has the lowest mean error on {len(wins)} of {len(paper)} takes"
            + (f" ({', '.join(wins)})" if wins else "")
            + f". Averaged over the takes, ours {o:.2f} mm against the best "
            f"other method `{best_other}` {b:.2f} mm (ratio {o / b:.2f}). Lowest mean per take: "
            + ", ".join(f"{t} `{m}`" for t, m in best_per_take.items())
            + "."
        )
        text.append("")
    text.append("Error over the gap's frames (mean over the two markers), per method, as in the paper's Fig. 10:")
    text.append("")
    for t in paper:
        if t in plots:
            text.append(f"- [{t}]({plots[t]})")
    text.append("")
    return "\n".join(text), dict(summary=summary, best_other=best_other, wins=wins, best_per_take=best_per_take)


# The paper protocol's cut (its length and markers) started at these frames too:
# one window of two markers per take is a small sample, and this says how much
# a ranking owes to where the window happens to fall.
PAPER_WINDOW_STARTS = (100, 150, 200, 250, 300)


def paper_windows(take: "fc.Take", methods: List[str], mesh: "fc.MarkerMesh") -> List[Dict[str, Any]]:
    """``ev.fill_paper`` with the paper's cut moved to each of PAPER_WINDOW_STARTS that fits in the take."""
    length = ev.PAPER_LAST - ev.PAPER_FIRST
    return [
        ev.fill_paper(take, methods, first=a, last=a + length, mesh=mesh)
        for a in PAPER_WINDOW_STARTS
        if a + length < take.num_frames - 1
    ]


def section_paper_windows(windows: Dict[str, List[Dict[str, Any]]], methods: List[str]) -> Tuple[str, dict]:
    headers = (
        ["method"]
        + [f"{t} (mean of {len(ws)} windows)" for t, ws in windows.items()]
        + ["mean over takes", "windows where it is lowest"]
    )
    per_method: Dict[str, Dict[str, List[float]]] = {m: {t: [] for t in windows} for m in methods}
    lowest = {m: 0 for m in methods}
    n_windows = 0
    for t, ws in windows.items():
        for res in ws:
            n_windows += 1
            got = {m: ok_rec(res, m)["stats"]["mean"] for m in methods if ok_rec(res, m) is not None}
            for m, v in got.items():
                per_method[m][t].append(v)
            if got:
                lowest[min(got, key=got.get)] += 1
    rows, summary = [], {}
    for m in methods:
        complete = all(len(v) == len(windows[t]) for t, v in per_method[m].items())
        means = {t: float(np.mean(v)) for t, v in per_method[m].items() if v}
        summary[m] = float(np.mean(list(means.values()))) if complete else float("nan")
        rows.append(
            [f"**`{m}`**" if m == ev.OURS_FILL else f"`{m}`"]
            + [f2(means[t]) if t in means else "—" for t in windows]
            + [f2(summary[m]) if complete else "—", str(lowest[m])]
        )
    ran = [m for m in methods if np.isfinite(summary[m]) and m != ev.OURS_FILL]
    best_other = min(ran, key=lambda m: summary[m]) if ran else None
    any_res = next(iter(windows.values()))[0]
    starts = sorted({r["first"] for ws in windows.values() for r in ws})
    text = [
        "### The same cut, moved",
        "",
        f"The cut above, {any_res['frames']} frames of {' and '.join(any_res['markers'])}, started at frames "
        f"{', '.join(map(str, starts))} wherever it fits in the take ({n_windows} windows in all): one window per take "
        "is a small sample. Cells: the mean error (mm) over a take's windows; the last column counts the windows "
        "where a method has the lowest mean error.",
        "",
        ev.md_table(headers, rows),
        "",
    ]
    if best_other and np.isfinite(summary[ev.OURS_FILL]):
        o, b = summary[ev.OURS_FILL], summary[best_other]
        text += [
            f"Over the moved windows, ours {o:.2f} mm against the best other method `{best_other}` {b:.2f} mm "
            f"(ratio {o / b:.2f}); ours is lowest in {lowest[ev.OURS_FILL]} of {n_windows} windows.",
            "",
        ]
    return "\n".join(text), dict(summary=summary, best_other=best_other, lowest=lowest, windows=n_windows)


# --------------------------------------------------------------------------- section 2: random protocol


def section_random(
    random_runs: Dict[str, List[Dict[str, Any]]], methods: List[str], seeds: Sequence[int], plot: str
) -> Tuple[str, dict]:
    all_runs = [r for runs in random_runs.values() for r in runs]
    labels = [ev.bin_label(b) for b in ev.GAP_BINS_S]
    pool = {m: pooled(all_runs, m) for m in methods}
    stats = {}
    for m, p in pool.items():
        if p is None:
            continue
        e, b, bd = p["errors"], p["bins"], p["boundary"]
        stats[m] = dict(
            all=ev.error_stats(e),
            bins={lab: ev.error_stats(e[b == i]) for i, lab in enumerate(labels)},
            boundary=ev.error_stats(e[bd]),
            interior=ev.error_stats(e[~bd]),
        )
    ours = stats.get(ev.OURS_FILL)
    # table A: overall
    headers = (
        ["method", "kind"]
        + [f"{t} mean" for t in random_runs]
        + ["all takes: mean ± sd", "median", "p95", "filled", "mean / ours"]
    )
    rows = []
    for m in methods:
        per_take = []
        for t, runs in random_runs.items():
            p = pooled(runs, m)
            per_take.append(f2(ev.error_stats(p["errors"])["mean"]) if p is not None else "—")
        if m in stats:
            s = stats[m]["all"]
            ratio = s["mean"] / ours["all"]["mean"] if ours else float("nan")
            rows.append(
                [f"**`{m}`**" if m == ev.OURS_FILL else f"`{m}`", ev.method_kind(m)]
                + per_take
                + [f"{s['mean']:.2f} ± {s['std']:.2f}", f2(s["median"]), f2(s["p95"]), pct(s["coverage"]), f2(ratio)]
            )
        else:
            rows.append([f"`{m}`", ev.method_kind(m)] + per_take + ["—", "—", "—", "—", first_failure(all_runs, m)])
    # table B: bins and boundary / interior
    bh = ["method"] + [f"{lab}" for lab in labels] + ["boundary", "interior"]
    brows = []
    for m in methods:
        if m not in stats:
            continue
        s = stats[m]
        brows.append(
            [f"**`{m}`**" if m == ev.OURS_FILL else f"`{m}`"]
            + [f2(s["bins"][lab]["mean"]) for lab in labels]
            + [f2(s["boundary"]["mean"]), f2(s["interior"]["mean"])]
        )
    if ours:
        n_gaps = [0] * len(labels)
        for res in all_runs:
            for g in res["gaps"]:
                if g["bin"] is not None:
                    n_gaps[g["bin"]] += 1
        brows.append(
            ["*gaps / samples*"]
            + [f"{n_gaps[i]} / {ours['bins'][lab]['n']}" for i, lab in enumerate(labels)]
            + [str(ours["boundary"]["n"]), str(ours["interior"]["n"])]
        )
    # goal
    others = [m for m in stats if m != ev.OURS_FILL]
    goal: Dict[str, Any] = {}
    grows = []
    if ours and others:
        best = min(others, key=lambda m: stats[m]["all"]["mean"])
        o, b = ours["all"]["mean"], stats[best]["all"]["mean"]
        overall_ok = o <= GOAL_RATIO * b
        bin_ok, bin_best = {}, {}
        for lab in labels:
            if not np.isfinite(ours["bins"][lab]["mean"]):
                continue
            bb = min(
                others,
                key=lambda m: stats[m]["bins"][lab]["mean"] if np.isfinite(stats[m]["bins"][lab]["mean"]) else np.inf,
            )
            ob, vb = ours["bins"][lab]["mean"], stats[bb]["bins"][lab]["mean"]
            bin_ok[lab] = ob < vb
            bin_best[lab] = (bb, ob, vb)
            grows.append([lab, f2(ob), f"`{bb}` {f2(vb)}", f2(ob / vb), "yes" if ob < vb else "**no**"])
        grows.insert(
            0,
            [
                "all gaps",
                f2(o),
                f"`{best}` {f2(b)}",
                f2(o / b),
                ("yes" if overall_ok else "**no**") + f" (needs ≤ {GOAL_RATIO:g}: ≤ {GOAL_RATIO * b:.2f} mm)",
            ],
        )
        goal = dict(
            best=best,
            ours=o,
            best_mean=b,
            ratio=o / b,
            overall_ok=overall_ok,
            bin_ok=bin_ok,
            bin_best=bin_best,
            met=overall_ok and all(bin_ok.values()),
        )
    any_run = all_runs[0]
    rules = any_run["rules"]
    sim = [r["max_simultaneous"] for r in all_runs]
    msim = [r["mean_simultaneous"] for r in all_runs]
    text = [
        "## 2. Gap filling, random protocol",
        "",
        f"For each take and each seed in {list(seeds)} (`np.random.default_rng(seed)`), "
        f"`facecap_pcl.evaluate.random_gaps` draws {rules['events']} occlusion events; each deletes "
        f"{rules['markers_per_event'][0]}-{rules['markers_per_event'][1]} markers chosen at random among all 41 "
        "(boundary and interior alike, boundary = `mesh.on_boundary(i)`) over one span whose length is drawn "
        f"log-uniformly in {rules['length_s'][0]:g}-{rules['length_s'][1]:g} s (so that every length bin gets gaps). "
        "Events may overlap in time (that is how several markers go missing at once: up to "
        f"{max(sim)} markers at once in these runs, {np.mean(msim):.1f} on average over the frames), but two gaps of "
        "the same marker stay at least "
        f"{rules['separation_s']:g} s apart, so each gap keeps the length its event drew (an event that breaks the "
        "rule "
        "is drawn again); no gap touches the first or the last frame. "
        f"In all: {sum(len(r['gaps']) for r in all_runs)} gaps, {sum(r['deleted_samples'] for r in all_runs)} deleted "
        "samples. Errors pool every deleted sample of every take and seed (mm); 'filled' is the share of deleted "
        "samples the method filled at all (the error statistics are over the filled ones).",
        "",
        ev.md_table(headers, rows),
        "",
        "Mean error (mm) by gap length and by marker position (boundary vs interior of the marker mesh), all takes "
        "and seeds pooled:",
        "",
        ev.md_table(bh, brows),
        "",
        *(
            [
                (
                    "Methods that left deleted samples unfilled: "
                    + ", ".join(f"`{m}` {pct(stats[m]['all']['coverage'])} filled" for m in partial)
                    + "; their statistics are over the samples they filled, and the goal below compares them as they "
                    "are (which can only flatter them)."
                )
            ]
            if (partial := [m for m in stats if stats[m]["all"]["coverage"] < 1.0])
            else []
        ),
        "",
        f"Error against gap length, every gap of every take and seed: [plot]({plot}).",
        "",
    ]
    if goal:
        text += [
            "### The issue's goal",
            "",
            f"\"On the random protocol over all real takes, the default method's mean error is at most {GOAL_RATIO:g} "
            "x "
            "the best of all baselines and peers, and lower in every gap-length bin.\" Here the baselines and peers "
            "are "
            "every other method in the tables that ran on every take (library methods included).",
            "",
            ev.md_table(["gaps", "ours (`local`) mean", "best other (mean)", "ours / best", "goal met?"], grows),
            "",
            f"**Goal {'MET' if goal['met'] else 'NOT MET'}.** "
            + (
                f"Ours is {goal['ratio']:.2f} x the best other method (`{goal['best']}`), "
                + ("within" if goal["overall_ok"] else "not within")
                + f" the required {GOAL_RATIO:g} x; "
                + f"ours is lower than every other method in {sum(goal['bin_ok'].values())} of {len(goal['bin_ok'])} "
                + "gap-length bins"
                + (
                    ""
                    if all(goal["bin_ok"].values())
                    else " (not in " + ", ".join(k for k, v in goal["bin_ok"].items() if not v) + ")"
                )
                + "."
            ),
            "",
        ]
    return "\n".join(text), dict(stats=stats, goal=goal)


# --------------------------------------------------------------------------- section 3: labeling


# The labeling totals: each total's name and the labeler's score it sums (a
# swap's samples only where the take has a swap).
LABEL_SUMS = {
    "assigned_samples": "assigned_samples",
    "right_samples": "right_samples",
    "true_samples": "true_samples",
    "assigned": "assigned",
    "right": "right_fragments",
    "true": "true_fragments",
    "wrong": "wrong_merges",
    "ghosts": "ghosts_assigned",
    "swap_right": "swap_samples_right",
    "swap_present": "swap_samples_present",
}


def section_label(
    label_runs: Dict[str, List[Dict[str, Any]]], seeds: Sequence[int], plots: Dict[str, str]
) -> Tuple[str, dict]:
    headers = [
        "take",
        "labeler",
        "precision (samples)",
        "recall (samples)",
        "precision (fragments)",
        "recall (fragments)",
        "wrong merges",
        "ghosts assigned",
        "true fragments unassigned",
        "swap spans put right",
        "labeled output samples ≠ truth",
    ]
    rows = []
    totals: Dict[str, Dict[str, float]] = {}

    def agg(runs, lab):
        acc = {k: 0 for k in (*LABEL_SUMS, "swaps_fixed", "bad")}
        for r in runs:
            s = r["labelers"][lab]
            for k, field in LABEL_SUMS.items():
                acc[k] += s.get(field, 0) if field.startswith("swap_") else s[field]
            acc["swaps_fixed"] += int(
                s.get("swap_samples_present", 0) > 0
                and s.get("swap_samples_right", 0) == s.get("swap_samples_present", 0)
            )
            acc["bad"] += s["output_samples_wrong"]
        return acc

    for t, runs in label_runs.items():
        for lab in ("ours", "naive"):
            a = agg(runs, lab)
            tot = totals.setdefault(lab, {k: 0 for k in a})
            for k, v in a.items():
                tot[k] += v
            rows.append(_label_row(t, lab, a, len(runs)))
    for lab in ("ours", "naive"):
        rows.append(_label_row("**all**", lab, totals[lab], sum(len(r) for r in label_runs.values())))
    o, n = totals["ours"], totals["naive"]
    ps = lambda a: a["right_samples"] / a["assigned_samples"] if a["assigned_samples"] else float("nan")  # noqa: E731
    rs = lambda a: a["right_samples"] / a["true_samples"] if a["true_samples"] else float("nan")  # noqa: E731
    text = [
        "## 3. Labeling",
        "",
        f"For each take and each seed in {list(seeds)} (`np.random.default_rng(seed)`): two neighbouring markers "
        f"(a random mesh edge) are swapped with `fc.simulate.swap` for {ev.SWAP_S:g} s starting between 0.5 and 5 s, "
        "then `fc.simulate.fragment(take, rng, mesh=mesh)` (defaults: 4 occlusions/min per marker of 0.1-3 s, each "
        "reappearance an unlabeled fragment, 6 ghosts/min) cuts the take. Truth per fragment sample is the clean "
        "marker it is a copy of (so the swapped samples count as the marker they really are). "
        f"Ours is `fc.label(take, mesh)` (threshold {ev.LABEL_THRESHOLD_RATIO:g} x mean edge length); *naive* is the "
        "\"simple tools\" baseline in `facecap_pcl.evaluate.naive_label`: fragments in time order, each joined to the "
        "marker (with no sample over the fragment's span) whose last known position is nearest to the fragment's "
        "first sample, within the same threshold; it cannot undo swaps.",
        "",
        "Precision (samples) = correctly labeled fragment samples / all fragment samples given a label; recall "
        "(samples) = correctly labeled / all true fragment samples; the same by fragments (a fragment's truth is the "
        "marker of most of its samples); wrong merges = assignments to a marker other than the truth, ghosts "
        "included; swap spans put right = runs whose swapped frames end up with both markers' true positions; "
        "labeled output samples ≠ truth = every labeled sample of the output that differs from the clean take "
        "(an unfixed swap counts here). Counts are summed over the seeds.",
        "",
        ev.md_table(headers, rows),
        "",
        f"Result (all takes and seeds): ours precision {pct(ps(o), 2)} / recall {pct(rs(o), 2)} by samples with "
        f"{o['wrong']} wrong merges and {o['swaps_fixed']} of {o['swap_runs']} swaps put right; naive "
        f"{pct(ps(n), 2)} / {pct(rs(n), 2)} with {n['wrong']} wrong merges and {n['swaps_fixed']} of {n['swap_runs']} "
        "swaps put right.",
        "",
        "Every swap not put right, every wrong merge (ours and naive) and every true fragment ours left unlabeled:",
        "",
        *(_label_details(label_runs, seeds) or ["- none"]),
        "",
        "Fragment timelines (seed " + str(seeds[0]) + "; rows = true marker, colour = assigned marker, red x = wrong, "
        "grey outline = left unlabeled, orange = swap span): "
        + ", ".join(f"[{t}]({p})" for t, p in plots.items())
        + ".",
        "",
    ]
    return "\n".join(text), dict(
        ours=o, naive=n, precision=dict(ours=ps(o), naive=ps(n)), recall=dict(ours=rs(o), naive=rs(n))
    )


def _label_details(label_runs, seeds) -> List[str]:
    out = []
    for t, runs in label_runs.items():
        for seed, r in zip(seeds, runs):
            sw = r["swap"]
            for lab in ("ours", "naive"):
                s = r["labelers"][lab]
                for w in s["wrong"]:
                    out.append(
                        f"- {t}, seed {seed}, {lab}: wrong merge {w['fragment']} ({w['truth'] or 'ghost'}, "
                        f"{w['samples']} samples) -> {w['assigned']}"
                    )
            s = r["labelers"]["ours"]
            if sw and s["swap_samples_right"] < s["swap_samples_present"]:
                both = s["swap_samples_present"] == 2 * (sw["last"] - sw["first"] + 1)
                rep = "; ".join(f"{x['a']}<->{x['b']} {x['first']}..{x['last']}" for x in s["swaps_reported"]) or "none"
                out.append(
                    f"- {t}, seed {seed}, ours: swap {sw['a']} <-> {sw['b']} frames {sw['first']}..{sw['last']} "
                    f"{s['swap_samples_right']}/{s['swap_samples_present']} samples right"
                    + (
                        ""
                        if both
                        else " (one marker's occlusion starts inside the swap span, so part of "
                        "the swap went into fragments)"
                    )
                    + f"; swaps reported: {rep}"
                )
            unassigned = [f for f in r["fragments"] if f["truth"] is not None and f["ours"] is None]
            for f in unassigned:
                out.append(
                    f"- {t}, seed {seed}, ours: left unlabeled {f['name']} (true {f['truth']}, frames "
                    f"{f['first']}..{f['last']})"
                )
    return out


def _label_row(t, lab, a, n_runs):
    a["swap_runs"] = n_runs
    ps = a["right_samples"] / a["assigned_samples"] if a["assigned_samples"] else float("nan")
    rs = a["right_samples"] / a["true_samples"] if a["true_samples"] else float("nan")
    pf = a["right"] / a["assigned"] if a["assigned"] else float("nan")
    rf = a["right"] / a["true"] if a["true"] else float("nan")
    return [
        t,
        lab,
        pct(ps, 2),
        pct(rs, 2),
        pct(pf, 1),
        pct(rf, 1),
        a["wrong"],
        a["ghosts"],
        a["true"] - a["right"],
        f"{a['swaps_fixed']} / {n_runs}",
        a["bad"],
    ]


# --------------------------------------------------------------------------- section 4: denoising


def section_denoise(den: Dict[str, Dict[str, Any]], plots: Dict[str, str]) -> Tuple[str, dict]:
    names = [v["variant"] for v in next(iter(den.values()))["variants"]]
    headers = ["take", "variant", "RMS error (mm)", "edge distortion (mm)", "lag (frames)", "lag (ms)", "peak corr."]
    rows = []
    for t, res in den.items():
        for r in res["variants"]:
            if r["status"] != "ok":
                rows.append([t, r["variant"], "—", "—", "—", "—", ev.status_cell(r)])
                continue
            rows.append(
                [
                    t,
                    r["variant"],
                    f2(r["rms_mm"], 3),
                    f2(r["edge_distortion_mm"], 3),
                    "n/a" if r["lag_frames"] is None else r["lag_frames"],
                    f2(r["lag_ms"], 1),
                    f2(r["peak_corr"], 3),
                ]
            )
    mean = {}
    for v in names:
        vals = []
        for t, res in den.items():
            r = next(x for x in res["variants"] if x["variant"] == v)
            if r["status"] == "ok":
                vals.append((r["rms_mm"], r["edge_distortion_mm"], r["lag_frames_fine"], r["lag_ms"]))
        if len(vals) == len(den):
            a = np.array(vals, float)
            mean[v] = dict(rms=a[:, 0].mean(), edge=a[:, 1].mean(), lag_frames=a[:, 2].mean(), lag_ms=a[:, 3].mean())
    mrows = [
        [v, f2(m["rms"], 3), f2(m["edge"], 3), f2(m["lag_frames"], 2), f2(m["lag_ms"], 1)] for v, m in mean.items()
    ]
    r0 = next(iter(den.values()))
    cut = ", ".join(f"{t} {res['cutoff_hz']:.3f} Hz" for t, res in den.items())
    descr = "\n".join(f"- *{v['variant']}*: {v['description']}" for v in r0["variants"])
    text = [
        "## 4. Denoising",
        "",
        f"Each take gets `fc.simulate.add_noise(take, np.random.default_rng({r0['seed']}), sigma_mm="
        f"{r0['noise']['sigma_mm']:g}, spike_fraction={r0['noise']['spike_fraction']:g}, "
        f"spike_mm={r0['noise']['spike_mm']:g})` "
        "and each variant is scored against the clean take: RMS error = sqrt(mean squared 3-D error); edge "
        "distortion = RMS over frames and mesh edges of the change of edge length; lag = the lag of the peak of the "
        "cross-correlation between the clean and the denoised velocity (first differences), averaged over markers "
        "and axes before taking the peak (positive = the output trails the clean take; sub-frame by a parabola "
        f"through the peak). Our cutoff (`report.cutoff_hz`): {cut}; the global filters use it. Variants:",
        "",
        descr,
        "",
        ev.md_table(headers, rows),
        "",
        "Mean over the takes:",
        "",
        ev.md_table(["variant", "RMS error (mm)", "edge distortion (mm)", "lag (frames)", "lag (ms)"], mrows),
        "",
        "Velocity cross-correlation against lag and a sample trace: "
        + ", ".join(f"[{t}]({p})" for t, p in plots.items())
        + ".",
        "",
    ]
    return "\n".join(text), mean


# --------------------------------------------------------------------------- summary prose


def summary_prose(paper_s, windows_s, random_s, label_s, den_s, peers_status: Dict[str, str], same: List[str]) -> str:
    out = ["## Summary", ""]
    ps = paper_s["summary"]
    o = ps[ev.OURS_FILL]["mean"]
    bo = paper_s["best_other"]
    if bo:
        b = ps[bo]["mean"]
        verdict = "wins" if o < b else "loses"
        out.append(
            f"- **Paper protocol**: ours (`local`) {verdict}: {o:.2f} mm mean over the takes against {b:.2f} mm for "
            "the "
            f"best other method `{bo}` ({'lower' if o < b else 'higher'} by {abs(o - b):.2f} mm, ×{o / b:.2f}); it "
            f"has the lowest error on {len(paper_s['wins'])} of {len(ps[ev.OURS_FILL]['per_take'])} takes"
            + (" (" + ", ".join(paper_s["wins"]) + ")" if paper_s["wins"] else "")
            + "."
            + "".join(
                f" On {t} it loses to `{m}`: {ps[ev.OURS_FILL]['per_take'][t]:.2f} vs {ps[m]['per_take'][t]:.2f} mm."
                for t, m in paper_s["best_per_take"].items()
                if m != ev.OURS_FILL and ps[ev.OURS_FILL]["per_take"].get(t) is not None
            )
        )
    wb = windows_s["best_other"]
    if wb and np.isfinite(windows_s["summary"][ev.OURS_FILL]):
        wo, wbv = windows_s["summary"][ev.OURS_FILL], windows_s["summary"][wb]
        out.append(
            f"- **The same cut, moved** ({windows_s['windows']} windows): ours {wo:.2f} mm against "
            f"`{wb}` {wbv:.2f} mm (×{wo / wbv:.2f}), lowest in {windows_s['lowest'][ev.OURS_FILL]} of "
            f"{windows_s['windows']} windows."
        )
    g = random_s["goal"]
    st = random_s["stats"]
    if g:
        worse = sorted(
            (m for m in st if m != ev.OURS_FILL and st[m]["all"]["mean"] < g["ours"]),
            key=lambda m: st[m]["all"]["mean"],
        )
        out.append(
            f"- **Random protocol** (all takes and seeds pooled): ours {g['ours']:.2f} mm against `{g['best']}` "
            f"{g['best_mean']:.2f} mm (×{g['ratio']:.2f}). "
            + (
                "Methods with a lower mean than ours: "
                f"{', '.join('`%s` %.2f' % (m, st[m]['all']['mean']) for m in worse)}. "
                if worse
                else "No other method has a lower mean. "
            )
            + "Per bin, ours is lower than every other method in "
            + f"{sum(g['bin_ok'].values())} of {len(g['bin_ok'])} bins"
            + (
                ""
                if all(g["bin_ok"].values())
                else " (it loses in "
                + ", ".join(
                    f"{k}: {g['bin_best'][k][1]:.2f} vs `{g['bin_best'][k][0]}` {g['bin_best'][k][2]:.2f} mm"
                    for k, v in g["bin_ok"].items()
                    if not v
                )
                + ")"
            )
            + f"; boundary markers {st[ev.OURS_FILL]['boundary']['mean']:.2f} mm, interior "
            f"{st[ev.OURS_FILL]['interior']['mean']:.2f} mm."
        )
        out.append(
            f"- **The issue's goal** (≤ {GOAL_RATIO:g} x the best baseline/peer overall and lower in every bin) "
            f"is **{'met' if g['met'] else 'not met'}**."
        )
    out.append(
        f"- **Labeling**: ours precision {pct(label_s['precision']['ours'], 2)} / recall "
        f"{pct(label_s['recall']['ours'], 2)} "
        f"(samples), {label_s['ours']['wrong']} wrong merges, {label_s['ours']['swaps_fixed']} of "
        f"{label_s['ours']['swap_runs']} swaps undone; the naive last-known-position labeler "
        f"{pct(label_s['precision']['naive'], 2)} / {pct(label_s['recall']['naive'], 2)}, {label_s['naive']['wrong']} "
        f"wrong merges, {label_s['naive']['swaps_fixed']} swaps undone ({label_s['naive']['bad']} labeled output "
        f"samples differ from the truth against {label_s['ours']['bad']} for ours)."
    )
    if "ours" in den_s:
        d = den_s
        parts = [f"ours RMS {d['ours']['rms']:.3f} mm, lag {d['ours']['lag_ms']:.1f} ms"]
        for k in ("butterworth_global", "paper-exact", "global mean (numpy)", "causal butterworth (scipy)"):
            if k in d:
                parts.append(f"{k} {d[k]['rms']:.3f} mm, {d[k]['lag_ms']:.1f} ms")
        bg = d.get("butterworth_global")
        cz = d.get("causal butterworth (scipy)")
        extra = ""
        if bg:
            extra += (
                f" On a still head the zero-phase global low-pass has the lower RMS error "
                f"({bg['rms']:.3f} vs {d['ours']['rms']:.3f} mm)"
                if bg["rms"] < d["ours"]["rms"]
                else f" Ours has the lower RMS error than the global low-pass "
                f"({d['ours']['rms']:.3f} vs {bg['rms']:.3f} mm)"
            )
            extra += (
                f" and ours the lower edge distortion ({d['ours']['edge']:.3f} vs {bg['edge']:.3f} mm)."
                if d["ours"]["edge"] < bg["edge"]
                else f" and the lower edge distortion too ({bg['edge']:.3f} vs ours {d['ours']['edge']:.3f} mm)."
            )
        if cz:
            zp = [k for k in ("ours", "paper-exact", "butterworth_global", "global mean (numpy)") if k in d]
            lagging = [k for k in zp if abs(d[k]["lag_frames"]) >= 0.5]
            extra += (
                f" The causal (one-pass) Butterworth trails the motion by {cz['lag_ms']:.0f} ms "
                f"({cz['lag_frames']:.1f} frames), the lag the paper argues against; "
                + (
                    "the zero-phase filters, ours included, lag by less than half a frame."
                    if not lagging
                    else "zero-phase filters with a lag of half a frame or more: "
                    + ", ".join(f"{k} {d[k]['lag_frames']:.2f} frames" for k in lagging)
                    + "."
                )
            )
        out.append("- **Denoising** (mean over takes): " + "; ".join(parts) + "." + extra)
    ran = [k for k, v in peers_status.items() if not v.startswith("not available")]
    failed = {k: v for k, v in peers_status.items() if v.startswith("not available")}
    out.append(
        "- **Peers**: "
        + (", ".join(f"{k} {peers_status[k]}" for k in ran) + " ran" if ran else "none ran")
        + ("; " + "; ".join(f"{k}: {v}" for k, v in failed.items()) if failed else "")
        + "."
    )
    if same:
        out.append("- Same numbers, same algorithm: " + "; ".join(same) + ".")
    out.append("")
    return "\n".join(out)


def identical_methods(random_runs, paper, methods) -> List[str]:
    """Pairs of methods whose errors agree to 1e-6 mm on every run (the same algorithm under two names)."""
    runs = list(paper.values()) + [r for rs in random_runs.values() for r in rs]
    same = []
    for i, a in enumerate(methods):
        for b in methods[i + 1 :]:
            ok = True
            for res in runs:
                ra, rb = ok_rec(res, a), ok_rec(res, b)
                if ra is None or rb is None:
                    ok = False
                    break
                ea, eb = ra.errors, rb.errors
                if ea.shape != eb.shape or not np.allclose(ea, eb, atol=1e-6, equal_nan=True):
                    ok = False
                    break
            if ok:
                same.append(f"`{a}` = `{b}`")
    return same


# --------------------------------------------------------------------------- main


# --------------------------------------------------------------------------- fill confidence

CONFIDENCE_TITLE = "## 5. Fill confidence"
SPEARMAN_GOAL = 0.6
COVERAGE_GOAL = (0.85, 0.95)


def other_lab_takes() -> List[Tuple[str, "fc.Take"]]:
    """The facial takes of ../shared/data/real from labs other than AnimFace
    whose results may be published (tools/real_data.py's LABS), in mm."""
    import real_data

    out = []
    for t in real_data.lab_takes():
        if t["withheld"] or not t["path"].startswith(os.path.join(real_data.REAL, "facial")):
            continue
        if "animface" in t["path"]:
            continue
        take = fc.read(t["path"], **t["kwargs"])
        out.append((f"{t['name']} ({t['lab'].split(',')[0]})", take.to_units("mm") if take.units != "mm" else take))
    return out


def confidence_runs(takes: Dict[str, "fc.Take"], seeds: Sequence[int], events: int) -> Dict[str, Any]:
    """ev.fill_confidence per take (AnimFace and the other labs' facial takes)."""
    runs = {t: ev.fill_confidence(take, seeds=seeds, events=events) for t, take in takes.items()}
    for name, take in other_lab_takes():
        runs[name] = ev.fill_confidence(take, seeds=seeds, events=events)
    return runs


def _confidence_row(name: str, rs: Sequence[Any]) -> List[str]:
    from scipy.stats import spearmanr

    exp = np.concatenate([r.expected for r in rs])
    act = np.concatenate([r.actual for r in rs])
    bnd = np.concatenate([r.bound for r in rs])
    rho = float(spearmanr(exp, act).statistic) if exp.size >= 3 else float("nan")
    cover = float(np.mean(act <= bnd)) if exp.size else float("nan")
    ok = rho >= SPEARMAN_GOAL and COVERAGE_GOAL[0] <= cover <= COVERAGE_GOAL[1]
    return [
        name,
        str(exp.size),
        str(sum(r.unmatched for r in rs)),
        f"{rho:.2f}",
        pct(cover),
        f2(float(np.median(act / exp))) if exp.size else "-",
        f2(float(np.sqrt(np.mean(act**2)))) if exp.size else "-",
        f2(float(np.sqrt(np.mean(exp**2)))) if exp.size else "-",
        "yes" if ok else "**no**",
    ]


def section_confidence(runs: Dict[str, Any], animface: Sequence[str], seeds: Sequence[int], events: int) -> str:
    rows = [_confidence_row(t, [runs[t]]) for t in runs]
    rows.append(_confidence_row("AnimFace, pooled", [runs[t] for t in animface if t in runs]))
    rows.append(_confidence_row("all takes, pooled", list(runs.values())))
    lines = [
        CONFIDENCE_TITLE,
        "",
        "Every gap the default fill (`local`) fills is reported in `GapFillReport.gaps` (`FilledGap`) with its "
        "expected error (the RMS 3-D error per filled sample that the calibration's error moments predict for the "
        "weighted estimators, take units) and a calibrated 90% upper bound of it. Here they are checked on held-out "
        f"gaps: the random protocol of section 2 (seeds {list(seeds)}, {events} events per take and seed; the "
        "bound's constants were measured on other seeds, see `kBound90PerExpected` in `cpp/src/gap_filling.cpp`), "
        "each cut gap matched to its `FilledGap` and scored by its actual RMS error against the original samples. "
        f"Goals (issue 26): Spearman rank correlation of expected and actual error ≥ {SPEARMAN_GOAL}, and "
        f"{pct(COVERAGE_GOAL[0])}-{pct(COVERAGE_GOAL[1])} of the gaps under their 90% bound. Besides the four "
        "AnimFace takes, the other lab's facial takes of `../shared/data/real` (OptiTrack, read at an assumed "
        "120 Hz, in m; FaceMoCap's results are not published, see docs/real-data.md). This section was written "
        f"by `{command_line()}`.",
        "",
        ev.md_table(
            [
                "take",
                "gaps",
                "unmatched",
                "Spearman",
                "under the 90% bound",
                "median actual / expected",
                "RMS actual (mm)",
                "RMS expected (mm)",
                "goals met?",
            ],
            rows,
        ),
        "",
        "'unmatched': cut gaps with no `FilledGap` (not filled), a sample left missing or no expected error (NaN); "
        "they are not scored.",
    ]
    missed = [t for t, r in rows_by_take(runs).items() if r[-1] != "yes"]
    for t in missed:
        lines += ["", *confidence_by_fifth(t, runs[t])]
    return "\n".join(lines) + "\n"


def rows_by_take(runs: Dict[str, Any]) -> Dict[str, List[str]]:
    return {t: _confidence_row(t, [r]) for t, r in runs.items()}


def confidence_by_fifth(name: str, r: Any) -> List[str]:
    """Where a take misses the goals: its gaps by fifths of their expected error."""
    edges = np.quantile(r.expected, np.linspace(0.0, 1.0, 6))
    rows = []
    for k in range(5):
        s = (r.expected >= edges[k]) & (r.expected <= edges[k + 1])
        rows.append(
            [
                f"{f2(edges[k], 3)}-{f2(edges[k + 1], 3)}",
                str(int(s.sum())),
                f2(float(np.median(r.actual[s])), 3),
                f2(float(np.median(r.actual[s] / r.expected[s]))),
                pct(float(np.mean(r.actual[s] <= r.bound[s]))),
            ]
        )
    return [
        f"{name} misses a goal. Its gaps by fifths of their expected error: where the fill expects to be nearly "
        "exact, the actual error does not fall as far (the gaps simulated beside the real one do not show that "
        "floor), so the bound is too tight there and loose for the larger errors:",
        "",
        ev.md_table(
            ["expected error (mm)", "gaps", "median actual (mm)", "median actual / expected", "under the bound"], rows
        ),
    ]


def replace_section(doc: str, title: str, section: str) -> str:
    """`doc` with its section `title` (up to the next '## ' heading) replaced by `section`, or with it appended."""
    lines = doc.rstrip("\n").split("\n")
    if title in lines:
        a = lines.index(title)
        b = next((k for k in range(a + 1, len(lines)) if lines[k].startswith("## ")), len(lines))
        lines = lines[:a] + section.rstrip("\n").split("\n") + ([""] + lines[b:] if b < len(lines) else [])
        return "\n".join(lines) + "\n"
    return "\n".join(lines) + "\n\n" + section


def main_confidence_only(out: Path, seeds: Sequence[int], events: int, takes_names: Sequence[str]) -> int:
    """Section 5 alone, into the page as it is (the other sections untouched)."""
    t0 = time.perf_counter()
    takes = {t: fc.read(DATA / f"{t}MoCap.csv").to_units("mm") for t in takes_names}
    runs = confidence_runs(takes, seeds, events)
    section = section_confidence(runs, takes_names, seeds, events)
    doc = out.read_text(encoding="utf-8") if out.exists() else ""
    fc.write_text_atomic(out, replace_section(doc, CONFIDENCE_TITLE, section), make_parents=True)
    print(f"wrote section 5 of {out} ({time.perf_counter() - t0:.1f} s)", file=sys.stderr)
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=str(REPO / "docs" / "evaluation.md"), help="the Markdown document")
    ap.add_argument("--plots", help="plot folder (default: <out without .md>/, e.g. docs/evaluation/)")
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3], help="seeds of the random protocol")
    ap.add_argument("--label-seeds", type=int, nargs="+", default=[1, 2, 3, 4, 5], help="seeds of the labeling runs")
    ap.add_argument("--denoise-seed", type=int, default=0)
    ap.add_argument("--events", type=int, default=ev.RANDOM_EVENTS, help="random-protocol events per take and seed")
    ap.add_argument("--methods", nargs="+", default=["all"], help="fill methods (default all)")
    ap.add_argument("--quick", action="store_true", help="one seed, two takes (a smoke run)")
    ap.add_argument(
        "--only-confidence",
        action="store_true",
        help="write only section 5 (fill confidence) into --out, leaving the rest of the page as it is",
    )
    args = ap.parse_args(argv)
    out = Path(args.out)
    plot_dir = Path(args.plots) if args.plots else out.with_suffix("")
    plot_dir.mkdir(parents=True, exist_ok=True)
    rel = lambda p: os.path.relpath(p, out.parent)  # noqa: E731
    takes_names = TAKES[:2] if args.quick else TAKES
    seeds = args.seeds[:1] if args.quick else args.seeds
    label_seeds = args.label_seeds[:1] if args.quick else args.label_seeds
    methods = ev.expand_methods(args.methods)
    if args.only_confidence:
        return main_confidence_only(out, seeds, args.events, takes_names)

    t_start = time.perf_counter()
    timings: Dict[str, float] = {}
    takes, meshes = {}, {}
    for t in takes_names:
        takes[t] = fc.read(DATA / f"{t}MoCap.csv").to_units("mm")
        meshes[t] = fc.MarkerMesh.from_take(takes[t])
    env = ev.environment()
    build_at_start = core_build()  # the build this process loaded and measures
    # before this run writes its plots, which are tracked files too
    head, dirty = git_head(), git_dirty()

    def timed(key, fn):
        t0 = time.perf_counter()
        r = fn()
        timings[key] = timings.get(key, 0.0) + time.perf_counter() - t0
        return r

    paper = {t: timed("1. paper protocol", lambda t=t: ev.fill_paper(takes[t], methods, mesh=meshes[t])) for t in takes}
    windows = {t: timed("1. paper protocol", lambda t=t: paper_windows(takes[t], methods, meshes[t])) for t in takes}
    print(f"paper protocol done ({timings['1. paper protocol']:.1f} s)", file=sys.stderr)
    random_runs = {
        t: [
            timed(
                "2. random protocol",
                lambda t=t, s=s: ev.fill_random(takes[t], methods, seed=s, events=args.events, mesh=meshes[t]),
            )
            for s in seeds
        ]
        for t in takes
    }
    print(f"random protocol done ({timings['2. random protocol']:.1f} s)", file=sys.stderr)
    label_runs = {
        t: [timed("3. labeling", lambda t=t, s=s: ev.label_eval(takes[t], seed=s, mesh=meshes[t])) for s in label_seeds]
        for t in takes
    }
    print(f"labeling done ({timings['3. labeling']:.1f} s)", file=sys.stderr)
    den = {
        t: timed("4. denoising", lambda t=t: ev.denoise_eval(takes[t], seed=args.denoise_seed, mesh=meshes[t]))
        for t in takes
    }
    print(f"denoising done ({timings['4. denoising']:.1f} s)", file=sys.stderr)
    conf = timed("5. fill confidence", lambda: confidence_runs(takes, seeds, args.events))
    print(f"fill confidence done ({timings['5. fill confidence']:.1f} s)", file=sys.stderr)

    t0 = time.perf_counter()
    paper_plots, label_plots, den_plots = {}, {}, {}
    have_mpl = True
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        have_mpl = False
    random_plot = plot_dir / "fill_random_error_vs_gap_length.png"
    if have_mpl:
        for t in takes:
            p = plot_dir / f"fill_paper_{t}.png"
            ev.plot_fill_paper(
                paper[t], p, f"{t}: gap filling, paper protocol (frames {paper[t]['first']}..{paper[t]['last']})"
            )
            paper_plots[t] = rel(p)
            p = plot_dir / f"label_{t}.png"
            ev.plot_label(
                label_runs[t][0],
                p,
                list(takes[t].names),
                f"{t}, seed {label_seeds[0]}: fragments by true marker "
                "(row), coloured by assigned marker; orange = swap span",
            )
            label_plots[t] = rel(p)
            p = plot_dir / f"denoise_{t}.png"
            ev.plot_denoise(den[t], p, title=f"{t}: denoising, velocity lag and a sample trace")
            den_plots[t] = rel(p)
        ev.plot_fill_random(
            [r for rs in random_runs.values() for r in rs],
            random_plot,
            f"gap filling, random protocol: {', '.join(takes)}, seeds {seeds}",
        )
    timings["plots"] = time.perf_counter() - t0

    s1, paper_s = section_paper(paper, methods, paper_plots)
    s1w, windows_s = section_paper_windows(windows, methods)
    s1 = s1 + "\n" + s1w
    s2, random_s = section_random(random_runs, methods, seeds, rel(random_plot) if have_mpl else "(matplotlib missing)")
    s3, label_s = section_label(label_runs, label_seeds, label_plots)
    s4, den_s = section_denoise(den, den_plots)
    s5 = section_confidence(conf, list(takes), seeds, args.events)
    same = identical_methods(random_runs, paper, methods)
    prose = summary_prose(paper_s, windows_s, random_s, label_s, den_s, env["peers"], same)
    total = time.perf_counter() - t_start

    uname, nproc = ev.machine_info()
    data = ", ".join(
        f"{t} ({takes[t].num_frames} frames, {takes[t].num_markers} markers, {takes[t].rate:g} Hz, "
        f"{meshes[t].mean_edge_length:.1f} mm mean edge, "
        f"{sum(meshes[t].on_boundary(i) for i in range(takes[t].num_markers))} boundary markers)"
        for t in takes
    )
    mrows = [[f"`{m}`", ev.method_kind(m), ev.METHOD_DESCRIPTIONS.get(m, "")] for m in methods]
    header = [
        "# Evaluation against baselines and peers",
        "",
        "Generated by `tools/eval_peers.py` (the logic is `facecap_pcl.evaluate`, also behind `facecap evaluate`); "
        "every number below is computed by that script. Command:",
        "",
        "```sh",
        command_line(),
        "```",
        "",
        f"- Date: {env['date']}",
        f"- Machine: `{uname}`, nproc = {nproc}",
        f"- Package: facecap_pcl {env['facecap_pcl']} as installed in the venv (repository HEAD {head}"
        + (", with uncommitted changes to tracked files" if dirty else "")
        + "; the installed build is what was "
        f"measured), compiled core {build_at_start}"
        + (
            ""
            if core_build() == build_at_start
            else f" (the installed core was replaced during the run, now {core_build()}; the numbers are from the one "
            "loaded at the start)"
        )
        + f"; Python {env['python']}, numpy {env['numpy']}",
        "- Peers: " + ", ".join(f"{k} {v}" for k, v in env["peers"].items()) + " (PyPI, run as they are; gapfill "
        "0.0.7 needs `np.int = int` on numpy ≥ 1.24, set before it runs; kineticstoolkit's import-time version check "
        "over the network is skipped)",
        f"- Data: {data}; read from `data/animface/*MoCap.csv` (cm) and converted to mm. All errors are in mm. The "
        "marker mesh of every run is `MarkerMesh.from_take` of the clean take.",
        f"- Run time: {total:.1f} s in total (" + ", ".join(f"{k} {v:.1f} s" for k, v in timings.items()) + ")",
        "",
        "Fill methods (`--methods`): library methods run through `fc.fill_gaps(take, mesh, "
        "fc.GapFillOptions(method=M))`; peers on the same damaged take. Donors and clusters of the peers are "
        "chosen per gap from the markers present over it, nearest first (the mesh's 1-ring first for clusters), "
        "as a user of those packages would pick them.",
        "",
        ev.md_table(["method", "kind", "what it is"], mrows),
        "",
    ]
    doc = "\n".join(header) + "\n" + prose + "\n" + s1 + "\n" + s2 + "\n" + s3 + "\n" + s4 + "\n" + s5
    fc.write_text_atomic(out, doc.rstrip() + "\n", make_parents=True)
    print(f"wrote {out} ({total:.1f} s)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
