# SPDX-License-Identifier: MIT
"""FaceModel on the shipped ICT face and AnimFace takes: files and their
errors, default maps, segmentation, ground truth, exports and the CLI."""

import json
import os

import numpy as np
import pytest

import facecap_pcl as fc
from facecap_pcl import cli
from facecap_pcl import deform_eval as de

MESH = os.path.join(os.path.dirname(__file__), "..", "..", "data", "meshes", "ict_face_area_neutral.obj")


@pytest.fixture(scope="module")
def jaw():
    take = fc.read(os.path.join(os.path.dirname(MESH), "..", "animface", "JawMoCap.csv"))
    # Every 10th frame: 159 frames, enough motion, quick.
    return fc.Take(take.positions[::10].copy(), list(take.names), take.rate / 10, take.units)


@pytest.fixture(scope="module")
def jaw_model(jaw):
    return fc.FaceModel(MESH, jaw)


@pytest.fixture(scope="module")
def jaw_result(jaw_model, jaw):
    return jaw_model.deform(jaw)


# --- files and their errors -----------------------------------------------------------


BAD_FILES = [
    ("face.obj", "v 0 0 0\nv 1 0 0\nv 0 1 zero\nf 1 2 3\n", "load_mesh", r"face\.obj:3: vertex"),
    ("face.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 7\n", "load_mesh", r"face\.obj:4: face vertex 7 is out of range"),
    (
        "regions.json",
        '{\n "markers": {\n  "A": "r1",\n  "B": "r1",\n  "C": {"r1": -1}\n }\n}\n',
        "load_regions",
        r"regions\.json:5: marker 'C'.*-1",
    ),
    (
        "regions.json",
        '{\n "markers": {\n  "A": "r1",\n  "B": "r1"\n }\n}\n',
        "load_regions",
        r"regions\.json:\d+: region 'r1' has 2 marker",
    ),
    (
        "regions.json",
        '{\n "markers": {\n  "A": "r1",,\n }\n}\n',
        "load_regions",
        r"regions\.json:3:\d+: malformed region map",
    ),
    (
        "corr.json",
        '{"correspondences": {\n "NoseHead": 4857,\n "Chin": -3\n}}\n',
        "load_correspondences",
        r"corr\.json:3: correspondence 'Chin'",
    ),
]


@pytest.mark.parametrize("name,text,loader,error", BAD_FILES)
def test_malformed_file_names_file_and_line(tmp_path, name, text, loader, error):
    path = tmp_path / name
    path.write_text(text)
    with pytest.raises(fc.FormatError, match=error):
        getattr(fc, loader)(path)


def test_missing_mesh_file(tmp_path):
    with pytest.raises(fc.IoError, match="no such mesh"):
        fc.load_mesh(tmp_path / "missing.obj")


def test_unknown_landmark_is_named(tmp_path):
    path = tmp_path / "corr.json"
    path.write_text('{"correspondences": {\n "NoseHead": "no_such_landmark",\n "Chin": 966,\n "Mouth_Up": 0}}\n')
    corr, _ = fc.load_correspondences(path)
    take = fc.Take(np.zeros((2, 3, 3)) + np.eye(3), ["NoseHead", "Chin", "Mouth_Up"], 60.0, "cm")
    rmap = fc.RegionMap()
    for m in take.names:
        rmap.assign(m, "all")
    with pytest.raises(ValueError, match="no_such_landmark"):
        fc.FaceModel(MESH, take, regions=rmap, correspondences=corr)


def test_region_map_round_trip(tmp_path):
    rmap = fc.default_regions()
    assert len(rmap.regions) == 7 and len(rmap.weights) == 41
    fc.save_regions(rmap, tmp_path / "r.json")
    back = fc.load_regions(tmp_path / "r.json")
    assert back.regions == rmap.regions and back.weights == rmap.weights and back.head_markers == rmap.head_markers
    assert back.weights["Mouth_Lend"] == {"upper_lip": 0.5, "jaw": 0.5}


# --- the model on real data ------------------------------------------------------------


def test_default_registration_on_animface(jaw_model):
    assert len(jaw_model.marker_names) == 41
    # The ICT face is a generic head; a similarity brings it near the actor's markers.
    assert 0.8 < jaw_model.alignment.scale < 1.4
    assert max(p.distance for p in jaw_model.surface_points) < 0.1  # cm, after the warp
    w = jaw_model.vertex_weights
    np.testing.assert_allclose(w.sum(axis=1), 1.0, atol=1e-9)
    assert (w[:, -1] > 0.999).any() and (w[:, -1] == 0).sum() > 1000


