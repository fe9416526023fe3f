# SPDX-License-Identifier: MIT
"""Property tests (hypothesis) and hostile input.

Properties, on 300 frames (5 s) of the real AnimFace Nose take, damaged the
way `facecap demo` damages it (occlusions that come back as unlabeled
fragments, ghosts, 1 mm noise, 10 mm spikes):

- rigid invariance of local coordinates and of the whole clean;
- idempotence: cleaning a clean take changes it by less than the noise;
- marker order: permuting the markers permutes the result;
- hostile values (NaN, Inf, huge coordinates), degenerate takes (no frame,
  one frame, one marker, a frame with every marker missing), duplicate and
  unknown marker names: a defined result or a clear error, never a crash;
- bounded blow-up: a file that claims far more data than it holds is
  refused before the reader allocates for the claim.

Tolerances are stated where they are used. docs/reliability.md
lists the properties, the example counts and the findings.
"""

import os
import re
import struct
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

import facecap_pcl as fc

FRAMES = 300  # 5 s at 60 Hz: a clean takes ~0.3 s
NOISE_MM = 1.0  # sigma per coordinate of simulate.add_noise
# Example counts: FEW where every example cleans a real take (twice, often),
# CHEAP for local coordinates, MANY for errors raised before any work; the
# whole file then runs in under a minute. No example database is kept.
# derandomize: CI runs the same examples every time, so a failure reproduces.
_FAST = dict(deadline=None, database=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
FEW = settings(max_examples=8, **_FAST)
CHEAP = settings(max_examples=30, **_FAST)
MANY = settings(max_examples=40, **_FAST)


# --- fixtures and helpers ---------------------------------------------------------------


@pytest.fixture(scope="module")
def nose_start(nose):
    """The first FRAMES frames of the Nose take (conftest's `nose`)."""
    return fc.Take(nose.positions[:FRAMES].copy(), list(nose.names), nose.rate, "mm")


@pytest.fixture(scope="module")
def mesh(nose_start):
    return fc.MarkerMesh.from_take(nose_start)


def damage(take, mesh, seed):
    rng = np.random.default_rng(seed)
    frag = fc.simulate.fragment(take, rng, gaps_per_minute=12, mesh=mesh)
    noisy, _ = fc.simulate.add_noise(frag.take, rng, sigma_mm=NOISE_MM)
    return noisy


@pytest.fixture(scope="module")
def damaged(nose_start, mesh):
    return damage(nose_start, mesh, 5)


@pytest.fixture(scope="module")
def cleaned(damaged, mesh):
    return fc.clean(damaged, mesh)


@pytest.fixture(scope="module")
def cleaned_own_mesh(damaged):
    """The default clean: the mesh from the damaged take's first complete frame."""
    return fc.clean(damaged)


def moved(take, rot, shift):
    """The take (labeled and unlabeled points) under x -> rot x + shift."""
    return fc.Take(
        take.positions @ rot.T + shift,
        list(take.names),
        take.rate,
        take.units,
        take.unlabeled @ rot.T + shift,
        list(take.unlabeled_names),
        take.first_frame,
    )


def permuted(take, perm):
    return fc.Take(
        take.positions[:, perm].copy(),
        [take.names[i] for i in perm],
        take.rate,
        take.units,
        take.unlabeled.copy(),
        list(take.unlabeled_names),
        take.first_frame,
    )


def assignments(result):
    return sorted((a.fragment, a.marker, a.samples) for a in result.report.label.assignments)


def spikes(result):
    return sorted((s.marker, s.frame) for s in result.report.denoise.spikes)


def triangles_by_name(m):
    return {frozenset(m.names[i] for i in t) for t in m.triangles}


rotations = (
    st.tuples(*[st.floats(-1.0, 1.0)] * 4)
    .filter(lambda q: np.linalg.norm(q) > 0.1)
    .map(lambda q: Rotation.from_quat(np.array(q) / np.linalg.norm(q)).as_matrix())
)
# Up to 10 m from the origin, in mm: a large capture volume.
shifts = st.tuples(*[st.floats(-1e4, 1e4)] * 3).map(np.array)


def run_python(code, timeout=120):
    """Run code in a fresh interpreter: a crash (segfault, abort) is a failed
    test here, not a dead test run."""
    return subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True, timeout=timeout
    )


# --- rigid invariance ---------------------------------------------------------------------------
# Tolerance: coordinates here reach |shift| + face size ~ 1e4 mm, whose double
# rounding is ~2e-12 mm; a local frame fitted to a ~35 mm neighbourhood turns
# that into ~1e-9 mm of rotation error (measured worst: 1.5e-8 mm over 20
# random motions). 1e-6 mm leaves that headroom and is still a millionth of
# the 1 mm noise: a frame that leaned on a global axis would miss it by mm.


