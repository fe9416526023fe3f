# SPDX-License-Identifier: MIT
"""The deformation building blocks from Python (Horn, quadratic, RBF)."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import facecap_pcl as fc


def test_horn_recovers_a_random_rigid_motion():
    rng = np.random.default_rng(0)
    src = rng.uniform(-30, 30, (15, 3))
    rot = Rotation.random(random_state=1).as_matrix()
    dst = src @ rot.T + np.array([5.0, -2.0, 40.0])
    t = fc.horn_fit(src, dst)
    np.testing.assert_allclose(t.rotation, rot, atol=1e-10)
    np.testing.assert_allclose(t.apply(src), dst, atol=1e-9)
    with pytest.raises(ValueError, match="at least 3 points"):
        fc.horn_fit(src[:2], dst[:2])


def test_quadratic_stage_reproduces_a_bend_on_a_real_marker_region(data_dir):
    take = fc.read(data_dir / "animface" / "JawMoCap.csv").to_units("mm")
    jaw = [
        take.marker_index(n)
        for n in ("Chin", "Chin_L1", "Chin_L2", "Chin_R1", "Chin_R2", "Mouth_Down", "Mouth_DownL", "Mouth_DownR")
    ]
    ref = take.positions[0, jaw]
    c = ref.mean(axis=0)
    u = ref - c
    bent = ref + np.stack([np.zeros(len(u)), 0.002 * u[:, 0] ** 2, np.zeros(len(u))], axis=1)
    opts = fc.QuadraticFitOptions(regularization=1e-9, robust_scale=0.0)
    fit = fc.fit_quadratic(ref, bent, options=opts)
    assert fit.summary.rms_residual < 1e-3
    assert fit.summary.status
    rigid_only = fc.fit_quadratic(ref, bent, options=fc.QuadraticFitOptions(fit_quadratic=False, robust_scale=0.0))
    assert rigid_only.summary.rms_residual > 10 * fit.summary.rms_residual
    np.testing.assert_allclose(fit.deformation.apply(ref), bent, atol=1e-3)


def test_rbf_interpolates_exactly():
    rng = np.random.default_rng(2)
    centers = rng.uniform(-30, 30, (12, 3))
    values = rng.normal(size=(12, 3))
    rbf = fc.RbfInterpolant(centers)
    coef = rbf.solve(values)
    assert coef.shape == (16, 3) and rbf.num_centers == 12
    np.testing.assert_allclose(rbf.evaluate(centers, coef), values, atol=1e-9)