def test_deform_sample_take(jaw_result, jaw):
    r = jaw_result
    assert r.vertices.shape == (jaw.num_frames, 9409, 3) and r.vertices.dtype == np.float32
    assert np.isfinite(r.vertices).all()
    assert r.report.frames_with_flips == 0
    assert [g.name for g in r.report.regions] == list(fc.default_regions().regions)
    for g in r.report.regions:
        assert len(g.status) == jaw.num_frames and g.fallback_frames == 0
        assert g.worst_frame >= 0 and g.max_rms_residual >= g.mean_rms_residual
    # The full model passes (almost) through the markers: a marker's surface
    # point lies inside a triangle whose corners also feel other regions.
    err = np.linalg.norm(r.marker_surface - jaw.positions, axis=2)
    assert np.nanmedian(err) < 0.005 and np.nanmax(err) < 0.1  # cm
    # The flip counter agrees with an independent numpy count.
    flips = fc.flipped_triangles(r.vertices[::20], r.faces, r.vertices[0])
    assert flips.max() == 0
    assert "frames with flipped triangles: 0" in r.report.summary()


def test_full_model_beats_rigid_on_ict_ground_truth(jaw):
    mesh, mv = de.ict_setup(jaw, MESH)
    take, truth, _ = de.ground_truth_take(mv, frames=150, seed=5)
    model = fc.FaceModel(mesh, take, correspondences=mv)
    err = {}
    for stages in [("rigid",), ("rigid", "quadratic"), ("rigid", "quadratic", "rbf")]:
        err[len(stages)] = de.vertex_error_stats(model.deform(take, fc.DeformOptions(stages=stages)).vertices, truth)[
            "mean"
        ]
    assert err[3] < 0.9 * err[1], err
    assert err[2] < err[1], err


def test_segmentation_finds_rigid_groups():
    rng = np.random.default_rng(0)
    # Three rigid groups of 5 markers, each with its own motion.
    ref = np.concatenate([rng.normal(c, 0.5, (5, 3)) for c in ([0, 0, 0], [4, 0, 0], [0, 4, 0])])
    frames = 120
    pos = np.empty((frames, 15, 3))
    for f in range(frames):
        for g in range(3):
            ang = 0.3 * np.sin(0.05 * f * (g + 1))
            rot = np.array([[np.cos(ang), -np.sin(ang), 0], [np.sin(ang), np.cos(ang), 0], [0, 0, 1]])
            c = ref[5 * g : 5 * g + 5].mean(axis=0)
            pos[f, 5 * g : 5 * g + 5] = (ref[5 * g : 5 * g + 5] - c) @ rot.T + c + [0, 0, g * np.sin(0.1 * f)]
    take = fc.Take(pos, [f"m{i}" for i in range(15)], 60.0, "cm")
    rmap, report = fc.segment_regions(take, n_regions=3)
    groups = sorted(sorted(int(m[1:]) for m in rmap.members(r)) for r in rmap.regions)
    assert groups == [list(range(0, 5)), list(range(5, 10)), list(range(10, 15))]
    assert all(r["rigid_fit_rms"] < 1e-6 for r in report["regions"])


def test_unknown_marker_set_gets_an_automatic_segmentation(jaw):
    names = [f"X{i}" for i in range(jaw.num_markers)]
    take = fc.Take(jaw.positions.copy(), names, jaw.rate, jaw.units)
    corr = {f"X{list(jaw.names).index(m)}": v for m, v in fc.default_correspondences().items()}
    model = fc.FaceModel(MESH, take, correspondences=corr)
    assert model.segmentation is not None and len(model.regions.regions) >= 2
    assert sum(len(r["markers"]) for r in model.segmentation["regions"]) == jaw.num_markers
    with pytest.raises(ValueError, match="correspondences are needed"):
        fc.FaceModel(MESH, take)


# --- exports ---------------------------------------------------------------------------


def test_pc2_round_trip(jaw_result, tmp_path):
    fc.write_mesh_animation(jaw_result, tmp_path / "a.pc2")
    back = fc.read_pc2(tmp_path / "a.pc2")
    np.testing.assert_array_equal(back, jaw_result.vertices)
    with pytest.raises(FileExistsError):
        fc.write_mesh_animation(jaw_result, tmp_path / "a.pc2")


