# SPDX-License-Identifier: MIT
"""OnlineCleaner: latency, rigid motion untouched, labeling, fills, and how
close it comes to the offline clean."""

import os

import numpy as np
import pytest

import facecap_pcl as fc

DATA = os.path.join(os.path.dirname(__file__), "..", "..", "data", "animface")


@pytest.fixture(scope="module")
def jaw_mm():
    return fc.read(os.path.join(DATA, "JawMoCap.csv")).to_units("mm")


def run(oc, positions, unlabeled=None):
    out, flags = [], []
    for f in range(len(positions)):
        u = None if unlabeled is None else unlabeled[f]
        r = oc.push(positions[f], u)
        if r is not None:
            out.append(r)
            flags.append(list(oc.last.flags))
    for r in oc.flush():
        out.append(r)
        flags.append(list(oc.last.flags))
    return np.array(out), np.array(flags, dtype=np.uint8)


def rotation(angle):
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def test_latency_is_the_lookahead(jaw_mm):
    oc = fc.OnlineCleaner(jaw_mm, fc.OnlineOptions(lookahead=4, history=3))
    results = [oc.push(jaw_mm.positions[f]) for f in range(10)]
    assert all(r is None for r in results[:4]) and all(r is not None for r in results[4:])
    assert oc.last.index == 5
    rest = oc.flush()
    assert len(rest) == 4 and oc.last.index == 9
    with pytest.raises(ValueError, match="frame has 3 markers"):
        oc.push(np.zeros((3, 3)))


def test_rigid_head_motion_passes_unfiltered(jaw_mm):
    ref = jaw_mm.positions[0]
    c = ref.mean(axis=0)
    frames = np.stack([(ref - c) @ rotation(0.02 * f).T + c + [0.5 * f, 0, 0] for f in range(120)])
    oc = fc.OnlineCleaner(jaw_mm, fc.OnlineOptions(lookahead=6, history=6))
    out, flags = run(oc, frames)
    assert out.shape == frames.shape
    np.testing.assert_allclose(out, frames, atol=1e-6)
    assert np.all(flags & fc.CAPTURED) and np.all(flags & fc.FILTERED)


def test_unlabeled_points_are_labeled_and_gaps_filled(jaw_mm):
    pos = jaw_mm.positions[:300].copy()
    k = jaw_mm.marker_index("Mouth_Lend")
    j = jaw_mm.marker_index("Chin_L2")
    truth = pos.copy()
    pos[100:200, k] = np.nan  # comes back as unlabeled points
    pos[150:220, j] = np.nan  # stays missing: filled
    unlabeled = [None] * len(pos)
    for f in range(100, 200):
        ghost = truth[f, k] + [200.0, 0, 0]  # far from everything
        unlabeled[f] = np.stack([ghost, truth[f, k]])
    oc = fc.OnlineCleaner(jaw_mm, fc.OnlineOptions(lookahead=3, history=3, denoise=False))
    out, flags = run(oc, pos, unlabeled)
    assert np.all(flags[100:200, k] == fc.LABELED)
    np.testing.assert_allclose(out[100:200, k], truth[100:200, k], atol=1e-9)
    assert np.all(flags[150:220, j] == fc.FILLED)
    err = np.linalg.norm(out[150:220, j] - truth[150:220, j], axis=1)
    assert err.max() < 5.0  # mm, over a 70-frame gap
    assert np.isfinite(out).all()


def test_close_to_the_offline_clean_on_real_data(jaw_mm):
    rng = np.random.default_rng(3)
    gapped = fc.simulate.cut_gaps(jaw_mm, ["Chin_L2", "Mouth_Up"], 300, 420)
    noisy, _ = fc.simulate.add_noise(gapped, rng, sigma_mm=1.0, spike_fraction=0.0)
    # The offline clean at the mean window's fixed cutoff, a fixed filter as
    # the online one is; the default chooses its cutoff from the take's noise.
    fixed = fc.CleanOptions()
    fixed.denoise_options = fc.DenoiseOptions(cutoff_choice=fc.CutoffChoice.MEAN_WINDOW)
    offline = fc.clean(noisy, options=fixed).take.positions
    chosen = fc.clean(noisy).take.positions
    out, _ = run(fc.OnlineCleaner(jaw_mm, fc.OnlineOptions(lookahead=12, history=12)), noisy.positions)
    truth = jaw_mm.positions

    def rms(a):
        return float(np.sqrt(np.nanmean(np.sum((a - truth) ** 2, axis=2))))

    raw = rms(noisy.positions)
    # Stated tolerance: with 12 frames of look-ahead the online error is
    # within 0.1 mm RMS of the fixed offline one's (measured: 0.83 vs 0.76 mm;
    # raw 1.73 mm; the default offline clean 0.65 mm); fully causal, it still
    # removes a good part of the noise.
    assert rms(out) < rms(offline) + 0.1, (rms(out), rms(offline), raw)
    assert rms(chosen) < rms(offline)
    causal, _ = run(fc.OnlineCleaner(jaw_mm, fc.OnlineOptions(lookahead=0, history=6)), noisy.positions)
    assert rms(causal) < 0.75 * raw
