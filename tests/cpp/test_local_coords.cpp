// SPDX-License-Identifier: MIT
// facecap_pcl tests: local frames, coordinates and predictions.
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>
#include <random>

#include "detail/frame_batch.h"
#include "detail/frame_gather.h"
#include "facecap_pcl/io/io.h"
#include "facecap_pcl/local_coords.h"
#include "test_util.h"

namespace facecap_pcl {
namespace {

class BothFrames : public ::testing::TestWithParam<FrameMethod> {};

TEST_P(BothFrames, RigidMotionLeavesLocalCoordinatesUnchanged) {
    const Take t = testing::make_face_take(60);
    const MarkerMesh mesh = MarkerMesh::from_take(t);
    const LocalCoordinates lc = local_coordinates(t, mesh, GetParam());
    const std::size_t e = lc.edges.size();
    ASSERT_GT(e, 100u);
    double worst = 0.0;
    for (std::size_t f = 1; f < 60; ++f)
        for (std::size_t k = 0; k < e * 3; ++k) {
            ASSERT_TRUE(std::isfinite(lc.values[f * e * 3 + k]));
            worst = std::max(worst, std::abs(lc.values[f * e * 3 + k] - lc.values[k]));
        }
    EXPECT_LT(worst, 1e-9);
}

TEST_P(BothFrames, RigidMotionIsPredictedExactlyFromAnySubset) {
    const Take t = testing::make_face_take(40);
    const MarkerMesh mesh = MarkerMesh::from_take(t);
    const std::vector<int> cols = mesh_to_take_columns(mesh, t);
    const LocalPredictor pred(mesh, GetParam());
    std::vector<double> pos;
    for (std::size_t f : {5u, 17u, 39u}) {
        detail::gather_frame(t, cols, f, pos);
        // drop the target and one of its neighbors: the subset still predicts exactly
        for (int i = 0; i < 30; ++i) {
            std::vector<double> p = pos;
            for (int c = 0; c < 3; ++c) p[3 * i + c] = std::nan("");
            const int drop = mesh.neighbors(i).front();
            for (int c = 0; c < 3; ++c) p[3 * drop + c] = std::nan("");
            Eigen::Vector3d est;
            ASSERT_GT(pred.predict(i, p.data(), &est), 0) << "marker " << i;
            EXPECT_LT((est - t.at(f, i)).norm(), 1e-9) << "marker " << i << " frame " << f;
        }
    }
}

INSTANTIATE_TEST_SUITE_P(Frames, BothFrames, ::testing::Values(FrameMethod::kFit, FrameMethod::kLipman));

TEST(LocalPredictor, NeedsTwoNeighborsForAFrame) {
    const Take t = testing::make_face_take(2);
    const MarkerMesh mesh = MarkerMesh::from_take(t);
    const LocalPredictor pred(mesh);
    std::vector<double> pos;
    detail::gather_frame(t, mesh_to_take_columns(mesh, t), 1, pos);
    // Marker 0 (a corner) with all its neighbors' own neighbors gone.
    const int j = mesh.neighbors(0).front();
    std::vector<double> p = pos;
    for (int k : mesh.neighbors(j))
        for (int c = 0; c < 3; ++c) p[3 * k + c] = std::nan("");
    Eigen::Matrix3d r;
    EXPECT_FALSE(pred.relative_rotation(j, p.data(), &r));
    // No neighbor present at all: no estimate.
    std::vector<double> none(pos.size(), std::nan(""));
    Eigen::Vector3d est;
    EXPECT_EQ(pred.predict(5, none.data(), &est), 0);
}

TEST(LocalPredictor, ResidualWeightingFavorsTheRigidNeighborhood) {
    // Deform one neighbor's neighborhood: the weighted estimate is closer.
    Take t = testing::make_face_take(2);
    const MarkerMesh mesh = MarkerMesh::from_take(t);
    std::vector<double> pos;
    const auto cols = mesh_to_take_columns(mesh, t);
    detail::gather_frame(t, cols, 1, pos);
    const int i = 14;
    const Eigen::Vector3d truth(pos[3 * i], pos[3 * i + 1], pos[3 * i + 2]);
    for (int c = 0; c < 3; ++c) pos[3 * i + c] = std::nan("");
    const int j = mesh.neighbors(i).front();
    for (int k : mesh.neighbors(j))
        if (k != i) pos[3 * k + 2] += 4.0 * ((k % 2) ? 1 : -1);  // twist j's neighborhood
    const LocalPredictor uniform(mesh, FrameMethod::kFit, NeighborWeighting::kUniform);
    const LocalPredictor weighted(mesh, FrameMethod::kFit, NeighborWeighting::kResidual);
    Eigen::Vector3d a, b;
    ASSERT_GT(uniform.predict(i, pos.data(), &a), 0);
    ASSERT_GT(weighted.predict(i, pos.data(), &b), 0);
    EXPECT_LT((b - truth).norm(), (a - truth).norm());
}

// A bent face (make_face_take(30, 0.6)) and its mesh, with a tally of the
// markers compared; each_frame gives
// frames 0, 3, ..., 27 with noise of 0.8 mm and holes (every `stride`-th
// marker, shifted per frame, and the whole neighborhood of one marker) to
// fn(f, positions), in mesh order.
struct NoisyFace {
    const Take t = testing::make_face_take(30, 0.6);
    const MarkerMesh mesh = MarkerMesh::from_take(t);
    const double floor = 0.05, floor2 = std::pow(floor * mesh.mean_edge_length(), 2);
    // Markers compared, and markers that no neighbor could predict.
    std::size_t compared = 0, none = 0;