@CHEAP
@given(rot=rotations, shift=shifts, seed=st.integers(0, 2**32 - 1), method=st.sampled_from(["fit", "lipman"]))
def test_local_coordinates_are_invariant_to_rigid_motion_per_frame(nose_start, mesh, rot, shift, seed, method):
    rng = np.random.default_rng(seed)
    turn = Rotation.from_rotvec(np.cumsum(rng.normal(0, 0.02, (FRAMES, 3)), axis=0)).as_matrix() @ rot
    drift = shift + np.cumsum(rng.normal(0, 2.0, (FRAMES, 3)), axis=0)
    motion = fc.Take(
        np.einsum("fij,fmj->fmi", turn, nose_start.positions) + drift[:, None, :],
        list(nose_start.names),
        nose_start.rate,
        "mm",
    )
    a, edges = fc.local_coordinates(nose_start, mesh, method)
    b, edges_b = fc.local_coordinates(motion, mesh, method)
    assert edges == edges_b and np.isfinite(a).all()
    assert np.abs(a - b).max() < 1e-6


@FEW
@given(rot=rotations, shift=shifts)
def test_clean_commutes_with_rigid_motion_given_its_mesh(damaged, mesh, cleaned, rot, shift):
    """Label, fill and denoise a rigidly moved take with the same marker mesh:
    the same decisions (fragments joined, spikes, flags) and the same
    positions, moved. Tolerance 1e-5 mm (measured worst 2.4e-9 mm): a tenth
    of a micrometre, while a stage working in global axes would be off by mm."""
    r = fc.clean(moved(damaged, rot, shift), mesh)
    assert assignments(r) == assignments(cleaned) and spikes(r) == spikes(cleaned)
    np.testing.assert_array_equal(r.take.flags, cleaned.take.flags)
    np.testing.assert_array_equal(np.isnan(r.take.positions), np.isnan(cleaned.take.positions))
    assert np.nanmax(np.abs(r.take.positions - (cleaned.take.positions @ rot.T + shift))) < 1e-5


@FEW
@given(rot=rotations, shift=shifts)
def test_clean_without_spike_rejection_commutes_with_rigid_motion_of_the_capture(damaged, rot, shift):
    """The default clean builds its mesh from the take itself. Without spike
    rejection it commutes with a rigid motion of the whole capture (which
    pins the failure below on the spike test)."""
    opts = fc.CleanOptions()
    do = opts.denoise_options
    do.reject_spikes = False
    opts.denoise_options = do
    a = fc.clean(damaged, options=opts)
    b = fc.clean(moved(damaged, rot, shift), options=opts)
    assert triangles_by_name(a.mesh) == triangles_by_name(b.mesh)
    assert assignments(a) == assignments(b)
    assert np.nanmax(np.abs(b.take.positions - (a.take.positions @ rot.T + shift))) < 1e-5


@pytest.mark.parametrize("k", [0, 1])
def test_clean_commutes_with_rigid_motion_of_the_capture(damaged, k):
    rot, shift = Rotation.random(random_state=k).as_matrix(), np.array([2500.0, -800.0, 1200.0]) * (k + 1)
    a = fc.clean(damaged)
    b = fc.clean(moved(damaged, rot, shift))
    assert spikes(a) == spikes(b)
    assert np.nanmax(np.abs(b.take.positions - (a.take.positions @ rot.T + shift))) < 1e-5


# --- idempotence ------------------------------------------------------------------------------------


@FEW
@given(seed=st.integers(0, 2**32 - 1))
def test_cleaning_a_clean_take_changes_it_by_less_than_the_noise(nose_start, mesh, seed):
    """The damage has 1 mm noise per coordinate (1.73 mm RMS in 3-D). A
    second clean of the clean take finds nothing to label or fill and moves
    the samples by less than that noise level: 3-D RMS < 1 mm (measured 0.20
    to 0.35 mm on 30 damaged takes, 0.6 to 0.8 mm on the two worst takes
    hypothesis found, whose first clean had left fills 30 to 100 mm off).
    Not 0: a low-pass filter applied twice attenuates its transition band
    twice, and the spike test finds new "spikes" next to poor fills, so
    single samples can still move by 5 to 17 mm (see the notes)."""
    first = fc.clean(damage(nose_start, mesh, seed), mesh)
    again = fc.clean(first.take, mesh)
    # Nothing is labeled or filled but what the first clean left missing: its
    # edge gaps beyond max_edge_gap_s, and the spikes it took out and could not
    # refill (a run of them on a poor fill, seed 598).
    left = int(np.isnan(first.take.positions).any(axis=2).sum())
    assert again.report.label.labeled_samples + again.report.fill.filled <= left
    change = np.linalg.norm(again.take.positions - first.take.positions, axis=2)
    assert np.sqrt(np.nanmean(change**2)) < NOISE_MM
    # A sample may go missing only as a spike the denoiser could not refill, and says so.
    lost = np.isfinite(first.take.positions).all(axis=2) & np.isnan(again.take.positions).any(axis=2)
    unrefilled = {(s.frame, s.marker) for s in again.report.denoise.spikes if not s.refilled}
    assert {(f, nose_start.names[m]) for f, m in zip(*np.nonzero(lost))} == unrefilled


