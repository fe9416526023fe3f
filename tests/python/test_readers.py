# SPDX-License-Identifier: MIT
"""Files as other labs export them: OptiTrack Motive CSV, Qualisys QTM TSV,
headerless numeric CSVs, and text in the encodings capture PCs write."""

import hashlib
from pathlib import Path

import numpy as np
import pytest

import facecap_pcl as fc
from facecap_pcl.cli import main

READERS = Path(__file__).resolve().parent.parent / "data" / "readers"
HAMIN7 = ("facial", "optitrack_17markers_hamin7")


def missing(take):
    return ~np.isfinite(take.positions).all(axis=2)


# --- OptiTrack Motive CSV --------------------------------------------------------


def test_motive_1_23_markers_fragment_and_skipped_rigid_body():
    path = READERS / "motive_1.23_rigid_body.csv"
    assert fc.detect_format(path) == "optitrack_csv"
    t = fc.read(path)
    assert t.names == ["Chin", "Nose"]  # "Face:" dropped: the names stay unique
    assert (t.num_frames, t.rate, t.units, t.first_frame) == (4, 120.0, "m", 0)
    np.testing.assert_array_equal(t.positions[1, 0], [0.1005, 1.5005, 0.3005])
    assert missing(t)[:, 0].tolist() == [False, False, True, False]  # empty fields
    assert t.unlabeled_names == ["*Unlabeled 1005"]
    assert np.isfinite(t.unlabeled[:, 0]).all(axis=1).tolist() == [False, True, True, False]
    assert len(t.warnings) == 1 and "Rigid Body 'Head'" in t.warnings[0]
    assert "Rigid Body Marker 'Head:Marker1'" in t.warnings[0]


def test_motive_1_25_parent_row_export_rate_and_active_marker():
    t = fc.read(READERS / "motive_1.25_markers.csv")
    assert t.names == ["Brow_L", "Brow_R"]
    # The data's rate is the export rate (240 Hz captured, 120 exported).
    assert (t.rate, t.units, t.first_frame, t.num_frames) == (120.0, "mm", 100, 3)
    assert t.unlabeled_names == ["*Active 7"]
    assert missing(t)[2].tolist() == [False, True]
    assert t.warnings == []


def test_motive_without_length_units_names_the_option(tmp_path):
    src = (READERS / "motive_1.25_markers.csv").read_text()
    p = tmp_path / "old.csv"
    p.write_text(src.replace("Length Units,Millimeters,", ""))
    with pytest.raises(fc.FormatError, match="no 'Length Units'.*units=") as e:
        fc.read(p)
    assert e.value.options == ["units"] and e.value.advice == "pass"
    assert fc.read(p, units="cm").units == "cm"


# --- Qualisys QTM TSV ------------------------------------------------------------


def test_qtm_tsv_with_column_header_zeros_and_empty_fields_are_missing():
    path = READERS / "qtm_column_header.tsv"
    assert fc.detect_format(path) == "qtm_tsv"
    t = fc.read(path)
    assert t.names == ["Chin", "Nose"]
    assert (t.rate, t.units, t.first_frame, t.num_frames) == (100.0, "mm", 1, 3)
    assert missing(t).tolist() == [[False, False], [True, False], [False, True]]
    np.testing.assert_array_equal(t.positions[2, 0], [101.75, 1503.0, 304.25])


def test_qtm_tsv_without_column_header():
    t = fc.read(READERS / "qtm_no_column_header.tsv")
    assert t.names == ["RIGHT_KNEE", "right_ankle"]
    assert (t.rate, t.num_frames, t.first_frame) == (60.0, 2, 1)
    np.testing.assert_array_equal(t.positions[1, 1], [1501.187, 2074.183, 103.058])


def test_qtm_tsv_truncated_and_external_timebase(tmp_path):
    src = (READERS / "qtm_column_header.tsv").read_text()
    cut = tmp_path / "cut.tsv"
    cut.write_text(src.rsplit("\n", 2)[0] + "\n")
    with pytest.raises(fc.FormatError, match="NO_OF_FRAMES says 3 but 2"):
        fc.read(cut)
    ext = tmp_path / "ext.tsv"
    ext.write_text(src.replace("FREQUENCY\t100", "FREQUENCY\tEXT"))
    with pytest.raises(fc.FormatError, match="FREQUENCY is 'EXT'.*rate=") as e:
        fc.read(ext)
    assert e.value.options == ["rate"]
    assert fc.read(ext, rate=250).rate == 250.0


# --- headerless CSV ----------------------------------------------------------------


