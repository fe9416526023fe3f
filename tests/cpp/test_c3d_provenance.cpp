// SPDX-License-Identifier: MIT
// facecap_pcl tests: the provenance a written C3D keeps (io/c3d.cpp,
// io/c3d_flags.h): flags back exactly from our own reader, a
// group that does not fit the take ignored with a warning, and residuals that
// tell filled samples (0) from measured ones (positive) and gaps (negative).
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
#include "io/c3d_flags.h"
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

TEST(C3dFlags, RunsRoundTrip) {
    std::vector<std::uint8_t> flags(10000 * 3, kCaptured);
    for (std::size_t i = 0; i < flags.size(); i += 7) flags[i] = kFilled | kFiltered;
    for (std::size_t i = 5000 * 3; i < 9500 * 3; ++i) flags[i] = 0;  // a run longer than 4095 frames
    const std::vector<std::uint16_t> words = io::encode_flag_runs(flags, 10000, 3);
    ASSERT_FALSE(words.empty());
    std::vector<std::uint8_t> back;
    EXPECT_EQ(io::decode_flag_runs(words, 10000, 3, back), "");
    EXPECT_EQ(back, flags);
    std::vector<std::uint16_t> padded = words;
    padded.resize(words.size() + 40, 0);
    EXPECT_EQ(io::decode_flag_runs(padded, 10000, 3, back), "");
    EXPECT_EQ(back, flags);
    EXPECT_EQ(io::decode_flag_runs(words, 10000, 3, back, 6000), "");
    EXPECT_EQ(back, std::vector<std::uint8_t>(flags.begin(), flags.begin() + 6000 * 3));
}

TEST(C3dFlags, RunsRefuseWhatTheyCannotHold) {
    std::vector<std::uint8_t> flags(100, kCaptured);
    EXPECT_EQ(io::encode_flag_runs(flags, 100, 1).size(), 1u);
    flags[3] = 16;  // a bit SampleFlag does not have
    EXPECT_TRUE(io::encode_flag_runs(flags, 100, 1).empty());
    flags[3] = kFilled;
    EXPECT_EQ(io::encode_flag_runs(flags, 100, 1).size(), 3u);
    EXPECT_TRUE(io::encode_flag_runs(flags, 100, 1, 2).empty());
}

TEST(C3dFlags, DecodeNamesWhatIsWrong) {
    std::vector<std::uint8_t> flags;
    const std::uint16_t ten = (kCaptured << 12) | 10;
    EXPECT_NE(io::decode_flag_runs({ten}, 10, 2, flags), "");                          // the second marker has no runs
    EXPECT_NE(io::decode_flag_runs({ten, kCaptured << 12}, 10, 2, flags), "");         // a run of 0 frames
    EXPECT_NE(io::decode_flag_runs({ten, (kCaptured << 12) | 11}, 10, 2, flags), "");  // past the last frame
    EXPECT_NE(io::decode_flag_runs({ten, ten, ten}, 10, 2, flags), "");                // runs past the last marker
    EXPECT_EQ(io::decode_flag_runs({ten, ten, 0}, 10, 2, flags), "");
}

