# SPDX-License-Identifier: MIT
"""The `facecap` command line."""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
from pathlib import Path
from typing import List, Optional

import numpy as np

from . import __version__, _core, simulate
from .animate import animate_into
from .face import find_data_dir
from .io import check_output_folder, new_output_folder, prepare_outputs, read, write, write_text_atomic
from .pipeline import clean
from .report import clean_report, to_dict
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
    p(f"  unlabeled: {stats['unlabeled_columns']} columns, {stats['unlabeled_fragments']} fragments")
    for w in stats.get("warnings", []):
        p(f"  warning: {w}")
    width = max([len(m["name"]) for m in stats["per_marker"]] + [6])
    p(f"  {'marker':<{width}}  {'missing':>8}  {'gaps':>5}  {'longest':>8}")
    for m in stats["per_marker"]:
        p(f"  {m['name']:<{width}}  {m['missing']:>8}  {m['gaps']:>5}  {m['longest_gap']:>8}")


def _frames_text(frames: slice) -> str:
    return f"{'' if frames.start is None else frames.start}:{'' if frames.stop is None else frames.stop}"


def select_frames(take, frames: slice):
    """`take[frames]` for --frames A:B, where an end beyond the take or an
    empty range is an error naming the option (Python's slice would clamp)."""
    n = take.num_frames
    for end in (frames.start, frames.stop):
        if end is not None and not -n <= end <= n:
            raise ValueError(
                f"--frames {_frames_text(frames)}: frame {end} is outside the take's {n} frames "
                f"(0 to {n - 1}, or -{n} to -1 from the end)"
            )
    part = take[frames]
    if part.num_frames == 0:
        raise ValueError(f"--frames {_frames_text(frames)} selects none of the take's {n} frames")
    return part


def select_markers(take, names: List[str]):
    """`take.select(names)` for --markers, its error naming the option."""
    try:
        return take.select(names)
    except ValueError as e:
        raise ValueError(f"--markers: {e}; the take has {', '.join(take.names)}") from None


def read_take(args, path):
    """Read `path` with the command's read options, then keep the --frames
    and --markers asked for."""
    take = read(path, **_read_options(args))
    if args.frames is not None:
        take = select_frames(take, args.frames)
    if args.markers is not None:
        take = select_markers(take, args.markers)
    return take


def cmd_info(args) -> int:
    take = read_take(args, args.file)
    stats = take_stats(take)
    stats["file"] = str(args.file)
    if args.json:
        json.dump(stats, sys.stdout, indent=2)
        print()
    else:
        _print_info(str(args.file), stats)
    return 0


def cmd_convert(args) -> int:
    prepare_outputs({"OUT": args.output}, {"input": args.input}, args.force)
    take = read_take(args, args.input)
    if args.to_units:
        take = take.to_units(args.to_units)
    write(take, args.output)
    print(f"wrote {args.output}: {take.num_markers} markers, {take.num_frames} frames, {take.units}")
    return 0


def _clean_options(args) -> "_core.CleanOptions":
    o = _core.CleanOptions.fast() if args.fast else _core.CleanOptions()
    o.label, o.fill, o.denoise, o.threads = not args.no_label, not args.no_fill, not args.no_denoise, args.threads
    lo, fo, do = o.label_options, o.fill_options, o.denoise_options
    if args.threshold is not None:
        lo.threshold_ratio = args.threshold
    if args.fill_method:
        fo.method = args.fill_method
    if args.max_gap is not None:
        fo.max_gap_s = args.max_gap
    if args.kernel:
        do.kernel = args.kernel
    if args.half_width is not None:
        do.half_width_s = args.half_width
    if args.cutoff is not None:
        do.cutoff_hz = args.cutoff
    if args.no_spikes:
        do.reject_spikes = False
    if args.max_correction is not None:
        do.max_correction = args.max_correction
    if args.max_edge_gap is not None:
        fo.max_edge_gap_s = args.max_edge_gap
    o.reference_frame, o.drop_unseen = args.reference_frame, args.drop_unseen
    o.label_options, o.fill_options, o.denoise_options = lo, fo, do
    return o


def _progress_bar(take, enabled: bool):
    """A tqdm bar per stage for long takes (on a terminal), else None."""
    if not enabled:
        return None, lambda: None
    from tqdm import tqdm

    state = {"bar": None, "stage": None}

    def update(stage: str, fraction: float) -> None:
        if stage != state["stage"]:
            if state["bar"] is not None:
                state["bar"].close()
            state["bar"] = tqdm(
                total=100, desc=f"{stage:<16}", unit="%", leave=False, bar_format="{desc} {bar} {percentage:3.0f}%"
            )
            state["stage"] = stage
        bar = state["bar"]
        bar.update(int(round(100 * fraction)) - bar.n)

    def close() -> None:
        if state["bar"] is not None:
            state["bar"].close()

    return update, close


