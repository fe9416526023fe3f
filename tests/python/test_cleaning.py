# SPDX-License-Identifier: MIT
"""The cleaning stages from Python: mesh, local coordinates, fill, label, denoise, clean."""

import json

import numpy as np
import pytest
from scipy.signal import butter, sosfiltfilt
from scipy.spatial.transform import Rotation

import facecap_pcl as fc


@pytest.fixture(scope="module")
def nose_mesh(nose):
    return fc.MarkerMesh.from_take(nose)


def rigidly_moved(take, seed=0):
    """A copy under a random rigid motion that changes every frame."""
    rng = np.random.default_rng(seed)
    out = take.copy()
    frames = take.num_frames
    rot = Rotation.from_rotvec(np.cumsum(rng.normal(0, 0.01, (frames, 3)), axis=0))
    shift = np.cumsum(rng.normal(0, 1.0, (frames, 3)), axis=0)
    out.positions[:] = np.einsum("fij,fmj->fmi", rot.as_matrix(), take.positions) + shift[:, None, :]
    return out


def test_mesh_api_and_topology_file(nose, nose_mesh, tmp_path):
    m = nose_mesh
    assert m.num_markers == 41 and m.triangles.shape[1] == 3 and m.reference.shape == (41, 3)
    assert 30 < m.mean_edge_length < 40  # mm, on this face
    chin = nose.marker_index("Chin_L2")
    assert m.on_boundary(chin) and len(m.neighbors(chin)) >= 2
    m.save(tmp_path / "mesh.txt")
    text = (tmp_path / "mesh.txt").read_text()
    assert "Chin_L2" in text
    back = fc.MarkerMesh.load(tmp_path / "mesh.txt", nose)
    np.testing.assert_array_equal(back.triangles, m.triangles)
    (tmp_path / "bad.txt").write_text("Chin_L2 Chin_R2 Nowhere\n")
    with pytest.raises(fc.FormatError, match=r"bad.txt:1: unknown marker 'Nowhere'"):
        fc.MarkerMesh.load(tmp_path / "bad.txt", nose)


def test_mesh_without_a_complete_frame_leaves_out_what_it_cannot_place(nose):
    t = nose.copy()
    t.positions[:, 3] = np.nan  # never present
    for f in range(t.num_frames):  # and every frame lacks one more marker
        t.positions[f, 10 + f % 20] = np.nan
    mesh = fc.MarkerMesh.from_take(t)
    assert mesh.reference_frame == -1 and mesh.num_markers == 40
    assert [(m.name, m.reason) for m in mesh.left_out] == [(nose.names[3], "never present")]
    # The robust pose has the take's own shape: its edges as in a complete frame of the original.
    full = fc.MarkerMesh.from_take(nose)
    ref = {n: p for n, p in zip(nose.names, np.asarray(nose.positions[full.reference_frame]))}
    pose = dict(zip(mesh.names, np.asarray(mesh.reference)))
    a, b = mesh.names[0], mesh.names[1]
    assert abs(np.linalg.norm(pose[a] - pose[b]) - np.linalg.norm(ref[a] - ref[b])) < 1.0


@pytest.mark.parametrize("method", ["fit", "lipman"])
def test_local_coordinates_are_rigid_invariant_on_real_data(nose, nose_mesh, method):
    moved = rigidly_moved(nose)
    a, edges = fc.local_coordinates(nose, nose_mesh, method)
    b, _ = fc.local_coordinates(moved, nose_mesh, method)
    assert a.shape == (nose.num_frames, len(edges), 3) and np.isfinite(a).all()
    assert np.abs(a - b).max() < 1e-9


def test_predictor_estimates_a_marker_from_its_neighbors(nose, nose_mesh):
    p = fc.LocalPredictor(nose_mesh, "fit")
    frame = nose.positions[500].copy()
    i = nose.marker_index("Chin")
    truth = frame[i].copy()
    frame[i] = np.nan
    est, n = p.predict(frame, i)
    assert n == len(nose_mesh.neighbors(i))
    assert np.linalg.norm(est - truth) < 5.0  # mm
    est, n = p.predict(np.full((41, 3), np.nan), i)
    assert est is None and n == 0