@FEW
@given(seed=st.integers(0, 2**32 - 1))
def test_clean_loses_no_sample_without_saying_so(nose_start, mesh, seed):
    """Every sample present after labeling and filling is present after the
    clean, unless the denoiser judged it a spike and had no estimate to put
    in its place (reported, refilled=False; 3 of 30 damaged takes here)."""
    dam = damage(nose_start, mesh, seed)
    before = fc.clean(dam, mesh, fc.CleanOptions(denoise=False)).take
    r = fc.clean(dam, mesh)
    lost = np.isfinite(before.positions).all(axis=2) & np.isnan(r.take.positions).any(axis=2)
    unrefilled = {(s.frame, s.marker) for s in r.report.denoise.spikes if not s.refilled}
    assert {(f, nose_start.names[m]) for f, m in zip(*np.nonzero(lost))} == unrefilled
    assert r.report.missing_after == np.isnan(r.take.positions).any(axis=2).sum()


def test_cleaning_undamaged_real_data_twice_barely_moves_it(nose_start, mesh):
    first = fc.clean(nose_start, mesh)
    again = fc.clean(first.take, mesh)
    change = np.linalg.norm(again.take.positions - first.take.positions, axis=2)
    assert np.isfinite(change).all() and np.sqrt(np.mean(change**2)) < 0.1 * NOISE_MM


# --- marker order -------------------------------------------------------------------------------------


@FEW
@given(perm=st.permutations(range(41)))
def test_clean_does_not_depend_on_marker_order(damaged, cleaned_own_mesh, perm):
    """Permuted columns, and the mesh built from the permuted take (as the
    default clean does): the same mesh, decisions and positions, permuted.
    Tolerance 1e-5 mm: sums taken in another order differ by ~1e-7 mm.
    Regressions: the gap fill broke ties between equally supported markers
    by column, so the result moved by up to 16 mm with the column order;
    and Qhull settled a near-cocircular quad of the reference pose by input
    order, so the mesh itself changed with the column order."""
    perm = np.array(perm)
    r = fc.clean(permuted(damaged, perm))
    assert triangles_by_name(r.mesh) == triangles_by_name(cleaned_own_mesh.mesh)
    assert assignments(r) == assignments(cleaned_own_mesh) and spikes(r) == spikes(cleaned_own_mesh)
    np.testing.assert_array_equal(r.take.flags, cleaned_own_mesh.take.flags[:, perm])
    np.testing.assert_array_equal(np.isnan(r.take.positions), np.isnan(cleaned_own_mesh.take.positions[:, perm]))
    assert np.nanmax(np.abs(r.take.positions - cleaned_own_mesh.take.positions[:, perm])) < 1e-5


@CHEAP
@given(perm=st.permutations(range(41)))
def test_local_coordinates_do_not_depend_on_marker_order(nose_start, mesh, perm):
    perm = np.array(perm)
    t = permuted(nose_start, perm)
    m = fc.MarkerMesh.from_take(t)
    a, edges_a = fc.local_coordinates(nose_start, mesh, "fit")
    b, edges_b = fc.local_coordinates(t, m, "fit")
    col_a = {(mesh.names[i], mesh.names[j]): k for k, (i, j) in enumerate(edges_a)}
    col_b = {(m.names[i], m.names[j]): k for k, (i, j) in enumerate(edges_b)}
    assert set(col_a) == set(col_b)
    keys = sorted(col_a)
    assert np.abs(a[:, [col_a[e] for e in keys]] - b[:, [col_b[e] for e in keys]]).max() < 1e-6


# --- hostile values -------------------------------------------------------------------------------------

samples = st.tuples(st.integers(0, FRAMES - 1), st.integers(0, 40))