def print_clean_summary(take, result, out=None) -> None:
    """The one-screen summary of a clean."""
    out = out or sys.stdout
    rep = result.report
    p = lambda *a: print(*a, file=out)  # noqa: E731
    p(
        f"  {rep.frames} frames x {rep.markers} markers; mesh {result.mesh.triangles.shape[0]} triangles, "
        f"mean edge {result.mesh.mean_edge_length:.2f} {take.units}"
    )
    p(f"  missing samples: {rep.missing_before} before, {rep.missing_after} after")
    for w in rep.warnings:
        p(f"  warning: {w}")
    if rep.left_out:
        p(
            f"  left out of the marker mesh ({len(rep.left_out)}; the stages leave them as they are): "
            + "; ".join(f"{m.name} ({m.reason})" for m in rep.left_out)
        )
    if rep.labeled:
        lab = rep.label
        p(
            f"  label:   {len(lab.assignments)} fragments joined ({lab.labeled_samples} samples), "
            f"{len(lab.rejections)} left unlabeled, {len(lab.swaps)} swaps undone"
        )
    if rep.filled:
        fill = rep.fill
        p(
            f"  fill:    {fill.filled} samples filled ({fill.method}), {fill.still_missing} still missing "
            f"in {len(fill.unfilled)} gaps"
        )
        worst = sorted(fill.unfilled, key=lambda g: -g.length)[:3]
        for g in worst:
            p(f"           left: {g.marker} frames {g.first}..{g.first + g.length - 1} ({g.reason})")
        if fill.from_fills:
            per = np.array(fill.from_fills_per_marker)
            top = ", ".join(f"{take.names[i]} ({per[i]})" for i in np.argsort(-per)[:3] if per[i] > 0)
            p(
                f"  warning: {fill.from_fills} samples were filled mostly from neighbors that were filled "
                f"themselves, where their error is not bounded: {top}; --max-gap limits the gaps filled"
            )
    if rep.denoised:
        dn = rep.denoise
        cutoff = f"cutoff {dn.cutoff_hz:.2f} Hz" if dn.cutoff_hz > 0 else "no cutoff lowers the error: d kept"
        p(
            f"  denoise: {dn.filtered} samples filtered ({dn.kernel}, {cutoff}), "
            f"{dn.spikes_removed} spikes removed, {dn.unfiltered} kept (no neighbors)"
        )
        if dn.suspect_samples:
            p(
                f"           {dn.suspect_samples} samples left as captured in {len(dn.suspects)} suspect runs: their "
                f"correction would exceed max_correction ({dn.max_correction:.4g} {take.units}; noise level "
                f"{dn.noise_level:.4g})"
            )
    names = result.take.names
    if rep.filled and len(names):
        per = np.array(rep.fill.filled_per_marker)
        order = np.argsort(-per)[:3]
        worst = ", ".join(f"{names[i]} ({per[i]} filled)" for i in order if per[i] > 0)
        if worst:
            p(f"  worst markers: {worst}")


def show_progress(args) -> bool:
    """Progress bars are drawn only on a terminal (and not with --quiet)."""
    return not getattr(args, "quiet", False) and sys.stderr.isatty()


def _selection_record(args) -> dict:
    """How the clean read its input, for `facecap report` to read it again
    the same way: the read options and the --frames and --markers kept."""
    frames = None if args.frames is None else [args.frames.start, args.frames.stop]
    return dict(_read_options(args), frames=frames, markers=args.markers)