def test_fill_gaps_paper_protocol_beats_prototype_and_linear(nose, nose_mesh):
    cut = fc.simulate.cut_gaps(nose, ["Chin_L2", "Chin_R2"], 200, 700)
    idx = [nose.marker_index("Chin_L2"), nose.marker_index("Chin_R2")]
    truth = nose.positions[200:701][:, idx]
    err = {}
    for method in ("local", "park2010", "linear"):
        r = fc.fill_gaps(cut, nose_mesh, fc.GapFillOptions(method=method))
        assert r.report.still_missing == 0 and r.report.filled == 2 * 501
        assert (r.take.flags[200:701][:, idx] == fc.FILLED).all()
        err[method] = np.linalg.norm(r.take.positions[200:701][:, idx] - truth, axis=2).mean()
    assert err["local"] <= 1.82  # the numpy prototype's number on this take
    assert err["local"] < err["park2010"] < err["linear"]


def test_fill_reports_samples_filled_from_filled_neighbors(nose, nose_mesh):
    chin = nose.marker_index("Chin")
    ring = [nose.names[k] for k in nose_mesh.neighbors(chin)]
    lone = fc.simulate.cut_gaps(nose, ["Chin"], 300, 359)
    r = fc.fill_gaps(lone, nose_mesh)
    assert r.report.filled == 60 and r.report.from_fills == 0
    # The whole ring gone as well: Chin rests on filled neighbors.
    chained = fc.simulate.cut_gaps(nose, ["Chin", *ring], 300, 359)
    r = fc.fill_gaps(chained, nose_mesh)
    assert r.report.still_missing == 0
    assert r.report.from_fills_per_marker[chin] == 60
    assert r.report.from_fills == sum(r.report.from_fills_per_marker) >= 60
    assert json.loads(r.report.to_json())["from_fills"] == r.report.from_fills
    # The clean's summary says so, naming the marker.
    from io import StringIO

    from facecap_pcl.cli import print_clean_summary

    out = StringIO()
    res = fc.clean(chained, nose_mesh, fc.CleanOptions(label=False, denoise=False))
    print_clean_summary(chained, res, out)
    warning = [line for line in out.getvalue().splitlines() if "warning" in line]
    assert len(warning) == 1 and "Chin (60)" in warning[0] and "--max-gap" in warning[0]
    out = StringIO()
    print_clean_summary(lone, fc.clean(lone, nose_mesh, fc.CleanOptions(label=False, denoise=False)), out)
    assert "warning" not in out.getvalue()


def test_fill_options_and_report(nose, nose_mesh):
    o = fc.GapFillOptions(method="spline", max_gap_s=0.5)
    assert "spline" in repr(o) and o.max_gap_s == 0.5
    with pytest.raises(TypeError, match="unknown option 'methd'"):
        fc.GapFillOptions(methd="local")
    cut = fc.simulate.cut_gaps(nose, ["Chin"], 100, 199)
    r = fc.fill_gaps(cut, nose_mesh, o)
    assert r.report.still_missing == 100
    (gap,) = r.report.unfilled
    assert (gap.marker, gap.first, gap.length) == ("Chin", 100, 100)
    assert "max_gap" in gap.reason
    json.loads(r.report.to_json())
    with pytest.raises(ValueError, match="unknown gap-fill method"):
        fc.fill_gaps(cut, nose_mesh, fc.GapFillOptions(method="magic"))


def test_label_recovers_real_fragments_without_wrong_merges(data_dir):
    take = fc.read(data_dir / "animface" / "EyebrowsMoCap.csv").to_units("mm")
    mesh = fc.MarkerMesh.from_take(take)
    sim = fc.simulate.fragment(take, np.random.default_rng(11), mesh=mesh)
    assert any(v is None for v in sim.truth.values()) and len(sim.truth) > 20
    r = fc.label(sim.take, mesh)
    right = sum(a.samples for a in r.report.assignments if sim.truth[a.fragment] == a.marker)
    wrong = [a for a in r.report.assignments if sim.truth[a.fragment] != a.marker]
    total = sum(n for k, n in sim.samples.items() if sim.truth[k] is not None)
    assert not wrong
    assert right / total >= 0.995
    ghosts = {k for k, v in sim.truth.items() if v is None}
    assert {j.fragment for j in r.report.rejections} >= ghosts
    assert set(r.take.unlabeled_names) == {j.fragment for j in r.report.rejections}
    assert all(j.reason for j in r.report.rejections)
    labeled = (r.take.flags & fc.LABELED) > 0
    assert labeled.sum() == r.report.labeled_samples == right


