# SPDX-License-Identifier: MIT
"""facecap batch / fc.batch on a real Dask LocalCluster of 2 worker
processes, on 8 small takes cut from the AnimFace captures (one corrupt)."""

import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

import facecap_pcl as fc
from facecap_pcl import cli, simulate
from facecap_pcl.batch import jobs, summary
from facecap_pcl.batch.config import load_config
from facecap_pcl.batch.discovery import find_takes
from facecap_pcl.batch.manifest import ManifestWriter, read_records
from facecap_pcl.report import to_dict

distributed = pytest.importorskip("distributed")

TAKES = ["Jaw", "Cheeks", "Eyebrows", "Nose"]
ACTORS = ["anna", "bob"]
CORRUPT = "bob/Nose.c3d"
SLOW = "anna/Eyebrows.c3d"


@pytest.fixture(scope="module")
def takes(tmp_path_factory, data_dir):
    """8 takes of 7 s (420 frames at 60 Hz) in two actors' folders, a marker
    cut over 1 s in each; bob/Nose.c3d is cut short (corrupt)."""
    root = tmp_path_factory.mktemp("day")
    for i, name in enumerate(TAKES):
        take = fc.read(data_dir / "animface" / f"{name}MoCap.csv")
        for j, actor in enumerate(ACTORS):
            part = take[j * 300 : j * 300 + 420]
            cut = simulate.cut_gaps(part, [part.names[(3 * i + j) % part.num_markers]], 100, 160)
            (root / actor).mkdir(exist_ok=True)
            fc.write(cut, root / actor / f"{name}.c3d")
    with open(root / CORRUPT, "r+b") as fh:
        fh.truncate(3000)
    return root


@pytest.fixture(scope="module")
def cluster():
    import dask
    from distributed import Client, LocalCluster

    # A take may be on a dying worker once and is retried; the second death gives it up.
    with dask.config.set({"distributed.scheduler.allowed-failures": 1}):
        with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as c:
            with Client(c) as client:
                yield c, client


def _manifest(out):
    records, torn = read_records(str(out / "manifest.jsonl"))
    assert torn == 0
    return records


def _status_per_take(records):
    """take -> list of statuses, in the manifest's order."""
    seen = {}
    for r in records:
        seen.setdefault(r["take"], []).append(r["status"])
    return seen


def _assert_each_once(out, takes_root):
    per_take = _status_per_take(_manifest(out))
    expected = {f"{a}/{t}.c3d" for a in ACTORS for t in TAKES}
    assert set(per_take) == expected
    for take, statuses in per_take.items():
        assert statuses == (["failed"] if take == CORRUPT else ["done"]), take
    for take in expected - {CORRUPT}:
        assert all((out / f"{take}{suffix}").exists() for suffix in ("", ".report.json", ".qa.html"))
        fc.read(out / take)  # complete
    assert not list(out.rglob(".*.tmp-*"))


def _undated(page: bytes) -> bytes:
    """A QA page without the minute it was made at."""
    return re.sub(rb"made \d{4}-\d\d-\d\d \d\d:\d\d UTC", b"made", page)


def _alone(path, tmp):
    """The take cleaned by itself, as `facecap clean` does: its file's bytes and report."""
    result = fc.clean(fc.read(path))
    target = tmp / ("alone-" + path.parent.name + "-" + path.name)
    fc.write(result.take, target)
    return target.read_bytes(), to_dict(result.report)


class _Hook(distributed.WorkerPlugin):
    """Test only: on the workers, the clean of one take (by its path in the
    output tree) first calls `action`, to slow it down or to kill its
    worker. A plugin is installed again on a worker that restarts."""

    def __init__(self, take, action):
        self.take, self.action = take, action

    def setup(self, worker):
        from facecap_pcl.batch import jobs

        self.original = jobs._clean_and_write
        take, action, original = self.take, self.action, self.original

        def hooked(job):
            if job.take == take:
                action()
            return original(job)

        jobs._clean_and_write = hooked

    def teardown(self, worker):
        from facecap_pcl.batch import jobs

        jobs._clean_and_write = self.original


