// SPDX-License-Identifier: MIT
// facecap_pcl tests: quadratic (Ceres) and RBF deformation.
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <random>

#include "facecap_pcl/deformation.h"
#include "test_util.h"

namespace facecap_pcl {
namespace {

TEST(Quadratic, RigidlyMovedRegionIsReproducedExactly) {
    std::mt19937 gen(3);
    const RowMatrixX3d ref = testing::random_points(10, gen);
    const Eigen::Matrix3d r = Eigen::AngleAxisd(0.7, Eigen::Vector3d(1, 2, 3).normalized()).toRotationMatrix();
    const RowMatrixX3d cur = (ref * r.transpose()).rowwise() + Eigen::RowVector3d(10, 20, 30);
    const QuadraticFitResult fit = fit_quadratic(ref, cur);
    EXPECT_LT(fit.summary.rms_residual, 1e-8);
    EXPECT_LT(fit.deformation.linear.norm(), 1e-8);
    EXPECT_LT(fit.deformation.quadratic.norm(), 1e-8);
    EXPECT_FALSE(fit.summary.status.empty());
    // vertices moved with the region follow exactly
    const Eigen::Vector3d v(3.0, -7.0, 12.0);
    EXPECT_LT((fit.deformation.apply(v) - (r * v + Eigen::Vector3d(10, 20, 30))).norm(), 1e-8);
}

TEST(Quadratic, PureBendIsReproducedByTheQuadraticStage) {
    std::mt19937 gen(4);
    const RowMatrixX3d ref = testing::random_points(25, gen);
    const Eigen::Vector3d c = ref.colwise().mean().transpose();
    RowMatrixX3d cur(ref.rows(), 3);
    for (Eigen::Index k = 0; k < ref.rows(); ++k) {
        const Eigen::Vector3d u = ref.row(k).transpose() - c;
        cur.row(k) = (ref.row(k).transpose() + Eigen::Vector3d(0, 0, 0.004 * u.x() * u.x())).transpose();  // bend
    }
    QuadraticFitOptions o;
    o.regularization = 1e-9;
    o.robust_scale = 0.0;
    const QuadraticFitResult full = fit_quadratic(ref, cur, Eigen::VectorXd(), nullptr, o);
    o.fit_quadratic = false;
    const QuadraticFitResult lin = fit_quadratic(ref, cur, Eigen::VectorXd(), nullptr, o);
    EXPECT_LT(full.summary.rms_residual, 1e-4);
    EXPECT_GT(lin.summary.rms_residual, 0.3);
    EXPECT_NEAR(full.deformation.quadratic(2, 0), 0.004, 1e-5);  // z += 0.004 x^2
    // a warm start from the solution converges at once
    const QuadraticFitResult warm = fit_quadratic(ref, cur, Eigen::VectorXd(), &full.deformation, o);
    EXPECT_LE(warm.summary.iterations, full.summary.iterations);
}

TEST(Quadratic, RobustLossKeepsOneBadMarkerFromWreckingTheRegion) {
    std::mt19937 gen(5);
    const RowMatrixX3d ref = testing::random_points(12, gen);
    RowMatrixX3d cur = ref.rowwise() + Eigen::RowVector3d(1, 2, 3);
    cur.row(0) += Eigen::RowVector3d(0, 40, 0);
    QuadraticFitOptions robust, plain;
    plain.robust_scale = 0.0;
    const QuadraticFitResult a = fit_quadratic(ref, cur, Eigen::VectorXd(), nullptr, robust);
    const QuadraticFitResult b = fit_quadratic(ref, cur, Eigen::VectorXd(), nullptr, plain);
    const Eigen::Vector3d probe = ref.row(5).transpose();
    const Eigen::Vector3d truth = probe + Eigen::Vector3d(1, 2, 3);
    EXPECT_LT((a.deformation.apply(probe) - truth).norm(), 0.5 * (b.deformation.apply(probe) - truth).norm());
}

TEST(Rbf, InterpolatesTheResidualsExactly) {
    std::mt19937 gen(6);
    const RowMatrixX3d centers = testing::random_points(20, gen);
    const RowMatrixX3d values = testing::random_points(20, gen, 2.0);
    const RbfInterpolant rbf(centers);
    const Eigen::MatrixX3d coef = rbf.solve(values);
    EXPECT_LT((rbf.evaluate(centers, coef) - values).cwiseAbs().maxCoeff(), 1e-9);
    // an affine field is reproduced everywhere (the affine term)
    RowMatrixX3d affine(20, 3);
    for (int k = 0; k < 20; ++k)
        affine.row(k) = Eigen::RowVector3d(1.0 + 0.1 * centers(k, 0), 2.0, -0.2 * centers(k, 2));
    const RowMatrixX3d probe = testing::random_points(5, gen);
    const RowMatrixX3d got = rbf.evaluate(probe, rbf.solve(affine));
    for (int p = 0; p < 5; ++p)
        EXPECT_LT((got.row(p) - Eigen::RowVector3d(1.0 + 0.1 * probe(p, 0), 2.0, -0.2 * probe(p, 2))).norm(), 1e-8);
    EXPECT_THROW(RbfInterpolant(centers.topRows(3)), std::invalid_argument);
}

}  // namespace
}  // namespace facecap_pcl
