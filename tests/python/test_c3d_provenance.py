# SPDX-License-Identifier: MIT
"""A cleaned take written as C3D keeps its provenance: our reader gets the
per-sample flags back exactly (group FACECAP), and other readers see the C3D
residual convention: a filled sample 0 (computed), a measured one positive, a
gap negative. Captured samples keep the residual and camera mask they were
read with (the format's fourth word: residual in the low byte, cameras in the
high byte), which the ``c3d`` package reads as we do; ezc3d 1.7.2 reads the
two bytes the other way round, in the vendors' files and in ours."""

import c3d
import ezc3d
import numpy as np
import pytest

import facecap_pcl as fc
from facecap_pcl import simulate

FILLED = 4


@pytest.fixture(scope="module")
def cleaned(data_dir, tmp_path_factory):
    """The Jaw take damaged as the demo damages it, cleaned, written as C3D."""
    take = fc.read(data_dir / "animface" / "JawMoCap.csv").to_units("mm")
    _, damaged = simulate.damage_like_demo(take, np.random.default_rng(2010), mesh=fc.MarkerMesh.from_take(take))
    out = fc.clean(damaged).take
    path = tmp_path_factory.mktemp("prov") / "jaw_cleaned.c3d"
    fc.write(out, path)
    return out, path


def kinds(take):
    """Per sample (frames by markers): 'gap', 'filled' or 'measured'."""
    flags = np.asarray(take.flags)
    present = np.isfinite(np.asarray(take.positions)).all(axis=2)
    return np.where(~present, "gap", np.where(flags & FILLED, "filled", "measured"))


def test_the_cleaned_take_has_every_kind_of_sample(cleaned):
    k = kinds(cleaned[0])
    assert (k == "filled").sum() > 0 and (k == "measured").sum() > 0
    assert len(np.unique(np.asarray(cleaned[0].flags))) > 2


def test_our_reader_restores_flags_and_positions(cleaned):
    take, path = cleaned
    back = fc.read(path)
    assert back.names == take.names
    np.testing.assert_array_equal(np.asarray(back.flags), np.asarray(take.flags))
    np.testing.assert_array_equal(back.positions, np.asarray(take.positions, dtype=np.float32).astype(np.float64))
    assert not back.warnings


def expect_residual_convention(residuals, take):
    """`residuals` frames by markers: 0 filled, > 0 measured, < 0 gap."""
    k = kinds(take)
    assert (residuals[k == "filled"] == 0).all()
    assert (residuals[k == "measured"] > 0).all()
    assert (residuals[k == "gap"] < 0).all()


def test_ezc3d_reads_positions_and_gaps_and_the_bytes_swapped(cleaned):
    """ezc3d reads the positions and which samples are gaps. Of the fourth word it
    reports the high byte (the format's camera mask: none recorded here, 0) times
    |POINT:SCALE| as its residual, and the low byte's seven bits (the format's
    residual: 0 filled, 1 for a measured sample with none recorded) as its
    camera mask."""
    take, path = cleaned
    c = ezc3d.c3d(str(path))
    m = len(take.names)
    k = kinds(take)
    res = c["data"]["meta_points"]["residuals"][0, :m].T
    assert (res[k == "gap"] < 0).all()
    assert (res[k != "gap"] == 0).all()
    cams = c["data"]["meta_points"]["camera_masks"][:, :m]  # 7, markers, frames
    bits = sum(cams[b].astype(int) << b for b in range(7)).T
    assert (bits[k == "filled"] == 0).all()
    assert (bits[k == "measured"] == 1).all()
    pos = np.transpose(c["data"]["points"][:3, :m], (2, 1, 0))
    np.testing.assert_array_equal(np.isfinite(pos).all(axis=2), k != "gap")
    np.testing.assert_allclose(pos, take.positions, rtol=1e-6)


