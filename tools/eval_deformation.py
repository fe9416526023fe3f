# SPDX-License-Identifier: MIT
"""Measure the face deformation (issue 5) and write docs/deformation.md.

1. Ground truth from real expression shapes: virtual markers at the AnimFace
   layout on the ICT-FaceKit neutral face, animated by blending 17 of its
   expression shapes under a rigid head motion; the neutral mesh is driven
   from those markers alone and every vertex is compared with the true
   blended mesh (mean, p95, max in mm), per stage.
2. Leave-one-marker-out on the four AnimFace takes: the mesh is driven
   without marker m, and the distance from m's captured position to the
   surface point bound to m is measured, per stage.
3. Folded (flipped) triangles per frame and the solver summaries on the full
   takes.

Usage::

    .venv/bin/python tools/eval_deformation.py --out docs/deformation.md [--quick]
"""

from __future__ import annotations

import argparse
import datetime as _dt
import os
import platform
import time
import warnings

import numpy as np

import facecap_pcl as fc
from facecap_pcl import deform_eval as de
from _docgen import command_line, core_build

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DATA = os.path.join(REPO, "data")
TAKES = ["Jaw", "Cheeks", "Eyebrows", "Nose"]
STAGE_SETS = [("rigid",), ("rigid", "quadratic"), ("rigid", "quadratic", "rbf")]
LABEL = {1: "rigid (Horn)", 2: "+ quadratic (Ceres)", 3: "+ RBF (full model)"}


def fmt(x: float) -> str:
    return f"{x:.2f}"


def ground_truth_section(seeds, frames) -> list:
    ref = fc.read(os.path.join(DATA, "animface", "JawMoCap.csv"))
    mesh, mv = de.ict_setup(ref, os.path.join(DATA, "meshes", "ict_face_area_neutral.obj"))
    expressions = de.load_expressions(os.path.join(DATA, "meshes", "ict_face_area_expressions.npz"))
    rows = {k: [] for k in ["head"] + [len(s) for s in STAGE_SETS]}
    inner_rows = {k: [] for k in rows}
    flips = {len(s): 0 for s in STAGE_SETS}
    moved = []
    inner = None
    for seed in seeds:
        take, truth, _ = de.ground_truth_take(mv, frames=frames, seed=seed, expressions=expressions)
        model = fc.FaceModel(mesh, take, correspondences=mv)
        inner = model.vertex_weights[:, -1] == 0
        neutral = model.reference_vertices
        # Reference: the whole mesh carried by the head's rigid motion only.
        head_idx = [take.marker_index(m) for m in model.regions.head_markers]
        ref_pos = take.positions[0, head_idx]
        head = np.empty_like(truth)
        for f in range(frames):
            head[f] = fc.horn_fit(ref_pos, take.positions[f, head_idx]).apply(neutral)
        rows["head"].append(de.vertex_error_stats(head, truth))
        inner_rows["head"].append(de.vertex_error_stats(head, truth, inner))
        moved.append(float(np.linalg.norm(truth - head, axis=2).mean() * 10))
        for stages in STAGE_SETS:
            r = model.deform(take, fc.DeformOptions(stages=stages))
            rows[len(stages)].append(de.vertex_error_stats(r.vertices, truth))
            inner_rows[len(stages)].append(de.vertex_error_stats(r.vertices, truth, inner))
            flips[len(stages)] += r.report.frames_with_flips

    def avg(lst, key):
        return float(np.mean([d[key] for d in lst]))

    out = [
        "## 1. Ground truth from real expression shapes (ICT-FaceKit)",
        "",
        f"- {len(mv)} virtual markers at the AnimFace layout: `JawMoCap.csv`'s first frame registered to the ICT "
        "neutral face (the shipped correspondences, a similarity), each marker moved to the vertex nearest its "
        "surface point.",
        f"- {len(seeds)} sequences (seeds {', '.join(map(str, seeds))}) of {frames} frames at 60 Hz: 17 ICT "
        "expression shapes (all shipped but `mouthClose`, a corrective shape) blended with smooth random weights "
        "in [0, 1], several at a time, under a rigid head motion of up to 10° and 2 cm.",
        "- The neutral mesh is driven from the markers alone (default 7-region map), and every one of the 9,409 "
        "vertices is compared with the true blended mesh, every frame.",
        f"- Mean true motion of a vertex once the head's rigid motion is removed: {np.mean(moved):.2f} mm.",
        f"- \"Covered\" vertices: the {int(inner.sum())} vertices whose weights lie wholly in the regions, i.e. "
        "within 1.5 marker spacings of a marker. The others (ears, neck, scalp rim) blend into the rigid head "
        "motion, so no marker information reaches them.",
        "",
        "Vertex error, mm (mean over the seeds of each statistic):",
        "",
        "| model | all: mean | all: p95 | all: max | covered: mean | covered: p95 | covered: max | frames with flips |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for key, label in [("head", "head motion only (no face deformation)")] + [
        (len(s), LABEL[len(s)]) for s in STAGE_SETS
    ]:
        out.append(
            f"| {label} | {fmt(avg(rows[key], 'mean'))} | {fmt(avg(rows[key], 'p95'))} | "
            f"{fmt(avg(rows[key], 'max'))} | {fmt(avg(inner_rows[key], 'mean'))} | "
            f"{fmt(avg(inner_rows[key], 'p95'))} | {fmt(avg(inner_rows[key], 'max'))} | "
            f"{flips[key] if key != 'head' else '-'} |"
        )
    full, rigid = avg(rows[3], "mean"), avg(rows[1], "mean")
    out += [
        "",
        f"The full model's mean error over all vertices is {100 * (1 - full / rigid):.0f}% below "
        f"rigid-only ({fmt(full)} vs {fmt(rigid)} mm); over the covered vertices "
        f"{100 * (1 - avg(inner_rows[3], 'mean') / avg(inner_rows[1], 'mean')):.0f}% below.",
        "",
    ]
    return out


