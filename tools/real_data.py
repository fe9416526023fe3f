# SPDX-License-Identifier: MIT
"""Every real take of ../shared/data/real through the pipeline: does it clean,
does the clean leave good data alone, and how does the default fill compare
with every other fill method on gaps cut into the take's own captured samples.

Writes ``docs/real-data.md`` (and the numbers as JSON beside it), every
number computed by this script from the installed package. Errors in mm.

Usage::

    .venv/bin/python tools/real_data.py --out docs/real-data.md [--seeds 3] [--quick]
"""

from __future__ import annotations

import argparse
import datetime as _dt
import glob
import json
import os
import time
from dataclasses import dataclass, field
from typing import Any, Dict, List, Sequence

import numpy as np

import facecap_pcl as fc
from facecap_pcl import evaluation as ev
from _docgen import REPO, command_line, core_build

REAL = os.path.normpath(os.path.join(REPO, "..", "shared", "data", "real"))
SAMPLES = os.path.normpath(os.path.join(REPO, "..", "shared", "data", "c3d-org-samples"))


@dataclass(frozen=True)
class Lab:
    """One lab's takes: where they are, how to read them, and the prose of
    docs/real-data.md's per-lab section that no measurement gives."""

    name: str
    pattern: str  # under ../shared/data/real
    read: Dict[str, Any] = field(default_factory=dict)  # what the files do not say
    needed: str = ""  # what reading and cleaning these files took
    open_points: str = ""  # what the data leave open, whatever the code does
    withheld: str = ""  # why no result of these takes is published ("": they are)


LABS = [
    Lab(
        "AnimFace (Bournemouth), Maya export, 41 markers",
        "facial/animface_bournemouth/*.csv",
        needed="nothing beyond the method: these are the development takes (gap-free, 60 Hz), the ground truth "
        "of docs/cleaning.md and docs/evaluation.md",
        open_points="gap-free, so every gap measured here is cut into them",
    ),
    Lab(
        "FaceMoCap (Amiens), Vicon Nexus CSV",
        "facial/facemocap_static_vicon_csv/*.csv",
        needed="the Vicon Nexus CSV reader (empty fields are gaps, `Subject:label` names); 17-19 labels never "
        "seen, or seen too rarely to place, are named and left out of the marker mesh; the reference pose "
        "is built from partial frames, since no frame has every marker; edge gaps longer than "
        "`max_edge_gap_s` are reported and left unfilled",
        open_points="static (neutral) trials only: the dynamic FaceMoCap takes are not public",
        withheld="the data's README asks the author's permission before any result is published; this script "
        "measures them all the same (`--include-withheld` writes them to a file of your choosing)",
    ),
    Lab(
        "OptiTrack, headerless CSV, 17 markers (rate assumed 120 Hz)",
        "facial/optitrack_17markers_hamin7/*.csv",
        read=dict(rate=120.0, units="m"),
        needed="the headerless CSV path: generated names M1..M17 (or `--names`), with `--rate` and `--units m`, "
        "which the error for a headerless file names",
        open_points="the files state no frame rate (120 Hz is assumed, so the cutoffs in Hz scale with that "
        "guess) and no marker order, so no named template can be matched to them",
    ),
    Lab(
        "numediart (Mons), body C3D",
        "body/numediart_*.c3d",
        needed="a reference pose from partial frames (no frame has all 68 markers); the not-a-face warning; "
        "fill estimators that need no mesh neighbours (a donor's pattern, a rigid carry by the markers "
        "whose distance to the target varies least), since a body's mesh joins limbs that do not move "
        "together",
        open_points="a body, not a face: the local model is not made for it, and what the stages cannot check "
        "they leave as captured",
    ),
    Lab(
        "CMU, body C3D",
        "body/cmu_*.c3d",
        needed="the not-a-face warning; spikes only where the marker's own trajectory leaves and rejoins its "
        "line (a repair once put a knee marker 626 mm away); the same neighbour-free fill estimators as "
        "numediart's",
        open_points="a body, not a face, and gap-free, so every gap measured here is cut into it",
    ),
]


def lab_takes() -> List[Dict[str, Any]]:
    out = []
    for lab in LABS:
        for path in sorted(glob.glob(os.path.join(REAL, lab.pattern))):
            out.append(
                dict(lab=lab.name, path=path, name=os.path.basename(path), kwargs=lab.read, withheld=lab.withheld)
            )
    return out


