# SPDX-License-Identifier: MIT
"""Readers and writers: round trips, agreement with ezc3d, malformed input."""

import os

import ezc3d
import numpy as np
import pytest

import facecap_pcl as fc


def missing(take):
    return ~np.isfinite(take.positions).all(axis=2)


def ezc3d_points(path):
    """(frames, points, 3) with zeros and negative residuals as NaN, and labels."""
    c = ezc3d.c3d(str(path))
    pts = c["data"]["points"][:3].transpose(2, 1, 0).copy()
    res = c["data"]["meta_points"]["residuals"][0].T
    gap = ~np.isfinite(pts).all(axis=2) | (pts == 0).all(axis=2) | (res < 0)
    pts[gap] = np.nan
    labels = [s.strip() for s in c["parameters"]["POINT"]["LABELS"]["value"]]
    return c, pts, labels


# --- agreement with ezc3d on real files -------------------------------------------


@pytest.mark.parametrize("name", ["numediart_03_rolling.c3d", "cmu_85_02.c3d"])
def test_real_body_c3d_agrees_with_ezc3d(shared_real, name):
    path = shared_real / "body" / name
    c, pts, labels = ezc3d_points(path)
    t = fc.read(path)
    assert (
        t.num_frames == pts.shape[0] == c["header"]["points"]["last_frame"] - c["header"]["points"]["first_frame"] + 1
    )
    assert t.names == labels
    assert t.rate == pytest.approx(c["parameters"]["POINT"]["RATE"]["value"][0])
    assert t.first_frame == c["header"]["points"]["first_frame"]
    np.testing.assert_array_equal(missing(t), np.isnan(pts).any(axis=2))
    np.testing.assert_allclose(t.positions, pts, rtol=0, atol=1e-9, equal_nan=True)


def test_numediart_zeros_count_as_gaps(shared_real):
    t = fc.read(shared_real / "body" / "numediart_03_rolling.c3d")
    # the data README: 22.95 % missing once zeros count, 67 of 68 markers with gaps
    assert missing(t).mean() == pytest.approx(0.2295, abs=5e-5)
    assert (missing(t).any(axis=0)).sum() == 67


# --- round trips ---------------------------------------------------------------------


def test_c3d_to_c3d_keeps_positions_and_missing_pattern(shared_real, tmp_path):
    src = fc.read(shared_real / "body" / "numediart_03_rolling.c3d")
    fc.write(src, tmp_path / "copy.c3d")
    back = fc.read(tmp_path / "copy.c3d")
    np.testing.assert_array_equal(missing(back), missing(src))
    # float32 storage: relative precision 6e-8 of coordinates up to ~2 m
    np.testing.assert_allclose(back.positions, src.positions, rtol=1e-7, atol=1e-4, equal_nan=True)
    assert (back.names, back.rate, back.first_frame, back.units) == (src.names, src.rate, src.first_frame, src.units)
    # other readers see the same frame range
    c = ezc3d.c3d(str(tmp_path / "copy.c3d"))
    assert c["header"]["points"]["first_frame"] == src.first_frame
    assert c["header"]["points"]["last_frame"] == src.first_frame + src.num_frames - 1


def test_csv_to_c3d_to_csv_keeps_positions_and_missing_pattern(data_dir, tmp_path):
    src = fc.read(data_dir / "animface" / "CheeksMoCap.csv")
    pos = src.positions
    rng = np.random.default_rng(3)
    for _ in range(40):  # cut gaps, so the pattern is worth keeping
        m, f, n = rng.integers(41), rng.integers(1400), rng.integers(1, 90)
        pos[f : f + n, m] = np.nan
    fc.write(src, tmp_path / "a.c3d")
    mid = fc.read(tmp_path / "a.c3d")
    fc.write(mid, tmp_path / "b.csv")
    back = fc.read(tmp_path / "b.csv")
    np.testing.assert_array_equal(missing(back), missing(src))
    assert missing(src).sum() > 1000
    np.testing.assert_allclose(back.positions, src.positions, rtol=2e-7, atol=0, equal_nan=True)
    # CSV keeps float32 values from the C3D exactly (shortest round-trip text)
    np.testing.assert_array_equal(back.positions, mid.positions)
    assert (back.rate, back.units, back.names) == (60.0, "cm", src.names)


@pytest.mark.parametrize("suffix", [".csv", ".trc"])
def test_text_formats_round_trip_exactly(data_dir, tmp_path, suffix):
    src = fc.read(data_dir / "animface" / "NoseMoCap.csv")
    src.positions[100:130, 5] = np.nan
    fc.write(src, tmp_path / f"n{suffix}")
    back = fc.read(tmp_path / f"n{suffix}")
    np.testing.assert_array_equal(back.positions, src.positions)