@pytest.mark.parametrize("name,frames", [("20200211.csv", 6903), ("csv_file_ver17.csv", 7455)])
def test_real_headerless_optitrack_csv(shared_real, name, frames):
    path = shared_real.joinpath(*HAMIN7, name)
    with pytest.raises(fc.FormatError) as e:
        fc.read(path)
    msg = str(e.value)
    assert f"{name}:1: no header" in msg and "17 markers" in msg and "M1..M17" in msg
    assert "frame,time_s,<name>_x" in msg  # what a header looks like
    assert "rate=" in msg and "units=" in msg and "names=" in msg
    assert (e.value.options, e.value.optional) == (["rate", "units"], ["names"])
    t = fc.read(path, rate=120, units="m")
    assert (t.num_markers, t.num_frames, t.rate, t.units) == (17, frames, 120.0, "m")
    assert t.names == [f"M{i}" for i in range(1, 18)]
    assert not missing(t).any()
    assert any("no header" in w for w in t.warnings)
    named = fc.read(path, rate=120, units="m", names=[f"P{i}" for i in range(17)])
    assert named.names[16] == "P16"
    np.testing.assert_array_equal(named.positions, t.positions)


def test_headerless_csv_with_frame_and_time_columns_gives_its_rate(tmp_path):
    p = tmp_path / "ft.csv"
    p.write_text("".join(f"{f},{f / 50:.6f},1,2,3,4,5,6\n" for f in range(10, 20)))
    t = fc.read(p, units="mm", names=["A", "B"])
    assert (t.names, t.rate, t.first_frame, t.num_frames) == (["A", "B"], 50.0, 10, 10)


def test_names_are_refused_where_the_file_names_its_markers(data_dir):
    with pytest.raises(fc.FormatError, match="leave out names=") as e:
        fc.read(data_dir / "animface" / "NoseMoCap.csv", names=["A"])
    assert e.value.advice == "leave out"
    with pytest.raises(fc.FormatError, match="optitrack_csv file names its markers"):
        fc.read(READERS / "motive_1.25_markers.csv", names=["A", "B"])


def test_cli_hint_names_the_flags(shared_real, capsys):
    path = shared_real.joinpath(*HAMIN7, "20200211.csv")
    assert main(["info", str(path)]) == 2
    err = capsys.readouterr().err
    assert "--rate HZ, --units mm|cm|m (optional: --names A,B,C)" in err
    assert "rate=" not in err and "units=" not in err
    names = ",".join(f"P{i}" for i in range(17))
    assert main(["info", str(path), "--rate", "120", "--units", "m", "--names", names]) == 0
    out = capsys.readouterr().out
    assert "markers 17, frames 6903" in out and "P16" in out


def test_cli_unknown_suffix_names_the_format_flag(tmp_path, capsys):
    p = tmp_path / "take.xyz"
    p.write_text("x")
    assert main(["info", str(p)]) == 2
    assert "pass --format {c3d,trc,csv," in capsys.readouterr().err


# --- encodings ---------------------------------------------------------------------

CSV_TEXT = "# units: mm\n# rate: 100\nframe,time_s,Lèvre_x,Lèvre_y,Lèvre_z,Nez_x,Nez_y,Nez_z\n" + "".join(
    f"{f},{f / 100},1.5,2.5,{f},4,5,6\n" for f in range(5)
)


def _expect_same_as_utf8(tmp_path, raw, suffix=".csv"):
    ref = tmp_path / ("ref" + suffix)
    ref.write_bytes(CSV_TEXT.encode("utf-8"))
    p = tmp_path / ("enc" + suffix)
    p.write_bytes(raw)
    a, b = fc.read(ref), fc.read(p)
    assert b.names == a.names == ["Lèvre", "Nez"]
    np.testing.assert_array_equal(a.positions, b.positions)
    return b


@pytest.mark.parametrize(
    "encode",
    [
        lambda s: b"\xef\xbb\xbf" + s.encode("utf-8"),
        lambda s: b"\xff\xfe" + s.replace("\n", "\r\n").encode("utf-16-le"),  # Excel's "Unicode text"
        lambda s: b"\xfe\xff" + s.encode("utf-16-be"),
        lambda s: s.encode("utf-16-le"),  # no BOM: the NUL after each ASCII byte tells
    ],
    ids=["utf8_bom", "utf16le_bom_crlf", "utf16be_bom", "utf16le_no_bom"],
)
def test_unicode_encodings_read_as_utf8(tmp_path, encode):
    t = _expect_same_as_utf8(tmp_path, encode(CSV_TEXT))
    assert t.warnings == []


