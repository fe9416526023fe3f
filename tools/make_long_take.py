# SPDX-License-Identifier: MIT
"""Build a long benchmark take from the real AnimFace captures (see
facecap_pcl.longtake): resampled to 120 Hz, chained forward and reversed with
blended joins, 41, 56 or up to 200 markers, with occlusions (optionally as
unlabeled fragments), 1 mm noise and spikes.

Usage::

    .venv/bin/python tools/make_long_take.py --minutes 60 --markers 56 -o /tmp/long_56_60min.c3d
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

import facecap_pcl as fc
from facecap_pcl import longtake


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--minutes", type=float, default=1.0)
    ap.add_argument("--markers", type=int, default=41, help="41, 56 or up to 200")
    ap.add_argument("--fragments", action="store_true", help="unlabeled fragments too")
    ap.add_argument("--clean", action="store_true", help="write the undamaged take instead")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("-o", "--output", required=True, help=".c3d, .trc or .csv")
    args = ap.parse_args()
    t0 = time.time()
    clean, damaged = longtake.long_take(args.minutes, args.markers, args.seed, args.fragments)
    take = clean if args.clean else damaged
    fc.write(take, args.output)
    missing = float(np.isnan(take.positions).any(axis=2).mean())
    print(
        f"{args.output}: {take.num_frames} frames ({args.minutes:g} min at {longtake.RATE:g} Hz), "
        f"{take.num_markers} markers, {take.num_unlabeled} fragments, {100 * missing:.1f}% missing, "
        f"in {time.time() - t0:.1f} s"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
