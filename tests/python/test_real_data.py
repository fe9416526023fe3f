# SPDX-License-Identifier: MIT
"""Every real take of ../shared/data/real, from every lab, through the default
clean: it runs, it says what it left out and why, and it does no harm to the
samples it was given. Also: the clean does not depend on the lab's frame."""

import glob

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import facecap_pcl as fc

from conftest import SHARED

SAMPLES = SHARED.parent / "c3d-org-samples"

# The OptiTrack exports state neither their rate nor their units (metres per
# the source's README; the rate is assumed).
READ_OPTIONS = {"optitrack_17markers_hamin7": dict(rate=120.0, units="m")}
TAKES = sorted(glob.glob(str(SHARED / "facial" / "*" / "*.csv")) + glob.glob(str(SHARED / "body" / "*.c3d")))


def _read(path):
    folder = path.split("/")[-2]
    return fc.read(path, **READ_OPTIONS.get(folder, {})).to_units("mm")


def _captured_change(take, result):
    """Per captured sample of `take`, how far the clean moved it (NaN: removed)."""
    before, after = np.asarray(take.positions), np.asarray(result.take.positions)
    captured = np.isfinite(before).all(axis=2)
    return np.linalg.norm(after - before, axis=2), captured


@pytest.mark.parametrize("path", TAKES, ids=[p.split("/")[-1] for p in TAKES])
def test_every_real_take_cleans_and_does_no_harm(shared_real, path):
    take = _read(path)
    r = fc.clean(take)
    rep = r.report
    assert rep.missing_after <= rep.missing_before
    change, captured = _captured_change(take, r)
    spikes = {(s.frame, take.marker_index(s.marker)) for s in rep.denoise.spikes}
    swapped = {
        (f, take.marker_index(name))
        for s in rep.label.swaps
        for name in (s.marker_a, s.marker_b)
        for f in range(s.first, s.last + 1)
    }
    # No captured sample moves by more than the bound, but the spikes taken out and refilled and the
    # labels of a swap undone (each reported).
    for f, m in zip(*np.nonzero(captured & (change > rep.denoise.max_correction + 1e-9))):
        assert (f, m) in spikes | swapped, f"{take.names[m]} frame {f} moved {change[f, m]:.3g} mm"
    # A captured sample goes missing only as a spike with no estimate, and is reported so.
    lost = {(int(f), int(m)) for f, m in zip(*np.nonzero(captured & np.isnan(change)))}
    assert lost == {(s.frame, take.marker_index(s.marker)) for s in rep.denoise.spikes if not s.refilled}
    # Markers the reference pose cannot place are named with the reason, and left as they were.
    never = [
        n for n, seen in zip(take.names, np.isfinite(np.asarray(take.positions)).all(axis=2).any(axis=0)) if not seen
    ]
    assert set(never) <= {m.name for m in rep.left_out}
    for m in rep.left_out:
        assert m.reason and np.array_equal(
            np.isnan(r.take.positions[:, take.marker_index(m.name)]),
            np.isnan(take.positions[:, take.marker_index(m.name)]),
        )
    body = "/body/" in path
    # A suspect is something to look at: on a face take, few samples are.
    if not body:
        assert rep.denoise.suspect_samples <= 0.002 * captured.sum(), rep.denoise.suspects[:5]
    assert any("do not look like a face" in w for w in rep.warnings) == body


def test_facemocap_trials_name_their_never_seen_markers(shared_real):
    path = sorted(glob.glob(str(SHARED / "facial" / "facemocap_static_vicon_csv" / "*.csv")))[0]
    take = _read(path)
    r = fc.clean(take, options=fc.CleanOptions(drop_unseen=True))
    left = {m.name: m.reason for m in r.report.left_out}
    assert {f"Z{k}" for k in range(1, 16)} <= set(left) and left["Z1"] == "never present"
    assert r.take.num_markers == take.num_markers - len(left) and not set(left) & set(r.take.names)


def test_gap_free_animface_takes_change_by_less_than_their_noise(data_dir):
    for name in ("Jaw", "Cheeks", "Eyebrows", "Nose"):
        take = fc.read(data_dir / "animface" / f"{name}MoCap.csv").to_units("mm")
        r = fc.clean(take)
        change, _ = _captured_change(take, r)
        assert not r.report.denoise.spikes, name
        assert np.nanmax(change) <= r.report.denoise.noise_level + 1e-12, name
        assert 0.005 < r.report.denoise.noise_level < 0.05, name  # the takes' own jitter, in mm


def test_every_c3d_org_sample_with_markers_cleans(shared_real):
    if not SAMPLES.is_dir():
        pytest.fail(f"no {SAMPLES}")
    cleaned = 0
    for path in sorted(SAMPLES.rglob("*.c3d")):
        take = fc.read(path)
        if not take.num_frames or np.isfinite(np.asarray(take.positions)).all(axis=2).sum(axis=1).max() < 4:
            continue  # a file of analog channels only: nothing to clean
        r = fc.clean(take)
        assert r.take.num_frames == take.num_frames, path
        cleaned += 1
    assert cleaned >= 40


@pytest.fixture(scope="module")
def gappy_nose(data_dir):
    take = fc.read(data_dir / "animface" / "NoseMoCap.csv").to_units("mm")
    rng = np.random.default_rng(3)
    pos = take.positions
    for _ in range(30):
        m, a, length = rng.integers(0, take.num_markers), rng.integers(1, take.num_frames - 120), rng.integers(5, 110)
        pos[a : a + length, m] = np.nan
    return take


def _moved(take, rot, shift):
    """`take` with its samples and its unlabeled fragments moved by rot, shift."""
    out = fc.Take(np.asarray(take.positions) @ rot.T + shift, list(take.names), rate=take.rate, units=take.units)
    for u, name in enumerate(take.unlabeled_names):
        first, xyz = take.fragment(u)
        out.add_fragment(name, first, np.asarray(xyz) @ rot.T + shift)
    return out


@pytest.mark.parametrize("stage", ["clean", "fill", "denoise", "label"])
def test_a_rigid_motion_of_the_whole_take_moves_the_result_the_same_way(gappy_nose, stage):
    """A Y-up and a Z-up lab get the same result: any rotation and shift of the
    whole take moves every stage's output the same way, to rounding (1e-6 mm)."""
    rot = Rotation.from_rotvec([0.7, -1.9, 0.4]).as_matrix()
    shift = np.array([1234.5, -876.0, 2500.25])
    take = gappy_nose
    if stage in ("clean", "label"):  # with unlabeled fragments and ghosts to label
        take = fc.simulate.fragment(gappy_nose, np.random.default_rng(1)).take
    here, there = _moved(take, np.eye(3), np.zeros(3)), _moved(take, rot, shift)
    run = {
        "clean": lambda t: fc.clean(t).take,
        "fill": lambda t: fc.fill_gaps(t).take,
        "denoise": lambda t: fc.denoise(t, None).take,
        "label": lambda t: fc.label(t).take,
    }[stage]
    a = np.asarray(run(here).positions) @ rot.T + shift
    b = np.asarray(run(there).positions)
    assert np.array_equal(np.isnan(a).any(axis=2), np.isnan(b).any(axis=2))
    both = np.isfinite(a) & np.isfinite(b)
    assert np.abs(a[both] - b[both]).max() < 1e-6