# --- C3D quirks, made with the ezc3d package ----------------------------------------------


def quirky_c3d(path):
    c = ezc3d.c3d()
    c["parameters"]["POINT"]["RATE"]["value"] = [100]
    c["parameters"]["POINT"]["LABELS"]["value"] = ["A", "B", "*3", ""]
    c.add_parameter("POINT", "UNITS", ["mm"])
    frames = 6
    pts = np.ones((4, 4, frames))
    pts[:3] = np.random.default_rng(1).uniform(1, 100, size=(3, 4, frames))
    pts[:3, 0, 2] = 0.0  # a gap stored as zeros with residual 0
    c["data"]["points"] = pts
    res = np.zeros((1, 4, frames))
    res[0, 1, 3] = -1.0  # a gap stored as a negative residual
    res[0, 0, 4] = 3.0  # ezc3d writes it as the word's high byte, the format's camera mask
    c["data"]["meta_points"]["residuals"] = res
    c.write(str(path))
    return pts


def test_c3d_zeros_negative_residuals_and_unlabeled(tmp_path):
    pts = quirky_c3d(tmp_path / "q.c3d")
    t = fc.read(tmp_path / "q.c3d")
    assert t.names == ["A", "B"]
    assert t.unlabeled_names == ["*3", ""]
    expect = np.zeros((6, 2), bool)
    expect[2, 0] = expect[3, 1] = True
    np.testing.assert_array_equal(missing(t), expect)
    np.testing.assert_allclose(t.unlabeled[:, 0], pts[:3, 2].T, rtol=1e-6)
    # The word ezc3d wrote, 3 * 256, is cameras 1 and 2 and residual 0 as the C3D format reads it.
    assert t.residuals[4, 0] == 0.0 and t.camera_masks[4, 0] == 3 and t.residuals[2, 0] == -1
    # written back: gaps become residual -1, which ezc3d reads as NaN
    fc.write(t, tmp_path / "out.c3d")
    c = ezc3d.c3d(str(tmp_path / "out.c3d"))
    assert np.isnan(c["data"]["points"][0, 0, 2]) and np.isnan(c["data"]["points"][0, 1, 3])
    assert c["data"]["meta_points"]["residuals"][0, 0, 2] < 0
    labels = [s.strip() for s in c["parameters"]["POINT"]["LABELS"]["value"]]
    assert labels == ["A", "B", "*3", "*1"]
    assert c["data"]["meta_points"]["residuals"][0, 0, 4] == 3.0


# --- malformed input ------------------------------------------------------------------------


