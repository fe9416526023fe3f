# SPDX-License-Identifier: MIT
"""Time the QA page of a long take against its clean: the take of
tools/make_long_take.py (facecap_pcl.longtake), cleaned with the defaults,
then its page written (facecap_pcl.write_qa_page) and, with --browser,
opened in headless Chromium (console errors, load time). Wall-clock
seconds; nothing here is asserted.

Usage::

    .venv/bin/python tools/bench_qa_page.py --minutes 60 --markers 56 [--fragments] [--browser] [--out DIR]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time

import facecap_pcl as fc
from facecap_pcl import longtake


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--minutes", type=float, default=60.0)
    ap.add_argument("--markers", type=int, default=56)
    ap.add_argument("--fragments", action="store_true", help="occluded samples come back as unlabeled fragments")
    ap.add_argument("--fast", action="store_true", help="clean with CleanOptions.fast()")
    ap.add_argument("--browser", action="store_true", help="also open the page in headless Chromium")
    ap.add_argument("--out", help="folder for the page and screenshot (default: a temporary one)")
    ap.add_argument("--json", help="write the numbers here too")
    args = ap.parse_args()
    out = args.out or tempfile.mkdtemp(prefix="facecap-qa-bench-")
    os.makedirs(out, exist_ok=True)
    t0 = time.perf_counter()
    _, damaged = longtake.long_take(args.minutes, args.markers, 0, args.fragments)
    make_s = time.perf_counter() - t0
    options = fc.CleanOptions.fast() if args.fast else fc.CleanOptions()
    t0 = time.perf_counter()
    result = fc.clean(damaged, options=options)
    clean_s = time.perf_counter() - t0
    page = os.path.join(out, f"long_{args.markers}_{args.minutes:g}min.html")
    t0 = time.perf_counter()
    fc.write_qa_page(result, page, before=damaged, options=options, title=os.path.basename(page), force=True)
    page_s = time.perf_counter() - t0
    numbers = dict(
        minutes=args.minutes,
        markers=args.markers,
        frames=damaged.num_frames,
        fragments=damaged.num_unlabeled,
        options="fast" if args.fast else "defaults",
        take_s=make_s,
        clean_s=clean_s,
        page_s=page_s,
        page_mb=os.path.getsize(page) / 1e6,
        page=page,
    )
    if args.browser:
        from facecap_pcl.qa import browser

        check = browser.check_page(page, page[:-5] + ".png")
        numbers.update(load_s=check.load_seconds, console_errors=check.console_errors, missing=check.missing_elements)
    for key, value in numbers.items():
        print(f"{key:>15}: {value:.2f}" if isinstance(value, float) else f"{key:>15}: {value}")
    if args.json:
        fc.write_text_atomic(args.json, json.dumps(numbers, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
