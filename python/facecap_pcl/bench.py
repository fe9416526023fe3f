# SPDX-License-Identifier: MIT
"""`facecap bench`: throughput and peak memory of every stage on a long
take, and the fill baselines and peers timed on the same take beside their
accuracy.

Peak memory is the process's resident high-water mark (VmHWM), reset before
each stage through /proc/self/clear_refs, minus what was resident before the
stage: the stage's own peak."""

from __future__ import annotations

import os
import tempfile
import time
from typing import Any, Callable, Dict, List, Optional, Sequence

import numpy as np

from . import _core
from .evaluation.report import fpct
from .io import read, write

FILL_COMPARE = [
    "local",
    "local_neutral",
    "park2010",
    "pca_ph2006",
    "gloersen2016",
    "pattern",
    "rigid",
    "linear",
    "gapfill.pattern",
    "gapfill.rigid",
    "ktk.cluster",
]


def _vm(key: str) -> float:
    """A /proc/self/status field in MB (0 where unavailable)."""
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith(key + ":"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return 0.0


def _reset_peak() -> None:
    try:
        with open("/proc/self/clear_refs", "w") as fh:
            fh.write("5")
    except OSError:
        pass


def measure(name: str, fn: Callable[[], Any], marker_frames: int) -> Dict[str, Any]:
    """Run fn once; time, throughput and its own peak memory."""
    _reset_peak()
    before = _vm("VmRSS")
    t0 = time.perf_counter()
    out = fn()
    dt = time.perf_counter() - t0
    peak = max(_vm("VmHWM") - before, 0.0)
    return {
        "stage": name,
        "seconds": dt,
        "marker_frames_per_s": marker_frames / dt if dt > 0 else float("inf"),
        "peak_mb": peak,
        "_out": out,
    }


def run(
    minutes: float = 1.0,
    markers: int = 56,
    seed: int = 0,
    fill_methods: Optional[Sequence[str]] = None,
    deform: bool = True,
    online_frames: int = 2000,
    progress: Callable[[str], None] = print,
    threads: int = 0,
) -> Dict[str, Any]:
    """Benchmark every stage on a `minutes`-long take of `markers` markers
    (facecap_pcl.longtake), the clean with `threads` threads (0: all cores)
    and, beside it, single-threaded. Returns {"take", "stages", "fill"}."""
    from . import longtake
    from .evaluation import run_fill
    from .face import FaceModel, sample_mesh_path

    clean_take, damaged = longtake.long_take(minutes, markers, seed)
    raw_mb = damaged.positions.nbytes / 1e6
    mf = damaged.num_frames * damaged.num_markers
    info = {
        "minutes": minutes,
        "frames": damaged.num_frames,
        "markers": damaged.num_markers,
        "rate": damaged.rate,
        "raw_mb": raw_mb,
        "missing_pct": 100.0 * float(np.isnan(damaged.positions).any(axis=2).mean()),
    }
    stages: List[Dict[str, Any]] = []
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "bench.c3d")
        stages.append(measure("write C3D", lambda: write(damaged, path), mf))
        progress(f"  write C3D {stages[-1]['seconds']:.2f} s")
        stages.append(measure("read C3D", lambda: read(path), mf))
        progress(f"  read C3D {stages[-1]['seconds']:.2f} s")
    mesh = _core.MarkerMesh.from_take(clean_take)
    fo = _core.GapFillOptions(threads=threads)
    filled = measure(
        f"fill (local, {threads or os.cpu_count()} threads)", lambda: _core.fill_gaps(damaged, mesh, fo), mf
    )
    stages.append(filled)
    progress(f"  fill {filled['seconds']:.2f} s")
    den = measure(
        f"denoise ({threads or os.cpu_count()} threads)",
        lambda: _core.denoise(filled["_out"].take, mesh, _core.DenoiseOptions(threads=threads)),
        mf,
    )
    stages.append(den)
    progress(f"  denoise {den['seconds']:.2f} s")
    from .pipeline import clean as clean_fn

    full = measure(
        f"clean (label, fill, denoise; {threads or os.cpu_count()} threads)",
        lambda: clean_fn(damaged, mesh, _core.CleanOptions(threads=threads)),
        mf,
    )
    stages.append(full)
    progress(f"  clean {full['seconds']:.2f} s")
    one = measure("clean, 1 thread", lambda: clean_fn(damaged, mesh, _core.CleanOptions(threads=1)), mf)
    stages.append(one)
    progress(f"  clean, 1 thread {one['seconds']:.2f} s")
    info["threads_identical"] = bool(
        np.array_equal(one["_out"].take.positions, full["_out"].take.positions, equal_nan=True)
    )
    truth = clean_take.positions
    err = np.linalg.norm(full["_out"].take.positions - truth, axis=2)
    info["clean_rms_mm"] = float(np.sqrt(np.nanmean(err**2)))
    n = min(online_frames, damaged.num_frames)
    oc = _core.OnlineCleaner(clean_take, _core.OnlineOptions())

    def online():
        for f in range(n):
            oc.push(damaged.positions[f])

    on = measure(f"online push ({n} frames)", online, n * damaged.num_markers)
    on["us_per_frame"] = 1e6 * on["seconds"] / n
    stages.append(on)
    progress(f"  online {on['us_per_frame']:.0f} us/frame")
    if deform and damaged.num_markers == 41:
        model = FaceModel(
            sample_mesh_path(),
            _core.Take(clean_take.positions[:1].copy(), list(clean_take.names), clean_take.rate, "mm"),
        )
        k = min(damaged.num_frames, 1200)
        part = _core.Take(full["_out"].take.positions[:k].copy(), list(clean_take.names), clean_take.rate, "mm")
        d = measure(f"deform ({k} frames, 9,409 vertices)", lambda: model.deform(part), k * 41)
        stages.append(d)
        progress(f"  deform {d['seconds']:.2f} s")
    # Fill baselines and peers on the same take: time and accuracy.
    fills = []
    missing = ~np.isfinite(damaged.positions).all(axis=2)
    for method in fill_methods or FILL_COMPARE:
        rec = run_fill(method, damaged, mesh)
        row = {"method": method, "status": rec.status, "seconds": rec.time_s, "message": rec.message}
        if rec.positions is not None:
            e = np.linalg.norm(rec.positions - truth, axis=2)[missing]
            row["rms_mm"] = float(np.sqrt(np.nanmean(e**2)))
            row["unfilled_pct"] = 100.0 * float(np.isnan(e).mean())
        fills.append(row)
        progress(f"  fill {method}: {row['seconds']:.2f} s, {row.get('rms_mm', float('nan')):.2f} mm")
    for s in stages:
        s.pop("_out", None)
    return {"kind": "stages", "take": info, "stages": stages, "fill": fills}


