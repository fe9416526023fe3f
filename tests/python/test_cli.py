# SPDX-License-Identifier: MIT
"""The facecap command line."""

import importlib.metadata
import json
import os
import subprocess
import sys
from pathlib import Path

import ezc3d
import numpy as np
import pytest

import facecap_pcl as fc
from facecap_pcl.cli import as_cli_hint, build_parser, main

INSTALLED_DATA = Path(fc.__file__).resolve().parent / "data"


def run(*args, cwd=None):
    env = {k: v for k, v in os.environ.items() if k != "FACECAP_DATA"}  # the package's own data, not a folder's
    return subprocess.run(
        [sys.executable, "-m", "facecap_pcl.cli", *map(str, args)],
        capture_output=True,
        text=True,
        cwd=cwd,
        env=env,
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
    assert r.returncode == 2 and f"refusing to write OUT '{p}': it is the input" in r.stderr
    assert p.read_bytes() == before


def test_bad_file_gives_error_message_not_traceback(tmp_path):
    p = tmp_path / "bad.csv"
    p.write_text("# units: mm\n# rate: 60\nframe,A_x,A_y,A_z\n0,1,2\n")
    r = run("info", p)
    assert r.returncode == 2
    assert "bad.csv:4" in r.stderr and "Traceback" not in r.stderr


def test_demo_writes_new_folder_and_refuses_to_overwrite(data_dir, tmp_path):
    """From a folder outside the repository, with the data installed in the package."""
    out = tmp_path / "demo"
    r = run("demo", "--out", "demo", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert f"facecap demo: sample {INSTALLED_DATA / 'animface' / 'JawMoCap.c3d'}" in r.stdout
    assert "%|" not in r.stderr  # no progress bar off a terminal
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


# --- the package's data, from any folder ----------------------------------------------------------------------------


def test_animate_works_from_any_folder_with_the_installed_face(tmp_path):
    """`facecap animate` finds its default mesh in the installed package
    (it asked for a --data option that did not exist outside the repository)."""
    sample = INSTALLED_DATA / "animface" / "JawMoCap.c3d"
    r = run("animate", sample, "--frames", "0:40", "--stages", "rigid", "-o", "anim", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    report = json.loads((tmp_path / "anim" / "deform_report.json").read_text())
    assert report["frames"] == 40 and report["stages"] == ["rigid"]
    assert "%|" not in r.stderr  # the deformation's bar is drawn only on a terminal


def test_installed_data_carries_its_readme_and_licences():
    for name in (
        "README.md",
        "meshes/LICENSE-ICT-FaceKit-MIT.txt",
        "meshes/ict_face_area_neutral.obj",
        "animface/JawMoCap.c3d",
    ):
        assert (INSTALLED_DATA / name).is_file(), name
    assert fc.find_data_dir() == INSTALLED_DATA
    with pytest.raises(OSError, match=r"'/nowhere' \(from data_dir=...\) is not a sample data folder"):
        fc.find_data_dir("/nowhere")


# --- options -------------------------------------------------------------------------------------------------------


def test_version_names_the_package_and_core_build():
    r = run("--version")
    version = importlib.metadata.version("facecap_pcl")
    assert r.returncode == 0 and r.stdout.strip() == f"facecap {version} (facecap_pcl._core {version})"
    assert fc.__version__ == fc._core.__version__ == version


@pytest.mark.parametrize(
    "args, flag, expect",
    [
        (["clean", "x.c3d", "-o", "y.c3d", "--threads", "-3"], "--threads", "an integer >= 0, got '-3'"),
        (["clean", "x.c3d", "-o", "y.c3d", "--max-gap", "-1"], "--max-gap", "a number > 0, got '-1'"),
        (["clean", "x.c3d", "-o", "y.c3d", "--cutoff", "nan"], "--cutoff", "a number > 0, got 'nan'"),
        (["clean", "x.c3d", "-o", "y.c3d", "--half-width", "-0.1"], "--half-width", "a number >= 0"),
        (["clean", "x.c3d", "-o", "y.c3d", "--threshold", "0"], "--threshold", "a number > 0, got '0'"),
        (["info", "x.c3d", "--rate", "-60"], "--rate", "a number > 0, got '-60'"),
        (["bench", "--minutes", "inf"], "--minutes", "a number > 0, got 'inf'"),
        (["bench", "--markers", "0"], "--markers", "an integer >= 1, got '0'"),
        (["evaluate", "x.c3d", "--events", "2.5"], "--events", "an integer >= 1, got '2.5'"),
        (["info", "x.c3d", "--frames", "100-400"], "--frames", "expected A:B"),
        (["info", "x.c3d", "--markers", "Chin,,Nose"], "--markers", "separated by commas"),
        (["info", "x.c3d", "--markers", "Chin,Chin"], "--markers", "marker 'Chin' is named twice"),
    ],
)
def test_bad_option_values_are_argparse_errors_naming_the_flag(args, flag, expect):
    r = run(*args)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert f"error: argument {flag}: " in r.stderr and expect in r.stderr, r.stderr


def test_frames_and_markers_select_what_is_read(data_dir, tmp_path):
    sample = data_dir / "animface" / "JawMoCap.c3d"
    r = run("info", sample, "--json", "--frames", "100:400", "--markers", "Chin_R1,Chin")
    assert r.returncode == 0, r.stderr
    info = json.loads(r.stdout)
    assert (info["frames"], info["first_frame"], [m["name"] for m in info["per_marker"]]) == (
        300,
        100,
        ["Chin_R1", "Chin"],
    )
    r = run("convert", sample, tmp_path / "tail.csv", "--frames=-60:", "--markers", "Chin")
    assert r.returncode == 0, r.stderr
    whole, tail = fc.read(sample), fc.read(tmp_path / "tail.csv")
    assert tail.names == ["Chin"] and tail.first_frame == 1530
    np.testing.assert_array_equal(tail.positions[:, 0], whole.positions[-60:, whole.marker_index("Chin")])


@pytest.mark.parametrize(
    "args, expect",
    [
        (["--frames", "0:99999"], "--frames 0:99999: frame 99999 is outside the take's 1590 frames"),
        (["--frames", "500:100"], "--frames 500:100 selects none of the take's 1590 frames"),
        (["--markers", "Chin,Nose"], "--markers: unknown marker 'Nose'; the take has ForeHead_M"),
    ],
)
def test_selection_outside_the_take_names_the_option(data_dir, args, expect):
    r = run("info", data_dir / "animface" / "JawMoCap.c3d", *args)
    assert r.returncode == 2 and expect in r.stderr, r.stderr


# --- outputs: checked before the work, the same way in every command ----------------------------------------------


@pytest.mark.parametrize("command", ["convert", "clean", "bench", "animate", "demo", "evaluate"])
def test_every_command_refuses_an_existing_output_without_force(data_dir, tmp_path, command):
    sample = data_dir / "animface" / "JawMoCap.c3d"
    existing = tmp_path / ("out" if command in ("animate", "demo", "evaluate") else "out.json")
    existing.mkdir() if existing.suffix == "" else existing.write_text("mine")
    args = {
        "convert": ["convert", sample, existing],
        "clean": ["clean", sample, "-o", existing],
        "bench": ["bench", "--json", existing],
        "animate": ["animate", sample, "-o", existing],
        "demo": ["demo", "--out", existing],
        "evaluate": ["evaluate", sample, "--out", existing],
    }[command]
    r = run(*args)
    assert r.returncode == 2, r.stderr
    assert r.stderr.strip() == f"facecap {command}: error: '{existing}' exists; pass --force to replace it"
    assert (existing.is_dir() and not any(existing.iterdir())) or existing.read_text() == "mine"


def test_outputs_are_checked_before_the_work(data_dir, tmp_path):
    sample = data_dir / "animface" / "JawMoCap.c3d"
    (tmp_path / "a_file").write_text("")
    r = run("clean", sample, "-o", tmp_path / "ok.c3d", "--report", tmp_path / "a_file" / "r.json")
    assert r.returncode == 2
    assert f"cannot write --report '{tmp_path}/a_file/r.json': '{tmp_path}/a_file' is a file, not a folder" in r.stderr
    assert not (tmp_path / "ok.c3d").exists()
    r = run("convert", sample, tmp_path / "new" / "sub" / "j.trc", "--frames", ":10")  # missing folders are made
    assert r.returncode == 0, r.stderr
    r = run("convert", sample, tmp_path / "new" / "sub" / "j.trc", "--frames", ":20", "--force")
    assert r.returncode == 0 and fc.read(tmp_path / "new" / "sub" / "j.trc").num_frames == 20


# --- hints name the option as the user typed it -----------------------------------------------------------------


def _command(name):
    """The parser of `facecap <name>`."""
    positional = {
        "info": ["x"],
        "convert": ["x", "y"],
        "clean": ["x", "-o", "y"],
        "animate": ["x", "-o", "y"],
        "evaluate": ["x"],
    }.get(name, [])
    return build_parser().parse_args([name, *positional]).command_parser


@pytest.mark.parametrize(
    "command, library, cli",
    [
        ("info", "x.csv: no '# units:' line; pass units=\"mm\" (or cm, m)", "pass --units mm (or cm, m)"),
        ("info", "x.csv: no time_s column; pass rate=...", "pass --rate HZ"),
        ("info", "unknown suffix (or pass format=...)", "pass --format {c3d,trc,csv,vicon_csv,optitrack_csv,qtm_tsv})"),
        ("clean", "'y' exists; pass force=True to replace it", "pass --force to replace it"),
        ("evaluate", 'methods=... applies to task="fill" only', "--methods M applies to --task fill only"),
        # No such flag in this command: the library's words stay.
        ("info", "pass reference_frame=... with a frame", "pass reference_frame=... with a frame"),
        ("info", "first_frame=3 and frame_rate=60", "first_frame=3 and frame_rate=60"),
    ],
)
def test_library_hints_become_the_commands_flags(command, library, cli):
    assert cli in as_cli_hint(library, _command(command))


def test_every_hint_flag_is_a_flag_of_some_command():
    from facecap_pcl.cli import HINT_FLAGS

    commands = [_command(name) for name in ("info", "convert", "clean", "animate", "bench", "demo", "evaluate")]
    missing = {f for f in HINT_FLAGS.values() if not any(f in p._option_string_actions for p in commands)}
    # Flags that other work adds (the text readers' --names, the reference pose's --reference-frame).
    assert missing <= {"--names", "--reference-frame"}, missing


def test_a_missing_units_hint_is_a_flag_in_the_cli_and_an_argument_in_python(tmp_path):
    p = tmp_path / "t.csv"
    p.write_text("# rate: 60\nframe,A_x,A_y,A_z\n0,1,2,3\n")
    with pytest.raises(ValueError, match='pass units="mm"'):
        fc.read(p)
    r = run("info", p)
    assert r.returncode == 2 and "pass --units mm|cm|m" in r.stderr and "units=" not in r.stderr, r.stderr


def test_progress_bars_only_on_a_terminal(monkeypatch):
    from facecap_pcl.cli import show_progress

    args = build_parser().parse_args(["clean", "x", "-o", "y"])
    monkeypatch.setattr(sys.stderr, "isatty", lambda: False)
    assert not show_progress(args)
    monkeypatch.setattr(sys.stderr, "isatty", lambda: True)
    assert show_progress(args) and not show_progress(build_parser().parse_args(["clean", "x", "-o", "y", "-q"]))