def test_incremental_labeling_ends_as_rounds_that_redo_everything(data_dir):
    """On the real Eyebrows take cut into fragments, the labeling's rounds,
    which keep what the joins cannot have changed, join, reject and write
    what rounds that search and judge everything again do (the private
    _core._label_redoing_rounds)."""
    take = fc.read(data_dir / "animface" / "EyebrowsMoCap.csv").to_units("mm")
    mesh = fc.MarkerMesh.from_take(take)
    sim = fc.simulate.fragment(take, np.random.default_rng(12), mesh=mesh)
    a, b = fc.label(sim.take, mesh), fc._core._label_redoing_rounds(sim.take, mesh)
    key = lambda j: (j.fragment, j.marker, j.first, j.last, j.mean_distance)  # noqa: E731
    assert len(a.report.assignments) > 20
    assert [key(j) for j in a.report.assignments] == [key(j) for j in b.report.assignments]
    why = lambda j: (j.fragment, j.reason, j.nearest_marker)  # noqa: E731
    assert [why(j) for j in a.report.rejections] == [why(j) for j in b.report.rejections]
    np.testing.assert_array_equal(a.take.positions, b.take.positions)
    assert a.report.rounds == b.report.rounds


def test_screened_swap_check_undoes_the_swaps_of_the_full_check(nose):
    """LabelOptions.swap_check_stride from Python: planted swaps in the real
    Nose take with 1 mm noise are undone the same with the screen (the
    default, 8) and with every frame checked (1), looking at fewer frames."""
    rng = np.random.default_rng(5)
    noisy, _ = fc.simulate.add_noise(nose, rng, spike_fraction=0.0)
    mesh = fc.MarkerMesh.from_take(nose)
    edges = [(i, j) for i in range(mesh.num_markers) for j in mesh.neighbors(i) if j > i]
    for f in range(30, nose.num_frames - 30, 70):
        i, j = edges[rng.integers(len(edges))]
        noisy = fc.simulate.swap(
            noisy, nose.marker_index(mesh.names[i]), nose.marker_index(mesh.names[j]), f, f + int(rng.integers(1, 15))
        )
    every = fc.LabelOptions()
    every.swap_check_stride = 1
    assert fc.LabelOptions().swap_check_stride == 8
    a, b = fc.label(noisy, mesh, every), fc.label(noisy, mesh)
    assert len(a.report.swaps) >= 10
    key = lambda s: (s.marker_a, s.marker_b, s.first, s.last)  # noqa: E731
    assert [key(s) for s in b.report.swaps] == [key(s) for s in a.report.swaps]
    np.testing.assert_array_equal(a.take.positions, b.take.positions)
    assert a.report.swap_check_frames == nose.num_frames > b.report.swap_check_frames
    bad = fc.LabelOptions()
    bad.swap_check_stride = 0
    with pytest.raises(ValueError, match="swap_check_stride"):
        fc.label(noisy, mesh, bad)


def test_denoise_halves_noise_on_real_data(nose, nose_mesh):
    noisy, spikes = fc.simulate.add_noise(nose, np.random.default_rng(0))
    r = fc.denoise(noisy, nose_mesh)
    rms = lambda t: np.sqrt(np.mean(np.sum((t.positions - nose.positions) ** 2, axis=2)))  # noqa: E731
    assert rms(r.take) <= 0.5 * rms(noisy)
    found = np.zeros_like(spikes)
    for s in r.report.spikes:
        found[s.frame, nose.marker_index(s.marker)] = True
    assert (found & spikes).sum() >= 0.95 * spikes.sum()
    # Every sample is filtered but the suspects, which stay as captured.
    unfiltered = (r.take.flags & fc.FILTERED) == 0
    assert unfiltered.sum() == r.report.suspect_samples < 0.002 * unfiltered.size
    # The bound lets the filter remove the noise it measured: the correction that noise explains.
    assert r.report.max_correction == r.report.noise_correction > r.report.noise_level > 0


