# SPDX-License-Identifier: MIT
"""The `facecap` command line."""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
from pathlib import Path
from typing import List, Optional

from . import _core
from .io import read, write
from .stats import take_stats


def _print_info(path: str, stats: dict, out=None) -> None:
    out = out or sys.stdout
    p = lambda *a: print(*a, file=out)  # noqa: E731
    p(f"{path}")
    p(
        f"  markers {stats['markers']}, frames {stats['frames']} "
        f"(first {stats['first_frame']}), {stats['rate']:g} Hz, "
        f"{stats['duration_s']:.3f} s, units {stats['units']}"
    )
    total = stats["markers"] * stats["frames"]
    pct = 100.0 * stats["missing_samples"] / total if total else 0.0
    p(f"  missing samples {stats['missing_samples']} of {total} ({pct:.2f} %)")
    p(
        f"  unlabeled: {stats['unlabeled_columns']} columns, "
        f"{stats['unlabeled_fragments']} fragments"
    )
    width = max([len(m["name"]) for m in stats["per_marker"]] + [6])
    p(f"  {'marker':<{width}}  {'missing':>8}  {'gaps':>5}  {'longest':>8}")
    for m in stats["per_marker"]:
        p(f"  {m['name']:<{width}}  {m['missing']:>8}  {m['gaps']:>5}  {m['longest_gap']:>8}")


def cmd_info(args) -> int:
    take = read(args.file, args.format, rate=args.rate, units=args.units)
    stats = take_stats(take)
    stats["file"] = str(args.file)
    if args.json:
        json.dump(stats, sys.stdout, indent=2)
        print()
    else:
        _print_info(str(args.file), stats)
    return 0


def cmd_convert(args) -> int:
    if Path(args.output).exists() and Path(args.output).resolve() == Path(args.input).resolve():
        raise _core.IoError(f"refusing to convert '{args.input}' onto itself")
    take = read(args.input, args.format, rate=args.rate, units=args.units)
    if args.to_units:
        take = take.to_units(args.to_units)
    write(take, args.output)
    print(f"wrote {args.output}: {take.num_markers} markers, {take.num_frames} frames, {take.units}")
    return 0


def _find_data_dir(explicit: Optional[str]) -> Path:
    candidates: List[Path] = []
    if explicit:
        candidates.append(Path(explicit))
    if os.environ.get("FACECAP_DATA"):
        candidates.append(Path(os.environ["FACECAP_DATA"]))
    candidates.append(Path.cwd() / "data")
    for c in candidates:
        if (c / "animface").is_dir():
            return c
    raise _core.IoError(
        "cannot find the sample data: run from the repository root (which has data/animface/), "
        "or pass --data DIR or set FACECAP_DATA"
    )


def _new_out_dir(out: Path, force: bool) -> Path:
    if out.exists():
        if not force:
            raise _core.IoError(
                f"'{out}' exists; pass --force to replace it, or --out another folder"
            )
        if not (out / ".facecap-demo").exists():
            raise _core.IoError(
                f"'{out}' exists and was not made by 'facecap demo'; refusing to replace it"
            )
    parent = out.resolve().parent
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}-", dir=parent))
    (tmp / ".facecap-demo").write_text("made by facecap demo\n")
    return tmp


def _publish(tmp: Path, out: Path) -> None:
    if out.exists():
        old = out.with_name(f".{out.name}-old")
        if old.exists():
            shutil.rmtree(old)
        out.rename(old)
        tmp.rename(out)
        shutil.rmtree(old)
    else:
        tmp.rename(out)


def cmd_demo(args) -> int:
    data = _find_data_dir(args.data)
    out = Path(args.out)
    tmp = _new_out_dir(out, args.force)
    try:
        sample = data / "animface" / "JawMoCap.c3d"
        print(f"facecap demo: sample {sample}")
        take = read(sample)
        stats = take_stats(take)
        stats["file"] = str(sample)
        _print_info(str(sample), stats)
        with open(tmp / "info.json", "w") as f:
            json.dump(stats, f, indent=2)
        mm = take.to_units("mm")
        for suffix in (".csv", ".trc", ".c3d"):
            target = tmp / f"JawMoCap_mm{suffix}"
            write(mm, target)
            back = read(target)
            print(f"  converted -> {target.name}: {back.num_markers} markers, "
                  f"{back.num_frames} frames, {back.units}")
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    _publish(tmp, out)
    print(f"outputs in {out}/")
    return 0


def _add_read_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--format", choices=["c3d", "trc", "csv", "vicon_csv"], help="input format")
    p.add_argument("--rate", type=float, help="override the frame rate (Hz)")
    p.add_argument("--units", choices=["mm", "cm", "m"], help="override the input units")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="facecap", description="Clean facial motion-capture marker data (facecap_pcl)."
    )
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("info", help="markers, frames, rate and gaps of a take")
    p.add_argument("file")
    p.add_argument("--json", action="store_true", help="print JSON")
    _add_read_options(p)
    p.set_defaults(func=cmd_info)

    p = sub.add_parser("convert", help="convert between C3D, TRC and CSV")
    p.add_argument("input")
    p.add_argument("output")
    p.add_argument("--to-units", choices=["mm", "cm", "m"], help="scale to these units")
    _add_read_options(p)
    p.set_defaults(func=cmd_convert)

    p = sub.add_parser("demo", help="run the main job on the shipped sample")
    p.add_argument("--data", help="the sample data folder (default ./data)")
    p.add_argument("--out", default="facecap-demo-out", help="output folder (new)")
    p.add_argument("--force", action="store_true", help="replace an earlier demo output")
    p.set_defaults(func=cmd_demo)
    return parser


def main(argv: Optional[List[str]] = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except BrokenPipeError:
        # `facecap info x | head`: the reader went away; that is not an error.
        sys.stderr.close()
        return 0
    except (OSError, ValueError) as e:
        print(f"facecap {args.command}: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
