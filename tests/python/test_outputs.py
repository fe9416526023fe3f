# SPDX-License-Identifier: MIT
"""Outputs never lose data: writes are atomic (a killed writer leaves the
old file as it was), nothing is written onto an input, and what a writer
writes its reader reads back (round-trip property, hypothesis)."""

import os
import re
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import facecap_pcl as fc
from facecap_pcl.io import atomic_output, check_output_folder, write_text_atomic

SETTINGS = settings(max_examples=60, deadline=None, database=None, suppress_health_check=[HealthCheck.too_slow])


@pytest.fixture()
def take_file(data_dir, tmp_path):
    """A 200-frame copy of a real take, read from disk (so it has a source)."""
    t = fc.read(data_dir / "animface" / "NoseMoCap.csv")
    p = tmp_path / "in.csv"
    fc.write(fc.Take(t.positions[:200].copy(), list(t.names), t.rate, t.units), p)
    return p


def leftovers(folder, keep):
    return sorted(set(os.listdir(folder)) - set(keep))


# --- round trips ----------------------------------------------------------------------------------------------

names_st = st.lists(
    st.text("ABCXYZabcxyz019_.-", min_size=1, max_size=12).filter(lambda s: not s.startswith("*")),
    min_size=1,
    max_size=5,
    unique=True,
)


@st.composite
def takes(draw):
    names = draw(names_st)
    frames = draw(st.integers(1, 25))
    shape = (frames, len(names), 3)
    pos = draw(
        st.lists(
            st.floats(-1e4, 1e4, allow_subnormal=False), min_size=int(np.prod(shape)), max_size=int(np.prod(shape))
        )
    ).__iter__()
    pos = np.fromiter(pos, float).reshape(shape)
    gone = draw(st.lists(st.booleans(), min_size=frames * len(names), max_size=frames * len(names)))
    pos[np.array(gone).reshape(frames, len(names))] = np.nan
    fragments = draw(st.integers(0, 2))
    un = np.full((frames, fragments, 3), np.nan)
    for u in range(fragments):
        a = draw(st.integers(0, frames - 1))
        b = draw(st.integers(a + 1, frames))
        un[a:b, u] = draw(st.tuples(*[st.floats(1.0, 100.0)] * 3))
    rate = draw(st.sampled_from([50.0, 60.0, 100.0, 120.0, 240.0]) | st.floats(1.0, 1000.0))
    return fc.Take(
        pos,
        names,
        rate,
        draw(st.sampled_from(["mm", "cm", "m"])),
        un if fragments else None,
        [f"*{u + 1}" for u in range(fragments)] if fragments else None,
        draw(st.integers(0, 1000)),
    )


@SETTINGS
@given(take=takes(), suffix=st.sampled_from([".csv", ".trc", ".c3d"]))
def test_what_is_written_reads_back(tmp_path_factory, take, suffix):
    """Names, units, first frame, rate, the missing pattern and positions
    survive a write and a read: exactly in CSV and TRC (shortest round-trip
    text); in C3D as float32 (rate too), and a sample that is (0, 0, 0) in
    float32 reads back as missing, as the C3D rule documented in README says."""
    path = tmp_path_factory.mktemp("rt") / f"take{suffix}"
    fc.write(take, path)
    back = fc.read(path)
    assert (back.names, back.unlabeled_names, back.units, back.first_frame) == (
        take.names,
        take.unlabeled_names,
        take.units,
        take.first_frame,
    )
    assert back.num_frames == take.num_frames
    expect, expect_un = take.positions.copy(), take.unlabeled.copy()
    if suffix == ".c3d":
        assert back.rate == pytest.approx(take.rate, rel=1e-7)
        expect, expect_un = expect.astype(np.float32).astype(float), expect_un.astype(np.float32).astype(float)
        expect[(expect == 0).all(axis=2)] = np.nan
        expect_un[(expect_un == 0).all(axis=2)] = np.nan
    else:
        assert back.rate == take.rate
    np.testing.assert_array_equal(back.positions, expect)
    np.testing.assert_array_equal(back.unlabeled, expect_un)
    if suffix == ".csv":
        np.testing.assert_array_equal(back.flags, take.flags)


def test_cleaned_take_reads_back_with_its_flags(data_dir, tmp_path):
    t = fc.read(data_dir / "animface" / "NoseMoCap.csv")
    t = fc.Take(t.positions[:200].copy(), list(t.names), t.rate, t.units)
    t.positions[50:80, 3] = np.nan
    r = fc.clean(t)
    fc.write(r.take, tmp_path / "c.csv")
    back = fc.read(tmp_path / "c.csv")
    np.testing.assert_array_equal(back.positions, r.take.positions)
    np.testing.assert_array_equal(back.flags, r.take.flags)
    assert (back.flags[50:80, 3] & fc.FILLED).all()