def cmd_clean(args) -> int:
    prepare_outputs(
        {"-o": args.output, "--report": args.report, "--save-mesh": args.save_mesh, "--html": args.html},
        {"input": args.input, "--mesh file": args.mesh, "--neutral file": args.neutral},
        args.force,
    )
    if args.mesh and args.neutral:
        raise ValueError("pass --mesh or --neutral, not both: a mesh file takes its reference pose from the take")
    take = read_take(args, args.input)
    mesh = None
    if args.mesh:
        mesh = _core.MarkerMesh.load(args.mesh, take, args.reference_frame)
    neutral = read(args.neutral) if args.neutral else None
    options = _clean_options(args)
    show = show_progress(args) and take.num_frames * take.num_markers > 200_000
    update, close = _progress_bar(take, show)
    try:
        result = clean(take, mesh, options, progress=update, neutral=neutral)
    finally:
        close()
    write(result.take, args.output)
    if args.report:
        report = clean_report(result, options, args.input, args.output, _selection_record(args))
        write_text_atomic(args.report, json.dumps(report, indent=2) + "\n")
    if args.save_mesh:
        result.mesh.save(args.save_mesh)
    if args.html:
        from .qa import write_qa_page

        # prepare_outputs has refused an existing page without --force
        write_qa_page(result, args.html, before=take, options=options, title=Path(args.input).name, force=True)
    if not args.quiet:
        print(f"cleaned {args.input} -> {args.output}")
        print_clean_summary(take, result)
    return 0


# facecap batch: 0 when every take is done, else the number of takes that
# failed (at most BATCH_MAX_FAILED); a batch that cannot start exits BATCH_CANNOT_RUN.
BATCH_MAX_FAILED = 100
BATCH_CANNOT_RUN = 101
BATCH_INTERRUPTED = 130  # as a shell reports a command stopped by Ctrl-C


def cmd_batch(args) -> int:
    from .batch import batch
    from .batch.config import option_actions

    given = {k: v for k, v in vars(args).items() if k in option_actions()}
    log = (lambda text: None) if args.quiet else (lambda text: print(text, file=sys.stderr))
    try:
        result = batch(
            args.inputs,
            args.output,
            given,
            config=args.config,
            scheduler=args.scheduler,
            workers=args.workers,
            force=args.force,
            retry_failed=args.retry_failed,
            output_format=args.to,
            html=not args.no_html,
            progress=show_progress(args),
            log=log,
        )
    except (OSError, ValueError) as e:
        print(f"facecap batch: error: {_error_text(e, args.command_parser)}", file=sys.stderr)
        return BATCH_CANNOT_RUN
    except KeyboardInterrupt:
        print(
            "facecap batch: interrupted; the takes finished so far are in manifest.jsonl, and the same command "
            "finishes the rest",
            file=sys.stderr,
        )
        return BATCH_INTERRUPTED
    for record in result.records:
        if record["status"] == "failed":
            print(f"failed: {record['take']}: {record['error']}", file=sys.stderr)
    if not args.quiet:
        print(
            f"facecap batch: {len(result.done)} takes cleaned, {len(result.failed)} failed, "
            f"{len(result.skipped)} already done (skipped); outputs and manifest.jsonl in {args.output}/"
        )
    return min(len(result.failed), BATCH_MAX_FAILED)


def cmd_report(args) -> int:
    from . import qa

    report = qa.load_report(args.result)
    prepare_outputs(
        {"-o": args.output},
        {
            "RESULT": args.result,
            "--mesh file": args.mesh,
            "input take": report.get("input"),
            "output take": report.get("output"),
        },
        args.force,
    )
    source = qa.source_from_report(args.result, mesh_file=args.mesh)
    qa.write_qa_page(source, args.output, force=True)  # prepare_outputs has refused an existing page
    if not args.quiet:
        print(f"wrote {args.output}: the QA page of {source.title}")
    return 0


def cmd_animate(args) -> int:
    from .face import sample_mesh_path

    out = Path(args.output)
    inputs = [args.take, args.mesh, args.regions, args.landmarks]
    check_output_folder(out, args.force, "animate", inputs)  # before the work, not after it
    take = read_take(args, args.take)
    if args.clean:
        take = clean(take).take
    mesh = args.mesh or sample_mesh_path()
    with new_output_folder(out, args.force, "animate", inputs) as tmp:
        animate_into(
            tmp,
            take,
            mesh,
            regions=args.regions,
            correspondences=args.landmarks,
            stages=args.stages,
            obj=args.obj,
            progress=show_progress(args),
            quiet=args.quiet,
        )
    print(f"facecap animate: outputs in {out}/")
    return 0


def cmd_bench(args) -> int:
    from . import bench

    prepare_outputs({"--json": args.json}, {}, args.force)
    if args.clean_only:
        result = bench.clean_only(
            args.minutes, args.markers, threads=args.threads, fragments=args.fragments, fast=args.fast
        )
        print(bench.clean_table(result), end="")
    else:
        result = bench.run(
            args.minutes, args.markers, fill_methods=args.fill_methods, deform=args.markers == 41, threads=args.threads
        )
        print(bench.table(result), end="")
    if args.json:
        write_text_atomic(args.json, json.dumps(result, indent=1) + "\n")
    return 0


