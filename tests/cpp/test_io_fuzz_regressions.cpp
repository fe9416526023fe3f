// SPDX-License-Identifier: MIT
// facecap_pcl tests: inputs found by fuzzing the readers (tools/fuzz.sh,
// fuzz/REPORT.md). Each input is committed as fuzz/corpus/<reader>/regress_*
// and must give the documented outcome: a FormatError naming the file and
// where it failed, or a take the library can write and read back.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <initializer_list>
#include <iterator>
#include <stdexcept>
#include <string>
#include <vector>

#include "detail/text_encoding.h"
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
void expect_format_error(const std::string& path, const std::string& format, std::initializer_list<const char*> parts) {
    io::ReadOptions options;
    options.format = format;
    try {
        io::read(path, options);
        ADD_FAILURE() << path << ": read without error";
    } catch (const FormatError& e) {
        const std::string what = e.what();
        EXPECT_NE(what.find(path), std::string::npos) << what;
        for (const char* p : parts) EXPECT_NE(what.find(p), std::string::npos) << "'" << p << "' not in: " << what;
    }
}

// One scalar C3D parameter to overwrite in place.
struct Patch {
    const char* group;
    const char* name;
    double value;
};

// The bytes of `take` written as C3D, with each patched scalar parameter
// GROUP:NAME set to its value in place (stored as the file stores it: int16
// or float).
std::string c3d_with(const Take& take, const std::vector<Patch>& patches) {
    TempDir dir;
    io::write(take, dir.file("t.c3d"));
    std::ifstream in(dir.file("t.c3d"), std::ios::binary);
    std::string b((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    auto u8 = [&](std::size_t at) { return static_cast<unsigned char>(b.at(at)); };
    auto s8 = [&](std::size_t at) { return static_cast<int>(static_cast<signed char>(b.at(at))); };
    for (const Patch& patch : patches) {
        int group_id = 0;
        bool done = false;
        std::size_t pos = (u8(0) - 1) * 512 + 4;
        while (!done && s8(pos) != 0) {
            const std::size_t n = static_cast<std::size_t>(std::abs(s8(pos)));
            const int id = s8(pos + 1);
            const std::string record = b.substr(pos + 2, n);
            const std::size_t offset_at = pos + 2 + n;
            if (id < 0 && record == patch.group) group_id = -id;
            if (id > 0 && id == group_id && record == patch.name) {
                const int type = s8(offset_at + 2);
                EXPECT_EQ(s8(offset_at + 3), 0) << patch.name << " is not a scalar";
                char* data = &b[offset_at + 4];
                if (type == 2) {
                    const auto v = static_cast<std::uint16_t>(static_cast<std::int16_t>(patch.value));
                    data[0] = static_cast<char>(v & 0xFF);
                    data[1] = static_cast<char>(v >> 8);
                } else {
                    EXPECT_EQ(type, 4);
                    const float f = static_cast<float>(patch.value);
                    std::memcpy(data, &f, 4);  // Intel: little-endian IEEE
                }
                done = true;
            }
            const std::size_t offset = u8(offset_at) | (u8(offset_at + 1) << 8);
            if (offset == 0) break;
            pos = offset_at + offset;
        }
        EXPECT_TRUE(done) << "no parameter " << patch.group << ":" << patch.name;
    }
    return b;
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
    expect_format_error(corpus("c3d", "regress_header_rate_nan.c3d"), "c3d", {"header frame rate nan"});
}

// Points but no labels: the reader returned a take without any marker.
TEST(FuzzRegressionC3d, RefusesPointsWithoutLabels) {
    expect_format_error(corpus("c3d", "regress_no_labels.c3d"), "c3d", {"no point labels"});
}

// Header frames 5..4 (none) over 41 points: ezc3d read no frame and the
// reader returned a take of 0 frames, which the CSV writer wrote as a file
// its reader refuses ("no data rows"). Found by the smoke run.
TEST(FuzzRegressionC3d, RefusesFileWithoutFrames) {
    expect_format_error(corpus("c3d", "regress_no_frames.c3d"), "c3d", {"no frames of point data"});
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

// ezc3d takes the frame, point and analog counts from POINT:FRAMES,
// POINT:USED and ANALOG:USED/RATE where they disagree with the header, and
// allocates and indexes by them: a file whose parameters claim more than it
// holds is refused before ezc3d reads it. (Found reading ezc3d while fixing
// the findings above, not by the fuzzer.)
TEST(FuzzRegressionC3d, ChecksTheCountsEzc3dTakesFromParameters) {
    const Take t = testing::make_gappy_take();  // 50 frames, 5 points, 120 Hz
    TempDir dir;
    const std::string path = dir.file("claims.c3d");
    struct Case {
        std::vector<Patch> patches;
        const char* message;
    };
    const std::vector<Case> cases = {
            {{{"POINT", "FRAMES", 30000}}, "truncated C3D: 30000 frames of 5 points"},
            {{{"POINT", "USED", 30000}}, "frames of 30000 points"},
            {{{"POINT", "USED", -2}}, "POINT:USED is negative"},
            {{{"POINT", "USED", 0}}, "no 3D points"},
            {{{"POINT", "RATE", std::nan("")}}, "POINT:RATE is not a finite number"},
            {{{"POINT", "RATE", 1e30}}, "POINT:RATE"},
            {{{"ANALOG", "RATE", -120}}, "ANALOG:RATE"},
            // The analog parameters do not stop the points, but the
            // samples they count must be there.
            {{{"ANALOG", "USED", 4}, {"ANALOG", "RATE", 1200}},
             "truncated C3D: 50 frames of 5 points and 4x10 analog samples"},
    };
    // The unpatched file reads: the checks do not refuse a good file. Nor
    // do they refuse 65535 frames (int16 -1), which ezc3d takes as "read to
    // the end of the file" (Vicon's way past 65535 frames).
    testing::write_text(path, c3d_with(t, {}));
    EXPECT_EQ(io::read(path).num_frames(), 50u);
    testing::write_text(path, c3d_with(t, {{"POINT", "FRAMES", -1}}));
    EXPECT_EQ(io::read(path).num_frames(), 50u);
    for (const Case& c : cases) {
        testing::write_text(path, c3d_with(t, c.patches));
        SCOPED_TRACE(std::string(c.patches[0].group) + ":" + c.patches[0].name);
        expect_format_error(path, "c3d", {c.message});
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
    expect_format_error(corpus("trc", "regress_negative_numframes.trc"), "trc", {":3:", "NumFrames is -3"});
}

// Bare "frame<TAB>time" rows under a header naming 2000 markers: each row
// was padded to 6000 missing values, so 45 kB of file made a 19 MB take (a
// 0.2 MB file, 1000 markers x 10000 rows: 240 MB). Found by the property
// tests (tests/python/test_properties.py), not by the fuzzer, whose inputs
// stay under 64 kB.
TEST(FuzzRegressionTrc, RefusesShortRowsThatWouldBlowUpTheTake) {
    expect_format_error(corpus("trc", "regress_short_rows_blowup.trc"), "trc",
                        {"far fewer fields than the 2000 markers need"});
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

// Found by the output tests (tests/python/test_outputs.py), which write what
// a writer may be handed: a take without frames was written as a file its
// reader refuses, and a C3D label with a leading space came back trimmed.
// The writers refuse both, before creating any file.
TEST(FuzzRegressionWrite, RefusesTakesItsReaderWouldNotReadBack) {
    TempDir dir;
    const Take empty(0, {"A", "B"}, 60.0);
    Take spaced = testing::make_gappy_take();
    spaced.rename_marker(0, " A");
    for (const char* suffix : {".csv", ".trc", ".c3d"}) {
        const std::string out = dir.file(std::string("t") + suffix);
        EXPECT_THROW(io::write(empty, out), std::invalid_argument) << suffix;
        EXPECT_THROW(io::write(spaced, out), std::invalid_argument) << suffix;
        EXPECT_FALSE(std::filesystem::exists(out)) << suffix;
    }
}

// A parameter name of Windows-1252 bytes, quoted in the error: the message
// is UTF-8 all the same (what Python and every log can show).
TEST(FuzzRegressionC3d, ErrorsQuotingNamesThatAreNotUtf8AreUtf8) {
    const std::string path = corpus("c3d", "regress_parameter_name_not_utf8.c3d");
    expect_format_error(path, "c3d", {"malformed C3D parameter section", "dimensions"});
    try {
        io::read(path);
    } catch (const FormatError& e) {
        EXPECT_TRUE(detail::is_valid_utf8(e.what())) << e.what();
    }
    EXPECT_TRUE(detail::is_valid_utf8(FormatError("caf\xE9").what()));
    EXPECT_STREQ(FormatError("caf\xE9").what(), "caf\xC3\xA9");
    EXPECT_STREQ(IoError("ok").what(), "ok");
}

// A C3D label with a control byte (0x04): the C3D writer carries it, the
// text writers refuse it (their readers take such a byte for binary data).
TEST(FuzzRegressionC3d, TextWritersRefuseLabelsWithControlBytes) {
    const Take take = io::read(corpus("c3d", "regress_label_with_control_byte.c3d"));
    TempDir dir;
    EXPECT_THROW(io::write(take, dir.file("t.csv")), std::invalid_argument);
    EXPECT_THROW(io::write(take, dir.file("t.trc")), std::invalid_argument);
    io::write(take, dir.file("t.c3d"));
    EXPECT_EQ(io::read(dir.file("t.c3d")).names(), take.names());
}

// A warning that quotes a label's bytes (not UTF-8) is UTF-8, as the names are.
TEST(FuzzRegressionC3d, WarningsQuotingBytesThatAreNotUtf8AreUtf8) {
    const Take take = io::read(corpus("c3d", "regress_warning_quotes_bytes_not_utf8.c3d"));
    ASSERT_FALSE(take.warnings().empty());
    for (const std::string& w : take.warnings()) EXPECT_TRUE(detail::is_valid_utf8(w)) << w;
    Take t(1, {"A"}, 60.0);
    t.add_warning("label 'caf\xE9' renamed");
    EXPECT_EQ(t.warnings().back(), "label 'caf\xC3\xA9' renamed");
}

// Two labels whose bytes differ but that read as the same name (one in
// UTF-8, one in Windows-1252): the later is renamed NAME#2, as a duplicate.
TEST(FuzzRegressionC3d, LabelsEqualOnceUtf8AreRenamedAsDuplicates) {
    const Take take = io::read(corpus("c3d", "regress_labels_equal_once_utf8.c3d"));
    for (const std::string& n : take.names()) EXPECT_TRUE(detail::is_valid_utf8(n)) << n;
    bool renamed = false;
    for (const std::string& n : take.names()) renamed |= n.find('#') != std::string::npos;
    EXPECT_TRUE(renamed);
}

}  // namespace
}  // namespace facecap_pcl