@FEW
@given(
    hits=st.lists(
        st.tuples(samples, st.integers(0, 2), st.sampled_from([np.nan, np.inf, -np.inf])), min_size=1, max_size=40
    )
)
def test_nan_and_inf_written_into_the_take_count_as_missing(nose_start, mesh, hits):
    """NaN or +-Inf in any coordinate, written through the positions view
    (which bypasses the constructor's Inf -> NaN): the clean treats the sample
    as missing, exactly as if it were NaN, and never returns an Inf."""
    bad = nose_start.copy()
    as_nan = nose_start.copy()
    for (f, m), c, v in hits:
        bad.positions[f, m, c] = v
        as_nan.positions[f, m] = np.nan
    before = bad.positions.copy()
    r = fc.clean(bad, mesh)
    ref = fc.clean(as_nan, mesh)
    np.testing.assert_array_equal(bad.positions, before)  # the input is not touched
    out = r.take.positions
    assert not np.isinf(out).any()
    np.testing.assert_array_equal(out, ref.take.positions)
    np.testing.assert_array_equal(r.take.flags, ref.take.flags)
    for (f, m), _, _ in hits:
        assert not r.take.flags[f, m] & fc.CAPTURED


def _online(take, mesh):
    """Push the frames of `take` into an OnlineCleaner whose reference is
    the same take with its out-of-range samples set missing."""
    ref = take.copy()
    ref.positions[np.abs(ref.positions) > 1e9 / {"mm": 1.0, "cm": 10.0, "m": 1000.0}[take.units]] = np.nan
    ref.positions[~np.isfinite(ref.positions).all(axis=2)] = np.nan
    oc = fc.OnlineCleaner(ref, mesh=mesh)
    for f in range(take.num_frames):
        oc.push(take.positions[f])


STAGES = {
    "clean": lambda t, m: fc.clean(t, m),
    "label": lambda t, m: fc.label(t, m),
    "fill_gaps": lambda t, m: fc.fill_gaps(t, m),
    "denoise": lambda t, m: fc.denoise(t, m),
    "local_coordinates": lambda t, m: fc.local_coordinates(t, m),
    "marker mesh": lambda t, m: fc.MarkerMesh.from_take(t),
    "OnlineCleaner.push": _online,
}


@MANY
@given(
    where=samples,
    axis=st.integers(0, 2),
    sign=st.sampled_from([-1.0, 1.0]),
    size=st.floats(1.000001e9, 1.7e308),
    stage=st.sampled_from(sorted(STAGES)),
    units=st.sampled_from(["mm", "cm", "m"]),
)
def test_huge_coordinates_are_a_clear_error_naming_marker_and_frame(
    nose_start, mesh, where, axis, sign, size, stage, units
):
    """A coordinate beyond 1e9 mm (1000 km), in any units, is a corrupt
    sample: every stage refuses it with a ValueError naming the stage, the
    marker and the frame. Regression: 1e154 and more overflowed the squares
    in the local frames and the filter spread the overflow over the whole
    trajectory (finite garbage ~1e299 in all 300 frames of the marker, no
    error); 1e20 already moved another sample by 4 mm."""
    f, m = where
    scale = {"mm": 1.0, "cm": 10.0, "m": 1000.0}[units]
    t = nose_start.to_units(units)
    m_mesh = fc.MarkerMesh(list(mesh.names), mesh.reference / scale, mesh.triangles)
    t.positions[f, m, axis] = sign * size / scale
    name = re.escape(nose_start.names[m])
    expect = (
        rf"^OnlineCleaner\.push \(frame {f}\): marker '{name}' has coordinate"
        if stage == "OnlineCleaner.push"
        else rf"^{stage}: marker '{name}' at frame {f} has coordinate"
    )
    with pytest.raises(ValueError, match=expect + rf".* {units}, beyond the \+-\d+ {units} \(1000 km\)"):
        STAGES[stage](t, m_mesh)


def test_huge_unlabeled_point_is_an_error_not_a_crash():
    """Regression: OnlineCleaner.push with an unlabeled point at 1e300
    (float32 inf in the k-d tree) killed the process with SIGSEGV."""
    r = run_python(f"""
        import numpy as np, facecap_pcl as fc
        t = fc.read({str(os.path.join(os.path.dirname(__file__), '..', '..', 'data', 'animface', 'NoseMoCap.csv'))!r})
        oc = fc.OnlineCleaner(t)
        frame = t.positions[0].copy(); frame[3] = np.nan
        try:
            oc.push(frame, unlabeled=np.array([[1e300, 1e300, 1e300], [0.0, 0.0, 0.0]]))
        except ValueError as e:
            print("ValueError:", e)
        print(oc.push(frame) is None)  # the refused frame left the cleaner usable
    """)
    assert r.returncode == 0, r.stderr
    assert "ValueError: OnlineCleaner.push (frame 0), unlabeled: point 0 has coordinate 1e+300" in r.stdout
    assert r.stdout.strip().endswith("True")