def test_glb_plays_back_the_animation(jaw_result, tmp_path):
    import pygltflib

    # Enough morph targets for every frame (159) to be within 0.1 mm.
    info = fc.write_mesh_animation(jaw_result, tmp_path / "a.glb", tolerance=0.01, max_components=200)
    g = pygltflib.GLTF2().load(str(tmp_path / "a.glb"))
    blob = g.binary_blob()

    def array(i, comps):
        acc = g.accessors[i]
        view = g.bufferViews[acc.bufferView]
        dtype = np.uint32 if acc.componentType == pygltflib.UNSIGNED_INT else np.float32
        return np.frombuffer(blob, dtype, acc.count * comps, view.byteOffset).reshape(acc.count, comps)

    prim = g.meshes[0].primitives[0]
    base = array(prim.attributes.POSITION, 3)
    targets = np.stack([array(t["POSITION"], 3) for t in prim.targets])
    sampler = g.animations[0].samplers[0]
    times = array(sampler.input, 1)[:, 0]
    weights = array(sampler.output, 1).reshape(len(times), len(targets))
    assert len(times) == jaw_result.num_frames and info["targets"] == len(targets)
    f = 77
    played = (base + np.tensordot(weights[f], targets, 1)) / 0.01  # metres -> cm
    assert np.max(np.linalg.norm(played - jaw_result.vertices[f], axis=1)) <= info["max_error"] + 1e-4
    assert info["max_error"] <= 0.01
    # The default keeps at most 64 targets and reports the worst error it leaves.
    small = fc.write_glb(jaw_result, tmp_path / "b.glb")
    assert small["targets"] <= 64 and small["max_error"] < 0.2
    assert os.path.getsize(tmp_path / "b.glb") < os.path.getsize(tmp_path / "a.glb")


def test_obj_sequence(jaw_result, tmp_path):
    folder = fc.write_mesh_animation(jaw_result, tmp_path / "objs", frames=[0, 5])
    files = sorted(os.listdir(folder))
    assert files == ["frame_000000.obj", "frame_000005.obj"]
    v, f = fc.load_mesh(folder / files[1])
    np.testing.assert_allclose(v, jaw_result.vertices[5], atol=1e-3)
    np.testing.assert_array_equal(f, np.asarray(jaw_result.faces))
    with pytest.raises(FileExistsError):
        fc.write_mesh_animation(jaw_result, tmp_path / "objs", frames=[0])


def test_previews_are_pictures_of_the_face(jaw_result, jaw, tmp_path):
    import matplotlib.image

    path = fc.render_previews(jaw_result, tmp_path / "p.png", [0, 40], markers=jaw.positions)
    img = matplotlib.image.imread(path)
    assert img.shape[1] > img.shape[0] > 200
    # Skin-coloured shading covers a good part of the picture.
    skin = img[..., 0] > img[..., 2] + 0.05
    assert 0.1 < skin.mean() < 0.9


# --- CLI ---------------------------------------------------------------------------------


def test_cli_animate(jaw, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(os.path.join(os.path.dirname(MESH), "..", ".."))
    short = fc.Take(jaw.positions[:30].copy(), list(jaw.names), jaw.rate, jaw.units)
    fc.write(short, tmp_path / "short.csv")
    out = tmp_path / "anim"
    assert cli.main(["animate", str(tmp_path / "short.csv"), "-o", str(out), "-q"]) == 0
    for name in [
        "animation.glb",
        "animation.pc2",
        "previews.png",
        "regions.json",
        "reference.obj",
        "deform_report.json",
    ]:
        assert (out / name).stat().st_size > 0, name
    report = json.loads((out / "deform_report.json").read_text())
    assert report["frames"] == 30 and report["frames_with_flipped_triangles"] == 0
    assert len(report["regions"]) == 7
    assert fc.read_pc2(out / "animation.pc2").shape == (30, 9409, 3)
    # An existing output is not replaced without --force.
    assert cli.main(["animate", str(tmp_path / "short.csv"), "-o", str(out), "-q"]) == 2
    assert "exists" in capsys.readouterr().err
    bad = tmp_path / "bad.json"
    bad.write_text('{"markers": {"ForeHead_M": 3}}')
    assert (
        cli.main(["animate", str(tmp_path / "short.csv"), "-o", str(tmp_path / "x"), "--regions", str(bad), "-q"]) == 2
    )
    assert "bad.json:1" in capsys.readouterr().err


def test_animate_into_is_the_library_s_and_the_cli_calls_it(jaw, tmp_path, monkeypatch):
    from facecap_pcl import animate

    assert fc.animate_into is animate.animate_into is cli.animate_into
    short = fc.Take(jaw.positions[:10].copy(), list(jaw.names), jaw.rate, jaw.units)
    (tmp_path / "lib").mkdir()
    report = fc.animate_into(tmp_path / "lib", short, MESH, stages=("rigid",), progress=False, quiet=True)
    assert report["frames"] == 10 and report["stages"] == ["rigid"]
    assert json.loads((tmp_path / "lib" / "deform_report.json").read_text()) == json.loads(json.dumps(report))
    calls = []
    monkeypatch.setattr(cli, "animate_into", lambda folder, take, mesh, **kw: calls.append((take.num_frames, kw)))
    fc.write(short, tmp_path / "short.csv")
    assert cli.main(["animate", str(tmp_path / "short.csv"), "-o", str(tmp_path / "anim"), "-q"]) == 0
    assert len(calls) == 1 and calls[0][0] == 10 and calls[0][1]["quiet"]
