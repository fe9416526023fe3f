// SPDX-License-Identifier: MIT
// facecap_pcl tests: the provenance a written C3D keeps (io/c3d.cpp):
// residuals that tell filled samples (0) from measured ones (positive) and
// gaps (negative).
#include <ezc3d/Parameter.h>
#include <ezc3d/Parameters.h>
#include <ezc3d/ezc3d.h>
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <cstring>
#include <fstream>
#include <iterator>
#include <string>
#include <vector>

#include "facecap_pcl/io/io.h"
#include "io/c3d_private.h"
#include "test_util.h"

namespace facecap_pcl {
namespace {

using testing::TempDir;

// A gappy take whose samples carry every kind of flag, in runs long and short.
Take flagged_take(std::size_t frames = 9000) {
    Take t = testing::make_gappy_take(frames);
    t.mark_present_as_captured();
    const std::size_t m = t.num_markers();
    for (std::size_t f = 0; f < frames; ++f)
        for (std::size_t j = 0; j < m; ++j) {
            std::uint8_t& v = t.flags()[f * m + j];
            if (!v) continue;
            if (f % 97 < 5)
                v = kFilled;
            else if (j == 1 && f % 13 == 0)
                v = kCaptured | kFiltered;
            else if (j == 2 && f > 4500)
                v = kLabeled;
        }
    return t;
}

// The fourth float of marker j at frame f of a file we wrote (every point 16 bytes).
float fourth_word(const std::string& file, std::size_t points, std::size_t f, std::size_t j) {
    std::ifstream in(file, std::ios::binary);
    const std::string b((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    const std::size_t data_at = (static_cast<unsigned char>(b[16]) | static_cast<unsigned char>(b[17]) << 8) - 1;
    float v = 0.0f;
    std::memcpy(&v, b.data() + data_at * 512 + (f * points + j) * 16 + 12, sizeof v);
    return v;
}

TEST(C3dFlags, ResidualsTellFilledFromMeasured) {
    Take t = flagged_take(200);
    const std::size_t m = t.num_markers();
    t.residuals().assign(t.num_frames() * m, 0.4);
    t.residuals()[1] = 37.9;
    t.residuals()[2] = 300.0;
    TempDir dir;
    io::write_c3d(t, dir.file("r.c3d"));
    std::size_t filled = 0, measured = 0, gaps = 0;
    for (std::size_t f = 0; f < t.num_frames(); ++f)
        for (std::size_t j = 0; j < m; ++j) {
            const float w = fourth_word(dir.file("r.c3d"), m + t.num_unlabeled(), f, j);
            const std::uint8_t v = t.flags()[f * m + j];
            if (!t.present(f, j)) {
                gaps += w == -1.0f;
            } else if (v & kFilled) {
                filled += w == 0.0f;
            } else {
                const unsigned b = f == 0 && j == 1 ? 37 : f == 0 && j == 2 ? 127 : 1;
                measured += w == static_cast<float>(b << 8 | b);
            }
        }
    std::size_t want_filled = 0, want_gaps = 0;
    for (std::size_t i = 0; i < t.flags().size(); ++i) {
        want_gaps += t.flags()[i] == 0;
        want_filled += (t.flags()[i] & kFilled) != 0;
    }
    EXPECT_GT(want_filled, 0u);
    EXPECT_GT(want_gaps, 0u);
    EXPECT_EQ(gaps, want_gaps);
    EXPECT_EQ(filled, want_filled);
    EXPECT_EQ(measured, t.flags().size() - want_filled - want_gaps);
}

}  // namespace
}  // namespace facecap_pcl