@pytest.fixture(scope="module")
def nose_cleaned(nose_start, mesh):
    return fc.clean(nose_start, mesh)


@FEW
@given(where=samples, offset=st.floats(100.0, 1e8), direction=st.integers(0, 2))
def test_one_wild_but_legal_sample_does_bounded_damage(nose_start, mesh, nose_cleaned, where, offset, direction):
    """A single sample thrown 10 cm to 100 km off (inside the legal range) is
    caught as a spike; every sample the clean leaves out is reported as a
    spike it could not refill; and the damage stays local: every other
    sample ends up within one mean edge length (35 mm) of the clean of the
    undamaged take. (Measured on 40 random cases: up to 16.5 mm, median of
    the worst 7.4 mm, and 4 of 40 lost a good sample; see the xfail below.
    Before the range check, 1e20 moved another sample by 4 mm and 1e154 or
    more spread ~1e299 over the whole trajectory.)"""
    f, m = where
    t = nose_start.copy()
    t.positions[f, m, direction] += offset
    r = fc.clean(t, mesh)
    found = {(s.marker, s.frame): s.refilled for s in r.report.denoise.spikes}
    assert (nose_start.names[m], f) in found
    err = np.linalg.norm(r.take.positions - nose_cleaned.take.positions, axis=2)
    lost = {(nose_start.names[j], g) for g, j in zip(*np.nonzero(np.isnan(err)))}
    assert lost == {k for k, refilled in found.items() if not refilled}
    assert np.nanmax(err) < mesh.mean_edge_length


def test_one_wild_sample_costs_no_good_sample(nose_start, mesh):
    t = nose_start.copy()
    t.positions[59, nose_start.marker_index("ForeHead_M"), 1] += 100.0
    r = fc.clean(t, mesh)
    lost = np.isnan(r.take.positions).any(axis=2)
    lost[59, nose_start.marker_index("ForeHead_M")] = False  # the wild one itself may go
    assert not lost.any(), [(int(g), nose_start.names[j]) for g, j in zip(*np.nonzero(lost))]


# --- degenerate takes ----------------------------------------------------------------------------------------


def test_take_without_frames(nose_start, mesh):
    t = fc.Take(np.zeros((0, 41, 3)), list(nose_start.names), 60.0)
    r = fc.clean(t, mesh)
    assert r.take.num_frames == 0 and r.report.missing_before == r.report.missing_after == 0
    assert fc.label(t, mesh).take.num_frames == fc.fill_gaps(t, mesh).take.num_frames == 0
    assert fc.denoise(t, mesh).take.num_frames == 0
    assert fc.local_coordinates(t, mesh)[0].shape[0] == 0
    with pytest.raises(ValueError, match="the take has no frames"):
        fc.clean(t)  # no frame to build the mesh from
    assert fc.OnlineCleaner(nose_start).flush() == []


def test_take_with_one_frame_is_returned_as_it_is(nose_start):
    t = fc.Take(nose_start.positions[:1].copy(), list(nose_start.names), 60.0)
    r = fc.clean(t)
    np.testing.assert_array_equal(r.take.positions, t.positions)
    assert r.report.missing_after == 0


@pytest.mark.parametrize("markers", [0, 1, 2])
def test_fewer_than_three_markers_is_a_clear_error(nose_start, markers):
    t = fc.Take(nose_start.positions[:, :markers].copy(), list(nose_start.names[:markers]), 60.0)
    with pytest.raises(ValueError, match=f"at least 3 markers, the take has {markers}"):
        fc.clean(t)


def test_collinear_markers_are_a_clear_error():
    pos = np.zeros((5, 4, 3))
    pos[:, :, 0] = np.arange(4) * 10.0
    with pytest.raises(ValueError, match="collinear"):
        fc.clean(fc.Take(pos, ["a", "b", "c", "d"], 60.0))


@FEW
@given(frames=st.sets(st.integers(1, FRAMES - 1), min_size=1, max_size=12))
def test_frames_with_every_marker_missing_are_interpolated_or_reported(nose_start, mesh, frames):
    """A frame with every marker missing has no neighbour to estimate from: the
    fill interpolates it between the captured frames around it where its
    calibration can check that estimator (a simulated gap in the captured
    run beside it), and otherwise leaves it missing and says so; a run of
    such frames that reaches the take's end, with nothing after it to
    interpolate to, stays missing and is reported."""
    t = nose_start.copy()
    frames = sorted(frames)
    t.positions[frames] = np.nan
    r = fc.clean(t, mesh)
    out = r.take.positions
    assert not np.isinf(out).any()
    tail = set()
    for f in reversed(range(FRAMES)):
        if f not in frames:
            break
        tail.add(f)
    assert np.isnan(out[sorted(tail)]).all()
    others = np.setdiff1d(np.arange(FRAMES), frames)
    assert np.isfinite(out[others]).all()
    reported = {(g.marker, f) for g in r.report.fill.unfilled for f in range(g.first, g.first + g.length)}
    missing = {(nose_start.names[m], int(f)) for f, m in zip(*np.nonzero(np.isnan(out).any(axis=2)))}
    assert missing == reported >= {(name, f) for name in nose_start.names for f in tail}
    filled = np.isfinite(out[frames]).all(axis=2)
    assert (r.take.flags[frames][filled] & fc.FILLED).all()