def test_denoise_cutoff_follows_the_noise(nose, nose_mesh):
    """The cutoff chosen from the noise: none on the clean take (d is left as
    it is or hardly filtered), lower as more noise is added, and on heavy noise
    no worse than the mean window's fixed cutoff."""
    rng = np.random.default_rng(4)
    cutoffs, errors = [], []
    rms = lambda t: np.sqrt(np.mean(np.sum((t.positions - nose.positions) ** 2, axis=2)))  # noqa: E731
    for sigma in (0.0, 0.1, 0.5, 1.5):
        noisy = nose.copy()
        noisy.positions[:] = nose.positions + rng.normal(scale=sigma, size=nose.positions.shape)
        r = fc.denoise(noisy, nose_mesh)
        cutoffs.append(r.report.cutoff_hz or nose.rate / 2)
        errors.append(rms(r.take))
        if sigma:
            fixed = fc.denoise(noisy, nose_mesh, fc.DenoiseOptions(cutoff_choice=fc.CutoffChoice.MEAN_WINDOW))
            assert rms(r.take) < rms(fixed.take), sigma
    assert cutoffs == sorted(cutoffs, reverse=True) and cutoffs[0] > 3 * cutoffs[-1]
    assert errors[0] < 0.05


def test_denoise_commutes_with_rigid_motion(nose, nose_mesh):
    """Denoising a rigidly moved take gives the same result, rigidly moved:
    the shape it produces does not depend on the head's motion."""
    rot = Rotation.from_rotvec([0.3, -0.5, 0.2]).as_matrix()
    shift = np.array([100.0, -40.0, 250.0])
    moved = nose.copy()
    moved.positions[:] = nose.positions @ rot.T + shift
    opts = fc.DenoiseOptions(reject_spikes=False)
    a = fc.denoise(nose, nose_mesh, opts).take.positions @ rot.T + shift
    b = fc.denoise(moved, nose_mesh, opts).take.positions
    assert np.abs(a - b).max() < 1e-6


@pytest.mark.parametrize("order", [2, 4])
def test_butterworth_matches_scipy(order):
    x = np.cumsum(np.random.default_rng(1).normal(size=500))
    ours = np.array(fc.butterworth_filtfilt(list(x), 120.0, 6.0, order))
    ref = sosfiltfilt(butter(order, 6.0, fs=120.0, output="sos"), x)
    np.testing.assert_allclose(ours, ref, atol=1e-8)


def test_clean_pipeline_flags_report_and_progress(data_dir):
    take = fc.read(data_dir / "animface" / "EyebrowsMoCap.csv").to_units("mm")
    rng = np.random.default_rng(4)
    sim = fc.simulate.fragment(take, rng)
    damaged, _ = fc.simulate.add_noise(sim.take, rng)
    calls = []
    r = fc.clean(damaged, progress=lambda stage, frac: calls.append((stage, frac)))
    assert r.report.labeled and r.report.filled and r.report.denoised
    # Nothing is left missing but the edge gaps longer than max_edge_gap_s.
    at_edges = sum(g.length for g in r.report.fill.unfilled if "max_edge_gap_s" in g.reason)
    assert r.report.missing_after == at_edges < r.report.missing_before
    assert {s.split(" ")[0] for s, _ in calls} == {"label", "fill", "denoise"}
    assert all(0.0 < f <= 1.0 for _, f in calls)
    flags = r.take.flags
    assert ((flags & fc.LABELED) > 0).any() and ((flags & fc.FILLED) > 0).any()
    present = np.isfinite(r.take.positions).all(axis=2)
    assert ((flags[present] & fc.FILTERED) > 0).mean() > 0.99
    rms = lambda t: np.sqrt(np.nanmean(np.sum((t.positions - take.positions) ** 2, axis=2)))  # noqa: E731
    assert rms(r.take) < 0.75 * rms(damaged)
    d = json.loads(r.report.to_json())
    assert d["label"]["assignments"] and d["fill"]["method"] == "local"
    # The report states its units and carries each stage's confidence.
    assert d["units"] == d["fill"]["units"] == d["label"]["units"] == d["denoise"]["units"] == take.units
    assert len(d["fill"]["gaps"]) == len(r.report.fill.gaps) > 0
    for g in d["fill"]["gaps"]:
        assert g["expected_error"] > 0 and g["error_bound90"] > g["expected_error"]
        assert len(g["estimators"]) == len(g["weights"]) and sum(g["weights"]) == pytest.approx(1.0)
    assert all("margin" in a and "second_marker" in a for a in d["label"]["assignments"])
    assert len(d["denoise"]["largest_correction"]) == take.num_markers
    # stages can be switched off
    only = fc.clean(damaged, r.mesh, fc.CleanOptions(label=False, denoise=False))
    assert not only.report.labeled and only.report.filled and not only.report.denoised


