// SPDX-License-Identifier: MIT
// facecap_pcl tests: the rigid and similarity fits of rigid_fit.h, and their batched fast path.
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <Eigen/SVD>
#include <cmath>
#include <random>
#include <vector>

#include "detail/rotations.h"
#include "facecap_pcl/rigid_fit.h"
#include "test_util.h"

namespace facecap_pcl {
namespace {

TEST(FitRotation, MatchesTheSvdSolution) {
    // Against Kabsch by a full SVD, on general, planar, nearly collinear and
    // noisy sets, with rotations up to 180 degrees.
    std::mt19937 rng(11);
    std::uniform_real_distribution<double> u(-1.0, 1.0);
    std::normal_distribution<double> noise(0.0, 1.0);
    int checked = 0;
    for (int t = 0; t < 3000; ++t) {
        const int kind = t % 4, n = 2 + t % 6;
        Eigen::Matrix3Xd a(3, n);
        for (int k = 0; k < n; ++k) {
            a.col(k) = 30.0 * Eigen::Vector3d(u(rng), u(rng), u(rng));
            if (kind == 1) a(2, k) = 0.0;  // planar
            if (kind == 2)
                a.col(k) = a(0, k) * Eigen::Vector3d(1.0, 0.5, 0.25) +
                           1e-3 * Eigen::Vector3d(u(rng), u(rng), u(rng));  // nearly collinear
        }
        const Eigen::Matrix3d truth =
                Eigen::AngleAxisd(M_PI * (0.5 + 0.5 * u(rng)), Eigen::Vector3d(u(rng), u(rng), u(rng)).normalized())
                        .toRotationMatrix();
        Eigen::Matrix3Xd b = truth * a;
        if (kind == 3) b += 3.0 * Eigen::Matrix3Xd::NullaryExpr(3, n, [&]() { return noise(rng); });
        const Eigen::Matrix3d h = a * b.transpose();
        Eigen::JacobiSVD<Eigen::Matrix3d> svd(h, Eigen::ComputeFullU | Eigen::ComputeFullV);
        Eigen::Matrix3d fix = Eigen::Matrix3d::Identity();
        fix(2, 2) = (svd.matrixV() * svd.matrixU().transpose()).determinant() < 0 ? -1.0 : 1.0;
        const Eigen::Matrix3d ref = svd.matrixV() * fix * svd.matrixU().transpose();
        const Eigen::Vector3d sv = svd.singularValues();
        Eigen::Matrix3d r;
        const bool ok = fit_rotation(h, &r);
        if (n == 2 || sv(1) <= 1e-6 * sv(0)) continue;  // unique only up to the collinear axis
        // The closed form loses precision as the set becomes collinear.
        const double tol = sv(1) > 1e-2 * sv(0) ? 1e-9 : 1e-5 * sv(0) / sv(1);
        ASSERT_TRUE(ok) << "case " << t;
        EXPECT_LT((r - ref).norm(), tol) << "case " << t << " kind " << kind;
        EXPECT_NEAR(r.determinant(), 1.0, 1e-12);
        ++checked;
    }
    EXPECT_GT(checked, 1500);
    // A collinear set has no unique rotation.
    Eigen::Matrix3Xd line(3, 3);
    line << 1.0, 2.0, 3.0, 2.0, 4.0, 6.0, 0.5, 1.0, 1.5;
    Eigen::Matrix3d r;
    EXPECT_FALSE(fit_rotation(line * line.transpose(), &r));
}

TEST(FitRotation, BatchedFitsAreTheSingleFitsBitForBit) {
    // detail::fit_rotations runs four fits side by side; each must be
    // fit_rotation's, bit for bit, whichever path a lane takes: general,
    // planar, nearly collinear, collinear and noisy sets, rotations up to
    // 180 degrees (beyond 120 the quaternion takes another column), a zero
    // and a non-finite cross-covariance, and a count that is not a
    // multiple of four.
    std::mt19937 rng(5);
    std::uniform_real_distribution<double> u(-1.0, 1.0);
    std::normal_distribution<double> noise(0.0, 1.0);
    const std::size_t count = 2003;
    std::vector<Eigen::Matrix3d> h(count), r(count);
    std::vector<double> none(count, 0.0), bound(count);
    for (std::size_t t = 0; t < count; ++t) {
        const int kind = static_cast<int>(t % 6), n = 3 + static_cast<int>(t % 5);
        Eigen::Matrix3Xd a(3, n);
        for (int k = 0; k < n; ++k) {
            a.col(k) = 30.0 * Eigen::Vector3d(u(rng), u(rng), u(rng));
            if (kind == 1) a(2, k) = 0.0;
            if (kind == 2)
                a.col(k) = a(0, k) * Eigen::Vector3d(1.0, 0.5, 0.25) + 1e-3 * Eigen::Vector3d(u(rng), u(rng), u(rng));
            if (kind == 3) a.col(k) = a(0, k) * Eigen::Vector3d(1.0, 0.5, 0.25);
        }
        const Eigen::Matrix3d truth =
                Eigen::AngleAxisd(M_PI * (0.5 + 0.5 * u(rng)), Eigen::Vector3d(u(rng), u(rng), u(rng)).normalized())
                        .toRotationMatrix();
        Eigen::Matrix3Xd b = truth * a;
        if (kind == 4) b += 2.0 * Eigen::Matrix3Xd::NullaryExpr(3, n, [&]() { return noise(rng); });
        h[t] = a * b.transpose();
        if (t == 7) h[t].setZero();
        if (t == 8) h[t](1, 2) = std::nan("");
        bound[t] = 0.5 * (a.squaredNorm() + b.squaredNorm());
    }
    std::vector<std::uint8_t> ok(count, 2), ok_bound(count, 2);
    detail::fit_rotations(count, h.data(), none.data(), r.data(), ok.data());
    std::size_t failed = 0, beyond = 0;
    for (std::size_t t = 0; t < count; ++t) {
        Eigen::Matrix3d one = Eigen::Matrix3d::Constant(-7.0);
        const bool one_ok = fit_rotation(h[t], &one);
        ASSERT_EQ(ok[t], one_ok ? 1 : 0) << "case " << t;
        failed += !one_ok;
        if (!one_ok) continue;
        beyond += one.trace() < 0.0;  // beyond 120 degrees
        for (int e = 0; e < 9; ++e) ASSERT_EQ(r[t](e / 3, e % 3), one(e / 3, e % 3)) << "case " << t << " entry " << e;
    }
    EXPECT_GE(failed, 3u);  // the zero, the non-finite and the collinear sets
    EXPECT_GE(beyond, 100u);
    // With the bound, Newton's method starts lower and ends on the same root.
    std::vector<Eigen::Matrix3d> rb(count);
    detail::fit_rotations(count, h.data(), bound.data(), rb.data(), ok_bound.data());
    for (std::size_t t = 0; t < count; ++t) {
        ASSERT_EQ(ok_bound[t], ok[t]) << "case " << t;
        if (ok[t] && t % 6 != 2) {
            EXPECT_LT((rb[t] - r[t]).norm(), 1e-9) << "case " << t;
        }
    }
}

TEST(FitRigid, MatchesUmeyama) {
    std::mt19937 rng(5);
    std::uniform_real_distribution<double> u(-1.0, 1.0);
    for (int t = 0; t < 200; ++t) {
        const int n = 3 + t % 40;
        const Eigen::Matrix3Xd src = 50.0 * Eigen::Matrix3Xd::NullaryExpr(3, n, [&]() { return u(rng); });
        const Eigen::Matrix3d rot =
                Eigen::AngleAxisd(M_PI * u(rng), Eigen::Vector3d(u(rng), u(rng), u(rng)).normalized())
                        .toRotationMatrix();
        Eigen::Matrix3Xd dst = (rot * src).colwise() + Eigen::Vector3d(100.0 * u(rng), 20.0, -5.0);
        dst += Eigen::Matrix3Xd::NullaryExpr(3, n, [&]() { return u(rng); });
        const Eigen::Matrix4d ref = Eigen::umeyama(src, dst, false);
        Eigen::Matrix3d r;
        Eigen::Vector3d tr;
        ASSERT_TRUE(fit_rigid(src.transpose(), dst.transpose(), &r, &tr));
        EXPECT_LT((r - ref.topLeftCorner<3, 3>()).norm(), 1e-9) << "case " << t;
        EXPECT_LT((tr - ref.topRightCorner<3, 1>()).norm(), 1e-7) << "case " << t;
    }
    RowMatrixX3d two(2, 3);
    two.setRandom();
    Eigen::Matrix3d r;
    Eigen::Vector3d tr;
    EXPECT_FALSE(fit_rigid(two, two, &r, &tr));
}

TEST(Horn, AgreesWithSvdOnRandomRotations) {
    std::mt19937 gen(1);
    for (int trial = 0; trial < 50; ++trial) {
        const RowMatrixX3d src = testing::random_points(12, gen);
        const Eigen::Matrix3d r = Eigen::Quaterniond::UnitRandom().toRotationMatrix();
        const Eigen::Vector3d t(5.0 * trial, -3.0, 100.0);
        RowMatrixX3d dst = (src * r.transpose()).rowwise() + t.transpose();
        std::normal_distribution<double> noise(0.0, 0.5);
        for (Eigen::Index i = 0; i < dst.size(); ++i) dst.data()[i] += noise(gen);
        const RigidTransform h = horn_fit(src, dst);
        const Eigen::Matrix4d svd = Eigen::umeyama(src.transpose(), dst.transpose(), false);
        EXPECT_LT((h.rotation - svd.topLeftCorner<3, 3>()).norm(), 1e-9) << trial;
        EXPECT_LT((h.translation - svd.topRightCorner<3, 1>()).norm(), 1e-7) << trial;
        EXPECT_NEAR(h.rotation.determinant(), 1.0, 1e-12);
    }
}

TEST(Horn, HonorsWeightsAndRejectsBadInput) {
    std::mt19937 gen(2);
    const RowMatrixX3d src = testing::random_points(6, gen);
    RowMatrixX3d dst = src;
    dst.row(5) += Eigen::RowVector3d(50, 0, 0);  // an outlier with zero weight
    Eigen::VectorXd w = Eigen::VectorXd::Ones(6);
    w(5) = 0.0;
    const RigidTransform h = horn_fit(src, dst, w);
    EXPECT_LT((h.rotation - Eigen::Matrix3d::Identity()).norm(), 1e-12);
    EXPECT_LT(h.translation.norm(), 1e-12);
    EXPECT_THROW(horn_fit(src.topRows(2), dst.topRows(2)), std::invalid_argument);
    EXPECT_THROW(horn_fit(src, dst.topRows(5)), std::invalid_argument);
}

TEST(Similarity, RecoversScaleRotationAndTranslation) {
    std::mt19937 gen(3);
    std::uniform_real_distribution<double> u(-5.0, 5.0);
    RowMatrixX3d src(10, 3);
    for (Eigen::Index i = 0; i < src.size(); ++i) src.data()[i] = u(gen);
    const Eigen::Matrix3d r = Eigen::Quaterniond::UnitRandom().toRotationMatrix();
    const Eigen::Vector3d t(1.0, -2.0, 30.0);
    const RowMatrixX3d dst = ((2.5 * src * r.transpose()).rowwise() + t.transpose()).eval();
    const SimilarityTransform s = similarity_fit(src, dst);
    EXPECT_NEAR(s.scale, 2.5, 1e-10);
    EXPECT_LT((s.rotation - r).norm(), 1e-10);
    EXPECT_LT((s.translation - t).norm(), 1e-9);
}

}  // namespace
}  // namespace facecap_pcl
