// SPDX-License-Identifier: MIT
// facecap_pcl tests: the Take model and its point-cloud view.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <random>

#include "facecap_pcl/point_cloud.h"
#include "facecap_pcl/take.h"
#include "test_util.h"

namespace facecap_pcl {
namespace {

TEST(Take, NewTakeIsAllMissingNotZero) {
    Take t(3, {"A", "B"}, 60.0);
    ASSERT_EQ(t.positions().size(), 3u * 2u * 3u);
    for (double v : t.positions()) EXPECT_TRUE(std::isnan(v));
    EXPECT_EQ(t.count_present(), 0u);
    EXPECT_DOUBLE_EQ(t.duration_s(), 0.05);
}

TEST(Take, RejectsDuplicateAndEmptyNames) {
    EXPECT_THROW(Take(1, {"A", "A"}, 60.0), std::invalid_argument);
    EXPECT_THROW(Take(1, {"A", ""}, 60.0), std::invalid_argument);
    try {
        Take(1, {"Chin", "Chin"}, 60.0);
        FAIL();
    } catch (const std::invalid_argument& e) {
        EXPECT_NE(std::string(e.what()).find("Chin"), std::string::npos);
    }
}

TEST(Take, RejectsMarkerNamesThatMarkUnlabeledFragments) {
    EXPECT_THROW(Take(1, {"*3", "A"}, 60.0), std::invalid_argument);
    Take t(1, {"A", "B"}, 60.0);
    EXPECT_THROW(t.rename_marker(0, "*1"), std::invalid_argument);
    t.set_unlabeled(std::vector<double>(3, 1.0), {"*1"});  // fragments may
    EXPECT_EQ(t.unlabeled_names()[0], "*1");
}

TEST(Take, CheckCoordinatesNamesMarkerFrameAndValue) {
    Take t(3, {"A", "Chin"}, 60.0, "m");
    for (double& v : t.positions()) v = 1.0;
    t.at(0, 0) = Eigen::Vector3d::Constant(std::nan(""));  // missing samples are skipped
    EXPECT_NO_THROW(check_coordinates(t, "clean"));
    t.at(2, 1) = Eigen::Vector3d(0.0, 2e6, 0.0);  // 2000 km in metres: beyond the 1e6 m limit
    try {
        check_coordinates(t, "clean");
        FAIL();
    } catch (const std::invalid_argument& e) {
        const std::string msg = e.what();
        EXPECT_NE(msg.find("clean: marker 'Chin' at frame 2 has coordinate 2000000 m, beyond the +-1000000 m"),
                  std::string::npos)
                << msg;
    }
    t.at(2, 1) = Eigen::Vector3d(0.0, 9e5, 0.0);  // 900 km: allowed
    EXPECT_NO_THROW(check_coordinates(t, "clean"));
    std::vector<double> un(3 * 3, std::nan(""));
    un[1 * 3 + 0] = -1e300;  // frame 1, fragment 0: a point only with all three coordinates
    un[1 * 3 + 1] = un[1 * 3 + 2] = 0.0;
    t.set_unlabeled(un, {"*7"});
    EXPECT_THROW(check_coordinates(t, "label"), std::invalid_argument);
    const double frame[6] = {1.0, 2.0, 3.0, 4.0, 1e10, 6.0};
    EXPECT_NO_THROW(check_coordinates(frame, 1, "mm", {"A"}, "push"));
    EXPECT_THROW(check_coordinates(frame, 2, "mm", {"A", "B"}, "push"), std::invalid_argument);
}

TEST(Take, CheckCoordinatesFindsTheFirstBadSampleOfALongTake) {
    // Many blocks of the screening scan: missing points (one coordinate not
    // finite, beside a huge one) are skipped, and the first bad sample in
    // frame order is the one named, a fragment's where it comes first.
    Take t(2000, {"M0", "M1", "M2", "M3", "M4"}, 120.0, "mm");
    for (double& v : t.positions()) v = 10.0;
    const double inf = std::numeric_limits<double>::infinity();
    t.at(100, 2) = Eigen::Vector3d(inf, 5e12, 0.0);
    t.at(300, 1) = Eigen::Vector3d(std::nan(""), -5e12, 0.0);
    EXPECT_NO_THROW(check_coordinates(t, "clean"));
    t.at(1800, 0) = Eigen::Vector3d(0.0, 0.0, 3e9);
    t.at(1500, 3) = Eigen::Vector3d(-2e9, 0.0, 0.0);
    auto message = [](const Take& take) {
        try {
            check_coordinates(take, "clean");
        } catch (const std::invalid_argument& e) {
            return std::string(e.what());
        }
        return std::string("no error");
    };
    EXPECT_NE(message(t).find("marker 'M3' at frame 1500 has coordinate -2000000000 mm"), std::string::npos)
            << message(t);
    std::vector<double> un(3 * 2000, 1.0);
    un[3 * 1700] = 7e9;  // after the marker's: the marker is named
    t.set_unlabeled(un, {"*1"});
    EXPECT_NE(message(t).find("marker 'M3' at frame 1500"), std::string::npos) << message(t);
    un[3 * 1700] = 1.0;
    un[3 * 1200 + 2] = 7e9;  // before it: the fragment is
    t.set_unlabeled(un, {"*1"});
    EXPECT_NE(message(t).find("unlabeled fragment '*1' at frame 1200"), std::string::npos) << message(t);
}

TEST(Take, LargeTakesAreCreatedAndCopiedWhole) {
    // Large enough (29 MB of positions) for their pages to be faulted in
    // ahead of the fill and the copy (detail::prefault).
    std::vector<std::string> names;
    for (int k = 0; k < 30; ++k) names.push_back("M" + std::to_string(k));
    Take t(40000, names, 120.0, "mm");
    std::size_t nan = 0;
    for (const double v : t.positions()) nan += std::isnan(v);
    EXPECT_EQ(nan, t.positions().size());
    for (std::size_t k = 0; k < t.positions().size(); ++k) t.positions()[k] = static_cast<double>(k % 977) - 400.0;
    t.at(39999, 29).setConstant(std::nan(""));
    for (std::size_t k = 0; k < t.flags().size(); ++k) t.flags()[k] = static_cast<std::uint8_t>(k % 7);
    const Take c = t.without_unlabeled();
    ASSERT_EQ(c.positions().size(), t.positions().size());
    std::size_t differ = 0;
    for (std::size_t k = 0; k < t.positions().size(); ++k) {
        const double a = t.positions()[k], b = c.positions()[k];
        differ += !(a == b || (std::isnan(a) && std::isnan(b)));
    }
    EXPECT_EQ(differ, 0u);
    EXPECT_EQ(c.flags(), t.flags());
}

TEST(Take, FragmentsKeepOnlyTheirSpans) {
    const double nan = std::nan("");
    Take t(1000, {"A"}, 120.0);
    // Samples at frames 400..405, NaN at both ends and one hole inside.
    std::vector<double> xyz = {nan, nan, nan, 1, 2, 3, 4, 5, 6, nan, nan, nan, 7, 8, 9, nan, nan, nan};
    const std::size_t u = t.add_unlabeled("*1", 399, xyz);
    const Take::Span sp = t.unlabeled_span(u);
    EXPECT_EQ(sp.first, 400u);
    EXPECT_EQ(sp.length, 4u);  // trimmed to its present samples, the hole kept
    EXPECT_EQ(t.unlabeled_samples(), 4u);
    EXPECT_TRUE(t.unlabeled_present(400, u));
    EXPECT_FALSE(t.unlabeled_present(402, u));
    EXPECT_FALSE(t.unlabeled_present(399, u));
    EXPECT_FALSE(t.unlabeled_present(999, u));
    EXPECT_EQ(t.unlabeled_at(403, u), Eigen::Vector3d(7, 8, 9));
    EXPECT_TRUE(t.unlabeled_at(10, u).array().isNaN().all());
    // Writing outside the span grows it, on either side.
    t.set_unlabeled_at(396, u, Eigen::Vector3d(0, 0, 1));
    t.set_unlabeled_at(410, u, Eigen::Vector3d(0, 0, 2));
    EXPECT_EQ(t.unlabeled_span(u).first, 396u);
    EXPECT_EQ(t.unlabeled_span(u).length, 15u);
    EXPECT_EQ(t.unlabeled_at(401, u), Eigen::Vector3d(4, 5, 6));
    EXPECT_EQ(t.unlabeled_at(410, u), Eigen::Vector3d(0, 0, 2));
    EXPECT_FALSE(t.unlabeled_present(405, u));
    // Dense and back: the same samples.
    const std::vector<double> dense = t.unlabeled_dense();
    ASSERT_EQ(dense.size(), 1000u * 3);
    Take d(1000, {"A"}, 120.0);
    d.set_unlabeled(dense, {"*1"});
    EXPECT_EQ(d.unlabeled_span(0).first, 396u);
    EXPECT_EQ(d.unlabeled_span(0).length, 15u);
    for (std::size_t f = 0; f < 1000; ++f) EXPECT_EQ(d.unlabeled_present(f, 0), t.unlabeled_present(f, u)) << f;
    // An empty fragment holds nothing; the take still names it.
    const std::size_t e = t.add_unlabeled("");
    EXPECT_EQ(t.unlabeled_span(e).length, 0u);
    EXPECT_FALSE(t.unlabeled_present(0, e));
    EXPECT_EQ(t.num_unlabeled(), 2u);
}

TEST(Take, FragmentErrorsNameTheFragment) {
    Take t(10, {"A"}, 120.0);
    for (double& v : t.positions()) v = 1.0;
    t.add_unlabeled("*1", 0, {1, 2, 3});
    auto message = [&](const std::string& name, std::size_t first, std::vector<double> xyz) {
        try {
            t.add_unlabeled(name, first, std::move(xyz));
        } catch (const std::invalid_argument& e) {
            return std::string(e.what());
        }
        return std::string();
    };
    EXPECT_EQ(message("*1", 2, {1, 2, 3}), "duplicate unlabeled name '*1'");
    EXPECT_EQ(message("*2", 8, std::vector<double>(9, 1.0)),
              "unlabeled fragment '*2' spans frames 8 to 10, past the take's 10 frames");
    EXPECT_EQ(message("*3", 0, {1, 2}), "unlabeled fragment '*3' has 2 values, not a multiple of 3 (length x 3)");
    EXPECT_EQ(t.num_unlabeled(), 1u);  // nothing was added by the refusals
    // Empty names may repeat (C3D points with no label).
    t.add_unlabeled("", 1, {1, 1, 1});
    t.add_unlabeled("", 2, {1, 1, 1});
    EXPECT_EQ(t.num_unlabeled(), 3u);
    EXPECT_EQ(t.without_unlabeled().num_unlabeled(), 0u);
    EXPECT_EQ(t.without_unlabeled().positions(), t.positions());
}

TEST(Take, ThousandsOfFragmentsCostTheirSamples) {
    // 20000 fragments of 10 frames over 100000 frames: 200000 samples, not
    // the 2e9 a frames x fragments array would hold.
    Take t(100005, {"A"}, 120.0);
    for (std::size_t u = 0; u < 20000; ++u)
        t.add_unlabeled("*" + std::to_string(u), 5 * u, std::vector<double>(30, 1.0));
    EXPECT_EQ(t.num_unlabeled(), 20000u);
    EXPECT_EQ(t.unlabeled_samples(), 200000u);
    EXPECT_TRUE(t.unlabeled_present(5 * 19999 + 9, 19999));
    EXPECT_FALSE(t.unlabeled_present(5 * 19999 + 10, 19999));
}

TEST(Take, RejectsBadRateAndUnits) {
    EXPECT_THROW(Take(1, {"A"}, 0.0), std::invalid_argument);
    EXPECT_THROW(Take(1, {"A"}, std::nan("")), std::invalid_argument);
    EXPECT_THROW(Take(1, {"A"}, 60.0, "furlong"), std::invalid_argument);
}

TEST(Take, FrameMapIsAViewOfTheBuffer) {
    Take t(2, {"A", "B"}, 60.0);
    t.frame(1)(1, 2) = 42.0;
    EXPECT_EQ(t.positions()[(1 * 2 + 1) * 3 + 2], 42.0);
    EXPECT_EQ(t.frame(1).data(), t.positions_data() + 6);
    EXPECT_THROW(t.frame(2), std::out_of_range);
}

TEST(Take, UnitConversionScalesPositionsAndFragments) {
    Take t = testing::make_gappy_take();
    Take cm = t.to_units("centimeter");
    EXPECT_EQ(cm.units(), "cm");
    EXPECT_DOUBLE_EQ(cm.at(20, 2).x(), t.at(20, 2).x() / 10.0);
    EXPECT_DOUBLE_EQ(cm.unlabeled_at(12, 0).y(), t.unlabeled_at(12, 0).y() / 10.0);
    EXPECT_TRUE(testing::same_missing(t, cm));
    Take back = cm.to_units("mm");
    EXPECT_NEAR(testing::max_abs_diff(t, back), 0.0, 1e-12);
}

TEST(Take, NormalizesUnitSpellings) {
    EXPECT_EQ(normalize_units("centimeter (Maya currentUnit -l centimeter)"), "cm");
    EXPECT_EQ(normalize_units("MM"), "mm");
    EXPECT_EQ(normalize_units("metres"), "m");
    EXPECT_THROW(normalize_units(""), std::invalid_argument);
}

TEST(Take, FindsGapsWithInteriorAndEdgeKinds) {
    Take t = testing::make_gappy_take();
    std::vector<Gap> gaps = find_gaps(t);
    ASSERT_EQ(gaps.size(), 2u);
    EXPECT_EQ(gaps[0].marker, 1u);
    EXPECT_EQ(gaps[0].first, 10u);
    EXPECT_EQ(gaps[0].length, 5u);
    EXPECT_TRUE(gaps[0].interior);
    EXPECT_EQ(gaps[1].marker, 3u);
    EXPECT_EQ(gaps[1].first, 0u);
    EXPECT_EQ(gaps[1].length, 3u);
    EXPECT_FALSE(gaps[1].interior);
}

// The whole-take scan (frame by frame) agrees with the per-marker one, gap
// for gap and in order, with gaps at both ends and whole missing markers.
TEST(Take, FindsTheSameGapsWholeTakeAsMarkerByMarker) {
    Take t = testing::make_face_take(300);
    std::mt19937 rng(7);
    std::uniform_int_distribution<std::size_t> frame(0, 299), marker(0, t.num_markers() - 1), len(1, 40);
    for (int k = 0; k < 80; ++k) {
        const std::size_t m = marker(rng), f = frame(rng), l = len(rng);
        for (std::size_t g = f; g < std::min<std::size_t>(300, f + l); ++g) t.at(g, m).setConstant(std::nan(""));
    }
    for (std::size_t g = 0; g < 300; ++g) t.at(g, 2).setConstant(std::nan(""));
    for (std::size_t g = 290; g < 300; ++g) t.at(g, 5).setConstant(std::nan(""));
    std::vector<Gap> each;
    for (std::size_t m = 0; m < t.num_markers(); ++m) {
        const std::vector<Gap> g = find_gaps(t, m);
        each.insert(each.end(), g.begin(), g.end());
    }
    const std::vector<Gap> all = find_gaps(t);
    ASSERT_EQ(all.size(), each.size());
    ASSERT_GT(all.size(), 40u);
    for (std::size_t k = 0; k < all.size(); ++k) {
        EXPECT_EQ(all[k].marker, each[k].marker) << k;
        EXPECT_EQ(all[k].first, each[k].first) << k;
        EXPECT_EQ(all[k].length, each[k].length) << k;
        EXPECT_EQ(all[k].interior, each[k].interior) << k;
    }
}

TEST(Take, FlagsFollowPresence) {
    Take t = testing::make_gappy_take();
    EXPECT_EQ(t.flag(12, 1), 0);
    EXPECT_EQ(t.flag(12, 0), kCaptured);
}

// A 10-frame, 3-marker take whose every value tells where it came from
// (frame * 100 + marker * 10 + axis), with flags, residuals, a warning,
// a source and three fragments: over frames 2-4, 7-9 and 8 only.
Take make_labeled_take() {
    Take t(10, {"A", "B", "C"}, 120.0, "cm", 5);
    for (std::size_t f = 0; f < 10; ++f)
        for (std::size_t m = 0; m < 3; ++m) {
            t.at(f, m) = Eigen::Vector3d(f * 100.0 + m * 10.0, f * 100.0 + m * 10.0 + 1, f * 100.0 + m * 10.0 + 2);
            t.flags()[f * 3 + m] = static_cast<std::uint8_t>(m + 1);
        }
    t.residuals().resize(30);
    for (std::size_t k = 0; k < 30; ++k) t.residuals()[k] = static_cast<double>(k);
    t.add_unlabeled("*1", 2, std::vector<double>(9, 1.0));
    t.add_unlabeled("*2", 7, {7, 7, 7, 8, 8, 8, 9, 9, 9});
    t.add_unlabeled("*3", 8, {8, 8, 8});
    t.add_warning("label 'A' was duplicated");
    t.set_source_path("take.c3d");
    return t;
}

TEST(Take, SliceFramesKeepsTheRangeAndWhatDescribesIt) {
    const Take t = make_labeled_take();
    const Take s = t.slice_frames(3, 8);
    ASSERT_EQ(s.num_frames(), 5u);
    EXPECT_EQ(s.names(), t.names());
    EXPECT_EQ(s.first_frame(), 8);  // 5 + 3
    EXPECT_DOUBLE_EQ(s.rate(), 120.0);
    EXPECT_EQ(s.units(), "cm");
    EXPECT_EQ(s.source_path(), "take.c3d");
    EXPECT_EQ(s.warnings(), t.warnings());
    EXPECT_DOUBLE_EQ(s.at(0, 2).y(), 321.0);  // frame 3, marker C, axis y
    EXPECT_DOUBLE_EQ(s.at(4, 0).x(), 700.0);
    EXPECT_EQ(s.flag(4, 1), 2);
    ASSERT_TRUE(s.has_residuals());
    EXPECT_DOUBLE_EQ(s.residuals()[0], 9.0);       // frame 3, marker A
    EXPECT_DOUBLE_EQ(s.residuals().back(), 23.0);  // frame 7, marker C
    // *1 (frames 2-4) is cut to frames 3-4, *2 (7-9) to 7, *3 (8) falls outside.
    ASSERT_EQ(s.unlabeled_names(), (std::vector<std::string>{"*1", "*2"}));
    EXPECT_EQ(s.unlabeled_span(0).first, 0u);
    EXPECT_EQ(s.unlabeled_span(0).length, 2u);
    EXPECT_EQ(s.unlabeled_span(1).first, 4u);
    EXPECT_EQ(s.unlabeled_span(1).length, 1u);
    EXPECT_DOUBLE_EQ(s.unlabeled_at(4, 1).z(), 7.0);
}

TEST(Take, SliceFramesOfTheWholeTakeOrNoneAndOutOfRange) {
    const Take t = make_labeled_take();
    const Take all = t.slice_frames(0, 10);
    EXPECT_EQ(all.positions(), t.positions());
    EXPECT_EQ(all.num_unlabeled(), 3u);
    const Take none = t.slice_frames(10, 10);
    EXPECT_EQ(none.num_frames(), 0u);
    EXPECT_EQ(none.num_unlabeled(), 0u);
    EXPECT_THROW(t.slice_frames(4, 3), std::out_of_range);
    EXPECT_THROW(t.slice_frames(0, 11), std::out_of_range);
}

TEST(Take, SelectMarkersInTheGivenOrder) {
    const Take t = make_labeled_take();
    const Take s = t.select_markers({"C", "A"});
    ASSERT_EQ(s.names(), (std::vector<std::string>{"C", "A"}));
    ASSERT_EQ(s.num_frames(), 10u);
    EXPECT_DOUBLE_EQ(s.at(6, 0).x(), 620.0);
    EXPECT_DOUBLE_EQ(s.at(6, 1).z(), 602.0);
    EXPECT_EQ(s.flag(6, 0), 3);
    EXPECT_EQ(s.flag(6, 1), 1);
    EXPECT_DOUBLE_EQ(s.residuals()[6 * 2 + 0], 6 * 3 + 2.0);
    EXPECT_EQ(s.unlabeled_names(), t.unlabeled_names());
    EXPECT_EQ(s.unlabeled_samples(), t.unlabeled_samples());
    EXPECT_EQ(s.first_frame(), 5);
    EXPECT_EQ(s.warnings(), t.warnings());
}

TEST(Take, SelectMarkersNamesAnUnknownOrRepeatedMarker) {
    const Take t = make_labeled_take();
    for (const std::vector<std::string>& names :
         {std::vector<std::string>{"A", "Nose"}, std::vector<std::string>{"B", "B"}}) {
        try {
            t.select_markers(names);
            FAIL() << names[1];
        } catch (const std::invalid_argument& e) {
            EXPECT_NE(std::string(e.what()).find("'" + names[1] + "'"), std::string::npos) << e.what();
        }
    }
}

TEST(PointCloud, HoldsPresentMarkersWithTheirIds) {
    Take t = testing::make_gappy_take();
    FrameCloud fc = frame_point_cloud(t, 12);
    ASSERT_EQ(fc.cloud->size(), 3u);
    EXPECT_EQ(fc.ids, (std::vector<int>{0, 2, 3}));
    EXPECT_FLOAT_EQ((*fc.cloud)[1].x, static_cast<float>(t.at(12, 2).x()));
    FrameCloud un = unlabeled_point_cloud(t, 12);
    ASSERT_EQ(un.cloud->size(), 1u);
    EXPECT_EQ(unlabeled_point_cloud(t, 30).cloud->size(), 0u);
    EXPECT_THROW(frame_point_cloud(t, 50), std::out_of_range);
}

}  // namespace
}  // namespace facecap_pcl