def loo_section(step: int) -> list:
    out = [
        "## 2. Leave-one-marker-out on the AnimFace takes",
        "",
        f"For each of the 41 markers m: the mesh is driven without m (it is left out of every fit), and the "
        f"distance from m's captured position to the surface point bound to m is measured in every {step}th "
        f"frame ({60 // step} Hz). Error in mm over all markers and frames:",
        "",
        "| take | frames | " + " | ".join(f"{LABEL[len(s)]}: mean / p95 / max" for s in STAGE_SETS) + " |",
        "| --- | --- | " + " | ".join("---" for _ in STAGE_SETS) + " |",
    ]
    per_region = {}
    means = {len(s): [] for s in STAGE_SETS}
    per_take = {}
    for name in TAKES:
        take = fc.read(os.path.join(DATA, "animface", f"{name}MoCap.csv"))
        sub = fc.Take(take.positions[::step].copy(), list(take.names), take.rate / step, take.units)
        model = fc.FaceModel(os.path.join(DATA, "meshes", "ict_face_area_neutral.obj"), sub)
        cells = []
        for stages in STAGE_SETS:
            res = de.leave_one_out(model, sub, stages)
            err = np.concatenate([v for v in res.values()]) * 10.0
            means[len(stages)].append(float(np.nanmean(err)))
            per_take.setdefault(name, {})[len(stages)] = (float(np.nanmean(err)), float(np.nanpercentile(err, 95)))
            cells.append(f"{np.nanmean(err):.2f} / {np.nanpercentile(err, 95):.2f} / {np.nanmax(err):.2f}")
            if len(stages) == 3:
                for r in model.regions.regions:
                    members = model.regions.members(r)
                    per_region.setdefault(r, []).append(float(np.nanmean([np.nanmean(res[m]) for m in members]) * 10))
        out.append(f"| {name} | {sub.num_frames} | " + " | ".join(cells) + " |")
    behind = [n for n, v in per_take.items() if v[3][0] > min(v[1][0], v[2][0])]
    out += [
        "",
        "Mean over the four takes: " + ", ".join(f"{LABEL[k]} {np.mean(v):.2f} mm" for k, v in means.items()) + ".",
        "",
        (
            "The full model has the lowest mean on every take."
            if not behind
            else "The full model has the lowest mean on every take but "
            + ", ".join(
                f"{n} (mean {per_take[n][3][0]:.2f} vs {min(per_take[n][1][0], per_take[n][2][0]):.2f} mm; "
                f"p95 {per_take[n][3][1]:.2f} vs {min(per_take[n][1][1], per_take[n][2][1]):.2f} mm)"
                for n in behind
            )
            + ", where the RBF spreads the neighbours' residuals, mostly noise after the "
            "quadratic fit, onto the missing marker."
        ),
        "",
        "Full model, mean leave-one-out error per region (mm, mean of the four takes): "
        + ", ".join(f"{r} {np.mean(v):.2f}" for r, v in per_region.items())
        + ".",
        "",
    ]
    return out


