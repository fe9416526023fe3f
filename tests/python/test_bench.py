# SPDX-License-Identifier: MIT
"""Long benchmark takes and the bench tool (timings are not asserted)."""

import numpy as np
import pytest

from facecap_pcl import bench, longtake


@pytest.mark.parametrize("markers", [41, 56, 200])
def test_long_take_shapes_and_continuity(markers):
    clean, damaged = longtake.long_take(0.5, markers, seed=1)
    assert clean.num_frames == 3600 and clean.num_markers == markers and clean.rate == 120.0
    p = clean.positions
    assert np.isfinite(p).all()
    # Chained with blended joins: no frame-to-frame jump beyond what the face does (mm at 120 Hz).
    step = np.linalg.norm(np.diff(p, axis=0), axis=2)
    assert step.max() < 5.0
    # Damage: gaps and noise, never on the clean copy.
    miss = np.isnan(damaged.positions).any(axis=2)
    assert 0.02 < miss.mean() < 0.5
    noise = np.nanstd(damaged.positions - p)
    assert 0.5 < noise < 3.0


def test_dense_markers_move_with_the_face():
    clean, _ = longtake.long_take(0.1, 56)
    names = list(clean.names)
    assert names[41:] == [f"X{i:03d}" for i in range(15)]
    # A new marker is the mean of the markers it comes from: it stays between them.
    p = clean.positions
    centroid = p[:, :41].mean(axis=1)
    assert np.all(np.linalg.norm(p[:, 41:] - centroid[:, None], axis=2) < 120.0)


def test_bench_runs_every_stage_and_compares_fills():
    result = bench.run(
        0.05, 41, fill_methods=["linear", "park2010"], online_frames=100, progress=lambda s: None, threads=2
    )
    stages = [s["stage"] for s in result["stages"]]
    assert stages[:3] == ["write C3D", "read C3D", "fill (local, 2 threads)"]
    assert stages[3:6] == ["denoise (2 threads)", "clean (label, fill, denoise; 2 threads)", "clean, 1 thread"]
    assert result["take"]["threads_identical"]
    assert any(s.startswith("online") for s in stages) and any(s.startswith("deform") for s in stages)
    assert all(s["seconds"] > 0 for s in result["stages"])
    assert [f["method"] for f in result["fill"]] == ["linear", "park2010"]
    assert all(f["status"] == "ok" and f["rms_mm"] > 0 for f in result["fill"])
    assert result["take"]["clean_rms_mm"] < 2.0
    text = bench.table(result)
    assert "| fill method |" in text and "park2010" in text


def test_clean_only_reports_the_whole_clean():
    r = bench.clean_only(0.05, 41, threads=2)
    (c,) = r["stages"]
    assert c["stage"] == "clean (label, fill, denoise; 2 threads)"
    assert c["seconds"] > 0 and c["cpu_seconds"] > 0 and c["peak_mb"] >= 0
    # The clean is scored against the undamaged take: below the 1 mm noise, nothing left missing but the
    # edge gaps longer than max_edge_gap_s.
    assert 0 < r["take"]["clean_rms_mm"] < 1.5
    assert r["take"]["left_missing"] == r["take"]["left_missing_at_edges"]
    assert r["take"]["from_fills"] >= 0 and "| filled from fills |" in bench.clean_table(r)
    assert r["take"]["frames"] == 360 and r["take"]["markers"] == 41


def test_cli_bench_clean_only(tmp_path, capsys):
    from facecap_pcl.cli import main

    out = tmp_path / "clean.json"
    assert (
        main(
            [
                "bench",
                "--minutes",
                "0.05",
                "--markers",
                "41",
                "--clean-only",
                "--threads",
                "1",
                "--fragments",
                "--json",
                str(out),
            ]
        )
        == 0
    )
    text = capsys.readouterr().out
    assert "| clean (label, fill, denoise; 1 thread) |" in text and "RMS error, mm" in text
    import json

    saved = json.loads(out.read_text())
    assert (
        saved["take"]["left_missing"] == saved["take"]["left_missing_at_edges"]
        and saved["stages"][0]["cpu_seconds"] > 0
    )
    # The fragments were re-attached: the clean is as good as without them.
    assert saved["take"]["fragments"] > 0 and saved["take"]["clean_rms_mm"] < 1.5