def test_batch_is_byte_identical_to_cleaning_alone_reports_the_corrupt_take_and_skips_on_rerun(
    takes, cluster, tmp_path
):
    c, _ = cluster
    out = tmp_path / "out"
    result = fc.batch([str(takes)], str(out), scheduler=c.scheduler_address)
    assert result.failed == [CORRUPT]
    assert len(result.done) == 7 and not result.skipped
    (failed,) = [r for r in result.records if r["status"] == "failed"]
    assert str(takes / CORRUPT) in failed["error"] and "truncated" in failed["error"]
    assert not (out / CORRUPT).exists()
    for take in result.done:
        assert (out / take).read_bytes() == _alone(takes / take, tmp_path)[0], take
        # facecap clean of the take alone, on the one thread a batch take gets on 2 workers of 2 cores
        # (the take is the same on every thread count; the report and page list the options)
        alone = tmp_path / "alone" / take
        alone.parent.mkdir(parents=True, exist_ok=True)
        argv = ["clean", str(takes / take), "-o", str(alone), "--report", f"{alone}.json", "--html", f"{alone}.html"]
        assert cli.main(argv + ["--threads", "1", "-q"]) == 0
        assert (out / take).read_bytes() == alone.read_bytes(), take
        written = json.loads((out / f"{take}.report.json").read_text())
        expected = json.loads(Path(f"{alone}.json").read_text())
        assert written.pop("input") == str(takes / take) and written.pop("output") == str(out / take)
        assert {k: v for k, v in expected.items() if k not in ("input", "output")} == written, take
        assert _undated((out / f"{take}.qa.html").read_bytes()) == _undated(Path(f"{alone}.html").read_bytes()), take
    _assert_each_once(out, takes)
    record = next(r for r in result.records if r["take"] == "anna/Jaw.c3d")
    assert record["stats"]["frames"] == 420 and record["stats"]["markers"] == 41
    assert record["stats"]["filled"] == 61  # the one marker cut over frames 100..160

    summary = (out / "summary.md").read_text().splitlines()
    rows = [line for line in summary if line.startswith("| ") and not line.startswith(("| take", "| ---"))]
    assert len(rows) == 8 and rows[0].startswith(f"| {CORRUPT} | failed |")
    for row in rows[1:]:
        take = row.split(" | ")[0][2:]
        gaps = json.loads((out / f"{take}.report.json").read_text())["fill"].get("gaps", [])
        gaps = [g for g in gaps if g.get("expected_error") is not None]
        if gaps:  # the length-weighted mean of the filled gaps' expected errors, in the take's units
            mean = sum(g["expected_error"] * g["length"] for g in gaps) / sum(g["length"] for g in gaps)
            assert f" | {mean:.3g} cm | " in row, row
        else:
            assert " | n/a | " in row, row
    lines = (out / "summary.csv").read_text().splitlines()
    assert lines[0].startswith("take,status,duration_s,markers,filled_pct,expected_error,")
    jaw = next(line for line in lines if line.startswith("anna/Jaw.c3d,done,7.0,41,"))
    assert jaw.split(",")[4] == f"{100 * 61 / (420 * 41):.2f}"
    index = (out / "index.html").read_text()
    assert index.count('.qa.html">') == 7 and index.index(CORRUPT) < index.index("anna/Jaw.c3d")

    mtimes = {p: p.stat().st_mtime_ns for p in out.rglob("*") if p.is_file() and p.suffix != ".lock"}
    again = fc.batch([str(takes)], str(out), scheduler=c.scheduler_address)
    assert not again.done and not again.failed and len(again.skipped) == 8 and not again.records
    assert {p: p.stat().st_mtime_ns for p in mtimes} == mtimes  # nothing rewritten, the manifest neither
    forced = fc.batch([str(takes / "anna" / "Jaw.c3d")], str(out), scheduler=c.scheduler_address, force=True)
    assert forced.done == ["Jaw.c3d"]
    rows = [line for line in (out / "summary.md").read_text().splitlines() if line.startswith("| ")]
    assert len(rows) == 2 + 9  # the 8 takes of the first run and the one of this run


def test_changed_options_redo_the_takes(takes, cluster, tmp_path):
    c, _ = cluster
    out = tmp_path / "out"
    first = fc.batch([str(takes / "anna")], str(out), scheduler=c.scheduler_address)
    assert len(first.done) == 4
    second = fc.batch([str(takes / "anna")], str(out), {"max-gap": 0.5}, scheduler=c.scheduler_address)
    assert len(second.done) == 4 and not second.skipped
    third = fc.batch([str(takes / "anna")], str(out), {"max-gap": 0.5, "threads": 1}, scheduler=c.scheduler_address)
    assert len(third.skipped) == 4  # the thread count does not change a result


