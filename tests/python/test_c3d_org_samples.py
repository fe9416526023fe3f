# SPDX-License-Identifier: MIT
"""fc.read on the c3d.org sample files (../shared/data/c3d-org-samples: a
dozen vendors, Intel and DEC, integer and float) against ezc3d, and each
leniency of the C3D reader on a real file that needs it."""

import collections
import os
from pathlib import Path

import ezc3d
import numpy as np
import pytest

import facecap_pcl as fc
from facecap_pcl.cli import main

SAMPLES = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "c3d-org-samples"
MM_PER_UNIT = {"mm": 1.0, "cm": 10.0, "m": 1000.0}


@pytest.fixture(scope="module")
def samples() -> Path:
    """The sample folder. In CI it must be there; a user with only the
    repository gets a skip."""
    if not SAMPLES.is_dir():
        if os.environ.get("CI"):
            pytest.fail(f"CI run without the shared data folder {SAMPLES}")
        pytest.skip(f"{SAMPLES} not present (the c3d.org files are not shipped in data/)")
    return SAMPLES


def sample_files(folder: Path):
    return sorted(p for p in folder.rglob("*") if p.suffix.lower() == ".c3d")


def ezc3d_points(path):
    """ezc3d's reading: (frames, points, 3) with the reader's gaps (negative
    residual, (0,0,0), not finite) as NaN, and the labels of those points
    (POINT:LABELS, LABELS2 ... trimmed, as many as there are points)."""
    c = ezc3d.c3d(str(path))
    pts = c["data"]["points"][:3].transpose(2, 1, 0).copy()
    res = c["data"]["meta_points"]["residuals"][0].T
    gap = ~np.isfinite(pts).all(axis=2) | (pts == 0).all(axis=2) | (res < 0)
    pts[gap] = np.nan
    point = c["parameters"]["POINT"]
    labels, k = list(point["LABELS"]["value"]), 2
    while f"LABELS{k}" in point:
        labels += list(point[f"LABELS{k}"]["value"])
        k += 1
    return pts, [s.strip() for s in labels[: pts.shape[1]]]


def ezc3d_index(name, labels, counts):
    """The ezc3d point a take's marker is: its label, when named once; for a
    label on several points, NAME is the first and NAME#k the k-th (none of
    these files has a label of that form of its own). None otherwise."""
    if counts[name] >= 1:
        return labels.index(name)
    base, _, k = name.rpartition("#")
    if base and k.isdigit() and 2 <= int(k) <= counts[base]:
        return [i for i, n in enumerate(labels) if n == base][int(k) - 1]
    return None


def compare_with_ezc3d(path, computed_points=False):
    """(take, markers named once, markers on a shared label, what differs or "") with
    every marker compared to its ezc3d point: positions within 1e-3 mm, the
    same missing samples, the same frames."""
    take = fc.read(path, computed_points=computed_points)
    pts, labels = ezc3d_points(path)
    counts = collections.Counter(labels)
    if take.num_frames != pts.shape[0]:
        return take, 0, 0, f"{take.num_frames} frames, ezc3d {pts.shape[0]}"
    pos = take.positions
    atol = 1e-3 / MM_PER_UNIT[take.units]
    compared = renamed = 0
    for j, name in enumerate(take.names):
        i = ezc3d_index(name, labels, counts)
        if i is None:
            return take, compared, renamed, f"{name}: no such ezc3d point"
        compared += counts[name] == 1
        renamed += counts[name] != 1
        mine, theirs = np.isnan(pos[:, j, 0]), np.isnan(pts[:, i, 0])
        if not np.array_equal(mine, theirs):
            return take, compared, renamed, f"{name}: {int((mine != theirs).sum())} samples missing in one only"
        err = np.abs(pos[~mine, j] - pts[~mine, i]).max(initial=0.0)
        if not err <= atol:
            return take, compared, renamed, f"{name}: positions differ by {err:g} {take.units}"
    return take, compared, renamed, ""


# Short names of the warnings, for the table.
WARNING_KINDS = [
    ("names several points the same", "duplicate labels renamed"),
    ("labels for the", "labels beyond POINT:USED"),
    ("points without a label", "points without labels"),
    ("whole frames", "last frame short"),
    ("not a whole multiple", "analog samples per frame from the header"),
    ("C3D ANALOG:", "analog parameters"),
    ("POINT:UNITS '", "units cut short"),
    ("no POINT:UNITS", "no units (mm)"),
    ("model outputs", "computed points left out"),
]


