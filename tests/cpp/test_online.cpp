// SPDX-License-Identifier: MIT
// facecap_pcl tests: the frame-by-frame cleaner.
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>

#include "facecap_pcl/online.h"

namespace facecap_pcl {
namespace {

// A small face-like cloud of 12 markers.
Take reference_take(std::size_t frames) {
    std::vector<std::string> names;
    for (int i = 0; i < 12; ++i) names.push_back("m" + std::to_string(i));
    Take t(frames, names, 60.0, "mm");
    for (std::size_t f = 0; f < frames; ++f)
        for (int i = 0; i < 12; ++i) {
            const double a = 0.5 * i;
            t.at(f, static_cast<std::size_t>(i)) =
                    Eigen::Vector3d(40 * std::cos(a), 30 * std::sin(a) + (i % 3) * 10, 10 * std::cos(2 * a));
        }
    return t;
}

TEST(OnlineCleaner, LatencyIsTheLookaheadAndRigidMotionPassesExactly) {
    const Take ref = reference_take(1);
    OnlineOptions o;
    o.lookahead = 5;
    o.history = 4;
    OnlineCleaner oc(ref, o);
    std::vector<std::vector<double>> sent;
    int got = 0;
    for (int f = 0; f < 40; ++f) {
        const Eigen::Matrix3d r = Eigen::AngleAxisd(0.03 * f, Eigen::Vector3d::UnitY()).toRotationMatrix();
        std::vector<double> frame(12 * 3);
        for (int i = 0; i < 12; ++i) {
            const Eigen::Vector3d p = r * ref.at(0, static_cast<std::size_t>(i)) + Eigen::Vector3d(f, 0, 0);
            for (int c = 0; c < 3; ++c) frame[static_cast<std::size_t>(3 * i + c)] = p(c);
        }
        sent.push_back(frame);
        const auto out = oc.push(frame.data());
        ASSERT_EQ(out.has_value(), f >= 5) << f;
        if (!out) continue;
        EXPECT_EQ(out->index, f - 5);
        for (std::size_t k = 0; k < frame.size(); ++k)
            EXPECT_NEAR(out->positions[k], sent[static_cast<std::size_t>(out->index)][k], 1e-9);
        ++got;
    }
    EXPECT_EQ(got + static_cast<int>(oc.flush().size()), 40);
}

TEST(OnlineCleaner, RejectsBadOptions) {
    const Take ref = reference_take(1);
    OnlineOptions o;
    o.lookahead = -1;
    EXPECT_THROW(OnlineCleaner(ref, o), std::invalid_argument);
    o = {};
    o.label_radius = 0.0;
    EXPECT_THROW(OnlineCleaner(ref, o), std::invalid_argument);
    o = {};
    o.frame_method = "bogus";
    EXPECT_THROW(OnlineCleaner(ref, o), std::invalid_argument);
}

}  // namespace
}  // namespace facecap_pcl