TEST(C3dFlags, OurReaderRestoresTheFlagsExactly) {
    const Take t = flagged_take();
    TempDir dir;
    for (const bool blocks : {true, false}) {
        const std::string out = dir.file(blocks ? "b.c3d" : "o.c3d");
        blocks ? io::write_c3d(t, out) : io::write_c3d_objects(t, out);
        for (const Take& back : {io::read_c3d(out), io::read_c3d_objects(out)}) {
            EXPECT_EQ(back.flags(), t.flags());
            EXPECT_TRUE(back.warnings().empty());
            for (std::size_t i = 0; i < t.positions().size(); ++i)
                ASSERT_TRUE(std::isnan(t.positions()[i]) ? std::isnan(back.positions()[i])
                                                         : back.positions()[i] == static_cast<float>(t.positions()[i]));
        }
    }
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

// A file of ours with its FACECAP:FLAG_RUNS replaced by `values`.
std::string with_flag_runs(const TempDir& dir, const Take& t, const std::vector<int>& values) {
    const std::string good = dir.file("good.c3d"), bad = dir.file("bad.c3d");
    io::write_c3d_objects(t, good);
    ezc3d::c3d c(good);
    ezc3d::ParametersNS::GroupNS::Parameter p("FLAG_RUNS");
    p.set(values, {values.size()});
    c.parameter("FACECAP", p);
    c.write(bad);
    return bad;
}

TEST(C3dFlags, AGroupThatDoesNotFitIsIgnoredWithAWarning) {
    const Take t = flagged_take(300);
    TempDir dir;
    std::vector<std::uint8_t> plain(t.flags().size(), 0);  // what any C3D reads as: present, captured
    for (std::size_t i = 0; i < plain.size(); ++i) plain[i] = t.flags()[i] ? kCaptured : 0;
    const std::vector<std::vector<int>> bad = {
            {(kCaptured << 12) | 300},  // runs for one marker of four
            {(kCaptured << 12) | 300, (kCaptured << 12) | 300, (kCaptured << 12) | 300,
             (kCaptured << 12) | 300},  // flags on the gaps
    };
    for (const auto& values : bad) {
        const std::string file = with_flag_runs(dir, t, values);
        const Take back = io::read_c3d(file);
        EXPECT_EQ(back.flags(), plain);
        ASSERT_EQ(back.warnings().size(), 1u);
        EXPECT_NE(back.warnings()[0].find(file), std::string::npos) << back.warnings()[0];
        EXPECT_NE(back.warnings()[0].find("FACECAP"), std::string::npos) << back.warnings()[0];
    }
}

// A take whose flags change every frame: `frames` runs per marker.
Take restless_take(std::size_t frames, std::size_t markers) {
    std::vector<std::string> names;
    for (std::size_t j = 0; j < markers; ++j) names.push_back("M" + std::to_string(j));
    Take t(frames, names, 120.0);
    for (std::size_t f = 0; f < frames; ++f)
        for (std::size_t j = 0; j < markers; ++j) {
            t.at(f, j) = Eigen::Vector3d(1.0 + j, 2.0, 3.0 + f);
            t.flags()[f * markers + j] = f % 2 ? kFilled : kCaptured;
        }
    return t;
}

TEST(C3dFlags, RunsUpToTheCapFitTheParameterSectionAndPastItTheGroupIsLeftOut) {
    TempDir dir;
    const Take full = restless_take(io::kMaxFlagWords / 300, 300);  // and 300 labels
    io::write_c3d(full, dir.file("full.c3d"));
    EXPECT_EQ(io::read_c3d(dir.file("full.c3d")).flags(), full.flags());
    const Take over = restless_take(io::kMaxFlagWords / 4 + 1, 4);
    io::write_c3d(over, dir.file("over.c3d"));
    EXPECT_FALSE(ezc3d::c3d(dir.file("over.c3d")).parameters().isGroup("FACECAP"));
    const Take back = io::read_c3d(dir.file("over.c3d"));
    EXPECT_TRUE(back.warnings().empty());
    EXPECT_EQ(back.flags(), std::vector<std::uint8_t>(over.flags().size(), kCaptured));
}

TEST(C3dFlags, AGroupThatWouldOverfillTheParameterSectionIsLeftOut) {
    Take t = restless_take(io::kMaxFlagWords / 600, 600);
    for (std::size_t j = 0; j < t.num_markers(); ++j)
        t.rename_marker(j, "M" + std::to_string(j) + std::string(60, 'x'));  // 600 long labels: 75 blocks
    TempDir dir;
    for (const bool blocks : {true, false}) {
        const std::string out = dir.file(blocks ? "b.c3d" : "o.c3d");
        blocks ? io::write_c3d(t, out) : io::write_c3d_objects(t, out);
        EXPECT_FALSE(ezc3d::c3d(out).parameters().isGroup("FACECAP"));
        const Take back = io::read_c3d(out);
        EXPECT_EQ(back.names(), t.names());
        EXPECT_EQ(back.flags(), std::vector<std::uint8_t>(t.flags().size(), kCaptured));
    }
}

TEST(C3dFlags, AFileCutShortKeepsTheFlagsOfItsWholeFrames) {
    const Take t = flagged_take(300);
    TempDir dir;
    io::write_c3d(t, dir.file("t.c3d"));
    std::ifstream in(dir.file("t.c3d"), std::ios::binary);
    const std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    std::ofstream(dir.file("cut.c3d"), std::ios::binary) << bytes.substr(0, bytes.size() - 20);
    const Take back = io::read_c3d(dir.file("cut.c3d"));
    ASSERT_EQ(back.num_frames(), 299u);
    EXPECT_EQ(back.flags(), std::vector<std::uint8_t>(t.flags().begin(), t.flags().end() - t.num_markers()));
}

}  // namespace
}  // namespace facecap_pcl