# What a writer cannot carry it must refuse (with the path and the name in
# the message) rather than write a file its own reader refuses or misreads.
# The names and fragment-name cases were fixed in the readers/writers by the
# fuzzing work (7540c0f), the frameless takes and C3D label ends in 46bbdab.
UNWRITABLE = [
    ("csv", dict(names=["a,b", "B"]), "a comma in a CSV header name", False),
    ("csv", dict(names=["a\nb", "B"]), "a newline in a CSV header name", False),
    ("trc", dict(names=["a\tb", "B"]), "a tab in a TRC name", False),
    ("trc", dict(names=["a\nb", "B"]), "a newline in a TRC name", False),
    ("csv", dict(names=[" a", "B"]), "a leading space, trimmed by the CSV reader", False),
    ("trc", dict(names=["a ", "B"]), "a trailing space, trimmed by the TRC reader", False),
    ("c3d", dict(names=[" a", "B"]), "a leading space, trimmed by the C3D reader: ' a' would read back as 'a'", False),
    ("csv", dict(unlabeled=["", "*0"]), "unlabeled '' was written '*0', beside '*0'", False),
    ("trc", dict(unlabeled=["a", "*a"]), "unlabeled 'a' was written '*a', beside '*a'", False),
    ("c3d", dict(unlabeled=["*1", ""]), "unlabeled '' (column 1) was written '*1', beside '*1'", False),
    ("csv", dict(frames=0), "a take without frames: the CSV reader wants data rows", False),
    ("trc", dict(frames=0), "a take without frames: the TRC reader wants data rows", False),
    ("c3d", dict(frames=0), "a take without frames: a C3D header says at least 1 frame", False),
]


@pytest.mark.parametrize(
    "fmt,spec",
    [
        pytest.param(
            f,
            s,
            id=f"{f}: {w.split(':')[0]}",
            marks=[pytest.mark.xfail(strict=True, reason=f"cpp/src/io writer/reader: {w}")] if xfail else [],
        )
        for f, s, w, xfail in UNWRITABLE
    ],
)
def test_writer_refuses_what_its_reader_cannot_read_back(tmp_path, fmt, spec):
    names = spec.get("names", ["A", "B"])
    frames = spec.get("frames", 3)
    un_names = spec.get("unlabeled")
    un = np.ones((frames, len(un_names), 3)) if un_names else None
    t = fc.Take(
        np.arange(frames * len(names) * 3, dtype=float).reshape(frames, len(names), 3) + 1.0,
        names,
        60.0,
        unlabeled=un,
        unlabeled_names=un_names,
    )
    path = tmp_path / f"t.{fmt}"
    try:
        fc.write(t, path)
    except (ValueError, OSError) as e:  # refusing, with a message naming the problem, is fine
        assert str(path) in str(e) or any(n and n in str(e) for n in names + (un_names or []))
        assert not path.exists()
        return
    back = fc.read(path)  # else it must read back as it was (a fragment's name may gain the '*' it lacked)
    assert (back.names, back.num_frames, back.num_unlabeled) == (t.names, t.num_frames, t.num_unlabeled)
    assert all(b == a for a, b in zip(t.unlabeled_names, back.unlabeled_names) if a.startswith("*"))
    np.testing.assert_array_equal(back.positions, t.positions)
    np.testing.assert_array_equal(back.unlabeled, t.unlabeled)


# --- never onto an input ----------------------------------------------------------------------------------------


@pytest.mark.parametrize("how", ["same", "relative", "hardlink", "symlink"])
def test_write_refuses_the_file_the_take_was_read_from(take_file, how):
    t = fc.read(take_file)
    folder = take_file.parent
    target = {
        "same": take_file,
        "relative": os.path.relpath(take_file),
        "hardlink": folder / "hard.csv",
        "symlink": folder / "sym.csv",
    }[how]
    if how == "hardlink":
        os.link(take_file, target)
    if how == "symlink":
        os.symlink(take_file.name, target)
    before = take_file.read_bytes()
    with pytest.raises(OSError, match="it is the file this take was read from"):
        fc.write(t, target)
    with pytest.raises(OSError, match="it is the file this take was read from"):
        fc.write(fc.clean(t).take, target)  # a result keeps its source
    assert take_file.read_bytes() == before
    assert leftovers(folder, {"in.csv", "hard.csv", "sym.csv"}) == []


