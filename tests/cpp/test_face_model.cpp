// SPDX-License-Identifier: MIT
// facecap_pcl tests: registration and per-region deformation of a face mesh.
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>
#include <functional>
#include <random>

#include "facecap_pcl/face_model.h"

namespace facecap_pcl {
namespace {

// A bumpy n x n sheet over [-1, 1]^2 (units: cm), triangulated.
struct Sheet {
    RowMatrixX3d vertices;
    Triangles faces;
};

Sheet make_sheet(int n = 25) {
    Sheet s;
    s.vertices.resize(n * n, 3);
    for (int i = 0; i < n; ++i)
        for (int j = 0; j < n; ++j) {
            const double x = -1.0 + 2.0 * i / (n - 1), y = -1.0 + 2.0 * j / (n - 1);
            s.vertices.row(i * n + j) << x, y, 0.15 * std::sin(2.0 * x) * std::cos(1.5 * y);
        }
    s.faces.resize(2 * (n - 1) * (n - 1), 3);
    int t = 0;
    for (int i = 0; i + 1 < n; ++i)
        for (int j = 0; j + 1 < n; ++j) {
            const int a = i * n + j, b = (i + 1) * n + j, c = (i + 1) * n + j + 1, d = i * n + j + 1;
            s.faces.row(t++) << a, b, c;
            s.faces.row(t++) << a, c, d;
        }
    return s;
}

// Markers on every 4th vertex row/column; left half (x < 0) one region,
// the rest another. Returns marker vertices.
std::vector<int> marker_vertices(int n = 25) {
    std::vector<int> out;
    for (int i = 0; i < n; i += 4)
        for (int j = 0; j < n; j += 4) out.push_back(i * n + j);
    return out;
}

struct SheetCase {
    Sheet sheet;
    std::vector<int> verts;
    RegionMap regions;
    std::map<std::string, int> corr;
    Take take;
};

SheetCase make_setup(std::size_t frames, bool one_region = false) {
    SheetCase s;
    s.sheet = make_sheet();
    s.verts = marker_vertices();
    std::vector<std::string> names;
    for (std::size_t k = 0; k < s.verts.size(); ++k) names.push_back("m" + std::to_string(k));
    s.take = Take(frames, names, 60.0, "cm");
    for (std::size_t k = 0; k < s.verts.size(); ++k) {
        const Eigen::Vector3d p = s.sheet.vertices.row(s.verts[k]).transpose();
        s.regions.assign(names[k], one_region || p.x() < 0.0 ? "left" : "right");
        s.corr[names[k]] = s.verts[k];
        for (std::size_t f = 0; f < frames; ++f) s.take.at(f, k) = p;
    }
    if (one_region) s.regions.regions = {"left"};
    return s;
}

// Markers are dense on the sheet: a support of 1.5 spacings keeps most
// vertices inside one region.
FaceModelOptions sheet_options() {
    FaceModelOptions o;
    o.support = 1.5;
    o.fade_start = 1.0;
    o.fade_end = 1.5;
    return o;
}

FaceModel make_model(const SheetCase& s, FaceModelOptions o = sheet_options()) {
    return FaceModel(s.sheet.vertices, s.sheet.faces, s.take, s.regions, s.corr, o);
}

Eigen::Vector3d vertex(const DeformResult& r, std::size_t f, std::size_t v) {
    const float* p = &r.vertices[(f * r.num_vertices + v) * 3];
    return {p[0], p[1], p[2]};
}

TEST(FaceModel, RegistrationFollowsTheMarkersUnderASimilarity) {
    SheetCase s = make_setup(1);
    // The mesh comes in mm, rotated and moved: registration undoes it.
    const Eigen::Matrix3d r = Eigen::AngleAxisd(0.7, Eigen::Vector3d(1, 2, 3).normalized()).toRotationMatrix();
    RowMatrixX3d moved = ((10.0 * s.sheet.vertices * r.transpose()).rowwise() + Eigen::RowVector3d(5, 6, 7)).eval();
    const FaceModel m(moved, s.sheet.faces, s.take, s.regions, s.corr, sheet_options());
    EXPECT_NEAR(m.alignment().scale, 0.1, 1e-9);
    EXPECT_LT((m.reference_vertices() - s.sheet.vertices).cwiseAbs().maxCoeff(), 1e-9);
    for (const auto& p : m.surface_points()) EXPECT_LT(p.distance, 1e-9);
    // Weights: rows sum to 1, every region appears.
    EXPECT_LT((m.vertex_weights().rowwise().sum().array() - 1.0).abs().maxCoeff(), 1e-9);
    EXPECT_GT(m.vertex_weights().col(0).maxCoeff(), 0.99);
    EXPECT_GT(m.vertex_weights().col(1).maxCoeff(), 0.99);
}

TEST(FaceModel, MarkersOffTheSurfaceSnapAndTheWarpBringsTheSurfaceToThem) {
    SheetCase s = make_setup(1);
    // Lift three markers without correspondences 2 mm off the sheet.
    for (int k : {5, 12, 20}) {
        s.take.at(0, static_cast<std::size_t>(k)).z() += 0.2;
        s.corr.erase("m" + std::to_string(k));
    }
    FaceModelOptions no_warp = sheet_options();
    no_warp.warp_to_markers = false;
    const FaceModel a = make_model(s, no_warp);
    EXPECT_NEAR(a.surface_points()[5].distance, 0.2, 0.02);
    const FaceModel b = make_model(s);
    for (const auto& p : b.surface_points()) EXPECT_LT(p.distance, 0.02);
}

TEST(FaceModel, ARegionMovedRigidlyMovesItsVerticesExactly) {
    SheetCase s = make_setup(3);
    const Eigen::Matrix3d r = Eigen::AngleAxisd(0.4, Eigen::Vector3d(0.2, 1, 0.3).normalized()).toRotationMatrix();
    const Eigen::Vector3d t(0.3, -0.2, 0.5);
    for (std::size_t k = 0; k < s.verts.size(); ++k)
        if (s.regions.weights.at("m" + std::to_string(k)).count("left"))
            for (std::size_t f = 1; f < 3; ++f) s.take.at(f, k) = r * s.take.at(f, k) + t;
    const FaceModel m = make_model(s);
    for (const auto& stages :
         std::vector<std::vector<std::string>>{{"rigid"}, {"rigid", "quadratic"}, {"rigid", "quadratic", "rbf"}}) {
        DeformOptions o;
        o.stages = stages;
        const DeformResult res = m.deform(s.take, o);
        int checked = 0;
        for (std::size_t v = 0; v < res.num_vertices; ++v) {
            if (m.vertex_weights()(static_cast<Eigen::Index>(v), 0) < 1.0 - 1e-12) continue;
            const Eigen::Vector3d want = r * m.reference_vertices().row(static_cast<Eigen::Index>(v)).transpose() + t;
            EXPECT_LT((vertex(res, 2, v) - want).norm(), 1e-4) << "vertex " << v << " stages " << stages.size();
            ++checked;
        }
        EXPECT_GT(checked, 50);
    }
}

TEST(FaceModel, APureQuadraticBendIsReproducedByTheQuadraticStage) {
    SheetCase s = make_setup(2, /*one_region=*/true);
    // Bend: z += 0.2 x^2 - 0.1 xy (a quadratic function of the reference position).
    auto bend = [](const Eigen::Vector3d& p) {
        return Eigen::Vector3d(p.x(), p.y(), p.z() + 0.2 * p.x() * p.x() - 0.1 * p.x() * p.y());
    };
    for (std::size_t k = 0; k < s.verts.size(); ++k) s.take.at(1, k) = bend(s.take.at(0, k));
    const FaceModel m = make_model(s);
    DeformOptions o;
    o.stages = {"rigid", "quadratic"};
    o.quadratic.regularization = 1e-9;
    o.quadratic.robust_scale = 0.0;
    o.extrapolation_radius = 0.0;
    const DeformResult quad = m.deform(s.take, o);
    o.stages = {"rigid"};
    const DeformResult rigid = m.deform(s.take, o);
    double worst_quad = 0.0, worst_rigid = 0.0;
    for (std::size_t v = 0; v < quad.num_vertices; ++v) {
        if (m.vertex_weights()(static_cast<Eigen::Index>(v), 0) < 1.0 - 1e-12) continue;
        const Eigen::Vector3d want = bend(m.reference_vertices().row(static_cast<Eigen::Index>(v)).transpose());
        worst_quad = std::max(worst_quad, (vertex(quad, 1, v) - want).norm());
        worst_rigid = std::max(worst_rigid, (vertex(rigid, 1, v) - want).norm());
    }
    EXPECT_LT(worst_quad, 1e-4);
    EXPECT_GT(worst_rigid, 0.02);
    EXPECT_EQ(quad.report.regions[0].not_converged, 0u);
}

TEST(FaceModel, TheRbfStageInterpolatesTheMarkersExactly) {
    SheetCase s = make_setup(2);
    std::mt19937 gen(7);
    std::normal_distribution<double> bump(0.0, 0.05);
    for (std::size_t k = 0; k < s.verts.size(); ++k)
        s.take.at(1, k) = s.take.at(0, k) + Eigen::Vector3d(bump(gen), bump(gen), bump(gen));
    const FaceModel m = make_model(s);
    DeformOptions o;
    const DeformResult full = m.deform(s.take, o);
    o.stages = {"rigid", "quadratic"};
    const DeformResult quad = m.deform(s.take, o);
    double worst_full = 0.0, worst_quad = 0.0;
    for (std::size_t k = 0; k < s.verts.size(); ++k) {
        const Eigen::Vector3d want = s.take.at(1, k);
        Eigen::Vector3d a, b;
        for (int c = 0; c < 3; ++c) {
            a(c) = full.marker_surface[(1 * s.verts.size() + k) * 3 + static_cast<std::size_t>(c)];
            b(c) = quad.marker_surface[(1 * s.verts.size() + k) * 3 + static_cast<std::size_t>(c)];
        }
        worst_full = std::max(worst_full, (a - want).norm());
        worst_quad = std::max(worst_quad, (b - want).norm());
    }
    EXPECT_LT(worst_full, 1e-5);
    EXPECT_GT(worst_quad, 1e-3);
}

TEST(FaceModel, MissingAndExcludedMarkersAreLeftOutAndTooFewFallBackToTheHead) {
    SheetCase s = make_setup(3);
    std::vector<std::string> right;
    for (std::size_t k = 0; k < s.verts.size(); ++k)
        if (s.regions.weights.at("m" + std::to_string(k)).count("right")) right.push_back("m" + std::to_string(k));
    // Frame 2: every right marker but two is gone.
    for (std::size_t i = 2; i < right.size(); ++i)
        s.take.at(2, s.take.marker_index(right[i])) = Eigen::Vector3d::Constant(std::nan(""));
    const FaceModel m = make_model(s);
    const DeformResult r = m.deform(s.take);
    EXPECT_EQ(r.report.regions[1].status[2], "FALLBACK");
    EXPECT_EQ(r.report.regions[1].fallback_frames, 1u);
    for (float x : r.vertices) ASSERT_TRUE(std::isfinite(x));
    DeformOptions o;
    o.exclude_markers = {"m0"};
    EXPECT_NO_THROW(m.deform(s.take, o));
    o.exclude_markers = {"nope"};
    EXPECT_THROW(m.deform(s.take, o), std::invalid_argument);
    o = {};
    o.stages = {"rigid", "bogus"};
    EXPECT_THROW(m.deform(s.take, o), std::invalid_argument);
}

TEST(FaceModel, BadInputIsRejectedWithTheNameAtFault) {
    SheetCase s = make_setup(1);
    auto message = [&](const std::function<void()>& fn) {
        try {
            fn();
        } catch (const std::invalid_argument& e) {
            return std::string(e.what());
        }
        return std::string("no error");
    };
    SheetCase bad = s;
    bad.corr["m1"] = 100000;
    EXPECT_NE(message([&] { make_model(bad); }).find("m1"), std::string::npos);
    bad = s;
    bad.corr.clear();
    bad.corr["m0"] = 0;
    EXPECT_NE(message([&] { make_model(bad); }).find("at least 3"), std::string::npos);
    bad = s;
    bad.regions.assign("ghost", "left");
    EXPECT_NE(message([&] { make_model(bad); }).find("ghost"), std::string::npos);
    bad = s;
    bad.regions.weights["m0"] = {{"nowhere", 1.0}};
    EXPECT_NE(message([&] { make_model(bad); }).find("nowhere"), std::string::npos);
    bad = s;
    bad.sheet.faces(3, 1) = -4;
    EXPECT_NE(message([&] { make_model(bad); }).find("face 3"), std::string::npos);
    bad = s;
    RegionMap tiny;
    tiny.assign("m0", "a");
    tiny.assign("m1", "a");
    tiny.assign("m2", "b");
    tiny.assign("m3", "b");
    tiny.assign("m4", "b");
    bad.regions = tiny;
    EXPECT_NE(message([&] { make_model(bad); }).find("region 'a'"), std::string::npos);
}

}  // namespace
}  // namespace facecap_pcl