def cmd_demo(args) -> int:
    data = find_data_dir(args.data)
    out = Path(args.out)
    with new_output_folder(out, args.force, "demo", inputs=[data]) as tmp:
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
            print(f"  converted -> {target.name}: {back.num_markers} markers, {back.num_frames} frames, {back.units}")
        # The main job: damage the clean sample the way a far-away body setup
        # does (occlusions that come back as unlabeled fragments, ghosts,
        # noise and spikes), clean it, and score it against the original.
        rng = np.random.default_rng(2010)
        mesh = _core.MarkerMesh.from_take(mm)
        frag, damaged = simulate.damage_like_demo(mm, rng, mesh=mesh)
        write(damaged, tmp / "JawMoCap_damaged.c3d")
        result = clean(damaged, mesh)
        write(result.take, tmp / "JawMoCap_cleaned.c3d")
        write(result.take, tmp / "JawMoCap_cleaned.csv")
        mesh.save(tmp / "JawMoCap_marker_mesh.txt")
        report = to_dict(result.report)
        err = np.linalg.norm(result.take.positions - mm.positions, axis=2)
        noisy = np.linalg.norm(damaged.positions - mm.positions, axis=2)
        right = sum(a.samples for a in result.report.label.assignments if frag.truth[a.fragment] == a.marker)
        wrong = sum(1 for a in result.report.label.assignments if frag.truth[a.fragment] != a.marker)
        truth_samples = sum(n for k, n in frag.samples.items() if frag.truth[k] is not None)
        report["demo_score"] = {
            "fragments": len(frag.truth),
            "fragment_samples_labeled_correctly_pct": 100.0 * right / max(truth_samples, 1),
            "wrong_merges": wrong,
            "rms_error_mm_damaged": float(np.sqrt(np.nanmean(noisy**2))),
            "rms_error_mm_cleaned": float(np.sqrt(np.nanmean(err**2))),
            "samples_still_missing": int(np.isnan(err).sum()),
        }
        with open(tmp / "clean_report.json", "w") as f:
            json.dump(report, f, indent=2)
        print("  cleaned a damaged copy (JawMoCap_damaged.c3d -> JawMoCap_cleaned.c3d):")
        print_clean_summary(mm, result)
        sc = report["demo_score"]
        print(
            f"  score vs the original: {sc['fragment_samples_labeled_correctly_pct']:.2f}% of "
            f"{sc['fragments']} fragments' samples labeled right, {sc['wrong_merges']} wrong merges; "
            f"RMS error {sc['rms_error_mm_damaged']:.2f} mm -> {sc['rms_error_mm_cleaned']:.2f} mm"
        )
        # Then the animation: the shipped ICT-FaceKit face driven by the cleaned markers.
        print("  animating the ICT-FaceKit face with the cleaned markers (animation/):")
        (tmp / "animation").mkdir()
        animate_into(
            tmp / "animation", result.take, data / "meshes" / "ict_face_area_neutral.obj", progress=show_progress(args)
        )
    print(f"outputs in {out}/")
    return 0


def cmd_evaluate(args) -> int:
    import shlex

    from . import evaluation

    words = [
        "facecap",
        "evaluate",
        str(args.take),
        "--task",
        args.task,
        "--protocol",
        args.protocol,
        "--seed",
        str(args.seed),
        "--out",
        str(args.out),
    ]
    if args.methods:
        words += ["--methods", *args.methods]
    if args.markers:
        words += ["--markers", *args.markers]
    if args.task == "fill" and args.protocol == "random":
        words += ["--events", str(args.events)]
    command = shlex.join(words)
    result = evaluation.run(
        args.take,
        args.task,
        args.protocol,
        args.methods,
        args.seed,
        args.out,
        markers=args.markers,
        events=args.events,
        force=args.force,
        read_options=_read_options(args),
        command=command,
    )
    print(
        f"facecap evaluate: {args.take}, task {args.task}"
        + (f", {args.protocol} protocol" if args.task == "fill" else "")
        + f" ({result.run_time_s:.1f} s)"
    )
    for line in evaluation.summary_lines(result):
        print(line)
    print(
        f"outputs in {args.out}/ (results.md, results.json"
        + (", " + ", ".join(result.plots) if result.plots else "")
        + ")"
    )
    return 0


# --- option values: argparse types, so that a bad value is an argparse error naming the flag -------------


