# SPDX-License-Identifier: MIT
"""A cleaned take written as C3D keeps its provenance: our reader gets the
per-sample flags back exactly (group FACECAP), and other readers (ezc3d, the
``c3d`` package) see the C3D residual convention: a filled sample 0
(computed), a measured one positive, a gap negative."""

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


def test_ezc3d_reads_filled_as_computed(cleaned):
    take, path = cleaned
    c = ezc3d.c3d(str(path))
    m = len(take.names)
    expect_residual_convention(c["data"]["meta_points"]["residuals"][0, :m].T, take)
    np.testing.assert_allclose(np.transpose(c["data"]["points"][:3, :m], (2, 1, 0)), take.positions, rtol=1e-6)


def test_the_c3d_package_reads_filled_as_computed(cleaned):
    take, path = cleaned
    m = len(take.names)
    with open(path, "rb") as f:
        frames = [points for _, points, _ in c3d.Reader(f).read_frames()]
    points = np.stack(frames)  # frames, points, (x, y, z, residual, cameras)
    expect_residual_convention(points[:, :m, 3], take)
    present = np.isfinite(np.asarray(take.positions)).all(axis=2)
    np.testing.assert_allclose(points[:, :m, :3][present], np.asarray(take.positions)[present], rtol=1e-6)