    // Enough comparisons, and some markers left without an estimate.
    void expect_counts(std::size_t at_least) const {
        EXPECT_GT(compared, at_least);
        EXPECT_GT(none, 0u);
    }

    template <class Fn>
    void each_frame(std::mt19937& rng, std::size_t stride, Fn fn) const {
        const std::vector<int> cols = mesh_to_take_columns(mesh, t);
        std::normal_distribution<double> noise(0.0, 0.8);
        std::vector<double> pos;
        for (std::size_t f = 0; f < 30; f += 3) {
            detail::gather_frame(t, cols, f, pos);
            for (double& v : pos) v += noise(rng);
            for (std::size_t i = f % stride; i < mesh.num_markers(); i += stride)
                for (int c = 0; c < 3; ++c) pos[3 * i + c] = std::nan("");
            for (int k : mesh.neighbors(f % mesh.num_markers()))
                for (int c = 0; c < 3; ++c) pos[3 * k + c] = std::nan("");
            fn(f, pos);
        }
    }
};

TEST(LocalPredictor, PredictAllEqualsPredictPerMarker) {
    // A bent, noisy face with holes: the batch (one fit per neighborhood,
    // downdated per marker) must give what predict gives marker by marker.
    NoisyFace face;
    const MarkerMesh& mesh = face.mesh;
    std::mt19937 rng(3);
    for (FrameMethod method : {FrameMethod::kFit, FrameMethod::kLipman})
        for (NeighborWeighting weighting : {NeighborWeighting::kUniform, NeighborWeighting::kResidual}) {
            const LocalPredictor pred(mesh, method, weighting);
            face.each_frame(rng, 7, [&](std::size_t f, std::vector<double>& pos) {
                std::vector<double> all(pos.size());
                std::vector<int> counts(mesh.num_markers());
                std::vector<std::uint8_t> want(mesh.num_markers());
                for (std::size_t i = 0; i < want.size(); ++i) want[i] = (i + f) % 5 != 0;
                pred.predict_all(pos.data(), all.data(), counts.data(), want.data());
                for (std::size_t i = 0; i < mesh.num_markers(); ++i) {
                    if (!want[i]) {
                        EXPECT_EQ(counts[i], 0);
                        EXPECT_TRUE(std::isnan(all[3 * i]));
                        continue;
                    }
                    Eigen::Vector3d one;
                    const int n = pred.predict(static_cast<int>(i), pos.data(), &one);
                    ASSERT_EQ(counts[i], n) << "marker " << i << " frame " << f;
                    if (n == 0) {
                        EXPECT_TRUE(std::isnan(all[3 * i]));
                        ++face.none;
                        continue;
                    }
                    // predict's closed-form eigenvectors of h^T h carry errors of
                    // about 1e-8 mm on bent neighborhoods; both are exact far below the noise.
                    EXPECT_LT((Eigen::Map<const Eigen::Vector3d>(&all[3 * i]) - one).norm(), 1e-6)
                            << "marker " << i << " frame " << f;
                    ++face.compared;
                }
            });
        }
    face.expect_counts(800);
}

TEST(LocalPredictor, PredictIsTheWeightedMeanOfPredictFrom) {
    // Eq. 3 written out from Eq. 2: predict(i) is the mean of the neighbors'
    // predict_from(j, i), weighted by 1 / (floor^2 + residual) or uniformly,
    // with one more marker excluded or none.
    NoisyFace face;
    const MarkerMesh& mesh = face.mesh;
    std::mt19937 rng(9);
    for (NeighborWeighting weighting : {NeighborWeighting::kUniform, NeighborWeighting::kResidual}) {
        const LocalPredictor pred(mesh, FrameMethod::kFit, weighting, face.floor);
        face.each_frame(rng, 6, [&](std::size_t f, std::vector<double>& pos) {
            for (std::size_t i = 0; i < mesh.num_markers(); ++i) {
                const std::vector<int>& nb = mesh.neighbors(i);
                for (int exclude : {-1, nb[f % nb.size()]}) {
                    Eigen::Vector3d sum = Eigen::Vector3d::Zero(), one;
                    double wsum = 0.0, res = 0.0;
                    int n = 0;
                    for (int j : nb) {
                        if (j == exclude || !detail::finite3(&pos[3 * static_cast<std::size_t>(j)])) continue;
                        if (!pred.predict_from(j, static_cast<int>(i), pos.data(), &one, exclude, &res)) continue;
                        const double w = weighting == NeighborWeighting::kResidual ? 1.0 / (face.floor2 + res) : 1.0;
                        sum += w * one;
                        wsum += w;
                        ++n;
                    }
                    Eigen::Vector3d got;
                    ASSERT_EQ(pred.predict(static_cast<int>(i), pos.data(), &got, exclude), n)
                            << "marker " << i << " frame " << f;
                    if (n == 0) {
                        ++face.none;
                        continue;
                    }
                    EXPECT_LT((got - sum / wsum).norm(), 1e-6) << "marker " << i << " frame " << f;
                    ++face.compared;
                }
            }
        });
    }
    face.expect_counts(800);
}

TEST(LocalPredictor, PredictAllWithTheTargetInTheFramesFollowsItsDefinition) {
    // One fit per neighborhood j, with all of j's present neighbors (the
    // target among them), and centroids of j and its present neighbors other
    // than the target; uniform or residual weights. Written out here from
    // relative_rotation, marker by marker.
    NoisyFace face;
    const MarkerMesh& mesh = face.mesh;
    const RowMatrixX3d& ref = mesh.reference();
    std::mt19937 rng(8);
    for (NeighborWeighting weighting : {NeighborWeighting::kUniform, NeighborWeighting::kResidual}) {
        const LocalPredictor pred(mesh, FrameMethod::kFit, weighting, face.floor);
        face.each_frame(rng, 5, [&](std::size_t f, std::vector<double>& pos) {
            auto at = [&](int k) { return Eigen::Vector3d(pos[3 * k], pos[3 * k + 1], pos[3 * k + 2]); };
            auto here = [&](int k) { return detail::finite3(&pos[3 * static_cast<std::size_t>(k)]); };
            std::vector<double> all(pos.size());
            std::vector<int> counts(mesh.num_markers());
            std::vector<std::uint8_t> want(mesh.num_markers());
            for (std::size_t i = 0; i < want.size(); ++i) want[i] = (i + f) % 4 != 0;
            pred.predict_all(pos.data(), all.data(), counts.data(), want.data(), true);
            for (std::size_t i = 0; i < mesh.num_markers(); ++i) {
                if (!want[i]) {
                    EXPECT_EQ(counts[i], 0);
                    continue;
                }
                Eigen::Vector3d sum = Eigen::Vector3d::Zero();
                double wsum = 0.0;
                int n = 0;
                for (int j : mesh.neighbors(i)) {
                    Eigen::Matrix3d r;
                    if (!here(j) || !pred.relative_rotation(j, pos.data(), &r)) continue;
                    Eigen::Vector3d cp = at(j), cq = ref.row(j).transpose();
                    int used = 1;
                    for (int k : mesh.neighbors(j))
                        if (k != static_cast<int>(i) && here(k)) cp += at(k), cq += ref.row(k).transpose(), ++used;
                    if (used < 3) continue;  // j and at least two neighbors other than i
                    cp /= used;
                    cq /= used;
                    double w = 1.0;
                    if (weighting == NeighborWeighting::kResidual) {
                        double res = (at(j) - cp - r * (ref.row(j).transpose() - cq)).squaredNorm();
                        for (int k : mesh.neighbors(j))
                            if (k != static_cast<int>(i) && here(k))
                                res += (at(k) - cp - r * (ref.row(k).transpose() - cq)).squaredNorm();
                        w = 1.0 / (face.floor2 + res / used);
                    }
                    sum += w * (cp + r * (ref.row(static_cast<Eigen::Index>(i)).transpose() - cq));
                    wsum += w;
                    ++n;
                }
                ASSERT_EQ(counts[i], n) << "marker " << i << " frame " << f;
                if (n == 0) {
                    EXPECT_TRUE(std::isnan(all[3 * i]));
                    ++face.none;
                    continue;
                }
                EXPECT_LT((Eigen::Map<const Eigen::Vector3d>(&all[3 * i]) - sum / wsum).norm(), 1e-6)
                        << "marker " << i << " frame " << f;
                ++face.compared;
            }
        });
    }
    face.expect_counts(400);
}

TEST(LocalCoordinates, UnknownMeshMarkerIsNamed) {
    const Take t = testing::make_face_take(2);
    const MarkerMesh mesh = MarkerMesh::from_take(t);
    Take other(2, {"X", "Y", "Z"}, 60.0);
    try {
        local_coordinates(other, mesh);
        FAIL();
    } catch (const std::invalid_argument& e) {
        EXPECT_NE(std::string(e.what()).find("'M00'"), std::string::npos);
    }
    EXPECT_THROW(parse_frame_method("polar"), std::invalid_argument);
}

}  // namespace
}  // namespace facecap_pcl

