# SPDX-License-Identifier: MIT
"""The facecap command line."""

import json
import subprocess
import sys

import ezc3d
import numpy as np
import pytest

from facecap_pcl.cli import main


def run(*args, cwd=None):
    return subprocess.run(
        [sys.executable, "-m", "facecap_pcl.cli", *map(str, args)],
        capture_output=True, text=True, cwd=cwd,
    )


def test_info_json_agrees_with_ezc3d(data_dir, tmp_path):
    sample = data_dir / "animface" / "JawMoCap.c3d"
    # cut some gaps into a copy so the statistics are not all zero
    c = ezc3d.c3d(str(sample))
    pts = c["data"]["points"]
    pts[:3, 4, 100:160] = np.nan
    pts[:3, 4, 300:310] = np.nan
    pts[:3, 40, 0:25] = np.nan
    c["data"]["points"] = pts
    c.write(str(tmp_path / "gappy.c3d"))
    r = run("info", tmp_path / "gappy.c3d", "--json")
    assert r.returncode == 0, r.stderr
    info = json.loads(r.stdout)
    e = ezc3d.c3d(str(tmp_path / "gappy.c3d"))
    labels = [s.strip() for s in e["parameters"]["POINT"]["LABELS"]["value"]]
    miss = np.isnan(e["data"]["points"][:3]).any(axis=0)  # points x frames
    assert info["markers"] == len(labels) == 41
    assert info["frames"] == e["data"]["points"].shape[2] == 1590
    assert info["rate"] == e["parameters"]["POINT"]["RATE"]["value"][0] == 60
    assert info["units"] == "cm" and info["duration_s"] == pytest.approx(26.5)
    assert info["missing_samples"] == miss.sum() == 60 + 10 + 25
    per = {m["name"]: m for m in info["per_marker"]}
    assert [m["name"] for m in info["per_marker"]] == labels
    assert per[labels[4]] == {"name": labels[4], "missing": 70, "gaps": 2, "longest_gap": 60}
    assert per[labels[40]]["gaps"] == 1 and per[labels[40]]["longest_gap"] == 25
    assert info["unlabeled_fragments"] == 0


def test_info_text_names_markers(data_dir, capsys):
    assert main(["info", str(data_dir / "animface" / "NoseMoCap.csv")]) == 0
    out = capsys.readouterr().out
    assert "markers 41, frames 962" in out and "60 Hz" in out and "Chin_L2" in out


def test_convert_with_units(data_dir, tmp_path):
    r = run("convert", data_dir / "animface" / "NoseMoCap.csv", tmp_path / "n.trc", "--to-units", "mm")
    assert r.returncode == 0, r.stderr
    import facecap_pcl as fc

    a, b = fc.read(data_dir / "animface" / "NoseMoCap.csv"), fc.read(tmp_path / "n.trc")
    assert b.units == "mm"
    np.testing.assert_allclose(b.positions, a.positions * 10.0)


def test_convert_onto_itself_is_refused(data_dir, tmp_path):
    p = tmp_path / "x.csv"
    p.write_bytes((data_dir / "animface" / "NoseMoCap.csv").read_bytes())
    before = p.read_bytes()
    r = run("convert", p, p)
    assert r.returncode == 2 and "onto itself" in r.stderr
    assert p.read_bytes() == before


def test_bad_file_gives_error_message_not_traceback(tmp_path):
    p = tmp_path / "bad.csv"
    p.write_text("# units: mm\n# rate: 60\nframe,A_x,A_y,A_z\n0,1,2\n")
    r = run("info", p)
    assert r.returncode == 2
    assert "bad.csv:4" in r.stderr and "Traceback" not in r.stderr


def test_demo_writes_new_folder_and_refuses_to_overwrite(data_dir, tmp_path):
    out = tmp_path / "demo"
    r = run("demo", "--data", data_dir, "--out", out)
    assert r.returncode == 0, r.stderr
    info = json.loads((out / "info.json").read_text())
    assert info["markers"] == 41 and info["frames"] == 1590
    for suffix in (".csv", ".trc", ".c3d"):
        assert (out / f"JawMoCap_mm{suffix}").stat().st_size > 0
    # The demo also animates the ICT face with the cleaned markers.
    anim = json.loads((out / "animation" / "deform_report.json").read_text())
    # The original JawMoCap capture itself, driven the same way, flips one
    # triangle in 4 of its 1590 frames (1566-1569, measured 2026-12-15);
    # the cleaned copy may do as much, no more than 0.5% of the frames.
    assert anim["frames"] == 1590
    assert anim["frames_with_flipped_triangles"] <= 8 and anim["max_flipped_triangles"] <= 1
    for name in ("animation.glb", "animation.pc2", "previews.png"):
        assert (out / "animation" / name).stat().st_size > 0
    stamp = (out / "info.json").stat().st_mtime_ns
    r = run("demo", "--data", data_dir, "--out", out)
    assert r.returncode == 2 and "--force" in r.stderr
    assert (out / "info.json").stat().st_mtime_ns == stamp
    r = run("demo", "--data", data_dir, "--out", out, "--force")
    assert r.returncode == 0, r.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["demo"]


def test_demo_will_not_replace_a_folder_it_did_not_make(data_dir, tmp_path):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "precious.txt").write_text("keep")
    r = run("demo", "--data", data_dir, "--out", out, "--force")
    assert r.returncode == 2
    assert (out / "precious.txt").read_text() == "keep"