def test_every_sample_missing(nose_start, mesh):
    t = nose_start.copy()
    t.positions[:] = np.nan
    r = fc.clean(t, mesh)
    assert np.isnan(r.take.positions).all() and r.report.missing_after == FRAMES * 41
    with pytest.raises(ValueError, match="needs at least 3 markers that can be placed.*never present"):
        fc.clean(t)


# --- duplicate and unknown names ------------------------------------------------------------------------------


def test_duplicate_names_in_memory_are_refused(nose_start):
    with pytest.raises(ValueError, match="duplicate marker name 'Chin'"):
        fc.Take(np.zeros((2, 2, 3)), ["Chin", "Chin"], 60.0)
    with pytest.raises(ValueError, match="duplicate marker name 'a'"):
        fc.MarkerMesh(["a", "a", "b"], np.eye(3), np.array([[0, 1, 2]]))
    with pytest.raises(ValueError, match="duplicate unlabeled name '\\*1'"):
        fc.Take(np.ones((2, 1, 3)), ["a"], 60.0, unlabeled=np.ones((2, 2, 3)), unlabeled_names=["*1", "*1"])


def test_marker_names_that_mark_fragments_are_refused():
    """Regression: a labeled marker named '*3' was accepted, and every writer
    wrote it as a fragment name, so it came back as an unlabeled fragment."""
    with pytest.raises(ValueError, match=r"marker name '\*3' starts with '\*'"):
        fc.Take(np.ones((2, 3, 3)), ["*3", "A", "B"], 60.0)


def _c3d_with_labels(path, labels):
    import ezc3d

    c = ezc3d.c3d()
    c["parameters"]["POINT"]["RATE"]["value"] = [100]
    c["parameters"]["POINT"]["LABELS"]["value"] = labels
    c["data"]["points"] = np.ones((4, len(labels), 3))
    c.write(str(path))


DUPLICATE_FILES = {
    "dup.trc": "PathFileType\t4\t(X/Y/Z)\tx.trc\nDataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\n"
    "60\t60\t1\t2\tmm\nFrame#\tTime\tA\t\t\tA\t\t\n\t\tX1\tY1\tZ1\tX2\tY2\tZ2\n\n1\t0\t1\t2\t3\t4\t5\t6\n",
    "dup.csv": "# units: mm\n# rate: 60\nframe,A_x,A_y,A_z,A_x,A_y,A_z\n0,1,2,3,4,5,6\n",
    "dup_vicon.csv": "Trajectories\n100\n,,S:A,,,S:A,,,\nFrame,Sub Frame,X,Y,Z,X,Y,Z\n,,mm,mm,mm,mm,mm,mm\n"
    "1,0,1,2,3,4,5,6\n",
}


@pytest.mark.parametrize("name", sorted(DUPLICATE_FILES))
def test_duplicate_names_in_files_are_a_format_error_naming_file_and_name(tmp_path, name):
    path = tmp_path / name
    path.write_text(DUPLICATE_FILES[name])
    with pytest.raises(fc.FormatError, match=rf"{re.escape(name)}.*duplicate marker name '(S:)?A'"):
        fc.read(path)


def test_duplicate_c3d_labels_are_renamed_with_a_warning(tmp_path):
    """C3D files from several vendors name two points the same (the c3d.org
    samples, docs/reliability.md): the later one is read as A#2."""
    _c3d_with_labels(tmp_path / "dup.c3d", ["A", "A"])
    take = fc.read(tmp_path / "dup.c3d")
    assert take.names == ["A", "A#2"]
    assert take.warnings == [
        "POINT:LABELS names several points the same; renamed 'A' (point 2) as 'A#2'",
        "no POINT:UNITS; read as mm, the C3D default",  # ezc3d writes none
    ]