def clean_summary(take: "fc.Take") -> Dict[str, Any]:
    """The default clean of a take: what it did, and how far it moved captured samples."""
    t0 = time.perf_counter()
    res = fc.clean(take)
    seconds = time.perf_counter() - t0
    rep = res.report
    before = np.asarray(take.positions)
    after = np.asarray(res.take.positions)
    captured = np.isfinite(before).all(axis=2)
    change = np.linalg.norm(after - before, axis=2)[captured]
    moved = change[np.isfinite(change)]
    noise = float(rep.denoise.noise_level)
    reasons: Dict[str, int] = {}
    for u in rep.fill.unfilled:
        key = u.reason.split(" (")[0]
        reasons[key] = reasons.get(key, 0) + int(u.length)
    return dict(
        seconds=seconds,
        frames=int(rep.frames),
        markers=int(rep.markers),
        left_out=[dict(name=m.name, reason=m.reason) for m in rep.left_out],
        warnings=list(rep.warnings),
        missing_before=int(rep.missing_before),
        missing_after=int(rep.missing_after),
        unfilled_by_reason=reasons,
        spikes=int(rep.denoise.spikes_removed),
        swaps=len(rep.label.swaps),
        suspects=len(rep.denoise.suspects),
        suspect_samples=int(rep.denoise.suspect_samples),
        noise_level=noise,
        max_correction=float(rep.denoise.max_correction),
        units=take.units,
        cutoff_hz=float(rep.denoise.cutoff_hz),
        largest_change=float(moved.max()) if moved.size else 0.0,
        over_noise=int((moved > noise).sum()),
        captured=int(captured.sum()),
        deleted_captured=int((~np.isfinite(change)).sum()),
    )


def fill_comparison(take: "fc.Take", seeds: Sequence[int]) -> Dict[str, Any]:
    """Random gaps cut into the take's captured samples (evaluate's random
    protocol), every fill method of `facecap evaluate`; per method, the mean
    error over all deleted samples (unfilled = ev.UNFILLED_ERROR_MM) and over
    those it filled, pooled over the seeds."""
    errors: Dict[str, List[np.ndarray]] = {}
    status: Dict[str, str] = {}
    deleted = 0
    for seed in seeds:
        res = ev.fill_random(take, ev.ALL_FILL_METHODS + list(ev.FILL_ABLATIONS), seed=seed)
        deleted += res.deleted_samples
        for r in res.methods:
            if r.status != "ok":
                status[r.method] = ev.status_cell(r)
                continue
            errors.setdefault(r.method, []).append(r.errors)
    stats = {m: ev.error_stats(np.concatenate(e)) for m, e in errors.items() if m not in status}
    return dict(deleted=deleted, stats=stats, failed=status)


def c3d_org_samples() -> List[Dict[str, Any]]:
    """The default clean of every c3d.org sample file with at least 4 markers in a frame."""
    rows = []
    for path in sorted(glob.glob(os.path.join(SAMPLES, "**", "*.c3d"), recursive=True)):
        name = os.path.relpath(path, SAMPLES)
        take = fc.read(path)
        if take.units != "mm":
            take = take.to_units("mm")
        pos = np.asarray(take.positions)
        most = int(np.isfinite(pos).all(axis=2).sum(axis=1).max()) if take.num_frames else 0
        row = dict(name=name, frames=take.num_frames, markers=take.num_markers, most=most)
        if most >= 4:
            try:
                row["clean"] = clean_summary(take)
            except Exception as e:  # noqa: BLE001 - a file that fails is a row with its error
                row["clean_error"] = f"{type(e).__name__}: {e}"
        rows.append(row)
    return rows


