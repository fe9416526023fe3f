# SPDX-License-Identifier: MIT
"""The QA pages of real takes, opened in headless Chromium, with a
screenshot of each in docs/qa/ and docs/qa/README.md listing them.

The four AnimFace takes (data/animface/) and the OptiTrack take are
gap-free, so they are damaged as ``facecap demo`` damages its sample
(simulate.damage_like_demo, seed 2010, in mm); the numediart body take is
cleaned as captured (its gaps are real). The pages themselves (about 8 MB
each, plotly.js embedded) go to --pages, not into the repository.

Usage::

    .venv/bin/python tools/qa_pages.py --pages /tmp/qa-pages [--docs docs/qa]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from dataclasses import dataclass, field
from typing import Any, Dict, List

import numpy as np

import facecap_pcl as fc
from facecap_pcl.qa import browser
from _docgen import REPO, command_line, core_build

REAL = os.path.normpath(os.path.join(REPO, "..", "shared", "data", "real"))


@dataclass(frozen=True)
class QaTake:
    """A take of the QA pages: where it is, how to read it, whether to damage it."""

    name: str
    path: str
    lab: str
    damage: bool = True  # gap-free: damaged as facecap demo damages its sample
    read: Dict[str, Any] = field(default_factory=dict)


TAKES = [
    QaTake(f"{stem}", os.path.join(REPO, "data", "animface", f"{stem}.{ext}"), "AnimFace (Bournemouth)")
    for stem, ext in (("JawMoCap", "c3d"), ("CheeksMoCap", "csv"), ("EyebrowsMoCap", "csv"), ("NoseMoCap", "csv"))
] + [
    QaTake(
        "optitrack_20200211",
        os.path.join(REAL, "facial", "optitrack_17markers_hamin7", "20200211.csv"),
        "OptiTrack, 17 face markers (rate assumed 120 Hz)",
        read=dict(rate=120.0, units="m"),
    ),
    QaTake(
        "numediart_03_rolling",
        os.path.join(REAL, "body", "numediart_03_rolling.c3d"),
        "numediart (Mons), body C3D, its own gaps",
        damage=False,
    ),
]


def damaged_take(spec: QaTake) -> "fc.Take":
    take = fc.read(spec.path, **spec.read)
    if not spec.damage:
        return take
    mm = take.to_units("mm")
    mesh = fc.MarkerMesh.from_take(mm)
    _, damaged = fc.simulate.damage_like_demo(mm, np.random.default_rng(2010), mesh=mesh)
    return damaged


def make_page(spec: QaTake, pages: str, docs: str, driver) -> Dict[str, Any]:
    take = damaged_take(spec)
    options = fc.CleanOptions()
    t0 = time.perf_counter()
    result = fc.clean(take, options=options)
    clean_s = time.perf_counter() - t0
    page = os.path.join(pages, f"{spec.name}.html")
    title = f"{spec.name} ({'damaged as facecap demo does' if spec.damage else 'as captured'})"
    t0 = time.perf_counter()
    fc.write_qa_page(result, page, before=take, options=options, title=title, force=True)
    page_s = time.perf_counter() - t0
    shot = os.path.join(docs, f"{spec.name}.png")
    check = browser.check_page(page, shot, driver)
    compact_png(shot)
    row = dict(
        name=spec.name,
        lab=spec.lab,
        frames=take.num_frames,
        markers=take.num_markers,
        clean_s=clean_s,
        page_s=page_s,
        page_mb=os.path.getsize(page) / 1e6,
        load_s=check.load_seconds,
        console_errors=check.console_errors,
        missing=check.missing_elements,
    )
    print(
        f"{spec.name}: {row['frames']} x {row['markers']}, clean {clean_s:.1f} s, page {page_s:.1f} s "
        f"{row['page_mb']:.1f} MB, Chromium {check.load_seconds:.1f} s, console errors {len(check.console_errors)}, "
        f"missing {check.missing_elements or 'none'}",
        flush=True,
    )
    for e in check.console_errors:
        print(f"  console: {e}")
    return row


README_TAKE = "JawMoCap"  # the repository README shows the top of its page


def compact_png(path: str) -> None:
    """A screenshot in 256 colours (a third of its size; the plots' flat
    colours survive), for the repository."""
    from PIL import Image  # matplotlib's dependency

    with Image.open(path) as im:
        small = im.convert("RGB").quantize(colors=256, method=Image.Quantize.MEDIANCUT)
    small.save(path, optimize=True)


def top_of_page(screenshot: str, out: str, height: int = 1400) -> None:
    """The summary and timeline of a page's screenshot, for the README."""
    from PIL import Image  # matplotlib's dependency

    with Image.open(screenshot) as im:
        im.crop((0, 0, im.width, min(height, im.height))).save(out, optimize=True)


def readme(rows: List[Dict[str, Any]]) -> str:
    lines = [
        "# QA pages of real takes",
        "",
        "Made by `" + command_line() + f"` ({core_build()}). Each page is one HTML file that opens "
        "offline (plotly.js embedded): `facecap clean IN -o OUT --html PAGE`, or `facecap report REPORT.json "
        "-o PAGE` from the JSON report of `facecap clean --report`. The pages are not committed (about 8 MB "
        "each); the command above writes them. Each was opened in headless Chromium (Debian's `chromium`, "
        "driven by selenium, as `tests/python/test_qa_page.py` does), which logged the console errors counted "
        "below and took the screenshot.",
        "",
        "The AnimFace and OptiTrack takes are gap-free, so they are damaged as `facecap demo` damages its "
        "sample (occlusions that come back as unlabeled fragments, ghosts, 1 mm noise, 0.5 % spikes of "
        "10 mm; seed 2010); the numediart body take is cleaned as captured.",
        "",
        "| take | lab | frames x markers | clean (s) | page written (s) | page (MB) | Chromium load (s) "
        "| console errors | screenshot |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in rows:
        lines.append(
            f"| {r['name']} | {r['lab']} | {r['frames']} x {r['markers']} | {r['clean_s']:.1f} | {r['page_s']:.1f} "
            f"| {r['page_mb']:.1f} | {r['load_s']:.1f} | {len(r['console_errors'])} | [png]({r['name']}.png) |"
        )
    lines += [
        "",
        "Times are wall-clock seconds on the development machine, shared with other jobs, so they vary "
        "from run to run; the page's time for a 1-hour take is measured by `tools/bench_qa_page.py`.",
        "",
    ]
    for r in rows:
        lines += [f"## {r['name']}", "", f"![QA page of {r['name']}]({r['name']}.png)", ""]
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--pages", required=True, help="folder for the HTML pages (made if missing)")
    ap.add_argument("--docs", default=os.path.join(REPO, "docs", "qa"), help="folder of the screenshots and README")
    ap.add_argument("--only", nargs="+", metavar="NAME", help="only these takes")
    args = ap.parse_args()
    os.makedirs(args.pages, exist_ok=True)
    os.makedirs(args.docs, exist_ok=True)
    takes = [t for t in TAKES if not args.only or t.name in args.only]
    rows = []
    with browser.chromium() as driver:
        for spec in takes:
            rows.append(make_page(spec, args.pages, args.docs, driver))
    if not args.only:
        fc.write_text_atomic(os.path.join(args.docs, "README.md"), readme(rows))
    if any(t.name == README_TAKE for t in takes):
        top_of_page(os.path.join(args.docs, f"{README_TAKE}.png"), os.path.join(args.docs, f"{README_TAKE}_top.png"))
    return 1 if any(r["console_errors"] or r["missing"] for r in rows) else 0


if __name__ == "__main__":
    sys.exit(main())