def test_a_worker_killed_mid_take_loses_nothing_and_duplicates_nothing(takes, cluster, tmp_path):
    c, client = cluster
    out = tmp_path / "out"
    started = tmp_path / "slow-take-started"

    def slow_first_time():
        if not started.exists():
            started.write_text(str(os.getpid()))
            time.sleep(120)

    client.register_plugin(_Hook(SLOW, slow_first_time), name="slow")
    try:
        box = {}
        runner = threading.Thread(
            target=lambda: box.update(r=fc.batch([str(takes)], str(out), scheduler=c.scheduler_address))
        )
        runner.start()
        deadline = time.time() + 60
        while not started.exists() and time.time() < deadline:
            time.sleep(0.05)
        assert started.exists()
        time.sleep(0.2)
        os.kill(int(started.read_text()), signal.SIGKILL)  # the worker process running the slow take
        runner.join(120)
        assert not runner.is_alive()
    finally:
        client.unregister_worker_plugin("slow")
    assert SLOW in box["r"].done and box["r"].failed == [CORRUPT]
    _assert_each_once(out, takes)


def test_a_take_that_kills_its_worker_every_time_is_failed_and_the_batch_finishes(takes, cluster, tmp_path):
    c, client = cluster
    out = tmp_path / "out"
    client.register_plugin(_Hook("Jaw.c3d", lambda: os.kill(os.getpid(), signal.SIGKILL)), name="kill")
    try:
        result = fc.batch([str(takes / "anna")], str(out), scheduler=c.scheduler_address)
    finally:
        client.unregister_worker_plugin("kill")
    assert result.failed == ["Jaw.c3d"] and len(result.done) == 3
    (record,) = [r for r in result.records if r["status"] == "failed"]
    assert "worker process died" in record["error"]


@pytest.mark.parametrize("stop", [signal.SIGKILL, signal.SIGINT], ids=["killed", "ctrl-c"])
def test_an_interrupted_client_is_finished_by_the_next_run(takes, cluster, tmp_path, stop):
    c, client = cluster
    out = tmp_path / "out"
    release = tmp_path / "release"

    def hold():  # keeps the client's run from finishing before it is stopped
        while not release.exists():
            time.sleep(0.05)

    client.register_plugin(_Hook(SLOW, hold), name="hold")
    try:
        command = [sys.executable, "-m", "facecap_pcl.cli", "batch", str(takes), "-o", str(out)]
        proc = subprocess.Popen(command + ["--scheduler", c.scheduler_address, "-q"], stderr=subprocess.PIPE, text=True)
        deadline = time.time() + 60
        while not read_records(str(out / "manifest.jsonl"))[0]:  # (a line being appended may be seen torn)
            assert time.time() < deadline and proc.poll() is None
            time.sleep(0.05)
        proc.send_signal(stop)
        _, stderr = proc.communicate(timeout=60)
        release.write_text("")
    finally:
        client.unregister_worker_plugin("hold")
    if stop == signal.SIGINT:
        assert proc.returncode == 130 and "interrupted" in stderr, stderr
    first = _manifest(out)
    assert 1 <= len(first) < 8
    result = fc.batch([str(takes)], str(out), scheduler=c.scheduler_address)
    assert len(result.skipped) == len(first) and len(result.done) + len(result.failed) == 8 - len(first)
    _assert_each_once(out, takes)


def test_the_command_line_exit_code_counts_the_failed_takes(takes, tmp_path):
    out = tmp_path / "out"
    run = subprocess.run(
        [sys.executable, "-m", "facecap_pcl.cli", "batch", str(takes / "bob"), "-o", str(out), "--workers", "2"],
        capture_output=True,
        text=True,
    )
    assert run.returncode == 1, run.stderr
    assert "failed: Nose.c3d" in run.stderr and "3 takes cleaned, 1 failed" in run.stdout
    bad = tmp_path / "bad.toml"
    bad.write_text('[options]\nmax-gap = "long"\n')
    run = subprocess.run(
        [sys.executable, "-m", "facecap_pcl.cli", "batch", str(takes), "-o", str(out), "--config", str(bad)],
        capture_output=True,
        text=True,
    )
    assert run.returncode == 101 and "bad.toml' [options]: max-gap = 'long'" in run.stderr
    for wrong in (["--max-gap", "-1"], ["--no-such-flag"], []):
        run = subprocess.run(
            [
                sys.executable,
                "-m",
                "facecap_pcl.cli",
                "batch",
                *([str(takes)] if wrong else []),
                "-o",
                str(out),
                *wrong,
            ],
            capture_output=True,
            text=True,
        )
        assert run.returncode == 101, (wrong, run.stderr)