def test_truncated_c3d_raises_format_error(data_dir, tmp_path):
    raw = (data_dir / "animface" / "JawMoCap.c3d").read_bytes()
    frame = 41 * 16  # 41 float points
    for cut in (10, 600, len(raw) // 3, len(raw) - frame - 4):
        p = tmp_path / f"cut{cut}.c3d"
        p.write_bytes(raw[:cut])
        with pytest.raises(fc.FormatError, match=f"cut{cut}.c3d"):
            fc.read(p)
    assert issubclass(fc.FormatError, ValueError)


def test_c3d_cut_within_its_last_frame_reads_the_whole_frames(data_dir, tmp_path):
    raw = (data_dir / "animface" / "JawMoCap.c3d").read_bytes()
    p = tmp_path / "cut.c3d"
    p.write_bytes(raw[:-4])
    t = fc.read(p)
    assert t.num_frames == 1589
    assert t.warnings == [
        "the header and POINT:FRAMES give 1590 frames but the data section holds 1589 whole frames "
        "(its last frame is missing or cut short); read 1589"
    ]
    assert fc.read(data_dir / "animface" / "JawMoCap.c3d").warnings == []


def test_wrong_c3d_header_raises_format_error(tmp_path):
    p = tmp_path / "junk.c3d"
    p.write_bytes(b"\x02\x51" + b"\x00" * 1022)
    with pytest.raises(fc.FormatError, match="junk.c3d.*0x50"):
        fc.read(p)


CSV_HEAD = "# units: mm\n# rate: 60\nframe,time_s,A_x,A_y,A_z,B_x,B_y,B_z\n"


@pytest.mark.parametrize(
    "body, match",
    [
        ("0,0,1,2,3,4,5,6\n1,0.1,1,2,3,4,5\n", r"bad.csv:5: row has 7 fields but the header has 8"),
        ("0,0,1,2,3,4,five,6\n", r"bad.csv:4: column 7 \('B_y'\): not a number: 'five'"),
        ("0,0,1,2,3,4,inf,6\n", r"not a finite number"),
        ("x,0,1,2,3,4,5,6\n", r"column 1 \('frame'\): not an integer"),
    ],
)
def test_malformed_csv_raises_with_file_line_and_column(tmp_path, body, match):
    p = tmp_path / "bad.csv"
    p.write_text(CSV_HEAD + body)
    with pytest.raises(fc.FormatError, match=match):
        fc.read(p)


def test_csv_duplicate_marker_names(tmp_path):
    p = tmp_path / "dup.csv"
    p.write_text("# units: mm\n# rate: 60\nframe,A_x,A_y,A_z,A_x,A_y,A_z\n0,1,2,3,4,5,6\n")
    with pytest.raises(fc.FormatError, match="duplicate marker name 'A'"):
        fc.read(p)


def test_trc_wrong_header(tmp_path):
    p = tmp_path / "bad.trc"
    p.write_text("Something\t4\n")
    with pytest.raises(fc.FormatError, match="bad.trc:1: not a TRC file"):
        fc.read(p)


def test_missing_file_is_os_error(tmp_path):
    with pytest.raises(OSError, match="nope.c3d"):
        fc.read(tmp_path / "nope.c3d")
    assert issubclass(fc.IoError, OSError)


# --- real text formats and overrides ---------------------------------------------------------------


def test_animface_csv_rate_from_time_and_overrides(data_dir):
    p = data_dir / "animface" / "EyebrowsMoCap.csv"
    t = fc.read(p)
    assert (t.rate, t.units, t.num_frames, t.num_markers) == (60.0, "cm", 902, 41)
    o = fc.read(p, rate=120.0, units="mm")
    assert (o.rate, o.units) == (120.0, "mm")
    np.testing.assert_array_equal(o.positions, t.positions)


def test_vicon_csv_reads_labels_rate_and_gaps(shared_real):
    p = shared_real / "facial" / "facemocap_static_vicon_csv" / "20241212_MS_KT_Statique.csv"
    t = fc.read(p)
    assert fc.detect_format(p) == "vicon_csv"
    assert (t.num_frames, t.num_markers, t.rate, t.units) == (1427, 80, 120.0, "mm")
    assert t.names[:4] == ["Rep1", "Rep2", "Rep3", "A1"]
    # the data README: Z1..Z15 never seen; 9.08 % missing among seen markers
    seen = ~missing(t).all(axis=0)
    assert seen.sum() == 62
    assert missing(t)[:, seen].mean() == pytest.approx(0.0908, abs=5e-4)


# --- writes -----------------------------------------------------------------------------------


def test_write_refuses_the_source_file_and_keeps_it(data_dir, tmp_path):
    p = tmp_path / "take.csv"
    p.write_bytes((data_dir / "animface" / "NoseMoCap.csv").read_bytes())
    t = fc.read(p)
    before = p.read_bytes()
    with pytest.raises(OSError, match="read from"):
        fc.write(t, p)
    assert p.read_bytes() == before
    fc.write(t, tmp_path / "other.csv")
    assert sorted(os.listdir(tmp_path)) == ["other.csv", "take.csv"]  # no temporaries left


def test_failed_write_leaves_old_file_intact(tmp_path):
    p = tmp_path / "out.c3d"
    p.write_bytes(b"old content")
    t = fc.Take(np.ones((3, 1, 3)), ["a"], 60.0, first_frame=-5)
    with pytest.raises(ValueError, match="first_frame"):
        fc.write(t, p)
    assert p.read_bytes() == b"old content"
    assert os.listdir(tmp_path) == ["out.c3d"]


def test_clean_report_carries_the_warnings_of_its_input(data_dir, tmp_path):
    jaw = fc.read(data_dir / "animface" / "JawMoCap.c3d")
    short = fc.Take(np.array(jaw.positions[:60]), list(jaw.names), rate=jaw.rate, units=jaw.units)
    fc.write(short, tmp_path / "s.c3d")
    (tmp_path / "cut.c3d").write_bytes((tmp_path / "s.c3d").read_bytes()[:-4])
    take = fc.read(tmp_path / "cut.c3d")
    assert take.num_frames == 59 and len(take.warnings) == 1
    report = fc.clean(take).report
    assert report.warnings == take.warnings
    assert report.to_dict()["warnings"] == take.warnings
