// SPDX-License-Identifier: MIT
// facecap_pcl tests: the fill's PCA models (detail/fill_models.h) against
// their definitions, the least-squares fits written out, on real data.
#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <random>
#include <vector>

#include "detail/fill_models.h"
#include "detail/frame_gather.h"
#include "facecap_pcl/io/io.h"
#include "facecap_pcl/local_coords.h"
#include "facecap_pcl/rigid_fit.h"
#include "test_util.h"

namespace facecap_pcl {
namespace {

// Frame f of `take` in mesh order, with the markers of `missing` set to NaN.
std::vector<double> frame_without(const Take& take, const std::vector<int>& cols, std::size_t f,
                                  const std::vector<int>& missing) {
    std::vector<double> pos;
    detail::gather_frame(take, cols, f, pos);
    for (const int k : missing)
        for (int c = 0; c < 3; ++c) pos[3 * static_cast<std::size_t>(k) + c] = std::nan("");
    return pos;
}

// GlobalPca::predict written out: bring the present markers (the target
// left out) onto the mean pose (without `stabilize`, into the reference
// pose's principal axes), standardize and weight them, fit the components
// to them by least squares (pivoted QR), rebuild the target.
Eigen::Vector3d global_pca_definition(const detail::GlobalPca& model, bool stabilize, int i, const double* p) {
    const Eigen::Index mm = model.mean_pose().cols();
    Eigen::Matrix3d rot = model.frame_rotation();
    Eigen::Vector3d tr = model.frame_translation();
    std::vector<Eigen::Index> obs;
    for (Eigen::Index k = 0; k < mm; ++k)
        if (k != i && std::isfinite(p[3 * k])) obs.push_back(k);
    if (stabilize) {
        RowMatrixX3d src(obs.size(), 3), dst(obs.size(), 3);
        for (std::size_t q = 0; q < obs.size(); ++q) {
            src.row(q) = Eigen::Map<const Eigen::RowVector3d>(p + 3 * obs[q]);
            dst.row(q) = model.mean_pose().col(obs[q]).transpose();
        }
        EXPECT_TRUE(fit_rigid(src, dst, &rot, &tr));
    }
    const Eigen::MatrixXd& vt = model.basis(i);
    const Eigen::RowVectorXd& w = model.weight(i);
    const Eigen::Index rows = 3 * static_cast<Eigen::Index>(obs.size());
    Eigen::MatrixXd v(rows, vt.rows());
    Eigen::VectorXd y(rows);
    for (std::size_t q = 0; q < obs.size(); ++q) {
        const Eigen::Vector3d x = rot * Eigen::Map<const Eigen::Vector3d>(p + 3 * obs[q]) + tr;
        for (int c = 0; c < 3; ++c) {
            const Eigen::Index r = 3 * obs[q] + c, at = 3 * static_cast<Eigen::Index>(q) + c;
            v.row(at) = vt.col(r).transpose();
            y(at) = (x(c) - model.mean()(r)) / model.scale()(r) * w(r);
        }
    }
    const Eigen::VectorXd coef = v.colPivHouseholderQr().solve(y);
    Eigen::Vector3d xi;
    for (int c = 0; c < 3; ++c) {
        const Eigen::Index r = 3 * i + c;
        xi(c) = vt.col(r).dot(coef) / w(r) * model.scale()(r) + model.mean()(r);
    }
    return rot.transpose() * (xi - tr);
}

// The estimates are kept per unobserved set: the same sets come back at
// other frames and for other targets, so that the kept solutions are used,
// and each must still be the fit to that frame, of that target.
TEST(FillModels, GlobalPcaIsTheLeastSquaresFitOfItsComponents) {
    const Take take = testing::animface_mm("Jaw");
    const MarkerMesh mesh = MarkerMesh::from_take(take);
    const std::vector<int> cols = mesh_to_take_columns(mesh, take);
    const int mm = static_cast<int>(cols.size());
    std::mt19937 rng(7);
    for (const auto space :
         {detail::GlobalPcaFrame::kLab, detail::GlobalPcaFrame::kPrincipalAxes, detail::GlobalPcaFrame::kHead}) {
        const bool stabilize = space == detail::GlobalPcaFrame::kHead;
        const detail::GlobalPca model(take, cols, mesh, space, 2);
        ASSERT_TRUE(model.ok());
        // A few unobserved sets, each used for several targets and frames.
        std::vector<std::vector<int>> sets;
        for (int s = 0; s < 6; ++s) {
            std::vector<int> all(static_cast<std::size_t>(mm));
            for (int k = 0; k < mm; ++k) all[static_cast<std::size_t>(k)] = k;
            std::shuffle(all.begin(), all.end(), rng);
            sets.emplace_back(all.begin(), all.begin() + s);  // 0 to 5 other markers missing
        }
        std::uniform_int_distribution<std::size_t> frame(0, take.num_frames() - 1);
        std::uniform_int_distribution<int> marker(0, mm - 1);
        int checked = 0;
        double worst = 0.0;
        for (int rep = 0; rep < 3; ++rep)
            for (const std::vector<int>& missing : sets)
                for (int t = 0; t < 4; ++t) {
                    const int i = t < 2 || missing.empty() ? marker(rng)
                                                           : missing[static_cast<std::size_t>(t) % missing.size()];
                    const std::size_t f = frame(rng);
                    const std::vector<double> pos = frame_without(take, cols, f, missing);
                    Eigen::Vector3d got;
                    ASSERT_TRUE(model.predict(i, pos.data(), &got));
                    const Eigen::Vector3d want = global_pca_definition(model, stabilize, i, pos.data());
                    worst = std::max(worst, (got - want).norm());
                    ++checked;
                }
        EXPECT_EQ(checked, 72);
        EXPECT_LT(worst, 1e-6) << "frame " << static_cast<int>(space);
    }
}

// LocalPca::predict_from written out: the ridge fit of j's components to
// the observed local coordinates of its other neighbors, in j's frame.
TEST(FillModels, LocalPcaIsTheRidgeFitOfItsComponents) {
    const Take take = testing::animface_mm("Jaw");
    const MarkerMesh mesh = MarkerMesh::from_take(take);
    const std::vector<int> cols = mesh_to_take_columns(mesh, take);
    const LocalPredictor pred(mesh, FrameMethod::kFit, NeighborWeighting::kResidual);
    const detail::LocalPca pca(take, cols, pred, 2);
    std::mt19937 rng(11);
    std::uniform_int_distribution<std::size_t> frame(0, take.num_frames() - 1);
    int checked = 0;
    double worst = 0.0;
    for (int j = 0; j < static_cast<int>(cols.size()); ++j) {
        const detail::LocalPca::Model& md = pca.model(j);
        if (!md.ok) continue;
        const std::vector<int>& nb = mesh.neighbors(static_cast<std::size_t>(j));
        if (nb.size() < 4) continue;
        // Two neighbors missing, a and b: a as the target with b missing,
        // then b with a missing (one observed set, two targets), each twice,
        // at two frames.
        for (std::size_t t = 0; t < nb.size(); ++t)
            for (int rep = 0; rep < 4; ++rep) {
                const int a = nb[t], b = nb[(t + 1) % nb.size()];
                const int i = rep % 2 ? b : a, gone = rep % 2 ? a : b;
                const std::vector<double> pos = frame_without(take, cols, frame(rng), {i, gone});
                Eigen::Vector3d got;
                ASSERT_TRUE(pca.predict_from(j, i, pos.data(), &got));
                Eigen::Matrix3d r;
                ASSERT_TRUE(pred.relative_rotation(j, pos.data(), &r, i));
                std::vector<std::size_t> obs;
                std::size_t target = 0;
                for (std::size_t k = 0; k < nb.size(); ++k) {
                    if (nb[k] == i)
                        target = k;
                    else if (std::isfinite(pos[3 * static_cast<std::size_t>(nb[k])]))
                        obs.push_back(k);
                }
                const Eigen::Index kk =
                        std::min<Eigen::Index>(md.basis.cols(), 3 * static_cast<Eigen::Index>(obs.size()) - 1);
                Eigen::MatrixXd u(3 * obs.size(), kk);
                Eigen::VectorXd y(3 * obs.size());
                const Eigen::Map<const Eigen::Vector3d> pj(pos.data() + 3 * j);
                for (std::size_t q = 0; q < obs.size(); ++q) {
                    const Eigen::Index at = 3 * static_cast<Eigen::Index>(q), k = 3 * static_cast<Eigen::Index>(obs[q]);
                    u.middleRows(at, 3) = md.basis.block(k, 0, 3, kk);
                    y.segment<3>(at) =
                            r.transpose() * (Eigen::Map<const Eigen::Vector3d>(pos.data() + 3 * nb[obs[q]]) - pj) -
                            md.mean.segment<3>(k);
                }
                const Eigen::MatrixXd normal = u.transpose() * u + md.lambda * Eigen::MatrixXd::Identity(kk, kk);
                const Eigen::VectorXd coef = normal.llt().solve(u.transpose() * y);
                const Eigen::Index ti = 3 * static_cast<Eigen::Index>(target);
                const Eigen::Vector3d want = pj + r * (md.mean.segment<3>(ti) + md.basis.block(ti, 0, 3, kk) * coef);
                worst = std::max(worst, (got - want).norm());
                ++checked;
            }
    }
    EXPECT_GT(checked, 100);
    EXPECT_LT(worst, 1e-6);
}

// The fill hands the local PCA the rotations of the neutral-reference
// estimate's fits (LocalPredictor::predict with NeighborFits): they must be
// relative_rotation's bit for bit, and the estimates those without them.
TEST(FillModels, LocalPcaWithThePredictorsRotationsIsLocalPcaWithoutThem) {
    const Take take = testing::animface_mm("Jaw");
    const MarkerMesh mesh = MarkerMesh::from_take(take);
    const std::vector<int> cols = mesh_to_take_columns(mesh, take);
    std::mt19937 rng(12);
    std::uniform_int_distribution<std::size_t> frame(0, take.num_frames() - 1);
    std::uniform_int_distribution<int> marker(0, static_cast<int>(cols.size()) - 1);
    int rotations = 0, estimates = 0, missing_fits = 0;
    for (const NeighborWeighting weighting : {NeighborWeighting::kUniform, NeighborWeighting::kResidual}) {
        const LocalPredictor pred(mesh, FrameMethod::kFit, weighting);
        const detail::LocalPca pca(take, cols, pred, 2);
        for (int rep = 0; rep < 300; ++rep) {
            const int i = marker(rng);
            // The target and up to three more markers missing (its neighbors among them at times).
            std::vector<int> gone{i};
            const std::vector<int>& nb = mesh.neighbors(static_cast<std::size_t>(i));
            for (int q = 0; q < rep % 4; ++q)
                gone.push_back(rep % 2 ? nb[static_cast<std::size_t>(q) % nb.size()] : marker(rng));
            const std::vector<double> pos = frame_without(take, cols, frame(rng), gone);
            LocalPredictor::NeighborFits fits;
            Eigen::Vector3d with = Eigen::Vector3d::Constant(-1.0), without = with;
            const int n_with = pred.predict(i, pos.data(), &with, &fits);
            ASSERT_EQ(n_with, pred.predict(i, pos.data(), &without));
            for (int c = 0; c < 3; ++c) EXPECT_EQ(with(c), without(c));
            ASSERT_EQ(fits.ok.size(), nb.size());
            for (std::size_t q = 0; q < nb.size(); ++q) {
                Eigen::Matrix3d r;
                const bool ok = pred.relative_rotation(nb[q], pos.data(), &r, i);
                ASSERT_EQ(ok, fits.ok[q] != 0) << "rep " << rep << " neighbor " << q;
                missing_fits += !ok;
                if (!ok) continue;
                for (int e = 0; e < 9; ++e) EXPECT_EQ(r(e / 3, e % 3), fits.rotation[q](e / 3, e % 3));
                ++rotations;
            }
            Eigen::Vector3d a = Eigen::Vector3d::Constant(-1.0), b = a;
            const int na = pca.predict(i, pos.data(), &a, &fits), nb_count = pca.predict(i, pos.data(), &b);
            ASSERT_EQ(na, nb_count) << "rep " << rep;
            for (int c = 0; c < 3; ++c) EXPECT_EQ(a(c), b(c)) << "rep " << rep;
            estimates += na > 0;
        }
    }
    EXPECT_GT(rotations, 2000);
    EXPECT_GT(estimates, 400);
    EXPECT_GT(missing_fits, 0);
}

// The donors are ranked by spreads a rigid motion of the whole take leaves
// as they are: the same lists in any lab's frame.
TEST(FillModels, DonorRankingDoesNotDependOnTheLabsFrame) {
    const Take take = testing::animface_mm("Jaw");
    Take moved = take;
    const Eigen::Matrix3d rot = Eigen::AngleAxisd(1.1, Eigen::Vector3d(0.3, -0.8, 0.5).normalized()).toRotationMatrix();
    for (std::size_t f = 0; f < take.num_frames(); ++f)
        for (std::size_t m = 0; m < take.num_markers(); ++m)
            moved.at(f, m) = rot * take.at(f, m) + Eigen::Vector3d(-2500.0, 800.0, 1200.0);
    const MarkerMesh mesh = MarkerMesh::from_take(take);
    const std::vector<int> cols = mesh_to_take_columns(mesh, take);
    std::vector<std::uint8_t> here(take.num_frames() * take.num_markers());
    for (std::size_t f = 0; f < take.num_frames(); ++f)
        for (std::size_t m = 0; m < take.num_markers(); ++m) here[f * take.num_markers() + m] = take.present(f, m);
    const detail::DonorRanking a = detail::rank_donors(take, cols, mesh, here, 6, 2);
    const detail::DonorRanking b = detail::rank_donors(moved, cols, mesh, here, 6, 2);
    ASSERT_EQ(a.by_offset.size(), cols.size());
    for (std::size_t i = 0; i < cols.size(); ++i) {
        EXPECT_EQ(a.by_offset[i].size(), 6u);
        EXPECT_EQ(std::count(a.by_distance[i].begin(), a.by_distance[i].end(), static_cast<int>(i)), 0);
        EXPECT_EQ(a.by_offset[i], b.by_offset[i]) << mesh.names()[i];
        EXPECT_EQ(a.by_distance[i], b.by_distance[i]) << mesh.names()[i];
    }
}

}  // namespace
}  // namespace facecap_pcl