def test_summary_puts_failed_takes_first_then_the_largest_expected_error():
    def record(take, status, error=None, share=0.01):
        stats = {"duration_s": 7.0, "markers": 41, "share_filled": share, "units": "mm", "warnings": 0}
        stats.update(joins=0, spikes=0, expected_error=error)
        return {"take": take, "status": status, "stats": stats if status == "done" else None, "error": ""}

    rows = summary.rows_of(
        [record("a", "done", None, 0.5), record("b", "done", 0.4), record("c", "failed"), record("d", "done", 1.2)]
    )
    assert [r["take"] for r in rows] == ["c", "d", "b", "a"]
    text = summary.markdown(rows)
    assert "| d | done | 7.0 | 41 | 1.00 | 1.2 mm |" in text and "| a | done | 7.0 | 41 | 50.00 | n/a |" in text
    gaps = [{"length": 10, "expected_error": 1.0}, {"length": 30, "expected_error": 2.0}, {"length": 5}]
    assert jobs._expected_error({"gaps": gaps}) == pytest.approx(1.75)
    assert jobs._expected_error({"gaps": [{"length": 5, "expected_error": None}]}) is None


def test_only_old_temporaries_are_removed(tmp_path):
    from facecap_pcl.batch.runner import STALE_TEMPORARY_AGE_S, remove_stale_temporaries

    old, fresh = tmp_path / "a" / ".Jaw.c3d.tmp-1-x", tmp_path / ".Nose.c3d.tmp-2-y"
    old.parent.mkdir()
    for path in (old, fresh):
        path.write_bytes(b"half a take")
    os.utime(old, (time.time() - STALE_TEMPORARY_AGE_S - 60,) * 2)
    assert remove_stale_temporaries(tmp_path) == 1 and not old.exists() and fresh.exists()


def test_manifest_skips_a_torn_last_line_and_appends_after_it(tmp_path):
    path = tmp_path / "manifest.jsonl"
    with ManifestWriter(str(path)) as w:
        w.append({"take": "a.c3d", "status": "done"})
    with open(path, "ab") as fh:
        fh.write(b'{"take": "b.c3d", "sta')  # a crash mid-append
    assert read_records(str(path)) == ([{"take": "a.c3d", "status": "done"}], 1)
    with ManifestWriter(str(path)) as w:
        w.append({"take": "c.c3d", "status": "failed"})
    records, torn = read_records(str(path))
    assert [r["take"] for r in records] == ["a.c3d", "c.c3d"] and torn == 1


def test_inputs_mirror_their_folders_and_globs_and_skip_the_output_folder(takes, tmp_path):
    out = takes / "out"
    out.mkdir()
    try:
        fc.write(fc.read(takes / "anna" / "Jaw.c3d"), out / "Jaw.c3d")
        found = find_takes([str(takes)], out)
        assert [t.rel.as_posix() for t in found] == sorted(f"{a}/{t}.c3d" for a in ACTORS for t in TAKES)
        glob = find_takes([str(takes / "*" / "J*.c3d")], out)
        assert [t.rel.as_posix() for t in glob] == ["anna/Jaw.c3d", "bob/Jaw.c3d"]
    finally:
        (out / "Jaw.c3d").unlink()
        out.rmdir()
    with pytest.raises(ValueError, match="would both be written to 'Jaw.c3d'"):
        find_takes([str(takes / "anna" / "Jaw.c3d"), str(takes / "bob" / "Jaw.c3d")], tmp_path)
    with pytest.raises(FileNotFoundError, match="matches no take file"):
        find_takes([str(takes / "*.trc")], tmp_path)