def test_the_c3d_package_reads_filled_as_computed(cleaned):
    take, path = cleaned
    m = len(take.names)
    with open(path, "rb") as f:
        frames = [points for _, points, _ in c3d.Reader(f).read_frames()]
    points = np.stack(frames)  # frames, points, (x, y, z, residual, cameras)
    expect_residual_convention(points[:, :m, 3], take)
    present = np.isfinite(np.asarray(take.positions)).all(axis=2)
    np.testing.assert_allclose(points[:, :m, :3][present], np.asarray(take.positions)[present], rtol=1e-6)


# --- residuals and camera masks as read (the C3D format's fourth word) ---------------------

# Vendor files with measured residuals and camera masks (see the README's File formats):
# Intel float, Intel and DEC integer, and a real capture (Qualisys).
VENDOR_FILES = (
    "c3d-org-samples/sample_01/Eb015pr.c3d",
    "c3d-org-samples/sample_02/pc_int.c3d",
    "c3d-org-samples/sample_02/dec_int.c3d",
    "c3d-org-samples/sample_09/VER4C3D.c3d",
    "c3d-org-samples/sample_26/Capture0003.c3d",
    "real/body/numediart_03_rolling.c3d",
)
# Qualisys wrote no cameras: 0 on every present sample (its (0,0,0) gaps carry 0x7FFF).
NO_CAMERAS = {"real/body/numediart_03_rolling.c3d"}


@pytest.fixture(scope="module")
def shared_data(shared_real):
    return shared_real.parent


def c3d_package_points(path):
    """The c3d package's reading (it follows the format): frames, points, (x, y, z,
    residual, camera byte), and |POINT:SCALE|."""
    with open(path, "rb") as f:
        reader = c3d.Reader(f)
        frames = [points.copy() for _, points, _ in reader.read_frames()]
        return np.stack(frames), abs(reader.point_scale)


def marker_columns(take, path):
    """The C3D point index of each of the take's markers (POINT:LABELS, trimmed)."""
    labels = [s.strip() for s in ezc3d.c3d(str(path))["parameters"]["POINT"]["LABELS"]["value"]]
    return [labels.index(n) for n in take.names]


def expect_residuals_and_masks(take, points, columns):
    """Per present sample, the take's residual and camera mask are the c3d package's."""
    present = np.isfinite(np.asarray(take.positions)).all(axis=2)
    res, cams = points[:, columns, 3], points[:, columns, 4].astype(np.uint8)
    # The c3d package holds its residuals (byte * |POINT:SCALE|) as float32.
    np.testing.assert_array_equal(np.asarray(take.residuals, dtype=np.float32)[present], res[present])
    np.testing.assert_array_equal(np.asarray(take.camera_masks)[present], cams[present])
    assert (np.asarray(take.camera_masks)[~present] == 0).all()
    assert (np.asarray(take.residuals)[~present] == -1).all()


@pytest.mark.parametrize("name", VENDOR_FILES)
def test_vendor_file_reads_residuals_and_masks_as_the_c3d_package_does(shared_data, name):
    path = shared_data / name
    take = fc.read(path)
    points, scale = c3d_package_points(path)
    assert take.residual_scale == pytest.approx(scale, rel=1e-7)
    expect_residuals_and_masks(take, points, marker_columns(take, path))
    # Measured residuals that vary, and camera masks where the vendor wrote them.
    present = np.isfinite(np.asarray(take.positions)).all(axis=2)
    assert len(np.unique(np.asarray(take.residuals)[present])) > 10
    cameras = np.unique(np.asarray(take.camera_masks)[present])
    assert len(cameras) == 1 if name in NO_CAMERAS else len(cameras) > 10