def _number(kind, lowest, lowest_allowed: bool, what: str):
    """An argparse type for finite numbers of `kind` from `lowest` on."""

    def parse(text: str):
        try:
            value = kind(text)
        except ValueError:
            value = None
        if value is None or not math.isfinite(value) or value < lowest or (value == lowest and not lowest_allowed):
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}")
        return value

    parse.__name__ = what
    return parse


positive_int = _number(int, 1, True, "an integer >= 1")
non_negative_int = _number(int, 0, True, "an integer >= 0")
positive_float = _number(float, 0.0, False, "a number > 0")
non_negative_float = _number(float, 0.0, True, "a number >= 0")


def frame_range(text: str) -> slice:
    """--frames A:B: frame indices as in Python, B excluded; either end may
    be left out, and a negative one counts from the end."""
    m = re.fullmatch(r"\s*(-?\d+)?\s*:\s*(-?\d+)?\s*", text)
    if not m:
        raise argparse.ArgumentTypeError(
            f"expected A:B, frame indices with B excluded (e.g. 100:400, 100:, :-60), got {text!r}"
        )
    return slice(*(None if g is None else int(g) for g in m.groups()))


def marker_names(text: str) -> List[str]:
    """--markers A,B,...: distinct marker names, separated by commas."""
    names = [n.strip() for n in text.split(",")]
    if not all(names):
        raise argparse.ArgumentTypeError(
            f"expected marker names separated by commas (e.g. Chin,Mouth_Up), got {text!r}"
        )
    repeated = sorted({n for n in names if names.count(n) > 1})
    if repeated:
        raise argparse.ArgumentTypeError(f"marker {repeated[0]!r} is named twice in {text!r}")
    return names


# --- hints: the library's name Python arguments, the command line shows its flags --------------------------

# The library's hints say what to pass as Python sees it ("pass rate=...",
# "pass force=True"); on the command line they name the flag that sets that
# argument. A name the command has no flag for is left as the library wrote it.
HINT_FLAGS = {
    "rate": "--rate",
    "units": "--units",
    "format": "--format",
    "names": "--names",
    "force": "--force",
    "data_dir": "--data",
    "reference_frame": "--reference-frame",
    "threshold_ratio": "--threshold",
    "max_gap_s": "--max-gap",
    "half_width_s": "--half-width",
    "cutoff_hz": "--cutoff",
    "method": "--fill-method",
    "kernel": "--kernel",
    "threads": "--threads",
    "methods": "--methods",
    "task": "--task",
    "protocol": "--protocol",
    "markers": "--markers",
}
_HINT = re.compile(r"\b(" + "|".join(HINT_FLAGS) + r")=(\.\.\.|True|\"[^\"]*\"|'[^']*'|[^\s,;)]+)")


def _flag_value(action: argparse.Action, value: str) -> str:
    """How `value` of a library hint is typed after the flag."""
    if value == "...":
        if action.metavar:
            return action.metavar if isinstance(action.metavar, str) else " ".join(action.metavar)
        if action.choices:
            return "{" + ",".join(map(str, action.choices)) + "}"
        return action.dest.upper()
    return value.strip("\"'")


def as_cli_hint(message: str, command: argparse.ArgumentParser) -> str:
    """`message` with each `name=value` hint of the library written as the
    flag of `command` that sets it: "pass rate=..." -> "pass --rate HZ"."""
    flags = command._option_string_actions  # argparse keeps no public map of a parser's flags

    def rewrite(m: "re.Match[str]") -> str:
        option = HINT_FLAGS[m.group(1)]
        if option not in flags:
            return m.group(0)
        action = flags[option]
        if action.nargs == 0:  # a switch, as force=True -> --force
            return option
        return f"{option} {_flag_value(action, m.group(2))}"

    return _HINT.sub(rewrite, message)


def version_text() -> str:
    return f"facecap {__version__} (facecap_pcl._core {_core.__version__})"


def _option_adder(p: argparse.ArgumentParser, defaults: bool):
    """`p.add_argument`, or without `defaults` one whose flags are absent
    from the parsed arguments when not given (so that a batch can tell the
    flags given from a config file's values, which they override)."""

    def add(*flags, **kwargs):
        if not defaults:
            kwargs["default"] = argparse.SUPPRESS
        p.add_argument(*flags, **kwargs)

    return add