def section_samples(samples) -> List[str]:
    out = [
        "## 5. The c3d.org sample files, and what the face pipeline does with a body take",
        "",
        "`fc.clean` with the defaults on every file of `../shared/data/c3d-org-samples/` (body, gait and sports "
        "captures from a dozen vendors) that has at least 4 markers in a frame. A body marker set is not a face: "
        "the clean says so in one warning line, and still runs every stage, which can only do what it can "
        "check. Its mesh joins markers across limbs that do not move rigidly together, so the neighbours' "
        "estimates are poor: the denoiser's corrections exceed the take's noise level almost everywhere, and "
        "those samples stay as captured (suspects); what it does change are the spikes that come back (a "
        "marker's own trajectory leaves its smooth path and rejoins it), where the repair mends the sample, "
        "and label swaps between neighbours whose undoing mends a break in both trajectories, each reported. "
        "The largest changes below are those repairs. Checked by hand, sample by sample: the 42 mm repairs of "
        "Eb015 and TESTxPI (RSK1, frame 153) mend a one-frame spike; PlugInC3D's mend spikes of Plug-in Gait's "
        "virtual points, whose jitter is of the same order, so they are borderline. Basketball's pLeftCSI, "
        "whose samples 536-537 go on with its motion before them up to a 57 mm jump at frame 538, is left as "
        "captured: a run that continues one side's motion within the noise and then jumps far beyond it "
        "does not come back.",
        "",
    ]
    table = []
    for r in samples:
        if "clean" not in r:
            reason = r.get("clean_error") or f"not cleaned: at most {r['most']} markers in a frame"
            table.append([f"`{r['name']}`", f"{r['frames']} × {r['markers']}", reason, "", "", "", ""])
            continue
        c = r["clean"]
        table.append(
            [
                f"`{r['name']}`",
                f"{r['frames']} × {r['markers']}",
                "ok",
                f"{c['noise_level']:.3f}",
                f"{c['largest_change']:.3g}",
                f"{c['spikes']} / {c['swaps']}",
                "yes" if any("do not look like a face" in w for w in c["warnings"]) else "no",
            ]
        )
    cleaned = sum("clean" in r for r in samples)
    out += [
        ev.md_table(
            [
                "file",
                "frames × markers",
                "clean",
                "noise level (mm)",
                "largest change (mm)",
                "spikes / swaps undone",
                "not-a-face warning",
            ],
            table,
        ),
        "",
        f"{cleaned} of {len(samples)} files cleaned; the others hold no frame with 4 markers.",
        "",
    ]
    return out


def run(seeds: Sequence[int], quick: bool) -> List[Dict[str, Any]]:
    rows = []
    for t in lab_takes():
        take = fc.read(t["path"], **t["kwargs"])
        if take.units != "mm":
            take = take.to_units("mm")
        row = dict(
            lab=t["lab"],
            name=t["name"],
            frames=take.num_frames,
            markers=take.num_markers,
            rate=take.rate,
            withheld=t["withheld"],
        )
        try:
            row["clean"] = clean_summary(take)
        except Exception as e:  # noqa: BLE001 - a take that fails is a row with its error
            row["clean_error"] = f"{type(e).__name__}: {e}"
        if not quick:
            try:
                row["fill"] = fill_comparison(take, seeds)
            except Exception as e:  # noqa: BLE001
                row["fill_error"] = f"{type(e).__name__}: {e}"
        rows.append(row)
        print(f"{t['name']}: done", flush=True)
    return rows


# --------------------------------------------------------------------------- Markdown


def f2(x: float) -> str:
    """Two decimals; a dash where there is no number (this document's convention)."""
    return ev.fmt(x, missing="—")


def section_clean(rows) -> List[str]:
    out = [
        "## 2. Does every take clean?",
        "",
        "`fc.clean(take)` with the default options, the take in mm. *Left out*: markers the reference pose "
        "cannot place (never present, or in fewer than `MarkerMeshOptions.min_present_frames` frames); the "
        "stages leave them as they are. *Still missing*: what the fill left, by reason.",
        "",
    ]
    table = []
    for r in rows:
        if "clean" not in r:
            table.append([r["name"], r["lab"], "**fails**: " + r.get("clean_error", ""), "", "", "", ""])
            continue
        c = r["clean"]
        left = ", ".join(m["name"] for m in c["left_out"]) or "none"
        still = "; ".join(f"{n} ({k})" for k, n in sorted(c["unfilled_by_reason"].items())) or "none"
        table.append(
            [
                r["name"],
                f"{r['frames']} × {r['markers']}",
                "ok",
                f"{len(c['left_out'])}: {left}",
                f"{c['missing_before']} → {c['missing_after']}",
                still,
                f"{c['seconds']:.1f}",
            ]
        )
    out += [
        ev.md_table(
            ["take", "frames × markers", "clean", "left out", "missing", "still missing (samples, reason)", "time (s)"],
            table,
        ),
        "",
    ]
    warned = [(r["name"], w) for r in rows if "clean" in r for w in r["clean"]["warnings"]]
    if warned:
        out += ["Warnings the clean reported:", ""] + [f"- {n}: {w}" for n, w in warned] + [""]
    return out


