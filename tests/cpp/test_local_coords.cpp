// SPDX-License-Identifier: MIT
// facecap_pcl tests: local frames, coordinates and predictions.
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>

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
        gather_frame(t, cols, f, pos);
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
    gather_frame(t, mesh_to_take_columns(mesh, t), 1, pos);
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
    gather_frame(t, cols, 1, pos);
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
