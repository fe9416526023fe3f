#!/usr/bin/env python3
# SPDX-License-Identifier: MIT
"""Measure the constants of the fill's reported confidence (FilledGap).

On calibration gaps (the random protocol, ``evaluation.fill_confidence``,
on the four AnimFace takes with seeds disjoint from those of
docs/evaluation.md), per gap the ratio actual / expected RMS error of the
default fill, pooled; prints its quantiles, and the factors by which
``kExpectedPerPredicted`` and ``kBound90PerExpected`` in
``cpp/src/gap_filling.cpp`` would have to be multiplied for the expected
error to be right in the median and the bound to cover 90%, for the gaps
of the usual lengths (0.1-5 s) and, with ``--long``, for gaps longer than the
5 s the calibration simulates (5-12 s).

Usage::

    .venv/bin/python tools/calibrate_fill_confidence.py [--seeds 101 102 ...] [--long]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

import facecap_pcl as fc
from facecap_pcl import evaluation as ev

REPO = Path(__file__).resolve().parents[1]
TAKES = ("Jaw", "Cheeks", "Eyebrows", "Nose")


def ratios(seeds, events: int, length_s) -> np.ndarray:
    out = []
    for t in TAKES:
        take = fc.read(REPO / "data" / "animface" / f"{t}MoCap.csv").to_units("mm")
        res = ev.fill_confidence(take, seeds=seeds, events=events, length_s=length_s)
        r = res.actual / res.expected
        out.append(r)
        print(
            f"{t}: {res.gaps} gaps, Spearman {res.spearman:.3f}, under the bound {res.coverage:.3f}, "
            f"median ratio {np.median(r):.3f}",
            file=sys.stderr,
        )
    return np.concatenate(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=list(range(101, 111)))
    ap.add_argument("--events", type=int, default=ev.RANDOM_EVENTS)
    ap.add_argument("--long", action="store_true", help="gaps of 5-12 s instead of the protocol's 0.1-5 s")
    args = ap.parse_args(argv)
    length_s = (5.0, 12.0) if args.long else ev.RANDOM_LENGTH_S
    r = ratios(args.seeds, args.events if not args.long else max(4, args.events // 4), length_s)
    q = np.quantile(r, [0.1, 0.25, 0.5, 0.75, 0.9, 0.95])
    print(f"{r.size} gaps of {length_s[0]}-{length_s[1]} s, seeds {args.seeds}")
    print("actual / expected quantiles 10/25/50/75/90/95%: " + " ".join(f"{v:.3f}" for v in q))
    print(f"kExpectedPerPredicted x {q[2]:.3f} makes the median ratio 1")
    print(f"kBound90PerExpected x {q[4] / q[2]:.3f} (after that) covers 90%")
    return 0


if __name__ == "__main__":
    sys.exit(main())
