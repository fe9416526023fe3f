// SPDX-License-Identifier: MIT
// facecap_pcl tests: inputs found by fuzzing the readers (tools/fuzz.sh,
// fuzz/REPORT.md). Each input is committed as fuzz/corpus/<reader>/regress_*
// and must now give the documented outcome: a FormatError naming the file and
// where it failed, or a take the library can write and read back.
#include <gtest/gtest.h>

#include <filesystem>
#include <initializer_list>
#include <stdexcept>
#include <string>

#include "facecap_pcl/io/io.h"
#include "test_util.h"

namespace facecap_pcl {
namespace {

using testing::TempDir;

std::string corpus(const std::string& reader, const std::string& name) {
    return std::string(FACECAP_DATA_DIR) + "/../fuzz/corpus/" + reader + "/" + name;
}

// Reads `path` as `format` and expects a FormatError whose message holds the
// file name and every one of `parts`.
void expect_format_error(const std::string& path, const std::string& format,
                         std::initializer_list<const char*> parts) {
    io::ReadOptions options;
    options.format = format;
    try {
        io::read(path, options);
        ADD_FAILURE() << path << ": read without error";
    } catch (const FormatError& e) {
        const std::string what = e.what();
        EXPECT_NE(what.find(path), std::string::npos) << what;
        for (const char* p : parts)
            EXPECT_NE(what.find(p), std::string::npos) << "'" << p << "' not in: " << what;
    }
}

// --- C3D ------------------------------------------------------------------------

// A parameter whose dimensions claim more data than the file holds: ezc3d
// read on and asked for a 4 GB buffer (a negative length as unsigned).
TEST(FuzzRegressionC3d, RefusesParameterLargerThanTheFile) {
    expect_format_error(corpus("c3d", "regress_param_oversized.c3d"), "c3d",
                        {"malformed C3D parameter section", "record 3", "'LABELS'"});
}

// A NaN header frame rate: ezc3d casts rate * 10000 to int (undefined).
TEST(FuzzRegressionC3d, RefusesNonFiniteHeaderRate) {
    expect_format_error(corpus("c3d", "regress_header_rate_nan.c3d"), "c3d",
                        {"header frame rate nan"});
}

// Points but no labels: the reader returned a take without any marker.
TEST(FuzzRegressionC3d, RefusesPointsWithoutLabels) {
    expect_format_error(corpus("c3d", "regress_no_labels.c3d"), "c3d", {"no point labels"});
}

// A label with a tab at its end was kept as is (only spaces were trimmed),
// unlike the text readers, which trim names at both ends.
TEST(FuzzRegressionC3d, TrimsLabelsAtBothEnds) {
    const Take t = io::read(corpus("c3d", "regress_label_untrimmed.c3d"));
    ASSERT_GT(t.num_markers(), 0u);
    for (const auto& n : t.names()) {
        ASSERT_FALSE(n.empty());
        for (char end : {n.front(), n.back()}) {
            EXPECT_NE(end, ' ');
            EXPECT_NE(end, '\t');
        }
    }
    TempDir dir;
    io::write(t, dir.file("back.c3d"));
    EXPECT_EQ(io::read(dir.file("back.c3d")).names(), t.names());
    // Its labels also hold a carriage return, which CSV cannot carry.
    EXPECT_THROW(io::write(t, dir.file("back.csv")), std::invalid_argument);
}

// An unnamed fragment 2 beside a fragment named "*2": the writers named the
// unnamed one "*2" too, and the file they wrote did not read back.
TEST(FuzzRegressionWrite, GivesUnnamedFragmentsUniqueNames) {
    const Take t = io::read(corpus("c3d", "regress_fragment_name_clash.c3d"));
    ASSERT_GT(t.num_unlabeled(), 2u);
    TempDir dir;
    for (const char* suffix : {".csv", ".trc", ".c3d"}) {
        const std::string out = dir.file(std::string("back") + suffix);
        io::write(t, out);
        const Take back = io::read(out);
        EXPECT_EQ(back.num_unlabeled(), t.num_unlabeled()) << suffix;
        EXPECT_EQ(back.names(), t.names()) << suffix;
    }
}

// --- text formats -------------------------------------------------------------------

// A row giving only some of a marker's coordinates made a half-present sample
// (x finite, y NaN) that Take::present() calls missing but the data keep.
TEST(FuzzRegressionText, RefusesSamplesWithSomeCoordinatesMissing) {
    expect_format_error(corpus("trc", "regress_partial_sample.trc"), "trc",
                        {":7:", "marker 'ForeHead_M' has 2 of its 3 coordinates"});
    expect_format_error(corpus("csv", "regress_partial_sample.csv"), "csv",
                        {":6:", "marker 'ForeHead_M' has 2 of its 3 coordinates"});
    expect_format_error(corpus("vicon_csv", "regress_partial_sample.csv"), "vicon_csv",
                        {":6:", "marker 'ForeHead_M' has 2 of its 3 coordinates"});
}

TEST(FuzzRegressionTrc, RefusesNegativeNumFrames) {
    expect_format_error(corpus("trc", "regress_negative_numframes.trc"), "trc",
                        {":3:", "NumFrames is -3"});
}

// A TRC marker name with a comma reads fine, but the CSV writer wrote it
// unquoted and its own reader then failed on the header.
TEST(FuzzRegressionCsv, WriterRefusesNamesItCannotReadBack) {
    const Take t = io::read(corpus("trc", "regress_comma_in_name.trc"));
    TempDir dir;
    const std::string out = dir.file("comma.csv");
    EXPECT_THROW(io::write(t, out), std::invalid_argument);
    EXPECT_FALSE(std::filesystem::exists(out));
    io::write(t, dir.file("comma.trc"));  // TRC holds it
    EXPECT_EQ(io::read(dir.file("comma.trc")).names(), t.names());
}

}  // namespace
}  // namespace facecap_pcl