@pytest.mark.parametrize("name", VENDOR_FILES)
def test_c3d_round_trip_keeps_every_residual_and_camera_mask(shared_data, name, tmp_path):
    take = fc.read(shared_data / name)
    out = tmp_path / "round_trip.c3d"
    fc.write(take, out)
    back = fc.read(out)
    np.testing.assert_array_equal(np.asarray(back.residuals), np.asarray(take.residuals))
    np.testing.assert_array_equal(np.asarray(back.camera_masks), np.asarray(take.camera_masks))
    np.testing.assert_array_equal(np.asarray(back.flags), np.asarray(take.flags))
    assert back.residual_scale == take.residual_scale
    # The c3d package reads the output's words as it reads the vendor's.
    points, scale = c3d_package_points(out)
    assert scale == pytest.approx(take.residual_scale, rel=1e-7)
    expect_residuals_and_masks(take, points, list(range(take.num_markers)))


def test_ezc3d_reads_the_two_bytes_the_other_way_round(shared_data, tmp_path):
    """ezc3d 1.7.2 takes the fourth word's high byte (the format's camera mask) as
    its residual and the low byte (the format's residual) as its camera bits, in
    the vendor's file and in ours alike: it still reads our positions and which
    samples are valid, and what it reports of the two bytes is swapped."""
    take = fc.read(shared_data / VENDOR_FILES[0])
    out = tmp_path / "ours.c3d"
    fc.write(take, out)
    for path, columns in (
        (shared_data / VENDOR_FILES[0], marker_columns(take, shared_data / VENDOR_FILES[0])),
        (out, list(range(take.num_markers))),
    ):
        e = ezc3d.c3d(str(path))
        pos = np.transpose(e["data"]["points"][:3, columns], (2, 1, 0))
        present = np.isfinite(np.asarray(take.positions)).all(axis=2)
        np.testing.assert_array_equal(np.isfinite(pos).all(axis=2), present)
        np.testing.assert_allclose(pos[present], np.asarray(take.positions)[present], rtol=1e-6)
        ez_res = e["data"]["meta_points"]["residuals"][0, columns].T
        cams = e["data"]["meta_points"]["camera_masks"][:, columns]  # 7, points, frames
        ez_bits = sum(cams[k].astype(int) << k for k in range(7)).T
        res_byte = np.rint(np.asarray(take.residuals) / take.residual_scale).astype(int)
        masks = np.asarray(take.camera_masks).astype(int)
        np.testing.assert_allclose(ez_res[present], masks[present] * take.residual_scale, rtol=1e-6)
        np.testing.assert_array_equal(ez_bits[present], res_byte[present] & 0x7F)


@pytest.fixture(scope="module")
def cleaned_real(shared_data, tmp_path_factory):
    """A second of the real Qualisys capture with 30 frames of three markers
    cut out, cleaned (filled and smoothed), written as C3D."""
    take = fc.read(shared_data / VENDOR_FILES[-1])[300:475]
    damaged = simulate.cut_gaps(take, take.names[10:13], 60, 89)
    out = fc.clean(damaged).take
    path = tmp_path_factory.mktemp("real") / "cleaned.c3d"
    fc.write(out, path)
    return take.select(out.names), out, path  # the markers the clean could place


def test_a_clean_keeps_residuals_and_masks_on_captured_samples(cleaned_real):
    take, out, path = cleaned_real
    flags = np.asarray(out.flags)
    filled = (flags & FILLED) != 0
    captured = (flags != 0) & ~filled
    assert filled.sum() >= 90 and captured.sum() > 0
    for back in (out, fc.read(path)):
        np.testing.assert_array_equal(np.asarray(back.residuals)[captured], np.asarray(take.residuals)[captured])
        np.testing.assert_array_equal(np.asarray(back.camera_masks)[captured], np.asarray(take.camera_masks)[captured])
    # The c3d package: captured samples as read, filled ones computed (residual 0, no camera).
    points, _ = c3d_package_points(path)
    m = out.num_markers
    np.testing.assert_array_equal(points[:, :m, 3][captured], np.asarray(take.residuals, dtype=np.float32)[captured])
    np.testing.assert_array_equal(points[:, :m, 4][captured], np.asarray(take.camera_masks)[captured])
    assert (points[:, :m, 3][filled] == 0).all() and (points[:, :m, 4][filled] == 0).all()