def test_writing_onto_another_symlink_replaces_the_link_not_its_target(take_file):
    other = take_file.parent / "other.csv"
    other.write_bytes(b"not mine to change")
    link = take_file.parent / "link.csv"
    os.symlink(other.name, link)
    fc.write(fc.read(take_file), link)
    assert other.read_bytes() == b"not mine to change"
    assert not link.is_symlink() and fc.read(link).num_frames == 200


@pytest.mark.parametrize(
    "args",
    [
        ["-o", "{in}"],
        ["-o", "{hard}"],
        ["-o", "{sym}"],
        ["-o", "{out}", "--report", "{in}"],
        ["-o", "{out}", "--save-mesh", "{in}"],
        ["-o", "{out}", "--report", "{out}"],
        ["-o", "{out}", "--report", "{rep}", "--save-mesh", "{rep}"],
        ["-o", "{out}", "--mesh", "{mesh}", "--save-mesh", "{mesh}"],
        ["-o", "{mesh}", "--mesh", "{mesh}"],
    ],
    ids=lambda a: " ".join(a),
)
def test_cli_clean_refuses_outputs_onto_inputs_before_any_work(take_file, args, run_cli):
    """Regression: `--report IN` (or `--save-mesh IN`) replaced the input take
    with JSON after the clean, and `-o IN` was refused only after it. Now
    the run stops before reading: nothing at all is written."""
    folder = take_file.parent
    os.link(take_file, folder / "hard.csv")
    os.symlink(take_file.name, folder / "sym.csv")
    fc.MarkerMesh.from_take(fc.read(take_file)).save(folder / "mesh.txt")
    paths = {
        k: str(folder / v)
        for k, v in dict(
            {
                "in": "in.csv",
                "hard": "hard.csv",
                "sym": "sym.csv",
                "out": "out.csv",
                "rep": "r.json",
                "mesh": "mesh.txt",
            }
        ).items()
    }
    args = [a.format(**paths) for a in args]
    before = {n: (folder / n).read_bytes() for n in ("in.csv", "mesh.txt")}
    r = run_cli("clean", paths["in"], *args)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert re.search(r"refusing to write|are the same file", r.stderr), r.stderr
    assert {n: (folder / n).read_bytes() for n in before} == before
    assert leftovers(folder, {"in.csv", "hard.csv", "sym.csv", "mesh.txt"}) == []


def test_cli_convert_refuses_a_hard_link_to_its_input(take_file, run_cli):
    os.link(take_file, take_file.parent / "hard.csv")
    before = take_file.read_bytes()
    r = run_cli("convert", take_file, take_file.parent / "hard.csv")
    assert r.returncode == 2 and "refusing to write" in r.stderr
    assert take_file.read_bytes() == before


def test_output_folder_holding_an_input_is_not_replaced(take_file, tmp_path, run_cli):
    """`--force` replaces an earlier output folder; not when the input lives
    in it (the folder is swapped out whole, so the input would go)."""
    out = tmp_path
    (out / ".facecap-evaluate").write_text("made by facecap evaluate\n")
    before = take_file.read_bytes()
    r = run_cli("evaluate", take_file, "--out", out, "--force")
    assert r.returncode == 2 and "holds the input" in r.stderr, r.stderr
    assert take_file.read_bytes() == before
    with pytest.raises(OSError, match="holds the input"):
        check_output_folder(out, True, "evaluate", inputs=[take_file])
    check_output_folder(out / "elsewhere", True, "evaluate", inputs=[take_file])  # a new folder is fine


# --- killed writers ------------------------------------------------------------------------------------------------

WRITER = """
import sys, numpy as np, facecap_pcl as fc
path, frames = sys.argv[1], int(sys.argv[2])
rng = np.random.default_rng(0)
take = fc.Take(rng.normal(0, 100, (frames, 41, 3)), [f"M{i}" for i in range(41)], 120.0)
print("ready", flush=True)
sys.stdin.readline()
fc.write(take, path)
print("done", flush=True)
"""


def _start_writer(path, frames):
    p = subprocess.Popen(
        [sys.executable, "-c", WRITER, str(path), str(frames)], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
    )
    assert p.stdout.readline().strip() == "ready"
    return p


def _temp_of(folder, name):
    return [f for f in os.listdir(folder) if f.startswith(f".{name}.tmp-")]


