// SPDX-License-Identifier: MIT
// facecap_pcl tests: readers and writers.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <string>

#include "facecap_pcl/io/io.h"
#include "test_util.h"

namespace facecap_pcl {
namespace {

using testing::TempDir;
using testing::write_text;

// Expects `fn` to throw E whose message contains every one of `parts`.
template <typename E, typename Fn>
void expect_error(Fn fn, std::initializer_list<const char*> parts) {
    try {
        fn();
        ADD_FAILURE() << "no exception";
    } catch (const E& e) {
        for (const char* p : parts)
            EXPECT_NE(std::string(e.what()).find(p), std::string::npos) << "'" << p << "' not in: " << e.what();
    }
}

class RoundTrip : public ::testing::TestWithParam<const char*> {};

TEST_P(RoundTrip, KeepsPositionsMissingPatternAndFragments) {
    TempDir dir;
    const Take t = testing::make_gappy_take();
    const std::string path = dir.file(std::string("take.") + GetParam());
    io::write(t, path);
    const Take b = io::read(path);
    EXPECT_EQ(b.names(), t.names());
    EXPECT_DOUBLE_EQ(b.rate(), 120.0);
    EXPECT_EQ(b.units(), "mm");
    EXPECT_EQ(b.first_frame(), 7);
    EXPECT_TRUE(testing::same_missing(t, b));
    // C3D stores float32: about 1e-7 relative of values near 100 mm.
    const double tol = std::string(GetParam()) == "c3d" ? 2e-5 : 0.0;
    EXPECT_LE(testing::max_abs_diff(t, b), tol);
    ASSERT_EQ(b.num_unlabeled(), 1u);
    EXPECT_EQ(b.unlabeled_names()[0], "*1");
    EXPECT_TRUE(b.unlabeled_present(12, 0));
    EXPECT_FALSE(b.unlabeled_present(20, 0));
    EXPECT_NEAR(b.unlabeled_at(12, 0).y(), t.unlabeled_at(12, 0).y(), 1e-5);
}

INSTANTIATE_TEST_SUITE_P(Formats, RoundTrip, ::testing::Values("csv", "trc", "c3d"));

TEST(Csv, KeepsFlagsOfCleanedTakes) {
    TempDir dir;
    Take t = testing::make_gappy_take();
    t.flags()[5 * 4 + 2] = kCaptured | kFiltered;
    io::write(t, dir.file("f.csv"));
    const Take b = io::read(dir.file("f.csv"));
    EXPECT_EQ(b.flag(5, 2), kCaptured | kFiltered);
    EXPECT_EQ(b.flag(12, 1), 0);
}

TEST(Csv, ReadsRealAnimFaceTakeWithRateFromTimes) {
    const Take t = io::read(std::string(FACECAP_DATA_DIR) + "/animface/NoseMoCap.csv");
    EXPECT_EQ(t.num_markers(), 41u);
    EXPECT_EQ(t.num_frames(), 962u);
    EXPECT_DOUBLE_EQ(t.rate(), 60.0);
    EXPECT_EQ(t.units(), "cm");
    EXPECT_EQ(t.count_present(), 962u * 41u);
    EXPECT_EQ(t.names().front(), "ForeHead_M");
    EXPECT_EQ(t.names().back(), "Chin_L2");
}

TEST(Csv, ReportsRaggedRowWithFileAndLine) {
    TempDir dir;
    const std::string p = dir.file("ragged.csv");
    write_text(p, "# units: mm\n# rate: 60\nframe,time_s,A_x,A_y,A_z\n0,0,1,2,3\n1,0.1,1,2\n");
    expect_error<FormatError>([&] { io::read(p); }, {"ragged.csv:5", "4 fields", "header has 5"});
}

TEST(Csv, ReportsNonNumericCellWithColumn) {
    TempDir dir;
    const std::string p = dir.file("text.csv");
    write_text(p, "# units: mm\n# rate: 60\nframe,time_s,A_x,A_y,A_z\n0,0,1,abc,3\n");
    expect_error<FormatError>([&] { io::read(p); }, {"text.csv:4", "column 4", "A_y", "abc"});
}

TEST(Csv, ReportsDuplicateMarkerNames) {
    TempDir dir;
    const std::string p = dir.file("dup.csv");
    write_text(p, "# units: mm\n# rate: 60\nframe,A_x,A_y,A_z,A_x,A_y,A_z\n0,1,2,3,4,5,6\n");
    expect_error<FormatError>([&] { io::read(p); }, {"dup.csv", "duplicate marker name 'A'"});
}

TEST(Csv, ReportsWrongHeader) {
    TempDir dir;
    const std::string p = dir.file("hdr.csv");
    write_text(p, "# units: mm\nframe,time_s,A_x,A_q,A_z\n0,0,1,2,3\n");
    expect_error<FormatError>([&] { io::read(p); }, {"hdr.csv:2", "A_x"});
    write_text(p, "# units: mm\nindex,A_x,A_y,A_z\n0,1,2,3\n");
    expect_error<FormatError>([&] { io::read(p); }, {"must start with 'frame'"});
}

TEST(Csv, NeedsUnitsAndRateOrOverrides) {
    TempDir dir;
    const std::string p = dir.file("bare.csv");
    write_text(p, "frame,A_x,A_y,A_z\n0,1,2,3\n1,1,2,3\n");
    expect_error<FormatError>([&] { io::read(p); }, {"bare.csv", "rate"});
    io::ReadOptions o;
    o.rate = 100.0;
    expect_error<FormatError>([&] { io::read(p, o); }, {"units"});
    o.units = "m";
    const Take t = io::read(p, o);
    EXPECT_EQ(t.units(), "m");
    EXPECT_DOUBLE_EQ(t.rate(), 100.0);
}

TEST(Csv, RejectsNonConsecutiveFrames) {
    TempDir dir;
    const std::string p = dir.file("skip.csv");
    write_text(p, "# units: mm\n# rate: 60\nframe,A_x,A_y,A_z\n0,1,2,3\n2,1,2,3\n");
    expect_error<FormatError>([&] { io::read(p); }, {"skip.csv:5", "frame 2 follows frame 0"});
}

TEST(Trc, DetectsTruncatedFileByFrameCount) {
    TempDir dir;
    const Take t = testing::make_gappy_take();
    io::write(t, dir.file("t.trc"));
    std::ifstream in(dir.file("t.trc"));
    std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    write_text(dir.file("cut.trc"), text.substr(0, text.rfind('\n', text.size() - 2) + 1));
    expect_error<FormatError>([&] { io::read(dir.file("cut.trc")); }, {"cut.trc", "NumFrames says 50", "49 data rows"});
}

TEST(C3d, RejectsTruncatedFile) {
    TempDir dir;
    io::write(testing::make_gappy_take(), dir.file("t.c3d"));
    std::ifstream in(dir.file("t.c3d"), std::ios::binary);
    std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    // A frame of 5 float points is 80 bytes: 100 bytes off the end is
    // two frames short.
    for (std::size_t cut : {std::size_t{100}, std::size_t{700}, bytes.size() - 100}) {
        write_text(dir.file("cut.c3d"), bytes.substr(0, cut));
        expect_error<FormatError>([&] { io::read(dir.file("cut.c3d")); }, {"cut.c3d"});
    }
}

TEST(C3d, ReadsTheWholeFramesOfAFileCutWithinItsLastFrame) {
    TempDir dir;
    io::write(testing::make_gappy_take(), dir.file("t.c3d"));
    std::ifstream in(dir.file("t.c3d"), std::ios::binary);
    std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    write_text(dir.file("cut.c3d"), bytes.substr(0, bytes.size() - 20));
    const Take t = io::read(dir.file("cut.c3d"));
    EXPECT_EQ(t.num_frames(), 49u);
    ASSERT_EQ(t.warnings().size(), 1u);
    EXPECT_EQ(t.warnings()[0],
              "the header and POINT:FRAMES give 50 frames but the data section holds 49 whole "
              "frames (its last frame is missing or cut short); read 49");
}

TEST(C3d, RoundTripsManyPoints) {
    // 255+ points need LABELS2 in C3D; this once produced unreadable files.
    TempDir dir;
    std::vector<std::string> names;
    for (int i = 0; i < 260; ++i) names.push_back("M" + std::to_string(i));
    Take t(4, names, 120.0, "cm");
    for (std::size_t f = 0; f < 4; ++f)
        for (std::size_t m = 0; m < 260; ++m) t.at(f, m) = Eigen::Vector3d(1.0 + m, 2.0 + f, 3.0);
    for (int u = 0; u < 50; ++u) {
        const std::size_t k = t.add_unlabeled("*" + std::to_string(u));
        t.set_unlabeled_at(1, k, Eigen::Vector3d(u, 1.0, 1.0));
    }
    io::write(t, dir.file("many.c3d"));
    const Take b = io::read(dir.file("many.c3d"));
    EXPECT_EQ(b.names(), t.names());
    EXPECT_EQ(b.num_unlabeled(), 50u);
    EXPECT_EQ(b.units(), "cm");
    EXPECT_LE(testing::max_abs_diff(t, b), 1e-5);
}

TEST(C3d, RejectsWrongMagicByte) {
    TempDir dir;
    write_text(dir.file("bad.c3d"), std::string(2048, '\x02'));
    expect_error<FormatError>([&] { io::read(dir.file("bad.c3d")); }, {"bad.c3d", "0x50"});
}

TEST(C3d, ReadsSampleWrittenByOurWriter) {
    const Take c = io::read(std::string(FACECAP_DATA_DIR) + "/animface/JawMoCap.c3d");
    const Take t = io::read(std::string(FACECAP_DATA_DIR) + "/animface/JawMoCap.csv");
    EXPECT_EQ(c.names(), t.names());
    EXPECT_EQ(c.units(), "cm");
    EXPECT_DOUBLE_EQ(c.rate(), 60.0);
    EXPECT_TRUE(testing::same_missing(c, t));
    EXPECT_LE(testing::max_abs_diff(c, t), 1e-5);
}

TEST(ViconCsv, ReadsRealExportWithGaps) {
    const std::string p = std::string(FACECAP_SHARED_DIR) +
                          "/data/real/facial/facemocap_static_vicon_csv/20241211_MR_KT_Statique.csv";
    if (!std::filesystem::exists(p)) GTEST_SKIP() << "shared data not present";
    const Take t = io::read(p);
    EXPECT_EQ(io::detect_format(p), "vicon_csv");
    EXPECT_EQ(t.num_frames(), 1073u);
    EXPECT_EQ(t.num_markers(), 80u);
    EXPECT_DOUBLE_EQ(t.rate(), 100.0);
    EXPECT_EQ(t.names()[0], "Rep1");
    EXPECT_EQ(t.first_frame(), 1);
    EXPECT_FALSE(t.present(0, 3));  // A1 is empty on the first rows
    EXPECT_TRUE(t.present(2, 3));
}

TEST(Write, RefusesToOverwriteItsSource) {
    TempDir dir;
    io::write(testing::make_gappy_take(), dir.file("a.csv"));
    const Take t = io::read(dir.file("a.csv"));
    const auto before = std::filesystem::file_size(dir.file("a.csv"));
    expect_error<IoError>([&] { io::write(t, dir.file("a.csv")); }, {"a.csv", "read from"});
    EXPECT_EQ(std::filesystem::file_size(dir.file("a.csv")), before);
    io::write(t, dir.file("b.csv"));  // elsewhere is fine
}

TEST(Write, LeavesNoTemporaryBehind) {
    TempDir dir;
    io::write(testing::make_gappy_take(), dir.file("x.trc"));
    int files = 0;
    for (const auto& e : std::filesystem::directory_iterator(std::filesystem::path(dir.file("x.trc")).parent_path())) {
        (void)e;
        ++files;
    }
    EXPECT_EQ(files, 1);
}

TEST(Read, NamesMissingFileAndUnknownSuffix) {
    expect_error<IoError>([] { io::read("/no/such/take.c3d"); }, {"/no/such/take.c3d"});
    TempDir dir;
    write_text(dir.file("x.xyz"), "1 2 3\n");
    expect_error<FormatError>([&] { io::read(dir.file("x.xyz")); }, {"x.xyz", ".xyz"});
}

}  // namespace
}  // namespace facecap_pcl