def _add_read_options(p: argparse.ArgumentParser, defaults: bool = True) -> None:
    add = _option_adder(p, defaults)
    add("--format", choices=["c3d", "trc", "csv", "vicon_csv", "optitrack_csv", "qtm_tsv"], help="input format")
    add("--rate", type=positive_float, metavar="HZ", help="override the frame rate (Hz)")
    add("--units", choices=["mm", "cm", "m"], metavar="mm|cm|m", help="override the input units")
    add(
        "--names",
        type=lambda text: [n.strip() for n in text.split(",")],
        metavar="A,B,C",
        help="marker names of a headerless CSV's columns, in order (default M1..Mn)",
    )


def _read_options(args) -> dict:
    """The read() keywords of the --format, --rate, --units and --names flags."""
    return dict(format=args.format, rate=args.rate, units=args.units, names=args.names)


def _error_text(e: Exception, command: argparse.ArgumentParser) -> str:
    """The error message with its hints written as `command`'s flags: a read
    error that names the read options that would cure it (FormatError's
    problem / advice / options / optional), or any "name=..." in the text."""
    options = getattr(e, "options", None)
    if options is None:
        return as_cli_hint(str(e), command)
    flags = command._option_string_actions  # as in as_cli_hint

    def flag(name: str) -> str:
        option = HINT_FLAGS[name]
        return f"{option} {_flag_value(flags[option], '...')}" if e.advice == "pass" and option in flags else option

    text = f"{e.problem}; {e.advice} " + ", ".join(flag(o) for o in options)
    if e.optional:
        text += " (optional: " + ", ".join(flag(o) for o in e.optional) + ")"
    return text


def _add_selection_options(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--frames",
        type=frame_range,
        metavar="A:B",
        help="only frames A to B-1 (0-based indices as in Python; A: and :B and negative ends work, "
        "a negative A as --frames=-60:)",
    )
    p.add_argument(
        "--markers",
        type=marker_names,
        metavar="NAMES",
        help="only these markers, in this order, separated by commas (unlabeled fragments are kept)",
    )


def _add_force_option(p: argparse.ArgumentParser, what: str) -> None:
    p.add_argument("--force", action="store_true", help=f"replace {what} if it exists")