@pytest.mark.parametrize("suffix", [".csv", ".trc", ".c3d"])
def test_killed_writer_leaves_the_old_file_intact(tmp_path, suffix):
    """SIGKILL a writer putting a big take (20000 frames x 41 markers) over
    an existing file at 2, 5, 10, 30, 60 and 90 % of the time a whole write takes,
    and just after it. A killed write leaves the old file byte for byte; the
    only trace is its temporary, hidden and named .<name>.tmp-<pid>-<n> (no
    take suffix, so no glob for takes picks it up). A kill that lands after
    the rename finds the new file whole (seen once in CI at 90 %)."""
    frames = 20000
    full = tmp_path / f"full{suffix}"
    p = _start_writer(full, frames)
    t0 = time.perf_counter()
    p.stdin.write("go\n")
    p.stdin.flush()
    assert p.stdout.readline().strip() == "done"
    whole = time.perf_counter() - t0
    assert p.wait(timeout=120) == 0
    target = tmp_path / f"take{suffix}"
    fc.write(fc.Take(np.ones((3, 2, 3)), ["old", "take"], 60.0), target)
    old = target.read_bytes()
    killed = 0
    # Many kill points, so that enough land inside a write even on a loaded machine.
    for fraction in (0.02, 0.05, 0.1, 0.3, 0.6, 0.9, 1.5):
        p = _start_writer(target, frames)
        p.stdin.write("go\n")
        p.stdin.flush()
        time.sleep(fraction * whole)
        p.send_signal(signal.SIGKILL)
        p.wait()
        if p.returncode == -signal.SIGKILL:
            killed += 1
            now = target.read_bytes()
            if now != old:
                # Killed after the rename (while it synced the folder, or on its
                # way out): then the new file must be whole.
                assert fc.read(target).num_frames == frames, f"torn file from a writer killed at {fraction:.0%}"
                old = now
        else:  # it finished before the kill: the new file is complete
            assert p.returncode == 0 and fc.read(target).num_frames == frames
            old = target.read_bytes()
        for f in os.listdir(tmp_path):
            assert f in (full.name, target.name) or re.fullmatch(rf"\.{re.escape(target.name)}\.tmp-\d+-\d+", f), f
    stray = [f for f in os.listdir(tmp_path) if f not in (full.name, target.name)]
    assert len(stray) <= killed and all(not f.endswith(suffix) for f in stray)
    assert killed >= 3, f"only {killed} kills landed during a {whole:.2f} s write"


PY_WRITER = """
import sys, time
from facecap_pcl.io import atomic_output, atomic_folder
kind, path = sys.argv[1], sys.argv[2]
if kind == "file":
    with atomic_output(path, "w") as fh:
        for i in range(100000):
            fh.write("new line %d\\n" % i)
            if i == 50000:
                fh.flush(); print("half", flush=True); time.sleep(60)
else:
    with atomic_folder(path) as tmp:
        (tmp / "a.txt").write_text("new")
        print("half", flush=True); time.sleep(60)
"""


@pytest.mark.parametrize("kind", ["file", "folder"])
def test_killed_python_writer_leaves_the_old_output_intact(tmp_path, kind):
    """atomic_output (reports, PC2, glTF, OBJ, JSON) and atomic_folder
    (facecap demo/animate/evaluate outputs) killed half way."""
    target = tmp_path / ("out.json" if kind == "file" else "out")
    if kind == "file":
        write_text_atomic(target, "old\n")
    else:
        target.mkdir()
        (target / "a.txt").write_text("old")
    p = subprocess.Popen([sys.executable, "-c", PY_WRITER, kind, str(target)], stdout=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "half"
    p.send_signal(signal.SIGKILL)
    p.wait()
    if kind == "file":
        assert target.read_text() == "old\n"
    else:
        assert (target / "a.txt").read_text() == "old" and os.listdir(target) == ["a.txt"]
    rest = leftovers(tmp_path, {target.name})
    assert len(rest) == 1 and rest[0].startswith(f".{target.name}")  # hidden, named after its target


def test_failed_python_write_leaves_nothing(tmp_path):
    target = tmp_path / "r.json"
    write_text_atomic(target, "old\n")
    with pytest.raises(RuntimeError):
        with atomic_output(target, "w") as fh:
            fh.write("half")
            raise RuntimeError("stop")
    assert target.read_text() == "old\n" and os.listdir(tmp_path) == ["r.json"]


def test_new_files_get_ordinary_permissions(tmp_path):
    mask = os.umask(0o022)
    try:
        fc.write(fc.Take(np.ones((2, 1, 3)), ["a"], 60.0), tmp_path / "t.csv")
        write_text_atomic(tmp_path / "r.json", "{}\n")
    finally:
        os.umask(mask)
    for name in ("t.csv", "r.json"):
        assert (tmp_path / name).stat().st_mode & 0o777 == 0o644, name
