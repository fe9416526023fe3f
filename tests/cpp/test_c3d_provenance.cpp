// SPDX-License-Identifier: MIT
// facecap_pcl tests: the provenance a written C3D keeps (io/c3d.cpp,
// io/c3d_flags.h): flags back exactly from our own reader, a
// group that does not fit the take ignored with a warning, and the fourth
// word of each point as the C3D format lays it out: a filled sample 0
// (computed), a measured one its residual byte and camera mask, a gap -1.
#include <ezc3d/Header.h>
#include <ezc3d/Parameter.h>
#include <ezc3d/Parameters.h>
#include <ezc3d/ezc3d.h>
#include <gtest/gtest.h>

#include <algorithm>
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

TEST(C3dFlags, TheFourthWordIsTheFormatsResidualAndCameraMask) {
    Take t = flagged_take(200);
    const std::size_t m = t.num_markers();
    t.set_residual_scale(0.5);
    t.residuals().assign(t.num_frames() * m, 0.4);  // 0.8 steps: 1
    t.camera_masks().assign(t.num_frames() * m, 0x55);
    // Find present, measured samples of marker 1 and 2 for the special cases.
    auto measured = [&](std::size_t j, std::size_t from) {
        for (std::size_t f = from; f < t.num_frames(); ++f)
            if (t.present(f, j) && !(t.flags()[f * m + j] & kFilled)) return f;
        return t.num_frames();
    };
    const std::size_t a = measured(1, 0), b = measured(2, 0), c = measured(3, 0), d = measured(3, c + 1),
                      e = measured(1, a + 1);
    ASSERT_LT(std::max({a, b, d, e}), t.num_frames());
    t.residuals()[a * m + 1] = 37.9;   // 75.8 steps: 76
    t.residuals()[b * m + 2] = 300.0;  // past 255 steps: 255
    t.residuals()[c * m + 3] = 0.0;    // computed in the source: stays 0
    t.residuals()[d * m + 3] = -1.0;   // none recorded: 1
    t.residuals()[e * m + 1] = 0.1;    // 0.2 steps, but measured: 1
    t.camera_masks()[a * m + 1] = 0x7F;
    t.camera_masks()[b * m + 2] = 0xFF;  // an eighth bit the format has no room for
    TempDir dir;
    io::write_c3d(t, dir.file("r.c3d"));
    std::size_t filled = 0, measured_ok = 0, gaps = 0;
    for (std::size_t f = 0; f < t.num_frames(); ++f)
        for (std::size_t j = 0; j < m; ++j) {
            const float w = fourth_word(dir.file("r.c3d"), m + t.num_unlabeled(), f, j);
            const std::uint8_t v = t.flags()[f * m + j];
            if (!t.present(f, j)) {
                gaps += w == -1.0f;
            } else if (v & kFilled) {
                filled += w == 0.0f;
            } else {
                unsigned res = 1, cams = 0x55;
                if (f == a && j == 1) res = 76, cams = 0x7F;
                if (f == b && j == 2) res = 255, cams = 0x7F;
                if (f == c && j == 3) res = 0;
                measured_ok += w == static_cast<float>(cams << 8 | res);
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
    EXPECT_EQ(measured_ok, t.flags().size() - want_filled - want_gaps);
    // Our reader reads them back: the residual in steps of POINT:SCALE 0.5.
    const Take back = io::read_c3d(dir.file("r.c3d"));
    EXPECT_EQ(back.residual_scale(), 0.5);
    EXPECT_EQ(back.residuals()[a * m + 1], 38.0);
    EXPECT_EQ(back.camera_masks()[a * m + 1], 0x7F);
    EXPECT_EQ(back.residuals()[c * m + 3], 0.0);
    EXPECT_EQ(back.residuals()[d * m + 3], 0.5);
}

TEST(C3dFlags, WithoutAResidualScaleTheWriterTakesTheFormatsLargestCoordinateOver32000) {
    Take t = flagged_take(200);
    double largest = 0.0;  // over the markers and the fragments
    for (const std::vector<double>& xyz : {t.positions(), t.unlabeled_dense()})
        for (double v : xyz)
            if (std::isfinite(v)) largest = std::max(largest, std::abs(v));
    t.residuals().assign(t.num_frames() * t.num_markers(), 3.0);
    TempDir dir;
    io::write_c3d(t, dir.file("s.c3d"));
    const Take back = io::read_c3d(dir.file("s.c3d"));
    const double scale = static_cast<float>(largest / 32000.0);
    EXPECT_EQ(back.residual_scale(), scale);
    ezc3d::c3d c(dir.file("s.c3d"));
    EXPECT_EQ(c.parameters().group("POINT").parameter("SCALE").valuesAsDouble()[0], -scale);
    EXPECT_EQ(c.header().scaleFactor(), static_cast<float>(-scale));  // the header agrees
    for (std::size_t i = 0; i < t.flags().size(); ++i) {
        if (t.flags()[i] && !(t.flags()[i] & kFilled)) {
            ASSERT_EQ(back.residuals()[i], std::min(255.0, std::round(3.0 / scale)) * scale);
        }
    }
}

TEST(C3dFlags, CopiesSlicesAndSelectionsKeepResidualsAndCameraMasks) {
    Take t = flagged_take(100);
    const std::size_t m = t.num_markers();
    t.set_residual_scale(0.25);
    t.residuals().resize(t.num_frames() * m);
    t.camera_masks().resize(t.num_frames() * m);
    for (std::size_t i = 0; i < t.residuals().size(); ++i) {
        t.residuals()[i] = t.flags()[i] ? 0.25 * (i % 200) : -1.0;
        t.camera_masks()[i] = t.flags()[i] ? static_cast<std::uint8_t>(i % 128) : 0;
    }
    const Take cut = t.slice_frames(10, 30);
    EXPECT_EQ(cut.residuals(), std::vector<double>(t.residuals().begin() + 10 * m, t.residuals().begin() + 30 * m));
    EXPECT_EQ(cut.camera_masks(),
              std::vector<std::uint8_t>(t.camera_masks().begin() + 10 * m, t.camera_masks().begin() + 30 * m));
    EXPECT_EQ(cut.residual_scale(), 0.25);
    const Take one = t.select_markers({t.names()[2]});
    for (std::size_t f = 0; f < t.num_frames(); ++f) {
        EXPECT_EQ(one.residuals()[f], t.residuals()[f * m + 2]);
        EXPECT_EQ(one.camera_masks()[f], t.camera_masks()[f * m + 2]);
    }
    EXPECT_EQ(t.without_unlabeled().camera_masks(), t.camera_masks());
    // Residuals are lengths: to_units scales them and their step, not a gap's -1.
    const Take cm = t.to_units("cm");
    EXPECT_EQ(cm.camera_masks(), t.camera_masks());
    EXPECT_DOUBLE_EQ(cm.residual_scale(), 0.025);
    for (std::size_t i = 0; i < t.residuals().size(); ++i)
        ASSERT_DOUBLE_EQ(cm.residuals()[i], t.residuals()[i] < 0 ? -1.0 : t.residuals()[i] / 10.0);
    EXPECT_THROW(t.set_residual_scale(-1.0), std::invalid_argument);
    EXPECT_THROW(t.set_residual_scale(std::nan("")), std::invalid_argument);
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