def test_latin1_names_read_with_a_warning(tmp_path):
    t = _expect_same_as_utf8(tmp_path, CSV_TEXT.encode("latin-1"))
    assert len(t.warnings) == 1 and "Windows-1252" in t.warnings[0] and "line 3" in t.warnings[0]


def test_windows_1252_punctuation_and_vicon_latin1_labels(tmp_path):
    p = tmp_path / "v.csv"
    text = "Trajectories\n100\n,,Sujet:Mâchoire\u2019,,\nFrame,Sub Frame,X,Y,Z\n,,mm,mm,mm\n1,0,1,2,3\n"
    p.write_bytes(text.encode("cp1252"))
    t = fc.read(p)
    assert t.names == ["Mâchoire\u2019"]  # 0x92 is the right quote in Windows-1252
    assert t.warnings


@pytest.mark.parametrize(
    "raw,line,offset,byte",
    [
        (CSV_TEXT.encode("latin-1").replace(b"4,5,6\n2,", b"4,5,6\n2,\x81", 1), 6, None, "0x81"),
        (CSV_TEXT.encode().replace(b"# rate", b"# r\x01te", 1), 2, 15, "0x01"),
        (CSV_TEXT.encode().replace(b"Nez_x", b"Nez\x00x", 1), 3, None, "0x00"),
    ],
    ids=["undefined_cp1252_byte", "control_byte", "nul_byte"],
)
def test_a_byte_that_fits_no_encoding_is_a_format_error(tmp_path, raw, line, offset, byte):
    p = tmp_path / "bad.csv"
    p.write_bytes(raw)
    expected = raw.index(bytes([int(byte, 16)]), raw.index(b"\n") if line > 1 else 0)
    with pytest.raises(fc.FormatError) as e:
        fc.read(p)
    msg = str(e.value)
    assert f"bad.csv:{line}:" in msg and f"byte {byte}" in msg
    assert f"byte offset {offset if offset is not None else expected}" in msg


def test_unpaired_utf16_surrogate_is_a_format_error(tmp_path):
    raw = b"\xff\xfe" + CSV_TEXT.encode("utf-16-le")
    at = raw.index("Nez".encode("utf-16-le"))
    p = tmp_path / "s.csv"
    p.write_bytes(raw[:at] + b"\x00\xd8" + raw[at + 2 :])  # a high surrogate before 'e'
    with pytest.raises(fc.FormatError, match=f"s.csv:3: byte 0x00 at byte offset {at} .*UTF-16"):
        fc.read(p)


def test_damaged_csvs_raise_format_error_never_unicode_decode_error(data_dir, tmp_path):
    """The issue's check: 100 randomly damaged CSVs, each read or refused with
    a FormatError; never a UnicodeDecodeError from a name or a message."""
    src = (data_dir / "animface" / "NoseMoCap.csv").read_bytes()[:6000]
    rng = np.random.default_rng(24)
    outcomes = {"read": 0, "FormatError": 0}
    for k in range(100):
        raw = bytearray(src)
        for _ in range(5):
            raw[rng.integers(len(raw))] = rng.integers(0x80, 0x100)
        p = tmp_path / f"d{k}.csv"
        p.write_bytes(bytes(raw))
        try:
            t = fc.read(p, rate=60, units="cm")
            "".join(t.names + t.unlabeled_names + t.warnings).encode("utf-8")
            outcomes["read"] += 1
        except fc.FormatError as e:
            str(e).encode("utf-8")
            outcomes["FormatError"] += 1
    assert sum(outcomes.values()) == 100


# --- the existing Vicon reader reads as before -------------------------------------

VICON = {  # frames, missing coordinates, sha256 of positions+names+meta (main at 93eccaa)
    "20241211_MR_KT_Statique.csv": (1073, 66102, "356a522df301a2d9"),
    "20241211_MS_KT_Statique.csv": (1316, 85992, "85887cf16ef28833"),
    "20241212_MR_KT_Statique.csv": (1342, 77568, "ac5ad6813daadd53"),
    "20241212_MS_KT_Statique.csv": (1427, 101160, "36ce42bd26207e03"),
}


@pytest.mark.parametrize("name", sorted(VICON))
def test_real_vicon_csv_reads_as_before(shared_real, name):
    t = fc.read(shared_real / "facial" / "facemocap_static_vicon_csv" / name)
    pos = np.ascontiguousarray(t.positions)
    digest = hashlib.sha256(
        pos.tobytes() + "|".join(t.names).encode() + repr((t.rate, t.units, t.first_frame, t.num_unlabeled)).encode()
    ).hexdigest()[:16]
    assert (t.num_frames, int(np.isnan(pos).sum()), digest) == VICON[name]
    assert t.warnings == []
