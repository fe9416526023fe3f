# SPDX-License-Identifier: MIT
"""Benchmark every stage on long takes and write docs/performance.md.

Usage::

    .venv/bin/python tools/bench.py --minutes 1 --markers 41 56 --io-minutes 60 --clean-minutes 60 \
        --fragment-minutes 10 60 --batch-takes 40 --out docs/performance.md
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import os
import platform
import sys
import time

import facecap_pcl as fc
from facecap_pcl import bench
from _docgen import command_line, core_build

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

# How to reproduce and read this page; the page is written whole by this tool.
REPRODUCE = [
    "## How to reproduce",
    "",
    "- This page and `docs/performance.json` (every number on it): the command at the top, from the repository's "
    "root, after `bash tools/setup.sh`. It takes a few minutes on 2 cores.",
    "- The 1-hour clean alone: `.venv/bin/facecap bench --minutes 60 --clean-only`, and with `--fast`.",
    "- The stages one by one, in C++: build with `-DFACECAP_BUILD_TESTS=ON`, then "
    "`build/release/tools/perf/facecap_clean_stages DAMAGED.c3d CLEAN.c3d THREADS`, on the takes of "
    "`tools/make_long_take.py --minutes 60 --markers 56` (without and with `--clean`). Configured with "
    "`-DFACECAP_COUNT_FITS=ON`, the library also counts its rotation fits (which costs time: take timings from a "
    "build without it).",
    "- Two builds compared: run each build's clean of the same take in turn, several times, and compare the "
    "medians as a ratio. Timings of different runs of this page are not comparable.",
    "",
    "## Reading the timings",
    "",
    "Timings on a 2-core virtual machine vary by up to about 30% between runs of one build, with the host's load. "
    "Compare rows of one run, not rows of different runs. CPU seconds come from `time.process_time`; a stage's peak "
    "memory is its own high-water mark (VmHWM, reset before it) over what was resident before it. "
    "`docs/performance-history.md` is the notebook of what each change to the speed measured, and why.",
    "",
]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--minutes", type=float, nargs="+", default=[1.0])
    ap.add_argument("--markers", type=int, nargs="+", default=[56])
    ap.add_argument("--io-minutes", type=float, default=0.0, help="also time C3D write/read of a take this long")
    ap.add_argument(
        "--clean-minutes", type=float, default=0.0, help="also time the full clean of a 56-marker take this long"
    )
    ap.add_argument(
        "--fragment-minutes",
        type=float,
        nargs="*",
        default=[],
        help="also time the full clean of 56-marker takes this long whose occlusions come back as unlabeled fragments",
    )
    ap.add_argument(
        "--batch-takes", type=int, default=0, help="also time fc.batch on this many takes against a serial loop"
    )
    ap.add_argument("--batch-minutes", type=float, default=1.0, help="the length of each batch take (default 1)")
    ap.add_argument("--out", default=os.path.join(REPO, "docs", "performance.md"))
    args = ap.parse_args()
    t0 = time.time()
    sections, results = [], []
    for markers in args.markers:
        for minutes in args.minutes:
            print(f"== {minutes:g} min, {markers} markers", flush=True)
            r = bench.run(minutes, markers, deform=(markers == 41))
            results.append(r)
            sections += [f"## {minutes:g} min, {markers} markers", "", bench.table(r)]
    if args.io_minutes:
        print(f"== C3D I/O, {args.io_minutes:g} min, 56 markers", flush=True)
        r = bench.io_only(args.io_minutes, 56)
        results.append(r)
        t = r["take"]
        sections += [
            f"## C3D I/O: {args.io_minutes:g} min, 56 markers",
            "",
            f"{t['frames']} frames x {t['markers']} markers, raw positions {t['raw_mb']:.0f} MB, "
            f"file {t['file_mb']:.0f} MB.",
            "",
            "| stage | seconds | marker-frames/s | peak MB (x raw) |",
            "| --- | --- | --- | --- |",
        ]
        sections += [
            f"| {s['stage']} | {s['seconds']:.2f} | {s['marker_frames_per_s']:.3g} | {s['peak_mb']:.0f} "
            f"({s['peak_mb'] / t['raw_mb']:.1f}) |"
            for s in r["stages"]
        ] + [""]
    if args.clean_minutes:
        print(f"== clean, {args.clean_minutes:g} min, 56 markers", flush=True)
        pair = [bench.clean_only(args.clean_minutes, 56, fast=fast) for fast in (False, True)]
        results += pair
        sections += [f"## Full clean: {args.clean_minutes:g} min, 56 markers", "", bench.clean_table(pair)]
    if args.fragment_minutes:
        rows = []
        for minutes in args.fragment_minutes:
            print(f"== clean with fragments, {minutes:g} min, 56 markers", flush=True)
            for fast in (False, True):
                r = bench.clean_only(minutes, 56, fragments=True, fast=fast)
                results.append(r)
                t, c = r["take"], r["stages"][0]
                rows.append(
                    f"| {minutes:g} min | {'fast preset' if fast else 'defaults'} | {t['frames']} | "
                    f"{t['fragments']:,} | {c['seconds']:.1f} | "
                    f"{c['cpu_seconds']:.1f} | {c['peak_mb']:.0f} ({c['peak_mb'] / t['raw_mb']:.2f}) | "
                    f"{t['clean_rms_mm']:.3f} | {t['left_missing']} | {t['from_fills']} |"
                )
        sections += [
            "## Full clean with unlabeled fragments, 56 markers",
            "",
            "The same takes, but every occluded marker comes back as unlabeled fragments (one per stretch "
            "between its gaps, as `simulate.fragment` cuts them), plus ghost points; the labeling must "
            f"re-attach them. `pipeline.clean` on {os.cpu_count()} threads, with the default options and "
            "with `CleanOptions.fast()`.",
            "",
            "| take | options | frames | fragments | wall seconds | CPU seconds | peak MB (x raw) | "
            "RMS error, mm | left missing | filled from fills |",
            "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
            *rows,
            "",
        ]
    if args.clean_minutes:
        print("== presets on the AnimFace captures", flush=True)
        rows = bench.presets_on_real_takes()
        results.append({"kind": "presets", "presets_on_real_takes": rows})
        sections += [
            "## The defaults and the fast preset on the AnimFace captures (real data)",
            "",
            "The four AnimFace takes (41 markers, 60 Hz), damaged as `facecap demo` damages its sample "
            "(occlusions that come back as unlabeled fragments, ghosts, 1 mm noise, 0.5% spikes of 10 mm), "
            f"then cleaned on {os.cpu_count()} threads with the default options and with "
            "`CleanOptions.fast()`. The RMS error is against the capture as recorded.",
            "",
            bench.presets_table(rows),
        ]
    if args.batch_takes:
        import bench_batch

        print(f"== batch, {args.batch_takes} takes of {args.batch_minutes:g} min", flush=True)
        r = bench_batch.run(args.batch_takes, args.batch_minutes)
        results.append(r)
        sections += bench_batch.section(r)
    head = [
        "# Performance",
        "",
        f"Generated by `{command_line()}` on {_dt.datetime.now(_dt.timezone.utc):%Y-%m-%d %H:%M UTC}, "
        f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, build {core_build()}, "
        f"in {time.time() - t0:.0f} s. Takes from `facecap_pcl.longtake` (the AnimFace captures at 120 Hz, "
        "chained; occlusions, 1 mm noise, spikes). Labeling, gap filling and denoising run on every core unless a "
        "row says 1 thread.",
        "",
    ]
    targets = ["## Against the targets", "", bench.targets_table(results)]
    fc.write_text_atomic(args.out, "\n".join(head + targets + sections + REPRODUCE), make_parents=True)
    fc.write_text_atomic(os.path.splitext(args.out)[0] + ".json", json.dumps(results, indent=1) + "\n")
    print("\n".join(sections))
    return 0


if __name__ == "__main__":
    sys.exit(main())