def test_edge_cases_give_defined_results(nose, nose_mesh):
    t = nose.copy()
    t.positions[300] = np.nan  # a whole frame missing
    t.positions[400:410, nose.marker_index("Chin")] = np.nan
    r = fc.clean(t, nose_mesh)
    # No neighbour to estimate from: the interpolation between the gap's ends fills it, as the fill's
    # calibration weighted it.
    assert np.isfinite(r.take.positions[300]).all() and (r.take.flags[300] & fc.FILLED).all()
    assert np.linalg.norm(r.take.positions[300] - nose.positions[300], axis=1).max() < 1.0
    assert np.isfinite(r.take.positions[400:410]).all()
    assert not r.report.fill.unfilled
    one = fc.Take(np.ones((5, 1, 3)), ["A"], 60.0)
    with pytest.raises(ValueError, match="at least 3 markers"):
        fc.clean(one)


def test_cli_clean_writes_take_report_and_mesh(data_dir, tmp_path, run_cli):
    d = tmp_path
    take = fc.read(data_dir / "animface" / "EyebrowsMoCap.csv").to_units("mm")
    sim = fc.simulate.fragment(take, np.random.default_rng(2))
    fc.write(sim.take, tmp_path / "in.c3d")
    r = run_cli("clean", d / "in.c3d", "-o", d / "out.csv", "--report", d / "rep.json", "--save-mesh", d / "mesh.txt")
    assert r.returncode == 0, r.stderr
    assert "fragments joined" in r.stdout and "samples filled" in r.stdout
    out = fc.read(tmp_path / "out.csv")
    rep_ = json.loads((tmp_path / "rep.json").read_text())
    at_edges = {
        (g["marker"], f)
        for g in rep_["fill"]["unfilled"]
        for f in range(g["first"], g["first"] + g["length"])
        if "max_edge_gap_s" in g["reason"]
    }
    assert {(out.names[m], f) for f, m in zip(*np.nonzero(np.isnan(out.positions).any(axis=2)))} == at_edges
    assert ((out.flags & fc.LABELED) > 0).any()  # flags survive CSV
    rep = json.loads((tmp_path / "rep.json").read_text())
    assert rep["input"].endswith("in.c3d") and rep["label"]["assignments"]
    r2 = run_cli(
        "clean", d / "in.c3d", "-o", d / "o2.c3d", "--mesh", d / "mesh.txt", "--no-label", "--no-denoise", "-q"
    )
    assert r2.returncode == 0, r2.stderr
    assert fc.read(tmp_path / "o2.c3d").num_unlabeled == sim.take.num_unlabeled


def test_fast_preset_and_cli_flag(data_dir, tmp_path, run_cli):
    d = tmp_path
    # The preview preset: one round, the neutral-reference fill, no swap
    # check and no spike test; fragments are still re-attached.
    o = fc.CleanOptions.fast()
    assert o.fill_options.method == "local_neutral" and o.denoise_options.iterations == 1
    assert not o.label_options.fix_swaps and not o.denoise_options.reject_spikes
    take = fc.read(data_dir / "animface" / "EyebrowsMoCap.csv").to_units("mm")
    _, noisy = fc.simulate.damage_like_demo(take, np.random.default_rng(5))
    mesh = fc.MarkerMesh.from_take(take)
    full, fast = fc.clean(noisy, mesh), fc.clean(noisy, mesh, fc.CleanOptions.fast())
    assert fast.report.denoise.iterations == 1 and fast.report.denoise.spikes_removed == 0
    assert full.report.denoise.spikes_removed > 0
    assert len(fast.report.label.assignments) == len(full.report.label.assignments) > 0

    def rms(r):
        e = np.linalg.norm(r.take.positions - take.positions, axis=2)
        return float(np.sqrt(np.nanmean(e**2)))

    noisy_rms = float(np.sqrt(np.nanmean(np.linalg.norm(noisy.positions - take.positions, axis=2) ** 2)))
    # Less accurate than the defaults, but a clean all the same.
    assert rms(full) < rms(fast) < noisy_rms
    fc.write(noisy, tmp_path / "in.c3d")
    r = run_cli("clean", d / "in.c3d", "-o", d / "out.c3d", "--fast", "--report", d / "rep.json", "-q")
    assert r.returncode == 0, r.stderr
    rep = json.loads((tmp_path / "rep.json").read_text())
    assert rep["denoise"]["iterations"] == 1 and rep["fill"]["method"] == "local_neutral"