def _add_clean_options(p: argparse.ArgumentParser, defaults: bool = True) -> None:
    """The options of a clean, shared by `facecap clean` and `facecap batch`
    (`defaults`: see _option_adder)."""
    add = _option_adder(p, defaults)
    add("--mesh", help="marker mesh topology file (default: triangulate the first complete frame)")
    add(
        "--fast",
        action="store_true",
        help="the preview preset (CleanOptions.fast): 2-6x less CPU time, less accurate; "
        "the options below still apply on top",
    )
    add("--no-label", action="store_true", help="skip labeling")
    add("--no-fill", action="store_true", help="skip gap filling")
    add("--no-denoise", action="store_true", help="skip noise removal")
    add("--threshold", type=positive_float, help="labeling radius, x mean edge length (default 0.5)")
    add("--fill-method", choices=_core.FILL_METHODS)
    add("--max-gap", type=positive_float, metavar="S", help="longest gap to fill, seconds (default: no limit)")
    add("--kernel", choices=_core.DENOISE_KERNELS)
    add("--half-width", type=non_negative_float, metavar="S", help="denoise window half-width, seconds")
    add("--cutoff", type=positive_float, metavar="HZ", help="butterworth cutoff, Hz")
    add("--no-spikes", action="store_true", help="keep spikes")
    add(
        "--max-correction",
        type=positive_float,
        metavar="X",
        help="move no captured sample by more than X (take units; default: the take's noise level); "
        "a larger correction leaves it as captured, reported as a suspect",
    )
    add(
        "--max-edge-gap",
        type=non_negative_float,
        metavar="S",
        help="extrapolate an edge gap (before a marker's first sample or after its last) up to S "
        "seconds (default 0.5; 0: no limit); longer ones stay missing and are reported",
    )
    add(
        "--reference-frame",
        type=non_negative_int,
        metavar="N",
        help="the frame of the reference pose (default: the first frame with every marker that can "
        "be placed, or the robust pose of many frames)",
    )
    add(
        "--neutral",
        metavar="FILE",
        help="take the reference pose from this take of the same actor (a neutral or range-of-motion "
        "take of the session)",
    )
    add(
        "--drop-unseen",
        action="store_true",
        help="drop the markers the reference pose cannot place (never present, or too rarely) from "
        "the output; by default they stay in it as they are",
    )
    add("--threads", type=non_negative_int, default=0, metavar="N", help="threads (default 0: all cores); same result")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="facecap", description="Clean facial motion-capture marker data (facecap_pcl)."
    )
    parser.add_argument("--version", action="version", version=version_text())
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("info", help="markers, frames, rate and gaps of a take")
    p.add_argument("file")
    p.add_argument("--json", action="store_true", help="print JSON")
    _add_read_options(p)
    _add_selection_options(p)
    p.set_defaults(func=cmd_info)

    p = sub.add_parser("convert", help="convert between C3D, TRC and CSV")
    p.add_argument("input")
    p.add_argument("output")
    p.add_argument("--to-units", choices=["mm", "cm", "m"], help="scale to these units")
    _add_force_option(p, "OUT")
    _add_read_options(p)
    _add_selection_options(p)
    p.set_defaults(func=cmd_convert)

    p = sub.add_parser("clean", help="label fragments, fill gaps and denoise a take")
    p.add_argument("input")
    p.add_argument("-o", "--output", required=True, help="the cleaned take (.c3d, .trc, .csv)")
    p.add_argument("--save-mesh", help="write the marker mesh used to this file")
    p.add_argument("--report", help="write the JSON report here")
    _add_force_option(p, "the output, report and mesh files")
    _add_clean_options(p)
    p.add_argument(
        "--html",
        metavar="PAGE",
        help="also write the QA page of the clean here (one HTML file that opens offline; see facecap report)",
    )
    p.add_argument("-q", "--quiet", action="store_true")
    _add_read_options(p)
    _add_selection_options(p)
    p.set_defaults(func=cmd_clean)

    p = sub.add_parser(
        "batch",
        help="clean many takes on Dask into a mirrored output tree, resumable (docs/batch.md)",
        description="Clean files, folders (recursive) and globs of takes on a Dask cluster. Exit status: 0 when "
        f"every take is done, else the number that failed (at most {BATCH_MAX_FAILED}); {BATCH_CANNOT_RUN} when "
        f"the batch cannot start, {BATCH_INTERRUPTED} when it is interrupted (Ctrl-C).",
    )
    p.add_argument("inputs", nargs="+", metavar="INPUT", help="take files, folders (searched recursively) or globs")
    p.add_argument(
        "-o", "--output", required=True, metavar="OUT", help="the output folder (new, or an earlier batch's)"
    )
    p.add_argument("--config", metavar="FILE", help="TOML: [options] and [[override]] pattern = ... tables")
    p.add_argument(
        "--scheduler", metavar="ADDRESS", help="an existing Dask scheduler, tcp://HOST:8786 (default: a local cluster)"
    )
    p.add_argument(
        "--workers", type=positive_int, metavar="N", help="local cluster: worker processes (default: one per core)"
    )
    p.add_argument("--to", choices=["c3d", "trc", "csv"], help="cleaned takes' format (default: the input's, or c3d)")
    p.add_argument(
        "--force", action="store_true", help="redo every take, even those done before with the same input and options"
    )
    p.add_argument("--retry-failed", action="store_true", help="redo the takes that failed before")
    p.add_argument("--no-html", action="store_true", help="write no QA page per take (NAME.qa.html)")
    p.add_argument("-q", "--quiet", action="store_true")
    _add_clean_options(p, defaults=False)
    _add_read_options(p, defaults=False)
    p.set_defaults(func=cmd_batch)
    p.error = lambda message, p=p: p.exit(BATCH_CANNOT_RUN, f"{p.format_usage()}{p.prog}: error: {message}\n")

    p = sub.add_parser(
        "report",
        help="the QA page of a clean: summary, per-marker timeline, filled gaps, labeling decisions, 3-D playback",
    )
    p.add_argument("result", metavar="RESULT", help="the JSON report of facecap clean --report (names the takes)")
    p.add_argument("-o", "--output", required=True, metavar="PAGE", help="the page to write (.html)")
    p.add_argument("--mesh", help="marker mesh topology file (default: triangulate the cleaned take)")
    _add_force_option(p, "the page")
    p.add_argument("-q", "--quiet", action="store_true")
    p.set_defaults(func=cmd_report)

    p = sub.add_parser("animate", help="drive a face mesh with a (clean) take: glTF, PC2, OBJ, previews")
    p.add_argument("take")
    p.add_argument("--mesh", help="the neutral face mesh (OBJ, PLY, ...; default: the shipped ICT-FaceKit face)")
    p.add_argument(
        "--regions",
        help="region map JSON (default: the 7-region AnimFace map when the markers match, "
        "else an automatic segmentation, saved as regions.json)",
    )
    p.add_argument(
        "--landmarks",
        help="correspondence JSON: markers to mesh vertices or landmark names "
        "(default: AnimFace to the shipped ICT mesh)",
    )
    p.add_argument("--stages", nargs="+", choices=_core.DEFORM_STAGES, default=list(_core.DEFORM_STAGES))
    p.add_argument("--clean", action="store_true", help="clean the take first (label, fill, denoise)")
    p.add_argument("--obj", action="store_true", help="also write one OBJ per frame (obj/)")
    p.add_argument("-o", "--output", required=True, help="output folder (new)")
    p.add_argument("--force", action="store_true", help="replace an earlier animate output")
    p.add_argument("-q", "--quiet", action="store_true")
    _add_read_options(p)
    _add_selection_options(p)
    p.set_defaults(func=cmd_animate)

    p = sub.add_parser("bench", help="time every stage on a long synthetic take, and the fill peers beside it")
    p.add_argument("--minutes", type=positive_float, default=1.0, help="take length (default 1)")
    p.add_argument("--markers", type=positive_int, default=56, help="41, 56 or up to 200 (default 56)")
    p.add_argument("--fill-methods", nargs="+", metavar="M", help="fill methods and peers to compare")
    p.add_argument("--threads", type=non_negative_int, default=0, metavar="N", help="threads (default 0: all cores)")
    p.add_argument(
        "--clean-only",
        action="store_true",
        help="time only the full clean, with its CPU time, memory and error (for long takes)",
    )
    p.add_argument("--fast", action="store_true", help="with --clean-only: the preview preset (CleanOptions.fast)")
    p.add_argument(
        "--fragments",
        action="store_true",
        help="with --clean-only: the occluded samples also come back as unlabeled fragments",
    )
    p.add_argument("--json", help="also write the results here")
    _add_force_option(p, "the --json file")
    p.set_defaults(func=cmd_bench)

    p = sub.add_parser("demo", help="run the main job on the shipped sample")
    p.add_argument(
        "--data", metavar="DIR", help="the sample data folder (default: the copy installed with the package)"
    )
    p.add_argument("--out", default="facecap-demo-out", help="output folder (new)")
    p.add_argument("--force", action="store_true", help="replace an earlier demo output")
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser("evaluate", help="score gap filling, labeling or denoising against baselines and peers")
    p.add_argument("take", help="a clean take (the ground truth); errors are reported in mm")
    p.add_argument("--task", choices=["fill", "label", "denoise"], default="fill")
    p.add_argument(
        "--protocol",
        choices=["paper", "random"],
        default="paper",
        help="fill: 'paper' (two markers over frames 200..700) or 'random' (seeded random gaps)",
    )
    p.add_argument(
        "--methods",
        nargs="+",
        metavar="M",
        help="fill methods: library names (local park2010 linear spline ...), peers "
        "(gapfill.spline gapfill.pattern gapfill.rigid ktk.linear ktk.cubic ktk.cluster) "
        "or the groups all, library, peers (default: all)",
    )
    p.add_argument(
        "--markers",
        nargs=2,
        metavar=("A", "B"),
        help="paper protocol: the two markers to delete (default Chin_L2 Chin_R2)",
    )
    p.add_argument(
        "--seed", type=non_negative_int, default=0, help="np.random.default_rng seed (random, label, denoise)"
    )
    p.add_argument("--events", type=positive_int, default=40, help="random protocol: occlusion events (default 40)")
    p.add_argument("--out", default="facecap-eval-out", help="output folder (new)")
    p.add_argument("--force", action="store_true", help="replace an earlier evaluate output")
    _add_read_options(p)
    p.set_defaults(func=cmd_evaluate)
    for p in sub.choices.values():
        p.set_defaults(command_parser=p)  # for as_cli_hint
    return parser


def main(argv: Optional[List[str]] = None) -> int:
    parser = build_parser()
    args, extra = parser.parse_known_args(argv)
    if extra:
        # An unknown flag of facecap batch exits with the batch's own status for
        # a batch that cannot start, not argparse's 2 (which would read as 2 failed takes).
        (args.command_parser if args.command == "batch" else parser).error(f"unrecognized arguments: {' '.join(extra)}")
    try:
        return args.func(args)
    except BrokenPipeError:
        # `facecap info x | head`: the reader went away; that is not an error.
        sys.stderr.close()
        return 0
    except (OSError, ValueError) as e:
        print(f"facecap {args.command}: error: {_error_text(e, args.command_parser)}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