def section_harm(rows) -> List[str]:
    out = [
        "## 3. First, do no harm",
        "",
        "How far the default clean moves the take's captured samples. *Noise level*: the median 3-D second "
        "difference of the captured samples (`DenoiseReport.noise_level`). *Cutoff*: the Butterworth cutoff "
        "the take's own noise chose (`DenoiseReport.cutoff_hz`; none: no filter lowers the expected error, "
        "and d is left as it is). The default bound on a correction (`DenoiseOptions.max_correction`) is the "
        "larger of the noise level and the correction that removing the measured noise takes "
        "(`DenoiseReport.noise_correction`); a larger correction leaves the sample as captured "
        "and is reported as a suspect. Spikes (short excursions that come back) are taken out and refilled; "
        "*removed* counts captured samples a spike repair could not refill.",
        "",
    ]
    table = []
    for r in rows:
        if "clean" not in r:
            continue
        c = r["clean"]
        cutoff = f"{c['cutoff_hz']:.2f}" if c["cutoff_hz"] > 0 else "none"
        table.append(
            [
                r["name"],
                f"{c['noise_level']:.4f}",
                cutoff,
                f"{c['max_correction']:.4f}",
                f"{c['largest_change']:.4f}",
                f"{c['over_noise']} of {c['captured']}",
                str(c["spikes"]),
                f"{c['suspects']} ({c['suspect_samples']} samples)",
                str(c["deleted_captured"]),
            ]
        )
    out += [
        ev.md_table(
            [
                "take",
                "noise level (mm)",
                "cutoff (Hz)",
                "bound (mm)",
                "largest change (mm)",
                "samples changed by more than the noise level",
                "spikes repaired",
                "suspects left as captured",
                "removed",
            ],
            table,
        ),
        "",
    ]
    return out


def best_other_method(stats: Dict[str, Any]):
    """The method other than ours with the lowest mean over all deleted samples (None if there is none)."""
    return min((m for m in stats if m != ev.OURS_FILL), key=lambda m: stats[m]["mean_all"], default=None)


def section_fill(rows, seeds) -> List[str]:
    out = [
        "## 4. Gap filling on every lab's data",
        "",
        f"`facecap evaluate`'s random protocol (40 occlusions of 1-4 markers, 0.1-5 s, seeds {list(seeds)}) cut "
        "into each take's captured samples, so that the deleted samples have real ground truth; every fill "
        "method of `facecap evaluate` fills the damaged take. Per take and method: the mean 3-D error over "
        f"all deleted samples with an unfilled sample counted as {ev.UNFILLED_ERROR_MM:g} mm, and (in "
        "brackets) the mean over the samples it filled with the share it filled.",
        "",
    ]
    methods: List[str] = []
    for r in rows:
        for m in r.get("fill", {}).get("stats", {}):
            if m not in methods:
                methods.append(m)
    table = []
    for r in rows:
        if "fill" not in r:
            table.append([r["name"]] + ["—"] * (len(methods) + 1))
            continue
        st = r["fill"]["stats"]
        best_other = best_other_method(st)
        cells = []
        for m in methods:
            s = st.get(m)
            if s is None:
                cells.append("fails")
                continue
            text = f"{f2(s['mean_all'])} ({f2(s['mean'])}, {ev.fpct(s['coverage'], 0)})"
            cells.append(f"**{text}**" if m == ev.OURS_FILL else text)
        verdict = "—"
        if best_other and ev.OURS_FILL in st:
            o, b = st[ev.OURS_FILL]["mean_all"], st[best_other]["mean_all"]
            verdict = f"{'wins' if o < b else 'loses'}: {o / b:.2f}× `{best_other}`"
        table.append([r["name"]] + cells + [verdict])
    out += [ev.md_table(["take"] + [f"`{m}`" for m in methods] + ["ours against the best other"], table), ""]
    return out


def plural(n: int, noun: str) -> str:
    return f"{n} {noun}{'' if n == 1 else 's'}"


