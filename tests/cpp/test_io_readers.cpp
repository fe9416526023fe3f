// SPDX-License-Identifier: MIT
// facecap_pcl tests: files as other labs export them (Motive CSV, QTM TSV,
// headerless CSV) and the text decoding every text reader shares.
#include <gtest/gtest.h>

#include <cmath>
#include <string>

#include "detail/text_encoding.h"
#include "facecap_pcl/io/io.h"
#include "test_util.h"

namespace facecap_pcl {
namespace {

using testing::TempDir;
using testing::write_text;

std::string reader_file(const std::string& name) {
    return std::string(FACECAP_DATA_DIR) + "/../tests/data/readers/" + name;
}

std::string hamin7(const std::string& name) {
    return std::string(FACECAP_SHARED_DIR) + "/data/real/facial/optitrack_17markers_hamin7/" + name;
}

// The message of the FormatError `fn` throws ("" when none).
template <typename Fn>
std::string format_error(Fn fn) {
    try {
        fn();
    } catch (const FormatError& e) {
        return e.what();
    }
    return "";
}

bool contains(const std::string& s, const std::string& part) { return s.find(part) != std::string::npos; }

const char* kCsv =
        "# units: mm\n# rate: 100\nframe,time_s,L\xC3\xA8vre_x,L\xC3\xA8vre_y,L\xC3\xA8vre_z\n"
        "0,0,1,2,3\n1,0.01,1.5,2.5,3.5\n";

std::string utf16le(const std::string& ascii_or_latin1) {
    std::string out;
    for (char c : ascii_or_latin1) {
        out += c;
        out += '\0';
    }
    return out;
}

TEST(TextEncoding, Windows1252MapsPunctuationAndLatin1) {
    EXPECT_EQ(detail::windows_1252_to_utf8("\x80\x92\xE9"), "\xE2\x82\xAC\xE2\x80\x99\xC3\xA9");
    EXPECT_TRUE(detail::is_valid_utf8("L\xC3\xA8vre"));
    EXPECT_FALSE(detail::is_valid_utf8("L\xE8vre"));
    EXPECT_FALSE(detail::is_valid_utf8("\xED\xA0\x80"));  // a surrogate
    EXPECT_FALSE(detail::is_valid_utf8("\xC0\xAF"));      // overlong
    EXPECT_EQ(detail::utf8_prefix("\xC3\xA8\xC3\xA8", 3), "\xC3\xA8");
}

TEST(TextEncoding, ReadsUtf8BomUtf16AndLatin1Alike) {
    TempDir dir;
    const std::string utf8 = kCsv;
    std::string latin1 = utf8;
    for (std::size_t at; (at = latin1.find("\xC3\xA8")) != std::string::npos;) latin1.replace(at, 2, "\xE8");
    const std::pair<const char*, std::string> files[] = {{"bom.csv", "\xEF\xBB\xBF" + utf8},
                                                         {"utf16le.csv", "\xFF\xFE" + utf16le(latin1)},
                                                         {"utf16le_nobom.csv", utf16le(latin1)},
                                                         {"latin1.csv", latin1}};
    for (const auto& [name, bytes] : files) {
        write_text(dir.file(name), bytes);
        const Take t = io::read(dir.file(name));
        ASSERT_EQ(t.names().size(), 1u) << name;
        EXPECT_EQ(t.names()[0], "L\xC3\xA8vre") << name;
        EXPECT_DOUBLE_EQ(t.at(1, 0).z(), 3.5) << name;
        const bool latin1 = std::string(name) == "latin1.csv";
        ASSERT_EQ(t.warnings().size(), latin1 ? 1u : 0u) << name;
        if (latin1) {
            EXPECT_TRUE(contains(t.warnings()[0], "not UTF-8 (line 3 first)")) << t.warnings()[0];
        }
    }
}

TEST(TextEncoding, ByteThatFitsNoEncodingNamesLineAndOffset) {
    TempDir dir;
    const std::string p = dir.file("bad.csv");
    std::string bytes = std::string(kCsv);
    const std::size_t at = bytes.find("1.5");
    bytes.insert(at, "\x8D");  // not UTF-8 there, and undefined in Windows-1252
    write_text(p, bytes);
    const std::string what = format_error([&] { io::read(p); });
    EXPECT_TRUE(contains(what, p + ":5: byte 0x8D at byte offset " + std::to_string(at))) << what;
    bytes = kCsv;
    bytes[bytes.find("# rate") + 2] = '\x1B';
    write_text(p, bytes);
    EXPECT_TRUE(contains(format_error([&] { io::read(p); }), p + ":2: byte 0x1B at byte offset 14"));
}

TEST(Motive, Reads123ExportWithRigidBodyAndUnlabeledMarker) {
    const std::string p = reader_file("motive_1.23_rigid_body.csv");
    EXPECT_EQ(io::detect_format(p), "optitrack_csv");
    const Take t = io::read(p);
    EXPECT_EQ(t.names(), (std::vector<std::string>{"Chin", "Nose"}));
    EXPECT_EQ(t.units(), "m");
    EXPECT_DOUBLE_EQ(t.rate(), 120.0);
    EXPECT_EQ(t.num_frames(), 4u);
    EXPECT_FALSE(t.present(2, 0));
    EXPECT_DOUBLE_EQ(t.at(3, 1).x(), 0.1115);
    ASSERT_EQ(t.num_unlabeled(), 1u);
    EXPECT_EQ(t.unlabeled_names()[0], "*Unlabeled 1005");
    EXPECT_EQ(t.unlabeled_span(0).first, 1u);
    EXPECT_EQ(t.unlabeled_span(0).length, 2u);
    ASSERT_EQ(t.warnings().size(), 1u);
    EXPECT_TRUE(contains(t.warnings()[0], "Rigid Body 'Head'"));
}

TEST(Motive, Reads125ExportWithParentRowAndTimeCodeColumn) {
    const Take t = io::read(reader_file("motive_1.25_markers.csv"));
    EXPECT_EQ(t.names(), (std::vector<std::string>{"Brow_L", "Brow_R"}));
    EXPECT_EQ(t.first_frame(), 100);
    EXPECT_EQ(t.units(), "mm");
    EXPECT_DOUBLE_EQ(t.rate(), 120.0);  // Export Frame Rate, not Capture Frame Rate
    TempDir dir;
    const std::string p = dir.file("tc.csv");
    write_text(p,
               "Format Version,1.24,Export Frame Rate,60,Length Units,Centimeters\n\n"
               ",Type,,Marker,Marker,Marker\n,Name,,A,A,A\n,ID,,1,1,1\n,Parent,,,,\n"
               ",,,Position,Position,Position\nFrame,Time (Seconds),TimeCode,X,Y,Z\n"
               "0,0.0,00:00:00:00.00,1,2,3\n1,0.016667,00:00:00:01.00,4,5,6\n");
    const Take tc = io::read(p);
    EXPECT_EQ(tc.names(), std::vector<std::string>{"A"});
    EXPECT_EQ(tc.units(), "cm");
    EXPECT_DOUBLE_EQ(tc.at(1, 0).z(), 6.0);
}

TEST(Motive, RefusesPartialSampleAndFileWithoutMarkers) {
    TempDir dir;
    const std::string p = dir.file("m.csv");
    const std::string head =
            "Format Version,1.23,Export Frame Rate,120,Length Units,Meters\n\n"
            ",Type,Marker,Marker,Marker\n,Name,A,A,A\n,ID,1,1,1\n,,Position,Position,Position\n"
            "Frame,Time (Seconds),X,Y,Z\n";
    write_text(p, head + "0,0,1,,3\n");
    EXPECT_TRUE(contains(format_error([&] { io::read(p); }), p + ":8: marker 'A' has 2 of its 3"));
    write_text(p,
               "Format Version,1.23,Export Frame Rate,120,Length Units,Meters\n\n"
               ",Type,Rigid Body,Rigid Body,Rigid Body\n,Name,B,B,B\n,ID,1,1,1\n"
               ",,Position,Position,Position\nFrame,Time (Seconds),X,Y,Z\n0,0,1,2,3\n");
    EXPECT_TRUE(contains(format_error([&] { io::read(p); }), "no marker columns"));
}

TEST(Qtm, ReadsWithAndWithoutColumnHeader) {
    const Take a = io::read(reader_file("qtm_column_header.tsv"));
    EXPECT_EQ(a.names(), (std::vector<std::string>{"Chin", "Nose"}));
    EXPECT_EQ(a.first_frame(), 1);
    EXPECT_FALSE(a.present(1, 0));  // 0.000 x3
    EXPECT_FALSE(a.present(2, 1));  // empty fields
    EXPECT_DOUBLE_EQ(a.at(1, 1).x(), 110.5);
    const Take b = io::read(reader_file("qtm_no_column_header.tsv"));
    EXPECT_EQ(b.num_frames(), 2u);
    EXPECT_DOUBLE_EQ(b.rate(), 60.0);
    EXPECT_DOUBLE_EQ(b.at(0, 0).x(), 1440.857);
}

TEST(Qtm, RefusesOtherDataAndMismatchedCounts) {
    TempDir dir;
    const std::string p = dir.file("q.tsv");
    write_text(p, "NO_OF_FRAMES\t1\nFREQUENCY\t100\nDATA_INCLUDED\t6D\nMARKER_NAMES\tA\n1\t2\t3\n");
    EXPECT_TRUE(contains(format_error([&] { io::read(p); }), "only 3D marker data"));
    write_text(p, "NO_OF_FRAMES\t1\nNO_OF_MARKERS\t2\nFREQUENCY\t100\nMARKER_NAMES\tA\n1\t2\t3\n");
    EXPECT_TRUE(contains(format_error([&] { io::read(p); }), "NO_OF_MARKERS says 2"));
    write_text(p, "FREQUENCY\t100\nMARKER_NAMES\tA\tB\n1\t2\t3\t4\t5\n");
    EXPECT_TRUE(contains(format_error([&] { io::read(p); }), p + ":3: the first row has 5 fields"));
}

TEST(Headerless, RealOptitrackFilesNeedRateAndUnitsAndSaySo) {
    const std::string p = hamin7("20200211.csv");
    try {
        io::read(p);
        ADD_FAILURE() << "read without rate and units";
    } catch (const io::ReadOptionError& e) {
        EXPECT_EQ(e.options(), (std::vector<io::ReadOption>{io::ReadOption::kRate, io::ReadOption::kUnits}));
        EXPECT_EQ(e.optional(), std::vector<io::ReadOption>{io::ReadOption::kNames});
        EXPECT_TRUE(contains(e.problem(), "17 markers")) << e.problem();
        EXPECT_TRUE(contains(e.what(), "pass rate=<Hz>, units=")) << e.what();
    }
    io::ReadOptions o;
    o.rate = 120.0;
    o.units = "m";
    const Take t = io::read(p, o);
    EXPECT_EQ(t.num_markers(), 17u);
    EXPECT_EQ(t.num_frames(), 6903u);
    EXPECT_EQ(t.names()[16], "M17");
    EXPECT_EQ(io::read(hamin7("csv_file_ver17.csv"), o).num_frames(), 7455u);
    o.names = {"A", "B"};
    EXPECT_TRUE(contains(format_error([&] { io::read(p, o); }), "2 markers need 6"));
}

TEST(Headerless, NamesAreRefusedWhereTheFileNamesItsMarkers) {
    io::ReadOptions o;
    o.names = {"X"};
    try {
        io::read(reader_file("qtm_column_header.tsv"), o);
        ADD_FAILURE() << "names accepted";
    } catch (const io::ReadOptionError& e) {
        EXPECT_EQ(e.advice(), io::ReadOptionError::Advice::kDrop);
        EXPECT_TRUE(contains(e.what(), "leave out names=")) << e.what();
    }
}

TEST(Read, C3dLabelsThatAreNotUtf8BecomeUtf8) {
    TempDir dir;
    const std::string p = dir.file("latin1.c3d");
    Take t(3,
           {"M\xE2"
            "choire",
            "Nez"},
           100.0);
    for (std::size_t f = 0; f < 3; ++f)
        for (std::size_t m = 0; m < 2; ++m) t.at(f, m) = Eigen::Vector3d(1.0 + f, 2.0, 3.0 + m);
    io::write(t, p);
    const Take b = io::read(p);
    EXPECT_EQ(b.names()[0],
              "M\xC3\xA2"
              "choire");
    EXPECT_FALSE(b.warnings().empty());
}

}  // namespace
}  // namespace facecap_pcl