def test_config_overrides_by_pattern_and_names_the_bad_key(tmp_path):
    cfg = tmp_path / "batch.toml"
    cfg.write_text(
        '[options]\nfast = true\nmax-gap = 0.5\n\n[[override]]\npattern = "bob/*"\nmax-gap = 1.0\nneutral = "n.c3d"\n'
    )
    config = load_config(str(cfg))
    from pathlib import PurePosixPath

    anna = config.for_take(PurePosixPath("anna/Jaw.c3d"), {})
    bob = config.for_take(PurePosixPath("bob/Jaw.c3d"), {"max_gap": 2.0, "fast": False})
    assert anna.fast and anna.max_gap == 0.5 and anna.neutral is None
    assert not bob.fast and bob.max_gap == 1.0 and bob.neutral == str(tmp_path / "n.c3d")
    cfg.write_text("[options]\nmax_gaps = 1\n")
    with pytest.raises(ValueError, match=r"\[options\]: unknown option 'max_gaps'"):
        load_config(str(cfg))
    cfg.write_text('[options]\nfill-method = "magic"\n')
    with pytest.raises(ValueError, match="fill-method = 'magic': expected one of"):
        load_config(str(cfg))
    assert np.isfinite(anna.max_gap)


def test_a_neutral_take_given_once_in_the_config_applies_to_the_takes_it_matches(takes, cluster, tmp_path, data_dir):
    c, _ = cluster
    neutral = tmp_path / "neutral" / "bob_neutral.c3d"
    neutral.parent.mkdir()
    fc.write(fc.read(data_dir / "animface" / "CheeksMoCap.csv")[:120], neutral)
    cfg = tmp_path / "batch.toml"
    cfg.write_text('[[override]]\npattern = "bob/*"\nneutral = "neutral/bob_neutral.c3d"\n')
    out = tmp_path / "out"

    def run():
        return fc.batch([str(takes)], str(out), config=str(cfg), scheduler=c.scheduler_address)

    assert len(run().done) == 7
    assert (out / "anna" / "Jaw.c3d").read_bytes() == _alone(takes / "anna" / "Jaw.c3d", tmp_path)[0]
    with_neutral = fc.clean(fc.read(takes / "bob" / "Eyebrows.c3d"), neutral=fc.read(neutral))
    fc.write(with_neutral.take, tmp_path / "expected.c3d")
    assert (out / "bob" / "Eyebrows.c3d").read_bytes() == (tmp_path / "expected.c3d").read_bytes()
    assert (out / "bob" / "Eyebrows.c3d").read_bytes() != _alone(takes / "bob" / "Eyebrows.c3d", tmp_path)[0]
    neutral.write_bytes(neutral.read_bytes())  # rewritten, same content: nothing to redo
    assert len(run().skipped) == 8
    fc.write(fc.read(data_dir / "animface" / "CheeksMoCap.csv")[120:240], neutral)  # a new neutral: bob's redone
    again = run()
    assert sorted(again.done) == ["bob/Cheeks.c3d", "bob/Eyebrows.c3d", "bob/Jaw.c3d"]
    assert again.failed == [CORRUPT]  # its options changed too, so it is tried again


def test_a_marker_mesh_given_on_the_command_line_applies_to_every_take(takes, cluster, tmp_path):
    c, _ = cluster
    mesh = tmp_path / "anna_mesh.txt"
    fc.clean(fc.read(takes / "anna" / "Jaw.c3d")).mesh.save(str(mesh))
    out = tmp_path / "out"
    command = [sys.executable, "-m", "facecap_pcl.cli", "batch", str(takes / "anna"), "-o", str(out)]
    run = subprocess.run(command + ["--mesh", str(mesh), "--scheduler", c.scheduler_address], capture_output=True)
    assert run.returncode == 0, run.stderr
    for name in ("Jaw.c3d", "Nose.c3d"):
        take = fc.read(takes / "anna" / name)
        expected = fc.clean(take, fc.MarkerMesh.load(str(mesh), take, None))
        fc.write(expected.take, tmp_path / name)
        assert (out / name).read_bytes() == (tmp_path / name).read_bytes(), name
    assert (out / "Nose.c3d").read_bytes() != _alone(takes / "anna" / "Nose.c3d", tmp_path)[0]  # the mesh mattered


def test_one_batch_at_a_time_writes_into_an_output_folder_and_a_foreign_folder_is_refused(takes, tmp_path):
    from facecap_pcl.batch.runner import output_lock

    out = tmp_path / "out"
    out.mkdir()
    with output_lock(out):
        with pytest.raises(fc.IoError, match="another facecap batch is writing into"):
            fc.batch([str(takes / "anna")], str(out))
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("mine")
    with pytest.raises(fc.IoError, match="not made by facecap batch"):
        fc.batch([str(takes / "anna")], str(foreign))
    assert (foreign / "notes.txt").read_text() == "mine"