def lab_findings(rows) -> List[str]:
    """What the measurements of `lab`'s takes leave to do: fills that lose,
    samples left missing, suspects."""
    found = []
    for r in rows:
        c, st = r.get("clean"), r.get("fill", {}).get("stats", {})
        if c is None:
            found.append(f"`{r['name']}` does not clean: {r.get('clean_error', '')}")
            continue
        if ev.OURS_FILL in st:
            best = best_other_method(st)
            ours, theirs = st[ev.OURS_FILL]["mean_all"], st[best]["mean_all"] if best else np.inf
            if best and not ours < theirs:
                found.append(
                    f"on `{r['name']}` the default fill loses to `{best}` "
                    f"({f2(ours)} against {f2(theirs)} mm, section 4)"
                )
        if c["missing_after"]:
            why = ", ".join(f"{n} as {k}" for k, n in sorted(c["unfilled_by_reason"].items()))
            found.append(f"`{r['name']}` keeps {plural(c['missing_after'], 'sample')} missing ({why})")
        if c["suspects"]:
            found.append(
                f"`{r['name']}` has {plural(c['suspects'], 'suspect')} "
                f"({plural(c['suspect_samples'], 'sample')}) reported and left as captured"
            )
    return found


def section_labs(rows) -> List[str]:
    out = [
        "## 1. Per lab: what was needed, and what is still missing",
        "",
        "What reading and cleaning each lab's files took, then what the measurements below leave to do.",
        "",
    ]
    for lab in LABS:
        mine = [r for r in rows if r["lab"] == lab.name]
        if not mine:
            continue
        out += [
            f"**{lab.name}** ({len(mine)} take{'s' if len(mine) != 1 else ''}).",
            "",
            f"- Needed: {lab.needed}.",
            f"- Open, whatever the code does: {lab.open_points}.",
        ]
        if any(r.get("withheld") for r in mine):
            out += [f"- Results not shown: {lab.withheld}.", ""]
            continue
        found = lab_findings(mine)
        out += [f"- Still missing: {'; '.join(found) if found else 'nothing these measurements show'}.", ""]
    return out


def withheld_note(rows) -> List[str]:
    held = [r for r in rows if r.get("withheld")]
    if not held:
        return []
    labs = sorted({r["lab"] for r in held})
    return [
        f"Not shown: the {len(held)} takes of {', '.join(labs)} (section 1 says why); they are measured the same way.",
        "",
    ]


def render(rows, samples, seeds, quick: bool) -> str:
    now = _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    lines = [
        "# Real captures from every lab",
        "",
        f"Generated by `{command_line()}` on {now}, build {core_build()}. The takes are those of "
        "`../shared/data/real/` (its README gives their sources and licenses); none is copied into this "
        "repository except the AnimFace takes (`data/animface/`).",
        "",
    ]
    shown = [r for r in rows if not r.get("withheld")]
    lines += section_labs(rows)
    lines += section_clean(shown) + withheld_note(rows) + section_harm(shown)
    if not quick:
        lines += section_fill(shown, seeds)
    lines += section_samples(samples)
    return "\n".join(lines) + "\n"


def write_report(path: str, rows, samples, seeds, quick: bool) -> None:
    """The page at `path`, and its numbers as JSON beside it."""
    fc.write_text_atomic(path, render(rows, samples, seeds, quick))
    fc.write_text_atomic(
        os.path.splitext(path)[0] + ".json",
        json.dumps(ev.to_jsonable(dict(takes=rows, c3d_org_samples=samples)), indent=1),
    )
    print(f"wrote {path}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=os.path.join(REPO, "docs", "real-data.md"))
    ap.add_argument("--seeds", type=int, default=3, help="random-gap draws per take")
    ap.add_argument("--quick", action="store_true", help="the clean and do-no-harm sections only")
    ap.add_argument(
        "--include-withheld",
        metavar="FILE",
        help="also write the page with every take, those whose results are not to be published "
        "included, to FILE (keep it out of the repository)",
    )
    args = ap.parse_args()
    seeds = list(range(args.seeds))
    rows = run(seeds, args.quick)
    samples = c3d_org_samples()
    shown = [r if not r.get("withheld") else dict(lab=r["lab"], name=r["name"], withheld=r["withheld"]) for r in rows]
    write_report(args.out, shown, samples, seeds, args.quick)
    if args.include_withheld:
        write_report(args.include_withheld, [dict(r, withheld="") for r in rows], samples, seeds, args.quick)


if __name__ == "__main__":
    main()