def warning_kinds(take):
    return [short for w in take.warnings for key, short in WARNING_KINDS if key in w]


def test_every_sample_reads_and_agrees_with_ezc3d(samples, capsys):
    rows, refused, differ = [], [], []
    for path in sample_files(samples):
        name = str(path.relative_to(samples))
        try:
            take, compared, renamed, diff = compare_with_ezc3d(path)
        except fc.FormatError as e:
            refused.append(f"{name}: {e}")
            rows.append((name, "-", "-", "-", "-", "REFUSED", str(e).replace(str(path), "<file>")))
            continue
        # Where ezc3d steps over fewer analog samples than the header's
        # (test_evart_...), its frames are shifted and ours must differ.
        if bool(diff) != ("analog samples per frame from the header" in warning_kinds(take)):
            differ.append(f"{name}: {diff or 'agrees with a shifted ezc3d reading'}")
        rows.append(
            (
                name,
                str(take.num_frames),
                str(take.num_markers),
                str(compared),
                str(renamed),
                f"DIFFERS: {diff}" if diff else "agrees",
                ", ".join(warning_kinds(take)),
            )
        )
    head = ("file", "frames", "markers", "named once", "shared label", "with ezc3d", "warnings")
    widths = [max(len(r[k]) for r in rows + [head]) for k in range(6)]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r[:6], widths)) + "  " + r[6] for r in [head] + rows]
    read = len(rows) - len(refused)
    agree = sum(r[5] == "agrees" for r in rows)
    lines.append(f"{len(rows)} files: {read} read, {agree} agree with ezc3d, {len(refused)} refused")
    with capsys.disabled():
        print("\n" + "\n".join(lines))
    assert len(rows) == 52
    assert refused == []
    assert differ == []


# --- each leniency, on the file that needs it --------------------------------


def test_duplicate_labels_get_the_same_unique_names_on_every_read(samples):
    path = samples / "sample_06" / "newwalk.c3d"
    take = fc.read(path)
    assert take.names[-4:] == ["RANK#2", "RKNE#2", "LANK#2", "LKNE#2"]
    assert fc.read(path).names == take.names
    assert take.warnings == [
        "POINT:LABELS names several points the same; renamed 'RANK' (point 22) as 'RANK#2', "
        "'RKNE' (point 23) as 'RKNE#2', 'LANK' (point 24) as 'LANK#2', 'LKNE' (point 25) as 'LKNE#2'"
    ]
    # RANK#2 is the second point named RANK
    pts, labels = ezc3d_points(path)
    second = [i for i, n in enumerate(labels) if n == "RANK"][1]
    np.testing.assert_array_equal(take.positions[:, take.names.index("RANK#2")], pts[:, second])
    many = fc.read(samples / "sample_26" / "Walking_Hybrid_2.c3d").warnings
    assert len(many) == 1 and many[0].endswith("'R_THIGH_2' (point 29) as 'R_THIGH_2#2' and 43 more")


def test_labels_beyond_point_used_are_ignored(samples):
    take = fc.read(samples / "sample_01" / "Eb015pi.c3d")
    assert take.num_markers == 26
    assert take.warnings == ["POINT:LABELS has 48 labels for the 26 points of POINT:USED; the last 22 are ignored"]


def test_frame_count_one_too_large_reads_the_whole_frames(samples):
    take = fc.read(samples / "sample_13" / "golfswing1.c3d")
    assert take.num_frames == 513
    assert take.warnings == [
        "the header and POINT:FRAMES give 514 frames but the data section holds 513 whole frames "
        "(its last frame is missing or cut short); read 513"
    ]