def test_topology_file_with_a_repeated_triangle_is_refused(nose_start, tmp_path):
    """Regression: a repeated triangle was accepted; it counted its edges
    twice, so boundary markers passed for interior ones."""
    p = tmp_path / "mesh.txt"
    p.write_text("Chin_L2 Chin_R2 Chin\nChin Chin_L2 Chin_R2\n")
    with pytest.raises(fc.FormatError, match=r"mesh.txt:2: the triangle repeats the one on line 1"):
        fc.MarkerMesh.load(p, nose_start)
    with pytest.raises(ValueError, match=r"triangle 1 \(.*\) repeats triangle 0"):
        fc.MarkerMesh(["a", "b", "c"], np.eye(3), np.array([[0, 1, 2], [1, 2, 0]]))


def test_topology_file_cannot_be_saved_with_names_it_cannot_carry(tmp_path):
    """Regression: save() wrote 'Left Cheek b c', which load() reads as four
    names and refuses: a mesh saved could not be loaded back."""
    m = fc.MarkerMesh(["Left Cheek", "b", "c"], np.eye(3), np.array([[0, 1, 2]]))
    with pytest.raises(ValueError, match="marker name 'Left Cheek' holds a space"):
        m.save(tmp_path / "mesh.txt")
    assert not os.listdir(tmp_path)


@pytest.mark.parametrize("stage", ["clean", "label", "fill_gaps", "denoise", "local_coordinates"])
def test_mesh_naming_a_marker_the_take_lacks_is_a_clear_error(nose_start, mesh, stage):
    keep = [i for i, n in enumerate(nose_start.names) if n != "NoseTop"]
    t = fc.Take(nose_start.positions[:, keep].copy(), [nose_start.names[i] for i in keep], 60.0)
    t.positions[10:20, 0] = np.nan  # fill_gaps looks at the mesh only when there is a gap
    fn = {
        "clean": fc.clean,
        "label": fc.label,
        "fill_gaps": fc.fill_gaps,
        "denoise": fc.denoise,
        "local_coordinates": fc.local_coordinates,
    }[stage]
    with pytest.raises(ValueError, match="the mesh names marker 'NoseTop', which the take does not have"):
        fn(t, mesh)


@pytest.fixture(scope="module")
def jaw_small(data_dir):
    t = fc.read(data_dir / "animface" / "JawMoCap.csv")
    return fc.Take(t.positions[::80].copy(), list(t.names), t.rate / 80, t.units)


def test_region_file_naming_an_unknown_marker_names_file_and_line(jaw_small, tmp_path):
    """Regression: the error named the marker but not the file it came from."""
    import json

    rmap = json.loads(fc.face.regions_to_json(fc.default_regions()))
    rmap["markers"]["Nobody"] = "jaw"
    text = json.dumps(rmap, indent=1)
    (tmp_path / "regions.json").write_text(text)
    line = text[: text.index('"Nobody"')].count("\n") + 1
    with pytest.raises(fc.FormatError, match=rf"regions.json:{line}: the region map names marker 'Nobody'"):
        fc.FaceModel(fc.sample_mesh_path(), jaw_small, regions=tmp_path / "regions.json")


def test_correspondence_file_naming_an_unknown_marker_names_file_and_line(jaw_small, tmp_path):
    import json

    corr = dict(fc.default_correspondences())
    corr["Nobody"] = 5
    (tmp_path / "corr.json").write_text(json.dumps({"correspondences": corr}, indent=1))
    with pytest.raises(fc.FormatError, match=r"corr.json:\d+: the correspondence file names marker 'Nobody'"):
        fc.FaceModel(fc.sample_mesh_path(), jaw_small, correspondences=tmp_path / "corr.json")
    with pytest.raises(ValueError, match="correspondence marker 'Nobody'"):
        fc.FaceModel(fc.sample_mesh_path(), jaw_small, correspondences=corr)


# --- bounded blow-up: claims far beyond the data ---------------------------------------------------------------

_MEASURE = """
import resource, sys, facecap_pcl as fc
base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
try:
    t = fc.read(sys.argv[1])
    print("read", t.num_frames, t.num_markers, t.first_frame)
except fc.FormatError as e:
    print("FormatError", e)
print("grew_mb", (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - base) / 1024)
"""