def takes_section() -> list:
    out = [
        "## 3. Folded triangles and solver summaries on the full takes",
        "",
        "The shipped ICT face (18,460 triangles) driven by each whole take with the full model; a triangle is "
        "folded when its normal turns against its reference normal.",
        "",
        "| take | frames | frames with folded triangles | max folded in a frame | Ceres not converged "
        "(region-frames) | max iterations | worst region (max RMS fit residual, mm, frame) | wall time, s (ms/frame) |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for name in TAKES:
        take = fc.read(os.path.join(DATA, "animface", f"{name}MoCap.csv"))
        model = fc.FaceModel(os.path.join(DATA, "meshes", "ict_face_area_neutral.obj"), take)
        r = model.deform(take)
        rep = r.report
        if name == "Jaw":
            fc.render_previews(
                r,
                os.path.join(REPO, "docs", "deformation", "jaw_previews.png"),
                fc.preview_frames(r),
                markers=take.positions,
                title="JawMoCap: the ICT face driven by the markers (dots)",
                overwrite=True,
            )
        worst = max(rep.regions, key=lambda x: x.max_rms_residual)
        out.append(
            f"| {name} | {rep.frames} | {rep.frames_with_flips} | {max(rep.flipped_triangles)} | "
            f"{sum(x.not_converged for x in rep.regions)} | {max(x.max_iterations for x in rep.regions)} | "
            f"{worst.name} {worst.max_rms_residual * 10:.2f} (frame {worst.worst_frame}) | "
            f"{rep.seconds:.1f} ({1000 * rep.seconds / rep.frames:.1f}) |"
        )
    out += [
        "",
        "Max iterations 51 is Ceres' limit of 50 reached (the not-converged region-frames); the wall "
        "times come from a 2-core machine that may be running other work (docs/performance.md has the "
        "benchmark).",
        "",
        "![Jaw take: the deformed ICT face with the captured markers](deformation/jaw_previews.png)",
        "",
        "Registration of the ICT face to each take's first frame: a similarity from 14 landmark "
        "correspondences, the other markers snapped to the closest surface point, then three snap-and-warp "
        "passes so that the surface passes through the markers.",
        "",
    ]
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default=os.path.join(REPO, "docs", "deformation.md"))
    ap.add_argument("--quick", action="store_true", help="fewer seeds and frames (a smoke run)")
    args = ap.parse_args()
    warnings.simplefilter("ignore", RuntimeWarning)
    t0 = time.time()
    seeds = [0] if args.quick else [0, 1, 2]
    frames = 200 if args.quick else 600
    step = 20 if args.quick else 6
    body = ground_truth_section(seeds, frames) + loo_section(step) + takes_section()
    head = [
        "# Face deformation: measured",
        "",
        "Per region and frame: rigid (Horn), then rigid + quadratic refined with Ceres (Cauchy loss, pull toward "
        "the identity, warm start), then the RBF residual (phi = r, factored once per region and set of present "
        "markers). Vertices blend the regions with geodesic, compactly supported Shepard weights and fade into "
        "the rigid head motion away from the markers. All errors in mm.",
        "",
        f"Generated by `{command_line()}` on {_dt.datetime.now(_dt.timezone.utc):%Y-%m-%d %H:%M UTC} "
        f"({platform.machine()}, {os.cpu_count()} cores), build {core_build()}, in {time.time() - t0:.0f} s.",
        "",
    ]
    fc.write_text_atomic(args.out, "\n".join(head + body), make_parents=True)
    print("\n".join(body))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
