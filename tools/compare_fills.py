# SPDX-License-Identifier: MIT
"""Whole-clean accuracy (and time) of variants of the clean's options on the AnimFace captures.

Each of the four AnimFace takes (real data, 41 markers, 60 Hz) is damaged the
way ``facecap demo`` damages its sample (``simulate.damage_like_demo``) with
several seeds, then cleaned with the default options except for what each
variant changes. Prints the RMS error against the capture as recorded, per
take, seed and variant, and the mean per variant. It answers whether a
cheaper fill (or a cheaper option of any stage) keeps the clean's accuracy
once the denoiser has smoothed its output.

A variant is a fill method (``local_neutral``), ``defaults``, ``fast`` (the
preset), or ``NAME:FIELD=VALUE,...`` with fields of ``CleanOptions``, for
example ``rounds3:denoise_options.iterations=3`` or
``noswaps:label_options.fix_swaps=0``. With ``--long-take`` (and
``--long-truth``, its undamaged take: ``tools/make_long_take.py --clean``)
each variant also cleans that take, and its wall time, CPU time and RMS
error are printed too::

    .venv/bin/python tools/compare_fills.py --methods local local_neutral
    .venv/bin/python tools/compare_fills.py --methods defaults noswaps:label_options.fix_swaps=0 \\
        --long-take /tmp/long.c3d --long-truth /tmp/long_clean.c3d
"""

import argparse
import time

import numpy as np

import facecap_pcl as fc
from facecap_pcl import _core, simulate
from facecap_pcl.evaluation import rms_error
from facecap_pcl.face import find_data_dir


def options_for(variant: str, threads: int) -> "fc.CleanOptions":
    """The CleanOptions a variant names (see the module's text)."""
    name, _, fields = variant.partition(":")
    if name == "fast" and not fields:
        options = fc.CleanOptions.fast()
    else:
        options = fc.CleanOptions()
        if not fields and name != "defaults":
            options.fill_options.method = name
    for item in filter(None, fields.split(",")):
        path, sep, text = item.partition("=")
        if not sep:
            raise SystemExit(f"compare_fills: variant {variant!r}: expected FIELD=VALUE, got {item!r}")
        *owners, field = path.split(".")
        target = options
        for owner in owners:
            target = getattr(target, owner)
        current = getattr(target, field)
        value = type(current)(float(text)) if isinstance(current, (bool, int, float)) else text
        setattr(target, field, value)
    options.threads = threads
    return options


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--methods", nargs="+", default=["local", "local_neutral"], help="variants (see above)")
    ap.add_argument("--seeds", nargs="+", type=int, default=[2010, 2011, 2012])
    ap.add_argument("--threads", type=int, default=0)
    ap.add_argument("--long-take", help="a damaged long take to clean with each variant too")
    ap.add_argument("--long-truth", help="its undamaged take")
    args = ap.parse_args()
    if bool(args.long_take) != bool(args.long_truth):
        ap.error("--long-take and --long-truth go together")
    variants = {v: options_for(v, args.threads) for v in args.methods}
    totals = {v: [] for v in variants}
    print("| take | seed | " + " | ".join(f"{v}, mm" for v in variants) + " |")
    print("| --- | --- | " + " | ".join("---" for _ in variants) + " |")
    for name in ("Jaw", "Cheeks", "Eyebrows", "Nose"):
        take = fc.read(find_data_dir(None) / "animface" / f"{name}MoCap.csv").to_units("mm")
        mesh = _core.MarkerMesh.from_take(take)
        for seed in args.seeds:
            _, damaged = simulate.damage_like_demo(take, np.random.default_rng(seed), mesh=mesh)
            row = []
            for v, options in variants.items():
                totals[v].append(rms_error(fc.clean(damaged, mesh, options).take.positions, take.positions))
                row.append(f"{totals[v][-1]:.3f}")
            print(f"| {name} | {seed} | " + " | ".join(row) + " |")
    print("| mean | | " + " | ".join(f"{np.mean(totals[v]):.3f}" for v in variants) + " |")
    if args.long_take:
        damaged, truth = fc.read(args.long_take), fc.read(args.long_truth)
        mesh = _core.MarkerMesh.from_take(damaged)
        print(f"\n{args.long_take}: {damaged.num_frames} frames x {damaged.num_markers} markers\n")
        print("| variant | wall s | CPU s | RMS error, mm |")
        print("| --- | --- | --- | --- |")
        for v, options in variants.items():
            wall, cpu = time.perf_counter(), time.process_time()
            result = fc.clean(damaged, mesh, options)
            wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
            rms = rms_error(result.take.positions, truth.positions)
            print(f"| {v} | {wall:.1f} | {cpu:.1f} | {rms:.3f} |", flush=True)


if __name__ == "__main__":
    main()