def test_bench_tool_writes_the_whole_page_with_its_targets(tmp_path):
    """tools/bench.py, as docs/performance.md is made: the page is written
    whole from this run (nothing of the page it replaces is kept), with the
    targets checked against this run, and the JSON beside it."""
    import json
    import subprocess
    import sys
    from pathlib import Path

    tool = Path(__file__).resolve().parents[2] / "tools" / "bench.py"
    out = tmp_path / "perf.md"
    out.write_text("# old page\n\n## Where the time goes, and what is missing\n\nkept note\n")
    r = subprocess.run(
        [
            sys.executable,
            str(tool),
            "--minutes",
            "0.05",
            "--markers",
            "56",
            "--fragment-minutes",
            "0.05",
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr
    page = out.read_text()
    assert page.startswith("# Performance") and "old page" not in page and "kept note" not in page
    assert "## 0.05 min, 56 markers" in page and "| filled from fills |" in page
    assert "## How to reproduce" in page
    targets = page.split("## Against the targets", 1)[1].split("\n## ", 1)[0]
    # This run has no 1-hour clean and no C3D I/O run: those targets are not measured, and not claimed.
    assert (
        "| the default clean of a 1-hour 56-marker take in at most 10 s | no 1-hour clean in this run | "
        "not measured |" in targets
    )
    assert "| OnlineCleaner at most 100 us per frame for 56 markers | " in targets
    assert targets.count("| met |") + targets.count("| not met |") + targets.count("| not measured |") == len(
        bench.TARGETS
    )
    results = json.loads((tmp_path / "perf.json").read_text())
    last = results[-1]["take"]
    assert results[-1]["kind"] == "clean"
    assert last["fragments"] > 0 and last["left_missing"] == last["left_missing_at_edges"]


def test_targets_are_judged_from_the_measured_numbers():
    """A target is met or not by the run's own numbers."""

    def clean(seconds, peak_mb):
        return {
            "kind": "clean",
            "take": {"minutes": 60, "fragments": 0, "preset": "default", "raw_mb": 100.0, "clean_rms_mm": 0.9},
            "stages": [{"seconds": seconds, "cpu_seconds": 2 * seconds, "peak_mb": peak_mb}],
        }

    def status(results, name):
        line = next(x for x in bench.targets_table(results).splitlines() if x.startswith(f"| {name}"))
        return line.rsplit("|", 2)[1].strip()

    assert status([clean(9.5, 250.0)], "the default clean") == "met"
    assert status([clean(10.5, 250.0)], "the default clean") == "not met"
    assert status([clean(9.5, 310.0)], "peak memory") == "not met"
    assert status([clean(9.5, 310.0)], "C3D write") == "not measured"


def test_presets_on_the_real_takes_trade_accuracy_for_time(data_dir):
    rows = bench.presets_on_real_takes(data_dir)
    assert [(r["take"], r["preset"]) for r in rows][:2] == [("Jaw", "default"), ("Jaw", "fast")]
    assert len(rows) == 8
    for default, fast in zip(rows[::2], rows[1::2]):
        assert default["take"] == fast["take"] and default["fragments"] == fast["fragments"] > 0
        assert default["left_missing"] == default["left_missing_at_edges"]
        assert fast["left_missing"] == fast["left_missing_at_edges"]
        # Both clean (the damage has 1 mm of noise per axis and spikes); the preset less well.
        assert default["rms_mm"] < fast["rms_mm"] < 1.6
        assert default["rms_removed_mm"] < fast["rms_removed_mm"]
    assert "| Jaw | fast preset |" in bench.presets_table(rows)


def test_the_fit_counting_build_counts_and_the_default_one_does_not(tmp_path):
    """-DFACECAP_COUNT_FITS=ON (the fit counts of docs/performance.md) must
    still build, and give the library the counter that
    tools/perf/clean_stages reads; without it the library has none."""
    import shutil
    import subprocess
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    cxx = shutil.which("g++")
    assert cxx, "g++ (build-essential) builds the library; it must be on PATH"
    symbols = {}
    for counting in (True, False):
        obj = tmp_path / f"local_coords_{counting}.o"
        cmd = [
            cxx,
            "-std=c++17",
            "-O0",
            "-fopenmp",
            "-Wall",
            "-Wextra",
            "-Werror",
            "-Wno-psabi",
            "-c",
            "-I",
            str(root / "cpp" / "include"),
            "-I",
            str(root / "cpp" / "src"),
            "-isystem",
            "/usr/include/eigen3",
            str(root / "cpp" / "src" / "local_coords.cpp"),
            "-o",
            str(obj),
        ]
        if counting:
            cmd.insert(1, "-DFACECAP_COUNT_FITS")
        r = subprocess.run(cmd, capture_output=True, text=True)
        assert r.returncode == 0, r.stderr[-3000:]
        symbols[counting] = subprocess.run(["nm", str(obj)], capture_output=True, text=True, check=True).stdout
    assert " T facecap_fit_count" in symbols[True]
    assert "facecap_fit_count" not in symbols[False]