namespace facecap_pcl {
namespace {

// The real Jaw take (mm), its marker mesh and the mesh's take columns.
struct RealFrames {
    Take take = testing::animface_mm("Jaw");
    MarkerMesh mesh = MarkerMesh::from_take(take);
    std::vector<int> cols = mesh_to_take_columns(mesh, take);
};

// predict_many must give each estimate's own predict, bit for bit: the
// missing markers of one frame, one marker at several frames, with an
// excluded marker, uniform and residual weights, fit and Lipman frames.
TEST(LocalPredictor, PredictManyIsEachEstimatesOwnPredict) {
    const RealFrames jaw;
    const auto& [take, mesh, cols] = jaw;
    const std::size_t m = mesh.num_markers();
    std::mt19937 rng(5);
    std::uniform_int_distribution<std::size_t> frame(0, take.num_frames() - 1);
    std::uniform_int_distribution<int> marker(0, static_cast<int>(m) - 1);
    std::bernoulli_distribution hole(0.2);
    std::size_t compared = 0, estimated = 0;
    for (const FrameMethod method : {FrameMethod::kFit, FrameMethod::kLipman})
        for (const NeighborWeighting weighting : {NeighborWeighting::kUniform, NeighborWeighting::kResidual}) {
            const LocalPredictor pred(mesh, method, weighting);
            for (int rep = 0; rep < 30; ++rep) {
                const bool one_frame = rep % 2 == 0;
                const int exclude = rep % 3 == 0 ? marker(rng) : -1;
                const std::size_t n = 1 + static_cast<std::size_t>(rep % 9);
                std::vector<std::vector<double>> pos(n);
                std::vector<int> targets(n);
                std::vector<const double*> at(n);
                for (std::size_t k = 0; k < n; ++k) {
                    if (!one_frame || k == 0) {
                        detail::gather_frame(take, cols, frame(rng), pos[k]);
                        for (std::size_t i = 0; i < m; ++i)
                            if (hole(rng)) pos[k][3 * i] = pos[k][3 * i + 1] = pos[k][3 * i + 2] = std::nan("");
                    }
                    at[k] = one_frame ? pos[0].data() : pos[k].data();
                    targets[k] = one_frame || k == 0 ? marker(rng) : targets[0];
                }
                std::vector<Eigen::Vector3d> many(n, Eigen::Vector3d::Constant(-1.0));
                std::vector<int> counts(n, -1);
                detail::PredictorBatches::predict_many(pred, n, targets.data(), at.data(), many.data(), counts.data(),
                                                       exclude);
                for (std::size_t k = 0; k < n; ++k) {
                    Eigen::Vector3d one = Eigen::Vector3d::Constant(-1.0);
                    const int count = pred.predict(targets[k], at[k], &one, exclude);
                    EXPECT_EQ(count, counts[k]) << "rep " << rep << " estimate " << k;
                    for (int c = 0; c < 3; ++c) EXPECT_EQ(one(c), many[k](c)) << "rep " << rep << " estimate " << k;
                    ++compared;
                    estimated += count > 0;
                }
            }
        }
    EXPECT_GT(compared, 400u);
    EXPECT_GT(estimated, 300u);
}

// Frames side by side in SIMD lanes must give each frame's own predict_all,
// bit for bit, with the target in the frames or left out, uniform or
// residual weights, one way or both at once (predict_all_both): real data,
// a different pattern of holes in each frame (single markers, a whole
// neighborhood, a marker with one coordinate missing), with and without a
// mask of the markers wanted, 1 to 4 frames.
TEST(LocalPredictor, PredictAllForSeveralFramesIsEachFramesOwn) {
    const RealFrames jaw;
    const auto& [take, mesh, cols] = jaw;
    const std::size_t m = mesh.num_markers();
    std::mt19937 rng(21);
    std::uniform_int_distribution<std::size_t> frame(0, take.num_frames() - 1), marker(0, m - 1);
    std::bernoulli_distribution hole(0.15), wanted(0.7);
    std::size_t compared = 0, lanes_differ = 0;
    for (NeighborWeighting weighting : {NeighborWeighting::kUniform, NeighborWeighting::kResidual})
        for (const bool in_frames : {true, false}) {
            const LocalPredictor pred(mesh, FrameMethod::kFit, weighting);
            for (int rep = 0; rep < 40; ++rep) {
                const std::size_t n = 1 + static_cast<std::size_t>(rep % 4);
                const bool masked = rep % 3 == 0;
                std::vector<std::vector<double>> pos(n), one(n), many(n);
                std::vector<std::vector<int>> c_one(n), c_many(n);
                std::vector<std::vector<std::uint8_t>> want(n);
                const double* p[4];
                double* o[4];
                int* c[4];
                const std::uint8_t* w[4];
                for (std::size_t k = 0; k < n; ++k) {
                    detail::gather_frame(take, cols, frame(rng), pos[k]);
                    for (std::size_t i = 0; i < m; ++i)
                        if (hole(rng)) pos[k][3 * i] = pos[k][3 * i + 1] = pos[k][3 * i + 2] = std::nan("");
                    if (k == 1)
                        for (int q : mesh.neighbors(marker(rng)))
                            pos[k][3 * static_cast<std::size_t>(q)] = std::nan("");
                    if (k == 2) pos[k][3 * marker(rng) + 2] = std::nan("");
                    want[k].resize(m);
                    for (std::size_t i = 0; i < m; ++i) want[k][i] = wanted(rng);
                    one[k].assign(3 * m, -1.0);
                    many[k].assign(3 * m, -1.0);
                    c_one[k].assign(m, 0);
                    c_many[k].assign(m, 0);
                    pred.predict_all(pos[k].data(), one[k].data(), c_one[k].data(), masked ? want[k].data() : nullptr,
                                     in_frames);
                    p[k] = pos[k].data();
                    o[k] = many[k].data();
                    c[k] = c_many[k].data();
                    w[k] = masked ? want[k].data() : nullptr;
                }
                // Bit for bit, or both NaN.
                auto expect_same = [&](const std::vector<std::vector<double>>& got,
                                       const std::vector<std::vector<int>>& got_counts, const char* how) {
                    for (std::size_t k = 0; k < n; ++k) {
                        EXPECT_EQ(c_one[k], got_counts[k])
                                << how << " rep " << rep << " frame " << k << " in_frames " << in_frames;
                        for (std::size_t e = 0; e < 3 * m; ++e) {
                            if (std::isnan(one[k][e]) && std::isnan(got[k][e])) continue;
                            EXPECT_EQ(one[k][e], got[k][e])
                                    << how << " rep " << rep << " frame " << k << " entry " << e << " in_frames "
                                    << in_frames << " residual " << (weighting == NeighborWeighting::kResidual);
                        }
                        compared += m;
                    }
                };
                detail::PredictorBatches::predict_all(pred, n, p, o, c, w, in_frames);
                expect_same(many, c_many, "predict_all");
                for (std::size_t k = 1; k < n; ++k) lanes_differ += one[k] != one[0];
                // Both at once: each half is its own predict_all.
                std::vector<std::vector<double>> out_lo(n, std::vector<double>(3 * m, -1.0)), out_in = out_lo;
                std::vector<std::vector<int>> c_lo(n, std::vector<int>(m, 0)), c_in = c_lo;
                double *olo[4], *oin[4];
                int *clo[4], *cin[4];
                for (std::size_t k = 0; k < n; ++k)
                    olo[k] = out_lo[k].data(), oin[k] = out_in[k].data(), clo[k] = c_lo[k].data(),
                    cin[k] = c_in[k].data();
                detail::PredictorBatches::predict_all_both(pred, n, p, olo, clo, oin, cin, w);
                if (in_frames)
                    expect_same(out_in, c_in, "predict_all_both, in the frames");
                else
                    expect_same(out_lo, c_lo, "predict_all_both, left out");
            }
        }
    EXPECT_GT(compared, 16000u);
    EXPECT_GT(lanes_differ, 80u);
    // At most four frames at once.
    const LocalPredictor pred(mesh);
    std::vector<double> pos(3 * m, 0.0), est(3 * m);
    std::vector<int> count(m);
    const double* p[5] = {pos.data(), pos.data(), pos.data(), pos.data(), pos.data()};
    double* o[5] = {est.data(), est.data(), est.data(), est.data(), est.data()};
    int* c[5] = {count.data(), count.data(), count.data(), count.data(), count.data()};
    const std::uint8_t* w[5] = {nullptr, nullptr, nullptr, nullptr, nullptr};
    EXPECT_THROW(detail::PredictorBatches::predict_all(pred, 5, p, o, c, w, true), std::invalid_argument);
    EXPECT_THROW(detail::PredictorBatches::predict_all_both(pred, 5, p, o, c, o, c, w), std::invalid_argument);
}

}  // namespace
}  // namespace facecap_pcl
