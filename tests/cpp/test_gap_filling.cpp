// SPDX-License-Identifier: MIT
// facecap_pcl tests: gap filling.
#include <gtest/gtest.h>

#include <cmath>
#include <functional>
#include <random>

#include "facecap_pcl/gap_filling.h"
#include "facecap_pcl/io/io.h"
#include "test_util.h"

namespace facecap_pcl {
namespace {

void cut(Take& t, std::size_t m, std::size_t first, std::size_t last) {
    for (std::size_t f = first; f <= last; ++f) {
        t.at(f, m).setConstant(std::nan(""));
        t.flags()[f * t.num_markers() + m] = 0;
    }
}

// Edge gaps of any length are filled here: these tests check the methods' estimates.
GapFillResult fill_with(const Take& t, const char* method, const MarkerMesh* mesh = nullptr) {
    GapFillOptions o;
    o.method = method;
    o.max_edge_gap_s = 0.0;
    return fill_gaps(t, mesh, o);
}

class MeshMethods : public ::testing::TestWithParam<const char*> {};

TEST_P(MeshMethods, FillsAGapInARigidlyMovingFaceExactly) {
    const Take truth = testing::make_face_take(120);
    const MarkerMesh mesh = MarkerMesh::from_take(truth);
    Take t = truth;
    cut(t, 14, 20, 80);  // interior marker
    cut(t, 0, 30, 119);  // a corner, to the end of the take
    cut(t, 15, 50, 60);  // a neighbor of 14, at the same time
    const GapFillResult r = fill_with(t, GetParam(), &mesh);
    EXPECT_EQ(r.report.still_missing, 0u);
    EXPECT_EQ(r.report.filled, 61u + 90u + 11u);
    // Exact to the rounding of the fits, on coordinates of about 1000 mm.
    EXPECT_LT(testing::max_abs_diff(r.take, truth), 1e-5);
    EXPECT_EQ(r.take.flag(40, 14), kFilled);
    EXPECT_EQ(r.take.flag(10, 14), kCaptured);
    EXPECT_EQ(r.report.filled_per_marker[14], 61u);
}

INSTANTIATE_TEST_SUITE_P(Methods, MeshMethods,
                         ::testing::Values("local", "local_neutral", "park2010", "pca_ph2006", "pca_global"));

// Filling in place (the rvalue overload, which clean uses) gives the copy's
// result bit for bit, for every method: neighbor-based ones fill in place,
// the others fall back on a copy. Gaps overlap in time, run to both ends of
// the take, and sit next to each other, so a fill that read a sample it had
// just written, or an end it should not see, would differ.
TEST(GapFilling, InPlaceFillEqualsTheCopyForEveryMethod) {
    const Take truth = testing::make_face_take(240, 3.0);
    const MarkerMesh mesh = MarkerMesh::from_take(truth);
    Take t = truth;
    auto cut = [&](std::size_t m, std::size_t a, std::size_t b) {
        for (std::size_t f = a; f < b; ++f) t.at(f, m).setConstant(std::nan(""));
    };
    cut(3, 20, 60), cut(4, 40, 90), cut(14, 0, 30), cut(15, 200, 240), cut(20, 100, 104), cut(20, 106, 140);
    cut(21, 61, 62), cut(0, 120, 180);
    // Gaps one captured frame apart (the cubic's tangents read beyond the
    // ends), and many at once (fills built from fills).
    for (std::size_t m = 5; m < 12; ++m) cut(m, 150 + 2 * m, 170 + 3 * m), cut(m, 171 + 3 * m, 190 + 3 * m);
    for (std::size_t m = 22; m < 30; ++m) cut(m, 10, 25);
    for (const char* method : {"local", "local_neutral", "park2010", "pca_ph2006", "pca_global", "pattern", "rigid",
                               "gloersen2016", "linear", "spline"}) {
        GapFillOptions o;
        o.method = method;
        o.threads = 2;
        const GapFillResult copy = fill_gaps(t, &mesh, o);
        const GapFillResult moved = fill_gaps(Take(t), &mesh, o);
        EXPECT_GT(copy.report.filled, 0u) << method;
        EXPECT_EQ(copy.report.filled, moved.report.filled) << method;
        EXPECT_EQ(copy.report.still_missing, moved.report.still_missing) << method;
        EXPECT_EQ(copy.report.from_fills, moved.report.from_fills) << method;
        EXPECT_EQ(copy.take.flags(), moved.take.flags()) << method;
        ASSERT_EQ(copy.take.positions().size(), moved.take.positions().size());
        std::size_t differ = 0;
        for (std::size_t k = 0; k < copy.take.positions().size(); ++k) {
            const double a = copy.take.positions()[k], b = moved.take.positions()[k];
            differ += !(a == b || (std::isnan(a) && std::isnan(b)));
        }
        EXPECT_EQ(differ, 0u) << method;
    }
}

TEST(GapFilling, RigidBodyFillRecoversARigidGapExactly) {
    const Take truth = testing::make_face_take(120);
    Take t = truth;
    cut(t, 14, 20, 80);
    cut(t, 0, 30, 119);  // an edge gap: carried from one end only
    const GapFillResult r = fill_with(t, "rigid");
    EXPECT_EQ(r.report.still_missing, 0u);
    EXPECT_LT(testing::max_abs_diff(r.take, truth), 1e-6);
}

TEST(GapFilling, PatternFillRecoversATranslatingMarkerExactly) {
    // Pattern fill assumes the target moves like its donor up to a linear
    // drift: exact for a translating face with a linearly drifting marker.
    Take truth(100, {"A", "B", "C", "D"}, 100.0);
    for (std::size_t f = 0; f < 100; ++f) {
        const Eigen::Vector3d shift(10.0 * std::sin(0.1 * f), 5.0 * std::cos(0.07 * f), 0.3 * f);
        const Eigen::Vector3d drift(0.02 * f, 0.0, -0.01 * f);
        truth.at(f, 0) = Eigen::Vector3d(0, 0, 0) + shift + drift;
        truth.at(f, 1) = Eigen::Vector3d(30, 0, 0) + shift;
        truth.at(f, 2) = Eigen::Vector3d(0, 30, 0) + shift;
        truth.at(f, 3) = Eigen::Vector3d(30, 30, 5) + shift;
    }
    truth.mark_present_as_captured();
    Take t = truth;
    cut(t, 0, 30, 60);
    const GapFillResult r = fill_with(t, "pattern");
    EXPECT_EQ(r.report.still_missing, 0u);
    EXPECT_LT(testing::max_abs_diff(r.take, truth), 1e-9);
}

// Two rigid segments that turn about different axes (a knee), their
// markers interleaved so that the mesh joins them: a marker's mesh
// neighbours include the other segment's, which do not carry it.
Take two_segments(std::size_t frames) {
    const std::vector<Eigen::Vector3d> a{{0, 0, 0}, {40, 0, 0}, {0, 40, 0}, {20, 20, 30}};
    const std::vector<Eigen::Vector3d> b{{20, -10, -20}, {60, 10, -10}, {-20, 30, -25}, {40, 50, -15}};
    Take t(frames, {"A0", "A1", "A2", "A3", "B0", "B1", "B2", "B3"}, 100.0, "mm");
    const Eigen::Vector3d pivot_b(20, 20, -20);
    for (std::size_t f = 0; f < frames; ++f) {
        const double s = static_cast<double>(f) / 100.0;
        const Eigen::Matrix3d ra =
                Eigen::AngleAxisd(0.4 * std::sin(1.1 * s), Eigen::Vector3d::UnitX()).toRotationMatrix();
        const Eigen::Matrix3d rb =
                Eigen::AngleAxisd(0.5 * std::sin(0.7 * s + 1.0), Eigen::Vector3d::UnitZ()).toRotationMatrix();
        const Eigen::Vector3d shift(30.0 * std::sin(0.5 * s), 10.0 * s, 800.0);
        for (std::size_t m = 0; m < 4; ++m) {
            t.at(f, m) = ra * a[m] + shift;
            t.at(f, m + 4) = rb * (b[m] - pivot_b) + pivot_b + shift;
        }
    }
    t.mark_present_as_captured();
    return t;
}

TEST(GapFilling, LocalCarriesAMarkerWithTheMarkersRigidlyAttachedToIt) {
    const Take truth = two_segments(300);
    const MarkerMesh mesh = MarkerMesh::from_take(truth);
    const int a1 = 1;
    bool across = false;
    for (const int k : mesh.neighbors(a1)) across = across || k >= 4;
    ASSERT_TRUE(across) << "the mesh must join the segments for this test to mean anything";
    Take t = truth;
    cut(t, 1, 100, 160);
    const GapFillResult local = fill_with(t, "local", &mesh);
    const GapFillResult neutral = fill_with(t, "local_neutral", &mesh);
    EXPECT_EQ(local.report.still_missing, 0u);
    // The mesh's neighbours alone are off by tenths of a millimetre; the markers of
    // A1's own segment carry it to rounding.
    EXPECT_GT(testing::max_abs_diff(neutral.take, truth), 0.1);
    EXPECT_LT(testing::max_abs_diff(local.take, truth), 1e-4);
}

// 8 markers over 300 frames, every coordinate a fixed random mix (from
// `seed`) of two latent signals (rank 2), plus `own(f, m)`.
Take rank_two_take(unsigned seed, const std::function<Eigen::Vector3d(std::size_t, int)>& own = {}) {
    const int markers = 8;
    std::vector<std::string> names;
    for (int m = 0; m < markers; ++m) names.push_back("M" + std::to_string(m));
    Take truth(300, names, 100.0);
    std::mt19937 gen(seed);
    std::uniform_real_distribution<double> u(-1.0, 1.0);
    Eigen::MatrixXd mix(3 * markers, 3);
    for (Eigen::Index k = 0; k < mix.size(); ++k) mix(k) = u(gen);
    for (std::size_t f = 0; f < 300; ++f) {
        const Eigen::Vector3d latent(1.0, 20.0 * std::sin(0.05 * f), 15.0 * std::cos(0.031 * f));
        const Eigen::VectorXd x = mix * latent;
        for (int m = 0; m < markers; ++m)
            truth.at(f, m) = Eigen::Vector3d(40.0 * (m % 4), 40.0 * (m / 4), 3.0 * m) + x.segment<3>(3 * m) +
                             (own ? own(f, m) : Eigen::Vector3d::Zero());
    }
    truth.mark_present_as_captured();
    return truth;
}

TEST(GapFilling, GloersenPcaRecoversALowRankGapExactly) {
    const Take truth = rank_two_take(3);
    Take t = truth;
    cut(t, 2, 100, 180);
    const GapFillResult r = fill_with(t, "gloersen2016");
    EXPECT_EQ(r.report.still_missing, 0u);
    EXPECT_LT(testing::max_abs_diff(r.take, truth), 1e-6);
}

// M2 and M3 share a motion no other marker has, and an occlusion hides
// both at once. With M3 there, the global PCAs predict M2 exactly, and on
// the captured frames next to the gap they do; in the gap they see neither,
// and the calibration must judge them so (the markers missing throughout
// the gap taken out), not give them M2 on the strength of M3.
TEST(GapFilling, LocalCalibratesWithoutTheMarkersTheGapLacks) {
    const Take truth = rank_two_take(5, [](std::size_t f, int m) {
        return m == 2 || m == 3 ? Eigen::Vector3d(10.0 * std::sin(0.02 * static_cast<double>(f)), 0.0, 0.0)
                                : Eigen::Vector3d::Zero();
    });
    Take t = truth;
    cut(t, 2, 100, 180);
    cut(t, 3, 100, 180);
    auto mean_err = [&](const Take& x) {
        double s = 0.0;
        for (std::size_t f = 100; f <= 180; ++f) s += (x.at(f, 2) - truth.at(f, 2)).norm();
        return s / 81.0;
    };
    const double local = mean_err(fill_with(t, "local").take), spline = mean_err(fill_with(t, "spline").take),
                 gloersen = mean_err(fill_with(t, "gloersen2016").take);
    ASSERT_GT(gloersen, spline) << "the global PCA must miss the shared motion for this test to mean anything";
    // Judged with M3, the global PCAs took M2 (8.4 mm here; spline 3.3, local 1.7).
    EXPECT_LT(local, spline);
}

TEST(GapFilling, LocalMethodBlendsTheDeformationAtBothEnds) {
    // A bending face: the filled value meets the captured one at both ends.
    const Take truth = testing::make_face_take(120, 6.0);
    const MarkerMesh mesh = MarkerMesh::from_take(truth);
    Take t = truth;
    cut(t, 14, 40, 70);
    const GapFillResult local = fill_gaps(t, &mesh, {});
    GapFillOptions plain;
    plain.method = "park2010";
    const GapFillResult paper = fill_gaps(t, &mesh, plain);
    GapFillOptions neutral;
    neutral.method = "local_neutral";
    const GapFillResult neutral_fill = fill_gaps(t, &mesh, neutral);
    EXPECT_LT((neutral_fill.take.at(40, 14) - truth.at(39, 14)).norm(),
              (paper.take.at(40, 14) - truth.at(39, 14)).norm());
    const double jump_local = (local.take.at(40, 14) - truth.at(39, 14)).norm();
    const double jump_paper = (paper.take.at(40, 14) - truth.at(39, 14)).norm();
    EXPECT_LT(jump_local, jump_paper);
    double err_local = 0.0, err_paper = 0.0;
    for (std::size_t f = 40; f <= 70; ++f) {
        err_local += (local.take.at(f, 14) - truth.at(f, 14)).norm();
        err_paper += (paper.take.at(f, 14) - truth.at(f, 14)).norm();
    }
    EXPECT_LT(err_local, err_paper);
}

TEST(GapFilling, BeatsLinearInterpolationOnRealData) {
    const Take truth = testing::animface_mm("Jaw");
    const MarkerMesh mesh = MarkerMesh::from_take(truth);
    Take t = truth;
    const std::size_t a = truth.marker_index("Chin_L2"), b = truth.marker_index("Chin_R2");
    cut(t, a, 200, 700);
    cut(t, b, 200, 700);
    GapFillOptions lin;
    lin.method = "linear";
    const GapFillResult ours = fill_gaps(t, &mesh, {}), linear = fill_gaps(t, &mesh, lin);
    auto mean_err = [&](const Take& x) {
        double s = 0.0;
        for (std::size_t f = 200; f <= 700; ++f)
            s += (x.at(f, a) - truth.at(f, a)).norm() + (x.at(f, b) - truth.at(f, b)).norm();
        return s / (2.0 * 501.0);
    };
    const double e_ours = mean_err(ours.take), e_lin = mean_err(linear.take);
    EXPECT_LT(e_ours, 2.24);  // the numpy prototype's number (docs/cleaning.md)
    EXPECT_LT(e_ours, e_lin);
}

TEST(GapFilling, TheResultDoesNotDependOnTheThreadCount) {
    const Take truth = testing::animface_mm("Cheeks");
    const MarkerMesh mesh = MarkerMesh::from_take(truth);
    Take t = truth;
    // Many overlapping gaps, so that threads share frames and markers.
    for (std::size_t m = 0; m < t.num_markers(); m += 3) cut(t, m, 100 + 7 * m, 160 + 11 * m);
    cut(t, truth.marker_index("Chin_L2"), 200, 700);
    GapFillOptions one, four;
    one.threads = 1;
    four.threads = 4;
    const GapFillResult a = fill_gaps(t, &mesh, one), b = fill_gaps(t, &mesh, four);
    ASSERT_EQ(a.take.positions().size(), b.take.positions().size());
    std::size_t differ = 0;
    for (std::size_t k = 0; k < a.take.positions().size(); ++k) {
        const double x = a.take.positions()[k], y = b.take.positions()[k];
        differ += !(x == y || (std::isnan(x) && std::isnan(y)));
    }
    EXPECT_EQ(differ, 0u);
    EXPECT_EQ(a.take.flags(), b.take.flags());
    EXPECT_GT(a.report.filled, 1000u);
}

TEST(GapFilling, MaxGapLeavesLongGapsAndReportsThem) {
    const Take truth = testing::make_face_take(120);
    Take t = truth;
    cut(t, 3, 10, 19);  // 10 frames
    cut(t, 5, 30, 89);  // 60 frames = 0.5 s
    GapFillOptions o;
    o.max_gap_s = 0.25;  // 30 frames
    const GapFillResult r = fill_gaps(t, nullptr, o);
    EXPECT_TRUE(r.take.present(15, 3));
    EXPECT_FALSE(r.take.present(50, 5));
    ASSERT_EQ(r.report.unfilled.size(), 1u);
    EXPECT_EQ(r.report.unfilled[0].marker, "M05");
    EXPECT_EQ(r.report.unfilled[0].length, 60u);
    EXPECT_NE(r.report.unfilled[0].reason.find("max_gap"), std::string::npos);
}

TEST(GapFilling, NeverInventsAMarkerWithoutNeighbors) {
    const Take truth = testing::make_face_take(30);
    const MarkerMesh mesh = MarkerMesh::from_take(truth);
    Take t = truth;
    cut(t, 14, 10, 12);
    for (int k : mesh.neighbors(14)) cut(t, static_cast<std::size_t>(k), 10, 12);
    GapFillOptions o;
    o.min_neighbors = 2;
    const GapFillResult r = fill_gaps(t, &mesh, o);
    // Its neighbors are filled from theirs first; then 14 can be estimated.
    EXPECT_EQ(r.report.still_missing, 0u);
    EXPECT_LT(testing::max_abs_diff(r.take, truth), 1e-6);
    // A whole frame missing: no neighbor to estimate from. The neighbor-only
    // method reports them all; "local" falls back on the estimators that
    // need no neighbors, as its calibration weighted them (here the
    // interpolation between the gap ends).
    Take blank = truth;
    for (std::size_t m = 0; m < 30; ++m) cut(blank, m, 7, 7);
    o.method = "local_neutral";
    const GapFillResult b = fill_gaps(blank, &mesh, o);
    EXPECT_EQ(b.report.still_missing, 30u);
    EXPECT_EQ(b.report.unfilled.size(), 30u);
    EXPECT_NE(b.report.unfilled[0].reason.find("no usable neighbors"), std::string::npos);
    for (std::size_t m = 0; m < 30; ++m) EXPECT_FALSE(b.take.present(7, m));
    o.method = "local";
    const GapFillResult l = fill_gaps(blank, &mesh, o);
    EXPECT_EQ(l.report.still_missing, 0u);
    EXPECT_LT(testing::max_abs_diff(l.take, truth), 0.05);
}

TEST(GapFilling, LongEdgeGapsStayMissingAndAreReported) {
    const Take truth = testing::make_face_take(240);  // 2 s at 120 Hz
    Take t = truth;
    cut(t, 4, 0, 89);     // 0.75 s at the start
    cut(t, 9, 200, 239);  // 0.33 s at the end
    const GapFillResult r = fill_gaps(t, nullptr, GapFillOptions());
    EXPECT_FALSE(r.take.present(40, 4));
    EXPECT_TRUE(r.take.present(220, 9));
    ASSERT_EQ(r.report.unfilled.size(), 1u);
    EXPECT_EQ(r.report.unfilled[0].marker, "M04");
    EXPECT_EQ(r.report.unfilled[0].length, 90u);
    EXPECT_NE(r.report.unfilled[0].reason.find("max_edge_gap_s (60 frames)"), std::string::npos)
            << r.report.unfilled[0].reason;
    GapFillOptions o;
    o.max_edge_gap_s = 1.0;
    EXPECT_EQ(fill_gaps(t, nullptr, o).report.still_missing, 0u);
    o.max_edge_gap_s = -1.0;
    EXPECT_THROW(fill_gaps(t, nullptr, o), std::invalid_argument);
}

TEST(GapFilling, ReportsSamplesFilledFromFilledNeighbors) {
    const Take truth = testing::make_face_take(30);
    const MarkerMesh mesh = MarkerMesh::from_take(truth);
    // A gap among captured neighbors rests on captured data: nothing to report.
    Take lone = truth;
    cut(lone, 14, 10, 12);
    const GapFillResult a = fill_gaps(lone, &mesh);
    EXPECT_EQ(a.report.filled, 3u);
    EXPECT_EQ(a.report.from_fills, 0u);
    ASSERT_EQ(a.report.from_fills_per_marker.size(), truth.num_markers());
    // With its whole ring missing too, 14 is filled from filled neighbors.
    Take ring = lone;
    for (int k : mesh.neighbors(14)) cut(ring, static_cast<std::size_t>(k), 10, 12);
    const GapFillResult b = fill_gaps(ring, &mesh);
    EXPECT_EQ(b.report.still_missing, 0u);
    EXPECT_EQ(b.report.from_fills_per_marker[14], 3u);
    std::size_t sum = 0;
    for (std::size_t n : b.report.from_fills_per_marker) sum += n;
    EXPECT_EQ(b.report.from_fills, sum);
    EXPECT_LE(b.report.from_fills, b.report.filled);
    // The same count on any number of threads.
    GapFillOptions four;
    four.threads = 4;
    EXPECT_EQ(fill_gaps(ring, &mesh, four).report.from_fills_per_marker, b.report.from_fills_per_marker);
}

TEST(GapFilling, TemporalMethodsInterpolateAndSkipEdges) {
    Take t(10, {"A"}, 10.0);
    for (std::size_t f = 0; f < 10; ++f) t.at(f, 0) = Eigen::Vector3d(f, 2.0 * f, 3.0);
    t.mark_present_as_captured();
    cut(t, 0, 3, 5);
    cut(t, 0, 9, 9);
    for (const char* m : {"linear", "spline"}) {
        GapFillOptions o;
        o.method = m;
        const GapFillResult r = fill_gaps(t, nullptr, o);
        for (std::size_t f = 3; f <= 5; ++f)
            EXPECT_NEAR((r.take.at(f, 0) - Eigen::Vector3d(f, 2.0 * f, 3.0)).norm(), 0.0, 1e-12) << m;
        EXPECT_FALSE(r.take.present(9, 0));
        ASSERT_EQ(r.report.unfilled.size(), 1u);
        EXPECT_NE(r.report.unfilled[0].reason.find("start or end"), std::string::npos);
    }
    GapFillOptions bad;
    bad.method = "magic";
    EXPECT_THROW(fill_gaps(t, nullptr, bad), std::invalid_argument);
}

TEST(GapFilling, OneMarkerTakeIsADefinedResult) {
    Take t(5, {"A"}, 10.0);
    t.at(0, 0).setZero();
    t.mark_present_as_captured();
    // a mesh cannot be built from one marker: a clear error, not a crash
    EXPECT_THROW(fill_gaps(t, nullptr, {}), std::invalid_argument);
    GapFillOptions lin;
    lin.method = "linear";
    const GapFillResult r = fill_gaps(t, nullptr, lin);
    EXPECT_EQ(r.report.still_missing, 4u);
}

TEST(GapFilling, ReportsEachFilledGapWithItsExpectedErrorAndWeights) {
    const Take truth = testing::animface_mm("Jaw");
    const MarkerMesh mesh = MarkerMesh::from_take(truth);
    Take t = truth;
    const std::size_t chin = truth.marker_index("Chin_L2"), brow = truth.marker_index("Leyebrow_M");
    cut(t, chin, 100, 105);  // 0.1 s
    cut(t, chin, 300, 779);  // 8 s: longer than the simulated gaps
    cut(t, brow, 600, 659);  // 1 s
    const GapFillResult r = fill_gaps(t, &mesh, {});
    EXPECT_EQ(r.report.units, "mm");
    // In take order of the markers, then frames.
    ASSERT_EQ(r.report.gaps.size(), 3u);
    const std::size_t c = chin < brow ? 0 : 1;  // the index of the chin's first gap
    const FilledGap &short_gap = r.report.gaps[c], &long_gap = r.report.gaps[c + 1];
    EXPECT_EQ(short_gap.marker, "Chin_L2");
    EXPECT_EQ(short_gap.first, 100u);
    EXPECT_EQ(short_gap.length, 6u);
    EXPECT_EQ(long_gap.marker, "Chin_L2");
    EXPECT_EQ(long_gap.first, 300u);
    EXPECT_EQ(long_gap.length, 480u);
    EXPECT_EQ(r.report.gaps[chin < brow ? 2 : 0].marker, "Leyebrow_M");
    for (const FilledGap& g : r.report.gaps) {
        ASSERT_TRUE(std::isfinite(g.expected_error)) << g.marker << " " << g.first;
        EXPECT_GT(g.expected_error, 0.0);
        EXPECT_GT(g.error_bound90, g.expected_error);
        ASSERT_EQ(g.estimators.size(), g.weights.size());
        ASSERT_FALSE(g.weights.empty());
        double sum = 0.0;
        for (double w : g.weights) {
            EXPECT_GT(w, 0.0);
            sum += w;
        }
        EXPECT_NEAR(sum, 1.0, 1e-12);
    }
    // A gap whose ends are far apart is expected to go farther wrong, and does.
    EXPECT_GT(long_gap.expected_error, 2.0 * short_gap.expected_error);
    auto rms = [&](const FilledGap& g) {
        double s = 0.0;
        for (std::size_t f = g.first; f < g.first + g.length; ++f)
            s += (r.take.at(f, chin) - truth.at(f, chin)).squaredNorm();
        return std::sqrt(s / static_cast<double>(g.length));
    };
    EXPECT_GT(rms(long_gap), rms(short_gap));
}

TEST(GapFilling, MethodsWithoutACalibrationReportNoExpectedError) {
    const Take truth = testing::make_face_take(120);
    Take t = truth;
    cut(t, 3, 10, 19);
    for (const char* method : {"linear", "park2010", "pattern"}) {
        const GapFillResult r = fill_with(t, method);
        ASSERT_EQ(r.report.gaps.size(), 1u) << method;
        const FilledGap& g = r.report.gaps[0];
        EXPECT_EQ(g.first, 10u);
        EXPECT_EQ(g.length, 10u);
        EXPECT_TRUE(std::isnan(g.expected_error)) << method;
        EXPECT_TRUE(std::isnan(g.error_bound90)) << method;
        EXPECT_EQ(g.estimators, std::vector<std::string>{method});
        EXPECT_EQ(g.weights, std::vector<double>{1.0});
    }
}

TEST(GapFilling, AGapLeftMissingIsNotReportedAsFilled) {
    const Take truth = testing::make_face_take(120);
    Take t = truth;
    cut(t, 3, 10, 19);  // 10 frames
    cut(t, 5, 30, 89);  // 60 frames: beyond max_gap_s
    GapFillOptions o;
    o.max_gap_s = 0.25;
    const GapFillResult r = fill_gaps(t, nullptr, o);
    ASSERT_EQ(r.report.gaps.size(), 1u);
    EXPECT_EQ(r.report.gaps[0].marker, t.names()[3]);
    ASSERT_EQ(r.report.unfilled.size(), 1u);
}

}  // namespace
}  // namespace facecap_pcl