def io_only(minutes: float, markers: int = 56, seed: int = 0) -> Dict[str, Any]:
    """C3D write and read of a long take (the I/O targets), with peak memory."""
    from . import longtake

    _, damaged = longtake.long_take(minutes, markers, seed)
    mf = damaged.num_frames * damaged.num_markers
    info = {
        "minutes": minutes,
        "frames": damaged.num_frames,
        "markers": damaged.num_markers,
        "raw_mb": damaged.positions.nbytes / 1e6,
    }
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "long.c3d")
        w = measure("write C3D", lambda take=damaged: write(take, path), mf)
        info["file_mb"] = os.path.getsize(path) / 1e6
        del damaged
        r = measure("read C3D", lambda: read(path), mf)
    for x in (w, r):
        x.pop("_out", None)
    return {"kind": "io", "take": info, "stages": [w, r]}


def _clean_options(fast: bool, threads: int) -> "_core.CleanOptions":
    """The default options, or the fast preset, on `threads` threads."""
    options = _core.CleanOptions.fast() if fast else _core.CleanOptions()
    options.threads = threads
    return options


def clean_only(
    minutes: float, markers: int = 56, seed: int = 0, threads: int = 0, fragments: bool = False, fast: bool = False
) -> Dict[str, Any]:
    """The full clean (label, fill, denoise) of a long take (the clean
    target): wall and CPU seconds, its own peak memory, and the RMS error
    against the undamaged take. With `fragments`, the occluded samples also
    come back as unlabeled fragments for the labeling to re-attach. With
    `fast`, the clean uses the preview preset `CleanOptions.fast()`."""
    from . import longtake
    from .pipeline import clean as clean_fn

    clean_take, damaged = longtake.long_take(minutes, markers, seed, fragments=fragments)
    mf = damaged.num_frames * damaged.num_markers
    mesh = _core.MarkerMesh.from_take(clean_take)
    info = {
        "minutes": minutes,
        "frames": damaged.num_frames,
        "markers": damaged.num_markers,
        "raw_mb": damaged.positions.nbytes / 1e6,
        "threads": threads or os.cpu_count(),
        "fragments": damaged.num_unlabeled,
        "preset": "fast" if fast else "default",
    }
    options = _clean_options(fast, threads)
    cpu0 = time.process_time()
    n = info["threads"]
    c = measure(
        f"clean{', fast preset' if fast else ''} (label, fill, denoise; {n} thread{'s' if n != 1 else ''})",
        lambda: clean_fn(damaged, mesh, options),
        mf,
    )
    c["cpu_seconds"] = time.process_time() - cpu0
    res = c.pop("_out")
    err = np.linalg.norm(res.take.positions - clean_take.positions, axis=2)
    info["clean_rms_mm"] = float(np.sqrt(np.nanmean(err**2)))
    info["left_missing"] = int(np.isnan(err).sum())
    info["left_missing_at_edges"] = missing_at_edges(res.report)
    # Samples the fill built mostly from filled neighbors (GapFillReport.from_fills).
    info["from_fills"] = int(res.report.fill.from_fills)
    return {"kind": "clean", "take": info, "stages": [c]}


