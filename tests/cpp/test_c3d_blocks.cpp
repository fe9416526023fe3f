// SPDX-License-Identifier: MIT
// facecap_pcl tests: the C3D reader and writer that decode and encode the
// point data section in blocks (io/c3d.cpp) against the path through ezc3d's
// per-point objects (io/c3d_private.h): the same takes (bit for bit) or the
// same refusal from every file, and the same bytes from every take.
#include <gtest/gtest.h>

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <iterator>
#include <limits>
#include <optional>
#include <stdexcept>
#include <string>
#include <typeinfo>
#include <vector>

#include "facecap_pcl/errors.h"
#include "facecap_pcl/io/io.h"
#include "io/c3d_private.h"
#include "test_util.h"

namespace facecap_pcl {
namespace {

using testing::TempDir;

std::string read_bytes(const std::string& path) {
    std::ifstream in(path, std::ios::binary);
    return std::string((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
}

template <class T>
bool same_bits(const std::vector<T>& a, const std::vector<T>& b) {
    return a.size() == b.size() && (a.empty() || std::memcmp(a.data(), b.data(), a.size() * sizeof(T)) == 0);
}

void expect_same_take(const Take& a, const Take& b) {
    EXPECT_EQ(a.num_frames(), b.num_frames());
    EXPECT_EQ(a.names(), b.names());
    EXPECT_EQ(a.unlabeled_names(), b.unlabeled_names());
    EXPECT_EQ(a.rate(), b.rate());
    EXPECT_EQ(a.units(), b.units());
    EXPECT_EQ(a.first_frame(), b.first_frame());
    EXPECT_EQ(a.source_path(), b.source_path());
    EXPECT_TRUE(same_bits(a.positions(), b.positions())) << "positions differ";
    EXPECT_TRUE(same_bits(a.flags(), b.flags())) << "flags differ";
    EXPECT_TRUE(same_bits(a.residuals(), b.residuals())) << "residuals differ";
    EXPECT_TRUE(same_bits(a.camera_masks(), b.camera_masks())) << "camera masks differ";
    EXPECT_EQ(a.residual_scale(), b.residual_scale());
    EXPECT_TRUE(same_bits(a.unlabeled_dense(), b.unlabeled_dense())) << "unlabeled points differ";
    EXPECT_EQ(a.warnings(), b.warnings());
}

// What a reader made of a file: a take, or an exception's type and message.
struct Outcome {
    std::optional<Take> take;
    std::string error;
};

Outcome outcome(const std::function<Take(const std::string&)>& reader, const std::string& path) {
    Outcome out;
    try {
        out.take = reader(path);
    } catch (const std::exception& e) {
        out.error = std::string(typeid(e).name()) + ": " + e.what();
    }
    return out;
}

// Reads `path` both ways; they must agree. Returns the blocks reader's outcome.
Outcome expect_same_reading(const std::string& path, bool computed_points = false) {
    SCOPED_TRACE(path);
    const Outcome fast = outcome([&](const std::string& p) { return io::read_c3d(p, computed_points); }, path);
    const Outcome slow = outcome([&](const std::string& p) { return io::read_c3d_objects(p, computed_points); }, path);
    EXPECT_EQ(fast.error, slow.error);
    EXPECT_EQ(fast.take.has_value(), slow.take.has_value());
    if (fast.take && slow.take) expect_same_take(*fast.take, *slow.take);
    return fast;
}

// As expect_same_reading, but for a file whose analog parameters do not fit
// its channels: ezc3d's objects would index past those lists, so that path
// refuses the file, and the blocks reader, which steps over the analog
// samples, must read it. `misfit` (if given) says whether it was one.
Outcome expect_same_points(const std::string& path, bool* misfit = nullptr) {
    const Outcome slow = outcome([](const std::string& p) { return io::read_c3d_objects(p); }, path);
    const bool analogs = slow.error.find("cannot read C3D through ezc3d's objects: C3D ANALOG:") != std::string::npos;
    if (misfit) *misfit = analogs;
    if (!analogs) return expect_same_reading(path);
    const Outcome fast = outcome([](const std::string& p) { return io::read_c3d(p); }, path);
    EXPECT_TRUE(fast.take) << path << ": " << fast.error;
    return fast;
}

// --- C3D files made byte by byte, the way other writers make them -------------

void put16(std::string& s, std::size_t at, int v) {
    s[at] = static_cast<char>(v & 0xFF);
    s[at + 1] = static_cast<char>((v >> 8) & 0xFF);
}
void putf(std::string& s, std::size_t at, float v) { std::memcpy(&s[at], &v, 4); }
void add16(std::string& s, int v) {
    s += static_cast<char>(v & 0xFF);
    s += static_cast<char>((v >> 8) & 0xFF);
}
void addf(std::string& s, float v) {
    char b[4];
    std::memcpy(b, &v, 4);
    s.append(b, 4);
}

struct Param {
    std::string name;
    int type = 2;           // -1 char, 1 byte, 2 int16, 4 float
    std::vector<int> dims;  // empty: a scalar
    std::string data;
};

Param ints(const std::string& name, const std::vector<int>& v, bool scalar = false) {
    Param p{name, 2, scalar ? std::vector<int>{} : std::vector<int>{static_cast<int>(v.size())}, ""};
    for (int x : v) add16(p.data, x);
    return p;
}
Param floats(const std::string& name, const std::vector<float>& v, bool scalar = false) {
    Param p{name, 4, scalar ? std::vector<int>{} : std::vector<int>{static_cast<int>(v.size())}, ""};
    for (float x : v) addf(p.data, x);
    return p;
}
Param text(const std::string& name, const std::vector<std::string>& v) {
    std::size_t len = 1;
    for (const auto& s : v) len = std::max(len, s.size());
    Param p{name, -1, {static_cast<int>(len), static_cast<int>(v.size())}, ""};
    for (auto s : v) {
        s.resize(len, ' ');
        p.data += s;
    }
    return p;
}

struct Group {
    std::string name;
    std::vector<Param> params;
};

// The parameter section (4 bytes, then group and parameter records; the last
// record's next-record offset is 0), padded to whole 512-byte blocks.
std::string parameter_section(const std::vector<Group>& groups) {
    std::vector<std::string> records;
    for (std::size_t g = 0; g < groups.size(); ++g) {
        const int id = static_cast<int>(g + 1);
        auto record = [&](const std::string& name, int rid, const std::string& body) {
            std::string r;
            r += static_cast<char>(name.size());
            r += static_cast<char>(rid);
            r += name;
            r += std::string(2, '\0');  // the offset, set below
            r += body;
            r += '\0';  // no description
            records.push_back(r);
        };
        record(groups[g].name, -id, "");
        for (const Param& p : groups[g].params) {
            std::string body;
            body += static_cast<char>(p.type);
            body += static_cast<char>(p.dims.size());
            for (int d : p.dims) body += static_cast<char>(d);
            body += p.data;
            record(p.name, id, body);
        }
    }
    std::string s = {'\x01', '\x50', '\0', '\x54'};
    for (std::size_t i = 0; i < records.size(); ++i) {
        std::string& r = records[i];
        const std::size_t offset_at = 2 + static_cast<std::size_t>(r[0]);
        put16(r, offset_at, i + 1 == records.size() ? 0 : static_cast<int>(r.size() - offset_at));
        s += r;
    }
    const std::size_t blocks = (s.size() + 511) / 512;
    s.resize(blocks * 512, '\0');
    s[2] = static_cast<char>(blocks);
    return s;
}

struct Spec {
    std::vector<std::string> labels = {"A", "B", "C"};
    std::size_t points = 0;  // POINT:USED; 0: one per label
    std::size_t frames = 10;
    int header_first = 1;                      // 1-based, as written
    std::optional<int> header_last;            // default: first - 1 + frames, capped at 65535
    std::optional<int> frames_param;           // POINT:FRAMES (int16); default: as ezc3d writes it
    bool frames_param_float = false;           // POINT:FRAMES as a float
    std::vector<float> point_scale = {-1.0f};  // POINT:SCALE (one value: a scalar)
    float header_scale = -1.0f;                // decides the analog format
    float rate = 120.0f;
    std::size_t analogs = 0, analog_sub = 0;  // ANALOG:USED, samples per frame
    std::optional<float> analog_rate;         // ANALOG:RATE; default: rate x analog_sub
    std::string units = "mm";
    std::vector<std::string> angles;  // POINT:ANGLES
    bool vicon = false;               // MANUFACTURER:COMPANY Vicon, TRIAL:ACTUAL_*_FIELD
    // One point's 16 (float) or 8 (int16) bytes.
    std::function<void(std::size_t f, std::size_t p, bool is_float, std::string& out)> point;
    std::size_t trailing = 0;  // zero bytes after the data
    std::size_t cut = 0;       // bytes cut off the end
};

std::string make_c3d(const Spec& s) {
    const std::size_t npts = s.points ? s.points : s.labels.size();
    const int frames16 = s.frames > 0xFFFF ? -1 : static_cast<int>(s.frames & 0xFFFF);
    std::vector<Param> point = {ints("USED", {static_cast<int>(npts)}, true)};
    if (s.frames_param_float)
        point.push_back(floats("FRAMES", {static_cast<float>(s.frames)}, true));
    else
        point.push_back(ints("FRAMES", {s.frames_param.value_or(frames16)}, true));
    point.push_back(floats("SCALE", s.point_scale, s.point_scale.size() == 1));
    point.push_back(floats("RATE", {s.rate}, true));
    point.push_back(ints("DATA_START", {0}, true));  // set below
    point.push_back(text("LABELS", s.labels));
    point.push_back(text("UNITS", {s.units}));
    if (!s.angles.empty()) point.push_back(text("ANGLES", s.angles));
    std::vector<Param> analog = {
            ints("USED", {static_cast<int>(s.analogs)}, true),
            floats("RATE", {s.analog_rate.value_or(s.rate * static_cast<float>(s.analog_sub))}, true),
            floats("GEN_SCALE", {1.0f}, true)};
    if (s.analogs > 0) {
        analog.push_back(floats("SCALE", std::vector<float>(s.analogs, 0.5f)));
        analog.push_back(ints("OFFSET", std::vector<int>(s.analogs, 3)));
        std::vector<std::string> names;
        for (std::size_t c = 0; c < s.analogs; ++c) names.push_back("CH" + std::to_string(c));
        analog.push_back(text("LABELS", names));
    }
    std::vector<Group> groups = {{"POINT", point}, {"ANALOG", analog}};
    if (s.vicon) {
        groups.push_back({"MANUFACTURER", {text("COMPANY", {"Vicon"})}});
        groups.push_back(
                {"TRIAL",
                 {ints("ACTUAL_START_FIELD", {1, 0}),
                  ints("ACTUAL_END_FIELD", {static_cast<int>(s.frames & 0xFFFF), static_cast<int>(s.frames >> 16)})}});
    }
    std::string params = parameter_section(groups);
    const int data_block = static_cast<int>(2 + params.size() / 512);
    // POINT:DATA_START is the fifth POINT record; find its value by name.
    const std::size_t ds = params.find("DATA_START");
    put16(params, ds + 10 + 2 + 2, data_block);

    std::string h(512, '\0');
    h[0] = '\x02';
    h[1] = '\x50';
    put16(h, 2, static_cast<int>(npts));
    put16(h, 4, static_cast<int>(s.analogs * s.analog_sub));
    put16(h, 6, s.header_first);
    put16(h, 8, s.header_last.value_or(static_cast<int>(std::min<std::size_t>(s.header_first - 1 + s.frames, 0xFFFF))));
    put16(h, 10, 10);
    putf(h, 12, s.header_scale);
    put16(h, 16, data_block);
    put16(h, 18, static_cast<int>(s.analog_sub));
    putf(h, 20, s.rate);

    std::string out = h + params;
    std::uint32_t rng = 12345;
    for (std::size_t f = 0; f < s.frames; ++f) {
        for (std::size_t p = 0; p < npts; ++p) {
            const float sc = s.point_scale.size() > p ? s.point_scale[p] : s.point_scale[0];
            const bool is_float = sc < 0;
            const std::size_t before = out.size();
            if (s.point) {
                s.point(f, p, is_float, out);
            } else if (is_float) {
                addf(out, 10.0f * p + 0.25f * f);
                addf(out, -3.5f + 0.125f * f);
                addf(out, 700.0f + p);
                addf(out, 2.0f * 256.0f);
            } else {
                add16(out, static_cast<int>(100 * p + f));
                add16(out, -static_cast<int>(f) - 7);
                add16(out, 5000 + static_cast<int>(p));
                out += '\x03';  // camera mask
                out += '\x02';  // residual
            }
            EXPECT_EQ(out.size() - before, is_float ? 16u : 8u);
        }
        const std::size_t samples = s.analogs * s.analog_sub;
        for (std::size_t a = 0; a < samples; ++a) {
            rng = rng * 1664525u + 1013904223u;
            if (s.header_scale < 0)
                addf(out, static_cast<float>(rng >> 8) / 1000.0f);
            else
                add16(out, static_cast<int>(rng >> 16));
        }
    }
    out += std::string(s.trailing, '\0');
    out.resize(out.size() - s.cut);
    return out;
}

// Writes the file `s` describes as `name` in `dir` and reads it both ways.
Outcome read_spec(const TempDir& dir, const std::string& name, const Spec& s) {
    testing::write_text(dir.file(name), make_c3d(s));
    return expect_same_reading(dir.file(name));
}

// The frame count both readers find in that file (0, and a failure, if they refuse it).
std::size_t frames_read(const TempDir& dir, const std::string& name, const Spec& s) {
    const Outcome o = read_spec(dir, name, s);
    EXPECT_TRUE(o.take) << name << ": " << o.error;
    return o.take ? o.take->num_frames() : 0;
}

// --- reading: files of every kind, both ways -------------------------------------

TEST(C3dBlocks, ReadsShippedAndCorpusFilesAsEzc3dObjectsDo) {
    std::vector<std::string> files = {std::string(FACECAP_DATA_DIR) + "/animface/JawMoCap.c3d"};
    for (const char* dir : {FACECAP_SHARED_DIR "/data/real/body", FACECAP_DATA_DIR "/../fuzz/corpus/c3d"}) {
        std::error_code ec;
        for (const auto& e : std::filesystem::directory_iterator(dir, ec))
            if (e.path().extension() == ".c3d") files.push_back(e.path().string());
    }
    std::size_t read = 0;
    for (const auto& f : files) read += expect_same_points(f).take.has_value();
    EXPECT_GE(files.size(), 20u);
    EXPECT_GE(read, 5u);
    const Take jaw = io::read_c3d(files[0]);
    EXPECT_EQ(jaw.num_frames(), 1590u);
    EXPECT_EQ(jaw.num_markers(), 41u);
}

// The c3d.org sample files (../shared/data/c3d-org-samples: Intel and DEC,
// integer and float, a dozen vendors) all read, and as ezc3d's objects read
// them, but where their analog parameters do not fit their channels: ezc3d's
// objects would index past those lists, so that path refuses the file. (The
// objects are compared on files up to 1 MB, 46 of the 52: ezc3d's objects
// take seconds on the rest, under the sanitizers much longer.)
TEST(C3dBlocks, ReadsTheC3dOrgSamplesAsEzc3dObjectsDo) {
    const std::filesystem::path dir = FACECAP_SHARED_DIR "/data/c3d-org-samples";
    FACECAP_REQUIRE_SHARED(dir);
    std::size_t files = 0, compared = 0, misfits = 0;
    for (const auto& e : std::filesystem::recursive_directory_iterator(dir)) {
        std::string ext = e.path().extension().string();
        for (char& c : ext) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
        if (ext != ".c3d") continue;
        ++files;
        const std::string path = e.path().string();
        if (e.file_size() > (std::uintmax_t{1} << 20)) {
            EXPECT_NO_THROW(io::read_c3d(path)) << path;
            continue;
        }
        ++compared;
        bool misfit = false;
        const Outcome fast = expect_same_points(path, &misfit);
        EXPECT_TRUE(fast.take) << path << ": " << fast.error;
        misfits += misfit;
    }
    EXPECT_EQ(files, 52u);
    EXPECT_EQ(compared, 46u);
    EXPECT_EQ(misfits, 1u);  // sample_11/evart.c3d
}

TEST(C3dBlocks, FloatDataWithGapsNegativeResidualsAndZeros) {
    TempDir dir;
    Spec s;
    s.labels = {"A", "B", "C", "D", "E", "F"};
    s.frames = 300;
    s.point = [](std::size_t f, std::size_t p, bool, std::string& out) {
        float x = 10.0f * p + 0.37f * f, y = -2.0f + 0.11f * f, z = 600.0f - p, w = 5 * 256.0f + 7;
        const std::size_t k = f * 7 + p;
        if (k % 17 == 0) w = -1.0f;                   // invalid point
        if (k % 19 == 0) w = -0.5f;                   // any negative word is invalid
        if (k % 13 == 0) x = y = z = 0.0f, w = 0.0f;  // (0,0,0): a gap for us
        if (k % 23 == 0) y = std::numeric_limits<float>::quiet_NaN();
        if (k % 29 == 0) z = std::numeric_limits<float>::infinity();
        if (k % 31 == 0) w = 0.7f;   // rounds to 1: residual 1, no camera
        if (k % 37 == 0) w = 1e30f;  // out of range for the packing
        if (k % 41 == 0) w = std::numeric_limits<float>::quiet_NaN();
        if (k % 43 == 0) x = -0.0f, y = 0.0f, z = 0.0f, w = 256.0f;
        if (k % 47 == 0) w = 255 * 256.0f + 255;  // the sign bit set in a float: still valid
        if (k % 53 == 0) w = 511.5f;              // rounds up to 512: cameras 2, residual 0
        addf(out, x);
        addf(out, y);
        addf(out, z);
        addf(out, w);
    };
    testing::write_text(dir.file("f.c3d"), make_c3d(s));
    const Outcome o = expect_same_reading(dir.file("f.c3d"));
    ASSERT_TRUE(o.take);
    const Take& t = *o.take;
    EXPECT_EQ(t.num_frames(), 300u);
    EXPECT_FALSE(t.present(0, 0));  // k = 0: w -1
    EXPECT_FALSE(t.present(2, 3));  // k = 17
    EXPECT_TRUE(t.present(0, 1));
    EXPECT_DOUBLE_EQ(t.at(0, 1).x(), 10.0);
    // w = 5 * 256 + 7: cameras 5 (the high byte), residual 7 (the low byte) times |POINT:SCALE| 1.
    EXPECT_DOUBLE_EQ(t.residuals()[1], 7.0);
    EXPECT_EQ(t.camera_masks()[1], 5u);
    EXPECT_EQ(t.residual_scale(), 1.0);
    EXPECT_DOUBLE_EQ(t.residuals()[47 / 7 * 6 + 47 % 7], 255.0);  // k = 47: 255 * 256 + 255
    EXPECT_EQ(t.camera_masks()[47 / 7 * 6 + 47 % 7], 0x7Fu);      // the sign bit is no camera
    EXPECT_DOUBLE_EQ(t.residuals()[53 / 7 * 6 + 53 % 7], 0.0);    // k = 53: 511.5 rounds to 512, residual 0
    EXPECT_EQ(t.camera_masks()[53 / 7 * 6 + 53 % 7], 2u);
    EXPECT_LT(t.count_present(), 300u * 6u);
    EXPECT_GT(t.count_present(), 300u * 6u / 2);
}

TEST(C3dBlocks, Int16ScaledDataWithResidualBytes) {
    TempDir dir;
    Spec s;
    s.labels = {"A", "B", "C", "D"};
    s.frames = 500;
    s.point_scale = {0.1f};
    s.header_scale = 0.1f;
    s.point = [](std::size_t f, std::size_t p, bool is_float, std::string& out) {
        ASSERT_FALSE(is_float);
        const std::size_t k = f * 5 + p;
        int x = static_cast<int>(300 * p) - static_cast<int>(f), y = static_cast<int>(f * 60 % 65536) - 32768,
            z = 12000 + static_cast<int>(p);
        int res = static_cast<int>(k % 256);  // 128 and up: a negative word, invalid
        if (k % 11 == 0) x = y = z = 0;
        add16(out, x);
        add16(out, y);
        add16(out, z);
        out += static_cast<char>((k * 37) & 0xFF);  // the low byte: the residual
        out += static_cast<char>(res);              // the high byte: sign and camera mask
    };
    testing::write_text(dir.file("i.c3d"), make_c3d(s));
    const Outcome o = expect_same_reading(dir.file("i.c3d"));
    ASSERT_TRUE(o.take);
    const Take& t = *o.take;
    EXPECT_EQ(t.num_frames(), 500u);
    EXPECT_TRUE(t.present(0, 1));  // k = 1
    EXPECT_DOUBLE_EQ(t.at(0, 1).x(), static_cast<float>(300) * static_cast<double>(0.1f));
    EXPECT_DOUBLE_EQ(t.residuals()[1], 37 * static_cast<double>(0.1f));
    EXPECT_EQ(t.camera_masks()[1], 1u);
    EXPECT_EQ(t.residual_scale(), static_cast<double>(0.1f));
    EXPECT_FALSE(t.present(0, 0));              // k = 0: (0,0,0)
    EXPECT_FALSE(t.present(128 / 5, 128 % 5));  // k = 128: residual byte -128
}

TEST(C3dBlocks, MixedPerPointScales) {
    TempDir dir;
    Spec s;
    s.labels = {"A", "B", "C", "D"};
    s.point_scale = {-1.0f, 0.5f, -2.0f, 0.25f};
    s.frames = 40;
    testing::write_text(dir.file("m.c3d"), make_c3d(s));
    const Outcome o = expect_same_reading(dir.file("m.c3d"));
    ASSERT_TRUE(o.take);
    EXPECT_DOUBLE_EQ(o.take->at(3, 1).x(), 103 * 0.5);
    EXPECT_DOUBLE_EQ(o.take->at(3, 2).x(), 20.75);
}

TEST(C3dBlocks, SkipsAnalogSamplesBetweenFrames) {
    TempDir dir;
    Spec fl;  // float points, float analogs (negative header scale)
    fl.labels = {"A", "B", "C"};
    fl.frames = 200;
    fl.analogs = 4;
    fl.analog_sub = 10;
    testing::write_text(dir.file("af.c3d"), make_c3d(fl));
    Spec in = fl;  // int16 points and analogs
    in.point_scale = {0.5f};
    in.header_scale = 0.5f;
    in.analogs = 3;
    in.analog_sub = 5;
    testing::write_text(dir.file("ai.c3d"), make_c3d(in));
    for (const char* name : {"af.c3d", "ai.c3d"}) {
        const Outcome o = expect_same_reading(dir.file(name));
        ASSERT_TRUE(o.take) << o.error;
        const Take& t = *o.take;
        EXPECT_EQ(t.num_frames(), 200u);
        const bool f = std::string(name) == "af.c3d";
        for (std::size_t fr : {std::size_t{0}, std::size_t{1}, std::size_t{137}, std::size_t{199}}) {
            EXPECT_DOUBLE_EQ(t.at(fr, 2).x(), f ? 20.0 + 0.25 * fr : (200.0 + fr) * 0.5) << name;
            EXPECT_DOUBLE_EQ(t.at(fr, 2).z(), f ? 702.0 : 5002 * 0.5) << name;
        }
    }
}

// EVaRT's way (c3d.org sample_11/evart.c3d): ANALOG:RATE 1000 with
// POINT:RATE 60, and 17 analog samples per frame, which header words 3 and 10
// both say. Stepping over floor(1000 / 60) = 16 would shift every frame by
// the missing samples and read analog values as positions.
TEST(C3dBlocks, AnalogRateNotAWholeMultipleStepsOverTheHeadersSamplesPerFrame) {
    TempDir dir;
    Spec s;
    s.labels = {"A", "B", "C"};
    s.frames = 120;
    s.rate = 60.0f;
    s.analogs = 3;
    s.analog_sub = 17;
    s.analog_rate = 1000.0f;
    testing::write_text(dir.file("evart.c3d"), make_c3d(s));
    const Take t = io::read_c3d(dir.file("evart.c3d"));
    ASSERT_EQ(t.num_frames(), 120u);
    for (std::size_t fr : {std::size_t{0}, std::size_t{1}, std::size_t{77}, std::size_t{119}}) {
        EXPECT_DOUBLE_EQ(t.at(fr, 2).x(), 20.0 + 0.25 * fr);
        EXPECT_DOUBLE_EQ(t.at(fr, 2).z(), 702.0);
    }
    ASSERT_FALSE(t.warnings().empty());
    EXPECT_NE(t.warnings()[0].find("header's 17 analog samples per frame, not 16"), std::string::npos)
            << t.warnings()[0];
    // ezc3d's objects would step over 16: that path refuses instead.
    EXPECT_THROW(io::read_c3d_objects(dir.file("evart.c3d")), FormatError);
}

TEST(C3dBlocks, ReadsPast65535FramesToTheEndOfTheFile) {
    TempDir dir;
    Spec s;  // as ezc3d and Vicon write it: POINT:FRAMES -1, header last frame 65535
    s.labels = {"A", "B"};
    s.frames = 70000;
    s.vicon = true;
    Outcome o = read_spec(dir, "long.c3d", s);
    ASSERT_TRUE(o.take) << o.error;
    EXPECT_EQ(o.take->num_frames(), 70000u);
    EXPECT_DOUBLE_EQ(o.take->at(69999, 1).x(), 10.0 + 0.25 * 69999);
    s.vicon = false;
    // {frames, trailing bytes, POINT:FRAMES (-1: as written)}:
    //  - a last partial frame (padding) is not a frame;
    //  - 40000 frames: POINT:FRAMES is stored as int16 -25536 and read as uint16;
    //  - a header that counts 65535 and POINT:FRAMES 0: also to the end.
    const int cases[3][3] = {{70000, 20, -1}, {40000, 0, -1}, {66000, 0, 0}};
    for (const auto& c : cases) {
        s.frames = static_cast<std::size_t>(c[0]);
        s.trailing = static_cast<std::size_t>(c[1]);
        if (c[2] >= 0) s.frames_param = c[2];
        EXPECT_EQ(frames_read(dir, "f" + std::to_string(c[0]) + ".c3d", s), static_cast<std::size_t>(c[0]));
    }
}

TEST(C3dBlocks, FrameCountsFromHeaderAndParameters) {
    TempDir dir;
    Spec s;
    s.frames = 30;
    s.header_first = 101;  // first frame 100
    Outcome o = read_spec(dir, "a.c3d", s);
    ASSERT_TRUE(o.take) << o.error;
    EXPECT_EQ(o.take->first_frame(), 100);
    EXPECT_EQ(o.take->num_frames(), 30u);
    // More data than counted: the count wins.
    s.frames_param = 20;
    s.header_last = 120;
    EXPECT_EQ(frames_read(dir, "b.c3d", s), 20u);
    // No POINT:FRAMES count, and the header's last frame before its first:
    // ezc3d reads to the end of the file.
    s.frames_param = 0;
    s.header_last = 50;
    EXPECT_EQ(frames_read(dir, "c.c3d", s), 30u);
    // ezc3d refuses a float POINT:FRAMES.
    s = Spec();
    s.frames_param_float = true;
    o = read_spec(dir, "d.c3d", s);
    EXPECT_FALSE(o.take);
    EXPECT_NE(o.error.find("d.c3d"), std::string::npos) << o.error;
}

TEST(C3dBlocks, ReadsOneFrameShortOfTheCountAndRefusesFewer) {
    TempDir dir;
    Spec s;  // float analogs: the up-front check counts 2 bytes a sample
    s.labels = {"A", "B"};
    s.frames = 100;
    s.analogs = 4;
    s.analog_sub = 10;
    s.cut = 10 * (2 * 16 + 40 * 4);
    Outcome o = read_spec(dir, "cut.c3d", s);
    EXPECT_FALSE(o.take);
    EXPECT_NE(o.error.find("cut.c3d: truncated C3D"), std::string::npos) << o.error;
    // Frames of 3 float points (48 bytes): the last one cut short or
    // missing reads the 99 whole ones; more is refused.
    for (std::size_t cut : {std::size_t{1}, std::size_t{17}, std::size_t{48}, std::size_t{49}, std::size_t{3000}}) {
        s = Spec();
        s.frames = 100;
        s.cut = cut;
        o = read_spec(dir, "cut2.c3d", s);
        SCOPED_TRACE(cut);
        if (cut <= 48) {
            ASSERT_TRUE(o.take) << o.error;
            EXPECT_EQ(o.take->num_frames(), 99u);
            ASSERT_EQ(o.take->warnings().size(), 1u);
            EXPECT_NE(o.take->warnings()[0].find("give 100 frames but the data section holds 99"), std::string::npos);
            continue;
        }
        EXPECT_FALSE(o.take);
        EXPECT_NE(o.error.find("cut2.c3d"), std::string::npos) << o.error;
        EXPECT_NE(o.error.find("truncated C3D"), std::string::npos) << o.error;
    }
}

TEST(C3dBlocks, LabelsModelOutputsAndFragments) {
    TempDir dir;
    Spec s;
    s.labels = {" Chin ", "*3", "LAngle", "", "Nose", "*7"};
    s.points = 8;  // two points without a label
    s.angles = {"LAngle"};
    s.units = "cm";
    s.frames = 25;
    testing::write_text(dir.file("l.c3d"), make_c3d(s));
    const Outcome o = expect_same_reading(dir.file("l.c3d"));
    ASSERT_TRUE(o.take) << o.error;
    EXPECT_EQ(o.take->names(), (std::vector<std::string>{"Chin", "Nose"}));
    EXPECT_EQ(o.take->unlabeled_names(), (std::vector<std::string>{"*3", "", "*7"}));
    EXPECT_EQ(o.take->units(), "cm");
    EXPECT_DOUBLE_EQ(o.take->unlabeled_at(4, 2).x(), 50.0 + 0.25 * 4);
    EXPECT_EQ(o.take->warnings(),
              (std::vector<std::string>{"POINT:USED gives 8 points but POINT:LABELS names 6; the 2 points without a "
                                        "label are left out",
                                        "1 points are model outputs, not markers (POINT:ANGLES 1): left out; read with "
                                        "computed_points=True to keep them"}));
    const Outcome kept = expect_same_reading(dir.file("l.c3d"), true);
    ASSERT_TRUE(kept.take) << kept.error;
    EXPECT_EQ(kept.take->names(), (std::vector<std::string>{"Chin", "LAngle", "Nose"}));
    // A name on several points: the later ones get #2, #3 ... past the
    // names taken, fragments' names too.
    s.labels = {"A", "B", "A", "A#2", "A", "*1", "*1"};
    s.points = 0;
    s.angles = {};
    testing::write_text(dir.file("dup.c3d"), make_c3d(s));
    const Outcome dup = expect_same_reading(dir.file("dup.c3d"));
    ASSERT_TRUE(dup.take) << dup.error;
    EXPECT_EQ(dup.take->names(), (std::vector<std::string>{"A", "B", "A#3", "A#2", "A#4"}));
    EXPECT_EQ(dup.take->unlabeled_names(), (std::vector<std::string>{"*1", "*1#2"}));
    EXPECT_EQ(dup.take->warnings().back(),
              "POINT:LABELS names several points the same; renamed 'A' (point 3) as 'A#3', 'A' "
              "(point 5) as 'A#4', '*1' (point 7) as '*1#2'");
    EXPECT_DOUBLE_EQ(dup.take->at(4, 2).x(), 20.0 + 0.25 * 4);
    // Labels beyond POINT:USED name no data.
    s.labels = {"A", "B", "C"};
    s.points = 2;
    testing::write_text(dir.file("few.c3d"), make_c3d(s));
    const Outcome few = expect_same_reading(dir.file("few.c3d"));
    ASSERT_TRUE(few.take) << few.error;
    EXPECT_EQ(few.take->names(), (std::vector<std::string>{"A", "B"}));
    EXPECT_EQ(few.take->warnings(),
              (std::vector<std::string>{"POINT:LABELS has 3 labels for the 2 points of POINT:USED; "
                                        "the last 1 are ignored"}));
    s.points = 3;
    s.units = "furlong";
    testing::write_text(dir.file("u.c3d"), make_c3d(s));
    EXPECT_FALSE(expect_same_reading(dir.file("u.c3d")).take);
}

// --- writing: the same bytes ------------------------------------------------------

void expect_same_file(const Take& t, const std::string& what) {
    SCOPED_TRACE(what);
    TempDir dir;
    io::write_c3d(t, dir.file("fast.c3d"));
    io::write_c3d_objects(t, dir.file("slow.c3d"));
    const std::string a = read_bytes(dir.file("fast.c3d")), b = read_bytes(dir.file("slow.c3d"));
    EXPECT_EQ(a.size(), b.size());
    EXPECT_TRUE(a == b) << "the files differ";
    expect_same_reading(dir.file("fast.c3d"));
}

Take long_take(std::size_t frames, std::size_t markers, long first) {
    std::vector<std::string> names;
    for (std::size_t m = 0; m < markers; ++m) names.push_back("M" + std::to_string(m));
    Take t(frames, names, 120.0, "mm", first);
    for (std::size_t f = 0; f < frames; ++f)
        for (std::size_t m = 0; m < markers; ++m)
            if ((f / 100 + m) % 9 != 0)
                t.at(f, m) = Eigen::Vector3d(0.1 * f + m, std::sin(0.01 * f) * 50.0, 1000.0 - m);
    t.mark_present_as_captured();
    return t;
}

TEST(C3dBlocks, WritesTheBytesEzc3dWrites) {
    expect_same_file(testing::make_gappy_take(), "gappy take, first frame 7, a fragment");
    expect_same_file(testing::make_face_take(300, 2.0).to_units("m"), "face take in m");
    expect_same_file(long_take(1, 5, 0), "one frame");
    // ezc3d's objects hold seven bits of the low byte (its camera mask, the
    // format's residual), so residuals of 128 steps and more are written
    // only by write_c3d (RoundTripIsExactAtFloatPrecision).
    Take r = testing::make_face_take(40);
    r.set_residual_scale(0.5);
    r.residuals().assign(r.num_frames() * r.num_markers(), 0.0);
    r.camera_masks().assign(r.num_frames() * r.num_markers(), 0);
    const double values[] = {0.0, 0.1, 0.4, 1.0, 1.6, 37.9, 63.5, 63.74, -3.0, std::nan("")};
    for (std::size_t i = 0; i < r.residuals().size(); ++i) {
        r.residuals()[i] = values[i % (sizeof values / sizeof values[0])];
        r.camera_masks()[i] = static_cast<std::uint8_t>(i * 37);
    }
    expect_same_file(r, "residuals and camera masks");
    for (std::size_t i = 0; i < r.flags().size(); i += 3) r.flags()[i] = r.flags()[i] ? kFilled : 0;
    expect_same_file(r, "residuals and filled samples");
    // 255 and more points go into LABELS2, ...
    std::vector<std::string> names;
    for (int i = 0; i < 300; ++i) names.push_back("M" + std::to_string(i));
    Take many(6, names, 100.0, "cm");
    for (std::size_t f = 0; f < 6; ++f)
        for (std::size_t m = 0; m < 300; ++m)
            if ((f + m) % 7) many.at(f, m) = Eigen::Vector3d(1.0 + m, 2.0 + f, 3.0 * m);
    for (int u = 0; u < 40; ++u) {
        const std::size_t k = many.add_unlabeled(u % 3 ? "*" + std::to_string(u) : "");
        many.set_unlabeled_at(u % 6, k, Eigen::Vector3d(u, 1.0, -1.0));
    }
    expect_same_file(many, "300 markers, 40 fragments");
    // ... and past 65535 frames POINT:FRAMES is -1 and the header says 65535.
    expect_same_file(long_take(70000, 3, 0), "70000 frames");
    expect_same_file(long_take(65535, 2, 5), "65535 frames from 5");
    expect_same_file(long_take(40000, 2, 30000), "40000 frames from 30000");
}

TEST(C3dBlocks, WriterKeepsItsRefusals) {
    TempDir dir;
    const std::string out = dir.file("t.c3d");
    Take spaced = testing::make_gappy_take();
    spaced.rename_marker(0, "A ");
    Take early = testing::make_gappy_take();
    early.set_first_frame(-1);
    for (const Take* t : {&spaced, &early}) {
        EXPECT_THROW(io::write_c3d(*t, out), std::invalid_argument);
        EXPECT_THROW(io::write_c3d_objects(*t, out), std::invalid_argument);
    }
    EXPECT_THROW(io::write_c3d(Take(0, {"A"}, 60.0), out), std::invalid_argument);
    EXPECT_FALSE(std::filesystem::exists(out));
    EXPECT_EQ(std::distance(std::filesystem::directory_iterator(std::filesystem::path(out).parent_path()),
                            std::filesystem::directory_iterator()),
              0);
}

// --- round trip: the take back at float precision ----------------------------------

TEST(C3dBlocks, RoundTripIsExactAtFloatPrecision) {
    Take t = long_take(70000, 4, 3);
    const std::size_t k = t.add_unlabeled("*9");
    for (std::size_t f = 500; f < 900; ++f) t.set_unlabeled_at(f, k, Eigen::Vector3d(0.3 * f, -1.0 / 3.0, 7.0));
    t.set_residual_scale(0.25);
    t.residuals().assign(t.num_frames() * t.num_markers(), 0.0);
    t.camera_masks().assign(t.num_frames() * t.num_markers(), 0);
    for (std::size_t i = 0; i < t.residuals().size(); ++i) {
        t.residuals()[i] = 0.25 * static_cast<double>(i % 256);
        t.camera_masks()[i] = static_cast<std::uint8_t>(i % 128);
    }
    TempDir dir;
    io::write_c3d(t, dir.file("rt.c3d"));
    const Take b = io::read_c3d(dir.file("rt.c3d"));
    ASSERT_EQ(b.num_frames(), t.num_frames());
    EXPECT_EQ(b.names(), t.names());
    EXPECT_EQ(b.unlabeled_names(), t.unlabeled_names());
    EXPECT_EQ(b.rate(), t.rate());
    EXPECT_EQ(b.units(), t.units());
    EXPECT_EQ(b.first_frame(), 3);
    EXPECT_EQ(b.residual_scale(), 0.25);
    auto as_float = [](double v) { return std::isnan(v) ? v : static_cast<double>(static_cast<float>(v)); };
    std::size_t bad = 0;
    for (std::size_t i = 0; i < t.positions().size(); ++i) {
        const double want = as_float(t.positions()[i]), got = b.positions()[i];
        bad += !((std::isnan(want) && std::isnan(got)) || want == got);
    }
    const std::vector<double> tu = t.unlabeled_dense(), bu = b.unlabeled_dense();
    for (std::size_t i = 0; i < tu.size(); ++i) {
        const double want = as_float(tu[i]), got = bu[i];
        bad += !((std::isnan(want) && std::isnan(got)) || want == got);
    }
    for (std::size_t f = 0; f < t.num_frames(); ++f)
        for (std::size_t m = 0; m < t.num_markers(); ++m) {
            const std::size_t i = f * t.num_markers() + m;
            bad += b.flags()[i] != (t.present(f, m) ? kCaptured : 0);
            // Each residual byte (0 to 255) and camera mask as they were.
            bad += b.residuals()[i] != (t.present(f, m) ? t.residuals()[i] : -1.0);
            bad += b.camera_masks()[i] != (t.present(f, m) ? t.camera_masks()[i] : 0);
        }
    EXPECT_EQ(bad, 0u);
    expect_same_take(b, io::read_c3d_objects(dir.file("rt.c3d")));
}

}  // namespace
}  // namespace facecap_pcl