def read_in_subprocess(path):
    """(first output line, how much the reader grew the peak RSS in MB)."""
    r = subprocess.run([sys.executable, "-c", _MEASURE, str(path)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.strip().splitlines()
    return lines[0], float(lines[-1].split()[1])


def small_c3d(path, frames=10, points=3):
    import ezc3d

    c = ezc3d.c3d()
    c["parameters"]["POINT"]["RATE"]["value"] = [100]
    c["parameters"]["POINT"]["LABELS"]["value"] = [f"M{i}" for i in range(points)]
    pts = np.ones((4, points, frames))
    pts[:3] = np.random.default_rng(0).uniform(1, 100, (3, points, frames))
    c["data"]["points"] = pts
    c.write(str(path))
    return bytearray(path.read_bytes())


def test_c3d_header_claiming_far_more_frames_and_points_than_the_file_holds(tmp_path):
    raw = small_c3d(tmp_path / "base.c3d")
    struct.pack_into("<HH", raw, 6, 1, 65535)  # frames 1..65535: the most a header can claim
    struct.pack_into("<H", raw, 2, 65535)  # and 65535 points: 68 GB of float data claimed, 2 kB held
    (tmp_path / "claim.c3d").write_bytes(raw)
    first, grew = read_in_subprocess(tmp_path / "claim.c3d")
    # Refused, or read as the data that is there (POINT:USED says 3 points).
    assert first.startswith("FormatError") or first.startswith("read 10 3"), first
    assert grew < 50


def test_c3d_frames_parameter_claiming_more_frames_is_bounded_by_the_data(tmp_path):
    """POINT:FRAMES says 32767 and the header's frame range is inverted: the
    reader refuses the file or reads the 10 frames it holds, and allocates
    for neither claim."""
    raw = small_c3d(tmp_path / "base.c3d")
    pos = raw.find(b"FRAMES")
    assert pos > 0
    nch = len("FRAMES")
    data = pos + nch + 2 + 2  # name, offset word, type byte, dims byte (a scalar)
    assert abs(struct.unpack_from("b", raw, pos - 2)[0]) == nch and raw[data - 1] == 0  # (locked: -nch)
    struct.pack_into("<h", raw, data, 32767)
    struct.pack_into("<HH", raw, 6, 100, 1)
    (tmp_path / "claim.c3d").write_bytes(raw)
    first, grew = read_in_subprocess(tmp_path / "claim.c3d")
    assert (first.startswith("FormatError") and "claim.c3d" in first) or first.startswith("read 10 3"), first
    assert grew < 50


def _trc(path, markers, rows, num_frames=None, short=False):
    names = "\t".join(f"M{i}\t\t" for i in range(markers))
    xyz = "\t".join(f"X{i + 1}\tY{i + 1}\tZ{i + 1}" for i in range(markers))
    with open(path, "w") as f:
        f.write(f"PathFileType\t4\t(X/Y/Z)\t{os.path.basename(path)}\n")
        f.write("DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\n")
        f.write(f"60\t60\t{rows if num_frames is None else num_frames}\t{markers}\tmm\n")
        f.write(f"Frame#\tTime\t{names}\n\t\t{xyz}\n\n")
        for r in range(rows):
            f.write(f"{r + 1}\t0\n" if short else f"{r + 1}\t0" + "\t1\t2\t3" * markers + "\n")


def test_trc_header_claiming_ten_million_frames(tmp_path):
    _trc(tmp_path / "claim.trc", 3, 2, num_frames=10_000_000)
    first, grew = read_in_subprocess(tmp_path / "claim.trc")
    assert first.startswith("FormatError") and "NumFrames says 10000000 but 2 data rows" in first
    assert grew < 50


def test_csv_claiming_ten_million_frames(tmp_path):
    """Neither a first frame number of 10 million nor a '# first_frame:'
    claim makes the reader allocate for the frames before it."""
    (tmp_path / "late.csv").write_text("# units: mm\n# rate: 60\nframe,A_x,A_y,A_z\n10000000,1,2,3\n10000001,1,2,3\n")
    first, grew = read_in_subprocess(tmp_path / "late.csv")
    assert first == "read 2 1 10000000" and grew < 50
    (tmp_path / "meta.csv").write_text(
        "# units: mm\n# rate: 60\n# first_frame: 99999999999999999999\nframe,A_x,A_y,A_z\n0,1,2,3\n"
    )
    first, grew = read_in_subprocess(tmp_path / "meta.csv")
    assert first.startswith("FormatError") and "first_frame" in first and grew < 50


def test_trc_with_short_rows_is_refused_before_it_allocates(tmp_path):
    """1000 markers named in the header, then 10000 rows of 'frame<TAB>time'
    (writers may drop trailing empty fields): 0.2 MB of file. The reader
    pads every short row to 3000 NaN values, so it holds 240 MB per copy
    (x1200 the file; measured peak growth ~0.5 GB; 2000 markers x 20000 rows
    of 0.4 MB grew it by 1.9 GB). A reader fix (cpp/src/io/trc.cpp) should
    refuse a file whose dense take would be far larger than the file."""
    _trc(tmp_path / "short.trc", 1000, 10000, short=True)
    size_mb = os.path.getsize(tmp_path / "short.trc") / 1e6
    first, grew = read_in_subprocess(tmp_path / "short.trc")
    assert grew < 50 + 32 * size_mb, f"{first[:120]}: peak RSS grew {grew:.0f} MB for a {size_mb:.2f} MB file"