def missing_at_edges(report) -> int:
    """The samples a clean left missing by design: its edge gaps beyond
    GapFillOptions.max_edge_gap_s."""
    return int(sum(g.length for g in report.fill.unfilled if "max_edge_gap_s" in g.reason))


def presets_on_real_takes(data_dir=None, seed: int = 2010, threads: int = 0) -> List[Dict[str, Any]]:
    """The defaults against `CleanOptions.fast()` on the four AnimFace
    captures (real data, 41 markers, 60 Hz), each damaged the way the demo
    damages its sample (``simulate.damage_like_demo``). Per take and preset: CPU
    seconds, and the RMS error against the capture as recorded, overall and
    at the samples the damage removed."""
    from . import simulate
    from .face import find_data_dir
    from .io import read
    from .pipeline import clean as clean_fn

    rows = []
    for name in ("Jaw", "Cheeks", "Eyebrows", "Nose"):
        take = read(find_data_dir(data_dir) / "animface" / f"{name}MoCap.csv").to_units("mm")
        rng = np.random.default_rng(seed)
        mesh = _core.MarkerMesh.from_take(take)
        frag, damaged = simulate.damage_like_demo(take, rng, mesh=mesh)
        cut = np.isnan(frag.take.positions[..., 0]) & ~np.isnan(take.positions[..., 0])
        for fast in (False, True):
            cpu0 = time.process_time()
            res = clean_fn(damaged, mesh, _clean_options(fast, threads))
            cpu = time.process_time() - cpu0
            err = np.linalg.norm(res.take.positions - take.positions, axis=2)
            rows.append(
                {
                    "take": name,
                    "preset": "fast" if fast else "default",
                    "frames": take.num_frames,
                    "fragments": damaged.num_unlabeled,
                    "cpu_seconds": cpu,
                    "rms_mm": float(np.sqrt(np.nanmean(err**2))),
                    "rms_removed_mm": float(np.sqrt(np.nanmean(err[cut] ** 2))),
                    "left_missing": int(np.isnan(err).sum() - np.isnan(take.positions[..., 0]).sum()),
                    "left_missing_at_edges": missing_at_edges(res.report),
                }
            )
    return rows


