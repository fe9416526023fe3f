// SPDX-License-Identifier: MIT
// facecap_pcl tests: labeling.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <map>
#include <random>

#include "detail/labeling.h"
#include "facecap_pcl/io/io.h"
#include "facecap_pcl/labeling.h"
#include "test_util.h"

namespace facecap_pcl {
namespace {

// Cuts marker m out of [first, last] and moves its samples after the gap,
// up to `until`, into a new fragment named `name`.
TEST(Labeling, RecoversGroundTruthOnSyntheticFragments) {
    const Take truth = testing::make_face_take(240, 3.0);
    const MarkerMesh mesh = MarkerMesh::from_take(truth);
    Take t = truth;
    testing::fragment_after_gap(t, 14, 50, 60, 239, "*1");
    testing::fragment_after_gap(t, 15, 55, 70, 239, "*2");   // its neighbor, overlapping in time
    testing::fragment_after_gap(t, 0, 100, 130, 239, "*3");  // a corner
    // a ghost: a reflection that follows marker 20 at 1.2 mean edge lengths
    const std::size_t g = t.add_unlabeled("*4");
    for (std::size_t f = 80; f < 120; ++f)
        t.set_unlabeled_at(f, g, truth.at(f, 20) + Eigen::Vector3d(0.0, 0.0, 1.2 * mesh.mean_edge_length()));
    const LabelResult r = label(t, &mesh, {});
    std::map<std::string, std::string> got;
    for (const auto& a : r.report.assignments) got[a.fragment] = a.marker;
    EXPECT_EQ(got["*1"], "M22");
    EXPECT_EQ(got["*2"], "M23");
    EXPECT_EQ(got["*3"], "M00");
    EXPECT_EQ(got.count("*4"), 0u);
    ASSERT_EQ(r.report.rejections.size(), 1u);
    EXPECT_EQ(r.report.rejections[0].fragment, "*4");
    EXPECT_FALSE(r.report.rejections[0].reason.empty());
    ASSERT_EQ(r.take.num_unlabeled(), 1u);
    EXPECT_EQ(r.take.unlabeled_names()[0], "*4");
    EXPECT_EQ(r.take.flag(100, 14), kLabeled);
    EXPECT_FALSE(r.take.present(55, 14));  // the gap itself stays a gap
    EXPECT_NEAR((r.take.at(100, 14) - truth.at(100, 14)).norm(), 0.0, 1e-12);
    EXPECT_EQ(r.report.labeled_samples, 179u + 169u + 109u);
}

TEST(Labeling, BetterTotalFitWinsAContestedFragment) {
    // Two missing neighbors at once; one fragment belongs to 14. Marker 15
    // may also see it within the radius, but 14 fits over the whole span.
    const Take truth = testing::make_face_take(200);
    const MarkerMesh mesh = MarkerMesh::from_take(truth);
    Take t = truth;
    testing::fragment_after_gap(t, 14, 40, 50, 199, "*1");
    for (std::size_t f = 40; f < 200; ++f) t.at(f, 15).setConstant(std::nan(""));
    LabelOptions o;
    o.threshold_ratio = 1.2;  // wide enough that marker 15 is a candidate too
    const LabelResult r = label(t, &mesh, o);
    ASSERT_EQ(r.report.assignments.size(), 1u);
    EXPECT_EQ(r.report.assignments[0].marker, "M22");
}

TEST(Labeling, AContestedJoinReportsItsMarginOverTheRunnerUp) {
    const Take truth = testing::make_face_take(200);
    const MarkerMesh mesh = MarkerMesh::from_take(truth);
    Take t = truth;
    testing::fragment_after_gap(t, 14, 40, 50, 199, "*1");
    for (std::size_t f = 40; f < 200; ++f) t.at(f, 15).setConstant(std::nan(""));
    LabelOptions o;
    o.threshold_ratio = 1.2;  // wide enough that marker 15 is a candidate too
    const LabelResult r = label(t, &mesh, o);
    EXPECT_EQ(r.report.units, "mm");
    ASSERT_EQ(r.report.assignments.size(), 1u);
    const LabelAssignment& a = r.report.assignments[0];
    EXPECT_EQ(a.marker, "M22");
    EXPECT_EQ(a.second_marker, "M23");
    // M23's estimate is about a mesh edge away from the fragment, M22's on it.
    EXPECT_GT(a.margin, 0.5 * mesh.mean_edge_length());
    EXPECT_LT(a.mean_distance, 0.1 * mesh.mean_edge_length());
}

TEST(Labeling, AnUncontestedJoinHasNoMargin) {
    const Take truth = testing::make_face_take(200);
    const MarkerMesh mesh = MarkerMesh::from_take(truth);
    Take t = truth;
    testing::fragment_after_gap(t, 14, 40, 50, 199, "*1");
    const LabelResult r = label(t, &mesh, {});
    ASSERT_EQ(r.report.assignments.size(), 1u);
    EXPECT_EQ(r.report.assignments[0].marker, "M22");
    EXPECT_EQ(r.report.assignments[0].second_marker, "");
    EXPECT_TRUE(std::isnan(r.report.assignments[0].margin));
}

TEST(Labeling, UndoesASwapBetweenNeighbors) {
    const Take truth = testing::make_face_take(120);
    const MarkerMesh mesh = MarkerMesh::from_take(truth);
    Take t = truth;
    for (std::size_t f = 30; f <= 45; ++f) {
        const Eigen::Vector3d a = t.at(f, 14);
        t.at(f, 14) = t.at(f, 15);
        t.at(f, 15) = a;
    }
    const LabelResult r = label(t, &mesh, {});
    ASSERT_EQ(r.report.swaps.size(), 1u);
    EXPECT_EQ(r.report.swaps[0].first, 30u);
    EXPECT_EQ(r.report.swaps[0].last, 45u);
    EXPECT_LT(testing::max_abs_diff(r.take, truth), 1e-12);
}

// A body take (c3d.org sample_34, 4921 frames, 40 markers) whose two medial
// knee markers pass within the swap threshold of each other's neighbour
// estimates once a gait cycle: the mesh joins the two legs, and its verdict
// there said "swapped" in 6 runs of 2-7 frames, where the captured
// trajectories run on unbroken (steps of 4-25 mm a frame) and exchanging
// them made breaks of 260 mm. A swap planted into the same take is undone.
TEST(Labeling, SwapIsUndoneOnlyWhereItMendsBreaksInTheTrajectories) {
    const std::string path = std::string(FACECAP_SHARED_DIR) + "/data/c3d-org-samples/sample_34/AlbertoINT.c3d";
    FACECAP_REQUIRE_SHARED(path);
    const Take captured = io::read(path);
    const LabelResult kept = label(captured, nullptr, {});
    EXPECT_TRUE(kept.report.swaps.empty());
    EXPECT_EQ(testing::max_abs_diff(kept.take, captured.without_unlabeled()), 0.0);

    Take planted = captured;
    const std::size_t r = planted.marker_index("pRightKneeMedEpicondyle");
    const std::size_t l = planted.marker_index("pLeftKneeMedEpicondyle");
    for (std::size_t f = 1000; f <= 1010; ++f) {
        const Eigen::Vector3d a = planted.at(f, r);
        planted.at(f, r) = planted.at(f, l);
        planted.at(f, l) = a;
    }
    const LabelResult undone = label(planted, nullptr, {});
    ASSERT_EQ(undone.report.swaps.size(), 1u);
    EXPECT_EQ(undone.report.swaps[0].first, 1000u);
    EXPECT_EQ(undone.report.swaps[0].last, 1010u);
    EXPECT_EQ(testing::max_abs_diff(undone.take, captured.without_unlabeled()), 0.0);
}

// numediart_03_rolling.c3d (a body take): LR_SK4 reappears at frame 2181
// beside LR_SK3, whose trajectory runs on unbroken (steps of 2-3 mm), and the
// neighbours said "swapped" from there to the take's end. Only LR_SK3 is
// captured on both sides of that start, and exchanging them would break its
// trajectory by 65 mm: the labels stay as captured.
TEST(Labeling, AMarkerReappearingBesideAnotherDoesNotHideThatOnesUnbrokenTrajectory) {
    const std::string path = std::string(FACECAP_SHARED_DIR) + "/data/real/body/numediart_03_rolling.c3d";
    FACECAP_REQUIRE_SHARED(path);
    const Take captured = io::read(path);
    const std::size_t sk3 = captured.marker_index("LR_SK3"), sk4 = captured.marker_index("LR_SK4");
    ASSERT_TRUE(captured.present(2180, sk3) && !captured.present(2180, sk4) && captured.present(2181, sk4));
    const LabelResult r = label(captured, nullptr, {});
    for (const SwapFix& s : r.report.swaps) ADD_FAILURE() << s.marker_a << " / " << s.marker_b << " " << s.first;
    EXPECT_EQ(testing::max_abs_diff(r.take, captured.without_unlabeled()), 0.0);
}

// The real Jaw take, in millimetres.

// The screened swap check (LabelOptions::swap_check_stride) against the
// check of every frame, on a real take with 1 mm noise, gaps, and swaps of
// 1 to 20 frames planted every 60 frames on mesh edges, the shortest ones
// too: the same swaps undone, the same take, and fewer frames looked at.
TEST(Labeling, ScreenedSwapCheckUndoesWhatTheCheckOfEveryFrameUndoes) {
    const Take truth = testing::animface_mm("Jaw");
    const MarkerMesh mesh = MarkerMesh::from_take(truth);
    std::mt19937 gen(11);
    Take t = testing::with_noise(truth, gen);
    std::vector<std::pair<std::size_t, std::size_t>> edges;
    for (std::size_t i = 0; i < mesh.num_markers(); ++i)
        for (const int j : mesh.neighbors(i))
            if (static_cast<std::size_t>(j) > i) edges.emplace_back(i, static_cast<std::size_t>(j));
    // Every other swap on one of the shortest quarter of the edges.
    std::vector<std::pair<std::size_t, std::size_t>> shortest = edges;
    auto length = [&](const std::pair<std::size_t, std::size_t>& e) {
        return (mesh.reference().row(static_cast<Eigen::Index>(e.first)) -
                mesh.reference().row(static_cast<Eigen::Index>(e.second)))
                .norm();
    };
    std::sort(shortest.begin(), shortest.end(), [&](const auto& a, const auto& b) { return length(a) < length(b); });
    shortest.resize(edges.size() / 4);
    std::size_t planted = 0;
    for (std::size_t f0 = 20, k = 0; f0 + 25 < t.num_frames(); f0 += 60, ++k) {
        const auto& pool = k % 2 ? shortest : edges;
        const auto e = pool[gen() % pool.size()];
        const std::size_t a = t.marker_index(mesh.names()[e.first]), b = t.marker_index(mesh.names()[e.second]);
        const std::size_t len = 1 + gen() % 20;
        for (std::size_t f = f0; f < f0 + len; ++f) {
            const Eigen::Vector3d p = t.at(f, a);
            t.at(f, a) = t.at(f, b);
            t.at(f, b) = p;
        }
        planted += len;
    }
    for (std::size_t f = 300; f < 340; ++f) t.at(f, 5).setConstant(std::nan(""));
    for (std::size_t f = 700; f < 703; ++f) t.at(f, 17).setConstant(std::nan(""));
    LabelOptions every, screened;
    every.swap_check_stride = 1;
    screened.swap_check_stride = 8;
    const LabelResult a = label(t, &mesh, every), b = label(t, &mesh, screened);
    EXPECT_EQ(a.report.swap_check_frames, t.num_frames());
    EXPECT_LT(b.report.swap_check_frames, t.num_frames() / 2);
    EXPECT_GT(a.report.swaps.size(), 15u);
    ASSERT_EQ(b.report.swaps.size(), a.report.swaps.size());
    for (std::size_t k = 0; k < a.report.swaps.size(); ++k) {
        EXPECT_EQ(b.report.swaps[k].marker_a, a.report.swaps[k].marker_a);
        EXPECT_EQ(b.report.swaps[k].marker_b, a.report.swaps[k].marker_b);
        EXPECT_EQ(b.report.swaps[k].first, a.report.swaps[k].first);
        EXPECT_EQ(b.report.swaps[k].last, a.report.swaps[k].last);
    }
    EXPECT_EQ(testing::max_abs_diff(a.take, b.take), 0.0);
    EXPECT_GT(planted, 200u);
    LabelOptions zero;
    zero.swap_check_stride = 0;
    EXPECT_THROW(label(t, &mesh, zero), std::invalid_argument);
}

// Expects the same swaps, assignments, rejections and take from a and b.
void expect_same_labeling(const LabelResult& a, const LabelResult& b) {
    EXPECT_EQ(b.report.swaps.size(), a.report.swaps.size());
    for (std::size_t k = 0; k < std::min(a.report.swaps.size(), b.report.swaps.size()); ++k) {
        EXPECT_EQ(a.report.swaps[k].first, b.report.swaps[k].first);
        EXPECT_EQ(a.report.swaps[k].last, b.report.swaps[k].last);
        EXPECT_EQ(a.report.swaps[k].marker_a, b.report.swaps[k].marker_a);
    }
    EXPECT_EQ(b.report.assignments.size(), a.report.assignments.size());
    for (std::size_t k = 0; k < std::min(a.report.assignments.size(), b.report.assignments.size()); ++k) {
        EXPECT_EQ(a.report.assignments[k].fragment, b.report.assignments[k].fragment);
        EXPECT_EQ(a.report.assignments[k].marker, b.report.assignments[k].marker);
        EXPECT_EQ(a.report.assignments[k].mean_distance, b.report.assignments[k].mean_distance);
    }
    EXPECT_EQ(b.report.rejections.size(), a.report.rejections.size());
    for (std::size_t k = 0; k < std::min(a.report.rejections.size(), b.report.rejections.size()); ++k) {
        EXPECT_EQ(a.report.rejections[k].fragment, b.report.rejections[k].fragment);
        EXPECT_EQ(a.report.rejections[k].reason, b.report.rejections[k].reason);
        EXPECT_EQ(a.report.rejections[k].nearest_marker, b.report.rejections[k].nearest_marker);
    }
    EXPECT_EQ(testing::max_abs_diff(a.take, b.take), 0.0);
}

// Labels `t` on 1 and on 4 threads, expects the same outcome from both, and
// returns the first.
LabelResult label_with_1_and_4_threads(const Take& t, const MarkerMesh& mesh) {
    LabelOptions one, four;
    one.threads = 1;
    four.threads = 4;
    LabelResult a = label(t, &mesh, one);
    expect_same_labeling(a, label(t, &mesh, four));
    return a;
}

TEST(Labeling, IncrementalRoundsEndAsRoundsThatRedoEverything) {
    // The real Jaw take, with 1 mm of noise, where every marker comes back
    // only as fragments after its first gap (as in the benchmark's long
    // takes): stretches of 20-600 frames between gaps of 2-12, some longer
    // than twice the labeling's 3 s window, and ghost points. The labeling
    // walks forward round after round; each round keeps what the joins
    // since cannot have changed, and must end where rounds that search and
    // judge everything again end.
    const Take truth = testing::animface_mm("Jaw");
    const MarkerMesh mesh = MarkerMesh::from_take(truth);
    std::mt19937 gen(2010);
    Take t = testing::with_noise(truth, gen);
    const std::size_t nf = t.num_frames();
    int n = 0;
    std::size_t longest = 0;
    for (std::size_t m = 0; m < t.num_markers(); ++m)
        for (std::size_t a = 10 + gen() % 200; a + 2 < nf;) {
            const std::size_t gap = 2 + gen() % 11, stretch = gen() % 4 == 0 ? 300 + gen() % 301 : 20 + gen() % 200;
            const std::size_t until = std::min(nf - 1, a + gap - 1 + stretch);
            testing::fragment_after_gap(t, m, a, a + gap - 1, until, "*" + std::to_string(++n));
            longest = std::max(longest, until - a - gap + 1);
            a = until + 1;
        }
    for (int g = 0; g < 20; ++g) {
        const std::size_t u = t.add_unlabeled("ghost" + std::to_string(g)), f0 = gen() % (nf - 40);
        const Eigen::Vector3d at = truth.at(f0, gen() % truth.num_markers()) + Eigen::Vector3d(15.0, -10.0, 5.0);
        for (std::size_t f = f0; f < f0 + 30; ++f) t.set_unlabeled_at(f, u, at + 0.2 * Eigen::Vector3d::Random());
    }
    const LabelResult a = label(t, &mesh, {}), b = detail::label_redoing_rounds(t, &mesh, {});
    expect_same_labeling(a, b);
    EXPECT_EQ(a.report.rounds, b.report.rounds);
    // The take is what the test says it is: many rounds, long stretches,
    // most fragments joined, the ghosts left.
    EXPECT_GT(a.report.rounds, 10);
    EXPECT_GT(longest, 2 * 180u);
    EXPECT_GT(a.report.assignments.size(), static_cast<std::size_t>(n) * 9 / 10);
    EXPECT_GE(a.report.rejections.size(), 20u);
}

TEST(Labeling, SwapsAreFoundTheSameWithAnyThreadCount) {
    // Swaps in several runs, checked across frames in parallel: the runs are
    // reported in the same order and the take undone identically.
    const Take truth = testing::make_face_take(200);
    const MarkerMesh mesh = MarkerMesh::from_take(truth);
    Take t = truth;
    const std::size_t pairs[3][4] = {{14, 15, 30, 45}, {3, 4, 90, 91}, {20, 21, 150, 199}};
    for (const auto& s : pairs)
        for (std::size_t f = s[2]; f <= s[3]; ++f) {
            const Eigen::Vector3d a = t.at(f, s[0]);
            t.at(f, s[0]) = t.at(f, s[1]);
            t.at(f, s[1]) = a;
        }
    const LabelResult a = label_with_1_and_4_threads(t, mesh);
    EXPECT_EQ(a.report.swaps.size(), 3u);
    EXPECT_LT(testing::max_abs_diff(a.take, truth), 1e-12);
}

TEST(Labeling, FragmentsAreAssignedTheSameWithAnyThreadCount) {
    // The probe frames and the whole-span checks run in parallel; the
    // assignments, their order and the rejections do not depend on it.
    const Take truth = testing::make_face_take(400, 3.0);
    const MarkerMesh mesh = MarkerMesh::from_take(truth);
    Take t = truth;
    testing::fragment_after_gap(t, 14, 50, 60, 399, "*1");
    testing::fragment_after_gap(t, 15, 55, 70, 200, "*2");
    testing::fragment_after_gap(t, 0, 100, 130, 399, "*3");
    testing::fragment_after_gap(t, 7, 150, 152, 300, "*4");
    testing::fragment_after_gap(t, 22, 10, 30, 399, "*5");
    const std::size_t g = t.add_unlabeled("*6");
    for (std::size_t f = 80; f < 120; ++f)
        t.set_unlabeled_at(f, g, truth.at(f, 20) + Eigen::Vector3d(0.0, 0.0, 1.2 * mesh.mean_edge_length()));
    const LabelResult a = label_with_1_and_4_threads(t, mesh);
    EXPECT_EQ(a.report.assignments.size(), 5u);
    ASSERT_EQ(a.report.rejections.size(), 1u);
    EXPECT_EQ(a.report.rejections[0].fragment, "*6");
    EXPECT_LT(testing::max_abs_diff(a.take, truth), 1e-12);
    // The fragment nobody took comes back as it was, span and all.
    ASSERT_EQ(a.take.num_unlabeled(), 1u);
    EXPECT_EQ(a.take.unlabeled_names()[0], "*6");
    EXPECT_EQ(a.take.unlabeled_span(0).first, 80u);
    EXPECT_EQ(a.take.unlabeled_span(0).length, 40u);
}

TEST(Labeling, JoinsAChainOfFragmentsRoundAfterRound) {
    // After its first gap every marker comes back only as fragments, one per
    // stretch between gaps (the benchmark's long takes): a fragment can be
    // judged only once its neighbours' fragments around it are joined, so
    // the labeling walks forward in time, round after round.
    const Take truth = testing::make_face_take(1500, 3.0);
    const MarkerMesh mesh = MarkerMesh::from_take(truth);
    Take t = truth;
    std::map<std::string, std::string> expect;
    int n = 0;
    for (std::size_t m = 0; m < t.num_markers(); ++m) {
        // Gaps of 4 frames every 150 frames, staggered by marker.
        const std::size_t start = 40 + 7 * m;
        for (std::size_t a = start; a < 1500; a += 150) {
            const std::size_t until = std::min<std::size_t>(a + 149, 1499);
            const std::string name = "*" + std::to_string(++n);
            testing::fragment_after_gap(t, m, a, a + 3, until, name);
            expect[name] = t.names()[m];
        }
    }
    const LabelResult r = label(t, &mesh, {});
    std::map<std::string, std::string> got;
    for (const auto& a : r.report.assignments) got[a.fragment] = a.marker;
    EXPECT_EQ(got, expect);
    EXPECT_GT(r.report.rounds, 3);
    EXPECT_EQ(r.take.num_unlabeled(), 0u);
    // Everything but the gaps themselves is back, exactly.
    std::size_t missing = 0;
    for (std::size_t f = 0; f < 1500; ++f)
        for (std::size_t m = 0; m < t.num_markers(); ++m) {
            if (!r.take.present(f, m)) {
                ++missing;
                continue;
            }
            EXPECT_EQ(r.take.at(f, m), truth.at(f, m));
        }
    EXPECT_EQ(missing, 4u * static_cast<std::size_t>(n));
}

TEST(Labeling, ALongFragmentIsJudgedAgainWhenItsNeighboursAreJoinedInItsMiddle) {
    // Marker 14 comes back as one fragment over frames 110-2899 (23 s). Its
    // neighbours are missing over 110-1199, come back as fragments over
    // 1200-2599 and are labeled after that: at first only 11% of the long
    // fragment can be checked (too little evidence), until the neighbours'
    // fragments are joined, more than the labeling's 3 s window after the
    // long fragment starts. The round after, the long fragment's window has
    // changed and it must be judged again, and joined.
    const Take truth = testing::make_face_take(3000, 3.0);
    const MarkerMesh mesh = MarkerMesh::from_take(truth);
    Take t = truth;
    testing::fragment_after_gap(t, 14, 100, 109, 2899, "*long");
    std::map<std::string, std::string> expect{{"*long", t.names()[14]}};
    for (const int k : mesh.neighbors(14)) {
        const std::size_t m = t.marker_index(mesh.names()[static_cast<std::size_t>(k)]);
        const std::string name = "*" + t.names()[m];
        testing::fragment_after_gap(t, m, 110, 1199, 2599, name);
        expect[name] = t.names()[m];
    }
    for (const bool incremental : {true, false}) {
        const LabelResult r = incremental ? label(t, &mesh, {}) : detail::label_redoing_rounds(t, &mesh, {});
        std::map<std::string, std::string> got;
        for (const auto& a : r.report.assignments) got[a.fragment] = a.marker;
        EXPECT_EQ(got, expect) << "incremental " << incremental;
        EXPECT_EQ(r.report.rounds, 3u) << "incremental " << incremental;  // the neighbours, the long one, none
    }
}

TEST(Labeling, CleanTakeIsLeftAlone) {
    const Take truth = testing::make_face_take(60, 2.0);
    const LabelResult r = label(truth, nullptr, {});
    EXPECT_TRUE(r.report.assignments.empty());
    EXPECT_TRUE(r.report.swaps.empty());
    EXPECT_EQ(testing::max_abs_diff(r.take, truth), 0.0);
}

}  // namespace
}  // namespace facecap_pcl