def test_evart_analog_rate_not_a_whole_multiple_reads_smooth_trajectories(samples):
    # ANALOG:RATE 1000 with POINT:RATE 60, and 17 analog samples per frame in
    # header words 3 and 10. ezc3d steps over 16, so that its frame f starts
    # 7 points late per frame: analog values near 2048 x POINT:SCALE (about
    # 140 mm on all three axes) are read as positions, and markers jump by
    # metres from frame to frame. A walk at 60 Hz moves a marker by well
    # under 100 mm a frame.
    path = samples / "sample_11" / "evart.c3d"
    take, compared, renamed, diff = compare_with_ezc3d(path)
    assert (take.num_markers, take.num_frames) == (22, 243)
    assert diff != "", "ezc3d reads this file shifted; ours should not agree with it"
    assert take.warnings == [
        "ANALOG:RATE 1000 Hz is not a whole multiple of POINT:RATE 60 Hz; the frames are read with "
        "the header's 17 analog samples per frame, not 16",
        "C3D ANALOG:SCALE has 24 values for 28 analog channels; the points are read (the analog samples are skipped)",
    ]
    steps = np.linalg.norm(np.diff(take.positions, axis=0), axis=-1)
    assert np.nanmax(steps) < 100.0
    theirs, _ = ezc3d_points(path)
    assert np.nanmax(np.linalg.norm(np.diff(theirs, axis=0), axis=-1)) > 1000.0
    # Frame 0 is where both readings start: they agree there.
    np.testing.assert_allclose(take.positions[0], theirs[0], atol=1e-3)


def test_units_cut_short_or_missing(samples):
    take = fc.read(samples / "sample_15" / "FP2.C3D")
    assert take.units == "m"
    assert take.warnings == ["POINT:UNITS 'mete' read as m ('meters' cut short)"]
    take = fc.read(samples / "sample_16" / "golf.c3d")
    assert (take.units, take.warnings) == ("mm", ["no POINT:UNITS; read as mm, the C3D default"])


def c3d_with_units(path, units):
    c = ezc3d.c3d()
    c["parameters"]["POINT"]["RATE"]["value"] = [100]
    c["parameters"]["POINT"]["LABELS"]["value"] = ["A"]
    c.add_parameter("POINT", "UNITS", [units])
    c["data"]["points"] = np.ones((4, 1, 3))
    c.write(str(path))


@pytest.mark.parametrize(
    "written, units, warnings",
    [
        ("meters", "m", []),
        ("millimeters", "mm", []),
        ("mill", "mm", ["POINT:UNITS 'mill' read as mm ('millimeters' cut short)"]),
        ("cent", "cm", ["POINT:UNITS 'cent' read as cm ('centimeters' cut short)"]),
    ],
)
def test_units_spelled_out_or_cut_short_are_understood(tmp_path, written, units, warnings):
    c3d_with_units(tmp_path / "u.c3d", written)
    take = fc.read(tmp_path / "u.c3d")
    assert (take.units, take.warnings) == (units, warnings)


def test_unknown_units_are_refused(tmp_path):
    c3d_with_units(tmp_path / "u.c3d", "feet")
    with pytest.raises(fc.FormatError, match=r"u.c3d: POINT:UNITS: unknown units 'feet'"):
        fc.read(tmp_path / "u.c3d")


def test_computed_points_are_left_out_and_counted_or_kept(samples, capsys):
    path = samples / "sample_03" / "gait-pig.c3d"
    take = fc.read(path)
    assert take.num_markers == 49
    assert take.warnings == [
        "28 points are model outputs, not markers (POINT:ANGLES 10, FORCES 6, MOMENTS 6, POWERS 6): "
        "left out; read with computed_points=True to keep them"
    ]
    assert fc.take_stats(take)["warnings"] == take.warnings
    assert main(["info", str(path)]) == 0
    assert "warning: 28 points are model outputs" in capsys.readouterr().out
    kept, compared, renamed, diff = compare_with_ezc3d(path, computed_points=True)
    assert (kept.num_markers, compared, renamed, diff) == (77, 77, 0, "")
    assert "A22:LHipAngles" in kept.names
    assert kept.warnings[0].endswith("): kept as markers (computed_points)")


# --- what is still refused -----------------------------------------------------


def test_refuses_only_what_cannot_be_read(data_dir):
    corpus = data_dir.parent / "fuzz" / "corpus" / "c3d"
    for name, match in [
        ("processor_mips.c3d", r"processor_mips.c3d: C3D file in the MIPS \(SGI, big-endian\) processor format"),
        ("truncated_half.c3d", r"truncated_half.c3d: truncated C3D"),
        ("regress_no_labels.c3d", r"regress_no_labels.c3d: C3D file has no point labels"),
    ]:
        with pytest.raises(fc.FormatError, match=match):
            fc.read(corpus / name)