def presets_table(rows: List[Dict[str, Any]]) -> str:
    """Markdown for presets_on_real_takes."""
    lines = [
        "| take | options | frames | fragments | CPU seconds | RMS error, mm | at the removed samples, mm | "
        "left missing |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in rows:
        lines.append(
            f"| {r['take']} | {'fast preset' if r['preset'] == 'fast' else 'defaults'} | {r['frames']} | "
            f"{r['fragments']} | {r['cpu_seconds']:.2f} | {r['rms_mm']:.3f} | {r['rms_removed_mm']:.3f} | "
            f"{r['left_missing']} |"
        )
    return "\n".join(lines + [""])


def clean_table(results) -> str:
    """Markdown for one clean_only result, or a list of them on the same take
    (the defaults and the fast preset, say)."""
    results = [results] if isinstance(results, dict) else list(results)
    t = results[0]["take"]
    lines = [
        f"{t['frames']} frames x {t['markers']} markers, raw positions {t['raw_mb']:.0f} MB, "
        f"{t.get('fragments', 0)} unlabeled fragments; `pipeline.clean` on {t['threads']} threads with the default "
        "options, or with `CleanOptions.fast()` where the row says fast preset.",
        "",
        "| stage | wall seconds | CPU seconds | marker-frames/s | peak MB (x raw) | RMS error, mm | left missing | "
        "filled from fills |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in results:
        t, c = r["take"], r["stages"][0]
        lines.append(
            f"| {c['stage']} | {c['seconds']:.1f} | {c['cpu_seconds']:.1f} | {c['marker_frames_per_s']:.3g} | "
            f"{c['peak_mb']:.0f} ({c['peak_mb'] / t['raw_mb']:.2f}) | {t['clean_rms_mm']:.3f} | "
            f"{t['left_missing']} | {t['from_fills']} |"
        )
    return "\n".join(lines + [""])


def table(result: Dict[str, Any]) -> str:
    t = result["take"]
    lines = [
        f"take: {t['minutes']:g} min, {t['frames']} frames x {t['markers']} markers at {t['rate']:g} Hz, "
        f"{fpct(t['missing_pct'] / 100.0)} missing, raw positions {t['raw_mb']:.0f} MB; clean RMS error "
        f"{t['clean_rms_mm']:.2f} mm; the clean with all threads and with one thread "
        f"{'agree exactly' if t.get('threads_identical') else 'DIFFER'}",
        "",
        "| stage | seconds | marker-frames/s | peak MB (x raw) |",
        "| --- | --- | --- | --- |",
    ]
    for s in result["stages"]:
        extra = f" ({s['us_per_frame']:.0f} us/frame)" if "us_per_frame" in s else ""
        lines.append(
            f"| {s['stage']}{extra} | {s['seconds']:.2f} | {s['marker_frames_per_s']:.3g} | "
            f"{s['peak_mb']:.0f} ({s['peak_mb'] / max(t['raw_mb'], 1e-9):.1f}) |"
        )
    ours = next((f for f in result["fill"] if f["method"] == "local"), None)  # run_fill: all cores
    lines += [
        "",
        "| fill method | seconds | our speed-up | RMS error at the gaps, mm | unfilled % |",
        "| --- | --- | --- | --- | --- |",
    ]
    for f in result["fill"]:
        if f["status"] != "ok":
            lines.append(f"| {f['method']} | - | - | {f['status']}: {f['message']} | - |")
            continue
        speed = f["seconds"] / ours["seconds"] if ours and ours["seconds"] > 0 else float("nan")
        lines.append(
            f"| {f['method']} | {f['seconds']:.2f} | {speed:.2f}x | {f['rms_mm']:.2f} | {f['unfilled_pct']:.1f} |"
        )
    return "\n".join(lines) + "\n"


# The targets of the performance work, checked against one run's results.
CLEAN_TARGET_S = 10.0  # the default clean of a 1-hour 56-marker take
IO_TARGET_S = 2.0  # C3D write, and read, of that take
PEAK_TARGET_X_RAW = 3.0  # a stage's own peak memory over the take's raw positions
PEER_SPEEDUP_TARGET = 10.0  # over the fastest peer fill at least as accurate
ONLINE_TARGET_US = 100.0  # OnlineCleaner.push per frame, 56 markers
PEER_PREFIXES = ("gapfill.", "ktk.")


def _of_kind(results: Sequence[Dict[str, Any]], kind: str) -> List[Dict[str, Any]]:
    return [r for r in results if r.get("kind") == kind]


def _status(met: Optional[bool]) -> str:
    return "not measured" if met is None else ("met" if met else "not met")


def _clean_target(results) -> tuple:
    rows = [r for r in _of_kind(results, "clean") if r["take"]["minutes"] >= 60 and not r["take"]["fragments"]]
    default = [r for r in rows if r["take"]["preset"] == "default"]
    if not default:
        return "no 1-hour clean in this run", None
    parts = []
    for r in rows:
        t, c = r["take"], r["stages"][0]
        parts.append(
            f"{'fast preset' if t['preset'] == 'fast' else 'defaults'}: {c['seconds']:.1f} s wall, "
            f"{c['cpu_seconds']:.1f} CPU s, RMS error {t['clean_rms_mm']:.3f} mm"
        )
    seconds = default[0]["stages"][0]["seconds"]
    return "; ".join(
        parts
    ) + f" ({seconds / CLEAN_TARGET_S:.1f}x the target with the defaults)", seconds <= CLEAN_TARGET_S


def _io_target(results) -> tuple:
    io = _of_kind(results, "io")
    if not io:
        return "no C3D I/O run", None
    stages = io[0]["stages"]
    text = ", ".join(f"{s['stage']} {s['seconds']:.2f} s" for s in stages)
    return f"{io[0]['take']['minutes']:g} min: {text}", all(s["seconds"] <= IO_TARGET_S for s in stages)


def _peak_target(results) -> tuple:
    ratios = [(r["stages"][0]["peak_mb"] / r["take"]["raw_mb"], r) for r in _of_kind(results, "clean")]
    if not ratios:
        return "no long clean in this run", None
    worst, r = max(ratios, key=lambda x: x[0])
    t = r["take"]
    return (
        f"the clean's own peak at most {worst:.2f}x the raw positions ({t['minutes']:g} min, "
        f"{t['fragments']} fragments, {t['preset']} options)"
    ), worst <= PEAK_TARGET_X_RAW


def _peer_target(results) -> tuple:
    runs = [r for r in _of_kind(results, "stages") if r["take"]["markers"] == 56]
    if not runs:
        return "no 56-marker stage run", None
    ok = [f for f in runs[0]["fill"] if f["status"] == "ok" and f["seconds"] > 0]
    peers = [f for f in ok if f["method"].startswith(PEER_PREFIXES)]
    if not peers:
        return "no peer fill ran (install the eval extra)", None
    fastest = min(peers, key=lambda f: f["seconds"])
    ours = [f for f in ok if not f["method"].startswith(PEER_PREFIXES) and f["rms_mm"] <= fastest["rms_mm"]]
    parts = [f"fastest peer {fastest['method']}: {fastest['seconds']:.3f} s, {fastest['rms_mm']:.2f} mm"]
    parts += [f"{f['method']} {f['rms_mm']:.2f} mm, {fastest['seconds'] / f['seconds']:.1f}x faster" for f in ours]
    return "; ".join(parts), any(fastest["seconds"] / f["seconds"] >= PEER_SPEEDUP_TARGET for f in ours)


def _threads_target(results) -> tuple:
    runs = _of_kind(results, "stages")
    if not runs:
        return "no stage run", None
    same = [r["take"]["threads_identical"] for r in runs]
    return f"all threads against one: identical in {sum(same)} of {len(same)} takes", all(same)


def _online_target(results) -> tuple:
    runs = [r for r in _of_kind(results, "stages") if r["take"]["markers"] == 56]
    pushes = [s for r in runs for s in r["stages"] if "us_per_frame" in s]
    if not pushes:
        return "no online run", None
    us = pushes[0]["us_per_frame"]
    return f"{us:.0f} us per frame", us <= ONLINE_TARGET_US


BATCH_OVERHEAD_TARGET_PCT = 10.0


def _batch_target(results) -> tuple:
    runs = _of_kind(results, "batch")
    if not runs:
        return "no batch run", None
    r = runs[0]
    one = r["dask"][0]
    overhead = 100.0 * (one["seconds"] - r["serial_seconds"]) / r["serial_seconds"]
    return (
        f"{r['takes']} takes of {r['minutes']:g} min: 1 worker {overhead:+.1f}% over the serial loop "
        f"({one['seconds']:.1f} s against {r['serial_seconds']:.1f} s)",
        overhead < BATCH_OVERHEAD_TARGET_PCT,
    )


TARGETS = [
    (f"the default clean of a 1-hour 56-marker take in at most {CLEAN_TARGET_S:g} s", _clean_target),
    (f"C3D write and read of the 1-hour take in at most {IO_TARGET_S:g} s each", _io_target),
    (f"peak memory at most {PEAK_TARGET_X_RAW:g}x the take's raw positions", _peak_target),
    (f"a fill at least {PEER_SPEEDUP_TARGET:g}x faster than the fastest peer, and as accurate", _peer_target),
    ("the same result on every thread count", _threads_target),
    (f"OnlineCleaner at most {ONLINE_TARGET_US:g} us per frame for 56 markers", _online_target),
    (f"fc.batch on 1 worker at most {BATCH_OVERHEAD_TARGET_PCT:g}% slower than a serial loop", _batch_target),
]


def targets_table(results: Sequence[Dict[str, Any]]) -> str:
    """Markdown: each target, what this run measured for it, and whether it is met."""
    lines = ["| target | measured in this run | status |", "| --- | --- | --- |"]
    for name, check in TARGETS:
        measured, met = check(results)
        lines.append(f"| {name} | {measured} | {_status(met)} |")
    return "\n".join(lines + [""])
